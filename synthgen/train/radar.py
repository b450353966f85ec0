"""Sparse radar depth rendered into the network's fourth input channel (paper, "Radar Image Projection").

Real and synthetic radar go through the same renderer, ``draw_disks``, so that the network sees
training inputs that look exactly like the real ones: filled disks of the point's depth, zero elsewhere.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from synthgen.camera.model import NO_DISTORTION, Distortion
from synthgen.sensors.radar import camera_of

NUM_CORNERS = 50
MAX_POINTS = 5
RADIUS_PX = 5
MIN_CORNER_DISTANCE_PX = 2 * RADIUS_PX + 1  # corners this far apart give disks that never overlap
SNR_MIN_DB = 15.0
NUM_FRAMES = 3
RADAR_SOURCES = ("corners", "simulated", "stored")  # what stands in where a training sample has no real radar


def draw_disks(points_uvd: np.ndarray, height: int, width: int, radius: int = RADIUS_PX) -> np.ndarray:
    """Render (u, v, depth) rows as filled disks (all pixels within ``radius`` of the centre) on zeros.

    Nearer points are drawn last, so where disks overlap the nearer return wins, like a z-buffer. Each
    disk is drawn into its own (2 radius + 1)^2 window only: the data loader draws radar for every sample.
    """
    image = np.zeros((height, width), np.float32)
    points = np.asarray(points_uvd, np.float64).reshape(-1, 3)
    dy, dx = np.mgrid[-radius : radius + 1, -radius : radius + 1]
    disk = dx * dx + dy * dy <= radius * radius
    for u, v, d in points[np.argsort(-points[:, 2], kind="stable")]:
        top, left = int(round(v)) - radius, int(round(u)) - radius
        y0, y1 = max(top, 0), min(top + 2 * radius + 1, height)
        x0, x1 = max(left, 0), min(left + 2 * radius + 1, width)
        if y0 < y1 and x0 < x1:
            image[y0:y1, x0:x1][disk[y0 - top : y1 - top, x0 - left : x1 - left]] = d
    return image


def sample_corner_points(
    rgb: np.ndarray,
    depth: np.ndarray,
    rng: np.random.Generator,
    num_corners: int = NUM_CORNERS,
    max_points: int = MAX_POINTS,
) -> np.ndarray:
    """Pick 1..max_points Shi-Tomasi corners with a valid depth; return (N, 3) rows (u, v, depth).

    Corners mimic strong radar returns (radar cross-section). Where the image has no corner with a
    valid depth (a flat colour), random valid pixels stand in, so every sample still has a return;
    an image without any valid depth gets none.
    """
    height, width = depth.shape
    valid = np.isfinite(depth) & (depth > 0)
    gray = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2GRAY)
    corners = cv2.goodFeaturesToTrack(
        gray, maxCorners=num_corners, qualityLevel=0.01, minDistance=MIN_CORNER_DISTANCE_PX
    )
    uv = np.zeros((0, 2), np.int64) if corners is None else np.rint(corners.reshape(-1, 2)).astype(np.int64)
    uv = uv[valid[uv[:, 1], uv[:, 0]]]
    if len(uv) == 0:
        vs, us = np.nonzero(valid)
        if len(us) == 0:
            return np.zeros((0, 3), np.float64)
        pick = rng.choice(len(us), size=min(num_corners, len(us)), replace=False)
        uv = np.stack([us[pick], vs[pick]], axis=1)
    count = min(int(rng.integers(1, max_points + 1)), len(uv))
    chosen = uv[rng.choice(len(uv), size=count, replace=False)]
    return np.column_stack([chosen, depth[chosen[:, 1], chosen[:, 0]]]).astype(np.float64)


def synthetic_radar(rgb_uint8_hxwx3: np.ndarray, depth_hxw: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """The paper's training-time radar: 1..5 of 50 corners, each a 5 px disk of the true depth there."""
    height, width = depth_hxw.shape
    if rgb_uint8_hxwx3.shape[:2] != (height, width):
        raise ValueError(f"rgb {rgb_uint8_hxwx3.shape[:2]} and depth {depth_hxw.shape} differ in size")
    return draw_disks(sample_corner_points(rgb_uint8_hxwx3, depth_hxw, rng), height, width)


def project_radar(
    frames: Sequence[np.ndarray],
    K: np.ndarray,
    T_cam_from_radar: np.ndarray,
    height: int,
    width: int,
    snr_min_db: float = SNR_MIN_DB,
    num_frames: int = NUM_FRAMES,
    radius: int = RADIUS_PX,
    distortion: Distortion = NO_DISTORTION,
) -> np.ndarray:
    """Radar returns: the last ``num_frames`` frames of (x, y, z, SNR dB[, ...]) rows in the radar frame,
    SNR >= cut-off, p = K [R|t] P through the camera's lens model (``synthgen.camera.model``).

    The pixel value is the point's depth along the camera axis (the z of R P + t), the same planar depth
    as the ground truth. Points behind the camera or outside the image are dropped. Real, stored and
    simulated returns all come through here.
    """
    K = np.asarray(K, np.float64)
    T = np.asarray(T_cam_from_radar, np.float64)
    if K.shape != (3, 3) or T.shape != (4, 4):
        raise ValueError(f"K must be 3x3 and T_cam_from_radar 4x4, got {K.shape} and {T.shape}")
    recent = [np.asarray(f, np.float64) for f in list(frames)[-num_frames:]]
    recent = [f.reshape(-1, 4) if f.ndim == 1 else f[:, :4] for f in recent]
    points = np.concatenate(recent) if recent else np.zeros((0, 4))
    points = points[points[:, 3] >= snr_min_db]
    cam = points[:, :3] @ T[:3, :3].T + T[:3, 3]
    cam = cam[cam[:, 2] > 0]
    u, v = camera_of(width, height, tuple(K.ravel()), distortion).project(cam).T
    inside = (np.rint(u) >= 0) & (np.rint(u) < width) & (np.rint(v) >= 0) & (np.rint(v) < height)
    return draw_disks(np.column_stack([u, v, cam[:, 2]])[inside], height, width, radius)
