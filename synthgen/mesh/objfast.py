"""A lean reader for the triangles of the OBJs photogrammetry tools write.

trimesh's OBJ loader peaks at about 8x the file's size (3 GB for a 5 M-triangle, 380 MB file);
this one reads the file in chunks and keeps only vertex positions and triangle indices. It takes
the common case (positions with optional colours, triangles with 1-based indices, any of the
``a``, ``a/b``, ``a//c``, ``a/b/c`` forms) a chunk at a time, and negative (relative) indices line by
line (``_read_in_order``). It answers None for anything else (polygons without relative indices, mixed
forms, indented lines, no faces), which then goes to trimesh.

Relative indices are read here because trimesh (5.2) counts them back from the file's last vertex,
where the OBJ specification counts them back from the line they are on ("-1 references the last vertex
defined"): a file that defines vertices between faces then comes out of trimesh with the wrong triangles.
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
                return _read_in_order(path)  # relative (negative) indices
            first = fs[0].split()[0]
            fields = first.count(b"/") + 1
            if f_fields is None:
                f_fields = fields
            if fields != f_fields:
                return None  # mixed vertex forms
            values = np.array(joined.replace(b"//", b"/0/").replace(b"/", b" ").split(), dtype=np.int64)
            if values.size != 3 * fields * len(fs):
                return None  # polygons, or mixed vertex forms
            f_parts.append(values.reshape(-1, 3 * fields)[:, ::fields] - 1)  # a new array: texcoords freed
    if not v_parts or not f_parts:
        return None
    return _surface(np.concatenate(v_parts), np.concatenate(f_parts))


def _surface(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """The triangles' vertices and faces, without the vertices no face uses; None if an index is out of
    range (e.g. vertex lines a reader here skipped, indented ones: let trimesh judge)."""
    if not len(faces) or faces.min() < 0 or faces.max() >= len(vertices):
        return None
    used = np.zeros(len(vertices), dtype=bool)
    used[faces.ravel()] = True
    if not used.all():  # drop vertices no face uses (holes, stray points): they are not surface
        vertices, faces = vertices[used], (np.cumsum(used) - 1)[faces]
    return vertices, faces


def _read_in_order(path: Path) -> tuple[np.ndarray, np.ndarray] | None:
    """Every ``v`` and ``f`` line in order: an index i > 0 is vertex i (1-based), i < 0 the |i|-th
    vertex back from the line it is on; polygons split as trimesh splits them (a quad a b c d into
    a b c and c d a, larger ones fanned from their first corner). Slower than the chunked path (pure
    Python per face), for the files that need it."""
    coords: list[bytes] = []
    faces: list[tuple[int, int, int]] = []
    count = 0
    for lines in _lines(path):
        for line in lines:
            head = line[:2]
            if head == b"v ":
                fields = line[2:].split()
                if len(fields) < 3:
                    return None
                coords.extend(fields[:3])
                count += 1
            elif head == b"f ":
                try:
                    corners = [int(token.split(b"/", 1)[0]) for token in line[2:].split()]
                except ValueError:
                    return None
                if len(corners) < 3 or 0 in corners:
                    return None
                idx = [i - 1 if i > 0 else count + i for i in corners]
                if len(idx) == 4:
                    faces += [(idx[0], idx[1], idx[2]), (idx[2], idx[3], idx[0])]
                else:
                    faces.extend((idx[0], idx[k], idx[k + 1]) for k in range(1, len(idx) - 1))
    if not count or not faces:
        return None
    try:
        vertices = np.array(coords, dtype=np.float64).reshape(-1, 3)
    except ValueError:
        return None
    return _surface(vertices, np.array(faces, dtype=np.int64))
