"""Real lenses: the camera model against OpenCV, OpenSfM and Pix4D's definitions, and real Cycles
renders through it checked per pixel against an independent ray cast and OpenCV's projection."""

from __future__ import annotations

import json
import shutil

import cv2
import numpy as np
import pytest
import trimesh

from synthgen.camera.calibration import CameraCalibration, load_camera, opensfm_camera, pix4d_camera
from synthgen.camera.model import Distortion, Intrinsics, rays_through
from synthgen.camera.pose import Pose, camera_rotation
from synthgen.camera.visibility import sees_only_mesh
from synthgen.config import RenderConfig, make_config
from synthgen.dataset.reader import open_dataset
from synthgen.dataset.verify import verify
from synthgen.errors import SynthgenError
from synthgen.job.run import render
from synthgen.job.shards import scene_spec
from synthgen.mesh.load import load_mesh
from synthgen.mesh.raycast import RayCaster
from synthgen.poses.stills import PoseSearch
from synthgen.render.session import BlenderSession, planar_depth
from synthgen.sensors.rig import Rejections
from tests import conftest
from tests.conftest import (
    DEMO_MESH,
    DRONE_CAMERA,
    RIG_CAMERA,
    cli_in_process,
    grid_terrain,
    run_cli,
    write_textured_obj,
)

# The paper's validation rig: Kannala-Brandt at 1280 x 960, binned to 640 x 480.
RIG = RIG_CAMERA.resized(640, 480)
# A typical drone camera calibrated by OpenCV (plumb bob, 5 coefficients), and OpenCV's rational model.
DRONE = DRONE_CAMERA.resized(640, 480)
RATIONAL = CameraCalibration(
    1280,
    960,
    1067.31,
    1069.8,
    641.2,
    478.9,
    "rational",
    distortion=Distortion("radtan", (0.61, -0.12, 0.0004, -0.0003, 0.021, 0.93, 0.05, 0.008)),
).resized(640, 480)
LENSES = {"equidistant": RIG, "radtan": DRONE, "rational": RATIONAL}


def opencv_rays(cam: Intrinsics, us: np.ndarray, vs: np.ndarray) -> np.ndarray:
    return conftest.opencv_rays(cam.K, cam.distortion.as_dict(), us, vs)


def opencv_project(cam: Intrinsics, points: np.ndarray) -> np.ndarray:
    D = np.array(cam.distortion.coeffs)
    if cam.distortion.model == "equidistant":
        uv, _ = cv2.fisheye.projectPoints(points.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), cam.K, D)
    else:
        uv, _ = cv2.projectPoints(points.reshape(-1, 3), np.zeros(3), np.zeros(3), cam.K, D)
    return uv.reshape(-1, 2)


def points_in_view(cam: Intrinsics, n: int = 2000, seed: int = 0) -> np.ndarray:
    """Camera-frame points whose pixels cover the whole image (corners included)."""
    rng = np.random.default_rng(seed)
    us = np.concatenate([rng.uniform(-0.5, cam.width - 0.5, n), [-0.5, cam.width - 0.5, -0.5, cam.width - 0.5]])
    vs = np.concatenate([rng.uniform(-0.5, cam.height - 0.5, n), [-0.5, -0.5, cam.height - 0.5, cam.height - 0.5]])
    return opencv_rays(cam, us, vs) * rng.uniform(1.0, 80.0, len(us))[:, None]


@pytest.mark.parametrize("lens", LENSES)
def test_project_and_rays_are_opencvs(lens):
    cam = LENSES[lens]
    pts = points_in_view(cam)
    assert np.abs(cam.project(pts) - opencv_project(cam, pts)).max() < 1e-8
    rays = cam.pixel_rays()
    assert rays.shape == (cam.height, cam.width, 3)
    np.testing.assert_allclose(np.linalg.norm(rays, axis=-1), 1.0, atol=1e-12)
    us, vs = np.meshgrid(np.arange(cam.width, dtype=float), np.arange(cam.height, dtype=float))
    ref = opencv_rays(cam, us.ravel(), vs.ravel())
    ref /= np.linalg.norm(ref, axis=1, keepdims=True)
    assert np.abs(rays.reshape(-1, 3) - ref).max() < 1e-9
    # And back: every pixel centre's ray projects onto that pixel centre.
    back = cam.project(rays.reshape(-1, 3))
    assert np.abs(back - np.column_stack([us.ravel(), vs.ravel()])).max() < 1e-9


