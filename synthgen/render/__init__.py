"""Rendering: the host-side client (``session``) and the Blender-side worker script (``worker``)."""
