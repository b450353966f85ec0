"""Encoding of one sample's members: 8-bit sRGB PNG (a photo's PNG: 8 or 16 bits), float32 EXR depth and
normals, .npy arrays, JSON metadata.

Depth is one FLOAT channel named ``Y`` (format 2): the one single-channel layout that OpenCV, imageio,
Blender and image viewers all read as a grey image. Format 1 named it ``Z``, which OpenCV's reader
finds but then reads as zeros (opencv/opencv#22592); both are decoded here.

Optical flow is two FLOAT channels, ``Y`` = du and ``A`` = dv: OpenCV's EXR reader knows channels only by
the names R G B A and Y, and luminance plus alpha is the one layout it returns as a 2-channel image, so
``cv2.imread(path, cv2.IMREAD_UNCHANGED)`` gives H x W x 2 float32 (du, dv) in that order (R and G would
come back as 3 channels, B G R, with a B of zeros in front). Its mask is a single-channel 8-bit PNG.

Every encoder is deterministic (fixed compression, sorted JSON keys), so that the same sample
always has the same bytes: the dataset's bit-for-bit reproducibility rests on it.
"""

from __future__ import annotations

import functools
import io
import json
import os
import tempfile
from typing import Any

import cv2
import numpy as np
import OpenEXR

from synthgen.errors import SynthgenError

DEPTH_CHANNEL = "Y"  # format 2 on
NORMAL_CHANNELS = ("R", "G", "B")  # x, y, z of the OpenCV camera frame
FLOW_CHANNELS = ("Y", "A")  # du, dv: what OpenCV reads as a 2-channel image, in this order
FORMAT_1_DEPTH_CHANNEL = "Z"


def encode_png(rgb: np.ndarray) -> bytes:
    """HxWx3 uint8 (or uint16: a 16-bit photo) RGB -> PNG bytes of that bit depth."""
    if rgb.dtype not in (np.uint8, np.uint16) or rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"expected HxWx3 uint8 or uint16 RGB, got {rgb.dtype} {rgb.shape}")
    ok, buf = cv2.imencode(".png", np.ascontiguousarray(rgb[:, :, ::-1]), [cv2.IMWRITE_PNG_COMPRESSION, 3])
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return buf.tobytes()


def encode_mask_png(mask: np.ndarray) -> bytes:
    """HxW uint8 (a flow mask's codes, any label image) -> single-channel 8-bit greyscale PNG bytes."""
    if mask.dtype != np.uint8 or mask.ndim != 2:
        raise ValueError(f"expected HxW uint8, got {mask.dtype} {mask.shape}")
    ok, buf = cv2.imencode(".png", np.ascontiguousarray(mask), [cv2.IMWRITE_PNG_COMPRESSION, 3])
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return buf.tobytes()


def decode_mask_png(data: bytes) -> np.ndarray:
    """Single-channel 8-bit PNG bytes -> HxW uint8, as stored."""
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise SynthgenError("cannot decode image (corrupted data)")
    if img.dtype != np.uint8 or img.ndim != 2:
        raise SynthgenError(f"expected a single-channel 8-bit PNG, got {img.dtype} {img.shape}")
    return img


def encode_label_png(codes: np.ndarray) -> bytes:
    """HxW uint8 or uint16 codes (classes, instances) -> single-channel PNG bytes of that bit depth (Pillow's
    encoder at zlib level 1: half OpenCV's time on label images, whose few codes compress well at any level)."""
    import io

    from PIL import Image

    if codes.dtype not in (np.uint8, np.uint16) or codes.ndim != 2:
        raise ValueError(f"expected HxW uint8 or uint16, got {codes.dtype} {codes.shape}")
    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(codes)).save(buf, format="PNG", compress_level=1)
    return buf.getvalue()


def decode_label_png(data: bytes) -> np.ndarray:
    """Single-channel 8- or 16-bit PNG bytes -> HxW uint8 or uint16 codes, as stored."""
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise SynthgenError("cannot decode image (corrupted data)")
    if img.dtype not in (np.uint8, np.uint16) or img.ndim != 2:
        raise SynthgenError(f"expected a single-channel 8- or 16-bit PNG, got {img.dtype} {img.shape}")
    return img


def decode_png(data: bytes) -> np.ndarray:
    """PNG (or JPEG: real photos) bytes -> HxWx3 uint8 RGB, the pixels as stored: an EXIF orientation
    is not applied, as OpenSfM and COLMAP read photos (their cameras' width and height are the stored ones).
    A 16-bit PNG gives its high bytes (libpng's strip to 8 bits, as ``eight_bit``)."""
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR | cv2.IMREAD_IGNORE_ORIENTATION)
    if img is None:
        raise SynthgenError("cannot decode image (corrupted data)")
    return np.ascontiguousarray(img[:, :, ::-1])


