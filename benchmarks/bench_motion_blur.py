"""Milliseconds of motion blur (``exposure_time_s``, synthgen.camera.motionblur) per 640 x 480 frame, one core, at
a few streak lengths: ``CameraEffects.apply`` with only an exposure time, minus nothing (the sRGB decode
and encode around it are included: what a dataset pays), for a global shutter and for a rolling shutter
(each row's own instant: per-row poses).

The frame is a 640 x 480 crop of the demo terrain's texture; depth a plane 20 m below a nadir camera,
tilted (8 % slope) so that streaks vary across the image; the camera moves level along x at the speed
that gives the stated median streak over a 10 ms exposure. Each figure is the median of ``--repeats``
calls after one untimed call; besides wall time, the process's CPU time per call.

    python benchmarks/bench_motion_blur.py [--repeats 10]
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
from bench_camfx import INTR, frame  # noqa: E402  (the same frame and camera as the other effects' benchmark)

from synthgen.camera.camfx import CameraEffects  # noqa: E402
from synthgen.camera.motion import constant_velocity  # noqa: E402

HEIGHT_M = 20.0
EXPOSURE_S = 0.01


def plane_depth() -> np.ndarray:
    """Planar depth of the plane z = 0.08 x seen from (0, 0, HEIGHT_M) straight down."""
    x = (np.arange(INTR.width) - INTR.cx) / INTR.fx
    return np.repeat((HEIGHT_M / (1.0 + 0.08 * x))[None].astype(np.float32), INTR.height, axis=0)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=10)
    args = p.parse_args()
    cv2.setNumThreads(1)
    rgb, depth = frame(), plane_depth()
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T[2, 3] = HEIGHT_M
    print(f"motion blur on one 640x480 frame, {platform.processor() or platform.machine()}, one core")
    print(f"{'shutter':<10} {'streak px':>9} {'taps':>5} {'wall ms':>8} {'cpu ms':>8}")
    for readout in (None, 0.02):
        for streak in (2.0, 8.0, 32.0):
            speed = streak * HEIGHT_M / (INTR.fx * EXPOSURE_S)
            motion = constant_velocity(T, np.array([speed, 0.0, 0.0]))
            fx = CameraEffects(exposure_time_s=EXPOSURE_S, readout_time_s=readout)
            _, meta = fx.apply(rgb, INTR, 0, 0, depth=depth, motion=motion)
            wall, cpu = [], []
            for i in range(args.repeats):
                t, c = time.perf_counter(), time.process_time()
                fx.apply(rgb, INTR, 0, i + 1, depth=depth, motion=motion)
                wall.append(time.perf_counter() - t)
                cpu.append(time.process_time() - c)
            blur = meta["motion_blur_px"]
            print(
                f"{'global' if readout is None else 'rolling':<10} {blur['median']:9.1f} {blur['taps']:5d} "
                f"{1e3 * np.median(wall):8.1f} {1e3 * np.median(cpu):8.1f}"
            )
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")


if __name__ == "__main__":
    main()
