"""How close a render is to its real photo, and the camera that brings it closer: ``synthgen eval-realism``
and ``synthgen fit-camera`` on a twin dataset (its shots hold the photo and the render of one view).

The gap (``shot_figures``), on pixels with depth only (a twin writes depth 0 where no surface is known):

- luminance SSIM (``skimage.metrics.structural_similarity`` on ``skimage.color.rgb2gray``, its map
  averaged over the valid pixels);
- colour distance: the median CIEDE2000 (``skimage.color.deltaE_ciede2000`` of ``rgb2lab``);
- sharpness ratio: gradient energy (mean squared finite difference of luminance, both pixels valid) of
  the render over the photo's: above 1 the render is sharper than the photo.

The fit (``fit_camera``), in the order ``synthgen.camera.camfx`` applies the effects, on the fitting shots:

- refusals a user can act on: under ``MIN_VALID_SHARE`` (20 %) of the pixels with depth, or under half
  that lined up with their photos after registration, is one line saying so;
- registration (``register_shot``): a real twin's renders are off their photos by a few pixels (its
  poses' errors), differently per shot. Dense optical flow (OpenCV's DIS, photo to render and back, on
  smoothed, histogram-equalised luminance) warps each render onto its photo where it brings the two
  closer (their mean squared difference down by 20 % or more) and the median flow is 1 px or more; the
  pixels whose two flows disagree by 0.5 px or more (occlusions, parallax) leave the fit (and where that
  is half the valid pixels or more, the flow is not trusted and the shot kept as it is). A shot within
  that is fitted as it is (noise, vignetting and flat regions give the flow up to half a pixel of its own);

1. exposure, white balance, response (a gamma) and vignetting (k1, k2) together: non-linear least
   squares of the photo against (g_c V(r) L)^(1/gamma), L the render's linear light, on flat pixels (the
   render within 2 codes over a 5 x 5 window, so that blur hardly moves them) where at least 4 % of the
   valid pixels are flat and no render was warped; otherwise (a photogrammetry render is textured
   everywhere) on local means (``_block_data``): the photo's mean over each wholly valid, lined-up,
   unclipped 15 x 15 block against the model's mean over the block's render pixels (the mean of the
   response of a texture, not the response of its mean; a residual misregistration of a pixel or two
   moves a block's mean little);
2. blur: where the fitted prediction (no noise, no blur) is blurrier than the photos (``sharpness_ratio``,
   the gradient energies' ratio once both are smoothed at 1.5 px so that the photos' noise does not count,
   under 1: the mesh's texture limits it), none is fitted: 0, and a note says so. Otherwise the Gaussian
   sigma that minimises the photo's squared difference from the blurred prediction;
3. noise: on near-flat pixels (within 6 codes over 5 x 5, or 12 or 24 where too few are), the
   residual's variance per level of linear signal against what a, b of the
   Poisson-Gaussian law give after the response, quantisation and the blur (the response's moments
   over the 256 deviates the camera draws; the blur divides the variance by the sum of its squared
   weights, and rounds to 8 bits once more);
4. step 1 again with the noise's bias of the mean (E f(S + n) is not f(S)), then 2 and 3 again, the
   prediction now that mean (``_expected``: left out, edges' two sides differ by other amounts in the
   photo than in the prediction, and the blur came out 1 % narrow, the noise 2 % low);
0. first of all the JPEG quality, where the photos are JPEG: from their quantisation tables
   (``camfx.jpeg_quality_of``); steps 2 and 3 then compare the photo with the prediction through that
   JPEG (its blocks and chroma subsampling are not taken for blur or noise). A JPEG changes the noise's
   variance (it removes noise, and adds block and ringing differences) in ways the variance model cannot
   say, so on JPEG photos step 3 is corrected by simulation (``_fit_noise``): the fitted camera, JPEG
   included, applied to the renders and its residual measured as the photos' is.

It then prints the gap on held-out shots (every fourth) before and after each effect, added one by one;
where held-out renders are off their photos, also with them warped onto their photos (``register_shot``).
"""

from __future__ import annotations

import argparse
import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from synthgen.camera.camfx import (
    CameraEffects,
    gaussian_kernel,
    intrinsics_of_meta,
    jpeg_quality_of,
    load_effects,
    normal_table,
    normalised_radius,
    srgb_to_linear,
)
from synthgen.camera.model import Intrinsics
from synthgen.dataset.codec import eight_bit
from synthgen.dataset.reader import decode_sample, iter_shard_members, open_dataset
from synthgen.errors import SynthgenError

