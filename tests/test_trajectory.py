"""Trajectories and sequence planners: frames and derivatives by finite differences, the random
flight's envelope and bounds on every frame, C2 continuity, (seed, sequence) determinism, survey and
orbit geometry, pose files (TUM, timed CSV), and one-line errors for bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh
from scipy.interpolate import BPoly
from scipy.spatial.transform import Rotation, RotationSpline

from synthgen.camera.model import rays_through
from synthgen.camera.pose import camera_rotation
from synthgen.camera.trajectory import (
    CirclePath,
    GimbalAttitude,
    MotionLimits,
    SplineAttitude,
    Trajectory,
    angular_acceleration_cam_from_rotation_spline,
    angular_velocity_cam_from_rotation_spline,
    frame_times_s,
    gimbal_R_from_cam,
    local_from_world,
    off_nadir_deg,
    tilt_rate_dps,
    vector_cam_from_world,
    vector_world_from_cam,
    world_from_local,
    yaw_rate_dps,
)
from synthgen.config import RenderConfig, intrinsics_of
from synthgen.errors import SynthgenError
from synthgen.mesh.raycast import RayCaster
from synthgen.poses.planners import (
    OrbitFlight,
    PoseFile,
    RandomFlight,
    SurveyFlight,
    envelope_faults,
    mesh_only,
    plan_file,
    plan_orbit,
    plan_random,
    plan_survey,
    read_timed_poses,
    survey_footprint,
)
from tests.conftest import grid_terrain, wavy

H = 1e-5  # finite-difference step, s
LIMITS = MotionLimits()


@pytest.fixture(scope="module")
def terrain():
    """The wavy 200 m test terrain: its caster, its trimesh (for independent ray casts) and the
    paper camera's mesh-only check."""
    v, f = grid_terrain(200.0, 41, wavy)
    caster = RayCaster(v, f)
    intr = intrinsics_of(RenderConfig.of(mesh="-", n=1, out="-"))
    return caster, trimesh.Trimesh(v, f, process=False), intr, mesh_only(caster, intr)


@pytest.fixture(scope="module")
def flights(terrain):
    """Random flights of 100 frames at 10 Hz in the stills' default envelope (1-51 m, 22.5 deg)."""
    caster, _, _, accept = terrain
    return [plan_random(RandomFlight(100, 10.0), caster, 7, s, accept) for s in range(4)]


def rotvec_between(Ra: np.ndarray, Rb: np.ndarray) -> np.ndarray:
    """(N, 3) rotation vectors of Ra^T Rb: the body-frame rotation from a to b."""
    return Rotation.from_matrix(np.einsum("nji,njk->nik", Ra, Rb)).as_rotvec()


def fd_omega_cam(R_of, t):
    """omega_cam by central differences of a rotation function: log(R(t-h)^T R(t+h)) / 2h."""
    return rotvec_between(R_of(t - H), R_of(t + H)) / (2 * H)


def fd_omega_world(R_of, t):
    """omega_world by central differences: log(R(t+h) R(t-h)^T) / 2h."""
    Rp, Rm = R_of(t + H), R_of(t - H)
    return Rotation.from_matrix(np.einsum("nij,nkj->nik", Rp, Rm)).as_rotvec() / (2 * H)


def check_derivatives(traj: Trajectory, t: np.ndarray, atol_v=1e-5, atol_w=1e-5) -> None:
    """Velocity, acceleration, omega and its derivative against central differences of the one below."""
    np.testing.assert_allclose(traj.velocity(t), (traj.position(t + H) - traj.position(t - H)) / (2 * H), atol=atol_v)
    np.testing.assert_allclose(
        traj.acceleration(t), (traj.velocity(t + H) - traj.velocity(t - H)) / (2 * H), atol=atol_v
    )
    np.testing.assert_allclose(traj.angular_velocity_cam(t), fd_omega_cam(traj.R_from_cam, t), atol=atol_w)
    np.testing.assert_allclose(
        traj.angular_acceleration_cam(t),
        (traj.angular_velocity_cam(t + H) - traj.angular_velocity_cam(t - H)) / (2 * H),
        atol=atol_w,
    )


# --- frames and derivatives -----------------------------------------------------------------------


