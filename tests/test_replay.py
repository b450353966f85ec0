"""Flight logs as ``--trajectory FILE``: the planner's times and poses, the render's flags, bad input.

The logs are written in the test (tests/log_writers.py); what a frame's pose must be is computed here by
hand from the closed-form flight: the anchor, the mount, the frame conversions written out."""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np
import pytest

from synthgen.config import RenderConfig, intrinsics_of
from synthgen.errors import SynthgenError
from synthgen.mesh.load import load_mesh
from synthgen.mesh.raycast import RayCaster
from synthgen.poses.logs.replay import LogOptions
from synthgen.poses.planners import PoseFile, mesh_only, plan_file
from tests.conftest import DEMO_MESH, cli_in_process, reference_depth
from tests.log_writers import (
    AnalyticFlight,
    TakeOffFlight,
    quat_wxyz,
    write_px4_log,
    write_ros_bag,
    write_takeoff_log,
)

P_ENU_FROM_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
D_FLU_FROM_FRD = np.diag([1.0, -1.0, -1.0])
# The default mount (0 -90 0): camera x = body right, y = body back, z = body down, in FLU.
R_FLU_FROM_NADIR_CAM = np.array([[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]]).T


@pytest.fixture(scope="module")
def demo():
    mesh = load_mesh(str(DEMO_MESH), "z")
    return mesh, RayCaster(mesh.vertices, mesh.faces)


def expected_cam(truth: AnalyticFlight, t: np.ndarray, anchor_xy: tuple[float, float], ground: float, h: float):
    """T_world_from_cam of the PX4 flight anchored at (x, y), its start h above ``ground``, by hand."""
    p_ned = truth.position(t)
    p0 = truth.position(np.array([0.0]))[0]  # the log starts at t = 0
    p = (P_ENU_FROM_NED @ (p_ned - p0).T).T + [anchor_xy[0], anchor_xy[1], ground + h]
    R = P_ENU_FROM_NED @ truth.R_world_from_body(t) @ D_FLU_FROM_FRD @ R_FLU_FROM_NADIR_CAM
    return p, R


def test_a_ulog_feeds_the_planner_at_rate_and_at_captures(demo, tmp_path):
    mesh, caster = demo
    truth = AnalyticFlight(up=-1.0)
    t = np.arange(0, 20, 0.02)
    captures = 0.5 + np.arange(9) * 1.7
    path = write_px4_log(tmp_path / "f.ulg", t, truth, capture_times_s=captures)
    ground = float(caster.surface_height(np.array([[10.0, -20.0]]))[0])
    accept = mesh_only(caster, intrinsics_of(RenderConfig.of(mesh=str(DEMO_MESH), n=4, out="o", width=64, height=48)))
    log = LogOptions(anchor=(10.0, -20.0, 35.0))
    plan = plan_file(PoseFile(str(path), 4, 5.0, log=log), caster, 0, 1, accept)
    assert np.allclose(plan.times_s, 4 / 5.0 + np.arange(4) / 5.0)
    p, R = expected_cam(truth, plan.times_s, (10.0, -20.0), ground, 35.0)
    T = plan.poses()
    assert np.abs(T[:, :3, 3] - p).max() < 1e-3
    cos = (np.einsum("nij,nij->n", T[:, :3, :3], R) - 1) / 2
    assert np.degrees(np.arccos(np.clip(cos, -1, 1))).max() < 0.01
    assert plan.info["placement"] == "anchored" and plan.info["log"] == "ulog"
    assert plan.info["reference_wgs84"]["datum"] == "AMSL" and plan.info["captures"] == 9
    at = plan_file(PoseFile(str(path), 3, 5.0, log=LogOptions(anchor=(10.0, -20.0, 35.0), at="captures")), caster, 0, 2)
    assert np.allclose(at.times_s, captures[6:9], atol=1e-6)  # sequence 2 of 3 frames: captures 6, 7, 8
    with pytest.raises(
        SynthgenError, match="9 camera captures inside the logged poses; sequence 3 of 3 frames needs 12"
    ):
        plan_file(PoseFile(str(path), 3, 5.0, log=LogOptions(anchor=(10.0, -20.0, 35.0), at="captures")), caster, 0, 3)


