"""``synthgen export``: a dataset as plain folders, or in the layout of the paper's published trainer.

Shards suit training at scale, but people also want to open a frame in an image viewer, load depth
in a notebook, or feed the original radarmeetsvision trainer (``BlearnDataset``), which reads
``rgb/00000_rgb.jpg``, ``depth/00000_d.npy`` and ``depth/depth_norm_map.txt``.

folder: ``rgb/<key>.png`` and ``depth/<key>.exr`` are the shard members byte for byte (or depth as
``.npy``), and so are a job's other members (``normal/<key>.exr``, ``radar/<key>.npy``,
``photo/<key>.jpg``, ``labels/<key>.png``), ``poses.csv`` holds every number of each sample's JSON and the
paths of its two files (strings under any CSV reader, where a bare zero-padded key reads as an integer in
pandas), ``manifest.json`` the source's.
blearn: also ``poses.txt`` as blearn wrote it (and, of a labelled dataset, ``labels/00000_labels.png`` with
``labels/classes.json``): ``i, x, y, z, quat x, quat y, quat z, quat w``, the
position and orientation of the Blender camera object (looking down its -z, y up) in the world frame.
euroc, tum (sequence datasets): one folder per sequence in the EuRoC / ASL layout (cam0, depth0, imu0,
state_groundtruth_estimate0 under ``mav0``) or the TUM RGB-D one (rgb, depth, rgb.txt, depth.txt,
groundtruth.txt, accelerometer.txt); docs/sequences.md ("Export for SLAM and VIO") says what each file holds.
stereo (a rig's ``--stereo`` pair): ``left/<key>.png``, ``right/<key>.png``, ``disparity/<key>.pfm`` (SceneFlow's
format) or KITTI's 16-bit PNG, Middlebury's ``calib.txt`` and ``calibration.json``.

Which format takes which dataset kind, and how, is the table ``FORMATS``: no kind is tested elsewhere.
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import trimesh
from scipy.spatial.transform import Rotation
from tqdm import tqdm

from synthgen.camera.model import Distortion, blender_matrix_world
from synthgen.dataset.codec import decode_depth_exr, decode_npy, decode_png, encode_npy
from synthgen.dataset.kinds import KINDS
from synthgen.dataset.members import BY_SUFFIX, classes_of
from synthgen.dataset.reader import Dataset, iter_shard_members, open_dataset
from synthgen.errors import SynthgenError
from synthgen.poses.sfm.csvfile import CAMERA_COLUMNS, LENS_COLUMNS, lens_cells

DEPTH_FORMATS = ("exr", "npy", "png", "pfm")
JPEG_QUALITY = 95
SCALARS = (
    "altitude_m",
    "ground_z_m",
    "tilt_x_deg",
    "tilt_y_deg",
    "yaw_deg",
    "off_nadir_deg",
    "depth_min_m",
    "depth_max_m",
)
# The header synthgen.poses.sfm reads back as a pose source (synthgen/poses/sfm/csvfile.py documents it).
POSE_COLUMNS = ("rgb", "depth", "index", *CAMERA_COLUMNS, *SCALARS, *LENS_COLUMNS)
BLEARN_POSES_HEADER = "Poses of project 000, format: i, x, y, z, quat x, quat y, quat z, quat w"

Writer = Callable[[Path, str, dict[str, bytes], dict[str, Any]], None]


def folder_files(key: str, depth_format: str) -> tuple[str, str]:
    """The RGB and depth files of sample ``key`` in a folder export, relative to its root."""
    return f"rgb/{key}.png", f"depth/{key}.{depth_format}"


def pose_row(files: tuple[str, str], meta: dict[str, Any]) -> list[str]:
    """One poses.csv row: the sample's files, its numbers (``repr`` of a float reads back as the same float),
    then its lens (datasets rendered before lens models had none: the pinhole)."""
    K = meta["K"]
    values = [
        meta["index"],
        meta["width"],
        meta["height"],
        K[0][0],
        K[1][1],
        K[0][2],
        K[1][2],
        *(v for row in meta["T_world_from_cam"] for v in row),
        *(meta.get(name) for name in SCALARS),
    ]
    lens = meta.get("distortion", {"model": "none", "coeffs": []})
    cells = ["" if v is None else repr(v) for v in values]  # a twin's shots have no tilt or yaw: empty cells
    return [*files, *cells, *lens_cells(Distortion(lens["model"], tuple(lens["coeffs"])))]


def blender_pose(T_world_from_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(position, quaternion x, y, z, w) of the Blender camera object that renders this OpenCV pose."""
    M = blender_matrix_world(np.asarray(T_world_from_cam, dtype=np.float64))
    w, x, y, z = trimesh.transformations.quaternion_from_matrix(M)
    q = np.array([x, y, z, w])
    return M[:3, 3], (q if w >= 0 else -q)  # one of the two equal quaternions, w >= 0


