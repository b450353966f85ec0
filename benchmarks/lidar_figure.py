"""The LiDAR figure of the docs (docs/lidar.png): one demo-site sample rendered with ``--lidar os1-64``,
its scan over the image, the dense depth, the scan's sparse depth against the dense one, and a bird's-eye
view of the whole scan.

    python benchmarks/lidar_figure.py [--out docs/lidar.png] [--preset os1-64] [--seed 3]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402
from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from synthgen.commands.preview import lidar_overlay  # noqa: E402
from synthgen.config import RenderConfig, intrinsics_of  # noqa: E402
from synthgen.dataset.reader import open_dataset  # noqa: E402
from synthgen.job.run import render  # noqa: E402
from synthgen.sensors.lidar import sparse_depth  # noqa: E402

DEMO = REPO / "meshes" / "demo_site.obj"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=REPO / "docs" / "lidar.png")
    parser.add_argument("--preset", default="os1-64")
    parser.add_argument("--seed", type=int, default=3)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        config = RenderConfig.of(
            mesh=str(DEMO), n=1, out=str(Path(tmp) / "ds"), seed=args.seed, lidar=args.preset, altitude=(8.0, 25.0)
        )
        render(config, progress=False)
        sample = next(open_dataset(config.out).iter_samples())
    assert sample.lidar is not None
    T_cam_from_lidar = np.asarray(sample.meta["lidar"]["T_cam_from_lidar"])
    uvz = lidar_overlay(sample)
    sparse = sparse_depth(sample.lidar, intrinsics_of(config), T_cam_from_lidar)
    hit = sparse > 0
    rel = (sparse[hit] - sample.depth[hit]) / sample.depth[hit]
    lo, hi = float(sample.depth.min()), float(sample.depth.max())

    fig = Figure(figsize=(13, 3.6), dpi=110)
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, 4, gridspec_kw={"width_ratios": [4, 4, 3, 3]})
    axes[0].imshow(sample.rgb)
    axes[0].scatter(uvz[:, 0], uvz[:, 1], c=uvz[:, 2], s=1.5, cmap="viridis", vmin=lo, vmax=hi, linewidths=0)
    axes[0].set_title(f"{args.preset}: {len(uvz)} of {len(sample.lidar)} points in view", fontsize=9)
    im = axes[1].imshow(sample.depth, cmap="viridis", vmin=lo, vmax=hi)
    fig.colorbar(im, ax=axes[1], fraction=0.04, pad=0.02).set_label("m", fontsize=8)
    axes[1].set_title(f"dense depth {lo:.1f}..{hi:.1f} m (Cycles)", fontsize=9)
    for ax in axes[:2]:
        ax.set_xticks([])
        ax.set_yticks([])
    axes[2].scatter(sample.depth[hit], sparse[hit], s=1, c="tab:blue", linewidths=0)
    axes[2].plot([lo, hi], [lo, hi], "k--", lw=0.8)
    axes[2].set_xlabel("dense depth at the point's pixel, m", fontsize=8)
    axes[2].set_ylabel("LiDAR depth, m", fontsize=8)
    axes[2].set_title(
        f"{hit.sum()} pixels: median |rel. diff| {100 * np.median(np.abs(rel)):.2f} %\n"
        "(range noise 3 cm, half a pixel off centre)",
        fontsize=8,
    )
    world = sample.lidar[:, :3].astype(np.float64) @ (sample.T_world_from_cam @ T_cam_from_lidar)[:3, :3].T
    sc = axes[3].scatter(world[:, 0], world[:, 1], c=world[:, 2], s=0.3, cmap="terrain", linewidths=0)
    fig.colorbar(sc, ax=axes[3], fraction=0.04, pad=0.02).set_label("height relative to the LiDAR, m", fontsize=8)
    axes[3].set_aspect("equal")
    axes[3].set_title("the whole scan from above (world axes, m)", fontsize=9)
    axes[3].tick_params(labelsize=7)
    fig.tight_layout()
    fig.savefig(args.out)
    median = float(np.median(np.abs(rel)))
    print(f"{args.out}: {len(sample.lidar)} points, {len(uvz)} in view, median |rel. diff| {median:.4f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
