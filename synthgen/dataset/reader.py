"""Reading a synthgen dataset back: manifest, shards, decoded samples.

Used by ``synthgen verify``, the trainer and the tests; it knows only the on-disk contract
(documented in docs/dataset.md), never how the data was rendered.
"""

from __future__ import annotations

import json
import tarfile
from collections.abc import Iterator
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from synthgen.dataset.kinds import DatasetKind, kind_of
from synthgen.dataset.members import BY_SUFFIX, REQUIRED, SUFFIXES, Channel, rows
from synthgen.errors import SynthgenError

FORMAT = "synthgen-dataset"
FORMAT_VERSION = 2  # written; 2: depth channel Y (was Z in 1, which OpenCV reads as zeros)
READ_FORMAT_VERSIONS = (1, 2)


class _Camera:
    """What a sample's JSON (or a rig camera's entry in it) says of its camera, as arrays."""

    meta: dict[str, Any]

    @property
    def K(self) -> np.ndarray:
        """The 3 x 3 camera matrix (OpenCV's)."""
        return np.asarray(self.meta["K"], dtype=np.float64)

    @property
    def T_world_from_cam(self) -> np.ndarray:
        """The camera's pose: OpenCV camera frame (x right, y down, z forward) to the world's."""
        return np.asarray(self.meta["T_world_from_cam"], dtype=np.float64)


@dataclass(frozen=True)
class Sample(_Camera):
    """One decoded sample: RGB, planar depth in metres, its metadata (the ``<key>.json``), and the
    members a job may add (see ``members.MEMBERS``), None where the sample has none. A field per channel,
    named as its row (``tests/test_channels.py`` checks the fields against the table)."""

    key: str
    rgb: np.ndarray  # HxWx3 uint8, sRGB
    depth: np.ndarray  # HxW float32, metres along the optical axis
    meta: dict[str, Any]
    normal: np.ndarray | None = None  # HxWx3 float32, unit, OpenCV camera frame
    radar: np.ndarray | None = None  # N x 5 float32: x y z snr_db noise_db, radar frame
    lidar: np.ndarray | None = None  # N x 7 float32: x y z range intensity ring t, LiDAR frame
    photo: np.ndarray | None = None  # HxWx3 uint8 (uint16: a 16-bit photo, as kept): a twin dataset's real photo
    flow: np.ndarray | None = None  # HxWx2 float32 (du, dv) px to the next frame of a sequence; its last has none
    flow_mask: np.ndarray | None = None  # HxW uint8: 0 valid, 1 leaves the next image, 2 occluded, 3 no surface
    imu: np.ndarray | None = None  # M x 7 float64: t ax ay az wx wy wz since the previous frame, IMU frame
    labels: np.ndarray | None = None  # HxW uint8 (uint16 where a class exceeds 255): class codes, 0 unlabelled
    instances: np.ndarray | None = None  # HxW uint16: instance ids, 0 none
    # The members of channels added by sensors declared outside the package (``members.register``), by name.
    extra: dict[str, Any] = field(default_factory=dict)

    def channel(self, name: str) -> Any:
        """The decoded member of channel ``name`` (a field, or an added channel's; None where the sample has none)."""
        return getattr(self, name) if name in FIELDS else self.extra.get(name)

    @property
    def segmentation(self) -> np.ndarray | None:
        """Its semantic label image, whatever channel holds it (the first of kind "segmentation"), or None."""
        return next((v for c, v in self.of_kind("segmentation")), None)

    def of_kind(self, kind: str) -> list[tuple[Channel, Any]]:
        """(channel, value) of each member it holds whose channel is of ``kind`` (``members.Channel.kind``)."""
        found = [(c, self.channel(c.name)) for c in rows() if c.kind == kind]
        return [(c, v) for c, v in found if v is not None]

    @property
    def cameras(self) -> dict[str, CameraView]:
        """Each camera's images, cam0 (the sample's own) first, then a rig's others (``--rig``: their
        ``camN.*`` members and the JSON's ``cameras`` entries), by name."""
        views = {"cam0": CameraView("cam0", self.rgb, self.depth, self.normal, self.meta)}
        for entry in self.meta.get("cameras", ()):
            name = entry["name"]
            views[name] = CameraView(
                name,
                self.extra[f"{name}.rgb"],
                self.extra[f"{name}.depth"],
                self.extra.get(f"{name}.normal"),
                entry,
            )
        return views