def test_rotation_spline_rate_is_the_body_frame_rate():
    """scipy's order-1 output is R^T dR/dt (camera frame for R_world_from_cam keys), not dR/dt R^T."""
    rng = np.random.default_rng(0)
    times = np.array([0.0, 0.7, 1.5, 2.0, 3.1])
    spline = RotationSpline(times, Rotation.from_rotvec(rng.normal(size=(5, 3))))
    R_of = lambda t: spline(t).as_matrix()  # noqa: E731
    t = np.array([0.2, 0.7, 1.1, 1.9, 2.8])
    omega = angular_velocity_cam_from_rotation_spline(spline, t)
    np.testing.assert_allclose(omega, fd_omega_cam(R_of, t), atol=1e-7)
    assert np.abs(omega - fd_omega_world(R_of, t)).max() > 0.1  # really another frame than the world's
    off_knots = t[~np.isin(t, times)]  # at a knot the rate's derivative is one-sided (below)
    np.testing.assert_allclose(
        angular_acceleration_cam_from_rotation_spline(spline, off_knots),
        (spline(off_knots + H, 1) - spline(off_knots - H, 1)) / (2 * H),
        atol=1e-6,
    )
    np.testing.assert_allclose(vector_world_from_cam(R_of(t), omega), fd_omega_world(R_of, t), atol=1e-7)


def test_gimbal_attitude_is_the_stills_rotation_with_analytic_rates():
    rng = np.random.default_rng(1)
    angles = BPoly.from_derivatives([0.0, 1.0, 2.5], rng.normal(size=(3, 3, 3)))
    att = GimbalAttitude(angles)
    t = np.array([0.1, 0.5, 1.3, 1.7, 2.4])  # off the knots
    g = angles(t)
    for R, (psi, tx, ty) in zip(att.R_from_cam(t), g, strict=True):
        np.testing.assert_allclose(
            R, camera_rotation(math.degrees(tx), math.degrees(ty), math.degrees(psi)), atol=1e-12
        )
    traj = Trajectory(0.0, 2.5, BPoly.from_derivatives([0.0, 2.5], rng.normal(size=(2, 3, 3))), att)
    check_derivatives(traj, t)


def test_circle_path_derivatives_and_trajectory_shapes():
    traj = Trajectory(
        0.0,
        10.0,
        CirclePath((1.0, 2.0, 30.0), 20.0, 0.3, -0.25),
        GimbalAttitude(BPoly.from_derivatives([0, 10], [[[0, 0.2, 0], [0.1, 0, 0]], [[1, 0.2, 0], [0.1, 0, 0]]])),
    )
    t = np.linspace(0.5, 9.5, 7)
    check_derivatives(traj, t)
    np.testing.assert_allclose(np.linalg.norm(traj.position(t)[:, :2] - [1, 2], axis=1), 20.0)
    assert traj.position(1.0).shape == (3,) and traj.T_from_cam(1.0).shape == (4, 4)
    assert traj.T_from_cam(t).shape == (7, 4, 4) and traj.R_from_cam(t).shape == (7, 3, 3)
    np.testing.assert_allclose(traj.T_from_cam(t)[:, :3, :3], traj.R_from_cam(t))
    with pytest.raises(ValueError):
        traj.position(10.5)


def test_frame_conversions():
    rng = np.random.default_rng(2)
    R = Rotation.random(5, random_state=3).as_matrix()
    v = rng.normal(size=(5, 3))
    np.testing.assert_allclose(vector_world_from_cam(R, v), np.einsum("nij,nj->ni", R, v))
    np.testing.assert_allclose(vector_cam_from_world(R, vector_world_from_cam(R, v)), v, atol=1e-12)
    T = np.tile(np.eye(4), (5, 1, 1))
    T[:, :3, 3] = rng.normal(size=(5, 3)) * 1e5
    offset = np.array([5e5, 4e6, 100.0])
    np.testing.assert_allclose(world_from_local(local_from_world(T, offset), offset), T)
    np.testing.assert_allclose(local_from_world(T, offset)[:, :3, 3], T[:, :3, 3] - offset)
    nadir = camera_rotation(0, 0, 40)
    tilted = camera_rotation(10.0, 20.0, 70.0)
    np.testing.assert_allclose(
        off_nadir_deg(np.stack([nadir, tilted])),
        [0.0, math.degrees(math.acos(math.cos(math.radians(10)) * math.cos(math.radians(20))))],
    )
    np.testing.assert_allclose(yaw_rate_dps(np.array([[0.0, 0.0, 0.1]])), [math.degrees(0.1)])  # CCW about +Z
    np.testing.assert_allclose(tilt_rate_dps(np.array([[0.3, 0.4, 2.0]])), [math.degrees(0.5)])
    heading = np.radians([0.0, 90.0])
    top = -gimbal_R_from_cam(heading, np.zeros(2), np.zeros(2))[:, :, 1]  # the image's top edge direction
    np.testing.assert_allclose(top, [[0, 1, 0], [1, 0, 0]], atol=1e-12)  # compass: +Y, then +X


