"""Sequences (``--trajectory``): real Cycles renders of flights through time, checked against
independent computations: flow against a trimesh ray cast of every pixel's ray (OpenCV's own
undistortion) projected into the next frame by ``cv2.projectPoints``; the IMU by a strapdown
integration written here, which must carry the first frame's pose to the last; the bytes against a
job on two workers; bad input as one line each with nothing written.
"""

from __future__ import annotations

import hashlib
import tarfile
from pathlib import Path

import cv2
import numpy as np
import pytest

from synthgen.config import RenderConfig
from synthgen.dataset.reader import open_dataset
from synthgen.dataset.verify import verify
from synthgen.job.run import render
from tests.conftest import (
    DEMO_MESH,
    DRONE_CAMERA,
    RIG_CAMERA,
    grid_terrain,
    noise_texture,
    opencv_rays,
    reference_depth,
    run_cli,
    write_textured_obj,
)

pytestmark = pytest.mark.slow  # every test here renders with Blender

W, H = 96, 72
GRAVITY_WORLD = np.array([0.0, 0.0, -9.80665])
DRONE = DRONE_CAMERA.resized(W, H)
RIG = RIG_CAMERA.resized(W, H)


def sequence_config(out: Path, **kw) -> RenderConfig:
    base = dict(
        mesh=str(DEMO_MESH),
        n=kw.get("sequences", 2) * kw.get("frames", 4),
        out=str(out),
        width=W,
        height=H,
        device="cpu",
        trajectory="random",
        sequences=2,
        frames=4,
        rate=10.0,
        outputs=("rgb", "depth", "flow"),
        imu=200.0,
    )
    base.update(kw)
    return RenderConfig.of(**base)


