"""How close each sub-pixel refinement of the alignment gets to the truth, on real renders.

The cases are ``tests/test_subpixel.py``'s: twins of a textured terrain whose poses are turned by
0.25 to 0.7 px in x and y, through a pinhole and a radtan lens (truth: OpenCV's projection of the
turn, its mean over the valid pixels), at several texture scales, and the demo rendered as its own
photos (truth: zero). Each refinement starts from the same integer NCC peak:

- integer: the integer peak itself, unrefined (``shift_px``);
- dft: ``synthgen.camera.alignment.refine``, the upsampled DFT of all three of the NCC's sums (what synthgen uses);
- dft-numerator: the same, but maximising the NCC's numerator alone (its denominator left out);
- quadratic: a 2-D quadratic (6 coefficients, least squares) through the peak's 3x3 NCC neighbourhood;
- parabola: a 1-D parabola per axis through the peak and its two neighbours on that axis.

"camera-like": the photos changed as a camera would (gamma, gain, noise). "texels": the texture's
lattice as texels (linear interpolation between them, as Cycles samples an image), not smoothed.

Prints, per case and method, the largest and the median error (the larger axis, pixels) over its shots.

    python benchmarks/bench_subpixel.py [--work DIR] [--shots]
"""

from __future__ import annotations

import argparse
import platform
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from synthgen.camera.alignment import NccTerms, UpsampledSums, integer_peak, integer_scores, ncc_terms, refine  # noqa: E402
from synthgen.dataset.reader import Sample, open_dataset  # noqa: E402
from tests.conftest import DEMO_MESH  # noqa: E402
from tests.subpixel_twins import LENS, SHIFTS_PX, render_stills, render_turned_twin, write_site, write_turned_twin  # noqa: E402

Shift = tuple[float, float]
# name: (lattice cells over the 40 m site, smooth, lens, photos changed as a camera would); 512 cells are
# 7.8 cm apart, 2 to 3 px at 8 to 12 m
CASES = {
    "smooth 512 cells, pinhole": (512, True, None, False),
    "smooth 512 cells, radtan": (512, True, LENS, False),
    "smooth 512, radtan, camera-like": (512, True, LENS, True),
    "smooth 256 cells, pinhole": (256, True, None, False),
    "texels 512 cells, pinhole": (512, False, None, False),
    "smooth 1024 cells, pinhole": (1024, True, None, False),
}


def integer(t: NccTerms, scores: np.ndarray) -> Shift:
    dx, dy = integer_peak(scores)
    return float(dx), float(dy)


def dft(t: NccTerms, scores: np.ndarray) -> Shift:
    return refine(t, integer_peak(scores))[0]


def dft_numerator(t: NccTerms, scores: np.ndarray) -> Shift:
    """``refine``'s grid search on the numerator sum alone."""
    sums = UpsampledSums(t)
    best = np.array(integer_peak(scores), dtype=np.float64)
    for step in (0.1, 0.01):
        xs, ys = best[0] + step * np.arange(-10, 11), best[1] + step * np.arange(-10, 11)
        ey = np.exp(2j * np.pi * np.outer(ys, sums.ky) / sums.h)
        ex = np.exp(2j * np.pi * np.outer(sums.kx, xs) / sums.w)
        numerator = ((ey @ sums.cross[0]) @ ex).real
        j, i = np.unravel_index(int(np.argmax(numerator)), numerator.shape)
        best = np.array([xs[i], ys[j]])
    return float(best[0]), float(best[1])


def neighbourhood(scores: np.ndarray) -> tuple[tuple[int, int], np.ndarray]:
    peak = integer_peak(scores)
    m = scores.shape[0] // 2
    iy, ix = peak[1] + m, peak[0] + m
    if not (0 < ix < scores.shape[1] - 1 and 0 < iy < scores.shape[0] - 1):
        raise ValueError("peak at the edge of the search")
    return peak, scores[iy - 1 : iy + 2, ix - 1 : ix + 2]


def quadratic(t: NccTerms, scores: np.ndarray) -> Shift:
    """The stationary point of s = c0 + c1 x + c2 y + c3 x^2 + c4 xy + c5 y^2 fitted to the 9 scores."""
    (px, py), nb = neighbourhood(scores)
    y, x = (g.ravel().astype(np.float64) for g in np.mgrid[-1:2, -1:2])
    c = np.linalg.lstsq(np.column_stack([np.ones(9), x, y, x * x, x * y, y * y]), nb.ravel(), rcond=None)[0]
    ox, oy = np.linalg.solve([[2 * c[3], c[4]], [c[4], 2 * c[5]]], [-c[1], -c[2]])
    return px + float(ox), py + float(oy)


