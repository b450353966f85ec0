"""Training and evaluation samples: synthgen shards, the paper's published folder layout, and HyperSim.

Every source yields raw (RGB, planar depth, optional real radar) samples by index; ``SampleDataset``
turns them into network inputs the way Depth Anything V2's metric fine-tuning does (flip, resize to
multiples of 14, 518 crop), with synthetic radar drawn afresh each time a training sample is read.

Where a sample has no real radar, ``SampleConfig.radar_source`` says what stands in: ``corners`` (the
paper's: Shi-Tomasi corners painted with the true depth, drawn on the network-size image), ``simulated``
(a fresh ``synthgen.sensors.radar.simulate`` frame from the sample's depth and normals) or ``stored`` (the
returns a dataset holds). Simulated and stored returns are projected and painted at the image's own
resolution exactly as real radar is, and then flipped, resized and cropped with it. With
``SampleConfig.radar_frames`` N > 1, stored returns are those of the last N frames of the sample's
sequence (``ShardSource.predecessors``), carried into its radar frame (``synthgen.sensors.radar.accumulate``).
"""

from __future__ import annotations

import bisect
import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import cv2
import numpy as np
import torch

from synthgen.camera.model import Distortion, Intrinsics
from synthgen.dataset.codec import eight_bit
from synthgen.dataset.members import BY_SUFFIX, CHANNELS, Channel
from synthgen.dataset.torchdata import SynthgenDataset
from synthgen.errors import SynthgenError
from synthgen.sensors.lidar import T_CAM_FROM_LIDAR, sparse_depth
from synthgen.sensors.radar import (
    DEFAULT_PRESET,
    PRESETS,
    T_CAM_FROM_RADAR,
    RadarModel,
    accumulate,
    camera_of,
    simulate,
)
from synthgen.train.patch import PATCH
from synthgen.train.radar import RADAR_SOURCES, project_radar, synthetic_radar

IMAGENET_MEAN = np.array([0.485, 0.456, 0.406], np.float32)
IMAGENET_STD = np.array([0.229, 0.224, 0.225], np.float32)
HYPERSIM_HFOV_DEG = 60.0  # every HyperSim camera; gives the 886.81 px focal length at 1024 px width


@dataclass(frozen=True)
class RawSample:
    rgb: np.ndarray  # H x W x 3 uint8
    depth: np.ndarray  # H x W float32 planar metres; <= 0 or non-finite where unknown
    radar: np.ndarray | None  # H x W float32 real radar image, or None: synthesise it
    camera: Intrinsics | None = None  # the image's intrinsics and lens, where the source knows them
    normal: np.ndarray | None = None  # H x W x 3 unit normals, camera frame (a dataset's normal member)
    returns: np.ndarray | None = None  # N x 5 stored radar returns, radar frame (a dataset's radar member)
    T_cam_from_radar: np.ndarray | None = None  # the returns' extrinsics; None: the rig's
    earlier_returns: tuple[np.ndarray, ...] = ()  # earlier frames' stored returns, in this frame's radar frame
    T_world_from_cam: np.ndarray | None = None  # the camera's pose, where the source knows it
    flow: np.ndarray | None = None  # H x W x 2 float32 (du, dv) px to the next frame (a sequence's flow member)
    flow_mask: np.ndarray | None = None  # H x W uint8 flow mask codes (a sequence's flow_mask member)
    lidar: np.ndarray | None = None  # N x 7 stored LiDAR points, LiDAR frame (a dataset's lidar member)
    T_cam_from_lidar: np.ndarray | None = None  # their extrinsics


# The image fields of a RawSample and the channel whose hooks move them (flip, resize; a crop slices them all):
# a field named as an image channel of ``members.MEMBERS`` moves as that channel declares, and the radar image
# (real, or painted from returns: a sparse depth image) as depth does. What no hook moves (the camera, the
# returns and poses) no longer describes an augmented image and is dropped from it.
_NAMED = {f.name: CHANNELS[f.name] for f in dataclasses.fields(RawSample) if f.name in CHANNELS}
PIXEL_FIELDS: dict[str, Channel] = {name: ch for name, ch in {**_NAMED, "radar": CHANNELS["depth"]}.items() if ch.image}
_DROPPED: dict[str, Any] = {f.name: f.default for f in dataclasses.fields(RawSample) if f.name not in PIXEL_FIELDS}
assert dataclasses.MISSING not in _DROPPED.values(), "a RawSample field no hook moves needs a default"