@pytest.fixture(scope="module")
def flights(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("seq") / "flights"
    render(sequence_config(out), progress=False)
    return out


def member_digests(root: Path) -> dict[str, str]:
    out = {}
    for tar in sorted((root / "shards").glob("*.tar")):
        with tarfile.open(tar) as t:
            for m in t.getmembers():
                out[m.name] = hashlib.sha256(t.extractfile(m).read()).hexdigest()
    return out


def expected_flow(depth_a: np.ndarray, meta_a: dict, meta_b: dict) -> np.ndarray:
    """Each pixel's ray (OpenCV's undistortion) to the trimesh hit at its depth, projected into frame b
    by cv2.projectPoints (cv2.fisheye for equidistant): the flow the pixel should have."""
    K, d = np.asarray(meta_a["K"]), meta_a["distortion"]
    u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    rays = opencv_rays(K, d, u.ravel(), v.ravel())  # z = 1
    points_a = rays * depth_a.ravel()[:, None]
    Ta, Tb = np.asarray(meta_a["T_world_from_cam"]), np.asarray(meta_b["T_world_from_cam"])
    T_b_from_a = np.linalg.inv(Tb) @ Ta
    rvec, _ = cv2.Rodrigues(T_b_from_a[:3, :3])
    tvec = T_b_from_a[:3, 3]
    D = np.array(d["coeffs"], dtype=np.float64)
    if d["model"] == "equidistant":
        uv, _ = cv2.fisheye.projectPoints(points_a.reshape(-1, 1, 3), rvec, tvec, K, D)
    else:
        uv, _ = cv2.projectPoints(points_a, rvec, tvec, K, D if len(D) else None)
    uv = uv.reshape(H, W, 2)
    return uv - np.stack([u, v], axis=-1)


def test_flights_are_whole_and_verify(flights):
    problems, checked = verify(flights)
    assert problems == [] and checked == 8
    ds = open_dataset(flights)
    assert ds.manifest["kind"] == "sequence" and ds.manifest["sequence"] == {
        "trajectory": "random",
        "sequences": 2,
        "frames": 4,
        "rate_hz": 10.0,
    }
    clips = list(ds.sequences())
    assert [[s.meta["frame"] for s in clip] for clip in clips] == [[0, 1, 2, 3], [0, 1, 2, 3]]
    for s, clip in enumerate(clips):
        assert [s.key for s in clip] == [f"{4 * s + k:09d}" for k in range(4)]
        np.testing.assert_allclose([f.meta["t"] for f in clip], np.arange(4) * 0.1 + clip[0].meta["t"], atol=1e-12)
        assert all(f.flow is not None and f.flow.shape == (H, W, 2) and f.flow_mask.shape == (H, W) for f in clip[:-1])
        assert clip[-1].flow is None and clip[-1].flow_mask is None
        # inside the envelope on every frame: altitude and tilt as configured
        for f in clip:
            assert 1.0 <= f.meta["altitude_m"] <= 51.0 and f.meta["off_nadir_deg"] <= 22.5 + 1e-9
            assert (f.depth > 0).all()


def test_flow_matches_a_ray_cast_projected_by_opencv(flights):
    clip = next(open_dataset(flights).sequences())
    errors = []
    for a, b in zip(clip, clip[1:]):
        K = np.asarray(a.meta["K"])
        truth_depth = reference_depth(DEMO_MESH, K, a.T_world_from_cam, W, H)
        expected = expected_flow(truth_depth, a.meta, b.meta)
        valid = a.flow_mask == 0
        assert valid.mean() > 0.5
        errors.append(np.linalg.norm(a.flow[valid] - expected[valid], axis=1))
        # "leaves the next image" exactly where OpenCV's projection lands outside it
        inside = (
            (expected[..., 0] + np.arange(W)[None, :] >= -0.5)
            & (expected[..., 0] + np.arange(W)[None, :] < W - 0.5)
            & (expected[..., 1] + np.arange(H)[:, None] >= -0.5)
            & (expected[..., 1] + np.arange(H)[:, None] < H - 0.5)
        )
        border = (
            np.abs(
                np.stack(
                    [
                        expected[..., 0] + np.arange(W)[None, :] + 0.5,
                        W - 0.5 - expected[..., 0] - np.arange(W)[None, :],
                    ],
                    0,
                )
            ).min(0)
            < 1e-3
        )
        assert ((a.flow_mask == 1) == ~inside)[~border].all()
    epe = np.concatenate(errors)
    assert np.median(epe) <= 0.01, np.median(epe)


@pytest.mark.parametrize("camera", [DRONE, RIG], ids=["radtan", "equidistant"])
def test_flow_through_a_lens(tmp_path, camera):
    out = tmp_path / "lens"
    render(sequence_config(out, sequences=1, frames=2, imu=None, **camera.settings()), progress=False)
    a, b = next(open_dataset(out).sequences())
    assert a.meta["distortion"]["model"] == camera.distortion.model
    truth_depth = reference_depth(DEMO_MESH, a.K, a.T_world_from_cam, W, H, distortion=a.meta["distortion"])
    expected = expected_flow(truth_depth, a.meta, b.meta)
    valid = a.flow_mask == 0
    assert valid.mean() > 0.5
    assert np.median(np.linalg.norm(a.flow[valid] - expected[valid], axis=1)) <= 0.01


def skew(w: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def strapdown(R: np.ndarray, v: np.ndarray, p: np.ndarray, imu: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """RK4 over the samples two at a time (start, middle, end of each step), the body's specific force and
    rate as the IMU measured them, gravity added back: the pose after the last sample."""

    def deriv(state, f_b, w_b):
        R_, v_, _ = state
        return R_ @ skew(w_b), R_ @ f_b + GRAVITY_WORLD, v_

    def add(state, d, h):
        return tuple(s + h * ds for s, ds in zip(state, d))

    state = (R, v, p)
    for k in range(0, len(imu) - 2, 2):
        h = imu[k + 2, 0] - imu[k, 0]
        (f0, w0), (f1, w1), (f2, w2) = ((imu[j, 1:4], imu[j, 4:7]) for j in (k, k + 1, k + 2))
        k1 = deriv(state, f0, w0)
        k2 = deriv(add(state, k1, h / 2), f1, w1)
        k3 = deriv(add(state, k2, h / 2), f1, w1)
        k4 = deriv(add(state, k3, h), f2, w2)
        state = tuple(s + h / 6 * (a + 2 * b + 2 * c + d) for s, a, b, c, d in zip(state, k1, k2, k3, k4))
        U, _, Vt = np.linalg.svd(state[0])
        state = (U @ Vt, state[1], state[2])
    return state[0], state[2]


def test_the_imu_integrates_to_the_poses(tmp_path):
    """2 s at 20 fps, IMU at 200 Hz: the strapdown from frame 0's pose and velocity reaches the last frame."""
    out = tmp_path / "imu"
    render(
        sequence_config(out, sequences=1, frames=41, rate=20.0, width=32, height=24, outputs=("rgb", "depth")),
        progress=False,
    )
    clip = next(open_dataset(out).sequences())
    imu = np.concatenate([f.imu for f in clip])
    assert np.allclose(np.diff(imu[:, 0]), 1 / 200.0) and imu[0, 0] == pytest.approx(clip[0].meta["t"])
    first, last = clip[0], clip[-1]
    R, p = strapdown(
        first.T_world_from_cam[:3, :3], np.asarray(first.meta["velocity_world"]), first.T_world_from_cam[:3, 3], imu
    )
    assert imu[-1, 0] == pytest.approx(last.meta["t"])
    assert np.linalg.norm(p - last.T_world_from_cam[:3, 3]) < 1e-3
    dR = R.T @ last.T_world_from_cam[:3, :3]
    assert np.degrees(np.arccos(np.clip((np.trace(dR) - 1) / 2, -1, 1))) < 0.01
    # a level camera at rest would read +g along its up axis; here: |specific force| stays near g
    assert np.all(np.abs(np.linalg.norm(imu[:, 1:4], axis=1) - 9.80665) < 3.5)


def test_two_workers_write_the_same_bytes(flights, tmp_path):
    out = tmp_path / "two"
    render(sequence_config(out, shard_size=4), progress=False, workers=2)
    assert member_digests(out) == member_digests(flights)
    assert len(list((out / "shards").glob("*.tar"))) == 2  # one sequence a shard: shards hold whole sequences


def test_flow_beside_the_next_frame_writes_the_serial_bytes(flights, tmp_path, monkeypatch):
    """The flights (flow computed and encoded on a thread beside the next frame's members) hold the bytes
    of the same job with flow and frame one after the other on the writer thread, every member; and each
    flow EXR is what the plain encoder, on this thread alone, makes of its pixels (96 x 72: four and a
    half blocks of 16 scanlines)."""
    from synthgen.dataset.codec import decode_flow_exr, encode_flow_exr
    from synthgen.poses import sequence

    monkeypatch.setattr(sequence, "FLOW_BESIDE", False)
    out = tmp_path / "serial"
    render(sequence_config(out), progress=False)
    digests = member_digests(flights)
    assert member_digests(out) == digests
    assert sum(name.endswith(".flow.exr") for name in digests) == 2 * 3  # a sequence's last frame has none
    for tar in sorted((flights / "shards").glob("*.tar")):
        with tarfile.open(tar) as t:
            for m in t.getmembers():
                if m.name.endswith(".flow.exr"):
                    data = t.extractfile(m).read()
                    assert encode_flow_exr(decode_flow_exr(data)) == data


def test_a_sequence_is_rendered_again_whole(flights, tmp_path):
    """A job killed in mid-sequence leaves frames 0 and 1 of sequence 0 staged: the same command renders
    the sequence again from its first frame (its flow needs the next frame), and writes the bytes of an
    uninterrupted run, even over staged frames that differ."""
    import shutil

    out = tmp_path / "again"
    shutil.copytree(flights, out)
    (out / "manifest.json").unlink()
    for tar in (out / "shards").glob("*.tar"):
        tar.unlink()
    staging = out / ".synthgen" / "staging"
    assert not any(staging.iterdir())
    with tarfile.open(next((flights / "shards").glob("*.tar"))) as t:
        for m in t.getmembers():
            if m.name.split(".")[0] in ("000000000", "000000001"):
                data = t.extractfile(m).read()
                if m.name.endswith("rgb.png"):  # not what a render gives: must be written again
                    data = cv2.imencode(".png", np.zeros((H, W, 3), np.uint8))[1].tobytes()
                (staging / m.name).write_bytes(data)
    render(sequence_config(out), progress=False)
    assert member_digests(out) == member_digests(flights)


@pytest.mark.parametrize(
    "args, message",
    [
        (["--rate", "0"], "--rate must be a positive number"),
        (["--frames", "1"], "--frames must be at least 2"),
        (["--trajectory", "nowhere.txt"], "no such file"),
        (["--imu", "-5"], "--imu must be a positive rate"),
    ],
)
def test_bad_sequence_settings_are_one_line(tmp_path, args, message):
    base = [
        "render",
        "--mesh",
        str(DEMO_MESH),
        "--out",
        str(tmp_path / "x"),
        "--trajectory",
        "random",
        "--frames",
        "3",
        "--width",
        "32",
        "--height",
        "24",
    ]
    done = run_cli(*base, *args)
    assert done.returncode == 1 and message in done.stderr and len(done.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "x").exists()


def test_flow_without_a_sequence_is_refused(tmp_path):
    done = run_cli(
        "render", "--mesh", str(DEMO_MESH), "--out", str(tmp_path / "x"), "--n", "2", "--outputs", "rgb,depth,flow"
    )
    assert done.returncode == 1 and "flow needs a sequence" in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1 and not (tmp_path / "x").exists()


def test_a_mesh_too_small_for_the_flight_names_the_figures(tmp_path):
    v, f = grid_terrain(10.0, 5)
    mesh = write_textured_obj(tmp_path / "small.obj", v, f, noise_texture(64))
    done = run_cli(
        "render",
        "--mesh",
        str(mesh),
        "--out",
        str(tmp_path / "x"),
        "--trajectory",
        "random",
        "--frames",
        "3",
        "--altitude",
        "51",
        "51",
        "--max-attempts",
        "50",
        "--width",
        "32",
        "--height",
        "24",
    )
    assert done.returncode == 1 and "10.0 x 10.0 m" in done.stderr and "51" in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1


def test_a_tum_file_whose_times_go_back_is_one_line(tmp_path):
    tum = tmp_path / "walk.txt"
    tum.write_text("# t tx ty tz qx qy qz qw\n0.0 0 0 30 1 0 0 0\n0.2 1 0 30 1 0 0 0\n0.1 2 0 30 1 0 0 0\n")
    done = run_cli(
        "render",
        "--mesh",
        str(DEMO_MESH),
        "--out",
        str(tmp_path / "x"),
        "--trajectory",
        str(tum),
        "--frames",
        "3",
        "--width",
        "32",
        "--height",
        "24",
    )
    assert done.returncode == 1 and len(done.stderr.strip().splitlines()) == 1, done.stderr
    assert "increase" in done.stderr


def test_a_garbage_imu_noise_file_is_one_line(tmp_path):
    noise = tmp_path / "imu.yaml"
    noise.write_text("accelerometer_noise_density: [oops\n")
    done = run_cli(
        "render",
        "--mesh",
        str(DEMO_MESH),
        "--out",
        str(tmp_path / "x"),
        "--trajectory",
        "random",
        "--frames",
        "3",
        "--imu",
        "200",
        "--imu-noise",
        str(noise),
        "--width",
        "32",
        "--height",
        "24",
    )
    assert done.returncode == 1 and len(done.stderr.strip().splitlines()) == 1, done.stderr
    assert "imu.yaml" in done.stderr or str(noise) in done.stderr
