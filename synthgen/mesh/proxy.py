"""Simplified and cleaned copies of a mesh, made with pymeshlab.

A pose check casts a few thousand rays and only needs the surface to within centimetres, so it
may run on a quadric-decimated proxy with its borders kept (borders decide whether a view sees
past the mesh). The proxy is cached by the mesh's sha256: decimating millions of triangles once
per mesh, not once per job or worker. The full-resolution depth check after rendering stays
authoritative, so a proxy can cost a re-draw, never a bad frame.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pymeshlab

from synthgen.files import publish, temp_name
from synthgen.mesh.cache import cache_dir
from synthgen.mesh.load import Mesh

PROXY_FACES = 200_000
PROXY_VERSION = 1


def _meshset(vertices: np.ndarray, faces: np.ndarray) -> pymeshlab.MeshSet:
    ms = pymeshlab.MeshSet()
    ms.add_mesh(
        pymeshlab.Mesh(np.ascontiguousarray(vertices, dtype=np.float64), np.ascontiguousarray(faces, dtype=np.int32))
    )
    return ms


def _arrays(ms: pymeshlab.MeshSet) -> tuple[np.ndarray, np.ndarray]:
    m = ms.current_mesh()
    return m.vertex_matrix().astype(np.float64), m.face_matrix().astype(np.int64)


def decimate(vertices: np.ndarray, faces: np.ndarray, target_faces: int) -> tuple[np.ndarray, np.ndarray]:
    """Quadric edge collapse to about ``target_faces``, keeping borders (the edges of views) in place."""
    ms = _meshset(vertices, faces)
    ms.meshing_decimation_quadric_edge_collapse(
        targetfacenum=int(target_faces),
        preserveboundary=True,
        boundaryweight=2.0,
        preservenormal=True,
        planarquadric=True,
        autoclean=True,
    )
    return _arrays(ms)


def proxy(mesh: Mesh, target_faces: int = PROXY_FACES) -> Mesh:
    """The mesh itself when small, else its cached decimation (same frame, same offset)."""
    if len(mesh.faces) <= target_faces:
        return mesh
    d = cache_dir("proxy", mesh.sha256, mesh.up_axis, tuple(mesh.offset.tolist()), target_faces, PROXY_VERSION)
    path = d / "proxy.npz"
    if not path.exists():
        v, f = decimate(mesh.vertices, mesh.faces, target_faces)
        tmp = temp_name(path)
        with open(tmp, "wb") as fh:
            np.savez(fh, vertices=v, faces=f)
        publish(tmp, path)
    with np.load(path) as z:
        return dataclasses.replace(mesh, vertices=z["vertices"], faces=z["faces"])


@dataclasses.dataclass(frozen=True)
class Cleaning:
    vertices_removed: int
    faces_removed: int


def clean(mesh: Mesh) -> tuple[Mesh, Cleaning]:
    """Drop duplicate vertices and faces, zero-area faces and unreferenced vertices (geometry unchanged)."""
    ms = _meshset(mesh.vertices, mesh.faces)
    ms.meshing_remove_duplicate_vertices()
    ms.meshing_remove_duplicate_faces()
    ms.meshing_remove_null_faces()
    ms.meshing_remove_unreferenced_vertices()
    v, f = _arrays(ms)
    return (
        dataclasses.replace(mesh, vertices=v, faces=f),
        Cleaning(len(mesh.vertices) - len(v), len(mesh.faces) - len(f)),
    )
