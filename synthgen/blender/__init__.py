"""Blender, the process: its launcher and pipe protocol (``process``) and the script it runs (``worker``, the
only module that imports bpy). The ground of the house: the mesh readers start it too, to read FBX and .blend."""
