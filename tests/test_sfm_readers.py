"""Pose sources written by independent writers in each format's documented conventions, read back:
poses to 1 mm / 0.01 degrees, lenses against each tool's own projection formula through OpenCV."""

from __future__ import annotations

import csv
import json
import struct

import cv2
import numpy as np
import pytest

from synthgen.camera.model import Distortion
from synthgen.commands.export import POSE_COLUMNS, pose_row
from synthgen.errors import SynthgenError
from synthgen.poses.sfm import read_poses
from tests.sfm_writers import (
    assert_same_pose,
    cam_from_world,
    opencv_pixels,
    points_in_view,
    quaternion_wxyz,
    random_poses,
    synthgen_pixels,
)

W, H = 1600, 1200


def assert_same_shots(a, b):
    assert [(s.name, s.intrinsics, s.image) for s in a.shots] == [(s.name, s.intrinsics, s.image) for s in b.shots]
    assert all(np.array_equal(s.T_world_from_cam, t.T_world_from_cam) for s, t in zip(a.shots, b.shots))


# COLMAP cameras: model, params in COLMAP's order (colmap.github.io/cameras.html)
COLMAP_CAMERAS = {
    1: ("SIMPLE_PINHOLE", [1400.0, 801.3, 598.2]),
    2: ("PINHOLE", [1400.0, 1402.5, 797.9, 601.4]),
    3: ("SIMPLE_RADIAL", [1390.0, 800.6, 600.1, -0.05]),
    4: ("RADIAL", [1390.0, 800.6, 600.1, -0.05, 0.01]),
    5: ("OPENCV", [1401.0, 1399.0, 803.2, 596.7, -0.08, 0.02, 0.0007, -0.0004]),
    6: ("OPENCV_FISHEYE", [700.0, 701.0, 799.5, 600.5, -0.03, 0.004, -0.001, 0.0002]),
    7: ("FULL_OPENCV", [1401.0, 1399.0, 803.2, 596.7, -0.08, 0.02, 0.0007, -0.0004, 0.003, 0.01, -0.002, 0.001]),
}
COLMAP_IDS = {
    "SIMPLE_PINHOLE": 0,
    "PINHOLE": 1,
    "SIMPLE_RADIAL": 2,
    "RADIAL": 3,
    "OPENCV": 4,
    "OPENCV_FISHEYE": 5,
    "FULL_OPENCV": 6,
    "FOV": 7,
}


def colmap_expected(model: str, params: list[float], R, t, world) -> np.ndarray:
    """COLMAP's pixel (its convention: first pixel centre at 0.5) by COLMAP's model equations."""
    if model in ("SIMPLE_PINHOLE", "SIMPLE_RADIAL", "RADIAL"):
        f, cx, cy, *k = params
        K = np.array([[f, 0, cx], [0, f, cy], [0, 0, 1.0]])
        return opencv_pixels(R, t, K, (k + [0.0, 0.0])[:2] + [0.0, 0.0], world)  # radial k1 (k2), no tangential
    fx, fy, cx, cy, *k = params
    K = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]])
    return opencv_pixels(R, t, K, k or [0.0] * 4, world, fisheye=model == "OPENCV_FISHEYE")


def write_colmap_txt(d, poses, cameras, names):
    lines = ["# Camera list with one line of data per camera:", "#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]"]
    lines += [f"{i} {m} {W} {H} " + " ".join(repr(p) for p in ps) for i, (m, ps) in cameras.items()]
    (d / "cameras.txt").write_text("\n".join(lines) + "\n")
    lines = ["# Image list with two lines of data per image:"]
    for i, (T, name) in enumerate(zip(poses, names), start=1):
        R, t = cam_from_world(T)
        q = quaternion_wxyz(R)
        cam = list(cameras)[(i - 1) % len(cameras)]
        lines += [f"{i} {' '.join(repr(float(v)) for v in (*q, *t))} {cam} {name}", "1.5 2.5 -1 10.0 20.0 3"]
    (d / "images.txt").write_text("\n".join(lines) + "\n")
    (d / "points3D.txt").write_text("# 3D point list\n1 1.0 2.0 3.0 10 20 30 0.5 1 0\n2 -4.0 5.5 6.0 1 2 3 0.1 1 1\n")