def test_pinhole_rays_are_the_old_ones():
    """Distortion none keeps the pinhole arithmetic bit for bit (the datasets' bytes depend on it)."""
    cam = Intrinsics(640, 480, 533.84, 534.5, 319.5, 239.5)
    us, vs = np.array([0.0, 17.0, 639.0]), np.array([0.0, 300.0, 479.0])
    expected = np.stack([(us - cam.cx) / cam.fx, (vs - cam.cy) / cam.fy, np.ones(3)], axis=-1)
    assert np.array_equal(rays_through(cam, us, vs), expected)
    assert cam.project(np.array([[1.0, -2.0, 10.0]])).tolist() == [[cam.fx * 0.1 + cam.cx, cam.fy * -0.2 + cam.cy]]


def test_resizing_keeps_coefficients_and_rays():
    """Binning scales K and keeps the coefficients: the same point lands on the same spot of the image."""
    full = CameraCalibration(1280, 960, 1200.43, 1201.83, 634.10, 432.22, "rig", distortion=RIG.distortion)
    assert RIG.distortion == full.distortion
    pts = points_in_view(full, 200)
    np.testing.assert_allclose((full.project(pts) + 0.5) * 0.5 - 0.5, RIG.project(pts), atol=1e-9)


@pytest.mark.parametrize(
    "model, coeffs, fx, message",
    [
        ("equidistant", (0.5, -2.0, 0.0, 0.0), 600.0, r"fold at distorted radius 0\.5566 \(normalised; 334 px"),
        ("radtan", (-0.6, 0.0, 0.0, 0.0), 600.0, r"fold at distorted radius 0\.4969 \(normalised; 298 px"),
        (
            "equidistant",
            (0.0, 0.0, 0.0, 0.0),
            150.0,
            r"reach 90 degrees off axis at distorted radius 1\.5708 .*past 180",
        ),
        ("radtan", (0.1, 0.0, 0.0), 600.0, r"radtan takes 4, 5 or 8 coefficients .* got 3"),
        ("equidistant", (0.1, 0.0, 0.0, 0.0, 0.0), 600.0, r"equidistant takes 4 coefficients"),
        ("none", (0.1,), 600.0, r"none takes no coefficients"),
        ("kb4", (0.1, 0.0, 0.0, 0.0), 600.0, r"must be one of none, radtan, equidistant"),
        ("radtan", ("0.1", 0.0, 0.0, 0.0), 600.0, r"--distortion must be a list of numbers"),
        ("radtan", 0.1, 600.0, r"--distortion must be a list of numbers"),
    ],
)
def test_bad_lenses_are_one_line_errors(model, coeffs, fx, message):
    with pytest.raises(SynthgenError, match=message) as exc:
        make_config(
            {"mesh": "m.obj", "n": 1, "out": "o", "fx": fx, "fy": fx, "distortion_model": model, "distortion": coeffs}
        )
    assert "\n" not in str(exc.value)


def test_fold_is_found_where_the_radial_map_turns():
    """The fold radius in the message is where d(r_d)/d(theta) = 0, found here independently."""
    k1, k2 = 0.5, -2.0  # theta_d = theta + k1 theta^3 + k2 theta^5: 1 + 3 k1 t^2 + 5 k2 t^4 = 0
    t2 = (-3 * k1 - np.sqrt(9 * k1 * k1 - 20 * k2)) / (10 * k2)
    t = np.sqrt(t2)
    r_fold = t * (1 + k1 * t2 + k2 * t2 * t2)
    with pytest.raises(SynthgenError, match=f"radius {r_fold:.4f}"):
        Intrinsics(640, 480, 600.0, 600.0, 319.5, 239.5, distortion=Distortion("equidistant", (k1, k2, 0.0, 0.0)))


