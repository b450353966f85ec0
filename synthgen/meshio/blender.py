"""Formats only Blender reads (FBX, .blend): Blender exports their triangles once for the host.

The host needs the triangles for ray casts but has no FBX or .blend reader; the worker imports
the file exactly as it does for rendering and writes the evaluated triangles (Blender's world,
Z-up) as two .npy files, cached by the file's sha256. Host and render then see the same import.
"""

from __future__ import annotations

import json
import os
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from synthgen.errors import SynthgenError
from synthgen.meshio.cache import cache_dir
from synthgen.render.session import worker_command

COPY_VERSION = 1
EXPORT_TIMEOUT_S = 1800


def _run_worker(request: dict, log_path: Path) -> dict:
    """One request to a fresh worker process; its answer, or SynthgenError naming the log."""
    req_r, req_w = os.pipe()
    resp_r, resp_w = os.pipe()
    with open(log_path, "ab") as log:
        proc = subprocess.Popen(worker_command(None, req_r, resp_w), stdin=subprocess.DEVNULL, stdout=log,
                                stderr=subprocess.STDOUT, pass_fds=(req_r, resp_w))
        os.close(req_r)
        os.close(resp_w)
        with os.fdopen(req_w, "w") as requests, os.fdopen(resp_r) as responses:
            requests.write(json.dumps(request) + "\n" + json.dumps({"op": "quit"}) + "\n")
            requests.flush()
            line = responses.readline()
        proc.wait(timeout=EXPORT_TIMEOUT_S)
    answer = json.loads(line) if line else {"ok": False, "error": "Blender exited unexpectedly"}
    if not answer.get("ok"):
        raise SynthgenError(f"Blender cannot read {request['mesh']}: {answer.get('error')} (see {log_path})")
    return answer


def blender_triangles(path: Path, sha256: str) -> tuple[np.ndarray, np.ndarray]:
    """(vertices float64 in Blender's Z-up world, faces int64) of every mesh object in the file."""
    d = cache_dir("blender-triangles", sha256, COPY_VERSION)
    vfile, ffile = d / "vertices.npy", d / "faces.npy"
    if not (vfile.exists() and ffile.exists()):
        with tempfile.TemporaryDirectory(dir=d) as tmp:
            answer = _run_worker({"op": "export_triangles", "mesh": str(path.resolve()), "out": tmp},
                                 d / "blender.log")
            os.replace(answer["vertices"], vfile)
            os.replace(answer["faces"], ffile)
    return np.load(vfile).astype(np.float64), np.load(ffile).astype(np.int64)
