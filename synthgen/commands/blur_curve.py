"""The dry run's blur curve: a mesh's blur ratio (synthgen.poses.gsd) against altitude above ground.

Candidates are drawn and checked as a render draws them, but without ``--max-blur``'s rejection, so the
curve shows every altitude of the ``--altitude`` range; their ratio comes from the same ``view_gsd`` the
pose search uses. The figure (``<dry-run png>-blur.png``) marks ratio 1 (one texel per pixel) and the
``--max-blur`` bound; the text says which altitudes stay at or under it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from synthgen.config import RenderConfig, intrinsics_of
from synthgen.errors import SynthgenError
from synthgen.mesh.load import Mesh
from synthgen.poses.gsd import GSD_STRIDE_PX, focal_px, gsd_of
from synthgen.poses.stills import PoseSearch

CURVE_POSES = 200  # candidates the curve draws at least (the dry run's --n, where larger)


@dataclass(frozen=True)
class BlurCurve:
    altitude_m: np.ndarray  # (N,) of the poses with a ratio
    blur_ratio: np.ndarray  # (N,)
    texture_gsd_m: np.ndarray  # (N,)


def blur_curve(config: RenderConfig, mesh: Mesh, dry: PoseSearch, count: int) -> BlurCurve:
    """The ratio of ``count`` poses drawn as the render draws them (indices 0..count-1), none rejected for
    blur; ``dry`` is the dry run's own search (its casters are reused)."""
    unbounded = config.replace(max_blur=None, texture_gsd=True)
    search = PoseSearch(unbounded, mesh, dry.caster, dry.intr, dry.gsd or gsd_of(unbounded, mesh, None))
    rows = []
    for i in range(count):
        try:
            pose = search.find(i, 0, search.new_rejections())
        except SynthgenError:  # a hopeless sample: the dry run's own poses say so
            continue
        g = pose.gsd or {}
        if g.get("blur_ratio") is not None:
            rows.append((pose.altitude_m, g["blur_ratio"], g["texture_gsd_m"]))
    a = np.array(rows, dtype=np.float64).reshape(-1, 3)
    return BlurCurve(a[:, 0], a[:, 1], a[:, 2])


def served(curve: BlurCurve, limit: float) -> dict[str, Any]:
    """The altitudes whose ratio is at most ``limit``: their range among the curve's poses, and how many."""
    ok = curve.blur_ratio <= limit
    alt = curve.altitude_m[ok]
    return {
        "limit": limit,
        "poses": int(ok.sum()),
        "of": len(ok),
        "altitude_m": [float(alt.min()), float(alt.max())] if len(alt) else None,
    }


def served_line(s: dict[str, Any]) -> str:
    if s["altitude_m"] is None:
        return f"no sampled altitude keeps the blur ratio at or under {s['limit']:g} (0 of {s['of']} poses)"
    lo, hi = s["altitude_m"]
    return f"blur ratio <= {s['limit']:g} at {lo:.1f}..{hi:.1f} m above ground ({s['poses']} of {s['of']} poses)"


def draw_blur_curve(png: str | Path, curve: BlurCurve, config: RenderConfig, title: str) -> None:
    """Ratio (log scale) against altitude; dashed lines at 1 and at ``--max-blur``."""
    fig = Figure(figsize=(7.0, 4.0), dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    ax.scatter(curve.altitude_m, curve.blur_ratio, s=8, c="tab:blue", label="a candidate pose")
    ax.axhline(1.0, color="k", ls="--", lw=0.9, label="1: a texel per pixel")
    if config.search.max_blur is not None and config.search.max_blur != 1.0:
        ax.axhline(
            config.search.max_blur, color="tab:red", ls="--", lw=0.9, label=f"--max-blur {config.search.max_blur:g}"
        )
    ax.set_yscale("log")
    ax.set_xlabel("altitude above ground [m]")
    ax.set_ylabel("blur ratio (texture GSD / pixel GSD)")
    ax.set_title(title, fontsize=8)
    ax.legend(fontsize=7)
    fig.tight_layout()
    try:
        fig.savefig(png, format="png")
    except OSError as exc:
        raise SynthgenError(f"cannot write {png}: {exc.strerror or exc}") from None


def dry_run_blur(config: RenderConfig, mesh: Mesh, dry: PoseSearch, png: str | Path) -> dict[str, Any]:
    """The curve's poses, figure and served altitudes, as the dry run's result records them."""
    curve = blur_curve(config, mesh, dry, max(config.n, CURVE_POSES))
    out = Path(png)
    path = out.with_name(f"{out.stem}-blur.png")
    intr = intrinsics_of(config)
    median = f"median texel {np.median(curve.texture_gsd_m):.3f} m, " if len(curve.texture_gsd_m) else ""
    title = (
        f"{Path(config.mesh).name}: blur ratio of {len(curve.altitude_m)} candidate poses ({median}"
        f"f = {focal_px(intr):.1f} px, {GSD_STRIDE_PX} px ray grid)"
    )
    draw_blur_curve(path, curve, config, title)
    limits = [1.0] + (
        [config.search.max_blur] if config.search.max_blur is not None and config.search.max_blur != 1.0 else []
    )
    return {
        "png": str(path),
        "poses": len(curve.altitude_m),
        "blur_ratio": [float(curve.blur_ratio.min()), float(curve.blur_ratio.max())] if len(curve.blur_ratio) else None,
        "served": [served(curve, limit) for limit in limits],
    }
