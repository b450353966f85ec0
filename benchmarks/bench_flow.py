"""Milliseconds per ``synthgen.sensors.flow.forward_flow`` call on one core, for a 640 x 480 frame seen through a
pinhole, a radial-tangential and an equidistant lens: the budget is 15 ms a frame.

Frame pairs fly over the demo terrain (60 m above the ground, 20 degrees off nadir, 2 m and a degree
of heading between frames); their planar depth is cast by synthgen's own ray caster (Embree where
installed), so the depth has the terrain's relief, and part of every frame leaves the next one.
The first call of each camera computes its pixel rays (kept afterwards) and is not timed. Besides wall
time, the process's CPU time per call: on a shared machine it leaves out the time spent waiting for a core.

    python benchmarks/bench_flow.py [--pairs 5] [--repeats 20]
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

from synthgen.camera.model import R_WORLD_FROM_NADIR_CAM, Distortion, Intrinsics, rays_through, rot_x, rot_z  # noqa: E402
from synthgen.mesh.load import load_mesh  # noqa: E402
from synthgen.mesh.raycast import RayCaster  # noqa: E402
from synthgen.sensors.flow import forward_flow  # noqa: E402

DEMO = REPO / "meshes" / "demo_terrain.obj"
# The lenses of tests/test_lens.py at 640 x 480: a drone camera calibrated by OpenCV (plumb bob) and the
# paper's Kannala-Brandt rig, binned.
LENSES = {
    "pinhole": Intrinsics(640, 480, 533.655, 534.9, 320.35, 239.2),
    "radtan": Intrinsics(
        640,
        480,
        533.655,
        534.9,
        320.35,
        239.2,
        distortion=Distortion("radtan", (-0.2834, 0.0981, 0.00027, -0.00041, -0.0152)),
    ),
    "equidistant": Intrinsics(
        640,
        480,
        600.215,
        600.915,
        316.8,
        215.86,
        distortion=Distortion("equidistant", (-0.12935, 0.06833, -0.09959, 0.04718)),
    ),
}


def pose(caster: RayCaster, x: float, y: float, heading_deg: float) -> np.ndarray:
    ground = float(caster.surface_height(np.array([[x, y]]))[0])
    T = np.eye(4)
    T[:3, :3] = rot_z(np.radians(heading_deg)) @ R_WORLD_FROM_NADIR_CAM @ rot_x(np.radians(20.0))
    T[:3, 3] = [x, y, ground + 60.0]
    return T


def planar_depth(caster: RayCaster, intr: Intrinsics, T: np.ndarray) -> np.ndarray:
    """Planar depth through every pixel centre (0 where a ray misses the mesh), float32."""
    us, vs = np.meshgrid(np.arange(intr.width, dtype=np.float64), np.arange(intr.height, dtype=np.float64))
    rays = rays_through(intr, us.ravel(), vs.ravel())  # z = 1
    dirs = rays @ T[:3, :3].T
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    hits, idx = caster.first_hits(np.tile(T[:3, 3], (len(dirs), 1)), dirs)
    depth = np.zeros(len(dirs))
    depth[idx] = (hits - T[:3, 3]) @ T[:3, 2]
    return depth.reshape(intr.height, intr.width).astype(np.float32)


def milliseconds(caster: RayCaster, intr: Intrinsics, pairs: int, repeats: int) -> tuple[float, float, float, float]:
    """(median, fastest, median CPU time, share of pixels valid) over every pair and repeat."""
    times, cpu, valid = [], [], []
    for i in range(pairs):
        Ta, Tb = pose(caster, -40.0 + 10 * i, 10.0 * i, 5.0 * i), pose(caster, -38.0 + 10 * i, 10.0 * i, 5.0 * i + 1)
        da, db = planar_depth(caster, intr, Ta), planar_depth(caster, intr, Tb)
        forward_flow(da, intr, Ta, Tb, db)  # the camera's pixel rays, once
        for _ in range(repeats):
            start, start_cpu = time.perf_counter(), time.process_time()
            _, mask = forward_flow(da, intr, Ta, Tb, db)
            times.append(time.perf_counter() - start)
            cpu.append(time.process_time() - start_cpu)
        valid.append(float((mask == 0).mean()))
    return (
        1e3 * float(np.median(times)),
        1e3 * float(np.min(times)),
        1e3 * float(np.median(cpu)),
        float(np.mean(valid)),
    )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pairs", type=int, default=5)
    parser.add_argument("--repeats", type=int, default=20)
    args = parser.parse_args()
    cv2.setNumThreads(1)
    mesh = load_mesh(DEMO)
    caster = RayCaster(mesh.vertices, mesh.faces)
    print(
        f"{platform.machine()}, {os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}; one thread; "
        f"{args.pairs} frame pairs of 640 x 480, {args.repeats} calls each"
    )
    print("| lens | median ms | fastest ms | median CPU ms | pixels valid |")
    print("| --- | --- | --- | --- | --- |")
    for name, intr in LENSES.items():
        median, fastest, cpu, valid = milliseconds(caster, intr, args.pairs, args.repeats)
        print(f"| {name} | {median:.1f} | {fastest:.1f} | {cpu:.1f} | {100 * valid:.1f} % |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
