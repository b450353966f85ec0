"""Seconds per accepted 640x480 frame: a synthgen job against Cycles alone over the same poses.

"Cycles alone" is ``cycles_loop.py``: one plain bpy session that imports the mesh once and renders
each pose of the job's dataset, moving only the camera (and the sun). A job's seconds per frame are
(T(n) - T(2)) / (n - 2) of two fresh jobs, so Blender's start and the mesh import cancel out as
they do in the loop. Targets (issue 15): every ratio within 1.5x, and the 1.45 M-triangle DSM
within 1.2x of its 90 k decimation per frame. Also the paper's recipe and the Embree floor.

    python benchmarks/bench_render.py [--frames 100] [--lit-frames 10] [--paper-frames 4] [--rows demo normal ...]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import trimesh
from trimesh.ray.ray_pyembree import RayMeshIntersector

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import (  # noqa: E402
    REPO,
    RenderConfig,
    cycles_alone_seconds_per_frame,
    dsm_terrain,
    iter_shard_meta,
    job_seconds,
    job_seconds_per_frame,
    open_dataset,
    write_obj,
)

DEMO = REPO / "meshes" / "demo_terrain.obj"


def embree_floor(out: Path, frames: int) -> float:
    """Seconds per frame to cast one ray per pixel centre through each written pose."""
    tm = trimesh.load(str(DEMO), force="mesh")
    caster = RayMeshIntersector(tm)
    ds = open_dataset(out)
    metas = [m for p in ds.shard_paths for m in iter_shard_meta(p)][:frames]
    W, H = ds.width, ds.height
    u, v = np.meshgrid(np.arange(W), np.arange(H))
    pix = np.stack([u.ravel(), v.ravel(), np.ones(u.size)], axis=1)
    t = time.perf_counter()
    for m in metas:
        T, K = np.array(m["T_world_from_cam"]), np.array(m["K"])
        d = pix @ np.linalg.inv(K).T @ T[:3, :3].T
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        caster.intersects_location(np.tile(T[:3, 3], (len(d), 1)), d, multiple_hits=False)
    return (time.perf_counter() - t) / len(metas)


def compare(name: str, config: RenderConfig, out: Path, workers: int = 1) -> dict:
    """The job's seconds per frame, and Cycles alone over the poses it wrote to ``out``."""
    config = dataclasses.replace(config, out=str(out))
    job = job_seconds_per_frame(config, workers)
    alone = cycles_alone_seconds_per_frame(out, config)
    row = {"name": name, "frames": config.n, "job": job, "alone": alone, "ratio": job / alone}
    print(f"{name:52s} {config.n:6d} {job:9.3f} {alone:12.3f} {row['ratio']:7.2f}x", flush=True)
    return row


ROWS = ("demo", "normal", "workers", "lit", "lens", "dsm", "paper")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=100, help="frames per baked job")
    ap.add_argument("--lit-frames", type=int, default=10, help="frames per lit 16-spp job")
    ap.add_argument("--paper-frames", type=int, default=4, help="accepted frames for the paper's recipe")
    ap.add_argument(
        "--rows",
        nargs="+",
        choices=ROWS,
        default=list(ROWS),
        help="what to measure (all): dsm is both DSM-like meshes, paper the paper's recipe and the Embree floor",
    )
    args = ap.parse_args()
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores; 640x480, Cycles on the CPU")
    print(f"{'job':52s} {'frames':>6s} {'job s/fr':>9s} {'Cycles s/fr':>12s} {'ratio':>8s}")
    rows = {}
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        demo = RenderConfig.of(mesh=str(DEMO), n=args.frames, out="-", device="cpu")
        if "demo" in args.rows or "paper" in args.rows:
            rows["demo"] = compare("demo mesh (39 k), baked, 1 spp", demo, tmp / "demo")
        if "normal" in args.rows:
            rows["normal"] = compare(
                "demo mesh, baked, --outputs rgb,depth,normal",
                demo.replace(outputs=("rgb", "depth", "normal")),
                tmp / "normal",
            )
        if "workers" in args.rows:
            rows["workers"] = compare("demo mesh, baked, 1 spp, --workers 2", demo, tmp / "workers", workers=2)
        if "lit" in args.rows:
            lit = demo.replace(n=args.lit_frames, shading="lit", samples=16)
            rows["lit"] = compare("demo mesh, lit (sun), 16 spp", lit, tmp / "lit")
        if "lens" in args.rows:
            rig = demo.replace(
                fx=600.215,
                fy=600.915,
                cx=316.8,
                cy=215.86,
                distortion_model="equidistant",
                distortion=(-0.12935, 0.06833, -0.09959, 0.04718),
            )  # the paper's rig at 640x480
            rows["lens"] = compare("demo mesh, baked, the rig's fisheye lens", rig, tmp / "lens")
        if "dsm" in args.rows:
            V, F = dsm_terrain(1_450_000)
            big = write_obj(tmp / "dsm.obj", V, F)
            from synthgen.mesh.proxy import decimate

            (tmp / "small").mkdir()
            small = write_obj(tmp / "small" / "dsm90k.obj", *decimate(V, F, 90_000))
            rows["dsm90k"] = compare(
                "DSM-like, 90 k triangles, baked", dataclasses.replace(demo, mesh=str(small)), tmp / "dsm90k"
            )
            rows["dsm"] = compare(
                "DSM-like, 1.45 M triangles, baked", dataclasses.replace(demo, mesh=str(big)), tmp / "dsm"
            )
        if "paper" in args.rows:
            floor = embree_floor(tmp / "demo", 20)
            paper_config = RenderConfig.of(
                mesh=str(DEMO),
                n=args.paper_frames,
                out=str(tmp / "paper"),
                device="cpu",
                shading="lit",
                samples=128,
                precheck=False,
            )
            paper = job_seconds(paper_config) / args.paper_frames
    if "paper" in args.rows:
        print(
            f"{'paper recipe (sun-lit, 128 spp, render then discard), per frame incl. start':52s} "
            f"{args.paper_frames:6d} {paper:9.3f}"
        )
        print(f"{'one Embree primary ray per pixel (trimesh), depth floor':52s} {20:6d} {floor:9.3f}")
    worst = max(r["ratio"] for r in rows.values())
    print(f"worst job / Cycles-alone ratio: {worst:.2f}x (target <= 1.5x)")
    if "normal" in rows and "demo" in rows:
        print(
            f"normals cost per frame: {rows['normal']['job'] / rows['demo']['job']:.2f}x the default job, "
            f"{rows['normal']['alone'] / rows['demo']['alone']:.2f}x in Cycles alone"
        )
    if "dsm" in rows:
        print(f"DSM 1.45 M / 90 k per frame: {rows['dsm']['job'] / rows['dsm90k']['job']:.2f}x (target <= 1.2x)")
    if "paper" in args.rows:
        print(
            f"speed-up over the paper's recipe: {paper / rows['demo']['job']:.0f}x (target >= 30x); "
            f"ratio to the Embree floor: {rows['demo']['job'] / floor:.2f}x (target <= 5x)"
        )


if __name__ == "__main__":
    main()
