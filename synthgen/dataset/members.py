"""The channels a sample may hold, each declared once: its file, codec, check, where it comes from, what the
manifest and the docs say of it, and how the trainer's augmentations move it.

One ``Channel`` (also named ``Member``) per file of a sample. The writer packs, the readers (synthgen's own,
webdataset's decoder, the torch datasets), ``verify``, ``export``, the encoders of a frame
(``synthgen.sensors.rig``, ``synthgen.poses.sequence``), the manifest's notes (``channel_notes``), the trainer's flip,
resize and crop (``synthgen.train.data``) and the docs' table of channels (``channel_table``, checked by
tests/test_channels.py) all work from this table, so a new channel is known everywhere by adding one row.
Members are packed in this order; the JSON comes last, so a staged sample counts only once whole.
"""

from __future__ import annotations

import dataclasses
import functools
import json
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from synthgen.camera.rig import RIG_CAMERAS
from synthgen.dataset.codec import (
    decode_depth_exr,
    decode_flow_exr,
    decode_label_png,
    decode_mask_png,
    decode_normal_exr,
    decode_npy,
    decode_photo,
    decode_png,
    encode_depth_exr,
    encode_flow_exr,
    encode_json,
    encode_label_png,
    encode_mask_png,
    encode_normal_exr,
    encode_npy,
    encode_png,
)
from synthgen.errors import SynthgenError

Check = Callable[[Any, int, int], "str | None"]  # (decoded value, height, width) -> a problem, or None


def _layout(value: np.ndarray, height: int, width: int, channels: int, dtype: type) -> str | None:
    """A problem with an image's size or pixel type, in the words a user thinks in."""
    if value.shape[:2] != (height, width):
        return f"is {value.shape[1] if value.ndim > 1 else '?'}x{value.shape[0]}, manifest says {width}x{height}"
    if value.shape[2:] != ((channels,) if channels > 1 else ()) or value.dtype != dtype:
        return f"is {value.dtype} with shape {value.shape}, expected {channels} channel(s) of {np.dtype(dtype)}"
    return None


def _image(value: np.ndarray, height: int, width: int) -> str | None:
    return _layout(value, height, width, 3, np.uint8)


def _photo(value: np.ndarray, height: int, width: int) -> str | None:
    """A photo is 8-bit RGB, or 16-bit (a 16-bit PNG's or TIFF's pixels, kept)."""
    return _layout(value, height, width, 3, np.uint16 if value.dtype == np.uint16 else np.uint8)


def _depth(value: np.ndarray, height: int, width: int) -> str | None:
    return _layout(value, height, width, 1, np.float32)


def _normal(value: np.ndarray, height: int, width: int) -> str | None:
    problem = _layout(value, height, width, 3, np.float32)
    if problem:
        return problem
    norm = np.linalg.norm(value, axis=-1)
    surface = norm > 0  # no surface seen: (0, 0, 0)
    if not np.isfinite(value).all() or np.abs(norm[surface] - 1.0).max(initial=0.0) > 1e-3:
        return "holds normals that are not unit vectors"
    return None


def _radar(value: np.ndarray, height: int, width: int) -> str | None:
    if value.ndim != 2 or value.shape[1] != 5 or value.dtype != np.float32:
        return f"is {value.dtype} {'x'.join(map(str, value.shape))}, expected N x 5 float32 (x y z snr_db noise_db)"
    if not np.isfinite(value).all():
        return "holds non-finite returns"
    return None


def _lidar(value: np.ndarray, height: int, width: int) -> str | None:
    if value.ndim != 2 or value.shape[1] != 7 or value.dtype != np.float32:
        shape = "x".join(map(str, value.shape))
        return f"is {value.dtype} {shape}, expected N x 7 float32 (x y z range intensity ring t)"
    if not np.isfinite(value).all():
        return "holds non-finite points"
    if (value[:, 3] <= 0).any() or (value[:, 6] < 0).any():
        return "holds points of range <= 0 or negative time"
    return None


def _flow(value: np.ndarray, height: int, width: int) -> str | None:
    problem = _layout(value, height, width, 2, np.float32)
    if problem:
        return problem
    return None if np.isfinite(value).all() else "holds non-finite flow"


