"""What labels cost per 640x480 frame on the demo mesh: the render with the face AOV against without it, and the
host's part on one core (the class and instance looked up, both PNGs encoded).

Two warm Blender sessions on the same poses, one with the face AOV (``SceneSpec.faces``) and one without, take
turns frame by frame (which goes first alternating; the first frame, which builds the BVH, is not counted), each
frame timed from submit to decoded (the ids read on the host); the median of the paired differences, and the
fastest against the fastest, are reported. The host's part is timed on the frames the labelled session
rendered, one thread, for two face tables (.npy sources with instances): a site's few classes (six, in 50 m
cells, and 60 instances of 20 m) and random classes and instances per triangle, the worst case for the PNGs.
Prints a table; run: python benchmarks/bench_labels.py [--frames 20]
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

from synthgen.config import RenderConfig
from synthgen.dataset.codec import encode_label_png
from synthgen.job.run import render
from synthgen.job.shards import scene_spec
from synthgen.mesh.load import load_mesh
from synthgen.poses.stills import PoseSearch
from synthgen.render.session import BlenderSession
from synthgen.sensors.labels import Source, build_face_labels
from synthgen.sensors.rig import Rejections

DEMO = Path(__file__).resolve().parents[1] / "meshes" / "demo_site.obj"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--frames", type=int, default=20)
    args = ap.parse_args()
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, load "
        f"{os.getloadavg()[0]:.1f}; {DEMO.name}, 640x480, baked shading, 1 spp, Cycles on the CPU, {args.frames} frames"
    )
    mesh = load_mesh(DEMO)
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        rng = np.random.default_rng(0)
        F = len(mesh.faces)
        centre = mesh.vertices[mesh.faces].mean(axis=1)
        cell = np.floor(centre[:, :2] / 50.0).astype(np.int64)
        site_classes = np.array([2, 3, 5, 6, 9, 11])[(cell[:, 0] * 7 + cell[:, 1] * 13) % 6]
        blob = np.floor(centre[:, :2] / 20.0).astype(np.int64)
        site_instances = np.where(
            (blob[:, 0] * 5 + blob[:, 1] * 3) % 10 == 0, (blob[:, 0] + 100 * blob[:, 1]) % 60 + 1, 0
        )
        sources = {
            "a site's few classes": np.column_stack([site_classes, site_instances]),
            "random per triangle": np.column_stack([rng.integers(1, 300, F), rng.integers(0, 5000, F)]),
        }
        tables = {}
        for k, (name, values) in enumerate(sources.items()):
            np.save(tmp / f"faces{k}.npy", values)
            t = time.perf_counter()
            tables[name] = build_face_labels(mesh, (Source(tmp / f"faces{k}.npy"),), None, 0.5)
            built = time.perf_counter() - t
        config = RenderConfig.of(mesh=str(DEMO), n=args.frames, out=str(tmp / "unused"), width=640, height=480)
        config = config.resolved()
        search = PoseSearch.for_mesh(config, mesh)
        poses = [search.find(i, 0, Rejections()) for i in range(args.frames + 1)]
        plain = scene_spec(config, mesh)
        with ExitStack() as stack:
            sessions = {
                "without labels": stack.enter_context(BlenderSession(plain, tmp / "log0.txt")),
                "with the face AOV": stack.enter_context(
                    BlenderSession(dataclasses.replace(plain, faces=True), tmp / "log1.txt")
                ),
            }
            times: dict[str, list[float]] = {name: [] for name in sessions}
            frames = []
            for session in sessions.values():
                session.submit(poses[0])
                session.receive()
            for i in range(1, args.frames + 1):
                order = list(sessions.items())
                for name, session in order if i % 2 else order[::-1]:  # each first every other frame
                    t = time.perf_counter()
                    session.submit(poses[i])
                    _, frame = session.receive()
                    times[name].append(time.perf_counter() - t)
                    if frame.face is not None:
                        frames.append(frame)
        host: dict[str, list[float]] = {name: [] for name in tables}
        for name, table in tables.items():
            for frame in frames:
                assert frame.face is not None
                t = time.perf_counter()
                labels, instances = table.images(frame.face)
                encode_label_png(labels)
                assert instances is not None
                encode_label_png(instances)
                host[name].append(time.perf_counter() - t)
    print(f"face table: {len(mesh.faces)} triangles, built in {built:.2f} s (Blender's polygons exported and matched)")
    print("the render (wall, Cycles on both cores; the ids decoded on the host):")
    print(f"{'':22s} {'s/frame median':>15s} {'fastest':>8s}")
    for name, ts in times.items():
        print(f"{name:22s} {statistics.median(ts):15.4f} {min(ts):8.4f}")
    without, with_aov = times.values()
    paired = [b - a for a, b in zip(without, with_aov, strict=True)]  # the same pose, one after the other
    f0, f1 = min(without), min(with_aov)
    print(
        f"the face AOV adds {1000 * statistics.median(paired):.1f} ms per frame (median of the paired differences, "
        f"frame by frame), {1000 * (f1 - f0):.1f} ms (fastest against fastest)"
    )
    print("host, one core: labels and instances looked up, both PNGs encoded (on the job's writer thread):")
    for name, ts in host.items():
        print(f"  {name:22s} median {1000 * statistics.median(ts):5.1f} ms, fastest {1000 * min(ts):5.1f} ms per frame")
    print(
        f"whole render jobs, {args.frames} samples each (pose search, render, encoding, shards), one after the other:"
    )
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        np.save(tmp / "site.npy", sources["a site's few classes"])
        jobs = {"without labels": {}, "--labels (a site's classes)": {"labels": (str(tmp / "site.npy"),)}}
        for k, (name, extra) in enumerate(jobs.items()):
            job = RenderConfig.of(
                mesh=str(DEMO), n=args.frames, out=str(tmp / f"job{k}"), width=640, height=480, **extra
            )
            t = time.perf_counter()
            render(job, progress=False)
            print(f"  {name:28s} {(time.perf_counter() - t) / args.frames:.4f} s per sample")


if __name__ == "__main__":
    main()
