"""Optical flow of a static scene (synthgen.sensors.flow) against independent computations.

Depth of both frames comes from trimesh's exact caster through OpenCV's own undistortion
(``conftest.reference_depth``), the expected flow from the hit points projected by OpenCV
(``cv2.projectPoints`` / ``cv2.fisheye.projectPoints``), and visibility in the next frame from a ray
cast from camera b toward each point: none of it goes through synthgen's camera model.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import OpenEXR
import pytest
import trimesh

from synthgen.camera.model import R_WORLD_FROM_NADIR_CAM, Distortion, Intrinsics, rot_x, rot_y, rot_z
from synthgen.dataset.codec import decode_flow_exr, decode_mask_png, encode_flow_exr, encode_mask_png
from synthgen.sensors import flow as flowmod
from synthgen.sensors.flow import LEAVES, NO_SURFACE, OCCLUDED, VALID, colour_wheel, flow_to_color, forward_flow
from tests.conftest import grid_terrain, noise_texture, opencv_rays, reference_depth, write_textured_obj

W, H = 160, 120
# test_lens.py's cameras at 160 x 120 (their 1280 x 960 calibrations scaled by 1/8): a drone camera
# calibrated by OpenCV (plumb bob), OpenCV's rational model, and the paper's Kannala-Brandt rig.
LENSES = {
    "pinhole": Intrinsics(W, H, 131.3, 129.1, 81.3, 58.1),
    "radtan": Intrinsics(
        W,
        H,
        133.41,
        133.72,
        79.65,
        59.36,
        distortion=Distortion("radtan", (-0.2834, 0.0981, 0.00027, -0.00041, -0.0152)),
    ),
    "rational": Intrinsics(
        W,
        H,
        133.41,
        133.72,
        79.65,
        59.36,
        distortion=Distortion("radtan", (0.61, -0.12, 0.0004, -0.0003, 0.021, 0.93, 0.05, 0.008)),
    ),
    "equidistant": Intrinsics(
        W, H, 150.05, 150.23, 78.76, 53.53, distortion=Distortion("equidistant", (-0.12935, 0.06833, -0.09959, 0.04718))
    ),
}


def pose(position, R) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = position
    return T


def lens_dict(intr: Intrinsics) -> dict | None:
    return None if intr.is_pinhole else intr.distortion.as_dict()


def opencv_points(mesh: Path, intr: Intrinsics, T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Planar depth (NaN: no surface) and the world points every pixel centre sees, from trimesh and OpenCV."""
    depth = reference_depth(mesh, intr.K, T, W, H, distortion=lens_dict(intr))
    u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    rays = opencv_rays(intr.K, lens_dict(intr), u.ravel(), v.ravel())  # z = 1
    points = (rays * depth.reshape(-1, 1)) @ T[:3, :3].T + T[:3, 3]
    return depth, points.reshape(H, W, 3)