def test_opensfm_models_match_their_definitions():
    """OpenSfM's formulas (opensfm.org/docs/geometry.html), written out here, against our projection."""
    w, h = 4000, 3000
    s = max(w, h)
    pts = np.random.default_rng(1).uniform([-1, -0.8, 2], [1, 0.8, 3], (500, 3))
    a, b = pts[:, 0] / pts[:, 2], pts[:, 1] / pts[:, 2]
    r2 = a * a + b * b

    def pixels(nx, ny):  # normalised image coordinates -> pixels, OpenSfM's H matrix
        return np.column_stack([s * nx + (w - 1) / 2, s * ny + (h - 1) / 2])

    persp = {"projection_type": "perspective", "width": w, "height": h, "focal": 0.85, "k1": -0.11, "k2": 0.02}
    d = 1 + persp["k1"] * r2 + persp["k2"] * r2 * r2
    np.testing.assert_allclose(opensfm_camera(persp).project(pts), pixels(0.85 * d * a, 0.85 * d * b), atol=1e-9)

    brown = {
        "projection_type": "brown",
        "width": w,
        "height": h,
        "focal_x": 0.86,
        "focal_y": 0.861,
        "c_x": 0.004,
        "c_y": -0.003,
        "k1": -0.12,
        "k2": 0.03,
        "k3": -0.004,
        "p1": 0.0006,
        "p2": -0.0004,
    }
    dr = 1 + brown["k1"] * r2 + brown["k2"] * r2**2 + brown["k3"] * r2**3
    dtx = 2 * brown["p1"] * a * b + brown["p2"] * (r2 + 2 * a * a)
    dty = 2 * brown["p2"] * a * b + brown["p1"] * (r2 + 2 * b * b)
    expected = pixels(
        brown["focal_x"] * (dr * a + dtx) + brown["c_x"], brown["focal_y"] * (dr * b + dty) + brown["c_y"]
    )
    np.testing.assert_allclose(opensfm_camera(brown).project(pts), expected, atol=1e-9)

    fish = {"projection_type": "fisheye", "width": w, "height": h, "focal": 0.5, "k1": -0.03, "k2": 0.004}
    r = np.sqrt(r2)
    theta = np.arctan(r)
    d = 1 + fish["k1"] * theta**2 + fish["k2"] * theta**4
    expected = pixels(0.5 * d * theta * a / r, 0.5 * d * theta * b / r)
    np.testing.assert_allclose(opensfm_camera(fish).project(pts), expected, atol=1e-9)
    with pytest.raises(SynthgenError, match="spherical"):
        opensfm_camera({"projection_type": "spherical", "width": w, "height": h})


def test_pix4d_perspective_matches_its_definition():
    """Pix4D's perspective lens formula (R radial, T tangential) in its PATB camera axes (X' right, Y' up,
    looking down -Z'; pixel = -f x_hd + c from the lower-left corner), written out here, against our
    projection of the same camera in OpenCV axes with the parameters file's K (v from the top)."""
    R1, R2, R3, T1, T2 = -0.0412, 0.0123, -0.0031, 0.00021, -0.00037
    w, h, f, cx, cy_up = 5472, 3648, 3650.2, 2736.4, 1821.7
    pts = np.random.default_rng(2).uniform([-1, -0.7, 2], [1, 0.7, 3], (500, 3))
    xh, yh = pts[:, 0] / -pts[:, 2], -pts[:, 1] / -pts[:, 2]
    r2 = xh**2 + yh**2
    radial = 1 + R1 * r2 + R2 * r2**2 + R3 * r2**3
    xhd = radial * xh + 2 * T1 * xh * yh + T2 * (r2 + 2 * xh**2)
    yhd = radial * yh + 2 * T2 * xh * yh + T1 * (r2 + 2 * yh**2)
    cam = pix4d_camera(w, h, f, cx, h - cy_up, R1, R2, R3, T1, T2)
    np.testing.assert_allclose(cam.project(pts), np.column_stack([-f * xhd + cx, h - (-f * yhd + cy_up)]), atol=1e-9)


