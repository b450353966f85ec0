"""A sensor's mount: one parser of every --*-extrinsics setting, one message, one rigidity check."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from synthgen.errors import SynthgenError
from synthgen.sensors import imu, lidar, radar
from synthgen.sensors.mount import Mount


@pytest.mark.parametrize("mount", [radar.MOUNT, lidar.MOUNT, imu.MOUNT], ids=lambda m: m.sensor)
def test_each_sensor_s_default_is_its_module_s_and_given_numbers_win(mount: Mount):
    assert mount.T_cam_from_sensor(None) is mount.default
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("xyz", [10, -20, 30], degrees=True).as_matrix()  # independent of the parser
    T[:3, 3] = [0.1, -0.2, 0.3]
    np.testing.assert_array_equal(mount.T_cam_from_sensor(T.ravel().tolist()), T)


@pytest.mark.parametrize("mount", [radar.MOUNT, lidar.MOUNT, imu.MOUNT], ids=lambda m: m.sensor)
@pytest.mark.parametrize(
    "values, message",
    [
        ([1.0] * 12, "takes the 16 numbers of T_cam_from_{s} (row-major 4x4), got 12"),
        (3.0, "takes the 16 numbers of T_cam_from_{s} (row-major 4x4), got 1"),
        (["a"] * 16, "takes the 16 numbers of T_cam_from_{s} (row-major 4x4), got 16"),
        ([2.0, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1], "(T_cam_from_{s}) must be a rigid transform"),
        ([float("nan")] + [0.0] * 15, "(T_cam_from_{s}) must be 16 finite numbers"),
    ],
    ids=["12 numbers", "one number", "words", "a scale", "nan"],
)
def test_every_bad_mount_is_one_line_naming_its_flag(mount: Mount, values, message):
    with pytest.raises(SynthgenError) as exc:
        mount.T_cam_from_sensor(values)
    text = str(exc.value)
    assert text.startswith(f"--{mount.sensor}-extrinsics ") and message.format(s=mount.sensor) in text
    assert "\n" not in text


def test_a_default_that_is_not_rigid_is_refused_where_it_is_declared():
    with pytest.raises(SynthgenError, match="thermometer's default mount must be a rigid transform"):
        Mount("thermometer", np.diag([1.0, 1.0, -1.0, 1.0]))