def decode_photo(data: bytes) -> np.ndarray:
    """A photo's bytes (PNG, JPEG, TIFF) -> HxWx3 RGB at its own bit depth: uint8, or uint16 for a 16-bit
    PNG or TIFF; pixels as stored (no EXIF orientation applied), grey or alpha made RGB as by ``decode_png``."""
    flags = cv2.IMREAD_COLOR | cv2.IMREAD_ANYDEPTH | cv2.IMREAD_IGNORE_ORIENTATION
    img = cv2.imdecode(np.frombuffer(data, np.uint8), flags)
    if img is None:
        raise SynthgenError("cannot decode image (corrupted data, or not a PNG, JPEG or TIFF)")
    if img.dtype not in (np.uint8, np.uint16):
        raise SynthgenError(f"the image is {img.dtype}; photos must be 8- or 16-bit integers")
    return np.ascontiguousarray(img[:, :, ::-1])


def eight_bit(rgb: np.ndarray) -> np.ndarray:
    """A photo as 8 bits: uint8 as it is, uint16 its high bytes (v >> 8, as libpng strips 16 bits and OpenCV
    reads a 16-bit PNG as 8 bits; an 8-bit value scaled to 16 bits, v * 257, gives v back)."""
    if rgb.dtype == np.uint8:
        return rgb
    if rgb.dtype != np.uint16:
        raise ValueError(f"expected a uint8 or uint16 image, got {rgb.dtype}")
    return (rgb >> 8).astype(np.uint8)


def _temp_path(suffix: str) -> str:
    fd, path = tempfile.mkstemp(suffix=suffix)
    os.close(fd)
    return path


def encode_exr(channels: dict[str, np.ndarray]) -> bytes:
    """HxW float32 channels -> EXR bytes (ZIP compression, scanlines: fixed bytes for fixed pixels).

    Written to memory where OpenEXR's bindings write to a stream (3.5 do): the bytes a file would hold,
    without a temporary file to write and read back; through one where they do not."""
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    pixels = {name: np.ascontiguousarray(ch, dtype=np.float32) for name, ch in channels.items()}
    with OpenEXR.File(header, pixels) as f:
        out = io.BytesIO()
        try:
            f.write(out)
            return out.getvalue()
        except TypeError:  # no stream overload: a file name only
            pass
        path = _temp_path(".exr")
        try:
            f.write(path)
            with open(path, "rb") as data:
                return data.read()
        finally:
            os.unlink(path)


def encode_depth_exr(depth: np.ndarray) -> bytes:
    """HxW float32 metres -> EXR bytes with one FLOAT channel ``Y`` (ZIP compression)."""
    if depth.ndim != 2:
        raise ValueError(f"expected HxW depth, got shape {depth.shape}")
    return encode_exr({DEPTH_CHANNEL: depth})


def read_exr_channels(path: str) -> dict[str, np.ndarray]:
    """All channels of an EXR file (single- or multi-part) as HxW arrays, by full channel name."""
    try:
        with OpenEXR.File(path, separate_channels=True) as f:
            out: dict[str, np.ndarray] = {}
            for part in f.parts:
                for name, ch in part.channels.items():
                    out[name] = np.array(ch.pixels)
            return out
    except (OSError, RuntimeError, ValueError) as exc:
        raise SynthgenError(f"cannot read EXR file {path}: {exc}") from None


def decode_exr(data: bytes) -> dict[str, np.ndarray]:
    """EXR bytes -> its channels by name."""
    path = _temp_path(".exr")
    try:
        with open(path, "wb") as f:
            f.write(data)
        return read_exr_channels(path)
    finally:
        os.unlink(path)


def decode_depth_exr(data: bytes) -> np.ndarray:
    """EXR bytes -> HxW float32 depth from channel ``Y`` (format 2) or ``Z`` (format 1)."""
    channels = decode_exr(data)
    for name in (DEPTH_CHANNEL, FORMAT_1_DEPTH_CHANNEL):
        if name in channels:
            return channels[name].astype(np.float32, copy=False)
    raise SynthgenError(
        f"depth EXR has neither channel {DEPTH_CHANNEL!r} nor {FORMAT_1_DEPTH_CHANNEL!r} (has {sorted(channels)})"
    )


def encode_normal_exr(normals: np.ndarray) -> bytes:
    """HxWx3 float32 unit normals -> EXR bytes, x y z as channels R G B (what every reader shows as colour)."""
    if normals.ndim != 3 or normals.shape[2] != 3:
        raise ValueError(f"expected HxWx3 normals, got shape {normals.shape}")
    return encode_exr({name: normals[:, :, i] for i, name in enumerate(NORMAL_CHANNELS)})


def decode_normal_exr(data: bytes) -> np.ndarray:
    """EXR bytes -> HxWx3 float32 normals from channels R G B."""
    channels = decode_exr(data)
    if not all(name in channels for name in NORMAL_CHANNELS):
        raise SynthgenError(f"normal EXR lacks channels {' '.join(NORMAL_CHANNELS)} (has {sorted(channels)})")
    return np.stack([channels[name] for name in NORMAL_CHANNELS], axis=-1).astype(np.float32, copy=False)


