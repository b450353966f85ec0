"""The README's camera-realism figure, and the fit's figures on hard synthetic twins: a twin's photo, its
plain render and its render through the camera fitted by ``synthgen fit-camera``, side by side, with each
render's gap to the photo.

No real flight's photos can be fetched on the machines this is built on, so the twins are the hard
synthetic ones of ``tests/hard_twins.py``, made as hard as real ones: photos rendered at the true poses from
a 2 cm texture through a real camera's effects (``tests.hard_twins.CAMERA``: gains, gamma 2, vignetting,
Poisson-Gaussian noise, a 0.8 px blur, written as JPEG 90 files), the twin a decimated mesh with an 8 cm
texture (blurrier than the photos) at SfM poses off by known errors. Two twins of the same flight:

- ``sfm``: the poses off by 0.1-0.5 m and 0.1-0.5 deg (the renders 3-8.5 px off their photos);
- ``refined``: off by 0.5-2 cm and 0.005-0.02 deg (0.1-0.4 px), as after pose refinement.

For each it prints the truth beside the fit, the held-out shots' gap (every fourth shot) before and after
each effect, and the fit's time. The figure shows a held-out shot of the refined twin.

    python benchmarks/realism_figure.py [--out docs/realism_twin.jpg] [--work DIR] [--shots 8]
"""

from __future__ import annotations

import argparse
import platform
import resource
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
from PIL import Image

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from synthgen.camera.camfx import CameraEffects, vignetting_polynomial  # noqa: E402
from synthgen.commands.realism import (  # noqa: E402
    evaluate,
    fit_camera,
    narrowing,
    read_shots,
    register_shot,
    shot_figures,
    split,
)
from tests.hard_twins import (  # noqa: E402
    CAMERA,
    SMALL_ANGLE_ERROR_DEG,
    SMALL_POSITION_ERROR_M,
    make_hard_twin,
    render_twin,
)


