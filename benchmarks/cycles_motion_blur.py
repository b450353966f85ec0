"""synthgen's motion blur (host-side, depth kept at mid-exposure) against Cycles' own camera motion blur,
on one frame: the black and white step of ``tests/test_motion_blur.py`` (a plane z = 0.05 x, the step
at x = 0) 2 m below a nadir camera moving along x.

Renders with bpy directly (the plain recipe of ``cycles_loop.py``: texture as emission, box filter
0.01 px, Standard view): (a) the camera still at the mid-exposure pose, then synthgen's motion blur on
the host; (b) Cycles' motion blur, the camera keyframed linearly from the exposure's start to its end
and the shutter open for that whole interval (centred on the frame). Prints the ramp length across the
step of each against v T fx / h, the RMS difference of the two linear images, and what Cycles writes
as depth with its motion blur on (against the still render's depth, which is the mid-exposure pose's).

    python benchmarks/cycles_motion_blur.py [--samples 256] [--speed 16] [--exposure 0.025]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "benchmarks"))

import bpy  # noqa: E402
import cv2  # noqa: E402
import mathutils  # noqa: E402
import numpy as np  # noqa: E402
from cycles_loop import setup  # noqa: E402

from synthgen.camera.model import Intrinsics, blender_camera, blender_matrix_world  # noqa: E402
from synthgen.camera.motion import constant_velocity  # noqa: E402
from synthgen.camera.motionblur import motion_blur  # noqa: E402

INTR = Intrinsics(128, 48, 100.0, 100.0, 63.5, 23.5)
H_M = 2.0


def plane(tmp: Path) -> str:
    size, slope = 6.0, 0.05
    tex = np.zeros((1024, 1024, 3), np.uint8)
    tex[:, 512:] = 255
    cv2.imwrite(str(tmp / "edge.png"), tex)
    (tmp / "edge.mtl").write_text("newmtl m\nKd 1 1 1\nmap_Kd edge.png\n")
    s = size / 2
    verts = [(-s, -s), (s, -s), (s, s), (-s, s)]
    lines = ["mtllib edge.mtl"]
    lines += [f"v {x} {y} {slope * x}" for x, y in verts]
    lines += ["vt 0 0", "vt 1 0", "vt 1 1", "vt 0 1", "usemtl m", "f 1/1 2/2 3/3", "f 1/1 3/3 4/4"]
    (tmp / "edge.obj").write_text("\n".join(lines) + "\n")
    return str(tmp / "edge.obj")


def read_exr(path: str) -> tuple[np.ndarray, np.ndarray]:
    """(linear RGB, Z) of Blender's multilayer EXR, by synthgen's reader."""
    from synthgen.dataset.codec import decode_exr

    channels = decode_exr(Path(path).read_bytes())
    find = lambda suffix: next(v for k, v in channels.items() if k.endswith(suffix))  # noqa: E731
    rgb = np.dstack([find(".R"), find(".G"), find(".B")])
    return rgb.astype(np.float32), find(".Z").astype(np.float32)


def ramp_px(profile: np.ndarray) -> float:
    f = np.asarray(profile, dtype=np.float64)
    f = (f - f[:12].mean()) / (f[-12:].mean() - f[:12].mean())
    mid = (f > 0.2) & (f < 0.8)
    return float(1.0 / np.polyfit(np.arange(len(f))[mid], f[mid], 1)[0])


def centre_px(profile: np.ndarray) -> float:
    f = np.asarray(profile, dtype=np.float64)
    f = (f - f[:12].mean()) / (f[-12:].mean() - f[:12].mean())
    i = int(np.argmax(f > 0.5))
    return float(i - 1 + (0.5 - f[i - 1]) / (f[i] - f[i - 1]))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--samples", type=int, default=256)
    p.add_argument("--speed", type=float, default=16.0)
    p.add_argument("--exposure", type=float, default=0.025)
    args = p.parse_args()
    tmp = Path(tempfile.mkdtemp())
    bc = blender_camera(INTR)
    spec = {
        "samples": args.samples,
        "shading": "baked",
        "width": INTR.width,
        "height": INTR.height,
        "mesh": plane(tmp),
        "local_from_file": np.eye(4).tolist(),
        "lens_mm": bc.lens_mm,
        "shift": [bc.shift_x, bc.shift_y],
    }
    scene, cam, _ = setup(spec)
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T[2, 3] = H_M
    v = np.array([args.speed, 0.0, 0.0])

    def at(t: float) -> mathutils.Matrix:
        Tt = T.copy()
        Tt[:3, 3] += v * t
        return mathutils.Matrix(blender_matrix_world(Tt).tolist())

    cam.matrix_world = at(0.0)
    scene.render.filepath = str(tmp / "still.exr")
    bpy.ops.render.render(write_still=True)
    sharp, depth_still = read_exr(str(tmp / "still.exr"))

    # Cycles' motion blur: keyframes at frames 0 and 2 (the exposure's start and end), linear, the shutter
    # open 2 frames centred on frame 1.
    scene.frame_start, scene.frame_end = 0, 2
    bpy.context.preferences.edit.keyframe_new_interpolation_type = "LINEAR"  # a constant velocity
    for frame, t in ((0, -args.exposure / 2), (2, args.exposure / 2)):
        cam.matrix_world = at(t)
        cam.keyframe_insert("location", frame=frame)
        cam.keyframe_insert("rotation_euler", frame=frame)
    scene.frame_set(1)
    scene.render.use_motion_blur = True
    scene.render.motion_blur_shutter = 2.0
    scene.render.motion_blur_position = "CENTER"
    scene.render.filepath = str(tmp / "cycles.exr")
    bpy.ops.render.render(write_still=True)
    cycles, depth_cycles = read_exr(str(tmp / "cycles.exr"))

    ours = motion_blur(sharp, depth_still, INTR, constant_velocity(T, v), args.exposure).image
    expected = args.speed * args.exposure * INTR.fx / H_M
    prof = lambda img: img[:, 10:118, 0].mean(axis=0)  # noqa: E731
    valid = np.isfinite(depth_still) & (depth_still < 1e9)
    out = {
        "expected_ramp_px": expected,
        "synthgen_ramp_px": ramp_px(prof(ours)),
        "cycles_ramp_px": ramp_px(prof(cycles)),
        "synthgen_centre_px": centre_px(prof(ours)) + 10,
        "cycles_centre_px": centre_px(prof(cycles)) + 10,
        "rms_linear_difference": float(np.sqrt(np.mean((ours - cycles) ** 2))),
        "max_profile_difference": float(np.abs(prof(ours) - prof(cycles)).max()),
        "cycles_depth_minus_still_m": {
            "median": float(np.median((depth_cycles - depth_still)[valid])),
            "max_abs": float(np.abs(depth_cycles - depth_still)[valid].max()),
        },
        "depth_change_over_the_exposure_m": float(0.05 * args.speed * args.exposure),
        "samples": args.samples,
    }
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
