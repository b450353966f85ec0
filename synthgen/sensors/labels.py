"""Semantic and instance labels, exact per pixel: a class for every face of the mesh, looked up through the face
each pixel's first hit is on.

The render writes each pixel's polygon to an AOV from the same camera ray as its depth
(``synthgen.render.session.FACE_AOV``), so a pixel with depth has the label of the face that depth came from.
What each face is comes from the sources a job names (``--labels FILE``, repeatable; a later source wins where
both label a face):

- a **classified point cloud**, LAS or LAZ (``laspy``, ``lazrs`` for LAZ; an OpenDroneMap project's folder, as
  ``--poses`` takes it, gives its own ``odm_georeferencing/odm_georeferenced_model.laz``): each triangle takes
  the majority class of the points that project inside it within ``--label-tolerance`` of its plane, a weak
  vote helped by its neighbours' (``points_to_triangles``). Points of class 0 (never classified), 7 and 18
  (noise) and withheld points do not vote; triangles no point projects onto stay unlabelled;
- **vector footprints**, GeoJSON, GeoPackage or shapefile polygons (``pyogrio``, ``shapely``): a triangle whose
  centroid lies inside a polygon (within ``--label-tolerance`` of its outline) and at least
  ``FOOTPRINT_MIN_HEIGHT_M`` above the surrounding ground (the lower quartile of the triangles' heights in a ring
  ``FOOTPRINT_RING_M`` wide around it) takes the polygon's class (``FILE=CLASS``, or its property
  ``--label-field``), and the feature's number in the file (1-based) is its instance. The ground under and
  around a footprint keeps its own label;
- **the mesh itself**: a per-triangle ``.npy`` (one class per triangle as synthgen reads the mesh, in its
  order; or N x 2, class and instance), or a ``.yaml`` mapping material names to classes.

Classes are ASPRS LAS codes with their standard names (2 ground, 6 building, 9 water, ...); a name the
standard lacks gets a code from 64 up (the standard's user-definable range), in the order it is first met.
A point cloud or footprints in a CRS other than the mesh's (WGS84 GeoJSON, say) go through pyproj into the
mesh's CRS (its sidecars, or ``--crs``); in the mesh's CRS, or naming none, they are taken in the mesh's own
coordinates or, where that overlaps the mesh less, relative to its sidecar's origin (ODM's ``coords.txt``,
Pix4D's ``_offset.xyz``).
"""

from __future__ import annotations

import dataclasses
import functools
import json
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from synthgen.errors import SynthgenError
from synthgen.settings import Group, flag

if TYPE_CHECKING:
    import argparse

    from synthgen.mesh.load import Mesh
    from synthgen.sensors.context import JobFacts
    from synthgen.sensors.rig import Capture

LABELS_VERSION = 2  # of the face table's computation (its cache key)
TOLERANCE_M = 0.5  # --label-tolerance's default: how far off a triangle's plane a point may lie
FOOTPRINT_RING_M = 3.0  # the ring around a footprint whose triangles give the ground's height
FOOTPRINT_MIN_HEIGHT_M = 1.0  # how far above that ground a triangle must stand to take the footprint's class
USER_CLASSES_FROM = 64  # the LAS user-definable range: names the standard lacks get codes from here
MAX_CLASS = 65535  # a uint16 image's
POINT_SUFFIXES = (".las", ".laz")
VECTOR_SUFFIXES = (".geojson", ".json", ".gpkg", ".shp")
FACE_SUFFIXES = (".npy",)
MATERIAL_SUFFIXES = (".yaml", ".yml")
SUFFIXES = POINT_SUFFIXES + VECTOR_SUFFIXES + FACE_SUFFIXES + MATERIAL_SUFFIXES
# Where an OpenDroneMap project keeps its georeferenced (and, with --pc-classify, classified) point cloud.
ODM_POINT_CLOUDS = ("odm_georeferencing/odm_georeferenced_model.laz", "odm_georeferencing/odm_georeferenced_model.las")
NO_VOTE = (0, 7, 18)  # never classified, low and high noise: points that do not label a face

# ASPRS LAS 1.4 (R15) standard point classes, table 17; 8 and 12 are reserved there (model key-point and
# overlap in LAS 1.2), 19-63 reserved, 64-255 user definable.
ASPRS: dict[int, str] = {
    1: "Unclassified",
    2: "Ground",
    3: "Low Vegetation",
    4: "Medium Vegetation",
    5: "High Vegetation",
    6: "Building",
    7: "Low Point (Noise)",
    8: "Reserved (Model Key-point)",
    9: "Water",
    10: "Rail",
    11: "Road Surface",
    12: "Reserved (Overlap)",
    13: "Wire - Guard (Shield)",
    14: "Wire - Conductor (Phase)",
    15: "Transmission Tower",
    16: "Wire-Structure Connector (Insulator)",
    17: "Bridge Deck",
    18: "High Noise",
}
ALIASES = {"road": 11, "bridge": 17, "tree": 5, "trees": 5, "vegetation": 5, "noise": 7, "wire": 14}


