"""A LiDAR simulated against the mesh on the host: beam patterns (Ouster metadata files, presets), one
scan as points, and those points projected into the camera. numpy and the Embree ray caster only
(``synthgen.mesh.raycast``), no Blender.

A scan is a fixed set of beams, each with an origin and a unit direction in the LiDAR frame and a time
offset ``t`` within the scan:

- **spinning** sensors (Ouster, Velodyne): ``columns`` measurement columns per revolution, column m at
  ``t = m / (columns * scan_rate_hz)``, every beam of a column fired at the column's time. Ouster's
  "Lidar Range to XYZ" formula fixes the geometry: encoder angle theta_e = 2 pi (1 - m / columns), beam
  i's azimuth theta_e - 2 pi beam_azimuth_angles[i] / 360 and altitude phi_i = beam_altitude_angles[i]
  (degrees in the file), origin n (cos theta_e, sin theta_e, 0) with n = lidar_origin_to_beam_origin_mm,
  and the point at range r is origin + (r - n) direction (Ouster's range counts from the LiDAR origin).
  The frame is Ouster's *Lidar Coordinate Frame*: z up the spin axis, x at encoder angle 0.
- **rosette** sensors (Livox Avia): one beam whose direction traces the non-repetitive rosette of two
  counter-rotating prisms, ``points_per_scan`` points a scan at evenly spaced times; azimuth
  a = (H / 2) (cos w1 tau + cos w2 tau) / 2 and elevation e = (V / 2) (sin w1 tau - sin w2 tau) / 2 for
  the field of view H x V and tau the absolute time (so consecutive scans differ). An approximation of
  the pattern's shape and density, not Livox's exact scan (whose parameters are not published). Frame:
  x forward, y left, z up, as Livox's.

Per beam (``scan``): the first hit on the mesh (Embree); no return when the hit lies outside
[min_range_m, max_range_m] (nothing within the range limits: dropped) or the incidence angle between the
beam and the surface normal exceeds ``grazing_dropout_deg``; Gaussian range noise of ``range_noise_m``
along the beam; intensity = cos(incidence) in [0, 1], a Lambertian proxy from the geometry only (the
host's mesh has no texture, so the surface's brightness does not enter; it is not reflectivity).
In a sequence the sensor moves during its scan: each column (each point, for a rosette) is cast from the
pose at its own time, and its x y z stay in the LiDAR frame *at that time*, as a real sensor reports them
(motion-distorted; ``t`` lets a user deskew).
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from synthgen.camera.model import Intrinsics
from synthgen.errors import SynthgenError
from synthgen.rigid import check_rigid
from synthgen.sensors.mount import Mount
from synthgen.settings import Group
from synthgen.yamlfile import read_yaml

if TYPE_CHECKING:  # the settings import this module: trimesh loads only where a scan is cast
    import argparse

    from synthgen.mesh.raycast import RayCaster
    from synthgen.sensors.context import JobFacts
    from synthgen.sensors.rig import Capture

PATTERNS = ("spinning", "rosette")
COLUMNS = ("x", "y", "z", "range", "intensity", "ring", "t")  # the stored N x 7 rows
# Ouster's defaults where a metadata file leaves lidar_origin_to_beam_origin_mm out (the SDK's
# default_lidar_origin_to_beam_origin(prod_line): OS-0 27.67, OS-1 15.806, OS-2 13.762, gen 1 12.163 mm).
OUSTER_BEAM_ORIGIN_MM = {"OS-0-": 27.67, "OS-1-": 15.806, "OS-2-": 13.762}
OUSTER_GEN1_BEAM_ORIGIN_MM = 12.163

# The default mount, a model choice (the paper publishes no camera-LiDAR calibration): the LiDAR at the
# camera's centre, its x axis along the optical axis and its z (spin) axis along the image's up (-y), so a
# spinning sensor's scan plane holds the optical axis and sweeps the image from left to right, and a
# forward-looking one (Livox) looks where the camera looks. p_cam = T p_lidar.
T_CAM_FROM_LIDAR = np.array(
    [
        [0.0, -1.0, 0.0, 0.0],
        [0.0, 0.0, -1.0, 0.0],
        [1.0, 0.0, 0.0, 0.0],
        [0.0, 0.0, 0.0, 1.0],
    ]
)
MOUNT = Mount("lidar", T_CAM_FROM_LIDAR)


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and bool(np.isfinite(value))


def _angles(value: Any, name: str, where: str) -> tuple[float, ...]:
    if not (isinstance(value, (list, tuple)) and value and all(_is_number(v) for v in value)):
        raise SynthgenError(f"{where}: {name} must be a non-empty list of angles in degrees, got {value!r}"[:300])
    return tuple(float(v) for v in value)


@dataclass(frozen=True)
class LidarModel:
    """What a scan needs to know of a LiDAR; angles in degrees, ranges in metres, rates in Hz. The beams
    have no default: ``PRESETS`` holds complete models, and a model file starts from ``os1-64``."""

    name: str = "custom"
    pattern: str = "spinning"  # spinning | rosette
    altitude_deg: tuple[float, ...] = ()  # per beam (Ouster's beam_altitude_angles); a rosette: its lasers
    azimuth_deg: tuple[float, ...] = ()  # per beam azimuth offsets (Ouster's beam_azimuth_angles); () = zeros
    columns: int = 1024  # spinning: measurement columns per revolution
    scan_rate_hz: float = 10.0  # scans (revolutions) per second
    min_range_m: float = 0.8
    max_range_m: float = 120.0
    range_noise_m: float = 0.03  # 1 sigma, along the beam
    grazing_dropout_deg: float = 85.0  # no return at larger incidence angles
    lidar_origin_to_beam_origin_mm: float = 0.0  # Ouster: the beams start this far from the spin axis
    fov_horizontal_deg: float = 0.0  # rosette: full field of view
    fov_vertical_deg: float = 0.0
    points_per_scan: int = 0  # rosette
    rosette_hz: tuple[float, float] = (0.0, 0.0)  # rosette: the two prisms' rotation rates

    def __post_init__(self) -> None:
        where = f"lidar model {self.name}"
        if self.pattern not in PATTERNS:
            raise SynthgenError(f"{where}: pattern must be one of {', '.join(PATTERNS)}, got {self.pattern!r}")
        object.__setattr__(self, "altitude_deg", _angles(self.altitude_deg, "altitude_deg", where))
        azimuth = self.azimuth_deg if len(self.azimuth_deg) else (0.0,) * len(self.altitude_deg)
        object.__setattr__(self, "azimuth_deg", _angles(azimuth, "azimuth_deg", where))
        if len(self.azimuth_deg) != len(self.altitude_deg):
            raise SynthgenError(
                f"{where}: {len(self.altitude_deg)} altitude angles but {len(self.azimuth_deg)} azimuth angles"
            )
        for name in ("min_range_m", "max_range_m", "scan_rate_hz"):
            value = getattr(self, name)
            if not (_is_number(value) and value > 0):
                raise SynthgenError(f"{where}: {name} must be a positive number, got {value!r}")
        if not self.min_range_m < self.max_range_m:
            raise SynthgenError(
                f"{where}: need min_range_m < max_range_m, got {self.min_range_m!r} and {self.max_range_m!r}"
            )
        if not (_is_number(self.range_noise_m) and self.range_noise_m >= 0):
            raise SynthgenError(f"{where}: range_noise_m must be >= 0, got {self.range_noise_m!r}")
        if not (_is_number(self.grazing_dropout_deg) and 0 < self.grazing_dropout_deg <= 90):
            raise SynthgenError(f"{where}: grazing_dropout_deg must be in (0, 90], got {self.grazing_dropout_deg!r}")
        if not (_is_number(self.lidar_origin_to_beam_origin_mm) and self.lidar_origin_to_beam_origin_mm >= 0):
            raise SynthgenError(
                f"{where}: lidar_origin_to_beam_origin_mm must be >= 0, got {self.lidar_origin_to_beam_origin_mm!r}"
            )
        if self.lidar_origin_to_beam_origin_mm / 1000.0 >= self.min_range_m:
            raise SynthgenError(f"{where}: min_range_m must exceed lidar_origin_to_beam_origin_mm")
        if self.pattern == "spinning":
            if not (isinstance(self.columns, int) and not isinstance(self.columns, bool) and self.columns >= 1):
                raise SynthgenError(f"{where}: columns must be a positive integer, got {self.columns!r}")
        else:
            count = self.points_per_scan
            if not (isinstance(count, int) and not isinstance(count, bool) and count >= 1):
                raise SynthgenError(f"{where}: points_per_scan must be a positive integer, got {count!r}")
            for name in ("fov_horizontal_deg", "fov_vertical_deg"):
                value = getattr(self, name)
                if not (_is_number(value) and 0 < value < 180):
                    raise SynthgenError(f"{where}: {name} must be in (0, 180), got {value!r}")
            hz = tuple(self.rosette_hz)
            if len(hz) != 2 or not all(_is_number(f) and f > 0 for f in hz):
                raise SynthgenError(f"{where}: rosette_hz must be two positive rates, got {self.rosette_hz!r}")
            object.__setattr__(self, "rosette_hz", (float(hz[0]), float(hz[1])))

    @property
    def beams(self) -> int:
        return len(self.altitude_deg)

    @property
    def scan_period_s(self) -> float:
        return 1.0 / self.scan_rate_hz

    @property
    def rays_per_scan(self) -> int:
        return self.columns * self.beams if self.pattern == "spinning" else self.points_per_scan * self.beams

    def as_dict(self) -> dict[str, Any]:
        """The model as JSON-able numbers (what a dataset's JSON and manifest record)."""
        d = dataclasses.asdict(self)
        d["altitude_deg"], d["azimuth_deg"] = list(self.altitude_deg), list(self.azimuth_deg)
        d["rosette_hz"] = list(self.rosette_hz)
        return d

    @classmethod
    def from_dict(cls, data: Any, where: str = "lidar model") -> LidarModel:
        """A mapping of fields over a base the other keys override: ``preset: NAME``, ``ouster_metadata:
        FILE``, or else the ``os1-64`` preset."""
        if not isinstance(data, dict):
            raise SynthgenError(f"{where} must be a mapping of lidar model fields, not {type(data).__name__}")
        data = {str(k).replace("-", "_"): v for k, v in data.items()}
        if "preset" in data:
            base = preset(str(data.pop("preset")))
        elif "ouster_metadata" in data:
            base = read_ouster_metadata(data.pop("ouster_metadata"))
        else:
            base = PRESETS[DEFAULT_PRESET]
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise SynthgenError(
                f"{where}: unknown key {unknown[0]!r} (known: preset, ouster_metadata, {', '.join(sorted(known))})"
            )
        if "altitude_deg" in data and "azimuth_deg" not in data:
            data["azimuth_deg"] = ()  # new beams: no azimuth offsets unless given
        for name in ("altitude_deg", "azimuth_deg", "rosette_hz"):
            if isinstance(data.get(name), list):
                data[name] = tuple(data[name])
        try:
            return dataclasses.replace(base, **data)
        except TypeError as exc:  # a field of the wrong kind that __post_init__ did not get to
            raise SynthgenError(f"{where}: {exc}") from None


def _uniform(top_deg: float, bottom_deg: float, count: int) -> tuple[float, ...]:
    return tuple(float(a) for a in np.linspace(top_deg, bottom_deg, count))


# Presets. Where each number comes from (docs/lidar.md has the links):
# - Ouster OS1 (gen 1 datasheet, "OS1 High Resolution Imaging LIDAR"): range 0.8 - 120 m (80 % lambertian
#   target), repeatability 1 sigma +-3 cm at SNR 100 (range_noise_m), 10 or 20 Hz, 512 / 1024 / 2048 columns;
#   vertical field of view +-16.6 deg for 64 beams, +-22.5 deg for 128. Beams evenly spaced over it with no
#   azimuth offsets: nominal, since every unit's own angles are in its metadata file (give that file).
#   lidar_origin_to_beam_origin_mm: the Ouster SDK's default for OS-1 (15.806 mm), OS-0 (27.67 mm).
# - Ouster OS0-128: +-45 deg (90 deg) vertical; range 0.3 - 50 m is this project's choice for the short-range
#   OS0 (its datasheet was not re-read here), same noise as the OS1.
# - Velodyne VLP-16 (user manual): 16 lasers at -15..+15 deg every 2 deg, listed in laser-ID (firing) order,
#   up to 100 m, +-3 cm typical accuracy, 5 - 20 Hz; at 10 Hz its 0.2 deg azimuth step gives 1800 columns.
#   Its firing is interleaved within a column (2.304 us apart): here all 16 fire at the column's time.
#   The minimum range (1 m) is this project's choice.
# - Livox Avia (spec sheet): 70.4 x 77.2 deg non-repetitive field of view, 240 000 points/s (first return)
#   -> 24 000 a scan at 10 Hz, 190 m at 10 % reflectivity, 2 cm range precision (1 sigma at 20 m), 1 m
#   blind zone. The rosette (two prisms at 161.8 and 113.1 Hz, one beam) is an approximation of its look.
PRESETS: dict[str, LidarModel] = {
    "os1-64": LidarModel(
        name="os1-64",
        altitude_deg=_uniform(16.6, -16.6, 64),
        lidar_origin_to_beam_origin_mm=15.806,
    ),
    "os1-128": LidarModel(
        name="os1-128",
        altitude_deg=_uniform(22.5, -22.5, 128),
        lidar_origin_to_beam_origin_mm=15.806,
    ),
    "os0-128": LidarModel(
        name="os0-128",
        altitude_deg=_uniform(45.0, -45.0, 128),
        min_range_m=0.3,
        max_range_m=50.0,
        lidar_origin_to_beam_origin_mm=27.67,
    ),
    "vlp-16": LidarModel(
        name="vlp-16",
        altitude_deg=(-15.0, 1.0, -13.0, 3.0, -11.0, 5.0, -9.0, 7.0, -7.0, 9.0, -5.0, 11.0, -3.0, 13.0, -1.0, 15.0),
        columns=1800,
        min_range_m=1.0,
        max_range_m=100.0,
    ),
    "livox-avia": LidarModel(
        name="livox-avia",
        pattern="rosette",
        altitude_deg=(0.0,),
        min_range_m=1.0,
        max_range_m=190.0,
        range_noise_m=0.02,
        fov_horizontal_deg=70.4,
        fov_vertical_deg=77.2,
        points_per_scan=24_000,
        rosette_hz=(161.8, 113.1),
    ),
}
DEFAULT_PRESET = "os1-64"


def preset(name: str) -> LidarModel:
    key = name.lower()
    if key not in PRESETS:
        raise SynthgenError(
            f"unknown lidar preset {name!r} (choose from {', '.join(PRESETS)}, or an Ouster metadata .json "
            "or a model .yaml file)"
        )
    return PRESETS[key]


def _lookup(data: dict[str, Any], *paths: str) -> Any:
    """The first of the dotted paths the mapping has (None if none)."""
    for path in paths:
        node: Any = data
        for part in path.split("."):
            if not isinstance(node, dict) or part not in node:
                break
            node = node[part]
        else:
            return node
    return None


def ouster_model(data: Any, where: str = "Ouster metadata") -> LidarModel:
    """The model an Ouster sensor metadata JSON describes: the legacy flat layout (``beam_altitude_angles``,
    ``beam_azimuth_angles``, ``lidar_mode``, ``lidar_origin_to_beam_origin_mm``, ``prod_line`` at the top) or
    the nested one of firmware 2.x and later (``beam_intrinsics``, ``config_params.lidar_mode``,
    ``sensor_info.prod_line``). Ranges and noise come from the OS0 or OS1 preset, as its product line says."""
    if not isinstance(data, dict):
        raise SynthgenError(f"{where} must hold a JSON object, not {type(data).__name__}")
    altitude = _lookup(data, "beam_intrinsics.beam_altitude_angles", "beam_altitude_angles")
    azimuth = _lookup(data, "beam_intrinsics.beam_azimuth_angles", "beam_azimuth_angles")
    if altitude is None or azimuth is None:
        raise SynthgenError(
            f"{where} has no beam angles: need beam_altitude_angles and beam_azimuth_angles "
            "(at the top or under beam_intrinsics)"
        )
    mode = _lookup(data, "config_params.lidar_mode", "lidar_mode")
    if mode is None:
        raise SynthgenError(f"{where} has no lidar_mode (such as 1024x10; at the top or under config_params)")
    try:
        columns_text, rate_text = str(mode).lower().split("x")
        columns, rate = int(columns_text), float(rate_text)
    except ValueError:
        raise SynthgenError(f"{where}: lidar_mode must be COLUMNSxHZ such as 1024x10, got {mode!r}") from None
    prod_line = str(_lookup(data, "sensor_info.prod_line", "prod_line") or "")
    origin = _lookup(data, "beam_intrinsics.lidar_origin_to_beam_origin_mm", "lidar_origin_to_beam_origin_mm")
    if origin is None:
        origin = next(
            (mm for prefix, mm in OUSTER_BEAM_ORIGIN_MM.items() if prod_line.startswith(prefix)),
            OUSTER_GEN1_BEAM_ORIGIN_MM,
        )
    base = PRESETS["os0-128"] if prod_line.startswith("OS-0-") else PRESETS["os1-64"]
    return dataclasses.replace(
        base,
        name=prod_line or "ouster",
        altitude_deg=_angles(altitude, "beam_altitude_angles", where),
        azimuth_deg=_angles(azimuth, "beam_azimuth_angles", where),
        columns=columns,
        scan_rate_hz=rate,
        lidar_origin_to_beam_origin_mm=float(origin),
    )


def read_ouster_metadata(path: str | Path) -> LidarModel:
    try:
        data = json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise SynthgenError(f"Ouster metadata file {path} does not exist") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise SynthgenError(f"Ouster metadata file {path} is not valid JSON: {exc}") from None
    return ouster_model(data, where=f"Ouster metadata file {path}")


def load_model(spec: str | Path) -> LidarModel:
    """A preset's name, an Ouster metadata ``.json`` or a model ``.yaml`` file (what ``--lidar`` takes)."""
    text = str(spec)
    if text.lower() in PRESETS:
        return PRESETS[text.lower()]
    if text.endswith(".json"):
        return read_ouster_metadata(text)
    if text.endswith((".yaml", ".yml")) or Path(text).is_file():
        data = read_yaml(text, "lidar model file")
        data = {} if data is None else data
        if isinstance(data, dict) and "name" not in data:
            data = {**data, "name": Path(text).stem}
        return LidarModel.from_dict(data, where=f"lidar model file {text}")
    return preset(text)


def T_world_from_lidar(T_world_from_cam: np.ndarray, T_cam_from_lidar: np.ndarray) -> np.ndarray:
    """The LiDAR's pose(s) in the world: T_world_from_cam @ T_cam_from_lidar ((4, 4) or (N, 4, 4))."""
    return np.asarray(T_world_from_cam, np.float64) @ np.asarray(T_cam_from_lidar, np.float64)


@dataclass(frozen=True)
class Beams:
    """One scan's beams in the LiDAR frame, in firing order."""

    origins: np.ndarray  # (N, 3) m
    directions: np.ndarray  # (N, 3) unit
    ring: np.ndarray  # (N,) beam (laser) index
    t_s: np.ndarray  # (N,) offset within the scan
    step: np.ndarray  # (N,) index into step_times_s: the pose each beam is cast from
    step_times_s: np.ndarray  # (M,) the distinct firing times


@functools.lru_cache(maxsize=8)
def beams(model: LidarModel, scan_start_s: float = 0.0) -> Beams:
    """The beams of a scan starting at ``scan_start_s`` (which only a rosette's pattern depends on)."""
    H = model.beams
    alt = np.radians(np.asarray(model.altitude_deg))
    az = np.radians(np.asarray(model.azimuth_deg))
    if model.pattern == "spinning":
        W = model.columns
        m = np.arange(W, dtype=np.float64)
        theta_e = 2.0 * np.pi * (1.0 - m / W)  # Ouster's encoder angle of column m
        theta = theta_e[:, None] - az[None, :]  # beam azimuth: theta_e + (-2 pi azimuth_deg / 360)
        phi = np.broadcast_to(alt[None, :], theta.shape)
        n_m = model.lidar_origin_to_beam_origin_mm / 1000.0
        origins = np.zeros((W, H, 3))
        origins[..., 0] = n_m * np.cos(theta_e)[:, None]
        origins[..., 1] = n_m * np.sin(theta_e)[:, None]
        step_times = m / (W * model.scan_rate_hz)
        step = np.repeat(np.arange(W), H)
        ring = np.tile(np.arange(H), W)
    else:
        P = model.points_per_scan
        step_times = np.arange(P, dtype=np.float64) / (P * model.scan_rate_hz)
        tau = scan_start_s + step_times
        w1, w2 = (2.0 * np.pi * f for f in model.rosette_hz)
        a = np.radians(model.fov_horizontal_deg / 2) * (np.cos(w1 * tau) + np.cos(w2 * tau)) / 2
        e = np.radians(model.fov_vertical_deg / 2) * (np.sin(w1 * tau) - np.sin(w2 * tau)) / 2
        theta = a[:, None] - az[None, :]
        phi = e[:, None] + alt[None, :]
        origins = np.zeros((P, H, 3))
        step = np.repeat(np.arange(P), H)
        ring = np.tile(np.arange(H), P)
    directions = np.stack([np.cos(theta) * np.cos(phi), np.sin(theta) * np.cos(phi), np.sin(phi)], axis=-1)
    for a in (origins, directions, step, ring, step_times):
        a.setflags(write=False)
    return Beams(
        origins.reshape(-1, 3),
        directions.reshape(-1, 3),
        ring,
        step_times[step],
        step,
        step_times,
    )


PoseOfTime = Callable[[np.ndarray], np.ndarray]  # (M,) offsets in the scan, s -> (M, 4, 4) T_world_from_lidar


def scan(
    model: LidarModel,
    caster: RayCaster,
    pose: np.ndarray | PoseOfTime,
    rng: np.random.Generator | None,
    scan_start_s: float = 0.0,
) -> np.ndarray:
    """One scan: float32 N x 7 rows ``x y z range intensity ring t`` in the LiDAR frame (for a moving
    sensor, the frame at each point's own time), in firing order.

    ``pose``: T_world_from_lidar (4 x 4, in the caster's frame), or a function of the offsets within the
    scan returning one per offset (a sweep). ``rng``: draws the range noise; None for none (the geometry
    alone, which the tests check). ``range`` is Ouster's: from the LiDAR origin, the beam's origin offset
    included; x y z = origin + (range - n) direction.
    """
    b = beams(model, float(scan_start_s))
    if callable(pose):
        Ts = np.asarray(pose(b.step_times_s), dtype=np.float64)
        if Ts.shape != (len(b.step_times_s), 4, 4):
            raise ValueError(f"the pose function must return {len(b.step_times_s)} x 4 x 4, got {Ts.shape}")
        R, p = Ts[b.step, :3, :3], Ts[b.step, :3, 3]
        origins_w = np.einsum("nij,nj->ni", R, b.origins) + p
        directions_w = np.einsum("nij,nj->ni", R, b.directions)
    else:
        T = check_rigid(pose, "T_world_from_lidar")
        origins_w = b.origins @ T[:3, :3].T + T[:3, 3]
        directions_w = b.directions @ T[:3, :3].T
    ray, distance, n_dot_d = caster.first_hits_along(origins_w, directions_w)
    n_m = model.lidar_origin_to_beam_origin_mm / 1000.0
    ranges = distance + n_m
    cos_incidence = np.abs(n_dot_d)  # the directions are unit vectors
    keep = (
        (ranges >= model.min_range_m)
        & (ranges <= model.max_range_m)
        & (cos_incidence >= math.cos(math.radians(model.grazing_dropout_deg)) - 1e-12)
    )
    ray, ranges, cos_incidence = ray[keep], ranges[keep], cos_incidence[keep]
    if rng is not None and model.range_noise_m > 0:
        ranges = ranges + rng.normal(0.0, model.range_noise_m, len(ranges))
    out = np.empty((len(ray), len(COLUMNS)), np.float32)
    out[:, :3] = b.origins[ray] + (ranges - n_m)[:, None] * b.directions[ray]
    out[:, 3], out[:, 4], out[:, 5], out[:, 6] = ranges, cos_incidence, b.ring[ray], b.t_s[ray]
    return out


def project(points: np.ndarray, camera: Intrinsics, T_cam_from_lidar: np.ndarray) -> np.ndarray:
    """LiDAR points (N x >= 3, x y z first, LiDAR frame) into the camera: N x 3 float64 ``u v depth`` (pixels
    of the distorted image through the camera's lens model, the same projection as the radar's, and the
    planar depth z of the point in the camera frame); NaN rows for points behind the camera or whose
    nearest pixel lies outside the image."""
    T = check_rigid(T_cam_from_lidar, "T_cam_from_lidar")
    p = np.asarray(points, np.float64).reshape(len(points), -1)[:, :3]
    cam = p @ T[:3, :3].T + T[:3, 3]
    uv = camera.project(cam)
    out = np.column_stack([uv, cam[:, 2]])
    u, v = np.rint(uv[:, 0]), np.rint(uv[:, 1])
    with np.errstate(invalid="ignore"):
        inside = (cam[:, 2] > 0) & (u >= 0) & (u < camera.width) & (v >= 0) & (v < camera.height)
    out[~inside] = np.nan
    return out


def sparse_depth(points: np.ndarray, camera: Intrinsics, T_cam_from_lidar: np.ndarray) -> np.ndarray:
    """The points as a height x width float32 planar depth map (0: no point), each at its nearest pixel;
    where several land on one pixel, the nearest to the camera."""
    uvz = project(points, camera, T_cam_from_lidar)
    uvz = uvz[np.isfinite(uvz[:, 0])]
    depth = np.zeros((camera.height, camera.width), np.float32)
    order = np.argsort(-uvz[:, 2], kind="stable")  # farthest first: the nearest is written last
    u = np.rint(uvz[order, 0]).astype(np.int64)
    v = np.rint(uvz[order, 1]).astype(np.int64)
    depth[v, u] = uvz[order, 2]
    return depth


LIDAR_STREAM = 0x4C494452  # "LIDR": each sample's range noise from its own stream


@dataclass(frozen=True)
class LidarConfig(Group):
    """A job's LiDAR settings: a preset, Ouster metadata .json or model .yaml, and T_cam_from_lidar."""

    KEYS: ClassVar[dict[str, str]] = {"model": "lidar", "extrinsics": "lidar_extrinsics"}

    model: str | None = None  # None: no LiDAR
    extrinsics: tuple[float, ...] | None = None  # None: the default mount

    @staticmethod
    def add_arguments(p: argparse._ActionsContainer) -> None:
        p.add_argument(
            "--lidar",
            metavar="PRESET|FILE",
            help="scan the mesh with a LiDAR for every sample (<key>.lidar.npy): a preset (os1-64, os1-128, "
            "os0-128, vlp-16, livox-avia), an Ouster sensor metadata .json or a model .yaml; see docs/lidar.md",
        )
        p.add_argument(
            "--lidar-extrinsics",
            type=float,
            nargs=16,
            metavar="T",
            help="with --lidar: T_cam_from_lidar, 16 numbers row-major (default: LiDAR x along the optical axis, "
            "spin axis up the image)",
        )

    def load(self) -> tuple[LidarModel, np.ndarray] | None:
        """The model and T_cam_from_lidar a job scans with (None: no LiDAR), checked."""
        return MOUNT.model_and_mount(self.model, self.extrinsics, load_model, "PRESET|FILE")

    def check(self, job: JobFacts) -> None:
        """The model and the mount."""
        self.load()

    def record(self, settings: dict[str, Any], job: JobFacts) -> None:
        """Its entries of the job's record: the model's numbers and the mount; none without a LiDAR (the
        records datasets had before it existed)."""
        MOUNT.record(settings, self.load())

    def sensor(self, seed: int, job: JobFacts) -> SimulatedLidar | None:
        loaded = self.load()
        return None if loaded is None else SimulatedLidar(loaded[0], loaded[1], seed)


@dataclass(frozen=True)
class SimulatedLidar:
    """A job's LiDAR (``--lidar``): each sample's scan is cast from its pose against the host's mesh, its
    noise drawn from (seed, index) alone."""

    model: LidarModel
    T_cam_from_lidar: np.ndarray
    seed: int
    key: ClassVar[str] = "lidar"
    casts_rays: ClassVar[bool] = True  # its shots need the host's mesh

    def record(self) -> dict[str, Any]:
        """The model and extrinsics, as the manifest and every sample's JSON state them."""
        return {
            "model": self.model.as_dict(),
            "T_cam_from_lidar": self.T_cam_from_lidar.tolist(),
            "columns": list(COLUMNS),
        }

    def still(self, caster: RayCaster, T_local_from_cam: np.ndarray, index: int) -> LidarShot:
        """A still sample's scan: from the camera's pose, the whole scan at once; a rosette's pattern
        starts where sample ``index``'s scan period would (consecutive samples trace other directions)."""
        T = T_world_from_lidar(T_local_from_cam, self.T_cam_from_lidar)
        return LidarShot(self, caster, T, index * self.model.scan_period_s)

    def swept(
        self, caster: RayCaster, T_local_from_cam_at: Callable[[np.ndarray], np.ndarray], t_s: float
    ) -> LidarShot:
        """A sequence frame's scan, starting at the frame's time ``t_s``: each column from the camera's pose
        at its own time (``T_local_from_cam_at`` of absolute times, (M,) -> (M, 4, 4))."""
        T_cam_from_lidar = self.T_cam_from_lidar
        return LidarShot(
            self, caster, lambda t: T_world_from_lidar(T_local_from_cam_at(t_s + t), T_cam_from_lidar), t_s
        )

    def members(self, capture: Capture) -> tuple[dict[str, Any], dict[str, Any]]:
        """The frame's scan: swept along a sequence's poses, or from a still's one pose."""
        assert capture.caster is not None, "a LiDAR scans the host's mesh: its capture needs the caster"
        if capture.T_local_from_cam_at is not None:
            scan_of = self.swept(capture.caster, capture.T_local_from_cam_at, capture.t_s)
        else:
            scan_of = self.still(capture.caster, capture.T_local_from_cam, capture.index)
        points = scan_of.points(capture.index)
        return {"lidar.npy": points}, {**self.record(), "scan_start_s": scan_of.scan_start_s, "points": len(points)}


@dataclass(frozen=True)
class LidarShot:
    """What one sample's scan needs: the LiDAR, the mesh and the pose (fixed, or a function of the time
    within the scan)."""

    lidar: SimulatedLidar
    caster: RayCaster
    pose: np.ndarray | Callable[[np.ndarray], np.ndarray]
    scan_start_s: float

    def points(self, index: int) -> np.ndarray:
        rng = np.random.default_rng([self.lidar.seed, index, 0, LIDAR_STREAM])
        return scan(self.lidar.model, self.caster, self.pose, rng, self.scan_start_s)