FLOW_MASK_CODES = 4  # 0 valid, 1 leaves the next image, 2 occluded in the next frame, 3 no surface


def _flow_mask(value: np.ndarray, height: int, width: int) -> str | None:
    problem = _layout(value, height, width, 1, np.uint8)
    if problem:
        return problem
    return None if int(value.max(initial=0)) < FLOW_MASK_CODES else f"holds codes above {FLOW_MASK_CODES - 1}"


def _imu(value: np.ndarray, height: int, width: int) -> str | None:
    if value.ndim != 2 or value.shape[1] != 7 or value.dtype != np.float64:
        return f"is {value.dtype} {'x'.join(map(str, value.shape))}, expected M x 7 float64 (t ax ay az wx wy wz)"
    if not np.isfinite(value).all():
        return "holds non-finite samples"
    if len(value) > 1 and not (np.diff(value[:, 0]) > 0).all():
        return "holds times that do not increase"
    return None


def _codes(value: np.ndarray, height: int, width: int) -> str | None:
    """A label or instance image: one channel of uint8 or uint16 codes."""
    return _layout(value, height, width, 1, np.uint16 if value.dtype == np.uint16 else np.uint8)


def class_table(manifest: Mapping[str, Any], key: str) -> dict[str, str]:
    """The class table (code -> name) the manifest's entry ``key`` holds for a segmentation channel's codes."""
    return dict(manifest.get(key, {}).get("classes", {}))


def _in_class_table(value: np.ndarray, manifest: Mapping[str, Any], key: str = "labels") -> str | None:
    """Every code is 0 (unlabelled) or a class of the manifest's table (under ``key``)."""
    known = {0, *(int(k) for k in class_table(manifest, key))}
    unknown = sorted(set(np.unique(value).tolist()) - known)
    return f"holds classes {unknown[:5]} the manifest's class table lacks" if unknown else None


def _meta(value: Any, height: int, width: int) -> str | None:
    return None if isinstance(value, dict) else "is not a JSON object"


_INTERPOLATION_NAMES = {cv2.INTER_NEAREST: "nearest", cv2.INTER_LINEAR: "bilinear", cv2.INTER_CUBIC: "bicubic"}


@dataclass(frozen=True)
class Mirror:
    """A horizontal flip of an image channel: its columns mirrored, and the components that point along the
    image's x negated (flow's du, a normal's x: mirroring the image mirrors the camera's x axis)."""

    negate: tuple[int, ...] = ()  # the channel indices (last axis) that change sign

    def __call__(self, value: np.ndarray) -> np.ndarray:
        out = value[:, ::-1]
        if self.negate:
            out = out.copy()
            for i in self.negate:
                out[..., i] = -out[..., i]
        return out

    def describe(self) -> str:
        return "mirror" + (f", negate channel {', '.join(map(str, self.negate))}" if self.negate else "")


@dataclass(frozen=True)
class Resize:
    """A resize of an image channel to (height, width) with an OpenCV interpolation. With ``scales``, the
    values are displacements in pixels (du, dv), scaled by the size ratio of their own axis."""

    interpolation: int  # cv2.INTER_*
    scales: bool = False

    def __call__(self, value: np.ndarray, size: tuple[int, int]) -> np.ndarray:
        height, width = size
        out = cv2.resize(np.ascontiguousarray(value), (width, height), interpolation=self.interpolation)
        if self.scales:
            out = out * np.array([width / value.shape[1], height / value.shape[0]], dtype=out.dtype)
        return out

    def describe(self) -> str:
        return _INTERPOLATION_NAMES[self.interpolation] + (", values x the size ratio" if self.scales else "")


MIRROR = Mirror()
NEAREST = Resize(cv2.INTER_NEAREST)  # never invents a depth between two surfaces, or a code between two codes
BICUBIC = Resize(cv2.INTER_CUBIC)

# What the manifest says about normal.exr, in datasets that have it (under "normal").
NORMAL_CONVENTION = {
    "frame": "OpenCV camera of the sample's T_world_from_cam: x right, y down, z forward",
    "channels": {"R": "x", "G": "y", "B": "z"},
    "facing": "the camera: n . ray < 0 for the ray through the pixel centre",
    "no_surface": [0.0, 0.0, 0.0],
}


