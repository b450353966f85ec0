"""Rendering frames: the host side of a render session (``session``), which drives Blender (``synthgen.blender``)."""
