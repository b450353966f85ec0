"""Loading a site mesh on the host side (for ray casts) and describing how Blender must import it.

The host and Blender see the same triangles in one local frame: the mesh's own coordinates
turned Z-up, minus a float64 ``offset`` that is non-zero for georeferenced (e.g. UTM) meshes.
When Blender cannot import the original file as it is (large coordinates, a missing MTL or
texture, Windows paths), it imports a fixed copy from the cache instead (``render_path``).
"""

from __future__ import annotations

import functools
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import trimesh

from synthgen.errors import SynthgenError
from synthgen.files import file_sha256
from synthgen.mesh import gltf, obj, objfast, ply, texels, warn_all
from synthgen.mesh.blender import blender_triangles
from synthgen.mesh.georef import choose_offset, find_sidecars

# Suffix -> how it is read: trimesh on the host (obj, ply, gltf) or Blender's own importer (blender).
FORMATS = {".obj": "obj", ".ply": "ply", ".glb": "gltf", ".gltf": "gltf", ".fbx": "blender", ".blend": "blender"}
SUPPORTED_SUFFIXES = tuple(FORMATS)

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
    georef: list[dict[str, Any]] = field(default_factory=list)  # CRS/offset sidecars found next to the file

    @property
    def world_from_file(self) -> np.ndarray:
        return WORLD_FROM_FILE[self.up_axis]

    @property
    def blender_source(self) -> tuple[Path, np.ndarray]:
        """(file for Blender to import, 4x4 matrix taking its coordinates to the local frame)."""
        matrix = self.blender_matrix if self.blender_matrix is not None else self.world_from_file
        return (self.render_path or self.path), matrix

    @functools.cached_property
    def texels(self) -> texels.Texels:
        """Metres of surface per texel of each triangle of ``faces`` (NaN: no UVs or texture), read from the
        file on first use only (``--texture-gsd``, ``--max-blur``): OBJ + MTL here, PLY and glTF by trimesh."""
        kind = FORMATS[self.path.suffix.lower()]
        if kind == "blender":
            return texels.Texels(np.full(len(self.faces), np.nan), f"{self.path.suffix} meshes: UVs not read")
        try:
            tri_file, fp, note = texels.obj_texels(self.path) if kind == "obj" else texels.trimesh_texels(self.path)
        except (ValueError, IndexError, OSError) as exc:  # UVs the host's triangles did not need, malformed
            why = f"UVs not readable ({type(exc).__name__}: {exc})".splitlines()[0]
            return texels.Texels(np.full(len(self.faces), np.nan), why)
        R = self.world_from_file[:3, :3]
        mesh_tri_file = (self.vertices + self.offset)[self.faces] @ R  # back to the file's axes (R orthonormal)
        matched = texels.match(tri_file, fp, mesh_tri_file)
        if np.isfinite(fp).any() and np.isnan(matched).sum() > np.isnan(fp).sum():
            note = note or f"{int(np.isnan(matched).sum())} of {len(matched)} triangles without a texel footprint"
        return texels.Texels(matched, note)

    @property
    def bounds(self) -> np.ndarray:
        """[[xmin, ymin, zmin], [xmax, ymax, zmax]] in the local frame (add ``offset`` for the world)."""
        return np.stack([self.vertices.min(axis=0), self.vertices.max(axis=0)])


def _check_file(path: Path) -> str:
    if not path.exists():
        raise SynthgenError(f"mesh file {path} does not exist")
    if not path.is_file():
        raise SynthgenError(f"mesh path {path} is not a file")
    suffix = path.suffix.lower()
    if suffix not in FORMATS:
        raise SynthgenError(
            f"mesh file {path}: unsupported format {path.suffix or '(none)'!r} "
            f"(supported: {', '.join(SUPPORTED_SUFFIXES)})"
        )
    if path.stat().st_size == 0:
        raise SynthgenError(f"mesh file {path} is empty")
    return FORMATS[suffix]


