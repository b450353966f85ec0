"""Hugging Face ``datasets``: the features of a synthgen dataset's shards, and the decode step for its members.

    import datasets
    from synthgen.dataset.hf import decode, features

    ds = datasets.load_dataset("webdataset", data_files={"train": "OUT/shards/*.tar"}, split="train",
                               features=features("OUT"))
    ds = ds.with_transform(decode_batch)  # decoded as rows are read: the arrays synthgen's reader gives
    ds[0]["depth"], ds[0]["rgb"], ds[0]["json"]  # H x W float32 metres, H x W x 3 uint8, the sample's dict

    ds = ds.map(decode, remove_columns=image_columns(ds))  # or once, stored decoded in Arrow (nested lists;
    ds.with_format("numpy")  # numpy format: int64 and float32 arrays, imu's float64 too)

``datasets``' webdataset loader reads PNG and JPEG members as images, ``json`` as a dict and ``.npy`` as
nested lists, and leaves EXR as bytes. Given ``features`` (the card's: ``synthgen.dataset.card``, with the
images kept as bytes) it also accepts datasets whose samples hold different members (a sequence's last
frame has no flow: that row holds None). ``decode`` turns each member into the array synthgen's own reader
gives (``synthgen.dataset.reader.Sample``), through the same decoders, in a column named as the Sample's
field (``rgb.png`` -> ``rgb``, ``depth.exr`` -> ``depth``, ``flow_mask.png`` -> ``flow_mask`` ...; ``json``,
``__key__`` and ``__url__`` stay as they are; ``json`` is read again from a local shard, exact: datasets'
``Json`` feature keeps 10 significant digits of its floats). The member columns are dropped
(``remove_columns``): an array put back under an image column would be encoded as an image again.
Needs ``datasets`` (``pip install 'synthgen[hf]'``); ``decode`` itself needs only numpy and synthgen.
"""

from __future__ import annotations

import functools
import json
import tarfile
from pathlib import Path
from typing import Any

import numpy as np

from synthgen.dataset.card import WDS_KEYS, shard_suffixes
from synthgen.dataset.members import BY_SUFFIX
from synthgen.dataset.reader import open_dataset


def features(root: str | Path, decode_images: bool = False) -> Any:
    """``datasets.Features`` of the dataset at ``root`` (its card's), images kept as bytes unless ``decode_images``
    (then PIL images, which ``decode`` turns into arrays too; a JPEG photo may then differ from OpenCV's decode
    by a level)."""
    import datasets

    ds = open_dataset(root)
    yml = [{"name": s, **BY_SUFFIX[s].feature} for s in shard_suffixes(ds.shard_paths)]
    yml += [{"name": k, "dtype": "string"} for k in WDS_KEYS]
    out = datasets.Features._from_yaml_list(yml)
    if not decode_images:
        for name, feature in out.items():
            if isinstance(feature, datasets.Image):
                out[name] = datasets.Image(decode=False)
    return out


SINGLE_CHANNEL = ("codes", "segmentation", "instances")  # Channel kinds held as one channel of codes


def _image_bytes(value: Any) -> bytes | None:
    if isinstance(value, dict):  # Image(decode=False): {"bytes", "path"}
        return value.get("bytes")
    if isinstance(value, bytes):
        return value
    return None


def decode_member(suffix: str, value: Any) -> Any:
    """One column's value as synthgen's reader decodes that member (None stays None)."""
    if value is None or suffix not in BY_SUFFIX:
        return value
    table = BY_SUFFIX[suffix].table  # rows of what width, of what type
    if table is not None:
        width, dtype = table
        return np.asarray(value, dtype=dtype).reshape(-1, width)
    if suffix == "json":
        return value
    data = _image_bytes(value)
    if data is not None:
        return BY_SUFFIX[suffix].decode(data)
    image = np.asarray(value)  # a PIL image: datasets decoded it
    single = BY_SUFFIX[suffix].kind in SINGLE_CHANNEL  # codes: a grey PNG's values, not a grey photo
    return image if single or image.ndim == 3 else np.stack([image] * 3, axis=-1)


@functools.lru_cache(maxsize=8)
def _json_offsets(url: str) -> dict[str, tuple[int, int]]:
    """key -> (offset, size) of each ``<key>.json`` in a local shard (tar headers only)."""
    with tarfile.open(url, "r") as tar:
        return {i.name.partition(".")[0]: (i.offset_data, i.size) for i in tar if i.name.endswith(".json")}


def exact_meta(row: dict[str, Any]) -> Any:
    """The sample's JSON as written: datasets' ``Json`` feature stores floats to 10 significant digits (pandas'
    ujson, ``double_precision=10``), so where the row's shard is a local file its JSON is read from there."""
    url, key = row.get("__url__"), row.get("__key__")
    if isinstance(url, str) and isinstance(key, str) and Path(url).is_file():
        where = _json_offsets(url).get(key)
        if where is not None:
            with open(url, "rb") as f:
                f.seek(where[0])
                return json.loads(f.read(where[1]))
    return row.get("json")


def image_columns(ds: Any) -> list[str]:
    """The member columns ``decode`` replaces (every synthgen member but ``json``): ``remove_columns=`` of the map."""
    return [c for c in ds.column_names if c in BY_SUFFIX and c != "json"]


def decode(row: dict[str, Any]) -> dict[str, Any]:
    """``ds.map(decode, remove_columns=image_columns(ds))``: every synthgen member of a row decoded to its array
    (EXR depth, normals, flow, the masks, PNG/JPEG images, ``.npy`` returns) under its Sample field's name."""
    out: dict[str, Any] = {}
    for name, value in row.items():
        if name in BY_SUFFIX and name != "json":
            out[BY_SUFFIX[name].name] = decode_member(name, value)
    if "json" in row:
        out["json"] = exact_meta(row)
    return out


def decode_batch(batch: dict[str, list[Any]]) -> dict[str, list[Any]]:
    """``ds.with_transform(decode_batch)``: ``decode`` over a batch, as rows are read (the arrays keep their
    dtypes: nothing goes back through Arrow); ``json``, ``__key__`` and ``__url__`` are kept."""
    out: dict[str, list[Any]] = {k: v for k, v in batch.items() if k not in BY_SUFFIX or k == "json"}
    for name, values in batch.items():
        if name in BY_SUFFIX and name != "json":
            out[BY_SUFFIX[name].name] = [decode_member(name, v) for v in values]
    if "json" in batch:
        rows = [dict(zip(batch, vals)) for vals in zip(*batch.values())]
        out["json"] = [exact_meta(r) for r in rows]
    return out
