"""Mesh file formats on the host: reading triangles, and writing the copies Blender should import.

``synthgen.mesh.load.load_mesh`` is the entry point; the modules here each handle one concern
(a format, the cache, georeferencing, the pose-check proxy, the footprint).
"""

from __future__ import annotations

import sys
from collections.abc import Iterable

WARNING_PREFIX = "synthgen: warning: "
MAX_WARNINGS = 5  # a mesh with dozens of broken materials gets a few lines and a count, not a wall
_said: set[str] = set()


def warn(message: str) -> None:
    """One line on stderr, the way every synthgen warning looks; once per process (a job loads a mesh
    more than once: to check the output directory, then in its render session)."""
    if message not in _said:
        _said.add(message)
        print(WARNING_PREFIX + message, file=sys.stderr)


def warn_all(messages: Iterable[str]) -> None:
    messages = list(messages)
    for m in messages[:MAX_WARNINGS]:
        warn(m)
    if len(messages) > MAX_WARNINGS:
        warn(f"... and {len(messages) - MAX_WARNINGS} more like these")