def class_code(value: Any, where: str, table: dict[int, str]) -> int:
    """A class given as an ASPRS code or a name -> its code; a name the standard lacks is added to ``table`` with
    the next user-definable code."""
    if isinstance(value, bool):
        raise SynthgenError(f"{where}: a class is a code or a name, got {value!r}")
    if isinstance(value, (float, np.floating)) and float(value).is_integer():  # a property read as a number
        value = int(value)
    if isinstance(value, (int, np.integer)) or (isinstance(value, str) and value.strip().isdigit()):
        code = int(value)
        if not 1 <= code <= MAX_CLASS:
            raise SynthgenError(f"{where}: class codes run from 1 to {MAX_CLASS} (0 is unlabelled), got {code}")
        table.setdefault(code, ASPRS.get(code, f"class {code}"))
        return code
    if not isinstance(value, str) or not value.strip():
        raise SynthgenError(f"{where}: a class is a code or a name, got {value!r}")
    name = value.strip()
    key = name.lower()
    for code, known in (*ASPRS.items(), *table.items()):
        if known.lower() == key:
            table.setdefault(code, known)
            return code
    if key in ALIASES:
        code = ALIASES[key]
        table.setdefault(code, ASPRS[code])
        return code
    code = max([USER_CLASSES_FROM - 1, *(c for c in table if c >= USER_CLASSES_FROM)]) + 1
    table[code] = name
    return code


@dataclass(frozen=True)
class Source:
    """One ``--labels`` entry: the file, and the class it gives all its features (``FILE=CLASS``)."""

    path: Path
    cls: str | None = None

    @staticmethod
    def parse(spec: str) -> Source:
        """``FILE``, ``FILE=CLASS``, or an OpenDroneMap project's folder: its classified point cloud."""
        if not isinstance(spec, str) or not spec:
            raise SynthgenError(f"--labels takes FILE or FILE=CLASS, got {spec!r}")
        if Path(spec).is_dir():
            for name in ODM_POINT_CLOUDS:
                if (Path(spec) / name).is_file():
                    return Source(Path(spec) / name)
            raise SynthgenError(
                f"--labels {spec}: a folder, but no OpenDroneMap point cloud in it ({', '.join(ODM_POINT_CLOUDS)})"
            )
        if "=" in spec and not Path(spec).exists():
            path, _, cls = spec.rpartition("=")
            return Source(Path(path), cls)
        return Source(Path(spec))

    @property
    def kind(self) -> str:
        suffix = self.path.suffix.lower()
        for kind, suffixes in (
            ("points", POINT_SUFFIXES),
            ("vectors", VECTOR_SUFFIXES),
            ("faces", FACE_SUFFIXES),
            ("materials", MATERIAL_SUFFIXES),
        ):
            if suffix in suffixes:
                return kind
        raise SynthgenError(
            f"--labels {self.path}: not a label source synthgen reads (LAS/LAZ point clouds, GeoJSON, GeoPackage or "
            f"shapefile footprints, a per-face .npy, a materials .yaml)"
        )


def _extra(module: str) -> Any:
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError:
        raise SynthgenError(
            f"--labels needs {module.split('.')[0]}: pip install 'synthgen[labels]' (laspy, lazrs, shapely, pyogrio)"
        ) from None


def _read_points(path: Path) -> tuple[np.ndarray, np.ndarray, Any]:
    """(N x 3 float64 x y z, N classes, the CRS its header names or None) of a LAS/LAZ file's points that vote
    (see ``NO_VOTE``); a file with none is one line."""
    laspy = _extra("laspy")
    if path.suffix.lower() == ".laz":
        _extra("lazrs")
    try:
        las = laspy.read(str(path))
    except Exception as exc:  # laspy raises its own errors and OSError
        raise SynthgenError(f"--labels {path}: not a readable LAS/LAZ file ({type(exc).__name__}: {exc})") from None
    classes = np.asarray(las.classification, dtype=np.int64)
    keep = ~np.isin(classes, NO_VOTE)
    withheld = getattr(las, "withheld", None)
    if withheld is not None:
        keep &= ~np.asarray(withheld, dtype=bool)
    if not keep.any():
        raise SynthgenError(
            f"--labels {path}: none of its {len(classes)} points is classified (classes 0, 7 and 18 and withheld "
            "points do not label a face): classify it first (PDAL's filters.smrf, or ODM's --pc-classify)"
        )
    xyz = np.column_stack([np.asarray(las.x), np.asarray(las.y), np.asarray(las.z)]).astype(np.float64)
    try:
        crs = las.header.parse_crs()
    except Exception:  # no pyproj, or a VLR pyproj cannot read: placed by overlap, as without one
        crs = None
    return xyz[keep], classes[keep], crs


def _centroids(triangles: np.ndarray) -> np.ndarray:
    return triangles.mean(axis=1)


def _origins(mesh: Mesh) -> list[tuple[np.ndarray, str]]:
    """Where a source's projected coordinates may be relative to: the mesh's own coordinates, or its
    sidecars' origins (file = projected - origin)."""
    found = [(np.zeros(3), "the mesh's coordinates")]
    for s in mesh.georef:
        if s.get("offset"):
            values = [float(v) for v in s["offset"]][:3]
            found.append((np.array(values + [0.0] * (3 - len(values))), f"minus {Path(s['path']).name}'s origin"))
    return found