def test_frame_times():
    np.testing.assert_allclose(frame_times_s(5, 10.0), [0, 0.1, 0.2, 0.3, 0.4])
    assert frame_times_s(100, 30.0)[-1] == pytest.approx(99 / 30)


# --- random flights -------------------------------------------------------------------------------


def independent_height(tm: trimesh.Trimesh, xyz: np.ndarray) -> np.ndarray:
    """Height above the uppermost surface straight below, by trimesh's exact numpy caster."""
    caster = trimesh.ray.ray_triangle.RayMeshIntersector(tm)
    origins = np.column_stack([xyz[:, :2], np.full(len(xyz), tm.bounds[1, 2] + 10.0)])
    loc, idx, _ = caster.intersects_location(origins, np.tile([0.0, 0.0, -1.0], (len(xyz), 1)), multiple_hits=False)
    z = np.full(len(xyz), np.nan)
    z[idx] = loc[:, 2]
    return xyz[:, 2] - z


def test_random_flight_envelope_on_every_frame(terrain, flights):
    caster, tm, intr, _ = terrain
    corners = rays_through(
        intr, np.array([0, intr.width - 1, 0, intr.width - 1]), np.array([0, 0, intr.height - 1, intr.height - 1])
    )
    exact = trimesh.ray.ray_triangle.RayMeshIntersector(tm)
    for plan in flights:
        assert len(plan.times_s) == 100 and plan.times_s[-1] == pytest.approx(9.9)
        T = plan.poses()
        height = independent_height(tm, T[:, :3, 3])
        assert (height >= 1.0 - 1e-4).all() and (height <= 51.0 + 1e-4).all()
        tilt = np.degrees(np.arccos(-T[:, 2, 2]))  # optical axis (camera z) against world down
        assert tilt.max() <= 22.5
        for Ti in T:  # the corners hit the mesh by an independent exact caster too
            dirs = corners @ Ti[:3, :3].T
            assert exact.intersects_any(np.tile(Ti[:3, 3], (4, 1)), dirs / np.linalg.norm(dirs, axis=1)[:, None]).all()
        assert all(f is None for f in envelope_faults(plan.trajectory, plan.times_s, caster, (1.0, 51.0), 22.5))


def test_random_flight_bounds_by_finite_differences(flights):
    """Speed, climb, acceleration and yaw rate at 1 kHz, from differences of the poses alone."""
    dt = 1e-3
    for plan in flights:
        traj = plan.trajectory
        t = np.arange(0.0, traj.t_end_s, dt)
        p = traj.position(t)
        v = np.diff(p, axis=0) / dt
        a = np.diff(v, axis=0) / dt
        assert np.linalg.norm(v, axis=1).max() <= LIMITS.max_speed_mps
        assert np.abs(v[:, 2]).max() <= LIMITS.max_climb_mps
        assert np.linalg.norm(a, axis=1).max() <= LIMITS.max_accel_mps2 * 1.001
        R = traj.R_from_cam(t)
        w_world = Rotation.from_matrix(np.einsum("nij,nkj->nik", R[1:], R[:-1])).as_rotvec() / dt
        assert np.degrees(np.abs(w_world[:, 2])).max() <= LIMITS.max_yaw_rate_dps
        assert np.degrees(np.hypot(w_world[:, 0], w_world[:, 1])).max() <= LIMITS.max_tilt_rate_dps
        assert np.linalg.norm(traj.velocity(t), axis=1).max() > 1.0  # it does fly


