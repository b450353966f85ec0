"""Loading a site mesh on the host side (for ray casts) and describing how Blender must import it.

The host and Blender read the same file; both express it in one world frame, the mesh's own
coordinates turned Z-up, through the same 4x4 ``world_from_file`` matrix.
"""

from __future__ import annotations

import hashlib
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh

from synthgen.errors import SynthgenError

SUPPORTED_SUFFIXES = (".obj", ".ply")

# File axes -> Z-up world axes.
WORLD_FROM_FILE = {
    "z": np.eye(4),
    "y": np.array([[1.0, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1]]),  # (x, y, z) -> (x, -z, y)
}


@dataclass(frozen=True)
class Mesh:
    """Triangles in the local Z-up frame, float64, plus where they came from and how Blender gets them.

    local = world - offset: the world is the mesh's own coordinates turned Z-up (UTM stays UTM);
    the local frame keeps georeferenced numbers small enough for float32 (Blender, Embree).
    """

    path: Path
    sha256: str
    up_axis: str
    vertices: np.ndarray  # (V, 3) float64, local frame
    faces: np.ndarray  # (F, 3) int64
    offset: np.ndarray = field(default_factory=lambda: np.zeros(3))  # world = local + offset
    render_path: Path | None = None  # the file Blender imports (default: ``path``)
    blender_matrix: np.ndarray | None = None  # maps what Blender imports to the local frame

    @property
    def world_from_file(self) -> np.ndarray:
        return WORLD_FROM_FILE[self.up_axis]

    @property
    def blender_source(self) -> tuple[Path, np.ndarray]:
        """(file for Blender to import, 4x4 matrix taking its coordinates to the local frame)."""
        matrix = self.blender_matrix if self.blender_matrix is not None else self.world_from_file
        return (self.render_path or self.path), matrix

    @property
    def bounds(self) -> np.ndarray:
        """[[xmin, ymin, zmin], [xmax, ymax, zmax]] in the world frame."""
        return np.stack([self.vertices.min(axis=0), self.vertices.max(axis=0)])

    def as_trimesh(self) -> trimesh.Trimesh:
        return trimesh.Trimesh(self.vertices, self.faces, process=False)


def file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def load_mesh(path: str | Path, up_axis: str = "z") -> Mesh:
    """Read and check a mesh file: it must exist, parse, and hold finite triangles."""
    path = Path(path)
    if not path.exists():
        raise SynthgenError(f"mesh file {path} does not exist")
    if not path.is_file():
        raise SynthgenError(f"mesh path {path} is not a file")
    if path.suffix.lower() not in SUPPORTED_SUFFIXES:
        raise SynthgenError(
            f"mesh file {path}: unsupported format {path.suffix or '(none)'!r} (supported: {', '.join(SUPPORTED_SUFFIXES)})"
        )
    if path.stat().st_size == 0:
        raise SynthgenError(f"mesh file {path} is empty")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            loaded = trimesh.load(str(path), force="mesh", process=False, skip_materials=True)
    except Exception as exc:  # trimesh raises many types for garbage input
        raise SynthgenError(f"cannot read mesh file {path}: {type(exc).__name__}: {exc}".splitlines()[0]) from None
    faces = np.asarray(getattr(loaded, "faces", np.zeros((0, 3))), dtype=np.int64)
    vertices = np.asarray(getattr(loaded, "vertices", np.zeros((0, 3))), dtype=np.float64)
    if len(faces) == 0:
        raise SynthgenError(f"mesh file {path} has no faces (is it a point cloud or not a mesh at all?)")
    if not np.isfinite(vertices).all():
        raise SynthgenError(f"mesh file {path} has non-finite (NaN or infinite) vertex coordinates")
    M = WORLD_FROM_FILE[up_axis]
    world = vertices @ M[:3, :3].T + M[:3, 3]
    return Mesh(path=path, sha256=file_sha256(path), up_axis=up_axis, vertices=world, faces=faces)