def test_precheck_casts_the_lens_rays(tmp_path):
    """A barrel lens sees past a square the same pinhole K sees only: its pose is rejected before rendering."""
    cam = RIG
    pinhole = Intrinsics(cam.width, cam.height, cam.fx, cam.fy, cam.cx, cam.cy)
    h = 20.0
    wide = np.abs(cam.pixel_rays()[[0, 0, -1, -1], [0, -1, 0, -1]]).max(0)
    half_pinhole = h * np.abs(rays_through(pinhole, np.array([0.0, 639.0]), np.array([0.0, 479.0]))).max(0)
    half_lens = h * wide / wide[2]
    assert (half_lens[:2] > half_pinhole[:2] * 1.05).all()
    size = 2 * float(max(half_pinhole[:2]) + 0.5 * (half_lens[:2] - half_pinhole[:2]).min())
    v, f = grid_terrain(size, 21)
    mesh = load_mesh(write_textured_obj(tmp_path / "square.obj", v, f, np.zeros((4, 4, 3), np.uint8)))
    T = np.eye(4)
    T[:3, :3] = camera_rotation(0.0, 0.0, 0.0)
    T[:3, 3] = [0.0, 0.0, h]
    pose = Pose(0, 0, T, h, 0.0, 0.0, 0.0, 0.0, 45.0, 0.0)
    caster = RayCaster(mesh.vertices, mesh.faces)
    assert sees_only_mesh(caster, pose, pinhole)
    assert not sees_only_mesh(caster, pose, cam)


def test_background_stays_background_after_the_z_conversion():
    distance = np.array([[12.5, 1e10]], np.float32)
    depth = planar_depth(distance, np.array([[0.8, 0.05]]))
    assert depth[0, 0] == np.float32(12.5 * 0.8) and depth[0, 1] == np.float32(1e10)


# ---------------------------------------------------------------------------------------------
# Real renders.


def independent_depth(mesh_path, cam: Intrinsics, T: np.ndarray) -> np.ndarray:
    """Planar depth per pixel centre: OpenCV's rays, Embree's cast, its own mesh load. NaN on a miss.

    (conftest's exact float64 caster takes about a minute for 640 x 480 rays on 2 cores; Embree's
    float32 hits are good to about 10 um at these distances, far inside the bounds checked.)"""
    from trimesh.ray.ray_pyembree import RayMeshIntersector

    tm = trimesh.load(str(mesh_path), force="mesh", process=False)
    us, vs = np.meshgrid(np.arange(cam.width, dtype=float), np.arange(cam.height, dtype=float))
    d_cam = opencv_rays(cam, us.ravel(), vs.ravel())  # z = 1: planar depth = ray scale
    d_world = d_cam @ T[:3, :3].T
    norm = np.linalg.norm(d_world, axis=1)
    origin = T[:3, 3]
    loc, idx, _ = RayMeshIntersector(tm).intersects_location(
        np.tile(origin, (len(d_world), 1)), d_world / norm[:, None], multiple_hits=False
    )
    depth = np.full(len(d_world), np.nan)
    depth[idx] = np.linalg.norm(loc - origin, axis=1) / norm[idx]
    return depth.reshape(cam.height, cam.width)


