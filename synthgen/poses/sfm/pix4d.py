"""Pix4Dmapper's ``1_initial/params/<project>_calibrated_camera_parameters.txt`` (with
``<project>_offset.xyz`` beside it).

The file (Pix4D's "What does the Output Params Folder contain", and its header) starts with
comment lines naming the layout, then per image: ``name width height``, K (3 rows), radial
distortion R1 R2 R3, tangential T1 T2, the camera position t, and R (3 rows), with
``m = K [R | -R t] X``: R is R_cam_from_world in OpenCV's camera axes, K in pixels from the top-left.
Positions are in the output coordinate system minus the offset in ``_offset.xyz``, which is the
frame Pix4D's mesh exports use too, so poses are kept in it. The lens: ``pix4d_camera``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from synthgen.camera.calibration import pix4d_camera
from synthgen.errors import SynthgenError
from synthgen.poses.sfm.common import Reconstruction, Shot, look_up, numbers, reconstruction, world_from_cam

SUFFIX = "_calibrated_camera_parameters.txt"
BLOCK_LINES = 10  # name line, K (3), radial, tangential, position, R (3)


def is_parameters(path: Path) -> bool:
    """Whether the file starts with Pix4D's layout header (``fileName imageWidth imageHeight``)."""
    try:
        head = path.read_text(errors="replace")[:2000]
    except OSError:
        return False
    return "fileName imageWidth imageHeight" in head and "camera matrix K" in head


def find_parameters(d: Path) -> Path | None:
    """The parameters file in ``d`` or in a Pix4D project's ``1_initial/params``."""
    for folder in (d, d / "1_initial" / "params"):
        found = sorted(p for p in folder.glob(f"*{SUFFIX}") if is_parameters(p)) if folder.is_dir() else []
        if found:
            return found[0]
    return None


def _blocks(path: Path) -> list[list[str]]:
    """The per-image blocks of 10 lines, after the header (lines before the first ``name w h`` line)."""
    lines = [ln for ln in path.read_text(errors="replace").splitlines() if ln.strip()]

    def starts_block(line: str) -> bool:
        parts = line.split()
        return len(parts) == 3 and parts[1].isdigit() and parts[2].isdigit()

    first = next((i for i, ln in enumerate(lines) if starts_block(ln)), len(lines))
    body = lines[first:]
    if len(body) % BLOCK_LINES:
        raise SynthgenError(f"{path}: {len(body)} lines after the header, not blocks of {BLOCK_LINES} per image")
    return [body[i : i + BLOCK_LINES] for i in range(0, len(body), BLOCK_LINES)]


def read_pix4d(path: Path, images: Path | None = None) -> Reconstruction:
    """The shots of a parameters file, in its offset-subtracted frame; photos looked up in ``images``."""
    source = f"pix4d {path}"
    offset = path.with_name(path.name[: -len(SUFFIX)] + "_offset.xyz")
    if not offset.is_file():
        raise SynthgenError(f"{source}: {offset.name} is missing beside it (the offset its poses are relative to)")
    shots = []
    for block in _blocks(path):
        name, w, h = block[0].split()
        what = f"{source} image {name}"
        K = np.array([numbers(ln, 3, f"{what} K row") for ln in block[1:4]])
        if K[0, 1] != 0 or K[1, 0] != 0 or K[2].tolist() != [0, 0, 1] or K[0, 0] != K[1, 1]:
            raise SynthgenError(f"{what}: K must be [[f, 0, cx], [0, f, cy], [0, 0, 1]], got {K.tolist()}")
        R1, R2, R3 = numbers(block[4], 3, f"{what} radial distortion")
        T1, T2 = numbers(block[5], 2, f"{what} tangential distortion")
        position = np.array(numbers(block[6], 3, f"{what} camera position"))
        R = np.array([numbers(ln, 3, f"{what} rotation row") for ln in block[7:10]])
        intr = pix4d_camera(int(w), int(h), K[0, 0], K[0, 2], K[1, 2], R1, R2, R3, T1, T2, what)
        shots.append(Shot(name, world_from_cam(R, -R @ position), intr, *look_up(images, name)))
    return reconstruction(source, shots)
