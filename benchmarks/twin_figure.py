"""The twin figure of the docs (docs/twin_preview.jpg): ``synthgen preview`` of a twin of the demo site.

Its "photos" are sun-lit renders (16 samples per pixel) through a radtan lens, exported as folders
(``synthgen export``), and read back through the export's ``poses.csv`` with one row (shot 2) turned by
4 px about the camera's y axis; the twin renders baked emission, so the photos differ from its renders
in light as real photos do, and shot 2 is misregistered by a known amount.

    python benchmarks/twin_figure.py [--out docs/twin_preview.jpg] [--work DIR]
"""

from __future__ import annotations

import argparse
import csv
import math
import subprocess
import sys
import tempfile
from pathlib import Path

import cv2
import numpy as np

REPO = Path(__file__).resolve().parents[1]
SITE = REPO / "meshes" / "demo_site.obj"
LENS = ("radtan", "-0.12", "0.03", "0.0005", "-0.0003")
TURNED, TURN_PX = 2, 4.0  # the row turned, and by how many pixels of content at the image centre


def cli(*args: str, cwd: Path | None = None) -> None:
    subprocess.run([sys.executable, "-m", "synthgen.cli", *args], check=True, cwd=cwd)


def turned(T: np.ndarray, dx_px: float, fx: float) -> np.ndarray:
    """T_world_from_cam turned about the camera's y axis (down) so that content moves dx px right."""
    a = -math.atan(dx_px / fx)
    R = np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])
    out = T.copy()
    out[:3, :3] = T[:3, :3] @ R
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=REPO / "docs" / "twin_preview.jpg")
    p.add_argument("--work", type=Path, help="keep the photos, flight and twin here (default: a temporary folder)")
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        work = args.work or Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        size = ["--width", "320", "--height", "240", "--device", "cpu", "--quiet"]
        lens = ["--distortion-model", LENS[0], "--distortion", *LENS[1:]]
        photos, flight, twin = work / "photos", work / "flight", work / "twin"
        cli("render", "--mesh", str(SITE), "--n", "6", "--out", str(photos), "--shading", "lit", "--samples", "16",
            "--altitude", "10", "40", *lens, *size)  # fmt: skip
        cli("export", str(photos), "--out", str(flight), "--quiet")
        with open(flight / "poses.csv", newline="") as f:
            rows = list(csv.reader(f))
        head = rows[0]
        cells = [head.index(f"T{r}{c}") for r in range(4) for c in range(4)]
        row = rows[1 + TURNED]
        T = np.array([float(row[k]) for k in cells]).reshape(4, 4)
        for k, value in zip(cells, turned(T, TURN_PX, float(row[head.index("fx")])).ravel()):
            row[k] = repr(float(value))
        with open(flight / "poses_off.csv", "w", newline="") as f:
            csv.writer(f).writerows(rows)
        # from the work folder, so that the figure's title names the flight as flight/poses_off.csv
        cli("render", "--mesh", str(SITE), "--poses", "flight/poses_off.csv", "--out", str(twin), *size, cwd=work)
        png = work / "twin_preview.png"
        cli("preview", str(twin), "--png", str(png), "--n", "3", "--seed", "1")
        cv2.imwrite(str(args.out), cv2.imread(str(png)), [cv2.IMWRITE_JPEG_QUALITY, 85])
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