FLAT_WINDOW = 5  # a pixel is flat where the render varies by at most FLAT_CODES over this window
FLAT_CODES = 2  # 8-bit codes, every channel
NOISE_FLAT_CODES = 6  # the noise's residual is taken against the blurred prediction: near-flat will do
NOISE_MAX_CODES = 24  # where too few pixels are near-flat, up to this (doubling) on renders textured everywhere
HOLDOUT_EVERY = 4  # shots i with i % 4 == 3 are held out of the fit
MAX_FIT_PIXELS = 200_000
NOISE_BINS = 24  # levels of linear signal the noise's variance is measured at
ROUNDING_VAR = 1.0 / (12 * 255.0**2)  # the variance rounding to 8 bits adds (full scale 1)
JPEG_NOISE_ROUNDS = 5  # simulated corrections of the noise fit on JPEG photos
JPEG_NOISE_RELAX = 1.5  # over-relaxed in log space: the plain correction converges slowly
JPEG_MAX_CHANGE = 10.0  # the correction's bound: a JPEG changes the noise's variance at most tenfold
MIN_VALID_SHARE = 0.2  # fit-camera needs this share of the fitting shots' pixels with depth
REGISTERED_PX = 1.0  # a shot whose median flow to its photo is under this is taken as registered as it is
WARP_GAIN = 0.8  # and warped only where that brings the images closer: their mean squared difference by 20 %
FLOW_AGREEING = 0.5  # nor where under this share of its valid pixels have flows that agree (small images)
FLOW_SMOOTH_PX = 1.5  # the images' smoothing before the flow (Gaussian sigma)
CONSISTENT_PX = 0.5  # a registered pixel's forward and backward flows agree within this
MIN_FLAT_SHARE = 0.04  # under this share of flat valid pixels the photometry is fitted on local means
SHARPNESS_SCALE_PX = 1.5  # the scale the render's and the photos' sharpness are compared at
MEAN_WINDOW = 15  # the local means' blocks (px): a few px of misregistration barely move their means


def _deviates() -> tuple[np.ndarray, np.ndarray]:
    """(values, weights) of the deviates z the camera's noise draws (``camfx.standard_normal``: 256
    equally likely levels): E g(z) = sum w g(x) exactly for the noise synthgen applies, so the fitted
    a and b give the photo's variance through synthgen's own camera (its tails stop at 2.9 sigma; a
    Gaussian's would move the fitted a by some 3 % at the dark end of a steep response)."""
    t = normal_table().astype(np.float64)
    return t, np.full(len(t), 1.0 / len(t))


NOISE_NODES, NOISE_WEIGHTS = _deviates()


@dataclass(frozen=True)
class Shot:
    """A twin's shot: its index, the photo and the render as 8-bit RGB, where depth is valid, its camera
    and, for a JPEG photo, the photo's own bytes."""

    index: int
    photo: np.ndarray
    render: np.ndarray
    valid: np.ndarray
    intr: Intrinsics
    photo_jpeg: bytes | None = None


# ------------------------------------------------------------------------------------------ the figures
def _unit(rgb: np.ndarray) -> np.ndarray:
    return rgb.astype(np.float64) / (65535.0 if rgb.dtype == np.uint16 else 255.0)


def _skimage() -> None:
    """scikit-image (the ``realism`` extra), or one line saying how to install it."""
    try:
        import skimage  # noqa: F401
    except ImportError:
        raise SynthgenError(
            "eval-realism and fit-camera need scikit-image: pip install 'synthgen[realism]' (or scikit-image)"
        ) from None


def _gray(rgb: np.ndarray) -> np.ndarray:
    _skimage()
    from skimage.color import rgb2gray

    return np.asarray(rgb2gray(_unit(rgb)))


def gradient_energy(gray: np.ndarray, valid: np.ndarray) -> float:
    """Mean squared finite difference along x and y, over pairs of valid pixels."""
    gx = np.diff(gray, axis=1)[valid[:, 1:] & valid[:, :-1]]
    gy = np.diff(gray, axis=0)[valid[1:] & valid[:-1]]
    n = gx.size + gy.size
    return float(((gx**2).sum() + (gy**2).sum()) / n) if n else float("nan")


def shot_figures(photo: np.ndarray, render: np.ndarray, valid: np.ndarray) -> dict[str, float]:
    """The gap between a photo and its render on the valid pixels (see the module's doc)."""
    _skimage()
    from skimage.color import deltaE_ciede2000, rgb2lab
    from skimage.metrics import structural_similarity

    if not valid.any():
        return {"ssim": float("nan"), "ciede2000_median": float("nan"), "sharpness_ratio": float("nan")}
    gp, gr = _gray(photo), _gray(render)
    _, ssim_map = structural_similarity(gp, gr, data_range=1.0, full=True)
    de = deltaE_ciede2000(rgb2lab(_unit(photo)[valid]), rgb2lab(_unit(render)[valid]))
    return {
        "ssim": float(np.asarray(ssim_map)[valid].mean()),
        "ciede2000_median": float(np.median(de)),
        "sharpness_ratio": gradient_energy(gr, valid) / gradient_energy(gp, valid),
        "valid_pixels": int(valid.sum()),
    }


def total_figures(per_shot: list[dict[str, float]]) -> dict[str, float]:
    """All shots together: SSIM and sharpness weighted by valid pixels, the median of the shots' medians."""
    shots = [s for s in per_shot if s.get("valid_pixels")]
    if not shots:
        return {"ssim": float("nan"), "ciede2000_median": float("nan"), "sharpness_ratio": float("nan")}
    w = np.array([s["valid_pixels"] for s in shots], dtype=np.float64)
    return {
        "ssim": float(np.average([s["ssim"] for s in shots], weights=w)),
        "ciede2000_median": float(np.median([s["ciede2000_median"] for s in shots])),
        "sharpness_ratio": float(np.average([s["sharpness_ratio"] for s in shots], weights=w)),
        "valid_pixels": int(w.sum()),
    }


def evaluate(shots: list[Shot], effects: CameraEffects | None = None, seed: int = 0) -> dict[str, Any]:
    per_shot = []
    for shot in shots:
        render = shot.render if effects is None else effects.apply(shot.render, shot.intr, seed, shot.index)[0]
        per_shot.append({"index": shot.index, **shot_figures(shot.photo, render, shot.valid)})
    return {"shots": per_shot, "total": total_figures(per_shot)}


