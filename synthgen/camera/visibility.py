"""Does a pose see only mesh? Cheap ray casts before rendering, and the check of the rendered depth.

Rejecting a pose here costs a few thousand rays; rejecting it after rendering costs a frame.
The full-resolution check of the rendered depth stays authoritative (``depth_is_valid``).
"""

from __future__ import annotations

import functools

import numpy as np

from synthgen.camera.model import Intrinsics, border_and_grid_pixels, rays_through
from synthgen.camera.pose import Pose
from synthgen.mesh.raycast import RayCaster

# A Cycles Z pass holds 1e10 where a pixel sees background; anything this far is "no mesh".
BACKGROUND_DEPTH = 1e9
PRECHECK_STRIDE = 16  # interior grid spacing of the pre-check, pixels


@functools.lru_cache(maxsize=8)
def _precheck_rays(intr: Intrinsics, stride: int) -> np.ndarray:
    """Camera-frame rays of the pre-check's pixels: the same for every candidate of a job."""
    us, vs = border_and_grid_pixels(intr.width, intr.height, stride)
    rays = rays_through(intr, us, vs)
    rays.setflags(write=False)
    return rays


def sees_only_mesh(caster: RayCaster, pose: Pose, intr: Intrinsics, stride: int = PRECHECK_STRIDE) -> bool:
    """True when every border pixel and an interior grid of pixels hits the mesh."""
    return camera_sees_only_mesh(caster, pose.T_local_from_cam, intr, stride)


def camera_sees_only_mesh(
    caster: RayCaster, T_local_from_cam: np.ndarray, intr: Intrinsics, stride: int = PRECHECK_STRIDE
) -> bool:
    """``sees_only_mesh`` for a bare 4x4 pose (OpenCV camera axes, the caster's frame)."""
    dirs_cam = _precheck_rays(intr, stride)
    R, t = T_local_from_cam[:3, :3], T_local_from_cam[:3, 3]
    dirs = dirs_cam @ R.T
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    origins = np.broadcast_to(t, dirs.shape)
    if not caster.hits(origins[:4], dirs[:4]).all():  # the corners fail first when anything does
        return False
    return bool(caster.hits(np.ascontiguousarray(origins[4:]), dirs[4:]).all())


def depth_is_valid(depth: np.ndarray) -> bool:
    """A rendered depth map is usable when every pixel is finite, positive and not background."""
    return bool(np.isfinite(depth).all() and (depth > 0).all() and (depth < BACKGROUND_DEPTH).all())


def surface_depth(depth: np.ndarray) -> np.ndarray:
    """Planar depth with 0 where the ray left the mesh (readers and the trainer treat 0 as invalid): how a
    flight's twins and a sequence's frames store depth, since neither redraws a frame that sees past the mesh."""
    return np.where(np.isfinite(depth) & (depth > 0) & (depth < BACKGROUND_DEPTH), depth, 0.0).astype(np.float32)
