"""IMU samples from a ``Trajectory``'s analytic derivatives, and Kalibr-style sensor noise.

Conventions:

- Rows ``t ax ay az wx wy wz``: time (s), specific force (m/s^2) and angular velocity (rad/s), both
  in the IMU frame. Samples lie on the absolute grid t = k / rate_hz.
- Specific force f = R_imu_from_world (a_imu - g_world), g_world = (0, 0, -g): a level IMU at rest,
  z up, reads +g on z (what accelerometers measure: the reaction to gravity, not gravity).
- ``T_cam_from_imu``: 4x4, takes IMU-frame points to the camera frame (OpenCV axes); its translation
  is the IMU's origin in the camera frame (the lever arm r). The IMU's acceleration is the camera's
  plus the rigid-body terms: a_imu = a_cam + R (alpha x r + omega x (omega x r)), omega and alpha the
  camera's angular velocity and acceleration in camera axes, R = R_world_from_cam.
- Noise (Kalibr's "IMU Noise Model"): continuous-time densities sigma_c (white) and sigma_bc (bias
  random walk) become, at sample interval dt, sigma_d = sigma_c / sqrt(dt) per sample and a bias
  step of sigma_bd = sigma_bc sqrt(dt) per sample; the measurement is truth + bias + white noise.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from synthgen.errors import SynthgenError
from synthgen.rigid import check_rigid
from synthgen.sensors.mount import Mount
from synthgen.settings import Group, flag
from synthgen.yamlfile import read_yaml

if TYPE_CHECKING:
    import argparse

    from synthgen.camera.trajectory import Trajectory
    from synthgen.sensors.context import JobFacts
    from synthgen.sensors.rig import Capture

STANDARD_GRAVITY_MPS2 = 9.80665
GRID_TOL = 1e-9  # in sample periods: a sample this close to a window's end counts as on it
IMU_STREAM = 0x494D55  # "IMU": the noise's key in a sequence's random streams, apart from the planners'


def imu_times_s(t0_s: float, t1_s: float, rate_hz: float) -> np.ndarray:
    """The grid times k / rate_hz in (t0, t1]."""
    if not (math.isfinite(rate_hz) and rate_hz > 0):
        raise SynthgenError(f"the IMU rate must be a positive number of samples per second, got {rate_hz!r}")
    k0 = math.floor(t0_s * rate_hz + GRID_TOL) + 1
    k1 = math.floor(t1_s * rate_hz + GRID_TOL)
    return np.arange(k0, k1 + 1) / float(rate_hz)


def imu_kinematics(
    trajectory: Trajectory, times_s: np.ndarray, T_cam_from_imu: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(R_world_from_imu (N, 3, 3), a_imu_world (N, 3) m/s^2, omega_imu (N, 3) rad/s in IMU axes) at the times,
    from the trajectory's analytic derivatives."""
    from synthgen.camera.trajectory import vector_world_from_cam  # scipy's splines: for a job with an IMU only

    T = check_rigid(T_cam_from_imu, "T_cam_from_imu")
    R_ci, r_cam = T[:3, :3], T[:3, 3]
    R_wc = trajectory.R_from_cam(times_s)
    w_cam = trajectory.angular_velocity_cam(times_s)
    alpha_cam = trajectory.angular_acceleration_cam(times_s)
    r = np.broadcast_to(r_cam, w_cam.shape)
    lever_cam = np.cross(alpha_cam, r) + np.cross(w_cam, np.cross(w_cam, r))
    a_imu_world = trajectory.acceleration(times_s) + vector_world_from_cam(R_wc, lever_cam)
    return R_wc @ R_ci, a_imu_world, w_cam @ R_ci  # (R_ci^T w)^T = w^T R_ci


def specific_force_imu(
    R_world_from_imu: np.ndarray, a_imu_world: np.ndarray, gravity_mps2: float = STANDARD_GRAVITY_MPS2
) -> np.ndarray:
    """f = R_imu_from_world (a - g_world), g_world = (0, 0, -gravity): (N, 3) m/s^2 in IMU axes."""
    from synthgen.camera.trajectory import vector_cam_from_world

    return vector_cam_from_world(R_world_from_imu, a_imu_world + np.array([0.0, 0.0, gravity_mps2]))


