"""A rolling shutter (``readout_time_s`` in ``--camera-effects``): each row of a frame from the camera's pose
at that row's own time.

Row r of an H-row frame is exposed at ``motion.row_times_s(H, readout)[r]`` = (r - (H - 1) / 2) readout / H
from the render's pose (the frame's reference instant: its middle row's), row 0 (the top) first. The host
bakes each row's pose relative to the render's, ``T_ref_from_row`` (OpenCV axes), into the frame's own OSL
camera (``camera.camera_shader(intr, row_poses)``), which casts pixel (u, v)'s lens ray from row v's pose:
RGB and depth of every row are that row's. The session turns Cycles' Z pass into each row's planar depth in
its own camera frame (``session.planar_depth_in_rows``).

How the camera moves: a still (random pose search or a flight's shot) at the sample's drawn
``velocity_world`` (``speed_mps`` at a drawn heading, level; without ``speed_mps`` a still does not move and
is rendered as a global shutter's frame), a sequence's frame along its trajectory.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from synthgen.camera.camfx import CameraEffects
from synthgen.camera.motion import FrameMotion, along_trajectory, row_times_s

if TYPE_CHECKING:
    from synthgen.camera.trajectory import Trajectory


def T_ref_from_rows(motion: FrameMotion, height: int, readout_s: float) -> np.ndarray:
    """(height, 4, 4) each row's camera pose in the reference (render) camera's frame, OpenCV axes."""
    return motion.T_ref_from_cam_at(row_times_s(height, readout_s))


@dataclass(frozen=True)
class RollingShutter:
    """A job's rolling shutter: each sample's readout (and a still's velocity) drawn from (seed, index) alone,
    the very values its camera effects record."""

    effects: CameraEffects
    seed: int

    @classmethod
    def of(cls, effects: CameraEffects | None, seed: int) -> RollingShutter | None:
        """A job's rolling shutter from its camera effects (None: no effects, or a global shutter)."""
        return None if effects is None or effects.readout_time_s is None else cls(effects, seed)

    def still(self, index: int, T_local_from_cam: np.ndarray, height: int) -> np.ndarray | None:
        """Sample ``index``'s rows, moving at its drawn velocity from the pose ``T_local_from_cam``; None
        where no row differs from the render's pose (no readout, or no velocity)."""
        drawn = self.effects.drawn(self.seed, index)
        motion = drawn.still_motion(T_local_from_cam)
        if not drawn.readout_time_s or motion is None or not any(drawn.velocity_world or ()):
            return None
        return T_ref_from_rows(motion, height, drawn.readout_time_s)

    def along(self, index: int, trajectory: Trajectory, t_s: float, height: int) -> np.ndarray | None:
        """A sequence frame's rows, along ``trajectory`` around the frame's time ``t_s`` (held at its ends)."""
        drawn = self.effects.drawn(self.seed, index)
        if not drawn.readout_time_s:
            return None
        return T_ref_from_rows(along_trajectory(trajectory, t_s), height, drawn.readout_time_s)
