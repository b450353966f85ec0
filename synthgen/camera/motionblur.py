"""Motion blur that keeps depth at the exposure's middle instant: the render stays at the reference pose,
and the host integrates the linear image over the exposure along the flow the camera's motion gives
each pixel (the flow-based motion blur of TartanAir's tools, with the camera model and the motion here).

For a pixel p of depth z_p (planar, along its lens ray r_p with z = 1), its point X_p = z_p r_p in the
camera frame of its own instant t_p (the reference instant, 0, for a global shutter; row r's time
``motion.row_times_s(H, readout)[r]`` for a rolling shutter, whose rows the render takes each from its
own pose) is, in the reference camera frame, T_ref_from_cam(t_p) X_p. At the exposure's tap k, at time
t_p + tau_k, the camera sees it at q_k(p) = project(T_ref_from_cam(t_p + tau_k)^-1 T_ref_from_cam(t_p) X_p)
through the full lens model (``Intrinsics.project``'s formulas, in float32: about 1e-4 px at 640 px),
displaced by d_k(p) = q_k(p) - p. What pixel p
sees at that instant is then, to first order, what the render shows at p - d_k(p), so the blurred
linear image is

    B(p) = 1/N sum_k I(p - d_k(p)),   tau_k = (k + 1/2) T / N - T / 2,  k = 0 .. N - 1,

the midpoint rule of the box average over the exposure [-T/2, T/2] (each tap stands for a 1/N of it,
so a step edge spreads over exactly the streak length, not (N + 1) / N of it). The taps are read by
bilinear interpolation (``cv2.remap``, borders replicated), which adds the blur of any sub-pixel
resampling (a variance of about 1/6 px^2 across the streak). N = ``taps_for`` the longest streak:
ceil(max streak px) + 1, so that consecutive taps are at most a pixel apart, at least 2 and at most
``MAX_TAPS``; the streak of a pixel is |q(T/2) - q(-T/2)|, the distance between where its point is
seen at the start and at the end of the exposure.

Where a pixel sees no surface (depth 0 or NaN; ``records`` gives background as 0, while a background
depth of 1e10 passed here would blur as the far point it stands for) nothing is known of its point: it
is left unblurred (d = 0). The approximation is a first-order one: it assumes the flow is the same
over a streak, so it is wrong within a streak of a depth discontinuity (an occluding edge smears what
is in front over what is behind symmetrically, and a disoccluded region shows nothing the render did
not see) and where parallax changes along a streak; on a smooth surface it is exact up to the change
of flow along the streak.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from synthgen.camera.model import Intrinsics, _distort, rays_through
from synthgen.camera.motion import FrameMotion, row_times_s

MAX_TAPS = 64  # taps of the longest streaks: 64 px and longer get 64 taps, more than a pixel apart
MIN_TAPS = 2


@dataclass(frozen=True)
class BlurResult:
    """The blurred linear image and the streak lengths (px) of the valid pixels."""

    image: np.ndarray
    streak_px: np.ndarray  # (M,) over the pixels with a surface
    taps: int

    def record(self) -> dict[str, float | int]:
        """What a sample's JSON says of its blur: median and max streak over valid pixels, and the taps."""
        s = self.streak_px
        return {
            "median": float(np.median(s)) if len(s) else 0.0,
            "max": float(s.max()) if len(s) else 0.0,
            "taps": self.taps,
        }


@functools.lru_cache(maxsize=4)
def _grid(intr: Intrinsics) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(H, W, 3) float32 z = 1 rays through every pixel centre (x, y, 1), and the centres' u and v (H, W
    float32 each); read-only, shared by every frame of the camera."""
    us, vs = np.meshgrid(np.arange(intr.width, dtype=np.float64), np.arange(intr.height, dtype=np.float64))
    rays = rays_through(intr, us.ravel(), vs.ravel()).reshape(intr.height, intr.width, 3).astype(np.float32)
    grid = (rays, us.astype(np.float32), vs.astype(np.float32))
    for a in grid:
        a.setflags(write=False)
    return grid


def valid_depth(depth: np.ndarray) -> np.ndarray:
    """Where a planar depth map sees a surface: positive and finite (the callers pass depth with 0 where
    there is none: ``visibility.surface_depth``, background included)."""
    d = np.asarray(depth)
    with np.errstate(invalid="ignore"):
        return np.isfinite(d) & (d > 0)


def _sources(depth: np.ndarray, intr: Intrinsics) -> tuple[np.ndarray, np.ndarray]:
    """(H, W, 3) float32 (x, y, 1 / z) of every pixel's point z (x, y, 1) in its own camera frame (1 / z
    = 0 where there is no surface), and where there is one."""
    valid = valid_depth(depth)
    rays, _, _ = _grid(intr)
    src = rays.copy()
    with np.errstate(divide="ignore"):
        src[:, :, 2] = np.where(valid, np.float32(1.0) / np.where(valid, depth, 1.0).astype(np.float32), 0.0)
    return src, valid


def _row_matrices(motion: FrameMotion, row_t_s: np.ndarray, tau_s: float, K: np.ndarray | None) -> np.ndarray:
    """(R, 3, 4) per row the map of (x, y, 1 / z) (and an implicit 1) to (X, Y, Z) / z in the camera at
    time row_t_s + tau_s (times K for a pinhole: to (u Z, v Z, Z) / z): the point z (x, y, 1) of the row's
    camera at row_t_s is T_tap_from_row (x, y, 1, 1 / z) z, T_tap_from_row = T_ref_from_tap^-1 T_ref_from_row."""
    T_row = motion.T_ref_from_cam_at(row_t_s)
    T_tap = motion.T_ref_from_cam_at(row_t_s + tau_s)
    M = (np.linalg.inv(T_tap) @ T_row)[:, :3]
    if K is not None:
        M = K[None] @ M
    return M[:, :, [0, 1, 3, 2]]  # columns for x, y, 1 / z, then the constant (the ray's z = 1)


def _project(
    src: np.ndarray, valid: np.ndarray, intr: Intrinsics, M: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(u, v, ok), H x W each: where each pixel's point is seen (float32), and whether it is (not where
    there is no surface or behind the camera). Points are moved a streak from where the image sees them,
    so within the lens model's domain (the camera refuses lenses that fold inside the image); a streak
    reaching past a fold just outside the image is not looked for."""
    import cv2

    h, w = valid.shape
    if len(M) == 1:
        q = cv2.transform(src.reshape(-1, 1, 3), M[0]).reshape(h, w, 3)
    else:
        q = np.empty_like(src)
        for r in range(h):  # each row from its own camera
            q[r] = cv2.transform(src[r].reshape(-1, 1, 3), M[r]).reshape(w, 3)
    with np.errstate(divide="ignore", invalid="ignore"):
        ok = valid & (q[:, :, 2] > 0)
        inv = np.float32(1.0) / q[:, :, 2]
        u = q[:, :, 0] * inv
        v = q[:, :, 1] * inv
        if not intr.is_pinhole:  # the camera model's own formulas (float32 in, float32 out)
            u, v = _distort(intr.distortion, u, v)
            u = u.astype(np.float32, copy=False)
            v = v.astype(np.float32, copy=False)
            u *= np.float32(intr.fx)
            u += np.float32(intr.cx)
            v *= np.float32(intr.fy)
            v += np.float32(intr.cy)
        ok &= np.isfinite(u + v)
    return u, v, ok


