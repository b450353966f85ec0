"""The host renderer against Cycles, side by side in one run: frames per second, start-up, memory.

For DSM-like meshes of 90 k and 1.45 M faces (``common.dsm_terrain``, a 2048 px texture), 640 x 480, baked
shading, the same job with ``--renderer cycles`` and ``--renderer host`` in turn:

- seconds per frame once running: (T(n) - T(2)) / (n - 2) of fresh jobs, start-up cancelling out
  (``common.job_seconds_per_frame``);
- start-up: a whole job of one frame (interpreter, mesh load, Blender's import or the host's BVH, the frame),
  the host's twice: the first parses the OBJ's UVs and materials and keeps them in the cache, the next loads them;
- the renderers alone on the same poses: Cycles in a plain bpy loop (``cycles_loop.py``) and
  ``HostRenderer.render``, the median frame;
- memory: the peak resident memory of the job's process tree (synthgen and, for Cycles, Blender), sampled every
  0.1 s, for one frame on a 5 M-face mesh.

    python benchmarks/bench_host.py [--frames 12] [--faces 90000 1450000] [--memory-faces 5000000]

Prints one line per measurement and a JSON summary last.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import psutil

sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import cycles_alone_seconds_per_frame, dsm_terrain, job_seconds_per_frame, write_obj  # noqa: E402

from synthgen.config import RenderConfig, intrinsics_of  # noqa: E402
from synthgen.dataset.reader import iter_shard_meta, open_dataset  # noqa: E402
from synthgen.mesh.load import load_mesh  # noqa: E402
from synthgen.mesh.surface import load_surface  # noqa: E402
from synthgen.render.host import HostRenderer  # noqa: E402

RENDERERS = ("cycles", "host")


def job_config(mesh: Path, out: Path, renderer: str, n: int) -> RenderConfig:
    return RenderConfig.of(mesh=str(mesh), out=str(out), n=n, width=640, height=480, renderer=renderer, seed=1)


def cli_job(mesh: Path, out: Path, renderer: str, n: int = 1) -> tuple[float, float]:
    """(wall seconds, peak resident GiB of the process tree) of ``synthgen render`` as a user runs it."""
    args = [sys.executable, "-m", "synthgen", "render", "--mesh", str(mesh), "--out", str(out), "--n", str(n)]
    args += ["--width", "640", "--height", "480", "--renderer", renderer, "--seed", "1", "--quiet"]
    t = time.perf_counter()
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    root = psutil.Process(proc.pid)
    peak = 0
    while proc.poll() is None:
        try:
            tree = [root, *root.children(recursive=True)]
            peak = max(peak, sum(p.memory_info().rss for p in tree if p.is_running()))
        except psutil.Error:
            pass
        time.sleep(0.1)
    wall = time.perf_counter() - t
    if proc.returncode != 0:
        raise RuntimeError(proc.stderr.read().decode() if proc.stderr else "render failed")
    return wall, peak / 2**30


def host_alone_seconds_per_frame(dataset: Path, config: RenderConfig) -> float:
    """The poses a dataset holds through ``HostRenderer.render`` alone (no job around it): the median frame."""
    mesh = load_mesh(config.mesh, config.up_axis)
    path, local_from_file = mesh.blender_source
    renderer = HostRenderer(load_surface(path, local_from_file))
    intr = intrinsics_of(config)
    times = []
    for meta in (m for p in open_dataset(dataset).shard_paths for m in iter_shard_meta(p)):
        T = np.asarray(meta["T_world_from_cam"])
        T[:3, 3] -= mesh.offset
        t = time.perf_counter()
        renderer.render(intr, T)
        times.append(time.perf_counter() - t)
    renderer.close()
    return float(np.median(times[1:]))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=12)
    ap.add_argument("--faces", type=int, nargs="+", default=[90_000, 1_450_000])
    ap.add_argument("--memory-faces", type=int, default=5_000_000)
    args = ap.parse_args()
    summary: dict[str, dict[str, float]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        for faces in [*args.faces, *([args.memory_faces] if args.memory_faces else [])]:  # 0: no memory run
            V, F = dsm_terrain(faces)
            mesh = write_obj(root / f"dsm{faces}.obj", V, F)
            key = f"{len(F)} faces"
            row: dict[str, float] = {}
            for renderer, run in (("cycles", ""), ("host", ""), ("host", "_again")):  # again: the cached geometry
                wall, peak = cli_job(mesh, root / f"start-{renderer}{run}-{faces}", renderer)
                row[f"{renderer}{run}_start_s"] = round(wall, 2)
                row[f"{renderer}{run}_peak_gib"] = round(peak, 2)
                print(f"{key}: {renderer}{run} one-frame job {wall:.1f} s, peak memory {peak:.2f} GiB", flush=True)
            if faces != args.memory_faces:
                for renderer in RENDERERS:
                    config = job_config(mesh, root / f"run-{renderer}-{faces}", renderer, args.frames)
                    spf = job_seconds_per_frame(dataclasses.replace(config))
                    row[f"{renderer}_s_per_frame"] = round(spf, 4)
                    print(f"{key}: {renderer} {spf:.3f} s per frame ({1 / spf:.1f} frames/s)", flush=True)
                row["speed_up"] = round(row["cycles_s_per_frame"] / row["host_s_per_frame"], 2)
                print(f"{key}: host {row['speed_up']:.2f}x Cycles' frames per second in a job", flush=True)
                # The renderers alone, the same poses: a plain bpy loop (cycles_loop.py) and HostRenderer.render.
                dataset = root / f"run-cycles-{faces}"
                config = job_config(mesh, dataset, "cycles", args.frames)
                row["cycles_alone_s_per_frame"] = round(cycles_alone_seconds_per_frame(dataset, config), 4)
                row["host_alone_s_per_frame"] = round(host_alone_seconds_per_frame(dataset, config), 4)
                row["alone_speed_up"] = round(row["cycles_alone_s_per_frame"] / row["host_alone_s_per_frame"], 2)
                print(
                    f"{key}: alone, Cycles {row['cycles_alone_s_per_frame']:.3f} s, host "
                    f"{row['host_alone_s_per_frame']:.3f} s per frame ({row['alone_speed_up']:.2f}x)",
                    flush=True,
                )
            summary[key] = row
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
