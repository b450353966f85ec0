"""Optical flow between two frames of a static scene, from frame a's depth, the camera model and the two poses.

The scene does not move, so the flow is geometry: a pixel of frame a, its planar depth and its lens ray
give the 3-D point it sees; the relative pose puts that point in camera b, whose lens model projects it.

Conventions (``synthgen.camera.model``'s, OpenCV's): pixel centres at integer coordinates, x right, y down,
z forward; poses are 4 x 4 ``T_world_from_cam``; depth is planar (the point's z in its camera frame,
metres) for every lens, the ray of a pixel being the one ``camera.rays_through`` gives for its centre
(z = 1, so planar depth is its scale): the ray the renderer's camera casts there.

- ``flow[v, u] = (du, dv)`` = position in frame b minus position (u, v) in frame a, in pixels of the
  (distorted) images, float32; du to the right, dv down.
- ``mask[v, u]``, uint8: ``VALID`` 0; ``LEAVES`` 1, the point leaves the next image (projects outside
  [-0.5, W - 0.5) x [-0.5, H - 0.5) of frame b, lies behind camera b, or past the angle at which b's lens
  model folds back); ``OCCLUDED`` 2, something in frame b lies in front of it; ``NO_SURFACE`` 3, frame a
  sees no surface there (depth 0, NaN, infinite or background, ``visibility.BACKGROUND_DEPTH``).
- Flow under a mask: 0 for ``NO_SURFACE``; the geometric flow for ``OCCLUDED`` and for ``LEAVES`` where
  the point still has a projection in b (in front of the camera, within the lens model's domain), so
  that out-of-view and occluded motion stays usable (a loss may supervise it, or leave it out by the
  mask); 0 for a point behind camera b or past its lens's fold, which has none. The flow is finite
  everywhere: no NaN to poison a masked loss.

Occlusion test: a point of depth z_b in camera b is occluded when every one of the four pixel centres
around its projection sees a surface nearer than z_b / (1 + tolerance) (no surface counts as infinitely
far). For a planar surface, at any slope, the depth at a point inside the four centres lies between
their smallest and largest depth, so the test flags no visible point of a facet however steeply it is
seen; what is left to the tolerance is float32 (depth stored to 6e-8 relative, the renderer's float32
ray-triangle intersection and this module's float32 arithmetic good to about 1e-6) and concave creases
(a wall meeting the ground, a valley), where the depth between the samples can exceed all four by at
most about the lesser of the two faces' relative depth change per pixel (tan(off-nadir angle) / focal
length for flat ground: 0.2 % at 45 degrees with a 500 px focal length, 1.1 % at 80 degrees).
``OCCLUSION_TOLERANCE`` = 1 % covers both, and still catches an occluder 1 % nearer than the point (a
car of 1.5 m seen from 100 m). The cost is a band of at most a pixel along the silhouette of an occluder
in frame b, where a centre beside the occluder sees past it and the point counts as visible; a
nearest-sample test would instead flag steep, visible ground (several percent per pixel near the horizon).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

import cv2
import numpy as np

from synthgen.camera.model import Distortion, Intrinsics, rays_through
from synthgen.camera.visibility import BACKGROUND_DEPTH

if TYPE_CHECKING:
    from synthgen.sensors.rig import Capture

VALID, LEAVES, OCCLUDED, NO_SURFACE = 0, 1, 2, 3
OCCLUSION_TOLERANCE = 0.01  # relative depth: see the module's docstring
RAY_CACHE = 4  # cameras whose pixel rays are kept (a flight may hold one camera per shot)
FOLD_SAMPLES = 200_001  # radii at which a lens model's fold is looked for (as camera._check_unfolded does)
CHUNK = 32_768  # pixels computed together: temporaries small enough to stay in cache and be reused
BLOCK = np.ones((2, 2), np.uint8)  # the 2 x 2 neighbourhood of the occlusion test


@functools.lru_cache(maxsize=RAY_CACHE)
def _pixel_grid(intr: Intrinsics) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(H * W, 3) float32 rays through every pixel centre, scaled to z = 1 (planar depth is their scale),
    and the centres' u and v (H * W each), row-major; read-only, shared by every frame of the camera."""
    us, vs = np.meshgrid(np.arange(intr.width, dtype=np.float64), np.arange(intr.height, dtype=np.float64))
    rays = rays_through(intr, us.ravel(), vs.ravel()).astype(np.float32)
    grid = (rays, us.ravel().astype(np.float32), vs.ravel().astype(np.float32))
    for a in grid:
        a.setflags(write=False)
    return grid


