"""docs/rig_preview.jpg: one sample of a three-camera rig (docs/stereo_rig.yaml: a downward stereo pair, cam0 and
cam1 0.30 m apart, and a fisheye turned 15 deg forward) over the demo site, with its stereo pair: each camera's
image as rendered through its own lens, the rectified pair and its exact disparity.
Run: python benchmarks/rig_figure.py [--out docs/rig_preview.jpg]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from synthgen.dataset.reader import open_dataset

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", default=str(ROOT / "docs" / "rig_preview.jpg"))
    ap.add_argument("--seed", type=int, default=7)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "rig"
        subprocess.run(
            [sys.executable, "-m", "synthgen", "render", "--mesh", str(ROOT / "meshes" / "demo_site.obj"),
             "--rig", str(ROOT / "docs" / "stereo_rig.yaml"), "--stereo", "cam0", "cam1", "--width", "320",
             "--n", "1", "--tilt", "5", "--altitude", "25", "40", "--seed", str(args.seed), "--out", str(out),
             "--quiet"],
            check=True,
        )  # fmt: skip
        s = next(open_dataset(out).iter_samples())
        stereo = s.meta["stereo"]
        panels = [
            (s.rgb, "cam0 (radial-tangential)"),
            (s.extra["cam1.rgb"], "cam1, 0.30 m to the right"),
            (s.extra["cam2.rgb"], "cam2 (fisheye), 15 deg forward"),
            (s.extra["stereo.left"], "rectified left"),
            (s.extra["stereo.right"], "rectified right"),
            (s.extra["stereo.disparity"], f"disparity (px): fx B / Z, B = {stereo['baseline_m']:.3f} m"),
        ]
        fig = Figure(figsize=(12, 5.6), dpi=100)
        FigureCanvasAgg(fig)
        for i, (image, title) in enumerate(panels):
            ax = fig.add_subplot(2, 3, i + 1)
            im = ax.imshow(image, cmap="magma" if image.ndim == 2 else None)
            if image.ndim == 2:
                fig.colorbar(im, ax=ax, fraction=0.035, pad=0.02)
            if i >= 3:  # the rectified rows: a feature on the left is on the same row on the right
                for y in np.linspace(20, image.shape[0] - 20, 6):
                    ax.axhline(y, color="cyan", lw=0.5, alpha=0.7)
            ax.set_title(title, fontsize=9)
            ax.set_xticks([])
            ax.set_yticks([])
        fig.suptitle(f"one sample of --rig docs/stereo_rig.yaml --stereo cam0 cam1 ({s.meta['altitude_m']:.0f} m up)")
        fig.tight_layout()
        fig.savefig(args.out, pil_kwargs={"quality": 88})
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
