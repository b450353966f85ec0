"""A rolling shutter: each row from the camera's pose at that row's time, against independent ray casts.

Row r of an H-row frame is exposed at t_r = (r - (H - 1) / 2) * readout / H from the sample's pose (written
out here, not taken from synthgen.camera.motion); the poses at those times are computed here too, and trimesh's
pure-numpy caster (not Embree, not synthgen's RayCaster) casts each row's rays from its own pose.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import tarfile
from pathlib import Path

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from synthgen.camera.camfx import PRESETS, CameraEffects
from synthgen.camera.model import R_WORLD_FROM_NADIR_CAM, Intrinsics, camera_shader, rays_through, rot_z
from synthgen.camera.motion import constant_velocity, row_times_s
from synthgen.camera.pose import Pose
from synthgen.config import RenderConfig
from synthgen.errors import SynthgenError
from synthgen.job.run import render
from synthgen.job.shards import scene_spec
from synthgen.mesh.load import load_mesh
from synthgen.render.session import BlenderSession, planar_depth_in_rows
from tests.conftest import DEMO_MESH, DRONE_CAMERA, RIG_CAMERA, grid_terrain, write_textured_obj

W, H = 80, 60
READOUT_S = 0.03
PINHOLE = Intrinsics(W, H, 70.0, 74.0, 39.3, 30.2)  # fx != fy: no stretched scene under the custom camera
DRONE = DRONE_CAMERA.resized(W, H)
LENSES = {
    "pinhole": PINHOLE,
    "radtan": Intrinsics(
        **{k: getattr(DRONE, k) for k in ("width", "height", "fx", "fy", "cx", "cy")}, distortion=DRONE.distortion
    ),
}
TOLERANCE_M = 1e-4  # the issue's 0.1 mm


def row_times(height: int, readout_s: float) -> np.ndarray:
    """The convention, written out: row r at (r - (H - 1) / 2) * readout / H."""
    return np.array([(r - (height - 1) / 2.0) * readout_s / height for r in range(height)])


def constant_velocity_rows(T0: np.ndarray, v: np.ndarray, w_cam: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(H, 4, 4) T_world_from_cam at times t: position p0 + v t, attitude R0 exp([w] t) (w in camera axes)."""
    T = np.repeat(T0[None], len(t), axis=0)
    T[:, :3, :3] = T0[:3, :3] @ Rotation.from_rotvec(t[:, None] * w_cam[None]).as_matrix()
    T[:, :3, 3] = T0[:3, 3] + t[:, None] * v[None]
    return T


def cast_rows(
    vertices: np.ndarray, faces: np.ndarray, intr: Intrinsics, T_rows: np.ndarray, normals: bool = False
) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """Planar depth of every pixel in its own row's camera frame: row r's lens rays (z = 1, so planar depth
    is the ray's scale) from T_rows[r], trimesh's exact caster. NaN on a miss. With ``normals`` also the
    hit triangles' unit normals in the row's camera frame, facing the camera."""
    us, vs = np.meshgrid(np.arange(intr.width, dtype=float), np.arange(intr.height, dtype=float))
    rays = rays_through(intr, us.ravel(), vs.ravel()).reshape(intr.height, intr.width, 3)
    d = np.einsum("hij,hwj->hwi", T_rows[:, :3, :3], rays).reshape(-1, 3)
    o = np.repeat(T_rows[:, :3, 3], intr.width, axis=0)
    norm = np.linalg.norm(d, axis=1)
    caster = trimesh.ray.ray_triangle.RayMeshIntersector(trimesh.Trimesh(vertices, faces, process=False))
    loc, idx, tri_idx = caster.intersects_location(o, d / norm[:, None], multiple_hits=False)
    depth = np.full(len(d), np.nan)
    depth[idx] = np.linalg.norm(loc - o[idx], axis=1) / norm[idx]
    if not normals:
        return depth.reshape(intr.height, intr.width)
    tri = vertices[faces]
    face_n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    face_n /= np.linalg.norm(face_n, axis=1, keepdims=True)
    n_world = np.full((len(d), 3), np.nan)
    n_world[idx] = face_n[tri_idx]
    n_world *= np.where(np.einsum("ij,ij->i", n_world, d) > 0, -1.0, 1.0)[:, None]
    rows = np.repeat(np.arange(intr.height), intr.width)
    n_cam = np.einsum("nji,nj->ni", T_rows[rows, :3, :3], n_world)  # R^T n per row
    return depth.reshape(intr.height, intr.width), n_cam.reshape(intr.height, intr.width, 3)


