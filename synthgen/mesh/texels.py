"""Texel footprints: how much surface one texel of a mesh's texture covers, per triangle, in metres.

A triangle's footprint is sqrt(world area / texel area), its texel area being its UV area times the
width x height in pixels of its material's (diffuse) image; only the image's header is read for its
size. Triangles without UVs or without a texture get NaN, as do those whose UVs are degenerate (zero
area: one texel stretched over the whole triangle). Read only when a job asks for it (``--texture-gsd``,
``--max-blur``): the default path never parses UVs.

OBJ + MTL is read here (``usemtl`` per face, ``map_Kd`` per material, negative indices, polygons fanned
from their first vertex as trimesh does); PLY and glTF through trimesh's texture visuals. The result is
matched to the host mesh's triangles (``synthgen.mesh.load.Mesh.faces``) by their vertex coordinates, so it
does not depend on the order the host's reader kept.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from synthgen.mesh import obj
from synthgen.mesh.objfast import _lines


@dataclass(frozen=True)
class Texels:
    """Per triangle of the host mesh: metres of surface per texel (NaN: none), and why some have none."""

    footprint_m: np.ndarray  # (F,) float64
    note: str  # "" when every triangle has a footprint

    @property
    def textured(self) -> bool:
        return bool(np.isfinite(self.footprint_m).any())


@dataclass
class _ObjFaces:
    """An OBJ's triangles as indices: positions, texcoords (-1: none), and the material of each."""

    positions: list[np.ndarray]
    texcoords: list[np.ndarray]
    v_idx: list[np.ndarray]
    t_idx: list[np.ndarray]
    mtl_idx: list[np.ndarray]
    materials: dict[str, int]
    nv: int = 0
    nt: int = 0


def _floats(lines: list[bytes], width: int) -> np.ndarray:
    """The first ``width`` numbers after each line's keyword, float64 (parsed in C where every line has
    as many numbers, e.g. ``v x y z`` or ``v x y z r g b`` throughout)."""
    if not lines:
        return np.zeros((0, width))
    start = len(lines[0].split(None, 1)[0]) + 1
    with warnings.catch_warnings():  # text it cannot parse to the end: the check below falls back
        warnings.simplefilter("ignore", DeprecationWarning)
        values = np.fromstring(b" ".join(ln[start:] for ln in lines), dtype=np.float64, sep=" ")
    each = len(lines[0].split()) - 1
    if each >= width and values.size == each * len(lines):
        return values.reshape(-1, each)[:, :width].copy()
    return np.array([ln.split()[1 : 1 + width] for ln in lines], dtype=np.float64).reshape(-1, width)


def _index(token: bytes, count: int) -> int:
    """One OBJ index (1-based, or negative: relative to the ``count`` read so far) as 0-based; -1: none."""
    if not token:
        return -1
    i = int(token)
    return count + i if i < 0 else i - 1


def _fan(acc: _ObjFaces, line: bytes, material: int, vs: list[int], ts: list[int], ms: list[int]) -> None:
    corners = [t.split(b"/") for t in line.split()[1:]]
    v = [_index(c[0], acc.nv) for c in corners]
    t = [_index(c[1], acc.nt) if len(c) > 1 else -1 for c in corners]
    for k in range(1, len(corners) - 1):
        vs += [v[0], v[k], v[k + 1]]
        ts += [t[0], t[k], t[k + 1]]
        ms.append(material)


def _material(acc: _ObjFaces, line: bytes) -> int:
    name = line[6:].strip().decode("utf-8", "replace")
    return acc.materials.setdefault(name, len(acc.materials))


def _chunk_in_order(acc: _ObjFaces, lines: list[bytes], material: int) -> int:
    """A chunk line by line (negative indices count from the line they are on)."""
    vs: list[int] = []
    ts: list[int] = []
    ms: list[int] = []
    pos: list[bytes] = []
    tex: list[bytes] = []
    for ln in lines:
        head = ln[:3]
        if head[:2] == b"v ":
            pos.append(ln)
            acc.nv += 1
        elif head == b"vt ":
            tex.append(ln)
            acc.nt += 1
        elif head[:2] == b"f ":
            _fan(acc, ln, material, vs, ts, ms)
        elif ln[:7] == b"usemtl ":
            material = _material(acc, ln)
    acc.positions.append(_floats(pos, 3))
    acc.texcoords.append(_floats(tex, 2))
    acc.v_idx.append(np.asarray(vs, dtype=np.int64).reshape(-1, 3))
    acc.t_idx.append(np.asarray(ts, dtype=np.int64).reshape(-1, 3))
    acc.mtl_idx.append(np.asarray(ms, dtype=np.int64))
    return material


