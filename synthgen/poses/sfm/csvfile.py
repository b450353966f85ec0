"""A CSV of poses: one row per photo, the columns ``synthgen export`` writes in ``poses.csv``, so
an export reads back and a flight log or any other tool can be written in the same header:

``image`` (or ``rgb``: the photo, relative to the CSV's folder or absolute), ``width``, ``height``,
``fx``, ``fy``, ``cx``, ``cy`` (OpenCV pixel convention), ``T00`` .. ``T33`` (T_world_from_cam,
row-major, OpenCV camera axes, world = the mesh's coordinates), and optionally
``distortion_model`` (none, radtan, equidistant) with ``distortion`` (its coefficients, space
separated, in synthgen's order). Other columns are ignored.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from synthgen.camera.calibration import checked_camera
from synthgen.camera.model import Distortion
from synthgen.errors import SynthgenError
from synthgen.poses.sfm.common import PhotoLookup, Reconstruction, Shot, reconstruction

NAME_COLUMNS = ("image", "rgb")
CAMERA_COLUMNS = ("width", "height", "fx", "fy", "cx", "cy", *(f"T{r}{c}" for r in range(4) for c in range(4)))
LENS_COLUMNS = ("distortion_model", "distortion")


def lens_cells(distortion: Distortion) -> list[str]:
    """The two lens cells of a row (``repr`` of a float reads back as the same float)."""
    return [distortion.model, " ".join(repr(float(c)) for c in distortion.coeffs)]


def header(path: Path) -> list[str] | None:
    """The CSV's column names when it has the pose columns, else None."""
    try:
        with open(path, newline="") as f:
            first = next(csv.reader(f), None)
    except (OSError, UnicodeDecodeError, csv.Error):
        return None
    names = [c.strip() for c in first or []]
    return names if set(CAMERA_COLUMNS) <= set(names) and any(n in names for n in NAME_COLUMNS) else None


def read_csv(path: Path) -> Reconstruction:
    """The rows as shots, exactly as written (the world is whatever frame the rows are in)."""
    source = f"csv {path}"
    names = header(path)
    if names is None:
        raise SynthgenError(
            f"{path} is not a poses CSV: its header must have image (or rgb), {', '.join(CAMERA_COLUMNS[:6])}, T00..T33"
        )
    name_column = next(n for n in NAME_COLUMNS if n in names)
    shots = []
    with open(path, newline="") as f:
        for line, row in enumerate(csv.DictReader(f, skipinitialspace=True), start=2):
            what = f"{source} line {line}"
            try:
                w, h = int(row["width"]), int(row["height"])
                fx, fy, cx, cy = (float(row[k]) for k in ("fx", "fy", "cx", "cy"))
                T = np.array([float(row[f"T{r}{c}"]) for r in range(4) for c in range(4)]).reshape(4, 4)
                coeffs = tuple(float(c) for c in (row.get("distortion") or "").split())
            except (TypeError, ValueError) as exc:
                raise SynthgenError(f"{what}: {exc}") from None
            if not np.allclose(T[3], [0, 0, 0, 1]) or not np.allclose(T[:3, :3].T @ T[:3, :3], np.eye(3), atol=1e-6):
                raise SynthgenError(f"{what}: T00..T33 must be a rigid transform (rotation, translation, 0 0 0 1)")
            try:
                lens = Distortion((row.get("distortion_model") or "none").strip(), coeffs)
            except SynthgenError as exc:
                raise SynthgenError(f"{what}: {exc}") from None
            photo = Path(row[name_column])
            image = photo if photo.is_absolute() else path.parent / photo
            shots.append(
                Shot(
                    row[name_column],
                    T,
                    checked_camera(w, h, fx, fy, cx, cy, what, lens),
                    image if image.is_file() else None,
                    PhotoLookup(image.parent, (image.name,), ()),
                )
            )
    return reconstruction(source, shots)
