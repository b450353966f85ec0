"""A real camera's effects on an ideal render (``--camera-effects FILE.yaml``): numpy and OpenCV only.

The render is an ideal camera's 8-bit sRGB image. ``CameraEffects.apply`` turns it into what a real
camera would have written, in this order (each step optional):

1. back to linear light (the render's sRGB decoded); with an ``exposure_time_s`` and the frame's depth
   and motion, motion blur there (``synthgen.camera.motionblur``: the linear image averaged along each
   pixel's flow over the exposure, depth kept at the exposure's middle instant);
2. exposure: times 2^EV; white balance: times a gain per channel;
3. vignetting: times V(r) = 1 + k1 r^2 + k2 r^4 + k3 r^6, r the pixel's radius in the distorted image's
   normalised coordinates ((u - cx) / fx, (v - cy) / fy): what is measured on the image, no lens model
   needed; or ``cos4``: cos^4 of the angle between the pixel's ray (through the lens model) and the axis;
4. sensor noise, Poisson-Gaussian in linear light (Foi et al., "Practical Poissonian-Gaussian noise
   modeling and fitting for single-image raw-data", IEEE TIP 2008): y = x + sqrt(a x + b) z, z ~ N(0, 1)
   (``standard_normal``: 8-bit uniforms through the inverse normal CDF),
   a = ``noise_gain`` (variance per unit signal: 1 / the electrons of full scale), b = ``read_noise``^2;
   the Gaussian form of the Poisson term (its variance exact; its shape exact within a few per cent of a
   sigma above ~20 electrons, where every camera here works), then clipped to [0, 1] (saturation);
5. the camera's response (``srgb``, ``gamma`` or a measured ``response_table``), then 8-bit quantisation
   (``encode_8bit``: sRGB and gammas evaluated per pixel in float32, rounded to the nearest code; a
   table by one lookup, linear quantised to 16 bits, then the 8-bit code of the response there);
6. optical blur: a Gaussian of ``blur_sigma_px`` or a measured ``psf`` (on the 8-bit image, as the
   issue orders it: after the noise, which it therefore smooths too, as a camera's own processing does);
7. JPEG at ``jpeg_quality`` (OpenCV's libjpeg, 4:2:0), decoded again: the sample's rgb member stays a
   lossless PNG of the JPEG-decoded pixels.

Every parameter is a value or a ``[lo, hi]`` range drawn uniformly per sample from the sample's own
stream, ``default_rng([seed, index, 0, CAMFX_STREAM])`` (every sensor's scheme), so a dataset stays the same
whatever the workers; every drawn value goes into the sample's JSON (``camera_effects``).
"""

from __future__ import annotations

import dataclasses
import functools
import statistics
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from synthgen.camera.model import Distortion, Intrinsics, rays_through
from synthgen.camera.motion import ROW_TIMES, FrameMotion, constant_velocity, horizontal_velocity
from synthgen.camera.motionblur import BlurResult, motion_blur
from synthgen.errors import SynthgenError
from synthgen.yamlfile import read_yaml

CAMFX_STREAM = 0x43414D58  # "CAMX": each sample's camera effects draw from their own stream
RESPONSES = ("srgb", "gamma", "table")
LUT_LEVELS = 65536  # a measured response table: linear light quantised to 16 bits, then its 8-bit code
NORMAL_LEVELS = 256  # the noise's normal deviates: 8-bit uniforms through the inverse normal CDF
STRIP_ROWS = 64  # the linear steps run 64 rows at a time (measured: 32 and 64 fastest, 8 and 480 slowest)
SRGB_TOE = 0.0031308  # IEC 61966-2-1: linear light at or below it is encoded by the straight segment

Param = float | tuple[float, float]  # a value, or a range drawn per sample


# ---------------------------------------------------------------------------------------------- transfer
def srgb_to_linear(v: np.ndarray) -> np.ndarray:
    """IEC 61966-2-1 decoding of values in [0, 1]."""
    v = np.asarray(v, dtype=np.float64)
    return np.where(v <= 0.04045, v / 12.92, ((v + 0.055) / 1.055) ** 2.4)


def linear_to_srgb(x: np.ndarray) -> np.ndarray:
    """IEC 61966-2-1 encoding of linear values in [0, 1]."""
    x = np.clip(np.asarray(x, dtype=np.float64), 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * x ** (1 / 2.4) - 0.055)


SRGB_DECODE = srgb_to_linear(np.arange(256) / 255.0).astype(np.float32)  # 8-bit sRGB code -> linear


@dataclass(frozen=True)
class Response:
    """A camera response: linear light in [0, 1] -> encoded value in [0, 1]."""

    kind: str = "srgb"
    gamma: float = 2.2
    table: tuple[tuple[float, float], ...] = ()  # (linear, encoded) points, both rising

    def encode(self, x: np.ndarray) -> np.ndarray:
        x = np.clip(np.asarray(x, dtype=np.float64), 0.0, 1.0)
        if self.kind == "srgb":
            return linear_to_srgb(x)
        if self.kind == "gamma":
            return x ** (1.0 / self.gamma)
        t = np.asarray(self.table, dtype=np.float64)
        return np.interp(x, t[:, 0], t[:, 1])

    def decode(self, v: np.ndarray) -> np.ndarray:
        v = np.clip(np.asarray(v, dtype=np.float64), 0.0, 1.0)
        if self.kind == "srgb":
            return srgb_to_linear(v)
        if self.kind == "gamma":
            return v**self.gamma
        t = np.asarray(self.table, dtype=np.float64)
        return np.interp(v, t[:, 1], t[:, 0])

    def as_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"kind": self.kind}
        if self.kind == "gamma":
            out["gamma"] = self.gamma
        if self.kind == "table":
            out["table"] = [list(p) for p in self.table]
        return out


def _codes(response: Response, index: np.ndarray) -> np.ndarray:
    """The 8-bit code of the response at 16-bit linear levels ``index``."""
    x = np.asarray(index, dtype=np.float64) / (LUT_LEVELS - 1)
    return np.clip(np.rint(255.0 * response.encode(x)), 0, 255).astype(np.uint8)


