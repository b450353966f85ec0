"""First-hit ray queries against a triangle mesh on the host (Embree through trimesh when installed).

Knows triangles only, not poses or cameras: the pose checks, the footprint of ``inspect`` and the
preview's terrain map all ask it the same two questions.
"""

from __future__ import annotations

import functools

import numpy as np
import trimesh


def _intersector(tm: trimesh.Trimesh):
    try:
        from trimesh.ray import ray_pyembree

        return ray_pyembree.RayMeshIntersector(tm)
    except ImportError:  # no Embree: trimesh's pure-numpy caster, slower but exact
        from trimesh.ray import ray_triangle

        return ray_triangle.RayMeshIntersector(tm)


class RayCaster:
    """Ray queries against ``vertices`` (V, 3) and ``faces`` (F, 3), in whatever frame they are given."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray) -> None:
        tm = trimesh.Trimesh(vertices, faces, process=False)
        self._rays = _intersector(tm)
        self._mesh = tm
        self._top = float(np.max(vertices[:, 2]))
        self.bounds = np.stack([np.min(vertices, axis=0), np.max(vertices, axis=0)])  # [[x, y, z] min, max]

    def hits(self, origins: np.ndarray, directions: np.ndarray) -> np.ndarray:
        """Boolean per ray: does it hit the mesh at all."""
        return self._rays.intersects_any(origins, directions)

    def first_hits(self, origins: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(hit points, index of the ray each belongs to) of the rays that hit, nearest hit only."""
        locations, ray_idx, _ = self._rays.intersects_location(origins, directions, multiple_hits=False)
        return locations, ray_idx

    @functools.cached_property
    def _planes(self) -> tuple[np.ndarray, np.ndarray]:
        """(unit normal, first vertex) of every triangle, float64: made on the first query that needs them
        (a sensor that casts its own rays), so the pose checks of a job without one never hold them."""
        tm = self._mesh
        return np.asarray(tm.face_normals, dtype=np.float64), np.asarray(tm.triangles[:, 0, :], dtype=np.float64)

    def first_faces(self, origins: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(index of each ray that hits, in increasing order; index of the triangle it hits first)."""
        run = getattr(getattr(self._rays, "_scene", None), "run", None)  # trimesh's Embree scene: one query only
        if run is not None:
            tri = np.asarray(run(origins, np.asarray(directions)), dtype=np.int64)
            ray = np.flatnonzero(tri >= 0)
            return ray, tri[ray]
        tri, ray = self._rays.intersects_id(origins, directions, multiple_hits=False)  # no Embree: the public query
        order = np.argsort(ray)
        return ray[order], tri[order]

    def first_hits_along(
        self, origins: np.ndarray, directions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(index of each ray that hits, its distance to the nearest hit in units of its direction's length,
        n . d with n the hit triangle's unit normal): Embree picks the triangle, the distance is the float64
        intersection with that triangle's plane (no float32 rounding of the hit point), and |n . d| / |d| is
        the cosine of the incidence angle."""
        ray, _, distance, n_dot_d = self.first_faces_along(origins, directions)
        return ray, distance, n_dot_d

    def first_faces_along(
        self, origins: np.ndarray, directions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``first_hits_along`` with the index of the triangle each ray hits: (ray, triangle, distance, n . d)."""
        ray, tri = self.first_faces(origins, directions)
        normals, v0 = self._planes
        n, d = normals[tri], directions[ray]
        n_dot_d = np.einsum("ij,ij->i", n, d)
        with np.errstate(divide="ignore", invalid="ignore"):
            distance = np.einsum("ij,ij->i", n, v0[tri] - origins[ray]) / n_dot_d
        return ray, tri, distance, n_dot_d

    def surface_height(self, xy: np.ndarray) -> np.ndarray:
        """Height of the uppermost surface straight below each (x, y); NaN where there is none."""
        origins = np.column_stack([xy, np.full(len(xy), self._top + 1.0)])
        directions = np.tile([0.0, 0.0, -1.0], (len(xy), 1))
        locations, ray_idx = self.first_hits(origins, directions)
        z = np.full(len(xy), np.nan)
        z[ray_idx] = locations[:, 2]
        return z
