"""A physical model of the rig's radar (a TI xWR18xx FMCW radar with its antenna on package), cheap
enough to draw a fresh frame of returns from a depth map at every training step. numpy only (no
Blender, no torch), so generation and training both use it.

One frame of a static scene (zero Doppler), in the radar frame of TI's demos (x right, y along the
boresight, z up; azimuth atan2(x, y), elevation asin(z / R)):

1. Surface patches. Every ``pixel_step``-th valid pixel in each direction (depth finite and > 0; twin
   datasets write 0 where no surface is known) stands for its ``pixel_step`` x ``pixel_step`` block: the
   point P = depth d, with d the pixel's ray scaled to d_z = 1 (``camera.rays_through``, so every lens
   model of ``synthgen.camera.model`` is exact), and the area of the block's footprint on the surface
   A = step^2 depth^2 |(dd/du x dd/dv) . d| / (-n . d) (the pixel's solid angle over the cosine of the
   camera's incidence, capped at 89 deg). n is the stored normal, or one estimated from the depth
   (``normals_from_depth``); pixels whose normal cannot be estimated (a neighbour without depth) drop.
2. Radar cross-section per unit area at the incidence theta between n and the line to the radar:
   sigma0 = gamma cos(theta) (diffuse, the constant-gamma clutter model) + rho cos^k(theta) (a
   specular lobe of peak rho and half-power half-width ``specular_width_deg``, Phong's).
3. Received power sigma0 A / R^4, summed (``np.bincount``) into range x azimuth x elevation cells of
   the sensor's resolutions, inside its field of view and range (a hard cut: no antenna pattern). In
   units of the receiver noise the mean power of a cell is 10^(snr_ref_db / 10) * sum(sigma0 A / R^4) *
   (10 m)^4 / 1 m^2: ``snr_ref_db`` is the SNR of a 1 m^2 target 10 m away on boresight, the whole
   radar equation (transmit power, gains, wavelength, processing gain, noise figure) in one number.
4. Fluctuation (``jitter``): each cell holds exponential noise of mean 1 plus its mean signal times an
   exponential speckle factor (many scatterers of random phase in one cell: Rayleigh amplitudes).
5. Detection as TI's demo: CASO-CFAR along range (the noise estimate is the smaller of the means of
   ``cfar_window_cells`` cells on either side beyond ``cfar_guard_cells`` guard cells; beyond the
   first and last range cell the noise level 1 is assumed), a cell detected where its power is at
   least ``cfar_threshold_db`` over that estimate and it is the largest of its 3 x 3 x 3 neighbours
   (peak grouping). SNR = power / noise estimate; noise_db = ``noise_floor_db`` + the estimate in dB.
6. Each detection's point: the direction of the cell's strongest patch at the range of the cell's
   centre (ranges are quantised to the range FFT's bins, as the demo reports them: within half a bin of
   the surface). With ``jitter`` its angles get Gaussian errors of standard deviation resolution /
   (1.6 sqrt(2 SNR)) (the accuracy of an angle estimate at that SNR; 2.3 deg of 28.6 at 15 dB), cut at
   half a resolution and kept inside the field of view. ``false_alarms_per_frame`` (Poisson mean)
   returns appear anywhere in the field of view and range with an SNR just over the threshold. The
   ``max_points`` strongest are returned.
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from synthgen.camera.model import NO_DISTORTION, Distortion, Intrinsics, rays_through
from synthgen.errors import SynthgenError
from synthgen.sensors.mount import Mount
from synthgen.settings import Group
from synthgen.yamlfile import read_yaml

if TYPE_CHECKING:
    import argparse

    from synthgen.sensors.context import JobFacts
    from synthgen.sensors.rig import Capture

SPEED_OF_LIGHT_M_S = 299_792_458.0
REFERENCE_RANGE_M = 10.0  # snr_ref_db is the SNR of 1 m^2 at this range on boresight
MIN_INCIDENCE_COS = np.cos(np.radians(89.0))  # a pixel's footprint grows as 1 / cos: capped here
ANGLE_ACCURACY_K = 1.6  # angle error std = resolution / (k sqrt(2 SNR)) (Skolnik's, for a beam of that width)

# The rig's camera-to-radar calibration, published with the paper's code: R_camera_radar and
# t_camera_radar in scripts/validation_dataset/create_validation_dataset.py of
# github.com/ethz-asl/radarmeetsvision at commit ffa53ffa54598d7e45f29123405fd516b151075e ("Correct for
# aesch and maschinenhalle", the two hand-held datasets). p_camera = R p_radar + t, metres. Another
# version of that file (commit 29fa545981f7e179c34bfa242c8df05e7272fc08) holds a matrix of determinant
# -1, a reflection rather than a rotation, so it cannot be a rigid transform; this one is a rotation.
T_CAM_FROM_RADAR = np.array(
    [
        [0.99993637, 0.00594794, -0.0095858, 0.00755498],
        [-0.00965354, 0.01146757, -0.99988765, 0.00640742],
        [-0.00583735, 0.99991655, 0.01152426, -0.02652784],
        [0.0, 0.0, 0.0, 1.0],
    ]
)
MOUNT = Mount("radar", T_CAM_FROM_RADAR)


def fmcw_range_resolution_m(bandwidth_hz: float) -> float:
    """An FMCW chirp's range resolution, c / 2B."""
    return SPEED_OF_LIGHT_M_S / (2.0 * bandwidth_hz)


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and bool(np.isfinite(value))


