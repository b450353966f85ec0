"""Flight logs as trajectories (synthgen.poses.logs): frames, the PX4 ULog and ROS bag readers, placement on the
mesh, the IMU check. Every log is written in the test (tests/log_writers.py: a ULog writer from PX4's
format page, rosbags' writers) from a flight known in closed form."""

from __future__ import annotations

import math
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from synthgen.errors import SynthgenError
from synthgen.poses.logs import log_kind, read_flight
from synthgen.poses.logs.frames import (
    R_body_from_cam_of_mount_rpy,
    R_enu_from_flu_of_ned_frd,
    R_ned_from_frd_of_enu_flu,
    T_body_from_cam_of,
    ecef_of_wgs84,
    enu_from_ned,
    enu_of_wgs84,
    flu_from_frd,
    frd_from_flu,
    ned_from_enu,
    px4_quaternion_of_rotation,
    rotation_of_px4_quaternion,
)
from synthgen.poses.logs.imu_check import imu_check, imu_check_lines
from synthgen.poses.logs.place import Placement, check_over_mesh, place_flight
from synthgen.poses.logs.read import _read_cached
from synthgen.poses.logs.replay import camera_on_body
from tests.log_writers import REF, AnalyticFlight, quat_wxyz, rot_zyx, write_px4_log, write_ros_bag

POSITION_M = 1e-3
ANGLE_DEG = 0.01


def angle_deg(R: np.ndarray, expected: np.ndarray) -> np.ndarray:
    cos = (np.einsum("nij,nij->n", R, expected) - 1) / 2  # trace(R^T E)
    return np.degrees(np.arccos(np.clip(cos, -1, 1)))


# --- frames ------------------------------------------------------------------------------------------


def test_world_frames_by_hand():
    assert np.allclose(enu_from_ned([1.0, 2.0, 3.0]), [2.0, 1.0, -3.0])  # 1 north, 2 east, 3 down
    assert np.allclose(ned_from_enu([2.0, 1.0, -3.0]), [1.0, 2.0, 3.0])
    assert np.allclose(flu_from_frd([1.0, 2.0, 3.0]), [1.0, -2.0, -3.0])  # 2 right = -2 left, 3 down = -3 up
    assert np.allclose(frd_from_flu([1.0, -2.0, -3.0]), [1.0, 2.0, 3.0])


def test_px4_attitude_in_ros_frames_by_hand():
    # PX4 q = identity: level, nose north. In ENU/FLU: forward -> north (0 1 0), left -> west, up -> up.
    R = R_enu_from_flu_of_ned_frd(np.eye(3)[None])[0]
    assert np.allclose(R @ [1, 0, 0], [0, 1, 0]) and np.allclose(R @ [0, 1, 0], [-1, 0, 0])
    assert np.allclose(R @ [0, 0, 1], [0, 0, 1])
    # Yaw 90 deg in NED (about down, north -> east): the nose points east, ENU (1 0 0).
    R_yaw = rotation_of_px4_quaternion(np.array([math.cos(math.pi / 4), 0, 0, math.sin(math.pi / 4)])).as_matrix()
    assert np.allclose(R_yaw @ [1, 0, 0], [0, 1, 0])  # NED east
    assert np.allclose(R_enu_from_flu_of_ned_frd(R_yaw[None])[0] @ [1, 0, 0], [1, 0, 0])
    R_any = Rotation.random(5, random_state=1).as_matrix()
    assert np.allclose(R_ned_from_frd_of_enu_flu(R_enu_from_flu_of_ned_frd(R_any)), R_any)
    q = px4_quaternion_of_rotation(Rotation.from_matrix(R_any))
    assert np.allclose(rotation_of_px4_quaternion(q).as_matrix(), R_any)