def _placed(xy: np.ndarray, mesh: Mesh, what: str) -> tuple[np.ndarray, str]:
    """The origin (of ``_origins``) that puts the most of ``xy`` (world, projected) over the mesh's footprint,
    with its words; refused where none puts a tenth of them there."""
    local = mesh.vertices[:, :2]
    lo, hi = local.min(axis=0), local.max(axis=0)
    best: tuple[float, np.ndarray, str] | None = None
    for origin, words in _origins(mesh):
        p = xy - origin[:2] - mesh.offset[:2]
        share = float(((p >= lo) & (p <= hi)).all(axis=1).mean()) if len(p) else 0.0
        if best is None or share > best[0]:
            best = (share, origin, words)
    assert best is not None
    if best[0] < 0.1:
        raise SynthgenError(
            f"--labels {what}: its coordinates do not overlap the mesh ({best[0]:.0%} of them over it at best, in "
            "the mesh's coordinates or relative to its sidecars' origins): give it in the mesh's CRS"
        )
    return best[1], best[2]


def edge_neighbours(faces: np.ndarray) -> np.ndarray:
    """(M, 2) pairs of triangles (indices into ``faces``) that share an edge."""
    edges = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    owner = np.tile(np.arange(len(faces)), 3)
    order = np.lexsort((owner, edges[:, 1], edges[:, 0]))
    edges, owner = edges[order], owner[order]
    same = (edges[1:] == edges[:-1]).all(axis=1)
    return np.column_stack([owner[:-1][same], owner[1:][same]])


def points_to_triangles(
    triangles: np.ndarray,
    points: np.ndarray,
    classes: np.ndarray,
    tolerance_m: float,
    faces: np.ndarray | None = None,
    chunk: int = 100_000,
) -> np.ndarray:
    """Each triangle's majority class of the points that project inside it within ``tolerance_m`` of its plane
    (0: none). A point counts for one triangle: of those it projects inside, the one whose plane is nearest (the
    lower index at a tie), among every triangle whose bounding sphere, grown by the tolerance, holds it (a long
    wall's triangle too, whose centroid is far from its ends).

    With ``faces`` (the triangles' vertex indices), a triangle whose own vote is weak (fewer than 3 points, or
    no class above half of them) counts its edge neighbours' votes too, each neighbour one vote shared among its
    classes as its points are, and its own points twice: so one or two stray points on a small triangle do not
    decide it, and a large neighbour's many points (a wall beside the ground) do not outvote it. Ties go to the
    lower code."""
    from scipy.spatial import cKDTree

    F = len(triangles)
    if F == 0 or len(points) == 0:
        return np.zeros(F, dtype=np.int64)
    tree = cKDTree(points)
    best_d = np.full(len(points), np.inf)
    best_t = np.full(len(points), -1, dtype=np.int64)
    for start in range(0, F, chunk):
        tri = triangles[start : start + chunk]
        centre = tri.mean(axis=1)
        radius = np.sqrt(((tri - centre[:, None, :]) ** 2).sum(-1)).max(axis=1) + tolerance_m
        near = tree.query_ball_point(centre, radius)
        counts = np.fromiter((len(n) for n in near), dtype=np.int64, count=len(near))
        if counts.sum() == 0:
            continue
        t_local = np.repeat(np.arange(len(tri)), counts)
        p_idx = np.fromiter((i for n in near for i in n), dtype=np.int64, count=int(counts.sum()))
        a, e0, e1 = tri[t_local, 0], tri[t_local, 1] - tri[t_local, 0], tri[t_local, 2] - tri[t_local, 0]
        n = np.cross(e0, e1)
        norm = np.linalg.norm(n, axis=1)
        v = points[p_idx] - a
        d00, d01, d11 = (e0 * e0).sum(1), (e0 * e1).sum(1), (e1 * e1).sum(1)
        d20, d21 = (v * e0).sum(1), (v * e1).sum(1)
        det = d00 * d11 - d01 * d01
        with np.errstate(divide="ignore", invalid="ignore"):
            dist = np.abs((v * n).sum(1)) / norm
            s = (d11 * d20 - d01 * d21) / det
            t = (d00 * d21 - d01 * d20) / det
        eps = 1e-9
        ok = (norm > 0) & (det > 0) & (s >= -eps) & (t >= -eps) & (s + t <= 1 + eps) & (dist <= tolerance_m)
        p_idx, dist, t_glob = p_idx[ok], dist[ok], t_local[ok] + start
        # Per point, the nearest plane (then the lower triangle) over this chunk, and against the chunks before.
        order = np.lexsort((t_glob, dist, p_idx))
        p_idx, dist, t_glob = p_idx[order], dist[order], t_glob[order]
        first = np.ones(len(p_idx), dtype=bool)
        first[1:] = p_idx[1:] != p_idx[:-1]
        p_idx, dist, t_glob = p_idx[first], dist[first], t_glob[first]
        better = dist < best_d[p_idx]  # a tie keeps the earlier chunk's, the lower index
        best_d[p_idx[better]] = dist[better]
        best_t[p_idx[better]] = t_glob[better]
    voted = best_t >= 0
    codes, code_of = np.unique(classes[voted], return_inverse=True)
    if len(codes) == 0:
        return np.zeros(F, dtype=np.int64)
    votes = np.zeros((F, len(codes)), dtype=np.int64)
    np.add.at(votes, (best_t[voted], code_of.ravel()), 1)
    total = votes.sum(axis=1)
    if faces is not None:
        weak = (total < 3) | (2 * votes.max(axis=1) <= total)
        pairs = edge_neighbours(faces)
        share = votes / np.maximum(total, 1)[:, None]
        around = np.zeros(votes.shape, dtype=np.float64)
        np.add.at(around, pairs[:, 0], share[pairs[:, 1]])
        np.add.at(around, pairs[:, 1], share[pairs[:, 0]])
        votes = np.where(weak[:, None], 2 * votes + around, votes)
    winner = votes.argmax(axis=1)
    return np.where(total > 0, codes[winner], 0)


