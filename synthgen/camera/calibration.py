"""Camera intrinsics and lens distortion from a calibration file: a Kalibr camchain or an OpenCV / ROS
calibration; and the mapping of OpenSfM's and Pix4D's camera models onto synthgen's.

Users calibrate their real camera with Kalibr or OpenCV and want the renderer to produce images
a network can be trained on for *that* camera, without retyping numbers: K and the distortion
coefficients are kept exactly as the file gives them, and the image is rendered through them.

All numbers follow OpenCV's pixel convention (pixel centres at integer coordinates), as both
Kalibr and OpenCV do; resizing keeps it: u' = (u + 0.5) * s - 0.5. Distortion coefficients act
on normalised coordinates, so they stay as they are at any resolution.
"""

from __future__ import annotations

import dataclasses
import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from synthgen.camera.model import NO_DISTORTION, Distortion, Intrinsics
from synthgen.errors import SynthgenError

OPENCV_MATRIX_KEYS = ("camera_matrix", "cameraMatrix", "K")
OPENCV_DISTORTION_KEYS = ("distortion_coefficients", "distCoeffs", "D")
# Lens model names of Kalibr, ROS camera_info and OpenCV files -> synthgen's.
MODEL_NAMES = {
    "radtan": "radtan",
    "plumb_bob": "radtan",
    "rational_polynomial": "radtan",
    "equidistant": "equidistant",
    "fisheye": "equidistant",
    "none": "none",
}
OPENCV_SIZE_KEYS = (("image_width", "image_height"), ("width", "height"))
KALIBR_CAMERA = re.compile(r"cam\d+")


@dataclass(frozen=True)
class CameraCalibration(Intrinsics):
    """Pinhole intrinsics in pixels at a resolution, and where they came from."""

    source: str  # e.g. "kalibr cam0 of calib.yaml"

    def resized(self, width: int | None = None, height: int | None = None) -> CameraCalibration:
        """The same camera imaged at another resolution (binning / downscaling), K scaled to match.

        One of width / height alone keeps the aspect ratio; both must scale by the same factor:
        a change of aspect ratio would need a crop, which a calibration file cannot tell us.
        """
        if width is None and height is None:
            return self
        s = width / self.width if width is not None else height / self.height  # type: ignore[operator]
        new_w, new_h = self.width * s, self.height * s
        whole = abs(new_w - round(new_w)) < 1e-6 and abs(new_h - round(new_h)) < 1e-6
        if not whole or (height is not None and round(new_h) != height):
            raise SynthgenError(
                f"{self.source} is calibrated at {self.width}x{self.height}; {_size(width, height)} is not that "
                "image scaled by one factor (another aspect ratio would need a crop the file cannot describe); "
                f"use e.g. {self.width // 2}x{self.height // 2}"
            )
        return dataclasses.replace(
            self,
            width=round(new_w),
            height=round(new_h),
            fx=self.fx * s,
            fy=self.fy * s,
            cx=(self.cx + 0.5) * s - 0.5,
            cy=(self.cy + 0.5) * s - 0.5,
        )

    def settings(self) -> dict[str, Any]:
        """The RenderConfig fields this camera sets."""
        return {
            "width": self.width,
            "height": self.height,
            "fx": self.fx,
            "fy": self.fy,
            "cx": self.cx,
            "cy": self.cy,
            "distortion_model": self.distortion.model,
            "distortion": self.distortion.coeffs,
        }


def _size(width: int | None, height: int | None) -> str:
    return f"{width if width is not None else '?'}x{height if height is not None else '?'}"


class _OpenCVLoader(yaml.SafeLoader):
    """YAML as cv::FileStorage writes it: ``!!opencv-matrix`` nodes read as plain mappings."""


def _opencv_matrix(loader: _OpenCVLoader, node: yaml.MappingNode) -> dict[Any, Any]:
    return loader.construct_mapping(node)


_OpenCVLoader.add_constructor("tag:yaml.org,2002:opencv-matrix", _opencv_matrix)


