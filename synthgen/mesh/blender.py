"""Formats only Blender reads (FBX, .blend): Blender exports their triangles once for the host.

The host needs the triangles for ray casts but has no FBX or .blend reader; the worker imports
the file exactly as it does for rendering and writes the evaluated triangles (Blender's world,
Z-up) as two .npy files, cached by the file's sha256. Host and render then see the same import.
"""

from __future__ import annotations

import os
import tempfile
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
