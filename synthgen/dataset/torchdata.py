"""synthgen datasets as ``torch.utils.data`` datasets, usable without synthgen's trainer (needs torch).

``SynthgenDataset`` is map-style: a shard index (each member's byte offset in the uncompressed tar shards,
read from the tar headers once and checked against the manifest) gives random access for any sampler,
and synthgen's trainer reads its shards through it. ``ShardStream`` is iterable: it reads whole shards in
an order shuffled by (seed, epoch), its samples shuffled within each shard, the shards split across
``torch.distributed`` ranks (when initialised) and DataLoader workers, so that each process reads its own
files front to back. ``SequenceClips`` is map-style over a sequence dataset: item i is ``length``
consecutive frames of one sequence, stacked.
"""

from __future__ import annotations

import tarfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import Dataset as TorchDataset
from torch.utils.data import IterableDataset, get_worker_info

from synthgen.dataset.members import REQUIRED
from synthgen.dataset.reader import Sample, decode_sample, open_dataset, shard_entries
from synthgen.errors import SynthgenError

Members = dict[str, tuple[int, int]]  # suffix -> (data offset, size) in the shard file


def sample_item(sample: Sample) -> dict[str, Any]:
    """The default item: what DataLoader's default collation can batch (the JSON's other fields via a transform)."""
    return {
        "key": sample.key,
        "rgb": sample.rgb,
        "depth": sample.depth,
        "K": sample.K,
        "T_world_from_cam": sample.T_world_from_cam,
    }


def index_shard(path: Path) -> dict[str, Members]:
    """{key: {suffix: (data offset, size)}} of one WebDataset tar, read from its headers only."""
    file_size = path.stat().st_size
    members: dict[str, Members] = {}
    try:
        with tarfile.open(path, "r:") as tar:
            for info, key, suffix in shard_entries(tar, path):
                if info.offset_data + info.size > file_size:
                    raise SynthgenError(f"{path}: truncated (member {info.name} ends past the end of the file)")
                members.setdefault(key, {})[suffix] = (info.offset_data, info.size)
    except (tarfile.TarError, EOFError, OSError) as exc:
        raise SynthgenError(f"cannot read shard {path}: {exc}") from None
    for key, m in members.items():
        missing = [s for s in REQUIRED if s not in m]
        if missing:
            raise SynthgenError(f"{path}: sample {key} lacks {', '.join(missing)}")
    return members


class SynthgenDataset(TorchDataset):
    """Sample ``i`` (in index order) of a synthgen dataset directory, as ``transform(Sample)``.

    Opening checks the index against the manifest: sample counts per shard, complete samples, no
    truncated member. Image sizes are checked as each sample is decoded.
    """

    def __init__(self, root: str | Path, transform: Callable[[Sample], Any] = sample_item) -> None:
        self.dataset = open_dataset(root)
        self.transform = transform
        self._index: list[tuple[Path, str, Members]] = []
        self.shard_ranges: list[range] = []  # the positions of each shard's samples
        for entry, path in zip(self.dataset.manifest["shards"], self.dataset.shard_paths):
            members = index_shard(path)
            if len(members) != int(entry["num_samples"]):
                raise SynthgenError(f"{path}: holds {len(members)} samples, the manifest says {entry['num_samples']}")
            self.shard_ranges.append(range(len(self._index), len(self._index) + len(members)))
            self._index += [(path, key, m) for key, m in members.items()]
        if len(self._index) != len(self.dataset):
            raise SynthgenError(
                f"{root}: shards hold {len(self._index)} samples, the manifest says {len(self.dataset)}"
            )

    def __len__(self) -> int:
        return len(self._index)

    def members_of(self, index: int) -> set[str]:
        """The member suffixes sample ``index`` holds (from the shard index: nothing is read)."""
        return set(self._index[index][2])

    def member_bytes(self, index: int, suffixes: set[str] | None = None) -> dict[str, bytes]:
        """The raw bytes of sample ``index``'s members (those of ``suffixes`` it holds; None: all)."""
        path, _, members = self._index[index]
        data = {}
        with open(path, "rb") as f:
            for suffix, (offset, size) in members.items():
                if suffixes is None or suffix in suffixes:
                    f.seek(offset)
                    data[suffix] = f.read(size)
        return data

    def sample(self, index: int) -> Sample:
        path, key, _ = self._index[index]
        data = self.member_bytes(index)
        where = f"{path.name}: "
        return self.dataset.checked(decode_sample(key, data, where=where), where)

    def __getitem__(self, index: int) -> Any:
        return self.transform(self.sample(index))


CLIP_EXTRAS = ("flow", "flow_mask", "imu")  # the per-frame members a clip carries where its frames hold them


def _stacked(values: list[Any]) -> Any:
    """One array of the frames' values where every frame has one and their shapes agree, else the list."""
    if all(v is not None for v in values) and len({np.shape(v) for v in values}) == 1:
        return np.stack(values)
    return values