def _distort_inplace(d: Distortion, x: np.ndarray, y: np.ndarray, r2_limit: float = math.inf) -> np.ndarray | None:
    """Normalised pinhole coordinates (x, y) = (X / Z, Y / Z) -> distorted ones, overwriting x and y;
    returns where r^2 = x^2 + y^2 < ``r2_limit`` (None when the limit is infinite).

    The formulas of ``camera._distort`` (the camera model), rearranged to run in place in few passes
    (the tests hold the two to each other, and both to OpenCV's projection)."""
    if d.model == "none":
        return None
    r2 = x * x
    r2 += y * y
    domain = None if math.isinf(r2_limit) else r2 < r2_limit
    tmp = np.empty_like(x)
    if d.model == "equidistant":
        k1, k2, k3, k4 = d.coeffs
        r = np.sqrt(r2, out=tmp)
        np.maximum(r, 1e-30, out=r)  # theta / r -> 1 on the axis, without a branch
        theta = np.arctan(r)
        t2 = np.multiply(theta, theta, out=r2)
        scale = t2 * k4
        scale += k3
        scale *= t2
        scale += k2
        scale *= t2
        scale += k1
        scale *= t2
        scale += 1.0
        scale *= theta
        scale /= r  # theta_d / r
        x *= scale
        y *= scale
        return domain
    k1, k2, p1, p2, k3, k4, k5, k6 = (tuple(d.coeffs) + (0.0,) * 4)[:8]
    radial = r2 * k3
    radial += k2
    radial *= r2
    radial += k1
    radial *= r2
    radial += 1.0
    if k4 or k5 or k6:
        den = np.multiply(r2, k6, out=tmp)
        den += k5
        den *= r2
        den += k4
        den *= r2
        den += 1.0
        radial /= den
    # x radial + 2 p1 x y + p2 (r^2 + 2 x^2) = x (radial + 2 p1 y + 2 p2 x) + p2 r^2, and
    # y radial + p1 (r^2 + 2 y^2) + 2 p2 x y = y (radial + 2 p1 y + 2 p2 x) + p1 r^2: one shared factor.
    tangential = bool(p1 or p2)
    if tangential:
        radial += np.multiply(y, 2.0 * p1, out=tmp)
        radial += np.multiply(x, 2.0 * p2, out=tmp)
    x *= radial
    y *= radial
    if tangential:
        x += np.multiply(r2, p2, out=tmp)
        y += np.multiply(r2, p1, out=tmp)
    return domain


@functools.lru_cache(maxsize=16)
def fold_r2(d: Distortion) -> float:
    """The squared normalised radius r^2 = (X^2 + Y^2) / Z^2 at which the lens model's radial mapping
    stops growing (inf if it never does before 90 degrees off axis, or for the pinhole).

    Past it the polynomial folds back and would put far-off-axis points inside the image; no pixel
    ray of the camera goes there (``Intrinsics`` refuses a lens that folds inside its image), so a
    point past it leaves the image. The radial part only, as ``camera._check_unfolded`` checks it."""
    if d.model == "none":
        return math.inf
    if d.model == "equidistant":
        a = np.tan(np.linspace(0.0, np.pi / 2, FOLD_SAMPLES)[:-1])
    else:
        a = np.tan(np.radians(89.5)) * np.linspace(0.0, 1.0, FOLD_SAMPLES) ** 3
        d = Distortion("radtan", d.coeffs[:2] + (0.0, 0.0) + d.coeffs[4:])
    x, y = a.copy(), np.zeros_like(a)
    _distort_inplace(d, x, y)
    folds = np.flatnonzero(~(np.diff(x) > 0))
    return float(a[folds[0]] ** 2) if len(folds) else math.inf


