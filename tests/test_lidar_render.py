"""``synthgen render --lidar``: a LiDAR scan stored with every sample, checked against trimesh's exact caster
along beams built here from Ouster's formula and the sample's own JSON (pose, extrinsics, model)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh
import yaml

from synthgen.config import RenderConfig
from synthgen.dataset.reader import Sample, open_dataset
from synthgen.dataset.verify import verify
from synthgen.job.run import render
from tests.conftest import DEMO_MESH, run_cli

W, H = 64, 48


def world_beams(model: dict, T_world_from_lidar: np.ndarray, rings: np.ndarray, cols: np.ndarray):
    """Beam origins and directions in the world by the Ouster manual's "Lidar Range to XYZ"."""
    te = 2 * np.pi * (1 - cols / model["columns"])
    ta = -2 * np.pi * np.asarray(model["azimuth_deg"])[rings] / 360
    phi = 2 * np.pi * np.asarray(model["altitude_deg"])[rings] / 360
    n = model["lidar_origin_to_beam_origin_mm"] / 1000
    o = np.column_stack([n * np.cos(te), n * np.sin(te), np.zeros_like(te)])
    d = np.column_stack([np.cos(te + ta) * np.cos(phi), np.sin(te + ta) * np.cos(phi), np.sin(phi)])
    R, t = T_world_from_lidar[:3, :3], T_world_from_lidar[:3, 3]
    return o @ R.T + t, d @ R.T


def exact_ranges(tm: trimesh.Trimesh, model: dict, T_world_from_lidar: np.ndarray, points: np.ndarray) -> np.ndarray:
    rate, columns = model["scan_rate_hz"], model["columns"]
    cols = np.rint(points[:, 6] * columns * rate)
    rings = points[:, 5].astype(int)
    o, d = world_beams(model, T_world_from_lidar, rings, cols)
    loc, ray, _ = trimesh.ray.ray_triangle.RayMeshIntersector(tm).intersects_location(o, d, multiple_hits=False)
    r = np.full(len(points), np.nan)
    r[ray] = np.linalg.norm(loc - o[ray], axis=1) + model["lidar_origin_to_beam_origin_mm"] / 1000
    return r


@pytest.fixture(scope="module")
def noiseless(tmp_path_factory):
    d = tmp_path_factory.mktemp("lidar")
    (d / "os1.yaml").write_text(yaml.safe_dump({"preset": "os1-64", "columns": 128, "range_noise_m": 0.0}))
    out = d / "ds"
    done = run_cli(
        "render",
        *("--mesh", str(DEMO_MESH), "--n", "3", "--shard-size", "2", "--width", str(W), "--height", str(H)),
        *("--altitude", "5", "15", "--device", "cpu", "--quiet", "--out", str(out), "--lidar", str(d / "os1.yaml")),
    )
    assert done.returncode == 0, done.stderr
    return out


@pytest.mark.slow
def test_stored_scans_are_the_first_hits_along_their_beams(noiseless):
    assert verify(noiseless) == ([], 3)
    ds = open_dataset(noiseless)
    record = ds.manifest["lidar"]
    assert record["model"]["name"] == "os1" and record["columns"] == ["x", "y", "z", "range", "intensity", "ring", "t"]
    assert ds.manifest["config"]["lidar"]["columns"] == 128
    tm = trimesh.load(str(DEMO_MESH), force="mesh", process=False)
    for s in ds.iter_samples():
        assert s.lidar is not None and s.lidar.dtype == np.float32 and s.lidar.shape[1] == 7 and len(s.lidar) > 100
        assert s.meta["lidar"]["points"] == len(s.lidar)
        assert s.meta["lidar"]["T_cam_from_lidar"] == record["T_cam_from_lidar"]
        T = s.T_world_from_cam @ np.asarray(s.meta["lidar"]["T_cam_from_lidar"])
        np.testing.assert_allclose(s.lidar[:, 3], exact_ranges(tm, record["model"], T, s.lidar), atol=1e-3)


