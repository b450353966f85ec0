"""IMU synthesis: a strapdown integration written here (RK4, independent of synthgen) reproduces the
trajectory from its noiseless samples; gravity, the lever arm and the sample grid; Kalibr's noise
model (white-noise variance, bias random-walk growth) and one-line errors for a bad noise file."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.interpolate import BPoly
from scipy.spatial.transform import Rotation

from synthgen.camera.trajectory import GimbalAttitude, Trajectory
from synthgen.config import RenderConfig, intrinsics_of
from synthgen.errors import SynthgenError
from synthgen.mesh.raycast import RayCaster
from synthgen.poses.planners import OrbitFlight, RandomFlight, mesh_only, plan_orbit, plan_random
from synthgen.sensors.imu import (
    STANDARD_GRAVITY_MPS2,
    ImuNoise,
    add_imu_noise,
    imu_kinematics,
    imu_rng,
    imu_samples,
    imu_times_s,
    read_imu_noise,
)
from tests.conftest import grid_terrain, wavy

G = STANDARD_GRAVITY_MPS2
RATE_HZ = 200.0
# An IMU 12 cm behind, 3 cm right of and 5 cm above the camera, turned as a body frame (x forward,
# y left, z up) would be against a forward-looking camera, plus a small misalignment.
R_CAM_FROM_IMU = (
    np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
    @ Rotation.from_rotvec([0.01, -0.02, 0.03]).as_matrix()
)
T_CAM_FROM_IMU = np.eye(4)
T_CAM_FROM_IMU[:3, :3], T_CAM_FROM_IMU[:3, 3] = R_CAM_FROM_IMU, [0.03, -0.05, -0.12]

KALIBR_IMU_YAML = """\
#Accelerometers
accelerometer_noise_density: 1.86e-03   #Noise density (continuous-time)
accelerometer_random_walk:   4.33e-04   #Bias random walk

#Gyroscopes
gyroscope_noise_density:     1.87e-04   #Noise density (continuous-time)
gyroscope_random_walk:       2.66e-05   #Bias random walk

rostopic:                    /imu0      #the IMU ROS topic
update_rate:                 200.0      #Hz (for discretization of the values above)
"""


@pytest.fixture(scope="module")
def terrain():
    caster = RayCaster(*grid_terrain(200.0, 41, wavy))
    return caster, mesh_only(caster, intrinsics_of(RenderConfig.of(mesh="-", n=1, out="-")))


# --- an independent strapdown integrator -----------------------------------------------------------


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of (w, x, y, z) quaternions."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ]
    )


def quat_matrix(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def matrix_quat(R: np.ndarray) -> np.ndarray:
    x, y, z, w = Rotation.from_matrix(R).as_quat()
    return np.array([w, x, y, z])


def strapdown(samples: np.ndarray, R0: np.ndarray, v0: np.ndarray, p0: np.ndarray) -> tuple[np.ndarray, ...]:
    """Integrate body rates and specific forces (rows t f w, the first at the initial time) by classic
    RK4 with steps of two sample intervals, the middle sample serving the half step: attitude as a
    quaternion (dq/dt = q (0, w) / 2), velocity dv/dt = R f + g_world, position dp/dt = v.
    Fourth order: at 100 steps per second its error is far below the 1 mm / 0.01 deg asked."""
    g = np.array([0.0, 0.0, -G])

    def deriv(state, row):
        q, v = state[:4], state[4:7]
        dq = 0.5 * quat_mul(q, np.concatenate([[0.0], row[4:7]]))
        return np.concatenate([dq, quat_matrix(q) @ row[1:4] + g, v])

    y = np.concatenate([matrix_quat(R0), v0, p0])
    assert (len(samples) - 1) % 2 == 0
    for k in range(0, len(samples) - 1, 2):
        s0, s1, s2 = samples[k], samples[k + 1], samples[k + 2]
        step = s2[0] - s0[0]
        k1 = deriv(y, s0)
        k2 = deriv(y + step / 2 * k1, s1)
        k3 = deriv(y + step / 2 * k2, s1)
        k4 = deriv(y + step * k3, s2)
        y = y + step / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        y[:4] /= np.linalg.norm(y[:4])
    return quat_matrix(y[:4]), y[4:7], y[7:]


def imu_state(traj: Trajectory, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The IMU's pose and velocity from the camera's: R_world_from_imu, v = v_cam + R (w x r), p = p_cam + R r."""
    T = traj.T_from_cam(t) @ T_CAM_FROM_IMU
    r = T_CAM_FROM_IMU[:3, 3]
    v = traj.velocity(t) + traj.R_from_cam(t) @ np.cross(traj.angular_velocity_cam(t), r)
    return T[:3, :3], v, T[:3, 3]