# --------------------------------------------------------------------------------------------- reading
def read_shots(root: str | Path) -> tuple[list[Shot], int]:
    """A twin dataset's shots that hold a photo, and the dataset's seed."""
    ds = open_dataset(root)
    shots: list[Shot] = []
    for shard in ds.shard_paths:
        for key, members in iter_shard_members(shard):
            sample = decode_sample(key, members, where=f"{shard.name}: ")
            if sample.photo is None:
                continue
            photo = eight_bit(sample.photo)
            if photo.shape != sample.rgb.shape:
                raise SynthgenError(f"{shard.name}: sample {key}: photo and render differ in size")
            shots.append(
                Shot(
                    int(sample.meta["index"]),
                    photo,
                    sample.rgb,
                    sample.depth > 0,
                    intrinsics_of_meta(sample.meta),
                    members.get("photo.jpg"),
                )
            )
    if not shots:
        raise SynthgenError(f"{root} holds no shot with a photo: eval-realism and fit-camera need a twin dataset")
    return shots, int(ds.manifest.get("seed", 0))


# ------------------------------------------------------------------------------------- registration
@dataclass(frozen=True)
class Registration:
    """How far a shot's render was off its photo: the median and 90th percentile of the dense flow from
    photo to render over the valid pixels (px), and the share of its pixels that line up once the render is
    warped onto the photo (forward and backward flows agree within ``CONSISTENT_PX``, depth valid)."""

    index: int
    median_px: float
    p90_px: float
    registered_share: float
    warped: bool


def _equalised_gray(rgb: np.ndarray) -> np.ndarray:
    """Luminance, histogram-equalised, smoothed (noise and JPEG blocks do not move the flow)."""
    gray = cv2.equalizeHist(cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2GRAY))
    return cv2.GaussianBlur(gray, (0, 0), FLOW_SMOOTH_PX)