def moved(raw: RawSample, move: Callable[[Channel, np.ndarray], np.ndarray]) -> RawSample:
    """The sample with every image it holds moved by ``move(channel, image)``; the rest dropped."""
    changes: dict[str, Any] = {
        name: move(ch, getattr(raw, name)) for name, ch in PIXEL_FIELDS.items() if getattr(raw, name) is not None
    }
    return dataclasses.replace(raw, **_DROPPED, **changes)


def flipped(raw: RawSample) -> RawSample:
    """A horizontal flip, each image as its channel declares (flow's du and a normal's x change sign)."""
    return moved(raw, lambda ch, a: ch.flip_horizontal(a))  # type: ignore[misc]


def resized(raw: RawSample, size: tuple[int, int]) -> RawSample:
    """A resize to (height, width), each image with its channel's interpolation (RGB bicubic; depth, radar,
    normals and masks nearest, which never invents values between surfaces or codes; flow nearest and
    scaled by the size ratio)."""
    return moved(raw, lambda ch, a: ch.resize(a, size))  # type: ignore[misc]


def cropped(raw: RawSample, rows: slice, cols: slice) -> RawSample:
    """A crop of every image the sample holds."""
    return moved(raw, lambda ch, a: np.ascontiguousarray(a[rows, cols]))


def augmented(raw: RawSample, cfg: SampleConfig, rng: np.random.Generator) -> RawSample:
    """A training sample's random flip, resize to multiples of 14 and random input_size square crop."""
    if rng.random() < 0.5:
        raw = flipped(raw)
    height, width = network_size(raw.depth.shape[0], raw.depth.shape[1], cfg.input_size)
    raw = resized(raw, (height, width))
    top = int(rng.integers(0, height - cfg.input_size + 1))
    left = int(rng.integers(0, width - cfg.input_size + 1))
    return cropped(raw, slice(top, top + cfg.input_size), slice(left, left + cfg.input_size))


class Source(Protocol):
    name: str

    def __len__(self) -> int: ...

    def load(self, index: int) -> RawSample: ...


