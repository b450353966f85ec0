"""A rig of cameras from one file: each camera's lens and resolution, and where it sits, ``T_cam0_from_camN``.

Two forms, told apart by their transforms:

- a **Kalibr camchain** (``kalibr_calibrate_cameras`` writes it): ``cam0`` .. ``camN``, each with
  ``camera_model``, ``intrinsics``, ``distortion_model``, ``distortion_coeffs`` and ``resolution``, and from
  ``cam1`` on ``T_cn_cnm1``, which takes camera n-1's coordinates to camera n's (Kalibr's wiki, "yaml
  formats": ``cam1: T_cn_cnm1 = T_c1_c0``). The chain is walked from cam0: ``T_cam0_from_camN =
  T_cam0_from_cam(N-1) @ inv(T_cn_cnm1)``;
- a **synthgen rig**: the same camera entries, each from ``cam1`` on with ``T_cam0_from_camN`` (its own name:
  ``T_cam0_from_cam2`` in ``cam2``), which takes camera N's coordinates to cam0's.

Both are 4 x 4 row-major (a list of four rows, 16 numbers, or an OpenCV matrix), OpenCV camera axes (x right,
y down, z forward). ``cam0`` is the job's camera; the others render beside it, each through its own lens.
Kalibr's other keys (``T_cam_imu``, ``timeshift_cam_imu``, ``rostopic``, ``cam_overlaps``) are read past.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from synthgen.camera.calibration import KALIBR_CAMERA, CameraCalibration, _from_kalibr, _numbers, _read_mapping
from synthgen.errors import SynthgenError
from synthgen.rigid import check_rigid

CHAIN = "T_cn_cnm1"
RIG_CAMERAS = 16  # cam0 and up to 15 more (TartanAir v2 renders 12 cameras): the members' table has rows for them


@dataclass(frozen=True)
class RigCamera:
    """One camera of a rig: its name (``camN``), its lens at its resolution, and its mount on cam0."""

    name: str
    calibration: CameraCalibration
    T_cam0_from_cam: np.ndarray  # 4 x 4: a point in this camera's coordinates -> cam0's


def _transform(value: object, what: str) -> np.ndarray:
    """A 4 x 4 from its rows, its 16 numbers or an OpenCV matrix, checked rigid."""
    if isinstance(value, list) and len(value) == 4 and all(isinstance(row, list) for row in value):
        value = [v for row in value for v in row]
    return check_rigid(np.array(_numbers(value, 16, what)).reshape(4, 4), what)


def load_rig(path: str | Path) -> tuple[RigCamera, ...]:
    """The cameras of a Kalibr camchain or a synthgen rig file, cam0 first, each ``T_cam0_from_cam`` checked
    rigid; one SynthgenError line for a file that is neither, a gap in the cameras' numbers, a camera without
    its transform, or a file that mixes the two forms."""
    path = Path(path)
    data = _read_mapping(path)
    names = [str(k) for k in data if KALIBR_CAMERA.fullmatch(str(k))]
    if "cam0" not in names:
        raise SynthgenError(
            f"rig file {path} has no cam0: a rig is a Kalibr camchain or a synthgen rig (cam0, cam1, ... each "
            f"with camera_model, intrinsics, resolution); it has keys {', '.join(map(str, data)) or 'none'}"
        )
    numbers = sorted(int(n[3:]) for n in names)
    if len(numbers) > RIG_CAMERAS:
        raise SynthgenError(f"rig file {path} has {len(numbers)} cameras; synthgen renders up to {RIG_CAMERAS}")
    if numbers != list(range(len(numbers))):
        raise SynthgenError(
            f"rig file {path} numbers its cameras {', '.join(f'cam{n}' for n in numbers)}: they must run "
            "cam0, cam1, ... with none left out (a camchain chains each camera to the one before)"
        )
    entries = {n: data[f"cam{n}"] for n in numbers}
    for n, entry in entries.items():
        if not isinstance(entry, dict):
            raise SynthgenError(f"rig file {path}: cam{n} must be a mapping, not {type(entry).__name__}")
    if CHAIN in entries[0] or "T_cam0_from_cam0" in entries[0]:
        raise SynthgenError(f"rig file {path}: cam0 is the rig's reference and takes no transform of its own")
    chained = [n for n in numbers[1:] if CHAIN in entries[n]]
    direct = [n for n in numbers[1:] if f"T_cam0_from_cam{n}" in entries[n]]
    if chained and direct:
        raise SynthgenError(
            f"rig file {path} mixes Kalibr's {CHAIN} (cam{chained[0]}) and synthgen's T_cam0_from_camN "
            f"(cam{direct[0]}): use one form for the whole rig"
        )
    cameras = [RigCamera("cam0", _from_kalibr(data, path, "cam0"), np.eye(4))]
    for n in numbers[1:]:
        key = CHAIN if chained else f"T_cam0_from_cam{n}"
        if key not in entries[n]:
            raise SynthgenError(
                f"rig file {path}: cam{n} has no {key}, where it sits on the rig"
                + (
                    f" (each camera from cam1 on chains to the one before it, as cam{chained[0]} does)"
                    if chained
                    else ""
                )
            )
        T = _transform(entries[n][key], f"rig file {path}: cam{n}'s {key}")
        if chained:  # T_cn_cnm1 takes cam(n-1) coordinates to cam(n)'s: cam0 <- cam(n-1) <- cam(n)
            T = check_rigid(cameras[-1].T_cam0_from_cam @ np.linalg.inv(T), f"rig file {path}: T_cam0_from_cam{n}")
        cameras.append(RigCamera(f"cam{n}", _from_kalibr(data, path, f"cam{n}"), T))
    return tuple(cameras)