def write_colmap_bin(d, poses, cameras, names):
    """read_write_model.py's layouts: little endian, counts as uint64."""
    with open(d / "cameras.bin", "wb") as f:
        f.write(struct.pack("<Q", len(cameras)))
        for i, (m, ps) in cameras.items():
            f.write(struct.pack("<iiQQ", i, COLMAP_IDS[m], W, H) + struct.pack(f"<{len(ps)}d", *ps))
    with open(d / "images.bin", "wb") as f:
        f.write(struct.pack("<Q", len(poses)))
        for i, (T, name) in enumerate(zip(poses, names), start=1):
            R, t = cam_from_world(T)
            cam = list(cameras)[(i - 1) % len(cameras)]
            f.write(struct.pack("<idddddddi", i, *quaternion_wxyz(R), *t, cam) + name.encode() + b"\x00")
            f.write(struct.pack("<Q", 2) + struct.pack("<ddq", 1.5, 2.5, -1) + struct.pack("<ddq", 10.0, 20.0, 3))
    with open(d / "points3D.bin", "wb") as f:
        f.write(struct.pack("<Q", 2))
        for pid, xyz, rgb in ((1, (1.0, 2.0, 3.0), (10, 20, 30)), (2, (-4.0, 5.5, 6.0), (1, 2, 3))):
            f.write(struct.pack("<QdddBBBd", pid, *xyz, *rgb, 0.5) + struct.pack("<Q", 1) + struct.pack("<ii", 1, 0))


@pytest.mark.parametrize("writer", [write_colmap_txt, write_colmap_bin], ids=["txt", "bin"])
def test_colmap_model(tmp_path, writer):
    poses = random_poses(1, len(COLMAP_CAMERAS) * 2)
    names = [f"DJI_{i:04d}.JPG" for i in range(len(poses))][::-1]
    writer(tmp_path, poses, COLMAP_CAMERAS, names)
    rec = read_poses(tmp_path)
    assert rec.source.startswith("colmap") and [s.name for s in rec.shots] == sorted(names)
    np.testing.assert_array_equal(rec.points, [[1.0, 2.0, 3.0], [-4.0, 5.5, 6.0]])
    np.testing.assert_array_equal(rec.colors, [[10, 20, 30], [1, 2, 3]])
    by_name = {s.name: s for s in rec.shots}
    for i, (T, name) in enumerate(zip(poses, names)):
        shot = by_name[name]
        assert_same_pose(shot.T_world_from_cam, T)
        model, params = COLMAP_CAMERAS[list(COLMAP_CAMERAS)[i % len(COLMAP_CAMERAS)]]
        world = points_in_view(T, i)
        expected = colmap_expected(model, params, *cam_from_world(T), world)
        np.testing.assert_allclose(synthgen_pixels(shot, world) + 0.5, expected, atol=1e-6)  # COLMAP: centres at +0.5
    assert_same_shots(read_poses(tmp_path / f"images.{'txt' if writer is write_colmap_txt else 'bin'}"), rec)


def opensfm_expected(cam: dict, R, t, world) -> np.ndarray:
    """OpenSfM's models (docs geometry.rst) via OpenCV: normalised coordinates, then H = [[s, 0, (w-1)/2], ...]."""
    s = max(cam["width"], cam["height"])
    ox, oy = (cam["width"] - 1) / 2, (cam["height"] - 1) / 2
    if cam["projection_type"] in ("brown", "fisheye_opencv"):
        K = np.array(
            [[cam["focal_x"] * s, 0, cam["c_x"] * s + ox], [0, cam["focal_y"] * s, cam["c_y"] * s + oy], [0, 0, 1.0]]
        )
        if cam["projection_type"] == "fisheye_opencv":
            return opencv_pixels(R, t, K, [cam[k] for k in ("k1", "k2", "k3", "k4")], world, fisheye=True)
        return opencv_pixels(R, t, K, [cam[k] for k in ("k1", "k2", "p1", "p2", "k3")], world)
    K = np.array([[cam["focal"] * s, 0, ox], [0, cam["focal"] * s, oy], [0, 0, 1.0]])
    return opencv_pixels(R, t, K, [cam["k1"], cam["k2"], 0.0, 0.0], world, fisheye=cam["projection_type"] == "fisheye")