def test_a_ulog_gimbal_steers_the_camera_at_the_frame_times_unless_a_mount_is_given(demo, tmp_path):
    mesh, caster = demo
    t = np.arange(0, 20, 0.02)
    # An earth-frame gimbal (device_flags YAW_IN_EARTH_FRAME) holding a nadir view, image top north, at 5 Hz:
    # gimbal x (optical) = down, y (right) = east, z (image down) = south, as NED columns.
    R_ned_from_gimbal = np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])
    t_g = 0.01 + np.arange(99) / 5.0
    gimbal = (t_g, quat_wxyz(np.tile(R_ned_from_gimbal, (len(t_g), 1, 1))), 64)
    path = write_px4_log(tmp_path / "g.ulg", t, AnalyticFlight(up=-1.0), gimbal=gimbal)
    plan = plan_file(PoseFile(str(path), 4, 3.0, log=LogOptions(anchor=(10.0, -20.0, 35.0))), caster, 0, 1)
    # The vehicle turns and wobbles; at every frame the camera's axes in ENU: x east, y south, z down.
    R = np.tile(np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]]), (4, 1, 1))
    cos = (np.einsum("nij,nij->n", plan.poses()[:, :3, :3], R) - 1) / 2
    assert np.degrees(np.arccos(np.clip(cos, -1, 1))).max() < 0.01
    assert plan.info["camera_attitude"] == "gimbal (gimbal_device_attitude_status)"
    assert plan.info["topics"]["camera_attitude"] == "gimbal_device_attitude_status"
    assert plan.info["T_body_from_cam"] is None
    log = LogOptions(anchor=(10.0, -20.0, 35.0), camera_mount=(0.0, -90.0, 0.0))
    mounted = plan_file(PoseFile(str(path), 4, 3.0, log=log), caster, 0, 1)
    assert mounted.info["camera_attitude"] == "--camera-mount (wins over the log's gimbal)"
    assert np.allclose(np.array(mounted.info["T_body_from_cam"])[:3, :3], R_FLU_FROM_NADIR_CAM)


def test_a_flight_log_off_the_mesh_is_refused_with_the_distance(demo, tmp_path):
    mesh, caster = demo
    # As logged, 400 m north of the mesh's centre: 100 m beyond its edge at 300 m (NED x is north).
    path = write_px4_log(tmp_path / "f.ulg", np.arange(0, 10, 0.1), Shifted(up=-1.0, shift=(400.0, 0.0, -40.0)))
    with pytest.raises(SynthgenError, match=r"misses the mesh: 3 of 3 frames are not over it \(up to 1\d\d\.\d m"):
        plan_file(PoseFile(str(path), 3, 5.0), caster, 0, 0)
    with pytest.raises(SynthgenError, match=r"--anchor 400 0 is not over the mesh \(100.0 m from the mesh's extent\)"):
        plan_file(PoseFile(str(path), 3, 5.0, log=LogOptions(anchor=(400.0, 0.0))), caster, 0, 0)
    plan_file(PoseFile(str(path), 3, 5.0, log=LogOptions(anchor=(0.0, 0.0, 30.0))), caster, 0, 0)  # placed: fine


@dataclass(frozen=True)
class Shifted(AnalyticFlight):
    shift: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def position(self, t, nu=0):
        return super().position(t, nu) + (np.array(self.shift) if nu == 0 else 0.0)


def test_log_flags_on_a_tum_file_are_one_line(tmp_path):
    tum = tmp_path / "f.txt"
    tum.write_text("0 0 0 30 0 0 0 1\n1 1 0 30 0 0 0 1\n2 2 0 30 0 0 0 1\n")
    with pytest.raises(SynthgenError, match="--anchor: for flight logs .* is a TUM / CSV pose file"):
        plan_file(PoseFile(str(tum), 2, 1.0, log=LogOptions(anchor=(0.0, 0.0))), None, 0, 0)


def render_args(tmp_path, trajectory, *extra):
    return (
        "render",
        "--mesh",
        str(DEMO_MESH),
        "--out",
        str(tmp_path / "out"),
        "--trajectory",
        str(trajectory),
        "--frames",
        "3",
        "--rate",
        "5",
        "--width",
        "64",
        "--height",
        "48",
        *extra,
    )


