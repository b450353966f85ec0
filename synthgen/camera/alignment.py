"""How well a real photo and its render line up: a misregistered frame must show in numbers.

Photo and render differ in light, exposure and texture resolution, so they are compared by their
edges: the normalised cross-correlation (NCC) of gradient magnitudes, where the render saw the
mesh. The integer shift within +-``MAX_SHIFT_PX`` that maximises it is then refined to a hundredth
of a pixel by an upsampled DFT (Guizar-Sicairos, Thurman and Fienup, Opt. Lett. 33, 2008): the
three correlations the NCC is made of are evaluated at fractional shifts by matrix-multiply DFTs,
which interpolates the photo's gradients as a band-limited signal. A constant sub-pixel offset
across a job's shots is a systematic error (poses, mesh georeferencing or a pixel convention: see
docs/real-flights.md), where integer shifts show only "1 px off". A shot whose sub-pixel shift is
``MISREGISTERED_PX`` or more long (Euclidean) is misregistered.

``benchmarks/bench_subpixel.py`` compares this refinement with parabola and quadratic fits
through the integer peak's 3x3 neighbourhood on real renders.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

MAX_SHIFT_PX = 5
MISREGISTERED_PX = 1.5  # length of the sub-pixel shift, sqrt(dx^2 + dy^2)
REFINE_STEPS = 10  # grid points each side of the centre, per stage
REFINE_HUNDREDTHS = (10, 1)  # the stages' grid steps in hundredths of a pixel: +-1 px at 0.1, +-0.1 px at 0.01


def offset_px(alignment: dict[str, Any]) -> int:
    """How far (the larger axis, pixels) a stored alignment's integer best shift is from zero."""
    dx, dy = alignment["shift_px"]
    return max(abs(int(dx)), abs(int(dy)))


def subpixel_shift_px(alignment: dict[str, Any]) -> tuple[float, float]:
    """A stored alignment's sub-pixel shift (dx, dy); the integer one for datasets written before it."""
    dx, dy = alignment.get("subpixel_shift_px", alignment["shift_px"])
    return float(dx), float(dy)


def misregistration_px(alignment: dict[str, Any]) -> float:
    """How far (Euclidean, pixels) a stored alignment's sub-pixel shift is from zero."""
    return math.hypot(*subpixel_shift_px(alignment))


@dataclass(frozen=True)
class Alignment:
    ncc: float  # at zero shift, in [-1, 1]
    shift_px: tuple[int, int]  # (dx, dy): the render's content sits this far right/down of the photo's
    best_ncc: float  # at that shift
    subpixel_shift_px: tuple[float, float]  # the same, refined to 0.01 px (same signs)
    subpixel_ncc: float  # at that shift

    def as_dict(self) -> dict[str, object]:
        return {
            "ncc": self.ncc,
            "shift_px": list(self.shift_px),
            "best_ncc": self.best_ncc,
            "subpixel_shift_px": list(self.subpixel_shift_px),
            "subpixel_ncc": self.subpixel_ncc,
        }


NOTHING_TO_COMPARE = Alignment(0.0, (0, 0), 0.0, (0.0, 0.0), 0.0)


def gradient_magnitude(rgb: np.ndarray) -> np.ndarray:
    """Sobel gradient magnitude of the grey image, float64 (3x3 kernels: fine enough for 1 px shifts)."""
    grey = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2GRAY).astype(np.float64)
    gx = cv2.Sobel(grey, cv2.CV_64F, 1, 0, ksize=3)
    gy = cv2.Sobel(grey, cv2.CV_64F, 0, 1, ksize=3)
    return np.hypot(gx, gy)