OPENSFM_CAMERAS = {
    "v2 dji 4000 3000 brown 0.85": {
        "projection_type": "brown",
        "width": W,
        "height": H,
        "focal_x": 0.86,
        "focal_y": 0.861,
        "c_x": 0.004,
        "c_y": -0.003,
        "k1": -0.12,
        "k2": 0.03,
        "k3": -0.004,
        "p1": 0.0006,
        "p2": -0.0004,
    },
    "v2 gopro perspective": {
        "projection_type": "perspective",
        "width": W,
        "height": H,
        "focal": 0.85,
        "k1": -0.11,
        "k2": 0.02,
    },
    "v2 fish": {"projection_type": "fisheye", "width": W, "height": H, "focal": 0.5, "k1": -0.03, "k2": 0.004},
    "v2 fish cv": {
        "projection_type": "fisheye_opencv",
        "width": W,
        "height": H,
        "focal_x": 0.5,
        "focal_y": 0.501,
        "c_x": 0.002,
        "c_y": -0.001,
        "k1": -0.03,
        "k2": 0.004,
        "k3": -0.001,
        "k4": 0.0002,
    },
}


def write_opensfm(path, poses, names, cameras, points=((1.0, 2.0, 3.0),)):
    """reconstruction.json as OpenSfM's io.reconstructions_to_json writes it."""
    ids = list(cameras)
    shots = {}
    for i, (T, name) in enumerate(zip(poses, names)):
        R, t = cam_from_world(T)
        shots[name] = {
            "rotation": cv2.Rodrigues(R)[0].ravel().tolist(),
            "translation": t.tolist(),
            "camera": ids[i % len(ids)],
            "capture_time": 0.0,
            "gps_dop": 5.0,
        }
    pts = {str(i): {"coordinates": list(p), "color": [200, 100, 50]} for i, p in enumerate(points)}
    path.write_text(
        json.dumps(
            [
                {
                    "cameras": cameras,
                    "shots": shots,
                    "points": pts,
                    "reference_lla": {"latitude": 47.0, "longitude": 8.0, "altitude": 0.0},
                }
            ]
        )
    )


def test_opensfm_reconstruction(tmp_path):
    poses = random_poses(2, 8)
    names = [f"IMG_{i}.jpg" for i in range(8)]
    write_opensfm(tmp_path / "reconstruction.json", poses, names, OPENSFM_CAMERAS)
    (tmp_path / "images").mkdir()
    (tmp_path / "images" / "IMG_3.jpg").write_bytes(b"jpeg")
    rec = read_poses(tmp_path)
    assert [s.name for s in rec.shots] == names and rec.points.tolist() == [[1.0, 2.0, 3.0]]
    assert rec.colors.tolist() == [[200, 100, 50]]
    assert [s.image for s in rec.shots] == [None] * 3 + [tmp_path / "images" / "IMG_3.jpg"] + [None] * 4
    cams = list(OPENSFM_CAMERAS.values())
    for i, (shot, T) in enumerate(zip(rec.shots, poses)):
        assert_same_pose(shot.T_world_from_cam, T)
        world = points_in_view(T, i)
        expected = opensfm_expected(cams[i % len(cams)], *cam_from_world(T), world)
        np.testing.assert_allclose(synthgen_pixels(shot, world), expected, atol=1e-6)
    assert_same_shots(read_poses(tmp_path / "reconstruction.json"), rec)


