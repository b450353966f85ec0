"""Members beyond rgb and depth (normals, radar returns, photos): packed in the declared order, read by
every reader, checked by verify and written out by export, all from the one table in ``members.py``.

The extra members are made here with OpenEXR's and NumPy's own writers, not synthgen's encoders.
"""

from __future__ import annotations

import io
import json
import tarfile
from pathlib import Path

import numpy as np
import OpenEXR
import pytest

from synthgen.commands.export import export
from synthgen.config import RenderConfig
from synthgen.dataset.reader import iter_shard_members, open_dataset
from synthgen.dataset.torchdata import SynthgenDataset
from synthgen.dataset.verify import verify
from synthgen.dataset.wds import synthgen_decoder
from synthgen.dataset.writer import DatasetWriter
from synthgen.job.run import render
from tests.conftest import DEMO_MESH

W, H = 32, 24


def exr_bytes(channels: dict[str, np.ndarray], tmp: Path) -> bytes:
    path = tmp / "x.exr"
    channels = {k: np.ascontiguousarray(v) for k, v in channels.items()}  # the binding reads the raw buffer
    with OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}, channels) as f:
        f.write(str(path))
    return path.read_bytes()


def npy_bytes(a: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, a)
    return buf.getvalue()


@pytest.fixture(scope="module")
def extended(tmp_path_factory) -> tuple[Path, dict]:
    """A rendered dataset whose first sample is restaged with normals and radar returns, then repacked."""
    tmp = tmp_path_factory.mktemp("members")
    out = tmp / "ds"
    render(
        RenderConfig.of(mesh=str(DEMO_MESH), n=2, out=str(out), width=W, height=H, device="cpu", shard_size=2),
        progress=False,
    )
    rng = np.random.default_rng(0)
    n = rng.normal(size=(H, W, 3)).astype(np.float32)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    extra = {"normal": n, "radar": rng.normal(size=(3, 5)).astype(np.float32)}
    manifest = json.loads((out / "manifest.json").read_text())
    shard = out / manifest["shards"][0]["path"]
    members = dict(iter_shard_members(shard))
    writer = DatasetWriter(out, 2, 2)
    shard.unlink()
    for key, m in members.items():
        if key == "000000000":
            m = {
                **m,
                "normal.exr": exr_bytes({"R": n[..., 0], "G": n[..., 1], "B": n[..., 2]}, tmp),
                "radar.npy": npy_bytes(extra["radar"]),
            }
        writer.stage(int(key), m)
    assert writer.pack(0)
    manifest["shards"] = writer.shard_records()
    (out / "manifest.json").write_text(json.dumps(manifest))
    return out, extra


@pytest.mark.slow
def test_extra_members_are_packed_in_the_declared_order(extended):
    out, _ = extended
    with tarfile.open(out / "shards" / "shard-000000.tar") as tar:
        names = tar.getnames()
    assert names == [
        "000000000.rgb.png",
        "000000000.depth.exr",
        "000000000.normal.exr",
        "000000000.radar.npy",
        "000000000.json",
        "000000001.rgb.png",
        "000000001.depth.exr",
        "000000001.json",
    ]


@pytest.mark.slow
def test_every_reader_decodes_the_extra_members(extended):
    out, extra = extended
    first, second = list(open_dataset(out).iter_samples())
    np.testing.assert_array_equal(first.normal, extra["normal"])
    np.testing.assert_array_equal(first.radar, extra["radar"])
    assert second.normal is None and second.radar is None and second.photo is None
    torch_first = SynthgenDataset(out, transform=lambda s: s)[0]
    np.testing.assert_array_equal(torch_first.normal, extra["normal"])
    members = dict(iter_shard_members(out / "shards" / "shard-000000.tar"))["000000000"]
    np.testing.assert_array_equal(synthgen_decoder(".normal.exr", members["normal.exr"]), extra["normal"])
    np.testing.assert_array_equal(synthgen_decoder(".radar.npy", members["radar.npy"]), extra["radar"])


@pytest.mark.slow
def test_verify_checks_the_extra_members(extended, tmp_path):
    out, _ = extended
    assert verify(out) == ([], 2)


@pytest.mark.slow
def test_export_writes_the_extra_members_as_they_are(extended, tmp_path):
    out, extra = extended
    export(out, tmp_path / "exp")
    members = dict(iter_shard_members(out / "shards" / "shard-000000.tar"))["000000000"]
    assert (tmp_path / "exp" / "normal" / "000000000.exr").read_bytes() == members["normal.exr"]
    np.testing.assert_array_equal(np.load(tmp_path / "exp" / "radar" / "000000000.npy"), extra["radar"])
    assert not (tmp_path / "exp" / "normal" / "000000001.exr").exists()


def test_a_stale_member_of_other_settings_is_not_packed(tmp_path):
    """A job stopped before a sample's JSON left a normal.exr; the next job, without normals, must not pack it."""
    writer = DatasetWriter(tmp_path, 1, 1)
    (writer.staging / "000000000.normal.exr").write_bytes(b"stale")
    writer.stage(0, {"rgb.png": b"r", "depth.exr": b"d", "json": b"{}"})
    assert writer.pack(0)
    with tarfile.open(writer.shard_path(0)) as tar:
        assert tar.getnames() == ["000000000.rgb.png", "000000000.depth.exr", "000000000.json"]