def depth_norm_line(depth_max_m: float) -> str:
    """BlearnDataset's depth range file: its valid mask keeps min < depth <= max, so max rounds up."""
    return f"Depth min: 0.000000 to 0, depth max: {math.ceil(depth_max_m * 1e6) / 1e6:.6f} to 1\n"


def _folder_writer(depth_format: str) -> Writer:
    def write(out: Path, key: str, members: dict[str, bytes], meta: dict[str, Any]) -> None:
        rgb, depth = folder_files(key, depth_format)
        (out / rgb).write_bytes(members["rgb.png"])
        data = members["depth.exr"] if depth_format == "exr" else encode_npy(decode_depth_exr(members["depth.exr"]))
        (out / depth).write_bytes(data)
        for suffix in members.keys() - {"rgb.png", "depth.exr", "json"}:  # a job's extra members, as they are
            name, ext = suffix.split(".", 1)
            (out / name).mkdir(exist_ok=True)
            (out / name / f"{key}.{ext}").write_bytes(members[suffix])

    return write


def _write_blearn(out: Path, key: str, members: dict[str, bytes], meta: dict[str, Any]) -> None:
    """The render as RGB; of a twin dataset the real photo (as it is when it is a JPEG), depth 0 where invalid."""
    i = int(meta["index"])
    jpg = out / "rgb" / f"{i:05d}_rgb.jpg"
    if "photo.jpg" in members:
        jpg.write_bytes(members["photo.jpg"])
    else:
        rgb = decode_png(members.get("photo.png", members["rgb.png"]))
        if not cv2.imwrite(str(jpg), np.ascontiguousarray(rgb[:, :, ::-1]), [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY]):
            raise SynthgenError(f"cannot write {jpg}")
    (out / "depth" / f"{i:05d}_d.npy").write_bytes(encode_npy(decode_depth_exr(members["depth.exr"])))
    for suffix in members:  # a labelled dataset's label images: labels/00000_<channel>.png, as they are
        channel = BY_SUFFIX.get(suffix)
        if channel is not None and channel.kind in ("segmentation", "instances"):
            (out / "labels").mkdir(exist_ok=True)
            (out / "labels" / f"{i:05d}_{channel.name}.png").write_bytes(members[suffix])


def _prepare(out: Path, subdirs: tuple[str, ...]) -> None:
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise SynthgenError(f"export directory {out} exists and is not empty; use another --out")
    try:
        out.mkdir(parents=True, exist_ok=True)
        for sub in subdirs:
            (out / sub).mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise SynthgenError(f"cannot create export directory {out}: {exc.strerror or exc}") from None


# --- EuRoC / ASL and TUM RGB-D: one folder per sequence ---------------------------------------------------

EUROC_CAM_HEADER = "#timestamp [ns],filename"
EUROC_IMU_HEADER = (
    "#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],"
    "a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]"
)
EUROC_GT_HEADER = (
    "#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z [], "
    "v_RS_R_x [m s^-1], v_RS_R_y [m s^-1], v_RS_R_z [m s^-1], "
    "b_w_RS_S_x [rad s^-1], b_w_RS_S_y [rad s^-1], b_w_RS_S_z [rad s^-1], "
    "b_a_RS_S_x [m s^-2], b_a_RS_S_y [m s^-2], b_a_RS_S_z [m s^-2]"
)
EUROC_DISTORTION = {"radtan": "radial-tangential", "none": "radial-tangential", "equidistant": "equidistant"}
IMU_NOISE_KEYS = (
    "gyroscope_noise_density",
    "gyroscope_random_walk",
    "accelerometer_noise_density",
    "accelerometer_random_walk",
)
TUM_DEPTH_SCALE = 5000.0  # TUM RGB-D: a 16-bit depth PNG holds metres x 5000
TUM_SOURCE = "synthgen"  # what TUM's "# file: '<bag>'" comment line names