def _read_vectors(path: Path) -> tuple[list[Any], dict[str, np.ndarray], Any]:
    """(shapely geometries, their properties by field, the CRS pyogrio reads or None)."""
    pyogrio = _extra("pyogrio")
    shapely = _extra("shapely")
    try:
        meta, _, geometry, field_data = pyogrio.raw.read(str(path))
    except Exception as exc:  # GDAL's errors
        raise SynthgenError(f"--labels {path}: not a readable vector file ({type(exc).__name__}: {exc})") from None
    fields = {str(name): np.asarray(values) for name, values in zip(meta["fields"], field_data, strict=True)}
    return list(shapely.from_wkb(geometry)), fields, meta.get("crs")


def _mesh_crs(mesh: Mesh, placement: tuple[str | None, Any]) -> Any:
    """The mesh's CRS and origin (``synthgen.mesh.geodesy.MeshCRS``), or None where it names none."""
    from synthgen.mesh.geodesy import crs_of_mesh

    try:
        return crs_of_mesh(mesh, placement[0], placement[1])
    except SynthgenError:
        return None


def _height_origin(crs: Any, mesh: Mesh, placement: tuple[str | None, Any]) -> float:
    """The height a source's z loses in the mesh's file frame: the mesh's origin's, where the source was
    reprojected into its CRS (else 0: the source's heights are the mesh's)."""
    target = _mesh_crs(mesh, placement) if crs else None
    return float(target.offset_m[2]) if target is not None else 0.0


def _in_mesh_frame(
    xy: np.ndarray, mesh: Mesh, crs: Any, placement: tuple[str | None, Any], what: str
) -> tuple[np.ndarray, str]:
    """A source's (N, 2) coordinates in the mesh's local frame, and how they were placed, in words. A source in
    a geographic CRS, or a projected one other than the mesh's, goes through pyproj into the mesh's CRS (which
    it must name: its sidecars, or --crs); one in the mesh's CRS, or naming none, is placed by overlap
    (``_placed``)."""
    if crs:
        pyproj = _extra("pyproj")
        source_crs = pyproj.CRS.from_user_input(crs)
        target = _mesh_crs(mesh, placement)
        if source_crs.is_geographic and target is None:
            from synthgen.mesh.geodesy import crs_of_mesh

            crs_of_mesh(mesh, placement[0], placement[1])  # raises: the mesh names no CRS
        if target is not None and source_crs != pyproj.CRS.from_user_input(target.crs):
            transformer = pyproj.Transformer.from_crs(source_crs, target.crs, always_xy=True)
            e, n = transformer.transform(xy[:, 0], xy[:, 1])
            out = np.column_stack([e, n]) - target.offset_m[:2] - mesh.offset[:2]
            name = source_crs.to_string() if len(source_crs.to_string()) < 40 else source_crs.name
            return out, f"from {name} into {target.describe()}"
    origin, words = _placed(xy, mesh, what)
    return xy - origin[:2] - mesh.offset[:2], words


def _vectors_in_mesh_frame(
    path: Path, mesh: Mesh, geometries: list[Any], crs: Any, placement: tuple[str | None, Any]
) -> tuple[list[Any], str]:
    """The footprints in the mesh's local frame (x y), and how they were placed, in words."""
    shapely = _extra("shapely")
    coords = np.concatenate([shapely.get_coordinates(g) for g in geometries if g is not None] or [np.zeros((0, 2))])
    placed, words = _in_mesh_frame(coords, mesh, crs, placement, str(path))
    shift = placed - coords if len(coords) else np.zeros((0, 2))
    if len(coords) and not np.allclose(shift, shift[0], atol=1e-9, rtol=0):  # reprojected: point by point
        mapping = iter(placed)
        return [shapely.transform(g, lambda xy: np.array([next(mapping) for _ in xy])) for g in geometries], words
    delta = shift[0] if len(coords) else np.zeros(2)
    return [shapely.transform(g, lambda xy: xy + delta) for g in geometries], words


