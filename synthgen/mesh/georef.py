"""Georeferenced coordinates: when to recentre a mesh, and the sidecar files that name its CRS.

Blender stores vertices (and Embree casts rays) in float32, whose spacing is 0.5 m at UTM
northings (5e6 m) but 0.06 mm at 1 km. A mesh whose coordinates reach past ``RECENTRE_ABOVE_M``
is therefore moved near the origin in float64 before either sees it; the offset is kept
(world = local + offset) so poses still come out in the mesh's own coordinates.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

RECENTRE_ABOVE_M = 1000.0  # float32 spacing at 1 km is 0.06 mm: below that, keep the file's numbers


def choose_offset(bounds: np.ndarray) -> np.ndarray:
    """The bounds centre rounded to whole metres when any coordinate is large, else zeros.

    Rounded, so the offset is exact in any format and reads well in the manifest.
    """
    if np.abs(bounds).max() <= RECENTRE_ABOVE_M:
        return np.zeros(3)
    return np.round(bounds.mean(axis=0))


def _first_line(path: Path) -> str:
    text = path.read_text(errors="replace").strip()
    return text.splitlines()[0].strip() if text else ""


def _numbers(text: str) -> list[float] | None:
    try:
        values = [float(t) for t in text.replace(",", " ").split()]
    except ValueError:
        return None
    return values or None


def _odm_coords(path: Path) -> dict[str, Any]:
    """OpenDroneMap's coords.txt: a CRS line ("WGS84 UTM 32N"), then the easting/northing offset."""
    lines = [ln.strip() for ln in path.read_text(errors="replace").splitlines() if ln.strip()]
    return {
        "kind": "odm_coords",
        "path": str(path),
        "crs": lines[0] if lines else None,
        "offset": _numbers(lines[1]) if len(lines) > 1 else None,
    }


def _prj(path: Path) -> dict[str, Any]:
    """An ESRI/GDAL ``.prj``: one WKT, on one line or pretty-printed over many (recorded on one line)."""
    wkt = " ".join(path.read_text(errors="replace").split())
    return {"kind": "prj", "path": str(path), "crs": wkt or None, "offset": None}


def _pix4d_offset(path: Path) -> dict[str, Any]:
    return {"kind": "pix4d_offset", "path": str(path), "crs": None, "offset": _numbers(_first_line(path))}


def find_sidecars(mesh_path: Path) -> list[dict[str, Any]]:
    """CRS/offset files exported next to the mesh (recorded, never applied: the mesh's numbers rule).

    ODM keeps coords.txt in ``odm_georeferencing/`` beside the mesh's folder, so the parent's is
    looked at too.
    """
    d, stem = mesh_path.parent, mesh_path.stem
    candidates = [
        (d / f"{stem}.prj", _prj),
        (d / f"{stem}_offset.xyz", _pix4d_offset),
        (d / "coords.txt", _odm_coords),
        (d.parent / "odm_georeferencing" / "coords.txt", _odm_coords),
    ]
    found = []
    for path, parse in candidates:
        if path.is_file():
            found.append(parse(path))
    return found