class ShardSource:
    """A synthgen dataset directory, read through ``synthgen.dataset.torchdata.SynthgenDataset`` (its shard index).

    Of a twin dataset (a real flight) the images are the real photos (a 16-bit one as 8 bits, ``eight_bit``),
    with the rendered depth (0 where invalid) as ground truth; shots without a photo are left out.
    """

    def __init__(self, root: str | Path, camera: str = "cam0") -> None:
        self.samples = SynthgenDataset(root)
        self.name = Path(root).resolve().name
        # The rig's camera trained on (``--camera``): cam0, the sample's own, or one of a rig's others
        self.camera = camera
        rig = ["cam0", *(c["name"] for c in self.samples.dataset.manifest.get("cameras", ()))]
        if camera not in rig:
            raise SynthgenError(f"{root}: --camera {camera}: the dataset's cameras are {', '.join(rig)}")
        self.twin = self.samples.dataset.has_photos
        photos = ({"photo.jpg", "photo.png"} & self.samples.members_of(i) for i in range(len(self.samples)))
        self.positions = [i for i, found in enumerate(photos) if found] if self.twin else list(range(len(self.samples)))
        if not self.positions:
            raise SynthgenError(f"{root}: the dataset has no samples" + (" with a photo" if self.twin else ""))

        self.kind = self.samples.dataset.kind
        # a sequence's frames are consecutive samples, [sK, (s+1)K); a still is a sequence of one frame
        self.frames = self.samples.dataset.frames_per_sequence

    def __len__(self) -> int:
        return len(self.positions)

    def predecessors(self, index: int, n: int) -> list[int]:
        """The indices of up to ``n`` frames before sample ``index`` in its sequence, oldest first (fewer
        at a sequence's start). Asking a dataset that holds no sequences for any is a SynthgenError."""
        if n <= 0:
            return []
        if self.frames is None:
            raise SynthgenError(
                f"{self.name}: --radar-frames {n + 1} needs a sequence dataset (rendered with --trajectory), "
                f"this one holds {self.kind}"
            )
        position = self.positions[index]  # a sequence dataset's positions are its indices
        return list(range(max(position - position % self.frames, position - n), position))

    def radar_frame(self, index: int) -> tuple[np.ndarray, np.ndarray]:
        """Sample ``index``'s stored returns (N x 5, its radar frame) and T_world_from_cam, reading only
        its radar and JSON members."""
        data = self.samples.member_bytes(self.positions[index], {"json", "radar.npy"})
        if "radar.npy" not in data:
            raise SynthgenError(f"{self.name}: sample {index} holds no stored radar returns (radar.npy)")
        meta = BY_SUFFIX["json"].decode(data["json"])
        # the pose of the camera trained on, which the returns' extrinsics are to (``_load_rig_camera``)
        pose = next((c for c in meta.get("cameras", ()) if c["name"] == self.camera), meta)["T_world_from_cam"]
        return BY_SUFFIX["radar.npy"].decode(data["radar.npy"]), np.asarray(pose, np.float64)

    def load(self, index: int) -> RawSample:
        sample = self.samples.sample(self.positions[index])
        if self.camera != "cam0":
            return self._load_rig_camera(sample)
        height, width = sample.depth.shape
        lens = sample.meta.get("distortion", {"model": "none", "coeffs": []})
        camera = camera_of(width, height, tuple(sample.K.ravel()), Distortion(lens["model"], tuple(lens["coeffs"])))
        T = sample.meta.get("radar", {}).get("T_cam_from_radar")
        T_lidar = sample.meta.get("lidar", {}).get("T_cam_from_lidar")
        image = sample.photo if self.twin else sample.rgb
        assert image is not None  # a twin's positions are its shots with a photo
        images = {name: getattr(sample, name) for name in PIXEL_FIELDS if name not in ("rgb", "radar")}
        return RawSample(
            **images,  # every image channel RawSample carries, by the name it has in the sample
            rgb=eight_bit(image),
            radar=None,
            camera=camera,
            returns=sample.radar,
            T_cam_from_radar=None if T is None else np.asarray(T, np.float64),
            T_world_from_cam=sample.T_world_from_cam,
            lidar=sample.lidar,
            T_cam_from_lidar=None if T_lidar is None else np.asarray(T_lidar, np.float64),
        )

    def _load_rig_camera(self, sample: Any) -> RawSample:
        """A rig camera's view of the sample: its images, lens and pose, the stored returns and scan in its frame
        (their mounts on cam0 carried over its own, T_camN_from_sensor = inv(T_cam0_from_camN) T_cam0_from_sensor);
        the channels only cam0 has (labels, flow) are left out."""
        view = sample.cameras[self.camera]
        height, width = view.depth.shape
        lens = view.meta["distortion"]
        camera = camera_of(width, height, tuple(view.K.ravel()), Distortion(lens["model"], tuple(lens["coeffs"])))
        T_camN_from_cam0 = np.linalg.inv(np.asarray(view.meta["T_cam0_from_cam"], np.float64))

        def mounted(key: str, frame: str) -> np.ndarray | None:
            T = sample.meta.get(key, {}).get(frame)
            return None if T is None else T_camN_from_cam0 @ np.asarray(T, np.float64)

        return RawSample(
            rgb=view.rgb,
            depth=view.depth,
            normal=view.normal,
            radar=None,
            camera=camera,
            returns=sample.radar,
            T_cam_from_radar=mounted("radar", "T_cam_from_radar"),
            T_world_from_cam=view.T_world_from_cam,
            lidar=sample.lidar,
            T_cam_from_lidar=mounted("lidar", "T_cam_from_lidar"),
        )