@dataclass(frozen=True)
class NccTerms:
    """What the NCC at every shift is made of. With the core the image less ``max_shift`` pixels at
    each border, the NCC at shift (dx, dy) compares render pixel (u, v) of the core with photo pixel
    (u - dx, v - dy), over the core's valid pixels."""

    photo: np.ndarray  # HxW photo gradients less their mean over the valid core
    render: np.ndarray  # core-sized render gradients less their mean over the valid core, 0 where not valid
    mask: np.ndarray  # core-sized, 1.0 where valid
    max_shift: int

    @property
    def n(self) -> float:
        return float(self.mask.sum())

    def ncc(self, s_pr: np.ndarray, s_p: np.ndarray, s_pp: np.ndarray) -> np.ndarray:
        """The NCC from the sums over the core at each shift: photo x render, photo, photo^2 (under the mask)."""
        n, r = self.n, self.render
        s_r, s_rr = r.sum(), (r * r).sum()
        den = np.sqrt(np.maximum(s_pp - s_p**2 / n, 0.0) * max(s_rr - s_r**2 / n, 0.0))
        return np.clip(np.divide(s_pr - s_p * s_r / n, den, out=np.zeros_like(den), where=den > 0), -1.0, 1.0)


def ncc_terms(photo: np.ndarray, render: np.ndarray, valid: np.ndarray, max_shift: int) -> NccTerms | None:
    """The gradients of photo and render (HxWx3 uint8, same size) centred over the valid core; None
    when there is nothing to compare (the image no larger than the search, or under 2 valid pixels)."""
    if photo.shape != render.shape or valid.shape != render.shape[:2]:
        raise ValueError(f"photo {photo.shape}, render {render.shape} and mask {valid.shape} differ in size")
    h, w = valid.shape
    m = max_shift
    core = (slice(m, h - m), slice(m, w - m))
    if h <= 2 * m or w <= 2 * m or valid[core].sum() < 2:
        return None
    gp, gr = gradient_magnitude(photo), gradient_magnitude(render)
    mask = valid[core].astype(np.float64)
    n = mask.sum()
    p = gp - (gp[core] * mask).sum() / n
    r = (gr[core] - (gr[core] * mask).sum() / n) * mask
    return NccTerms(p, r, mask, m)


def integer_scores(t: NccTerms) -> np.ndarray:
    """The NCC at every integer shift, [dy + m, dx + m]. The sums are three correlations
    (``cv2.matchTemplate``, by DFT) of gradients centred first, so float32 loses little:
    12 MP photos align in seconds, not minutes."""

    def corr(image: np.ndarray, template: np.ndarray) -> np.ndarray:
        """[dy + m, dx + m]: the sum of image(u - dx, v - dy) template(u, v) over the core."""
        out = cv2.matchTemplate(image.astype(np.float32), template.astype(np.float32), cv2.TM_CCORR)
        return out.astype(np.float64)[::-1, ::-1]

    return t.ncc(corr(t.photo, t.render), corr(t.photo, t.mask), corr(t.photo * t.photo, t.mask))


def integer_peak(scores: np.ndarray) -> tuple[int, int]:
    """(dx, dy) of the highest score; ties go to the smaller shift."""
    m = scores.shape[0] // 2
    shifts = [(dx, dy) for dy in range(-m, m + 1) for dx in range(-m, m + 1)]
    return max(shifts, key=lambda s: (scores[s[1] + m, s[0] + m], -abs(s[0]) - abs(s[1])))


