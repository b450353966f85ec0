"""Continuous-time camera trajectories: a C2 position curve and a C2 attitude, with analytic derivatives.

Conventions (every function here keeps them):

- Frame: the trajectory's own frame, which is the mesh's recentred *local* frame for every planner
  (Z up, metres; world = local + the mesh's offset). "world" below means that frame.
- Camera: OpenCV axes (x right, y down, z forward). ``R_from_cam`` is R_world_from_cam: it takes
  camera-frame vectors to the world frame. ``T_from_cam`` is the 4x4 T_world_from_cam.
- Time: seconds (``_s``); velocity m/s (``_mps``), acceleration m/s^2, angular rates rad/s unless a
  name says ``_dps`` (degrees per second).
- Angular velocity ``omega_cam``: the camera's rotation rate relative to the world, expressed in the
  camera frame, R^T dR/dt = [omega_cam]x; ``omega_world`` = R omega_cam.

Two attitude models share one interface (``Attitude``):

- ``SplineAttitude``: scipy's ``RotationSpline`` through key rotations (C2 in the rotation vector).
  It is global: moving one key moves every frame a little, which suits poses read from a file.
- ``GimbalAttitude``: heading and two tilts as C2 scalar curves, R = camera_rotation(tilt_x, tilt_y,
  heading) of ``synthgen.camera.pose`` (the random stills' parametrisation). Piecewise-polynomial angles
  are local, so a planner can replan one segment without touching the frames it has checked.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.spatial.transform import Rotation, RotationSpline

from synthgen.camera.model import R_WORLD_FROM_NADIR_CAM
from synthgen.errors import SynthgenError

Accept = Callable[[np.ndarray], bool]  # T_local_from_cam (4x4, OpenCV axes) -> does this frame pass


class Curve(Protocol):
    """A vector function of time and its derivatives: ``curve(t, nu)`` -> (N, d), the nu-th derivative
    at each of the (N,) times. scipy's ``BPoly``, ``PPoly``, ``CubicSpline`` and ``BSpline`` are curves."""

    def __call__(self, x: np.ndarray, nu: int = 0) -> np.ndarray: ...


class Attitude(Protocol):
    """R_world_from_cam(t) and its rates, vectorised over (N,) times."""

    def R_from_cam(self, t: np.ndarray) -> np.ndarray: ...  # (N, 3, 3)

    def angular_velocity_cam(self, t: np.ndarray) -> np.ndarray: ...  # (N, 3) rad/s

    def angular_acceleration_cam(self, t: np.ndarray) -> np.ndarray: ...  # (N, 3) rad/s^2


# --- frame conversions ----------------------------------------------------------------------------


