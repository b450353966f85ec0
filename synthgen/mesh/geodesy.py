"""Where a position given in WGS84 (latitude, longitude, altitude) lies in a georeferenced mesh's
coordinates, and which CRS those coordinates are in.

A georeferenced mesh's file holds projected coordinates (easting, northing, height: UTM, or any
projected CRS), often minus an origin its sidecar names (ODM's ``coords.txt`` "WGS84 UTM 32N" and its
easting/northing, Pix4D's ``_offset.xyz``): file = projected - offset. ``crs_of_mesh`` reads those
(or ``--crs EPSG:XXXX`` with ``--crs-offset``), ``mesh_from_wgs84`` maps WGS84 positions through
``pyproj`` into the file's frame (the ``[geo]`` extra, imported only here and only when called).

Heights are not converted between vertical datums: a projected CRS keeps the height it is given, and
converting ellipsoidal heights (what a GNSS receiver measures, above the WGS84 ellipsoid) to heights
above mean sea level (AMSL, above a geoid such as EGM96) needs geoid grids that PROJ fetches from the
network. The altitude is taken in the mesh's own vertical datum, and ``--altitude-offset`` corrects a
known difference (for an ellipsoidal mesh and AMSL photos: + the geoid undulation N, h = H + N).

Headings: a projected CRS's grid north is not true north (UTM: the meridian convergence, up to ~3 deg
at a zone's edge); ``true_north_grid_azimuth_deg`` gives the grid azimuth of true north at each point,
so a compass heading becomes a grid heading by adding it.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from synthgen.errors import SynthgenError

if TYPE_CHECKING:
    from synthgen.mesh.raycast import RayCaster

ALTITUDE_REFERENCES = ("absolute", "relative")  # EXIF GPSAltitude (DJI's AbsoluteAltitude) | DJI's RelativeAltitude
NORTH_STEP_DEG = 1e-5  # latitude step of the finite difference that finds true north on the grid (~1.1 m)
_UTM = re.compile(r"UTM\s*(?:zone\s*)?(\d{1,2})\s*([NS])\b", re.IGNORECASE)
_EPSG = re.compile(r"^\s*EPSG\s*:\s*(\d+)\s*$", re.IGNORECASE)


class Georeferenced(Protocol):
    """What ``crs_of_mesh`` reads of a mesh (``synthgen.mesh.load.Mesh`` is one)."""

    @property
    def path(self) -> Path: ...

    @property
    def georef(self) -> list[dict[str, Any]]: ...


@dataclass(frozen=True)
class MeshCRS:
    """The CRS a mesh file's coordinates are in, and the origin they are relative to (file = projected - offset)."""

    crs: str  # what pyproj reads: "EPSG:32632", or a WKT
    offset_m: np.ndarray  # (3,) easting, northing, height of the file's origin in the CRS
    source: str  # where it was found, in words

    def describe(self) -> str:
        name = self.crs if len(self.crs) < 40 else _crs_name(self.crs)
        offset = ", ".join(f"{v:.3f}".rstrip("0").rstrip(".") for v in self.offset_m)
        return f"{name} minus ({offset}) [{self.source}]"


def _pyproj() -> Any:
    try:
        import pyproj
    except ImportError:
        raise SynthgenError(
            "placing a georeferenced flight needs pyproj: pip install 'synthgen[geo]' (or pip install pyproj)"
        ) from None
    return pyproj


def _crs_name(crs: str) -> str:
    try:
        return str(_pyproj().CRS.from_user_input(crs).name)
    except Exception:  # noqa: BLE001 - only a name for a message
        return crs[:40] + "..."


def utm_epsg(text: str) -> str | None:
    """``EPSG:326zz`` (north) or ``EPSG:327zz`` (south) of a "WGS84 UTM 32N" line as ODM writes it
    (``coords.txt``'s first line), an ``EPSG:XXXX`` line as it is, else None."""
    if _EPSG.match(text):
        return "EPSG:" + _EPSG.match(text).group(1)  # type: ignore[union-attr]
    m = _UTM.search(text)
    if m is None or "WGS" not in text.upper().replace(" ", ""):
        return None
    zone = int(m.group(1))
    if not 1 <= zone <= 60:
        return None
    return f"EPSG:{32600 + zone if m.group(2).upper() == 'N' else 32700 + zone}"


