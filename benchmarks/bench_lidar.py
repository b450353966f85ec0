"""Milliseconds per ``synthgen.sensors.lidar.scan`` on one core: the target is 30 ms for an OS1-64 (1024 x 64 beams).

Scans are cast from the poses a stills render of the demo terrain would use (``PoseSearch``: 1-51 m above
the surface, the default mount), against the same mesh the render's host side uses; every preset, with
the share of the time Embree's first-hit query takes (``RayCaster.first_hits_along`` on the same rays).

    python benchmarks/bench_lidar.py [--poses 20] [--repeats 5] [--mesh FILE]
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

import numpy as np  # noqa: E402

from synthgen.config import RenderConfig  # noqa: E402
from synthgen.mesh.load import load_mesh  # noqa: E402
from synthgen.poses.stills import PoseSearch  # noqa: E402
from synthgen.sensors.lidar import PRESETS, T_CAM_FROM_LIDAR, T_world_from_lidar, beams, scan  # noqa: E402

DEMO = REPO / "meshes" / "demo_terrain.obj"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mesh", type=Path, default=DEMO)
    parser.add_argument("--poses", type=int, default=20)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    mesh = load_mesh(args.mesh)
    search = PoseSearch.for_mesh(RenderConfig.of(mesh=str(args.mesh), n=args.poses, out="-"), mesh)
    poses = [T_world_from_lidar(search.first(i).T_local_from_cam, T_CAM_FROM_LIDAR) for i in range(args.poses)]
    caster = search.caster
    print(
        f"{platform.machine()}, {os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}; one thread; "
        f"{args.mesh.name} ({len(mesh.faces)} triangles), {len(poses)} poses, {args.repeats} scans each"
    )
    print("| preset | rays | median ms | fastest ms | of which the cast (Embree + planes), median ms | points |")
    print("| --- | --- | --- | --- | --- | --- |")
    rng = np.random.default_rng(0)
    for name, model in PRESETS.items():
        b = beams(model)
        times, casts, counts = [], [], []
        for T in poses:
            scan(model, caster, T, rng)  # warm-up
            origins = b.origins @ T[:3, :3].T + T[:3, 3]
            directions = b.directions @ T[:3, :3].T
            for _ in range(args.repeats):
                start = time.perf_counter()
                counts.append(len(scan(model, caster, T, rng)))
                times.append(time.perf_counter() - start)
                start = time.perf_counter()
                caster.first_hits_along(origins, directions)
                casts.append(time.perf_counter() - start)
        print(
            f"| {name} | {model.rays_per_scan} | {1e3 * np.median(times):.1f} | {1e3 * np.min(times):.1f} | "
            f"{1e3 * np.median(casts):.1f} | {np.mean(counts):.0f} |"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