def test_random_flight_is_c2_and_its_derivatives_are_analytic(flights):
    for plan in flights:
        traj = plan.trajectory
        knots = np.asarray(traj.path.x)[1:-1]
        assert len(knots) == plan.info["segments"] - 1 >= 3
        eps = 1e-9
        for f, tol in [
            (traj.position, 1e-8),
            (traj.velocity, 1e-7),
            (traj.acceleration, 1e-6),
            (traj.angular_velocity_cam, 1e-7),
            (traj.angular_acceleration_cam, 1e-6),
        ]:
            np.testing.assert_allclose(f(knots - eps), f(knots + eps), atol=tol)
        jumps = np.abs(traj.jerk(knots - eps) - traj.jerk(knots + eps)).max()
        assert jumps > 1e-3  # C2, not smoother: the planner's pieces meet in position, velocity, acceleration
        check_derivatives(traj, np.linspace(0.05, traj.t_end_s - 0.05, 23))


def test_random_flight_is_deterministic_per_sequence(terrain, flights):
    caster, _, _, accept = terrain
    again = plan_random(RandomFlight(100, 10.0), RayCaster(*grid_terrain(200.0, 41, wavy)), 7, 2, accept)
    dense = np.linspace(0.0, 9.9, 301)
    np.testing.assert_array_equal(again.poses(), flights[2].poses())  # alone, after others, another caster
    np.testing.assert_array_equal(again.trajectory.velocity(dense), flights[2].trajectory.velocity(dense))
    assert again.stats == flights[2].stats
    for a, b in [(0, 1), (1, 2), (2, 3)]:
        assert np.abs(flights[a].poses() - flights[b].poses()).max() > 1.0
    other_seed = plan_random(RandomFlight(100, 10.0), caster, 8, 2, accept)
    assert np.abs(other_seed.poses() - flights[2].poses()).max() > 1.0


def test_random_flight_statistics_and_replanning(terrain):
    """A check that turns down every frame over x > -20 m: the flight keeps out of it, and the
    candidates it turned down are counted, by reason."""
    caster, _, _, accept = terrain
    west = lambda T: T[0, 3] < -20.0 and accept(T)  # noqa: E731
    plan = plan_random(RandomFlight(60, 10.0, (5.0, 30.0)), caster, 3, 0, west)
    assert (plan.poses()[:, 0, 3] < -20.0).all()
    s = plan.stats
    assert s.reasons.get("saw past the mesh", 0) > 0 and s.replanned_segments > 0
    accepted = plan.info["segments"] + 1 + s.backtracks  # each backtrack gave up a waypoint it had kept
    assert sum(s.reasons.values()) == s.attempts - accepted
    assert "saw past the mesh" in s.summary()


def test_random_flight_from_render_settings(terrain):
    caster, _, _, accept = terrain
    config = RenderConfig.of(mesh="-", n=1, out="-", altitude=(10.0, 20.0), tilt=5.0, max_attempts=300)
    settings = RandomFlight.from_config(config, 30, 15.0)
    assert (settings.altitude_m, settings.tilt_deg, settings.max_attempts) == ((10.0, 20.0), 5.0, 300)
    plan = plan_random(settings, caster, 0, 5, accept)
    faults = envelope_faults(plan.trajectory, np.linspace(0, plan.times_s[-1], 200), caster, (10.0, 20.0), 5.0)
    assert faults == [None] * 200  # between frames too, here


def test_mesh_too_small_for_the_envelope_is_one_line():
    caster = RayCaster(*grid_terrain(10.0, 5))
    accept = mesh_only(caster, intrinsics_of(RenderConfig.of(mesh="-", n=1, out="-")))
    with pytest.raises(SynthgenError) as err:
        plan_random(RandomFlight(20, 10.0, (51.0, 51.0), max_attempts=200), caster, 0, 0, accept)
    msg = str(err.value)
    assert "\n" not in msg and "200 candidates" in msg and "10.0 x 10.0 m" in msg and "51-51 m" in msg
    assert "saw past the mesh" in msg


def test_height_the_terrain_cannot_allow_is_one_line(terrain):
    caster, _, _, accept = terrain
    with pytest.raises(SynthgenError, match="widen --altitude") as err:
        plan_random(RandomFlight(50, 10.0, (40.0, 40.0), max_attempts=100), caster, 0, 0, accept)
    assert "\n" not in str(err.value)


# --- survey and orbit -----------------------------------------------------------------------------