def test_dry_run_of_a_bag_prints_the_imu_check(tmp_path):
    t = np.arange(0, 30, 0.02)
    bag = write_ros_bag(tmp_path / "f.bag", "rosbag1", t, imu_times_s=np.arange(0, 30, 0.005))
    png = tmp_path / "plan.png"
    done = cli_in_process(*render_args(tmp_path, bag, "--anchor", "0", "0", "30", "--dry-run", "--png", str(png)))
    assert done.returncode == 0, done.stderr
    assert "IMU check against the logged /imu (body FLU" in done.stderr and "warning" not in done.stderr
    assert png.is_file() and not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    "case, match",
    [
        ("no attitude", "the log has no attitude (vehicle_attitude)"),
        ("backwards", "times run backwards"),
        ("missing topic", "no pose topic '/odom'; pose topics in it: /pose (PoseStamped)"),
        ("off the mesh", "misses the mesh"),
        ("bad mount", "--camera-mount takes 3 numbers"),
    ],
)
def test_bad_flight_logs_are_one_line_and_write_nothing(tmp_path, case, match):
    t = np.arange(0, 10, 0.1)
    extra: tuple[str, ...] = ("--anchor", "0", "0", "30")
    if case == "no attitude":
        log = write_px4_log(tmp_path / "f.ulg", t, attitude=False)
    elif case == "backwards":
        t[50] = 1.0
        log = write_px4_log(tmp_path / "f.ulg", t, attitude_times_s=np.arange(0, 10, 0.1), in_time_order=False)
    elif case == "missing topic":
        log = write_ros_bag(tmp_path / "f.bag", "rosbag1", t)
        extra += ("--topic", "/odom")
    elif case == "off the mesh":
        log = write_ros_bag(tmp_path / "f.bag", "rosbag1", t, Shifted(up=1.0, shift=(1000.0, 0.0, 40.0)))
        extra = ()
    else:
        log = write_px4_log(tmp_path / "f.ulg", t)
        extra += ("--camera-mount", "1", "2")
    done = cli_in_process(*render_args(tmp_path, log, *extra))
    assert done.returncode == 1 and match in done.stderr, done.stderr
    assert len(done.stderr.strip().splitlines()) == 1, done.stderr
    assert not (tmp_path / "out").exists(), "nothing written"


def test_the_render_record_keeps_log_flags_only_when_given(tmp_path):
    base = RenderConfig.of(mesh="m.obj", n=4, out="o", trajectory="random", frames=2, sequences=2)
    assert "anchor" not in base.dataset_settings() and "topic" not in base.dataset_settings()
    stills = RenderConfig.of(mesh="m.obj", n=4, out="o")
    assert not {"anchor", "at", "camera_mount"} & set(stills.dataset_settings())
    with pytest.raises(SynthgenError, match="--anchor: for a flight log given as --trajectory FILE"):
        RenderConfig.of(
            mesh="m.obj", n=4, out="o", trajectory="random", frames=2, sequences=2, anchor=(1.0, 2.0)
        ).validate()
    json.dumps(base.dataset_settings())


def test_a_log_starting_off_the_imu_grid_plans_its_imu(demo, tmp_path):
    """The first frame's IMU window holds only samples inside the trajectory (none before its first pose)."""
    from synthgen.poses.sequence import SequenceSource
    from synthgen.sensors.imu import SimulatedImu

    mesh, _ = demo
    log = write_px4_log(tmp_path / "f.ulg", 0.0123 + np.arange(0, 10, 0.02))
    config = RenderConfig.of(
        mesh=str(DEMO_MESH), n=3, out="o", width=32, height=24, trajectory=str(log), frames=3, rate=2.0, imu=200.0,
        anchor=(0.0, 0.0, 40.0),
    )  # fmt: skip
    source = SequenceSource.for_mesh(config, mesh)
    plan = source.plan(0)
    imu_sensor = source.rig.sensor("imu")
    assert isinstance(imu_sensor, SimulatedImu)
    imu = imu_sensor.sequence_samples(0, plan.trajectory, plan.times_s)
    assert imu is not None and imu[0, 0] == pytest.approx(0.015) and imu[-1, 0] == pytest.approx(1.01)
    assert plan.times_s[0] == pytest.approx(0.0123)