@pytest.mark.slow
def test_a_swept_scan_in_a_sequence(tmp_path):
    """The first column of each frame's scan leaves from the frame's own pose (its JSON's); later columns
    from later poses, so the same beams read other ranges than a scan held at the frame's pose; past the
    plan's end, from the end's pose carried on at its velocity (trimesh's cast from that pose by hand)."""
    model = tmp_path / "vlp.yaml"
    model.write_text(yaml.safe_dump({"preset": "vlp-16", "columns": 90, "range_noise_m": 0.0}))
    out = tmp_path / "seq"
    config = RenderConfig.of(
        mesh=str(DEMO_MESH),
        n=3,
        out=str(out),
        width=W,
        height=H,
        device="cpu",
        trajectory="random",
        sequences=1,
        frames=3,
        rate=10.0,
        lidar=str(model),
    )
    render(config, progress=False)
    assert verify(out)[0] == []
    ds = open_dataset(out)
    record = ds.manifest["lidar"]["model"]
    tm = trimesh.load(str(DEMO_MESH), force="mesh", process=False)
    moved = 0.0
    for s in ds.iter_samples():
        pts = s.lidar
        assert pts[:, 6].max() < 0.1 and s.meta["lidar"]["scan_start_s"] == pytest.approx(s.meta["t"])
        T = s.T_world_from_cam @ np.asarray(s.meta["lidar"]["T_cam_from_lidar"])
        held = exact_ranges(tm, record, T, pts)
        first = pts[:, 6] == 0
        assert first.sum() > 0
        np.testing.assert_allclose(pts[first, 3], held[first], atol=1e-3)
        late = pts[:, 6] > 0.05
        moved = max(moved, float(np.nanmax(np.abs(pts[late, 3] - held[late]))))
    assert moved > 0.01 and math.isfinite(moved)
    # The last frame is at the plan's end, so its whole sweep lies past it: each column from the end's pose
    # carried on at the end's velocity and angular velocity (its JSON's), p = p_e + v dt, R = R_e expm([w] dt),
    # as the camera's exposure is; not held at the end's pose.
    from scipy.linalg import expm

    last = max(ds.iter_samples(), key=lambda s: s.meta["index"])
    pts, T_end = last.lidar, last.T_world_from_cam
    T_cam_from_lidar = np.asarray(last.meta["lidar"]["T_cam_from_lidar"])
    v, w = np.asarray(last.meta["velocity_world"]), np.asarray(last.meta["angular_velocity_cam"])
    skew = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    carried = np.full(len(pts), np.nan)
    for dt in np.unique(pts[:, 6].astype(np.float64)):
        column = pts[:, 6] == dt
        T = T_end.copy()
        T[:3, :3] = T_end[:3, :3] @ expm(skew * dt)
        T[:3, 3] = T_end[:3, 3] + v * dt
        carried[column] = exact_ranges(tm, record, T @ T_cam_from_lidar, pts[column])
    np.testing.assert_allclose(pts[:, 3], carried, atol=1e-3)
    held = exact_ranges(tm, record, T_end @ T_cam_from_lidar, pts)
    late = pts[:, 6] > 0.05
    assert np.nanmax(np.abs(pts[late, 3] - held[late])) > 0.01  # holding the end's pose reads other ranges


@pytest.mark.parametrize(
    "args, message",
    [
        (["--lidar", "hdl-64"], "unknown lidar preset 'hdl-64'"),
        (["--lidar-extrinsics", *["0"] * 16], "--lidar-extrinsics needs --lidar"),
        (["--lidar", "os1-64", "--lidar-extrinsics", *["1"] * 16], "must be a rigid transform"),
    ],
)
def test_bad_lidar_settings_are_one_line(tmp_path, args, message):
    done = run_cli("render", "--mesh", str(DEMO_MESH), "--n", "1", "--out", str(tmp_path / "x"), *args)
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 1 and len(lines) == 1 and message in lines[0], done.stderr
    assert not (tmp_path / "x").exists()


def test_a_job_without_lidar_keeps_its_record():
    config = RenderConfig.of(mesh=str(DEMO_MESH), n=2, out="x")
    settings = config.dataset_settings()
    assert "lidar" not in settings and "lidar_extrinsics" not in settings
    with_lidar = RenderConfig.of(mesh=str(DEMO_MESH), n=2, out="x", lidar="vlp-16").dataset_settings()
    assert with_lidar["lidar"]["name"] == "vlp-16" and len(with_lidar["lidar_extrinsics"]) == 16
    assert {k: v for k, v in with_lidar.items() if not k.startswith("lidar")} == settings


@pytest.mark.slow
def test_preview_draws_the_scan_and_export_writes_it(noiseless, tmp_path):
    import cv2

    from synthgen.commands.export import export
    from synthgen.commands.preview import lidar_overlay

    for s in open_dataset(noiseless).iter_samples():
        T = np.asarray(s.meta["lidar"]["T_cam_from_lidar"])
        cam = s.lidar[:, :3].astype(np.float64) @ T[:3, :3].T + T[:3, 3]
        cam = cam[cam[:, 2] > 0]
        uv, _ = cv2.projectPoints(cam, np.zeros(3), np.zeros(3), s.K, None)
        uv = uv.reshape(-1, 2)
        inside = (np.rint(uv) >= 0).all(1) & (np.rint(uv[:, 0]) < W) & (np.rint(uv[:, 1]) < H)
        shown = lidar_overlay(s)
        np.testing.assert_allclose(shown[:, :2], uv[inside], atol=1e-6)
        np.testing.assert_allclose(shown[:, 2], cam[inside, 2], atol=1e-9)
    done = run_cli("preview", str(noiseless), "--png", str(tmp_path / "p.png"))
    assert done.returncode == 0 and (tmp_path / "p.png").stat().st_size > 0, done.stderr
    export(noiseless, tmp_path / "folders")
    stored = next(open_dataset(noiseless).iter_samples())
    np.testing.assert_array_equal(np.load(tmp_path / "folders" / "lidar" / f"{stored.key}.npy"), stored.lidar)


