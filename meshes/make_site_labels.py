"""A classified point cloud of the demo site (meshes/demo_site.obj), as a LiDAR survey or ODM's classifier would
deliver it: points on the mesh's surface, each classed by the field it lies in (make_site.py's own layout), a share
of them given a wrong class at random, noise points above.

Classes (ASPRS LAS): forest 5 High Vegetation; wheat and row crops 4 Medium Vegetation; meadow and stubble
3 Low Vegetation; roads 11 Road Surface; ploughed fields, farm tracks and the gravel yard 2 Ground; the noise 7.
Deterministic: running it again writes the same file.
Usage: python meshes/make_site_labels.py OUT.laz [--points N] [--stray SHARE]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import laspy
import numpy as np
import trimesh

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
import make_site  # noqa: E402  (meshes/ is not a package: its scripts import one another by path)

CLASS_OF_KIND = {
    "forest": 5,
    "wheat": 4,
    "rowcrop": 4,
    "meadow": 3,
    "stubble": 3,
    "road": 11,
    "road_cross": 11,
    "ploughed": 2,
    "track": 2,
    "track_cross": 2,
    "gravel": 2,
}
SEED = 20261224


def cell_classes() -> np.ndarray:
    """(CELLS, CELLS) ASPRS class of each 12 m cell (row j north, column i east), from make_site's layout."""
    rng = np.random.default_rng(make_site.SEED)
    make_site.heightfield(rng)  # the same draws as make_site.main, in its order
    slot, _, _ = make_site.layout(rng)
    kinds = [name.removesuffix("_b") for name in make_site.PATCHES]
    return np.vectorize(lambda k: CLASS_OF_KIND[kinds[k]])(slot)


def classify(xy: np.ndarray) -> np.ndarray:
    """The class of the cell each (x, y) lies in."""
    cells = cell_classes()
    ij = np.clip(((xy + make_site.SIZE_M / 2) // make_site.CELL_M).astype(np.int64), 0, make_site.CELLS - 1)
    return cells[ij[:, 1], ij[:, 0]]


def write(out: Path, points: int = 150_000, stray: float = 0.03) -> Path:
    mesh = trimesh.load(str(HERE / "demo_site.obj"), force="mesh", process=False)
    xyz, _ = trimesh.sample.sample_surface(mesh, points, seed=SEED)
    codes = classify(xyz[:, :2]).astype(np.uint8)
    rng = np.random.default_rng(SEED)
    wrong = rng.random(len(codes)) < stray
    codes[wrong] = rng.choice([1, 2, 3, 4, 5, 6, 9, 11], int(wrong.sum()))
    noise = np.column_stack([rng.uniform(-300, 300, (200, 2)), rng.uniform(60, 120, 200)])
    xyz = np.concatenate([xyz, noise])
    codes = np.concatenate([codes, np.full(len(noise), 7, np.uint8)])
    header = laspy.LasHeader(point_format=6, version="1.4")
    header.scales = np.array([0.001, 0.001, 0.001])
    header.offsets = np.zeros(3)
    las = laspy.LasData(header)
    las.x, las.y, las.z = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    las.classification = codes
    las.write(str(out))
    return out


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path, help="the LAS or LAZ file to write")
    parser.add_argument("--points", type=int, default=150_000)
    parser.add_argument("--stray", type=float, default=0.03, help="share of points given a wrong class")
    args = parser.parse_args(argv)
    print(f"wrote {write(args.out, args.points, args.stray)}")


if __name__ == "__main__":
    main()
