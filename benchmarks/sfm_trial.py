"""A mapping flight through real COLMAP (pycolmap), then ``render --poses``: how well twins line up
with their photos when the poses and lens come from SfM rather than from truth.

The flight of ``tests/colmap_flight.py`` (16 photos of a textured terrain through a radtan lens,
oblique shots, camera-like photometric changes) is reconstructed from the photos alone, twice: with
COLMAP's defaults (principal point fixed at the image centre) and with the principal point refined in
bundle adjustment. Each model is georeferenced to the true camera centres (as GPS does) and rendered.
Prints, per setting: the recovered lens, pose errors against the truth, the sparse points' fit to the
mesh, and the photo/render alignment. ``--preview FILE`` draws the refined twin with
``synthgen preview`` (at half size).

Usage: python benchmarks/sfm_trial.py [--work DIR] [--preview docs/colmap_twin.jpg]
"""

from __future__ import annotations

import argparse
import math
import platform
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from synthgen.dataset.reader import open_dataset  # noqa: E402
from tests.colmap_flight import CX, CY, FOCAL_PX, LENS, colmap_camera, fly, reconstruct  # noqa: E402


def render_twin(flight, project: Path, out: Path) -> str:
    cmd = [
        sys.executable,
        "-m",
        "synthgen.cli",
        "render",
        "--mesh",
        str(Path(flight.mesh).resolve()),
        "--poses",
        project.name,  # from its folder (below), so the twin records and its preview names it so
        "--out",
        str(out.resolve()),
        "--device",
        "cpu",
    ]
    done = subprocess.run(cmd, capture_output=True, text=True, check=True, cwd=project.parent)
    return done.stderr


def figures(flight, project: Path, twin: Path, stderr: str, seconds: float) -> dict[str, str]:
    (fx, fy, cx, cy), lens = colmap_camera(project / "sparse" / "0")
    metres, degrees, ncc, shifts, subpixel = [], [], [], [], []
    for s in open_dataset(twin).iter_samples():
        A, B = s.T_world_from_cam, flight.truth[s.meta["photo"]].T_world_from_cam
        metres.append(np.linalg.norm(A[:3, 3] - B[:3, 3]))
        degrees.append(math.degrees(math.acos(min(1.0, (np.trace(A[:3, :3].T @ B[:3, :3]) - 1) / 2))))
        ncc.append(s.meta["alignment"]["ncc"])
        shifts.append(max(map(abs, s.meta["alignment"]["shift_px"])))
        subpixel.append(s.meta["alignment"]["subpixel_shift_px"])
    fit = re.search(r"(\d+% of \d+ sparse points within 1 m of the mesh \(median \|dz\| [\d.]+ m)", stderr)
    return {
        "SfM s": f"{seconds:.1f}",
        "focal err": f"{100 * (0.5 * (fx + fy) / FOCAL_PX - 1):+.2f}%",
        "pp err px": f"{cx - 0.5 - CX:+.2f}, {cy - 0.5 - CY:+.2f}",
        "k1 k2": f"{lens[0]:.4f} {lens[1]:.4f} (true {LENS[0]} {LENS[1]})",
        "position err m": f"median {np.median(metres):.3f}, max {max(metres):.3f}",
        "rotation err deg": f"median {np.median(degrees):.3f}, max {max(degrees):.3f}",
        "sparse fit": (fit[1] + ")") if fit else "?",
        "NCC at 0 shift": f"median {np.median(ncc):.3f}, min {min(ncc):.3f}",
        "shots shifted": f"{sum(s > 0 for s in shifts)} of {len(shifts)} (largest {max(shifts)} px)",
        "sub-pixel shift px": "median [{:+.2f}, {:+.2f}], longest {:.2f}".format(
            *np.median(subpixel, axis=0), max(math.hypot(*d) for d in subpixel)
        ),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--work", type=Path, help="keep the flight, models and twins here (default: a temporary folder)")
    p.add_argument("--preview", type=Path, help="write synthgen preview of the refined twin here")
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        work = args.work or Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        flight = fly(work)
        print(f"{len(flight.truth)} photos, {platform.processor() or platform.machine()}, {platform.python_version()}")
        rows = {}
        for name, refine in (("COLMAP defaults", False), ("principal point refined", True)):
            t = time.perf_counter()
            project = reconstruct(flight, work / f"project-{int(refine)}", refine_principal_point=refine)
            seconds = time.perf_counter() - t
            twin = work / f"twin-{int(refine)}"
            rows[name] = figures(flight, project, twin, render_twin(flight, project, twin), seconds)
        width = max(map(len, next(iter(rows.values()))))
        print(f"{'':{width}}  " + "  |  ".join(rows))
        for key in next(iter(rows.values())):
            print(f"{key:{width}}  " + "  |  ".join(r[key] for r in rows.values()))
        if args.preview:  # at half size, for docs/real-flights.md
            png = work / "preview.png"
            subprocess.run(
                [sys.executable, "-m", "synthgen.cli", "preview", str(work / "twin-1"), "--png", str(png), "--n", "4"],
                check=True,
            )
            sheet = cv2.imread(str(png))
            cv2.imwrite(
                str(args.preview),
                cv2.resize(sheet, None, fx=0.5, fy=0.5, interpolation=cv2.INTER_AREA),
                [cv2.IMWRITE_JPEG_QUALITY, 85],
            )
            print(f"wrote {args.preview}")


if __name__ == "__main__":
    main()