def pix4d_expected(f, cx, cy_up, R1, R2, R3, T1, T2, R_cv, t_cv, world) -> np.ndarray:
    """Pix4D's article ("How are the internal and external camera parameters defined"): PATB camera
    axes (X' right, Y' up, looking down -Z'), x_h = X'/Z', pixel = -f x_hd + c from the lower-left
    corner; returned with v measured down from the top (H - y)."""
    cam = world @ R_cv.T + t_cv
    X, Y, Z = cam[:, 0], -cam[:, 1], -cam[:, 2]
    xh, yh = X / Z, Y / Z
    r2 = xh**2 + yh**2
    radial = 1 + R1 * r2 + R2 * r2**2 + R3 * r2**3
    xhd = radial * xh + 2 * T1 * xh * yh + T2 * (r2 + 2 * xh**2)
    yhd = radial * yh + T1 * (r2 + 2 * yh**2) + 2 * T2 * xh * yh
    return np.column_stack([-f * xhd + cx, H - (-f * yhd + cy_up)])


def test_pix4d_parameters(tmp_path):
    poses = random_poses(3, 4, centre=(120.0, -40.0, 95.0))
    f, cx, cy_up = 1350.7, 803.4, 610.2
    R1, R2, R3, T1, T2 = -0.0412, 0.0123, -0.0031, 0.0021, -0.0037
    lines = [
        "fileName imageWidth imageHeight",
        "camera matrix K [3x3]",
        "radial distortion [3x1]",
        "tangential distortion [2x1]",
        "camera position t [3x1]",
        "camera rotation R [3x3]",
        "camera model m = K [R|-Rt] X",
        "",
    ]
    for i, T in enumerate(poses):
        R, _ = cam_from_world(T)
        K = [[f, 0, cx], [0, f, H - cy_up], [0, 0, 1]]  # the file's K: v down from the top-left
        lines += [
            f"P{i}.JPG {W} {H}",
            *(" ".join(repr(float(v)) for v in row) for row in K),
            f"{R1!r} {R2!r} {R3!r}",
            f"{T1!r} {T2!r}",
            " ".join(repr(float(v)) for v in T[:3, 3]),
            *(" ".join(repr(float(v)) for v in row) for row in R),
        ]
    params = tmp_path / "1_initial" / "params"
    params.mkdir(parents=True)
    (params / "site_calibrated_camera_parameters.txt").write_text("\n".join(lines) + "\n")
    (params / "site_offset.xyz").write_text("2684000.000 1247000.000 400.000\n")
    rec = read_poses(tmp_path)
    assert rec.source.startswith("pix4d") and len(rec.points) == 0
    for i, (shot, T) in enumerate(zip(rec.shots, poses)):
        assert shot.name == f"P{i}.JPG"
        assert_same_pose(shot.T_world_from_cam, T)
        world = points_in_view(T, i)
        expected = pix4d_expected(f, cx, cy_up, R1, R2, R3, T1, T2, *cam_from_world(T), world)
        np.testing.assert_allclose(synthgen_pixels(shot, world), expected, atol=1e-6)
    (params / "site_offset.xyz").unlink()
    with pytest.raises(SynthgenError, match="site_offset.xyz is missing"):
        read_poses(params / "site_calibrated_camera_parameters.txt")