def test_camera_mounts_by_hand():
    # 0 -90 0: nadir, the image top towards the nose: camera z = body down, camera y (image down) = body back.
    R = R_body_from_cam_of_mount_rpy(0, -90, 0)
    assert np.allclose(R @ [0, 0, 1], [0, 0, -1]) and np.allclose(R @ [0, 1, 0], [-1, 0, 0])
    assert np.allclose(R @ [1, 0, 0], [0, -1, 0])  # image right = body right (FLU -y)
    # 0 0 0: looking forward, image right = body right, image down = body down.
    R = R_body_from_cam_of_mount_rpy(0, 0, 0)
    assert np.allclose(R @ [0, 0, 1], [1, 0, 0]) and np.allclose(R @ [1, 0, 0], [0, -1, 0])
    assert np.allclose(R @ [0, 1, 0], [0, 0, -1])
    # yaw 90: looking right; roll 90 (looking forward): image right turns to body down.
    assert np.allclose(R_body_from_cam_of_mount_rpy(0, 0, 90) @ [0, 0, 1], [0, -1, 0])
    R = R_body_from_cam_of_mount_rpy(90, 0, 0)
    assert np.allclose(R @ [0, 0, 1], [1, 0, 0]) and np.allclose(R @ [1, 0, 0], [0, 0, -1])
    # pitch -45: halfway between forward and down.
    assert np.allclose(R_body_from_cam_of_mount_rpy(0, -45, 0) @ [0, 0, 1], [math.sqrt(0.5), 0, -math.sqrt(0.5)])
    assert np.allclose(T_body_from_cam_of(None)[:3, :3], R_body_from_cam_of_mount_rpy(0, -90, 0))
    T = np.eye(4)
    T[:3, 3] = [0.1, 0.0, -0.05]
    assert np.allclose(T_body_from_cam_of(tuple(T.ravel())), T)


@pytest.mark.parametrize(
    "values, match",
    [((1.0, 2.0), "3 numbers"), (tuple(np.diag([1.0, 1.0, 2.0, 1.0]).ravel()), "rigid"), ((0, math.nan, 0), "finite")],
)
def test_a_bad_camera_mount_is_one_line(values, match):
    with pytest.raises(SynthgenError, match=match):
        T_body_from_cam_of(values)


def test_wgs84_by_hand():
    assert np.allclose(ecef_of_wgs84(0.0, 0.0, 0.0), [6378137.0, 0, 0])
    assert np.allclose(ecef_of_wgs84(90.0, 0.0, 0.0), [0, 0, 6356752.314245], atol=1e-6)  # the polar radius
    # At the equator, 1e-5 deg of latitude is M dphi, M = a (1 - e2) the meridian radius; of longitude a dlambda.
    e2 = (1 / 298.257223563) * (2 - 1 / 298.257223563)
    enu = enu_of_wgs84(np.array([1e-5, 0.0, 0.0]), np.array([0.0, 1e-5, 0.0]), np.array([0.0, 0.0, 10.0]), 0, 0, 0)
    assert np.allclose(enu[0], [0, 6378137.0 * (1 - e2) * math.radians(1e-5), 0], atol=1e-6)
    assert np.allclose(enu[1], [6378137.0 * math.radians(1e-5), 0, 0], atol=1e-6)
    assert np.allclose(enu[2], [0, 0, 10.0], atol=1e-9)


# --- PX4 ULog ----------------------------------------------------------------------------------------


