"""``LoggedFlight``: what a flight log says of the vehicle's motion, in the log's own frames.

Positions and orientations are of the vehicle's *body* (PX4: FRD in NED; ROS: FLU in ENU, see
``synthgen.poses.logs.frames``), at the log's own times (seconds, on the log's clock). The camera and the
mesh come in later (``synthgen.poses.logs.place``): a log knows neither.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from synthgen.errors import SynthgenError
from synthgen.poses.logs.frames import R_ENU_FROM_NED, R_FLU_FROM_FRD, R_FRD_FROM_FLU, enu_from_ned, flu_from_frd

WORLD_FRAMES = ("NED", "ENU")
BODY_FRAMES = ("FRD", "FLU")


@dataclass(frozen=True)
class Wgs84Reference:
    """The WGS84 position of the log's local origin (PX4: ``ref_lat``, ``ref_lon``, ``ref_alt`` of
    ``vehicle_local_position``), and the datum of its altitude."""

    lat_deg: float
    lon_deg: float
    alt_m: float
    datum: str  # "AMSL" (PX4's ref_alt and global alt), "WGS84 ellipsoid"


@dataclass(frozen=True)
class ImuLog:
    """The vehicle's measured IMU in its body frame (the flight's ``body_frame``): specific force m/s^2 and
    angular velocity rad/s at ``times_s``."""

    times_s: np.ndarray  # (M,)
    accel_mps2: np.ndarray  # (M, 3)
    gyro_radps: np.ndarray  # (M, 3)
    source: str = ""  # the topic read


@dataclass(frozen=True)
class LoggedFlight:
    """The body's motion as logged: ``position_world_m[i]`` and ``R_world_from_body[i]`` at ``times_s[i]``."""

    source: str  # ulog | rosbag1 | rosbag2 | mcap
    path: str
    world_frame: str  # NED | ENU
    body_frame: str  # FRD | FLU
    times_s: np.ndarray  # (N,) strictly increasing, s
    position_world_m: np.ndarray  # (N, 3)
    R_world_from_body: Rotation  # N rotations, body -> world
    reference_wgs84: Wgs84Reference | None = None  # where the local origin is on the Earth, when logged
    imu: ImuLog | None = None
    capture_times_s: np.ndarray | None = None  # the instants the camera fired (PX4 camera_capture)
    topics: dict[str, str] = field(default_factory=dict)  # what was read, by role
    # The camera's attitude on the body from the log's gimbal (PX4 gimbal_device_attitude_status) at times_s:
    # (N, 3, 3) R_body_from_cam, body in ``body_frame`` axes, OpenCV camera; None: no gimbal logged.
    R_body_from_cam: np.ndarray | None = None
    # Whether the vehicle stood on the ground, as its autopilot said (PX4 vehicle_land_detected.landed):
    # (M,) times and (M,) bools, each holding until the next; None: not logged.
    landed: tuple[np.ndarray, np.ndarray] | None = None

    def __post_init__(self) -> None:
        if self.world_frame not in WORLD_FRAMES or self.body_frame not in BODY_FRAMES:
            raise ValueError(f"unknown frames {self.world_frame}/{self.body_frame}")

    def in_enu_flu(self) -> LoggedFlight:
        """The same flight in ROS's frames (ENU world, FLU body), the mesh's axes; IMU and all."""
        flight = self
        if flight.world_frame == "NED":
            flight = dataclasses.replace(
                flight,
                world_frame="ENU",
                position_world_m=enu_from_ned(flight.position_world_m),
                R_world_from_body=Rotation.from_matrix(R_ENU_FROM_NED) * flight.R_world_from_body,
            )
        if flight.body_frame == "FRD":
            imu = flight.imu
            if imu is not None:
                imu = dataclasses.replace(
                    imu, accel_mps2=flu_from_frd(imu.accel_mps2), gyro_radps=flu_from_frd(imu.gyro_radps)
                )
            flight = dataclasses.replace(
                flight,
                body_frame="FLU",
                R_world_from_body=flight.R_world_from_body * Rotation.from_matrix(R_FRD_FROM_FLU),
                imu=imu,
                R_body_from_cam=None if flight.R_body_from_cam is None else R_FLU_FROM_FRD @ flight.R_body_from_cam,
            )
        return flight

    def T_world_from_body(self) -> np.ndarray:
        """(N, 4, 4) body poses in the world frame."""
        T = np.zeros((len(self.times_s), 4, 4))
        T[:, :3, :3] = self.R_world_from_body.as_matrix().reshape(-1, 3, 3)
        T[:, :3, 3] = self.position_world_m
        T[:, 3, 3] = 1.0
        return T


def check_times(path: str, what: str, times_s: np.ndarray) -> np.ndarray:
    """Times as float64, or one SynthgenError line naming the first that does not increase."""
    t = np.asarray(times_s, dtype=np.float64)
    if not np.isfinite(t).all():
        raise SynthgenError(f"{path}: {what} holds a time that is not a finite number")
    back = np.flatnonzero(~(np.diff(t) > 0))
    if len(back):
        i = int(back[0]) + 1
        raise SynthgenError(
            f"{path}: {what}'s times run backwards: sample {i} at {t[i]:.6f} s, after {t[i - 1]:.6f} s "
            "(a log whose clock jumps; cut it there)"
        )
    return t


def resample_rotations(times_s: np.ndarray, R: Rotation, at_s: np.ndarray) -> Rotation:
    """Rotations logged at ``times_s``, at other times inside them (scipy's ``RotationSpline``, C2)."""
    from scipy.spatial.transform import RotationSpline

    if len(times_s) == len(at_s) and np.array_equal(times_s, at_s):
        return R
    return RotationSpline(times_s, R)(at_s)


def overlap(times_a: np.ndarray, times_b: np.ndarray) -> tuple[float, float]:
    return max(float(times_a[0]), float(times_b[0])), min(float(times_a[-1]), float(times_b[-1]))


def airborne_spans(flight: LoggedFlight) -> list[tuple[float, float]]:
    """The spans of the flight's poses in which its land detector said airborne (``landed`` false), in
    time order: each from the first message saying airborne to the next saying landed (or the last pose),
    cut to the poses' times. [] when the detector never said airborne; the flight's land detector must be
    logged (``flight.landed``)."""
    assert flight.landed is not None
    t, landed = flight.landed
    lo, hi = float(flight.times_s[0]), float(flight.times_s[-1])
    spans: list[tuple[float, float]] = []
    start: float | None = None
    for ti, on_ground in zip(t.tolist(), landed.tolist()):
        if not on_ground and start is None:
            start = ti
        elif on_ground and start is not None:
            spans.append((start, ti))
            start = None
    if start is not None:
        spans.append((start, hi))
    cut = [(max(a, lo), min(b, hi)) for a, b in spans]
    return [(a, b) for a, b in cut if b > a]