class SequenceClips(TorchDataset):
    """Clips of a sequence dataset (``kind: "sequence"``): item i is ``length`` consecutive frames of one
    sequence (never across two), clip starts ``stride`` frames apart within each sequence, so a dataset
    of S sequences of K frames has S * (floor((K - length) / stride) + 1) clips, sequence by sequence.

    An item is a dict: ``rgb`` T x H x W x 3 uint8, ``depth`` T x H x W float32, ``T_world_from_cam``
    T x 4 x 4 and ``K`` T x 3 x 3 float64, ``t`` T float64 (s), ``sequence`` (int), ``frames`` T int64
    (each frame's index in its sequence), ``keys`` (list); and of ``extras`` (default ``flow``,
    ``flow_mask``, ``imu``) those any frame holds: stacked where every frame holds one of one shape, else
    a list with None where a frame has none (the flow of a sequence's last frame; the IMU's first frame
    holds one row). DataLoader's default collation batches items whose values are all stacked
    (``extras=()``, or clips that stop before a sequence's last frame, without the IMU).
    """

    def __init__(self, root: str | Path, length: int, stride: int = 1, extras: tuple[str, ...] = CLIP_EXTRAS) -> None:
        self.samples = SynthgenDataset(root, transform=lambda s: s)
        frames = self.samples.dataset.needs_sequences("no clips")
        if not 1 <= length <= frames or stride < 1:
            raise SynthgenError(f"clips need 1 <= length <= {frames} (the frames of a sequence) and stride >= 1")
        unknown = set(extras) - set(CLIP_EXTRAS)
        if unknown:
            raise SynthgenError(f"unknown clip extras {sorted(unknown)} (choose from {', '.join(CLIP_EXTRAS)})")
        self.length, self.stride, self.extras = length, stride, tuple(extras)
        sequences = len(self.samples) // frames
        self.starts = [s * frames + f for s in range(sequences) for f in range(0, frames - length + 1, stride)]

    def __len__(self) -> int:
        return len(self.starts)

    def __getitem__(self, index: int) -> dict[str, Any]:
        clip = [self.samples.sample(i) for i in range(self.starts[index], self.starts[index] + self.length)]
        item: dict[str, Any] = {
            "keys": [s.key for s in clip],
            "sequence": int(clip[0].meta["sequence"]),
            "frames": np.array([int(s.meta["frame"]) for s in clip], np.int64),
            "rgb": np.stack([s.rgb for s in clip]),
            "depth": np.stack([s.depth for s in clip]),
            "T_world_from_cam": np.stack([s.T_world_from_cam for s in clip]),
            "K": np.stack([s.K for s in clip]),
            "t": np.array([float(s.meta["t"]) for s in clip], np.float64),
        }
        for name in self.extras:
            values = [getattr(s, name) for s in clip]
            if any(v is not None for v in values):
                item[name] = _stacked(values)
        return item


def _rank_and_world() -> tuple[int, int]:
    if torch.distributed.is_available() and torch.distributed.is_initialized():
        return torch.distributed.get_rank(), torch.distributed.get_world_size()
    return 0, 1


class ShardStream(IterableDataset):
    """Every sample once per epoch, shard by shard, split across ranks and DataLoader workers.

    The order depends only on (seed, epoch): call ``set_epoch`` before each epoch, as with
    DistributedSampler (DataLoader's ``persistent_workers`` would keep the workers' old epoch).
    Each of the ranks x workers readers takes every n-th shard of the shuffled
    order; with fewer shards than readers, every n-th sample instead (no reader then stays idle).
    """

    def __init__(
        self, root: str | Path, shuffle: bool = True, seed: int = 0, transform: Callable[[Sample], Any] = sample_item
    ) -> None:
        self.samples = SynthgenDataset(root, transform)
        self.shuffle, self.seed, self.epoch = shuffle, seed, 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def order(self, reader: int = 0, readers: int = 1) -> list[int]:
        """The sample positions reader ``reader`` of ``readers`` yields this epoch, in order."""
        ranges = self.samples.shard_ranges
        shards = np.arange(len(ranges))
        positions = [np.array(r) for r in ranges]
        if self.shuffle:
            rng = np.random.default_rng([self.seed, self.epoch])
            shards = rng.permutation(shards)
            positions = [rng.permutation(p) for p in positions]
        if len(shards) >= readers:
            return [int(i) for s in shards[reader::readers] for i in positions[s]]
        return [int(i) for s in shards for i in positions[s]][reader::readers]

    def __iter__(self) -> Iterator[Any]:
        rank, world = _rank_and_world()
        info = get_worker_info()
        worker, workers = (info.id, info.num_workers) if info is not None else (0, 1)
        for i in self.order(rank * workers + worker, world * workers):
            yield self.samples[i]