def imu_samples(
    trajectory: Trajectory,
    t0_s: float,
    t1_s: float,
    rate_hz: float,
    T_cam_from_imu: np.ndarray,
    gravity_mps2: float = STANDARD_GRAVITY_MPS2,
) -> np.ndarray:
    """Noiseless IMU rows ``t ax ay az wx wy wz`` (M, 7) float64 for the grid samples k / rate_hz in (t0, t1]:
    specific force and angular velocity in the IMU frame (module docstring). Every sample must lie in the
    trajectory's interval (a ValueError otherwise); the window itself may start before it."""
    t = imu_times_s(t0_s, t1_s, rate_hz)
    out = np.empty((len(t), 7))
    out[:, 0] = t
    if len(t) == 0:
        return out
    R_wi, a_world, w_imu = imu_kinematics(trajectory, t, T_cam_from_imu)
    out[:, 1:4] = specific_force_imu(R_wi, a_world, gravity_mps2)
    out[:, 4:7] = w_imu
    return out


# --- noise ----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ImuNoise:
    """Kalibr's imu.yaml: continuous-time noise densities and bias random walks (SI units)."""

    accelerometer_noise_density: float  # m/s^2/sqrt(Hz)
    accelerometer_random_walk: float  # m/s^3/sqrt(Hz)
    gyroscope_noise_density: float  # rad/s/sqrt(Hz)
    gyroscope_random_walk: float  # rad/s^2/sqrt(Hz)
    update_rate_hz: float  # the IMU's rate the densities were identified at

    def discrete(self, rate_hz: float) -> tuple[np.ndarray, np.ndarray]:
        """(white sigma_d, bias step sigma_bd) per sample at ``rate_hz``, each (6,) for ax ay az wx wy wz."""
        dt = 1.0 / rate_hz
        white = np.repeat([self.accelerometer_noise_density, self.gyroscope_noise_density], 3) / math.sqrt(dt)
        walk = np.repeat([self.accelerometer_random_walk, self.gyroscope_random_walk], 3) * math.sqrt(dt)
        return white, walk


KALIBR_KEYS = {
    "accelerometer_noise_density": "accelerometer_noise_density",
    "accelerometer_random_walk": "accelerometer_random_walk",
    "gyroscope_noise_density": "gyroscope_noise_density",
    "gyroscope_random_walk": "gyroscope_random_walk",
    "update_rate": "update_rate_hz",
}


