"""Cycles on a GPU against Cycles on the CPU: the same samples of the demo mesh on each device, checked
by ``verify``, compared pixel by pixel (depth within 1 mm where both hit, RGB PSNR), with frames/s.

    python benchmarks/gpu_render_check.py --frames 200 --devices optix cuda          # on a GPU machine
    python benchmarks/gpu_render_check.py --frames 4 --devices cpu --width 160      # this script's smoke test

Seeds and poses are the same on every device (poses come from the host), so any difference is the
device's own rounding; a lens row renders the rig's fisheye too (OSL cameras run on OptiX and the CPU).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from synthgen.config import RenderConfig  # noqa: E402
from synthgen.dataset.reader import open_dataset  # noqa: E402
from synthgen.dataset.verify import verify  # noqa: E402
from synthgen.errors import SynthgenError  # noqa: E402
from synthgen.job.run import render  # noqa: E402

DEMO = REPO / "meshes" / "demo_terrain.obj"
RIG_LENS = {
    "fx": 600.215,
    "fy": 600.915,
    "cx": 316.8,
    "cy": 215.86,
    "distortion_model": "equidistant",
    "distortion": (-0.12935, 0.06833, -0.09959, 0.04718),
}  # the paper's rig binned to 640 x 480


def run(out: Path, device: str, frames: int, width: int, lens: bool) -> float:
    """Frames/s of one job (Blender's start included: a few seconds of the total)."""
    k = width / 640  # the rig's K at this width, pixel centres kept: (u + 0.5) k - 0.5
    extra = (
        {
            **RIG_LENS,
            "fx": RIG_LENS["fx"] * k,
            "fy": RIG_LENS["fy"] * k,
            "cx": (RIG_LENS["cx"] + 0.5) * k - 0.5,
            "cy": (RIG_LENS["cy"] + 0.5) * k - 0.5,
        }
        if lens
        else {}
    )
    config = RenderConfig.of(
        mesh=str(DEMO),
        n=frames,
        out=str(out),
        width=width,
        height=width * 3 // 4,
        device=device,
        shard_size=max(frames // 2, 1),
        **extra,
    )
    t = time.perf_counter()
    render(config, progress=False)
    seconds = time.perf_counter() - t
    problems, _ = verify(out)
    if problems:
        raise SynthgenError(f"{out}: verify found {len(problems)} problem(s), first: {problems[0]}")
    return frames / seconds


def compare(a: Path, b: Path) -> tuple[float, float, float]:
    """(share of pixels whose depth differs by more than 1 mm, max |depth difference| m, RGB PSNR dB)."""
    over, worst, se, n = 0, 0.0, 0.0, 0
    for x, y in zip(open_dataset(a).iter_samples(), open_dataset(b).iter_samples()):
        diff = np.abs(x.depth.astype(np.float64) - y.depth)
        over += int((diff > 1e-3).sum())
        worst = max(worst, float(diff.max()))
        se += float(((x.rgb.astype(np.float64) - y.rgb) ** 2).sum())
        n += x.depth.size
    mse = se / (3 * n)
    return over / n, worst, float("inf") if mse == 0 else 10 * np.log10(255.0**2 / mse)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--frames", type=int, default=200)
    p.add_argument("--devices", nargs="+", default=["optix", "cuda"], help="compared with the CPU")
    p.add_argument("--width", type=int, default=640)
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        for lens in (False, True):
            name = "the rig's fisheye" if lens else "pinhole"
            cpu = Path(tmp) / f"reference-{lens}"
            rate = run(cpu, "cpu", args.frames, args.width, lens)
            print(f"{name}, cpu: {rate:.2f} frames/s ({args.frames} frames, {args.width} px wide)", flush=True)
            for device in args.devices:
                if lens and device == "cuda":
                    print(f"{name}, cuda: skipped (Cycles runs OSL cameras on OptiX and the CPU only)")
                    continue
                out = Path(tmp) / f"{device}-{lens}"
                try:
                    rate = run(out, device, args.frames, args.width, lens)
                except SynthgenError as exc:
                    print(f"{name}, {device}: FAILED: {exc}", flush=True)
                    continue
                over, worst, psnr = compare(cpu, out)
                print(
                    f"{name}, {device}: {rate:.2f} frames/s; against the CPU: {100 * over:.4f}% of pixels' "
                    f"depth off by more than 1 mm (max {1000 * worst:.3f} mm), RGB PSNR {psnr:.1f} dB",
                    flush=True,
                )


if __name__ == "__main__":
    main()