BINARY: Mapping[str, Any] = {"dtype": "binary"}
IMAGE: Mapping[str, Any] = {"dtype": "image"}


@dataclass(frozen=True)
class Channel:
    """One file of a sample: ``<key>.<suffix>`` in the shard, ``Sample.<name>`` once decoded.

    The fields after ``about`` have defaults, so a row may leave out what does not apply to it: a member
    that is not an image has no ``flip_horizontal`` or ``resize`` (the trainer drops it from augmented
    samples), one the manifest says nothing of has no ``note``.
    """

    name: str
    suffix: str
    decode: Callable[[bytes], Any]
    check: Check
    required: bool
    about: str  # what it holds, in a line: the docs' table and the dataset card say it
    encode: Callable[[Any], bytes] | None = None  # the decoded value -> the member's bytes (None: no encoder)
    source: str = ""  # where it comes from: "render:PASS" (the Blender worker), "host:WHAT from INPUTS", "file:..."
    asked_by: str = ""  # what a job says to get it
    output: str | None = None  # the --outputs name that asks for it (the manifest's note then comes with it)
    note: Mapping[str, Any] | None = None  # what the manifest says of it, under note_key (merged across channels)
    note_key: str | None = None
    flip_horizontal: Callable[[np.ndarray], np.ndarray] | None = None  # None: not an image
    resize: Callable[[np.ndarray, tuple[int, int]], np.ndarray] | None = None  # (value, (height, width))
    # How it shows on the Hugging Face Hub (``datasets.Features`` in their YAML form, the dataset card's):
    # PNG and JPEG as images, the EXRs as bytes (``synthgen.dataset.hf.decode`` decodes them), .npy as the
    # nested lists ``datasets`` makes.
    feature: Mapping[str, Any] = field(default_factory=lambda: BINARY)
    # A table (.npy of N rows): its row width and dtype, which a reader of the Hub's nested lists restores.
    table: tuple[int, type[np.generic]] | None = None
    # A check against the dataset's manifest (labels against its class table): (decoded value, manifest) -> a problem
    against_manifest: Callable[[Any, Mapping[str, Any]], str | None] | None = None
    # What the value is, for the readers that show, convert or export it by kind rather than by name: "codes" (a
    # mask's), "segmentation" (classes of the class table in the manifest's entry ``classes_key``), "instances";
    # "" for the rest, which the readers know by name.
    kind: str = ""
    classes_key: str | None = None
    # A rig camera's row (``camN.rgb.png``): the camera it is of (its size is the JSON's ``cameras`` entry's);
    # None: the sample's own camera (cam0).
    camera: str | None = None

    @property
    def image(self) -> bool:
        """An H x W (x C) image, which a flip, a resize and a crop move."""
        return self.flip_horizontal is not None


Member = Channel  # the name the table had first

