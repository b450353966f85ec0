"""Throughput with 1 and 2 local workers, and the Ray backend's overhead per shard.

Renders the demo mesh at 640x480 (baked, CPU) with each backend into a temp dir and prints frames
per second; Ray's overhead per shard is its extra wall time over the local single process,
divided by the shards (each Ray task starts its own Blender session and loads the mesh).
Run: python benchmarks/bench_scale.py [--n 100] [--shard-size 25]
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
from pathlib import Path

from synthgen.config import RenderConfig
from synthgen.job.run import render

DEMO = Path(__file__).resolve().parents[1] / "meshes" / "demo_terrain.obj"


def timed(out: Path, n: int, shard_size: int, **kw) -> float:
    config = RenderConfig.of(mesh=str(DEMO), n=n, out=str(out), shard_size=shard_size, device="cpu")
    t = time.perf_counter()
    render(config, progress=False, **kw)
    return time.perf_counter() - t


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--n", type=int, default=100)
    ap.add_argument("--shard-size", type=int, default=25)
    args = ap.parse_args()
    shards = -(-args.n // args.shard_size)
    runs = [
        ("local, 1 worker", {}),
        ("local, 2 workers", {"workers": 2}),
        ("ray (local cluster), 1 worker", {"backend": "ray", "workers": 1}),
        ("ray (local cluster), 2 workers", {"backend": "ray", "workers": 2}),
    ]
    times = {}
    with tempfile.TemporaryDirectory() as tmp:
        for k, (name, kw) in enumerate(runs):
            times[name] = timed(Path(tmp) / str(k), args.n, args.shard_size, **kw)
    print(
        f"machine: {platform.machine()}, {os.cpu_count()} cores; demo mesh, 640x480, baked, {args.n} frames "
        f"in {shards} shards of {args.shard_size}"
    )
    print(f"{'backend':34s} {'wall s':>8s} {'frames/s':>9s}")
    for name, t in times.items():
        print(f"{name:34s} {t:8.1f} {args.n / t:9.2f}")
    base = times["local, 1 worker"]
    overhead = (times["ray (local cluster), 1 worker"] - base) / shards
    print(
        f"ray overhead per shard (1 worker vs local): {overhead:.2f} s; rendering one shard takes "
        f"{base / shards:.2f} s here ({100 * overhead / (base / shards):.0f}% of it)"
    )


if __name__ == "__main__":
    main()