@dataclass(frozen=True)
class RadarModel:
    """What the simulation needs to know of a radar; angles in degrees, ranges in metres, levels in dB.
    The defaults are the ``xwr18xx-aop`` preset (see ``PRESETS`` for where each number comes from)."""

    name: str = "custom"
    fov_azimuth_deg: float = 120.0  # full field of view, centred on the boresight
    fov_elevation_deg: float = 120.0
    min_range_m: float = 0.25  # nearer cells are not reported (model choice: about the range FFT's DC bin)
    max_range_m: float = 62.5
    range_resolution_m: float = fmcw_range_resolution_m(614.4492e6)  # c / 2B of the chirp's bandwidth B
    azimuth_resolution_deg: float = 28.6  # ~ 2 / N rad for N virtual antennas half a wavelength apart
    elevation_resolution_deg: float = 38.2
    snr_ref_db: float = 35.0  # SNR of a 1 m^2 target 10 m away on boresight (the lumped radar equation)
    noise_floor_db: float = 0.0  # the receiver noise level on the sensor's own dB scale (noise_db column)
    cfar_threshold_db: float = 15.0  # detection: power over the CFAR noise estimate (the paper's 15 dB)
    cfar_guard_cells: int = 4  # range cells left out on either side of the cell under test
    cfar_window_cells: int = 8  # range cells averaged on either side for the noise estimate
    max_points: int = 16  # the strongest returns kept per frame
    false_alarms_per_frame: float = 0.05  # Poisson mean of spurious returns per frame
    diffuse_gamma_db: float = -15.0  # gamma of sigma0 = gamma cos(theta), m^2 per m^2 of surface
    specular_peak_db: float = 0.0  # rho: sigma0 of the specular lobe at normal incidence, m^2 per m^2
    specular_width_deg: float = 8.0  # the lobe's half-power half-width
    pixel_step: int = 2  # every step-th pixel in each direction, standing for its step x step block

    def __post_init__(self) -> None:
        positive = (
            "fov_azimuth_deg",
            "fov_elevation_deg",
            "max_range_m",
            "range_resolution_m",
            "azimuth_resolution_deg",
            "elevation_resolution_deg",
            "specular_width_deg",
        )
        for name in positive:
            value = getattr(self, name)
            if not (_is_number(value) and value > 0):
                raise SynthgenError(f"radar model {self.name}: {name} must be a positive number, got {value!r}")
        for name in ("fov_azimuth_deg", "fov_elevation_deg"):
            if getattr(self, name) > 180:
                raise SynthgenError(f"radar model {self.name}: {name} must be at most 180, got {getattr(self, name)}")
        for name in ("snr_ref_db", "noise_floor_db", "cfar_threshold_db", "diffuse_gamma_db", "specular_peak_db"):
            value = getattr(self, name)
            if not _is_number(value):
                raise SynthgenError(f"radar model {self.name}: {name} must be a number (dB), got {value!r}")
        if not (_is_number(self.min_range_m) and 0 <= self.min_range_m < self.max_range_m):
            raise SynthgenError(
                f"radar model {self.name}: need 0 <= min_range_m < max_range_m, "
                f"got {self.min_range_m!r} and {self.max_range_m!r}"
            )
        for name, least in (("cfar_guard_cells", 0), ("cfar_window_cells", 1), ("max_points", 1), ("pixel_step", 1)):
            value = getattr(self, name)
            if not (isinstance(value, int) and not isinstance(value, bool) and value >= least):
                raise SynthgenError(f"radar model {self.name}: {name} must be an integer >= {least}, got {value!r}")
        rate = self.false_alarms_per_frame
        if not (_is_number(rate) and rate >= 0):
            raise SynthgenError(f"radar model {self.name}: false_alarms_per_frame must be >= 0, got {rate!r}")

    def as_dict(self) -> dict[str, Any]:
        """The model as JSON-able numbers (what a dataset's JSON and manifest record)."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: Any, where: str = "radar model") -> RadarModel:
        """A mapping of fields, optionally ``preset: NAME`` as the base that the other keys override."""
        if not isinstance(data, dict):
            raise SynthgenError(f"{where} must be a mapping of radar model fields, not {type(data).__name__}")
        data = {str(k).replace("-", "_"): v for k, v in data.items()}
        base = preset(data.pop("preset")) if "preset" in data else cls()
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise SynthgenError(f"{where}: unknown key {unknown[0]!r} (known: preset, {', '.join(sorted(known))})")
        return dataclasses.replace(base, **data)

    @classmethod
    def from_yaml(cls, path: str | Path) -> RadarModel:
        data = read_yaml(path, "radar model file")
        data = {} if data is None else data
        if isinstance(data, dict) and "name" not in data:
            data = {**data, "name": Path(path).stem}  # a file's model is named after it, not its preset
        return cls.from_dict(data, where=f"radar model file {path}")


# Presets: the rig's AWR1843AOPEVM (paper, "Validation Datasets"). Numbers and where they come from:
# - Antenna on package: 3 TX x 4 RX, a 2-D virtual array (TX-RX pairs on a 3 x 4 grid, as the `xwr`
#   package's AWR1843AOP signal processing documents it). Angular resolution ~ 2 / N rad for N elements
#   half a wavelength apart: 4 -> 28.6 deg, 3 -> 38.2 deg. Which axis holds 4 elements is not confirmed
#   here; azimuth is given the finer one. TI's own tables for its other AoP parts list about 28-29 deg
#   azimuth resolution (e.g. IWRL6432AOP: 28 deg, dev.ti.com radar_toolbox reference designs overview).
# - Field of view +-60 deg in azimuth and elevation: the 8 dB beamwidth a public AWR1843AOP dataset
#   description gives. (A ~140 deg figure for the AoP antenna could not be confirmed; TI lists +-70 deg,
#   6 dB beamwidth, for the IWRL6432AOP.)
# - CFAR: the out-of-box demo's `cfarCfg -1 0 2 8 4 3 0 15 1`: along range, CASO (mode 2), 8 window
#   cells, 4 guard cells, 15 dB threshold (the paper's SNR cut-off too), peak grouping on.
# - snr_ref_db, the scattering terms and the false-alarm rate are model choices, not TI numbers: chosen
#   so that the demo terrain gives a handful of returns per frame, as the paper reports (Table 1).
PRESETS: dict[str, RadarModel] = {
    # TI mmWave demo visualizer's "best range" xWR18xx profile (xwr18xx_BestRange_UpdateRate_1.cfg, SDK
    # 3.6, as MATLAB's TI mmWave radar support reads it): bandwidth 614.45 MHz -> c / 2B = 0.2440 m range
    # resolution (MATLAB's 0.2441 m takes c = 3e8), 62.5 m maximum range (MATLAB's page lists 14.5 deg
    # azimuth resolution for the BOOST board's 8 azimuth antennas, 2 / 8 rad; the AoP board has 4).
    # These are RadarModel's defaults.
    "xwr18xx-aop": RadarModel(name="xwr18xx-aop"),
    # A short-range AWR1843AOP profile (100 MHz/us slope, 256 samples at 8 Msps: 32 us, B = 3.2 GHz ->
    # 0.0468 m; 9.593 m maximum unambiguous range, `cfarFovCfg -1 0 0 8.92`: detections up to 8.92 m),
    # from the same public AWR1843AOP dataset description.
    "xwr18xx-aop-short": RadarModel(
        name="xwr18xx-aop-short", range_resolution_m=fmcw_range_resolution_m(3.2e9), max_range_m=8.92, min_range_m=0.05
    ),
}
DEFAULT_PRESET = "xwr18xx-aop"


def preset(name: str) -> RadarModel:
    if name not in PRESETS:
        raise SynthgenError(f"unknown radar preset {name!r} (choose from {', '.join(PRESETS)}, or a .yaml file)")
    return PRESETS[name]


def load_model(spec: str | Path) -> RadarModel:
    """A preset's name or a YAML file's path (what ``--radar`` takes)."""
    text = str(spec)
    if text in PRESETS:
        return PRESETS[text]
    if text.endswith((".yaml", ".yml")) or Path(text).is_file():
        return RadarModel.from_yaml(text)
    return preset(text)


@functools.lru_cache(maxsize=16)
def camera_of(width: int, height: int, K: tuple[float, ...], distortion: Distortion = NO_DISTORTION) -> Intrinsics:
    """The Intrinsics of a K (row-major 3x3 tuple) at a size, built once (a distorted lens is checked on
    construction, which costs more than one simulation)."""
    if K[1] != 0.0 or K[3] != 0.0 or K[6:] != (0.0, 0.0, 1.0):
        raise ValueError(f"K must be [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] (no skew), got {K}")
    return Intrinsics(width, height, K[0], K[4], K[2], K[5], distortion=distortion)


@dataclass(frozen=True)
class _Geometry:
    """What a simulation needs of the camera at a pixel step, computed once per intrinsics."""

    pixels: np.ndarray  # flat indices of the sampled pixels
    rays: np.ndarray  # their rays scaled to d_z = 1, float32
    neighbours: np.ndarray  # 4 x len(pixels) flat indices: left, right, up, down (clamped at the border)
    neighbour_rays: np.ndarray  # 4 x len(pixels) x 3: the neighbours' rays
    solid_angle: np.ndarray  # step^2 |(dd/du x dd/dv) . d| at the sampled pixels


@functools.lru_cache(maxsize=8)
def _geometry(intr: Intrinsics, step: int) -> _Geometry:
    width, height = intr.width, intr.height
    us, vs = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    rays = rays_through(intr, us.ravel(), vs.ravel())
    sv, su = np.meshgrid(np.arange(step // 2, height, step), np.arange(step // 2, width, step), indexing="ij")
    sv, su = sv.ravel(), su.ravel()
    pixels = sv * width + su
    neighbours = np.stack(
        [
            sv * width + np.maximum(su - 1, 0),
            sv * width + np.minimum(su + 1, width - 1),
            np.maximum(sv - 1, 0) * width + su,
            np.minimum(sv + 1, height - 1) * width + su,
        ]
    )
    h = 0.5
    du = rays_through(intr, su + h, sv + 0.0) - rays_through(intr, su - h, sv + 0.0)
    dv = rays_through(intr, su + 0.0, sv + h) - rays_through(intr, su + 0.0, sv - h)
    solid = np.abs(np.einsum("ij,ij->i", np.cross(du, dv), rays[pixels])) * step * step
    rays = rays.astype(np.float32)
    return _Geometry(pixels, rays[pixels], neighbours, rays[neighbours], solid.astype(np.float32))


def _normals_at(depth: np.ndarray, valid: np.ndarray, g: _Geometry) -> np.ndarray:
    """Unit normals (facing the camera) at the sampled pixels from central differences of the
    camera-frame points of their 4-neighbours (one-sided at the border); NaN where one has no depth."""
    left, right, up, down = depth[g.neighbours][..., None] * g.neighbour_rays
    n = np.cross(down - up, right - left)
    n[~valid[g.neighbours].all(axis=0)] = np.nan
    with np.errstate(invalid="ignore", divide="ignore"):  # coincident neighbours: NaN, dropped
        n /= np.sqrt(np.einsum("ij,ij->i", n, n))[:, None]
    flip = np.einsum("ij,ij->i", n, g.rays) > 0
    n[flip] *= -1
    return n


def _valid_depth(depth: np.ndarray) -> np.ndarray:
    return np.isfinite(depth) & (depth > 0)


def normals_from_depth(depth: np.ndarray, K: np.ndarray, distortion: Distortion = NO_DISTORTION) -> np.ndarray:
    """H x W x 3 unit surface normals in the OpenCV camera frame, facing the camera, from planar depth
    through the camera's pixel rays; NaN where a 4-neighbour has no depth."""
    depth = np.asarray(depth, np.float32)
    height, width = depth.shape
    g = _geometry(camera_of(width, height, tuple(np.asarray(K, float).ravel()), distortion), 1)
    flat = depth.ravel()
    return _normals_at(flat, _valid_depth(flat), g).reshape(height, width, 3)