def footprints_to_triangles(
    triangles: np.ndarray, footprints: list[Any], classes: list[int], tolerance_m: float = TOLERANCE_M
) -> tuple[np.ndarray, np.ndarray]:
    """(class, instance) of each triangle from footprints in the local frame: a triangle inside footprint i (its
    centroid, within ``tolerance_m`` of the outline: a mesh's walls straddle it) and ``FOOTPRINT_MIN_HEIGHT_M``
    above the ground around it takes ``classes[i]`` and instance i + 1; a later footprint wins where two
    overlap."""
    shapely = _extra("shapely")
    centroid = _centroids(triangles)
    x, y, z = centroid[:, 0], centroid[:, 1], centroid[:, 2]
    cls = np.zeros(len(triangles), dtype=np.int64)
    inst = np.zeros(len(triangles), dtype=np.int64)
    for i, (shape, code) in enumerate(zip(footprints, classes, strict=True)):
        if shape is None or shape.is_empty or code <= 0:
            continue
        grown = shape.buffer(tolerance_m)
        ring = shape.buffer(tolerance_m + FOOTPRINT_RING_M)
        x0, y0, x1, y1 = ring.bounds
        near = np.flatnonzero((x >= x0) & (x <= x1) & (y >= y0) & (y <= y1))
        if len(near) == 0:
            continue
        inside = shapely.contains_xy(grown, x[near], y[near])
        around = shapely.contains_xy(ring, x[near], y[near]) & ~inside
        if not inside.any():
            continue
        ground = np.percentile(z[near][around], 25) if around.any() else np.percentile(z[near][inside], 5)
        up = near[inside][z[near][inside] >= ground + FOOTPRINT_MIN_HEIGHT_M]
        cls[up] = code
        inst[up] = i + 1
    return cls, inst


def _material_classes(path: Path, names: tuple[str, ...], table: dict[int, str]) -> dict[int, int]:
    """Material index -> class of a YAML mapping material names to classes (Blender's ``.001`` copies of a name
    take its class)."""
    from synthgen.yamlfile import read_yaml

    data = read_yaml(path, "--labels")
    if not isinstance(data, dict) or not data:
        raise SynthgenError(f"--labels {path}: expected a mapping of material names to classes")
    given = {str(k): class_code(v, f"--labels {path}: material {k!r}", table) for k, v in data.items()}
    out = {}
    for i, name in enumerate(names):
        base = re.sub(r"\.\d{3}$", "", name)
        if name in given or base in given:
            out[i] = given.get(name, given.get(base, 0))
    unused = sorted(set(given) - {re.sub(r"\.\d{3}$", "", n) for n in names} - set(names))
    if unused:
        raise SynthgenError(
            f"--labels {path}: the mesh has no material {', '.join(map(repr, unused))} "
            f"(it has {', '.join(map(repr, names)) or 'none'})"
        )
    return out


def _file_sha256(path: Path) -> str:
    """A source's sha256, hashed once per process while its size and modification time stay (a job's table is
    looked up before anything is written, for its frames and for its manifest: a large LAZ read once)."""
    stat = path.stat()
    return _sha256_of(str(path.resolve()), stat.st_size, stat.st_mtime_ns)


@functools.lru_cache(maxsize=64)
def _sha256_of(path: str, size: int, mtime_ns: int) -> str:
    from synthgen.files import file_sha256

    return file_sha256(Path(path))