def read_imu_noise(path: str | Path) -> ImuNoise:
    """A Kalibr imu.yaml (other keys, e.g. ``rostopic``, ignored), or one SynthgenError line naming the fault."""
    data = read_yaml(path, "IMU noise file")
    if not isinstance(data, dict):
        raise SynthgenError(
            f"IMU noise file {path} must hold a mapping of Kalibr's imu.yaml keys "
            f"({', '.join(KALIBR_KEYS)}), not {type(data).__name__}"
        )
    missing = [k for k in KALIBR_KEYS if k not in data]
    if missing:
        raise SynthgenError(f"IMU noise file {path} lacks {', '.join(missing)}")
    values: dict[str, float] = {}
    for key, name in KALIBR_KEYS.items():
        v = data[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
            raise SynthgenError(f"IMU noise file {path}: {key} must be a non-negative number, got {v!r}")
        values[name] = float(v)
    if not values["update_rate_hz"] > 0:
        raise SynthgenError(f"IMU noise file {path}: update_rate must be positive, got {data['update_rate']!r}")
    return ImuNoise(**values)


IMU_CONVENTION = {
    "columns": "t ax ay az wx wy wz: s, specific force m/s^2, angular velocity rad/s, in the IMU frame",
    "window": "samples at k / rate in (t of the previous frame, t of this frame]; the first frame: its own instant",
    "gravity_mps2": 9.80665,
    "world_up": "+z",
}


MOUNT = Mount("imu", np.eye(4))  # the default: the IMU at the camera, its axes the camera's


@dataclass(frozen=True)
class ImuSettings:
    rate_hz: float
    T_cam_from_imu: np.ndarray
    noise: ImuNoise | None

    @classmethod
    def of(
        cls, rate_hz: float | None, extrinsics: Sequence[float] | None, noise_file: str | None
    ) -> ImuSettings | None:
        """A job's IMU from its settings (--imu, --imu-extrinsics, --imu-noise), checked; None without --imu."""
        if rate_hz is None:
            return None
        T = MOUNT.T_cam_from_sensor(extrinsics)
        return cls(float(rate_hz), T, read_imu_noise(noise_file) if noise_file else None)

    def record(self) -> dict[str, Any]:
        noise = (
            None
            if self.noise is None
            else {
                k: getattr(self.noise, k)
                for k in (
                    "accelerometer_noise_density",
                    "accelerometer_random_walk",
                    "gyroscope_noise_density",
                    "gyroscope_random_walk",
                )
            }
        )
        return {
            "rate_hz": self.rate_hz,
            "T_cam_from_imu": self.T_cam_from_imu.tolist(),
            "noise": noise,
            **IMU_CONVENTION,
        }


@dataclass(frozen=True)
class ImuConfig(Group):
    """A job's IMU settings (sequences): its rate, T_cam_from_imu and a Kalibr imu.yaml of its noise."""

    KEYS: ClassVar[dict[str, str]] = {"rate_hz": "imu", "extrinsics": "imu_extrinsics", "noise": "imu_noise"}
    SEQUENCES_ONLY: ClassVar[bool] = True  # its flags among the sequences'

    rate_hz: float | None = None  # samples per second (<key>.imu.npy); None: no IMU
    extrinsics: tuple[float, ...] | None = None  # None: identity
    noise: str | None = None  # white noise and bias random walks

    @staticmethod
    def add_arguments(p: argparse._ActionsContainer) -> None:
        p.add_argument("--imu", type=float, metavar="HZ", help="IMU samples per second: <key>.imu.npy (off)")
        p.add_argument(
            "--imu-extrinsics",
            type=float,
            nargs=16,
            metavar="T",
            help="T_cam_from_imu, 16 numbers row-major (default identity)",
        )
        p.add_argument("--imu-noise", metavar="IMU.yaml", help="Kalibr's imu.yaml: white noise and bias random walks")

    def check(self, job: JobFacts) -> None:
        """Only in a sequence; a positive rate; its mount and its noise file, read before the output folder is
        made."""
        given = [flag(self.KEYS[k]) for k in ("rate_hz", "extrinsics", "noise") if getattr(self, k) is not None]
        if not job.sequence:
            if given:
                raise SynthgenError(f"{', '.join(given)} needs a sequence: give --trajectory KIND --frames K")
            return
        if self.rate_hz is not None and not (self.rate_hz > 0 and np.isfinite(self.rate_hz)):
            raise SynthgenError(f"--imu must be a positive rate (samples per second), got {self.rate_hz:g}")
        if self.rate_hz is None and given:
            raise SynthgenError("--imu-extrinsics and --imu-noise need --imu HZ")
        self.settings()

    def settings(self) -> ImuSettings | None:
        """The IMU a sequence job samples (None without --imu), checked."""
        return ImuSettings.of(self.rate_hz, self.extrinsics, self.noise)

    def record(self, settings: dict[str, Any], job: JobFacts) -> None:
        """Its entries of the job's record: a sequence's, even unset (as sequences have always recorded them);
        none in stills and twins."""
        if not job.sequence:
            for key in self.KEYS.values():
                settings.pop(key)

    def sensor(self, seed: int, job: JobFacts) -> SimulatedImu | None:
        settings = self.settings()
        return None if settings is None else SimulatedImu(settings, seed)


def imu_rng(seed: int, sequence: int) -> np.random.Generator:
    """The noise stream of one sequence: its own, apart from the planner's streams of that sequence."""
    return np.random.default_rng([seed, sequence, IMU_STREAM])


def add_imu_noise(
    samples: np.ndarray,
    noise: ImuNoise,
    rate_hz: float,
    rng: np.random.Generator,
    initial_bias: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """(noisy rows (M, 7), biases (M, 6) at each sample) for consecutive samples at ``rate_hz``.

    Bias b_k = b_{k-1} + sigma_bd n_k from ``initial_bias`` (default 0) before the first sample; a
    measurement is truth + b_k + sigma_d w_k, n and w standard normal, drawn sample by sample (n_k then
    w_k). So noising window after window, with the same ``rng`` and each window's last bias as the next
    one's ``initial_bias``, gives what noising the whole sequence at once gives (the same draws)."""
    white, walk = noise.discrete(rate_hz)
    m = len(samples)
    b0 = np.zeros(6) if initial_bias is None else np.asarray(initial_bias, dtype=np.float64)
    draws = rng.standard_normal((m, 12))  # row k: n_k, w_k (the stream in sample order)
    bias = b0 + np.cumsum(draws[:, :6] * walk, axis=0)
    noisy = np.array(samples, dtype=np.float64, copy=True)
    noisy[:, 1:] += bias + draws[:, 6:] * white
    return noisy, bias


RECORDS_KEPT = 4  # sequences' records cached: a worker renders its sequences one after the other


@dataclass(frozen=True)
class SimulatedImu:
    """A sequence job's IMU (``--imu HZ``): each sequence's samples from its trajectory's analytic derivatives,
    noise carried frame to frame (drawn from (seed, sequence) alone), made once per sequence; each frame holds
    those since the frame before (the first frame: one period back, where the trajectory has it)."""

    settings: ImuSettings
    seed: int
    key: ClassVar[str] = "imu"
    flat_meta: ClassVar[bool] = True  # a frame's ``imu_samples`` in its JSON itself, as sequences have had it
    _records: OrderedDict[int, np.ndarray] = field(default_factory=OrderedDict, repr=False, compare=False)

    def record(self) -> dict[str, Any]:
        """The rate, the mount, the noise and the conventions, as the manifest states them."""
        return self.settings.record()

    def sequence_samples(self, sequence: int, trajectory: Trajectory, frame_times_s: np.ndarray) -> np.ndarray:
        """The whole sequence's samples (M x 7: t, specific force, angular rate), made once."""
        if sequence not in self._records:
            rate = self.settings.rate_hz
            t = frame_times_s
            # The first frame's window holds its own instant, where the trajectory has it: a pose file or log
            # whose first pose is off the IMU's grid has no sample before it (the first window is then empty).
            # (A sample on the trajectory's start stays in: imu_times_s counts one within 1e-9 periods of the
            # window's start as on it, so the start is moved 1e-7 periods back; the same samples as before
            # wherever the first frame is at the trajectory's start.)
            start = max(float(t[0]) - 1.0 / rate, trajectory.t_start_s - 1e-7 / rate)
            samples = imu_samples(trajectory, start, float(t[-1]), rate, self.settings.T_cam_from_imu)
            if self.settings.noise is not None:
                samples, _ = add_imu_noise(samples, self.settings.noise, rate, imu_rng(self.seed, sequence))
            self._records[sequence] = samples
            while len(self._records) > RECORDS_KEPT:
                self._records.popitem(last=False)
        return self._records[sequence]

    def members(self, capture: Capture) -> tuple[dict[str, Any], dict[str, Any]]:
        """The frame's samples: those since the frame before."""
        if capture.trajectory is None or capture.frame_times_s is None or capture.sequence is None:
            raise SynthgenError("the IMU samples a sequence's motion: it has no samples for a still")
        samples = self.sequence_samples(capture.sequence, capture.trajectory, capture.frame_times_s)
        k = capture.frame_number or 0
        lo = capture.t_s - 1.0 / self.settings.rate_hz if k == 0 else float(capture.frame_times_s[k - 1])
        window = samples[(samples[:, 0] > lo + 1e-12) & (samples[:, 0] <= capture.t_s + 1e-12)]
        return {"imu.npy": window}, {"imu_samples": len(window)}