FIELDS = frozenset(f.name for f in fields(Sample)) - {"key", "extra"}


@dataclass(frozen=True)
class CameraView(_Camera):
    """One camera's part of a sample: its images and what the JSON says of it (size, ``K``, ``distortion``,
    ``T_world_from_cam``; a rig camera's also ``T_cam0_from_cam``)."""

    name: str
    rgb: np.ndarray
    depth: np.ndarray
    normal: np.ndarray | None
    meta: dict[str, Any]


def read_manifest(root: str | Path) -> dict[str, Any]:
    path = Path(root) / "manifest.json"
    try:
        manifest = json.loads(path.read_text())
    except FileNotFoundError:
        raise SynthgenError(f"{root} is not a synthgen dataset (no manifest.json)") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise SynthgenError(f"{path} is not valid JSON: {exc}") from None
    if manifest.get("format") != FORMAT:
        raise SynthgenError(f"{path}: format is {manifest.get('format')!r}, expected {FORMAT!r}")
    if manifest.get("format_version") not in READ_FORMAT_VERSIONS:
        raise SynthgenError(
            f"{path}: format_version {manifest.get('format_version')!r} is not supported "
            f"(this synthgen reads {', '.join(map(str, READ_FORMAT_VERSIONS))})"
        )
    return manifest


def shard_entries(tar: tarfile.TarFile, path: str | Path) -> Iterator[tuple[tarfile.TarInfo, str, str]]:
    """(member, key, suffix) of each file in a shard; a member outside the contract is an error."""
    for info in tar:
        if not info.isfile():
            continue
        key, _, suffix = info.name.partition(".")
        if suffix not in SUFFIXES:
            raise SynthgenError(f"{path}: unexpected member {info.name!r}")
        yield info, key, suffix


def iter_shard_members(path: str | Path) -> Iterator[tuple[str, dict[str, bytes]]]:
    """Yield (key, {suffix: bytes}) for each sample in one WebDataset tar shard, in file order."""
    try:
        with tarfile.open(path, "r") as tar:
            current: str | None = None
            group: dict[str, bytes] = {}
            for info, key, suffix in shard_entries(tar, path):
                if key != current:
                    if current is not None:
                        yield current, group
                    current, group = key, {}
                fobj = tar.extractfile(info)
                assert fobj is not None
                group[suffix] = fobj.read()
            if current is not None:
                yield current, group
    except (tarfile.TarError, EOFError, OSError) as exc:
        raise SynthgenError(f"cannot read shard {path}: {exc}") from None


def decode_sample(key: str, members: dict[str, bytes], where: str = "") -> Sample:
    missing = [s for s in REQUIRED if s not in members]
    if missing:
        raise SynthgenError(f"{where}sample {key} lacks {', '.join(missing)}")
    values = {}
    for suffix, data in members.items():
        try:
            values[BY_SUFFIX[suffix].name] = BY_SUFFIX[suffix].decode(data)
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise SynthgenError(f"{where}sample {key}: bad JSON: {exc}") from None
        except SynthgenError as exc:
            raise SynthgenError(f"{where}sample {key}: {suffix}: {exc}") from None
    extra = {name: values.pop(name) for name in list(values) if name not in FIELDS}
    return Sample(key=key, **values, extra=extra)