def test_ulog_poses_at_the_logs_own_times(tmp_path):
    truth = AnalyticFlight(up=-1.0)
    t = 5.0 + np.arange(200) / 50.0
    captures = 5.1 + np.arange(12) * 0.3
    path = write_px4_log(
        tmp_path / "flight.ulg", t, truth, capture_times_s=captures, imu_times_s=5 + np.arange(800) / 200
    )
    assert log_kind(path) == "ulog"
    f = read_flight(path)
    assert (f.source, f.world_frame, f.body_frame) == ("ulog", "NED", "FRD")
    assert np.allclose(f.times_s, t, atol=1e-9)
    assert np.abs(f.position_world_m - truth.position(t)).max() < POSITION_M
    assert angle_deg(f.R_world_from_body.as_matrix(), truth.R_world_from_body(t)).max() < ANGLE_DEG
    assert f.reference_wgs84 is not None
    assert (f.reference_wgs84.lat_deg, f.reference_wgs84.lon_deg, f.reference_wgs84.datum) == (REF[0], REF[1], "AMSL")
    assert f.reference_wgs84.alt_m == pytest.approx(REF[2])
    assert f.capture_times_s is not None and np.allclose(f.capture_times_s, captures, atol=1e-6)
    assert f.imu is not None and np.abs(f.imu.gyro_radps - truth.gyro_body(f.imu.times_s)).max() < 1e-5
    # In ROS's frames: the same motion, positions (e, n, -d), and R_enu_from_flu.
    g = f.in_enu_flu()
    assert np.allclose(g.position_world_m, truth.position(t)[:, [1, 0, 2]] * [1, 1, -1], atol=POSITION_M)
    R = truth.R_world_from_body(t)
    expected = np.array([[0, 1, 0], [1, 0, 0], [0, 0, -1]]) @ R @ np.diag([1, -1, -1])
    assert angle_deg(g.R_world_from_body.as_matrix(), expected).max() < ANGLE_DEG
    assert np.allclose(g.imu.gyro_radps, f.imu.gyro_radps * [1, -1, -1])


def test_ulog_attitude_between_positions_within_the_spline_bound(tmp_path):
    """Attitude logged at its own times (offset, at 100 Hz) is splined onto the positions' times."""
    truth = AnalyticFlight(up=-1.0)
    t = 5.0 + np.arange(100) / 25.0
    t_att = 4.993 + np.arange(420) / 100.0
    f = read_flight(write_px4_log(tmp_path / "f.ulg", t, truth, attitude_times_s=t_att))
    assert np.allclose(f.times_s, t)
    # RotationSpline's error at 100 Hz for rates below 1 rad/s: far under 0.01 deg.
    assert angle_deg(f.R_world_from_body.as_matrix(), truth.R_world_from_body(t)).max() < ANGLE_DEG


def test_ulog_from_global_position_only(tmp_path):
    from tests.log_writers import ATTITUDE, UlogWriter, quat_wxyz, us

    truth = AnalyticFlight(up=-1.0)
    t = 1.0 + np.arange(50) / 10.0
    w = UlogWriter()
    gp = w.topic(
        "vehicle_global_position", [("uint64_t", "timestamp"), ("double", "lat"), ("double", "lon"), ("float", "alt")]
    )
    at = w.topic("vehicle_attitude", ATTITUDE)
    north = np.arange(50) * 1e-5  # deg of latitude at the equator: M dphi metres north
    for k, ti in enumerate(us(t)):
        w.write(gp, dict(timestamp=int(ti), lat=float(north[k]), lon=0.0, alt=100.0 + k))
        w.write(at, dict(timestamp=int(ti), q=quat_wxyz(truth.R_world_from_body(np.array([ti / 1e6])))[0]))
    f = read_flight(w.save(tmp_path / "g.ulg"))
    e2 = (1 / 298.257223563) * (2 - 1 / 298.257223563)
    assert np.allclose(f.position_world_m[:, 0], 6378137.0 * (1 - e2) * np.radians(north), atol=2e-3)
    assert np.allclose(f.position_world_m[:, 2], -np.arange(50.0), atol=1e-3)  # NED: up is -z
    assert f.reference_wgs84 is not None and f.reference_wgs84.alt_m == 100.0


@pytest.mark.parametrize(
    "kw, match",
    [
        (dict(position=False), "no position .*vehicle_local_position or vehicle_global_position.*vehicle_attitude"),
        (dict(attitude=False), "no attitude .*vehicle_attitude"),
    ],
)
def test_a_ulog_without_position_or_attitude_is_one_line(tmp_path, kw, match):
    path = write_px4_log(tmp_path / "f.ulg", np.arange(10) / 10.0, **kw)
    with pytest.raises(SynthgenError, match=match) as err:
        read_flight(path)
    assert "\n" not in str(err.value)