def test_survey_lawnmower(terrain):
    caster, _, intr, accept = terrain
    fwd, side = 0.8, 0.6
    settings = SurveyFlight(300, 5.0, intr, height_m=25.0, speed_mps=6.0, forward_overlap=fwd, side_overlap=side)
    along, across, reach = survey_footprint(intr, 25.0, 0.0)
    assert along == pytest.approx(25.0 * intr.height / intr.fy, rel=1e-3)
    assert across == pytest.approx(25.0 * intr.width / intr.fx, rel=1e-3)
    assert reach == pytest.approx(math.hypot(along, across) / 2, rel=1e-2)
    plan = plan_survey(settings, caster, 0, 1, accept)
    traj, T = plan.trajectory, plan.poses()
    clearance = T[0, 2, 3] - caster.bounds[1, 2]  # the overlaps hold over the highest surface
    assert clearance == pytest.approx(25.0 - 5.0, abs=0.3)  # the wavy terrain: +-5 m about its median 0
    along, across, _ = survey_footprint(intr, clearance, 0.0)
    assert plan.info["footprint_along_m"] == pytest.approx(along, rel=0.02)
    along, across = plan.info["footprint_along_m"], plan.info["footprint_across_m"]
    assert plan.info["line_spacing_m"] == pytest.approx((1 - side) * across)
    assert plan.info["lines"] >= 3
    np.testing.assert_allclose(T[:, 2, 3], T[0, 2, 3], atol=1e-9)  # constant altitude
    assert off_nadir_deg(T[:, :3, :3]).max() < 1e-6
    step = np.linalg.norm(np.diff(T[:, :3, 3], axis=0), axis=1)
    assert step.max() <= (1 - fwd) * along + 1e-9  # forward overlap between consecutive frames
    dense = np.linspace(0.0, traj.t_end_s, 4000)
    speed = np.linalg.norm(traj.velocity(dense), axis=1)
    assert speed.max() <= LIMITS.max_speed_mps  # a turn may run a little faster than the lines' 6 m/s
    assert np.linalg.norm(traj.acceleration(dense), axis=1).max() <= LIMITS.max_accel_mps2
    assert np.abs(yaw_rate_dps(traj.angular_velocity_world(dense))).max() <= LIMITS.max_yaw_rate_dps
    assert np.abs(yaw_rate_dps(traj.angular_velocity_world(dense))).max() > 10.0  # it does turn
    check_derivatives(traj, np.linspace(0.1, traj.t_end_s - 0.1, 31))
    top = -T[:, :3, 1]  # image top along the flight
    v = traj.velocity(plan.times_s)
    straight = np.linalg.norm(traj.acceleration(plan.times_s), axis=1) < 1e-9
    cos = np.einsum("ni,ni->n", top[straight], v[straight]) / np.linalg.norm(v[straight], axis=1)
    np.testing.assert_allclose(cos, 1.0, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(v[straight], axis=1), 6.0)
    again = plan_survey(settings, caster, 0, 1, accept)
    np.testing.assert_array_equal(again.poses(), T)
    assert np.abs(plan_survey(settings, caster, 0, 2, accept).poses() - T).max() > 1.0


def test_oblique_survey_and_too_long_a_survey(terrain):
    caster, _, intr, accept = terrain
    plan = plan_survey(
        SurveyFlight(50, 2.0, intr, height_m=20.0, tilt_deg=20.0, line_heading_deg=30.0), caster, 0, 0, accept
    )
    np.testing.assert_allclose(off_nadir_deg(plan.poses()[:, :3, :3]), 20.0, atol=1e-9)
    assert plan.info["line_heading_deg"] == 30.0
    with pytest.raises(SynthgenError, match="takes") as err:
        plan_survey(SurveyFlight(100_000, 2.0, intr, height_m=20.0), caster, 0, 0, accept)
    assert "\n" not in str(err.value)


