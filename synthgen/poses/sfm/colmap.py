"""A COLMAP sparse model: ``cameras``, ``images`` (and optionally ``points3D``), as ``.txt`` or
``.bin`` (COLMAP's docs "Output format", and the layouts of scripts/python/read_write_model.py).

Images hold qw qx qy qz tx ty tz: the rotation and translation of cam_from_world (OpenCV camera
axes). COLMAP puts the image's top-left corner at (0, 0), so the centre of the first pixel is at
(0.5, 0.5) (doc/database.rst, "Keypoints and Descriptors"); OpenCV puts it at (0, 0): cx and cy
lose 0.5. Camera models (src/colmap/sensor/models.h), params in COLMAP's order:

- SIMPLE_PINHOLE f cx cy; PINHOLE fx fy cx cy: the pinhole;
- SIMPLE_RADIAL f cx cy k; RADIAL f cx cy k1 k2: radial k (1 + k1 r^2 + k2 r^4) -> radtan k1 k2 0 0;
- OPENCV fx fy cx cy k1 k2 p1 p2 -> radtan k1 k2 p1 p2 (the same formula);
- FULL_OPENCV fx fy cx cy k1 k2 p1 p2 k3 k4 k5 k6 -> radtan's rational model, same order;
- OPENCV_FISHEYE fx fy cx cy k1 k2 k3 k4 -> equidistant k1 k2 k3 k4.
"""

from __future__ import annotations

import struct
from pathlib import Path
from typing import BinaryIO

import numpy as np

from synthgen.camera.calibration import checked_camera
from synthgen.camera.model import NO_DISTORTION, Distortion, Intrinsics
from synthgen.errors import SynthgenError
from synthgen.poses.sfm.common import Reconstruction, Shot, look_up, quaternion_matrix, reconstruction, world_from_cam

# model id -> (name, number of params), src/colmap/sensor/models.h
MODELS = {
    0: ("SIMPLE_PINHOLE", 3),
    1: ("PINHOLE", 4),
    2: ("SIMPLE_RADIAL", 4),
    3: ("RADIAL", 5),
    4: ("OPENCV", 8),
    5: ("OPENCV_FISHEYE", 8),
    6: ("FULL_OPENCV", 12),
    7: ("FOV", 5),
    8: ("SIMPLE_RADIAL_FISHEYE", 4),
    9: ("RADIAL_FISHEYE", 5),
    10: ("THIN_PRISM_FISHEYE", 12),
    11: ("RAD_TAN_THIN_PRISM_FISHEYE", 16),
}
SUPPORTED = ("SIMPLE_PINHOLE", "PINHOLE", "SIMPLE_RADIAL", "RADIAL", "OPENCV", "OPENCV_FISHEYE", "FULL_OPENCV")


def is_model(d: Path) -> bool:
    return d.is_dir() and any((d / f"cameras{e}").is_file() and (d / f"images{e}").is_file() for e in (".txt", ".bin"))


def camera(model: str, width: int, height: int, params: list[float], what: str) -> Intrinsics:
    """A COLMAP camera as synthgen's Intrinsics (OpenCV pixel convention)."""
    if model not in SUPPORTED:
        raise SynthgenError(f"{what}: COLMAP camera model {model} is not supported ({', '.join(SUPPORTED)})")
    count = next(n for name, n in MODELS.values() if name == model)
    if len(params) != count:
        raise SynthgenError(f"{what}: {model} takes {count} params, got {len(params)}")
    if model.startswith("SIMPLE") or model == "RADIAL":
        f, cx, cy, *k = params
        fx = fy = f
        lens = Distortion("radtan", tuple(k + [0.0] * (2 - len(k))) + (0.0, 0.0)) if k else NO_DISTORTION
    else:
        fx, fy, cx, cy, *k = params
        lens = (
            NO_DISTORTION
            if model == "PINHOLE"
            else Distortion("equidistant" if model == "OPENCV_FISHEYE" else "radtan", tuple(k))
        )
    return checked_camera(width, height, fx, fy, cx - 0.5, cy - 0.5, what, lens)


def _read(f: BinaryIO, fmt: str) -> tuple:
    size = struct.calcsize("<" + fmt)
    data = f.read(size)
    if len(data) != size:
        raise SynthgenError(f"{f.name} ends early: not a COLMAP model file")
    return struct.unpack("<" + fmt, data)


