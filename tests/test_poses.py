"""Pose sampling: bounds, distributions, the uppermost surface, and (seed, index) determinism."""

from __future__ import annotations

import math

import numpy as np
import pytest

from synthgen.camera.model import R_WORLD_FROM_NADIR_CAM, rot_x, rot_y, rot_z
from synthgen.config import RenderConfig
from synthgen.mesh.load import load_mesh
from synthgen.mesh.raycast import RayCaster
from synthgen.poses.stills import draw_candidate
from tests.conftest import grid_terrain, noise_texture, write_textured_obj


@pytest.fixture(scope="module")
def flat(tmp_path_factory):
    d = tmp_path_factory.mktemp("flat")
    v, f = grid_terrain(1000.0, 3)
    mesh = load_mesh(write_textured_obj(d / "flat.obj", v, f, noise_texture(16)))
    return mesh, RayCaster(mesh.vertices, mesh.faces)


def draw_many(config, mesh, caster, count):
    poses = [draw_candidate(config, mesh.bounds[:, :2], caster.surface_height, i, 0) for i in range(count)]
    assert all(p is not None for p in poses)
    return poses


def test_bounds_and_uniform_distributions(flat):
    mesh, caster = flat
    config = RenderConfig.of(mesh="-", n=1, out="-", altitude=(5.0, 45.0), tilt=20.0, yaw=90.0)
    poses = draw_many(config, mesh, caster, 3000)
    alt = np.array([p.altitude_m for p in poses])
    z = np.array([p.position[2] for p in poses])
    np.testing.assert_allclose(z, alt, atol=1e-9)  # flat ground at z = 0
    for values, lo, hi in [
        (alt, 5, 45),
        (np.array([p.tilt_x_deg for p in poses]), -20, 20),
        (np.array([p.tilt_y_deg for p in poses]), -20, 20),
        (np.array([p.yaw_deg for p in poses]), -90, 90),
    ]:
        assert values.min() >= lo and values.max() <= hi
        # Uniform: every decile holds about a tenth (binomial sd ~ 0.55 %).
        counts, _ = np.histogram(values, bins=10, range=(lo, hi))
        assert np.all(np.abs(counts / len(values) - 0.1) < 0.025), counts
    xy = np.array([p.position[:2] for p in poses])
    assert xy.min() >= -500 and xy.max() <= 500
    assert xy[:, 0].std() > 250 and xy[:, 1].std() > 250  # spread over the extent, not clustered


def test_rotation_is_nadir_then_heading_then_tilts(flat):
    mesh, caster = flat
    config = RenderConfig.of(mesh="-", n=1, out="-")
    for p in draw_many(config, mesh, caster, 50):
        t = np.radians([p.tilt_x_deg, p.tilt_y_deg, p.yaw_deg])
        expected = R_WORLD_FROM_NADIR_CAM @ rot_z(t[2]) @ rot_x(t[0]) @ rot_y(t[1])
        R = p.T_local_from_cam[:3, :3]
        np.testing.assert_allclose(R, expected, atol=1e-12)
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)
        # Off-nadir angle of the optical axis: cos = cos(tx) cos(ty) for these two rotations.
        assert math.cos(math.radians(p.off_nadir_deg)) == pytest.approx(math.cos(t[0]) * math.cos(t[1]))


def test_zero_tilt_looks_straight_down_with_x_along_heading(flat):
    mesh, caster = flat
    config = RenderConfig.of(mesh="-", n=1, out="-", tilt=0.0)
    for p in draw_many(config, mesh, caster, 20):
        R = p.T_local_from_cam[:3, :3]
        np.testing.assert_allclose(R[:, 2], [0, 0, -1], atol=1e-12)  # optical axis along gravity
        # Positive yaw turns about the downward optical axis: clockwise seen from above.
        yaw = math.radians(p.yaw_deg)
        np.testing.assert_allclose(R[:, 0], [math.cos(yaw), -math.sin(yaw), 0], atol=1e-12)


def test_altitude_is_above_the_uppermost_surface(tmp_path):
    # Ground at z = 0 and a 10 m high "roof" plane over x > 0: a camera there is placed above the roof.
    g_v, g_f = grid_terrain(100.0, 3)
    roof_v = np.array([[0, -50, 10], [50, -50, 10], [50, 50, 10], [0, 50, 10.0]])
    roof_f = np.array([[0, 1, 2], [0, 2, 3]]) + len(g_v)
    path = write_textured_obj(
        tmp_path / "roof.obj", np.vstack([g_v, roof_v]), np.vstack([g_f, roof_f]), noise_texture(16)
    )
    mesh = load_mesh(path)
    caster = RayCaster(mesh.vertices, mesh.faces)
    config = RenderConfig.of(mesh="-", n=1, out="-", altitude=(2.0, 3.0))
    poses = draw_many(config, mesh, caster, 200)
    for p in poses:
        expected_ground = 10.0 if p.position[0] > 0 else 0.0
        assert p.ground_z == pytest.approx(expected_ground, abs=1e-6)
        assert p.position[2] - p.ground_z == pytest.approx(p.altitude_m)
    assert 60 < sum(p.position[0] > 0 for p in poses) < 140


def test_positions_without_surface_below_are_redrawn(tmp_path):
    # An L-shaped mesh: a third of its bounding box has no surface.
    v, f = grid_terrain(100.0, 11)
    keep = [tri for tri in f if not (v[tri, 0].mean() > 0 and v[tri, 1].mean() > 0)]
    mesh = load_mesh(write_textured_obj(tmp_path / "l.obj", v, np.array(keep), noise_texture(16)))
    caster = RayCaster(mesh.vertices, mesh.faces)
    for p in draw_many(RenderConfig.of(mesh="-", n=1, out="-"), mesh, caster, 300):
        assert not (p.position[0] > 0 and p.position[1] > 0)


def test_candidate_depends_only_on_seed_index_attempt(flat):
    mesh, caster = flat
    config = RenderConfig.of(mesh="-", n=1, out="-", seed=7)
    a = draw_candidate(config, mesh.bounds[:, :2], caster.surface_height, 12, 3)
    draw_candidate(config, mesh.bounds[:, :2], caster.surface_height, 11, 0)  # other draws in between
    b = draw_candidate(config, mesh.bounds[:, :2], caster.surface_height, 12, 3)
    np.testing.assert_array_equal(a.T_local_from_cam, b.T_local_from_cam)
    other = draw_candidate(
        RenderConfig.of(mesh="-", n=1, out="-", seed=8), mesh.bounds[:, :2], caster.surface_height, 12, 3
    )
    assert not np.array_equal(a.T_local_from_cam, other.T_local_from_cam)
