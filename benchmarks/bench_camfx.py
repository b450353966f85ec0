"""Milliseconds per ``CameraEffects.apply`` on one 640 x 480 frame, one core: each effect alone, then all
of them (the budget is 10 ms a frame), for the two presets and a model with every effect on.

The frame is a 640 x 480 crop of the demo terrain's texture (JPEG's cost depends on the content: a real
texture, not noise). Each figure is the median of ``--repeats`` calls after one untimed call (which
builds the cached maps and tables); besides wall time, the process's CPU time per call, which on a shared
machine leaves out the time spent waiting for a core.

    python benchmarks/bench_camfx.py [--repeats 30]
"""

from __future__ import annotations

import os

for _name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ[_name] = "1"  # one core, before numpy starts its thread pools

import argparse  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from synthgen.camera.camfx import PRESETS, CameraEffects  # noqa: E402
from synthgen.camera.model import Intrinsics  # noqa: E402

INTR = Intrinsics(640, 480, 533.84, 533.84, 319.5, 239.5)
ALL = CameraEffects(
    name="all",
    exposure_ev=(-0.5, 0.5),
    white_balance=((0.9, 1.1), 1.0, (0.9, 1.1)),
    vignetting=(-0.3, 0.05),
    noise_gain=(1e-4, 1e-3),
    read_noise=(1e-3, 5e-3),
    response="gamma",
    gamma=(2.0, 2.4),
    blur_sigma_px=(0.5, 1.0),
    jpeg_quality=(85, 95),
)
ALONE = {
    "exposure + white balance": CameraEffects(exposure_ev=0.3, white_balance=(1.1, 1.0, 0.9)),
    "vignetting": CameraEffects(vignetting=(-0.3, 0.05)),
    "noise": CameraEffects(noise_gain=5e-4, read_noise=2e-3),
    "response (gamma)": CameraEffects(response="gamma", gamma=2.2),
    "response (measured table)": CameraEffects(
        response="table", response_table=((0, 0), (0.1, 0.3), (0.5, 0.75), (1, 1))
    ),
    "blur": CameraEffects(blur_sigma_px=0.8),
    "jpeg": CameraEffects(jpeg_quality=90),
}


def frame() -> np.ndarray:
    tex = cv2.imread(str(REPO / "meshes" / "demo_terrain.jpg"))[:, :, ::-1]
    h, w = tex.shape[:2]
    crop = tex[: min(h, 960), : min(w, 1280)]
    return np.ascontiguousarray(cv2.resize(crop, (640, 480), interpolation=cv2.INTER_AREA))


def timed(fx: CameraEffects, rgb: np.ndarray, repeats: int) -> tuple[float, float, float]:
    """(median wall, median CPU, fastest wall) ms of ``repeats`` calls: on a shared machine the
    fastest call is the one least disturbed by other jobs (the medians moved by 50 % between runs here)."""
    fx.apply(rgb, INTR, 0, 0)
    wall, cpu = [], []
    for i in range(repeats):
        t, c = time.perf_counter(), time.process_time()
        fx.apply(rgb, INTR, 0, i + 1)
        wall.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
    return 1e3 * float(np.median(wall)), 1e3 * float(np.median(cpu)), 1e3 * float(np.min(wall))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=30)
    args = p.parse_args()
    cv2.setNumThreads(1)
    rgb = frame()
    print(f"camera effects on one 640x480 frame, {platform.processor() or platform.machine()}, one core")
    print(f"{'effects':<28} {'wall ms':>8} {'cpu ms':>8} {'fastest':>8}")
    cpus = {}
    for name, fx in [*ALONE.items(), *((f"preset {k}", v) for k, v in PRESETS.items()), ("all effects", ALL)]:
        wall, cpus[name], fastest = timed(fx, rgb, args.repeats)
        print(f"{name:<28} {wall:8.2f} {cpus[name]:8.2f} {fastest:8.2f}")
    # this shared machine's speed moves by 1.5x from hour to hour: the same cost in a unit that moves with it
    print(f"all effects cost {cpus['all effects'] / cpus['jpeg']:.2f} libjpeg round trips of the same frame (CPU)")
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")


if __name__ == "__main__":
    main()