@pytest.mark.slow
@pytest.mark.parametrize("lens", LENSES)
def test_depth_is_the_opencv_rays_depth(lens, tmp_path):
    """Every pixel of a 640 x 480 render of the demo terrain against OpenCV's ray for that pixel."""
    cam = LENSES[lens]
    out = tmp_path / lens
    render(
        RenderConfig.of(mesh=str(DEMO_MESH), out=str(out), n=1, device="cpu", altitude=(30.0, 51.0), **cam.settings()),
        progress=False,
    )
    ds = open_dataset(out)
    assert ds.manifest["camera"]["distortion"] == cam.distortion.as_dict()
    (s,) = list(ds.iter_samples())
    assert s.meta["distortion"] == {"model": cam.distortion.model, "coeffs": list(cam.distortion.coeffs)}
    ref = independent_depth(DEMO_MESH, cam, s.T_world_from_cam)
    assert not np.isnan(ref).any()
    err = np.abs(s.depth.astype(np.float64) - ref)
    print(
        f"\n{lens}: depth error median {np.median(err) * 1e3:.4f} mm, max {err.max() * 1e3:.4f} mm, "
        f"depth {ref.min():.1f}..{ref.max():.1f} m"
    )
    assert np.median(err) < 1e-3 and err.max() < 1e-2
    assert verify(out) == ([], 1)


CHECKER_SQUARE_M = 5.0
CHECKER_SQUARES = 40
SUPERSAMPLE = 3


@pytest.mark.slow
def test_refusal_without_custom_cameras(tmp_path):
    """Debian's Blender 3.4 has no custom cameras: a distorted lens is refused in one line, never rendered pinhole."""
    blender = shutil.which("blender")
    if blender is None:
        pytest.skip("no standalone blender on PATH")
    with pytest.raises(SynthgenError, match=r"has no custom \(OSL\) cameras, which a distorted lens needs") as exc:
        render(
            RenderConfig.of(
                mesh=str(DEMO_MESH), out=str(tmp_path / "old"), n=1, device="cpu", **DRONE.resized(64, 48).settings()
            ),
            progress=False,
            blender=blender,
        )
    assert "\n" not in str(exc.value)


@pytest.mark.slow
@pytest.mark.parametrize("lens", LENSES)
def test_checkerboard_corners_where_opencv_projects_them(lens, tmp_path):
    """A checkerboard plane through the lens: cornerSubPix finds each corner where projectPoints puts it.

    Rendered at 3x the resolution (K scaled, the same coefficients) and box-averaged back to 640 x 480,
    which anti-aliases the edges as a real sensor would."""
    cam = LENSES[lens]
    texels = 100
    board = (np.indices((CHECKER_SQUARES, CHECKER_SQUARES)).sum(0) % 2).astype(np.uint8) * 255
    texture = np.repeat(np.repeat(board, texels, 0), texels, 1)
    size = CHECKER_SQUARE_M * CHECKER_SQUARES
    v, f = grid_terrain(size, 2)
    path = write_textured_obj(tmp_path / "board.obj", v, f, np.dstack([texture] * 3))
    big = cam.resized(cam.width * SUPERSAMPLE)
    config = RenderConfig.of(
        mesh=str(path), out=str(tmp_path / "o"), n=1, device="cpu", altitude=(22.0, 28.0), tilt=8.0, **big.settings()
    ).resolved()
    mesh = load_mesh(path)
    pose = PoseSearch.for_mesh(config, mesh).find(0, 0, Rejections())
    with BlenderSession(scene_spec(config, mesh), tmp_path / "log.txt") as session:
        session.submit(pose)
        _, frame = session.receive()
    grey = cv2.cvtColor(frame.rgb, cv2.COLOR_RGB2GRAY).astype(np.float32)
    small = grey.reshape(cam.height, SUPERSAMPLE, cam.width, SUPERSAMPLE).mean(axis=(1, 3))
    # Board corners in the camera frame, and where OpenCV projects them.
    g = (np.arange(1, CHECKER_SQUARES) - CHECKER_SQUARES / 2) * CHECKER_SQUARE_M
    X, Y = np.meshgrid(g, g)
    local = np.column_stack([X.ravel(), Y.ravel(), np.zeros(X.size)]) - mesh.offset
    T = pose.T_local_from_cam
    cam_pts = (local - T[:3, 3]) @ T[:3, :3]
    expected = opencv_project(cam, cam_pts)
    # projectPoints maps points far outside the view into the image too (the polynomial turns back):
    # keep the corners OpenCV's own undistortion sends back to where they came from.
    back = opencv_rays(cam, expected[:, 0], expected[:, 1])[:, :2]
    seen = (cam_pts[:, 2] > 0) & (np.abs(back - cam_pts[:, :2] / cam_pts[:, 2:]).max(axis=1) < 1e-6)
    margin = 8
    inside = seen & (
        (expected[:, 0] > margin)
        & (expected[:, 0] < cam.width - 1 - margin)
        & (expected[:, 1] > margin)
        & (expected[:, 1] < cam.height - 1 - margin)
    )
    expected = expected[inside]
    assert len(expected) >= 12
    start = np.round(expected).astype(np.float32).reshape(-1, 1, 2)
    found = cv2.cornerSubPix(
        small, start.copy(), (4, 4), (-1, -1), (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-4)
    ).reshape(-1, 2)
    err = np.linalg.norm(found - expected, axis=1)
    print(f"\n{lens}: {len(err)} corners, error median {np.median(err):.4f} px, max {err.max():.4f} px")
    assert err.max() < 0.1


