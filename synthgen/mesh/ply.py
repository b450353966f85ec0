"""PLY: header checks (truncation, texture comments) and a recentred copy for Blender.

The copy keeps every property (vertex colours, UVs, normals) and the file's own encoding; only
x, y, z change (float64 arithmetic, written back in the file's own type) and ``TextureFile``
comments become absolute, since the copy lives in the cache and not next to the texture.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from synthgen.errors import SynthgenError
from synthgen.files import publish, temp_name
from synthgen.mesh.cache import cache_dir

COPY_VERSION = 1
_TYPES = {
    "char": "i1",
    "int8": "i1",
    "uchar": "u1",
    "uint8": "u1",
    "short": "i2",
    "int16": "i2",
    "ushort": "u2",
    "uint16": "u2",
    "int": "i4",
    "int32": "i4",
    "uint": "u4",
    "uint32": "u4",
    "float": "f4",
    "float32": "f4",
    "double": "f8",
    "float64": "f8",
}
COLOUR_NAMES = {"red", "green", "blue", "r", "g", "b", "diffuse_red", "diffuse_green", "diffuse_blue"}
UV_NAMES = {"s", "t", "u", "v", "texture_u", "texture_v", "texture_s", "texture_t"}


@dataclass(frozen=True)
class PlyProperty:
    name: str
    dtype: str  # numpy type code of the value (or of the list items)
    count_dtype: str | None = None  # set for list properties


@dataclass(frozen=True)
class PlyElement:
    name: str
    count: int
    properties: tuple[PlyProperty, ...]

    def row_bytes(self) -> int | None:
        """Bytes per row in a binary file; None when a list property makes rows vary."""
        if any(p.count_dtype for p in self.properties):
            return None
        return sum(np.dtype(p.dtype).itemsize for p in self.properties)


@dataclass(frozen=True)
class PlyHeader:
    encoding: str  # ascii, binary_little_endian, binary_big_endian
    elements: tuple[PlyElement, ...]
    comments: tuple[str, ...]
    size: int  # header bytes, end_header line included
    lines: tuple[str, ...]

    def element(self, name: str) -> PlyElement | None:
        return next((e for e in self.elements if e.name == name), None)

    @property
    def texture_files(self) -> list[str]:
        return [
            c.split(None, 1)[1].strip()
            for c in self.comments
            if c.lower().startswith("texturefile") and len(c.split(None, 1)) > 1
        ]

    @property
    def has_colours(self) -> bool:
        v = self.element("vertex")
        return v is not None and any(p.name in COLOUR_NAMES for p in v.properties)

    @property
    def has_uvs(self) -> bool:
        v, f = self.element("vertex"), self.element("face")
        return (v is not None and any(p.name in UV_NAMES for p in v.properties)) or (
            f is not None and any(p.name == "texcoord" for p in f.properties)
        )

    def min_data_bytes(self) -> int:
        """The smallest body a binary file with this header can have (faces as triangles)."""
        total = 0
        for e in self.elements:
            row = 0
            for p in e.properties:
                item = np.dtype(p.dtype).itemsize
                row += (
                    item
                    if p.count_dtype is None
                    else np.dtype(p.count_dtype).itemsize
                    + (3 * item if p.name in ("vertex_indices", "vertex_index") else 0)
                )
            total += row * e.count
        return total


def read_header(path: Path) -> PlyHeader:
    """Parse the header; SynthgenError with what is wrong for anything that is not a PLY mesh."""
    with open(path, "rb") as f:
        head = f.read(1 << 16)
    end = head.find(b"end_header")
    if not head.startswith(b"ply") or end < 0:
        raise SynthgenError(f"mesh file {path} is not a PLY file (no 'ply' ... 'end_header' header)")
    size = head.index(b"\n", end) + 1 if b"\n" in head[end:] else len(head)
    lines = tuple(head[:size].decode("ascii", "replace").splitlines())
    encoding, elements, comments = "", [], []
    for ln in lines[1:]:
        t = ln.split()
        if not t:
            continue
        if t[0] == "format" and len(t) >= 2:
            encoding = t[1]
        elif t[0] in ("comment", "obj_info"):
            comments.append(ln.split(None, 1)[1] if len(t) > 1 else "")
        elif t[0] == "element" and len(t) == 3:
            elements.append(PlyElement(t[1], int(t[2]), ()))
        elif t[0] == "property" and elements:
            if t[1] == "list" and len(t) == 5:
                prop = PlyProperty(t[4], _TYPES.get(t[3], "f4"), _TYPES.get(t[2], "u1"))
            elif len(t) == 3:
                prop = PlyProperty(t[2], _TYPES.get(t[1], "f4"))
            else:
                raise SynthgenError(f"mesh file {path}: malformed PLY header line {ln!r}")
            last = elements[-1]
            elements[-1] = PlyElement(last.name, last.count, last.properties + (prop,))
    if encoding not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise SynthgenError(f"mesh file {path}: unknown PLY format {encoding!r}")
    header = PlyHeader(encoding, tuple(elements), tuple(comments), size, lines)
    vertex = header.element("vertex")
    if vertex is None or not {"x", "y", "z"} <= {p.name for p in vertex.properties}:
        raise SynthgenError(f"mesh file {path}: PLY has no vertex element with x, y, z")
    if encoding != "ascii":
        body = path.stat().st_size - size
        need = header.min_data_bytes()
        if body < need:
            faces = header.element("face")
            raise SynthgenError(
                f"mesh file {path} is truncated: its header promises {vertex.count} vertices and "
                f"{faces.count if faces else 0} faces (at least {need} bytes of data), the file holds {body}"
            )
    return header


def _vertex_dtype(header: PlyHeader) -> np.dtype:
    order = "<" if header.encoding == "binary_little_endian" else ">"
    vertex = header.element("vertex")
    assert vertex is not None
    return np.dtype([(p.name, order + p.dtype) for p in vertex.properties])


def _header_bytes(header: PlyHeader, texture_paths: dict[str, Path]) -> bytes:
    out = []
    for ln in header.lines:
        t = ln.split(None, 2)
        if len(t) == 3 and t[0] == "comment" and t[1].lower() == "texturefile" and t[2].strip() in texture_paths:
            ln = f"{t[0]} {t[1]} {texture_paths[t[2].strip()]}"
        out.append(ln)
    return ("\n".join(out) + "\n").encode("ascii", "replace")


def _rewrite(src: Path, dst: Path, header: PlyHeader, offset_file: np.ndarray, texture_paths: dict[str, Path]) -> None:
    vertex = header.element("vertex")
    if header.elements[0] is not vertex or vertex.row_bytes() is None:
        raise SynthgenError(
            f"mesh file {src}: cannot recentre a PLY whose vertex element is not first or "
            "holds list properties; export it with plain vertex properties first"
        )
    names = [p.name for p in vertex.properties]
    tmp = temp_name(dst)
    with open(src, "rb") as fi, open(tmp, "wb") as fo:
        fi.seek(header.size)
        fo.write(_header_bytes(header, texture_paths))
        if header.encoding == "ascii":
            for _ in range(vertex.count):
                tokens = fi.readline().split()
                for axis, name in enumerate("xyz"):
                    k = names.index(name)
                    tokens[k] = b"%.6f" % (float(tokens[k]) - offset_file[axis])
                fo.write(b" ".join(tokens) + b"\n")
        else:
            dtype = _vertex_dtype(header)
            rows = np.fromfile(fi, dtype=dtype, count=vertex.count)
            for axis, name in enumerate("xyz"):
                rows[name] = rows[name].astype(np.float64) - offset_file[axis]
            fo.write(rows.tobytes())
        while chunk := fi.read(1 << 24):
            fo.write(chunk)
    publish(tmp, dst)


def resolve_textures(path: Path, header: PlyHeader) -> dict[str, Path | None]:
    return {
        name: (path.parent / name.replace("\\", "/")).resolve()
        if (path.parent / name.replace("\\", "/")).is_file()
        else None
        for name in header.texture_files
    }


def render_copy(path: Path, sha256: str, header: PlyHeader, offset_file: np.ndarray) -> Path:
    d = cache_dir("ply", sha256, tuple(offset_file.tolist()), COPY_VERSION)
    dst = d / path.name
    if not dst.exists():
        found = {k: v for k, v in resolve_textures(path, header).items() if v is not None}
        _rewrite(path, dst, header, offset_file, found)
    return dst