def strapdown_errors(traj: Trajectory, t0: float, t1: float) -> tuple[float, float]:
    """(position error m, attitude error deg) at t1 of the integration from the true state at t0."""
    samples = imu_samples(traj, t0 - 1 / RATE_HZ, t1, RATE_HZ, T_CAM_FROM_IMU)  # the grid from t0 on
    assert samples[0, 0] == pytest.approx(t0) and samples[-1, 0] == pytest.approx(t1)
    R, v, p = strapdown(samples, *imu_state(traj, t0))
    R_true, _, p_true = imu_state(traj, t1)
    return float(np.linalg.norm(p - p_true)), math.degrees(Rotation.from_matrix(R.T @ R_true).magnitude())


def test_strapdown_reproduces_a_random_flight(terrain):
    """The issue's acceptance figure: 5 s of a random flight from noiseless 200 Hz samples, within 1 mm
    and 0.01 deg at the end (the window crosses the flight's waypoints, where the jerk jumps)."""
    caster, accept = terrain
    for sequence in range(3):
        traj = plan_random(RandomFlight(100, 10.0), caster, 11, sequence, accept).trajectory
        assert traj.t_end_s >= 7.0
        dist = np.linalg.norm(traj.position(7.0) - traj.position(2.0))
        assert dist > 5.0  # it moved
        pos_err, rot_err = strapdown_errors(traj, 2.0, 7.0)
        assert pos_err < 1e-3 and rot_err < 0.01, (sequence, pos_err, rot_err)
        assert pos_err < 1e-5 and rot_err < 1e-5  # with margin: fourth order at 100 steps/s


def test_strapdown_reproduces_an_orbit(terrain):
    caster, accept = terrain
    traj = plan_orbit(OrbitFlight(101, 10.0, radius_m=20.0, speed_mps=6.0), caster, 0, 0, accept).trajectory
    pos_err, rot_err = strapdown_errors(traj, 0.0, 10.0)
    assert pos_err < 1e-5 and rot_err < 1e-5


def test_accelerometer_reads_gravity_at_rest():
    still = BPoly.from_derivatives([0.0, 1.0], [[[1.0, 2.0, 3.0], [0.0] * 3], [[1.0, 2.0, 3.0], [0.0] * 3]])
    angles = BPoly.from_derivatives([0.0, 1.0], [[[0.3, 0.0, 0.0], [0.0] * 3], [[0.3, 0.0, 0.0], [0.0] * 3]])
    traj = Trajectory(0.0, 1.0, still, GimbalAttitude(angles))  # nadir camera: its z points down
    cam = imu_samples(traj, 0.0, 1.0, RATE_HZ, np.eye(4))
    np.testing.assert_allclose(cam[:, 1:4], np.tile([0.0, 0.0, -G], (len(cam), 1)), atol=1e-9)
    np.testing.assert_allclose(cam[:, 4:], 0.0, atol=1e-12)
    T_level = np.eye(4)
    T_level[:3, :3] = traj.R_from_cam(0.0).T  # an IMU whose axes are the world's: z up
    up = imu_samples(traj, 0.0, 1.0, RATE_HZ, T_level)
    np.testing.assert_allclose(up[:, 1:4], np.tile([0.0, 0.0, G], (len(up), 1)), atol=1e-9)