def test_ulog_times_running_backwards_is_one_line(tmp_path):
    t = np.arange(10) / 10.0
    t[6] = 0.3
    with pytest.raises(
        SynthgenError, match="vehicle_local_position's times run backwards: sample 6 at 0.300000 s, after 0.500000 s"
    ):
        read_flight(write_px4_log(tmp_path / "f.ulg", t, attitude_times_s=np.arange(10) / 10.0, in_time_order=False))


def test_a_truncated_ulog_is_one_line(tmp_path):
    path = write_px4_log(tmp_path / "f.ulg", np.arange(10) / 10.0)
    cut = tmp_path / "cut.ulg"
    cut.write_bytes(path.read_bytes()[:40])
    with pytest.raises(SynthgenError) as err:
        read_flight(cut)
    assert "\n" not in str(err.value)


# --- ROS bags and MCAP -------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "kind, msg, topic, frame",
    [
        ("rosbag1", "PoseStamped", "/pose", None),
        ("rosbag2", "Odometry", "/odom", None),
        ("mcap", "TFMessage", "/tf", "base_link"),
    ],
)
def test_bag_poses_at_the_logs_own_times(tmp_path, kind, msg, topic, frame):
    truth = AnalyticFlight(up=1.0)
    t = 100.0 + np.arange(120) / 30.0
    name = "flight.bag" if kind == "rosbag1" else "flight"
    path = write_ros_bag(tmp_path / name, kind, t, truth, msg=msg, topic=topic, imu_times_s=100 + np.arange(400) / 100)
    assert log_kind(path) == ("rosbag1" if kind == "rosbag1" else "rosbag2")
    f = read_flight(path, frame=frame)
    assert (f.world_frame, f.body_frame) == ("ENU", "FLU")
    assert np.allclose(f.times_s, t, atol=1e-9)
    assert np.abs(f.position_world_m - truth.position(t)).max() < POSITION_M
    assert angle_deg(f.R_world_from_body.as_matrix(), truth.R_world_from_body(t)).max() < ANGLE_DEG
    assert f.imu is not None and f.imu.source == "/imu"
    assert np.abs(f.imu.gyro_radps - truth.gyro_body(f.imu.times_s)).max() < 1e-9


def test_a_bare_mcap_file_and_a_renamed_bag_are_told_by_content(tmp_path):
    truth = AnalyticFlight(up=1.0)
    t = np.arange(20) / 10.0
    folder = write_ros_bag(tmp_path / "b", "mcap", t, truth)
    mcap = next(folder.glob("*.mcap"))
    renamed = tmp_path / "flight.dat"
    shutil.copy(mcap, renamed)
    assert log_kind(renamed) == "mcap"
    assert np.abs(read_flight(renamed).position_world_m - truth.position(t)).max() < POSITION_M
    bag = write_ros_bag(tmp_path / "one.bag", "rosbag1", t, truth)
    other = tmp_path / "one.log"
    shutil.copy(bag, other)
    assert log_kind(other) == "rosbag1" and len(read_flight(other).times_s) == 20
    db3 = next(write_ros_bag(tmp_path / "r2", "rosbag2", t, truth).glob("*.db3"))  # a ROS 2 bag's SQLite file alone
    shutil.copy(db3, tmp_path / "r2.bin")
    assert log_kind(tmp_path / "r2.bin") == "rosbag2-sqlite" and len(read_flight(tmp_path / "r2.bin").times_s) == 20


def test_bag_topics_missing_or_ambiguous_are_listed(tmp_path):
    t = np.arange(20) / 10.0
    path = write_ros_bag(tmp_path / "two.bag", "rosbag1", t, topic="/pose", extra_topics=("/goal",))
    with pytest.raises(SynthgenError, match=r"several pose topics, give --topic: .*/goal \(PoseStamped\).*/pose"):
        read_flight(path)
    with pytest.raises(SynthgenError, match=r"no pose topic '/odom'; pose topics in it: .*/goal.*/pose"):
        read_flight(path, topic="/odom")
    assert len(read_flight(path, topic="/pose").times_s) == 20
    tf = write_ros_bag(tmp_path / "tf.bag", "rosbag1", t, msg="TFMessage", topic="/tf")
    with pytest.raises(SynthgenError, match=r"give --frame, one of its child frames: base_link \(in map\), camera"):
        read_flight(tf)
    with pytest.raises(SynthgenError, match="has no frame 'drone'"):
        read_flight(tf, frame="drone")
    with pytest.raises(SynthgenError, match="no IMU topic '/imu0'"):
        read_flight(path, topic="/pose", imu_topic="/imu0")


