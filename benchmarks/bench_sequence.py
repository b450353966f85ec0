"""Seconds per frame of a sequence job against a stills job on the same mesh and camera (the target:
within 1.1x), and of the same sequences with flow against them without (the target: within 15 ms a
frame): the camera moves, the scene does not re-sync, and flow is computed and encoded on the host
while Blender renders the next frame.

Each job's seconds per frame is (T(full) - T(base)) / (frames of full - frames of base) of two fresh jobs
of the same settings, after one that fills the caches, so Blender's start and the mesh import cancel
out; the CPU time of the host process and of Blender (its children) is taken the same way. A sequence
job's base is its first sequence and its full job ``--sequences`` of them (a sequence depends only on
(seed, index), so the base's frames are the full job's first); a stills job has as many frames. The
flow job flies the sequence job's poses (same seed): their difference per round is what flow costs.
Cycles' time per frame depends on the view (its altitude, what it sees), so the sequences are many and
short, and each round draws other flights and stills (seed = round). The kinds take turns ``--rounds``
times, so a machine shared with other work slows them alike; the medians are printed.

The breakdown: the host's steps in the flow job's full run, wall and CPU time of the thread that ran
them, per frame (the flow and its members run beside the frame's own members, on a thread of their own),
and the render loop's waits: for Blender's next frame, and for the writer, when two frames already wait
to be written (Blender then has no next frame to render).

    python benchmarks/bench_sequence.py [--sequences 8] [--frames 5] [--rounds 3] [--width 640 --height 480]
        [--dsm FACES] [--first-seed 0] [--json out.json] [--no-stills]
"""

from __future__ import annotations

import argparse
import collections
import concurrent.futures
import dataclasses
import json
import math
import os
import platform
import resource
import statistics
import tempfile
import threading
import time
import types
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
from common import REPO, dsm_terrain, job_seconds, write_obj  # type: ignore[import-not-found]

import synthgen.dataset.codec as codec
import synthgen.poses.sequence as sequence
import synthgen.render.session as session
import synthgen.sensors.flow as flow_sensor
from synthgen.config import RenderConfig

DEMO = REPO / "meshes" / "demo_terrain.obj"
FLOW = "sequence + flow"
STEPS: dict[str, list[float]] = collections.defaultdict(lambda: [0.0, 0.0])  # step: [wall s, thread CPU s]


def timed(step: Callable[..., str] | str, f: Callable[..., Any]) -> Callable[..., Any]:
    """``f``, adding its wall and thread CPU time to STEPS under ``step`` (or the name ``step`` gives its args)."""

    def g(*args: Any, **kwargs: Any) -> Any:
        wall, cpu = time.perf_counter(), time.thread_time()
        try:
            return f(*args, **kwargs)
        finally:
            s = STEPS[step(*args, **kwargs) if callable(step) else step]
            s[0] += time.perf_counter() - wall
            s[1] += time.thread_time() - cpu

    return g


def instrument() -> None:
    """Wrap the host's steps of a sequence job (module attributes, looked up at call time)."""
    exr_names = {"Y": "depth EXR", "AY": "flow EXR", "BGR": "normal EXR"}
    codec.encode_exr = timed(lambda ch: exr_names.get("".join(sorted(ch)), "other EXR"), codec.encode_exr)

    class Cv2(types.ModuleType):  # codec's cv2, its PNG encodes timed
        def __getattr__(self, name: str) -> Any:
            return getattr(cv2, name)

    proxy = Cv2("cv2")
    proxy.imencode = timed(lambda ext, img, *a: "flow mask PNG" if img.ndim == 2 else "RGB PNG", cv2.imencode)
    codec.cv2 = proxy  # type: ignore[assignment]
    flow_sensor.forward_flow = timed("forward_flow", flow_sensor.forward_flow)  # the rig's flow sensor's
    src = sequence.SequenceSource
    src._frame = timed("frame's members (all)", src._frame)  # type: ignore[method-assign]
    encoder = src.encoder

    def timed_encoder(self: Any, pose: Any) -> Any:
        return timed("writer's encode (all)", encoder(self, pose))

    src.encoder = timed_encoder  # type: ignore[method-assign]
    # The render loop (the main thread): waiting for Blender's next frame, and for the writer to catch up
    # (it lets two frames wait to be written, then waits; Blender is then left without a next frame).
    receive = session.BlenderSession.receive
    session.BlenderSession.receive = timed("render loop: Blender's frame", receive)  # type: ignore[method-assign]
    result = concurrent.futures.Future.result
    waits = timed("render loop: waits for the writer", result)

    def main_thread_timed(self: Any, timeout: float | None = None) -> Any:
        if threading.current_thread() is threading.main_thread():
            return waits(self, timeout)
        return result(self, timeout)

    concurrent.futures.Future.result = main_thread_timed  # type: ignore[method-assign]


def configs(
    mesh: Path, out: Path, sequences: int, frames: int, width: int, height: int, seed: int
) -> dict[str, RenderConfig]:
    """A job of each kind with ``sequences`` x ``frames`` frames."""
    n = sequences * frames
    base = RenderConfig.of(mesh=str(mesh), n=n, out=str(out), width=width, height=height, device="cpu", seed=seed)
    seq = dict(trajectory="random", sequences=sequences, frames=frames, rate=20.0)
    return {
        "stills": base,
        "sequence": base.replace(**seq),
        FLOW: base.replace(**seq, outputs=("rgb", "depth", "flow")),
    }