def relief(X, Y):
    return 4.0 * np.sin(X / 11.0) * np.cos(Y / 8.0) + 0.05 * X


@pytest.fixture(scope="module")
def terrain(tmp_path_factory) -> Path:
    v, f = grid_terrain(240.0, 97, relief)
    tex = np.random.default_rng(1).integers(0, 256, (256, 256, 3), dtype=np.uint8)
    return write_textured_obj(tmp_path_factory.mktemp("terrain") / "terrain.obj", v, f, tex)


def nadir(x: float, y: float, z: float, yaw: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = rot_z(yaw) @ R_WORLD_FROM_NADIR_CAM
    T[:3, 3] = [x, y, z]
    return T


def session_config(mesh: Path, intr: Intrinsics, out: Path) -> RenderConfig:
    d = intr.distortion
    return RenderConfig.of(
        mesh=str(mesh),
        out=str(out),
        n=1,
        device="cpu",
        width=intr.width,
        height=intr.height,
        fx=intr.fx,
        fy=intr.fy,
        cx=intr.cx,
        cy=intr.cy,
        distortion_model=d.model,
        distortion=tuple(d.coeffs),
    ).resolved()


def render_views(
    mesh_path: Path, intr: Intrinsics, views: list[tuple[np.ndarray, np.ndarray | None]], log: Path, normals=False
):
    """Frames of (T_local_from_cam, row_poses) through one session (row_poses None: a global shutter)."""
    mesh = load_mesh(mesh_path)
    spec = dataclasses.replace(
        scene_spec(session_config(mesh_path, intr, log.parent / "o"), mesh), custom_camera=True, normals=normals
    )
    frames = []
    with BlenderSession(spec, log) as session:
        for i, (T, rows) in enumerate(views):
            session.submit(Pose(i, 0, T, 30.0, 0.0, 0.0, 0.0, 0.0, 60.0, 0.0), rows)
            frames.append(session.receive()[1])
    return mesh, frames


# ------------------------------------------------------------------------------------------- no render
def test_global_shutter_shaders_are_byte_identical_to_before():
    """The lens shaders of a global shutter are the ones main wrote before rolling shutters (sha256 of
    main's e3eed56 output), so every existing lens render is unchanged."""
    for cam, digest in (
        (DRONE_CAMERA, "5c3190f20209fb966646eb22001ace468028e61d0d393e45dc0557513f6d326e"),
        (RIG_CAMERA, "3b47346f61ff0e4589fb0d924165d2d74f03f852d223bca470dbc0f446ac2da7"),
    ):
        intr = Intrinsics(cam.width, cam.height, cam.fx, cam.fy, cam.cx, cam.cy, distortion=cam.distortion)
        assert hashlib.sha256(camera_shader(intr).encode()).hexdigest() == digest
        assert camera_shader(intr, None) == camera_shader(intr)


def test_rows_baked_into_the_shader():
    T = constant_velocity(nadir(0, 0, 30, 0.2), np.array([10.0, 0, 0])).T_ref_from_cam_at(row_times_s(H, READOUT_S))
    src = camera_shader(PINHOLE, T)
    assert f"float R[{9 * H}]" in src and f"float O[{3 * H}]" in src and "position = point(" in src
    # Row 0's origin, in the shader's axes (y up): OpenCV's (x, y, z) -> (x, -y, z).
    t0 = T[0, :3, 3] * np.array([1, -1, 1])
    origins = src.split(f"float O[{3 * H}] = {{")[1].split("}")[0].split(", ")
    np.testing.assert_allclose([float(x) for x in origins[:3]], t0, rtol=1e-8, atol=1e-12)
    with pytest.raises(ValueError, match="row_poses must be"):
        camera_shader(PINHOLE, T[:-1])


def test_row_times_convention():
    np.testing.assert_allclose(row_times_s(H, READOUT_S), row_times(H, READOUT_S), rtol=0, atol=1e-15)
    assert row_times_s(H, READOUT_S)[-1] - row_times_s(H, READOUT_S)[0] == pytest.approx(READOUT_S * (H - 1) / H)


def test_z_pass_to_each_rows_planar_depth():
    """A flat ground 25 m below a camera whose rows move: Cycles' Z is the distance from the reference
    centre (the camera object's position) to the hit; the conversion gives each row's planar depth."""
    intr = PINHOLE
    t = row_times(H, READOUT_S)
    v = np.array([10.0, -3.0, 2.0])
    T_rows = np.repeat(np.eye(4)[None], H, 0)
    T_rows[:, :3, 3] = t[:, None] * v  # OpenCV axes of a camera looking down at the plane z = 25
    us, vs = np.meshgrid(np.arange(W, dtype=float), np.arange(H, dtype=float))
    rays = rays_through(intr, us.ravel(), vs.ravel()).reshape(H, W, 3)
    unit = rays / np.linalg.norm(rays, axis=-1, keepdims=True)
    depth = 25.0 - T_rows[:, None, 2, 3] + 0 * us  # planar depth in the row's frame (no rotation)
    hits = T_rows[:, None, :3, 3] + rays * depth[..., None]
    distance = np.linalg.norm(hits, axis=-1).astype(np.float32)
    distance[0, 0] = 1e10  # background stays background
    got = planar_depth_in_rows(distance, unit, T_rows)
    assert got[0, 0] == np.float32(1e10)
    np.testing.assert_allclose(got.ravel()[1:], depth.ravel()[1:], atol=1e-5)


def test_recorded_convention_and_presets():
    fx = CameraEffects(readout_time_s=(0.01, 0.02), speed_mps=5.0)
    meta = fx.drawn(3, 7).as_dict()
    assert 0.01 <= meta["readout_time_s"] <= 0.02 and meta["row_times"].startswith("row r at (r - (H - 1) / 2)")
    assert "row_times" not in CameraEffects(exposure_ev=0.5).drawn(3, 7).as_dict()  # only when on
    dji, flir = PRESETS["dji-mini-2"], PRESETS["flir-ffy-u3-16s2c"]
    assert dji.readout_time_s == (0.020, 0.030) and dji.frame_rate_hz == 30.0 and dji.speed_mps is None
    assert flir.readout_time_s is None  # a global shutter


def test_each_candidate_of_the_pose_search_gets_its_own_rows(terrain, tmp_path):
    """Two candidates of one sample: each one's rows are its own pose moving at the sample's drawn velocity
    (T_ref_from_row = T_ref^-1 T_row, written here); no speed, or no readout: no rows (a global shutter)."""
    from synthgen.poses.stills import PoseSearch
    from synthgen.sensors.rig import Rejections

    def search(text: str) -> PoseSearch:
        effects = tmp_path / f"{abs(hash(text))}.yaml"
        effects.write_text(text)
        config = RenderConfig.of(
            mesh=str(terrain), out=str(tmp_path / "o"), n=1, width=W, height=H, camera_effects=str(effects)
        ).resolved()
        return PoseSearch.for_mesh(config, load_mesh(terrain))

    moving = search("readout_time_s: [0.01, 0.03]\nspeed_mps: [5, 15]\n")
    drawn = moving.rig.camera.effects.drawn(moving.config.seed, 0)
    a, b = moving.find(0, 0, Rejections()), moving.find(0, 1, Rejections())
    for pose in (a, b):
        T0 = pose.T_local_from_cam
        T_rows = constant_velocity_rows(
            T0, np.asarray(drawn.velocity_world), np.zeros(3), row_times(H, drawn.readout_time_s)
        )
        np.testing.assert_allclose(moving.row_poses(pose), np.linalg.inv(T0) @ T_rows, atol=1e-9)
    assert not np.allclose(moving.row_poses(a), moving.row_poses(b))
    assert search("readout_time_s: 0.03\n").row_poses(a) is None
    assert search("exposure_ev: 0.3\n").row_poses(a) is None


@pytest.mark.parametrize(
    "extra, message",
    [
        (
            {"outputs": ("rgb", "depth", "flow"), "trajectory": "random", "frames": 2, "n": 2},
            "--outputs flow assumes one camera pose per frame, but camera effects rs have a rolling shutter",
        ),
        ({"radar": "xwr18xx-aop", "n": 1}, "--radar reads each frame's depth as seen from one pose"),
        ({"trajectory": "random", "frames": 2, "n": 2, "rate": 40.0}, "readout_time_s 0.03 s is longer than the frame"),
    ],
)
def test_what_a_rolling_shutter_cannot_feed_is_one_line(tmp_path, extra, message):
    effects = tmp_path / "rs.yaml"
    effects.write_text("readout_time_s: 0.03\n")
    config = RenderConfig.of(mesh=str(DEMO_MESH), out=str(tmp_path / "o"), camera_effects=str(effects), **extra)
    with pytest.raises(SynthgenError, match=message.replace("(", r"\(").replace(")", r"\)")) as exc:
        config.validate()
    assert "\n" not in str(exc.value)


# ------------------------------------------------------------------------------------------- renders
@pytest.mark.slow
@pytest.mark.parametrize("lens", LENSES)
def test_each_rows_depth_is_a_ray_cast_from_its_pose(terrain, tmp_path, lens):
    """Sideways, vertical and yawing at once (12 m/s, 30 ms readout, 2 rad/s): every row's planar depth
    within 0.1 mm of a cast from that row's pose, while rows of the reference pose are off by far more."""
    intr = LENSES[lens]
    T0 = nadir(3.0, -2.0, 32.0, 0.3)
    v = np.array([10.0, 4.0, -5.0])
    w = np.array([0.1, -0.2, 2.0])
    motion_rows = constant_velocity(T0, v, w).T_ref_from_cam_at(row_times_s(H, READOUT_S))
    views = [(T0, motion_rows), (T0, None)]
    mesh, (rs, still) = render_views(terrain, intr, views, tmp_path / "log.txt", normals=True)
    T_rows = constant_velocity_rows(T0, v, w, row_times(H, READOUT_S))
    ref, ref_normal = cast_rows(mesh.vertices, mesh.faces, intr, T_rows, normals=True)
    valid = np.isfinite(ref)
    # Normals in each row's own camera frame too (the yaw turns rows by up to 0.03 rad here).
    angle = np.arccos(np.clip(np.einsum("hwi,hwi->hw", rs.normal.astype(np.float64), ref_normal), -1, 1))[valid]
    turned = np.arccos(np.clip(np.einsum("hwi,hwi->hw", still.normal.astype(np.float64), ref_normal), -1, 1))[valid]
    print(f"\n{lens}: normals off by {angle.max():.2e} rad at most; the global shutter's {turned.max():.2e} rad")
    assert angle.max() < 1e-3 < 10 * 1e-3 < turned.max()
    assert valid.mean() > 0.99
    err = np.abs(rs.depth.astype(np.float64) - ref)[valid]
    moved = np.abs(still.depth.astype(np.float64) - ref)[valid]
    print(f"\n{lens}: max error {err.max() * 1e3:.4f} mm; the global shutter's {moved.max() * 1e3:.1f} mm")
    assert err.max() < TOLERANCE_M
    assert np.median(moved) > 100 * TOLERANCE_M  # rows really differ


@pytest.mark.slow
def test_a_straight_edge_skews_by_the_predicted_amount(tmp_path):
    """A vertical edge on flat ground (a grey ramp 2 m wide, for sub-pixel positions), the nadir camera h
    above it moving along its x at v: the edge's column in row r is u0 - fx v t_r / h, a slope of
    -fx v (readout / H) / h px per row. Fitted per row where the ramp crosses mid-grey; slope within 2 %."""
    size, texels = 100.0, 1000
    x = (np.arange(texels) + 0.5) / texels * size - size / 2
    ramp = np.clip((x - 0.0) / 2.0 + 0.5, 0.0, 1.0)  # 0 at x = -1 m, 1 at x = +1 m
    tex = np.repeat((40 + 180 * ramp)[None, :], 64, axis=0).astype(np.uint8)
    v, f = grid_terrain(size, 2)
    path = write_textured_obj(tmp_path / "edge.obj", v, f, np.dstack([tex] * 3))
    h, speed = 15.0, 30.0
    T0 = nadir(0.0, 0.0, h, 0.0)
    rows = constant_velocity(T0, np.array([speed, 0.0, 0.0])).T_ref_from_cam_at(row_times_s(H, READOUT_S))
    _, (frame,) = render_views(path, PINHOLE, [(T0, rows)], tmp_path / "log.txt")
    grey = frame.rgb[..., 1].astype(np.float64)
    mid = 40 + 180 * 0.5
    cols = []
    for r in range(H):
        g = grey[r]
        i = int(np.flatnonzero((g[:-1] < mid) & (g[1:] >= mid))[0])
        cols.append(i + (mid - g[i]) / (g[i + 1] - g[i]))
    slope = np.polyfit(np.arange(H), np.array(cols), 1)[0]
    predicted = -PINHOLE.fx * speed * (READOUT_S / H) / h
    print(f"\nedge slope {slope:.5f} px/row, predicted {predicted:.5f}")
    assert slope == pytest.approx(predicted, rel=0.02)


def read_samples(out: Path) -> list[tuple[dict, np.ndarray]]:
    from synthgen.dataset.reader import open_dataset

    return [(s.meta, s.depth) for s in open_dataset(out).iter_samples()]


def assert_rows_cast_from_the_record(tm: trimesh.Trimesh, meta: dict, depth: np.ndarray, intr: Intrinsics) -> None:
    """Every row's depth against a cast from the pose its JSON records moved at its recorded velocity to
    the row's time (a still's rows: constant velocity, no turn)."""
    fx = meta["camera_effects"]
    T_rows = constant_velocity_rows(
        np.asarray(meta["T_world_from_cam"]),
        np.asarray(fx["velocity_world"]),
        np.zeros(3),
        row_times(H, fx["readout_time_s"]),
    )
    ref = cast_rows(np.asarray(tm.vertices), np.asarray(tm.faces), intr, T_rows)
    assert np.isfinite(ref).all()
    assert np.abs(depth - ref).max() < TOLERANCE_M


def tar_members(out: Path) -> dict[str, bytes]:
    with tarfile.open(out / "shards" / "shard-000000.tar") as tar:
        return {m.name: tar.extractfile(m).read() for m in tar if m.isfile()}


@pytest.mark.slow
def test_a_still_job_moves_its_rows_and_without_motion_changes_nothing(terrain, tmp_path):
    """Stills of a job: with readout and speed each row's depth is a cast from the row's pose (the pose and
    velocity from the sample's JSON, the motion written here); with a readout but no speed, and with no
    effects at all, the rgb and depth bytes are the same."""
    moving = tmp_path / "moving.yaml"
    moving.write_text("readout_time_s: 0.03\nspeed_mps: 12\n")
    still = tmp_path / "still.yaml"
    still.write_text("readout_time_s: 0.03\n")
    base = dict(mesh=str(terrain), n=2, device="cpu", width=W, height=H, altitude=(25.0, 35.0), seed=3)
    render(RenderConfig.of(out=str(tmp_path / "m"), camera_effects=str(moving), **base), progress=False)
    render(RenderConfig.of(out=str(tmp_path / "s"), camera_effects=str(still), **base), progress=False)
    render(RenderConfig.of(out=str(tmp_path / "d"), **base), progress=False)
    tm = trimesh.load(str(terrain), force="mesh", process=False)
    for meta, depth in read_samples(tmp_path / "m"):
        K = np.asarray(meta["K"])
        assert_rows_cast_from_the_record(tm, meta, depth, Intrinsics(W, H, K[0, 0], K[1, 1], K[0, 2], K[1, 2]))
    default, readout_only = tar_members(tmp_path / "d"), tar_members(tmp_path / "s")
    for name, data in default.items():
        if name.endswith((".rgb.png", ".depth.exr")):
            assert readout_only[name] == data
        if name.endswith(".json"):
            a, b = json.loads(data), json.loads(readout_only[name])
            assert "camera_effects" not in a and b.pop("camera_effects")["readout_time_s"] == 0.03 and a == b


@pytest.mark.slow
def test_sequence_rows_along_the_trajectory(tmp_path):
    """A 2-frame random sequence: every row's depth is a cast from the trajectory's pose at the row's time;
    past the trajectory's ends (half of each frame's rows here: the frames are its ends), the end's pose
    moved on at the end's velocity and angular velocity, computed here."""

    from synthgen.poses.sequence import SequenceSource

    effects = tmp_path / "rs.yaml"
    effects.write_text("readout_time_s: 0.03\n")
    config = RenderConfig.of(
        mesh=str(DEMO_MESH),
        out=str(tmp_path / "seq"),
        n=2,
        device="cpu",
        width=W,
        height=H,
        trajectory="random",
        sequences=1,
        frames=2,
        rate=10.0,
        camera_effects=str(effects),
        max_speed=15.0,
    )
    render(config, progress=False)
    mesh = load_mesh(DEMO_MESH)
    plan = SequenceSource.for_mesh(config.resolved(), mesh).plan(0)
    traj = plan.trajectory
    tm = trimesh.load(str(DEMO_MESH), force="mesh", process=False)
    for meta, depth in read_samples(tmp_path / "seq"):
        K = np.asarray(meta["K"])
        intr = Intrinsics(W, H, K[0, 0], K[1, 1], K[0, 2], K[1, 2])
        t = meta["t"] + row_times(H, 0.03)
        end = np.clip(t, traj.t_start_s, traj.t_end_s)
        assert (t != end).sum() >= H // 2 - 1
        T_rows = traj.T_from_cam(end)
        for r in np.flatnonzero(t != end):  # constant velocity and rate past the end
            T_rows[r, :3, 3] += (t[r] - end[r]) * traj.velocity(end[r])
            turn = Rotation.from_rotvec((t[r] - end[r]) * traj.angular_velocity_cam(end[r]))
            T_rows[r, :3, :3] = T_rows[r, :3, :3] @ turn.as_matrix()
        T_rows[:, :3, 3] += mesh.offset
        np.testing.assert_allclose(
            T_rows[H // 2 - 1 : H // 2 + 1, :3, 3].mean(0), np.asarray(meta["T_world_from_cam"])[:3, 3], atol=0.05
        )
        ref = cast_rows(np.asarray(tm.vertices), np.asarray(tm.faces), intr, T_rows)
        valid = np.isfinite(ref) & (depth > 0)
        assert valid.mean() > 0.95
        err = np.abs(depth - ref)[valid]
        print(
            f"\nframe {meta['frame']}: speed {np.linalg.norm(meta['velocity_world']):.1f} m/s, max error "
            f"{err.max() * 1e3:.4f} mm"
        )
        assert err.max() < TOLERANCE_M


@pytest.mark.slow
def test_a_flights_shots_are_stills_with_rows(terrain, tmp_path):
    """A flight (a poses CSV, its radtan lens, no photos): each shot moves at its drawn velocity like a still,
    every row's depth a cast from the row's pose."""
    import csv

    cam = LENSES["radtan"]
    head = ["image", "width", "height", "fx", "fy", "cx", "cy", *(f"T{r}{c}" for r in range(4) for c in range(4))]
    head += ["distortion_model", "distortion"]
    shots = [nadir(-10.0, 5.0, 30.0, 0.4), nadir(12.0, -8.0, 36.0, -1.1)]
    path = tmp_path / "flight.csv"
    with open(path, "w", newline="") as f:
        csv.writer(f).writerows(
            [head]
            + [
                [f"IMG_{i}.png", W, H, cam.fx, cam.fy, cam.cx, cam.cy, *T.ravel().tolist(), "radtan"]
                + [" ".join(map(repr, cam.distortion.coeffs))]
                for i, T in enumerate(shots)
            ]
        )
    effects = tmp_path / "rs.yaml"
    effects.write_text("readout_time_s: 0.03\nspeed_mps: 12\n")
    out = tmp_path / "twin"
    render(
        RenderConfig.of(
            mesh=str(terrain), poses=str(path), n=0, out=str(out), device="cpu", camera_effects=str(effects)
        ),
        progress=False,
    )
    tm = trimesh.load(str(terrain), force="mesh", process=False)
    samples = read_samples(out)
    assert len(samples) == 2
    for meta, depth in samples:
        assert_rows_cast_from_the_record(tm, meta, depth, cam)
