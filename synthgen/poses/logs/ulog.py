"""PX4 ULog flight logs (``.ulg``), read with ``pyulog`` (the ``logs`` extra).

What is read (multi-instance topics: instance 0), times from each message's ``timestamp`` (microseconds
since boot, as seconds):

- position: ``vehicle_local_position`` (``x y z``, metres NED from the local origin, whose WGS84 position is
  ``ref_lat ref_lon ref_alt``, altitude AMSL) or, without it, ``vehicle_global_position`` (``lat lon alt``,
  AMSL), turned into NED metres from its first fix (which becomes the reference);
- attitude: ``vehicle_attitude.q`` (w x y z, FRD body -> NED), splined (``RotationSpline``) to the
  position's times where the two topics are not logged together;
- the camera's attitude, where a gimbal reports it: ``gimbal_device_attitude_status`` (``q`` w x y z of the
  gimbal's FRD axes, x the optical axis, in NED or, by its ``device_flags``, with its yaw relative to the
  vehicle's heading; ``synthgen.poses.logs.frames.R_ned_from_gimbal_of_status``), turned into NED at its own
  times, splined to the position's times and made relative to the body (``LoggedFlight.R_body_from_cam``);
  the poses are then those inside the gimbal's logged span (``use_gimbal=False``, an explicit
  ``--camera-mount``: the gimbal is only named in ``topics``, and the flight keeps its whole span);
- the camera's instants: ``camera_capture`` (else ``camera_trigger``) timestamps;
- whether the vehicle is on the ground: ``vehicle_land_detected.landed`` (each message's state holding until
  the next), for a replay's airborne span (``synthgen.poses.logs.flight.airborne_spans``);
- IMU: ``sensor_combined``: ``gyro_rad`` at ``timestamp`` and ``accelerometer_m_s2`` at ``timestamp +
  accelerometer_timestamp_relative``, both FRD.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from synthgen.errors import SynthgenError
from synthgen.poses.logs.flight import ImuLog, LoggedFlight, Wgs84Reference, check_times, overlap, resample_rotations
from synthgen.poses.logs.frames import (
    R_body_from_cam_of_gimbal,
    R_ned_from_gimbal_of_status,
    enu_of_wgs84,
    ned_from_enu,
    rotation_of_px4_quaternion,
)

ULOG_MAGIC = b"ULog\x01\x12\x35"  # the first 7 bytes of every ULog file; a version byte and a uint64 follow
TOPICS = (
    "vehicle_local_position",
    "vehicle_global_position",
    "vehicle_attitude",
    "camera_capture",
    "camera_trigger",
    "sensor_combined",
    "gimbal_device_attitude_status",
    "vehicle_land_detected",
)
RELATIVE_TIMESTAMP_INVALID = 2**31 - 1  # PX4's marker for "no accelerometer sample in this message"


def _pyulog() -> Any:
    try:
        import pyulog
    except ImportError:
        raise SynthgenError(
            "reading a PX4 ULog needs pyulog: pip install 'synthgen[logs]' (or pip install pyulog)"
        ) from None
    return pyulog


def _fields(data: dict[str, np.ndarray], name: str, n: int) -> np.ndarray:
    return np.stack([np.asarray(data[f"{name}[{i}]"], dtype=np.float64) for i in range(n)], axis=-1)


def read_ulog(path: str, use_gimbal: bool = True) -> LoggedFlight:
    """A ULog's body motion (NED/FRD), its reference, the camera's instants and the IMU; one SynthgenError
    line for a file that is not a ULog or lacks a position or an attitude. ``use_gimbal``: whether a
    logged gimbal steers the camera (and so limits the flight to its span)."""
    pyulog = _pyulog()
    try:
        log = pyulog.ULog(str(path), list(TOPICS), True)
    except Exception as exc:  # pyulog raises what its parser meets: struct errors, its own ULogException
        raise SynthgenError(f"{path}: not a readable PX4 ULog ({exc.__class__.__name__}: {exc})") from None
    topics: dict[str, dict[str, np.ndarray]] = {}
    for d in sorted(log.data_list, key=lambda d: d.multi_id):
        topics.setdefault(d.name, d.data)
    present = sorted(topics)

    def missing(what: str, names: str) -> SynthgenError:
        return SynthgenError(
            f"{path}: the log has no {what} ({names}); topics read from it: {', '.join(present) or 'none'}"
        )

    reference: Wgs84Reference | None = None
    if "vehicle_local_position" in topics:
        lp = topics["vehicle_local_position"]
        t_pos = check_times(path, "vehicle_local_position", lp["timestamp"] / 1e6)
        p_ned = np.stack([np.asarray(lp[k], np.float64) for k in ("x", "y", "z")], axis=-1)
        valid_ref = "ref_lat" in lp and bool(np.asarray(lp.get("xy_global", [1]))[-1])
        if valid_ref:
            reference = Wgs84Reference(
                float(lp["ref_lat"][-1]), float(lp["ref_lon"][-1]), float(lp["ref_alt"][-1]), "AMSL"
            )
        pos_topic = "vehicle_local_position"
    elif "vehicle_global_position" in topics:
        gp = topics["vehicle_global_position"]
        t_pos = check_times(path, "vehicle_global_position", gp["timestamp"] / 1e6)
        lat, lon, alt = (np.asarray(gp[k], np.float64) for k in ("lat", "lon", "alt"))
        reference = Wgs84Reference(float(lat[0]), float(lon[0]), float(alt[0]), "AMSL")
        p_ned = ned_from_enu(enu_of_wgs84(lat, lon, alt, reference.lat_deg, reference.lon_deg, reference.alt_m))
        pos_topic = "vehicle_global_position"
    else:
        raise missing("position", "vehicle_local_position or vehicle_global_position")
    if "vehicle_attitude" not in topics:
        raise missing("attitude", "vehicle_attitude")
    att = topics["vehicle_attitude"]
    t_att = check_times(path, "vehicle_attitude", att["timestamp"] / 1e6)
    if len(t_pos) < 2 or len(t_att) < 2:
        raise SynthgenError(f"{path}: {len(t_pos)} positions and {len(t_att)} attitudes; a flight needs 2 of each")
    q = _fields(att, "q", 4)
    # Samples logged before the estimator had a solution (NaN positions, a zero quaternion) are left out.
    good_att = np.isfinite(q).all(axis=1) & (np.linalg.norm(q, axis=1) > 0.5)
    good_pos = np.isfinite(p_ned).all(axis=1)
    if good_att.sum() < 2 or good_pos.sum() < 2:
        raise SynthgenError(
            f"{path}: {int(good_pos.sum())} finite positions and {int(good_att.sum())} valid attitudes; a flight "
            "needs 2 of each"
        )
    t_pos, p_ned, t_att = t_pos[good_pos], p_ned[good_pos], t_att[good_att]
    R_att = rotation_of_px4_quaternion(q[good_att])
    lo, hi = overlap(t_pos, t_att)
    gimbal = _gimbal(path, topics, t_att, R_att) if "gimbal_device_attitude_status" in topics else None
    logged_gimbal = gimbal is not None
    if not use_gimbal:  # an explicit mount: the gimbal neither steers the camera nor cuts the flight
        gimbal = None
    if gimbal is not None:
        lo, hi = max(lo, float(gimbal[0][0])), min(hi, float(gimbal[0][-1]))
    keep = (t_pos >= lo) & (t_pos <= hi)
    if keep.sum() < 2:
        raise SynthgenError(
            f"{path}: the position, the attitude{' and the gimbal' if gimbal else ''} are logged at times that "
            "do not overlap"
        )
    t = t_pos[keep]
    R = resample_rotations(t_att, R_att, t)
    R_body_from_cam = None
    if gimbal is not None:
        R_body_from_cam = R_body_from_cam_of_gimbal(resample_rotations(gimbal[0], gimbal[1], t), R)
    captures = None
    for name in ("camera_capture", "camera_trigger"):
        if name in topics:
            captures = check_times(path, name, topics[name]["timestamp"] / 1e6)
            break
    imu = None
    if "sensor_combined" in topics:
        sc = topics["sensor_combined"]
        t_imu = check_times(path, "sensor_combined", sc["timestamp"] / 1e6)
        gyro = _fields(sc, "gyro_rad", 3)
        accel = _fields(sc, "accelerometer_m_s2", 3)
        rel = np.asarray(sc.get("accelerometer_timestamp_relative", np.zeros(len(t_imu))), np.float64)
        ok = rel != RELATIVE_TIMESTAMP_INVALID
        t_acc = t_imu[ok] + rel[ok] / 1e6
        if ok.sum() >= 2 and (rel[ok] != 0).any():
            accel = np.stack([np.interp(t_imu, t_acc, accel[ok, i]) for i in range(3)], axis=-1)
        imu = ImuLog(t_imu, accel, gyro, "sensor_combined")
    landed = None
    if "vehicle_land_detected" in topics and "landed" in topics["vehicle_land_detected"]:
        ld = topics["vehicle_land_detected"]
        t_ld = check_times(path, "vehicle_land_detected", ld["timestamp"] / 1e6)
        landed = (t_ld, np.asarray(ld["landed"]).astype(bool))
    return LoggedFlight(
        "ulog",
        str(path),
        "NED",
        "FRD",
        t,
        p_ned[keep],
        R,
        reference_wgs84=reference,
        imu=imu,
        capture_times_s=captures,
        topics={
            "position": pos_topic,
            "attitude": "vehicle_attitude",
            **({"camera_attitude": "gimbal_device_attitude_status"} if logged_gimbal else {}),
        },
        R_body_from_cam=R_body_from_cam,
        landed=landed,
    )


def _gimbal(
    path: str, topics: dict[str, dict[str, np.ndarray]], t_att: np.ndarray, R_att: Rotation
) -> tuple[np.ndarray, Rotation] | None:
    """The gimbal's attitudes in NED (gimbal FRD -> NED) at its own times inside the vehicle's attitudes;
    None where it holds fewer than 2 valid ones (a gimbal not yet up: the mount is used)."""
    g = topics["gimbal_device_attitude_status"]
    t_g = check_times(path, "gimbal_device_attitude_status", g["timestamp"] / 1e6)
    q = _fields(g, "q", 4)
    flags = np.asarray(g.get("device_flags", np.zeros(len(t_g))))
    good = np.isfinite(q).all(axis=1) & (np.linalg.norm(q, axis=1) > 0.5) & (t_g >= t_att[0]) & (t_g <= t_att[-1])
    if good.sum() < 2:
        return None
    t_g = t_g[good]
    return t_g, R_ned_from_gimbal_of_status(q[good], flags[good], resample_rotations(t_att, R_att, t_g))
