"""glTF 2.0 (.glb, .gltf): Y-up by the spec; recentred by moving the root nodes in float64.

Positions in a glTF buffer are float32 already, so a georeferenced glTF carries its large numbers
in node translations (float64 JSON). Subtracting the offset from every root node's translation
is exact and leaves the buffers untouched, so the copy is the same file with a new JSON chunk.
"""

from __future__ import annotations

import json
import struct
from pathlib import Path
from typing import Any
from urllib.parse import unquote

import numpy as np

from synthgen.errors import SynthgenError
from synthgen.files import atomic_write
from synthgen.mesh.cache import cache_dir

COPY_VERSION = 1
GLB_MAGIC = b"glTF"
JSON_CHUNK, BIN_CHUNK = 0x4E4F534A, 0x004E4942

# glTF is Y-up: (x, y, z)_gltf -> (x, -z, y) in the Z-up world (what Blender's importer does too).
WORLD_FROM_GLTF = np.array([[1.0, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1]])


def read_document(path: Path) -> tuple[dict[str, Any], bytes | None]:
    """(JSON document, binary chunk or None); SynthgenError for anything malformed."""
    data = path.read_bytes()
    try:
        if path.suffix.lower() == ".gltf":
            return json.loads(data), None
        if data[:4] != GLB_MAGIC or len(data) < 20:
            raise ValueError("no glTF binary header")
        _, _, total = struct.unpack_from("<4sII", data, 0)
        if total > len(data):
            raise ValueError(f"truncated: header says {total} bytes, file has {len(data)}")
        doc, binary, pos = None, None, 12
        while pos + 8 <= total:
            length, kind = struct.unpack_from("<II", data, pos)
            chunk = data[pos + 8 : pos + 8 + length]
            if kind == JSON_CHUNK:
                doc = json.loads(chunk)
            elif kind == BIN_CHUNK:
                binary = chunk
            pos += 8 + length
        if doc is None:
            raise ValueError("no JSON chunk")
        return doc, binary
    except (ValueError, UnicodeDecodeError, struct.error) as exc:
        raise SynthgenError(f"mesh file {path}: not a valid glTF file ({exc})".splitlines()[0]) from None


def check_has_meshes(path: Path, doc: dict[str, Any]) -> None:
    if not doc.get("meshes"):
        raise SynthgenError(f"mesh file {path} (glTF) holds no meshes")


def root_nodes(doc: dict[str, Any]) -> list[int]:
    nodes = doc.get("nodes", [])
    children = {c for n in nodes for c in n.get("children", [])}
    return [i for i in range(len(nodes)) if i not in children]


def _recentred(doc: dict[str, Any], offset_gltf: np.ndarray, folder: Path) -> dict[str, Any]:
    doc = json.loads(json.dumps(doc))
    for i in root_nodes(doc):
        node = doc["nodes"][i]
        if "matrix" in node:  # column-major: the translation is elements 12..14
            for k in range(3):
                node["matrix"][12 + k] -= float(offset_gltf[k])
        else:
            t = node.get("translation", [0.0, 0.0, 0.0])
            node["translation"] = [t[k] - float(offset_gltf[k]) for k in range(3)]
    for item in doc.get("buffers", []) + doc.get("images", []):  # the copy lives elsewhere
        uri = item.get("uri")
        if uri and not uri.startswith("data:"):
            item["uri"] = str((folder / unquote(uri)).resolve())
    return doc


def _glb_bytes(doc: dict[str, Any], binary: bytes | None) -> bytes:
    js = json.dumps(doc, separators=(",", ":")).encode()
    js += b" " * (-len(js) % 4)
    chunks = struct.pack("<II", len(js), JSON_CHUNK) + js
    if binary is not None:
        binary += b"\0" * (-len(binary) % 4)
        chunks += struct.pack("<II", len(binary), BIN_CHUNK) + binary
    return struct.pack("<4sII", GLB_MAGIC, 2, 12 + len(chunks)) + chunks


def render_copy(path: Path, sha256: str, offset_world: np.ndarray) -> Path:
    """The same glTF with its root nodes moved by -offset (a .glb, whatever the input)."""
    offset_gltf = np.linalg.inv(WORLD_FROM_GLTF[:3, :3]) @ offset_world
    d = cache_dir("gltf", sha256, tuple(offset_world.tolist()), COPY_VERSION)
    dst = d / (path.stem + ".glb")
    if not dst.exists():
        doc, binary = read_document(path)
        atomic_write(dst, _glb_bytes(_recentred(doc, offset_gltf, path.parent), binary), durable=False)
    return dst
