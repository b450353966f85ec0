"""Where Cycles' perspective camera casts a pixel's one sample: the figure behind docs/rendering.md's "The host
renderer" (why Cycles' depth is not the exact depth at the pixel centre).

synthgen's own scene (``blend_scenes/synthgen_template.blend``: one sample a pixel, the 0.01 px box filter) looks
straight down from 50 m on a large plane tilted 30 deg about the camera's x axis, then about its y axis. A plane
facing the camera has one depth everywhere, so no offset shows there; a tilted one changes depth across the
pixel, so the Z pass against the exact planar depth at the OpenCV pixel centre (float64, this file's own
geometry) gives the pixel position the ray went through. Printed per resolution, tilt and box-filter width: the
mean and spread of the implied offset in OpenCV pixels (u right, v down) and the median depth error.

    python benchmarks/cycles_pixel_offset.py
"""

from __future__ import annotations

import math
import sys
import tempfile
from pathlib import Path

import bpy
import mathutils
import numpy as np
import OpenEXR

TEMPLATE = Path(__file__).resolve().parents[1] / "blend_scenes" / "synthgen_template.blend"
HEIGHT_M, LENS_MM, SENSOR_MM = 50.0, 30.0, 36.0


def render_depth(width: int, height: int, euler: tuple[float, float, float], filter_px: float, out: str) -> np.ndarray:
    bpy.ops.wm.open_mainfile(filepath=str(TEMPLATE), load_ui=False)
    scene = bpy.context.scene
    for obj in list(scene.objects):
        if obj.type == "MESH":
            bpy.data.objects.remove(obj)
    scene.cycles.samples = 1  # as the worker renders baked shading
    scene.cycles.filter_width = filter_px
    scene.render.resolution_x, scene.render.resolution_y = width, height
    bpy.ops.mesh.primitive_plane_add(size=400)
    bpy.context.object.rotation_euler = euler
    cam = scene.camera
    cam.data.sensor_fit, cam.data.sensor_width, cam.data.lens = "HORIZONTAL", SENSOR_MM, LENS_MM
    cam.data.shift_x = cam.data.shift_y = 0.0
    cam.rotation_euler, cam.location = (0.0, 0.0, 0.0), (0.0, 0.0, HEIGHT_M)  # looking down -z
    scene.render.filepath = out
    bpy.ops.render.render(write_still=True)
    part = next(p for p in OpenEXR.File(out).parts if p.name().endswith("Depth"))
    return next(iter(part.channels.values())).pixels.astype(np.float64)


def exact_depth(width: int, height: int, normal: np.ndarray, du: float = 0.0, dv: float = 0.0) -> np.ndarray:
    """Planar depth of the plane through the origin with ``normal`` (world) at OpenCV pixel (u + du, v + dv)."""
    f = LENS_MM / SENSOR_MM * width
    v, u = np.mgrid[0:height, 0:width].astype(np.float64)
    x = (u + du - (width - 1) / 2) / f  # Blender's camera: x right, y up, looking down its -z
    y = -(v + dv - (height - 1) / 2) / f
    return -(normal[2] * HEIGHT_M) / (normal[0] * x + normal[1] * y - normal[2])


def main() -> None:
    print("| size | plane tilted about | box filter | du px (mean +- std) | dv px (mean +- std) | median depth error |")
    print("|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for width, height in ((64, 48), (128, 96)):
            for axis, euler in (("x", (math.radians(30), 0.0, 0.0)), ("y", (0.0, math.radians(30), 0.0))):
                for filter_px in (0.01, 0.5) if width == 64 else (0.01,):
                    z = render_depth(width, height, euler, filter_px, str(Path(tmp) / "d.exr"))
                    normal = np.array(mathutils.Euler(euler).to_matrix() @ mathutils.Vector((0.0, 0.0, 1.0)))
                    exact = exact_depth(width, height, normal)
                    cells = []
                    for d in ("du", "dv"):
                        slope = (exact_depth(width, height, normal, **{d: 1e-3}) - exact) / 1e-3  # m per pixel
                        moved = np.abs(slope) > 1e-4
                        off = (z - exact)[moved] / slope[moved]
                        cells.append(f"{off.mean():+.6f} +- {off.std():.6f}" if moved.any() else "(no slope)")
                    print(
                        f"| {width} x {height} | {axis} | {filter_px} px | {cells[0]} | {cells[1]} | "
                        f"{np.median(np.abs(z - exact)) * 1e3:.4f} mm |",
                        flush=True,
                    )
    print(f"2^-11 = {2.0**-11:.6f}", file=sys.stderr)


if __name__ == "__main__":
    main()