def _seen_after(
    depth: np.ndarray, intr: Intrinsics, motion: FrameMotion, readout_s: float | None
) -> Callable[[float], tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """tau_s -> (u, v, ok) of ``_project``: where each pixel's point (its depth along its lens ray, in the
    camera of its row's instant; every row at the reference instant without ``readout_s``) is seen by the
    camera ``tau_s`` after that instant."""
    src, valid = _sources(depth, intr)
    row_t = row_times_s(intr.height, readout_s) if readout_s else np.zeros(1)
    K = intr.K if intr.is_pinhole else None
    return lambda tau_s: _project(src, valid, intr, _row_matrices(motion, row_t, tau_s, K))


def seen_at(
    depth: np.ndarray, intr: Intrinsics, motion: FrameMotion, tau_s: float, readout_s: float | None = None
) -> np.ndarray:
    """(H, W, 2) where each pixel's point (its depth along its lens ray, in the camera of its row's instant)
    is seen by the camera ``tau_s`` after that instant; NaN where it is not (see ``_project``)."""
    u, v, ok = _seen_after(depth, intr, motion, readout_s)(tau_s)
    out = np.stack([u, v], axis=-1)
    out[~ok] = np.nan
    return out


def taps_for(streak_px: float) -> int:
    """Taps for a longest streak: at most a pixel apart, within [MIN_TAPS, MAX_TAPS]."""
    if not math.isfinite(streak_px):
        return MAX_TAPS
    return int(min(MAX_TAPS, max(MIN_TAPS, math.ceil(streak_px) + 1)))


def motion_blur(
    linear: np.ndarray,
    depth: np.ndarray,
    intr: Intrinsics,
    motion: FrameMotion,
    exposure_s: float,
    readout_s: float | None = None,
) -> BlurResult:
    """Blur the HxWxC float32 linear image ``linear`` over an exposure of ``exposure_s`` centred on each
    row's instant (see the module's docstring); ``depth``: the frame's planar depth (each row's from its
    own pose where ``readout_s`` is given). Returns a new float32 image."""
    import cv2  # here: the settings read camfx, which reads this module, before OpenCV is needed

    h, w = intr.height, intr.width
    if linear.shape[:2] != (h, w) or np.shape(depth) != (h, w):
        raise ValueError(f"image {linear.shape[:2]} and depth {np.shape(depth)} must be the camera's {h} x {w}")
    seen = _seen_after(depth, intr, motion, readout_s)
    _, us, vs = _grid(intr)
    u0, v0, ok0 = seen(-exposure_s / 2)
    u1, v1, ok1 = seen(exposure_s / 2)
    ok = ok0 & ok1
    lengths = np.hypot(u1 - u0, v1 - v0)[ok].astype(np.float64)
    image = np.ascontiguousarray(linear, dtype=np.float32)
    if exposure_s <= 0 or not len(lengths):
        return BlurResult(image.copy(), lengths, 1)
    n = taps_for(float(lengths.max()))
    out = np.zeros(image.shape, np.float32)
    for k in range(n):
        u, v, seen_k = seen(((k + 0.5) / n - 0.5) * exposure_s)
        # sample at p - d = 2 p - q where the point is seen; at p itself elsewhere
        mx = np.subtract(2.0 * us, u, dtype=np.float32)
        my = np.subtract(2.0 * vs, v, dtype=np.float32)
        if not seen_k.all():
            np.copyto(mx, us, where=~seen_k)
            np.copyto(my, vs, where=~seen_k)
        out += cv2.remap(image, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).reshape(out.shape)
    out *= np.float32(1.0 / n)
    out[~ok] = image[~ok]  # no surface: the render's own value, exactly
    return BlurResult(out, lengths, n)
