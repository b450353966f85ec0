"""An OpenDroneMap project (or split-merge submodel) directory: its OpenSfM reconstruction and the
candidate frames its textured model may be in.

Layout (ODM's opendm/types.py ODM_Tree): ``images/``, ``opensfm/reconstruction.json``,
``opensfm/undistorted/reconstruction.json`` (+ ``undistorted/images/``),
``opensfm/geocoords_transformation.txt`` and ``odm_georeferencing/coords.txt``. A shot's photo is
``images/<shot>`` beside the original reconstruction, and ``opensfm/undistorted/images/<shot>.tif``
beside the undistorted one (OpenSfM adds its ``undistorted_image_format`` to the name; ODM sets tif);
a project without ``images/`` (a split-merge submodel that kept only its undistorted photos) is read
through the undistorted reconstruction.

- ``geocoords_transformation.txt`` (OpenSfM's export_geocoords ``_get_transformation``): 4 rows of
  4 numbers, UTM = A x_topocentric + b, A's columns the projected images of the topocentric unit
  vectors: the grid rotation times UTM's point scale (``common.in_frame`` says how poses take it).
- ``coords.txt``: a CRS line ("WGS84 UTM 32N"), then the easting and northing the ``_geo`` outputs
  are relative to.

Which frame the mesh is in depends on the ODM version, so every frame the files allow is offered:
the reconstruction as written (current ODM runs ``export_geocoords --reconstruction --offset-x/y``
and keeps the topocentric one as ``reconstruction.topocentric.json``, stages/run_opensfm.py), UTM
minus coords.txt (what current ODM's ``_geo`` models are relative to), and UTM minus the
transformation's own origin b (split-merge submodels of some older versions), and UTM itself (a
mesh exported in absolute coordinates).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from synthgen.errors import SynthgenError
from synthgen.poses.sfm.common import Frame, Reconstruction, identity_frame, numbers
from synthgen.poses.sfm.opensfm import is_undistorted, read_opensfm


def is_project(d: Path) -> bool:
    return d.is_dir() and any((d / "opensfm" / sub / "reconstruction.json").is_file() for sub in ("", "undistorted"))


def geocoords(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(A, b) of geocoords_transformation.txt; its last row must be 0 0 0 1."""
    lines = [ln for ln in path.read_text(errors="replace").splitlines() if ln.strip()]
    if len(lines) != 4:
        raise SynthgenError(f"{path} must hold a 4x4 matrix (4 rows of 4 numbers), got {len(lines)} rows")
    M = np.array([numbers(ln, 4, f"{path} row {i + 1}") for i, ln in enumerate(lines)])
    if not np.allclose(M[3], [0, 0, 0, 1]):
        raise SynthgenError(f"{path}: the last row must be 0 0 0 1, got {M[3].tolist()}")
    return M[:3, :3], M[:3, 3]


def coords_offset(path: Path) -> np.ndarray:
    """The easting, northing on coords.txt's second line, as a 3-vector (height 0)."""
    lines = [ln for ln in path.read_text(errors="replace").splitlines() if ln.strip()]
    if len(lines) < 2:
        raise SynthgenError(f"{path} must hold a CRS line and an 'easting northing' line")
    e, n = numbers(lines[1], 2, f"{path} line 2 (easting northing)")
    return np.array([e, n, 0.0])


def reconstruction_file(d: Path) -> tuple[Path, Path]:
    """(reconstruction.json, images folder): the original one with the project's photos, or the
    undistorted one with its undistorted images when only those exist (an ``images/`` folder that holds no
    file, as ODM's ``--optimize-disk-space`` or a move leaves it, is no photos)."""
    original, undistorted = d / "opensfm" / "reconstruction.json", d / "opensfm" / "undistorted" / "reconstruction.json"
    photos = d / "images"
    has_photos = photos.is_dir() and any(p.is_file() for p in photos.iterdir())
    if original.is_file() and (has_photos or not undistorted.is_file()):
        return original, photos
    return undistorted, d / "opensfm" / "undistorted" / "images"


def read_odm(d: Path, chosen: Path | None = None) -> tuple[Reconstruction, tuple[Frame, ...]]:
    """The project's shots in the reconstruction's own frame, and the frames the mesh may be in
    (``chosen``: one of its reconstruction files, named by the user, instead of the default one)."""
    path, images = reconstruction_file(d)
    if chosen is not None and chosen.resolve() != path.resolve():
        path = chosen
        images = d / "opensfm" / "undistorted" / "images" if is_undistorted(chosen) else d / "images"
    topocentric = d / "opensfm" / "reconstruction.topocentric.json"
    transformation = d / "opensfm" / "geocoords_transformation.txt"
    coords = d / "odm_georeferencing" / "coords.txt"
    if (
        topocentric.is_file()
        and transformation.is_file()
        and path.name == "reconstruction.json"
        and path.parent.name == "opensfm"
    ):
        path = topocentric  # transform the topocentric poses ourselves: rotations stay orthonormal
    rec = read_opensfm(path, images, f"odm {d} ({path.relative_to(d)})")
    moved_here = path == topocentric and transformation.is_file()
    frames = [] if moved_here else [identity_frame(f"{path.relative_to(d)} as written")]
    if transformation.is_file():
        A, b = geocoords(transformation)
        if coords.is_file():
            frames.append(Frame("UTM minus odm_georeferencing/coords.txt", A, b - coords_offset(coords)))
        frames.append(Frame("UTM minus the geocoords transformation's origin", A, np.zeros(3)))
        frames.append(Frame("UTM", A, b))
    return rec, tuple(frames)