def test_lever_arm_and_gyro_frame_against_finite_differences(terrain):
    caster, accept = terrain
    traj = plan_random(RandomFlight(60, 10.0), caster, 2, 0, accept).trajectory
    t = np.array([0.7, 1.9, 3.3, 4.4])
    h = 1e-4
    p_imu = lambda s: (traj.T_from_cam(s) @ T_CAM_FROM_IMU)[:, :3, 3]  # noqa: E731
    R_wi, a_world, w_imu = imu_kinematics(traj, t, T_CAM_FROM_IMU)
    np.testing.assert_allclose(a_world, (p_imu(t + h) - 2 * p_imu(t) + p_imu(t - h)) / h**2, atol=1e-4)
    R_of = lambda s: traj.R_from_cam(s) @ R_CAM_FROM_IMU  # noqa: E731
    fd = Rotation.from_matrix(np.einsum("nji,njk->nik", R_of(t - h), R_of(t + h))).as_rotvec() / (2 * h)
    np.testing.assert_allclose(w_imu, fd, atol=1e-6)
    np.testing.assert_allclose(R_wi, R_of(t), atol=1e-12)
    rows = imu_samples(traj, 0.0, 1.0, RATE_HZ, T_CAM_FROM_IMU)
    np.testing.assert_allclose(rows[:, 4:], imu_kinematics(traj, rows[:, 0], T_CAM_FROM_IMU)[2])


def test_sample_grid_windows():
    t = imu_times_s(0.0, 0.1, RATE_HZ)
    np.testing.assert_allclose(t, np.arange(1, 21) / RATE_HZ)  # (t0, t1]: 0 left out, 0.1 kept
    frames = np.arange(31) / 30.0  # windows between frames at 30 Hz: every grid sample exactly once
    windows = np.concatenate([imu_times_s(a, b, RATE_HZ) for a, b in zip(frames[:-1], frames[1:], strict=True)])
    np.testing.assert_allclose(windows, np.arange(1, 201) / RATE_HZ)
    assert imu_samples(
        Trajectory(
            0.0, 1.0, BPoly([[[0.0, 0.0, 0.0]]], [0.0, 1.0]), GimbalAttitude(BPoly([[[0.0, 0.0, 0.0]]], [0.0, 1.0]))
        ),
        0.5,
        0.501,
        RATE_HZ,
        np.eye(4),
    ).shape == (0, 7)
    for rate in (0.0, -1.0, math.inf):
        with pytest.raises(SynthgenError, match="positive"):
            imu_times_s(0.0, 1.0, rate)


def test_bad_extrinsics_are_one_line(terrain):
    caster, accept = terrain
    traj = plan_random(RandomFlight(10, 10.0), caster, 0, 0, accept).trajectory
    bad = np.eye(4)
    bad[0, 0] = 2.0
    for T in (bad, np.eye(3)):
        with pytest.raises(SynthgenError, match="T_cam_from_imu") as err:
            imu_samples(traj, 0.0, 0.5, RATE_HZ, T)
        assert "\n" not in str(err.value)


# --- noise ----------------------------------------------------------------------------------------


def test_kalibr_noise_file(tmp_path):
    path = tmp_path / "imu.yaml"
    path.write_text(KALIBR_IMU_YAML)
    noise = read_imu_noise(path)
    assert noise == ImuNoise(1.86e-03, 4.33e-04, 1.87e-04, 2.66e-05, 200.0)
    white, walk = noise.discrete(200.0)
    np.testing.assert_allclose(white, [1.86e-3 * math.sqrt(200)] * 3 + [1.87e-4 * math.sqrt(200)] * 3)
    np.testing.assert_allclose(walk, [4.33e-4 / math.sqrt(200)] * 3 + [2.66e-5 / math.sqrt(200)] * 3)


BAD_NOISE = {
    "not yaml": ("accelerometer_noise_density: [1, 2\n", "not valid YAML"),
    "a list": ("- 1\n- 2\n", "mapping"),
    "missing keys": ("accelerometer_noise_density: 0.1\nupdate_rate: 200\n", "lacks accelerometer_random_walk"),
    "negative": (KALIBR_IMU_YAML.replace("1.87e-04", "-1.87e-04"), "gyroscope_noise_density must be"),
    "a word": (KALIBR_IMU_YAML.replace("4.33e-04", "lots"), "accelerometer_random_walk must be"),
    "zero rate": (KALIBR_IMU_YAML.replace("200.0", "0"), "update_rate must be positive"),
    "nan": (KALIBR_IMU_YAML.replace("2.66e-05", ".nan"), "gyroscope_random_walk must be"),
}