def _block_max(depth_b: np.ndarray) -> np.ndarray:
    """(H + 2, W + 2), of which [i, j] for i <= H, j <= W is the largest depth of the pixel centres
    (i - 1 .. i, j - 1 .. j) of frame b, the image's border repeated outwards: the four samples around
    any position in [i - 1, i) x [j - 1, j) (rows x columns); the last row and column are spare. No
    surface (0, NaN) counts as infinitely far, as background (1e10) already is. One full-size array,
    contiguous (its flat index is i (W + 2) + j), dilated in place (a 2 x 2 maximum)."""
    h, w = depth_b.shape
    padded = np.empty((h + 2, w + 2), np.float32)
    inner = padded[1:-1, 1:-1]
    np.copyto(inner, depth_b)
    with np.errstate(invalid="ignore"):
        if not (depth_b > 0).all():
            inner[~(depth_b > 0)] = np.inf  # NaN fails > 0 too
    padded[0, 1:-1] = inner[0]
    padded[-1, 1:-1] = inner[-1]
    padded[:, 0] = padded[:, 1]
    padded[:, -1] = padded[:, -2]
    cv2.dilate(padded, BLOCK, dst=padded, anchor=(0, 0), borderType=cv2.BORDER_REPLICATE)
    return padded


def forward_flow(
    depth_m: np.ndarray,
    intrinsics: Intrinsics,
    T_world_from_cam_a: np.ndarray,
    T_world_from_cam_b: np.ndarray,
    depth_b_m: np.ndarray,
    *,
    intrinsics_b: Intrinsics | None = None,
    tolerance: float = OCCLUSION_TOLERANCE,
) -> tuple[np.ndarray, np.ndarray]:
    """Optical flow from frame a to frame b of a static scene, and why a pixel's flow is not usable.

    ``depth_m``: frame a's planar depth (H x W, metres; 0, NaN, inf or background where no surface), seen
    through ``intrinsics``; ``depth_b_m``: frame b's, seen through ``intrinsics_b`` (default: the same
    camera), for the occlusion test. Poses are 4 x 4 ``T_world_from_cam`` in OpenCV axes.

    Returns ``flow`` (H x W x 2 float32: position in b minus position in a, (du, dv) in pixels of the
    distorted images) and ``mask`` (H x W uint8: ``VALID``, ``LEAVES``, ``OCCLUDED``, ``NO_SURFACE``); what
    the flow holds under each mask, and the occlusion test with its relative ``tolerance``, are set out
    in the module's docstring. Pixel rays are computed once per camera and kept (``RAY_CACHE`` cameras).
    The relative pose is composed in float64, the pixels computed in float32 (1e-4 px of rounding)."""
    intr_b = intrinsics if intrinsics_b is None else intrinsics_b
    h, w = intrinsics.height, intrinsics.width
    depth = np.asarray(depth_m, dtype=np.float32)
    depth_b = np.asarray(depth_b_m, dtype=np.float32)
    if depth.shape != (h, w):
        raise ValueError(f"depth of frame a is {depth.shape}, its camera {h} x {w}")
    if depth_b.shape != (intr_b.height, intr_b.width):
        raise ValueError(f"depth of frame b is {depth_b.shape}, its camera {intr_b.height} x {intr_b.width}")
    T_b_from_a = np.linalg.inv(np.asarray(T_world_from_cam_b, np.float64)) @ np.asarray(T_world_from_cam_a, np.float64)
    # The point of pixel i is d_i (x_i, y_i, 1) for its z = 1 ray: homogeneous (x_i, y_i, 1, 1 / d_i), which
    # one fused affine pass (cv2.transform) takes to (X, Y, Z) / d_i in camera b, or for a pinhole b
    # straight to (u Z, v Z, Z) / d_i: no per-pixel product d_i * ray to form first.
    M = T_b_from_a[:3] if not intr_b.is_pinhole else intr_b.K @ T_b_from_a[:3]
    M = M[:, [0, 1, 3, 2]]
    rays, us, vs = _pixel_grid(intrinsics)
    far = _block_max(depth_b).ravel()  # contiguous: a view
    flow = np.empty((h * w, 2), np.float32)
    mask = np.empty(h * w, np.uint8)
    d = depth.ravel()
    for start in range(0, h * w, CHUNK):  # small temporaries, reused by the allocator and kept in cache
        part = slice(start, start + CHUNK)
        _flow_part(d[part], rays[part], us[part], vs[part], M, intr_b, far, tolerance, flow[part], mask[part])
    return flow.reshape(h, w, 2), mask.reshape(h, w)


