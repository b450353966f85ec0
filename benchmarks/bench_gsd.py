"""What --texture-gsd / --max-blur cost: reading a mesh's texel footprints, and one pose's ray grid.

    python benchmarks/bench_gsd.py [--triangles N]

Writes a textured grid OBJ of about N triangles (two materials, ``f v/vt`` faces as ODM writes them) to a
temporary folder, then prints the seconds ``Mesh.texels`` takes on it and on the bundled demo mesh, and the
median milliseconds of ``view_gsd`` (the 8-px grid at 640 x 480) over 100 candidate poses of the demo.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
from PIL import Image

from synthgen.config import make_config
from synthgen.mesh.load import load_mesh
from synthgen.poses.gsd import view_gsd
from synthgen.poses.stills import PoseSearch, draw_candidate

DEMO = Path(__file__).resolve().parents[1] / "meshes" / "demo_terrain.obj"


def write_grid(path: Path, triangles: int) -> None:
    n = max(2, int(np.sqrt(triangles / 2)) + 1)
    xs = np.linspace(0.0, 1000.0, n)
    X, Y = np.meshgrid(xs, xs)
    v = np.column_stack([X.ravel(), Y.ravel(), np.sin(X.ravel() / 50.0)])
    uv = np.column_stack([X.ravel(), Y.ravel()]) / 1000.0
    j, i = np.meshgrid(np.arange(n - 1), np.arange(n - 1), indexing="ij")
    a = (j * n + i).ravel() + 1
    tris = np.concatenate([np.column_stack([a, a + 1, a + n + 1]), np.column_stack([a, a + n + 1, a + n])])
    half = len(tris) // 2
    for name, size in (("a", (1024, 1024)), ("b", (512, 512))):
        Image.new("RGB", size).save(path.with_name(f"{name}.png"))
    path.with_suffix(".mtl").write_text("newmtl a\nmap_Kd a.png\nnewmtl b\nmap_Kd b.png\n")
    with open(path, "w") as f:
        f.write(f"mtllib {path.stem}.mtl\n")
        np.savetxt(f, v, fmt="v %.4f %.4f %.4f")
        np.savetxt(f, uv, fmt="vt %.6f %.6f")
        for name, part in (("a", tris[:half]), ("b", tris[half:])):
            f.write(f"usemtl {name}\n")
            np.savetxt(f, np.repeat(part, 2, axis=1), fmt="f %d/%d %d/%d %d/%d")


def seconds_of_texels(path: Path) -> tuple[int, float]:
    mesh = load_mesh(path)
    t0 = time.perf_counter()
    texels = mesh.texels
    assert texels.textured
    return len(mesh.faces), time.perf_counter() - t0


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--triangles", type=int, default=1_000_000)
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        grid = Path(tmp) / "grid.obj"
        write_grid(grid, args.triangles)
        faces, s = seconds_of_texels(grid)
        print(f"Mesh.texels, grid OBJ of {faces} triangles ({grid.stat().st_size / 1e6:.0f} MB): {s:.2f} s")
    faces, s = seconds_of_texels(DEMO)
    print(f"Mesh.texels, demo mesh ({faces} triangles): {s:.2f} s")
    config = make_config({"mesh": str(DEMO), "n": 1, "out": "unused", "texture_gsd": True}).resolved()
    mesh = load_mesh(DEMO)
    search = PoseSearch.for_mesh(config, mesh)
    assert search.texel_m is not None
    times = []
    for i in range(100):
        pose = draw_candidate(config, mesh.bounds[:, :2], search.caster.surface_height, i, 0)
        if pose is None:
            continue
        t0 = time.perf_counter()
        view_gsd(search.gsd_caster, search.texel_m, pose.T_local_from_cam, search.intr)
        times.append(time.perf_counter() - t0)
    print(f"view_gsd at {search.intr.width}x{search.intr.height}: {1000 * statistics.median(times):.2f} ms median")


if __name__ == "__main__":
    main()