def _cameras_bin(path: Path) -> dict[int, tuple[str, int, int, list[float]]]:
    out = {}
    with open(path, "rb") as f:
        for _ in range(_read(f, "Q")[0]):
            cam_id, model_id, width, height = _read(f, "iiQQ")
            if model_id not in MODELS:  # its number of params is unknown: the rest cannot be read
                raise SynthgenError(f"{path}: camera {cam_id} has model id {model_id}, which COLMAP does not define")
            name, count = MODELS[model_id]
            out[cam_id] = (name, width, height, list(_read(f, "d" * count)))
    return out


def _images_bin(path: Path) -> list[tuple[str, list[float], int]]:
    out = []
    with open(path, "rb") as f:
        for _ in range(_read(f, "Q")[0]):
            _, *qt, cam_id = _read(f, "idddddddi")
            name = b""
            while (c := f.read(1)) not in (b"\x00", b""):
                name += c
            f.seek(struct.calcsize("<ddq") * _read(f, "Q")[0], 1)  # the 2D points
            out.append((name.decode(), qt, cam_id))
    return out


def _points_bin(path: Path) -> tuple[np.ndarray, np.ndarray]:
    xyz, rgb = [], []
    with open(path, "rb") as f:
        for _ in range(_read(f, "Q")[0]):
            _, x, y, z, r, g, b, _ = _read(f, "QdddBBBd")
            f.seek(struct.calcsize("<ii") * _read(f, "Q")[0], 1)  # the track
            xyz.append((x, y, z))
            rgb.append((r, g, b))
    return np.array(xyz, dtype=np.float64).reshape(-1, 3), np.array(rgb, dtype=np.uint8).reshape(-1, 3)


def _rows(path: Path) -> list[list[str]]:
    """Non-comment lines, split; images.txt's empty 2D-point lines kept (one per image)."""
    return [ln.split() for ln in path.read_text(errors="replace").splitlines() if not ln.startswith("#")]


def _cameras_txt(path: Path) -> dict[int, tuple[str, int, int, list[float]]]:
    return {int(r[0]): (r[1], int(r[2]), int(r[3]), [float(v) for v in r[4:]]) for r in _rows(path) if r}


def _images_txt(path: Path) -> list[tuple[str, list[float], int]]:
    rows = _rows(path)
    while rows and not rows[-1]:
        rows.pop()
    heads = rows[0::2]  # IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME, then a line of 2D points
    return [(" ".join(r[9:]), [float(v) for v in r[1:8]], int(r[8])) for r in heads]


def _points_txt(path: Path) -> tuple[np.ndarray, np.ndarray]:
    rows = [r for r in _rows(path) if r]
    return (
        np.array([[float(v) for v in r[1:4]] for r in rows], dtype=np.float64).reshape(-1, 3),
        np.array([[int(v) for v in r[4:7]] for r in rows], dtype=np.uint8).reshape(-1, 3),
    )


def read_colmap(d: Path, images: Path | None = None) -> Reconstruction:
    """The model's registered images in its own frame; photos looked up in ``images``."""
    ext = ".bin" if (d / "cameras.bin").is_file() and (d / "images.bin").is_file() else ".txt"
    source = f"colmap {d} ({ext[1:]})"
    read_cameras, read_images, read_points = (
        (_cameras_bin, _images_bin, _points_bin) if ext == ".bin" else (_cameras_txt, _images_txt, _points_txt)
    )
    try:
        cameras = read_cameras(d / f"cameras{ext}")
        entries = read_images(d / f"images{ext}")
        points = d / f"points3D{ext}"
        xyz, rgb = read_points(points) if points.is_file() else (None, None)
    except (ValueError, IndexError, UnicodeDecodeError) as exc:
        raise SynthgenError(f"{source} is not a COLMAP model as its docs describe it: {exc}") from None
    lenses: dict[int, Intrinsics] = {}
    shots = []
    for name, (qw, qx, qy, qz, tx, ty, tz), cam_id in entries:
        if cam_id not in cameras:
            raise SynthgenError(f"{source}: image {name} names camera {cam_id}, which cameras{ext} lacks")
        if cam_id not in lenses:
            model, width, height, params = cameras[cam_id]
            lenses[cam_id] = camera(model, width, height, params, f"{source} camera {cam_id}")
        T = world_from_cam(quaternion_matrix(qw, qx, qy, qz), np.array([tx, ty, tz]))
        shots.append(Shot(name, T, lenses[cam_id], *look_up(images, name)))
    return reconstruction(source, shots, xyz, rgb)
