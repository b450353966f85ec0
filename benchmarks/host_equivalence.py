"""How close the host renderer's pixels are to Cycles', and both depths to an exact cast: the figures behind
docs/rendering.md's "The host renderer".

The cases of tests/test_host_render.py (the demo site through a pinhole, a radtan and an equidistant lens; a
four-material OBJ; a vertex-coloured PLY; the demo through a rolling shutter; GLBs), each rendered by
Cycles and by the host from the same poses at 320 x 240 with normals. Per case: the share of RGB pixels within 2
codes (and within 0), the largest difference, the normals' 99th percentile angle, and the depth of each renderer
against trimesh's exact float64 cast through OpenCV's rays (every 2nd pixel; median and 99.5th percentile, mm; not
for the rolling shutter, whose rows each have a pose of their own), and Cycles' against the same cast through each
pixel centre moved 2^-11 px right and up, where Blender's perspective camera casts
(``benchmarks/cycles_pixel_offset.py``).

    python benchmarks/host_equivalence.py [--n 4]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from synthgen.dataset.reader import open_dataset  # noqa: E402
from tests.conftest import grid_terrain, reference_depth, run_cli, wavy, write_ply  # noqa: E402
from tests.test_host_render import (  # noqa: E402
    CASES,
    DEMO,
    GLTF_FROM_WORLD,
    angle_deg,
    multi_material_obj,
    sampled_gltf,
    textured_glb,
)

CYCLES_PX = (2.0**-11, -(2.0**-11))  # (du, dv) OpenCV pixels: where Cycles' camera casts a pixel's one sample


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=4)
    ap.add_argument("--cases", nargs="*", metavar="WORD", help="only the cases whose name holds one of these words")
    args = ap.parse_args()
    print("| case | RGB within 2 codes | equal | largest | normals p99 | depth vs exact, host | Cycles ", end="")
    print("| Cycles vs exact 2^-11 px right and up |")
    print("|---|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for case, (which, flags) in CASES.items():
            if args.cases and not any(word in case for word in args.cases):
                continue
            root = Path(tmp) / case.replace(" ", "_").replace(",", "").replace("(", "").replace(")", "")
            root.mkdir()
            if which == "multi":
                mesh, _ = multi_material_obj(root)
            elif which == "ply":
                v, f = grid_terrain(80.0, 33, wavy)
                colours = np.random.default_rng(5).integers(0, 256, (len(v), 3), dtype=np.uint8)
                mesh = write_ply(root / "c.ply", v, f, colours)
            elif which is not None and which.startswith("glb"):
                mesh = textured_glb(root, (which.split() + ["texture"])[1])
            elif which is not None and which.startswith("gltf"):
                mesh = sampled_gltf(root, which.split()[1])
            else:
                mesh = DEMO
            if which == "rolling":  # each row from its own pose: no exact cast of one pose to hold it to
                (root / "rolling.yaml").write_text("readout_time_s: 0.02\nspeed_mps: 8\n")
                flags = (*flags, "--camera-effects", str(root / "rolling.yaml"))
            got = {}
            for renderer in ("cycles", "host"):
                cmd = ["render", "--mesh", str(mesh), "--n", str(args.n), "--width", "320", "--height", "240"]
                cmd += ["--out", str(root / renderer), "--outputs", "rgb,depth,normal", "--renderer", renderer]
                result = run_cli(*cmd, *flags)
                if result.returncode:
                    raise SystemExit(result.stderr)
                got[renderer] = sorted(open_dataset(root / renderer).iter_samples(), key=lambda s: s.key)
            diffs, angles, host_err, cycles_err, shifted_err = [], [], [], [], []
            for c, h in zip(got["cycles"], got["host"]):
                diffs.append(np.abs(c.rgb.astype(int) - h.rgb.astype(int)).max(axis=-1).ravel())
                both = (c.depth > 0) & (h.depth > 0)
                angles.append(angle_deg(c.normal[both], h.normal[both]))
                if which == "rolling":
                    continue
                size = (c.meta["width"], c.meta["height"])
                dist = c.meta.get("distortion")
                turn = np.linalg.inv(GLTF_FROM_WORLD) if str(which).startswith("gl") else None  # a glTF is Y-up
                ref = reference_depth(mesh, np.asarray(c.meta["K"]), c.T_world_from_cam, *size, turn, dist, step=2)
                seen = np.isfinite(ref) & both[::2, ::2]
                host_err.append(np.abs(h.depth[::2, ::2][seen] - ref[seen]))
                cycles_err.append(np.abs(c.depth[::2, ::2][seen] - ref[seen]))
                shifted = reference_depth(
                    mesh, np.asarray(c.meta["K"]), c.T_world_from_cam, *size, turn, dist, step=2, offset_px=CYCLES_PX
                )
                seen = np.isfinite(shifted) & both[::2, ::2]
                shifted_err.append(np.abs(c.depth[::2, ::2][seen] - shifted[seen]))
            d, a = np.concatenate(diffs), np.concatenate(angles)
            exact = ["(rows of their own)"] * 3
            if host_err:
                errs = [np.concatenate(e) * 1e3 for e in (host_err, cycles_err, shifted_err)]
                exact = [f"{np.median(e):.4f} / {np.percentile(e, 99.5):.4f} mm" for e in errs]
            print(
                f"| {case} | {100 * (d <= 2).mean():.3f} % | {100 * (d == 0).mean():.2f} % | {d.max()} | "
                f"{np.percentile(a, 99):.4f} deg | {exact[0]} | {exact[1]} | {exact[2]} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
