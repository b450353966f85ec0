"""``synthgen export --format euroc|tum`` of a real rendered sequence dataset, read back by readers written
here from each format's own documentation (EuRoC / ASL's dataset paper and sensor.yaml files, TUM RGB-D's
file-format page), not by synthgen's code: every timestamp, image, intrinsic, pose and IMU row comes back.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import cv2
import numpy as np
import OpenEXR
import pytest
import yaml

from synthgen.dataset.reader import open_dataset
from tests.conftest import DEMO_MESH, cli_in_process, run_cli

RADTAN = ("-0.2834", "0.0981", "0.00027", "-0.00041", "-0.0152")
# T_cam_from_imu: a quarter turn about the optical axis and an offset of 12 cm (a rigid, non-identity mount).
T_CAM_FROM_IMU = np.array([[0, -1, 0, 0.05], [1, 0, 0, -0.02], [0, 0, 1, 0.1], [0, 0, 0, 1]], dtype=np.float64)
TUM_FACTOR = 5000.0  # TUM RGB-D: "the depth images are scaled by a factor of 5000"


@pytest.fixture(scope="module")
def flights(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("seqexport") / "flights"
    done = run_cli(
        "render",
        "--mesh",
        str(DEMO_MESH),
        "--out",
        str(out),
        "--trajectory",
        "random",
        "--sequences",
        "2",
        "--frames",
        "4",
        "--rate",
        "10",
        "--imu",
        "200",
        "--imu-extrinsics",
        *(repr(float(v)) for v in T_CAM_FROM_IMU.ravel()),
        "--distortion-model",
        "radtan",
        "--distortion",
        *RADTAN,
        "--altitude",
        "5",
        "9",  # low, so most depths fit TUM's 16-bit PNG (13.107 m at most)
        "--width",
        "64",
        "--height",
        "48",
        "--device",
        "cpu",
        "--seed",
        "4",
    )
    assert done.returncode == 0, done.stderr
    return out


@pytest.fixture(scope="module")
def clips(flights):
    return list(open_dataset(flights).sequences())


def export_cli(src: Path, out: Path, fmt: str) -> None:
    done = run_cli("export", str(src), "--out", str(out), "--format", fmt, "--quiet")
    assert done.returncode == 0, done.stderr


# --- readers from the formats' documents -----------------------------------------------------------------


def read_euroc_yaml(path: Path) -> dict:
    """A EuRoC sensor.yaml, as Python VIO tools read it: PyYAML's ``safe_load`` of the whole file."""
    with open(path) as f:
        return yaml.safe_load(f)


def read_opencv_yaml(path: Path) -> dict:
    """The same file through OpenCV's ``cv::FileStorage`` (as C++ tools read it), walked into Python values."""

    def value(node):
        if node.isMap():
            return {key: value(node.getNode(key)) for key in node.keys()}
        if node.isSeq():
            return [value(node.at(i)) for i in range(node.size())]
        if node.isInt():
            return int(node.real())
        if node.isReal():
            return node.real()
        return node.string()

    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    try:
        return value(fs.root())
    finally:
        fs.release()


def assert_both_readers_agree(path: Path) -> dict:
    """PyYAML and OpenCV read every key of ``path`` to the same values, every number a number (not a string)."""
    py, cv = read_euroc_yaml(path), read_opencv_yaml(path)
    assert py == cv, (path, py, cv)

    def numbers_are_numbers(v):
        if isinstance(v, dict):
            for x in v.values():
                numbers_are_numbers(x)
        elif isinstance(v, list):
            for x in v:
                numbers_are_numbers(x)
        elif isinstance(v, str):
            with pytest.raises(ValueError):
                float(v)

    numbers_are_numbers(py)
    return py


