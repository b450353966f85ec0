"""synthgen: synthetic RGB + metric depth training data from photogrammetry meshes, with Blender.

Python API::

    from synthgen import RenderConfig, render
    summary = render(RenderConfig.of(mesh="meshes/demo_site.obj", n=100, out="out/demo"))

The names below are imported on first use (PEP 562), so ``import synthgen`` and the CLI's start-up
do not pay for trimesh, Blender's launcher or the readers until a command needs them.
"""

from __future__ import annotations

from importlib import import_module
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from synthgen.config import RenderConfig
    from synthgen.dataset.reader import Dataset, Sample, open_dataset
    from synthgen.errors import SynthgenError
    from synthgen.job.run import RenderSummary, render

__version__ = "0.1.0"
__all__ = ["Dataset", "RenderConfig", "RenderSummary", "Sample", "SynthgenError", "open_dataset", "render"]

_HOMES = {
    "RenderConfig": "synthgen.config",
    "Dataset": "synthgen.dataset.reader",
    "Sample": "synthgen.dataset.reader",
    "open_dataset": "synthgen.dataset.reader",
    "SynthgenError": "synthgen.errors",
    "RenderSummary": "synthgen.job.run",
    "render": "synthgen.job.run",
}


def __getattr__(name: str) -> Any:
    if name in _HOMES:
        value = getattr(import_module(_HOMES[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'synthgen' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *_HOMES])
