"""synthgen: synthetic RGB + metric depth training data from photogrammetry meshes, with Blender.

Python API::

    from synthgen import RenderConfig, render
    summary = render(RenderConfig(mesh="meshes/demo_terrain.obj", n=100, out="out/demo"))
"""

from synthgen.config import RenderConfig
from synthgen.dataset.reader import Dataset, Sample, open_dataset
from synthgen.errors import SynthgenError
from synthgen.run import RenderSummary, render

__version__ = "0.1.0"
__all__ = ["Dataset", "RenderConfig", "RenderSummary", "Sample", "SynthgenError", "open_dataset", "render"]
