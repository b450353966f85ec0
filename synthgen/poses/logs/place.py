"""Where a logged flight goes on the mesh, and where its camera looks: body poses -> T_world_from_cam.

The mesh's world frame is ENU (``synthgen.poses.logs.frames``); the flight is first turned into ENU/FLU.

- **As logged** (no ``--anchor``): the log's local ENU metres are the mesh's world coordinates (a log and
  a mesh made in one local frame, or a log already turned into the mesh's frame).
- **Georeferenced** (``georeference``): every position, turned from the log's local ENU metres around its
  WGS84 reference (``LoggedFlight.reference_wgs84``) into latitude, longitude and height (exact, through
  ECEF), goes through the mesh's CRS (``synthgen.mesh.geodesy``); the attitudes turn by the grid azimuth of true
  north there (UTM's meridian convergence). Or ``origin_world_m``: the log's local origin put at given mesh
  coordinates, its axes kept.
- **Anchored** (``--anchor X Y [H]``): the log's first position (its take-off) is put at (X, Y) in the mesh's
  world coordinates, on the surface there, or H metres above it; heading and the rest of the motion kept.

``--altitude-offset`` then adds a constant to every height (a known bias of the log's altitude datum).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from synthgen.errors import SynthgenError
from synthgen.poses.logs.flight import LoggedFlight
from synthgen.poses.logs.frames import wgs84_of_enu

SurfaceHeight = Callable[[np.ndarray], np.ndarray]  # (N, 2) world xy -> (N,) world z of the surface, NaN off it
# (lat deg, lon deg, alt m) arrays -> (N, 3) the mesh's world coordinates (synthgen.mesh.geodesy.mesh_from_wgs84)
MeshFromWgs84 = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]


@dataclass(frozen=True)
class Georeference:
    """How WGS84 positions land on a georeferenced mesh: ``to_world`` (through the mesh's CRS), and the grid
    azimuth of true north at the log's reference (degrees clockwise from the CRS's grid north), which turns
    the log's ENU axes (true north) into the grid's."""

    to_world: MeshFromWgs84
    true_north_grid_azimuth_deg: float
    crs: str = ""


@dataclass(frozen=True)
class Placement:
    anchor: tuple[float, ...] | None = None  # (X, Y) or (X, Y, H): mesh world coordinates, H metres
    altitude_offset_m: float = 0.0
    origin_world_m: tuple[float, float, float] | None = None  # georeferenced: the log's origin on the mesh
    georeference: Georeference | None = None  # georeferenced through the mesh's CRS (every position)

    def validate(self) -> None:
        if self.anchor is not None and len(self.anchor) not in (2, 3):
            raise SynthgenError(f"--anchor takes X Y or X Y H, got {len(self.anchor)} numbers")
        if self.anchor is not None and not all(math.isfinite(v) for v in self.anchor):
            raise SynthgenError(f"--anchor: not a finite number in {list(self.anchor)}")
        if self.anchor is not None and self.origin_world_m is not None:
            raise SynthgenError("--anchor places a flight flown elsewhere; a georeferenced one is placed already")

    def record(self) -> str:
        if self.anchor is not None:
            return "anchored"
        if self.georeference is not None:
            return f"georeferenced ({self.georeference.crs})" if self.georeference.crs else "georeferenced"
        return "georeferenced" if self.origin_world_m is not None else "as logged"


def distance_to_extent_m(xy: np.ndarray, bounds: np.ndarray) -> np.ndarray:
    """(N, 2) points -> (N,) horizontal distance to the rectangle ``bounds[:, :2]`` ([[xmin, ymin], [xmax,
    ymax]]); 0 inside it."""
    lo, hi = bounds[0, :2], bounds[1, :2]
    d = np.maximum(np.maximum(lo - xy, xy - hi), 0.0)
    return np.hypot(d[:, 0], d[:, 1])


def place_flight(
    flight: LoggedFlight,
    T_body_from_cam: np.ndarray,
    placement: Placement,
    surface: SurfaceHeight,
    bounds_world: np.ndarray,
) -> np.ndarray:
    """(N, 4, 4) T_world_from_cam (OpenCV camera axes, the mesh's world coordinates) at ``flight.times_s``.

    ``T_body_from_cam``: a fixed mount (4, 4), or one per pose (N, 4, 4) (a gimbal), body FLU."""
    placement.validate()
    f = flight.in_enu_flu()
    p = np.array(f.position_world_m, dtype=np.float64, copy=True)
    R_world_from_enu = np.eye(3)
    if placement.georeference is not None and placement.anchor is None:
        ref = f.reference_wgs84
        if ref is None:
            raise SynthgenError(
                f"{flight.path}: the log has no WGS84 reference (a ULog's ref_lat/ref_lon, or a global position) "
                "to place it on the georeferenced mesh: give --anchor X Y [H]"
            )
        lat, lon, alt = wgs84_of_enu(p, ref.lat_deg, ref.lon_deg, ref.alt_m)
        p = np.asarray(placement.georeference.to_world(lat, lon, alt), dtype=np.float64).reshape(-1, 3)
        gamma = math.radians(placement.georeference.true_north_grid_azimuth_deg)
        c, s = math.cos(gamma), math.sin(gamma)
        R_world_from_enu = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])  # Rz(-gamma): north -> azimuth gamma
    elif placement.anchor is not None:
        x, y = placement.anchor[0], placement.anchor[1]
        ground = float(surface(np.array([[x, y]]))[0])
        if not math.isfinite(ground):
            d = float(distance_to_extent_m(np.array([[x, y]]), bounds_world)[0])
            where = f"{d:.1f} m from the mesh's extent" if d > 0 else "over a hole in the mesh"
            raise SynthgenError(f"--anchor {x:g} {y:g} is not over the mesh ({where})")
        height = placement.anchor[2] if len(placement.anchor) == 3 else 0.0
        p += np.array([x, y, ground + height]) - p[0]
    elif placement.origin_world_m is not None:
        p += np.asarray(placement.origin_world_m, dtype=np.float64)
    p[:, 2] += placement.altitude_offset_m
    T_world_from_body = np.zeros((len(p), 4, 4))
    T_world_from_body[:, :3, :3] = R_world_from_enu @ f.R_world_from_body.as_matrix().reshape(-1, 3, 3)
    T_world_from_body[:, :3, 3] = p
    T_world_from_body[:, 3, 3] = 1.0
    return T_world_from_body @ np.asarray(T_body_from_cam, dtype=np.float64)


def check_over_mesh(
    path: str, times_s: np.ndarray, T_world_from_cam: np.ndarray, surface: SurfaceHeight, bounds_world: np.ndarray
) -> None:
    """One SynthgenError line when a frame's camera is not over the mesh, with how far off it is."""
    xy = T_world_from_cam[:, :2, 3]
    off = ~np.isfinite(surface(xy))
    if not off.any():
        return
    d = distance_to_extent_m(xy[off], bounds_world)
    i = int(np.flatnonzero(off)[0])
    far = f"up to {d.max():.1f} m from the mesh's extent" if d.max() > 0 else "over holes in the mesh"
    raise SynthgenError(
        f"flight {path} misses the mesh: {int(off.sum())} of {len(xy)} frames are not over it ({far}; the first "
        f"at t = {times_s[i]:.3f} s, camera at x {xy[i, 0]:.1f} y {xy[i, 1]:.1f}); place it with --anchor X Y [H]"
    )