def _flow_part(
    d: np.ndarray,
    rays: np.ndarray,
    us: np.ndarray,
    vs: np.ndarray,
    M: np.ndarray,
    intr_b: Intrinsics,
    far: np.ndarray,
    tolerance: float,
    flow: np.ndarray,
    mask: np.ndarray,
) -> None:
    """``forward_flow`` for a run of pixels: their depth, rays and centres in; their flow and mask out."""
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        surface = d > 0
        surface &= d < BACKGROUND_DEPTH  # NaN compares False
        src = rays.copy()
        np.divide(1.0, d, out=src[:, 2])
        q = cv2.transform(src.reshape(-1, 1, 3), M).reshape(-1, 3)
        z_by_d = q[:, 2]  # Z / d: positive in front of camera b
        ok = surface & (z_by_d > 0)
        inv = np.divide(1.0, z_by_d)
        u = q[:, 0] * inv
        v = q[:, 1] * inv
        if not intr_b.is_pinhole:
            domain = _distort_inplace(intr_b.distortion, u, v, fold_r2(intr_b.distortion))
            if domain is not None:
                ok &= domain
            u *= intr_b.fx
            u += intr_b.cx
            v *= intr_b.fy
            v += intr_b.cy
        ok &= np.isfinite(u + v)  # both finite (or |u + v| past float32, 1e38 px)
        inside = ok & (u >= -0.5)
        inside &= u < intr_b.width - 0.5
        inside &= v >= -0.5
        inside &= v < intr_b.height - 0.5
        # The four centres around (u, v) are columns floor(u), floor(u) + 1 (rows likewise): block
        # [floor(v) + 1, floor(u) + 1]; u + 1 > 0 inside, where truncation is floor. Other pixels'
        # indices are clipped and their answers dropped.
        index = np.add(v, 1.0).astype(np.int32)
        index *= intr_b.width + 2
        index += np.add(u, 1.0).astype(np.int32)
        farthest = far.take(index, mode="clip")
        farthest *= np.float32(1.0 + tolerance)
        z = np.multiply(z_by_d, d, out=inv)
        occluded = inside & (z > farthest)
    u -= us  # flow: position in b minus position in a
    v -= vs
    flow[:, 0] = np.where(ok, u, np.float32(0.0))
    flow[:, 1] = np.where(ok, v, np.float32(0.0))
    # bit 0: not inside b's image (or no surface); bit 1: occluded (or no surface): 0, 1, 2 or 3.
    np.bitwise_or((~inside).view(np.uint8), (occluded | ~surface).view(np.uint8) << 1, out=mask)


# The colour wheel's segments: (steps, channel that changes, whether it rises, channel held at 255).
WHEEL_SEGMENTS = (
    (15, 1, True, 0),  # RY: red, green rising to yellow
    (6, 0, False, 1),  # YG: yellow, red falling to green
    (4, 2, True, 1),  # GC: green, blue rising to cyan
    (11, 1, False, 2),  # CB: cyan, green falling to blue
    (13, 0, True, 2),  # BM: blue, red rising to magenta
    (6, 2, False, 0),
)  # MR: magenta, blue falling to red


