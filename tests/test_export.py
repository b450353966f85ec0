"""Export of a real rendered dataset: every number and pixel comes back out of the exported files."""

from __future__ import annotations

import argparse
import csv
import json
import re
import shutil

import cv2
import numpy as np
import pytest

from synthgen.commands.export import export, register
from synthgen.config import RenderConfig
from synthgen.dataset.reader import iter_shard_members, open_dataset
from synthgen.errors import SynthgenError
from synthgen.job.run import render
from synthgen.poses.sfm import read_poses
from tests.conftest import DEMO_MESH

pytestmark = pytest.mark.slow  # a session fixture renders the dataset every test exports

# What radarmeetsvision's BlearnDataset matches (metric_depth_network/dataset/blearndataset.py).
BLEARN_RGB = re.compile(r"([0-9]*)_rgb.jpg")
BLEARN_NORM = re.compile(r"Depth min: ([.0-9]*) to 0, depth max: ([.0-9]*) to 1")


@pytest.fixture(scope="session")
def dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("export") / "ds"
    render(
        RenderConfig.of(
            mesh=str(DEMO_MESH), n=7, out=str(out), width=64, height=48, device="cpu", shard_size=3, seed=5
        ),
        progress=False,
    )
    return out


@pytest.fixture(scope="session")
def samples(dataset):
    return list(open_dataset(dataset).iter_samples())


def quat_to_matrix(x: float, y: float, z: float, w: float) -> np.ndarray:
    """The textbook unit-quaternion rotation matrix."""
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def test_folder_round_trips_bytes_and_numbers(dataset, samples, tmp_path):
    out = tmp_path / "folder"
    assert export(dataset, out, "folder")["num_samples"] == 7
    members = {k: m for shard in open_dataset(dataset).shard_paths for k, m in iter_shard_members(shard)}
    with open(out / "poses.csv", newline="") as f:
        rows = {r["rgb"]: r for r in csv.DictReader(f)}
    assert sorted(rows) == [f"rgb/{s.key}.png" for s in samples]
    for s in samples:
        assert (out / "rgb" / f"{s.key}.png").read_bytes() == members[s.key]["rgb.png"]
        assert (out / "depth" / f"{s.key}.exr").read_bytes() == members[s.key]["depth.exr"]
        assert np.array_equal(cv2.imread(str(out / "rgb" / f"{s.key}.png"))[:, :, ::-1], s.rgb)
        r = rows[f"rgb/{s.key}.png"]
        assert r["depth"] == f"depth/{s.key}.exr"
        assert int(r["index"]) == s.meta["index"] and (int(r["width"]), int(r["height"])) == (64, 48)
        K = [[float(r["fx"]), 0.0, float(r["cx"])], [0.0, float(r["fy"]), float(r["cy"])], [0.0, 0.0, 1.0]]
        assert K == s.meta["K"]
        T = [[float(r[f"T{i}{j}"]) for j in range(4)] for i in range(4)]
        assert T == s.meta["T_world_from_cam"]  # exactly: floats written with repr
        for name in (
            "altitude_m",
            "ground_z_m",
            "tilt_x_deg",
            "tilt_y_deg",
            "yaw_deg",
            "off_nadir_deg",
            "depth_min_m",
            "depth_max_m",
        ):
            assert float(r[name]) == s.meta[name], name
        assert r["distortion_model"] == s.meta["distortion"]["model"]
        assert [float(c) for c in r["distortion"].split()] == s.meta["distortion"]["coeffs"]
    assert json.loads((out / "manifest.json").read_text()) == open_dataset(dataset).manifest
    # poses.csv is a pose source: every sample's camera and pose read back exactly
    shots = {shot.name: shot for shot in read_poses(out / "poses.csv").shots}
    for s in samples:
        shot = shots[f"rgb/{s.key}.png"]
        assert (
            shot.image == out / "rgb" / f"{s.key}.png" and shot.T_world_from_cam.tolist() == s.meta["T_world_from_cam"]
        )
        assert (
            shot.intrinsics.K.tolist() == s.meta["K"] and shot.intrinsics.distortion.as_dict() == s.meta["distortion"]
        )


def test_folder_npy_depth(dataset, samples, tmp_path):
    export(dataset, tmp_path / "npy", "folder", depth_format="npy")
    for s in samples:
        depth = np.load(tmp_path / "npy" / "depth" / f"{s.key}.npy")
        assert depth.dtype == np.float32 and np.array_equal(depth, s.depth)


