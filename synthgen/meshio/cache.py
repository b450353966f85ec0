"""Where derived files live: recentred copies, triangles exported by Blender, pose-check proxies.

Keyed by the source file's sha256 (plus whatever else changes the result), so a cached file is
reused by every job and worker on the same mesh and can never go stale.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

CACHE_ENV = "SYNTHGEN_CACHE"


def cache_root() -> Path:
    """``$SYNTHGEN_CACHE``, else ``$XDG_CACHE_HOME/synthgen``, else ``~/.cache/synthgen``."""
    if os.environ.get(CACHE_ENV):
        return Path(os.environ[CACHE_ENV])
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "synthgen"


def cache_dir(kind: str, *key_parts: object) -> Path:
    """A directory for one derived artefact, e.g. ``cache_dir("recentred", sha256, offset)``."""
    key = hashlib.sha256(repr(key_parts).encode()).hexdigest()[:24]
    path = cache_root() / kind / key
    path.mkdir(parents=True, exist_ok=True)
    return path


def temp_name(path: Path) -> Path:
    """A per-process temporary name next to ``path``: concurrent workers never share one."""
    return path.with_name(f".{path.name}.{os.getpid()}.tmp")


def publish(tmp: Path, path: Path) -> Path:
    """Move a finished temporary file into place atomically (readers see all of it or nothing)."""
    os.replace(tmp, path)
    return path


def write_atomic(path: Path, data: bytes) -> Path:
    tmp = temp_name(path)
    tmp.write_bytes(data)
    return publish(tmp, path)