@pytest.mark.parametrize("case", sorted(BAD_NOISE))
def test_garbage_noise_file_is_one_line(tmp_path, case):
    text, match = BAD_NOISE[case]
    path = tmp_path / "imu.yaml"
    path.write_text(text)
    with pytest.raises(SynthgenError, match=match) as err:
        read_imu_noise(path)
    assert "\n" not in str(err.value)


def test_missing_noise_file_is_one_line(tmp_path):
    with pytest.raises(SynthgenError, match="does not exist"):
        read_imu_noise(tmp_path / "nope.yaml")


def test_white_noise_variance():
    noise = ImuNoise(2e-3, 0.0, 2e-4, 0.0, 200.0)
    n = 200_000
    clean = np.zeros((n, 7))
    clean[:, 0] = np.arange(n) / RATE_HZ
    noisy, bias = add_imu_noise(clean, noise, RATE_HZ, imu_rng(0, 0))
    assert not bias.any()
    std = noisy[:, 1:].std(axis=0)
    sigma_d = np.repeat([2e-3, 2e-4], 3) * math.sqrt(RATE_HZ)  # sigma_c / sqrt(dt)
    np.testing.assert_allclose(std, sigma_d, rtol=0.01)  # 200k samples: the std's own spread is 0.16 %
    np.testing.assert_array_equal(noisy[:, 0], clean[:, 0])  # times untouched


def test_bias_random_walk_growth():
    noise = ImuNoise(0.0, 4e-4, 0.0, 3e-5, 200.0)
    runs, n = 2000, 400
    clean = np.zeros((n, 7))
    ends = np.array(
        [add_imu_noise(clean, noise, RATE_HZ, np.random.default_rng([5, r]))[1][[99, 399]] for r in range(runs)]
    )  # (runs, 2, 6): the biases after 100 and 400 samples
    sigma_bd = np.repeat([4e-4, 3e-5], 3) / math.sqrt(RATE_HZ)  # sigma_bc sqrt(dt)
    for i, k in enumerate((100, 400)):  # Var b_k = k sigma_bd^2 = sigma_bc^2 k dt
        np.testing.assert_allclose(ends[:, i].var(axis=0), k * sigma_bd**2, rtol=0.12)  # 2000 runs: 3 % spread
    noisy, bias = add_imu_noise(clean, noise, RATE_HZ, np.random.default_rng(1))
    np.testing.assert_allclose(np.diff(bias, axis=0).std(axis=0), sigma_bd, rtol=0.15)
    np.testing.assert_allclose(noisy[:, 1:], bias)  # no white noise: the measurement is the bias


def test_noise_goes_on_across_windows_and_per_sequence():
    """Window after window (the bias carried on) is the whole sequence at once; sequences differ."""
    noise = ImuNoise(1e-3, 1e-4, 1e-4, 1e-5, 200.0)
    clean = np.zeros((100, 7))
    clean[:, 0] = np.arange(100) / RATE_HZ
    whole, bias = add_imu_noise(clean, noise, RATE_HZ, imu_rng(3, 1))
    rng, parts, last = imu_rng(3, 1), [], None
    for window in (slice(0, 7), slice(7, 50), slice(50, 100)):
        part, b = add_imu_noise(clean[window], noise, RATE_HZ, rng, initial_bias=last)
        parts.append(part)
        last = b[-1]
    np.testing.assert_allclose(np.concatenate(parts), whole, rtol=0, atol=1e-15)  # the same draws; sums
    np.testing.assert_allclose(last, bias[-1], rtol=0, atol=1e-15)  # restarted round differently
    again, _ = add_imu_noise(clean, noise, RATE_HZ, imu_rng(3, 1))
    np.testing.assert_array_equal(again, whole)
    other, _ = add_imu_noise(clean, noise, RATE_HZ, imu_rng(3, 2))
    assert np.abs(other - whole).max() > 0
