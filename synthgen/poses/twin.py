"""A real flight's shots as a pose source: the mesh rendered through each calibrated photo's camera.

The result is a twin dataset (``kind: "twin"``): for every shot the render, dense planar depth
(0 where the ray leaves the mesh), the real photo when it is found, and how well photo and
render line up. Every shot is rendered; none is rejected.
"""

from __future__ import annotations

import dataclasses
import io
import math
import sys
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import cv2
import numpy as np
from PIL import Image

from synthgen.camera.alignment import align
from synthgen.camera.calibration import CameraCalibration
from synthgen.camera.model import Intrinsics
from synthgen.camera.refine import Photo, Refinement, Round, next_pose
from synthgen.camera.rolling import RollingShutter
from synthgen.camera.visibility import surface_depth
from synthgen.config import RenderConfig, effects_of
from synthgen.dataset.codec import decode_photo, decode_png, eight_bit
from synthgen.dataset.kinds import TWIN, DatasetKind
from synthgen.dataset.members import encoded
from synthgen.errors import SynthgenError
from synthgen.mesh.load import Mesh
from synthgen.mesh.raycast import RayCaster
from synthgen.poses.gsd import gsd_of
from synthgen.poses.sfm import Placement, Reconstruction, Shot, read_poses
from synthgen.poses.sfm.common import PHOTO_FORMATS, PhotoLookup
from synthgen.render.session import Frame
from synthgen.rigid import local_pose
from synthgen.sensors.rig import Capture, Rig, twin_distribution, twin_meta

SUN_ELEVATION_DEG, SUN_AZIMUTH_DEG = 45.0, 180.0  # lit shading of a flight without a sun setting
# A photo's file -> its member: JPEG kept as JPEG; PNG and TIFF (8 or 16 bits) as PNG, lossless at their depth.
PHOTO_SUFFIXES = {
    ".jpg": "photo.jpg",
    ".jpeg": "photo.jpg",
    ".png": "photo.png",
    ".tif": "photo.png",
    ".tiff": "photo.png",
}
JPEG_QUALITY = 95
EXIF_ORIENTATION = 0x0112


@dataclass(frozen=True)
class ShotPose:
    """What the renderer needs of a shot (as of a ``Pose``), and the shot itself."""

    index: int
    attempt: int
    T_local_from_cam: np.ndarray  # 4x4, OpenCV camera axes, mesh's recentred frame
    sun_direction: np.ndarray
    shot: Shot
    intrinsics: Intrinsics  # the shot's own camera, at the job's size
    refinement: Refinement | None = None  # --refine-poses: the rounds so far


def read_flight(config: RenderConfig, mesh: Mesh, caster: RayCaster, report: bool = False) -> Reconstruction:
    """The reconstruction ``config.poses`` names, in the mesh's own coordinates (``caster``: the mesh's);
    ``report``: print how its sparse points fit the mesh (once per job)."""
    assert config.twin.poses is not None
    placement = Placement(
        mesh,
        caster,
        mesh.offset,
        config.placement.crs,
        config.placement.crs_offset,
        config.placement.altitude_reference,
        config.placement.altitude_offset,
        report,
    )
    recon = read_poses(
        config.twin.poses, mesh_caster=caster, mesh_offset=mesh.offset, report=report, placement=placement
    )
    if not recon.shots:
        raise SynthgenError(f"{config.twin.poses}: the reconstruction holds no shots")
    return recon


def _fields(intr: Intrinsics) -> dict[str, Any]:
    return {f.name: getattr(intr, f.name) for f in dataclasses.fields(Intrinsics)}


def _calibration(intr: Intrinsics, name: str) -> CameraCalibration:
    return CameraCalibration(**_fields(intr), source=f"the camera of shot {name}")


def shot_cameras(recon: Reconstruction, width: int | None, height: int | None) -> list[Intrinsics]:
    """Each shot's camera at the size asked (default: the photos' own). Shots may have cameras of their
    own (COLMAP gives every image one by default), but one job renders one image size, and either
    all pinhole or all through a lens model (the renderer's device is chosen for that once)."""
    cameras = [Intrinsics(**_fields(_calibration(s.intrinsics, s.name).resized(width, height))) for s in recon.shots]
    first, name = cameras[0], recon.shots[0].name
    for camera, shot in zip(cameras, recon.shots):
        if (camera.width, camera.height) != (first.width, first.height):
            raise SynthgenError(
                f"{recon.source}: shot {shot.name} is {camera.width}x{camera.height}, shot {name} "
                f"{first.width}x{first.height}; a job renders one size: give --width and --height "
                "(the same aspect ratio for all) or split the reconstruction by camera"
            )
        if camera.is_pinhole != first.is_pinhole:
            raise SynthgenError(
                f"{recon.source}: shot {shot.name} has lens model {camera.distortion.model}, shot "
                f"{name} {first.distortion.model}; split the reconstruction by camera"
            )
    return cameras