def vector_world_from_cam(R_world_from_cam: np.ndarray, v_cam: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotations and (N, 3) camera-frame vectors -> (N, 3) the same vectors in world axes."""
    return np.einsum("nij,nj->ni", R_world_from_cam, v_cam)


def vector_cam_from_world(R_world_from_cam: np.ndarray, v_world: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotations and (N, 3) world-frame vectors -> (N, 3) the same vectors in camera axes."""
    return np.einsum("nji,nj->ni", R_world_from_cam, v_world)


def pose_matrices(R_world_from_cam: np.ndarray, position_world_m: np.ndarray) -> np.ndarray:
    """(N, 3, 3) and (N, 3) -> (N, 4, 4) T_world_from_cam."""
    T = np.zeros((len(position_world_m), 4, 4))
    T[:, :3, :3] = R_world_from_cam
    T[:, :3, 3] = position_world_m
    T[:, 3, 3] = 1.0
    return T


def local_from_world(T_world_from_cam: np.ndarray, offset_m: np.ndarray) -> np.ndarray:
    """Poses in the mesh's world coordinates -> the local frame (world = local + offset)."""
    T = np.array(T_world_from_cam, dtype=np.float64, copy=True)
    T[..., :3, 3] -= np.asarray(offset_m, dtype=np.float64)
    return T


def world_from_local(T_local_from_cam: np.ndarray, offset_m: np.ndarray) -> np.ndarray:
    """The inverse of ``local_from_world``: what a sample's JSON records."""
    T = np.array(T_local_from_cam, dtype=np.float64, copy=True)
    T[..., :3, 3] += np.asarray(offset_m, dtype=np.float64)
    return T


def angular_velocity_cam_from_rotation_spline(spline: RotationSpline, t_s: np.ndarray) -> np.ndarray:
    """omega_cam of a ``RotationSpline`` of R_world_from_cam keys, rad/s.

    scipy's order-1 output is the *body-frame* rate: the spline is R(t) = R_k exp([v(t)]x) on
    segment k and its rate is J_r(v) dv/dt, the right Jacobian, so R^T dR/dt = [rate]x. With keys
    R_world_from_cam the body frame is the camera's: the output is omega_cam as it stands (pinned on
    the installed scipy by a finite-difference test; world axes would need ``vector_world_from_cam``).
    """
    return np.asarray(spline(t_s, 1), dtype=np.float64).reshape(-1, 3)


def angular_acceleration_cam_from_rotation_spline(spline: RotationSpline, t_s: np.ndarray) -> np.ndarray:
    """d omega_cam / dt of a ``RotationSpline`` (its order-2 output, body frame like order 1), rad/s^2.

    In the body frame d omega_cam/dt = R^T d omega_world/dt: the two agree, there is no omega x omega term."""
    return np.asarray(spline(t_s, 2), dtype=np.float64).reshape(-1, 3)


def off_nadir_deg(R_world_from_cam: np.ndarray) -> np.ndarray:
    """(N, 3, 3) -> (N,) angle between each optical axis (camera +z) and straight down (world -Z)."""
    return np.degrees(np.arccos(np.clip(-R_world_from_cam[:, 2, 2], -1.0, 1.0)))


def yaw_rate_dps(omega_world: np.ndarray) -> np.ndarray:
    """(N, 3) world-axes angular velocity -> (N,) rotation rate about world +Z (counter-clockwise from
    above positive, deg/s): how fast the heading turns."""
    return np.degrees(omega_world[:, 2])


def tilt_rate_dps(omega_world: np.ndarray) -> np.ndarray:
    """(N, 3) world-axes angular velocity -> (N,) magnitude of its horizontal part, deg/s: how fast the
    camera pitches and rolls (what a gimbal's tilt speed bounds)."""
    return np.degrees(np.hypot(omega_world[:, 0], omega_world[:, 1]))


# --- attitude models ------------------------------------------------------------------------------


@dataclass(frozen=True)
class SplineAttitude:
    """scipy's ``RotationSpline`` through R_world_from_cam keys."""

    spline: RotationSpline

    @classmethod
    def through(cls, times_s: np.ndarray, R_world_from_cam: np.ndarray) -> SplineAttitude:
        return cls(RotationSpline(times_s, Rotation.from_matrix(R_world_from_cam)))

    def R_from_cam(self, t: np.ndarray) -> np.ndarray:
        return np.asarray(self.spline(t).as_matrix()).reshape(-1, 3, 3)

    def angular_velocity_cam(self, t: np.ndarray) -> np.ndarray:
        return angular_velocity_cam_from_rotation_spline(self.spline, t)

    def angular_acceleration_cam(self, t: np.ndarray) -> np.ndarray:
        return angular_acceleration_cam_from_rotation_spline(self.spline, t)


def gimbal_R_from_cam(heading_rad: np.ndarray, tilt_x_rad: np.ndarray, tilt_y_rad: np.ndarray) -> np.ndarray:
    """Vectorised ``synthgen.camera.pose.camera_rotation``: R_nadir Rz(heading) Rx(tilt_x) Ry(tilt_y), (N, 3, 3).

    heading: the compass heading of the image's top edge (0: +Y, 90 deg: +X). tilt_x > 0 pitches the
    optical axis towards the image top; off-nadir = acos(cos tilt_x cos tilt_y)."""
    n = len(heading_rad)
    cz, sz = np.cos(heading_rad), np.sin(heading_rad)
    cx, sx = np.cos(tilt_x_rad), np.sin(tilt_x_rad)
    cy, sy = np.cos(tilt_y_rad), np.sin(tilt_y_rad)
    one, zero = np.ones(n), np.zeros(n)
    Rz = np.stack([cz, -sz, zero, sz, cz, zero, zero, zero, one], axis=-1).reshape(n, 3, 3)
    Rx = np.stack([one, zero, zero, zero, cx, -sx, zero, sx, cx], axis=-1).reshape(n, 3, 3)
    Ry = np.stack([cy, zero, sy, zero, one, zero, -sy, zero, cy], axis=-1).reshape(n, 3, 3)
    return R_WORLD_FROM_NADIR_CAM @ Rz @ Rx @ Ry


@dataclass(frozen=True)
class GimbalAttitude:
    """R = R_nadir Rz(heading) Rx(tilt_x) Ry(tilt_y) with ``angles(t, nu)`` -> (N, 3) = (heading, tilt_x,
    tilt_y) in radians and their derivatives: C2 when the angle curve is."""

    angles: Curve

    def R_from_cam(self, t: np.ndarray) -> np.ndarray:
        g = self.angles(t, 0)
        return gimbal_R_from_cam(g[:, 0], g[:, 1], g[:, 2])

    def _rates(self, t: np.ndarray) -> tuple[np.ndarray, ...]:
        g, dg, ddg = self.angles(t, 0), self.angles(t, 1), self.angles(t, 2)
        return g[:, 1], g[:, 2], dg[:, 0], dg[:, 1], dg[:, 2], ddg[:, 0], ddg[:, 1], ddg[:, 2]

    def angular_velocity_cam(self, t: np.ndarray) -> np.ndarray:
        """omega_cam = Ry(b)^T (Rx(a)^T e_z dpsi + e_x da) + e_y db (the body rates of a chain of rotations)."""
        a, b, dpsi, da, db, *_ = self._rates(t)
        w1 = np.stack([da, np.sin(a) * dpsi, np.cos(a) * dpsi], axis=-1)
        cb, sb = np.cos(b), np.sin(b)
        return np.stack([cb * w1[:, 0] - sb * w1[:, 2], w1[:, 1] + db, sb * w1[:, 0] + cb * w1[:, 2]], axis=-1)

    def angular_acceleration_cam(self, t: np.ndarray) -> np.ndarray:
        """The time derivative of ``angular_velocity_cam``, term by term."""
        a, b, dpsi, da, db, ddpsi, dda, ddb = self._rates(t)
        ca, sa, cb, sb = np.cos(a), np.sin(a), np.cos(b), np.sin(b)
        w1 = (da, sa * dpsi, ca * dpsi)
        dw1 = (dda, ca * da * dpsi + sa * ddpsi, -sa * da * dpsi + ca * ddpsi)
        return np.stack(
            [
                -sb * db * w1[0] - cb * db * w1[2] + cb * dw1[0] - sb * dw1[2],
                dw1[1] + ddb,
                cb * db * w1[0] - sb * db * w1[2] + sb * dw1[0] + cb * dw1[2],
            ],
            axis=-1,
        )


@dataclass(frozen=True)
class CirclePath:
    """Constant-speed circle: p(t) = centre + radius (sin phi, cos phi, 0), phi = phase + rate (t - t0)
    (phi: the compass bearing from the centre, clockwise from +Y). A ``Curve`` with every derivative."""

    centre_m: tuple[float, float, float]
    radius_m: float
    phase_rad: float
    rate_radps: float  # > 0 clockwise seen from above
    t0_s: float = 0.0

    def __call__(self, x: np.ndarray, nu: int = 0) -> np.ndarray:
        t = np.asarray(x, dtype=np.float64)
        phi = self.phase_rad + self.rate_radps * (t - self.t0_s) + nu * math.pi / 2  # d/dt sin = rate sin(. + pi/2)
        scale = self.radius_m * self.rate_radps**nu
        out = np.stack([scale * np.sin(phi), scale * np.cos(phi), np.zeros_like(t)], axis=-1)
        if nu == 0:
            out += np.asarray(self.centre_m)
        return out


# --- the trajectory -------------------------------------------------------------------------------


def _as_times(t: Any) -> tuple[np.ndarray, bool]:
    arr = np.asarray(t, dtype=np.float64)
    if arr.ndim > 1:
        raise ValueError(f"times must be a number or a 1-D array, got shape {arr.shape}")
    return np.atleast_1d(arr), arr.ndim == 0


@dataclass(frozen=True)
class Trajectory:
    """A camera's motion over [t_start_s, t_end_s] in the local frame (see the module's conventions).

    Every method takes a time or an (N,) array of times (s) and returns one value or (N, ...) values.
    Times outside the interval (by more than a nanosecond) are a ValueError: a caller's bug.
    """

    t_start_s: float
    t_end_s: float
    path: Curve  # position, m, world axes; path(t, nu) is its nu-th time derivative
    attitude: Attitude

    def __post_init__(self) -> None:
        if not (math.isfinite(self.t_start_s) and math.isfinite(self.t_end_s) and self.t_end_s > self.t_start_s):
            raise ValueError(f"a trajectory needs t_start < t_end, got {self.t_start_s} {self.t_end_s}")

    @classmethod
    def through_poses(cls, times_s: np.ndarray, T_from_cam: np.ndarray) -> Trajectory:
        """Through timestamped 4x4 poses: position by a C2 cubic spline (not-a-knot ends), attitude by
        ``RotationSpline``. Times must increase strictly (the readers check and say so)."""
        times = np.asarray(times_s, dtype=np.float64)
        path = CubicSpline(times, T_from_cam[:, :3, 3], axis=0)
        return cls(float(times[0]), float(times[-1]), path, SplineAttitude.through(times, T_from_cam[:, :3, :3]))

    @property
    def duration_s(self) -> float:
        return self.t_end_s - self.t_start_s

    def _check(self, t: Any) -> tuple[np.ndarray, bool]:
        times, scalar = _as_times(t)
        tol = 1e-9 + 4 * np.finfo(float).eps * max(abs(self.t_start_s), abs(self.t_end_s))
        if len(times) and (
            times.min() < self.t_start_s - tol or times.max() > self.t_end_s + tol or not np.isfinite(times).all()
        ):
            raise ValueError(
                f"times {times.min()}..{times.max()} s leave the trajectory's [{self.t_start_s}, {self.t_end_s}] s"
            )
        return times, scalar

    def _path(self, t: Any, nu: int) -> np.ndarray:
        times, scalar = self._check(t)
        out = np.asarray(self.path(times, nu), dtype=np.float64).reshape(len(times), 3)
        return out[0] if scalar else out

    def position(self, t: Any) -> np.ndarray:
        """Camera centre, m, world (local) frame."""
        return self._path(t, 0)

    def velocity(self, t: Any) -> np.ndarray:
        """d position / dt, m/s, world axes."""
        return self._path(t, 1)

    def acceleration(self, t: Any) -> np.ndarray:
        """d^2 position / dt^2, m/s^2, world axes (no gravity: kinematic acceleration)."""
        return self._path(t, 2)

    def jerk(self, t: Any) -> np.ndarray:
        """d^3 position / dt^3, m/s^3 (piecewise: it jumps at the knots of a C2 curve)."""
        return self._path(t, 3)

    def R_from_cam(self, t: Any) -> np.ndarray:
        """R_world_from_cam, (3, 3) or (N, 3, 3)."""
        times, scalar = self._check(t)
        R = self.attitude.R_from_cam(times)
        return R[0] if scalar else R

    def T_from_cam(self, t: Any) -> np.ndarray:
        """T_world_from_cam, (4, 4) or (N, 4, 4), OpenCV camera axes."""
        times, scalar = self._check(t)
        T = pose_matrices(self.attitude.R_from_cam(times), self._path(times, 0))
        return T[0] if scalar else T

    def angular_velocity_cam(self, t: Any) -> np.ndarray:
        """omega_cam, rad/s, camera axes."""
        times, scalar = self._check(t)
        w = self.attitude.angular_velocity_cam(times)
        return w[0] if scalar else w

    def angular_velocity_world(self, t: Any) -> np.ndarray:
        """omega_world = R omega_cam, rad/s, world axes."""
        times, scalar = self._check(t)
        w = vector_world_from_cam(self.attitude.R_from_cam(times), self.attitude.angular_velocity_cam(times))
        return w[0] if scalar else w

    def angular_acceleration_cam(self, t: Any) -> np.ndarray:
        """d omega_cam / dt, rad/s^2, camera axes (what a lever arm's tangential term needs)."""
        times, scalar = self._check(t)
        a = self.attitude.angular_acceleration_cam(times)
        return a[0] if scalar else a


# --- frames of a sequence -------------------------------------------------------------------------


def check_sequence_timing(frames: int, rate_hz: float) -> None:
    """One-line errors for a sequence that cannot exist."""
    if isinstance(rate_hz, bool) or not (
        isinstance(rate_hz, (int, float, np.number)) and math.isfinite(rate_hz) and rate_hz > 0
    ):
        raise SynthgenError(f"--rate must be a positive number of frames per second, got {rate_hz!r}")
    if isinstance(frames, bool) or not (isinstance(frames, (int, np.integer)) and frames >= 2):
        raise SynthgenError(
            f"--frames must be at least 2 (a sequence's motion runs from one frame to the next), got {frames!r}"
        )


def frame_times_s(frames: int, rate_hz: float, t0_s: float = 0.0) -> np.ndarray:
    """t0 + k / rate for k = 0 .. frames - 1: a sequence of ``frames`` lasts (frames - 1) / rate seconds."""
    check_sequence_timing(frames, rate_hz)
    return t0_s + np.arange(frames) / float(rate_hz)


# --- what a multirotor can fly --------------------------------------------------------------------


@dataclass(frozen=True)
class MotionLimits:
    """Bounds a small multirotor (and its gimbal) meets; defaults from the DJI Mini 2's published Normal
    mode: 10 m/s horizontal, 3 m/s ascent and descent, 60 deg/s yaw; 3 m/s^2 is below the ~4.6 m/s^2
    a 25 deg body tilt gives (g tan 25), and 30 deg/s well below its gimbal's 100 deg/s."""

    max_speed_mps: float = 10.0
    max_climb_mps: float = 3.0  # |vertical speed|
    max_accel_mps2: float = 3.0  # |kinematic acceleration|, 3-D
    max_yaw_rate_dps: float = 60.0  # |rotation rate about the vertical|
    max_tilt_rate_dps: float = 30.0  # |horizontal part of the rotation rate|: pitching and rolling

    def validate(self) -> None:
        for name in ("max_speed_mps", "max_climb_mps", "max_accel_mps2", "max_yaw_rate_dps", "max_tilt_rate_dps"):
            value = getattr(self, name)
            if isinstance(value, bool) or not (
                isinstance(value, (int, float, np.number)) and math.isfinite(value) and value > 0
            ):
                raise SynthgenError(f"{name} must be a positive number, got {value!r}")


LIMIT_NAMES = ("speed", "climb", "acceleration", "yaw rate", "tilt rate")
LIMIT_SLACK = 1e-9  # relative: a bound met to rounding counts as met


def motion_extremes(trajectory: Trajectory, times_s: np.ndarray) -> dict[str, float]:
    """The largest speed (m/s), climb (m/s), acceleration (m/s^2), yaw rate and tilt rate (deg/s) at the times."""
    v = trajectory.velocity(times_s)
    a = trajectory.acceleration(times_s)
    w = trajectory.angular_velocity_world(times_s)
    return {
        "speed": float(np.linalg.norm(v, axis=1).max()),
        "climb": float(np.abs(v[:, 2]).max()),
        "acceleration": float(np.linalg.norm(a, axis=1).max()),
        "yaw rate": float(np.abs(yaw_rate_dps(w)).max()),
        "tilt rate": float(tilt_rate_dps(w).max()),
    }


def limit_bounds(limits: MotionLimits) -> dict[str, float]:
    return {
        "speed": limits.max_speed_mps,
        "climb": limits.max_climb_mps,
        "acceleration": limits.max_accel_mps2,
        "yaw rate": limits.max_yaw_rate_dps,
        "tilt rate": limits.max_tilt_rate_dps,
    }


def limit_violations(
    trajectory: Trajectory, times_s: np.ndarray, limits: MotionLimits
) -> dict[str, tuple[float, float]]:
    """{bound's name: (worst value, bound)} for each bound the trajectory breaks at the times."""
    worst = motion_extremes(trajectory, times_s)
    bounds = limit_bounds(limits)
    return {k: (worst[k], bounds[k]) for k in LIMIT_NAMES if worst[k] > bounds[k] * (1 + LIMIT_SLACK)}


def dense_times_s(t0_s: float, t1_s: float, per_second: float = 50.0, at_least: int = 16) -> np.ndarray:
    """Evenly spaced times over [t0, t1], both ends included: where the dynamic bounds are checked."""
    n = max(at_least, int(math.ceil((t1_s - t0_s) * per_second)) + 1)
    return np.linspace(t0_s, t1_s, n)