def checked_crs(crs: str, what: str) -> str:
    """``crs`` when pyproj reads it as a projected CRS in metres; else one line naming ``what``."""
    pyproj = _pyproj()
    try:
        parsed = pyproj.CRS.from_user_input(crs)
    except pyproj.exceptions.CRSError:
        raise SynthgenError(f"{what}: pyproj cannot read CRS {crs[:80]!r}") from None
    if not parsed.is_projected:
        raise SynthgenError(
            f"{what}: CRS {parsed.name!r} is not projected (mesh coordinates must be metres: UTM or another "
            "projected CRS)"
        )
    unit = parsed.axis_info[0].unit_name if parsed.axis_info else "metre"
    if unit not in ("metre", "meter"):
        raise SynthgenError(f"{what}: CRS {parsed.name!r} is in {unit}, not metres")
    return crs


def crs_of_mesh(
    mesh: Georeferenced, crs_override: str | None, offset_override: tuple[float, ...] | None = None
) -> MeshCRS:
    """The CRS and origin of the mesh file's coordinates.

    From ``crs_override`` (``--crs EPSG:XXXX`` or a WKT) when given, else the sidecars found beside the
    mesh (``mesh.georef``): ODM's ``coords.txt`` ("WGS84 UTM 32N" -> EPSG:32632, its easting/northing
    the origin), a ``.prj``'s WKT, Pix4D's ``_offset.xyz`` (an origin only). ``offset_override``
    (``--crs-offset E N [H]``) wins over a sidecar's origin; with neither the origin is 0.
    """
    sidecar_offset: np.ndarray | None = None
    offset_from = ""
    crs, crs_from = None, ""
    for s in mesh.georef:
        if s.get("offset") and sidecar_offset is None:
            values = [float(v) for v in s["offset"]][:3]
            sidecar_offset = np.array(values + [0.0] * (3 - len(values)))
            offset_from = Path(s["path"]).name
        if crs is None and s.get("crs"):
            if s["kind"] == "prj":
                crs = Path(s["path"]).read_text(errors="replace").strip()
            else:
                crs = utm_epsg(str(s["crs"]))
                if crs is None:
                    raise SynthgenError(
                        f"{s['path']}: cannot read CRS line {s['crs']!r} (expected e.g. 'WGS84 UTM 32N'): "
                        "give --crs EPSG:XXXX"
                    )
            crs_from = Path(s["path"]).name
    if crs_override:
        crs, crs_from = crs_override, "--crs"
    if crs is None:
        raise SynthgenError(
            f"mesh {mesh.path} names no CRS (no odm_georeferencing/coords.txt or {mesh.path.stem}.prj beside it): "
            "give --crs EPSG:XXXX (and --crs-offset E N [H] when its coordinates are relative to an origin)"
        )
    checked_crs(crs, f"mesh {mesh.path} ({crs_from})")
    if offset_override is not None:
        values = [float(v) for v in offset_override]
        if not 2 <= len(values) <= 3 or not np.isfinite(values).all():
            raise SynthgenError(f"--crs-offset takes E N [H] (metres), got {values}")
        offset, offset_from = np.array(values + [0.0] * (3 - len(values))), "--crs-offset"
    else:
        offset = sidecar_offset if sidecar_offset is not None else np.zeros(3)
    source = crs_from + (f", origin from {offset_from}" if offset_from and offset_from != crs_from else "")
    return MeshCRS(crs, offset, source)


def _array(v: np.ndarray | float) -> np.ndarray:
    return np.atleast_1d(np.asarray(v, dtype=np.float64))


def _transformer(crs: str) -> Any:
    return _pyproj().Transformer.from_crs("EPSG:4326", crs, always_xy=True)


