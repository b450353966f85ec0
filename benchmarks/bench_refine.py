"""What ``--refine-poses`` costs and what it recovers, on a hard twin at 640 x 480 (``tests/hard_twins.py``:
photos from a 2 cm texture through a real camera's effects, the twin a decimated mesh with an 8 cm texture,
its poses off by 0.1-0.5 m and 0.1-0.5 deg).

    python benchmarks/bench_refine.py [SHOTS] [LENS]     # default 4 pinhole

Prints, per shot, the SfM pose's error and the refined pose's against the truth, the registration before
and after and the rounds; then the job's time with and without refinement (the same shots, one worker), and
the host's CPU time of one round's estimate (features, PnP, the direct alignment) on one core, measured
in this process on the twin's first render (the photo's features, the first round, a later round).
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from synthgen.camera.model import Distortion, Intrinsics  # noqa: E402
from synthgen.camera.refine import Photo, RefineSettings, _dense, estimate  # noqa: E402
from synthgen.dataset.reader import open_dataset  # noqa: E402
from tests.conftest import run_cli  # noqa: E402
from tests.hard_twins import make_hard_twin, pose_error  # noqa: E402

SIZE = (640, 480, 600.0)


def render(twin, out: Path, *extra: str) -> float:
    t0 = time.perf_counter()
    done = run_cli(
        "render", "--mesh", str(twin.twin_mesh), "--poses", str(twin.sfm_poses), "--images", str(twin.images),
        "--out", str(out), "--device", "cpu", "--quiet", *extra,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    return time.perf_counter() - t0


def main() -> None:
    shots = int(sys.argv[1]) if len(sys.argv) > 1 else 4
    lens = sys.argv[2] if len(sys.argv) > 2 else "pinhole"
    cv2.setNumThreads(1)
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        twin = make_hard_twin(root / "flight", shots, lens, seed=0, size=SIZE)
        plain_s = render(twin, root / "plain")
        refined_s = render(twin, root / "refined", "--refine-poses")
        print(f"hard twin, {shots} shots at {SIZE[0]}x{SIZE[1]}, {lens} lens; load {os.getloadavg()[0]:.1f}")
        print("shot  SfM error         refined error      shift before -> after   NCC before -> after  rounds")
        errors = []
        for s, T_true in zip(open_dataset(root / "refined").iter_samples(), twin.T_true):
            r = s.meta["refinement"]
            sfm = pose_error(np.asarray(s.meta["T_world_from_cam_sfm"]), T_true)
            got = pose_error(s.T_world_from_cam, T_true)
            errors.append(got)
            before, after = (float(np.hypot(*r[k]["subpixel_shift_px"])) for k in ("before", "after"))
            print(
                f"{s.key[-4:]}  {sfm[0]:.3f} m {sfm[1]:.3f} deg   {100 * got[0]:.2f} cm {got[1]:.4f} deg   "
                f"{before:5.2f} -> {after:.2f} px       {r['before']['ncc']:.3f} -> {r['after']['ncc']:.3f}     "
                f"{r['rounds']}"
            )
        e = np.array(errors)
        print(f"refined error: median {100 * np.median(e[:, 0]):.2f} cm, {np.median(e[:, 1]):.4f} deg; worst "
              f"{100 * e[:, 0].max():.2f} cm, {e[:, 1].max():.4f} deg")  # fmt: skip
        print(
            f"job: {plain_s:.1f} s without refinement, {refined_s:.1f} s with (wall, both cores): "
            f"{(refined_s - plain_s) / shots:.2f} s more per shot"
        )
        s = next(iter(open_dataset(root / "plain").iter_samples()))
        d = s.meta["distortion"]
        intr = Intrinsics(*SIZE[:2], s.K[0, 0], s.K[1, 1], s.K[0, 2], s.K[1, 2],
                          distortion=Distortion(d["model"], tuple(d["coeffs"])))  # fmt: skip

        def cpu_s(fn) -> float:  # the least of three calls' CPU time, one core
            times = []
            for _ in range(3):
                t0 = time.process_time()
                fn()
                times.append(time.process_time() - t0)
            return min(times)

        T = s.T_world_from_cam
        photo_s = cpu_s(lambda: Photo.of(s.photo))
        photo = Photo.of(s.photo)
        first_s = cpu_s(lambda: estimate(photo, s.rgb, s.depth, intr, T, T, RefineSettings()))
        near = next(iter(open_dataset(root / "refined").iter_samples()))  # a render at the refined pose
        T_near, T_sfm = near.T_world_from_cam, np.asarray(near.meta["T_world_from_cam_sfm"])
        blur = estimate(photo, s.rgb, s.depth, intr, T, T, RefineSettings()).blur  # the first round's choice
        later_s = cpu_s(
            lambda: _dense(photo.rgb, near.rgb, near.depth, intr, T_near, T_near, T_sfm, RefineSettings(), blur)
        )
        metas = [m.meta["refinement"] for m in open_dataset(root / "refined").iter_samples()]
        estimates = np.mean([min(r["rounds"], RefineSettings().rounds) for r in metas])
        per_shot = photo_s + first_s + (estimates - 1) * later_s
        print(
            f"host CPU, one core: the photo's features {photo_s:.3f} s, the first round's estimate (features, "
            f"PnP, direct) {first_s:.3f} s, each later round's (direct) {later_s:.3f} s; {estimates:.1f} "
            f"estimates per shot on average: {per_shot:.2f} s per shot beside its renders"
        )


if __name__ == "__main__":
    main()
