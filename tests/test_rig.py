"""Rigs of cameras (``--rig``): every camera's depth is exact through its own lens from the chained pose.

A Kalibr camchain of a radial-tangential cam0 (a drone camera) and an equidistant cam1 (the paper's fisheye rig),
cam1 0.6 m to the right and turned 15 deg about y and 5 deg about x, at another resolution; each camera's depth is
checked pixel by pixel against an independent ray cast (OpenCV's undistortion, Embree through trimesh) from the
pose the test chains itself: the sample's cam0 pose times the mount it wrote into the camchain.
"""

from __future__ import annotations

import dataclasses
import json
import tarfile

import cv2
import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation

from synthgen.camera.model import Distortion, Intrinsics
from synthgen.commands.preview import preview_dataset
from synthgen.config import make_config
from synthgen.dataset.reader import open_dataset
from synthgen.dataset.verify import verify
from synthgen.errors import SynthgenError
from tests.conftest import DEMO_MESH, DRONE_CAMERA, RIG_CAMERA, run_cli
from tests.test_lens import independent_depth

# cam1 on cam0 (what the test knows; the camchain holds its inverse, Kalibr's T_c1_c0)
T_CAM0_FROM_CAM1 = np.eye(4)
T_CAM0_FROM_CAM1[:3, :3] = Rotation.from_euler("yx", [15.0, 5.0], degrees=True).as_matrix()
T_CAM0_FROM_CAM1[:3, 3] = [0.6, 0.02, -0.05]


def kalibr(camera, chained=None) -> dict:
    entry = {
        "camera_model": "pinhole",
        "intrinsics": [camera.fx, camera.fy, camera.cx, camera.cy],
        "distortion_model": camera.distortion.model,
        "distortion_coeffs": list(camera.distortion.coeffs),
        "resolution": [camera.width, camera.height],
        "rostopic": "/cam/image_raw",
    }
    if chained is not None:
        entry["T_cn_cnm1"] = np.linalg.inv(chained).tolist()
    return entry


@pytest.fixture(scope="module")
def camchain(tmp_path_factory):
    path = tmp_path_factory.mktemp("rig") / "camchain.yaml"
    cam1 = RIG_CAMERA.resized(640, 480)  # at --width 64 (cam0's 1280 / 20): 32 x 24
    path.write_text(yaml.safe_dump({"cam0": kalibr(DRONE_CAMERA), "cam1": kalibr(cam1, T_CAM0_FROM_CAM1)}))
    return path