def test_log_flags_from_the_command_line_and_yaml(tmp_path):
    from synthgen.cli import _render_settings, build_parser
    from synthgen.config import load_yaml

    args = build_parser().parse_args(
        ["render", "--anchor", "1", "2", "3", "--camera-mount", "0", "-45", "0", "--at", "captures", "--topic", "/p"]
        + ["--frame", "base_link", "--imu-topic", "/imu", "--altitude-offset", "-1.5"]
    )
    s = _render_settings(args)
    assert s["anchor"] == (1.0, 2.0, 3.0) and s["camera_mount"] == (0.0, -45.0, 0.0) and s["at"] == "captures"
    assert (s["topic"], s["frame"], s["imu_topic"], s["altitude_offset"]) == ("/p", "base_link", "/imu", -1.5)
    yaml = tmp_path / "c.yaml"
    yaml.write_text("anchor: [10, 20]\ncamera-mount: [0, -90, 0]\nat: rate\n")
    assert load_yaml(yaml) == {"anchor": (10, 20), "camera_mount": (0, -90, 0), "at": "rate"}
    for bad, match in [(dict(anchor=(1.0,)), "--anchor takes X Y or X Y H"), (dict(at="sometimes"), "--at must be")]:
        with pytest.raises(SynthgenError, match=match):
            RenderConfig.of(mesh="m", n=2, out="o", trajectory=str(yaml), frames=2, **bad).validate()


def test_a_ulog_over_a_georeferenced_mesh_goes_through_its_crs(tmp_path):
    """Every logged position, as WGS84 (ENU -> ECEF by hand, ECEF -> geodetic by PROJ), through UTM 32N by
    pyproj; the attitude turned by the grid azimuth of true north (minus pyproj's meridian convergence)."""
    import pyproj

    from tests.conftest import grid_terrain
    from tests.log_writers import REF

    truth = AnalyticFlight(up=-1.0)
    path = write_px4_log(tmp_path / "f.ulg", np.arange(0, 10, 0.1), truth)
    to_utm = pyproj.Transformer.from_crs("EPSG:4326", "EPSG:32632", always_xy=True)
    e_ref, n_ref = to_utm.transform(REF[1], REF[0])
    offset = (e_ref - 100.0, n_ref - 50.0, 0.0)  # the log's origin at (100, 50) in the mesh's coordinates
    v, f = grid_terrain(400.0, 21, lambda x, y: 440.0 + 0.0 * x)
    caster = RayCaster(v + [100.0, 50.0, 0.0], f)
    log = LogOptions(crs="EPSG:32632", crs_offset_m=offset)
    plan = plan_file(PoseFile(str(path), 4, 5.0, log=log), caster, 0, 1)
    assert plan.info["placement"] == "georeferenced (EPSG:32632)"
    t = plan.times_s
    enu = (P_ENU_FROM_NED @ truth.position(t).T).T
    la, lo = np.radians(REF[0]), np.radians(REF[1])
    R_ecef_from_enu = np.array(
        [
            [-np.sin(lo), -np.sin(la) * np.cos(lo), np.cos(la) * np.cos(lo)],
            [np.cos(lo), -np.sin(la) * np.sin(lo), np.cos(la) * np.sin(lo)],
            [0.0, np.cos(la), np.sin(la)],
        ]
    )
    ecef0 = np.array(
        pyproj.Transformer.from_crs("EPSG:4979", "EPSG:4978", always_xy=True).transform(*REF[1::-1], REF[2])
    )
    ecef = enu @ R_ecef_from_enu.T + ecef0
    lon, lat, h = pyproj.Transformer.from_crs("EPSG:4978", "EPSG:4979", always_xy=True).transform(*ecef.T)
    e, n = to_utm.transform(lon, lat)
    expected = np.column_stack([e, n, h]) - offset
    T = plan.poses()
    assert np.abs(T[:, :3, 3] - expected).max() < 1e-3
    gamma = -np.radians(pyproj.Proj("EPSG:32632").get_factors(REF[1], REF[0]).meridian_convergence)
    Rz = np.array([[np.cos(gamma), np.sin(gamma), 0.0], [-np.sin(gamma), np.cos(gamma), 0.0], [0.0, 0.0, 1.0]])
    R = Rz @ P_ENU_FROM_NED @ truth.R_world_from_body(t) @ D_FLU_FROM_FRD @ R_FLU_FROM_NADIR_CAM
    cos = (np.einsum("nij,nij->n", T[:, :3, :3], R) - 1) / 2
    assert np.degrees(np.arccos(np.clip(cos, -1, 1))).max() < 0.01
    assert abs(np.degrees(gamma)) > 0.3  # the turn is there to see (0.33 deg at this longitude)
    # A bag has no WGS84 reference: placed as logged over the same mesh, its own coordinates.
    bag = write_ros_bag(
        tmp_path / "f.bag", "rosbag1", np.arange(0, 10, 0.1), Shifted(up=1.0, shift=(100.0, 50.0, 480.0))
    )
    plan = plan_file(PoseFile(str(bag), 4, 5.0, log=log), caster, 0, 0)
    assert plan.info["placement"] == "as logged"


