"""Frame conventions of flight logs, and every conversion between them as a named function.

- **PX4** (``vehicle_local_position``, ``vehicle_attitude``, ``sensor_combined``): world NED (x north,
  y east, z down), body FRD (x forward, y right, z down); ``vehicle_attitude.q`` = (w, x, y, z) rotates
  FRD body vectors into NED (R_ned_from_frd).
- **ROS** (REP 103): world ENU (x east, y north, z up), body FLU (x forward, y left, z up);
  ``geometry_msgs/Quaternion`` = (x, y, z, w) rotates child (body) vectors into the parent frame.
- **Camera**: OpenCV axes (x right, y down, z forward), as everywhere in synthgen.
- **Gimbal** (PX4 ``gimbal_device_attitude_status``, MAVLink GIMBAL_DEVICE_ATTITUDE_STATUS): ``q`` = (w, x,
  y, z) rotates the gimbal's FRD axes (x along the optical axis, y the image's right, z its down) into NED
  (yaw in the earth frame) or into the vehicle frame: NED turned about down by the vehicle's heading (yaw
  in the vehicle frame); ``device_flags`` says which (``gimbal_yaw_in_earth_frame``).
- **The mesh**: its world frame is taken as ENU (x east, y north, z up), which is what a georeferenced
  (UTM) mesh is up to grid convergence, and what synthgen's Z-up meshes are.

Names say the frames: ``R_enu_from_flu`` takes FLU vectors to ENU; ``T_body_from_cam`` is the camera's
mount, body = FLU, camera = OpenCV.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

from synthgen.errors import SynthgenError
from synthgen.rigid import check_rigid

R_ENU_FROM_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])  # its own inverse
R_NED_FROM_ENU = R_ENU_FROM_NED.T
R_FLU_FROM_FRD = np.diag([1.0, -1.0, -1.0])  # its own inverse
R_FRD_FROM_FLU = R_FLU_FROM_FRD.T
# A camera looking forward with the image top up: camera x (right) = body right, y (down) = body down,
# z (optical axis) = body forward.
R_FRD_FROM_FORWARD_CAM = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
R_FLU_FROM_FORWARD_CAM = R_FLU_FROM_FRD @ R_FRD_FROM_FORWARD_CAM
# The same axes as a gimbal's: OpenCV camera axes in the gimbal's FRD axes (x the optical axis).
R_FRD_FROM_CV = R_FRD_FROM_FORWARD_CAM
DEFAULT_MOUNT_RPY_DEG = (0.0, -90.0, 0.0)  # a nadir camera, the image top towards the nose
# GimbalDeviceAttitudeStatus.device_flags bits (PX4's msg; MAVLink's GIMBAL_DEVICE_FLAGS)
GIMBAL_DEVICE_FLAGS_YAW_LOCK = 16
GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME = 32
GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME = 64

WGS84_A_M = 6378137.0
WGS84_F = 1.0 / 298.257223563


def enu_from_ned(v_ned: np.ndarray) -> np.ndarray:
    """(..., 3) NED vectors or points -> ENU: (n, e, d) -> (e, n, -d)."""
    return np.asarray(v_ned, dtype=np.float64) @ R_ENU_FROM_NED.T


def ned_from_enu(v_enu: np.ndarray) -> np.ndarray:
    """(..., 3) ENU -> NED: (e, n, u) -> (n, e, -u)."""
    return np.asarray(v_enu, dtype=np.float64) @ R_NED_FROM_ENU.T


def flu_from_frd(v_frd: np.ndarray) -> np.ndarray:
    """(..., 3) body vectors FRD -> FLU: (f, r, d) -> (f, -r, -d) (also for angular velocities)."""
    return np.asarray(v_frd, dtype=np.float64) @ R_FLU_FROM_FRD.T


def frd_from_flu(v_flu: np.ndarray) -> np.ndarray:
    """(..., 3) body vectors FLU -> FRD."""
    return np.asarray(v_flu, dtype=np.float64) @ R_FRD_FROM_FLU.T


def R_enu_from_flu_of_ned_frd(R_ned_from_frd: np.ndarray) -> np.ndarray:
    """(N, 3, 3) PX4 attitudes (FRD -> NED) -> the same attitudes as ROS's (FLU -> ENU)."""
    return R_ENU_FROM_NED @ np.asarray(R_ned_from_frd, dtype=np.float64) @ R_FRD_FROM_FLU


def R_ned_from_frd_of_enu_flu(R_enu_from_flu: np.ndarray) -> np.ndarray:
    """The inverse of ``R_enu_from_flu_of_ned_frd``."""
    return R_NED_FROM_ENU @ np.asarray(R_enu_from_flu, dtype=np.float64) @ R_FLU_FROM_FRD


