"""A lean reader for the triangles of the OBJs photogrammetry tools write.

trimesh's OBJ loader peaks at about 8x the file's size (3 GB for a 5 M-triangle, 380 MB file);
this one reads the file in chunks and keeps only vertex positions and triangle indices. It takes
the common case (positions with optional colours, triangles with 1-based indices, any of the
``a``, ``a/b``, ``a//c``, ``a/b/c`` forms) and answers None for anything else (polygons, negative
indices, mixed forms), which then goes to trimesh.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

CHUNK = 32 << 20


def _lines(path: Path):
    """The file's lines, read CHUNK bytes at a time."""
    rest = b""
    with open(path, "rb") as f:
        while True:
            block = f.read(CHUNK)
            if not block:
                break
            block = rest + block
            cut = block.rfind(b"\n") + 1
            rest = block[cut:]
            yield block[:cut].splitlines()
    if rest:
        yield [rest]


def read_triangles(path: Path) -> tuple[np.ndarray, np.ndarray] | None:
    """(vertices float64 (V, 3), faces int64 (F, 3), 0-based), or None when the file needs trimesh."""
    v_parts: list[np.ndarray] = []
    f_parts: list[np.ndarray] = []
    v_width = f_fields = None
    for lines in _lines(path):
        vs = [ln[2:] for ln in lines if ln[:2] == b"v "]
        fs = [ln[2:] for ln in lines if ln[:2] == b"f "]
        if vs:
            width = len(vs[0].split())
            if v_width is None:
                v_width = width
            values = np.array(b" ".join(vs).split(), dtype=np.float64)
            if width < 3 or v_width != width or values.size != width * len(vs):
                return None
            v_parts.append(values.reshape(-1, width)[:, :3].copy())  # a copy frees the colour columns
        if fs:
            joined = b" ".join(fs)
            if b"-" in joined:
                return None  # relative (negative) indices
            first = fs[0].split()[0]
            fields = first.count(b"/") + 1
            if f_fields is None:
                f_fields = fields
            if fields != f_fields:
                return None
            values = np.array(joined.replace(b"//", b"/0/").replace(b"/", b" ").split(), dtype=np.int64)
            if values.size != 3 * fields * len(fs):
                return None  # polygons, or mixed vertex forms
            f_parts.append(values.reshape(-1, 3 * fields)[:, ::fields] - 1)  # a new array: texcoords freed
    if not v_parts or not f_parts:
        return None
    vertices, faces = np.concatenate(v_parts), np.concatenate(f_parts)
    if faces.min() < 0 or faces.max() >= len(vertices):
        return None  # e.g. vertex lines this reader skipped (indented ones): let trimesh judge
    used = np.zeros(len(vertices), dtype=bool)
    used[faces.ravel()] = True
    if not used.all():  # drop vertices no face uses (holes, stray points): they are not surface
        vertices, faces = vertices[used], (np.cumsum(used) - 1)[faces]
    return vertices, faces