def test_orbit_looks_at_its_centre(terrain):
    caster, _, _, accept = terrain
    plan = plan_orbit(OrbitFlight(120, 10.0, radius_m=25.0, height_m=35.0, speed_mps=4.0), caster, 0, 3, accept)
    traj, T = plan.trajectory, plan.poses()
    centre = np.array(plan.info["centre_m"])
    np.testing.assert_allclose(np.linalg.norm(T[:, :2, 3] - centre[:2], axis=1), 25.0)
    np.testing.assert_allclose(T[:, 2, 3], centre[2] + 35.0)
    to_centre = centre - T[:, :3, 3]
    axis = T[:, :3, 2]
    miss = np.linalg.norm(np.cross(axis, to_centre), axis=1)  # distance from the centre to the optical axis
    assert miss.max() < 1e-9 and (np.einsum("ni,ni->n", axis, to_centre) > 0).all()
    np.testing.assert_allclose(np.linalg.norm(traj.velocity(plan.times_s), axis=1), 4.0)
    np.testing.assert_allclose(np.linalg.norm(traj.acceleration(plan.times_s), axis=1), 4.0**2 / 25.0)
    check_derivatives(traj, np.linspace(0.1, 11.8, 9))
    with pytest.raises(SynthgenError, match="acceleration") as err:
        plan_orbit(OrbitFlight(20, 10.0, radius_m=5.0, speed_mps=5.0), caster, 0, 0)  # 5 m/s^2 round a 5 m circle
    assert "\n" not in str(err.value)


# --- pose files -----------------------------------------------------------------------------------