def _runs(lines: list[bytes], acc: _ObjFaces, material: int) -> tuple[list[tuple[int, list[bytes]]], int]:
    """(material, face lines) of consecutive faces under one material, and the material in force after them."""
    runs: list[tuple[int, list[bytes]]] = []
    run: list[bytes] = []
    for ln in lines:
        if ln[:2] == b"f ":
            run.append(ln)
            continue
        if run:
            runs.append((material, run))
        run = []
        material = _material(acc, ln)
    if run:
        runs.append((material, run))
    return runs, material


def _chunk(acc: _ObjFaces, lines: list[bytes], material: int) -> int:
    """A chunk: vectorised where its faces are triangles of one index form, else line by line."""
    faces = [ln for ln in lines if ln[:2] == b"f " or ln[:7] == b"usemtl "]
    if b"-" in b"".join(ln for ln in faces if ln[:2] == b"f "):
        return _chunk_in_order(acc, lines, material)
    pos = [ln for ln in lines if ln[:2] == b"v "]
    tex = [ln for ln in lines if ln[:3] == b"vt "]
    acc.positions.append(_floats(pos, 3))
    acc.texcoords.append(_floats(tex, 2))
    acc.nv += len(pos)
    acc.nt += len(tex)
    runs, last = _runs(faces, acc, material)
    for material, run in runs:
        joined = b" ".join(ln[2:] for ln in run)
        fields = run[0].split()[1].count(b"/") + 1
        if joined.count(b"/") == 3 * (fields - 1) * len(run):  # with the count below: triangles of one form
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", DeprecationWarning)
                values = np.fromstring(joined.replace(b"//", b"/0/").replace(b"/", b" "), dtype=np.int64, sep=" ")
            if values.size == 3 * fields * len(run):
                corners = values.reshape(-1, 3, fields)
                acc.v_idx.append(corners[:, :, 0] - 1)
                acc.t_idx.append(corners[:, :, 1] - 1 if fields > 1 else np.full((len(run), 3), -1, np.int64))
                acc.mtl_idx.append(np.full(len(run), material, dtype=np.int64))
                continue
        vs: list[int] = []
        ts: list[int] = []
        ms: list[int] = []
        for ln in run:
            _fan(acc, ln, material, vs, ts, ms)
        acc.v_idx.append(np.asarray(vs, dtype=np.int64).reshape(-1, 3))
        acc.t_idx.append(np.asarray(ts, dtype=np.int64).reshape(-1, 3))
        acc.mtl_idx.append(np.asarray(ms, dtype=np.int64))
    return last


def _image_size(path: Path | None) -> tuple[int, int] | None:
    """(width, height) of an image from its header; None when there is none or it cannot be read."""
    if path is None:
        return None
    from PIL import Image

    try:
        with Image.open(path) as im:
            return int(im.size[0]), int(im.size[1])
    except (OSError, ValueError):
        return None


def footprints(tri_xyz: np.ndarray, tri_uv: np.ndarray, pixels: np.ndarray) -> np.ndarray:
    """sqrt(world area / (UV area x texture pixels)) per triangle: (F, 3, 3), (F, 3, 2), (F,) -> (F,)."""
    world = 0.5 * np.linalg.norm(np.cross(tri_xyz[:, 1] - tri_xyz[:, 0], tri_xyz[:, 2] - tri_xyz[:, 0]), axis=1)
    a, b = tri_uv[:, 1] - tri_uv[:, 0], tri_uv[:, 2] - tri_uv[:, 0]
    texel = 0.5 * np.abs(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]) * pixels
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.sqrt(world / texel)
    out[~(texel > 0) | ~np.isfinite(out)] = np.nan
    return out


@dataclass(frozen=True)
class ObjIndices:
    """An OBJ's positions and texcoords, and per triangle (fanned from each polygon's first corner, in file order)
    its position and texcoord indices (-1: none) and material; ``materials``: names, in their order of first use."""

    positions: np.ndarray  # (V, 3) float64, the file's coordinates
    texcoords: np.ndarray  # (T, 2) float64
    v_idx: np.ndarray  # (F, 3) int64
    t_idx: np.ndarray  # (F, 3) int64
    material: np.ndarray  # (F,) int64
    materials: tuple[str, ...]


def obj_indices(path: Path) -> ObjIndices:
    """Read an OBJ's triangles as indices (faces before any ``usemtl``: the unnamed material ``""``)."""
    acc = _ObjFaces([], [], [], [], [], {})
    material = _material(acc, b"usemtl ")
    for lines in _lines(path):
        material = _chunk(acc, lines, material)
    return ObjIndices(
        np.concatenate(acc.positions) if acc.positions else np.zeros((0, 3)),
        np.concatenate(acc.texcoords) if acc.texcoords else np.zeros((0, 2)),
        np.concatenate(acc.v_idx) if acc.v_idx else np.zeros((0, 3), np.int64),
        np.concatenate(acc.t_idx) if acc.t_idx else np.zeros((0, 3), np.int64),
        np.concatenate(acc.mtl_idx) if acc.mtl_idx else np.zeros(0, np.int64),
        tuple(name for name, _ in sorted(acc.materials.items(), key=lambda kv: kv[1])),
    )