LUT_WINDOW = 3  # levels either side of a step of the staircase that ``_lut`` evaluates exactly


@functools.lru_cache(maxsize=32)
def _lut(response: Response) -> np.ndarray:
    """16-bit linear -> 8-bit code of the response: response and quantisation in one lookup.

    Every entry is ``_codes`` of its level, but only the levels near the table's 255 steps are
    evaluated: the response rises, so the table is a staircase, and code k starts where the response
    reaches (k - 1/2) / 255, at the level its inverse gives (to a rounding error, far under the window):
    a tenth of the cost of evaluating all 65536 levels. ``encode_8bit`` looks measured tables up here
    (sRGB and gammas it evaluates per pixel); any rising response works."""
    start = response.decode((np.arange(1, 256) - 0.5) / 255.0) * (LUT_LEVELS - 1)
    start = np.clip(np.ceil(start), 0, LUT_LEVELS).astype(np.int64)
    steps = np.diff(np.concatenate([[0], start, [LUT_LEVELS]]))  # code k from start[k - 1] on
    lut = np.repeat(np.arange(256, dtype=np.uint8), steps)
    near = np.unique(np.clip(start[:, None] + np.arange(-LUT_WINDOW, LUT_WINDOW + 1), 0, LUT_LEVELS - 1))
    lut[near] = _codes(response, near)
    return lut


# ------------------------------------------------------------------------------------------------ presets
# ISO -> (noise_gain a, read_noise sqrt(b)) in linear units of full scale, for a sensor of FULL_WELL_E
# electrons at base ISO and READ_E electrons of read noise: at k times the base ISO full scale holds
# FULL_WELL_E / k electrons, so a = k / FULL_WELL_E and read noise = k READ_E / FULL_WELL_E.
def iso_table(full_well_e: float, read_e: float, base_iso: float, isos: tuple[float, ...]) -> dict[float, tuple]:
    return {float(iso): (iso / base_iso / full_well_e, iso / base_iso * read_e / full_well_e) for iso in isos}


# Sony Pregius IMX296-class sensor (3.45 um pixels, global shutter) behind the FLIR FFY-U3-16S2C.
# ASSUMPTIONS, not a measured datasheet of this camera: about 10,000 e- full well and 2.2 e- read noise
# (the order FLIR's EMVA 1288 tables give for 3.45 um Pregius sensors; the camera's own EMVA sheet was not
# at hand). The camera model is the paper's ("a FLIR FFY-U3-16S2C-S global shutter camera with a maximum
# 1.6 MP resolution", Validation Datasets, in Job et al., "Radar Meets Vision: Robustifying Monocular Metric
# Depth Prediction for Mobile Robotics", ETH Zurich ASL).
FLIR_ISO = iso_table(10_000.0, 2.2, 100.0, (100, 200, 400, 800, 1600))
# DJI Mini 2: 1/2.3" 12 MP CMOS (DJI's specifications; the paper: "a DJI Mini 2 MAV equipped with a 12 MP
# RGB camera"), ISO 100-3200 for photos (DJI's specifications), JPEG. ASSUMPTIONS: 1.55 um pixels of about
# 4,500 e- full well and 2.5 e- read noise at base ISO (typical of 1/2.3" 12 MP sensors, not measured),
# JPEG quality 90-95 (DJI's "fine" JPEGs; not published), mild vignetting and blur (not measured).
DJI_ISO = iso_table(4_500.0, 2.5, 100.0, (100, 200, 400, 800, 1600, 3200))
ISO_TABLES = {"flir-ffy-u3-16s2c": FLIR_ISO, "dji-mini-2": DJI_ISO}
GENERIC_ISO = FLIR_ISO  # what ``iso`` means in a model without a preset


def _iso_noise(table: dict[float, tuple], iso: float) -> tuple[float, float]:
    """(a, read noise) at an ISO: log-log interpolation of the table, clamped at its ends."""
    isos = np.array(sorted(table))
    logs = np.log([table[i] for i in isos])
    x = np.log(np.clip(iso, isos[0], isos[-1]))
    return float(np.exp(np.interp(x, np.log(isos), logs[:, 0]))), float(np.exp(np.interp(x, np.log(isos), logs[:, 1])))


# ------------------------------------------------------------------------------------------------- model
FIELDS_DOC = {
    "preset": "a preset to start from (flir-ffy-u3-16s2c, dji-mini-2); the other keys override it",
    "exposure_ev": "exposure change in stops (linear light x 2^EV)",
    "white_balance": "gains of R, G, B in linear light",
    "vignetting": "[k1, k2, k3]: V(r) = 1 + k1 r^2 + k2 r^4 + k3 r^6, r the distorted normalised radius; or cos4",
    "noise_gain": "a of the Poisson-Gaussian law var = a x + b (linear light, full scale 1)",
    "read_noise": "sqrt(b): the read noise's standard deviation in linear light",
    "iso": "instead of noise_gain and read_noise: the ISO of the preset's table",
    "response": "srgb, gamma or table",
    "gamma": "with response gamma: encoded = linear^(1/gamma)",
    "response_table": "with response table: [[linear, encoded], ...], both rising from 0 to 1",
    "blur_sigma_px": "Gaussian optical blur, pixels",
    "psf": "a measured point spread function: a 2-D list or a .npy file (normalised to sum 1)",
    "jpeg_quality": "JPEG quality 1-100 (the rgb member stays PNG: the JPEG's decoded pixels)",
    "exposure_time_s": "motion blur: the exposure time, s (stills blur with speed_mps; sequence frames along the path)",
    "readout_time_s": "rolling shutter: first row to the row after the last, s",
    "speed_mps": "a still's level speed during the exposure, m/s (its heading drawn per sample)",
    "frame_rate_hz": "a still camera's frame rate: readout and exposure must fit in its interval",
}


