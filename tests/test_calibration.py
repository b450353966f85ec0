"""Calibration import: real Kalibr / OpenCV / ROS files -> the K every rendered sample records."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from synthgen.camera.calibration import load_camera
from synthgen.config import RenderConfig
from synthgen.dataset.reader import open_dataset
from synthgen.errors import SynthgenError
from synthgen.job.run import render
from tests.conftest import DEMO_MESH, reference_depth

# A square-pixel calibration at the paper's sensor resolution (1280 x 960, four times the network's).
FX, CX, CY = 1067.31, 641.2, 478.9

KALIBR = f"""cam0:
  cam_overlaps: []
  camera_model: pinhole
  distortion_coeffs: [-0.28, 0.07, 0.0002, -0.0001]
  distortion_model: radtan
  intrinsics: [{FX}, {FX}, {CX}, {CY}]
  resolution: [1280, 960]
  rostopic: /cam0/image_raw
"""


def write_opencv(path: Path, fx: float, fy: float, cx: float, cy: float, width: int = 1280, height: int = 960) -> Path:
    """The file cv::FileStorage writes after cv::calibrateCamera (YAML or JSON by the suffix)."""
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", width)
    fs.write("image_height", height)
    fs.write("camera_matrix", np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1]], dtype=np.float64))
    fs.write("distortion_coefficients", np.array([[-0.28, 0.07, 0.0002, -0.0001, 0.0]]))
    fs.release()
    return path


def scaled_K(s: float) -> np.ndarray:
    """By hand: focal lengths scale, pixel centres keep their place (u' = (u + 0.5) s - 0.5)."""
    return np.array([[FX * s, 0, (CX + 0.5) * s - 0.5], [0, FX * s, (CY + 0.5) * s - 0.5], [0, 0, 1]])


@pytest.fixture
def kalibr(tmp_path) -> Path:
    p = tmp_path / "camchain.yaml"
    p.write_text(KALIBR)
    return p


@pytest.mark.parametrize("kind", ["kalibr", "opencv_yaml", "opencv_json", "ros"])
def test_files_give_the_same_numbers(kind, kalibr, tmp_path):
    if kind == "kalibr":
        path = kalibr
    elif kind == "opencv_yaml":
        path = write_opencv(tmp_path / "calib.yaml", FX, FX, CX, CY)
        assert path.read_text().startswith("%YAML:1.0")  # what PyYAML alone cannot read
    elif kind == "opencv_json":
        path = write_opencv(tmp_path / "calib.json", FX, FX, CX, CY)
        assert json.loads(path.read_text())["camera_matrix"]["type_id"] == "opencv-matrix"
    else:  # ROS camera_calibration's camera_info YAML
        path = tmp_path / "ost.yaml"
        path.write_text(
            f"image_width: 1280\nimage_height: 960\ncamera_name: narrow_stereo\ncamera_matrix:\n"
            f"  rows: 3\n  cols: 3\n  data: [{FX}, 0, {CX}, 0, {FX}, {CY}, 0, 0, 1]\n"
            "distortion_model: plumb_bob\n"
        )
    cam = load_camera(path)
    assert (cam.width, cam.height, cam.fx, cam.fy, cam.cx, cam.cy) == (1280, 960, FX, FX, CX, CY)


def test_resizing_keeps_pixel_centres(kalibr):
    cam = load_camera(kalibr)
    half = cam.resized(640, 480)
    np.testing.assert_allclose(half.K, scaled_K(0.5), rtol=0, atol=1e-12)
    assert (half.width, half.height) == (640, 480)
    assert cam.resized(width=640) == half == cam.resized(height=480)
    assert cam.resized() is cam
    # The image centre stays the image centre: (1280 - 1) / 2 maps to (640 - 1) / 2.
    centred = type(cam)(1280, 960, FX, FX, 639.5, 479.5, "c").resized(640, 480)
    assert (centred.cx, centred.cy) == (319.5, 239.5)


@pytest.mark.parametrize("size", [(640, 360), (1001, None), (None, 500)])
def test_other_aspect_ratio_or_fractional_size_is_refused(kalibr, size):
    with pytest.raises(SynthgenError, match="scaled by one factor"):
        load_camera(kalibr).resized(*size)


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["kalibr", "opencv"])
def test_rendered_samples_record_the_files_K(kind, kalibr, tmp_path):
    """Through the renderer: the JSON of each sample holds the K computed by hand from the file (and its
    distortion), and the rendered depth agrees with an independent ray cast through that camera."""
    path = kalibr if kind == "kalibr" else write_opencv(tmp_path / "calib.yml", FX, FX, CX, CY)
    s = 64 / 1280
    settings = load_camera(path).resized(64, 48).settings()
    out = tmp_path / "ds"
    render(RenderConfig.of(mesh=str(DEMO_MESH), n=2, out=str(out), device="cpu", **settings), progress=False)
    ds = open_dataset(out)
    np.testing.assert_allclose(ds.manifest["camera"]["K"], scaled_K(s), rtol=0, atol=1e-9)
    for sample in ds.iter_samples():
        np.testing.assert_allclose(sample.meta["K"], scaled_K(s), rtol=0, atol=1e-9)
        assert sample.meta["distortion"] == {
            "model": "radtan",
            "coeffs": [-0.28, 0.07, 0.0002, -0.0001] + [0.0] * (kind == "opencv"),
        }
        ref = reference_depth(
            DEMO_MESH, scaled_K(s), sample.T_world_from_cam, 64, 48, distortion=sample.meta["distortion"]
        )
        assert np.abs(sample.depth - ref).max() < 1e-3


