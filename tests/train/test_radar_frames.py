"""--radar-source stored --radar-frames N: an item's radar image is the stored returns of the last N frames
of its sequence, carried into its own radar frame through the poses, projected as one frame is; N = 1 is
the single frame of before, and a dataset without sequences is one line."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from synthgen.camera.model import Distortion
from synthgen.dataset.reader import open_dataset
from synthgen.errors import SynthgenError
from synthgen.sensors.radar import T_CAM_FROM_RADAR, camera_of
from synthgen.train.data import (
    RawSample,
    SampleConfig,
    SampleDataset,
    ShardSource,
    with_earlier_returns,
    with_radar_returns,
)
from synthgen.train.radar import project_radar

from .conftest import INPUT_SIZE, MAX_DEPTH

K = np.array([[300.0, 0.0, 159.5], [0.0, 310.0, 119.5], [0.0, 0.0, 1.0]])
H, W = 240, 320
FRAMES = 4  # per sequence; two sequences


def pose(i: int) -> np.ndarray:
    """Frame i of a nadir flight over z = 0 at 20 m, drifting and turning a little."""
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec([np.pi, 0.02 * i, 0.05 * i]).as_matrix()
    T[:3, 3] = [0.8 * i, -0.3 * i, 20.0 + 0.1 * i]
    return T


def world_to_radar(points_world: np.ndarray, T_world_from_cam: np.ndarray) -> np.ndarray:
    cam = (points_world - T_world_from_cam[:3, 3]) @ T_world_from_cam[:3, :3]
    return (cam - T_CAM_FROM_RADAR[:3, 3]) @ T_CAM_FROM_RADAR[:3, :3]


class Flights:
    """Two sequences of FRAMES frames, each with returns of ground points (z = 0) in its radar frame, as a
    ShardSource of a sequence dataset answers (its predecessors and radar_frame are ShardSource's own)."""

    name = "flights"
    kind = "sequence"
    frames = FRAMES
    predecessors = ShardSource.predecessors

    def __init__(self) -> None:
        rng = np.random.default_rng(3)
        self.positions = list(range(2 * FRAMES))
        self.poses = [pose(i % FRAMES + 7 * (i // FRAMES)) for i in self.positions]
        self.world = [np.column_stack([rng.uniform(-6, 6, (6, 2)), np.zeros(6)]) for _ in self.positions]
        self.snr = [rng.uniform(16, 30, (6, 2)) for _ in self.positions]
        self.returns = [
            np.column_stack([world_to_radar(w, T), s]).astype(np.float32)
            for w, T, s in zip(self.world, self.poses, self.snr)
        ]

    def __len__(self) -> int:
        return len(self.positions)

    def radar_frame(self, index: int) -> tuple[np.ndarray, np.ndarray]:
        return self.returns[index], self.poses[index]

    def load(self, index: int) -> RawSample:
        depth = np.full((H, W), 20.0, np.float32)
        rgb = np.zeros((H, W, 3), np.uint8)
        camera = camera_of(W, H, tuple(K.ravel()))
        return RawSample(rgb, depth, None, camera, returns=self.returns[index], T_world_from_cam=self.poses[index])


def hand_made_radar(src: Flights, index: int, n: int) -> np.ndarray:
    """From the definition: frame j's returns to the world (T_world_from_cam_j T_cam_from_radar), then into the
    current radar frame (its inverse for the current pose), for the last n frames of the same sequence."""
    first = index - index % FRAMES
    frames = []
    for j in range(max(first, index - n + 1), index + 1):
        r = src.returns[j].astype(np.float64)
        world = np.column_stack([r[:, :3], np.ones(len(r))]) @ (src.poses[j] @ T_CAM_FROM_RADAR).T
        cur = world @ np.linalg.inv(src.poses[index] @ T_CAM_FROM_RADAR).T
        frames.append(np.column_stack([cur[:, :3], r[:, 3:]]))
    return project_radar(frames, K, T_CAM_FROM_RADAR, H, W, num_frames=len(frames))


def cfg(n: int) -> SampleConfig:
    return SampleConfig(input_size=INPUT_SIZE, max_depth=MAX_DEPTH, radar_source="stored", radar_frames=n)


def real_radar_item(radar: np.ndarray) -> dict[str, torch.Tensor]:
    raw = RawSample(np.zeros((H, W, 3), np.uint8), np.full((H, W), 20.0, np.float32), radar)

    class One:
        name = "one"

        def __len__(self) -> int:
            return 1

        def load(self, index: int) -> RawSample:
            return raw

    return SampleDataset([One()], cfg(1), train=False)[0]


@pytest.mark.parametrize("index, earlier", [(0, 0), (1, 1), (2, 2), (3, 2), (4, 0), (5, 1), (7, 2)])
def test_three_frames_are_the_hand_made_accumulation_within_one_sequence(index, earlier):
    src = Flights()
    assert src.predecessors(index, 2) == list(range(index - earlier, index))
    expected = hand_made_radar(src, index, 3)
    item = SampleDataset([src], cfg(3), train=False)[index]["radar"]
    reference = real_radar_item(expected)["radar"]
    assert torch.equal(item > 0, reference > 0)  # the same pixels painted
    torch.testing.assert_close(item, reference, rtol=0, atol=1e-5)  # depths to float32 rounding
    if earlier:  # the earlier frames add their own points
        assert not np.array_equal(expected, hand_made_radar(src, index, 1))


def test_one_frame_is_the_single_frame_of_before():
    src = Flights()
    for index in range(len(src)):
        single = project_radar([src.returns[index]], K, T_CAM_FROM_RADAR, H, W, num_frames=1)
        for train in (False, True):
            key = index if not train else (index, 11)
            item = SampleDataset([src], cfg(1), train=train)[key]
            reference = SampleDataset([src], cfg(1), train=train)
            reference.sources = [_single(src)]  # a source that knows nothing of sequences
            assert torch.equal(item["radar"], reference[key]["radar"])
        assert torch.equal(SampleDataset([src], cfg(1), train=False)[index]["radar"], real_radar_item(single)["radar"])


def _single(src: Flights):
    class Single:
        name = "single"

        def __len__(self) -> int:
            return len(src)

        def load(self, index: int) -> RawSample:
            return src.load(index)

    return Single()


def test_a_dataset_without_sequences_is_one_line():
    stills = ShardSource.__new__(ShardSource)
    stills.name, stills.kind, stills.frames, stills.positions = "site", "stills", None, [0, 1]
    stills.load = Flights().load  # type: ignore[method-assign]
    stills.__len__ = lambda: 2  # type: ignore[method-assign]
    with pytest.raises(SynthgenError, match=r"^site: --radar-frames 3 needs a sequence dataset .*holds stills$"):
        stills.predecessors(1, 2)
    with pytest.raises(SynthgenError, match="needs a synthgen sequence dataset"):
        SampleDataset([_single(Flights())], cfg(3), train=False)
    with pytest.raises(SynthgenError, match="--radar-frames must be at least 1"):
        cfg(0)


@pytest.mark.slow
def test_a_rendered_sequence_dataset_accumulates_its_last_three_frames(radar_flights, rendered):
    """Through ShardSource over a real sequence dataset with stored radar: N = 3 is the hand-made
    accumulation of the reader's samples, N = 1 the single frame, and a stills dataset is one line."""
    samples = [s for clip in open_dataset(radar_flights).sequences() for s in clip]
    source = ShardSource(radar_flights)
    frames = int(open_dataset(radar_flights).manifest["sequence"]["frames"])
    for index, cur in enumerate(samples):
        T = np.asarray(cur.meta["radar"]["T_cam_from_radar"])
        lens = cur.meta["distortion"]
        distortion = Distortion(lens["model"], tuple(lens["coeffs"]))
        h, w = cur.depth.shape
        first = index - index % frames
        moved = []
        for s in samples[max(first, index - 2) : index + 1]:
            r = s.radar.astype(np.float64)
            world = np.column_stack([r[:, :3], np.ones(len(r))]) @ (s.T_world_from_cam @ T).T
            here = world @ np.linalg.inv(cur.T_world_from_cam @ T).T
            moved.append(np.column_stack([here[:, :3], r[:, 3:]]))
        expected = project_radar(moved, cur.K, T, h, w, num_frames=len(moved), distortion=distortion)
        single = project_radar([cur.radar], cur.K, T, h, w, num_frames=1, distortion=distortion)
        for n, image in ((3, expected), (1, single)):
            raw = with_earlier_returns(source.load(index), source, index, cfg(n))
            got = with_radar_returns(raw, cfg(n), np.random.default_rng(0), "flights").radar
            assert got is not None and np.array_equal(got > 0, image > 0)
            np.testing.assert_allclose(got, image, rtol=0, atol=1e-5)
            if n == 1:
                assert np.array_equal(got, image)  # byte for byte the single frame
    with pytest.raises(SynthgenError, match="needs a sequence dataset"):
        SampleDataset([ShardSource(rendered)], cfg(3), train=False)


@pytest.mark.slow
def test_cli_trains_and_evaluates_on_three_frames(radar_flights, rendered_val, tmp_path, capsys):
    import json

    from synthgen.cli import main

    out = tmp_path / "run"
    common = ["--input-size", str(INPUT_SIZE), "--max-depth", str(MAX_DEPTH), "--workers", "0"]
    stored = ["--radar-source", "stored", "--radar-frames", "3"]
    train = ["train", "--data", str(radar_flights), "--val", str(radar_flights), "--encoder", "tiny", "--epochs", "1"]
    args = [*train, "--steps-per-epoch", "2", "--batch-size", "2", "--out", str(out), "--no-progress"]
    assert main([*args, *stored, *common]) == 0
    assert json.loads((out / "config.json").read_text())["radar_frames"] == 3
    capsys.readouterr()
    ckpt = str(out / "best.safetensors")
    size = ["--input-size", str(INPUT_SIZE)]
    assert main(["eval", "--data", str(radar_flights), "--checkpoint", ckpt, *stored, *size]) == 0
    assert capsys.readouterr().out.splitlines()[-1].split()[-1] == "10"
    assert main(["eval", "--data", str(rendered_val), "--checkpoint", ckpt, *stored, *size]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--radar-frames 3 needs a sequence dataset" in err[0], err