def test_poses_csv_round_trips_export_rows(tmp_path):
    """Rows as synthgen export writes them (pose_row), and a hand-written flight log with the documented header."""
    poses = random_poses(4, 3)
    lenses = [
        Distortion(),
        Distortion("radtan", (-0.1, 0.01, 0.001, -0.0005, 0.002)),
        Distortion("equidistant", (-0.12935, 0.06833, -0.09959, 0.04718)),
    ]
    rows = []
    for i, (T, lens) in enumerate(zip(poses, lenses)):
        meta = {
            "index": i,
            "width": 640,
            "height": 480,
            "K": [[600.2, 0, 316.8], [0, 600.9, 215.86], [0, 0, 1]],
            "T_world_from_cam": T.tolist(),
            "distortion": lens.as_dict(),
            **dict.fromkeys(
                (
                    "altitude_m",
                    "ground_z_m",
                    "tilt_x_deg",
                    "tilt_y_deg",
                    "yaw_deg",
                    "off_nadir_deg",
                    "depth_min_m",
                    "depth_max_m",
                ),
                1.0,
            ),
        }
        rows.append(pose_row((f"rgb/{i:09d}.png", f"depth/{i:09d}.exr"), meta))
    (tmp_path / "poses.csv").write_text("\n".join(",".join(r) for r in [list(POSE_COLUMNS), *rows]) + "\n")
    (tmp_path / "rgb").mkdir()
    (tmp_path / "rgb" / "000000001.png").write_bytes(b"png")
    rec = read_poses(tmp_path / "poses.csv")
    for shot, T, lens in zip(rec.shots, poses, lenses):
        np.testing.assert_array_equal(shot.T_world_from_cam, T)  # exactly: repr
        assert shot.intrinsics.distortion == lens and shot.intrinsics.K.tolist() == [
            [600.2, 0, 316.8],
            [0, 600.9, 215.86],
            [0, 0, 1],
        ]
    assert [s.image for s in rec.shots] == [None, tmp_path / "rgb" / "000000001.png", None]

    with open(tmp_path / "log.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["image", "width", "height", "fx", "fy", "cx", "cy", *(f"T{r}{c}" for r in "0123" for c in "0123")])
        w.writerow(["/data/a.jpg", 640, 480, 600, 600, 319.5, 239.5, *np.eye(4).ravel()])
    (shot,) = read_poses(tmp_path / "log.csv").shots
    assert shot.name == "/data/a.jpg" and shot.intrinsics.is_pinhole and shot.image is None


def test_refusals(tmp_path):
    (tmp_path / "empty").mkdir()
    write_colmap_txt(tmp_path / "empty", [], COLMAP_CAMERAS, [])
    with pytest.raises(SynthgenError, match="holds no shots") as err:
        read_poses(tmp_path / "empty")
    assert "\n" not in str(err.value)

    (tmp_path / "fov").mkdir()
    write_colmap_bin(tmp_path / "fov", random_poses(5, 1), {1: ("FOV", [1400.0, 1400.0, 800.0, 600.0, 0.9])}, ["a.jpg"])
    with pytest.raises(SynthgenError, match="COLMAP camera model FOV is not supported"):
        read_poses(tmp_path / "fov")

    write_opensfm(
        tmp_path / "sph.json",
        random_poses(5, 1),
        ["a.jpg"],
        {"c": {"projection_type": "spherical", "width": 4000, "height": 2000}},
    )
    with pytest.raises(SynthgenError, match="projection_type 'spherical' is not supported"):
        read_poses(tmp_path / "sph.json")
    write_opensfm(tmp_path / "none.json", [], [], OPENSFM_CAMERAS)
    with pytest.raises(SynthgenError, match="holds no shots"):
        read_poses(tmp_path / "none.json")

    (tmp_path / "notes.txt").write_text("hello\n")
    with pytest.raises(SynthgenError, match="cannot tell what .* holds; expected an OpenSfM reconstruction") as err:
        read_poses(tmp_path / "notes.txt")
    assert "\n" not in str(err.value)
    with pytest.raises(SynthgenError, match="directory holding none of"):
        read_poses(tmp_path / "fov" / "..")
    with pytest.raises(SynthgenError, match="does not exist"):
        read_poses(tmp_path / "missing")


def test_colmap_project_with_sparse_0_and_images(tmp_path):
    poses = random_poses(6, 2)
    (tmp_path / "sparse" / "0").mkdir(parents=True)
    (tmp_path / "images").mkdir()
    write_colmap_bin(tmp_path / "sparse" / "0", poses, {1: COLMAP_CAMERAS[5]}, ["a.jpg", "b.jpg"])
    (tmp_path / "images" / "b.jpg").write_bytes(b"jpeg")
    rec = read_poses(tmp_path)
    assert [s.image for s in rec.shots] == [None, tmp_path / "images" / "b.jpg"]
    for shot, T in zip(rec.shots, poses):
        assert_same_pose(shot.T_world_from_cam, T)
