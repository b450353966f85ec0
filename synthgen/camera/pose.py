"""A camera's pose: where a frame is seen from, in the mesh's local frame (OpenCV camera axes), and the
sun it is lit by."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from synthgen.camera.model import R_WORLD_FROM_NADIR_CAM, Intrinsics, rot_x, rot_y, rot_z


@dataclass(frozen=True)
class Pose:
    index: int
    attempt: int
    T_local_from_cam: np.ndarray  # 4x4, OpenCV camera axes, in the mesh's recentred local frame
    altitude_m: float
    ground_z: float  # local frame too; the sample's JSON adds the mesh offset back
    tilt_x_deg: float
    tilt_y_deg: float
    yaw_deg: float
    sun_elevation_deg: float
    sun_azimuth_deg: float
    intrinsics: Intrinsics | None = None  # None: the job's camera
    gsd: dict[str, float | None] | None = None  # texture_gsd_m, pixel_gsd_m, blur_ratio where a job records them

    @property
    def position(self) -> np.ndarray:
        """Camera centre in the local frame."""
        return self.T_local_from_cam[:3, 3]

    @property
    def off_nadir_deg(self) -> float:
        """Angle between the optical axis and straight down."""
        z = self.T_local_from_cam[:3, 2]
        return math.degrees(math.acos(max(-1.0, min(1.0, -z[2]))))

    @property
    def sun_direction(self) -> np.ndarray:
        """Unit vector from the scene towards the sun (azimuth from +y towards +x)."""
        return sun_vector(self.sun_elevation_deg, self.sun_azimuth_deg)


def sun_vector(elevation_deg: float, azimuth_deg: float) -> np.ndarray:
    """Unit vector from the scene towards a sun at that elevation and azimuth (from +y towards +x)."""
    e, a = math.radians(elevation_deg), math.radians(azimuth_deg)
    return np.array([math.sin(a) * math.cos(e), math.cos(a) * math.cos(e), math.sin(e)])


def camera_rotation(tilt_x_deg: float, tilt_y_deg: float, yaw_deg: float) -> np.ndarray:
    """Start at nadir, then rotate about the camera's own z (heading), x and y axes."""
    return (
        R_WORLD_FROM_NADIR_CAM
        @ rot_z(math.radians(yaw_deg))
        @ rot_x(math.radians(tilt_x_deg))
        @ rot_y(math.radians(tilt_y_deg))
    )