@pytest.mark.slow
def test_a_twin_scans_from_its_shots(noiseless, tmp_path):
    """The stills exported as a flight (poses.csv) and rendered as its twin with the same LiDAR: each
    shot's scan is the still's (same pose, same beams), and the JSON and manifest say so."""
    from synthgen.commands.export import export

    export(noiseless, tmp_path / "flight")
    model = open_dataset(noiseless).manifest["config"]["lidar"]
    (tmp_path / "os1.yaml").write_text(yaml.safe_dump(model))
    twin = tmp_path / "twin"
    done = run_cli(
        "render",
        *("--mesh", str(DEMO_MESH), "--poses", str(tmp_path / "flight" / "poses.csv"), "--device", "cpu"),
        *("--quiet", "--out", str(twin), "--lidar", str(tmp_path / "os1.yaml")),
    )
    assert done.returncode == 0, done.stderr
    assert verify(twin)[0] == []
    stills = {s.key: s for s in open_dataset(noiseless).iter_samples()}
    shots = list(open_dataset(twin).iter_samples())
    assert open_dataset(twin).manifest["kind"] == "twin" and len(shots) == len(stills)
    for shot in shots:
        still = stills[shot.key]
        assert shot.meta["lidar"]["points"] == len(shot.lidar)
        np.testing.assert_array_equal(shot.lidar[:, 5:], still.lidar[:, 5:])
        np.testing.assert_allclose(shot.lidar[:, :4], still.lidar[:, :4], atol=1e-3)


@pytest.mark.slow
def test_noisy_scans_are_the_same_whatever_the_workers(tmp_path):
    def job(out, *extra):
        done = run_cli(
            "render",
            *("--mesh", str(DEMO_MESH), "--n", "4", "--shard-size", "2", "--width", str(W), "--height", str(H)),
            *("--device", "cpu", "--quiet", "--out", str(out), "--lidar", "vlp-16", *extra),
        )
        assert done.returncode == 0, done.stderr
        return out

    one, two = job(tmp_path / "one"), job(tmp_path / "two", "--workers", "2")
    for name in ["manifest.json", "shards/shard-000000.tar", "shards/shard-000001.tar"]:
        assert (one / name).read_bytes() == (two / name).read_bytes(), name
    s = next(open_dataset(one).iter_samples())
    points = s.lidar[:: max(1, len(s.lidar) // 4000)]  # 4,000 of the scan's points: the noise's spread to 2 %
    exact = exact_ranges(
        trimesh.load(str(DEMO_MESH), force="mesh", process=False),
        open_dataset(one).manifest["lidar"]["model"],
        s.T_world_from_cam @ np.asarray(s.meta["lidar"]["T_cam_from_lidar"]),
        points,
    )
    err = points[:, 3] - exact
    assert 0.02 < np.std(err) < 0.04  # the preset's 3 cm


@pytest.mark.slow
def test_preview_shows_each_scan_from_above(noiseless, tmp_path):
    """The preview's bird's-eye panel plots every stored point at its world x/y, coloured by its world
    height: the heights are checked against trimesh's surface straight below each plotted x/y."""
    from synthgen.commands.preview import Overview, PoseRow, build, preview_dataset

    shown = preview_dataset(noiseless, tmp_path / "p.png", n=3)
    assert {f"{k}.lidar" for k in shown["shown"]} <= set(shown["panels"])
    samples = list(open_dataset(noiseless).iter_samples())
    poses = [PoseRow.from_meta(s.meta) for s in samples]
    ov = Overview("t", poses, samples[0].depth.ravel(), "d", (5.0, 15.0), 10.0, None)
    _, panels = build(ov, samples)
    tm = trimesh.load(str(DEMO_MESH), force="mesh", process=False)
    for s in samples:
        ax = panels[f"{s.key}.lidar"]
        dots = ax.collections[0]
        xy, height = np.asarray(dots.get_offsets()), np.asarray(dots.get_array())
        assert len(xy) == len(s.lidar) == s.meta["lidar"]["points"] > 0
        top = np.column_stack([xy, np.full(len(xy), tm.bounds[1, 2] + 10)])
        loc, ray, _ = trimesh.ray.ray_triangle.RayMeshIntersector(tm).intersects_location(
            top, np.tile([0.0, 0.0, -1.0], (len(xy), 1)), multiple_hits=False
        )
        assert len(ray) > 0.99 * len(xy)
        assert np.median(np.abs(loc[:, 2] - height[ray])) < 1e-3
        (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
        assert x0 <= xy[:, 0].min() and xy[:, 0].max() <= x1 and y0 <= xy[:, 1].min() and xy[:, 1].max() <= y1
    no_scan = [Sample(s.key, s.rgb, s.depth, s.meta) for s in samples]
    assert not any(k.endswith(".lidar") for k in build(ov, no_scan)[1])
