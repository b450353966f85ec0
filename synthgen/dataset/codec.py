"""Encoding of one sample's members: 8-bit sRGB PNG, single-channel float32 EXR depth, JSON metadata.

Every encoder is deterministic (fixed compression, sorted JSON keys), so that the same sample
always has the same bytes: the dataset's bit-for-bit reproducibility rests on it.
"""

from __future__ import annotations

import json
import os
import tempfile
from typing import Any

import cv2
import numpy as np
import OpenEXR

from synthgen.errors import SynthgenError

DEPTH_CHANNEL = "Z"


def encode_png(rgb: np.ndarray) -> bytes:
    """HxWx3 uint8 RGB -> PNG bytes."""
    if rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"expected HxWx3 uint8 RGB, got {rgb.dtype} {rgb.shape}")
    ok, buf = cv2.imencode(".png", np.ascontiguousarray(rgb[:, :, ::-1]), [cv2.IMWRITE_PNG_COMPRESSION, 3])
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return buf.tobytes()


def decode_png(data: bytes) -> np.ndarray:
    """PNG bytes -> HxWx3 uint8 RGB."""
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    if img is None:
        raise SynthgenError("cannot decode PNG image (corrupted data)")
    return np.ascontiguousarray(img[:, :, ::-1])


def _temp_path(suffix: str) -> str:
    fd, path = tempfile.mkstemp(suffix=suffix)
    os.close(fd)
    return path


def encode_depth_exr(depth: np.ndarray) -> bytes:
    """HxW float32 metres -> EXR bytes with one FLOAT channel ``Z`` (ZIP compression)."""
    if depth.ndim != 2:
        raise ValueError(f"expected HxW depth, got shape {depth.shape}")
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    path = _temp_path(".exr")
    try:
        with OpenEXR.File(header, {DEPTH_CHANNEL: np.ascontiguousarray(depth, dtype=np.float32)}) as f:
            f.write(path)
        with open(path, "rb") as f:
            return f.read()
    finally:
        os.unlink(path)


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


def decode_depth_exr(data: bytes) -> np.ndarray:
    """EXR bytes -> HxW float32 depth from channel ``Z``."""
    path = _temp_path(".exr")
    try:
        with open(path, "wb") as f:
            f.write(data)
        channels = read_exr_channels(path)
    finally:
        os.unlink(path)
    if DEPTH_CHANNEL not in channels:
        raise SynthgenError(f"depth EXR has no channel {DEPTH_CHANNEL!r} (has {sorted(channels)})")
    return channels[DEPTH_CHANNEL].astype(np.float32, copy=False)


def encode_json(obj: Any) -> bytes:
    """Canonical JSON: sorted keys, two-space indent, trailing newline."""
    return (json.dumps(obj, sort_keys=True, indent=2, allow_nan=False) + "\n").encode("utf-8")


def linear_to_srgb8(linear: np.ndarray) -> np.ndarray:
    """Scene-linear float RGB (what Cycles writes to EXR) -> 8-bit sRGB, rounded to nearest."""
    x = np.clip(linear.astype(np.float64), 0.0, 1.0)
    srgb = np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1.0 / 2.4) - 0.055)
    return np.round(srgb * 255.0).astype(np.uint8)
