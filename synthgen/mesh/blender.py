"""Formats only Blender reads (FBX, .blend): Blender exports their triangles once for the host.

The host needs the triangles for ray casts but has no FBX or .blend reader; the worker imports
the file exactly as it does for rendering and writes the evaluated triangles (Blender's world,
Z-up) as two .npy files, cached by the file's sha256. Host and render then see the same import.
"""

from __future__ import annotations

import json
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from synthgen.blender.process import WorkerProcess
from synthgen.errors import SynthgenError
from synthgen.mesh.cache import cache_dir

COPY_VERSION = 1


def blender_triangles(path: Path, sha256: str) -> tuple[np.ndarray, np.ndarray]:
    """(vertices float64 in Blender's Z-up world, faces int64) of every mesh object in the file."""
    d = cache_dir("blender-triangles", sha256, COPY_VERSION)
    vfile, ffile = d / "vertices.npy", d / "faces.npy"
    if not (vfile.exists() and ffile.exists()):
        with tempfile.TemporaryDirectory(dir=d) as tmp:
            try:
                with WorkerProcess(d / "blender.log") as worker:
                    answer = worker.call({"op": "export_triangles", "mesh": str(path.resolve()), "out": tmp})
            except SynthgenError as exc:
                raise SynthgenError(f"Blender cannot read {path}: {exc}") from None
            os.replace(answer["vertices"], vfile)
            os.replace(answer["faces"], ffile)
    return np.load(vfile).astype(np.float64), np.load(ffile).astype(np.int64)


POLYGONS_VERSION = 1


@dataclass(frozen=True)
class Polygons:
    """What Blender makes of a mesh file, polygon by polygon, in the order the render's face AOV numbers them
    (``synthgen.render.session.FACE_AOV``: polygon p's id is p + 1)."""

    triangles: np.ndarray  # (T, 3, 3) float64: each of Blender's triangles in the local frame
    polygon: np.ndarray  # (T,) int64: the polygon each triangle is of
    material: np.ndarray  # (P,) int64: each polygon's material, an index into ``materials``; -1: none
    materials: tuple[str, ...]  # the materials' names, as imported

    @property
    def count(self) -> int:
        return len(self.material)


def blender_polygons(path: Path, sha256: str, local_from_file: np.ndarray) -> Polygons:
    """Blender's polygons of the file it imports for rendering (``Mesh.blender_source``), cached by the file's
    sha256 and the import's matrix."""
    d = cache_dir("blender-polygons", sha256, np.asarray(local_from_file).round(12).tolist(), POLYGONS_VERSION)
    names = ("vertices", "faces", "polygon", "material")
    listing = d / "materials.json"
    if not (listing.exists() and all((d / f"{n}.npy").exists() for n in names)):
        with tempfile.TemporaryDirectory(dir=d) as tmp:
            request = {
                "op": "export_polygons",
                "mesh": str(path.resolve()),
                "local_from_file": np.asarray(local_from_file).tolist(),
                "out": tmp,
            }
            try:
                with WorkerProcess(d / "blender.log") as worker:
                    answer = worker.call(request)
            except SynthgenError as exc:
                raise SynthgenError(f"Blender cannot read {path}: {exc}") from None
            for n in names:
                os.replace(answer[n], d / f"{n}.npy")
            Path(tmp, "materials.json").write_text(json.dumps(answer["materials"]))
            os.replace(Path(tmp, "materials.json"), listing)
    vertices = np.load(d / "vertices.npy").astype(np.float64)
    faces = np.load(d / "faces.npy").astype(np.int64)
    return Polygons(
        vertices[faces],
        np.load(d / "polygon.npy").astype(np.int64).ravel(),
        np.load(d / "material.npy").astype(np.int64).ravel(),
        tuple(json.loads(listing.read_text())),
    )


def polygon_ids(triangles: np.ndarray, polygons: Polygons) -> np.ndarray:
    """Each of ``triangles`` (F, 3, 3), the local frame, as a polygon of Blender's import: its id (F,) int64, 1-based
    as the face AOV numbers them, 0 where none is found.

    A triangle Blender made alike (a triangle face, or an n-gon split the same way) has Blender's triangle at its
    centroid (within float32's rounding of the vertices); one split otherwise lies inside one of Blender's triangles
    of the same polygon, so its centroid is looked for in the triangles whose centroids are nearest."""
    from scipy.spatial import cKDTree

    ids = np.zeros(len(triangles), dtype=np.int64)
    if len(triangles) == 0 or len(polygons.polygon) == 0:
        return ids
    ours = triangles.mean(axis=1)
    theirs = polygons.triangles.mean(axis=1)
    tree = cKDTree(theirs)
    scale = 1.0 + float(np.abs(triangles).max())
    tolerance = 1e-6 * scale + 1e-5
    dist, nearest = tree.query(ours)
    same = dist <= tolerance
    ids[same] = polygons.polygon[nearest[same]] + 1
    rest = np.flatnonzero(~same)
    if len(rest):
        k = min(8, len(theirs))
        _, near = tree.query(ours[rest], k=k)
        near = near.reshape(len(rest), k)
        p = ours[rest][:, None, :]
        a, b, c = (polygons.triangles[near][:, :, j, :] for j in range(3))
        e1, e2, rel = b - a, c - a, p - a
        n = np.cross(e1, e2)
        nn = np.einsum("ijk,ijk->ij", n, n)
        with np.errstate(divide="ignore", invalid="ignore"):
            u = np.einsum("ijk,ijk->ij", np.cross(rel, e2), n) / nn
            v = np.einsum("ijk,ijk->ij", np.cross(e1, rel), n) / nn
            off_plane = np.abs(np.einsum("ijk,ijk->ij", rel, n)) / np.sqrt(nn)
        inside = (
            (u >= -1e-6) & (v >= -1e-6) & (u + v <= 1 + 1e-6) & (off_plane <= tolerance + 0.05 * np.sqrt(np.sqrt(nn)))
        )
        inside &= np.isfinite(u) & np.isfinite(v)
        first = np.argmax(inside, axis=1)  # the nearest centroid whose triangle holds it
        found = inside[np.arange(len(rest)), first]
        ids[rest[found]] = polygons.polygon[near[np.arange(len(rest)), first][found]] + 1
    return ids
