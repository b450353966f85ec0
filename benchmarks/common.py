"""What the benchmarks share: a job's seconds per frame, and the same poses through Cycles alone."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from synthgen.camera.model import blender_camera, blender_matrix_world, camera_shader  # noqa: E402
from synthgen.config import RenderConfig, intrinsics_of  # noqa: E402
from synthgen.dataset.reader import iter_shard_meta, open_dataset  # noqa: E402
from synthgen.job.run import render  # noqa: E402
from synthgen.mesh.load import load_mesh  # noqa: E402

LOOP = Path(__file__).with_name("cycles_loop.py")


def job_seconds(config: RenderConfig, workers: int = 1) -> float:
    """Wall time of one whole job (fresh output directory), Blender's start and the mesh import included."""
    t = time.perf_counter()
    render(config, progress=False, workers=workers)
    return time.perf_counter() - t


def job_seconds_per_frame(config: RenderConfig, workers: int = 1, base_frames: int = 2) -> float:
    """Per accepted frame once running: (T(n) - T(base)) / (n - base) of two fresh jobs of the same
    settings after one that fills the caches, so start-up and import cancel out as they do in the
    Cycles-alone loop. The n-frame job writes to ``config.out``, which must not exist yet."""
    with tempfile.TemporaryDirectory() as tmp:
        job_seconds(dataclasses.replace(config, n=base_frames, out=str(Path(tmp) / "warm")), workers)  # caches
        t_small = job_seconds(dataclasses.replace(config, n=base_frames, out=str(Path(tmp) / "base")), workers)
    return (job_seconds(config, workers) - t_small) / (config.n - base_frames)


def sun_direction(elevation_deg: float, azimuth_deg: float) -> list[float]:
    e, a = np.radians(elevation_deg), np.radians(azimuth_deg)
    return [float(np.sin(a) * np.cos(e)), float(np.cos(a) * np.cos(e)), float(np.sin(e))]


def cycles_alone_seconds_per_frame(dataset: Path, config: RenderConfig) -> float:
    """The poses a synthgen dataset holds, rendered by ``cycles_loop.py`` (plain bpy, no synthgen)."""
    ds = open_dataset(dataset)
    metas = [m for p in ds.shard_paths for m in iter_shard_meta(p)]
    mesh = load_mesh(config.mesh, config.up_axis)
    path, local_from_file = mesh.blender_source
    intr = intrinsics_of(config)
    cam = blender_camera(intr)
    matrices = []
    for m in metas:
        T = np.asarray(m["T_world_from_cam"])
        T[:3, 3] -= mesh.offset
        matrices.append(blender_matrix_world(T).tolist())
    spec = {
        "mesh": str(path),
        "local_from_file": local_from_file.tolist(),
        "width": ds.width,
        "height": ds.height,
        "lens_mm": cam.lens_mm,
        "shift": [cam.shift_x, cam.shift_y],
        "shading": config.render.shading,
        "samples": config.render.samples,
        "camera_matrices": matrices,
        "camera_shader": None if intr.is_pinhole else camera_shader(intr),
        "normals": "normal" in config.output.outputs,
        "suns": [sun_direction(m["sun_elevation_deg"], m["sun_azimuth_deg"]) for m in metas],
    }
    with tempfile.TemporaryDirectory() as tmp:
        spec_file = Path(tmp) / "spec.json"
        spec_file.write_text(json.dumps(spec))
        run = subprocess.run([sys.executable, str(LOOP), str(spec_file)], capture_output=True, text=True, check=True)
    return json.loads(run.stdout.strip().splitlines()[-1])["seconds_per_frame"]


def dsm_terrain(faces: int, extent_m: float = 600.0, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A surface like a photogrammetry DSM of about ``faces`` triangles: rough multi-scale relief,
    flat-roofed buildings with vertical walls and tree crowns, as one 2.5D height field."""
    n = int(round(np.sqrt(faces / 2))) + 1
    rng = np.random.default_rng(seed)
    relief = np.zeros((n, n))
    for cells, amplitude in ((4, 25.0), (16, 6.0), (64, 1.5), (256, 0.4), (n, 0.08)):
        relief += amplitude * cv2.resize(rng.standard_normal((cells, cells)), (n, n), interpolation=cv2.INTER_CUBIC)
    heights = np.zeros((n, n))
    for _ in range(120):  # buildings: 8-30 m boxes, 4-20 m tall
        w, h = rng.integers(int(8 / extent_m * n), int(30 / extent_m * n), 2)
        i, j = rng.integers(0, n - max(w, h), 2)
        heights[i : i + h, j : j + w] = np.maximum(heights[i : i + h, j : j + w], rng.uniform(4, 20))
    yy, xx = np.mgrid[0:n, 0:n]
    for _ in range(400):  # tree crowns: 2-6 m radius, 5-15 m tall
        ci, cj = rng.integers(0, n, 2)
        r = rng.uniform(2, 6) / extent_m * n
        d2 = (yy[max(ci - 20, 0) : ci + 20, max(cj - 20, 0) : cj + 20] - ci) ** 2 + (
            xx[max(ci - 20, 0) : ci + 20, max(cj - 20, 0) : cj + 20] - cj
        ) ** 2
        crown = rng.uniform(5, 15) * np.sqrt(np.clip(1 - d2 / r**2, 0, 1))
        block = heights[max(ci - 20, 0) : ci + 20, max(cj - 20, 0) : cj + 20]
        np.maximum(block, crown, out=block)
    xs = np.linspace(-extent_m / 2, extent_m / 2, n)
    X, Y = np.meshgrid(xs, xs)
    idx = np.arange(n * n).reshape(n, n)
    a = idx[:-1, :-1].ravel()
    quads = np.column_stack([a, a + 1, a + n + 1, a + n])
    F = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])
    return np.column_stack([X.ravel(), Y.ravel(), (relief + heights).ravel()]), F


def write_obj(path: Path, V: np.ndarray, F: np.ndarray) -> Path:
    """OBJ + MTL + a 2048 px texture, planar UVs (what photogrammetry exports look like)."""
    rng = np.random.default_rng(0)
    tex = cv2.resize(rng.integers(0, 256, (64, 64, 3), dtype=np.uint8), (2048, 2048))
    cv2.imwrite(str(path.with_suffix(".png")), tex)
    path.with_suffix(".mtl").write_text(f"newmtl m\nKd 1 1 1\nmap_Kd {path.with_suffix('.png').name}\n")
    uv = (V[:, :2] - V[:, :2].min(0)) / np.ptp(V[:, :2], 0)
    with open(path, "w") as f:
        f.write(f"mtllib {path.with_suffix('.mtl').name}\n")
        f.write("\n".join(map("v {:.4f} {:.4f} {:.4f}".format, *V.T)) + "\n")
        f.write("\n".join(map("vt {:.6f} {:.6f}".format, *uv.T)) + "\nusemtl m\n")
        G = F + 1
        f.write("\n".join(map("f {0}/{0} {1}/{1} {2}/{2}".format, *G.T)) + "\n")
    return path
