"""--radar-source: corners (unchanged), simulated (synthgen.sensors.radar at every step), stored (a dataset's
returns), all projected like real radar; the lens goes through synthgen.camera.model; eval per source."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
import torch

from synthgen.camera.model import Distortion
from synthgen.cli import main
from synthgen.errors import SynthgenError
from synthgen.sensors.radar import T_CAM_FROM_RADAR, camera_of
from synthgen.train.data import RawSample, SampleConfig, SampleDataset, ShardSource, training_item
from synthgen.train.radar import draw_disks, project_radar

from .conftest import INPUT_SIZE, MAX_DEPTH

K = np.array([[300.0, 0.0, 159.5], [0.0, 310.0, 119.5], [0.0, 0.0, 1.0]])
RIG_FISHEYE = (-0.12935247711303535, 0.06833088389569625, -0.0995869958615853, 0.04717896330175957)


def random_returns(n: int, seed: int = 0) -> np.ndarray:
    """N x 5 returns in front of the rig's radar (y forward), SNR over the cut-off."""
    rng = np.random.default_rng(seed)
    xyz = np.column_stack([rng.uniform(-4, 4, n), rng.uniform(2, 12, n), rng.uniform(-3, 3, n)])
    return np.column_stack([xyz, rng.uniform(16, 40, n), rng.uniform(0, 5, n)]).astype(np.float32)


def camera_points(returns: np.ndarray) -> np.ndarray:
    return returns[:, :3].astype(np.float64) @ T_CAM_FROM_RADAR[:3, :3].T + T_CAM_FROM_RADAR[:3, 3]


def test_project_radar_for_a_pinhole_is_the_k_multiply():
    returns = random_returns(40)
    cam = camera_points(returns)
    pix = cam @ K.T  # the projection project_radar made before it used synthgen.camera.model
    u, v = pix[:, 0] / pix[:, 2], pix[:, 1] / pix[:, 2]
    inside = (np.rint(u) >= 0) & (np.rint(u) < 320) & (np.rint(v) >= 0) & (np.rint(v) < 240)
    expected = draw_disks(np.column_stack([u, v, cam[:, 2]])[inside], 240, 320)
    assert inside.sum() > 10
    assert np.array_equal(project_radar([returns], K, T_CAM_FROM_RADAR, 240, 320, num_frames=1), expected)


def test_project_radar_through_the_rigs_fisheye_matches_opencv():
    returns = random_returns(40, seed=1)
    cam = camera_points(returns)
    uv, _ = cv2.fisheye.projectPoints(cam[:, None, :], np.zeros(3), np.zeros(3), K, np.array(RIG_FISHEYE))
    u, v = uv[:, 0, 0], uv[:, 0, 1]
    inside = (np.rint(u) >= 0) & (np.rint(u) < 320) & (np.rint(v) >= 0) & (np.rint(v) < 240)
    expected = draw_disks(np.column_stack([u, v, cam[:, 2]])[inside], 240, 320)
    image = project_radar(
        [returns], K, T_CAM_FROM_RADAR, 240, 320, num_frames=1, distortion=Distortion("equidistant", RIG_FISHEYE)
    )
    assert np.array_equal(image, expected)
    assert not np.array_equal(image, project_radar([returns], K, T_CAM_FROM_RADAR, 240, 320, num_frames=1))


def sample_config(source: str) -> SampleConfig:
    return SampleConfig(input_size=INPUT_SIZE, max_depth=MAX_DEPTH, radar_source=source)


@pytest.mark.slow
def test_corners_stay_the_default_and_ignore_the_new_fields(rendered):
    assert SampleConfig().radar_source == "corners"
    source = ShardSource(rendered)
    dataset = SampleDataset([source], sample_config("corners"), train=True, seed=5)
    for index, position in ((0, 0), (3, 11)):
        item = dataset[(index, position)]
        raw = source.load(index)
        plain = RawSample(raw.rgb, raw.depth, None)  # what ShardSource gave before it knew the camera
        old = training_item(plain, sample_config("corners"), np.random.default_rng([5, position]))
        for key in item:
            assert torch.equal(item[key], old[key]), key