def test_bag_times_running_backwards_is_one_line(tmp_path):
    t = np.arange(20) / 10.0
    t[10] = 0.5
    backwards = "/pose's times run backwards: sample 6 at 0.500000 s, after 0.500000 s"
    with pytest.raises(SynthgenError, match=backwards) as err:
        read_flight(write_ros_bag(tmp_path / "b.bag", "rosbag1", t))
    assert "\n" not in str(err.value)


# --- placement on the mesh ---------------------------------------------------------------------------

BOUNDS = np.array([[0.0, 0.0, 0.0], [100.0, 100.0, 10.0]])


def plane(xy: np.ndarray) -> np.ndarray:
    """A 100 x 100 m site at z = 5 + 0.1 x."""
    inside = (xy >= 0).all(axis=1) & (xy <= 100).all(axis=1)
    return np.where(inside, 5.0 + 0.1 * xy[:, 0], np.nan)


def enu_flight(tmp_path: Path):
    truth = AnalyticFlight(up=1.0, height_m=0.0)
    t = np.arange(40) / 10.0
    return truth, t, read_flight(write_ros_bag(tmp_path / "f.bag", "rosbag1", t, truth))


def test_anchored_flight_by_hand(tmp_path):
    truth, t, f = enu_flight(tmp_path)
    mount = T_body_from_cam_of(None)
    p = truth.position(t)
    for anchor, start_z in [((30.0, 40.0), 5.0 + 3.0), ((30.0, 40.0, 25.0), 5.0 + 3.0 + 25.0)]:
        T = place_flight(f, mount, Placement(anchor, altitude_offset_m=0.0), plane, BOUNDS)
        body = np.array([30.0, 40.0, start_z]) + p - p[0]  # the start on (or H above) the surface at (30, 40)
        assert np.allclose(T[:, :3, 3], body, atol=POSITION_M)  # the mount has no lever arm
        # Heading kept: the camera's axes are the body's times the mount, in the log's own ENU axes.
        assert np.allclose(T[:, :3, :3], truth.R_world_from_body(t) @ mount[:3, :3], atol=1e-6)
    T = place_flight(f, mount, Placement((30.0, 40.0), altitude_offset_m=-2.5), plane, BOUNDS)
    assert np.allclose(T[:, 2, 3], 8.0 + p[:, 2] - p[0, 2] - 2.5, atol=POSITION_M)
    with pytest.raises(SynthgenError, match=r"--anchor 130 40 is not over the mesh \(30.0 m from the mesh's extent\)"):
        place_flight(f, mount, Placement((130.0, 40.0)), plane, BOUNDS)


def test_georeferenced_and_as_logged_placement_with_a_lever_arm(tmp_path):
    truth, t, f = enu_flight(tmp_path)
    mount = T_body_from_cam_of(None)
    mount[:3, 3] = [0.2, 0.0, -0.1]  # the camera 20 cm ahead of and 10 cm below the body's origin
    p, R = truth.position(t), truth.R_world_from_body(t)
    T = place_flight(f, mount, Placement(origin_world_m=(50.0, 50.0, 40.0)), plane, BOUNDS)
    assert np.allclose(T[:, :3, 3], p + [50.0, 50.0, 40.0] + R @ [0.2, 0.0, -0.1], atol=POSITION_M)
    T = place_flight(f, mount, Placement(), plane, BOUNDS)
    assert np.allclose(T[:, :3, 3], p + R @ [0.2, 0.0, -0.1], atol=POSITION_M)


# --- the gimbal's attitude (PX4 gimbal_device_attitude_status) --------------------------------------