@pytest.mark.slow
def test_each_camera_depth_is_exact_through_its_lens(camchain, tmp_path):
    out = tmp_path / "ds"
    result = run_cli(
        "render", "--mesh", str(DEMO_MESH), "--rig", str(camchain), "--width", "64", "--n", "2",
        "--altitude", "25", "45", "--outputs", "rgb,depth,normal", "--radar", "xwr18xx-aop", "--device", "cpu",
        "--out", str(out), "--quiet",
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    assert verify(out) == ([], 2)
    ds = open_dataset(out)
    (rig_camera,) = ds.manifest["cameras"]
    assert rig_camera["name"] == "cam1" and (rig_camera["width"], rig_camera["height"]) == (32, 24)
    np.testing.assert_allclose(rig_camera["T_cam0_from_cam"], T_CAM0_FROM_CAM1, atol=1e-12)
    assert ds.manifest["camera"]["width"] == 64 and ds.manifest["camera"]["distortion"]["model"] == "radtan"
    for s in ds.iter_samples():
        views = s.cameras
        assert list(views) == ["cam0", "cam1"]
        cam0, cam1 = views["cam0"], views["cam1"]
        assert cam1.rgb.shape == (24, 32, 3) and cam1.normal is not None and cam1.normal.shape == (24, 32, 3)
        chained = cam0.T_world_from_cam @ T_CAM0_FROM_CAM1  # the test's own chain
        np.testing.assert_allclose(cam1.T_world_from_cam, chained, atol=1e-9)
        lenses = ((cam0, DRONE_CAMERA.resized(64), cam0.T_world_from_cam), (cam1, RIG_CAMERA.resized(32), chained))
        for view, intr, T in lenses:
            np.testing.assert_allclose(view.K, intr.K, atol=1e-9)
            ref = independent_depth(DEMO_MESH, intr, T)
            assert not np.isnan(ref).any(), f"{view.name} sees past the mesh: the sky rule holds for every camera"
            err = np.abs(view.depth.astype(np.float64) - ref)
            print(f"\n{s.key} {view.name}: depth error median {np.median(err) * 1e3:.4f}, max {err.max() * 1e3:.4f} mm")
            assert np.median(err) < 1e-3 and err.max() < 1e-2, view.name
    # the trainer's --camera cam1: cam1's images, lens and pose
    from synthgen.train.data import open_source

    raw = open_source(out, "cam1").load(0)
    first = next(iter(ds.iter_samples())).cameras["cam1"]
    assert np.array_equal(raw.rgb, first.rgb) and np.array_equal(raw.depth, first.depth)
    assert raw.camera is not None and raw.camera.distortion.model == "equidistant" and raw.camera.width == 32
    np.testing.assert_allclose(raw.T_world_from_cam, first.T_world_from_cam)
    sample0 = next(iter(ds.iter_samples()))  # the radar's returns land where they do through cam0
    T_cam0_from_radar = np.asarray(sample0.meta["radar"]["T_cam_from_radar"])
    assert raw.T_cam_from_radar is not None
    np.testing.assert_allclose(
        raw.T_world_from_cam @ raw.T_cam_from_radar, sample0.T_world_from_cam @ T_cam0_from_radar, atol=1e-9
    )
    with pytest.raises(SynthgenError, match="--camera cam7: the dataset's cameras are cam0, cam1"):
        open_source(out, "cam7")
    panels = preview_dataset(out, tmp_path / "preview.png", n=2)["panels"]
    assert {"000000000.cameras", "000000001.cameras"} <= set(panels)  # each sample's other cameras, drawn
    from tests.test_view import read_recording  # Rerun's reader of the .rrd

    done = run_cli("view", str(out), "--rrd", str(tmp_path / "v.rrd"))
    assert done.returncode == 0, done.stderr
    rec = read_recording(tmp_path / "v.rrd")
    mount = rec["/world/cameras/000000000/cam1"]  # cam1's frustum on its mount, under cam0's pose
    np.testing.assert_allclose(mount["Transform3D:translation"][0][0], T_CAM0_FROM_CAM1[:3, 3], atol=1e-6)
    R = np.asarray(mount["Transform3D:mat3x3"][0][0]).reshape(3, 3, order="F")  # Rerun's Mat3x3: column-major
    np.testing.assert_allclose(R, T_CAM0_FROM_CAM1[:3, :3], atol=1e-6)
    assert rec["/world/cameras/000000000/cam1/image"]["Pinhole:resolution"][0][0] == [32.0, 24.0]
    with tarfile.open(next((out / "shards").glob("*.tar"))) as tar:
        names = tar.getnames()
    assert names[:8] == [f"000000000.{m}" for m in ("rgb.png", "depth.exr", "normal.exr", "radar.npy", "cam1.rgb.png",
                                                       "cam1.depth.exr", "cam1.normal.exr", "json")]  # fmt: skip


def test_rig_is_refused_where_it_makes_no_sense(camchain, tmp_path):
    base = {"mesh": str(DEMO_MESH), "out": str(tmp_path / "o"), "rig": str(camchain)}
    with pytest.raises(SynthgenError, match="a twin's shots are photos of one camera each"):
        make_config({**base, "poses": str(tmp_path / "cameras.json")})
    level = tmp_path / "level.yaml"  # cam1 0.3 m to the right of cam0, of cam0's size
    beside = np.eye(4)
    beside[0, 3] = 0.3
    level.write_text(yaml.safe_dump({"cam0": kalibr(DRONE_CAMERA), "cam1": kalibr(DRONE_CAMERA, beside)}))
    lone = tmp_path / "lone.yaml"
    lone.write_text(yaml.safe_dump({"cam0": kalibr(DRONE_CAMERA)}))
    with pytest.raises(SynthgenError, match="has cam0 alone"):
        make_config({**base, "rig": str(lone), "n": 1})
    with pytest.raises(SynthgenError, match="makes cam1 32.5 px wide: pick a width"):
        make_config({**base, "n": 1, "width": 65, "height": 49})
    with pytest.raises(SynthgenError, match="--stereo names two cameras of a rig: it needs --rig FILE"):
        make_config({**base, "n": 1, "rig": None, "stereo": ("cam0", "cam1")})
    with pytest.raises(SynthgenError, match="the rig has no cam2 \\(it has cam0, cam1\\)"):
        make_config({**base, "n": 1, "stereo": ("cam0", "cam2")})
    with pytest.raises(SynthgenError, match="the pair is 64x48 and 32x24; a stereo pair is of one size"):
        make_config({**base, "n": 1, **DRONE_CAMERA.resized(64).settings(), "stereo": ("cam0", "cam1")})
    with pytest.raises(SynthgenError, match="cam0 is not to the right of cam1 .*name the left camera first"):
        make_config(
            {**base, "n": 1, **DRONE_CAMERA.resized(64).settings(), "rig": str(level), "stereo": ("cam1", "cam0")}
        )
    result = run_cli("render", "--mesh", str(DEMO_MESH), "--rig", str(camchain), "--camera", str(camchain),
                     "--n", "1", "--out", str(tmp_path / "o2"))  # fmt: skip
    assert result.returncode != 0 and "holds the job's camera (its cam0): leave --camera out" in result.stderr
    assert not (tmp_path / "o2").exists()


def test_record_holds_the_cameras_numbers_not_the_files_name(camchain, tmp_path):
    settings = {"mesh": str(DEMO_MESH), "out": str(tmp_path / "o"), "n": 1, "rig": str(camchain),
                **DRONE_CAMERA.resized(64).settings()}  # fmt: skip
    record = make_config(settings).dataset_settings()
    (cam1,) = record["rig"]
    assert cam1["name"] == "cam1" and str(camchain) not in json.dumps(record)
    assert "rig" not in make_config({k: v for k, v in settings.items() if k != "rig"}).dataset_settings()


@pytest.mark.slow
def test_stereo_disparity_is_exact_on_the_rectified_pair(tmp_path):
    """A forward pair of radial-tangential cameras 0.5 m apart, toed in 1 deg: the test rectifies it with
    cv2.stereoRectify itself and casts every rectified left pixel's ray into the mesh (Embree): the hit's depth
    gives fx B / Z, and projecting the hit into the rectified right camera gives the same row and u - d."""
    cam0 = DRONE_CAMERA.resized(64)
    lens = Distortion("radtan", (-0.2, 0.06, 0.0, 0.0))
    cam1 = dataclasses.replace(cam0, fx=cam0.fx * 0.99, cx=cam0.cx + 0.7, distortion=lens)
    mount = np.eye(4)
    mount[:3, :3] = Rotation.from_euler("y", -1.0, degrees=True).as_matrix()
    mount[:3, 3] = [0.5, 0.0, 0.01]
    chain = tmp_path / "pair.yaml"
    chain.write_text(yaml.safe_dump({"cam0": kalibr(cam0), "cam1": kalibr(cam1, mount)}))
    out = tmp_path / "ds"
    result = run_cli(
        "render", "--mesh", str(DEMO_MESH), "--rig", str(chain), "--stereo", "cam0", "cam1", "--n", "2",
        "--altitude", "25", "45", "--device", "cpu", "--out", str(out), "--quiet",
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    assert verify(out) == ([], 2)
    T_cam1_from_cam0 = np.linalg.inv(mount)
    R1, R2, P1, P2, *_ = cv2.stereoRectify(
        cam0.K, np.array(cam0.distortion.coeffs), cam1.K, np.array(cam1.distortion.coeffs), (64, 48),
        T_cam1_from_cam0[:3, :3], T_cam1_from_cam0[:3, 3], flags=cv2.CALIB_ZERO_DISPARITY, alpha=0.0,
    )  # fmt: skip
    fx, B = P1[0, 0], -P2[0, 3] / P2[0, 0]
    assert B == pytest.approx(0.5, abs=0.02)
    ds = open_dataset(out)
    assert ds.manifest["stereo"]["baseline_m"] == pytest.approx(B, rel=1e-9)
    for s in ds.iter_samples():
        left, right = np.eye(4), np.eye(4)
        left[:3, :3], right[:3, :3] = R1.T, R2.T
        T_world_from_left = s.T_world_from_cam @ left
        T_world_from_right = s.T_world_from_cam @ mount @ right
        np.testing.assert_allclose(s.meta["stereo"]["T_world_from_left"], T_world_from_left, atol=1e-9)
        rectified = Intrinsics(64, 48, P1[0, 0], P1[1, 1], P1[0, 2], P1[1, 2])
        Z = independent_depth(DEMO_MESH, rectified, T_world_from_left)
        assert not np.isnan(Z).any()
        d = s.extra["stereo.disparity"].astype(np.float64)
        np.testing.assert_allclose(d, fx * B / Z, rtol=1e-4)  # Embree's float32 hits: about 10 um at 40 m
        us, vs = np.meshgrid(np.arange(64.0), np.arange(48.0))
        rays = np.stack([(us - P1[0, 2]) / P1[0, 0], (vs - P1[1, 2]) / P1[1, 1], np.ones_like(us)], axis=-1)
        X_world = (rays * Z[..., None]) @ T_world_from_left[:3, :3].T + T_world_from_left[:3, 3]
        in_right = (X_world - T_world_from_right[:3, 3]) @ T_world_from_right[:3, :3]  # the right camera's frame
        u_r = P2[0, 0] * in_right[..., 0] / in_right[..., 2] + P2[0, 2]
        v_r = P2[1, 1] * in_right[..., 1] / in_right[..., 2] + P2[1, 2]
        np.testing.assert_allclose(v_r, vs, atol=1e-3)  # rectified: the same row
        np.testing.assert_allclose(us - u_r, d, atol=1e-3)  # and the disparity apart
        assert s.extra["stereo.left"].shape == s.extra["stereo.right"].shape == (48, 64, 3)
    # export --format stereo: left/right/disparity folders with Middlebury's calib.txt, read back by readers written
    # here from the formats' documents (PFM: a text header "Pf", width height, a negative scale for little-endian,
    # then rows bottom up) and by OpenCV's own PFM reader
    from synthgen.commands.export import export

    export(out, tmp_path / "pair", "stereo")
    export(out, tmp_path / "kitti", "stereo", "png")
    calib = dict(line.split("=", 1) for line in (tmp_path / "pair" / "calib.txt").read_text().splitlines())
    assert float(calib["baseline"]) == pytest.approx(1000 * B, rel=1e-9) and calib["width"] == "64"
    assert np.fromstring(calib["cam0"].strip("[]").replace(";", " "), sep=" ").reshape(3, 3)[0, 0] == pytest.approx(fx)
    for s in ds.iter_samples():
        raw = (tmp_path / "pair" / "disparity" / f"{s.key}.pfm").read_bytes()
        magic, size, scale, data = raw.split(b"\n", 3)
        w, h = (int(v) for v in size.split())
        assert magic == b"Pf" and float(scale) < 0 and (w, h) == (64, 48)
        pfm = np.frombuffer(data, dtype="<f4").reshape(h, w)[::-1]
        np.testing.assert_array_equal(pfm, s.extra["stereo.disparity"])
        np.testing.assert_array_equal(cv2.imread(str(tmp_path / "pair" / "disparity" / f"{s.key}.pfm"), -1), pfm)
        kitti = cv2.imread(str(tmp_path / "kitti" / "disparity" / f"{s.key}.png"), cv2.IMREAD_UNCHANGED)
        assert kitti.dtype == np.uint16 and np.abs(kitti / 256.0 - pfm).max() <= 1 / 512 + 1e-6
        left = cv2.imread(str(tmp_path / "pair" / "left" / f"{s.key}.png"))[:, :, ::-1]
        np.testing.assert_array_equal(left, s.extra["stereo.left"])


@pytest.mark.slow
def test_in_a_sequence_every_camera_moves_with_the_rig(camchain, tmp_path):
    """A survey flight's frames: cam1 rides on cam0 at its mount, frame by frame, its depth exact where it sees
    the mesh (0 past it, as a sequence's cam0 has)."""
    out = tmp_path / "seq"
    result = run_cli(
        "render", "--mesh", str(DEMO_MESH), "--rig", str(camchain), "--width", "64", "--trajectory", "survey",
        "--frames", "3", "--device", "cpu", "--out", str(out), "--quiet",
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    assert verify(out) == ([], 3)
    for s in open_dataset(out).iter_samples():
        cam1 = s.cameras["cam1"]
        chained = s.T_world_from_cam @ T_CAM0_FROM_CAM1
        np.testing.assert_allclose(cam1.T_world_from_cam, chained, atol=1e-9)
        ref = independent_depth(DEMO_MESH, RIG_CAMERA.resized(32), chained)
        seen, cast = cam1.depth > 0, ~np.isnan(ref)
        assert seen.mean() > 0.5 and (seen == cast).mean() > 0.99  # the mesh's rim: a pixel may graze it
        both = seen & cast
        assert np.median(np.abs(cam1.depth[both] - ref[both])) < 1e-3
    # EuRoC: the rig's cam1 (and its depth) as mav0/cam1, its T_BS the body's (cam0's, without an IMU) to it
    from synthgen.commands.export import export

    export(out, tmp_path / "euroc", "euroc")
    mav = tmp_path / "euroc" / "seq_000" / "mav0"
    sensor = yaml.safe_load((mav / "cam1" / "sensor.yaml").read_text())
    np.testing.assert_allclose(np.reshape(sensor["T_BS"]["data"], (4, 4)), T_CAM0_FROM_CAM1, atol=1e-12)
    assert sensor["resolution"] == [32, 24] and sensor["distortion_model"] == "equidistant"
    assert len(list((mav / "cam1" / "data").glob("*.png"))) == len(list((mav / "depth1" / "data").glob("*.exr"))) == 3