def _read_mapping(path: Path) -> dict[str, Any]:
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise SynthgenError(f"camera file {path} does not exist") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise SynthgenError(f"cannot read camera file {path}: {exc}") from None
    try:
        if path.suffix.lower() == ".json":
            data = json.loads(text)
        else:  # cv::FileStorage starts with "%YAML:1.0", which is not a directive PyYAML accepts
            data = yaml.load(re.sub(r"\A%YAML:1\.0[^\n]*\n", "", text), Loader=_OpenCVLoader)
    except (json.JSONDecodeError, yaml.YAMLError) as exc:
        kind = "JSON" if path.suffix.lower() == ".json" else "YAML"
        raise SynthgenError(f"camera file {path} is not valid {kind}: {str(exc).splitlines()[0]}") from None
    if not isinstance(data, dict):
        raise SynthgenError(f"camera file {path} must hold a mapping, not {type(data).__name__}")
    return data


def _numbers(value: Any, count: int, what: str) -> list[float]:
    """A list of ``count`` finite numbers, from a list, a nested list or an OpenCV matrix mapping."""
    if isinstance(value, dict) and "data" in value:
        value = value["data"]
    flat = np.asarray(value, dtype=object).ravel().tolist() if isinstance(value, list) else None
    if (
        flat is None
        or len(flat) != count
        or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in flat)
    ):
        raise SynthgenError(f"{what} must be {count} numbers, got {value!r}")
    if not np.isfinite(flat).all():
        raise SynthgenError(f"{what} has non-finite values: {value!r}")
    return [float(v) for v in flat]


def checked_camera(
    width: Any,
    height: Any,
    fx: float,
    fy: float,
    cx: float,
    cy: float,
    source: str,
    distortion: Distortion = NO_DISTORTION,
) -> CameraCalibration:
    """A CameraCalibration, after checking what every file format can get wrong; errors name ``source``."""
    if not all(isinstance(v, int) and not isinstance(v, bool) and v > 0 for v in (width, height)):
        raise SynthgenError(f"{source}: resolution must be two positive whole numbers, got {width!r} x {height!r}")
    if not (fx > 0 and fy > 0):
        raise SynthgenError(f"{source}: focal lengths must be positive, got fx = {fx:g}, fy = {fy:g}")
    try:
        return CameraCalibration(width, height, fx, fy, cx, cy, source, distortion=distortion)
    except SynthgenError as exc:
        raise SynthgenError(f"{source}: {exc}") from None


def _distortion(model: Any, coeffs: Any, source: str) -> Distortion:
    """The file's lens model and coefficients, the coefficients kept exactly (a float64 is a float64)."""
    if model not in MODEL_NAMES:
        raise SynthgenError(
            f"{source}: distortion model {model!r} is not supported; one of {', '.join(sorted(MODEL_NAMES))}"
        )
    if isinstance(coeffs, dict) and "data" in coeffs:
        coeffs = coeffs["data"]
    flat = np.asarray(coeffs if coeffs is not None else [], dtype=object).ravel().tolist()
    if not all(isinstance(c, (int, float)) and not isinstance(c, bool) for c in flat):
        raise SynthgenError(f"{source}: distortion coefficients must be numbers, got {coeffs!r}")
    if not flat:  # ROS writes plumb_bob with an empty D for an ideal camera
        return NO_DISTORTION
    try:
        return Distortion(MODEL_NAMES[model], tuple(float(c) for c in flat))
    except SynthgenError as exc:
        raise SynthgenError(f"{source}: {exc}") from None