def test_poses_csv_file_columns_stay_strings_in_pandas(dataset, samples, tmp_path):
    pandas = pytest.importorskip("pandas")
    export(dataset, tmp_path / "npy", "folder", depth_format="npy")
    poses = pandas.read_csv(tmp_path / "npy" / "poses.csv")  # pandas' defaults, as a user calls it
    assert poses["rgb"].tolist() == [f"rgb/{s.key}.png" for s in samples]
    assert poses["depth"].tolist() == [f"depth/{s.key}.npy" for s in samples]
    for row, s in zip(poses.itertuples(), samples, strict=True):
        assert row.index == s.meta["index"] and row.T03 == pytest.approx(s.meta["T_world_from_cam"][0][3], rel=1e-15)
        assert np.array_equal(np.load(tmp_path / "npy" / row.depth), s.depth)
    # pandas' default float parser may miss the last bit; its round-trip parser reads every float exactly
    exact = pandas.read_csv(tmp_path / "npy" / "poses.csv", float_precision="round_trip")
    assert exact["T03"].tolist() == [s.meta["T_world_from_cam"][0][3] for s in samples]


def test_blearn_layout_reads_as_the_original_trainer_reads_it(dataset, samples, tmp_path):
    out = tmp_path / "blearn"
    export(dataset, out, "blearn")
    indexes = sorted(int(BLEARN_RGB.search(p.name).group(1)) for p in (out / "rgb").glob("*.jpg"))
    assert indexes == [s.meta["index"] for s in samples] == list(range(7))
    lo, hi = (float(v) for v in BLEARN_NORM.search((out / "depth" / "depth_norm_map.txt").read_text()).groups())
    for s in samples:
        i = s.meta["index"]
        bgr = cv2.imread(str(out / "rgb" / f"{i:05d}_rgb.jpg"))  # as BlearnDataset loads it
        assert bgr.shape == (48, 64, 3)
        assert np.abs(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB).astype(int) - s.rgb).mean() < 3  # JPEG, quality 95
        depth = np.load(out / "depth" / f"{i:05d}_d.npy")
        assert np.array_equal(depth, s.depth)
        assert ((depth > lo) & (depth <= hi)).all()  # BlearnDataset's valid mask keeps every pixel

    lines = (out / "poses.txt").read_text().splitlines()
    assert lines[0].endswith("format: i, x, y, z, quat x, quat y, quat z, quat w")
    for line, s in zip(lines[1:], samples, strict=True):
        i, x, y, z, qx, qy, qz, qw = (float(v) for v in line.split(","))
        T = s.T_world_from_cam
        assert i == s.meta["index"] and [x, y, z] == T[:3, 3].tolist()
        assert abs(qx * qx + qy * qy + qz * qz + qw * qw - 1) < 1e-12
        # The Blender camera looks down its -z with y up: OpenCV's axes with y and z flipped.
        np.testing.assert_allclose(quat_to_matrix(qx, qy, qz, qw), T[:3, :3] @ np.diag([1.0, -1.0, -1.0]), atol=1e-12)


def test_refusals(dataset, tmp_path):
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("")
    with pytest.raises(SynthgenError, match="not empty"):
        export(dataset, tmp_path / "full")
    with pytest.raises(SynthgenError, match="--format"):
        export(dataset, tmp_path / "a", "tfrecord")
    with pytest.raises(SynthgenError, match="must be npy"):
        export(dataset, tmp_path / "b", "blearn", depth_format="exr")
    with pytest.raises(SynthgenError, match="not a synthgen dataset"):
        export(tmp_path, tmp_path / "c")


def test_export_subcommand(dataset, tmp_path):
    parser = argparse.ArgumentParser()
    register(parser.add_subparsers())
    args = parser.parse_args(["export", str(dataset), "--out", str(tmp_path / "o"), "--format", "blearn", "--quiet"])
    assert args.func(args) == 0
    assert len(list((tmp_path / "o" / "rgb").glob("*_rgb.jpg"))) == 7 and (tmp_path / "o" / "poses.txt").is_file()


def test_a_failed_export_leaves_nothing_behind(dataset, tmp_path):
    broken = tmp_path / "broken"
    shutil.copytree(dataset, broken)
    last = sorted((broken / "shards").iterdir())[-1]
    last.write_bytes(last.read_bytes()[:2000])  # a truncated last shard: the export fails near the end
    out = tmp_path / "out"
    with pytest.raises(SynthgenError):
        export(broken, out)
    assert not out.exists()
    out.mkdir()  # an empty directory given by the user stays, empty
    with pytest.raises(SynthgenError):
        export(broken, out)
    assert out.is_dir() and not any(out.iterdir())