def parabola(t: NccTerms, scores: np.ndarray) -> Shift:
    (px, py), nb = neighbourhood(scores)

    def vertex(a: float, b: float, c: float) -> float:
        return 0.5 * (a - c) / (a - 2 * b + c)

    return px + vertex(*nb[1, :]), py + vertex(*nb[:, 1])


METHODS: dict[str, Callable[[NccTerms, np.ndarray], Shift]] = {
    "integer": integer,
    "dft": dft,
    "dft-numerator": dft_numerator,
    "quadratic": quadratic,
    "parabola": parabola,
}


def errors(pairs: list[tuple[Sample, Shift]]) -> dict[str, list[float]]:
    """Per method, each shot's error (the larger axis) against its truth."""
    out: dict[str, list[float]] = {name: [] for name in METHODS}
    for s, truth in pairs:
        t = ncc_terms(s.photo, s.rgb, s.depth > 0, 5)
        assert t is not None
        scores = integer_scores(t)
        for name, method in METHODS.items():
            dx, dy = method(t, scores)
            out[name].append(max(abs(dx - truth[0]), abs(dy - truth[1])))
    return out


def as_a_camera(images: Path, seed: int = 1) -> None:
    """The photos changed as a camera would: gamma 0.9, gain 1.05, noise of 2 grey levels (as
    ``tests/colmap_flight.py`` makes its photos, less the JPEG)."""
    rng = np.random.default_rng(seed)
    for path in sorted(images.glob("*.png")):
        rgb = cv2.imread(str(path)).astype(np.float32) / 255
        photo = np.clip(255 * 1.05 * rgb**0.9 + rng.normal(0, 2, rgb.shape), 0, 255).astype(np.uint8)
        cv2.imwrite(str(path), photo)


def turned_case(
    work: Path, cells: int, smooth: bool, lens: dict | None, camera_like: bool
) -> list[tuple[Sample, Shift]]:
    site = write_site(work / "site", cells, smooth)
    render_stills(site, work / "stills", n=2, lens=lens, seed=3)
    poses, images, shots = write_turned_twin(work / "stills", work / "model", SHIFTS_PX)
    if camera_like:
        as_a_camera(images)
    render_turned_twin(site, poses, images, work / "twin")
    samples = list(open_dataset(work / "twin").iter_samples())
    return [(s, shot.truth(s)[0]) for shot, s in zip(shots, samples)]


def demo_case(work: Path) -> list[tuple[Sample, Shift]]:
    render_stills(DEMO_MESH, work / "stills", n=3, lens=None, size=(160, 120, None))
    poses, images, _ = write_turned_twin(work / "stills", work / "model", ((0.0, 0.0),))
    render_turned_twin(DEMO_MESH, poses, images, work / "twin")
    return [(s, (0.0, 0.0)) for s in open_dataset(work / "twin").iter_samples()]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--work", type=Path, help="keep the sites, photos and twins here (default: a temporary folder)")
    p.add_argument("--shots", action="store_true", help="print every shot's errors too")
    args = p.parse_args()
    print(
        f"{platform.processor() or platform.machine()}, Python {platform.python_version()}; error = "
        "|estimate - truth|, the larger axis, px: max / median over the case's shots"
    )
    print(f"{'case':34s} {'shots':>5s} " + " ".join(f"{name:>15s}" for name in METHODS))
    with tempfile.TemporaryDirectory() as tmp:
        work = args.work or Path(tmp)
        cases: dict[str, Callable[[Path], list[tuple[Sample, Shift]]]] = {
            name: (lambda folder, c=c: turned_case(folder, *c)) for name, c in CASES.items()
        }
        cases["demo as its own photos"] = demo_case
        for k, (name, make) in enumerate(cases.items()):
            t = time.perf_counter()
            err = errors(make(work / f"case{k}"))
            cells = " ".join(f"{max(e):7.3f}/{np.median(e):.3f}" for e in err.values())
            print(f"{name:34s} {len(err['dft']):5d} {cells}   ({time.perf_counter() - t:.0f} s)", flush=True)
            if args.shots:
                for i in range(len(err["dft"])):
                    print(f"  shot {i}: " + ", ".join(f"{m} {e[i]:.3f}" for m, e in err.items()))


if __name__ == "__main__":
    main()
