"""What every pose reader shares: the Shot and Reconstruction it returns, pose algebra, and the
candidate frames a source may be in (chosen later by how its sparse points sit on the mesh).

Every pose is T_world_from_cam with OpenCV camera axes (x right, y down, z forward); the readers
turn each tool's own convention into that and nothing else, so one place handles frames.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from synthgen.camera.model import Intrinsics
from synthgen.errors import SynthgenError


@dataclass(frozen=True)
class Shot:
    """One photo: its name as the source gives it, its pose and lens at the source's image size."""

    name: str
    T_world_from_cam: np.ndarray  # 4x4 float64, OpenCV camera axes
    intrinsics: Intrinsics
    image: Path | None  # the photo, where the source says or its project holds it
    lookup: PhotoLookup | None = None  # where the photo was looked for (None: the source names no place)


@dataclass(frozen=True)
class Reconstruction:
    """Shots sorted by name, and the sparse points (N x 3, world) with their colours (N x 3 uint8)."""

    source: str
    shots: tuple[Shot, ...]
    points: np.ndarray
    colors: np.ndarray


@dataclass(frozen=True)
class Frame:
    """A way the source's coordinates may map onto the mesh's: world = A x + b (A near a rotation)."""

    name: str
    A: np.ndarray
    b: np.ndarray


def identity_frame(name: str) -> Frame:
    return Frame(name, np.eye(3), np.zeros(3))


def world_from_cam(R_cam_from_world: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The 4x4 T_world_from_cam of x_cam = R x_world + t (what OpenSfM and COLMAP store)."""
    T = np.eye(4)
    T[:3, :3] = np.asarray(R_cam_from_world, dtype=np.float64).T
    T[:3, 3] = -T[:3, :3] @ np.asarray(t, dtype=np.float64)
    return T


def rodrigues(v: np.ndarray) -> np.ndarray:
    """Rotation matrix of the axis-angle vector v (angle = |v| radians)."""
    v = np.asarray(v, dtype=np.float64)
    angle = float(np.linalg.norm(v))
    if angle < 1e-15:
        return np.eye(3)
    k = v / angle
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + np.sin(angle) * K + (1.0 - np.cos(angle)) * K @ K


def quaternion_matrix(qw: float, qx: float, qy: float, qz: float) -> np.ndarray:
    """Rotation matrix of a (normalised here) Hamilton quaternion w, x, y, z."""
    q = np.array([qw, qx, qy, qz], dtype=np.float64)
    w, x, y, z = q / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def nearest_rotation(M: np.ndarray) -> np.ndarray:
    """The rotation factor Q of the polar decomposition M = Q S (S symmetric positive definite)."""
    U, _, Vt = np.linalg.svd(M)
    if np.linalg.det(U @ Vt) < 0:
        raise SynthgenError(f"transformation {np.asarray(M).tolist()} mirrors the scene: no camera can follow it")
    return U @ Vt


def in_frame(rec: Reconstruction, frame: Frame) -> Reconstruction:
    """The reconstruction moved by an (almost rigid) affine map world = A x + b.

    Points and camera centres take the map exactly. A camera cannot take a non-rigid A: writing
    A = Q S (polar decomposition), the camera turns by Q and the symmetric rest S (e.g. UTM's point
    scale k ~ 1 +- 4e-4 horizontally, 1 vertically) is left out, which bends its rays by at most
    (largest - smallest eigenvalue of S) / 2 radians, ~0.01 degrees for UTM.
    """
    A, b = np.asarray(frame.A, dtype=np.float64), np.asarray(frame.b, dtype=np.float64)
    Q = nearest_rotation(A)
    shots = []
    for s in rec.shots:
        T = np.eye(4)
        T[:3, :3] = Q @ s.T_world_from_cam[:3, :3]
        T[:3, 3] = A @ s.T_world_from_cam[:3, 3] + b
        shots.append(replace(s, T_world_from_cam=T))
    points = rec.points @ A.T + b if len(rec.points) else rec.points
    return replace(rec, shots=tuple(shots), points=points)


def reconstruction(
    source: str, shots: list[Shot], points: np.ndarray | None = None, colors: np.ndarray | None = None
) -> Reconstruction:
    """A Reconstruction with its shots sorted by name; refuses one without shots or with a name twice."""
    if not shots:
        raise SynthgenError(f"{source} holds no shots (no posed photo to render)")
    names = [s.name for s in shots]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise SynthgenError(f"{source} poses {', '.join(twice[:3])} more than once")
    pts = np.zeros((0, 3)) if points is None else np.asarray(points, dtype=np.float64).reshape(-1, 3)
    cols = np.zeros((len(pts), 3), np.uint8) if colors is None else np.asarray(colors, dtype=np.uint8).reshape(-1, 3)
    return Reconstruction(source, tuple(sorted(shots, key=lambda s: s.name)), pts, cols)


PHOTO_FORMATS = ("tif", "tiff", "jpg", "jpeg", "png")  # what a tool may add to a shot's name (OpenSfM's
# undistorted images: ``<shot>.<undistorted_image_format>``, jpg by default, tif as ODM sets it), in any case


def find_image(folder: Path, name: str, formats: tuple[str, ...] = PHOTO_FORMATS) -> Path | None:
    """``folder/name``, else ``folder/name.<format>`` for the first of ``formats`` there (in any case)."""
    exact = folder / name
    if exact.is_file():
        return exact
    if not formats or not exact.parent.is_dir():
        return None
    for f in formats:  # the usual spellings first: a stat each, no listing
        for spelled in (f, f.upper()):
            if (path := exact.with_name(f"{exact.name}.{spelled}")).is_file():
                return path
    prefix = exact.name + "."
    added: dict[str, Path] = {}
    for p in sorted(exact.parent.iterdir()):  # mixed case (.Tif)
        if p.name.startswith(prefix) and p.is_file():
            added.setdefault(p.name[len(prefix) :].lower(), p)
    return next((added[f] for f in formats if f in added), None)


@dataclass(frozen=True)
class PhotoLookup:
    """Where a shot's photo is looked for: each of ``names`` in ``folder``, as it is, then with one of
    ``formats`` added (``<name>.<format>``, any case)."""

    folder: Path
    names: tuple[str, ...]
    formats: tuple[str, ...] = PHOTO_FORMATS

    def find(self) -> Path | None:
        return next((p for p in (find_image(self.folder, n, self.formats) for n in self.names) if p), None)

    def tried(self) -> str:
        """The names tried and the folder, in words: ``a.JPG or a.JPG.{tif,jpg} (any case) in /x/images``."""
        names = " or ".join(f"{n} or {n}.{{{','.join(self.formats)}}}" if self.formats else n for n in self.names)
        return f"{names}{' (any case)' if self.formats else ''} in {self.folder}"


def look_up(
    folder: Path | None, name: str, formats: tuple[str, ...] = PHOTO_FORMATS
) -> tuple[Path | None, PhotoLookup | None]:
    """(photo, lookup) of shot ``name`` in ``folder`` (None: the source names no folder)."""
    if folder is None:
        return None, None
    lookup = PhotoLookup(folder, (name,), formats)
    return lookup.find(), lookup


def numbers(text: str, count: int, what: str) -> list[float]:
    """Exactly ``count`` numbers from a whitespace-separated line, or an error naming ``what``."""
    try:
        values = [float(v) for v in text.split()]
    except ValueError:
        values = []
    if len(values) != count or not np.isfinite(values).all():
        raise SynthgenError(f"{what} must be {count} numbers, got {text.strip()!r}")
    return values
