"""A synthetic flight rendered, logged (PX4 ULog and a ROS 1 bag, both written in the test) and replayed
through ``--trajectory FILE`` gives its own frames back: the same poses and depth within 0.1 mm. A real
log's shape (the ground before take-off, a land detector, a brief attitude swing that sees past the mesh)
replayed as a user runs it, without --frames: its airborne span, the swing rendered with depth 0 where no
surface is, as trimesh's own cast from the pose computed by hand says."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from synthgen.config import RenderConfig
from synthgen.dataset.reader import open_dataset
from synthgen.dataset.verify import verify
from synthgen.job.run import render
from tests.conftest import DEMO_MESH, reference_depth, run_cli
from tests.log_writers import (
    ATTITUDE,
    CAPTURE,
    LOCAL_POSITION,
    TakeOffFlight,
    UlogWriter,
    quat_wxyz,
    us,
    write_takeoff_log,
)

pytestmark = pytest.mark.slow

W, H = 64, 48
P_NED_FROM_ENU = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
D_FRD_FROM_FLU = np.diag([1.0, -1.0, -1.0])
# --camera-mount 0 -90 0 (the default), by hand: camera x = body right, y = body back, z = body down (FLU).
R_FLU_FROM_CAM = np.array([[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]]).T


def config(out: Path, trajectory: str, **kw) -> RenderConfig:
    return RenderConfig.of(
        mesh=str(DEMO_MESH),
        n=4,
        out=str(out),
        width=W,
        height=H,
        device="cpu",
        trajectory=trajectory,
        sequences=1,
        frames=4,
        rate=10.0,
        **kw,
    )


def body_poses(samples) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t, positions ENU, R_enu_from_flu) of the body carrying the default mount, from the frames' poses."""
    t = np.array([s.meta["t"] for s in samples])
    T = np.stack([s.T_world_from_cam for s in samples])
    R_body = T[:, :3, :3] @ R_FLU_FROM_CAM.T
    return t, T[:, :3, 3], R_body  # the mount has no lever arm


def write_ulog(path: Path, t: np.ndarray, p_enu: np.ndarray, R_enu_flu: np.ndarray) -> Path:
    w = UlogWriter(start_us=int(us(t[0])))
    lp, at, cc = (
        w.topic("vehicle_local_position", LOCAL_POSITION),
        w.topic("vehicle_attitude", ATTITUDE),
        w.topic("camera_capture", CAPTURE),
    )
    q = quat_wxyz(P_NED_FROM_ENU @ R_enu_flu @ D_FRD_FROM_FLU)
    for k, (ti, p) in enumerate(zip(us(t), p_enu @ P_NED_FROM_ENU.T)):
        w.write(
            lp, dict(timestamp=int(ti), x=p[0], y=p[1], z=p[2], ref_lat=0.0, ref_lon=0.0, ref_alt=0.0, xy_global=False)
        )
        w.write(at, dict(timestamp=int(ti), q=q[k]))
        w.write(cc, dict(timestamp=int(ti), seq=k))
    return w.save(path)