def encode_flow_exr(flow: np.ndarray) -> bytes:
    """HxWx2 float32 flow (du, dv) -> EXR bytes, FLOAT channels ``Y`` = du and ``A`` = dv (ZIP compression):
    ``cv2.imread(path, cv2.IMREAD_UNCHANGED)`` reads it back as HxWx2 (du, dv)."""
    if flow.ndim != 3 or flow.shape[2] != 2:
        raise ValueError(f"expected HxWx2 flow, got shape {flow.shape}")
    return encode_exr({name: flow[:, :, i] for i, name in enumerate(FLOW_CHANNELS)})


def decode_flow_exr(data: bytes) -> np.ndarray:
    """EXR bytes -> HxWx2 float32 flow (du, dv) from channels ``Y`` and ``A``."""
    channels = decode_exr(data)
    if not all(name in channels for name in FLOW_CHANNELS):
        raise SynthgenError(f"flow EXR lacks channels {' '.join(FLOW_CHANNELS)} (has {sorted(channels)})")
    return np.stack([channels[name] for name in FLOW_CHANNELS], axis=-1).astype(np.float32, copy=False)


def encode_npy(array: np.ndarray, dtype: type = np.float32) -> bytes:
    """An array as NumPy's own .npy bytes (float32 unless asked, C order): readable with ``np.load`` anywhere."""
    buf = io.BytesIO()
    np.save(buf, np.ascontiguousarray(array, dtype=dtype), allow_pickle=False)
    return buf.getvalue()


def decode_npy(data: bytes) -> np.ndarray:
    try:
        return np.load(io.BytesIO(data), allow_pickle=False)
    except ValueError as exc:
        raise SynthgenError(f"cannot decode .npy array: {exc}") from None


def encode_json(obj: Any) -> bytes:
    """Canonical JSON: sorted keys, two-space indent, trailing newline."""
    return (json.dumps(obj, sort_keys=True, indent=2, allow_nan=False) + "\n").encode("utf-8")


def srgb8_of(linear: np.ndarray) -> np.ndarray:
    """The sRGB transfer function, rounded to 8 bits, computed in float64: the definition.

    ``linear_to_srgb8`` gives exactly these values through a table built from this function.
    """
    x = np.clip(np.asarray(linear, dtype=np.float64), 0.0, 1.0)
    srgb = np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1.0 / 2.4) - 0.055)
    return np.round(srgb * 255.0).astype(np.uint8)


_BUCKET_SHIFT = 12  # float32 bit patterns in buckets of 2^12 neighbours: no bucket in [0, 1) holds two steps
_ONE, _INF = 0x3F800000, 0x7F800000  # float32 1.0 and +inf; below 1.0 bit order is value order


@functools.lru_cache(maxsize=1)
def _srgb8_table() -> tuple[np.ndarray, np.ndarray]:
    """For every bucket of float32 bit patterns: its value, and the first pattern where the value is
    one more (uint32 max where it never is). Exact because the function is monotone in x."""
    buckets = 1 << (32 - _BUCKET_SHIFT)
    starts = np.arange(buckets, dtype=np.uint64) << _BUCKET_SHIFT
    base = np.zeros(buckets, np.uint8)  # negatives and NaN: 0, as the definition's cast gives
    step = np.full(buckets, np.iinfo(np.uint32).max, np.uint32)
    unit = np.arange(_ONE >> _BUCKET_SHIFT)  # the buckets of [0, 1)
    lo, last = starts[unit], starts[unit] + (1 << _BUCKET_SHIFT) - 1
    base[unit] = srgb8_of(lo.astype(np.uint32).view(np.float32))
    top = srgb8_of(last.astype(np.uint32).view(np.float32))
    assert int((top.astype(int) - base[unit]).max()) <= 1
    hi = last + 1
    for _ in range(_BUCKET_SHIFT + 1):  # bisect for the step in (lo, hi]
        mid = (lo + hi) // 2
        stepped = srgb8_of(mid.astype(np.uint32).view(np.float32)) > base[unit]
        hi, lo = np.where(stepped, mid, hi), np.where(stepped, lo, mid)
    step[unit] = np.where(top > base[unit], hi, step[unit])
    base[_ONE >> _BUCKET_SHIFT : (_INF >> _BUCKET_SHIFT) + 1] = 255  # 1.0 up to +inf
    step[_INF >> _BUCKET_SHIFT] = _INF + 1  # the bucket of +inf holds NaNs too: 255 + 1 wraps to 0
    return base, step


def linear_to_srgb8(linear: np.ndarray) -> np.ndarray:
    """Scene-linear float32 RGB (what Cycles writes to EXR) -> 8-bit sRGB, rounded to nearest.

    A table lookup on the float32 bits, equal to ``srgb8_of`` for every float32 (the tests check
    the neighbourhood of every step) and several times faster. Negative values and NaN give 0,
    values from 1.0 up (and infinity) give 255.
    """
    base, step = _srgb8_table()
    bits = np.ascontiguousarray(linear, dtype=np.float32).view(np.uint32)
    bucket = bits >> _BUCKET_SHIFT
    return base[bucket] + (bits >= step[bucket]).view(np.uint8)
