"""The dataset card (OUT/README.md) and Hugging Face ``datasets``: rows decoded by synthgen.dataset.hf are
the arrays synthgen's own reader gives. Offline: nothing is downloaded."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from synthgen import open_dataset
from synthgen.dataset.verify import verify
from tests.conftest import DEMO_MESH, run_cli

datasets = pytest.importorskip("datasets")

RENDER = (
    "render",
    "--mesh",
    str(DEMO_MESH),
    "--trajectory",
    "random",
    "--sequences",
    "1",
    "--frames",
    "3",
    "--outputs",
    "rgb,depth,normal,flow",
    "--imu",
    "100",
    "--radar",
    "xwr18xx-aop",
    "--width",
    "64",
    "--height",
    "48",
    "--device",
    "cpu",
    "--quiet",
)
FIELDS = ("rgb", "depth", "normal", "radar", "flow", "flow_mask", "imu", "labels", "instances")


@pytest.fixture(scope="module")
def sequence(tmp_path_factory) -> Path:
    """A sequence with every kind of member: labels (random classes and instances per triangle: 16-bit PNGs) too."""
    from synthgen.mesh.load import load_mesh

    out = tmp_path_factory.mktemp("hf") / "seq"
    faces = out.parent / "faces.npy"
    rng = np.random.default_rng(3)
    n = len(load_mesh(DEMO_MESH).faces)
    np.save(faces, np.column_stack([rng.integers(1, 400, n), rng.integers(0, 9, n)]))
    done = run_cli(*RENDER, "--labels", str(faces), "--out", str(out))
    assert done.returncode == 0, done.stderr
    return out


@pytest.fixture(autouse=True)
def offline(monkeypatch, tmp_path):
    monkeypatch.setenv("HF_DATASETS_OFFLINE", "1")
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    monkeypatch.setenv("HF_HOME", str(tmp_path / "hf"))
    monkeypatch.setattr(datasets.config, "HF_DATASETS_OFFLINE", True, raising=False)
    monkeypatch.setattr(datasets.config, "HF_DATASETS_CACHE", tmp_path / "hf" / "datasets", raising=False)


@pytest.mark.slow
def test_card_header_and_the_directory_stays_a_dataset(sequence):
    text = (sequence / "README.md").read_text()
    assert text.startswith("---\n")
    header = yaml.safe_load(text.split("---\n")[1])
    assert header["license"] == "other" and header["task_categories"] == ["depth-estimation"]
    assert header["configs"][0]["data_files"] == [{"split": "train", "path": "shards/*.tar"}]
    names = [f["name"] for f in header["dataset_info"]["features"]]
    assert names == [
        "rgb.png",
        "depth.exr",
        "normal.exr",
        "radar.npy",
        "flow.exr",
        "flow_mask.png",
        "imu.npy",
        "labels.png",
        "instances.png",
        "json",
        "__key__",
        "__url__",
    ]
    features = datasets.Features._from_yaml_list(header["dataset_info"]["features"])  # the Hub's reading
    assert isinstance(features["rgb.png"], datasets.Image)
    problems, checked = verify(sequence)
    assert problems == [] and checked == 3
    before = text
    # resume: the card does not make the directory foreign
    again = run_cli(*RENDER, "--labels", str(sequence.parent / "faces.npy"), "--out", str(sequence))
    assert again.returncode == 0, again.stderr
    assert (sequence / "README.md").read_text() == before


@pytest.mark.slow
def test_datasets_rows_decode_to_the_readers_arrays(sequence):
    from synthgen.dataset.hf import decode, decode_batch, features, image_columns

    files = {"train": str(sequence / "shards" / "*.tar")}
    ds = datasets.load_dataset("webdataset", data_files=files, split="train", features=features(sequence))
    ref = list(open_dataset(sequence).iter_samples())
    assert len(ds) == len(ref) == 3
    live = ds.with_transform(decode_batch)
    stored = ds.map(decode, remove_columns=image_columns(ds)).with_format("numpy")
    for i, s in enumerate(ref):
        row, kept = live[i], stored[i]
        assert row["__key__"] == s.key and row["json"] == s.meta
        for name in FIELDS:
            want = getattr(s, name)
            if want is None:  # the last frame has no flow
                assert name in ("flow", "flow_mask") and row[name] is None
                continue
            assert row[name].dtype == want.dtype and np.array_equal(row[name], want), name
            stored_value = np.asarray(kept[name]).reshape(want.shape)  # numpy format: int64, float32
            assert np.array_equal(stored_value, want.astype(stored_value.dtype)), name
    # The card alone: load_dataset on the directory reads its configs and features.
    hub = datasets.load_dataset(str(sequence), split="train")
    assert len(hub) == 3 and isinstance(hub.features["depth.exr"], datasets.Value)
    assert np.array_equal(decode(hub[0])["depth"], ref[0].depth)