@functools.lru_cache(maxsize=1)
def colour_wheel() -> np.ndarray:
    """Baker et al.'s flow colour wheel (the Middlebury flow-code's ``makecolorwheel``): 55 RGB colours,
    0..255 (float64), red, yellow, green, cyan, blue, magenta with 15, 6, 4, 11, 13 and 6 steps between
    them, each step the integer ramp 255 i / n of the original."""
    wheel = np.zeros((sum(s[0] for s in WHEEL_SEGMENTS), 3))
    k = 0
    for n, channel, rising, full in WHEEL_SEGMENTS:
        ramp = (255 * np.arange(n)) // n
        wheel[k : k + n, channel] = ramp if rising else 255 - ramp
        wheel[k : k + n, full] = 255
        k += n
    wheel.setflags(write=False)
    return wheel


def flow_to_color(flow: np.ndarray, mask: np.ndarray | None = None, max_flow: float | None = None) -> np.ndarray:
    """H x W x 2 flow -> H x W x 3 uint8 RGB by the Middlebury colour coding (``flowToColor`` /
    ``computeColor`` of Baker et al.'s flow-code): hue is the direction, saturation the length relative
    to ``max_flow`` (default: the longest valid flow; white is no motion, flows longer than ``max_flow``
    are dimmed to 3/4). Pixels whose ``mask`` is not ``VALID``, or whose flow is not finite, are black.

    Directions in image axes (v down): right is red, down yellow-orange, left cyan-blue, up violet.
    Pass one ``max_flow`` for every frame of a sequence to keep its colours comparable."""
    flow = np.asarray(flow, dtype=np.float64)
    if flow.ndim != 3 or flow.shape[2] != 2:
        raise ValueError(f"expected H x W x 2 flow, got shape {flow.shape}")
    known = np.isfinite(flow).all(axis=-1)
    if mask is not None:
        known &= np.asarray(mask) == VALID
    fu = np.where(known, flow[..., 0], 0.0)
    fv = np.where(known, flow[..., 1], 0.0)
    rad = np.hypot(fu, fv)
    scale = max_flow if max_flow is not None else float(rad.max(initial=0.0))
    if not scale > 0:
        scale = 1.0
    fu, fv, rad = fu / scale, fv / scale, rad / scale
    wheel = colour_wheel()
    n = len(wheel)
    fk = (np.arctan2(-fv, -fu) / np.pi + 1.0) / 2.0 * (n - 1)
    k0 = fk.astype(np.int64)  # fk >= 0: truncation, as the original's (int)
    k1 = (k0 + 1) % n
    f = (fk - k0)[..., None]
    col = (1 - f) * wheel[k0] / 255.0 + f * wheel[k1] / 255.0
    r = rad[..., None]
    col = np.where(r <= 1, 1 - r * (1 - col), col * 0.75)  # saturation grows with the length
    rgb = (255.0 * col).astype(np.uint8)  # truncation, as the original's (int)
    rgb[~known] = 0
    return rgb


@dataclass(frozen=True)
class SimulatedFlow:
    """A sequence's optical flow (``--outputs flow``), a pair sensor of the rig: each frame's flow to the next
    (``forward_flow`` of the frame's depth, the two poses and the next frame's depth), added once the next
    frame is seen; the last frame of a sequence has none."""

    key: ClassVar[str] = "flow"

    def pair_members(self, capture: Capture, following: Capture) -> tuple[dict[str, bytes], dict[str, Any]]:
        """The flow of ``capture`` to ``following``: its members, encoded (its EXR's ZIP compression is most of
        the cost), and the share of its pixels valid (``flow_valid_fraction`` in the frame's JSON)."""
        from synthgen.camera.trajectory import world_from_local  # scipy's splines: for a sequence only
        from synthgen.dataset.members import encoded

        offset = np.zeros(3) if capture.offset is None else capture.offset
        flow, mask = forward_flow(
            capture.depth,
            capture.intr,
            world_from_local(capture.T_local_from_cam, offset),
            world_from_local(following.T_local_from_cam, offset),
            following.depth,
        )
        return encoded({"flow.exr": flow, "flow_mask.png": mask}), {"flow_valid_fraction": float((mask == 0).mean())}