def configured(config: RenderConfig, mesh: Mesh) -> RenderConfig:
    """A flight job's settings with its camera and sample count filled in from the reconstruction."""
    recon = read_flight(config, mesh, RayCaster(mesh.vertices, mesh.faces), report=True)
    camera = _calibration(shot_cameras(recon, config.camera.width, config.camera.height)[0], recon.shots[0].name)
    n = len(recon.shots) if config.n == 0 else config.n
    if n > len(recon.shots):
        raise SynthgenError(f"--n {config.n}: {config.twin.poses} holds only {len(recon.shots)} shots")
    photos = [(s, photo_path(s, config)) for s in recon.shots[:n]]
    for shot, path in photos:
        if path is not None:
            check_photo_size(path, shot)
    missing = [s for s, path in photos if path is None]
    if missing:
        print(f"synthgen: warning: {missing_photos(missing, n, config)}", file=sys.stderr)
    return config.replace(n=n, **camera.settings())


def missing_photos(missing: list[Shot], n: int, config: RenderConfig) -> str:
    """The warning for shots without a photo: how many, and where the first one's was looked for."""
    lookup = photo_lookup(missing[0], config)
    where = f"looked for {lookup.tried()}" if lookup is not None else "the source names no folder for its photos"
    return (
        f"{len(missing)} of {n} photos not found (first {missing[0].name}: {where}); those shots are rendered "
        "without a photo" + ("" if config.twin.images else ": give --images DIR")
    )


def photo_lookup(shot: Shot, config: RenderConfig) -> PhotoLookup | None:
    """Where the shot's photo is looked for: in ``--images`` by its name (or its file name, when the name
    has folders), as it is or with a photo format added, when given; else where the source says."""
    if not config.twin.images:
        return shot.lookup
    names = tuple(dict.fromkeys([shot.name, Path(shot.name).name]))
    return PhotoLookup(Path(config.twin.images), names, PHOTO_FORMATS)


def photo_path(shot: Shot, config: RenderConfig) -> Path | None:
    """The shot's photo (a JPEG, PNG or TIFF), where ``photo_lookup`` looks; None when it is not there."""
    if config.twin.images:
        lookup = photo_lookup(shot, config)
        path = lookup.find() if lookup is not None else None
    else:
        path = shot.image
    return path if path is not None and path.is_file() and path.suffix.lower() in PHOTO_SUFFIXES else None


def check_photo_size(path: Path, shot: Shot) -> None:
    """The photo must be its camera's picture: its stored size, or that scaled (within a pixel's rounding).
    Stored, not as an EXIF orientation turns it: SfM tools calibrate the stored pixels."""
    try:
        with Image.open(path) as img:
            w, h = img.size
    except OSError:
        raise SynthgenError(f"cannot read photo {path}") from None
    W, H = shot.intrinsics.width, shot.intrinsics.height
    if abs(w * H - h * W) > max(W, H):
        raise SynthgenError(
            f"photo {path} is {w}x{h} (as stored), but the camera of shot {shot.name} is {W}x{H}: "
            "not this shot's photo, or turned by another tool (synthgen, like OpenSfM and COLMAP, "
            "reads the stored pixels and leaves an EXIF orientation unapplied)"
        )


def exif_orientation(data: bytes) -> int:
    """A photo's EXIF orientation tag (1, as stored, when it has none)."""
    try:
        with Image.open(io.BytesIO(data)) as img:
            return int(img.getexif().get(EXIF_ORIENTATION, 1))
    except (OSError, ValueError):
        return 1