KALIBR_EQUI = """cam0:
  camera_model: pinhole
  distortion_coeffs: [-0.12935, 0.06833, -0.09959, 0.04718]
  distortion_model: equidistant
  intrinsics: [1200.43, 1201.83, 634.10, 432.22]
  resolution: [1280, 960]
"""


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["kalibr", "opencv", "ros"])
def test_camera_file_coefficients_reach_the_samples_bit_for_bit(kind, tmp_path):
    if kind == "kalibr":
        path, coeffs, model = tmp_path / "camchain.yaml", [-0.12935, 0.06833, -0.09959, 0.04718], "equidistant"
        path.write_text(KALIBR_EQUI)
    elif kind == "opencv":  # cv::FileStorage after cv::calibrateCamera with CALIB_RATIONAL_MODEL
        coeffs, model = [0.6123456789012345, -0.1234567890123456, 4.1e-4, -3.3e-4, 0.021, 0.93, 0.05, 0.008], "radtan"
        path = tmp_path / "calib.yaml"
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
        fs.write("image_width", 1280)
        fs.write("image_height", 960)
        fs.write("camera_matrix", np.array([[1067.31, 0, 641.2], [0, 1069.8, 478.9], [0, 0, 1]]))
        fs.write("distortion_coefficients", np.array([coeffs]))
        fs.release()
    else:  # ROS camera_calibration's ost.yaml
        coeffs, model = [-0.28340000000000004, 0.0981, 0.00027, -0.00041, -0.0152], "radtan"
        path = tmp_path / "ost.yaml"
        path.write_text(
            "image_width: 1280\nimage_height: 960\ncamera_name: cam\ncamera_matrix:\n  rows: 3\n  cols: 3\n"
            "  data: [1067.31, 0, 641.2, 0, 1069.8, 478.9, 0, 0, 1]\ndistortion_model: plumb_bob\n"
            f"distortion_coefficients:\n  rows: 1\n  cols: 5\n  data: {json.dumps(coeffs)}\n"
        )
    out = tmp_path / "ds"
    res = run_cli(
        "render",
        "--camera",
        str(path),
        "--width",
        "64",
        "--mesh",
        str(DEMO_MESH),
        "--n",
        "1",
        "--out",
        str(out),
        "--device",
        "cpu",
        "--quiet",
    )
    assert res.returncode == 0, res.stderr
    (s,) = list(open_dataset(out).iter_samples())
    assert s.meta["distortion"]["model"] == model
    assert s.meta["distortion"]["coeffs"] == coeffs  # float equality: the file's numbers, bit for bit
    assert (s.meta["width"], s.meta["height"]) == (64, 48)


