"""``--refine-poses``'s accuracy over many shots: hard twins (``tests/hard_twins.py``) of three shots each,
four flights per lens (pinhole, radtan, equidistant; seeds 0-11), refined from SfM poses off by 0.1-0.5 m
and 0.1-0.5 deg, each shot's refined pose against the truth the photos were rendered from.

    python benchmarks/refine_trial.py [--flights 12] [--own-mesh] [--size 640]

``--own-mesh`` renders the twin from the photos' own mesh and 2 cm texture instead of the decimated mesh
with the 8 cm texture: what is left then is the estimate's own error (the photos' camera effects, noise
and blur), not the twin's. ``--size 640`` flies a 640 x 480 camera of the same field of view instead of
320 x 240. Prints every shot's errors, then the median and worst angle and position, and how many shots are
above the issue's 0.02 deg. Two flights run at once (both cores).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402

LENSES = ("pinhole", "radtan", "equidistant")
TARGET_DEG = 0.02


def flight(job: tuple[str, int, bool, int, str]) -> list[tuple[str, int, str, float, float]]:
    """(lens, seed, key, position error m, angle error deg) of each refined shot of one hard twin."""
    from synthgen.dataset.reader import open_dataset
    from tests.conftest import run_cli
    from tests.hard_twins import make_hard_twin, pose_error

    lens, seed, own_mesh, width, tmp = job
    root = Path(tempfile.mkdtemp(dir=tmp))
    size = {320: (320, 240, 300.0), 640: (640, 480, 600.0)}[width]
    tw = make_hard_twin(root / "flight", 3, lens, seed=seed, size=size)
    mesh = tw.twin_mesh.with_name("fine.obj") if own_mesh else tw.twin_mesh
    done = run_cli(
        "render", "--mesh", str(mesh), "--poses", str(tw.sfm_poses), "--images", str(tw.images),
        "--out", str(root / "twin"), "--device", "cpu", "--refine-poses", "--quiet",
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    return [
        (lens, seed, s.key, *pose_error(s.T_world_from_cam, T))
        for s, T in zip(open_dataset(root / "twin").iter_samples(), tw.T_true)
    ]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--flights", type=int, default=12, help="hard twins of three shots, lenses in turn")
    ap.add_argument("--own-mesh", action="store_true", help="the twin is the photos' own mesh and texture")
    ap.add_argument("--size", type=int, choices=(320, 640), default=320, help="the camera's width (px)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        jobs = [(LENSES[i % 3], i, args.own_mesh, args.size, tmp) for i in range(args.flights)]
        with ProcessPoolExecutor(2) as pool:
            rows = [r for rs in pool.map(flight, jobs) for r in rs]
    twin = "the photos' own mesh and 2 cm texture" if args.own_mesh else "a decimated mesh with an 8 cm texture"
    print(f"{len(rows)} shots at {args.size} px wide, the twin {twin}")
    print("lens         seed  shot  position  angle")
    for lens, seed, key, m, deg in rows:
        print(f"{lens:12s} {seed:4d}  {key[-4:]}  {100 * m:5.2f} cm  {deg:.4f} deg")
    m, deg = np.array([r[3] for r in rows]), np.array([r[4] for r in rows])
    print(
        f"angle: median {np.median(deg):.4f} deg, worst {deg.max():.4f}; {int((deg > TARGET_DEG).sum())} of "
        f"{len(rows)} above {TARGET_DEG} deg | position: median {100 * np.median(m):.2f} cm, worst {100 * m.max():.2f}"
    )


if __name__ == "__main__":
    main()