@pytest.mark.slow
def test_simulated_radar_paints_the_surface_depth_and_repeats_per_position(rendered):
    cfg = sample_config("simulated")
    dataset = SampleDataset([ShardSource(rendered)], sample_config("simulated"), train=False)
    corners = SampleDataset([ShardSource(rendered)], sample_config("corners"), train=False)
    painted = 0
    for index in range(len(dataset)):
        item = dataset[index]
        radar = item["radar"][0].numpy()
        assert torch.equal(item["radar"], dataset[index]["radar"])  # seeded by the index
        assert not torch.equal(item["radar"], corners[index]["radar"])
        # the painted values are depths the camera sees near there (the network-size depth, nearest)
        net_depth = cv2.resize(item["depth"].numpy(), radar.shape[::-1], interpolation=cv2.INTER_NEAREST)
        hit = radar > 0
        if hit.any():
            painted += 1
            assert np.median(np.abs(radar[hit] - net_depth[hit]) / net_depth[hit]) < 0.1
    assert painted >= len(dataset) // 2
    assert cfg.radar_model.name == "xwr18xx-aop"


class OneSample:
    """A source of one sample (what a dataset with radar.npy members gives, or the paper's folders)."""

    name = "one"

    def __init__(self, raw: RawSample) -> None:
        self.raw = raw

    def __len__(self) -> int:
        return 1

    def load(self, index: int) -> RawSample:
        return self.raw


def test_stored_returns_are_projected_like_real_radar():
    depth = np.full((240, 320), 7.0, np.float32)
    rgb = np.zeros((240, 320, 3), np.uint8)
    returns = random_returns(5, seed=2)
    camera = camera_of(320, 240, tuple(K.ravel()))
    raw = RawSample(rgb, depth, None, camera, returns=returns)
    item = SampleDataset([OneSample(raw)], SampleConfig(input_size=INPUT_SIZE, radar_source="stored"), train=False)[0]
    real = project_radar([returns], K, T_CAM_FROM_RADAR, 240, 320, num_frames=1)
    real_item = SampleDataset(
        [OneSample(RawSample(rgb, depth, real))], SampleConfig(input_size=INPUT_SIZE), train=False
    )[0]
    assert real.any() and torch.equal(item["radar"], real_item["radar"])
    with pytest.raises(SynthgenError, match="one: --radar-source stored needs stored radar returns"):
        SampleDataset(
            [OneSample(RawSample(rgb, depth, None, camera))], SampleConfig(radar_source="stored"), train=False
        )[0]
    with pytest.raises(SynthgenError, match="needs the camera's intrinsics"):
        SampleDataset([OneSample(RawSample(rgb, depth, None))], SampleConfig(radar_source="simulated"), train=False)[0]


@pytest.mark.slow
def test_cli_trains_on_simulated_radar_and_evaluates_per_source(rendered, rendered_val, tmp_path, capsys):
    out = tmp_path / "run"
    common = ["--input-size", str(INPUT_SIZE), "--max-depth", str(MAX_DEPTH), "--workers", "0"]
    assert (
        main(
            [
                "train",
                "--data",
                str(rendered),
                "--val",
                str(rendered_val),
                "--encoder",
                "tiny",
                "--epochs",
                "1",
                "--steps-per-epoch",
                "2",
                "--batch-size",
                "2",
                "--out",
                str(out),
                "--no-progress",
                "--radar-source",
                "simulated",
                *common,
            ]
        )
        == 0
    )
    assert json.loads((out / "config.json").read_text())["radar_source"] == "simulated"
    capsys.readouterr()
    ckpt = str(out / "best.safetensors")
    assert (
        main(
            [
                "eval",
                "--data",
                str(rendered_val),
                "--checkpoint",
                ckpt,
                "--radar-source",
                "corners,simulated",
                "--input-size",
                str(INPUT_SIZE),
            ]
        )
        == 0
    )
    rows = [line.split() for line in capsys.readouterr().out.splitlines()[2:]]
    assert [r[:2] for r in rows] == [["val_site", "[corners]"], ["val_site", "[simulated]"]]
    assert all(r[-1] == "4" for r in rows)
    assert (
        main(
            [
                "eval",
                "--data",
                str(rendered_val),
                "--checkpoint",
                ckpt,
                "--radar-source",
                "stored",
                "--input-size",
                str(INPUT_SIZE),
            ]
        )
        == 1
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "radar.npy" in err[0]
