"""Milliseconds per ``synthgen.sensors.radar.simulate`` call on one core: the budget is 20 ms for a 640 x 480
frame, so a fresh simulation fits inside the data loader at every training step.

Depth maps are rendered demo-terrain frames (640 x 480, the paper's camera; rendered here unless
``--data`` names a synthgen dataset), with normals estimated from the depth (what ``--radar-source
simulated`` does for datasets without normals) and given (a dataset with a normal member), for each preset.

    python benchmarks/bench_radar.py [--data DIR] [--frames 20] [--repeats 5]
"""

from __future__ import annotations

import os

for _name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ[_name] = "1"  # one core, before numpy starts its thread pools

import argparse  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402

from synthgen import open_dataset  # noqa: E402
from synthgen.sensors.radar import PRESETS, normals_from_depth, simulate  # noqa: E402

DEMO = REPO / "meshes" / "demo_terrain.obj"


def frames(data: Path | None, count: int, scratch: Path) -> list:
    if data is None:
        from synthgen.config import RenderConfig
        from synthgen.job.run import render

        data = scratch / "demo"
        render(RenderConfig.of(mesh=str(DEMO), n=count, out=str(data), device="cpu"), progress=False)
    return [ds for _, ds in zip(range(count), open_dataset(data).iter_samples())]


def milliseconds(samples: list, preset: str, stored_normals: bool, repeats: int) -> tuple[float, float, float]:
    """(median, fastest, mean returns) over every frame and repeat, after one warm-up call per frame."""
    model = PRESETS[preset]
    normals = [normals_from_depth(s.depth, s.K) if stored_normals else None for s in samples]
    rng = np.random.default_rng(0)
    times, counts = [], []
    for s, n in zip(samples, normals):
        simulate(s.depth, s.K, n, model, None, rng)
        for _ in range(repeats):
            start = time.perf_counter()
            counts.append(len(simulate(s.depth, s.K, n, model, None, rng)))
            times.append(time.perf_counter() - start)
    return 1e3 * float(np.median(times)), 1e3 * float(np.min(times)), float(np.mean(counts))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, help="a synthgen dataset (default: render demo frames)")
    parser.add_argument("--frames", type=int, default=20)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as scratch:
        samples = frames(args.data, args.frames, Path(scratch))
    h, w = samples[0].depth.shape
    print(
        f"{platform.machine()}, {os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}; one thread; "
        f"{len(samples)} frames of {w} x {h}, {args.repeats} calls each"
    )
    print("| preset | normals | median ms | fastest ms | returns per frame |")
    print("| --- | --- | --- | --- | --- |")
    for preset in PRESETS:
        for stored in (False, True):
            median, fastest, returns = milliseconds(samples, preset, stored, args.repeats)
            print(
                f"| {preset} | {'given' if stored else 'from depth'} | {median:.1f} | {fastest:.1f} | {returns:.2f} |"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
