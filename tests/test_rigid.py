"""The rigid-transform helpers every pose and mount goes through: the one check, and the mesh's local frame
against the world's (held to the matrix products they stand for, and to each other)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from synthgen.errors import SynthgenError
from synthgen.rigid import T_world_from_local, check_rigid, local_pose, world_pose


def random_pose(rng: np.random.Generator) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(rng.normal(size=3))[0]
    T[:3, 3] = rng.normal(scale=100.0, size=3)
    return T


def test_world_and_local_poses_are_the_offset_frames_products():
    """A pose cast in the mesh's local frame (its origin at a UTM-sized offset in the world) is recorded as
    ``T_world_from_local @ T_local_from_cam``; read back it is ``inv(T_world_from_local) @ T_world_from_cam``;
    neither changes the rotation, and the two undo each other. The input is left as it was."""
    rng = np.random.default_rng(0)
    offset = np.array([464_123.25, 5_247_890.5, 312.0])
    for _ in range(20):
        T_local_from_cam = random_pose(rng)
        before = T_local_from_cam.copy()
        T_world_from_cam = world_pose(T_local_from_cam, offset)
        np.testing.assert_allclose(T_world_from_cam, T_world_from_local(offset) @ T_local_from_cam, rtol=0, atol=1e-9)
        np.testing.assert_array_equal(T_world_from_cam[:3, :3], T_local_from_cam[:3, :3])
        np.testing.assert_array_equal(T_local_from_cam, before)
        back = local_pose(T_world_from_cam, offset)
        np.testing.assert_allclose(back, np.linalg.inv(T_world_from_local(offset)) @ T_world_from_cam, atol=1e-9)
        np.testing.assert_allclose(back, T_local_from_cam, rtol=0, atol=1e-9)
        # a point seen by the camera lands on the same world point either way
        p_cam = np.append(rng.normal(size=3) * 10, 1.0)
        np.testing.assert_allclose(
            T_world_from_cam @ p_cam, T_world_from_local(offset) @ (T_local_from_cam @ p_cam), atol=1e-9
        )
    assert world_pose(np.eye(4).tolist(), [1, 2, 3]).dtype == np.float64  # a JSON's nested lists too


def test_check_rigid_takes_16_numbers_and_refuses_what_is_not_rigid():
    T = random_pose(np.random.default_rng(1))
    np.testing.assert_array_equal(check_rigid(T.ravel().tolist(), "--x"), T)
    scaled = T.copy()
    scaled[:3, :3] *= 2
    mirrored = T @ np.diag([1.0, 1.0, -1.0, 1.0])
    for bad, says in ((np.ones(15), "16 finite numbers"), (scaled, "rigid"), (mirrored, "rigid")):
        with pytest.raises(SynthgenError, match=says):
            check_rigid(bad, "--x")