def _cells(model: RadarModel) -> tuple[int, int, int, int]:
    """(first range bin, range bins, azimuth bins either side of 0, elevation bins either side of 0)."""
    k0 = int(np.rint(model.min_range_m / model.range_resolution_m))
    k1 = int(np.rint(model.max_range_m / model.range_resolution_m))
    na = int(np.rint(model.fov_azimuth_deg / 2 / model.azimuth_resolution_deg))
    ne = int(np.rint(model.fov_elevation_deg / 2 / model.elevation_resolution_deg))
    return k0, k1 - k0 + 1, na, ne


def _caso_noise(power: np.ndarray, guard: int, window: int) -> np.ndarray:
    """CASO-CFAR noise estimate along axis 0: the smaller mean of the window cells on either side."""
    m = guard + window
    padded = np.pad(power, ((m, m), (0, 0), (0, 0)), constant_values=1.0)
    c = np.concatenate([np.zeros((1,) + power.shape[1:]), np.cumsum(padded, axis=0)])
    k = np.arange(power.shape[0])
    left = c[k + window] - c[k]
    right = c[k + 2 * m + 1] - c[k + m + guard + 1]
    return np.minimum(left, right) / window


def _local_max(power: np.ndarray) -> np.ndarray:
    """Whether each cell is the largest of its 3 x 3 x 3 neighbourhood (ties kept)."""
    peak = power
    for axis in range(power.ndim):
        pad = [(0, 0)] * power.ndim
        pad[axis] = (1, 1)
        p = np.pad(peak, pad, constant_values=-np.inf)
        n = power.shape[axis]
        peak = np.maximum(
            np.maximum(p.take(range(0, n), axis), p.take(range(1, n + 1), axis)), p.take(range(2, n + 2), axis)
        )
    return power >= peak