def write_bag(path: Path, t: np.ndarray, p_enu: np.ndarray, R_enu_flu: np.ndarray) -> Path:
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC)
    T = ts.types
    q = quat_wxyz(R_enu_flu)
    with Writer(path) as writer:
        conn = writer.add_connection("/pose", "geometry_msgs/msg/PoseStamped", typestore=ts)
        for ti, p, qi in zip(np.round(t * 1e9).astype(np.int64), p_enu, q):
            stamp = T["builtin_interfaces/msg/Time"](sec=int(ti) // 10**9, nanosec=int(ti) % 10**9)
            pose = T["geometry_msgs/msg/Pose"](
                position=T["geometry_msgs/msg/Point"](x=p[0], y=p[1], z=p[2]),
                orientation=T["geometry_msgs/msg/Quaternion"](x=qi[1], y=qi[2], z=qi[3], w=qi[0]),
            )
            msg = T["geometry_msgs/msg/PoseStamped"](
                header=T["std_msgs/msg/Header"](seq=0, stamp=stamp, frame_id="map"), pose=pose
            )
            writer.write(conn, int(ti), ts.serialize_ros1(msg, "geometry_msgs/msg/PoseStamped"))
    return path


def test_a_rendered_flight_logged_and_replayed_gives_its_frames_back(tmp_path):
    render(config(tmp_path / "flown", "random"), progress=False)
    flown = list(open_dataset(tmp_path / "flown").iter_samples())
    t, p, R = body_poses(flown)
    t = t + 3.0  # the log's clock need not start at 0
    logs = {
        "ulog": (write_ulog(tmp_path / "flight.ulg", t, p, R), dict(at="captures")),
        "bag": (write_bag(tmp_path / "flight.bag", t, p, R), {}),
    }
    for name, (log, kw) in logs.items():
        out = tmp_path / name
        render(config(out, str(log), **kw), progress=False)
        problems, checked = verify(out)
        assert problems == [] and checked == 4, problems
        again = list(open_dataset(out).iter_samples())
        for a, b in zip(flown, again):
            assert np.abs(a.T_world_from_cam[:3, 3] - b.T_world_from_cam[:3, 3]).max() < 1e-4, name
            assert np.abs(a.T_world_from_cam[:3, :3] - b.T_world_from_cam[:3, :3]).max() < 1e-6, name
            assert b.meta["t"] == pytest.approx(a.meta["t"] + 3.0, abs=1e-6)
            valid = a.depth > 0
            assert (valid == (b.depth > 0)).all()
            assert np.abs(a.depth[valid] - b.depth[valid]).max() < 1e-4, name  # 0.1 mm
        assert again[0].meta["plan"]["log"] == ("ulog" if name == "ulog" else "rosbag1")


def test_a_log_replayed_without_frames_renders_its_airborne_span_and_the_swing_past_the_mesh(tmp_path):
    """``render --trajectory take-off.ulg --anchor 0 0 0 --rate 2`` (no --frames): the 8 frames of the airborne
    span 1.5..5.2 s, each pose as computed here from the closed-form flight, each depth as trimesh casts it
    from that pose through the pixel centres; the frame at the 98 deg swing (4.0 s) sees the sky past the
    mesh: depth 0 exactly where trimesh finds no surface, its valid_fraction says how much, and the summary
    counts it."""
    import trimesh

    log = write_takeoff_log(tmp_path / "takeoff.ulg")
    out = tmp_path / "out"
    w, h = 32, 24
    done = run_cli(
        "render",
        *("--mesh", str(DEMO_MESH), "--trajectory", str(log), "--anchor", "0", "0", "0", "--rate", "2"),
        *("--width", str(w), "--height", str(h), "--device", "cpu", "--out", str(out)),
    )
    assert done.returncode == 0, done.stderr
    assert (
        "replayed 1.50-5.20 s of the log (the airborne span: PX4 vehicle_land_detected; its poses span 0.00-6.00 s) "
        "at 2 Hz, 8 frames" in done.stderr
    )
    assert "1 frames see past the mesh somewhere (depth 0 there, flow mask 3): a replay renders" in done.stderr
    assert verify(out) == ([], 8)
    ds = open_dataset(out)
    assert ds.manifest["stats"]["frames_past_mesh"] == 1 and ds.manifest["stats"]["frames_with_holes"] == 1
    samples = sorted(ds.iter_samples(), key=lambda s: s.meta["index"])
    t = np.array([s.meta["t"] for s in samples])
    assert np.allclose(t, 1.5 + np.arange(8) / 2.0, atol=1e-9)  # none from the ground segment before 1.5 s
    # The pose by hand: the anchor puts the first logged position (on the ground) on the surface at (0, 0).
    tm = trimesh.load(str(DEMO_MESH), force="mesh", process=False)
    hit, _, _ = trimesh.ray.ray_triangle.RayMeshIntersector(tm).intersects_location(
        np.array([[0.0, 0.0, 1e4]]), np.array([[0.0, 0.0, -1.0]]), multiple_hits=False
    )
    ground = float(hit[0, 2])
    flight = TakeOffFlight()
    p = (P_NED_FROM_ENU.T @ (flight.position(t) - flight.position(np.zeros(1))).T).T + [0.0, 0.0, ground]
    R = P_NED_FROM_ENU.T @ flight.R_world_from_body(t) @ D_FRD_FROM_FLU.T @ R_FLU_FROM_CAM
    K = np.asarray(ds.manifest["camera"]["K"])
    for k, s in enumerate(samples):
        assert np.abs(s.T_world_from_cam[:3, 3] - p[k]).max() < 1e-3
        assert np.abs(s.T_world_from_cam[:3, :3] - R[k]).max() < 1e-4
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R[k], p[k]
        ref = reference_depth(DEMO_MESH, K, T, w, h)
        surface = np.isfinite(ref)
        assert s.meta["valid_fraction"] == pytest.approx(float((s.depth > 0).mean()))
        if k == 5:  # 4.0 s, the swing's peak: part sky
            assert 0.05 < s.meta["valid_fraction"] < 0.95 and s.meta["t"] == pytest.approx(4.0)
            assert (~surface).sum() > 0.05 * w * h
        else:
            assert s.meta["valid_fraction"] == 1.0 and surface.all()
        agree = (s.depth > 0) == surface
        assert agree.mean() >= 0.98, (k, agree.mean())  # a pixel or so where the horizon crosses its centre
        both = (s.depth > 0) & surface
        rel = np.abs(s.depth[both] - ref[both]) / ref[both]
        assert np.median(rel) < 1e-4 and rel.max() < 1e-2, (k, np.median(rel), rel.max())
    assert samples[0].meta["plan"]["frames_past_mesh"] == {"count": 1, "frames": [5], "t_s": [4.0]}
    assert samples[0].meta["plan"]["span"]["t_s"] == [1.5, 5.2]
    assert ds.manifest["config"]["span"] == [1.5, 5.2] and ds.manifest["config"]["frames"] == 8