def test_crs_and_altitude_offset_go_with_a_log(tmp_path):
    log = write_px4_log(tmp_path / "f.ulg", np.arange(0, 10, 0.1))
    base = dict(mesh="m", n=2, out="o", trajectory=str(log), frames=2)
    RenderConfig.of(**base, crs="EPSG:32632", crs_offset=(1.0, 2.0), altitude_offset=-3.0).validate()
    with pytest.raises(SynthgenError, match="--altitude-reference is for photo folders"):
        RenderConfig.of(**base, altitude_reference="relative").validate()


def test_render_settings_place_a_log_through_the_crs(tmp_path):
    """--crs and --crs-offset reach the planner; --anchor wins over them."""
    import pyproj

    from synthgen.poses.sequence import SequenceSource
    from tests.conftest import grid_terrain, noise_texture, write_textured_obj
    from tests.log_writers import REF

    e, n = pyproj.Transformer.from_crs("EPSG:4326", "EPSG:32632", always_xy=True).transform(REF[1], REF[0])
    v, f = grid_terrain(400.0, 21, lambda x, y: 440.0 + 0.0 * x)
    mesh_path = write_textured_obj(tmp_path / "site.obj", v, f, noise_texture(32))
    log = write_px4_log(tmp_path / "f.ulg", np.arange(0, 10, 0.1))
    base = dict(mesh=str(mesh_path), n=2, out="o", width=32, height=24, trajectory=str(log), frames=2, rate=5.0)
    geo = RenderConfig.of(**base, crs="EPSG:32632", crs_offset=(e, n))  # the log's origin at the mesh's (0, 0)
    mesh = load_mesh(str(mesh_path), "z")
    plan = SequenceSource.for_mesh(geo, mesh).plan(0)
    assert plan.info["placement"] == "georeferenced (EPSG:32632)"
    assert np.abs(plan.poses()[0, :2, 3] - [0.0, 0.0]).max() < 25  # near the origin: the flight's +-20 m
    anchored = RenderConfig.of(**base, crs="EPSG:32632", crs_offset=(e, n), anchor=(50.0, 50.0, 30.0))
    plan = SequenceSource.for_mesh(anchored, mesh).plan(0)
    assert plan.info["placement"] == "anchored"


# --- replays without --frames: the span, its frames, and frames that see past the mesh ------------------


def replay_config(log, **kw) -> RenderConfig:
    """The settings the CLI makes of ``render --trajectory LOG --anchor 0 0 0 --rate 2`` (no --frames)."""
    from synthgen.config import make_config

    settings = dict(mesh=str(DEMO_MESH), out="o", trajectory=str(log), rate=2.0, anchor=(0.0, 0.0, 0.0))
    return make_config({**settings, "width": 64, "height": 48, **kw})