def _xyz(r: np.ndarray, az: np.ndarray, el: np.ndarray) -> np.ndarray:
    return np.stack([r * np.cos(el) * np.sin(az), r * np.cos(el) * np.cos(az), r * np.sin(el)], axis=-1)


def simulate(
    depth: np.ndarray,
    K: np.ndarray,
    normals: np.ndarray | None,
    model: RadarModel,
    T_cam_from_radar: np.ndarray | None,
    rng: np.random.Generator,
    distortion: Distortion = NO_DISTORTION,
    jitter: bool = True,
) -> np.ndarray:
    """One radar frame seen in a planar depth map (H x W metres; 0 or non-finite: no surface): N x 5
    float32 rows (x, y, z in metres in the radar frame, snr_db, noise_db), strongest first.

    ``normals``: H x W x 3 unit normals in the camera frame, or None to estimate them from the depth.
    ``T_cam_from_radar``: 4 x 4, p_cam = T p_radar (None: the rig's, ``T_CAM_FROM_RADAR``).
    ``jitter=False`` draws nothing: no noise, speckle, position jitter or false alarms (the geometry and
    the mean SNR the model predicts, which the tests check).
    """
    depth = np.asarray(depth, np.float32)
    height, width = depth.shape
    if normals is not None and np.shape(normals) != (height, width, 3):
        raise ValueError(f"normals must be {height} x {width} x 3 like the depth, got {np.shape(normals)}")
    intr = camera_of(width, height, tuple(np.asarray(K, float).ravel()), distortion)
    T = T_CAM_FROM_RADAR if T_cam_from_radar is None else np.asarray(T_cam_from_radar, np.float64)
    g = _geometry(intr, model.pixel_step)
    flat = depth.ravel()
    valid = _valid_depth(flat)
    z, d, solid = np.where(valid[g.pixels], flat[g.pixels], 0.0), g.rays, g.solid_angle
    if normals is None:
        n = _normals_at(flat, valid, g)
    else:
        n = np.asarray(normals, np.float32).reshape(-1, 3)[g.pixels]
    R, t = T[:3, :3].astype(np.float32), T[:3, 3].astype(np.float32)
    p = (z[:, None] * d - t) @ R  # radar frame: R^T (p_cam - t)
    r = np.sqrt(np.einsum("ij,ij->i", p, p))
    az = np.arctan2(p[:, 0], p[:, 1])
    el = np.arcsin(np.clip(p[:, 2] / np.maximum(r, 1e-9), -1, 1))
    k0, nr, na, ne = _cells(model)
    res_az, res_el = np.radians(model.azimuth_resolution_deg), np.radians(model.elevation_resolution_deg)
    kr = np.rint(r / model.range_resolution_m).astype(np.int64) - k0
    ka = np.rint(az / res_az).astype(np.int64) + na
    ke = np.rint(el / res_el).astype(np.int64) + ne
    half_az, half_el = np.radians(model.fov_azimuth_deg) / 2, np.radians(model.fov_elevation_deg) / 2
    inside = (
        valid[g.pixels]
        & (r >= model.min_range_m)
        & (r <= model.max_range_m)
        & (np.abs(az) <= half_az)
        & (np.abs(el) <= half_el)
        & np.isfinite(n[:, 0])
    )

    # incidence at the radar, and the patch's area from the camera's incidence
    n_radar = n @ R
    cos_radar = np.clip(-np.einsum("ij,ij->i", n_radar, p) / np.maximum(r, 1e-9), 0.0, 1.0)
    cos_cam = -np.einsum("ij,ij->i", n, d)
    area = z * z * solid / np.maximum(cos_cam, MIN_INCIDENCE_COS * np.sqrt(np.einsum("ij,ij->i", d, d)))
    lobe = np.log(0.5) / np.log(np.cos(np.radians(model.specular_width_deg)))
    sigma0 = 10 ** (model.diffuse_gamma_db / 10) * cos_radar + 10 ** (model.specular_peak_db / 10) * cos_radar**lobe
    power = np.where(inside, sigma0 * area / np.maximum(r, 1e-9) ** 4, 0.0)

    shape = (nr, 2 * na + 1, 2 * ne + 1)
    cells = nr * shape[1] * shape[2]
    cell = np.where(inside, (kr * shape[1] + ka) * shape[2] + ke, cells)  # patches outside: one extra cell
    scale = 10 ** (model.snr_ref_db / 10) * REFERENCE_RANGE_M**4
    signal = np.bincount(cell, weights=power, minlength=cells + 1)[:cells].reshape(shape) * scale
    if jitter:
        received = rng.exponential(size=shape) + signal * rng.exponential(size=shape)
    else:
        received = 1.0 + signal
    noise = _caso_noise(received, model.cfar_guard_cells, model.cfar_window_cells)
    snr = received / noise
    hits = (signal > 0) & (snr >= 10 ** (model.cfar_threshold_db / 10)) & _local_max(received)
    found = np.flatnonzero(hits.ravel())
    found = found[np.argsort(-snr.ravel()[found], kind="stable")][: model.max_points]

    rows = []
    for c in found:
        members = np.flatnonzero(cell == c)
        best = members[np.argmax(power[members])]
        rows.append((kr[best] + k0, az[best], el[best], snr.ravel()[c], noise.ravel()[c]))
    bins, azs, els, snrs, noises = (np.array(col, np.float64) for col in zip(*rows)) if rows else [np.zeros(0)] * 5
    ranges = bins * model.range_resolution_m
    if jitter:
        accuracy = 1.0 / (ANGLE_ACCURACY_K * np.sqrt(2.0 * snrs))  # in resolutions, at each return's SNR
        azs = azs + np.clip(rng.normal(size=len(azs)) * accuracy, -0.5, 0.5) * res_az
        els = els + np.clip(rng.normal(size=len(els)) * accuracy, -0.5, 0.5) * res_el
        count = rng.poisson(model.false_alarms_per_frame)
        ranges = np.concatenate([ranges, rng.integers(k0, k0 + nr, count) * model.range_resolution_m])
        azs = np.concatenate([azs, rng.uniform(-half_az, half_az, count)])
        els = np.concatenate([els, rng.uniform(-half_el, half_el, count)])
        snrs = np.concatenate([snrs, 10 ** ((model.cfar_threshold_db + rng.exponential(1.0, count)) / 10)])
        noises = np.concatenate([noises, np.ones(count)])
    ranges = np.clip(ranges, model.min_range_m, model.max_range_m)
    out = np.column_stack(
        [
            _xyz(ranges, np.clip(azs, -half_az, half_az), np.clip(els, -half_el, half_el)),
            10 * np.log10(snrs),
            model.noise_floor_db + 10 * np.log10(noises),
        ]
    ).astype(np.float32)
    return out[np.argsort(-out[:, 3], kind="stable")][: model.max_points]