def _from_kalibr(data: dict[str, Any], path: Path, camera: str) -> CameraCalibration:
    if camera not in data:
        raise SynthgenError(f"{path} is a Kalibr camchain without camera {camera!r} (has {', '.join(data)})")
    cam = data[camera]
    source = f"kalibr {camera} of {path}"
    if not isinstance(cam, dict):
        raise SynthgenError(f"{source} must be a mapping")
    missing = [k for k in ("camera_model", "intrinsics", "resolution") if k not in cam]
    if missing:
        raise SynthgenError(f"{source} lacks {', '.join(missing)}")
    if cam["camera_model"] != "pinhole":
        raise SynthgenError(
            f"{source}: camera_model {cam['camera_model']!r} is not supported; only 'pinhole' (Kalibr's "
            "omni, ds and eucm models cannot be rendered by a pinhole camera)"
        )
    fx, fy, cx, cy = _numbers(cam["intrinsics"], 4, f"{source}: intrinsics [fu, fv, pu, pv]")
    res = cam["resolution"]
    if not (isinstance(res, list) and len(res) == 2):
        raise SynthgenError(f"{source}: resolution must be [width, height], got {res!r}")
    lens = _distortion(cam.get("distortion_model", "none"), cam.get("distortion_coeffs"), source)
    return checked_camera(res[0], res[1], fx, fy, cx, cy, source, lens)


def _from_opencv(data: dict[str, Any], path: Path) -> CameraCalibration:
    source = f"OpenCV calibration {path}"
    key = next(k for k in OPENCV_MATRIX_KEYS if k in data)
    K = np.array(_numbers(data[key], 9, f"{source}: {key}")).reshape(3, 3)
    if K[0, 1] != 0 or K[1, 0] != 0 or K[2].tolist() != [0.0, 0.0, 1.0]:
        raise SynthgenError(
            f"{source}: {key} must be [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] (no skew), got {K.tolist()}"
        )
    size = next(((data[w], data[h]) for w, h in OPENCV_SIZE_KEYS if w in data and h in data), None)
    if size is None:
        raise SynthgenError(f"{source} lacks the image size (image_width and image_height)")
    coeffs = next((data[k] for k in OPENCV_DISTORTION_KEYS if k in data), None)
    # ROS names the model; an OpenCV file of cv::fisheye says so in distortion_model (else: plumb bob / rational).
    model = data.get("distortion_model", "radtan" if coeffs is not None else "none")
    lens = _distortion(model, coeffs, source)
    return checked_camera(size[0], size[1], K[0, 0], K[1, 1], K[0, 2], K[1, 2], source, lens)


def load_camera(path: str | Path, camera: str = "cam0") -> CameraCalibration:
    """Read intrinsics and distortion from a Kalibr camchain (``camera`` picks the entry) or an OpenCV file.

    Kalibr: ``intrinsics``, ``resolution``, ``distortion_model: radtan|equidistant``, ``distortion_coeffs``.
    OpenCV files: YAML or JSON as cv::FileStorage writes them, or the ROS camera_info YAML; keys
    ``camera_matrix`` (or ``cameraMatrix`` / ``K``), ``image_width`` / ``image_height``, and
    ``distortion_coefficients`` (or ``D``: 4, 5 or 8 values, OpenCV's order) with an optional
    ``distortion_model`` (ROS: plumb_bob, rational_polynomial, equidistant; ``fisheye`` for cv::fisheye).
    """
    path = Path(path)
    data = _read_mapping(path)
    if any(KALIBR_CAMERA.fullmatch(str(k)) for k in data):
        return _from_kalibr(data, path, camera)
    if any(k in data for k in OPENCV_MATRIX_KEYS):
        return _from_opencv(data, path)
    raise SynthgenError(
        f"camera file {path} is neither a Kalibr camchain (cam0: camera_model, intrinsics, resolution) nor an "
        f"OpenCV calibration (camera_matrix, image_width, image_height); it has keys {', '.join(map(str, data))}"
    )