def test_without_frames_a_px4_log_replays_its_airborne_span(demo, tmp_path):
    """The land detector says airborne from 1.5 s to 5.2 s: floor(3.7 x 2) + 1 = 8 frames at 1.5 + k / 2 s, not
    the ground segment before take-off; the one frame inside the 98 deg swing (4.0 s) sees past the mesh, as
    an independent trimesh cast from the pose computed by hand says, and is kept and counted."""
    from synthgen.config import checked
    from synthgen.poses.planners import AIRBORNE
    from synthgen.poses.sequence import SequenceSource
    from synthgen.poses.source import configured

    mesh, caster = demo
    log = write_takeoff_log(tmp_path / "f.ulg")
    config = replay_config(log)
    assert (
        config.sequence.frames == 0 and config.log.span is None
    )  # nothing asked of the user beyond the log and the rate
    derived = checked(configured(config, mesh))
    assert (derived.sequence.frames, derived.n, derived.sequence.sequences, derived.log.span) == (8, 8, 1, (1.5, 5.2))
    plan = SequenceSource.for_mesh(derived, mesh).plan(0)
    assert np.allclose(plan.times_s, 1.5 + np.arange(8) / 2.0)
    assert plan.info["span"] == {"t_s": [1.5, 5.2], "from": AIRBORNE, "logged_s": [0.0, 6.0], "of": "log"}
    ground = float(caster.surface_height(np.array([[0.0, 0.0]]))[0])
    p, R = expected_cam(TakeOffFlight(), plan.times_s, (0.0, 0.0), ground, 0.0)
    T = plan.poses()
    assert np.abs(T[:, :3, 3] - p).max() < 1e-3
    cos = (np.einsum("nij,nij->n", T[:, :3, :3], R) - 1) / 2
    assert np.degrees(np.arccos(np.clip(cos, -1, 1))).max() < 0.01
    K = intrinsics_of(derived).K
    misses = []
    for Ti_p, Ti_R in zip(p, R):
        Tw = np.eye(4)
        Tw[:3, :3], Tw[:3, 3] = Ti_R, Ti_p
        misses.append(int(np.isnan(reference_depth(DEMO_MESH, K, Tw, 64, 48, step=4)).sum()))
    assert [k for k, m in enumerate(misses) if m] == [5]  # 4.0 s: the swing's peak
    assert plan.info["frames_past_mesh"] == {"count": 1, "frames": [5], "t_s": [4.0]}
    record = derived.dataset_settings()
    assert record["span"] == [1.5, 5.2] and record["frames"] == 8 and "strict" not in record
    # --sequences 2: two equal parts of the same frames; 3: 8 // 3 = 2 frames each, the last 2 left out
    halves = checked(configured(replay_config(log, sequences=2), mesh))
    assert (halves.sequence.frames, halves.n) == (4, 8)
    second = SequenceSource.for_mesh(halves, mesh).plan(1)
    assert np.allclose(second.times_s, 3.5 + np.arange(4) / 2.0)
    thirds = checked(configured(replay_config(log, sequences=3), mesh))
    assert (thirds.sequence.frames, thirds.n) == (2, 6)


def test_a_span_picks_a_window_and_bags_and_pose_files_replay_their_whole_span(demo, tmp_path):
    from synthgen.config import checked
    from synthgen.poses.sequence import SequenceSource
    from synthgen.poses.source import configured

    mesh, _ = demo

    def first_plan(config):
        derived = checked(configured(config, mesh))
        return derived, SequenceSource.for_mesh(derived, mesh).plan(0)

    log = write_takeoff_log(tmp_path / "f.ulg")
    derived, plan = first_plan(replay_config(log, span=(2.0, 4.0)))
    assert derived.sequence.frames == 5 and np.allclose(plan.times_s, [2.0, 2.5, 3.0, 3.5, 4.0])
    assert plan.info["span"]["from"] == "--span" and plan.info["span"]["t_s"] == [2.0, 4.0]
    # --frames with --span: frames from the span's start, which must hold them all
    derived, plan = first_plan(replay_config(log, span=(2.2, 4.0), frames=3))
    assert np.allclose(plan.times_s, [2.2, 2.7, 3.2])
    with pytest.raises(SynthgenError, match=r"the replayed span of .*, 2\.200-4\.000 s \(--span\), holds 4 frames"):
        first_plan(replay_config(log, span=(2.2, 4.0), frames=3, sequences=2))  # sequence 1 would end at 4.7 s
    bag = write_ros_bag(tmp_path / "f.bag", "rosbag1", np.arange(0, 10, 0.1))
    derived, plan = first_plan(replay_config(bag, anchor=(0.0, 0.0, 30.0)))
    assert derived.sequence.frames == 20 and plan.info["span"]["from"] == "the whole log"  # 0..9.9 s: floor(19.8) + 1
    ulog = write_px4_log(tmp_path / "plain.ulg", np.arange(0, 10, 0.1))
    derived, plan = first_plan(replay_config(ulog, anchor=(0.0, 0.0, 30.0)))
    assert plan.info["span"]["from"] == "the whole log: no vehicle_land_detected"
    tum = tmp_path / "f.txt"
    tum.write_text("".join(f"{t} {2 * t} 0 80 1 0 0 0\n" for t in (0.0, 1.0, 2.0, 3.0)))  # nadir (180 deg about x)
    derived, plan = first_plan(replay_config(tum, anchor=None))
    assert derived.sequence.frames == 7 and plan.info["span"]["from"] == "the whole file"
    assert plan.info["span"]["of"] == "pose file" and np.allclose(plan.times_s, np.arange(7) / 2.0)
    # --at captures without --frames: the captures inside the airborne span (1.5..5.2 s), in equal parts
    captures = np.array([0.4, 1.2, 1.7, 2.3, 2.9, 3.6, 4.4, 5.1, 5.6])
    log = write_takeoff_log(tmp_path / "c.ulg", capture_times_s=captures)
    derived, plan = first_plan(replay_config(log, at="captures", sequences=2))
    assert derived.sequence.frames == 3 and np.allclose(plan.times_s, captures[2:5], atol=1e-6)  # 6 inside: 1.7..5.1
    second = SequenceSource.for_mesh(derived, mesh).plan(1)
    assert np.allclose(second.times_s, captures[5:8], atol=1e-6)