def obj_texels(path: Path) -> tuple[np.ndarray, np.ndarray, str]:
    """An OBJ's triangles (F, 3, 3) in the file's coordinates, their texel footprints (F,), and a note."""
    read = obj_indices(path)
    positions, texcoords, v_idx, t_idx, mtl = read.positions, read.texcoords, read.v_idx, read.t_idx, read.material
    ok = (v_idx >= 0).all(axis=1) & (v_idx < len(positions)).all(axis=1)
    v_idx = np.where(ok[:, None], v_idx, 0)
    tri_xyz = positions[v_idx] if len(positions) else np.zeros((len(v_idx), 3, 3))
    tri_xyz[~ok] = np.nan
    has_uv = (t_idx >= 0).all(axis=1) & (t_idx < len(texcoords)).all(axis=1)
    tri_uv = np.full((len(t_idx), 3, 2), np.nan)
    if len(texcoords):
        tri_uv[has_uv] = texcoords[t_idx[has_uv]]
    sizes = {t.material: _image_size(t.path) for t in obj.scan_obj(path).textures if t.key.lower() == "map_kd"}
    pixels = np.full(len(read.materials), np.nan)
    for k, name in enumerate(read.materials):
        size = sizes.get(name)
        if size is not None:
            pixels[k] = size[0] * size[1]
    notes = []
    if not has_uv.any():
        notes.append("no UVs (vt indices) on its faces")
    if not np.isfinite(pixels).any():
        notes.append("no map_Kd image of a readable size in its materials")
    return tri_xyz, footprints(tri_xyz, tri_uv, pixels[mtl]), "; ".join(notes)


def _visual_pixels(geom: Any) -> float:
    """Width x height of a trimesh geometry's texture image (NaN: none)."""
    mat = getattr(getattr(geom, "visual", None), "material", None)
    image = getattr(mat, "image", None) or getattr(mat, "baseColorTexture", None)
    size = getattr(image, "size", None)
    return float(size[0] * size[1]) if size is not None else float("nan")


def trimesh_texels(path: Path) -> tuple[np.ndarray, np.ndarray, str]:
    """A PLY's or glTF's triangles, their footprints and a note, through trimesh's texture visuals."""
    import trimesh

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        loaded = trimesh.load(str(path), process=False)
    geoms = loaded.dump(concatenate=False) if isinstance(loaded, trimesh.Scene) else [loaded]
    xyz, fps = [], []
    for g in geoms:
        faces = np.asarray(getattr(g, "faces", np.zeros((0, 3))), dtype=np.int64).reshape(-1, 3)
        vertices = np.asarray(getattr(g, "vertices", np.zeros((0, 3))), dtype=np.float64).reshape(-1, 3)
        if not len(faces):
            continue
        tri = vertices[faces]
        uv = getattr(getattr(g, "visual", None), "uv", None)
        if uv is None or len(uv) != len(vertices):
            fp = np.full(len(faces), np.nan)
        else:
            fp = footprints(tri, np.asarray(uv, dtype=np.float64)[faces], np.full(len(faces), _visual_pixels(g)))
        xyz.append(tri)
        fps.append(fp)
    tri_xyz = np.concatenate(xyz) if xyz else np.zeros((0, 3, 3))
    fp_all = np.concatenate(fps) if fps else np.zeros(0)
    return tri_xyz, fp_all, "" if np.isfinite(fp_all).any() else "no UVs with a texture image (trimesh found none)"


def match(tri_file: np.ndarray, fp: np.ndarray, mesh_tri_file: np.ndarray) -> np.ndarray:
    """The footprints of ``tri_file`` (F', 3, 3) carried to ``mesh_tri_file`` (F, 3, 3), the same
    triangles perhaps in another order: by position when the orders agree, else by their coordinates."""
    scale = 1.0 + float(np.nanmax(np.abs(mesh_tri_file))) if mesh_tri_file.size else 1.0
    tol = 1e-6 * scale
    if tri_file.shape == mesh_tri_file.shape and np.all(np.abs(tri_file - mesh_tri_file) <= tol):
        return fp
    step = 1e-5 * scale

    def keys(t: np.ndarray) -> np.ndarray:
        q = np.round(np.nan_to_num(t, nan=np.inf, posinf=0.0) / step).astype(np.int64)  # (N, 3, 3)
        order = np.lexsort((q[:, :, 2], q[:, :, 1], q[:, :, 0]), axis=-1)  # each triangle's corners sorted
        return np.take_along_axis(q, order[:, :, None], axis=1).reshape(len(t), 9)

    both = np.concatenate([keys(tri_file), keys(mesh_tri_file)])
    _, inverse = np.unique(both, axis=0, return_inverse=True)
    inverse = inverse.ravel()
    table = np.full(int(inverse.max()) + 1 if len(inverse) else 0, np.nan)
    table[inverse[: len(tri_file)]] = fp
    return table[inverse[len(tri_file) :]]
