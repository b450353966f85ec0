"""Independent writers and checks for the pose-source tests: each format written from its own
documentation (never with synthgen.poses.sfm's code), known poses, and OpenCV's projections."""

from __future__ import annotations

import cv2
import numpy as np
import trimesh

POSITION_MM = 1.0
ANGLE_DEG = 0.01


def random_poses(seed: int, n: int, centre=(0.0, 0.0, 80.0), spread=(60.0, 60.0, 10.0)) -> list[np.ndarray]:
    """Seeded T_world_from_cam (OpenCV axes): cameras above ``centre`` looking roughly down."""
    rng = np.random.default_rng(seed)
    poses = []
    for _ in range(n):
        down = cv2.Rodrigues(np.array([np.pi, 0.0, 0.0]))[0]  # camera z along world -z
        tilt = cv2.Rodrigues(rng.normal(0.0, 0.3, 3))[0]
        T = np.eye(4)
        T[:3, :3] = down @ tilt
        T[:3, 3] = np.array(centre) + rng.uniform(-1, 1, 3) * np.array(spread)
        poses.append(T)
    return poses


def assert_same_pose(T: np.ndarray, expected: np.ndarray) -> None:
    assert np.linalg.norm(T[:3, 3] - expected[:3, 3]) < POSITION_MM / 1000, (T[:3, 3], expected[:3, 3])
    cos = (np.trace(T[:3, :3].T @ expected[:3, :3]) - 1) / 2
    assert np.degrees(np.arccos(np.clip(cos, -1, 1))) < ANGLE_DEG
    assert np.allclose(T[:3, :3].T @ T[:3, :3], np.eye(3), atol=1e-12) and np.isclose(np.linalg.det(T[:3, :3]), 1)


def points_in_view(T_world_from_cam: np.ndarray, seed: int, n: int = 300, spread: float = 0.6) -> np.ndarray:
    """World points in front of the camera, up to ``spread`` (normalised) off its axis."""
    rng = np.random.default_rng(seed)
    cam = np.column_stack([rng.uniform(-spread, spread, (n, 2)), np.ones(n)]) * rng.uniform(20, 60, (n, 1))
    return cam @ T_world_from_cam[:3, :3].T + T_world_from_cam[:3, 3]


def synthgen_pixels(shot, world: np.ndarray) -> np.ndarray:
    """Pixels of world points through a read shot (synthgen's pose and projection)."""
    T = np.linalg.inv(shot.T_world_from_cam)
    return shot.intrinsics.project(world @ T[:3, :3].T + T[:3, 3])


def opencv_pixels(
    R_cam_from_world: np.ndarray, t: np.ndarray, K: np.ndarray, D, world: np.ndarray, fisheye: bool = False
) -> np.ndarray:
    """cv2.projectPoints (or cv2.fisheye.projectPoints) of world points: OpenCV's own formula."""
    rvec = np.ascontiguousarray(cv2.Rodrigues(np.ascontiguousarray(R_cam_from_world, dtype=np.float64))[0])
    pts = world.reshape(-1, 1, 3).astype(np.float64)
    if fisheye:
        out, _ = cv2.fisheye.projectPoints(
            pts, rvec, np.ascontiguousarray(t, dtype=np.float64).reshape(3, 1), K, np.asarray(D, dtype=np.float64)
        )
    else:
        out, _ = cv2.projectPoints(pts, rvec, np.asarray(t, dtype=np.float64), K, np.asarray(D, dtype=np.float64))
    return out.reshape(-1, 2)


def cam_from_world(T_world_from_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(R, t) with x_cam = R x_world + t, by inverting the 4x4 (numpy)."""
    inv = np.linalg.inv(T_world_from_cam)
    return inv[:3, :3], inv[:3, 3]


def quaternion_wxyz(R: np.ndarray) -> np.ndarray:
    """trimesh's quaternion (w, x, y, z) of a rotation matrix, w >= 0."""
    M = np.eye(4)
    M[:3, :3] = R
    q = trimesh.transformations.quaternion_from_matrix(M)
    return q if q[0] >= 0 else -q