MEMBERS: tuple[Channel, ...] = (
    Channel(
        "rgb",
        "rgb.png",
        decode_png,
        _image,
        True,
        "the render, 8-bit sRGB",
        encode=encode_png,
        source="render:Combined (Cycles, linear -> 8-bit sRGB on the host)",
        asked_by="always",
        output="rgb",
        flip_horizontal=MIRROR,
        resize=BICUBIC,
        feature=IMAGE,
    ),
    Channel(
        "depth",
        "depth.exr",
        decode_depth_exr,
        _depth,
        True,
        "planar depth in metres, one float32 channel Y (0: no surface, in twin datasets)",
        encode=encode_depth_exr,
        source="render:Z (planar depth)",
        asked_by="always",
        output="depth",
        flip_horizontal=MIRROR,
        resize=NEAREST,
        feature=BINARY,
    ),
    Channel(
        "normal",
        "normal.exr",
        decode_normal_exr,
        _normal,
        False,
        "unit surface normals in the OpenCV camera frame, facing the camera, float32 channels R G B = x y z",
        encode=encode_normal_exr,
        source="render:AOV of the True Normal, turned into the camera frame on the host",
        asked_by="--outputs rgb,depth,normal",
        output="normal",
        note=NORMAL_CONVENTION,
        note_key="normal",
        flip_horizontal=Mirror(negate=(0,)),
        resize=NEAREST,
        feature=BINARY,
    ),
    Channel(
        "radar",
        "radar.npy",
        decode_npy,
        _radar,
        False,
        "simulated radar returns, float32 N x 5: x y z (m, radar frame) snr_db noise_db",
        encode=encode_npy,
        source="host:radar.simulate from depth + normal + the rig's extrinsics",
        asked_by="--radar MODEL",
        feature={"list": {"list": "float32"}},
        table=(5, np.float32),
    ),
    Channel(
        "lidar",
        "lidar.npy",
        decode_npy,
        _lidar,
        False,
        "a simulated LiDAR scan, float32 N x 7: x y z (m, LiDAR frame at the point's time) range intensity ring t",
        encode=encode_npy,
        source="host:lidar.scan of the mesh from the pose (swept in sequences) + the LiDAR's extrinsics",
        asked_by="--lidar MODEL",
        feature={"list": {"list": "float32"}},
        table=(7, np.float32),
    ),
    Channel(
        "flow",
        "flow.exr",
        decode_flow_exr,
        _flow,
        False,
        "a sequence's forward optical flow to its next frame, float32 channels Y = du, A = dv (pixels)",
        encode=encode_flow_exr,
        source="host:flow.forward_flow from depth + the next frame's depth + both poses",
        asked_by="--trajectory ... --outputs rgb,depth,flow",
        output="flow",
        note={
            "flow.exr": "forward flow to the next frame of the sequence: float32 channels Y = du, A = dv (pixels of "
            "the distorted image; position in the next frame minus position in this one; u right, v down)",
            "last_frame": "the last frame of a sequence has no flow",
        },
        note_key="flow",
        flip_horizontal=Mirror(negate=(0,)),
        resize=Resize(cv2.INTER_NEAREST, scales=True),
        feature=BINARY,
    ),
    Channel(
        "flow_mask",
        "flow_mask.png",
        decode_mask_png,
        _flow_mask,
        False,
        "why a pixel's flow is not usable, uint8: 0 valid, 1 leaves the next image, 2 occluded, 3 no surface",
        encode=encode_mask_png,
        source="host:flow.forward_flow (with flow)",
        asked_by="--trajectory ... --outputs rgb,depth,flow",
        output="flow",
        note={
            "flow_mask.png": {
                "0": "valid",
                "1": "leaves the next image",
                "2": "occluded in the next frame",
                "3": "no surface",
            }
        },
        note_key="flow",
        flip_horizontal=MIRROR,
        resize=NEAREST,
        feature=IMAGE,
        kind="codes",
    ),
    Channel(
        "imu",
        "imu.npy",
        decode_npy,
        _imu,
        False,
        "a sequence frame's IMU samples since the previous frame, float64 M x 7: t ax ay az wx wy wz (IMU frame)",
        encode=functools.partial(encode_npy, dtype=np.float64),
        source="host:imu.imu_samples from the trajectory's analytic derivatives",
        asked_by="--trajectory ... --imu HZ",
        feature={"list": {"list": "float64"}},
        table=(7, np.float64),
    ),
    Channel(
        "labels",
        "labels.png",
        decode_label_png,
        _codes,
        False,
        "semantic labels, one channel of uint8 class codes (uint16 where a class exceeds 255), 0 = unlabelled; the "
        "manifest's labels.classes names them (ASPRS LAS codes)",
        encode=encode_label_png,
        source="render:AOV of each pixel's polygon (the depth's first hit) -> the face's class from --labels sources",
        asked_by="--labels FILE",
        flip_horizontal=MIRROR,
        resize=NEAREST,
        feature=IMAGE,
        against_manifest=_in_class_table,
        kind="segmentation",
        classes_key="labels",
    ),
    Channel(
        "instances",
        "instances.png",
        decode_label_png,
        _codes,
        False,
        "instance ids, one channel of uint16 (0 = none): a footprint's number in its file",
        encode=encode_label_png,
        source="render:AOV of each pixel's polygon -> the face's instance from --labels footprints",
        asked_by="--labels FOOTPRINTS",
        flip_horizontal=MIRROR,
        resize=NEAREST,
        feature=IMAGE,
        kind="instances",
    ),
    Channel(
        "photo",
        "photo.jpg",
        decode_png,
        _image,
        False,
        "the real photo of a twin dataset's shot",
        source="file:the flight's JPEG photo (kept as it is, or re-encoded when resized or rotated)",
        asked_by="--poses ... --images DIR",
        flip_horizontal=MIRROR,
        resize=BICUBIC,
        feature=IMAGE,
    ),
    Channel(
        "photo",
        "photo.png",
        decode_photo,
        _photo,
        False,
        "the real photo of a twin dataset's shot, lossless: 8 or 16 bits, as the PNG or TIFF was",
        encode=encode_png,
        source="file:the flight's PNG or TIFF photo",
        asked_by="--poses ... --images DIR",
        flip_horizontal=MIRROR,
        resize=BICUBIC,
        feature=IMAGE,
    ),
    Channel(
        "meta",
        "json",
        json.loads,
        _meta,
        True,
        "the sample's metadata",
        encode=encode_json,
        source="host:the pose source's record of the sample",
        asked_by="always",
        feature={"dtype": "json"},
    ),
)
# A rig's other cameras (``--rig``): cam1 .. cam15, each with the camera's own rgb, depth, normal and labels, as
# ``camN.<suffix>`` (cam0 is the sample's camera, whose members keep their names).
RIG_CHANNELS = ("rgb", "depth", "normal", "labels", "instances")