def sequence_key(i: int) -> str:
    return f"seq_{i:03d}"


def t_ns(t: float) -> int:
    """A sample time (s from the sequence's start) as EuRoC's integer nanoseconds."""
    return int(round(float(t) * 1e9))


def tum_time(t: float) -> str:
    """A time as TUM writes it: seconds with six decimals."""
    return f"{float(t):.6f}"


def quat_xyzw(R: np.ndarray) -> np.ndarray:
    """The Hamilton unit quaternion (x, y, z, w) of rotation ``R``, w >= 0."""
    q = Rotation.from_matrix(np.asarray(R, dtype=np.float64)).as_quat()
    return q if q[3] >= 0 else -q


def euroc_lens(distortion: dict[str, Any]) -> tuple[str, list[float]]:
    """(distortion_model, distortion_coefficients) of EuRoC's sensor.yaml for a sample's lens."""
    model, coeffs = distortion["model"], [float(c) for c in distortion["coeffs"]]
    if model not in EUROC_DISTORTION or len(coeffs) > 5:
        raise SynthgenError(
            f"--format euroc has no model for a {model} lens with {len(coeffs)} coefficients "
            "(EuRoC's are radial-tangential k1 k2 p1 p2 [k3] and equidistant k1..k4)"
        )
    if model == "none":
        return EUROC_DISTORTION[model], [0.0, 0.0, 0.0, 0.0]
    if model == "radtan" and len(coeffs) == 5 and coeffs[4] == 0.0:
        coeffs = coeffs[:4]  # Kalibr's radial-tangential has four; k3 only where it is not zero
    return EUROC_DISTORTION[model], coeffs


def yaml_float(value: Any) -> str:
    """A float as YAML 1.1 (PyYAML) reads it back as the same float: ``repr``, with a fraction before any
    exponent (PyYAML takes ``1e-05`` for a string, ``1.0e-05`` for a number; OpenCV reads both)."""
    text = repr(float(value))
    mantissa, e, exponent = text.partition("e")
    if e and "." not in mantissa:
        text = f"{mantissa}.0e{exponent}"
    return text


def _yaml_list(values: Any) -> str:
    return "[" + ", ".join(yaml_float(v) for v in values) + "]"


def euroc_sensor_yaml(header: list[str], T_BS: np.ndarray, body: list[str]) -> str:
    """A sensor.yaml as EuRoC's are, in plain YAML that PyYAML and OpenCV's ``cv::FileStorage`` both read:
    the standard ``%YAML 1.1`` directive and ``---`` (FileStorage opens no YAML file without a directive;
    OpenCV's own ``%YAML:1.0`` is one that PyYAML refuses), then EuRoC's keys and comments."""
    lines = [
        "%YAML 1.1",
        "---",
        *header,
        "",
        "# Sensor extrinsics wrt. the body-frame.",
        "T_BS:",
        "  cols: 4",
        "  rows: 4",
        f"  data: {_yaml_list(np.asarray(T_BS, dtype=np.float64).ravel())}",
        "",
        *body,
    ]
    return "\n".join(lines) + "\n"


def camera_sensor_yaml(comment: str, T_BS: np.ndarray, meta: dict[str, Any], rate_hz: float) -> str:
    model, coeffs = euroc_lens(meta.get("distortion", {"model": "none", "coeffs": []}))
    K = meta["K"]
    return euroc_sensor_yaml(
        ["# General sensor definitions.", "sensor_type: camera", f"comment: {comment}"],
        T_BS,
        [
            "# Camera specific definitions.",
            f"rate_hz: {yaml_float(rate_hz)}",
            f"resolution: [{int(meta['width'])}, {int(meta['height'])}]",
            "camera_model: pinhole",
            f"intrinsics: {_yaml_list([K[0][0], K[1][1], K[0][2], K[1][2]])} #fu, fv, cu, cv",
            f"distortion_model: {model}",
            f"distortion_coefficients: {_yaml_list(coeffs)}",
        ],
    )