def test_fisheye_opencv_file_says_so(tmp_path):
    path = tmp_path / "fisheye.yaml"
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", 1280)
    fs.write("image_height", 960)
    fs.write("distortion_model", "fisheye")
    fs.write("camera_matrix", RIG.resized(1280).K)
    fs.write("D", np.array(RIG.distortion.coeffs).reshape(4, 1))
    fs.release()
    cam = load_camera(path).resized(640, 480)
    assert cam.distortion == RIG.distortion
    np.testing.assert_allclose(cam.K, RIG.K, atol=1e-9)


def test_flags_override_the_files_lens(tmp_path):
    path = tmp_path / "camchain.yaml"
    path.write_text(KALIBR_EQUI)
    res = cli_in_process(
        "render",
        "--camera",
        str(path),
        "--distortion-model",
        "none",
        "--width",
        "64",
        "--mesh",
        str(DEMO_MESH),
        "--n",
        "1",
        "--out",
        str(tmp_path / "ds"),
        "--dry-run",
        "--png",
        str(tmp_path / "p.png"),
    )
    assert res.returncode == 0, res.stderr
    res = cli_in_process(
        "render",
        "--distortion-model",
        "radtan",
        "--distortion",
        "0.1",
        "--mesh",
        str(DEMO_MESH),
        "--n",
        "1",
        "--out",
        str(tmp_path / "ds2"),
    )
    assert res.returncode == 1 and res.stderr.strip().count("\n") == 0
    assert "radtan takes 4, 5 or 8 coefficients" in res.stderr


@pytest.mark.slow
def test_lit_shading_through_a_lens(wavy_mesh, tmp_path):
    """The sun-lit recipe through the rig's lens: lit RGB, depth still the exact cast along OpenCV's rays."""
    cam = RIG.resized(64)
    out = tmp_path / "lit"
    render(
        RenderConfig.of(
            mesh=str(wavy_mesh),
            out=str(out),
            n=2,
            device="cpu",
            shading="lit",
            samples=4,
            altitude=(10.0, 30.0),
            **cam.settings(),
        ),
        progress=False,
    )
    for s in open_dataset(out).iter_samples():
        assert s.rgb.mean() > 10
        ref = conftest.reference_depth(wavy_mesh, s.K, s.T_world_from_cam, 64, 48, distortion=s.meta["distortion"])
        assert np.abs(s.depth - ref).max() < 1e-3


@pytest.mark.slow
def test_verify_checks_the_lens(tmp_path):
    """verify: a sample whose lens is not the manifest's is reported; a dataset from before lens models
    (no distortion key anywhere, or only in the manifest of a resumed job) passes as the pinhole it is."""
    from tests.test_verify import damaged, edit_meta

    lens_ds = tmp_path / "lens"
    render(
        RenderConfig.of(mesh=str(DEMO_MESH), out=str(lens_ds), n=2, device="cpu", **RIG.resized(64).settings()),
        progress=False,
    )
    assert verify(lens_ds) == ([], 2)
    shard = "shards/shard-000000.tar"
    other = damaged(
        lens_ds,
        tmp_path / "other",
        shard=shard,
        edit=edit_meta("000000001", lambda m: m["distortion"]["coeffs"].__setitem__(0, -0.1293)),
    )
    assert verify(other)[0] == [f"{shard}: sample 000000001: distortion differs from the manifest's camera"]
    pinhole = tmp_path / "pinhole"
    render(
        RenderConfig.of(mesh=str(DEMO_MESH), out=str(pinhole), n=2, device="cpu", width=64, height=48), progress=False
    )
    old = damaged(pinhole, tmp_path / "old", shard=shard, edit=edit_meta("000000000", lambda m: m.pop("distortion")))
    assert verify(old) == ([], 2)