def read_euroc_csv(path: Path) -> tuple[list[str], list[list[str]]]:
    """(header cells, rows) of a EuRoC data.csv: one '#' header line, comma separated."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    assert rows[0][0].startswith("#")
    return [c.strip() for c in rows[0]], rows[1:]


def euroc_matrix(node: dict) -> np.ndarray:
    return np.array(node["data"], dtype=np.float64).reshape(node["rows"], node["cols"])


def read_tum_list(path: Path) -> list[list[str]]:
    """A TUM text file: '#' comment lines, then whitespace separated fields."""
    return [line.split() for line in path.read_text().splitlines() if line.strip() and not line.startswith("#")]


def quat_to_matrix(x: float, y: float, z: float, w: float) -> np.ndarray:
    """The textbook (Hamilton) unit-quaternion rotation matrix."""
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def pose(p, R) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, p
    return T


def read_exr_y(path: Path) -> np.ndarray:
    with OpenEXR.File(str(path), separate_channels=True) as f:
        return np.array(f.parts[0].channels["Y"].pixels)


def ns(t: float) -> int:
    return int(round(t * 1e9))


# --- EuRoC -----------------------------------------------------------------------------------------------


@pytest.mark.slow
def test_euroc_reads_back(flights, clips, tmp_path):
    out = tmp_path / "euroc"
    export_cli(flights, out, "euroc")
    assert sorted(p.name for p in out.iterdir()) == ["seq_000", "seq_001"]
    for s, clip in enumerate(clips):
        mav = out / f"seq_{s:03d}" / "mav0"
        stamps = [ns(f.meta["t"]) for f in clip]
        assert stamps[0] == 0 and all(b - a == 100_000_000 for a, b in zip(stamps, stamps[1:], strict=False))

        header, rows = read_euroc_csv(mav / "cam0" / "data.csv")
        assert header == ["#timestamp [ns]", "filename"]
        assert [int(r[0]) for r in rows] == stamps and [r[1] for r in rows] == [f"{t}.png" for t in stamps]
        for frame, (_, name) in zip(clip, rows, strict=True):
            bgr = cv2.imread(str(mav / "cam0" / "data" / name), cv2.IMREAD_UNCHANGED)
            np.testing.assert_array_equal(bgr[:, :, ::-1], frame.rgb)
        _, drows = read_euroc_csv(mav / "depth0" / "data.csv")
        for frame, (stamp, name) in zip(clip, drows, strict=True):
            assert int(stamp) == ns(frame.meta["t"])
            np.testing.assert_array_equal(read_exr_y(mav / "depth0" / "data" / name), frame.depth)

        for yaml_file in sorted(mav.glob("*/sensor.yaml")):
            assert_both_readers_agree(yaml_file)
        assert {p.parent.name for p in mav.glob("*/sensor.yaml")} == {"cam0", "depth0", "imu0"}
        assert (mav / "cam0" / "sensor.yaml").read_text().startswith("%YAML 1.1\n---\n# General sensor definitions.")
        cam = read_euroc_yaml(mav / "cam0" / "sensor.yaml")
        meta = clip[0].meta
        K = np.asarray(meta["K"])
        assert cam["sensor_type"] == "camera" and cam["camera_model"] == "pinhole"
        assert cam["resolution"] == [64, 48] and cam["rate_hz"] == 10.0
        assert cam["intrinsics"] == [K[0, 0], K[1, 1], K[0, 2], K[1, 2]]
        assert cam["distortion_model"] == "radial-tangential"
        assert cam["distortion_coefficients"] == [float(c) for c in RADTAN] == meta["distortion"]["coeffs"]
        T_BS_cam = euroc_matrix(cam["T_BS"])
        np.testing.assert_allclose(T_BS_cam, np.linalg.inv(T_CAM_FROM_IMU), atol=1e-15)
        assert read_euroc_yaml(mav / "depth0" / "sensor.yaml")["intrinsics"] == cam["intrinsics"]

        imu_yaml = read_euroc_yaml(mav / "imu0" / "sensor.yaml")
        assert imu_yaml["sensor_type"] == "imu" and imu_yaml["rate_hz"] == 200.0
        np.testing.assert_array_equal(euroc_matrix(imu_yaml["T_BS"]), np.eye(4))
        assert imu_yaml["gyroscope_noise_density"] == 0.0 and imu_yaml["accelerometer_random_walk"] == 0.0

        header, gt = read_euroc_csv(mav / "state_groundtruth_estimate0" / "data.csv")
        assert len(header) == 17 and header[1] == "p_RS_R_x [m]" and header[4] == "q_RS_w []"
        assert [int(r[0]) for r in gt] == stamps
        for frame, row in zip(clip, gt, strict=True):
            v = np.array(row[1:], dtype=np.float64)
            w, x, y, z = v[3:7]
            assert abs(np.linalg.norm(v[3:7]) - 1) < 1e-12
            T_world_body = pose(v[:3], quat_to_matrix(x, y, z, w))
            np.testing.assert_allclose(T_world_body @ T_BS_cam, frame.T_world_from_cam, rtol=0, atol=1e-9)
            # The body's velocity: the camera's, plus omega x lever arm (IMU origin from the camera, world axes).
            R_wc = frame.T_world_from_cam[:3, :3]
            lever = R_wc @ T_CAM_FROM_IMU[:3, 3]
            v_body = np.asarray(frame.meta["velocity_world"]) + np.cross(
                R_wc @ np.asarray(frame.meta["angular_velocity_cam"]), lever
            )
            np.testing.assert_allclose(v[7:10], v_body, rtol=0, atol=1e-12)
            assert np.all(v[10:] == 0.0)

        header, imu_rows = read_euroc_csv(mav / "imu0" / "data.csv")
        assert header[1] == "w_RS_S_x [rad s^-1]" and header[4] == "a_RS_S_x [m s^-2]"
        imu = np.concatenate([f.imu for f in clip])
        assert [int(r[0]) for r in imu_rows] == [ns(t) for t in imu[:, 0]]
        assert len(imu_rows) == 1 + 3 * 20  # frame 0's instant, then 20 samples per 0.1 s
        got = np.array([r[1:] for r in imu_rows], dtype=np.float64)
        np.testing.assert_array_equal(got, imu[:, [4, 5, 6, 1, 2, 3]])


# --- TUM RGB-D -------------------------------------------------------------------------------------------


@pytest.mark.slow
def test_tum_reads_back(flights, clips, tmp_path):
    out = tmp_path / "tum"
    export_cli(flights, out, "tum")
    inside = 0
    for s, clip in enumerate(clips):
        root = out / f"seq_{s:03d}"
        rgb, depth, gt = (read_tum_list(root / name) for name in ("rgb.txt", "depth.txt", "groundtruth.txt"))
        assert "# timestamp filename" in (root / "rgb.txt").read_text().splitlines()
        assert "# timestamp tx ty tz qx qy qz qw" in (root / "groundtruth.txt").read_text().splitlines()
        for frame, (t_rgb, f_rgb), (t_d, f_d), row in zip(clip, rgb, depth, gt, strict=True):
            t = frame.meta["t"]
            assert abs(float(t_rgb) - t) < 1e-6 and t_rgb == t_d == row[0]
            bgr = cv2.imread(str(root / f_rgb), cv2.IMREAD_UNCHANGED)
            np.testing.assert_array_equal(bgr[:, :, ::-1], frame.rgb)
            png = cv2.imread(str(root / f_d), cv2.IMREAD_UNCHANGED)
            assert png.dtype == np.uint16 and png.shape == frame.depth.shape
            metres = png / TUM_FACTOR
            fits = (frame.depth > 0) & (frame.depth * TUM_FACTOR <= 65535)
            inside += int(fits.sum())
            assert np.all(np.abs(metres[fits] - frame.depth[fits]) <= 1 / TUM_FACTOR)
            assert np.all(png[~fits] == 0)  # no surface, or beyond the 16 bits: 0, TUM's "no depth"
            tx, ty, tz, qx, qy, qz, qw = (float(c) for c in row[1:])
            T = pose([tx, ty, tz], quat_to_matrix(qx, qy, qz, qw))
            np.testing.assert_allclose(T, frame.T_world_from_cam, rtol=0, atol=1e-9)
        acc = read_tum_list(root / "accelerometer.txt")
        imu = np.concatenate([f.imu for f in clip])
        assert [float(r[0]) for r in acc] == pytest.approx(list(imu[:, 0]), abs=1e-6)
        np.testing.assert_array_equal(np.array([r[1:] for r in acc], dtype=np.float64), imu[:, 1:4])
    assert inside > 0.5 * sum(f.depth.size for c in clips for f in c)  # the comparison covered most pixels


# --- bad input -------------------------------------------------------------------------------------------


def fake_dataset(root: Path, **manifest) -> Path:
    """A dataset of no shards: enough for the export's checks, which come before any sample is read."""
    root.mkdir()
    camera = {"width": 4, "height": 3, "K": [[4, 0, 2], [0, 4, 1.5], [0, 0, 1]]}
    base = {"format": "synthgen-dataset", "format_version": 2, "shards": [], "num_samples": 0, "camera": camera}
    (root / "manifest.json").write_text(json.dumps({**base, **manifest}))
    return root


