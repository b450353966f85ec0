"""Pose sources: a photogrammetry project's photos as shots (name, pose, lens), for rendering the
mesh through each real photo's calibrated camera.

``read_poses`` tells the source from its content: an OpenSfM ``reconstruction.json``, an
OpenDroneMap project or submodel directory, Pix4D's ``*_calibrated_camera_parameters.txt``, a COLMAP
sparse model (directory, or one of its files), a poses CSV (``csvfile``), or a folder of drone photos
placed by their own GPS and gimbal tags (``photos``: no SfM; it needs the mesh's CRS, ``Placement``).
One module reads each; ``common`` holds what they share. Readers know nothing of the mesh: when a source may be in more
than one frame (ODM), or to check the one it has, ``read_poses`` measures how its sparse points sit
on the mesh and takes the frame they fit.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from synthgen.errors import SynthgenError
from synthgen.mesh.raycast import RayCaster
from synthgen.poses.sfm.colmap import is_model, read_colmap
from synthgen.poses.sfm.common import Frame, Reconstruction, Shot, identity_frame, in_frame
from synthgen.poses.sfm.csvfile import header, read_csv
from synthgen.poses.sfm.odm import is_project, read_odm
from synthgen.poses.sfm.opensfm import is_reconstruction, load_json, read_opensfm
from synthgen.poses.sfm.photos import Placement, is_photo_folder, read_photo_folder
from synthgen.poses.sfm.pix4d import find_parameters, is_parameters, read_pix4d

__all__ = ["Fit", "Placement", "Reconstruction", "Shot", "frame_fit", "read_poses"]

FIT_TOLERANCE_M = 1.0  # sparse points this close (vertically) to the surface count as on it
FIT_FRACTION = 0.5  # a frame fits when at least this share of the points is on the surface
FIT_SAMPLE = 20_000  # points measured at most (a seeded sample): the figure settles long before
COLMAP_FILES = {f"{n}{e}" for n in ("cameras", "images", "points3D") for e in (".txt", ".bin")}
EXPECTED = (
    "an OpenSfM reconstruction.json, an OpenDroneMap project directory (opensfm/reconstruction.json), "
    "a Pix4D *_calibrated_camera_parameters.txt, a COLMAP sparse model (cameras + images .txt or .bin) "
    "a poses CSV (image, width, height, fx, fy, cx, cy, T00..T33) "
    "or a folder of drone photos (*.jpg with EXIF GPS and DJI XMP gimbal angles)"
)


@dataclass(frozen=True)
class Fit:
    """How a reconstruction's sparse points sit on the mesh, in one frame."""

    frame: str
    points: int  # measured
    on_mesh: float  # share with surface straight above or below
    within: float  # share within FIT_TOLERANCE_M of it, vertically
    median_m: float  # median |vertical distance| of those on the mesh (NaN if none)

    @property
    def fits(self) -> bool:
        return self.within >= FIT_FRACTION

    def line(self) -> str:
        return (
            f"{self.frame}: {self.within:.0%} of {self.points} sparse points within {FIT_TOLERANCE_M:g} m of the "
            f"mesh (median |dz| {self.median_m:.2f} m, {self.on_mesh:.0%} above or below it)"
        )


def frame_fit(points: np.ndarray, caster: RayCaster, mesh_offset: np.ndarray, frame: str) -> Fit:
    """The fit of world points (mesh coordinates) to the surface the caster holds (local = world - offset)."""
    pts = np.asarray(points, dtype=np.float64)
    if len(pts) > FIT_SAMPLE:
        pts = pts[np.random.default_rng(0).choice(len(pts), FIT_SAMPLE, replace=False)]
    local = pts - np.asarray(mesh_offset, dtype=np.float64)
    dz = np.abs(local[:, 2] - caster.surface_height(local[:, :2]))
    hit = np.isfinite(dz)
    return Fit(
        frame,
        len(pts),
        float(hit.mean()),
        float((dz[hit] <= FIT_TOLERANCE_M).sum() / len(pts)),
        float(np.median(dz[hit])) if hit.any() else float("nan"),
    )


