"""Seconds per frame of a rig of N cameras (``--rig``): one scene, its cameras rendered in turn.

Rigs of 1, 2 and 3 cameras of the same lens and size (the paper's fisheye rig binned to 640 x 480, a custom OSL
camera each, or with ``--pinhole`` its K without distortion, Blender's own camera; cam1 0.25 m to the right,
cam2 0.25 m to the left and turned down 10 deg), each its own warm Blender session on the demo terrain, taking
turns frame by frame so that a machine shared with other jobs slows them alike. Each frame is timed from submit
to every view decoded (planar depth; normals off); the median and the fastest frame are reported, and the ratio
to one camera, which the issue expects near N.
Prints a table; run: python benchmarks/bench_rig.py [--frames 20] [--pinhole]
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

import numpy as np
from scipy.spatial.transform import Rotation

from synthgen.camera.calibration import CameraCalibration
from synthgen.camera.model import Distortion
from synthgen.camera.rig import RigCamera
from synthgen.config import RenderConfig
from synthgen.job.shards import scene_spec
from synthgen.mesh.load import load_mesh
from synthgen.poses.stills import PoseSearch
from synthgen.render.session import BlenderSession
from synthgen.sensors.rig import Rejections

DEMO = Path(__file__).resolve().parents[1] / "meshes" / "demo_terrain.obj"
FISHEYE = Distortion("equidistant", (-0.12935, 0.06833, -0.09959, 0.04718))
LENS = CameraCalibration(1280, 960, 1200.43, 1201.83, 634.10, 432.22, "rig", distortion=FISHEYE).resized(640, 480)


def mount(x_m: float, pitch_deg: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("x", pitch_deg, degrees=True).as_matrix()
    T[0, 3] = x_m
    return T


PINHOLE = CameraCalibration(1280, 960, 1200.43, 1201.83, 634.10, 432.22, "rig").resized(640, 480)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--pinhole", action="store_true", help="pinhole cameras (Blender's own) instead of the fisheye")
    args = ap.parse_args()
    lens = PINHOLE if args.pinhole else LENS
    others = (RigCamera("cam1", lens, mount(0.25, 0.0)), RigCamera("cam2", lens, mount(-0.25, -10.0)))
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, load "
        f"{os.getloadavg()[0]:.1f}; demo mesh {DEMO.name}, 640x480 {'pinhole' if args.pinhole else 'equidistant'} "
        "per camera, baked shading, 1 spp, "
        f"Cycles on the CPU, {args.frames} frames per rig"
    )
    mesh = load_mesh(DEMO)
    with tempfile.TemporaryDirectory() as tmp, ExitStack() as stack:
        config = RenderConfig.of(mesh=str(DEMO), n=args.frames, out=str(Path(tmp) / "unused"), **lens.settings())
        config = config.resolved()
        # cam0's poses (the same for every rig); the cameras beside it see the terrain at these altitudes
        search = PoseSearch.for_mesh(config.replace(altitude=(20.0, 50.0), tilt=10.0), mesh)
        poses = [search.find(i, 0, Rejections()) for i in range(args.frames + 1)]
        runs = {}
        for n in range(3):
            spec = scene_spec(config, mesh, cameras=others[:n])
            session = stack.enter_context(BlenderSession(spec, Path(tmp) / f"log{n}.txt"))
            session.submit(poses[0])  # the first frame builds the BVH and compiles the shaders: not counted
            session.receive()
            runs[n + 1] = (session, [])
        for pose in poses[1:]:
            for session, times in runs.values():
                t = time.perf_counter()
                session.submit(pose)
                session.receive()
                times.append(time.perf_counter() - t)
    print(f"load at the end {os.getloadavg()[0]:.1f}")
    print(f"{'cameras':>7s} {'s/frame median':>15s} {'x one camera':>13s} {'fastest':>8s} {'x one camera':>13s}")
    m1, f1 = statistics.median(runs[1][1]), min(runs[1][1])
    for n, (_, times) in runs.items():
        m, f = statistics.median(times), min(times)
        print(f"{n:7d} {m:15.3f} {m / m1:13.2f} {f:8.3f} {f / f1:13.2f}")


if __name__ == "__main__":
    main()