def _trimesh_triangles(path: Path) -> tuple[np.ndarray, np.ndarray]:
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            loaded = trimesh.load(str(path), force="mesh", process=False, skip_materials=True)
    except Exception as exc:  # trimesh raises many types for garbage input
        raise SynthgenError(f"cannot read mesh file {path}: {type(exc).__name__}: {exc}".splitlines()[0]) from None
    faces = np.asarray(getattr(loaded, "faces", np.zeros((0, 3))), dtype=np.int64).reshape(-1, 3)
    vertices = np.asarray(getattr(loaded, "vertices", np.zeros((0, 3))), dtype=np.float64).reshape(-1, 3)
    return vertices, faces


def _check_triangles(path: Path, vertices: np.ndarray, faces: np.ndarray) -> None:
    if len(faces) == 0:
        raise SynthgenError(f"mesh file {path} has no faces (is it a point cloud or not a mesh at all?)")
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise SynthgenError(f"mesh file {path} has faces referring to vertices it does not have")
    bad = int((~np.isfinite(vertices)).any(axis=1).sum())
    if bad:
        raise SynthgenError(f"mesh file {path} has {bad} vertices with non-finite (NaN or infinite) coordinates")


def load_mesh(path: str | Path, up_axis: str = "z") -> Mesh:
    """Read and check a mesh file, recentre it when its coordinates are large, and say what Blender imports.

    ``up_axis`` applies to OBJ and PLY; glTF is Y-up by its spec, FBX and .blend are turned Z-up
    by Blender's importers. Problems Blender would hide (a missing MTL or texture) are warned
    about on stderr, one line each.
    """
    path = Path(path)
    kind = _check_file(path)
    sha = file_sha256(path)
    if kind == "blender":
        vertices, faces = blender_triangles(path, sha)
        up_axis = "z"
    else:
        if kind == "ply":
            header = ply.read_header(path)
            missing = [n for n, p in ply.resolve_textures(path, header).items() if p is None]
            warn_all(f"{path.name}: texture {n!r} not found; shown neutral grey" for n in missing)
        elif kind == "gltf":
            gltf.check_has_meshes(path, gltf.read_document(path)[0])
            up_axis = "y"
        else:
            materials = obj.scan_obj(path)
            warn_all(materials.warnings())
        lean = objfast.read_triangles(path) if kind == "obj" else None
        vertices, faces = lean if lean is not None else _trimesh_triangles(path)
    _check_triangles(path, vertices, faces)
    M = WORLD_FROM_FILE[up_axis]
    world = vertices @ M[:3, :3].T
    offset = choose_offset(np.stack([world.min(axis=0), world.max(axis=0)]))
    offset_file = M[:3, :3].T @ offset
    render_path, blender_matrix = None, None
    if kind == "obj" and (offset.any() or materials.needs_fixing):
        render_path = obj.render_copy(path, sha, materials, offset_file)
    elif kind == "ply" and offset.any():
        render_path = ply.render_copy(path, sha, header, offset_file)
    elif kind == "gltf":
        render_path = gltf.render_copy(path, sha, offset) if offset.any() else None
        blender_matrix = np.eye(4)  # Blender's glTF importer turns Y-up into Z-up itself
    elif kind == "blender":
        blender_matrix = np.eye(4)
        blender_matrix[:3, 3] = -offset
        spacing = float(np.spacing(np.float32(np.abs(world).max())))
        if spacing > 1e-4:
            warn_all(
                [
                    f"{path.name}: Blender imports {path.suffix} files in float32; at these coordinates that "
                    f"rounds vertices to {spacing * 1000:.1f} mm (export OBJ, PLY or glTF for exact depth)"
                ]
            )
    return Mesh(
        path=path,
        sha256=sha,
        up_axis=up_axis,
        vertices=world - offset,
        faces=faces,
        offset=offset,
        render_path=render_path,
        blender_matrix=blender_matrix,
        georef=find_sidecars(path),
    )