def enu_of_ned_axes(*axes_ned: np.ndarray) -> np.ndarray:
    """(N, 3, 3) a camera's axes, given as (N, 3) NED vectors (x right, y down, z optical), as columns in ENU:
    (n, e, d) -> (e, n, -d) written out."""
    return np.stack([np.stack([a[:, 1], a[:, 0], -a[:, 2]], -1) for a in axes_ned], axis=-1)


def gimbal_replay(tmp_path: Path, gimbal, camera_mount=None):
    t = np.arange(40) / 10.0
    f = read_flight(write_px4_log(tmp_path / "g.ulg", t, gimbal=gimbal))
    mount, camera = camera_on_body(f, camera_mount)
    return f, place_flight(f, mount, Placement(), plane, BOUNDS), camera


@pytest.mark.parametrize("flags", [64, 16 | 32 | 64, 16])  # YAW_IN_EARTH_FRAME; with others set; YAW_LOCK alone
def test_ulog_gimbal_in_the_earth_frame_nadir_by_hand(tmp_path, flags):
    # A nadir camera, image top north: the gimbal's x (optical) down, y (right) east, z (image down) south.
    R_ned_from_gimbal = np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])
    t_g = 0.05 + np.arange(20) / 5.0  # 5 Hz, between the vehicle's samples
    q = quat_wxyz(np.tile(R_ned_from_gimbal, (20, 1, 1)))
    f, T, camera = gimbal_replay(tmp_path, (t_g, q, flags))
    assert camera == "gimbal (gimbal_device_attitude_status)"
    assert f.topics["camera_attitude"] == "gimbal_device_attitude_status"
    assert f.times_s[0] >= t_g[0] and f.times_s[-1] <= t_g[-1]  # the poses inside the gimbal's span
    # The vehicle wobbles and turns; the camera stays: x east, y south, z down, in ENU.
    n = len(f.times_s)
    east, south, down = (np.tile(v, (n, 1)) for v in ([0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]))
    assert angle_deg(T[:, :3, :3], enu_of_ned_axes(east, south, down)).max() < ANGLE_DEG


@pytest.mark.parametrize("flags", [32, 0])  # YAW_IN_VEHICLE_FRAME; no flags at all (older gimbals: vehicle)
def test_ulog_gimbal_yaw_in_the_vehicle_frame_by_hand(tmp_path, flags):
    # 45 deg down, looking 90 deg right of the nose: east while the vehicle heads north (t = 0).
    t = np.arange(40) / 10.0
    q = quat_wxyz(rot_zyx(np.full(40, math.pi / 2), np.full(40, -math.pi / 4), np.zeros(40)))
    f, T, _ = gimbal_replay(tmp_path, (t, q, flags))
    heading = AnalyticFlight(up=-1.0).angles(f.times_s, 0)[0] + math.pi / 2  # the vehicle's yaw + 90 deg
    c = math.cos(math.pi / 4)
    optical = np.stack([c * np.cos(heading), c * np.sin(heading), np.full_like(heading, c)], -1)
    right = np.stack([-np.sin(heading), np.cos(heading), np.zeros_like(heading)], -1)  # level, roll 0
    image_down = np.cross(optical, right)
    assert abs(heading[0] - math.pi / 2) < 1e-9  # at t = 0 the vehicle heads north, the camera looks east
    assert np.allclose(optical[0], [0.0, c, c]) and np.allclose(right[0], [-1.0, 0.0, 0.0])
    assert angle_deg(T[:, :3, :3], enu_of_ned_axes(right, image_down, optical)).max() < ANGLE_DEG


def test_an_explicit_camera_mount_wins_over_the_gimbal_and_no_gimbal_is_as_before(tmp_path):
    t = np.arange(40) / 10.0
    q = quat_wxyz(rot_zyx(np.full(40, math.pi / 2), np.full(40, -math.pi / 4), np.zeros(40)))
    f, T, camera = gimbal_replay(tmp_path, (t, q, 32), camera_mount=(0.0, -90.0, 0.0))
    assert camera == "--camera-mount (wins over the log's gimbal)"
    R = R_enu_from_flu_of_ned_frd(AnalyticFlight(up=-1.0).R_world_from_body(f.times_s))
    assert angle_deg(T[:, :3, :3], R @ R_body_from_cam_of_mount_rpy(0.0, -90.0, 0.0)).max() < ANGLE_DEG
    plain = read_flight(write_px4_log(tmp_path / "plain.ulg", t))
    assert plain.R_body_from_cam is None and "camera_attitude" not in plain.topics
    assert camera_on_body(plain, None)[1] == "default nadir mount (0 -90 0)"
    assert np.array_equal(camera_on_body(plain, None)[0], T_body_from_cam_of(None))