def cpu_seconds() -> tuple[float, float]:
    """(this process, its finished children: Blender) user + system CPU seconds so far."""
    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime, kids.ru_utime + kids.ru_stime


def per_frame(
    mesh: Path, name: str, sequences: int, frames: int, size: tuple[int, int], seed: int, tmp: Path
) -> tuple[float, float, float, dict[str, list[float]]]:
    """(wall, host CPU, Blender CPU) seconds per frame, (T(sequences) - T(1 sequence)) / ((sequences - 1) frames)
    of fresh jobs after one that fills the caches, and the full job's steps per frame."""

    def job(s: int, tag: str) -> tuple[float, float, float]:
        config = configs(mesh, tmp / tag, s, frames, *size, seed)[name]
        cpu = cpu_seconds()
        wall = job_seconds(dataclasses.replace(config, out=str(tmp / tag)))
        after = cpu_seconds()
        return wall, after[0] - cpu[0], after[1] - cpu[1]

    job(1, "warm")
    small = job(1, "base")
    STEPS.clear()
    full = job(sequences, "full")
    n = (sequences - 1) * frames
    steps = {k: [v / (sequences * frames) for v in s] for k, s in STEPS.items()}
    wall, host, blender = ((a - b) / n for a, b in zip(full, small, strict=True))
    return wall, host, blender, steps


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sequences", type=int, default=8)
    ap.add_argument("--frames", type=int, default=5)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--first-seed", type=int, default=0, help="round r draws seed first-seed + r")
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=480)
    ap.add_argument("--dsm", type=int, default=None, help="a DSM-like mesh of about this many triangles, not the demo")
    ap.add_argument("--json", type=Path, default=None, help="write every round's figures here")
    ap.add_argument("--no-stills", action="store_true", help="the two sequence jobs only (no ratio to stills)")
    args = ap.parse_args()
    instrument()
    results: dict[str, list[tuple[float, float, float]]] = {}
    steps: list[dict[str, list[float]]] = []
    load = [os.getloadavg()[0]]
    with tempfile.TemporaryDirectory() as meshdir:
        mesh = DEMO
        if args.dsm:
            mesh = write_obj(Path(meshdir) / "dsm.obj", *dsm_terrain(args.dsm))
        names = list(configs(mesh, Path("."), args.sequences, args.frames, args.width, args.height, 0))
        if args.no_stills:
            names.remove("stills")
        for seed in range(args.first_seed, args.first_seed + args.rounds):
            for name in names:
                with tempfile.TemporaryDirectory() as tmp:
                    size = (args.width, args.height)
                    wall, host, blender, s = per_frame(mesh, name, args.sequences, args.frames, size, seed, Path(tmp))
                results.setdefault(name, []).append((wall, host, blender))
                if name == FLOW:
                    steps.append(s)
                load.append(os.getloadavg()[0])
    mesh_name = f"a {args.dsm}-triangle DSM-like mesh" if args.dsm else "the demo mesh"
    print(
        f"# {platform.node()} ({platform.processor() or platform.machine()}, {os.cpu_count()} cores), {mesh_name}, "
        f"{args.width}x{args.height}, {args.sequences} sequences of {args.frames} frames (stills: as many), "
        f"median of {args.rounds} rounds (seeds {args.first_seed}-{args.first_seed + args.rounds - 1}); "
        f"load average {min(load):.1f}-{max(load):.1f}"
    )

    def med(name: str, i: int) -> float:
        return statistics.median(r[i] for r in results[name])

    stills = med("stills", 0) if "stills" in results else math.nan
    print("| job | s per frame | vs stills | host CPU s per frame | Blender CPU s per frame | rounds |")
    print("| --- | --- | --- | --- | --- | --- |")
    for name, values in results.items():
        rounds = " ".join(f"{v[0]:.3f}" for v in values)
        print(
            f"| {name} | {med(name, 0):.3f} | {med(name, 0) / stills:.2f}x | {med(name, 1):.3f} | "
            f"{med(name, 2):.3f} | {rounds} |"
        )
    diffs = [(f[0] - s[0], f[1] - s[1], f[2] - s[2]) for f, s in zip(results[FLOW], results["sequence"], strict=True)]
    wall, host, blender = (1e3 * statistics.median(d[i] for d in diffs) for i in range(3))
    print(
        f"\nflow costs {wall:+.0f} ms a frame (median of the rounds' differences, same poses: "
        f"{' '.join(f'{1e3 * d[0]:+.0f}' for d in diffs)}); host CPU {host:+.0f} ms, Blender CPU {blender:+.0f} ms"
    )
    print("\n| host step (flow job) | wall ms per frame | CPU ms per frame |\n| --- | --- | --- |")
    for step in sorted(steps[0], key=lambda k: -steps[0][k][1]):
        wall = statistics.median(s.get(step, [0.0, 0.0])[0] for s in steps)
        cpu = statistics.median(s.get(step, [0.0, 0.0])[1] for s in steps)
        print(f"| {step} | {1e3 * wall:.1f} | {1e3 * cpu:.1f} |")
    if args.json:
        args.json.write_text(json.dumps({"results": results, "steps": steps, "load": load}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
