"""synthgen.sensors.radar.accumulate: returns of earlier frames carried into the current radar frame, against
a computation written here (world points on a known plane, seen from two poses)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from synthgen.camera.model import Distortion
from synthgen.dataset.reader import open_dataset
from synthgen.sensors.radar import T_CAM_FROM_RADAR, T_radar_cur_from_radar_i, accumulate, camera_of
from tests.conftest import DEMO_MESH


def pose(rotvec, t) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(rotvec).as_matrix()
    T[:3, 3] = t
    return T


def to_radar(points_world: np.ndarray, T_world_from_cam: np.ndarray) -> np.ndarray:
    """World points into a radar frame, written out step by step: world -> camera -> radar."""
    R_wc, t_wc = T_world_from_cam[:3, :3], T_world_from_cam[:3, 3]
    cam = (points_world - t_wc) @ R_wc  # R^T (p - t)
    R_cr, t_cr = T_CAM_FROM_RADAR[:3, :3], T_CAM_FROM_RADAR[:3, 3]
    return (cam - t_cr) @ R_cr


def test_returns_of_a_plane_seen_from_two_poses_land_where_the_current_radar_sees_them():
    rng = np.random.default_rng(0)
    world = np.column_stack([rng.uniform(-5, 5, 30), rng.uniform(-5, 5, 30), np.zeros(30)])  # the plane z = 0
    down = [np.pi, 0.0, 0.0]  # camera z (optical axis) along world -z: nadir
    poses = [pose(down, [0.0, 0.0, 20.0]), pose([np.pi, 0.1, 0.2], [1.5, -0.7, 21.0])]
    snr = rng.uniform(15, 30, (30, 2))
    frames = [np.column_stack([to_radar(world, T), snr]).astype(np.float32) for T in poses]

    moved = accumulate(frames, poses, T_CAM_FROM_RADAR)
    assert len(moved) == 2 and all(m.dtype == np.float64 for m in moved)
    expected = to_radar(world, poses[1])  # the same world points, in the current (last) radar frame
    np.testing.assert_allclose(moved[0][:, :3], expected, atol=2e-5)  # float32 inputs
    np.testing.assert_allclose(moved[1], frames[1], atol=1e-12)  # the current frame stays
    np.testing.assert_array_equal(moved[0][:, 3:], frames[0][:, 3:])  # SNR and noise kept

    moved_first = accumulate(frames, poses, T_CAM_FROM_RADAR, current=0)
    np.testing.assert_allclose(moved_first[1][:, :3], to_radar(world, poses[0]), atol=2e-5)


def test_the_frame_conversion_is_the_identity_for_one_pose_and_composes():
    a, b, c = pose([0.1, 0.2, 0.3], [1, 2, 3]), pose([-0.2, 0.1, 0.0], [0, 1, 5]), pose([0, 0, 1.0], [4, 0, 0])
    np.testing.assert_allclose(T_radar_cur_from_radar_i(a, a, T_CAM_FROM_RADAR), np.eye(4), atol=1e-12)
    np.testing.assert_allclose(
        T_radar_cur_from_radar_i(a, b, T_CAM_FROM_RADAR) @ T_radar_cur_from_radar_i(b, c, T_CAM_FROM_RADAR),
        T_radar_cur_from_radar_i(a, c, T_CAM_FROM_RADAR),
        atol=1e-12,
    )


def test_empty_frames_stay_empty():
    moved = accumulate([np.zeros((0, 5), np.float32), np.ones((2, 5), np.float32)], [np.eye(4), np.eye(4)])
    assert moved[0].shape == (0, 5) and moved[1].shape == (2, 5)


@pytest.mark.slow
def test_earlier_returns_of_a_rendered_flight_stay_on_the_mesh_and_project_onto_it(radar_flights):
    """Each earlier frame's returns, carried into the last frame of its sequence: the world point through
    the last pose is the one through its own pose, it lies on the mesh (trimesh's closest point: within
    two range resolutions, the angle jitter included; the median within half of one, the quantisation),
    and projected into the last image it lands where the rendered depth is its own camera depth."""
    import trimesh

    mesh = trimesh.load(str(DEMO_MESH), force="mesh", process=False)
    ds = open_dataset(radar_flights)
    resolution = ds.manifest["radar"]["model"]["range_resolution_m"]
    distances, depth_errors = [], []
    for clip in ds.sequences():
        cur = clip[-1]
        T = np.asarray(cur.meta["radar"]["T_cam_from_radar"])
        moved = accumulate([s.radar for s in clip], [s.T_world_from_cam for s in clip], T)
        T_world_from_radar_cur = cur.T_world_from_cam @ T
        lens = cur.meta["distortion"]
        height, width = cur.depth.shape
        lens_model = camera_of(width, height, tuple(cur.K.ravel()), Distortion(lens["model"], tuple(lens["coeffs"])))
        for rows, s in zip(moved[:-1], clip[:-1]):
            world = rows[:, :3] @ T_world_from_radar_cur[:3, :3].T + T_world_from_radar_cur[:3, 3]
            own = s.T_world_from_cam @ T
            np.testing.assert_allclose(world, s.radar[:, :3].astype(np.float64) @ own[:3, :3].T + own[:3, 3], atol=1e-9)
            distances += list(trimesh.proximity.closest_point(mesh, world)[1])
            cam = rows[:, :3] @ T[:3, :3].T + T[:3, 3]
            for (u, v), z in zip(lens_model.project(cam), cam[:, 2]):
                iu, iv = int(np.rint(u)), int(np.rint(v))
                if 0 <= iu < width and 0 <= iv < height:
                    depth_errors.append(abs(z - float(cur.depth[iv, iu])))
    assert len(distances) > 10 and len(depth_errors) > 10
    assert max(distances) <= 2 * resolution and np.median(distances) <= resolution / 2
    assert max(depth_errors) <= 2 * resolution and np.median(depth_errors) <= resolution / 2
