"""What a mesh covers seen from above: area, holes, and the highest altitude a whole view fits.

A camera at altitude a sees the ground within k * a of the point below it (k from the lens and
the tilt), so a full view exists only where a disc of that radius fits inside the covered area:
the largest such disc bounds the altitude range users can ask for (a 60 m patch is not seen
whole from 51 m with the paper's lens).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from synthgen.camera.model import Intrinsics, rays_through, rot_x, rot_y
from synthgen.mesh.raycast import RayCaster

GRID_CELLS = 512  # along the longer side


@dataclass(frozen=True)
class Footprint:
    origin: np.ndarray  # (x, y) of the grid's first cell centre, local frame
    cell_m: float
    height: np.ndarray  # (rows, cols) uppermost surface height, NaN where there is none

    @property
    def covered(self) -> np.ndarray:
        return ~np.isnan(self.height)

    @property
    def holes(self) -> np.ndarray:
        """Uncovered cells enclosed by the mesh (not reachable from outside its bounds)."""
        outside = np.pad(~self.covered, 1).astype(np.uint8)
        mask = np.zeros((outside.shape[0] + 2, outside.shape[1] + 2), np.uint8)
        cv2.floodFill(outside, mask, (0, 0), (2,))
        return (outside == 1)[1:-1, 1:-1]

    @property
    def area_m2(self) -> float:
        return float(self.covered.sum()) * self.cell_m**2

    @property
    def hole_fraction(self) -> float:
        holes = int(self.holes.sum())
        return holes / max(holes + int(self.covered.sum()), 1)

    def largest_disc(self) -> tuple[np.ndarray, float]:
        """(centre xy, radius m) of the largest disc inside the covered area."""
        inside = np.pad(self.covered, 1).astype(np.uint8)
        dist = cv2.distanceTransform(inside, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)[1:-1, 1:-1]
        r, c = np.unravel_index(int(np.argmax(dist)), dist.shape)
        centre = self.origin + self.cell_m * np.array([c, r], dtype=float)
        return centre, max(float(dist[r, c]) - 0.5, 0.0) * self.cell_m


def footprint(caster: RayCaster, bounds: np.ndarray, cells: int = GRID_CELLS) -> Footprint:
    """Cast one ray straight down per grid cell over the mesh's horizontal bounds."""
    lo, hi = bounds[0, :2], bounds[1, :2]
    cell = float(max(hi - lo)) / cells
    nx, ny = (np.maximum(np.ceil((hi - lo) / cell), 1)).astype(int)
    origin = lo + cell / 2
    xs, ys = origin[0] + cell * np.arange(nx), origin[1] + cell * np.arange(ny)
    X, Y = np.meshgrid(xs, ys)
    z = caster.surface_height(np.column_stack([X.ravel(), Y.ravel()]))
    return Footprint(origin, cell, z.reshape(ny, nx))


def reach_per_metre(intr: Intrinsics, tilt_deg: float) -> float:
    """Horizontal distance from the point below the camera to the farthest image corner on flat
    ground, per metre of altitude, for the worst tilt within +-tilt about each camera axis."""
    us = np.array([0, intr.width - 1, 0, intr.width - 1], dtype=float)
    vs = np.array([0, 0, intr.height - 1, intr.height - 1], dtype=float)
    corners = rays_through(intr, us, vs)
    worst = 0.0
    t = np.radians(tilt_deg)
    for tx in (-t, t):
        for ty in (-t, t):
            d = corners @ (rot_x(tx) @ rot_y(ty)).T  # camera z is the downward optical axis
            if (d[:, 2] <= 0).any():
                return float("inf")  # a corner looks at or above the horizon
            worst = max(worst, float((np.hypot(d[:, 0], d[:, 1]) / d[:, 2]).max()))
    return worst


def max_full_view_altitude(fp: Footprint, intr: Intrinsics, tilt_deg: float) -> float:
    """The altitude above which no view fits whole anywhere (flat-ground estimate, any heading)."""
    return fp.largest_disc()[1] / reach_per_metre(intr, tilt_deg)