def test_a_log_that_took_off_twice_replays_its_longest_flight(demo, tmp_path):
    from synthgen.poses.logs.read import read_flight
    from synthgen.poses.planners import AIRBORNE, replay_span

    landed_s = np.array([0.0, 0.5, 1.2, 1.6, 4.5, 5.0])
    landed = np.array([True, False, True, False, True, False])  # airborne 0.5-1.2, 1.6-4.5, 5.0-(6.0: the end)
    log = write_px4_log(tmp_path / "f.ulg", np.arange(0, 6.0001, 0.02), land_detected=(landed_s, landed))
    from synthgen.poses.logs.flight import airborne_spans

    assert airborne_spans(read_flight(log)) == [(0.5, 1.2), (1.6, 4.5), (5.0, 6.0)]
    span = replay_span(str(log), LogOptions())
    assert (span.t0_s, span.t1_s) == (1.6, 4.5) and span.why == f"{AIRBORNE}, the longest of its 3 flights"
    assert span.frames(2.0) == 6 and span.frames(10.0) == 30  # floor(2.9 x 10 + 1e-9) + 1: 4.5 itself is a step


def render_cli(tmp_path, log, *extra):
    return (
        "render",
        *("--mesh", str(DEMO_MESH), "--out", str(tmp_path / "out"), "--trajectory", str(log)),
        *("--rate", "2", "--width", "64", "--height", "48", "--anchor", "0", "0", "0", *extra),
    )


@pytest.mark.parametrize(
    "extra, match",
    [
        (("--strict",), "pose file {log}: 1 of 8 frames of sequence 0 see past the mesh (the first at t = 4.000 s)"),
        (("--span", "5", "70"), "--span 5 70 is not inside the logged poses: {log}'s poses span 0.000-6.000 s"),
        (("--span", "3", "2"), "--span takes T0 T1, two times of the log's clock in seconds with T0 < T1"),
        (("--span", "2", "2.4", "--sequences", "2"), "holds 1 frames at 2 Hz: too few for 2 sequence(s)"),
        (("--n", "8"), "without --frames a replay renders its span at --rate"),
        (("--frames", "1"), "--frames must be at least 2 frames per sequence, got 1"),
    ],
)
def test_bad_replay_settings_are_one_line_and_write_nothing(tmp_path, extra, match):
    log = write_takeoff_log(tmp_path / "f.ulg")
    done = cli_in_process(*render_cli(tmp_path, log, *extra))
    assert done.returncode == 1 and match.format(log=log) in done.stderr, done.stderr
    assert len(done.stderr.strip().splitlines()) == 1, done.stderr
    assert not (tmp_path / "out").exists(), "nothing written"