ASKED_WITH = {"normal": " --outputs rgb,depth,normal", "labels": " --labels FILE", "instances": " --labels FOOTPRINTS"}


def _rig_row(n: int, base: Channel) -> Channel:
    return dataclasses.replace(
        base,
        name=f"cam{n}.{base.name}",
        suffix=f"cam{n}.{base.suffix}",
        required=False,
        about=f"the rig's camera cam{n}: {base.about}",
        asked_by="--rig FILE" + ASKED_WITH.get(base.name, ""),
        output=None,
        note=None,
        note_key=None,
        camera=f"cam{n}",
    )


RIG_ROWS: tuple[Channel, ...] = tuple(
    _rig_row(n, m) for n in range(1, RIG_CAMERAS) for m in MEMBERS if m.name in RIG_CHANNELS
)
# A rig's stereo pair (``--stereo A B``): its rectified images and their disparity (``synthgen.sensors.stereo``).
_STEREO_LEFT = Channel(
    "stereo.left",
    "stereo.left.png",
    decode_png,
    _image,
    False,
    "the stereo pair's rectified left image, 8-bit sRGB (a pinhole render of the rectified camera)",
    encode=encode_png,
    source="render:Combined through the rectified left camera (cv2.stereoRectify's R1, P1)",
    asked_by="--rig FILE --stereo A B",
    flip_horizontal=MIRROR,
    resize=BICUBIC,
    feature=IMAGE,
    camera="stereo",
)
STEREO_ROWS: tuple[Channel, ...] = (
    _STEREO_LEFT,
    dataclasses.replace(  # the right image: the left's row but for its name, file and source
        _STEREO_LEFT,
        name="stereo.right",
        suffix="stereo.right.png",
        about="the stereo pair's rectified right image, 8-bit sRGB",
        source="render:Combined through the rectified right camera (cv2.stereoRectify's R2, P2)",
    ),
    Channel(
        "stereo.disparity",
        "stereo.disparity.exr",
        decode_depth_exr,
        _depth,
        False,
        "the rectified pair's disparity in pixels, one float32 channel Y: fx B / depth (u_left - u_right)",
        encode=encode_depth_exr,
        source="host:fx B / the rectified left camera's planar depth",
        asked_by="--rig FILE --stereo A B",
        feature=BINARY,
        camera="stereo",
    ),
)
# The channels of sensors declared outside the package (``register``), in the order they were added, and
# the key of the sensor that writes each (its record's key in the manifest), by suffix.
ADDED: list[Channel] = []
ADDED_BY: dict[str, str] = {}
# Lookups over MEMBERS and ADDED, the JSON last (a staged sample counts only once whole); ``register``
# updates them in place, so every module that imported them sees an added channel.
BY_SUFFIX: dict[str, Channel] = {}
SUFFIXES: list[str] = []
REQUIRED = tuple(m.suffix for m in MEMBERS if m.required)
DECODERS: dict[str, Callable[[bytes], Any]] = {}
CHANNELS: dict[str, Channel] = {}  # by name: the first row of a name (photo has two files, one per format)