def label(img: np.ndarray, lines: list[str]) -> np.ndarray:
    out = np.ascontiguousarray(img).copy()
    band = np.full((18 * len(lines) + 8, out.shape[1], 3), 255, np.uint8)
    for i, text in enumerate(lines):
        cv2.putText(band, text, (6, 18 + 18 * i), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    return np.concatenate([band, out], axis=0)


def cpu_s() -> float:
    """CPU seconds of this process and its finished children (the renders)."""
    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def flat_noise_sd(effects: CameraEffects, code: int) -> float:
    """The noise a camera leaves in its 8-bit image of a uniform grey (codes, green, the middle 200 x 200
    px): what its photos hold, after its blur and JPEG, and what a twin's residual can show of it."""
    from synthgen.camera.model import Intrinsics

    flat = np.full((240, 320, 3), code, np.uint8)
    intr = Intrinsics(320, 240, 300.0, 300.0, 159.5, 119.5)
    sds = [effects.apply(flat, intr, 7, i)[0][20:220, 60:260, 1].astype(np.float64).std() for i in range(4)]
    return float(np.mean(sds))


def report(name: str, twin: Path) -> tuple:
    shots, seed = read_shots(twin)
    fitting, held = split(shots)
    wall, cpu = time.perf_counter(), time.process_time()
    fit = fit_camera(fitting, seed)
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    truth = CameraEffects.from_dict(CAMERA)
    gains = 2**truth.exposure_ev * np.array(truth.white_balance)
    corner = np.hypot(160, 120) / 300.0
    print(
        f"\n== {name} twin: {len(fitting)} shots fitted, {len(held)} held out; fit {wall:.1f} s wall, {cpu:.1f} s CPU"
    )
    offs = ", ".join(f"{r.median_px:.1f}" for r in fit.registration)
    print(f"renders off their photos (median flow, px): {offs}; warped: {sum(r.warped for r in fit.registration)}")
    print(f"photometry on {fit.photometry_on}; sharpness of the fitted render {fit.sharpness_ratio:.3f}")
    for note in fit.notes:
        print(f"note: {note}")
    rows = [
        ("gains R G B", " ".join(f"{g:.4f}" for g in gains), " ".join(f"{g:.4f}" for g in fit.gains)),
        ("gamma", f"{truth.gamma:.4f}", f"{fit.gamma:.4f}"),
        (
            "vignetting fall-off at the corner",
            f"{1 - vignetting_polynomial(np.array([corner]), truth.vignetting)[0]:.4f}",
            f"{1 - vignetting_polynomial(np.array([corner]), fit.vignetting)[0]:.4f}",
        ),
        ("noise gain a", f"{truth.noise_gain:.3g}", f"{fit.noise_gain:.3g}"),
        ("read noise", f"{truth.read_noise:.3g}", f"{fit.read_noise:.3g}"),
        ("blur sigma px", f"{truth.blur_sigma_px}", f"{fit.blur_sigma_px:.3f}"),
        ("JPEG quality", f"{truth.jpeg_quality}", f"{fit.jpeg_quality}"),
    ]
    print(f"{'':<34} {'truth':>22} {'fitted':>22}")
    for what, t, f in rows:
        print(f"{what:<34} {t:>22} {f:>22}")
    fx = fit.effects()
    sds = " ".join(f"{c}: {flat_noise_sd(truth, c):.2f} / {flat_noise_sd(fx, c):.2f}" for c in (40, 110, 200))
    print(f"noise in the image of a uniform grey, codes (sd, truth / fitted) at render codes {sds}")
    print("held-out gap:")
    for step, total in narrowing(fit, held, seed):
        print(
            f"  {step:<26} SSIM {total['ssim']:.4f}  CIEDE2000 median {total['ciede2000_median']:5.2f}  "
            f"sharpness {total['sharpness_ratio']:.3f}"
        )
    registered = [register_shot(s) for s in held]
    if any(r.warped for _, r in registered):
        print("held-out gap, the renders warped onto their photos (lined-up pixels only):")
        for step, total in narrowing(fit, [s for s, _ in registered], seed):
            print(
                f"  {step:<26} SSIM {total['ssim']:.4f}  CIEDE2000 median {total['ciede2000_median']:5.2f}  "
                f"sharpness {total['sharpness_ratio']:.3f}"
            )
    return fit, held, seed


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default=str(REPO / "docs" / "realism_twin.jpg"))
    p.add_argument("--work", default=None, help="keep the twins here (default: a temporary folder)")
    p.add_argument("--shots", type=int, default=8)
    args = p.parse_args()
    work = Path(args.work or tempfile.mkdtemp(prefix="synthgen-realism-"))
    t0, c0 = time.perf_counter(), cpu_s()
    twins = {}
    for name, errors in (
        ("sfm", {}),
        ("refined", {"position_error_m": SMALL_POSITION_ERROR_M, "angle_error_deg": SMALL_ANGLE_ERROR_DEG}),
    ):
        folder = work / name
        if not (folder / "twin" / "manifest.json").exists():
            tw = make_hard_twin(folder, args.shots, photo_format="jpg", **errors)
            render_twin(tw, folder / "twin")
        twins[name] = folder / "twin"
    print(f"twins made in {time.perf_counter() - t0:.0f} s wall, {cpu_s() - c0:.0f} s CPU (Blender included)")
    report("sfm", twins["sfm"])
    fit, held, seed = report("refined", twins["refined"])

    fitted = fit.effects()
    shot = held[0]
    rgb = fitted.apply(shot.render, shot.intr, seed, shot.index)[0]
    before, after = evaluate(held)["total"], evaluate(held, fitted, seed)["total"]
    plain_fig, fitted_fig = shot_figures(shot.photo, shot.render, shot.valid), shot_figures(shot.photo, rgb, shot.valid)

    def gap(fig: dict[str, float]) -> str:
        return f"SSIM {fig['ssim']:.3f}  dE00 {fig['ciede2000_median']:.1f}  sharp {fig['sharpness_ratio']:.2f}"

    panels = [
        label(shot.photo, ["photo (hard synthetic twin: 2 cm", "texture, a real camera's effects)"]),
        label(shot.render, ["plain render (8 cm texture)", gap(plain_fig)]),
        label(rgb, ["render through fit-camera's fit", gap(fitted_fig)]),
    ]
    gutter = np.full((panels[0].shape[0], 6, 3), 255, np.uint8)
    figure = np.concatenate([panels[0], gutter, panels[1], gutter, panels[2]], axis=1)
    Image.fromarray(figure).save(args.out, quality=90)
    print(f"\nfigure {args.out} ({figure.shape[1]}x{figure.shape[0]}): held-out shot {shot.index} of the refined twin")
    print(
        f"held-out shots ({len(held)}): SSIM {before['ssim']:.4f} -> {after['ssim']:.4f}, "
        f"CIEDE2000 median {before['ciede2000_median']:.2f} -> {after['ciede2000_median']:.2f}"
    )
    print(f"{time.perf_counter() - t0:.0f} s wall in all on {platform.machine()}, work folder {work}")


if __name__ == "__main__":
    main()
