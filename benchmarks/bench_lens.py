"""Seconds per 640x480 frame on the demo mesh: the pinhole vs each lens model (custom OSL camera).

Every lens gets the same K (the paper's validation rig binned to 640 x 480) and its own poses, and
its own warm Blender session (the first frame, which builds the BVH and compiles the camera shader,
is not counted). The sessions take turns frame by frame, so a machine shared with other jobs slows
them all alike; each frame is timed from submit to decoded planar depth (the Z-to-planar conversion
included); the median and the fastest frame (the least disturbed by other jobs) are reported.
Also times whole ``render`` jobs (pose checks, encoding, shards), one after the other.
Prints a table; run: python benchmarks/bench_lens.py [--frames 20]
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import tempfile
import time
from contextlib import ExitStack
from pathlib import Path

from synthgen.camera.calibration import CameraCalibration
from synthgen.camera.model import Distortion
from synthgen.config import RenderConfig
from synthgen.job.run import render
from synthgen.job.shards import scene_spec
from synthgen.mesh.load import load_mesh
from synthgen.poses.stills import PoseSearch
from synthgen.render.session import BlenderSession
from synthgen.sensors.rig import Rejections

DEMO = Path(__file__).resolve().parents[1] / "meshes" / "demo_terrain.obj"
RIG = (1280, 960, 1200.43, 1201.83, 634.10, 432.22)
LENSES = {
    "pinhole (none)": Distortion(),
    "equidistant (rig)": Distortion("equidistant", (-0.12935, 0.06833, -0.09959, 0.04718)),
    "radtan k1 k2 p1 p2 k3": Distortion("radtan", (-0.2834, 0.0981, 0.00027, -0.00041, -0.0152)),
    "radtan rational (8)": Distortion("radtan", (0.61, -0.12, 0.0004, -0.0003, 0.021, 0.93, 0.05, 0.008)),
}


def config_of(lens: Distortion, frames: int, out: Path) -> RenderConfig:
    cam = CameraCalibration(*RIG, "rig", distortion=lens).resized(640, 480)
    return RenderConfig.of(mesh=str(DEMO), n=frames, out=str(out), device="cpu", **cam.settings()).resolved()


def warm_frames(frames: int, tmp: Path) -> dict[str, tuple[float, float]]:
    """(median, fastest) seconds per frame of each lens, the sessions taking turns."""
    mesh = load_mesh(DEMO)
    with ExitStack() as stack:
        runs = {}
        for k, (name, lens) in enumerate(LENSES.items()):
            config = config_of(lens, frames, tmp / f"unused{k}")
            search = PoseSearch.for_mesh(config, mesh)
            poses = [search.find(i, 0, Rejections()) for i in range(frames + 1)]
            session = stack.enter_context(BlenderSession(scene_spec(config, mesh), tmp / f"log{k}.txt"))
            session.submit(poses[0])
            session.receive()
            runs[name] = (session, poses[1:], [])
        for i in range(frames):
            for session, poses, times in runs.values():
                t = time.perf_counter()
                session.submit(poses[i])
                session.receive()
                times.append(time.perf_counter() - t)
    return {name: (statistics.median(times), min(times)) for name, (_, _, times) in runs.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--frames", type=int, default=20)
    args = ap.parse_args()
    load = os.getloadavg()[0]
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, load {load:.1f}; demo mesh "
        f"{DEMO.name}, 640x480, baked shading, 1 spp, Cycles on the CPU, {args.frames} frames per lens"
    )
    with tempfile.TemporaryDirectory() as tmp:
        warm = warm_frames(args.frames, Path(tmp))
        job = {}
        for k, (name, lens) in enumerate(LENSES.items()):
            t = time.perf_counter()
            render(config_of(lens, args.frames, Path(tmp) / f"job{k}"), progress=False)
            job[name] = (time.perf_counter() - t) / args.frames
    print(f"load at the end {os.getloadavg()[0]:.1f}")
    print(
        f"{'lens':24s} {'warm s/frame: median':>21s} {'x pinhole':>10s} {'fastest':>8s} {'x pinhole':>10s} "
        f"{'render job s/frame':>19s} {'x pinhole':>10s}"
    )
    (m0, f0), j0 = warm["pinhole (none)"], job["pinhole (none)"]
    for name in LENSES:
        (m, f), j = warm[name], job[name]
        print(f"{name:24s} {m:21.3f} {m / m0:10.2f} {f:8.3f} {f / f0:10.2f} {j:19.3f} {j / j0:10.2f}")


if __name__ == "__main__":
    main()