def photo_member(path: Path, intr: Intrinsics) -> tuple[str, bytes, np.ndarray]:
    """(suffix, bytes, RGB pixels at the photo's bit depth) of a photo at the job's size: a JPEG's or PNG's
    own bytes when no resize is needed; a TIFF always as PNG, lossless, 16 bits kept.

    A resize maps pixel centres as K is scaled ((u + 0.5) s - 0.5): INTER_AREA for a reduction. A photo
    with an EXIF orientation is encoded afresh without it, so that no reader turns what the camera
    model describes.
    """
    data = path.read_bytes()
    suffix = PHOTO_SUFFIXES[path.suffix.lower()]
    try:
        rgb = decode_png(data) if suffix == "photo.jpg" else decode_photo(data)
    except SynthgenError as exc:
        raise SynthgenError(f"cannot decode photo {path} ({exc})") from None
    kept = path.suffix.lower() in (".jpg", ".jpeg", ".png")  # a TIFF is always encoded afresh as PNG
    if rgb.shape[:2] == (intr.height, intr.width):
        if kept and exif_orientation(data) == 1:
            return suffix, data, rgb
    else:
        shrink = rgb.shape[1] > intr.width
        rgb = cv2.resize(rgb, (intr.width, intr.height), interpolation=cv2.INTER_AREA if shrink else cv2.INTER_CUBIC)
    if suffix == "photo.png":
        return suffix, encoded({suffix: rgb})[suffix], rgb
    ok, buf = cv2.imencode(".jpg", np.ascontiguousarray(rgb[:, :, ::-1]), [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
    if not ok:
        raise SynthgenError(f"cannot encode photo {path} as JPEG")
    return suffix, buf.tobytes(), decode_png(buf.tobytes())


class TwinSource:
    """The ``PoseSource`` of a flight: shot i is sample i, rendered as it is."""

    kind: ClassVar[DatasetKind] = TWIN
    rejected = 0

    @staticmethod
    def statistics(metas: list[dict[str, Any]]) -> dict[str, Any]:
        """The shots' coverage and their photos' registration (``twin_distribution``)."""
        return twin_distribution(metas)

    @staticmethod
    def configured(config: RenderConfig, mesh: Mesh) -> RenderConfig:
        """A flight's camera and shot count (``configured``)."""
        return configured(config, mesh)

    def __init__(self, config: RenderConfig, mesh: Mesh, rig: Rig | None = None) -> None:
        self.config = config
        self.caster = RayCaster(mesh.vertices, mesh.faces)
        recon = read_flight(config, mesh, self.caster)
        self.shots = recon.shots[: config.n]
        self.cameras = shot_cameras(recon, config.camera.width, config.camera.height)[: config.n]
        self.offset = mesh.offset
        self.rig = config.rig() if rig is None else rig
        self.gsd = gsd_of(config, mesh, self.caster)  # None unless --texture-gsd
        self.rolling = RollingShutter.of(effects_of(config), config.seed)
        self.refine = config.refinement()
        self.refined: dict[int, Refinement] = {}  # a shot's finished refinement, until its frame is encoded
        self._photos: dict[int, Photo | None] = {}  # a refined shot's photo and its features, while it is refined
        el = math.radians(config.render.sun_elevation if config.render.sun_elevation is not None else SUN_ELEVATION_DEG)
        az = math.radians(config.render.sun_azimuth if config.render.sun_azimuth is not None else SUN_AZIMUTH_DEG)
        self.sun = np.array([math.sin(az) * math.cos(el), math.cos(az) * math.cos(el), math.sin(el)])

    @classmethod
    def for_mesh(cls, config: RenderConfig, mesh: Mesh, rig: Rig | None = None) -> TwinSource:
        return cls(config, mesh, rig)

    def first(self, index: int) -> ShotPose:
        shot = self.shots[index]
        T = local_pose(shot.T_world_from_cam, self.offset)
        return ShotPose(index, 0, T, self.sun, shot, self.cameras[index])

    def row_poses(self, pose: ShotPose) -> np.ndarray | None:
        """A shot is a still: its rows move at the sample's drawn velocity (none without ``speed_mps``)."""
        if self.rolling is None:
            return None
        return self.rolling.still(pose.index, pose.T_local_from_cam, pose.intrinsics.height)

    def redo(self, pose: ShotPose, frame: Frame) -> ShotPose | None:
        """With --refine-poses, the shot's next pose until its render lines up with its photo
        (``synthgen.camera.refine``); else None: every shot is rendered once, as it is."""
        if self.refine is None:
            return None
        if pose.index not in self._photos:
            path = photo_path(pose.shot, self.config)
            rgb = None if path is None else eight_bit(photo_member(path, pose.intrinsics)[2])
            self._photos[pose.index] = None if rgb is None else Photo.of(rgb)
        photo = self._photos[pose.index]
        if photo is None:
            return None
        state = pose.refinement or Refinement(pose.T_local_from_cam)
        if not state.final:
            depth = surface_depth(frame.depth)
            this = Round(pose.T_local_from_cam, align(photo.rgb, frame.rgb, depth > 0))
            state, T_next = next_pose(state, this, photo, frame.rgb, depth, pose.intrinsics, self.refine)
            if T_next is not None:
                return dataclasses.replace(pose, attempt=pose.attempt + 1, T_local_from_cam=T_next, refinement=state)
        self.refined[pose.index] = state
        del self._photos[pose.index]
        return None

    def units(self, indices: range) -> Iterator[range]:
        return (range(i, i + 1) for i in indices)

    def encoder(self, pose: ShotPose) -> Callable[[Frame], dict[int, dict[str, bytes]]]:
        ground = float(self.caster.surface_height(pose.T_local_from_cam[None, :2, 3])[0])
        altitude = float(pose.T_local_from_cam[2, 3] - ground) if math.isfinite(ground) else None
        path, intr = photo_path(pose.shot, self.config), pose.intrinsics
        gsd = {} if self.gsd is None else self.gsd.of_view(pose.T_local_from_cam, intr).as_dict()
        refinement = self.refined.pop(pose.index, None)
        refined = {} if refinement is None else refinement.record(self.offset)

        def encode(frame: Frame) -> dict[int, dict[str, bytes]]:
            depth = surface_depth(frame.depth)
            T = pose.T_local_from_cam
            seen = Capture(pose.index, frame, depth, intr, T, self.caster, motion=self.rig.still_motion(pose.index, T))
            members, extra = self.rig.frame_members(seen)
            alignment = None
            if path is not None:
                suffix, data, photo = photo_member(path, intr)
                members[suffix] = data
                alignment = align(eight_bit(photo), frame.rgb, depth > 0).as_dict()
            meta = twin_meta(
                pose.index, pose.shot.name, pose.T_local_from_cam, intr, depth, self.offset, altitude, alignment
            )
            return {pose.index: {**members, **encoded({"json": {**meta, **extra, **gsd, **refined}})}}

        return encode
