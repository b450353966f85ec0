"""The vehicle's own IMU checks the replay: the IMU synthesised along the interpolated trajectory (the
body's, FLU, ``synthgen.sensors.imu``) against the one it logged, both low-passed to the trajectory's bandwidth.

A trajectory splined through poses at f_pose Hz holds no motion above about f_pose / 2, and its
second derivative (the accelerometer) is only piecewise linear between knots: both signals go through
one zero-phase Butterworth low-pass (4th order, ``sosfiltfilt``) at ``CUTOFF_OF_POSE_RATE`` x f_pose
(at most 0.45 x the IMU's rate), on the IMU's own (median) rate, and the filter's start and end are
cut off. Per axis, with x the synthesised and y the logged signal, their means removed:
correlation = sum(xy) / sqrt(sum(xx) sum(yy)), gain = sum(xy) / sum(xx) (the least-squares scale of
logged on synthesised), and the RMS of y - x before removing the means. An axis along which the
synthesised signal hardly moves (``STILL``) has no correlation or gain (None).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from synthgen.camera.trajectory import Trajectory
from synthgen.poses.logs.flight import LoggedFlight
from synthgen.sensors.imu import imu_kinematics, specific_force_imu

CUTOFF_OF_POSE_RATE = 0.25
STILL = {"gyro": 1e-3, "accel": 1e-2}  # rad/s, m/s^2: the standard deviation below which an axis is still
GYRO_CORRELATION_MIN = 0.9  # below this (or a negative gain) on a moving axis: a warning
UNITS = {"gyro": "rad/s", "accel": "m/s^2"}
AXES = ("x", "y", "z")


def _lowpass(x: np.ndarray, cutoff_hz: float, rate_hz: float) -> np.ndarray:
    from scipy.signal import butter, sosfiltfilt

    sos = butter(4, cutoff_hz, btype="low", fs=rate_hz, output="sos")
    return np.asarray(sosfiltfilt(sos, x, axis=0))


def _axis_stats(syn: np.ndarray, log: np.ndarray, still: float) -> dict[str, float | None]:
    x, y = syn - syn.mean(), log - log.mean()
    rms = float(np.sqrt(np.mean((log - syn) ** 2)))
    if x.std() < still or y.std() == 0:
        return {"correlation": None, "gain": None, "rms_diff": rms}
    sxy = float(x @ y)
    return {"correlation": sxy / float(np.sqrt((x @ x) * (y @ y))), "gain": sxy / float(x @ x), "rms_diff": rms}


def imu_check(flight: LoggedFlight) -> dict[str, Any] | None:
    """The comparison (a JSON-able dict) of a flight's logged IMU with its replay's, or None without an IMU
    (or with too little of it inside the trajectory)."""
    f = flight.in_enu_flu()
    if f.imu is None or len(f.times_s) < 4:
        return None
    pose_rate = 1.0 / float(np.median(np.diff(f.times_s)))
    t_imu = f.imu.times_s
    imu_rate = 1.0 / float(np.median(np.diff(t_imu)))
    cutoff = min(CUTOFF_OF_POSE_RATE * pose_rate, 0.45 * imu_rate)
    edge = max(2.0 / cutoff, 2.0 / pose_rate)  # the filter's start-up and the spline's not-a-knot ends
    lo, hi = max(f.times_s[0], t_imu[0]) + edge, min(f.times_s[-1], t_imu[-1]) - edge
    if hi - lo < 10.0 / cutoff:
        return None
    grid = np.arange(lo - edge / 2, hi + edge / 2, 1.0 / imu_rate)
    grid = grid[(grid >= f.times_s[0]) & (grid <= f.times_s[-1])]
    traj = Trajectory.through_poses(f.times_s, f.T_world_from_body())
    R_wb, a_world, w_body = imu_kinematics(traj, grid, np.eye(4))
    synthesised = {"gyro": w_body, "accel": specific_force_imu(R_wb, a_world)}
    logged_raw = {"gyro": f.imu.gyro_radps, "accel": f.imu.accel_mps2}
    inner = (grid >= lo) & (grid <= hi)
    out: dict[str, Any] = {
        "imu": f.imu.source,
        "frame": "body FLU",
        "cutoff_hz": cutoff,
        "samples": int(inner.sum()),
    }
    for sensor in ("gyro", "accel"):
        logged = np.stack([np.interp(grid, t_imu, logged_raw[sensor][:, i]) for i in range(3)], axis=-1)
        syn = _lowpass(synthesised[sensor], cutoff, imu_rate)[inner]
        log = _lowpass(logged, cutoff, imu_rate)[inner]
        out[sensor] = {a: _axis_stats(syn[:, i], log[:, i], STILL[sensor]) for i, a in enumerate(AXES)}
    out["warning"] = gyro_warning(out)
    return out


def gyro_warning(check: dict[str, Any]) -> str | None:
    """A line when the gyroscope correlates badly or with the wrong sign on an axis that moves."""
    bad = [
        f"{a} {s['correlation']:+.2f}"
        for a, s in check["gyro"].items()
        if s["correlation"] is not None and (s["correlation"] < GYRO_CORRELATION_MIN or s["gain"] < 0)
    ]
    if not bad:
        return None
    return (
        f"the logged gyroscope ({check['imu']}) disagrees with the replayed flight: correlation {', '.join(bad)} "
        "(a frame mistake: check the log's frames, --topic/--frame and the body frame of its IMU)"
    )


def _fmt(v: float | None, spec: str) -> str:
    return "-" if v is None else format(v, spec)


def imu_check_lines(check: dict[str, Any]) -> list[str]:
    """The summary's lines for a check."""
    lines = [
        f"IMU check against the logged {check['imu']} ({check['frame']}, low-passed at {check['cutoff_hz']:.3g} Hz, "
        f"{check['samples']} samples), per axis x y z:"
    ]
    for sensor in ("gyro", "accel"):
        s = check[sensor]
        lines.append(
            f"  {sensor:<5} correlation {' '.join(_fmt(s[a]['correlation'], '.4f') for a in AXES)}; "
            f"gain {' '.join(_fmt(s[a]['gain'], '.4f') for a in AXES)}; "
            f"RMS difference {' '.join(_fmt(s[a]['rms_diff'], '.3g') for a in AXES)} {UNITS[sensor]}"
        )
    if check.get("warning"):
        lines.append(f"warning: {check['warning']}")
    return lines