class PaperFolderSource:
    """The paper's published validation layout: rgb/00000_rgb.jpg, depth/00000_d.npy [, depth_prior/00000_ra.npy].

    Ground truth is sparse (0 where unknown); the radar image, where present, is the real radar.
    """

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)
        self.name = self.root.resolve().name
        self.ids = sorted(p.name[: -len("_rgb.jpg")] for p in (self.root / "rgb").glob("*_rgb.jpg"))
        if not self.ids:
            raise SynthgenError(f"{root}: no rgb/*_rgb.jpg images")
        lacking = [i for i in self.ids if not (self.root / "depth" / f"{i}_d.npy").is_file()]
        if lacking:
            raise SynthgenError(f"{root}: {len(lacking)} images lack depth/<id>_d.npy, e.g. {lacking[0]}")

    def __len__(self) -> int:
        return len(self.ids)

    def load(self, index: int) -> RawSample:
        i = self.ids[index]
        bgr = cv2.imread(str(self.root / "rgb" / f"{i}_rgb.jpg"), cv2.IMREAD_COLOR)
        if bgr is None:
            raise SynthgenError(f"{self.root}: cannot decode rgb/{i}_rgb.jpg")
        rgb = np.ascontiguousarray(bgr[:, :, ::-1])
        depth = _load_npy(self.root / "depth" / f"{i}_d.npy", (rgb.shape[0], rgb.shape[1]))
        radar_path = self.root / "depth_prior" / f"{i}_ra.npy"
        radar = _load_npy(radar_path, (rgb.shape[0], rgb.shape[1])) if radar_path.is_file() else None
        return RawSample(rgb, depth, radar)


def _load_npy(path: Path, size: tuple[int, int]) -> np.ndarray:
    try:
        array = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as exc:
        raise SynthgenError(f"cannot read {path}: {exc}") from None
    array = np.squeeze(array).astype(np.float32)
    if array.shape != size:
        raise SynthgenError(f"{path} is {array.shape}, its image is {size}")
    return array


class HyperSimSource:
    """HyperSim's own layout: <scene>/images/scene_<cam>_final_preview/frame.<n>.tonemap.jpg and
    .../scene_<cam>_geometry_hdf5/frame.<n>.depth_meters.hdf5 (distances along each ray, turned planar)."""

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)
        self.name = self.root.resolve().name
        self.pairs = []
        for depth_path in sorted(self.root.rglob("*.depth_meters.hdf5")):
            cam_dir = depth_path.parent.name.replace("_geometry_hdf5", "_final_preview")
            image = depth_path.parent.parent / cam_dir / depth_path.name.replace(".depth_meters.hdf5", ".tonemap.jpg")
            if image.is_file():
                self.pairs.append((image, depth_path))
        if not self.pairs:
            raise SynthgenError(f"{root}: no HyperSim frames (*.depth_meters.hdf5 beside a *.tonemap.jpg)")

    def __len__(self) -> int:
        return len(self.pairs)

    def load(self, index: int) -> RawSample:
        import h5py

        image, depth_path = self.pairs[index]
        bgr = cv2.imread(str(image), cv2.IMREAD_COLOR)
        if bgr is None:
            raise SynthgenError(f"cannot decode {image}")
        try:
            with h5py.File(depth_path, "r") as f:
                distance = np.asarray(f["dataset"], np.float32)
        except (OSError, KeyError) as exc:
            raise SynthgenError(f"cannot read {depth_path}: {exc}") from None
        if distance.shape != bgr.shape[:2]:
            raise SynthgenError(f"{depth_path} is {distance.shape}, its image is {bgr.shape[:2]}")
        height, width = distance.shape
        focal = hypersim_focal(width)
        camera = camera_of(width, height, (focal, 0.0, (width - 1) / 2, 0.0, focal, (height - 1) / 2, 0.0, 0.0, 1.0))
        return RawSample(np.ascontiguousarray(bgr[:, :, ::-1]), ray_distance_to_planar(distance), None, camera)


def hypersim_focal(width: int, hfov_deg: float = HYPERSIM_HFOV_DEG) -> float:
    """HyperSim's focal length in pixels: a centred pinhole of the given horizontal field of view."""
    return 0.5 * width / np.tan(np.radians(hfov_deg) / 2)


def ray_distance_to_planar(distance: np.ndarray, hfov_deg: float = HYPERSIM_HFOV_DEG) -> np.ndarray:
    """Depth along the optical axis from the distance along each pixel's ray (pixel centres, centred pinhole)."""
    height, width = distance.shape
    focal = hypersim_focal(width, hfov_deg)
    x = np.arange(width) - (width - 1) / 2
    y = np.arange(height) - (height - 1) / 2
    norm = np.sqrt(x[None, :] ** 2 + y[:, None] ** 2 + focal**2)
    return (distance * focal / norm).astype(np.float32)