def test_a_flight_off_the_mesh_is_refused_with_its_distance():
    T = np.tile(np.eye(4), (3, 1, 1))
    T[:, :3, 3] = [[50.0, 50.0, 30.0], [50.0, 120.0, 30.0], [50.0, 150.0, 30.0]]
    with pytest.raises(SynthgenError, match=r"2 of 3 frames are not over it \(up to 50.0 m from the mesh's extent"):
        check_over_mesh("f.ulg", np.arange(3.0), T, plane, BOUNDS)
    check_over_mesh("f.ulg", np.arange(3.0), T[:1], plane, BOUNDS)


# --- the IMU check -----------------------------------------------------------------------------------


def test_imu_check_of_a_true_flight_ulog_and_bag(tmp_path):
    t = np.arange(0, 40, 0.02)  # poses at 50 Hz
    t_imu = np.arange(0, 40, 0.005)  # IMU at 200 Hz
    for path in (
        write_px4_log(tmp_path / "f.ulg", t, imu_times_s=t_imu),
        write_ros_bag(tmp_path / "f.bag", "rosbag1", t, imu_times_s=t_imu),
    ):
        check = imu_check(read_flight(path))
        assert check is not None and check["warning"] is None, check
        for sensor in ("gyro", "accel"):
            for axis, s in check[sensor].items():
                assert s["correlation"] > 0.99, (path.name, sensor, axis, s)
                assert abs(s["gain"] - 1) < 0.01, (path.name, sensor, axis, s)
        lines = imu_check_lines(check)
        assert lines[0].startswith("IMU check against the logged") and len(lines) == 3


def test_imu_check_of_a_frame_mistake_warns(tmp_path):
    t = np.arange(0, 40, 0.02)
    t_imu = np.arange(0, 40, 0.005)
    for path in (
        write_px4_log(tmp_path / "f.ulg", t, imu_times_s=t_imu, imu_frame_flu=True),  # a FLU IMU in a ULog
        write_ros_bag(tmp_path / "f.bag", "rosbag1", t, imu_times_s=t_imu, imu_frame_frd=True),  # FRD in a bag
    ):
        check = imu_check(read_flight(path))
        assert check is not None
        for axis in ("y", "z"):
            assert check["gyro"][axis]["correlation"] < -0.99 and check["gyro"][axis]["gain"] < 0
        assert check["gyro"]["x"]["correlation"] > 0.99
        assert "disagrees with the replayed flight: correlation y -1.00, z -1.00" in check["warning"]
        assert imu_check_lines(check)[-1].startswith("warning: the logged gyroscope")


def test_a_missing_reader_is_one_line(tmp_path, monkeypatch):
    ulg = write_px4_log(tmp_path / "f.ulg", np.arange(10) / 10.0)
    bag = write_ros_bag(tmp_path / "f.bag", "rosbag1", np.arange(10) / 10.0)
    monkeypatch.setitem(sys.modules, "pyulog", None)  # as if not installed: import fails
    monkeypatch.setitem(sys.modules, "rosbags.highlevel", None)
    _read_cached.cache_clear()  # read_flight keeps the last logs read
    with pytest.raises(SynthgenError, match=r"reading a PX4 ULog needs pyulog: pip install 'synthgen\[logs\]'"):
        read_flight(ulg)
    with pytest.raises(SynthgenError, match=r"reading ROS bags and MCAP needs rosbags: pip install 'synthgen\[logs\]'"):
        read_flight(bag)


