"""A flight log as a pose file: its camera poses on the mesh, the instants to render, its IMU check."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from synthgen.errors import SynthgenError
from synthgen.poses.logs.flight import LoggedFlight
from synthgen.poses.logs.frames import T_body_from_cam_of
from synthgen.poses.logs.imu_check import imu_check
from synthgen.poses.logs.place import Georeference, Placement, SurfaceHeight, place_flight
from synthgen.poses.logs.read import log_kind, read_flight

AT = ("rate", "captures")


@dataclass(frozen=True)
class LogOptions:
    """How to read a log and put it on the mesh (the render flags of the same names)."""

    topic: str | None = None
    frame: str | None = None
    imu_topic: str | None = None
    anchor: tuple[float, ...] | None = None
    camera_mount: tuple[float, ...] | None = None  # 3 (roll pitch yaw deg) or 16 (T_body_from_cam)
    at: str | None = None  # None / "rate": resample at --rate; "captures": the camera's own instants
    altitude_offset_m: float = 0.0
    origin_world_m: tuple[float, float, float] | None = None  # georeferenced placement (see place.py)
    crs: str | None = None  # the mesh's CRS: a log with a WGS84 reference is placed through it (no --anchor)
    crs_offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)  # the origin the mesh's coordinates are relative to

    def given(self) -> list[str]:
        """The flags set, for a pose file that is not a log."""
        names = {
            "topic": "--topic",
            "frame": "--frame",
            "imu_topic": "--imu-topic",
            "anchor": "--anchor",
            "camera_mount": "--camera-mount",
        }
        out = [flag for k, flag in names.items() if getattr(self, k) is not None]
        if self.at == "captures":
            out.append("--at captures")
        if self.altitude_offset_m:
            out.append("--altitude-offset")
        return out


@dataclass(frozen=True)
class Replay:
    flight: LoggedFlight
    times_s: np.ndarray  # the log's pose times
    T_world_from_cam: np.ndarray  # (N, 4, 4) at those times, the mesh's world coordinates
    info: dict[str, Any]  # what the plan records: the log, its topics, the placement, the IMU check


_CHECKS: dict[tuple[Any, ...], dict[str, Any] | None] = {}


def _imu_check_of(path: str, options: LogOptions, flight: LoggedFlight) -> dict[str, Any] | None:
    stat = Path(path).stat()
    key = (path, stat.st_mtime_ns, stat.st_size, options.topic, options.frame, options.imu_topic)
    if key not in _CHECKS:
        if len(_CHECKS) > 4:
            _CHECKS.clear()
        _CHECKS[key] = imu_check(flight)
    return _CHECKS[key]


def is_log(path: str) -> bool:
    return log_kind(path) is not None


def replay(path: str, options: LogOptions, surface: SurfaceHeight, bounds_world: np.ndarray) -> Replay:
    """The log at ``path`` as camera poses over the mesh (``surface``: world xy -> world z, NaN off it)."""
    if options.at not in (None, *AT):
        raise SynthgenError(f"--at must be one of {', '.join(AT)}, got {options.at!r}")
    flight = read_flight(path, options.topic, options.frame, options.imu_topic, options.camera_mount is None)
    mount, camera = camera_on_body(flight, options.camera_mount)
    georeference = None
    if options.crs is not None and options.anchor is None and flight.reference_wgs84 is not None:
        georeference = _georeference(flight, options.crs, options.crs_offset_m)
    placement = Placement(options.anchor, float(options.altitude_offset_m), options.origin_world_m, georeference)
    T = place_flight(flight, mount, placement, surface, bounds_world)
    ref = flight.reference_wgs84
    info: dict[str, Any] = {
        "log": flight.source,
        "topics": dict(flight.topics),
        "frames": f"{flight.world_frame}/{flight.body_frame}",
        "placement": placement.record(),
        "camera_attitude": camera,
        "T_body_from_cam": mount.tolist() if mount.ndim == 2 else None,
        "reference_wgs84": None if ref is None else dataclasses.asdict(ref),
        "captures": None if flight.capture_times_s is None else len(flight.capture_times_s),
        **({"true_north_grid_azimuth_deg": georeference.true_north_grid_azimuth_deg} if georeference else {}),
    }
    check = _imu_check_of(path, options, flight)
    if check is not None:
        info["imu_check"] = check
    return Replay(flight, flight.times_s, T, info)


def camera_on_body(flight: LoggedFlight, camera_mount: tuple[float, ...] | None) -> tuple[np.ndarray, str]:
    """T_body_from_cam ((4, 4), or (N, 4, 4) at ``flight.times_s``; body FLU, camera OpenCV) and what
    it came from: ``--camera-mount`` given explicitly wins; else the log's gimbal attitude where it has one;
    else the default nadir mount."""
    if camera_mount is not None:
        return T_body_from_cam_of(camera_mount), "--camera-mount (wins over the log's gimbal)" if (
            flight.R_body_from_cam is not None or "camera_attitude" in flight.topics
        ) else "--camera-mount"
    R_flu_from_cam = flight.in_enu_flu().R_body_from_cam
    if R_flu_from_cam is not None:
        T = np.tile(np.eye(4), (len(R_flu_from_cam), 1, 1))
        T[:, :3, :3] = R_flu_from_cam
        return T, f"gimbal ({flight.topics.get('camera_attitude', 'logged')})"
    return T_body_from_cam_of(None), "default nadir mount (0 -90 0)"


def _georeference(flight: LoggedFlight, crs: str, offset_m: tuple[float, float, float]) -> Georeference:
    from synthgen.mesh.geodesy import mesh_from_wgs84, true_north_grid_azimuth_deg

    ref = flight.reference_wgs84
    assert ref is not None

    def to_world(lat: np.ndarray, lon: np.ndarray, alt: np.ndarray) -> np.ndarray:
        return mesh_from_wgs84(lat, lon, alt, crs, offset_m)

    gamma = float(true_north_grid_azimuth_deg(ref.lat_deg, ref.lon_deg, crs)[0])
    return Georeference(to_world, gamma, crs if len(crs) < 40 else "the mesh's CRS")


def captures_inside(path: str, flight: LoggedFlight, span_s: tuple[float, float] | None = None) -> np.ndarray:
    """``--at captures``: the camera's instants inside the poses (and inside ``span_s``, where given)."""
    if flight.capture_times_s is None:
        raise SynthgenError(f"{path}: --at captures, but the log has no camera_capture (render at --rate instead)")
    t = flight.capture_times_s
    lo, hi = float(flight.times_s[0]), float(flight.times_s[-1])
    if span_s is not None:
        lo, hi = max(lo, span_s[0]), min(hi, span_s[1])
    return t[(t >= lo) & (t <= hi)]


def capture_frames(
    path: str, flight: LoggedFlight, frames: int, sequence: int, span_s: tuple[float, float] | None = None
) -> np.ndarray:
    """``--at captures``: the instants of sequence s, captures [sK, (s + 1)K) of those inside the poses
    (and the replay's span, where given)."""
    inside = captures_inside(path, flight, span_s)
    need = (sequence + 1) * frames
    if len(inside) < need:
        where = "the logged poses" if span_s is None else f"the replayed span {span_s[0]:.3f}-{span_s[1]:.3f} s"
        raise SynthgenError(
            f"{path}: {len(inside)} camera captures inside {where}; sequence {sequence} of {frames} frames needs {need}"
        )
    return inside[sequence * frames : need]
