"""``synthgen inspect --mesh PATH``: what a mesh holds and what can be rendered from it, before rendering.

Shows sizes, materials and textures (found or missing), bounds and the recentring offset,
footprint area and holes, and the altitude above which no view fits the mesh whole, so a user
sees in advance that a 60 m patch cannot be viewed whole from 51 m.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from synthgen.camera.model import Intrinsics
from synthgen.commands.footprint import Footprint, footprint, max_full_view_altitude
from synthgen.config import RenderConfig
from synthgen.errors import SynthgenError
from synthgen.mesh import gltf, obj, ply
from synthgen.mesh.georef import RECENTRE_ABOVE_M
from synthgen.mesh.load import FORMATS, Mesh, load_mesh
from synthgen.mesh.proxy import clean
from synthgen.mesh.raycast import RayCaster


def materials_summary(path: Path) -> dict[str, Any]:
    """Materials and textures the file references, and which textures exist."""
    kind = FORMATS[path.suffix.lower()]
    if kind == "obj":
        mats = obj.scan_obj(path)
        textures = mats.textures
        return {
            "materials": len(mats.used),
            "material_libraries_missing": [lb.name for lb in mats.libraries if lb.path is None],
            "textures_found": sorted({str(t.path) for t in textures if t.path is not None}),
            "textures_missing": sorted({t.raw for t in textures if t.path is None}),
        }
    if kind == "ply":
        header = ply.read_header(path)
        found = ply.resolve_textures(path, header)
        return {
            "materials": 0,
            "vertex_colours": header.has_colours,
            "uvs": header.has_uvs,
            "textures_found": sorted(str(p) for p in found.values() if p is not None),
            "textures_missing": sorted(n for n, p in found.items() if p is None),
        }
    if kind == "gltf":
        doc, _ = gltf.read_document(path)
        uris = [im.get("uri") for im in doc.get("images", [])]
        external = [u for u in uris if u and not u.startswith("data:")]
        return {
            "materials": len(doc.get("materials", [])),
            "textures_embedded": len(uris) - len(external),
            "textures_found": sorted(u for u in external if (path.parent / u).is_file()),
            "textures_missing": sorted(u for u in external if not (path.parent / u).is_file()),
        }
    return {"materials": None, "note": "materials are read by Blender at render time"}


def camera_of(width: int, height: int) -> Intrinsics:
    c = RenderConfig.of(mesh="", n=1, out="", width=width, height=height).resolved()
    assert c.camera.width is not None and c.camera.height is not None  # resolved() fills every camera setting in
    assert c.camera.fx is not None and c.camera.fy is not None and c.camera.cx is not None and c.camera.cy is not None
    return Intrinsics(c.camera.width, c.camera.height, c.camera.fx, c.camera.fy, c.camera.cx, c.camera.cy)


def inspect_mesh(mesh: Mesh, fp: Footprint, intr: Intrinsics, tilt: float, cleaning: bool) -> dict[str, Any]:
    """Everything ``synthgen inspect`` reports, as plain values (world = the mesh's own coordinates)."""
    world = mesh.bounds + mesh.offset
    report: dict[str, Any] = {
        "path": str(mesh.path),
        "format": FORMATS[mesh.path.suffix.lower()],
        "sha256": mesh.sha256,
        "vertices": len(mesh.vertices),
        "faces": len(mesh.faces),
        **materials_summary(mesh.path),
        "bounds_min": world[0].tolist(),
        "bounds_max": world[1].tolist(),
        "extent_m": np.ptp(world, 0).tolist(),
        "offset": mesh.offset.tolist(),
        "georef": mesh.georef,
        "footprint_area_m2": fp.area_m2,
        "footprint_cell_m": fp.cell_m,
        "hole_fraction": fp.hole_fraction,
        "camera": {"width": intr.width, "height": intr.height, "fx": intr.fx},
        "max_full_view_altitude_m": {
            "nadir": max_full_view_altitude(fp, intr, 0.0),
            f"tilt_{tilt:g}": max_full_view_altitude(fp, intr, tilt),
        },
    }
    if cleaning:
        report["cleaning"] = vars(clean(mesh)[1])
    return report


def format_report(r: dict[str, Any], default_max_altitude: float) -> str:
    lines = [f"mesh        {r['path']} ({r['format']}, {r['vertices']:,} vertices, {r['faces']:,} triangles)"]
    tex = f"{len(r.get('textures_found', []))} found, {len(r.get('textures_missing', []))} missing"
    if r.get("textures_missing"):
        tex += ": " + ", ".join(r["textures_missing"][:5])
    mat = r["materials"] if r["materials"] is not None else "read by Blender"
    extra = ", vertex colours" if r.get("vertex_colours") else ""
    lines.append(f"materials   {mat}{extra}; textures {tex}")
    lo, hi = r["bounds_min"], r["bounds_max"]
    lines.append(
        "bounds      "
        + "  ".join(f"{a} {lo[i]:.3f} .. {hi[i]:.3f}" for i, a in enumerate("xyz"))
        + " m (the mesh's own coordinates)"
    )
    off = r["offset"]
    lines.append(
        f"offset      {off[0]:.0f} {off[1]:.0f} {off[2]:.0f}"
        + (
            f" (recentred for Blender and ray casts: coordinates above {RECENTRE_ABOVE_M:g} m)"
            if any(off)
            else " (none needed)"
        )
    )
    for g in r["georef"]:
        lines.append(f"georef      {g['kind']} {g['path']}: {g['crs'] or ''} {g['offset'] or ''}".rstrip())
    lines.append(
        f"footprint   {r['footprint_area_m2']:,.0f} m2 (grid {r['footprint_cell_m']:.3g} m), "
        f"holes {100 * r['hole_fraction']:.2f} % of it"
    )
    alt = r["max_full_view_altitude_m"]
    ((tilt_key, tilt_alt),) = [(k, v) for k, v in alt.items() if k != "nadir"]
    cam = r["camera"]
    tilt = tilt_key.split("_", 1)[1]
    lines.append(
        f"full view   fits up to {alt['nadir']:.1f} m above the surface looking straight down, up to "
        f"{tilt_alt:.1f} m at every tilt within +-{tilt} deg (camera {cam['width']}x{cam['height']}, "
        f"fx {cam['fx']:.1f} px; flat-ground estimate)"
    )
    if alt["nadir"] < default_max_altitude:
        lines.append(
            f"            no view fits whole above {alt['nadir']:.1f} m, but the default --altitude reaches "
            f"{default_max_altitude:g} m: lower --altitude MAX (poses near it are rejected or biased low)"
        )
    if "cleaning" in r:
        c = r["cleaning"]
        lines.append(
            f"cleaning    would remove {c['vertices_removed']:,} vertices and {c['faces_removed']:,} "
            "faces (duplicate, zero-area, unreferenced)"
        )
    return "\n".join(lines)


def write_png(path: Path, fp: Footprint, mesh: Mesh, report: dict[str, Any], intr: Intrinsics) -> None:
    """Top-down height map with holes in red and the largest fully-visible nadir view drawn."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ox, oy = mesh.offset[:2]
    rows, cols = fp.height.shape
    x0, y0 = fp.origin[0] - fp.cell_m / 2 + ox, fp.origin[1] - fp.cell_m / 2 + oy
    extent = (x0, x0 + cols * fp.cell_m, y0, y0 + rows * fp.cell_m)
    fig, ax = plt.subplots(figsize=(7, 7 * rows / max(cols, 1) + 0.6), dpi=120)
    im = ax.imshow(fp.height + mesh.offset[2], origin="lower", extent=extent, cmap="terrain")
    holes = np.where(fp.holes, 1.0, np.nan)
    ax.imshow(holes, origin="lower", extent=extent, cmap=matplotlib.colors.ListedColormap(["red"]))
    ax.contour(
        np.linspace(extent[0], extent[1], cols),
        np.linspace(extent[2], extent[3], rows),
        fp.covered.astype(float),
        levels=[0.5],
        colors="k",
        linewidths=0.8,
    )
    centre, radius = fp.largest_disc()
    a = report["max_full_view_altitude_m"]["nadir"]
    w, h = a * intr.width / intr.fx, a * intr.height / intr.fy
    cx, cy = centre + mesh.offset[:2]
    ax.add_patch(plt.Circle((cx, cy), radius, fill=False, color="w", ls="--"))
    ax.add_patch(plt.Rectangle((cx - w / 2, cy - h / 2), w, h, fill=False, color="w"))
    ax.set_title(
        f"{mesh.path.name}: {report['footprint_area_m2']:,.0f} m2, holes {100 * report['hole_fraction']:.1f} %"
        f"\nwhite: a nadir view at {a:.1f} m, the highest that fits anywhere",
        fontsize=9,
    )
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.ticklabel_format(useOffset=False, style="plain")
    fig.colorbar(im, ax=ax, label="surface height (m)", shrink=0.8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def run(args: argparse.Namespace) -> int:
    given = [m for m in (args.mesh_file, args.mesh) if m is not None]
    if not given or (len(given) == 2 and given[0] != given[1]):
        what = "no mesh" if not given else f"two meshes ({given[0]} and --mesh {given[1]})"
        raise SynthgenError(f"inspect takes one mesh, got {what}: synthgen inspect MESH")
    mesh = load_mesh(given[0], args.up_axis)
    intr = camera_of(args.width, args.height)
    fp = footprint(RayCaster(mesh.vertices, mesh.faces), mesh.bounds)
    report = inspect_mesh(mesh, fp, intr, args.tilt, args.clean)
    if args.png:
        write_png(Path(args.png), fp, mesh, report, intr)
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        print(format_report(report, RenderConfig.of(mesh="", n=1, out="").search.altitude[1]))
        if args.png:
            print(f"preview     {args.png}")
    sys.stdout.flush()
    return 0


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "inspect",
        help="what a mesh holds and which altitudes can see it whole",
        description="Report a mesh's size, materials, textures, bounds, recentring offset, "
        "footprint, holes and the altitude range at which a full view fits.",
    )
    p.add_argument("mesh_file", nargs="?", metavar="MESH", help="mesh file (" + ", ".join(FORMATS) + "), or --mesh")
    p.add_argument("--mesh", metavar="PATH", help="mesh file, as render takes it")
    p.add_argument("--up-axis", choices=["z", "y"], default="z", help="OBJ/PLY up axis (default z)")
    p.add_argument("--width", type=int, default=640, metavar="W", help="image width of the paper's camera (640)")
    p.add_argument("--height", type=int, default=480, metavar="H", help="image height (480)")
    p.add_argument("--tilt", type=float, default=22.5, metavar="DEG", help="tilt bound to evaluate (22.5)")
    p.add_argument("--png", metavar="FILE", help="write a top-down preview of the footprint")
    p.add_argument("--clean", action="store_true", help="also count what cleaning would remove (pymeshlab)")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.set_defaults(func=run)