def test_between_the_logs_times_the_spline_stays_within_its_error_bound(tmp_path):
    """At the midpoints of a 10 Hz ULog: positions within the cubic spline's bound (5/384) h^4 max|x''''|
    (per axis, away from the not-a-knot ends), attitudes within 0.01 deg."""
    from synthgen.camera.trajectory import Trajectory

    truth = AnalyticFlight(up=-1.0)
    h = 0.1
    t = np.arange(0, 20, h)
    f = read_flight(write_px4_log(tmp_path / "f.ulg", t, truth))
    traj = Trajectory.through_poses(f.times_s, f.T_world_from_body())
    mid = (t[3:-4] + t[4:-3]) / 2
    m4 = np.array([20 * 0.25**4, 12 * 0.35**4, 2 * 0.5**4])  # max |x''''| of the closed-form positions
    bound = 5 / 384 * h**4 * m4 + 2e-6  # + float32 storage of the positions (2e-6 m at 20 m)
    err = np.abs(traj.position(mid) - truth.position(mid)).max(axis=0)
    assert (err < bound).all(), (err, bound)
    assert angle_deg(traj.R_from_cam(mid), truth.R_world_from_body(mid)).max() < ANGLE_DEG


def test_ulog_samples_before_the_estimator_is_up_are_left_out(tmp_path):
    from tests.log_writers import ATTITUDE, LOCAL_POSITION, UlogWriter, quat_wxyz, us

    truth = AnalyticFlight(up=-1.0)
    t = np.arange(30) / 10.0
    w = UlogWriter()
    lp, at = w.topic("vehicle_local_position", LOCAL_POSITION), w.topic("vehicle_attitude", ATTITUDE)
    for k, ti in enumerate(us(t)):
        p = truth.position(np.array([ti / 1e6]))[0] if k >= 3 else np.full(3, np.nan)
        q = quat_wxyz(truth.R_world_from_body(np.array([ti / 1e6])))[0] if k >= 2 else np.zeros(4)
        w.write(lp, dict(timestamp=int(ti), x=p[0], y=p[1], z=p[2], ref_lat=0.0, ref_lon=0.0, ref_alt=0.0, xy_global=1))
        w.write(at, dict(timestamp=int(ti), q=q))
    f = read_flight(w.save(tmp_path / "f.ulg"))
    assert np.allclose(f.times_s, t[3:])
    assert np.abs(f.position_world_m - truth.position(t[3:])).max() < POSITION_M
    assert angle_deg(f.R_world_from_body.as_matrix(), truth.R_world_from_body(t[3:])).max() < ANGLE_DEG


def test_an_explicit_mount_keeps_the_flight_the_gimbal_did_not_log(tmp_path):
    """A gimbal logged for only part of the flight cuts the replay to that part when it steers the
    camera; with --camera-mount it steers nothing, so the whole flight stays (through ``replay`` itself)."""
    from synthgen.poses.logs.replay import LogOptions, replay

    t = np.arange(40) / 10.0  # the vehicle: 0 to 3.9 s
    t_g = 1.0 + np.arange(11) / 10.0  # the gimbal: 1.0 to 2.0 s only
    q = quat_wxyz(rot_zyx(np.zeros(11), np.full(11, -math.pi / 2), np.zeros(11)))
    path = write_px4_log(tmp_path / "part.ulg", t, gimbal=(t_g, q, 32))
    steered = replay(str(path), LogOptions(anchor=(50.0, 50.0, 30.0)), plane, BOUNDS)
    assert steered.info["camera_attitude"] == "gimbal (gimbal_device_attitude_status)"
    assert steered.times_s[0] >= 1.0 and steered.times_s[-1] <= 2.0
    mounted = replay(str(path), LogOptions(anchor=(50.0, 50.0, 30.0), camera_mount=(0.0, -90.0, 0.0)), plane, BOUNDS)
    assert mounted.info["camera_attitude"] == "--camera-mount (wins over the log's gimbal)"
    assert mounted.info["topics"]["camera_attitude"] == "gimbal_device_attitude_status"
    np.testing.assert_array_equal(mounted.times_s, t)  # every logged position, as without a gimbal