# Radar over time: returns of earlier frames of a sequence carried into the current frame's radar frame.


def T_world_from_radar(T_world_from_cam: np.ndarray, T_cam_from_radar: np.ndarray) -> np.ndarray:
    """The radar's pose in the world: T_world_from_cam @ T_cam_from_radar (the rig is rigid)."""
    return np.asarray(T_world_from_cam, np.float64) @ np.asarray(T_cam_from_radar, np.float64)


def T_radar_cur_from_radar_i(
    T_world_from_cam_cur: np.ndarray, T_world_from_cam_i: np.ndarray, T_cam_from_radar: np.ndarray
) -> np.ndarray:
    """Frame i's radar frame into the current frame's: inv(T_world_from_radar_cur) @ T_world_from_radar_i."""
    T_world_from_radar_cur = T_world_from_radar(T_world_from_cam_cur, T_cam_from_radar)
    return np.linalg.inv(T_world_from_radar_cur) @ T_world_from_radar(T_world_from_cam_i, T_cam_from_radar)


def accumulate(
    returns: list[np.ndarray],
    T_world_from_cam: list[np.ndarray] | np.ndarray,
    T_cam_from_radar: np.ndarray = T_CAM_FROM_RADAR,
    current: int = -1,
) -> list[np.ndarray]:
    """The returns of several frames, each N_i x C (x y z in its own radar frame, then snr_db, noise_db...),
    moved into the radar frame of frame ``current`` through the camera poses (T_world_from_cam, OpenCV
    axes) and the rig's extrinsics: p_cur = T_radar_cur_from_radar_i p_i. The other columns are kept;
    one float64 array per frame (no rounding to the stored float32), in the order given (``project_radar``
    takes the list as it is)."""
    poses = [np.asarray(T, np.float64) for T in T_world_from_cam]
    if len(poses) != len(returns):
        raise ValueError(f"{len(returns)} frames of returns but {len(poses)} poses")
    out = []
    for rows, T_world_from_cam_i in zip(returns, poses):
        moved = np.array(rows, np.float64)
        T = T_radar_cur_from_radar_i(poses[current], T_world_from_cam_i, T_cam_from_radar)
        moved[:, :3] = moved[:, :3] @ T[:3, :3].T + T[:3, 3]
        out.append(moved)
    return out


