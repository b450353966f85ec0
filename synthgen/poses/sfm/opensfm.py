"""OpenSfM's ``reconstruction.json``: a list of reconstructions, each with ``cameras``, ``shots``
and ``points`` (OpenSfM's docs, "Reconstruction file format", and opensfm/io.py).

A shot's ``rotation`` is the axis-angle of R_cam_from_world and ``translation`` its t, with
x_cam = R x_world + t in OpenCV's camera axes; ``camera`` names its entry in ``cameras``, whose
models ``synthgen.camera.calibration.opensfm_camera`` maps. Points carry ``coordinates`` and ``color``.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from synthgen.camera.calibration import opensfm_camera
from synthgen.errors import SynthgenError
from synthgen.poses.sfm.common import (
    PHOTO_FORMATS,
    Reconstruction,
    Shot,
    look_up,
    reconstruction,
    rodrigues,
    world_from_cam,
)


def load_json(path: Path) -> Any:
    """The parsed JSON of ``path``, or None when it is not JSON."""
    try:
        return json.loads(path.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError, OSError):
        return None


def is_reconstruction(data: Any) -> bool:
    """Whether parsed JSON has reconstruction.json's shape: a list of objects with shots and cameras."""
    return (
        isinstance(data, list)
        and bool(data)
        and all(isinstance(r, dict) and "shots" in r and "cameras" in r for r in data)
    )


def is_undistorted(path: Path) -> bool:
    """Whether a reconstruction file is the one ``opensfm undistort`` writes (``undistorted/reconstruction.json``)."""
    return path.parent.name == "undistorted"


def photo_formats(path: Path) -> tuple[str, ...]:
    """What OpenSfM adds to a shot's name for its photo's file: nothing in ``images/`` beside the original
    reconstruction; ``.<undistorted_image_format>`` (jpg by default, tif as ODM sets it) to an undistorted
    shot's, in ``undistorted/images/``, unless the shot's id carries it already (newer OpenSfM)."""
    return PHOTO_FORMATS if is_undistorted(path) else ()


def read_opensfm(path: Path, images: Path | None = None, source: str | None = None) -> Reconstruction:
    """Every shot of every reconstruction in the file (a shot in two keeps its first pose, as ODM
    does after split-merge), in the file's own frame; photos looked up in ``images`` as OpenSfM names
    them (``photo_formats``)."""
    source = source or f"opensfm {path}"
    formats = photo_formats(path)
    data = load_json(path)
    if not is_reconstruction(data):
        raise SynthgenError(f"{path} is not an OpenSfM reconstruction.json (a list of {{cameras, shots, points}})")
    shots: dict[str, Shot] = {}
    points, colors = [], []
    for rec in data:
        cameras = rec["cameras"]
        for name, shot in rec["shots"].items():
            if name in shots:
                continue
            if shot.get("camera") not in cameras:
                raise SynthgenError(f"{source}: shot {name} names camera {shot.get('camera')!r}, not in its cameras")
            try:
                intr = opensfm_camera(cameras[shot["camera"]], f"{source} camera {shot['camera']}")
                T = world_from_cam(
                    rodrigues(np.array(shot["rotation"], dtype=np.float64)),
                    np.array(shot["translation"], dtype=np.float64),
                )
            except (KeyError, TypeError, ValueError) as exc:
                raise SynthgenError(f"{source}: shot {name} or its camera lacks or garbles {exc}") from None
            shots[name] = Shot(name, T, intr, *look_up(images, name, formats))
        for p in rec.get("points", {}).values():
            points.append(p["coordinates"])
            colors.append(p.get("color", [0, 0, 0]))
    return reconstruction(
        source,
        list(shots.values()),
        np.array(points, dtype=np.float64).reshape(-1, 3),
        np.clip(np.array(colors, dtype=np.float64).reshape(-1, 3), 0, 255).astype(np.uint8),
    )
