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
