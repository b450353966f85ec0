"""Seconds per 640x480 frame on the demo mesh: a global shutter vs a rolling shutter (each frame its own
camera shader, with its 480 row poses baked in, which Cycles compiles again), pinhole and radtan lens.

One warm Blender session per camera (the first frame, which builds the BVH, is not counted); the sessions
take turns frame by frame, so a machine shared with other jobs slows them alike. Each frame is timed from
submit to decoded planar depth (for the rolling shutter: the row table's shader source written, compiled,
rendered, and the Z pass turned into each row's planar depth). Median and fastest frame reported; the
difference is the rolling shutter's cost per sample (mostly the shader's compile).
Run: python benchmarks/bench_rolling_shutter.py [--frames 10]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import statistics
import tempfile
import time
from contextlib import ExitStack
from pathlib import Path

import numpy as np

from synthgen.camera.model import camera_shader
from synthgen.camera.motion import constant_velocity, row_times_s
from synthgen.config import RenderConfig, intrinsics_of
from synthgen.job.shards import scene_spec
from synthgen.mesh.load import load_mesh
from synthgen.poses.stills import PoseSearch
from synthgen.render.session import BlenderSession
from synthgen.sensors.rig import Rejections

DEMO = Path(__file__).resolve().parents[1] / "meshes" / "demo_terrain.obj"
CAMERAS = {"pinhole": ("none", ()), "radtan": ("radtan", (-0.2834, 0.0981, 0.00027, -0.00041, -0.0152))}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=10)
    args = ap.parse_args()
    mesh = load_mesh(DEMO)
    tmp = Path(tempfile.mkdtemp(prefix="bench-rs-"))
    rows: dict[str, list[float]] = {}
    with ExitStack() as stack:
        runs = []
        for name, (model, coeffs) in CAMERAS.items():
            config = RenderConfig.of(
                mesh=str(DEMO),
                out=str(tmp / name),
                n=args.frames + 1,
                device="cpu",
                distortion_model=model,
                distortion=coeffs,
            ).resolved()
            intr = intrinsics_of(config)
            search = PoseSearch.for_mesh(config, mesh)
            poses = [search.find(i, 0, Rejections()) for i in range(args.frames + 1)]
            spec = dataclasses.replace(scene_spec(config, mesh), custom_camera=True)
            for shutter in ("global", "rolling"):
                session = stack.enter_context(BlenderSession(spec, tmp / f"{name}-{shutter}.log"))
                runs.append((f"{name}, {shutter} shutter", session, poses, intr, shutter == "rolling"))
        t0 = time.monotonic()
        for i in range(args.frames + 1):
            for label, session, poses, intr, rolling in runs:
                pose = poses[i]
                table = None
                t = time.monotonic()
                if rolling:
                    motion = constant_velocity(pose.T_local_from_cam, np.array([10.0, 0.0, 0.0]))
                    table = motion.T_ref_from_cam_at(row_times_s(intr.height, 0.03))
                session.submit(pose, table)
                session.receive()
                if i:
                    rows.setdefault(label, []).append(time.monotonic() - t)
        wall = time.monotonic() - t0
    intr = intrinsics_of(RenderConfig.of(mesh=str(DEMO), out=str(tmp / "x"), n=1).resolved())
    table = constant_velocity(np.eye(4), np.array([10.0, 0, 0])).T_ref_from_cam_at(row_times_s(intr.height, 0.03))
    t = time.monotonic()
    source = camera_shader(intr, table)
    make_s = time.monotonic() - t
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores (shared), {wall:.0f} s")
    print(f"shader source with {intr.height} rows: {len(source) / 1024:.0f} KiB, built in {make_s * 1e3:.1f} ms")
    print(f"{'camera':<28} {'median s':>9} {'fastest s':>9}")
    for label, times in rows.items():
        print(f"{label:<28} {statistics.median(times):>9.3f} {min(times):>9.3f}")


if __name__ == "__main__":
    main()