@pytest.mark.parametrize(
    "args, match",
    [
        (("--trajectory", "random", "--frames", "3", "--span", "0", "1"), "--span: for a replay (--trajectory FILE)"),
        (("--trajectory", "survey", "--frames", "3", "--strict"), "--strict: for a replay (--trajectory FILE)"),
        (("--trajectory", "random"), "--frames must be at least 2 frames per sequence, got 0"),  # planned: as before
        (("--n", "3", "--strict"), "--strict: for a replay, given as --trajectory FILE"),
    ],
)
def test_replay_flags_elsewhere_are_one_line(tmp_path, args, match):
    done = cli_in_process("render", "--mesh", str(DEMO_MESH), "--out", str(tmp_path / "out"), *args)
    assert done.returncode == 1 and match in done.stderr, done.stderr
    assert not (tmp_path / "out").exists()


def test_a_log_never_airborne_asks_for_a_span(tmp_path):
    log = write_px4_log(
        tmp_path / "f.ulg", np.arange(0, 4, 0.02), land_detected=(np.array([0.0, 2.0]), np.array([True, True]))
    )
    done = cli_in_process(*render_cli(tmp_path, log))
    assert done.returncode == 1 and "never says airborne (landed false)" in done.stderr, done.stderr
    assert "give --span T0 T1, or --frames K" in done.stderr and not (tmp_path / "out").exists()
    done = cli_in_process(*render_cli(tmp_path, log, "--span", "1", "3", "--dry-run", "--png", str(tmp_path / "p.png")))
    assert done.returncode == 0 and "replayed 1.00-3.00 s of the log (--span;" in done.stderr, done.stderr


def test_the_dry_run_of_a_replay_says_its_span_and_the_frames_past_the_mesh(tmp_path):
    log = write_takeoff_log(tmp_path / "f.ulg")
    png = tmp_path / "plan.png"
    done = cli_in_process(*render_cli(tmp_path, log, "--dry-run", "--png", str(png)))
    assert done.returncode == 0, done.stderr
    assert "dry run: 1 sequences x 8 frames" in done.stderr
    assert (
        "replayed 1.50-5.20 s of the log (the airborne span: PX4 vehicle_land_detected; its poses span 0.00-6.00 s) "
        "at 2 Hz, 8 frames" in done.stderr
    )
    assert "1 frame(s) see past the mesh by the pose check" in done.stderr and "every frame does" not in done.stderr
    assert png.is_file() and not (tmp_path / "out").exists()
    # As logged (no --anchor), the log's origin is the mesh's (0, 0, 0): under the demo mesh's surface (29-65 m)
    args = render_cli(tmp_path, log, "--dry-run", "--png", str(png))
    at = args.index("--anchor")
    under = cli_in_process(*args[:at], *args[at + 4 :])
    assert under.returncode == 0 and "8 frame(s) see past the mesh by the pose check" in under.stderr, under.stderr
    assert "every frame does: is the log placed over the mesh as flown? (--anchor X Y [H]" in under.stderr


def test_records_of_replays_keep_their_keys_unless_span_or_strict_are_set(tmp_path):
    """--frames jobs record what they did before --span and --strict existed; the new keys appear when set."""
    log = write_px4_log(tmp_path / "f.ulg", np.arange(0, 10, 0.1))
    base = RenderConfig.of(mesh="m", n=4, out="o", trajectory=str(log), frames=4, anchor=(0.0, 0.0, 30.0))
    assert not {"span", "strict"} & set(base.dataset_settings())
    assert not {"span", "strict"} & set(RenderConfig.of(mesh="m", n=4, out="o").dataset_settings())
    strict = RenderConfig.of(mesh="m", n=4, out="o", trajectory=str(log), frames=4, strict=True, span=(1.0, 5.0))
    assert strict.dataset_settings()["strict"] is True and strict.dataset_settings()["span"] == [1.0, 5.0]
    json.dumps(strict.dataset_settings())
    args = (
        __import__("synthgen.cli", fromlist=["build_parser"])
        .build_parser()
        .parse_args(["render", "--span", "1", "5", "--strict"])
    )
    from synthgen.cli import _render_settings

    assert {k: _render_settings(args)[k] for k in ("span", "strict")} == {"span": (1.0, 5.0), "strict": True}