RADAR_STREAM = 0x52414452  # "RADR": each sample's radar draws from its own stream, apart from its poses'


@dataclass(frozen=True)
class RadarConfig(Group):
    """A job's radar settings: its model (a preset or YAML file) and T_cam_from_radar (16 numbers row-major)."""

    KEYS: ClassVar[dict[str, str]] = {"model": "radar", "extrinsics": "radar_extrinsics"}

    model: str | None = None  # None: no radar
    extrinsics: tuple[float, ...] | None = None  # None: the rig's default mount

    @staticmethod
    def add_arguments(p: argparse._ActionsContainer) -> None:
        p.add_argument(
            "--radar",
            metavar="PRESET|FILE.yaml",
            help="simulate the radar's returns for every sample (<key>.radar.npy): a preset (xwr18xx-aop, "
            "xwr18xx-aop-short) or a model file; see docs/radar.md",
        )
        p.add_argument(
            "--radar-extrinsics",
            type=float,
            nargs=16,
            metavar="T",
            help="with --radar: T_cam_from_radar, 16 numbers row-major (default: the paper's rig)",
        )

    def load(self) -> tuple[RadarModel, np.ndarray] | None:
        """The model and T_cam_from_radar a job simulates with (None: no radar), checked."""
        return MOUNT.model_and_mount(self.model, self.extrinsics, load_model, "PRESET|FILE.yaml")

    def check(self, job: JobFacts) -> None:
        """The model, the mount, and a camera it can read: each frame's depth is seen from one pose."""
        self.load()
        effects = job.effects
        if self.model is not None and effects is not None and effects.readout_time_s is not None:
            raise SynthgenError(
                f"--radar reads each frame's depth as seen from one pose, but camera effects {effects.name} have a "
                "rolling shutter (readout_time_s): leave the radar out or the readout"
            )

    def record(self, settings: dict[str, Any], job: JobFacts) -> None:
        """Its entries of the job's record: what the returns depend on, the model's numbers (not the name of
        its file); none without a radar."""
        MOUNT.record(settings, self.load())

    def sensor(self, seed: int, job: JobFacts) -> SimulatedRadar | None:
        loaded = self.load()
        return None if loaded is None else SimulatedRadar(loaded[0], loaded[1], seed)


@dataclass(frozen=True)
class SimulatedRadar:
    """A job's radar (``--radar``): each sample's returns are drawn from (seed, index) alone, so they are
    the same whatever the workers, like the sample itself."""

    model: RadarModel
    T_cam_from_radar: np.ndarray
    seed: int
    key: ClassVar[str] = "radar"
    casts_rays: ClassVar[bool] = False

    def record(self) -> dict[str, Any]:
        """The model and extrinsics, as the manifest and every sample's JSON state them."""
        return {"model": self.model.as_dict(), "T_cam_from_radar": self.T_cam_from_radar.tolist()}

    def returns(self, index: int, depth: np.ndarray, normal: np.ndarray | None, intr: Intrinsics) -> np.ndarray:
        rng = np.random.default_rng([self.seed, index, 0, RADAR_STREAM])
        return simulate(depth, intr.K, normal, self.model, self.T_cam_from_radar, rng, distortion=intr.distortion)

    def members(self, capture: Capture) -> tuple[dict[str, Any], dict[str, Any]]:
        """The frame's returns, from its depth and normals as the camera saw them."""
        returns = self.returns(capture.index, capture.depth, capture.frame.normal, capture.intr)
        return {"radar.npy": returns}, {**self.record(), "returns": len(returns)}