class UpsampledSums:
    """The NCC's three sums over the core (photo x render, photo, photo^2 under the mask) at any
    fractional shifts d = (dx, dy), as correlations sum_u image(u - d) template(u) by matrix-multiply DFTs.

    Four real FFTs of the whole image are taken once (render and mask zero outside the core); a grid
    of shifts then costs two small matrix products per sum. At integer shifts within +-max_shift the
    values are the direct sums (the core keeps shifted pixels inside the image, so nothing wraps);
    between them they are the band-limited interpolation.
    """

    def __init__(self, t: NccTerms) -> None:
        h, w = t.photo.shape
        m = t.max_shift
        core = (slice(m, h - m), slice(m, w - m))

        def spectrum(core_image: np.ndarray) -> np.ndarray:
            full = np.zeros((h, w))
            full[core] = core_image
            return np.fft.rfft2(full)

        photo, photo2 = np.fft.rfft2(t.photo), np.fft.rfft2(t.photo * t.photo)
        render, mask = spectrum(t.render), spectrum(t.mask)
        weight = np.full(photo.shape[1], 2.0) / (h * w)  # the other half of the spectrum: the conjugates
        weight[0] /= 2
        if w % 2 == 0:
            weight[-1] /= 2
        photo, photo2 = np.conj(photo) * weight, np.conj(photo2) * weight
        self.cross = [render * photo, mask * photo, mask * photo2]
        self.ky = np.fft.fftfreq(h) * h
        self.kx = np.arange(photo.shape[1], dtype=np.float64)
        self.h, self.w = h, w
        self.terms = t

    def ncc(self, dxs: np.ndarray, dys: np.ndarray) -> np.ndarray:
        """[j, i]: the NCC at shift (dxs[i], dys[j])."""
        ey = np.exp(2j * np.pi * np.outer(dys, self.ky) / self.h)
        ex = np.exp(2j * np.pi * np.outer(self.kx, dxs) / self.w)
        return self.terms.ncc(*(((ey @ c) @ ex).real for c in self.cross))


def refine(t: NccTerms, start: tuple[int, int]) -> tuple[tuple[float, float], float]:
    """The sub-pixel shift (dx, dy) near the integer ``start`` that maximises the NCC, and that NCC.

    All three sums are interpolated, not the numerator alone: where the photo's gradient energy
    changes across the image, the numerator's peak moves with it (by 0.2 px on a demo render against
    itself). Two grid stages: +-1 px around ``start`` at 0.1 px, then +-0.1 px around the best at
    0.01 px; shifts stay within +-max_shift, where the sums are exact at integers.
    """
    m = t.max_shift
    sums = UpsampledSums(t)
    best = (100 * start[0], 100 * start[1])  # hundredths of a pixel: the grid is exact in them
    score = float("nan")
    for step in REFINE_HUNDREDTHS:
        offsets = step * np.arange(-REFINE_STEPS, REFINE_STEPS + 1)
        xs = np.clip(best[0] + offsets, -100 * m, 100 * m)
        ys = np.clip(best[1] + offsets, -100 * m, 100 * m)
        scores = sums.ncc(xs / 100, ys / 100)
        j, i = grid_peak(scores)
        best, score = (int(xs[i]), int(ys[j])), float(scores[j, i])
    return (best[0] / 100, best[1] / 100), score


def grid_peak(scores: np.ndarray) -> tuple[int, int]:
    """[j, i] of the highest score of a square grid; ties go to the one nearest its centre (a photo
    without texture scores 0 everywhere and keeps its integer shift)."""
    c = scores.shape[0] // 2
    top = np.argwhere(scores == scores.max())
    j, i = min(top.tolist(), key=lambda ji: (ji[0] - c) ** 2 + (ji[1] - c) ** 2)
    return int(j), int(i)


def align(photo: np.ndarray, render: np.ndarray, valid: np.ndarray, max_shift: int = MAX_SHIFT_PX) -> Alignment:
    """Compare photo and render (same size, HxWx3 uint8) where ``valid`` (HxW bool) holds.

    For a shift (dx, dy) the render's pixel (u, v) is compared with the photo's (u - dx, v - dy):
    a render whose content lies 2 px right of the photo's reports dx = 2. Pixels within
    ``max_shift`` of the border are left out at every shift, so all shifts see the same pixels.
    The integer peak is refined to 0.01 px by ``refine``; an integer peak at the edge of the search
    is refined only inwards.
    """
    t = ncc_terms(photo, render, valid, max_shift)
    if t is None:
        return NOTHING_TO_COMPARE
    scores = integer_scores(t)
    best = integer_peak(scores)
    m = max_shift
    subpixel, subpixel_ncc = refine(t, best)
    return Alignment(float(scores[m, m]), best, float(scores[best[1] + m, best[0] + m]), subpixel, subpixel_ncc)
