"""The one check of a rigid transform that every extrinsic and pose setting goes through."""

from __future__ import annotations

from typing import Any

import numpy as np

from synthgen.errors import SynthgenError


def check_rigid(T: Any, what: str) -> np.ndarray:
    """A 4x4 rigid transform (or its 16 numbers, row-major) as a float64 4x4, or one SynthgenError line
    naming ``what``."""
    T = np.asarray(T, dtype=np.float64)
    if T.shape == (16,):
        T = T.reshape(4, 4)
    if T.shape != (4, 4) or not np.isfinite(T).all():
        raise SynthgenError(f"{what} must be 16 finite numbers (a row-major 4x4 matrix), got shape {T.shape}")
    R = T[:3, :3]
    if not (np.allclose(T[3], [0, 0, 0, 1]) and np.allclose(R.T @ R, np.eye(3), atol=1e-6) and np.linalg.det(R) > 0):
        raise SynthgenError(
            f"{what} must be a rigid transform: a rotation (orthonormal, det +1), a translation and a last row 0 0 0 1"
        )
    return T


def T_world_from_local(offset_m: Any) -> np.ndarray:
    """The mesh's local frame in the world: the world's axes, its origin at ``offset_m`` (3,) in world coordinates
    (a mesh is loaded re-centred by ``Mesh.offset``; poses are cast in the local frame, recorded in the world)."""
    T = np.eye(4)
    T[:3, 3] = np.asarray(offset_m, dtype=np.float64)
    return T


def world_pose(T_local_from_x: np.ndarray, offset_m: Any) -> np.ndarray:
    """``T_world_from_local(offset_m) @ T_local_from_x``, a new float64 4x4: a pose in the mesh's local frame,
    in the world's coordinates (only its translation moves)."""
    T = np.array(T_local_from_x, dtype=np.float64)
    T[:3, 3] += offset_m
    return T


def local_pose(T_world_from_x: np.ndarray, offset_m: Any) -> np.ndarray:
    """``inv(T_world_from_local(offset_m)) @ T_world_from_x``, a new float64 4x4: a recorded pose back in the mesh's
    local frame."""
    T = np.array(T_world_from_x, dtype=np.float64)
    T[:3, 3] -= offset_m
    return T