def open_source(path: str | Path, camera: str = "cam0") -> Source:
    """Recognise a dataset directory's layout: synthgen manifest, the paper's folders, or HyperSim; ``camera``: a
    synthgen rig's camera to read (cam0: the sample's own)."""
    path = Path(path)
    if not path.is_dir():
        raise SynthgenError(f"dataset directory {path} does not exist")
    if (path / "manifest.json").is_file():
        return ShardSource(path, camera)
    if camera != "cam0":
        raise SynthgenError(
            f"{path}: --camera {camera} reads a synthgen dataset rendered with --rig; this one has one camera"
        )
    if (path / "rgb").is_dir() and (path / "depth").is_dir():
        return PaperFolderSource(path)
    if next(path.rglob("*.depth_meters.hdf5"), None) is not None:
        return HyperSimSource(path)
    raise SynthgenError(
        f"{path} is no dataset this trainer reads: expected a synthgen manifest.json, "
        "rgb/ + depth/ folders (the paper's layout), or HyperSim's *.depth_meters.hdf5"
    )


GROUND_TRUTHS = ("dense", "lidar")


def lidar_ground_truth(raw: RawSample) -> np.ndarray:
    """The sample's stored LiDAR points projected into its image (``synthgen.sensors.lidar.sparse_depth``, the lens
    included): sparse planar depth, 0 where no point lands, as the paper's validation sets hold."""
    if raw.lidar is None or raw.camera is None:
        raise SynthgenError(
            "--gt lidar needs the LiDAR scan of every sample (<key>.lidar.npy): render the dataset with --lidar"
        )
    T = T_CAM_FROM_LIDAR if raw.T_cam_from_lidar is None else raw.T_cam_from_lidar
    return sparse_depth(raw.lidar, raw.camera, T)


@dataclass(frozen=True)
class SampleConfig:
    input_size: int = 518  # the shorter side the network sees, and the training crop
    min_depth: float = 1e-3  # valid ground truth lies in [min_depth, max_depth]
    max_depth: float = 80.0
    radar_source: str = "corners"  # what stands in for radar where a sample has none: RADAR_SOURCES
    radar_model: RadarModel = PRESETS[DEFAULT_PRESET]  # the simulated radar
    radar_frames: int = 1  # stored returns of this many frames of a sequence, accumulated into the current one
    ground_truth: str = "dense"  # evaluation: dense (the rendered depth) or lidar (the stored scan, projected)

    def __post_init__(self) -> None:
        if self.input_size <= 0 or self.input_size % PATCH:
            raise SynthgenError(f"input size must be a positive multiple of {PATCH}, got {self.input_size}")
        if not 0 < self.min_depth < self.max_depth:
            raise SynthgenError(f"need 0 < min depth < max depth, got {self.min_depth} and {self.max_depth}")
        if self.radar_source not in RADAR_SOURCES:
            raise SynthgenError(f"unknown radar source {self.radar_source!r} (choose from {', '.join(RADAR_SOURCES)})")
        if self.radar_frames < 1:
            raise SynthgenError(f"--radar-frames must be at least 1, got {self.radar_frames}")
        if self.ground_truth not in GROUND_TRUTHS:
            raise SynthgenError(f"unknown ground truth {self.ground_truth!r} (choose from {', '.join(GROUND_TRUTHS)})")


def network_size(height: int, width: int, input_size: int) -> tuple[int, int]:
    """Both sides multiples of 14, the shorter about input_size, aspect kept (DA-V2's 'lower_bound' resize)."""
    scale = input_size / min(height, width)

    def fit(side: int) -> int:
        n = round(side * scale / PATCH) * PATCH
        return n if n >= input_size else int(np.ceil(side * scale / PATCH)) * PATCH

    return fit(height), fit(width)


def _valid(depth: np.ndarray, cfg: SampleConfig) -> np.ndarray:
    return np.isfinite(depth) & (depth >= cfg.min_depth) & (depth <= cfg.max_depth)