@dataclass(frozen=True)
class FaceLabels:
    """Each Blender polygon's class and instance (index: the face AOV's id, 0 = no surface) and the class table."""

    classes: np.ndarray  # (P + 1,) int64; 0: unlabelled
    instances: np.ndarray | None  # (P + 1,) int64, or None where no source has instances
    names: dict[int, str]  # the classes the faces take: code -> name
    sources: tuple[dict[str, Any], ...]  # what each source labelled, for the manifest

    @property
    def dtype(self) -> type[np.unsignedinteger]:
        return np.uint16 if max(self.names, default=0) > 255 else np.uint8

    def images(self, face: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """The label (and instance) image of a frame's face ids (``Frame.face``)."""
        index = np.maximum(face, 0)
        labels = self.classes[index].astype(self.dtype)
        instances = None if self.instances is None else self.instances[index].astype(np.uint16)
        return labels, instances


def build_face_labels(
    mesh: Mesh,
    sources: tuple[Source, ...],
    field: str | None,
    tolerance_m: float,
    placement: tuple[str | None, Any] = (None, None),
) -> FaceLabels:
    """The face table of a job's sources on its mesh (cached by the mesh's, the sources' and the settings' hashes)."""
    from synthgen.mesh.blender import blender_polygons
    from synthgen.mesh.cache import cache_dir
    from synthgen.render.session import MAX_FACE_ID

    src, matrix = mesh.blender_source
    key = (
        mesh.sha256,
        np.asarray(matrix).round(12).tolist(),
        [(str(s.path.name), _file_sha256(s.path), s.cls) for s in sources],
        field,
        float(tolerance_m),
        [placement[0], None if placement[1] is None else list(placement[1])],
        LABELS_VERSION,
    )
    d = cache_dir("labels", *key)
    table_file, record_file = d / "faces.npz", d / "record.json"
    if table_file.exists() and record_file.exists():
        record = json.loads(record_file.read_text())
        with np.load(table_file) as z:
            return FaceLabels(
                z["classes"],
                z["instances"] if "instances" in z.files else None,
                {int(k): v for k, v in record["names"].items()},
                # cached by the files' contents: each source's record names the file this job was given
                tuple({**r, "path": str(given.path)} for r, given in zip(record["sources"], sources, strict=True)),
            )
    # First what the host decides per triangle (and every fault of a source), then Blender's polygons.
    table: dict[int, str] = {}
    triangles = mesh.vertices[mesh.faces]
    per_triangle = [_on_triangles(s, mesh, triangles, field, tolerance_m, placement, table) for s in sources]
    polygons = blender_polygons(src, mesh.sha256, matrix)
    P = polygons.count
    if P >= MAX_FACE_ID:
        raise SynthgenError(f"--labels: the mesh has {P} polygons; labels take meshes of fewer than {MAX_FACE_ID}")
    triangle_of = _polygon_triangles(mesh, polygons)
    classes = np.zeros(P + 1, dtype=np.int64)
    instances: np.ndarray | None = None
    records = []
    for source, (record, cls_tri, inst_tri) in zip(sources, per_triangle, strict=True):
        if cls_tri is None:  # a materials file: per polygon
            by_material = _material_classes(source.path, polygons.materials, table)
            lookup = np.zeros(len(polygons.materials) + 1, dtype=np.int64)
            for m, code in by_material.items():
                lookup[m + 1] = code
            per_polygon = lookup[polygons.material + 1]
        else:
            per_polygon = np.where(triangle_of >= 0, cls_tri[np.maximum(triangle_of, 0)], 0)
        labelled = per_polygon > 0
        classes[1:][labelled] = per_polygon[labelled]
        if inst_tri is not None:
            instances = np.zeros(P + 1, dtype=np.int64) if instances is None else instances
            per_inst = np.where(triangle_of >= 0, inst_tri[np.maximum(triangle_of, 0)], 0)
            instances[1:][labelled] = per_inst[labelled]
        elif instances is not None:
            instances[1:][labelled] = 0  # a later source's class, without its instances
        record["faces_labelled"] = int(labelled.sum())
        records.append(record)
    if instances is not None and int(instances.max()) > 65535:
        raise SynthgenError("--labels: more than 65535 instances (the instance image is uint16)")
    used = sorted({int(c) for c in np.unique(classes) if c > 0})
    names = {c: table.get(c, ASPRS.get(c, f"class {c}")) for c in used}
    tmp = d / f"faces.{os.getpid()}.npz"
    arrays = {"classes": classes, **({} if instances is None else {"instances": instances})}
    with open(tmp, "wb") as f:
        np.savez(f, **arrays)
    os.replace(tmp, table_file)
    rtmp = d / f"record.{os.getpid()}.json"
    rtmp.write_text(json.dumps({"names": {str(k): v for k, v in names.items()}, "sources": records}))
    os.replace(rtmp, record_file)
    return FaceLabels(classes, instances, names, tuple(records))


def _on_triangles(
    source: Source,
    mesh: Mesh,
    triangles: np.ndarray,
    field: str | None,
    tolerance_m: float,
    placement: tuple[str | None, Any],
    table: dict[int, str],
) -> tuple[dict[str, Any], np.ndarray | None, np.ndarray | None]:
    """(the source's record, its class per host triangle, its instance per triangle or None); a materials file
    has no classes per triangle (None): its classes go per Blender polygon, by material."""
    kind = source.kind
    record: dict[str, Any] = {"path": str(source.path), "kind": kind, "sha256": _file_sha256(source.path)}
    where = f"--labels {source.path}"
    if kind == "points":
        xyz, codes, crs = _read_points(source.path)
        xy, words = _in_mesh_frame(xyz[:, :2], mesh, crs, placement, str(source.path))
        local = np.column_stack([xy, xyz[:, 2] - _height_origin(crs, mesh, placement) - mesh.offset[2]])
        cls_tri = points_to_triangles(triangles, local, codes, tolerance_m, mesh.faces)
        for code in np.unique(cls_tri[cls_tri > 0]):
            class_code(int(code), where, table)
        record.update(points=len(xyz), placed=words)
        return record, cls_tri, None
    if kind == "vectors":
        geometries, props, vcrs = _read_vectors(source.path)
        if source.cls is not None:
            codes_v = [class_code(source.cls, where, table)] * len(geometries)
        elif field is not None:
            if field not in props:
                raise SynthgenError(
                    f"{where}: no property {field!r} (--label-field); it has {', '.join(map(repr, props)) or 'none'}"
                )
            codes_v = [
                0
                if v is None or (isinstance(v, float) and np.isnan(v))
                else class_code(v.item() if isinstance(v, np.generic) else v, f"{where}: feature {i + 1}", table)
                for i, v in enumerate(props[field])
            ]
        else:
            raise SynthgenError(
                f"{where}: footprints need a class: --labels {source.path}=CLASS, or --label-field NAME (the "
                "property that holds each footprint's class)"
            )
        footprints, words = _vectors_in_mesh_frame(source.path, mesh, geometries, vcrs, placement)
        cls_tri, inst_tri = footprints_to_triangles(triangles, footprints, codes_v, tolerance_m)
        record.update(features=len(geometries), placed=words)
        return record, cls_tri, inst_tri
    if kind == "faces":
        per_face, per_instance = _face_array(np.load(source.path, allow_pickle=False), len(mesh.faces), source.path)
        for code in np.unique(per_face[per_face > 0]):
            class_code(int(code), where, table)
        return record, per_face, per_instance
    return record, None, None


def _face_array(values: np.ndarray, faces: int, path: Path) -> tuple[np.ndarray, np.ndarray | None]:
    if values.ndim == 2 and values.shape[1] == 1:
        values = values[:, 0]
    if values.shape[:1] != (faces,) or values.ndim not in (1, 2) or (values.ndim == 2 and values.shape[1] != 2):
        raise SynthgenError(
            f"--labels {path}: expected {faces} values (one per triangle of the mesh, in its order) or {faces} x 2 "
            f"(class, instance), got {'x'.join(map(str, values.shape))}"
        )
    if not np.issubdtype(values.dtype, np.integer) or (values < 0).any() or (values > MAX_CLASS).any():
        raise SynthgenError(f"--labels {path}: classes and instances are integers from 0 to {MAX_CLASS}")
    values = values.astype(np.int64)
    return (values, None) if values.ndim == 1 else (values[:, 0], values[:, 1])


def _polygon_triangles(mesh: Mesh, polygons: Any) -> np.ndarray:
    """For each Blender polygon, the host's triangle it is: the host triangle at its first triangle's centroid
    (within a micrometre per metre of the mesh's size); where there is none (Blender split a quad or an n-gon
    along another diagonal than the host's loader), the first host triangle that lies in that polygon
    (``synthgen.mesh.blender.polygon_ids``); -1 where neither is found."""
    from scipy.spatial import cKDTree

    from synthgen.mesh.blender import polygon_ids

    triangles = mesh.vertices[mesh.faces]
    host = _centroids(triangles)
    P = polygons.count
    out = np.full(P, -1, dtype=np.int64)
    if len(host) == 0 or len(polygons.polygon) == 0:
        return out
    _, first = np.unique(polygons.polygon, return_index=True)
    which = polygons.polygon[first]
    dist, nearest = cKDTree(host).query(_centroids(polygons.triangles[first]))
    scale = 1.0 + float(np.abs(mesh.vertices).max())
    ok = dist <= 1e-6 * scale + 1e-5
    out[which[ok]] = nearest[ok]
    if (out < 0).any():
        ids = polygon_ids(triangles, polygons)  # 1-based, 0: none
        inside = np.flatnonzero(ids > 0)
        polygon, first_triangle = np.unique(ids[inside] - 1, return_index=True)
        missing = out[polygon] < 0
        out[polygon[missing]] = inside[first_triangle[missing]]
    return out


@dataclass(frozen=True)
class LabelsConfig(Group):
    """A job's label sources (``--labels``), the footprints' class property and the points' tolerance."""

    KEYS: ClassVar[dict[str, str]] = {"sources": "labels", "field": "label_field", "tolerance_m": "label_tolerance"}

    sources: tuple[str, ...] = ()
    field: str | None = None
    tolerance_m: float | None = None  # None: TOLERANCE_M

    @staticmethod
    def add_arguments(p: argparse._ActionsContainer) -> None:
        p.add_argument(
            "--labels",
            dest="labels",
            action="append",
            metavar="FILE[=CLASS]",
            help="semantic labels per pixel (<key>.labels.png, and .instances.png where a source has instances) "
            "from a classified LAS/LAZ point cloud, GeoJSON/GeoPackage/shapefile footprints (=CLASS, or "
            "--label-field), a per-triangle .npy or a materials .yaml (repeatable; a later one wins)",
        )
        p.add_argument("--label-field", metavar="NAME", help="the footprints' property that holds their class")
        p.add_argument(
            "--label-tolerance",
            type=float,
            metavar="M",
            help=f"how far off a triangle's plane a labelled point may lie (default {TOLERANCE_M:g} m)",
        )

    def parsed(self) -> tuple[Source, ...]:
        return tuple(Source.parse(s) for s in self.sources)

    def check(self, job: JobFacts) -> None:
        """Each source a file synthgen reads, its extra installed; before the output folder is made."""
        given = [flag(self.KEYS[k]) for k in ("field", "tolerance_m") if getattr(self, k) is not None]
        if not isinstance(self.sources, (tuple, list)) or not all(isinstance(s, str) for s in self.sources):
            raise SynthgenError(f"--labels takes files, got {self.sources!r}")
        if not self.sources:
            if given:
                raise SynthgenError(f"{', '.join(given)} needs --labels FILE")
            return
        if self.tolerance_m is not None and not (np.isfinite(self.tolerance_m) and self.tolerance_m > 0):
            raise SynthgenError(f"--label-tolerance must be a positive distance in metres, got {self.tolerance_m:g}")
        table: dict[int, str] = {}
        for source in self.parsed():
            kind = source.kind
            if not source.path.is_file():
                raise SynthgenError(f"--labels {source.path}: no such file")
            if kind == "points":
                _extra("laspy")
                if source.path.suffix.lower() == ".laz":
                    _extra("lazrs")
            elif kind == "vectors":
                _extra("pyogrio")
                _extra("shapely")
                if source.cls is not None:
                    class_code(source.cls, f"--labels {source.path}", table)
                elif self.field is None:
                    raise SynthgenError(
                        f"--labels {source.path}: footprints need a class: --labels {source.path}=CLASS, or "
                        "--label-field NAME (the property that holds each footprint's class)"
                    )
            elif kind == "faces":
                try:
                    np.load(source.path, mmap_mode="r", allow_pickle=False)
                except (ValueError, OSError) as exc:
                    raise SynthgenError(f"--labels {source.path}: not a readable .npy file ({exc})") from None
            else:
                from synthgen.yamlfile import read_yaml

                data = read_yaml(source.path, "--labels")
                if not isinstance(data, dict) or not data:
                    raise SynthgenError(f"--labels {source.path}: expected a mapping of material names to classes")
                for k, v in data.items():
                    class_code(v, f"--labels {source.path}: material {k!r}", table)
            if source.cls is not None and kind != "vectors":
                raise SynthgenError(f"--labels {source.path}={source.cls}: only footprints take a class of the file")

    def record(self, settings: dict[str, Any], job: JobFacts) -> None:
        """Its entries of the job's record, only while labels are asked for (the record of datasets before them)."""
        if not settings["labels"]:
            for key in self.KEYS.values():
                settings.pop(key)

    def sensor(self, seed: int, job: JobFacts) -> SimulatedLabels | None:
        if not self.sources:
            return None
        return SimulatedLabels(self.parsed(), self.field, TOLERANCE_M if self.tolerance_m is None else self.tolerance_m)


@dataclass(frozen=True)
class SimulatedLabels:
    """Labels of the rig: each frame's label (and instance) image through the face its pixels' first hit is on."""

    key: ClassVar[str] = "labels"
    needs_faces: ClassVar[bool] = True  # the render writes each pixel's polygon (``Frame.face``)

    sources: tuple[Source, ...]
    field: str | None
    tolerance_m: float
    table: FaceLabels | None = None  # built on the job's mesh (``on_mesh``)

    def on_mesh(self, mesh: Mesh, config: Any) -> SimulatedLabels:
        """This sensor with its face table built on the job's mesh (cached: every worker of a job reads it); the
        job's ``--crs`` and ``--crs-offset`` place footprints given in WGS84."""
        placement = (config.get("crs"), config.get("crs_offset"))
        table = build_face_labels(mesh, self.sources, self.field, self.tolerance_m, placement)
        return dataclasses.replace(self, table=table)

    def _table(self) -> FaceLabels:
        if self.table is None:
            raise RuntimeError("labels need their face table: build the rig with Rig.on_mesh(mesh)")
        return self.table

    def check_session(self, info: dict[str, Any]) -> None:
        """The render's Blender imported the polygons the face table numbers (the table is made with the bpy
        wheel's import; a standalone Blender, ``--blender``, must import the file alike)."""
        polygons = len(self._table().classes) - 1
        if info.get("triangles") is not None and info["triangles"] != polygons:
            raise SynthgenError(
                f"--labels: Blender {info.get('blender', '?')} imported {info['triangles']} polygons, the face table "
                f"numbers {polygons} (made with the bpy wheel's import): render labels with the bpy wheel"
            )

    def record(self) -> dict[str, Any]:
        """The class table (code -> name), the sources and what each labelled."""
        table = self._table()
        return {
            "classes": {str(k): v for k, v in table.names.items()},
            "unlabelled": 0,
            "dtype": np.dtype(table.dtype).name,
            "instances": table.instances is not None,
            "standard": "ASPRS LAS 1.4 point classes; codes from 64 up: names the standard lacks",
            "sources": list(table.sources),
        }

    def members(self, capture: Capture) -> tuple[dict[str, Any], dict[str, Any]]:
        face = capture.frame.face
        if face is None:
            raise RuntimeError("labels need the render's face AOV (SceneSpec.faces)")
        table = self._table()
        labels, instances = table.images(face)
        values: dict[str, Any] = {"labels.png": labels}
        if instances is not None:
            values["instances.png"] = instances
        for name, view in capture.frame.views.items():  # a rig's other cameras (cam1 ..), each through its faces
            if re.fullmatch(r"cam\d+", name) and view.face is not None:
                view_labels, view_instances = table.images(view.face)
                values[f"{name}.labels.png"] = view_labels
                if view_instances is not None:
                    values[f"{name}.instances.png"] = view_instances
        entry = {
            "labelled_fraction": round(float((labels > 0).mean()), 6),
            "classes": [int(c) for c in np.unique(labels) if c > 0],
        }
        return values, entry


# Colours of the ASPRS classes in the readers' overlays (the colours LiDAR viewers commonly give them), and a
# fixed palette for the rest.
COLOURS: dict[int, tuple[int, int, int]] = {
    1: (170, 170, 170),
    2: (150, 100, 50),
    3: (160, 220, 110),
    4: (60, 170, 60),
    5: (20, 100, 30),
    6: (230, 60, 50),
    7: (255, 0, 255),
    9: (40, 110, 230),
    10: (110, 60, 120),
    11: (80, 80, 80),
    13: (255, 230, 0),
    14: (255, 180, 0),
    15: (200, 140, 255),
    16: (255, 120, 200),
    17: (240, 150, 30),
    18: (255, 0, 128),
}


def class_colour(code: int) -> tuple[int, int, int]:
    """An overlay colour per class code: the ASPRS classes' own, others from a fixed golden-ratio hue walk."""
    if code in COLOURS:
        return COLOURS[code]
    import colorsys

    r, g, b = colorsys.hsv_to_rgb((code * 0.618034) % 1.0, 0.65, 0.95)
    return int(r * 255), int(g * 255), int(b * 255)