@dataclass(frozen=True)
class Dataset:
    """A dataset directory, validated against its manifest on open (not its checksums: see ``verify``)."""

    root: Path
    manifest: dict[str, Any]

    def __len__(self) -> int:
        return int(self.manifest["num_samples"])

    @property
    def width(self) -> int:
        return int(self.manifest["camera"]["width"])

    @property
    def height(self) -> int:
        return int(self.manifest["camera"]["height"])

    @property
    def shard_paths(self) -> list[Path]:
        return [self.root / s["path"] for s in self.manifest["shards"]]

    # What the dataset's pose source made of it, read from the manifest here only: the readers (the
    # trainer, the viewer, the clips) ask these, not the manifest's kind.
    @property
    def kind(self) -> str:
        """The pose source that wrote it: "stills" (the random search), "twin" (a flight) or "sequence"."""
        return self.spec.name

    @property
    def spec(self) -> DatasetKind:
        """Its kind's spec (``synthgen.dataset.kinds``): what a reader may expect of its samples."""
        return kind_of(self.manifest)

    @property
    def frames_per_sequence(self) -> int | None:
        """A sequence dataset's frames per sequence (its sequences are runs of consecutive samples);
        None for datasets of stills."""
        return int(self.manifest["sequence"]["frames"]) if self.spec.sequences else None

    @property
    def has_photos(self) -> bool:
        """A twin of a real flight: its shots may hold the real photo (``photo.png`` / ``photo.jpg``)."""
        return self.spec.photos

    def needs_sequences(self, consequence: str = "") -> int:
        """The frames per sequence, or a one-line error that the dataset holds none (and ``consequence``)."""
        if self.frames_per_sequence is None:
            tail = f": {consequence}" if consequence else ""
            raise SynthgenError(f"{self.root} holds no sequences (kind {self.kind!r}){tail}")
        return self.frames_per_sequence

    def checked(self, sample: Sample, where: str) -> Sample:
        """The sample, if its images have the manifest camera's size."""
        size = (self.height, self.width)
        if sample.rgb.shape[:2] != size or sample.depth.shape != size:
            raise SynthgenError(
                f"{where}sample {sample.key} is {sample.rgb.shape[1]}x{sample.rgb.shape[0]}, "
                f"manifest says {self.width}x{self.height}"
            )
        return sample

    def iter_samples(self) -> Iterator[Sample]:
        """Decode every sample in index order, checking its size against the manifest's camera."""
        for shard in self.shard_paths:
            for key, members in iter_shard_members(shard):
                where = f"{shard.name}: "
                yield self.checked(decode_sample(key, members, where=where), where)

    def sequences(self) -> Iterator[list[Sample]]:
        """Each sequence's samples in frame order (a sequence dataset: ``kind: "sequence"``)."""
        frames = self.needs_sequences()
        clip: list[Sample] = []
        for sample in self.iter_samples():  # index order: a sequence's frames are consecutive samples
            clip.append(sample)
            if len(clip) == frames:
                yield clip
                clip = []


def open_dataset(root: str | Path) -> Dataset:
    root = Path(root)
    manifest = read_manifest(root)
    for shard in manifest["shards"]:
        if not (root / shard["path"]).is_file():
            raise SynthgenError(f"{root}: shard {shard['path']} named in the manifest is missing")
    return Dataset(root=root, manifest=manifest)


def iter_shard_meta(path: str | Path) -> Iterator[dict[str, Any]]:
    """Only the ``<key>.json`` members of a shard (cheap: image members are skipped, not decoded)."""
    try:
        with tarfile.open(path, "r") as tar:
            for info, _, suffix in shard_entries(tar, path):
                if suffix == "json":
                    fobj = tar.extractfile(info)
                    assert fobj is not None
                    yield json.loads(fobj.read())
    except (tarfile.TarError, EOFError, OSError, json.JSONDecodeError) as exc:
        raise SynthgenError(f"cannot read shard {path}: {exc}") from None