def smooth_motion(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A known smooth flight: positions (N, 3) and R_world_from_cam (N, 3, 3)."""
    p = np.column_stack([10 * np.sin(0.5 * t), 10 * np.cos(0.3 * t), 30 + 2 * np.sin(0.2 * t)])
    R = gimbal_R_from_cam(0.4 * t, 0.2 * np.sin(t), 0.1 * np.cos(0.7 * t))
    return p, R


def write_tum(path, t, p, R, offset=(0.0, 0.0, 0.0)):
    """The TUM RGB-D benchmark's format: '# ground truth trajectory', then 'timestamp tx ty tz qx qy qz qw'
    per line, the quaternion (scalar last) giving the optical centre's orientation in the world."""
    q = Rotation.from_matrix(R).as_quat()  # x y z w
    lines = ["# ground truth trajectory", "# file: 'synthetic'", "# timestamp tx ty tz qx qy qz qw"]
    lines += [
        " ".join(f"{x:.17g}" for x in [ti, *(pi + np.asarray(offset)), *qi]) for ti, pi, qi in zip(t, p, q, strict=True)
    ]
    path.write_text("\n".join(lines) + "\n")
    return path


def test_tum_file_round_trip_and_interpolation(tmp_path):
    t = 1305031102.175 + np.arange(0.0, 10.0 + 1e-9, 0.05)  # 20 Hz, TUM-like Unix times
    p, R = smooth_motion(t - t[0])
    offset = np.array([500000.0, 4100000.0, 200.0])  # a georeferenced file: world = local + offset
    path = write_tum(tmp_path / "groundtruth.txt", t, p, R, offset)
    plan = plan_file(PoseFile(str(path), 50, 30.0, tuple(offset)), None, 0, 0)
    traj = plan.trajectory
    np.testing.assert_allclose(traj.position(t), p, atol=1e-9)  # at the file's own times
    assert np.abs(rotvec_between(traj.R_from_cam(t), R)).max() < 1e-9
    # between samples: the cubic spline's O(h^4) error, 5/384 h^4 max|p''''| (h = 0.05 s, max|p''''| =
    # 10 * 0.5^4), is 5e-8 m; not-a-knot ends are looser, so 1 s of either end is left out
    inner = np.linspace(t[0] + 1.0, t[-1] - 1.0, 777)
    pe, Re = smooth_motion(inner - t[0])
    bound = 5 / 384 * 0.05**4 * 10 * 0.5**4
    assert np.abs(traj.position(inner) - pe).max() <= 2 * bound
    assert np.abs(rotvec_between(traj.R_from_cam(inner), Re)).max() <= 1e-7  # rad, O(h^4) likewise
    np.testing.assert_allclose(plan.times_s, t[0] + np.arange(50) / 30.0)
    second = plan_file(PoseFile(str(path), 50, 30.0, tuple(offset)), None, 0, 1)
    assert second.times_s[0] == pytest.approx(t[0] + 50 / 30.0)
    with pytest.raises(SynthgenError, match="spans") as err:
        plan_file(PoseFile(str(path), 50, 30.0), None, 0, 6)
    assert "\n" not in str(err.value)


def test_timed_poses_csv(tmp_path):
    t = np.arange(0.0, 3.0, 0.1)
    p, R = smooth_motion(t)
    names = ["image", "t", "width", "height", *(f"T{r}{c}" for r in range(4) for c in range(4))]
    rows = [",".join(names)]
    for i, (ti, pi, Ri) in enumerate(zip(t, p, R, strict=True)):
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = Ri, pi
        cells = [f"frame{i:03d}.png", repr(float(ti)), "640", "480", *(repr(float(x)) for x in T.ravel())]
        rows.append(",".join(cells))
    path = tmp_path / "poses.csv"
    path.write_text("\n".join(rows) + "\n")
    times, T = read_timed_poses(path)
    np.testing.assert_array_equal(times, t)
    np.testing.assert_allclose(T[:, :3, 3], p, atol=1e-12)
    traj = plan_file(PoseFile(str(path), 10, 5.0), None, 0, 0).trajectory
    assert isinstance(traj.attitude, SplineAttitude)
    np.testing.assert_allclose(traj.R_from_cam(t), R, atol=1e-9)
    knots, eps = t[1:-1], 1e-9  # C2: RotationSpline's angular acceleration is continuous up to its solver's
    for f, tol in [
        (traj.velocity, 1e-7),
        (traj.acceleration, 1e-6),
        (traj.angular_velocity_cam, 1e-7),
        (traj.angular_acceleration_cam, 1e-6),
    ]:  # tolerance (10 iterations to 1e-9 of the rates)
        np.testing.assert_allclose(f(knots - eps), f(knots + eps), atol=tol)


BAD_TUM = {
    "not increasing": ("0 0 0 0 0 0 0 1\n1 0 0 0 0 0 0 1\n1 1 0 0 0 0 0 1\n", "does not increase"),
    "going back": ("0 0 0 0 0 0 0 1\n2 0 0 0 0 0 0 1\n1 1 0 0 0 0 0 1\n", "does not increase"),
    "one pose": ("# one\n0 0 0 0 0 0 0 1\n", "at least 2"),
    "nan": ("0 0 0 0 0 0 0 1\n1 nan 0 0 0 0 0 1\n", "finite"),
    "seven columns": ("0 0 0 0 0 0 0 1\n1 0 0 0 0 0 1\n", "8 numbers"),
    "words": ("0 0 0 0 0 0 0 1\n1 a b c d e f g\n", "numbers"),
    "zero quaternion": ("0 0 0 0 0 0 0 1\n1 0 0 0 0 0 0 0\n", "norm"),
}


@pytest.mark.parametrize("case", sorted(BAD_TUM))
def test_bad_pose_files_are_one_line(tmp_path, case):
    text, match = BAD_TUM[case]
    path = tmp_path / "bad.txt"
    path.write_text(text)
    with pytest.raises(SynthgenError, match=match) as err:
        read_timed_poses(path)
    assert "\n" not in str(err.value)


def test_bad_csv_and_missing_file_are_one_line(tmp_path):
    path = tmp_path / "poses.csv"
    path.write_text("image," + ",".join(f"T{r}{c}" for r in range(4) for c in range(4)) + "\na.png" + ",0" * 16 + "\n")
    for p, match in [(path, "lacks t"), (tmp_path / "none.txt", "cannot read")]:
        with pytest.raises(SynthgenError, match=match) as err:
            read_timed_poses(p)
        assert "\n" not in str(err.value)


# --- bad settings ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "frames, rate, match",
    [(10, 0.0, "--rate"), (10, -5.0, "--rate"), (10, math.nan, "--rate"), (1, 10.0, "--frames"), (0, 10.0, "--frames")],
)
def test_bad_timing_is_one_line(terrain, tmp_path, frames, rate, match):
    caster, _, intr, _ = terrain
    path = write_tum(tmp_path / "f.txt", np.arange(3.0), *smooth_motion(np.arange(3.0)))
    for plan, settings in [
        (plan_random, RandomFlight(frames, rate)),
        (plan_survey, SurveyFlight(frames, rate, intr)),
        (plan_orbit, OrbitFlight(frames, rate)),
        (plan_file, PoseFile(str(path), frames, rate)),
    ]:
        with pytest.raises(SynthgenError, match=match) as err:
            plan(settings, caster, 0, 0)
        assert "\n" not in str(err.value)