def _detect(path: Path, placement: Placement | None) -> tuple[Reconstruction, tuple[Frame, ...]]:
    """The source at ``path`` read in its own frame, and the frames it may be in."""
    if not path.exists():
        raise SynthgenError(f"pose source {path} does not exist; expected {EXPECTED}")
    if path.is_file() and path.name in COLMAP_FILES:
        path = path.parent
    if path.is_file() and path.parent.name in ("opensfm", "undistorted"):
        project = path.parent.parent if path.parent.name == "opensfm" else path.parent.parent.parent
        if is_project(project) and (project / "odm_georeferencing").is_dir():
            return read_odm(project, path)
    if path.is_dir():
        if is_project(path):
            return read_odm(path)
        model = next((m for m in (path, path / "sparse" / "0", path / "sparse") if is_model(m)), None)
        if model is not None:  # a model folder, or a COLMAP project (images/, sparse/0/)
            root = path if model != path else path.parent.parent
            return read_colmap(model, root / "images"), (identity_frame("the model's frame"),)
        params = find_parameters(path)
        if params is not None:
            return read_pix4d(params), (identity_frame("output coordinates minus _offset.xyz"),)
        if (path / "reconstruction.json").is_file():
            path = path / "reconstruction.json"
        elif is_photo_folder(path):
            return read_photo_folder(path, placement), (identity_frame("the mesh's CRS"),)
        else:
            raise SynthgenError(f"pose source {path} is a directory holding none of: {EXPECTED}")
    if is_reconstruction(load_json(path)):
        return read_opensfm(path, path.parent / "images"), (identity_frame("the reconstruction's frame"),)
    if is_parameters(path):
        return read_pix4d(path), (identity_frame("output coordinates minus _offset.xyz"),)
    if header(path) is not None:
        return read_csv(path), (identity_frame("the CSV's frame"),)
    raise SynthgenError(f"cannot tell what pose source {path} holds; expected {EXPECTED}")


def read_poses(
    path: str | Path,
    mesh_caster: RayCaster | None = None,
    mesh_offset: np.ndarray | None = None,
    report: bool = True,
    placement: Placement | None = None,
) -> Reconstruction:
    """The shots of a pose source, in the mesh's coordinates.

    ``mesh_caster`` holds the mesh as loaded (recentred: world = local + ``mesh_offset``). With it,
    a source with sparse points is checked against the mesh: each frame it may be in is measured
    (printed to stderr) and, of those that fit, the one its points sit closest to is taken; none
    fitting is an error naming the figures. Without it, a source in more than one frame is refused.
    ``report=False`` keeps the fits off stderr (a job's workers read the source again).
    ``placement``: how a photo folder's GPS positions map onto the mesh (its CRS and altitude settings);
    any of those settings given with another source is refused.
    """
    path = Path(path)
    asked = placement.asked() if placement is not None else []
    if asked and not is_photo_folder(path):
        raise SynthgenError(
            f"{', '.join(asked)} place a photo folder's GPS positions; pose source {path} is not a folder of photos"
        )
    rec, frames = _detect(path, placement)
    if mesh_caster is None or not len(rec.points):
        if len(frames) > 1:
            raise SynthgenError(
                f"{rec.source} may be in {len(frames)} frames ({'; '.join(f.name for f in frames)}): "
                "give the mesh so its sparse points can choose"
            )
        return in_frame(rec, frames[0])
    offset = np.zeros(3) if mesh_offset is None else mesh_offset
    fits = []
    for frame in frames:
        moved = in_frame(rec, frame)
        fit = frame_fit(moved.points, mesh_caster, offset, frame.name)
        if report:
            print(f"{rec.source}: {fit.line()}", file=sys.stderr)
        fits.append((fit, moved))
    good = [(fit, moved) for fit, moved in fits if fit.fits]
    if not good:
        raise SynthgenError(
            f"{rec.source} does not fit the mesh in any frame it may be in "
            f"(needs {FIT_FRACTION:.0%} of its sparse points within {FIT_TOLERANCE_M:g} m): "
            + "; ".join(fit.line() for fit, _ in fits)
        )
    fit, moved = min(good, key=lambda fm: fm[0].median_m)  # frames a degree apart may both "fit": the closest wins
    if report:
        print(f"{rec.source}: using {fit.frame}", file=sys.stderr)
    return moved