def rotation_of_px4_quaternion(q_wxyz: np.ndarray) -> Rotation:
    """PX4's ``q`` (w, x, y, z; Hamilton, FRD -> NED) as a scipy Rotation (scipy takes x, y, z, w)."""
    q = np.asarray(q_wxyz, dtype=np.float64).reshape(-1, 4)
    return Rotation.from_quat(q[:, [1, 2, 3, 0]])


def px4_quaternion_of_rotation(R: Rotation) -> np.ndarray:
    """The inverse of ``rotation_of_px4_quaternion``: (N, 4) w, x, y, z."""
    return np.asarray(R.as_quat()).reshape(-1, 4)[:, [3, 0, 1, 2]]


def R_body_from_cam_of_mount_rpy(roll_deg: float, pitch_deg: float, yaw_deg: float) -> np.ndarray:
    """A fixed camera mount as a gimbal states it -> R_flu_from_cam (3, 3).

    Starting from a camera looking forward (image top up), rotate it in the body's FRD axes by yaw about
    body down, then pitch about the (yawed) right axis, then roll about the (yawed, pitched) optical axis:
    R_frd_from_cam = Rz(yaw) Ry(pitch) Rx(roll) R_frd_from_forward_cam. So pitch -90 looks straight down
    with the image top towards the nose (the gimbal convention: pitch negative downwards), yaw 90 looks
    right, roll turns the image about the optical axis."""
    R = Rotation.from_euler("ZYX", [yaw_deg, pitch_deg, roll_deg], degrees=True).as_matrix()
    return R_FLU_FROM_FRD @ R @ R_FRD_FROM_FORWARD_CAM


def T_body_from_cam_of(values: tuple[float, ...] | list[float] | None) -> np.ndarray:
    """``--camera-mount``: 16 numbers (T_body_from_cam row-major, body FLU, camera OpenCV), or 3 numbers
    (roll pitch yaw deg, ``R_body_from_cam_of_mount_rpy``), or None (a nadir camera, 0 -90 0)."""
    v = DEFAULT_MOUNT_RPY_DEG if values is None else tuple(float(x) for x in values)
    if not all(math.isfinite(x) for x in v):
        raise SynthgenError(f"--camera-mount: not a finite number in {list(v)}")
    if len(v) == 3:
        T = np.eye(4)
        T[:3, :3] = R_body_from_cam_of_mount_rpy(*v)
        return T
    if len(v) == 16:
        return check_rigid(v, "--camera-mount (T_body_from_cam)")
    raise SynthgenError(
        f"--camera-mount takes 3 numbers (roll pitch yaw, deg) or 16 (T_body_from_cam row-major), got {len(v)}"
    )


def gimbal_yaw_in_earth_frame(device_flags: np.ndarray) -> np.ndarray:
    """(N,) bool: is each gimbal attitude's yaw relative to north (else to the vehicle's heading)?

    MAVLink's rule: YAW_IN_EARTH_FRAME (64) says earth, YAW_IN_VEHICLE_FRAME (32) says vehicle; with
    neither (older gimbals), YAW_LOCK (16) says earth, else vehicle."""
    f = np.asarray(device_flags).astype(np.int64)
    earth = (f & GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME) != 0
    vehicle = (f & GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME) != 0
    locked = (f & GIMBAL_DEVICE_FLAGS_YAW_LOCK) != 0
    return np.where(earth | vehicle, earth, locked)


def heading_rotation(R_ned_from_frd: Rotation) -> Rotation:
    """The vehicle frame of a gimbal's vehicle-frame yaw: NED turned about down by the body's heading
    (the yaw of its Z-Y-X angles, atan2 of the forward axis's east and north components)."""
    m = R_ned_from_frd.as_matrix().reshape(-1, 3, 3)
    return Rotation.from_euler("z", np.arctan2(m[:, 1, 0], m[:, 0, 0])[:, None])


def R_ned_from_gimbal_of_status(q_wxyz: np.ndarray, device_flags: np.ndarray, R_ned_from_frd: Rotation) -> Rotation:
    """Gimbal attitudes (``gimbal_device_attitude_status``: ``q`` w x y z, ``device_flags``) -> gimbal FRD ->
    NED, with the vehicle's attitude at the same instants for those whose yaw is in the vehicle frame
    (MAVLink: q_earth = q_delta_yaw * q_vehicle)."""
    R = rotation_of_px4_quaternion(q_wxyz)
    earth = gimbal_yaw_in_earth_frame(device_flags)
    turned = heading_rotation(R_ned_from_frd) * R
    return Rotation.from_quat(np.where(earth[:, None], R.as_quat(), turned.as_quat()))