def register_shot(shot: Shot) -> tuple[Shot, Registration]:
    """The shot with its render warped onto its photo by dense optical flow (OpenCV's DIS on both images'
    histogram-equalised luminance, which the camera's gains and response do not move), and its valid
    pixels cut to those that line up: a twin's poses are off by a few pixels, and differently per shot.
    A shot already within ``REGISTERED_PX`` (median), one the warp brings no closer (the flow of noise
    and of flat regions), or one where under ``FLOW_AGREEING`` of the valid pixels' forward and backward
    flows agree (the flow lost, as on images of some 100 px), is returned as it is."""
    gp, gr = _equalised_gray(shot.photo), _equalised_gray(shot.render)
    dis = cv2.DISOpticalFlow.create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM)
    empty = np.zeros((*gp.shape, 2), np.float32)  # the stubs want an array for the flow's initial value
    fwd = np.asarray(dis.calc(gp, gr, empty.copy()))  # photo(x) ~ render(x + fwd(x))
    bwd = np.asarray(dis.calc(gr, gp, empty.copy()))
    h, w = gp.shape
    xs, ys = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    mx, my = xs + fwd[..., 0], ys + fwd[..., 1]
    mag = np.hypot(fwd[..., 0], fwd[..., 1])[shot.valid]
    median, p90 = (float(np.median(mag)), float(np.percentile(mag, 90))) if mag.size else (0.0, 0.0)
    if median < REGISTERED_PX:
        return shot, Registration(shot.index, median, p90, float(shot.valid.mean()), False)
    moved = cv2.remap(gr, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    before = float(((gp.astype(np.float32) - gr)[shot.valid] ** 2).mean())
    after = float(((gp.astype(np.float32) - moved)[shot.valid] ** 2).mean())
    if after > WARP_GAIN * before:  # the flow is the noise's and flat regions', not a misregistration
        return shot, Registration(shot.index, median, p90, float(shot.valid.mean()), False)
    back = cv2.remap(bwd, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    agree = np.hypot(*(fwd + back).transpose(2, 0, 1)) < CONSISTENT_PX
    moved_valid = cv2.remap(shot.valid.astype(np.uint8), mx, my, cv2.INTER_NEAREST, borderValue=(0,))
    kept = cv2.erode(moved_valid, np.ones((3, 3), np.uint8), borderType=cv2.BORDER_CONSTANT, borderValue=(0,))
    inside = (mx >= 0) & (mx <= w - 1) & (my >= 0) & (my <= h - 1)
    ok = (kept > 0) & agree & inside
    if ok.sum() < FLOW_AGREEING * shot.valid.sum():  # the flow is not to be trusted: the shot as it is
        return shot, Registration(shot.index, median, p90, float(shot.valid.mean()), False)
    render = cv2.remap(shot.render, mx, my, cv2.INTER_CUBIC, borderMode=cv2.BORDER_REPLICATE)
    warped = dataclasses.replace(shot, render=render, valid=ok)
    return warped, Registration(shot.index, median, p90, float(ok.mean()), True)


# -------------------------------------------------------------------------------------------- the fit
@dataclass
class _Data:
    """What the photometric fit compares, per channel value: the linear render and radius^2 of its pixels
    (a row each: one flat pixel, or the pixels of one block), the photo's mean over them, the channel."""

    L: np.ndarray
    r2: np.ndarray
    P: np.ndarray
    c: np.ndarray


def flat_mask(render: np.ndarray, valid: np.ndarray, window: int, codes: int = FLAT_CODES) -> np.ndarray:
    """Valid pixels around which, over ``window`` x ``window``, the render is valid and varies by at most
    ``codes`` in every channel."""
    k = np.ones((window, window), np.uint8)
    hi = cv2.dilate(render, k, borderType=cv2.BORDER_REFLECT_101)
    lo = cv2.erode(render, k, borderType=cv2.BORDER_REFLECT_101)
    ok = cv2.erode(valid.astype(np.uint8), k, borderType=cv2.BORDER_CONSTANT, borderValue=(0.0,)) > 0
    return ok & ((hi.astype(np.int16) - lo) <= codes).all(axis=2)


def _flat_data(shots: list[Shot], window: int, rng: np.random.Generator) -> _Data:
    Ls, r2s, Ps, cs = [], [], [], []
    for s in shots:
        m = flat_mask(s.render, s.valid, window)
        r2 = normalised_radius(s.intr) ** 2
        for c in range(3):
            Ls.append(srgb_to_linear(s.render[..., c][m] / 255.0)[:, None])
            Ps.append(s.photo[..., c][m] / 255.0)
            r2s.append(r2[m][:, None])
            cs.append(np.full(int(m.sum()), c))
    d = _Data(*(np.concatenate(a) for a in (Ls, r2s, Ps, cs)))
    keep = (d.L[:, 0] > 0.003) & (d.P > 0.01) & (d.P < 0.97)  # away from black and from saturation
    idx = np.flatnonzero(keep)
    if len(idx) > MAX_FIT_PIXELS:
        idx = np.sort(rng.choice(idx, MAX_FIT_PIXELS, replace=False))
    return _Data(d.L[idx], d.r2[idx], d.P[idx], d.c[idx])


def _block_data(shots: list[Shot], window: int, rng: np.random.Generator) -> _Data:
    """The fitting shots' local means: the image cut into ``window`` x ``window`` blocks, those wholly valid,
    lined up and unclipped kept, each with its render's linear light and radius^2 per pixel and the photo's
    mean. The model's mean over a block's pixels is compared with the photo's, so texture (the mean of a
    response of a texture is not the response of its mean) does not bias the fit, and a misregistration of a
    few pixels moves a block's mean little."""
    Ls, r2s, Ps, cs = [], [], [], []
    for s in shots:
        h, w = s.valid.shape
        ny, nx = h // window, w // window
        m = s.valid & (s.photo > 2).all(axis=2) & (s.photo < 250).all(axis=2) & (s.render > 1).all(axis=2)

        def tiles(a: np.ndarray, ny: int = ny, nx: int = nx) -> np.ndarray:
            """(blocks, window^2, ...) of an HxW(x3) array."""
            a = a[: ny * window, : nx * window]
            t = a.reshape(ny, window, nx, window, *a.shape[2:]).swapaxes(1, 2)
            return t.reshape(ny * nx, window * window, *a.shape[2:])

        whole = tiles(m).all(axis=1)
        L = tiles(srgb_to_linear(s.render / 255.0))[whole]
        P = tiles(s.photo / 255.0)[whole].mean(axis=1)
        r2 = tiles(normalised_radius(s.intr) ** 2)[whole]
        for c in range(3):
            Ls.append(L[..., c])
            Ps.append(P[:, c])
            r2s.append(r2)
            cs.append(np.full(len(P), c))
    if not Ls or sum(len(p) for p in Ps) == 0:
        return _Data(np.zeros((0, window * window)), np.zeros((0, window * window)), np.zeros(0), np.zeros(0, int))
    d = _Data(*(np.concatenate(a) for a in (Ls, r2s, Ps, cs)))
    most = max(1, MAX_FIT_PIXELS // (window * window))
    if len(d.P) > most:
        idx = np.sort(rng.choice(len(d.P), most, replace=False))
        d = _Data(d.L[idx], d.r2[idx], d.P[idx], d.c[idx])
    return d


@dataclass
class Fit:
    """A fitted camera's numbers."""

    gains: np.ndarray  # R G B in linear light (exposure x white balance)
    gamma: float
    vignetting: tuple[float, float]
    noise_gain: float = 0.0
    read_noise: float = 0.0
    blur_sigma_px: float = 0.0
    jpeg_quality: int | None = None
    sharpness_ratio: float | None = None  # the fitted prediction's (no noise, no blur) over the photos'
    photometry_on: str = "flat pixels"  # or "local means" (textured views)
    notes: list[str] = dataclasses.field(default_factory=list)  # what a user should know about this fit
    registration: list[Registration] = dataclasses.field(default_factory=list)

    def effects(self, upto: str | None = None) -> CameraEffects:
        """The camera model, with the effects in ``EFFECT_ORDER`` up to ``upto`` only (None: all)."""
        order = EFFECT_ORDER[: EFFECT_ORDER.index(upto) + 1] if upto else EFFECT_ORDER
        g = self.gains
        kw: dict[str, Any] = {"name": "fitted"}
        if "exposure+white_balance" in order:
            kw["exposure_ev"] = float(np.log2(g[1]))
            kw["white_balance"] = (float(g[0] / g[1]), 1.0, float(g[2] / g[1]))
        if "response" in order:
            kw["response"], kw["gamma"] = "gamma", float(self.gamma)
        if "vignetting" in order:
            kw["vignetting"] = tuple(float(k) for k in self.vignetting)
        if "noise" in order and (self.noise_gain > 0 or self.read_noise > 0):
            kw["noise_gain"], kw["read_noise"] = float(self.noise_gain), float(self.read_noise)
        if "blur" in order and self.blur_sigma_px > 0:
            kw["blur_sigma_px"] = float(self.blur_sigma_px)
        if "jpeg" in order and self.jpeg_quality is not None:
            kw["jpeg_quality"] = int(self.jpeg_quality)
        return CameraEffects(**kw)


EFFECT_ORDER = ("exposure+white_balance", "response", "vignetting", "noise", "blur", "jpeg")


def _noise_sd(S: np.ndarray, a: float, b: float) -> np.ndarray:
    return np.sqrt(np.maximum(a * S, 0.0) + b)


def _moments(S: np.ndarray, gamma: float, a: float, b: float) -> tuple[np.ndarray, np.ndarray]:
    """E and Var of the encoded value f(clip(S + n)), n = sqrt(a S + b) z, over the camera's deviates z."""
    x = np.clip(S[:, None] + _noise_sd(S, a, b)[:, None] * NOISE_NODES[None, :], 0.0, 1.0)
    f = x ** (1.0 / gamma)
    mean = f @ NOISE_WEIGHTS
    var = (f**2) @ NOISE_WEIGHTS - mean**2
    return mean, np.maximum(var, 0.0)


def _expected(S: np.ndarray, gamma: float, a: float, b: float) -> np.ndarray:
    """The encoded value's mean E f(clip(S + n)) at linear light ``S``: with noise, from a table over S
    (noise through a curved response lowers the mean; a fit that left it out would take it for the
    response, and at edges for a narrower blur); without, f(clip(S))."""
    if a > 0 or b > 0:
        grid = np.linspace(0.0, 1.0, 513)
        return np.interp(np.clip(S, 0, 1), grid, _moments(grid, gamma, a, b)[0])
    return np.clip(S, 0, 1) ** (1.0 / gamma)


def _photometric(d: _Data, fit: Fit | None) -> Fit:
    """Step 1 (and 4, given a noise fit): gains, gamma, k1, k2 by least squares on flat pixels."""
    from scipy.optimize import least_squares

    if fit is None:  # a start: log P = (log g_c + log V + log L) / gamma, log V ~ e1 r^2 + e2 r^4
        Lm, r2m = d.L.mean(axis=1), d.r2.mean(axis=1)
        A = np.column_stack([np.log(Lm), *(d.c == c for c in range(3)), r2m, r2m**2]).astype(np.float64)
        sol = np.linalg.lstsq(A, np.log(d.P), rcond=None)[0]
        s = sol[0]
        x0 = np.array([1.0 / s, *(sol[1:4] / s), sol[4] / s, sol[5] / s])
        a = b = 0.0
    else:
        x0 = np.array([fit.gamma, *np.log(fit.gains), *fit.vignetting])
        a, b = fit.noise_gain, fit.read_noise**2

    def residual(x: np.ndarray) -> np.ndarray:
        gamma, lg, k1, k2 = x[0], x[1:4], x[4], x[5]
        S = np.exp(lg)[d.c][:, None] * np.maximum(1 + k1 * d.r2 + k2 * d.r2**2, 1e-6) * d.L
        return _expected(S, gamma, a, b).mean(axis=1) - d.P

    sol = least_squares(residual, x0, x_scale="jac", method="trf")
    x = sol.x
    base = fit or Fit(np.ones(3), 2.2, (0.0, 0.0))
    return dataclasses.replace(base, gains=np.exp(x[1:4]), gamma=float(x[0]), vignetting=(float(x[4]), float(x[5])))


def _predict(shot: Shot, fit: Fit, signal: np.ndarray | None = None) -> np.ndarray:
    """The fitted camera's expected image of a shot's render before blur (the mean over its fitted
    noise: the fitted blur was 1 % narrow without it), float32 in [0, 1]; ``signal``: the shot's
    ``_signal``, where the caller has it already."""
    S = _signal(shot, fit) if signal is None else signal
    return _expected(S, fit.gamma, fit.noise_gain, fit.read_noise**2).astype(np.float32)


def _signal(shot: Shot, fit: Fit) -> np.ndarray:
    """The fitted camera's linear signal: the render's light times gains and vignetting."""
    r2 = normalised_radius(shot.intr) ** 2
    V = np.maximum(1 + fit.vignetting[0] * r2 + fit.vignetting[1] * r2**2, 0.0)
    return np.asarray(srgb_to_linear(shot.render / 255.0) * fit.gains * V[:, :, None])


def _blurred(img: np.ndarray, sigma: float) -> np.ndarray:
    from synthgen.camera.camfx import blur

    return blur(img, sigma) if sigma > 0.05 else img


def _camera_image(pred: np.ndarray, sigma: float, jpeg_quality: int | None) -> np.ndarray:
    """A prediction through the blur and, where the photos are JPEG, the JPEG (on 8 bits, as a camera)."""
    if jpeg_quality is None:
        return _blurred(pred, sigma)
    from synthgen.camera.camfx import jpeg_round_trip

    u8 = np.clip(np.rint(pred * 255), 0, 255).astype(np.uint8)
    return jpeg_round_trip(_blurred(u8, sigma), jpeg_quality).astype(np.float32) / 255


def _fit_blur(shots: list[Shot], fit: Fit) -> float:
    """Step 2: the sigma minimising the squared difference on valid pixels (golden section on [0, 4])."""
    preds = [_predict(s, fit) for s in shots]
    masks = [cv2.erode(s.valid.astype(np.uint8), np.ones((15, 15), np.uint8)) > 0 for s in shots]
    photos = [s.photo.astype(np.float32) / 255 for s in shots]

    def cost(sigma: float) -> float:
        q = fit.jpeg_quality
        return float(sum(((p - _camera_image(e, sigma, q))[m] ** 2).sum() for p, e, m in zip(photos, preds, masks)))

    lo, hi = 0.0, 4.0
    ratio = (np.sqrt(5) - 1) / 2
    x1, x2 = hi - ratio * (hi - lo), lo + ratio * (hi - lo)
    f1, f2 = cost(x1), cost(x2)
    for _ in range(40):
        if f1 < f2:
            hi, x2, f2 = x2, x1, f1
            x1 = hi - ratio * (hi - lo)
            f1 = cost(x1)
        else:
            lo, x1, f1 = x1, x2, f2
            x2 = lo + ratio * (hi - lo)
            f2 = cost(x2)
    sigma = (lo + hi) / 2
    return sigma if cost(sigma) < cost(0.0) else 0.0


def _kernel_energy(sigma: float) -> float:
    """Sum of the squared weights of the 2-D blur kernel: what it leaves of white noise's variance."""
    if sigma <= 0.05:
        return 1.0
    k = gaussian_kernel(sigma)
    return float((k**2).sum() ** 2)


@dataclass(frozen=True)
class _NoiseBins:
    """Where the noise fit measures: each shot's near-flat pixels and the fitted camera's blurred (and
    JPEG'd) prediction there, in ``bins`` bins of equal count of the linear signal (``level``: each bin's
    mean). They depend on the renders and the fit only, so photos simulated through the fitted camera
    are measured in the same bins without computing them again."""

    masks: list[np.ndarray]
    preds: list[np.ndarray]  # the prediction on each shot's mask, flattened as ``photo[mask]``
    keep: np.ndarray  # of the concatenated pixels, those in the signal range
    which: np.ndarray  # each kept pixel's bin
    level: np.ndarray

    @classmethod
    def of(cls, shots: list[Shot], fit: Fit, bins: int = NOISE_BINS) -> _NoiseBins:
        masks, preds, Ss = [], [], []
        codes = NOISE_FLAT_CODES  # near-flat; on renders textured everywhere, as smooth as they come
        while sum(int(flat_mask(s.render, s.valid, FLAT_WINDOW, codes).sum()) for s in shots) < 50 * bins:
            if codes >= NOISE_MAX_CODES:
                raise SynthgenError(
                    f"too few pixels with depth where the renders are smooth (within {codes} codes over "
                    f"{FLAT_WINDOW} x {FLAT_WINDOW} px) to fit the noise: fit more shots, or a twin whose mesh "
                    "covers more of each photo"
                )
            codes *= 2
        for s in shots:
            m = flat_mask(s.render, s.valid, FLAT_WINDOW, codes)
            masks.append(m)
            S = _signal(s, fit)  # once: the prediction is made from it too
            preds.append(_camera_image(_predict(s, fit, S), fit.blur_sigma_px, fit.jpeg_quality)[m].ravel())
            Ss.append(S[m].ravel())
        S = np.concatenate(Ss)
        keep = (S > 0.005) & (S < 0.9)
        S = S[keep]
        if len(S) < bins * 20:
            raise SynthgenError(
                "too few smooth pixels with depth between black and saturation to fit the noise: fit more "
                "shots, or shots exposed away from black and white"
            )
        edges = np.quantile(S, np.linspace(0, 1, bins + 1))
        which = np.clip(np.searchsorted(edges, S, side="right") - 1, 0, bins - 1)
        level = np.array([S[which == i].mean() for i in range(bins)])
        return cls(masks, preds, keep, which, level)

    def variance(self, photos: list[np.ndarray]) -> np.ndarray:
        """Per bin, the variance of the photos' residual against the prediction."""
        R = np.concatenate([(p / 255.0)[m].ravel() - pred for p, m, pred in zip(photos, self.masks, self.preds)])
        R = R[self.keep]
        return np.array([R[self.which == i].var() for i in range(len(self.level))])


def _noise_model(level: np.ndarray, fit: Fit, a: float, b: float) -> np.ndarray:
    """The residual's variance that a and b give at ``level`` through the fit's response, 8-bit rounding and
    blur (the blur keeps the sum of its squared weights of the variance, and rounds once more)."""
    q = ROUNDING_VAR  # rounding to 8 bits: before the blur, and of the blur's own 8-bit output
    after = q if fit.blur_sigma_px > 0.05 and fit.jpeg_quality is None else 0.0
    return _kernel_energy(fit.blur_sigma_px) * (_moments(level, fit.gamma, a, b)[1] + q) + after


def _fit_ab(level: np.ndarray, var: np.ndarray, fit: Fit) -> tuple[float, float]:
    """(a, read noise) whose ``_noise_model`` fits ``var`` best, on the log of the ratio."""
    from scipy.optimize import least_squares

    def residual(x: np.ndarray) -> np.ndarray:
        return np.log(_noise_model(level, fit, x[0] ** 2, x[1] ** 2) / var)

    slope = max(float(np.polyfit(level, var, 1)[0]), 1e-12)
    sol = least_squares(residual, np.array([np.sqrt(slope), 1e-3]), method="lm")
    return float(sol.x[0] ** 2), float(abs(sol.x[1]))


def _fit_noise(shots: list[Shot], fit: Fit, seed: int = 0) -> tuple[float, float]:
    """Step 3: a and read noise from the residual's variance on flat pixels against signal level.

    A JPEG removes part of the noise, and how much depends on the level and the texture, which the
    variance model cannot say. For JPEG photos the fit is therefore corrected by simulation: the fitted
    camera (its JPEG included) is applied to the renders, their residual binned as the photos' is, and
    the photos' variance divided per bin by the share of the model's variance the JPEG kept (simulated
    over model, within a factor JPEG_MAX_CHANGE) before fitting again; ``JPEG_NOISE_ROUNDS`` times (the
    steps over-relaxed), unless the noise is under an 8-bit step."""
    bins = _NoiseBins.of(shots, fit)
    level, var = bins.level, bins.variance([s.photo for s in shots])
    a, b = _fit_ab(level, var, fit)
    if fit.jpeg_quality is None:
        return a, b
    for _ in range(JPEG_NOISE_ROUNDS):
        if a * float(np.median(level)) + b**2 < ROUNDING_VAR:  # noise under an 8-bit step: nothing to take
            break
        trial = dataclasses.replace(fit, noise_gain=a, read_noise=b)
        camera = trial.effects()
        var_sim = bins.variance([camera.apply(s.render, s.intr, seed, s.index)[0] for s in shots])
        # what the JPEG made of the noise's variance, per level: mostly less (its quantisation removes
        # noise), in places more (its blocks and ringing against the prediction's); bounded
        kept = np.clip(var_sim / _noise_model(level, trial, a, b**2), 1 / JPEG_MAX_CHANGE, JPEG_MAX_CHANGE)
        a1, b1 = _fit_ab(level, var / kept, trial)
        w = JPEG_NOISE_RELAX
        a, b = a * (a1 / a) ** w, b * (b1 / b) ** w
    return a, b


def _prediction_sharpness(shots: list[Shot], fit: Fit) -> float:
    """Gradient energy of the fitted camera's prediction (no noise, no blur) over the photos', both smoothed
    by a Gaussian of ``SHARPNESS_SCALE_PX`` first (the photos' noise, white, would otherwise count as
    sharpness: a render exactly the photos' scene measured 0.89 unsmoothed), on the registered valid pixels
    of all shots: under 1 the render is blurrier than the photos at that scale (its texture limits it),
    and no blur can be fitted from it."""

    def energy(rgb: np.ndarray, valid: np.ndarray) -> float:
        return gradient_energy(cv2.GaussianBlur(_gray(rgb), (0, 0), SHARPNESS_SCALE_PX), valid)

    pred = sum(energy(np.clip(_predict(s, fit) * 255, 0, 255).astype(np.uint8), s.valid) for s in shots)
    photo = sum(energy(s.photo, s.valid) for s in shots)
    return float(pred / photo)


def _check_valid_share(shots: list[Shot]) -> None:
    share = sum(int(s.valid.sum()) for s in shots) / sum(s.valid.size for s in shots)
    if share < MIN_VALID_SHARE:
        raise SynthgenError(
            f"only {100 * share:.0f} % of the fitting shots' pixels have depth: fit-camera needs "
            f"{100 * MIN_VALID_SHARE:.0f} % (a mesh that covers more of the photos, or a twin without the shots "
            "that look past it)"
        )


def fit_camera(shots: list[Shot], seed: int = 0) -> Fit:
    """The camera that makes the renders of ``shots`` look most like their photos (module doc)."""
    _check_valid_share(shots)
    rng = np.random.default_rng(seed)
    regs = [register_shot(s) for s in shots]
    shots = [r[0] for r in regs]
    lined_up = sum(int(s.valid.sum()) for s in shots) / sum(s.valid.size for s in shots)
    if lined_up < MIN_VALID_SHARE / 2:
        off = float(np.median([r[1].median_px for r in regs]))
        raise SynthgenError(
            f"only {100 * lined_up:.0f} % of the fitting shots' pixels line up with their photos (the renders "
            f"are off by {off:.1f} px in the median): check the twin's poses and lens"
        )
    flat = d = _flat_data(shots, FLAT_WINDOW, rng)
    valid = sum(int(s.valid.sum()) for s in shots)
    on = "flat pixels"
    warped = any(r[1].warped for r in regs)
    if warped or len(flat.P) < max(100, 3 * MIN_FLAT_SHARE * valid):  # textured or misregistered: local means
        d, on = _block_data(shots, MEAN_WINDOW, rng), "local means"
        if len(d.P) < 30:
            raise SynthgenError(
                f"too few {MEAN_WINDOW} x {MEAN_WINDOW} px blocks with depth, lined up with their photos and "
                "unclipped, to fit a camera: fit more shots, or a twin whose mesh covers more of each photo"
            )
    qualities = [q for q in (jpeg_quality_of(s.photo_jpeg) for s in shots if s.photo_jpeg) if q is not None]
    fit = _photometric(d, None)
    fit.photometry_on = on
    fit.registration = [r[1] for r in regs]
    fit.jpeg_quality = int(np.median(qualities)) if qualities else None
    fit.sharpness_ratio = _prediction_sharpness(shots, fit)
    blur = fit.sharpness_ratio >= 1.0
    if not blur:
        fit.notes.append(
            f"the renders are blurrier than the photos (sharpness {fit.sharpness_ratio:.2f} at a "
            f"{SHARPNESS_SCALE_PX} px scale: the mesh's texture limits them): blur left at 0, the other effects "
            "fitted; the noise fitted is what the photos hold at the finest scale beyond the render: their noise "
            "after the camera's own blur, and any fine texture the mesh lacks"
        )
    for _ in range(2):
        fit.blur_sigma_px = _fit_blur(shots, fit) if blur else 0.0
        fit.noise_gain, fit.read_noise = _fit_noise(shots, fit, seed)
        fit = _photometric(d, fit)
    fit.blur_sigma_px = _fit_blur(shots, fit) if blur else 0.0
    fit.noise_gain, fit.read_noise = _fit_noise(shots, fit, seed)
    return fit


def split(shots: list[Shot]) -> tuple[list[Shot], list[Shot]]:
    """(fitting shots, held-out shots): every fourth shot is held out; with fewer than 2, none."""
    held = [s for i, s in enumerate(shots) if i % HOLDOUT_EVERY == HOLDOUT_EVERY - 1]
    if not held and len(shots) > 1:
        held = shots[-1:]
    fitting = [s for s in shots if s not in held] or shots
    return fitting, held or shots


def narrowing(fit: Fit, held: list[Shot], seed: int) -> list[tuple[str, dict[str, float]]]:
    """The held-out gap with the plain render, then with each effect added in turn."""
    rows = [("plain render", evaluate(held)["total"])]
    for name in EFFECT_ORDER:
        if name == "jpeg" and fit.jpeg_quality is None:
            continue
        rows.append((f"+ {name}", evaluate(held, fit.effects(name), seed)["total"]))
    return rows


def effects_yaml(fx: CameraEffects) -> str:
    import yaml

    return str(yaml.safe_dump(fx.as_dict(), sort_keys=False))


# ------------------------------------------------------------------------------------------------ CLI
def _row(name: str, t: dict[str, float]) -> str:
    ssim, de, sharp = t["ssim"], t["ciede2000_median"], t["sharpness_ratio"]
    return f"{name:<26} SSIM {ssim:.4f}  CIEDE2000 median {de:6.2f}  sharpness {sharp:.3f}"


def _cmd_eval(args: argparse.Namespace) -> int:
    shots, seed = read_shots(args.twin)
    effects = load_effects(args.camera_effects) if args.camera_effects else None
    result = evaluate(shots, effects, seed)
    for s in result["shots"]:
        print(_row(f"shot {s['index']}", s))
    print(_row("total", result["total"]))
    if args.json:
        import json

        Path(args.json).write_text(json.dumps(result, indent=1))
    return 0


def _cmd_fit(args: argparse.Namespace) -> int:
    shots, seed = read_shots(args.twin)
    fitting, held = split(shots)
    fit = fit_camera(fitting, seed)
    fx = fit.effects()
    Path(args.out).write_text(effects_yaml(fx))
    print(f"fitted on {len(fitting)} shots, {len(held)} held out; wrote {args.out}:")
    warped = [r for r in fit.registration if r.warped]
    if warped:
        offs = ", ".join(f"{r.median_px:.1f}" for r in warped)
        share = np.mean([r.registered_share for r in warped])
        print(
            f"{len(warped)} renders were off their photos (median flow {offs} px): warped onto them, "
            f"{100 * share:.0f} % of their pixels lined up and fitted"
        )
    print(f"photometry fitted on {fit.photometry_on}; sharpness of the fitted render {fit.sharpness_ratio:.2f}")
    for note in fit.notes:
        print(f"note: {note}")
    print(effects_yaml(fx).rstrip())
    print("gap on the held-out shots (SSIM 1 and CIEDE2000 0 are a perfect match; sharpness 1 matches):")
    for name, total in narrowing(fit, held, seed):
        print(_row(name, total))
    registered = [register_shot(s) for s in held]
    if any(r.warped for _, r in registered):
        print("the same with the held-out renders warped onto their photos (their lined-up pixels only):")
        for name, total in narrowing(fit, [s for s, _ in registered], seed):
            print(_row(name, total))
    return 0


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "eval-realism",
        help="how close a twin's renders are to their photos: SSIM, CIEDE2000, sharpness",
        description="Per shot and in total, on pixels with depth: luminance SSIM, the median CIEDE2000 colour "
        "distance and the sharpness ratio (gradient energy of the render over the photo's).",
    )
    p.add_argument("twin", metavar="TWIN", help="a twin dataset (render --poses) with photos")
    p.add_argument("--camera-effects", metavar="PRESET|FILE.yaml", help="apply these effects to the renders first")
    p.add_argument("--json", metavar="FILE", help="also write the figures as JSON")
    p.set_defaults(func=_cmd_eval)
    p = subparsers.add_parser(
        "fit-camera",
        help="fit camera effects to a twin: exposure, white balance, gamma, vignetting, noise, blur, JPEG",
        description="Estimate the camera effects that make a twin's renders look like its photos, write them as "
        "a --camera-effects file and print how much each narrows the gap on held-out shots (every fourth).",
    )
    p.add_argument("twin", metavar="TWIN", help="a twin dataset (render --poses) with photos")
    p.add_argument("--out", required=True, metavar="camera.yaml", help="where to write the fitted effects")
    p.set_defaults(func=_cmd_fit)