def _radar(raw: RawSample, cfg: SampleConfig, rng: np.random.Generator) -> torch.Tensor:
    """1 x H x W radar image: the real one, or synthesised from this RGB and its valid depth."""
    radar = raw.radar
    if radar is None:
        radar = synthetic_radar(raw.rgb, np.where(_valid(raw.depth, cfg), raw.depth, 0.0).astype(np.float32), rng)
    return torch.from_numpy(np.ascontiguousarray(radar, np.float32))[None]


def with_radar_returns(raw: RawSample, cfg: SampleConfig, rng: np.random.Generator, where: str) -> RawSample:
    """The sample with its radar image made from returns, for the simulated and stored sources: one frame
    projected and painted at the image's resolution as real radar is. Real radar, and corners (drawn
    later, on the network-size image), leave it as it is."""
    if raw.radar is not None or cfg.radar_source == "corners":
        return raw
    if raw.camera is None:
        raise SynthgenError(
            f"{where}: --radar-source {cfg.radar_source} needs the camera's intrinsics, "
            "which this dataset's samples lack (use --radar-source corners)"
        )
    T = T_CAM_FROM_RADAR if raw.T_cam_from_radar is None else raw.T_cam_from_radar
    if cfg.radar_source == "simulated":
        returns = simulate(
            raw.depth, raw.camera.K, raw.normal, cfg.radar_model, T, rng, distortion=raw.camera.distortion
        )
    elif raw.returns is None:
        raise SynthgenError(
            f"{where}: --radar-source stored needs stored radar returns (radar.npy members), "
            "which this dataset's samples lack (render with --radar, or use --radar-source simulated)"
        )
    else:
        returns = raw.returns
    height, width = raw.depth.shape
    frames = [*raw.earlier_returns, returns]
    image = project_radar(
        frames, raw.camera.K, T, height, width, num_frames=len(frames), distortion=raw.camera.distortion
    )
    return dataclasses.replace(raw, radar=image)


def earlier_frames(source: Source, index: int, cfg: SampleConfig) -> list[int]:
    """The indices of the earlier frames whose stored returns sample ``index`` of ``source`` accumulates
    (``--radar-source stored --radar-frames N``: up to N - 1); none for any other source or N = 1."""
    n = cfg.radar_frames - 1 if cfg.radar_source == "stored" else 0
    if n <= 0:
        return []
    predecessors = getattr(source, "predecessors", None)
    if predecessors is None:
        raise SynthgenError(f"{source.name}: --radar-frames {cfg.radar_frames} needs a synthgen sequence dataset")
    return predecessors(index, n)


def with_earlier_returns(raw: RawSample, source: Source, index: int, cfg: SampleConfig) -> RawSample:
    """The sample with the stored returns of its sequence's earlier frames (``earlier_frames``) moved into
    its own radar frame through the poses and the rig's extrinsics (``synthgen.sensors.radar.accumulate``)."""
    earlier = earlier_frames(source, index, cfg)
    if not earlier or raw.radar is not None or raw.returns is None:
        return raw
    assert raw.T_world_from_cam is not None  # a sequence dataset's samples have their pose
    loaded = [source.radar_frame(i) for i in earlier]  # type: ignore[attr-defined]
    T = T_CAM_FROM_RADAR if raw.T_cam_from_radar is None else raw.T_cam_from_radar
    moved = accumulate(
        [r for r, _ in loaded] + [raw.returns], [p for _, p in loaded] + [raw.T_world_from_cam], T, current=-1
    )
    return dataclasses.replace(raw, earlier_returns=tuple(moved[:-1]))


def _image(rgb: np.ndarray) -> torch.Tensor:
    image = (rgb.astype(np.float32) / 255.0 - IMAGENET_MEAN) / IMAGENET_STD
    return torch.from_numpy(np.ascontiguousarray(image.transpose(2, 0, 1)))


def _target(depth: np.ndarray, cfg: SampleConfig) -> dict[str, torch.Tensor]:
    mask = _valid(depth, cfg)
    return {"depth": torch.from_numpy(np.where(mask, depth, 0.0).astype(np.float32)), "mask": torch.from_numpy(mask)}


