"""Seconds per accepted 640x480 frame on the demo mesh: synthgen's default vs the paper's recipe.

Also times the floor for depth: one Embree primary ray per pixel (trimesh), over the same poses.
Prints a table; run: python benchmarks/bench_render.py [--frames 100] [--paper-frames 4]
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np
import trimesh
from trimesh.ray.ray_pyembree import RayMeshIntersector

from synthgen.config import RenderConfig
from synthgen.dataset.reader import iter_shard_meta, open_dataset
from synthgen.run import render

DEMO = Path(__file__).resolve().parents[1] / "meshes" / "demo_terrain.obj"


def timed_render(config: RenderConfig) -> tuple[float, dict]:
    t = time.perf_counter()
    summary = render(config, progress=False)
    return time.perf_counter() - t, summary.stats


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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--frames", type=int, default=100, help="accepted frames for synthgen's default recipe")
    ap.add_argument("--paper-frames", type=int, default=4, help="accepted frames for the paper's recipe")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        ours_out = Path(tmp) / "ours"
        ours_s, ours_stats = timed_render(RenderConfig(mesh=str(DEMO), n=args.frames, out=str(ours_out), device="cpu"))
        paper_s, paper_stats = timed_render(RenderConfig(
            mesh=str(DEMO), n=args.paper_frames, out=str(Path(tmp) / "paper"), device="cpu",
            shading="lit", samples=128, precheck=False))
        floor = embree_floor(ours_out, 20)
    ours = ours_s / args.frames
    paper = paper_s / args.paper_frames
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores; "
          f"demo mesh {DEMO.name}, 640x480, Cycles on the CPU")
    print(f"{'recipe':58s} {'frames':>6s} {'accept':>7s} {'s/accepted frame':>17s}")
    print(f"{'synthgen default (baked emission, 1 spp, ray-cast pre-check)':58s} {args.frames:6d} "
          f"{ours_stats['acceptance_rate']:7.1%} {ours:17.3f}")
    print(f"{'paper recipe (sun-lit, 128 spp, render then discard)':58s} {args.paper_frames:6d} "
          f"{paper_stats['acceptance_rate']:7.1%} {paper:17.3f}")
    print(f"{'one Embree primary ray per pixel (trimesh), depth floor':58s} {20:6d} {'':7s} {floor:17.3f}")
    print(f"speed-up over the paper's recipe: {paper / ours:.0f}x (target >= 30x)")
    print(f"ratio to the Embree floor: {ours / floor:.2f}x (target <= 5x)")


if __name__ == "__main__":
    main()