@dataclass(frozen=True)
class CameraEffects:
    """A camera model: every field None (or empty) is an effect left out."""

    name: str = "custom"
    exposure_ev: Param | None = None
    white_balance: tuple[Param, Param, Param] | None = None
    vignetting: tuple[Param, ...] | str | None = None  # coefficients, or "cos4"
    noise_gain: Param | None = None
    read_noise: Param | None = None
    iso: Param | None = None
    iso_table: str | None = None  # which preset's table ``iso`` reads (None: the generic one)
    response: str = "srgb"
    gamma: Param = 2.2
    response_table: tuple[tuple[float, float], ...] = ()
    blur_sigma_px: Param | None = None
    psf: tuple[tuple[float, ...], ...] | None = None
    jpeg_quality: Param | None = None
    # The camera's motion within a frame (synthgen.camera.motion): motion blur over the exposure time, a rolling
    # shutter's rows over the readout time; a still moves at ``speed_mps`` (level, heading drawn per
    # sample), a sequence frame as its trajectory does. ``frame_rate_hz``: a still camera's frame
    # interval, which the readout and the exposure must fit in (a sequence's is its --rate).
    exposure_time_s: Param | None = None
    readout_time_s: Param | None = None
    speed_mps: Param | None = None
    frame_rate_hz: float | None = None

    def __post_init__(self) -> None:
        where = f"camera effects {self.name}"
        if self.exposure_ev is not None:
            _check_param(where, "exposure_ev", self.exposure_ev, signed=True)
        if self.white_balance is not None:
            if len(self.white_balance) != 3:
                raise SynthgenError(f"{where}: white_balance takes 3 gains (R, G, B), got {len(self.white_balance)}")
            for gain in self.white_balance:
                _check_param(where, "white_balance", gain, positive=True)
        if isinstance(self.vignetting, str):
            if self.vignetting != "cos4":
                raise SynthgenError(f"{where}: vignetting must be cos4 or coefficients, got {self.vignetting!r}")
        elif self.vignetting is not None:
            if not 1 <= len(self.vignetting) <= 3:
                raise SynthgenError(f"{where}: vignetting takes 1-3 coefficients k1 k2 k3, got {len(self.vignetting)}")
            for k in self.vignetting:
                _check_param(where, "vignetting", k, signed=True)
        for name in ("noise_gain", "read_noise", "blur_sigma_px"):
            value = getattr(self, name)
            if value is not None:
                _check_param(where, name, value)
        if self.iso is not None:
            _check_param(where, "iso", self.iso, positive=True)
            if self.noise_gain is not None or self.read_noise is not None:
                raise SynthgenError(f"{where}: give iso or noise_gain/read_noise, not both")
        if self.iso_table is not None and self.iso_table not in ISO_TABLES:
            raise SynthgenError(f"{where}: no ISO table {self.iso_table!r} (known: {', '.join(ISO_TABLES)})")
        if self.response not in RESPONSES:
            raise SynthgenError(f"{where}: response must be one of {', '.join(RESPONSES)}, got {self.response!r}")
        _check_param(where, "gamma", self.gamma, positive=True)
        if self.response == "table":
            _check_table(where, self.response_table)
        elif self.response_table:
            raise SynthgenError(f"{where}: response_table needs response: table")
        if self.psf is not None:
            if self.blur_sigma_px is not None:
                raise SynthgenError(f"{where}: give blur_sigma_px or psf, not both")
            psf = np.asarray(self.psf, dtype=np.float64)
            if psf.ndim != 2 or psf.size == 0 or not np.isfinite(psf).all():
                raise SynthgenError(f"{where}: psf must be a 2-D array of finite numbers, got shape {psf.shape}")
            if (psf < 0).any() or psf.sum() <= 0:
                raise SynthgenError(f"{where}: psf must be non-negative with a positive sum (a negative value)")
        if self.jpeg_quality is not None:
            _check_param(where, "jpeg_quality", self.jpeg_quality, positive=True)
            lo, hi = _bounds(self.jpeg_quality)
            if not 1 <= lo <= hi <= 100:
                raise SynthgenError(f"{where}: jpeg_quality must be in 1-100, got {self.jpeg_quality!r}")
        for name in ("exposure_time_s", "readout_time_s", "speed_mps"):
            value = getattr(self, name)
            if value is not None:
                _check_param(where, name, value)
        if self.frame_rate_hz is not None:
            _check_param(where, "frame_rate_hz", self.frame_rate_hz, positive=True)
            self.check_frame_interval(1.0 / float(self.frame_rate_hz), f"frame_rate_hz {self.frame_rate_hz:g}")

    def check_frame_interval(self, interval_s: float, what: str) -> None:
        """One line if the readout or the exposure does not fit in a frame interval of ``interval_s``."""
        where = f"camera effects {self.name}"
        for name in ("readout_time_s", "exposure_time_s"):
            value = getattr(self, name)
            if value is not None and _bounds(value)[1] > interval_s:
                raise SynthgenError(
                    f"{where}: {name} {_bounds(value)[1]:g} s is longer than the frame interval "
                    f"{interval_s:g} s ({what})"
                )

    @property
    def moves(self) -> bool:
        """Whether the camera's motion within a frame matters (motion blur or a rolling shutter)."""
        return self.exposure_time_s is not None or self.readout_time_s is not None

    # -- (de)serialisation
    def as_dict(self) -> dict[str, Any]:
        """The model as JSON-able values (what the manifest and the settings record)."""
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if value is None or (f.name == "response_table" and not value):
                continue
            out[f.name] = _jsonable(value)
        return out

    @classmethod
    def from_dict(cls, data: Any, where: str = "camera effects") -> CameraEffects:
        if not isinstance(data, dict):
            raise SynthgenError(f"{where} must be a mapping of camera effects, not {type(data).__name__}")
        data = {str(k).replace("-", "_"): v for k, v in data.items()}
        base = preset(str(data.pop("preset"))) if "preset" in data else cls()
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise SynthgenError(
                f"{where}: unknown key {unknown[0]!r} (known: {', '.join(['preset', *sorted(known - {'iso_table'})])})"
            )
        values: dict[str, Any] = {}
        for key, value in data.items():
            try:
                values[key] = _parse(key, value, where)
            except (TypeError, ValueError):
                raise SynthgenError(f"{where}: {key} has the wrong form: {value!r}") from None
        if "iso" in values and base.iso is None:  # a preset's ISO replaces its fixed noise figures
            values.setdefault("noise_gain", None)
            values.setdefault("read_noise", None)
        if ("noise_gain" in values or "read_noise" in values) and "iso" not in values:
            values["iso"] = None
        if "blur_sigma_px" in values and "psf" not in values:
            values["psf"] = None
        if "psf" in values and "blur_sigma_px" not in values:
            values["blur_sigma_px"] = None
        try:
            return dataclasses.replace(base, **values)
        except TypeError as exc:
            raise SynthgenError(f"{where}: {exc}") from None

    @classmethod
    def from_yaml(cls, path: str | Path) -> CameraEffects:
        data = read_yaml(path, "camera effects file")
        data = {} if data is None else data
        if isinstance(data, dict) and "name" not in data:
            data = {**data, "name": Path(path).stem}
        return cls.from_dict(data, where=f"camera effects file {path}")

    # -- per sample
    @property
    def changes_pixels_linearly(self) -> bool:
        """Whether the linear-light stage does anything (else the render's sRGB bytes go straight on)."""
        return (
            self.exposure_ev is not None
            or self.white_balance is not None
            or self.vignetting is not None
            or self.noise_gain is not None
            or self.read_noise is not None
            or self.iso is not None
            or self.response != "srgb"
        )

    def draw(self, rng: np.random.Generator) -> Drawn:
        """This sample's values: every range drawn, in one fixed order, from ``rng``."""

        def d(p: Param) -> float:
            lo, hi = _bounds(p)
            u = float(rng.uniform())  # one draw per parameter, ranges or not: a fixed order of draws
            return lo + (hi - lo) * u

        ev = d(self.exposure_ev) if self.exposure_ev is not None else None
        wb = tuple(d(g) for g in self.white_balance) if self.white_balance is not None else None
        vig: tuple[float, ...] | str | None
        if isinstance(self.vignetting, str) or self.vignetting is None:
            vig = self.vignetting
        else:
            vig = tuple(d(k) for k in self.vignetting)
        iso = d(self.iso) if self.iso is not None else None
        a = d(self.noise_gain) if self.noise_gain is not None else None
        r = d(self.read_noise) if self.read_noise is not None else None
        if iso is not None:
            a, r = _iso_noise(ISO_TABLES.get(self.iso_table or "", GENERIC_ISO), iso)
        gamma = d(self.gamma)
        response = Response(self.response, gamma, self.response_table)
        sigma = d(self.blur_sigma_px) if self.blur_sigma_px is not None else None
        q = int(round(d(self.jpeg_quality))) if self.jpeg_quality is not None else None
        # Drawn after the others, so that the draws of an effects file without them stay as they were.
        exposure = d(self.exposure_time_s) if self.exposure_time_s is not None else None
        readout = d(self.readout_time_s) if self.readout_time_s is not None else None
        velocity = None
        if self.speed_mps is not None:
            speed = d(self.speed_mps)
            heading = 2.0 * np.pi * float(rng.uniform())
            vx, vy, vz = (float(x) for x in horizontal_velocity(speed, heading))
            velocity = (vx, vy, vz)
        return Drawn(ev, wb, vig, iso, a, r, response, sigma, self.psf, q, exposure, readout, velocity)

    def drawn(self, seed: int, index: int) -> Drawn:
        """Sample ``index``'s values (the same ``apply`` draws: what the renderer needs beforehand)."""
        return self.draw(self.rng(seed, index))

    def rng(self, seed: int, index: int) -> np.random.Generator:
        return np.random.default_rng([seed, index, 0, CAMFX_STREAM])

    def apply(
        self,
        rgb: np.ndarray,
        intr: Intrinsics,
        seed: int,
        index: int,
        depth: np.ndarray | None = None,
        motion: FrameMotion | None = None,
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """(the camera's image, the drawn values for the sample's JSON) of sample ``index``'s render.

        With the frame's planar ``depth`` and the camera's ``motion`` around the render's instant, a drawn
        exposure time blurs the image (``synthgen.camera.motionblur``; the JSON gets ``motion_blur_px``)."""
        rng = self.rng(seed, index)
        drawn = self.draw(rng)
        linear = self.changes_pixels_linearly or drawn.blurs(depth, motion)
        out, blurred = drawn.apply_blurred(rgb, intr, rng, linear=linear, depth=depth, motion=motion)
        meta = drawn.as_dict()
        if blurred is not None:
            meta["motion_blur_px"] = blurred.record()
        return out, meta


@dataclass(frozen=True)
class Drawn:
    """One sample's camera: every value fixed."""

    exposure_ev: float | None
    white_balance: tuple[float, ...] | None
    vignetting: tuple[float, ...] | str | None
    iso: float | None
    noise_gain: float | None
    read_noise: float | None
    response: Response
    blur_sigma_px: float | None
    psf: tuple[tuple[float, ...], ...] | None
    jpeg_quality: int | None
    exposure_time_s: float | None = None
    readout_time_s: float | None = None
    velocity_world: tuple[float, float, float] | None = None  # a still's (m/s); None: a sequence's trajectory

    def as_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if f.name == "response":
                out["response"] = value.as_dict()
            elif f.name == "psf":
                if value is not None:
                    out["psf_shape"] = list(np.asarray(value).shape)
            elif value is not None:
                out[f.name] = _jsonable(value)
        if self.readout_time_s is not None:  # when each row was exposed (synthgen.camera.rolling)
            out["row_times"] = ROW_TIMES
        return out

    def gains(self) -> np.ndarray:
        """Linear-light gain per channel: exposure times white balance."""
        g = np.ones(3)
        if self.exposure_ev is not None:
            g *= 2.0**self.exposure_ev
        if self.white_balance is not None:
            g *= np.asarray(self.white_balance)
        return g

    def linear_stage(
        self, lin: np.ndarray, intr: Intrinsics, rng: np.random.Generator | None, gains_applied: bool = False
    ) -> np.ndarray:
        """Exposure, white balance, vignetting and noise on HxWx3 float32 linear light (not clipped; in place)."""
        self._sensor(lin, intr, rng, None, None, gains_applied)
        return lin

    def _sensor(
        self,
        src: np.ndarray,
        intr: Intrinsics,
        rng: np.random.Generator | None,
        decode: np.ndarray | None,
        response: Response | None,
        gains_applied: bool = False,
    ) -> np.ndarray:
        """The linear steps, ``STRIP_ROWS`` rows at a time (each strip's buffers stay in the core's cache
        through all of them): ``src`` is an 8-bit image decoded by the 1x256x3 table ``decode`` (which
        holds the gains), or float32 linear light, overwritten. Returns the 8-bit codes of ``response``,
        or without one the linear light (``src``). The noise's deviates are drawn for the whole image
        first, in its pixel order: the strips change the cost, not the values."""
        import cv2

        h, w = src.shape[:2]
        vig = None if self.vignetting is None else _vignetting_map3(intr, self.vignetting)
        g = self.gains().astype(np.float32)
        gains = None if gains_applied or decode is not None or np.all(g == 1) else g
        a = np.float32(self.noise_gain or 0.0)
        b = (self.read_noise or 0.0) ** 2
        bits = noise_bits(rng, src.shape) if rng is not None and (a > 0 or b > 0) else None
        rows = min(h, STRIP_ROWS)
        buf = np.empty((rows, w, 3), np.float32) if decode is not None else None
        if bits is not None:
            z_buf, sd_buf = np.empty((2, rows, w, 3), np.float32)
            b_buf = np.full((rows, w, 3), b, np.float32)
        out = src if response is None else np.empty((h, w, 3), np.uint8)
        for r0 in range(0, h, STRIP_ROWS):
            r = slice(r0, min(h, r0 + STRIP_ROWS))
            m = r.stop - r0
            if buf is None:
                lin = src[r]
            else:
                assert decode is not None
                lin = cv2.LUT(src[r], decode, dst=buf[:m])  # decode x gains
            if vig is not None:
                # One map per channel: numpy broadcasting an HxWx1 map runs some 15 times slower.
                cv2.multiply(lin, vig[r], dst=lin)
            if gains is not None:
                np.multiply(lin, gains, out=lin)
            if bits is not None:
                z = cv2.LUT(bits[r], normal_table(), dst=z_buf[:m])
                # sd = sqrt(a x + b) (light x >= 0: the decode, gains, vignetting and motion blur are
                # not negative), then x + sd z in one pass: OpenCV's products and sums are IEEE single
                # precision as numpy's, in a half to a tenth of the time
                sd = cv2.scaleAdd(lin, float(a), b_buf[:m], dst=sd_buf[:m])
                cv2.sqrt(sd, dst=sd)
                cv2.accumulateProduct(sd, z, lin)
            if response is not None:
                encode_8bit(lin, response, out=out[r])
        return out

    def still_motion(self, T_local_from_cam: np.ndarray) -> FrameMotion | None:
        """A still's motion within its frame: the pose ``T_local_from_cam`` moving at the drawn
        ``velocity_world``; None without one (no ``speed_mps``: the still does not move)."""
        if self.velocity_world is None:
            return None
        return constant_velocity(T_local_from_cam, np.asarray(self.velocity_world))

    def blurs(self, depth: np.ndarray | None, motion: FrameMotion | None) -> bool:
        """Whether this sample's image gets motion blur: an exposure time, and the frame's depth and motion."""
        return depth is not None and motion is not None and bool(self.exposure_time_s)

    def apply(
        self,
        rgb: np.ndarray,
        intr: Intrinsics,
        rng: np.random.Generator,
        linear: bool = True,
        depth: np.ndarray | None = None,
        motion: FrameMotion | None = None,
    ) -> np.ndarray:
        return self.apply_blurred(rgb, intr, rng, linear, depth, motion)[0]

    def apply_blurred(
        self,
        rgb: np.ndarray,
        intr: Intrinsics,
        rng: np.random.Generator,
        linear: bool = True,
        depth: np.ndarray | None = None,
        motion: FrameMotion | None = None,
    ) -> tuple[np.ndarray, BlurResult | None]:
        """The camera's image, and its motion blur (None where there is none). Motion blur is the first
        thing in linear light: the optics integrate the scene over the exposure before the sensor's
        gains, vignetting and noise (the gains, per channel, commute with it and are applied before)."""
        import cv2  # here: settings (and the CLI's start-up) read this module without OpenCV

        out = rgb
        blurred = None
        if linear:
            decode = (SRGB_DECODE[:, None] * self.gains()[None, :]).astype(np.float32)[None]
            if self.blurs(depth, motion):
                assert depth is not None and motion is not None and self.exposure_time_s is not None
                lin: np.ndarray = cv2.LUT(rgb, decode)  # decode x gains
                blurred = motion_blur(lin, depth, intr, motion, self.exposure_time_s, self.readout_time_s)
                out = self._sensor(blurred.image, intr, rng, None, self.response, gains_applied=True)
            else:
                out = self._sensor(rgb, intr, rng, decode, self.response)
        out = blur(out, self.blur_sigma_px, self.psf)
        if self.jpeg_quality is not None:
            out = jpeg_round_trip(out, self.jpeg_quality)
        return out, blurred


# --------------------------------------------------------------------------------------------- the steps
@functools.lru_cache(maxsize=1)
def normal_table() -> np.ndarray:
    """The normal quantiles at the midpoints of 256 equal bins, scaled to variance 1 (float32)."""
    nd = statistics.NormalDist()
    t = np.array([nd.inv_cdf((i + 0.5) / NORMAL_LEVELS) for i in range(NORMAL_LEVELS)])
    return (t / t.std()).astype(np.float32)


def noise_bits(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    """uint8 uniforms of ``shape`` for the noise's deviates: the bytes of ``rng.bytes(n)``."""
    n = int(np.prod(shape))
    if n % 8 == 0 and sys.byteorder == "little":
        # The same bytes as ``rng.bytes(n)`` (which draws 32-bit halves of the same 64-bit outputs,
        # low half first), several times faster.
        return rng.bit_generator.random_raw(n // 8).view(np.uint8).reshape(shape)
    return np.frombuffer(rng.bytes(n), dtype=np.uint8).reshape(shape)


def standard_normal(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    """float32 N(0, 1) deviates: 8 random bits each (``noise_bits``) through the inverse normal CDF, one
    OpenCV table lookup (some seven times cheaper than numpy's ziggurat). Variance 1 exactly; 256 levels,
    so the tails stop at 2.9 sigma (0.4 % of a Gaussian's draws lie beyond): noise at the scale of an
    8-bit code, where the levels' steps (0.01 sigma in the middle, 0.37 at the outermost) are under one
    code."""
    import cv2

    bits = noise_bits(rng, shape)
    return cv2.LUT(bits.reshape(-1, 1), normal_table()).reshape(shape)


def _power(x: np.ndarray, p: float) -> None:
    """x^p in place for x >= 0: OpenCV's log and exp (log 0 = -inf, exp -inf = 0), a third of pow's time."""
    import cv2

    cv2.log(x, dst=x)
    x *= np.float32(p)
    cv2.exp(x, dst=x)


def encode_8bit(lin: np.ndarray, response: Response, out: np.ndarray | None = None) -> np.ndarray:
    """The 8-bit codes of the ``response`` at linear light ``lin`` (float32, clipped to [0, 1] here;
    overwritten), into ``out`` if given. sRGB and gammas in float32 per pixel (OpenCV's log and exp,
    within 2e-7 of the curve), rounded to the nearest code, half to even: ``rint(255 encode(x))`` but
    where 255 encode(x) lies within 1e-4 of a half. A measured table: linear quantised to 16 bits, then
    the table's code there (``_lut``), one lookup."""
    import cv2

    if response.kind == "table":
        lin *= np.float32(LUT_LEVELS - 1)
        lin += np.float32(0.5)
        cv2.threshold(lin, 0.0, 0.0, cv2.THRESH_TOZERO, dst=lin)  # clip to [0, 65535], as np.clip
        cv2.threshold(lin, LUT_LEVELS - 1, 0.0, cv2.THRESH_TRUNC, dst=lin)
        return np.take(_lut(response), lin.astype(np.uint16), mode="clip", out=out)
    cv2.threshold(lin, 0.0, 0.0, cv2.THRESH_TOZERO, dst=lin)  # negatives (noise) to 0; above 1 saturates
    if response.kind == "gamma":
        _power(lin, 1 / response.gamma)
        return cv2.convertScaleAbs(lin, dst=out, alpha=255.0)
    # sRGB: the straight segment, 12.92 x, up to SRGB_TOE (numpy's comparison: OpenCV's with a number
    # compares only the first channel in some versions); the mask per channel, 1 where it applies
    toe = cv2.convertScaleAbs(lin, alpha=255.0 * 12.92)
    mask = np.less_equal(lin, np.float32(SRGB_TOE)).view(np.uint8)
    _power(lin, 1 / 2.4)
    # 255 (1.055 x^(1/2.4) - 0.055), saturated; |.| of a negative only below 8.3e-4, inside the toe
    out = cv2.convertScaleAbs(lin, dst=out, alpha=255.0 * 1.055, beta=-255.0 * 0.055)
    cv2.copyTo(toe, mask, dst=out)  # the toe where x <= SRGB_TOE (mask per channel)
    return out


def normalised_radius(intr: Intrinsics) -> np.ndarray:
    """HxW radius of every pixel centre in the distorted image's normalised coordinates."""
    u = (np.arange(intr.width, dtype=np.float64) - intr.cx) / intr.fx
    v = (np.arange(intr.height, dtype=np.float64) - intr.cy) / intr.fy
    return np.sqrt(u[None, :] ** 2 + v[:, None] ** 2)


def vignetting_polynomial(r: np.ndarray, coeffs: tuple[float, ...]) -> np.ndarray:
    """V(r) = 1 + k1 r^2 + k2 r^4 + k3 r^6 (clipped at 0)."""
    r2 = np.asarray(r, dtype=np.float64) ** 2
    v = np.ones_like(r2)
    for i, k in enumerate(coeffs):
        v += k * r2 ** (i + 1)
    return np.maximum(v, 0.0)


@functools.lru_cache(maxsize=16)
def _cos4(intr: Intrinsics) -> np.ndarray:
    us, vs = np.meshgrid(np.arange(intr.width, dtype=np.float64), np.arange(intr.height, dtype=np.float64))
    rays = rays_through(intr, us.ravel(), vs.ravel())
    cos = rays[:, 2] / np.linalg.norm(rays, axis=1)
    return (cos**4).reshape(intr.height, intr.width).astype(np.float32)


@functools.lru_cache(maxsize=16)
def _r2(intr: Intrinsics) -> np.ndarray:
    return (normalised_radius(intr) ** 2).astype(np.float32)


@functools.lru_cache(maxsize=8)  # fixed coefficients: computed once; drawn ones: per sample
def _polynomial_map(intr: Intrinsics, coeffs: tuple[float, ...]) -> np.ndarray:
    r2 = _r2(intr)
    v = np.ones_like(r2)
    acc = np.zeros_like(r2)
    for k in reversed(coeffs):  # Horner in r^2: 1 + r2 (k1 + r2 (k2 + r2 k3))
        acc += np.float32(k)
        acc *= r2
    v += acc
    return np.maximum(v, 0.0, out=v)


@functools.lru_cache(maxsize=8)  # fixed coefficients (the presets'): merged once; drawn ones: per sample
def _vignetting_map3(intr: Intrinsics, vignetting: tuple[float, ...] | str) -> np.ndarray:
    """HxWx3 float32: ``vignetting_map`` for each channel."""
    import cv2

    vig = vignetting_map(intr, vignetting)
    return cv2.merge([vig, vig, vig])


def vignetting_map(intr: Intrinsics, vignetting: tuple[float, ...] | str) -> np.ndarray:
    """HxW float32 relative illumination."""
    if isinstance(vignetting, str):
        return _cos4(intr)
    return _polynomial_map(intr, tuple(vignetting))


def gaussian_ksize(sigma: float) -> int:
    return 2 * int(np.ceil(3.0 * sigma)) + 1


def gaussian_kernel(sigma: float) -> np.ndarray:
    """The 1-D kernel ``blur`` uses (OpenCV's Gaussian of that size and sigma)."""
    import cv2

    return cv2.getGaussianKernel(gaussian_ksize(sigma), sigma).ravel()


def blur(img: np.ndarray, sigma_px: float | None, psf: tuple[tuple[float, ...], ...] | None = None) -> np.ndarray:
    """A Gaussian (sigma in pixels) or a PSF (normalised to sum 1), borders reflected; uint8 or float."""
    import cv2

    if psf is not None:
        k = np.asarray(psf, dtype=np.float32)
        return cv2.filter2D(img, -1, k / k.sum(), borderType=cv2.BORDER_REFLECT_101)
    if sigma_px is None or sigma_px <= 0:
        return img
    ks = gaussian_ksize(sigma_px)
    return cv2.GaussianBlur(img, (ks, ks), sigma_px, sigmaY=sigma_px, borderType=cv2.BORDER_REFLECT_101)


def jpeg_round_trip(rgb: np.ndarray, quality: int) -> np.ndarray:
    """Encode as JPEG at ``quality`` (OpenCV's libjpeg) and decode again."""
    import cv2

    bgr = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2BGR)  # a numpy [:, :, ::-1] copy costs 4 ms
    ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise SynthgenError(f"cannot encode a {rgb.shape[1]}x{rgb.shape[0]} image as JPEG")
    return cv2.imdecode(buf, cv2.IMREAD_COLOR_RGB)


# IJG's (libjpeg's) standard luminance quantisation table (ITU-T T.81 Annex K, Table K.1), natural order.
IJG_LUMINANCE = np.array(
    [
        [16, 11, 10, 16, 24, 40, 51, 61],
        [12, 12, 14, 19, 26, 58, 60, 55],
        [14, 13, 16, 24, 40, 57, 69, 56],
        [14, 17, 22, 29, 51, 87, 80, 62],
        [18, 22, 37, 56, 68, 109, 103, 77],
        [24, 35, 55, 64, 81, 104, 113, 92],
        [49, 64, 78, 87, 103, 121, 120, 101],
        [72, 92, 95, 98, 112, 100, 103, 99],
    ]
)
ZIGZAG = np.array(
    [
        [0, 1, 5, 6, 14, 15, 27, 28],
        [2, 4, 7, 13, 16, 26, 29, 42],
        [3, 8, 12, 17, 25, 30, 41, 43],
        [9, 11, 18, 24, 31, 40, 44, 53],
        [10, 19, 23, 32, 39, 45, 52, 54],
        [20, 22, 33, 38, 46, 51, 55, 60],
        [21, 34, 37, 47, 50, 56, 59, 61],
        [35, 36, 48, 49, 57, 58, 62, 63],
    ]
)


def ijg_table(quality: int) -> np.ndarray:
    """libjpeg's luminance table at a quality (jpeg_quality_scaling, baseline: clamped to 1..255)."""
    q = int(np.clip(quality, 1, 100))
    scale = 5000 // q if q < 50 else 200 - 2 * q
    return np.clip((IJG_LUMINANCE * scale + 50) // 100, 1, 255)


def jpeg_luminance_table(data: bytes) -> np.ndarray | None:
    """The 8x8 luminance (table 0) quantisation table of a JPEG file, natural order; None if not a JPEG."""
    if data[:2] != b"\xff\xd8":
        return None
    i = 2
    while i + 4 <= len(data):
        if data[i] != 0xFF:
            return None
        marker, length = data[i + 1], int.from_bytes(data[i + 2 : i + 4], "big")
        if marker == 0xDB:  # DQT: one or more tables
            j, end = i + 4, i + 2 + length
            while j < end:
                precision, table_id = data[j] >> 4, data[j] & 0x0F
                n = 128 if precision else 64
                raw = data[j + 1 : j + 1 + n]
                values = np.frombuffer(raw, dtype=">u2" if precision else np.uint8).astype(np.int64)
                if table_id == 0:
                    return values[ZIGZAG]
                j += 1 + n
        if marker == 0xDA:  # start of scan: no table before the data
            return None
        i += 2 + length
    return None


def jpeg_quality_of(data: bytes) -> int | None:
    """The IJG quality whose luminance table is nearest a JPEG's own (exact for libjpeg's encoders)."""
    table = jpeg_luminance_table(data)
    if table is None:
        return None
    errors = [np.abs(ijg_table(q) - table).sum() for q in range(1, 101)]
    return int(np.argmin(errors)) + 1


# ---------------------------------------------------------------------------------------------- loading
def _bounds(p: Param) -> tuple[float, float]:
    return (float(p[0]), float(p[1])) if isinstance(p, tuple) else (float(p), float(p))


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and bool(np.isfinite(v))


def _check_param(where: str, name: str, p: Any, signed: bool = False, positive: bool = False) -> None:
    values = list(p) if isinstance(p, tuple) else [p]
    if len(values) not in (1, 2) or not all(_is_number(v) for v in values):
        raise SynthgenError(f"{where}: {name} must be a number or a [lo, hi] range, got {p!r}")
    if len(values) == 2 and values[0] > values[1]:
        raise SynthgenError(f"{where}: {name} range [lo, hi] needs lo <= hi, got {list(values)}")
    if not signed and any(v < 0 for v in values):
        raise SynthgenError(f"{where}: {name} must not be negative, got {p!r}")
    if positive and any(v <= 0 for v in values):
        raise SynthgenError(f"{where}: {name} must be positive, got {p!r}")


def _check_table(where: str, table: tuple[tuple[float, float], ...]) -> None:
    try:
        t = np.asarray(table, dtype=np.float64)
    except ValueError:
        t = np.zeros((0,))
    if t.ndim != 2 or t.shape[1] != 2 or len(t) < 2 or not np.isfinite(t).all():
        raise SynthgenError(f"{where}: response_table must be at least 2 [linear, encoded] pairs")
    if not (np.all(np.diff(t[:, 0]) > 0) and np.all(np.diff(t[:, 1]) > 0)):
        raise SynthgenError(f"{where}: response_table must be monotonic: linear and encoded both rising")
    if t.min() < 0 or t.max() > 1:
        raise SynthgenError(f"{where}: response_table values must lie in [0, 1] (a negative value or one past 1)")
    if t[0, 0] != 0 or t[-1, 0] != 1:
        raise SynthgenError(f"{where}: response_table must run from linear 0 to linear 1")


def _param(value: Any) -> Param:
    if isinstance(value, list):
        if len(value) != 2:
            raise ValueError("a range is [lo, hi]")
        return (value[0], value[1])
    return value


def _parse(key: str, value: Any, where: str) -> Any:
    if key in (
        "exposure_ev",
        "noise_gain",
        "read_noise",
        "iso",
        "gamma",
        "blur_sigma_px",
        "jpeg_quality",
        "exposure_time_s",
        "readout_time_s",
        "speed_mps",
    ):
        return _param(value)
    if key == "white_balance":
        return tuple(_param(v) for v in value)
    if key == "vignetting":
        return value if isinstance(value, str) or value is None else tuple(_param(v) for v in value)
    if key == "response_table":
        return tuple(tuple(float(x) for x in p) for p in value)
    if key == "psf":
        if isinstance(value, str):
            try:
                value = np.load(value).tolist()
            except (OSError, ValueError) as exc:
                raise SynthgenError(f"{where}: cannot read psf {value}: {exc}") from None
        return None if value is None else tuple(tuple(float(x) for x in row) for row in value)
    return value


def _jsonable(value: Any) -> Any:
    if isinstance(value, tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    return value


PRESETS: dict[str, CameraEffects] = {
    # The paper's rig camera, a global shutter (every row at one instant: no readout_time_s). sRGB output of a
    # machine vision camera, ISO (gain) free per sample in its low range, a little exposure and white-balance
    # variation (auto exposure and auto white balance between frames), the mild fall-off of its 3.6 mm
    # lens and a slight optical blur; lossless frames (no JPEG). All but the noise table are assumptions.
    "flir-ffy-u3-16s2c": CameraEffects(
        name="flir-ffy-u3-16s2c",
        exposure_ev=(-0.3, 0.3),
        white_balance=((0.95, 1.05), 1.0, (0.95, 1.05)),
        vignetting=(-0.25,),
        iso=(100.0, 400.0),
        iso_table="flir-ffy-u3-16s2c",
        blur_sigma_px=(0.3, 0.7),
        # ASSUMPTION (not measured): 1-10 ms, auto exposure outdoors at ISO 100-400. Blurs sequence
        # frames along their trajectory; a still blurs only with a speed_mps of its own.
        exposure_time_s=(0.001, 0.01),
    ),
    # The DJI Mini 2 that flew beside it: JPEG photos (DJI's specifications: JPEG / DNG), ISO 100-3200.
    # Exposure, white balance, vignetting and blur ranges are assumptions; JPEG quality 90-95 is an
    # assumption (DJI does not publish its tables). Rolling shutter: DJI publishes no readout time. The
    # nearest measured figure is OpenDroneMap's rolling-shutter database (opendm/rollingshutter.py,
    # measured with github.com/OpenDroneMap/RSCalibration's LED method): 20 ms for the Mavic Mini v1
    # (FC7203, the Mini 2's predecessor, also a 1/2.3" 12 MP sensor), with 30 ms as ODM's default for
    # cameras not in it ("just a guess" there); the Mini 2 (FC7303) itself is not in it. So the readout
    # is drawn in 20-30 ms. frame_rate_hz 30: the Mini 2's fastest 4K video rate (DJI's Mini 2
    # specifications: 4K at 24/25/30 fps), the interval the readout must fit in. No speed_mps: a still
    # moves only when the user gives one (sequences move along their trajectory anyway).
    "dji-mini-2": CameraEffects(
        name="dji-mini-2",
        exposure_ev=(-0.5, 0.5),
        white_balance=((0.9, 1.1), 1.0, (0.9, 1.1)),
        vignetting=(-0.35, 0.05),
        iso=(100.0, 800.0),
        iso_table="dji-mini-2",
        blur_sigma_px=(0.4, 0.9),
        jpeg_quality=(90.0, 95.0),
        readout_time_s=(0.020, 0.030),
        frame_rate_hz=30.0,
        # ASSUMPTION: 1/1000-1/250 s, daylight auto exposure at ISO 100-800 (within the electronic shutter's
        # 4-1/8000 s that DJI's specification lists, as recalled: not re-checked against DJI's page here).
        # Sequences blur; a still only with a speed_mps.
        exposure_time_s=(0.001, 0.004),
    ),
}


def preset(name: str) -> CameraEffects:
    if name not in PRESETS:
        known = ", ".join(PRESETS)
        raise SynthgenError(f"unknown camera effects preset {name!r} (choose from {known}, or a .yaml file)")
    return PRESETS[name]


def load_effects(spec: str | Path) -> CameraEffects:
    """A preset's name or a YAML file's path."""
    text = str(spec)
    if text.endswith((".yaml", ".yml")) or Path(text).is_file():
        return CameraEffects.from_yaml(text)
    return preset(text)


def intrinsics_of_meta(meta: dict[str, Any]) -> Intrinsics:
    """The camera of a sample's JSON (its K, size and lens)."""
    K = np.asarray(meta["K"], dtype=np.float64)
    d = meta.get("distortion") or {"model": "none", "coeffs": []}
    return Intrinsics(
        int(meta["width"]),
        int(meta["height"]),
        float(K[0, 0]),
        float(K[1, 1]),
        float(K[0, 2]),
        float(K[1, 2]),
        distortion=Distortion(d["model"], tuple(d["coeffs"])),
    )