def _project(transformer: Any, lon: np.ndarray, lat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(easting, northing) arrays; one point as floats (pyproj's point path takes no 1-element arrays)."""
    if lon.size == 1:
        e, n = transformer.transform(float(lon[0]), float(lat[0]))
        return np.array([e]), np.array([n])
    e, n = transformer.transform(lon, lat)
    return np.asarray(e, dtype=np.float64), np.asarray(n, dtype=np.float64)


def mesh_from_wgs84(
    lat_deg: np.ndarray | float,
    lon_deg: np.ndarray | float,
    alt_m: np.ndarray | float,
    crs: str,
    file_offset_m: np.ndarray | tuple[float, ...] = (0.0, 0.0, 0.0),
) -> np.ndarray:
    """N x 3 coordinates in the mesh file's frame (projected - ``file_offset_m``) of WGS84 positions.

    Latitude and longitude go through pyproj into ``crs`` (float64 throughout); the altitude is kept as
    given, in the mesh's vertical datum (see the module's note), minus the offset's height.
    """
    lat, lon, alt = np.broadcast_arrays(*(_array(v) for v in (lat_deg, lon_deg, alt_m)))
    if (np.abs(lat) > 90).any() or (np.abs(lon) > 180).any() or not np.isfinite(np.stack([lat, lon, alt])).all():
        raise SynthgenError("WGS84 positions need latitudes in [-90, 90] and longitudes in [-180, 180] degrees")
    east, north = _project(_transformer(crs), lon, lat)
    out: np.ndarray = np.column_stack([east, north, alt]) - np.asarray(file_offset_m, dtype=np.float64)
    if not np.isfinite(out).all():
        raise SynthgenError(f"WGS84 positions fall outside the area of CRS {_crs_name(crs)}")
    return out


def true_north_grid_azimuth_deg(lat_deg: np.ndarray | float, lon_deg: np.ndarray | float, crs: str) -> np.ndarray:
    """Grid azimuth (degrees clockwise from the CRS's +y, grid north) of true north at each point.

    UTM's is minus the meridian convergence: about -(lon - lon0) sin(lat), negative east of the
    central meridian in the northern hemisphere. Found by a central difference along the meridian,
    so it holds for any projected CRS.
    """
    lat, lon = np.broadcast_arrays(_array(lat_deg), _array(lon_deg))
    t = _transformer(crs)
    e1, n1 = _project(t, lon, lat - NORTH_STEP_DEG)
    e2, n2 = _project(t, lon, lat + NORTH_STEP_DEG)
    return np.degrees(np.arctan2(e2 - e1, n2 - n1))


def footprint_distance_m(xy: np.ndarray, bounds: np.ndarray) -> np.ndarray:
    """Horizontal distance of each point (N x 2) to the rectangle ``bounds`` ([[xmin, ymin, ...], [xmax,
    ymax, ...]]): 0 inside."""
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    lo, hi = np.asarray(bounds, dtype=np.float64)[0, :2], np.asarray(bounds, dtype=np.float64)[1, :2]
    gap = np.maximum(np.maximum(lo - xy, xy - hi), 0.0)
    return np.hypot(gap[:, 0], gap[:, 1])


def check_over_mesh(names: list[str], world: np.ndarray, caster: RayCaster, mesh_offset: np.ndarray, what: str) -> None:
    """Refuse a flight that misses the mesh: no camera over its footprint (naming the nearest and its
    distance), or cameras below its surface on median (a datum mistake, e.g. AMSL against ellipsoidal)."""
    local = np.asarray(world, dtype=np.float64) - np.asarray(mesh_offset, dtype=np.float64)
    distance = footprint_distance_m(local[:, :2], caster.bounds)
    lo, hi = caster.bounds[0] + mesh_offset, caster.bounds[1] + mesh_offset
    box = f"x {lo[0]:.1f}..{hi[0]:.1f}, y {lo[1]:.1f}..{hi[1]:.1f}"
    ground = caster.surface_height(local[:, :2])
    over = np.isfinite(ground)
    if not over.any():
        i = int(np.argmin(distance))
        raise SynthgenError(
            f"{what}: the flight misses the mesh: none of its {len(names)} cameras is over it; the nearest, "
            f"{names[i]}, is {distance[i]:.1f} m from the mesh's footprint ({box} in the mesh's coordinates, "
            f"camera at x {world[i, 0]:.1f}, y {world[i, 1]:.1f}): check the CRS and its origin (--crs, --crs-offset)"
        )
    height = local[over, 2] - ground[over]
    median = float(np.median(height))
    if median <= 0:
        raise SynthgenError(
            f"{what}: the cameras are {-median:.1f} m below the mesh's surface (median over the {int(over.sum())} "
            "over it): the altitude is in another datum than the mesh's; give --altitude-offset M "
            "(or --altitude-reference relative)"
        )