def opencv_project(intr: Intrinsics, T_world_from_cam: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World points -> (pixels in the camera by OpenCV's projection, their z in the camera)."""
    T = np.linalg.inv(T_world_from_cam)
    rvec, _ = cv2.Rodrigues(T[:3, :3])
    pts = points.reshape(-1, 1, 3).astype(np.float64)
    D = np.array(intr.distortion.coeffs, dtype=np.float64)
    if intr.distortion.model == "equidistant":
        uv, _ = cv2.fisheye.projectPoints(pts, rvec, T[:3, 3], intr.K, D)
    else:
        uv, _ = cv2.projectPoints(pts, rvec, T[:3, 3], intr.K, D)
    z = points.reshape(-1, 3) @ T[2, :3] + T[2, 3]
    return uv.reshape(points.shape[:-1] + (2,)), z.reshape(points.shape[:-1])


def stored(depth: np.ndarray) -> np.ndarray:
    """As a twin dataset stores it: float32, 0 where no surface."""
    return np.where(np.isfinite(depth), depth, 0.0).astype(np.float32)


def epe(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.linalg.norm(a - b, axis=-1)


# Frame a 55 m over the wavy terrain, 20 degrees off nadir; frame b 4.5 m on, lower, turned by 3 degrees
# of heading and tilted otherwise: flows of 5 to 20 px, and part of frame a leaves frame b.
T_A = pose([-10.0, -5.0, 55.0], R_WORLD_FROM_NADIR_CAM @ rot_x(0.35))
T_B = pose([-6.0, -3.0, 53.0], rot_z(0.05) @ R_WORLD_FROM_NADIR_CAM @ rot_x(0.30) @ rot_y(0.04))


@pytest.fixture(scope="module", params=list(LENSES))
def wavy_pair(request, wavy_mesh):
    intr = LENSES[request.param]
    depth_a, points = opencv_points(wavy_mesh, intr, T_A)
    depth_b, _ = opencv_points(wavy_mesh, intr, T_B)
    return request.param, intr, depth_a, points, depth_b


def test_flow_matches_opencv_projection_of_the_hit_points(wavy_pair):
    name, intr, depth_a, points, depth_b = wavy_pair
    assert np.isfinite(depth_a).all() and np.isfinite(depth_b).all()  # the view stays on the mesh
    flow, mask = forward_flow(stored(depth_a), intr, T_A, T_B, stored(depth_b))
    assert flow.shape == (H, W, 2) and flow.dtype == np.float32 and mask.shape == (H, W) and mask.dtype == np.uint8
    uv_b, z_b = opencv_project(intr, T_B, points)
    u, v = np.meshgrid(np.arange(W), np.arange(H))
    expected = uv_b - np.stack([u, v], axis=-1)
    valid = mask == VALID
    assert 0.7 < valid.mean() < 0.99  # the motion takes a margin out of view
    err = epe(flow, expected)
    print(
        f"{name}: median EPE {np.median(err[valid]):.2e} px, max {err[valid].max():.2e} px over "
        f"{valid.sum()} valid pixels; flow up to {np.linalg.norm(expected, axis=-1).max():.1f} px"
    )
    assert np.median(err[valid]) <= 0.01
    assert err[valid].max() <= 0.02
    # Under LEAVES the flow is still the geometric one (every point here is in front of camera b).
    leaves = mask == LEAVES
    assert leaves.any() and (z_b[leaves] > 0).all()
    assert np.median(err[leaves]) <= 0.01
    # The mask: LEAVES exactly where OpenCV's projection falls outside [-0.5, W - 0.5) x [-0.5, H - 0.5).
    outside = (uv_b[..., 0] < -0.5) | (uv_b[..., 0] >= W - 0.5) | (uv_b[..., 1] < -0.5) | (uv_b[..., 1] >= H - 0.5)
    margin = np.minimum(np.abs(uv_b + 0.5), np.abs(uv_b - np.array([W - 0.5, H - 0.5]))).min(axis=-1)
    clear = margin > 1e-3
    np.testing.assert_array_equal(leaves[clear], outside[clear])
    # Terrain seen from 55 m hides nothing from a camera 4.5 m on: no pixel is occluded.
    assert not (mask == OCCLUDED).any()


def test_the_in_place_lens_model_is_the_camera_model():
    """The float32 lens formulas of forward_flow are camera.py's (Intrinsics.project, float64)."""
    rng = np.random.default_rng(3)
    for intr in LENSES.values():
        pts = np.column_stack([rng.uniform(-1.2, 1.2, 5000), rng.uniform(-0.9, 0.9, 5000), np.ones(5000)])
        expected = intr.project(pts)
        x, y = pts[:, 0].astype(np.float32), pts[:, 1].astype(np.float32)
        flowmod._distort_inplace(intr.distortion, x, y)
        got = np.column_stack([intr.fx * x + intr.cx, intr.fy * y + intr.cy])
        assert np.abs(got - expected).max() < 1e-3, intr.distortion


def test_chunks_do_not_change_the_answer(wavy_pair, monkeypatch):
    _, intr, depth_a, _, depth_b = wavy_pair
    whole = forward_flow(stored(depth_a), intr, T_A, T_B, stored(depth_b))
    monkeypatch.setattr(flowmod, "CHUNK", 997)
    parts = forward_flow(stored(depth_a), intr, T_A, T_B, stored(depth_b))
    np.testing.assert_allclose(whole[0], parts[0], rtol=0, atol=1e-4)  # OpenCV's SIMD body and scalar tail
    np.testing.assert_array_equal(whole[1], parts[1])


def test_block_maximum_of_frame_b():
    """The occlusion test's table: the largest of the four centres around each cell, the border repeated,
    no surface (0, NaN) as far as can be."""
    rng = np.random.default_rng(1)
    depth = rng.uniform(1.0, 9.0, (7, 9)).astype(np.float32)
    depth[2, 3], depth[5, 0] = 0.0, np.nan
    table = flowmod._block_max(depth)
    assert table.shape == (9, 11) and table.flags.c_contiguous
    padded = np.pad(np.where(depth > 0, depth, np.inf), 1, mode="edge")
    expected = np.maximum(np.maximum(padded[:-1, :-1], padded[:-1, 1:]), np.maximum(padded[1:, :-1], padded[1:, 1:]))
    np.testing.assert_array_equal(table[:-1, :-1], expected)


def test_zero_motion_is_zero_flow():
    intr = LENSES["equidistant"]
    depth = np.full((H, W), 40.0, np.float32)
    flow, mask = forward_flow(depth, intr, T_A, T_A, depth)
    assert (mask == VALID).all()
    assert np.abs(flow).max() < 1e-3


# A tall block on flat ground, seen from two cameras 12 m apart: the block hides, in frame b, ground
# that frame a sees behind it.
@pytest.fixture(scope="module")
def block_mesh(tmp_path_factory) -> Path:
    v, f = grid_terrain(120.0, 25, lambda X, Y: 0.3 * np.sin(X / 9.0) * np.cos(Y / 11.0))
    corners = np.array([[x, y, z] for z in (0.0, 20.0) for y in (-5.0, 5.0) for x in (-5.0, 5.0)])
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    box = np.array([t for a, b, c, d in quads for t in ((a, b, c), (a, c, d))]) + len(v)
    return write_textured_obj(
        tmp_path_factory.mktemp("block") / "block.obj", np.vstack([v, corners]), np.vstack([f, box]), noise_texture()
    )


BLOCK_A = pose([-4.0, -32.0, 40.0], R_WORLD_FROM_NADIR_CAM @ rot_x(0.6))
BLOCK_B = pose([8.0, -32.0, 40.0], rot_z(0.25) @ R_WORLD_FROM_NADIR_CAM @ rot_x(0.6))


def first_hit_distance(mesh: Path, origin: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """Distance to the first surface along the ray from ``origin`` toward each target (inf: none)."""
    tm = trimesh.load(str(mesh), force="mesh", process=False)
    caster = trimesh.ray.ray_triangle.RayMeshIntersector(tm)
    dirs = targets - origin
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    out = np.full(len(targets), np.inf)
    for start in range(0, len(dirs), 4000):
        part = slice(start, start + 4000)
        loc, idx, _ = caster.intersects_location(np.tile(origin, (len(dirs[part]), 1)), dirs[part], multiple_hits=False)
        out[start + idx] = np.linalg.norm(loc - origin, axis=1)
    return out


@pytest.mark.slow  # the reference: trimesh's exact cast of every pixel, 10 s
def test_occlusion_against_a_ray_cast_from_camera_b(block_mesh):
    name = "equidistant"  # the occlusion test works in frame b's pixels, whatever the lens; the widest one
    intr = LENSES[name]
    depth_a, points = opencv_points(block_mesh, intr, BLOCK_A)
    depth_b, _ = opencv_points(block_mesh, intr, BLOCK_B)
    assert np.isfinite(depth_a).all() and np.isfinite(depth_b).all()
    flow, mask = forward_flow(stored(depth_a), intr, BLOCK_A, BLOCK_B, stored(depth_b))
    uv_b, z_b = opencv_project(intr, BLOCK_B, points)
    inside = (mask == VALID) | (mask == OCCLUDED)
    origin = BLOCK_B[:3, 3]
    distance = np.linalg.norm(points - origin, axis=-1)
    hit = first_hit_distance(block_mesh, origin, points[inside]).reshape(-1)
    gap = 1.0 - hit / distance[inside]  # how much nearer than the point the first surface toward it is
    hidden = np.zeros((H, W), bool)
    hidden[inside] = gap > 0.02  # clearly occluded (twice the tolerance)
    seen = np.zeros((H, W), bool)
    seen[inside] = gap < 1e-6  # the ray reaches the point itself
    occluded = mask == OCCLUDED
    print(
        f"{name}: {hidden.sum()} pixels hidden in frame b, {occluded.sum()} flagged; "
        f"{(hidden & ~occluded).sum()} hidden but not flagged, {(seen & occluded).sum()} seen but flagged"
    )
    assert hidden.sum() > 300
    assert not (seen & occluded).any()  # no false occlusion, the block's creases with the ground included
    assert (occluded & ~hidden & ~seen).sum() <= 0.01 * occluded.sum()  # only within the tolerance's reach
    # What the test misses lies on the block's silhouette in frame b: one of the four centres around
    # the projection sees past the block (a depth at or beyond the point's, or no block at all).
    missed = hidden & ~occluded
    assert missed.sum() <= 0.1 * hidden.sum()
    db = stored(depth_b)
    for r, c in zip(*np.nonzero(missed), strict=True):
        u, v = uv_b[r, c]
        block = db[max(int(np.floor(v)), 0) : int(np.floor(v)) + 2, max(int(np.floor(u)), 0) : int(np.floor(u)) + 2]
        assert block.max() >= z_b[r, c] * 0.99, (r, c, block, z_b[r, c])
    # Under OCCLUDED the flow is the geometric one.
    u, v = np.meshgrid(np.arange(W), np.arange(H))
    expected = uv_b - np.stack([u, v], axis=-1)
    assert np.median(epe(flow, expected)[occluded]) <= 0.01


def plane_depth(intr: Intrinsics, T: np.ndarray) -> np.ndarray:
    """Planar depth of the ground plane z = 0 through every pixel centre, by OpenCV's undistortion."""
    u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    rays = opencv_rays(intr.K, lens_dict(intr), u.ravel(), v.ravel())
    down = (rays @ T[:3, :3].T)[:, 2]
    depth = np.where(down < 0, -T[2, 3] / down, np.nan)  # z = 1 rays: the scale is the planar depth
    return depth.reshape(H, W)


@pytest.mark.parametrize("name", ["pinhole", "radtan"])
def test_ground_seen_at_a_grazing_angle_is_not_occluded(name):
    """Flat ground seen up to the horizon changes depth by up to tens of percent a pixel; the occlusion
    test (the farthest of the four centres around the projection) flags none of it."""
    intr = LENSES[name]
    Ta = pose([0.0, 0.0, 10.0], R_WORLD_FROM_NADIR_CAM @ rot_x(np.radians(72.0)))
    Tb = pose([0.3, 1.5, 10.2], rot_z(0.02) @ R_WORLD_FROM_NADIR_CAM @ rot_x(np.radians(71.0)))
    da, db = plane_depth(intr, Ta), plane_depth(intr, Tb)
    near_horizon = np.nanmax(da) / np.nanmin(da)
    assert near_horizon > 5 and np.isnan(da).any()  # the image reaches the horizon: no surface above it
    flow, mask = forward_flow(stored(da), intr, Ta, Tb, stored(db))
    np.testing.assert_array_equal(mask == NO_SURFACE, np.isnan(da))
    assert not (mask == OCCLUDED).any()
    assert (mask == VALID).mean() > 0.3
    assert (flow[mask == NO_SURFACE] == 0).all()
    # The same tolerance against the nearest centre alone would call much of this ground occluded.
    u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    rays = opencv_rays(intr.K, lens_dict(intr), u.ravel(), v.ravel())
    points = ((rays * da.reshape(-1, 1)) @ Ta[:3, :3].T + Ta[:3, 3]).reshape(H, W, 3)
    uv_b, z_b = opencv_project(intr, Tb, points)
    seen = (mask == VALID) | (mask == OCCLUDED)
    nearest = stored(db)[
        np.clip(np.round(uv_b[..., 1][seen]).astype(int), 0, H - 1),
        np.clip(np.round(uv_b[..., 0][seen]).astype(int), 0, W - 1),
    ]
    assert ((nearest > 0) & (z_b[seen] > nearest * (1 + flowmod.OCCLUSION_TOLERANCE))).mean() > 0.05


@pytest.fixture(scope="module")
def holed_mesh(tmp_path_factory) -> Path:
    v, f = grid_terrain(60.0, 31, lambda X, Y: 0.5 * np.sin(X / 5.0), hole=(4.0, 2.0, 6.0))
    return write_textured_obj(tmp_path_factory.mktemp("holed") / "holed.obj", v, f, noise_texture())


@pytest.mark.slow  # the reference: trimesh's exact cast of every pixel, 10 s
def test_no_surface_through_a_hole_and_past_the_edge(holed_mesh):
    intr = LENSES["radtan"]
    Ta = pose([0.0, -10.0, 25.0], R_WORLD_FROM_NADIR_CAM @ rot_x(0.75))  # looks at the hole and past the far edge
    Tb = pose([1.5, -9.0, 25.0], R_WORLD_FROM_NADIR_CAM @ rot_x(0.72))
    depth_a, points = opencv_points(holed_mesh, intr, Ta)
    depth_b, _ = opencv_points(holed_mesh, intr, Tb)
    none = np.isnan(depth_a)
    assert 0.05 < none.mean() < 0.6
    uv_b, _ = opencv_project(intr, Tb, points)
    u, v = np.meshgrid(np.arange(W), np.arange(H))
    expected = uv_b - np.stack([u, v], axis=-1)
    answers = []
    for background in (0.0, np.nan, np.inf, 1e10):  # twins store 0; a raw Z pass holds 1e10
        da = np.where(none, background, depth_a).astype(np.float32)
        db = np.where(np.isnan(depth_b), background, depth_b).astype(np.float32)
        flow, mask = forward_flow(da, intr, Ta, Tb, db)
        np.testing.assert_array_equal(mask == NO_SURFACE, none)
        assert (flow[none] == 0).all()
        valid = mask == VALID
        assert valid.mean() > 0.3
        assert np.median(epe(flow, expected)[valid]) <= 0.01
        assert not (mask == OCCLUDED).any()  # where b sees through the hole, nothing is in front
        answers.append((flow, mask))
    for flow, mask in answers[1:]:
        np.testing.assert_array_equal(flow, answers[0][0])
        np.testing.assert_array_equal(mask, answers[0][1])


def test_behind_camera_b_and_past_the_lens_fold_leave_the_image():
    """Frame a (a pinhole) looks 66.5 degrees to the side of frame b (radtan): there the plumb bob's
    polynomial has folded back, and OpenCV puts the point near b's image centre; it leaves the image.
    Behind b, the flow is 0."""
    a, b = LENSES["pinhole"], LENSES["radtan"]
    angle = np.arctan(2.3)
    Ta = pose([0.0, 0.0, 0.0], rot_y(angle))  # camera b = the world frame
    depth = np.full((H, W), 10.0, np.float32)
    point = Ta[:3, :3] @ np.array([(80 - a.cx) / a.fx, (60 - a.cy) / a.fy, 1.0]) * 10.0
    uv, _ = cv2.projectPoints(point.reshape(1, 3), np.zeros(3), np.zeros(3), b.K, np.array(b.distortion.coeffs))
    assert 0 <= uv[0, 0, 0] < W and 0 <= uv[0, 0, 1] < H  # the folded polynomial's answer
    assert flowmod.fold_r2(b.distortion) < (point[0] / point[2]) ** 2
    flow, mask = forward_flow(depth, a, Ta, np.eye(4), depth, intrinsics_b=b)
    assert mask[60, 80] == LEAVES and (flow[60, 80] == 0).all()
    behind = pose([0.0, 0.0, 0.0], rot_y(np.pi))
    flow, mask = forward_flow(depth, a, behind, np.eye(4), depth, intrinsics_b=b)
    assert (mask == LEAVES).all() and (flow == 0).all()


def test_shapes_are_checked():
    intr = LENSES["pinhole"]
    with pytest.raises(ValueError, match="frame a"):
        forward_flow(np.ones((H, W + 1), np.float32), intr, np.eye(4), np.eye(4), np.ones((H, W), np.float32))
    with pytest.raises(ValueError, match="frame b"):
        forward_flow(np.ones((H, W), np.float32), intr, np.eye(4), np.eye(4), np.ones((H + 1, W), np.float32))


# The colour wheel, from its definition: Baker et al.'s Middlebury flow-code (colorcode.cpp), integer ramps.
def reference_wheel() -> np.ndarray:
    cols = []
    for i in range(15):
        cols.append((255, 255 * i // 15, 0))
    for i in range(6):
        cols.append((255 - 255 * i // 6, 255, 0))
    for i in range(4):
        cols.append((0, 255, 255 * i // 4))
    for i in range(11):
        cols.append((0, 255 - 255 * i // 11, 255))
    for i in range(13):
        cols.append((255 * i // 13, 0, 255))
    for i in range(6):
        cols.append((255, 0, 255 - 255 * i // 6))
    return np.array(cols, dtype=float)


def wheel_at(fk: float, radius: float = 1.0) -> np.ndarray:
    wheel = reference_wheel()
    k0 = int(fk)
    f = fk - k0
    col = ((1 - f) * wheel[k0] + f * wheel[(k0 + 1) % 55]) / 255
    return 255 * (1 - radius * (1 - col)) if radius <= 1 else 255 * col * 0.75


def test_colour_wheel_is_middleburys():
    np.testing.assert_array_equal(colour_wheel(), reference_wheel())
    assert len(colour_wheel()) == 55


def test_flow_colours_by_direction_and_length():
    # fk = (atan2(-v, -u) / pi + 1) / 2 * 54: right 0, down 13.5, left 27, up 40.5 on the wheel.
    cases = {
        (1.0, 0.0): wheel_at(0.0),
        (0.0, 1.0): wheel_at(13.5),
        (-1.0, 0.0): wheel_at(27.0),
        (0.0, -1.0): wheel_at(40.5),
        (0.5, 0.0): wheel_at(0.0, 0.5),
        (0.0, 0.0): np.full(3, 255.0),
        (-0.5, -0.5): wheel_at(33.75, np.sqrt(0.5)),
    }
    flow = np.array([list(cases)], dtype=np.float32)  # 1 x 7 x 2; the longest has length 1
    rgb = flow_to_color(flow)
    assert rgb.dtype == np.uint8 and rgb.shape == (1, len(cases), 3)
    for got, want in zip(rgb[0], cases.values(), strict=True):
        assert np.abs(got.astype(float) - want).max() <= 1, (got, want)
    assert tuple(rgb[0, 0]) == (255, 0, 0)  # right is red
    assert tuple(rgb[0, 2])[0] == 0 and rgb[0, 2, 2] == 255  # left is cyan-blue
    assert tuple(rgb[0, 5]) == (255, 255, 255)  # no motion is white
    # Scaled by the longest valid flow; masked and non-finite pixels are black, and do not set the scale.
    flow2 = np.array([[[2.0, 0.0], [-1.0, 0.0], [50.0, 0.0], [np.nan, 0.0]]], dtype=np.float32)
    mask = np.array([[VALID, VALID, LEAVES, VALID]], dtype=np.uint8)
    rgb2 = flow_to_color(flow2, mask)
    assert tuple(rgb2[0, 0]) == (255, 0, 0)
    assert np.abs(rgb2[0, 1].astype(float) - wheel_at(27.0, 0.5)).max() <= 1
    assert (rgb2[0, 2:] == 0).all()
    # A given max_flow: longer flows are dimmed to 3/4, as the original does.
    rgb3 = flow_to_color(flow2, mask, max_flow=1.0)
    assert tuple(rgb3[0, 0]) == (191, 0, 0)


def test_flow_exr_round_trip_with_opencv_and_openexr(tmp_path):
    rng = np.random.default_rng(5)
    flow = rng.normal(0.0, 20.0, (H, W, 2)).astype(np.float32)
    flow[3, 4] = (0.0, -0.0)
    data = encode_flow_exr(flow)
    assert encode_flow_exr(flow) == data  # deterministic bytes
    np.testing.assert_array_equal(decode_flow_exr(data), flow)
    path = tmp_path / "000000001.flow.exr"
    path.write_bytes(data)
    with OpenEXR.File(str(path)) as f:
        channels = f.channels()
        assert sorted(channels) == ["A", "Y"]
        np.testing.assert_array_equal(channels["Y"].pixels, flow[..., 0])
        np.testing.assert_array_equal(channels["A"].pixels, flow[..., 1])
    code = """
import os, sys
os.environ["OPENCV_IO_ENABLE_OPENEXR"] = "1"
import cv2
image = cv2.imread(sys.argv[-2], cv2.IMREAD_UNCHANGED)
assert image.dtype.name == "float32" and image.shape[2:] == (2,), (image.dtype, image.shape)
image.astype("<f4").tofile(sys.argv[-1])
"""
    out = tmp_path / "cv"
    done = subprocess.run(
        [sys.executable, "-c", code, str(path), str(out)], capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stderr
    np.testing.assert_array_equal(np.fromfile(out, "<f4").reshape(H, W, 2), flow)  # (du, dv) in that order
    with pytest.raises(ValueError):
        encode_flow_exr(flow[..., 0])


def test_mask_png_round_trip(tmp_path):
    mask = np.random.default_rng(2).integers(0, 4, (H, W)).astype(np.uint8)
    data = encode_mask_png(mask)
    np.testing.assert_array_equal(decode_mask_png(data), mask)
    path = tmp_path / "000000001.flow_mask.png"
    path.write_bytes(data)
    read = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    assert read.dtype == np.uint8 and read.shape == (H, W)
    np.testing.assert_array_equal(read, mask)
    with pytest.raises(ValueError):
        encode_mask_png(mask.astype(np.int32))