@pytest.mark.parametrize("fmt", ["euroc", "tum"])
def test_a_stills_dataset_is_one_line(tmp_path, fmt):
    src = fake_dataset(tmp_path / "stills")
    done = cli_in_process("export", str(src), "--out", str(tmp_path / "x"), "--format", fmt)
    assert done.returncode == 1 and len(done.stderr.strip().splitlines()) == 1, done.stderr
    assert "sequence" in done.stderr and "stills" in done.stderr
    assert not (tmp_path / "x").exists()


def test_a_rational_lens_has_no_euroc_model(tmp_path):
    lens = {"model": "radtan", "coeffs": [0.1, 0.01, 0.0, 0.0, 0.001, 0.1, 0.01, 0.001]}
    cam = {"width": 4, "height": 3, "K": [[4, 0, 2], [0, 4, 1.5], [0, 0, 1]], "distortion": lens}
    src = fake_dataset(tmp_path / "seq", kind="sequence", camera=cam)
    done = cli_in_process("export", str(src), "--out", str(tmp_path / "x"), "--format", "euroc")
    assert done.returncode == 1 and len(done.stderr.strip().splitlines()) == 1, done.stderr
    assert "8 coefficients" in done.stderr and not (tmp_path / "x").exists()


def test_euroc_yaml_numbers_read_back_as_the_same_floats(tmp_path):
    """An IMU's noise in Kalibr's magnitudes (1e-05 is a string to PyYAML unless written 1.0e-05) and a lens's
    coefficients come back from PyYAML and from OpenCV as the floats that were written."""
    from synthgen.commands.export import IMU_NOISE_KEYS, camera_sensor_yaml, imu_sensor_yaml

    noise = dict(zip(IMU_NOISE_KEYS, (1.6968e-04, 1.9393e-05, 2.0e-3, 3e-03)))
    imu = tmp_path / "imu.yaml"
    imu.write_text(imu_sensor_yaml({"rate_hz": 200, "noise": noise}))
    got = assert_both_readers_agree(imu)
    assert {k: got[k] for k in IMU_NOISE_KEYS} == noise and got["rate_hz"] == 200.0
    meta = {
        "K": [[400.0, 0, 320.5], [0, 401.0, 240.25], [0, 0, 1]],
        "width": 640,
        "height": 480,
        "distortion": {"model": "radtan", "coeffs": [-0.28, 7e-05, 1e-06, -2.5e-07, 0.0]},
    }
    cam = tmp_path / "cam.yaml"
    T_BS = np.eye(4)
    T_BS[:3, 3] = (1e-05, -0.02, 0.1)
    cam.write_text(camera_sensor_yaml("cam0", T_BS, meta, 20))
    got = assert_both_readers_agree(cam)
    assert got["distortion_coefficients"] == [-0.28, 7e-05, 1e-06, -2.5e-07]
    assert got["intrinsics"] == [400.0, 401.0, 320.5, 240.25] and got["rate_hz"] == 20.0
    np.testing.assert_array_equal(euroc_matrix(got["T_BS"]), T_BS)
