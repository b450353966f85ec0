"""Large meshes: import time, time to the first accepted frame, seconds per frame and peak memory.

    python benchmarks/bench_meshes.py [--sizes 100000 1000000 1500000 5000000] [--frames 30]

Each size is a textured, georeferenced (UTM) terrain OBJ written by this script into a temporary
folder (a smooth grid, and a DSM-like surface of a real DSM's size, 1.45 M triangles, with its
90 k decimation), measured in a fresh process: a cold first job (caches empty), a warm 1-frame job and a warm
(1 + frames)-frame job, whose difference gives seconds per frame. Peak memory: the largest host
VmHWM of one job plus its Blender worker's, an upper bound on what they held together. The 1.5 M
mesh is also decimated to 100 k triangles (pymeshlab) to compare per-frame cost. Targets (issue 3):
1.5 M triangles reach the first frame in under 60 s and cost at most 2x per frame what the 100 k
decimation costs; under 4 GB peak memory at 5 M triangles.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import dsm_terrain, write_obj  # noqa: E402

UTM = np.array([466123.37, 5160456.81, 1500.0])
EXTENT_M = 1000.0


def terrain(faces: int) -> tuple[np.ndarray, np.ndarray]:
    """A wavy grid of about ``faces`` triangles over EXTENT_M, vertices in UTM."""
    n = int(round(np.sqrt(faces / 2))) + 1
    xs = np.linspace(-EXTENT_M / 2, EXTENT_M / 2, n)
    X, Y = np.meshgrid(xs, xs)
    Z = 3 * np.sin(X / 7) + 2 * np.cos(Y / 5) + 10 * np.sin(X / 130) * np.cos(Y / 90)
    idx = np.arange(n * n).reshape(n, n)
    a = idx[:-1, :-1].ravel()
    quads = np.column_stack([a, a + 1, a + n + 1, a + n])
    F = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])
    return np.column_stack([X.ravel(), Y.ravel(), Z.ravel()]) + UTM, F


def _hwm_kb(pid: int | str) -> int:
    try:
        with open(f"/proc/{pid}/status") as f:
            return next(int(ln.split()[1]) for ln in f if ln.startswith("VmHWM"))
    except (OSError, StopIteration):
        return 0


class ChildPeak(threading.Thread):
    """Polls the peak RSS (VmHWM) of this process's children: the Blender worker.

    RUSAGE_CHILDREN would not do: Linux carries the parent's peak across fork + exec into it."""

    def __init__(self) -> None:
        super().__init__(daemon=True)
        self.peak_kb = 0
        self.stop = threading.Event()

    def run(self) -> None:
        me = str(os.getpid())
        while not self.stop.wait(0.2):
            for pid in filter(str.isdigit, os.listdir("/proc")):
                try:
                    stat = open(f"/proc/{pid}/stat").read()
                except OSError:
                    continue
                if stat.rsplit(")", 1)[1].split()[1] == me:
                    self.peak_kb = max(self.peak_kb, _hwm_kb(pid))


def measure(mesh: Path, frames: int, out: Path) -> dict:
    """One mesh in this process: cold import, first frame, per-frame cost."""
    from synthgen.config import RenderConfig
    from synthgen.job.run import render
    from synthgen.mesh.load import load_mesh

    children = ChildPeak()
    children.start()
    t = time.monotonic()
    faces = len(load_mesh(mesh).faces)  # not kept: the job below loads its own, as a user's would
    import_s = time.monotonic() - t  # includes writing the recentred copy (cold cache)
    cfg = dict(mesh=str(mesh), width=640, height=480, device="cpu")

    host_peaks = []

    def job(n: int, name: str) -> float:
        # Each job's own peak, as if it ran alone (a user's job is one process): free what the last
        # job left to the garbage collector, then reset this process's high-water mark.
        gc.collect()
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
        t = time.monotonic()
        render(RenderConfig.of(n=n, out=str(out / name), **cfg), progress=False)
        host_peaks.append(_hwm_kb("self") / 1024)
        return time.monotonic() - t

    first_s = job(1, "first")  # what a user's first job waits for its first frame
    warm_s = job(1, "warm")  # the same with caches filled: the baseline for per-frame cost
    many_s = job(1 + frames, "many")
    children.stop.set()
    host, blender = max(host_peaks), children.peak_kb / 1024
    return {
        "faces": faces,
        "import_s": import_s,
        "first_frame_s": first_s,
        "s_per_frame": (many_s - warm_s) / frames,
        "host_mb": host,
        "blender_mb": blender,
        "peak_mb": host + blender,
    }


def make_mesh(folder: Path, kind: str, faces: int, decimate_to: int | None) -> Path:
    """A grid terrain, or a DSM-like one (buildings, trees, rough relief; see ``common.dsm_terrain``), in UTM."""
    V, F = terrain(faces) if kind == "grid" else dsm_terrain(faces)
    V = V + UTM if kind == "dsm" else V
    if decimate_to:
        from synthgen.mesh.proxy import decimate

        V, F = decimate(V - UTM, F, decimate_to)
        V += UTM
    return write_obj(folder / "site.obj", V, F)


def run_one(args: argparse.Namespace) -> None:
    """Measure in a fresh process, so the peak is the job's alone (the mesh is written by the parent)."""
    os.environ["SYNTHGEN_CACHE"] = str(Path(args.one).parent / "cache")
    print(json.dumps(measure(Path(args.one), args.frames, Path(args.one).parent)))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", type=int, nargs="+", default=[100_000, 1_000_000, 1_500_000, 5_000_000])
    p.add_argument("--frames", type=int, default=30)
    p.add_argument("--one", help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.one:
        return run_one(args)
    runs = [("grid", s, None) for s in args.sizes] + [("grid", 1_500_000, 100_000)]
    runs += [("dsm", 1_450_000, None), ("dsm", 1_450_000, 90_000)]
    print(
        f"{'mesh':>16} {'triangles':>10} {'import s':>9} {'first frame s':>14} {'s/frame':>8} "
        f"{'host MB':>8} {'Blender MB':>10} {'peak MB':>8}"
    )
    results = {}
    for kind, size, dec in runs:
        with tempfile.TemporaryDirectory() as tmp:
            mesh = make_mesh(Path(tmp), kind, size, dec)
            cmd = [sys.executable, __file__, "--one", str(mesh), "--frames", str(args.frames)]
            out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
        r = json.loads(out.splitlines()[-1])
        name = ("DSM " if kind == "dsm" else "") + f"{size / 1e6:g} M" + (f" -> {dec / 1e3:g} k" if dec else "")
        results[name] = r
        print(
            f"{name:>16} {r['faces']:>10,} {r['import_s']:>9.1f} {r['first_frame_s']:>14.1f} "
            f"{r['s_per_frame']:>8.3f} {r['host_mb']:>8.0f} {r['blender_mb']:>10.0f} {r['peak_mb']:>8.0f}",
            flush=True,
        )
    full, small = results.get("1.5 M"), results.get("1.5 M -> 100 k")
    if full and small:
        print(
            f"1.5 M: first frame {full['first_frame_s']:.1f} s (target < 60), per frame "
            f"{full['s_per_frame'] / small['s_per_frame']:.2f}x the 100 k decimation (target <= 2)"
        )
    full, small = results.get("DSM 1.45 M"), results.get("DSM 1.45 M -> 90 k")
    if full and small:
        print(
            f"DSM 1.45 M: per frame {full['s_per_frame'] / small['s_per_frame']:.2f}x its 90 k decimation "
            "(target <= 1.2)"
        )


if __name__ == "__main__":
    main()