@pytest.mark.slow
def test_non_square_calibration_renders_its_own_K(tmp_path):
    """Real calibrations have fx != fy: the samples keep the file's K, and depth follows it exactly."""
    path = write_opencv(tmp_path / "calib.yaml", 1067.3, 1069.8, CX, CY)
    cam = load_camera(path)
    assert (cam.fx, cam.fy) == (1067.3, 1069.8)  # exactly as the file says
    s = 64 / 1280
    K = np.array([[1067.3 * s, 0, (CX + 0.5) * s - 0.5], [0, 1069.8 * s, (CY + 0.5) * s - 0.5], [0, 0, 1]])
    out = tmp_path / "ds"
    render(
        RenderConfig.of(mesh=str(DEMO_MESH), n=2, out=str(out), device="cpu", **cam.resized(64, 48).settings()),
        progress=False,
    )
    for sample in open_dataset(out).iter_samples():
        np.testing.assert_allclose(sample.meta["K"], K, rtol=0, atol=1e-9)
        ref = reference_depth(DEMO_MESH, K, sample.T_world_from_cam, 64, 48, distortion=sample.meta["distortion"])
        assert np.abs(sample.depth - ref).max() < 1e-3


@pytest.mark.parametrize(
    "text, suffix, message",
    [
        (None, ".yaml", "does not exist"),
        ("cam0: [unclosed", ".yaml", "not valid YAML"),
        ("{", ".json", "not valid JSON"),
        ("- 1\n- 2\n", ".yaml", "must hold a mapping"),
        ("foo: 1\n", ".yaml", "neither a Kalibr camchain"),
        (
            "cam0:\n  camera_model: omni\n  intrinsics: [1, 500, 500, 320, 240]\n  resolution: [640, 480]\n",
            ".yaml",
            "only 'pinhole'",
        ),
        ("cam0:\n  camera_model: pinhole\n  resolution: [640, 480]\n", ".yaml", "lacks intrinsics"),
        (
            "cam0:\n  camera_model: pinhole\n  intrinsics: [500, 500, 320]\n  resolution: [640, 480]\n",
            ".yaml",
            "must be 4 numbers",
        ),
        ("cam1:\n  camera_model: pinhole\n", ".yaml", "without camera 'cam0'"),
        ("camera_matrix: [[500, 0, 320], [0, 500, 240], [0, 0, 1]]\n", ".yaml", "lacks the image size"),
        (
            "image_width: 640\nimage_height: 480\ncamera_matrix: [500, 1, 320, 0, 500, 240, 0, 0, 1]\n",
            ".yaml",
            "no skew",
        ),
        (
            "image_width: 640\nimage_height: 480\ncamera_matrix: [-500, 0, 320, 0, 500, 240, 0, 0, 1]\n",
            ".yaml",
            "must be positive",
        ),
    ],
)
def test_bad_files_are_one_clear_error(tmp_path, text, suffix, message):
    path = tmp_path / f"cam{suffix}"
    if text is not None:
        path.write_text(text)
    with pytest.raises(SynthgenError, match=message):
        load_camera(path)