def classes_of(manifest: Mapping[str, Any]) -> dict[str, str]:
    """The class table (code -> name) of a dataset's segmentation channel (its row's ``classes_key``), empty
    without one."""
    keys = [c.classes_key for c in rows() if c.kind == "segmentation" and c.classes_key]
    return class_table(manifest, keys[0]) if keys else {}


def rows() -> tuple[Channel, ...]:
    """Every channel a sample may hold, in packing order: the table's, then the added ones, the JSON last."""
    return (*MEMBERS[:-1], *RIG_ROWS, *STEREO_ROWS, *ADDED, MEMBERS[-1])


def _index() -> None:
    every = rows()
    BY_SUFFIX.clear()
    BY_SUFFIX.update((m.suffix, m) for m in every)
    SUFFIXES[:] = list(BY_SUFFIX)
    DECODERS.clear()
    DECODERS.update((m.suffix, m.decode) for m in every)
    CHANNELS.clear()
    for m in every:
        CHANNELS.setdefault(m.name, m)


_index()


def register(channel: Channel, sensor: str) -> None:
    """Add the channel of a sensor declared outside the package (``synthgen.sensors.plugins``): written by
    the rig, packed before the JSON, read into ``Sample.extra`` and checked by ``verify`` like a row of the
    table; ``sensor`` is the key of the sensor that writes it. Adding the same row again does nothing; another
    row of a suffix or a name taken is an error."""
    if BY_SUFFIX.get(channel.suffix) == channel:
        return
    if channel.suffix in BY_SUFFIX or channel.name in CHANNELS or channel.required:
        why = "is required" if channel.required else "is taken"
        raise SynthgenError(f"channel {channel.name!r} ({channel.suffix}) cannot be added: its name or suffix {why}")
    ADDED.append(channel)
    ADDED_BY[channel.suffix] = sensor
    _index()


def drop_added() -> None:
    """Forget every added channel: the table as the package declares it (for tests that add their own)."""
    ADDED.clear()
    ADDED_BY.clear()
    _index()


def encoded(values: Mapping[str, Any]) -> dict[str, bytes]:
    """{suffix: value} -> {suffix: bytes}, each by its channel's encoder."""
    out = {}
    for suffix, value in values.items():
        encode = BY_SUFFIX[suffix].encode
        if encode is None:
            raise ValueError(f"the {suffix} member has no encoder; write its source's bytes as they are")
        out[suffix] = encode(value)
    return out


def channel_notes(outputs: Iterable[str]) -> dict[str, dict[str, Any]]:
    """What the manifest says of the channels a job's ``--outputs`` ask for, by their ``note_key``."""
    notes: dict[str, dict[str, Any]] = {}
    asked = set(outputs)
    for m in MEMBERS:
        if m.note is not None and m.note_key is not None and m.output in asked:
            notes.setdefault(m.note_key, {}).update(m.note)
    return notes


def channel_table() -> str:
    """The docs' table of channels (docs/dataset.md, checked by tests/test_channels.py), a row per member."""

    def hook(f: Any) -> str:
        return "-" if f is None else f.describe() if hasattr(f, "describe") else getattr(f, "__name__", "custom")

    rows = [
        "| member | name | holds | from | asked for by | flip | resize |",
        "|---|---|---|---|---|---|---|",
    ]
    for m in MEMBERS:
        rows.append(
            f"| `{m.suffix}` | `{m.name}` | {m.about} | `{m.source}` | {m.asked_by} | "
            f"{hook(m.flip_horizontal)} | {hook(m.resize)} |"
        )
    return "\n".join(rows) + "\n"