def opensfm_camera(camera: dict[str, Any], name: str = "opensfm camera") -> CameraCalibration:
    """One camera of OpenSfM's ``cameras.json`` / ``reconstruction.json`` as synthgen's model.

    OpenSfM's numbers are in its normalised image coordinates (origin at the image centre, the
    larger image side = 1): pixel = max(w, h) n + ((w - 1) / 2, (h - 1) / 2), OpenCV's convention.
    Its models on (a, b) = (x / z, y / z), r^2 = a^2 + b^2, read as opensfm/io.py's
    ``camera_from_json`` does (a missing type is ``perspective``, missing coefficients 0):

    - ``perspective`` (focal, k1, k2): n = focal (1 + k1 r^2 + k2 r^4) (a, b) -> radtan k1 k2 0 0;
    - ``brown`` (focal_x, focal_y, c_x, c_y, k1, k2, k3, p1, p2): OpenCV's plumb bob, the
      coefficients in another order -> radtan k1 k2 p1 p2 k3;
    - ``fisheye`` (focal, k1, k2): theta = atan(r), n = focal theta (1 + k1 theta^2 + k2 theta^4) (a, b) / r
      -> equidistant k1 k2 0 0;
    - ``fisheye_opencv`` (focal_x, focal_y, c_x, c_y, k1..k4): OpenCV's fisheye -> equidistant k1 k2 k3 k4.
    """
    kind = camera.get("projection_type", "perspective")
    w, h = camera["width"], camera["height"]
    s = float(max(w, h))
    k = {key: float(camera.get(key, 0.0)) for key in ("k1", "k2", "k3", "k4", "p1", "p2", "c_x", "c_y")}
    if kind in ("perspective", "fisheye"):
        fx = fy = camera["focal"] * s
        lens = Distortion("radtan" if kind == "perspective" else "equidistant", (k["k1"], k["k2"], 0.0, 0.0))
    elif kind in ("brown", "fisheye_opencv"):
        fx, fy = camera["focal_x"] * s, camera["focal_y"] * s
        lens = (
            Distortion("radtan", tuple(k[c] for c in ("k1", "k2", "p1", "p2", "k3")))
            if kind == "brown"
            else Distortion("equidistant", tuple(k[c] for c in ("k1", "k2", "k3", "k4")))
        )
    else:
        raise SynthgenError(
            f"{name}: OpenSfM projection_type {kind!r} is not supported (perspective, brown, fisheye, fisheye_opencv)"
        )
    # perspective and fisheye have no principal point: c_x = c_y = 0
    return checked_camera(w, h, fx, fy, k["c_x"] * s + (w - 1) / 2.0, k["c_y"] * s + (h - 1) / 2.0, name, lens)


def pix4d_camera(
    width: int,
    height: int,
    focal_px: float,
    cx_px: float,
    cy_px: float,
    R1: float,
    R2: float,
    R3: float,
    T1: float,
    T2: float,
    name: str = "pix4d camera",
) -> CameraCalibration:
    """Pix4D's perspective lens as ``*_calibrated_camera_parameters.txt`` gives it (K in pixels with
    the origin at the top-left, R1 R2 R3 radial, T1 T2 tangential) as synthgen's model.

    Pix4D's article "How are the Internal and External Camera Parameters defined" works in PATB
    camera axes (X' right, Y' up, the camera looking down -Z') with x_h = X'/Z', y_h = Y'/Z':
    x_hd = (1 + R1 r^2 + R2 r^4 + R3 r^6) x_h + 2 T1 x_h y_h + T2 (r^2 + 2 x_h^2),
    y_hd = (1 + R1 r^2 + R2 r^4 + R3 r^6) y_h + T1 (r^2 + 2 y_h^2) + 2 T2 x_h y_h,
    pixel = -f (x_hd, y_hd) + (c_x, c_y) from the lower-left corner. The parameters file's
    ``m = K [R|-Rt] X`` uses OpenCV's axes instead (x = X', y = -Y', z = -Z', v down from the top):
    a = x / z = -x_h, b = y / z = y_h, so u = f (-x_hd) + cx and v = f y_hd + cy, which is the plumb
    bob with p1 = T1 and p2 = -T2 (flipping x flips p2): radtan R1 R2 T1 -T2 R3.
    """
    lens = Distortion("radtan", (float(R1), float(R2), float(T1), -float(T2), float(R3)))
    return checked_camera(width, height, float(focal_px), float(focal_px), float(cx_px), float(cy_px), name, lens)
