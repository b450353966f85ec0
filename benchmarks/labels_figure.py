"""docs/labels_preview.jpg: ``synthgen preview`` of the labelled demo: the demo site (meshes/demo_site.obj) with the
classified point cloud meshes/make_site_labels.py makes of it (its fields' classes, 3 % of the points given a wrong
class at random, noise points above), 8 stills at 320 x 240.
Run: python benchmarks/labels_figure.py [--out docs/labels_preview.jpg]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import cv2

from synthgen.commands.preview import preview_dataset
from synthgen.config import RenderConfig
from synthgen.job.run import render

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "meshes"))
import make_site_labels  # noqa: E402  (meshes/ is not a package)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", default=str(ROOT / "docs" / "labels_preview.jpg"))
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        laz = make_site_labels.write(tmp / "demo_site.laz")
        config = RenderConfig.of(
            mesh=str(ROOT / "meshes" / "demo_site.obj"),
            n=8,
            out=str(tmp / "out"),
            width=320,
            height=240,
            seed=3,
            labels=(str(laz),),
        )
        render(config, progress=False)
        png = tmp / "preview.png"
        preview_dataset(tmp / "out", png)
        cv2.imwrite(args.out, cv2.imread(str(png)), [cv2.IMWRITE_JPEG_QUALITY, 88])
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