def imu_sensor_yaml(imu: dict[str, Any]) -> str:
    noise = imu.get("noise") or {}
    return euroc_sensor_yaml(
        ["# General sensor definitions.", "sensor_type: imu", "comment: synthgen IMU (the body frame)"],
        np.eye(4),
        [
            f"rate_hz: {yaml_float(imu['rate_hz'])}",
            "",
            "# inertial sensor noise model parameters (static); zeros: rendered without --imu-noise",
            *(f"{k}: {yaml_float(noise.get(k, 0.0))}" for k in IMU_NOISE_KEYS),
        ],
    )


def body_state(meta: dict[str, Any], T_cam_from_imu: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(T_world_from_imu, velocity of the IMU's origin in the world) of a sample: the camera's velocity
    plus the lever arm, omega x r, with omega and r in the world."""
    T_wc = np.asarray(meta["T_world_from_cam"], dtype=np.float64)
    T_wi = T_wc @ T_cam_from_imu
    omega_world = T_wc[:3, :3] @ np.asarray(meta["angular_velocity_cam"], dtype=np.float64)
    lever_world = T_wc[:3, :3] @ T_cam_from_imu[:3, 3]
    return T_wi, np.asarray(meta["velocity_world"], dtype=np.float64) + np.cross(omega_world, lever_world)


@dataclass
class _Clip:
    """What a sequence writer gathers frame by frame, then writes as its text files."""

    dir: Path
    frames: list[dict[str, Any]]
    imu: list[np.ndarray]
    depth_clipped_px: int = 0


def _rows(lines: list[str], header: list[str]) -> str:
    return "\n".join([*header, *lines]) + "\n"


def _euroc_frame(clip: _Clip, members: dict[str, bytes], meta: dict[str, Any], ds: Dataset) -> None:
    euroc_lens(meta.get("distortion", {"model": "none", "coeffs": []}))  # refuse before writing the frame
    mav = clip.dir / "mav0"
    ns = t_ns(meta["t"])
    (mav / "cam0" / "data" / f"{ns}.png").write_bytes(members["rgb.png"])
    (mav / "depth0" / "data" / f"{ns}.exr").write_bytes(members["depth.exr"])
    for camera in meta.get("cameras", ()):  # a rig's other cameras: camN and depthN, as EuRoC numbers cameras
        name, n = camera["name"], camera["name"][3:]
        for sensor, member, ext in ((f"cam{n}", f"{name}.rgb.png", "png"), (f"depth{n}", f"{name}.depth.exr", "exr")):
            (mav / sensor / "data").mkdir(parents=True, exist_ok=True)
            (mav / sensor / "data" / f"{ns}.{ext}").write_bytes(members[member])


def _euroc_close(clip: _Clip, ds: Dataset) -> None:
    mav = clip.dir / "mav0"
    imu = ds.manifest.get("imu")
    T_ci = np.eye(4) if imu is None else np.asarray(imu["T_cam_from_imu"], dtype=np.float64)
    T_BS_cam = np.linalg.inv(T_ci)
    rate = float(ds.manifest["sequence"]["rate_hz"])
    first = clip.frames[0]
    names = [f"{t_ns(m['t'])},{t_ns(m['t'])}" for m in clip.frames]
    for sensor, ext, comment in (("cam0", "png", "synthgen render (RGB)"), ("depth0", "exr", "synthgen depth")):
        lines = [f"{row}.{ext}" for row in names]
        (mav / sensor / "data.csv").write_text(_rows(lines, [EUROC_CAM_HEADER]))
        (mav / sensor / "sensor.yaml").write_text(camera_sensor_yaml(comment, T_BS_cam, first, rate))
    for camera in ds.manifest.get("cameras", ()):  # a rig's other cameras: T_BS = T_body_from_cam0 @ T_cam0_from_camN
        n = camera["name"][3:]
        T_BS = T_BS_cam @ np.asarray(camera["T_cam0_from_cam"], dtype=np.float64)
        for sensor, ext, what in ((f"cam{n}", "png", "RGB"), (f"depth{n}", "exr", "depth")):
            lines = [f"{row}.{ext}" for row in names]
            (mav / sensor / "data.csv").write_text(_rows(lines, [EUROC_CAM_HEADER]))
            comment = f"synthgen rig camera {camera['name']} ({what})"
            (mav / sensor / "sensor.yaml").write_text(camera_sensor_yaml(comment, T_BS, camera, rate))
    gt = []
    for m in clip.frames:
        T_wi, v = body_state(m, T_ci)
        x, y, z, w = quat_xyzw(T_wi[:3, :3])
        values = [*T_wi[:3, 3], w, x, y, z, *v, *([0.0] * 6)]
        gt.append(",".join([str(t_ns(m["t"])), *(repr(float(c)) for c in values)]))
    (mav / "state_groundtruth_estimate0" / "data.csv").write_text(_rows(gt, [EUROC_GT_HEADER]))
    if imu is not None:
        rows = np.concatenate(clip.imu) if clip.imu else np.zeros((0, 7))
        lines = [",".join([str(t_ns(r[0])), *(repr(float(c)) for c in (*r[4:7], *r[1:4]))]) for r in rows]
        (mav / "imu0" / "data.csv").write_text(_rows(lines, [EUROC_IMU_HEADER]))
        (mav / "imu0" / "sensor.yaml").write_text(imu_sensor_yaml(imu))


def _tum_frame(clip: _Clip, members: dict[str, bytes], meta: dict[str, Any], ds: Dataset) -> None:
    t = tum_time(meta["t"])
    (clip.dir / "rgb" / f"{t}.png").write_bytes(members["rgb.png"])
    depth = decode_depth_exr(members["depth.exr"]).astype(np.float64)
    scaled = np.where(np.isfinite(depth) & (depth > 0), np.round(depth * TUM_DEPTH_SCALE), 0.0)
    far = scaled > np.iinfo(np.uint16).max
    clip.depth_clipped_px += int(far.sum())
    png = clip.dir / "depth" / f"{t}.png"
    if not cv2.imwrite(str(png), np.where(far, 0, scaled).astype(np.uint16)):
        raise SynthgenError(f"cannot write {png}")


def _tum_close(clip: _Clip, ds: Dataset) -> None:
    source = f"# file: '{TUM_SOURCE} {clip.dir.name}'"
    times = [tum_time(m["t"]) for m in clip.frames]
    for sub, what in (("rgb", "color images"), ("depth", "depth maps")):
        lines = [f"{t} {sub}/{t}.png" for t in times]
        (clip.dir / f"{sub}.txt").write_text(_rows(lines, [f"# {what}", source, "# timestamp filename"]))
    gt = []
    for t, m in zip(times, clip.frames, strict=True):
        T = np.asarray(m["T_world_from_cam"], dtype=np.float64)
        gt.append(" ".join([t, *(repr(float(c)) for c in (*T[:3, 3], *quat_xyzw(T[:3, :3])))]))
    header = ["# ground truth trajectory", source, "# timestamp tx ty tz qx qy qz qw"]
    (clip.dir / "groundtruth.txt").write_text(_rows(gt, header))
    if ds.manifest.get("imu") is not None:
        rows = np.concatenate(clip.imu) if clip.imu else np.zeros((0, 7))
        lines = [" ".join([tum_time(r[0]), *(repr(float(c)) for c in r[1:4])]) for r in rows]
        header = ["# accelerometer data", source, "# timestamp ax ay az"]
        (clip.dir / "accelerometer.txt").write_text(_rows(lines, header))


SEQUENCE_DIRS = {
    "euroc": ("mav0/cam0/data", "mav0/depth0/data", "mav0/state_groundtruth_estimate0"),
    "tum": ("rgb", "depth"),
}
SEQUENCE_IMU_DIRS = {"euroc": ("mav0/imu0",)}  # made only where the dataset has an IMU
SequenceFrame = Callable[[_Clip, dict[str, bytes], dict[str, Any], Dataset], None]
SequenceClose = Callable[[_Clip, Dataset], None]


def _export_sequences(
    ds: Dataset, out: Path, fmt: str, depth_format: str, progress: bool, frame: SequenceFrame, close: SequenceClose
) -> dict[str, Any]:
    clips: dict[int, _Clip] = {}
    n = 0
    dirs = SEQUENCE_DIRS[fmt] + (SEQUENCE_IMU_DIRS.get(fmt, ()) if ds.manifest.get("imu") else ())
    with tqdm(total=len(ds), desc="export", unit="frame", disable=not progress) as bar:
        for shard in ds.shard_paths:
            for _, members in iter_shard_members(shard):
                bar.update()
                meta = json.loads(members["json"])
                s = int(meta["sequence"])
                if s not in clips:
                    clip_dir = out / sequence_key(s)
                    for sub in dirs:
                        (clip_dir / sub).mkdir(parents=True, exist_ok=True)
                    clips[s] = _Clip(clip_dir, [], [])
                clip = clips[s]
                frame(clip, members, meta, ds)
                clip.frames.append(meta)
                if "imu.npy" in members:
                    clip.imu.append(decode_npy(members["imu.npy"]).reshape(-1, 7))
                n += 1
    for s in sorted(clips):
        clips[s].frames.sort(key=lambda m: int(m["frame"]))
        close(clips[s], ds)
    return {
        "out": str(out),
        "format": fmt,
        "num_samples": n,
        "num_sequences": len(clips),
        "skipped_without_photo": 0,
        "depth_clipped_px": sum(c.depth_clipped_px for c in clips.values()),
    }


# --- stereo: a rig's rectified pair, as stereo trainers read it ------------------------------------------

KITTI_DISPARITY_SCALE = 256.0  # KITTI's 16-bit disparity PNG holds pixels x 256 (0: no disparity)


def pfm_bytes(image: np.ndarray) -> bytes:
    """A one-channel float32 image as a PFM ("Pf", little-endian: a negative scale; rows from the bottom up),
    the format SceneFlow's disparities come in."""
    h, w = image.shape
    return f"Pf\n{w} {h}\n-1.0\n".encode("ascii") + np.ascontiguousarray(image[::-1], dtype="<f4").tobytes()


def middlebury_calib(stereo: dict[str, Any], max_disparity: float) -> str:
    """Middlebury 2014's calib.txt of the rectified pair: both cameras' K, doffs 0 (the principal points are
    equal), the baseline in mm, the size and ndisp (the disparities' bound, rounded up to a multiple of 16)."""
    K = np.asarray(stereo["K"], dtype=np.float64)
    cam = f"[{K[0, 0]!r} 0 {K[0, 2]!r}; 0 {K[1, 1]!r} {K[1, 2]!r}; 0 0 1]"
    ndisp = max(16, 16 * math.ceil(max_disparity / 16))
    return (
        f"cam0={cam}\ncam1={cam}\ndoffs=0\nbaseline={stereo['baseline_m'] * 1000.0!r}\n"
        f"width={stereo['width']}\nheight={stereo['height']}\nndisp={ndisp}\n"
    )


def _check_stereo(ds: Dataset) -> None:
    if "stereo" not in ds.manifest:
        raise SynthgenError(
            f"--format stereo exports a rig's stereo pair (synthgen render --rig FILE --stereo A B); {ds.root} has none"
        )


def _export_stereo(ds: Dataset, out: Path, fmt: str, depth_format: str, progress: bool) -> dict[str, Any]:
    """left/<key>.png, right/<key>.png, disparity/<key>.pfm (or KITTI's 16-bit PNG), calib.txt (Middlebury)
    and calibration.json (the pair, K, baseline and each sample's rectified left pose)."""
    poses: dict[str, Any] = {}
    top = 0.0
    with tqdm(total=len(ds), desc="export", unit="sample", disable=not progress) as bar:
        for shard in ds.shard_paths:
            for key, members in iter_shard_members(shard):
                bar.update()
                meta = json.loads(members["json"])
                (out / "left" / f"{key}.png").write_bytes(members["stereo.left.png"])
                (out / "right" / f"{key}.png").write_bytes(members["stereo.right.png"])
                d = decode_depth_exr(members["stereo.disparity.exr"])
                top = max(top, float(d.max()))
                if depth_format == "pfm":
                    (out / "disparity" / f"{key}.pfm").write_bytes(pfm_bytes(d))
                else:
                    png = np.clip(np.round(d * KITTI_DISPARITY_SCALE), 1, 65535).astype(np.uint16)
                    if not cv2.imwrite(str(out / "disparity" / f"{key}.png"), png):
                        raise SynthgenError(f"cannot write {out / 'disparity' / f'{key}.png'}")
                poses[key] = {"T_world_from_left": meta["stereo"]["T_world_from_left"]}
    stereo = ds.manifest["stereo"]
    (out / "calib.txt").write_text(middlebury_calib(stereo, top))
    calibration = {**stereo, "disparity": depth_format, "samples": poses}
    (out / "calibration.json").write_text(json.dumps(calibration, indent=2, sort_keys=True) + "\n")
    return {"out": str(out), "format": fmt, "num_samples": len(poses), "skipped_without_photo": 0}


# --- the formats ------------------------------------------------------------------------------------------


def _export_folder_like(ds: Dataset, out: Path, fmt: str, depth_format: str, progress: bool) -> dict[str, Any]:
    return _export(ds, out, fmt, depth_format, progress)


def _export_euroc(ds: Dataset, out: Path, fmt: str, depth_format: str, progress: bool) -> dict[str, Any]:
    return _export_sequences(ds, out, fmt, depth_format, progress, _euroc_frame, _euroc_close)


def _export_tum(ds: Dataset, out: Path, fmt: str, depth_format: str, progress: bool) -> dict[str, Any]:
    return _export_sequences(ds, out, fmt, depth_format, progress, _tum_frame, _tum_close)


@dataclass(frozen=True)
class Format:
    """What ``--format`` NAME takes and writes: whether it needs sequences (a dataset whose kind has them),
    its depth files (the first is the default), the directories made before the first sample, its writer,
    and whether, of a dataset with photos, it exports only the samples that hold one."""

    sequences: bool
    depth_formats: tuple[str, ...]
    subdirs: tuple[str, ...]
    run: Callable[[Dataset, Path, str, str, bool], dict[str, Any]]
    check: Callable[[Dataset], None] | None = None
    photo_only: bool = False  # a twin's validation frame is the photo: without one there is nothing to score


def _check_euroc(ds: Dataset) -> None:
    for camera in (ds.manifest["camera"], *ds.manifest.get("cameras", ())):
        euroc_lens(camera.get("distortion", {"model": "none", "coeffs": []}))


FORMATS: dict[str, Format] = {
    "folder": Format(False, ("exr", "npy"), ("rgb", "depth"), _export_folder_like),
    "blearn": Format(False, ("npy",), ("rgb", "depth"), _export_folder_like, photo_only=True),
    "euroc": Format(True, ("exr",), (), _export_euroc, _check_euroc),
    "tum": Format(True, ("png",), (), _export_tum),
    "stereo": Format(False, ("pfm", "png"), ("left", "right", "disparity"), _export_stereo, _check_stereo),
}


def export(
    root: str | Path, out: str | Path, fmt: str = "folder", depth_format: str | None = None, progress: bool = False
) -> dict[str, Any]:
    """Write every sample of the dataset at ``root`` to ``out`` in ``fmt``; returns what was written.

    ``depth_format`` defaults to the format's first (``FORMATS[fmt].depth_formats``): exr for folder
    (lossless, as in the shards), npy for blearn, exr for euroc, TUM's 16-bit PNG for tum.
    """
    if fmt not in FORMATS:
        raise SynthgenError(f"--format must be one of {', '.join(FORMATS)}, got {fmt!r}")
    spec = FORMATS[fmt]
    depth_format = depth_format or spec.depth_formats[0]
    if depth_format not in spec.depth_formats:
        raise SynthgenError(f"--depth for --format {fmt} must be {', '.join(spec.depth_formats)}, got {depth_format!r}")
    ds = open_dataset(root)
    if spec.sequences and not ds.spec.sequences:
        kinds = [k for k in KINDS.values() if k.sequences]
        raise SynthgenError(
            f"--format {fmt} exports a {' or '.join(k.name for k in kinds)} dataset (synthgen render "
            f"{' or '.join(k.made_by.split()[0] for k in kinds)}); {root} is {ds.kind}"
        )
    if spec.check is not None:
        spec.check(ds)
    out = Path(out)
    existed = out.exists()
    _prepare(out, spec.subdirs)
    try:
        return spec.run(ds, out, fmt, depth_format, progress)
    except BaseException as exc:
        # All or nothing: a failed export leaves no partial directory for the next run to refuse.
        shutil.rmtree(out, ignore_errors=True)
        if existed:
            out.mkdir()
        if isinstance(exc, OSError):
            raise SynthgenError(f"cannot write export {out}: {exc.strerror or exc}") from None
        raise


def _export(ds: Dataset, out: Path, fmt: str, depth_format: str, progress: bool) -> dict[str, Any]:
    write = _write_blearn if fmt == "blearn" else _folder_writer(depth_format)
    photo_only = FORMATS[fmt].photo_only and ds.spec.photos
    rows, poses, depth_max, skipped = [], [], 0.0, 0
    with tqdm(total=len(ds), desc="export", unit="sample", disable=not progress) as bar:
        for shard in ds.shard_paths:
            for key, members in iter_shard_members(shard):
                bar.update()
                meta = json.loads(members["json"])
                if photo_only and not {"photo.jpg", "photo.png"} & members.keys():
                    skipped += 1  # a validation frame is a real photo: without one there is nothing to score
                    continue
                write(out, key, members, meta)
                rows.append(pose_row(folder_files(key, depth_format), meta))
                poses.append((int(meta["index"]), *blender_pose(meta["T_world_from_cam"])))
                depth_max = max(depth_max, float(meta["depth_max_m"] or 0.0))
    if fmt == "folder":
        (out / "poses.csv").write_text("\n".join(",".join(r) for r in [list(POSE_COLUMNS), *rows]) + "\n")
        (out / "manifest.json").write_text(json.dumps(ds.manifest, indent=2, sort_keys=True) + "\n")
    else:
        lines = [f"{i}, {', '.join(repr(float(v)) for v in (*p, *q))}" for i, p, q in poses]
        (out / "poses.txt").write_text("\n".join([BLEARN_POSES_HEADER, *lines]) + "\n")
        (out / "depth" / "depth_norm_map.txt").write_text(depth_norm_line(depth_max))
        if (out / "labels").is_dir():  # the class table beside the label images
            classes = classes_of(ds.manifest)
            (out / "labels" / "classes.json").write_text(json.dumps(classes, indent=2, sort_keys=True) + "\n")
    return {"out": str(out), "format": fmt, "num_samples": len(rows), "skipped_without_photo": skipped}


def _cmd_export(args: argparse.Namespace) -> int:
    result = export(args.dir, args.out, args.format, args.depth, progress=not args.quiet)
    if not args.quiet:
        skipped, clipped = result["skipped_without_photo"], result.get("depth_clipped_px", 0)
        n_seq = result.get("num_sequences")
        seqs = "" if n_seq is None else f" in {n_seq} sequence{'' if n_seq == 1 else 's'}"
        print(
            f"exported {result['num_samples']} samples{seqs} to {result['out']} ({result['format']})"
            + (f"; {skipped} shots without a photo left out" if skipped else "")
            + (
                f"; {clipped} depth pixels beyond {65535 / TUM_DEPTH_SCALE:.3f} m written as 0 (TUM's 16-bit PNG)"
                if clipped
                else ""
            )
        )
    return 0


def register(subparsers: Any) -> None:
    """Add ``synthgen export`` to the CLI."""
    p = subparsers.add_parser(
        "export",
        help="write a dataset as plain folders, the paper's blearn layout, or a sequence dataset as EuRoC / TUM",
        description=(
            "folder: rgb/<key>.png, depth/<key>.exr (or .npy), poses.csv, manifest.json. "
            "blearn: rgb/00000_rgb.jpg, depth/00000_d.npy, depth/depth_norm_map.txt, poses.txt, "
            "as the paper's published trainer reads them. "
            "euroc (sequences): OUT/seq_000/mav0/{cam0,depth0,imu0,state_groundtruth_estimate0}. "
            "tum (sequences): OUT/seq_000/{rgb,depth}/, rgb.txt, depth.txt, groundtruth.txt, accelerometer.txt. "
            "stereo (a rig's --stereo pair): left/, right/, disparity/<key>.pfm, calib.txt, calibration.json."
        ),
    )
    p.add_argument("dir", metavar="DIR", help="a rendered synthgen dataset")
    p.add_argument("--out", required=True, metavar="DIR", help="new (or empty) directory to write")
    p.add_argument("--format", choices=FORMATS, default="folder", help="layout (folder)")
    p.add_argument(
        "--depth",
        choices=DEPTH_FORMATS,
        help="depth files: folder exr (default) or npy; blearn npy; euroc exr; tum png (TUM's 16-bit, m x 5000); "
        "stereo's disparity: pfm (default) or png (KITTI's 16-bit, px x 256)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.set_defaults(func=_cmd_export)
