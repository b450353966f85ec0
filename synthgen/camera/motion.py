"""The camera's motion within one frame: what motion blur (the exposure) and a rolling shutter (the
readout) read.

A frame's *reference instant* is the instant its render's pose stands for: the middle of the exposure for
a global shutter, and the middle of the exposure of the frame's middle (virtual) row for a rolling
shutter. Every time here is in seconds relative to it. ``FrameMotion.T_local_from_cam_at`` gives the
camera's pose at such times; ``T_ref_from_cam_at`` the same pose in the reference pose's camera frame
(what a lens shader or a blur needs).

Rows of a rolling shutter are read top to bottom, one line time ``readout_s / height`` apart, so row ``r``
(0 = top) is exposed about ``row_times_s(height, readout_s)[r] = (r - (height - 1) / 2) * readout_s /
height`` from the reference instant: the readout time is the time from the first row's exposure to the
row after the last, as sensor data sheets define the frame readout.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # the settings read this module (through camfx) before anything heavy is imported
    from synthgen.camera.trajectory import Trajectory


@dataclass(frozen=True)
class FrameMotion:
    """How the camera moves around one frame's reference instant."""

    T_local_from_cam_at: Callable[[np.ndarray], np.ndarray]  # (N,) seconds from the reference -> (N, 4, 4)

    def T_ref_from_cam_at(self, t_s: np.ndarray) -> np.ndarray:
        """(N, 4, 4) poses at ``t_s`` in the camera frame of the reference instant (OpenCV axes)."""
        T_ref = self.T_local_from_cam_at(np.zeros(1))[0]
        return np.linalg.inv(T_ref)[None] @ self.T_local_from_cam_at(np.asarray(t_s, dtype=np.float64))


def constant_velocity(
    T_local_from_cam: np.ndarray,
    velocity_world: np.ndarray,
    angular_velocity_cam: np.ndarray | None = None,
) -> FrameMotion:
    """A still's motion: the pose ``T_local_from_cam`` at the reference instant, moving at a constant
    ``velocity_world`` (m/s) and turning at a constant ``angular_velocity_cam`` (rad/s, camera axes):
    R(t) = R0 exp([w] t), p(t) = p0 + v t."""
    T0 = np.asarray(T_local_from_cam, dtype=np.float64)
    v = np.asarray(velocity_world, dtype=np.float64)
    w = np.zeros(3) if angular_velocity_cam is None else np.asarray(angular_velocity_cam, dtype=np.float64)

    from scipy.spatial.transform import Rotation

    def at(t_s: np.ndarray) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t_s, dtype=np.float64))
        T = np.repeat(T0[None], len(t), axis=0)
        T[:, :3, :3] = T0[:3, :3][None] @ Rotation.from_rotvec(t[:, None] * w[None]).as_matrix()
        T[:, :3, 3] = T0[:3, 3][None] + t[:, None] * v[None]
        return T

    return FrameMotion(at)


def along_trajectory(trajectory: Trajectory, t_ref_s: float) -> FrameMotion:
    """A sequence frame's motion: the trajectory around the frame's time ``t_ref_s``, carried on past its
    ends (``T_from_cam_extrapolated``): a frame at an end is exposed, and read out, half beyond it."""

    def at(t_s: np.ndarray) -> np.ndarray:
        return T_from_cam_extrapolated(trajectory, t_ref_s + np.atleast_1d(np.asarray(t_s, dtype=np.float64)))

    return FrameMotion(at)


def T_from_cam_extrapolated(trajectory: Trajectory, t_s: np.ndarray) -> np.ndarray:
    """(N, 4, 4) T_local_from_cam at ``t_s``: the trajectory's pose within it; beyond an end, the end's pose
    moving on at the end's velocity and angular velocity, constant (p = p_e + v dt, R = R_e exp([w] dt),
    w in camera axes, as ``constant_velocity``): the camera does not stop where the plan's times do."""
    from scipy.spatial.transform import Rotation

    t = np.atleast_1d(np.asarray(t_s, dtype=np.float64))
    inside = np.clip(t, trajectory.t_start_s, trajectory.t_end_s)
    T = trajectory.T_from_cam(inside)
    beyond = t != inside
    if beyond.any():
        dt = (t - inside)[beyond]
        ends = inside[beyond]
        T[beyond, :3, 3] += dt[:, None] * trajectory.velocity(ends)
        turn = Rotation.from_rotvec(dt[:, None] * trajectory.angular_velocity_cam(ends)).as_matrix()
        T[beyond, :3, :3] = T[beyond, :3, :3] @ turn
    return T


ROW_TIMES = "row r at (r - (H - 1) / 2) * readout_time_s / H s from the sample's pose; row 0 (top) first"


def row_times_s(height: int, readout_s: float) -> np.ndarray:
    """(height,) time of each row's exposure from the reference instant: row r at
    (r - (height - 1) / 2) * readout_s / height (row 0 at the top, read first)."""
    return (np.arange(height, dtype=np.float64) - (height - 1) / 2.0) * (readout_s / height)


def horizontal_velocity(speed_mps: float, heading_rad: float) -> np.ndarray:
    """A velocity (m/s, world axes: x east, y north, z up) of ``speed_mps`` along ``heading_rad``
    (counter-clockwise from +x), level."""
    return np.array([speed_mps * np.cos(heading_rad), speed_mps * np.sin(heading_rad), 0.0])