def R_body_from_cam_of_gimbal(R_ned_from_gimbal: Rotation, R_ned_from_frd: Rotation) -> np.ndarray:
    """(N, 3, 3) R_frd_from_cam (OpenCV camera) of the gimbal's and the body's attitudes in NED."""
    R = (R_ned_from_frd.inv() * R_ned_from_gimbal).as_matrix().reshape(-1, 3, 3)
    return R @ R_FRD_FROM_CV


def ecef_of_wgs84(lat_deg: np.ndarray | float, lon_deg: np.ndarray | float, h_m: np.ndarray | float) -> np.ndarray:
    """WGS84 geodetic (latitude, longitude, height above the ellipsoid) -> (N, 3) ECEF metres."""
    lat, lon = np.radians(np.asarray(lat_deg, np.float64)), np.radians(np.asarray(lon_deg, np.float64))
    h = np.asarray(h_m, np.float64)
    e2 = WGS84_F * (2 - WGS84_F)
    n = WGS84_A_M / np.sqrt(1 - e2 * np.sin(lat) ** 2)
    return np.stack(
        [(n + h) * np.cos(lat) * np.cos(lon), (n + h) * np.cos(lat) * np.sin(lon), (n * (1 - e2) + h) * np.sin(lat)],
        axis=-1,
    )


def enu_of_wgs84(
    lat_deg: np.ndarray, lon_deg: np.ndarray, h_m: np.ndarray, lat0_deg: float, lon0_deg: float, h0_m: float
) -> np.ndarray:
    """WGS84 points -> (N, 3) ENU metres in the tangent plane at (lat0, lon0, h0) (exact, through ECEF).
    The heights' datum must be one (both ellipsoidal, or both AMSL over a small area)."""
    d = ecef_of_wgs84(lat_deg, lon_deg, h_m) - ecef_of_wgs84(np.array([lat0_deg]), np.array([lon0_deg]), h0_m)
    la, lo = math.radians(lat0_deg), math.radians(lon0_deg)
    R_enu_from_ecef = np.array(
        [
            [-math.sin(lo), math.cos(lo), 0.0],
            [-math.sin(la) * math.cos(lo), -math.sin(la) * math.sin(lo), math.cos(la)],
            [math.cos(la) * math.cos(lo), math.cos(la) * math.sin(lo), math.sin(la)],
        ]
    )
    return d @ R_enu_from_ecef.T


def wgs84_of_ecef(xyz_m: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(N, 3) ECEF metres -> (latitude deg, longitude deg, ellipsoidal height m), by fixed-point iteration
    on the latitude (to far below a millimetre within 10 km of the surface)."""
    xyz = np.atleast_2d(np.asarray(xyz_m, dtype=np.float64))
    x, y, z = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    e2 = WGS84_F * (2 - WGS84_F)
    lon = np.arctan2(y, x)
    p = np.hypot(x, y)
    lat = np.arctan2(z, p * (1 - e2))
    for _ in range(8):
        n = WGS84_A_M / np.sqrt(1 - e2 * np.sin(lat) ** 2)
        h = p / np.cos(lat) - n
        lat = np.arctan2(z, p * (1 - e2 * n / (n + h)))
    n = WGS84_A_M / np.sqrt(1 - e2 * np.sin(lat) ** 2)
    return np.degrees(lat), np.degrees(lon), p / np.cos(lat) - n


def wgs84_of_enu(
    enu_m: np.ndarray, lat0_deg: float, lon0_deg: float, h0_m: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The inverse of ``enu_of_wgs84``: (N, 3) ENU metres in the tangent plane at (lat0, lon0, h0) ->
    (latitude deg, longitude deg, height m), exact through ECEF."""
    la, lo = math.radians(lat0_deg), math.radians(lon0_deg)
    R_enu_from_ecef = np.array(
        [
            [-math.sin(lo), math.cos(lo), 0.0],
            [-math.sin(la) * math.cos(lo), -math.sin(la) * math.sin(lo), math.cos(la)],
            [math.cos(la) * math.cos(lo), math.cos(la) * math.sin(lo), math.sin(la)],
        ]
    )
    origin = ecef_of_wgs84(np.array([lat0_deg]), np.array([lon0_deg]), h0_m)
    return wgs84_of_ecef(np.asarray(enu_m, dtype=np.float64) @ R_enu_from_ecef + origin)