def training_item(raw: RawSample, cfg: SampleConfig, rng: np.random.Generator) -> dict[str, torch.Tensor]:
    """Random flip, resize to multiples of 14, random input_size square crop (``augmented``), fresh synthetic radar."""
    raw = augmented(raw, cfg, rng)
    return {"image": _image(raw.rgb), "radar": _radar(raw, cfg, rng), **_target(raw.depth, cfg)}


def evaluation_item(raw: RawSample, cfg: SampleConfig, rng: np.random.Generator) -> dict[str, torch.Tensor]:
    """Network-size image and radar; depth and mask kept at full resolution, where metrics are computed."""
    net = resized(raw, network_size(raw.depth.shape[0], raw.depth.shape[1], cfg.input_size))
    truth = lidar_ground_truth(raw) if cfg.ground_truth == "lidar" else raw.depth  # the inputs stay the same
    return {"image": _image(net.rgb), "radar": _radar(net, cfg, rng), **_target(truth, cfg)}


class SampleDataset(torch.utils.data.Dataset):
    """Several sources as one map-style dataset (the paper's mix of sites), for training or evaluation.

    A training item is read by ``(index, position)``, its place in the training stream (see
    ``StepBatches``): flips, crops and radar are drawn from a generator seeded by (seed, position), so they
    differ every time a sample comes round yet depend neither on the DataLoader's workers nor on the
    ranks, and a resumed run draws them again exactly. Evaluation items are read by index, seeded by it.
    """

    def __init__(self, sources: list[Source], cfg: SampleConfig, train: bool, seed: int = 0) -> None:
        self.sources, self.cfg, self.train, self.seed = sources, cfg, train, seed
        self.offsets = np.cumsum([0] + [len(s) for s in sources]).tolist()
        for source in sources:  # a dataset --radar-frames cannot serve is one line up front
            earlier_frames(source, 0, cfg)

    def __len__(self) -> int:
        return self.offsets[-1]

    def __getitem__(self, key: int | tuple[int, int]) -> dict[str, torch.Tensor]:
        if isinstance(key, tuple):
            index, position = key
        else:
            index, position = key, None
        if self.train and position is None:
            raise TypeError("a training item is read by (index, position), its place in the training stream")
        which = bisect.bisect_right(self.offsets, index) - 1
        source = self.sources[which]
        raw = source.load(index - self.offsets[which])
        raw = with_earlier_returns(raw, source, index - self.offsets[which], self.cfg)
        rng = np.random.default_rng([self.seed, index if position is None else position])
        raw = with_radar_returns(raw, self.cfg, rng, source.name)
        return (training_item if self.train else evaluation_item)(raw, self.cfg, rng)


class StepBatches(torch.utils.data.Sampler):
    """The batches of (index, position) one rank trains on, from ``start_step`` to ``total_steps``.

    The training stream is the concatenation of permutations of the dataset, each seeded by (seed, pass);
    step s takes the global batch of positions s*G .. s*G + G - 1 (G = batch_size x world), and rank r the
    r-th consecutive block of batch_size of them. The ranks' batches thus add up to the batch one process
    of batch size G trains on, and a run resumed at step s reads exactly what the uninterrupted run read.
    """

    def __init__(
        self,
        size: int,
        batch_size: int,
        total_steps: int,
        seed: int = 0,
        start_step: int = 0,
        rank: int = 0,
        world: int = 1,
    ) -> None:
        self.size, self.batch_size, self.total_steps, self.seed = size, batch_size, total_steps, seed
        self.start_step, self.rank, self.world = start_step, rank, world
        self._pass, self._perm = -1, np.zeros(0, np.int64)

    def __len__(self) -> int:
        return self.total_steps - self.start_step

    def index_at(self, position: int) -> int:
        """The dataset index at a stream position (one permutation per pass over the data)."""
        n, offset = divmod(position, self.size)
        if n != self._pass:
            self._pass, self._perm = n, np.random.default_rng([self.seed, n]).permutation(self.size)
        return int(self._perm[offset])

    def __iter__(self):
        global_batch = self.batch_size * self.world
        for step in range(self.start_step, self.total_steps):
            first = step * global_batch + self.rank * self.batch_size
            yield [(self.index_at(p), p) for p in range(first, first + self.batch_size)]
