"""Reading synthgen shards with webdataset (synthgen_decoder) and torch.utils.data (SynthgenDataset, ShardStream)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from synthgen.config import RenderConfig
from synthgen.dataset.reader import open_dataset
from synthgen.dataset.wds import synthgen_decoder
from synthgen.job.run import render
from tests.conftest import DEMO_MESH
from tests.test_readers import format_1_dataset

torch = pytest.importorskip("torch", reason="the training extra (pip install -e .[train]) is not installed")


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    """7 rendered samples in 4 shards (the last one short)."""
    out = tmp_path_factory.mktemp("loaders") / "ds"
    render(
        RenderConfig.of(
            mesh=str(DEMO_MESH), n=7, out=str(out), width=32, height=24, device="cpu", shard_size=2, seed=4
        ),
        progress=False,
    )
    return out


@pytest.fixture(scope="module")
def reference(dataset) -> dict:
    return {s.key: s for s in open_dataset(dataset).iter_samples()}


@pytest.fixture(scope="module")
def format_1(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("v1") / "ds"
    format_1_dataset(root)
    return root


@pytest.mark.slow
def test_webdataset_pipeline_decodes_as_synthgen_reads(dataset, reference, format_1):
    webdataset = pytest.importorskip("webdataset")
    for root in (dataset, format_1):
        expected = {s.key: s for s in open_dataset(root).iter_samples()} if root == format_1 else reference
        urls = [str(p) for p in open_dataset(root).shard_paths]
        got = list(webdataset.WebDataset(urls, shardshuffle=False).decode(synthgen_decoder))
        assert [s["__key__"] for s in got] == sorted(expected)
        for s in got:
            ref = expected[s["__key__"]]
            assert s["rgb.png"].dtype == np.uint8 and np.array_equal(s["rgb.png"], ref.rgb)
            assert s["depth.exr"].dtype == np.float32 and np.array_equal(s["depth.exr"], ref.depth)
            assert s["json"] == ref.meta


def test_decoder_handles_only_synthgen_members():
    assert synthgen_decoder(".txt", b"hello") is None and synthgen_decoder(".png", b"") is None
    assert synthgen_decoder("000000003.json", b'{"index": 3}') == {"index": 3}  # a whole member name
    assert synthgen_decoder(".json", b'{"index": 3}') == {"index": 3}


@pytest.mark.slow
def test_map_style_dataset_batches(dataset, reference):
    from synthgen.dataset.torchdata import SynthgenDataset

    ds = SynthgenDataset(dataset)
    assert len(ds) == 7 and [list(r) for r in ds.shard_ranges] == [[0, 1], [2, 3], [4, 5], [6]]
    item = ds[5]
    ref = reference["000000005"]
    assert (
        item["key"] == "000000005" and np.array_equal(item["rgb"], ref.rgb) and np.array_equal(item["depth"], ref.depth)
    )
    batch = next(iter(torch.utils.data.DataLoader(ds, batch_size=3)))
    assert batch["rgb"].shape == (3, 24, 32, 3) and batch["depth"].dtype == torch.float32
    assert batch["key"] == ["000000000", "000000001", "000000002"] and batch["K"].shape == (3, 3, 3)
    altitudes = SynthgenDataset(dataset, transform=lambda s: s.meta["altitude_m"])
    assert altitudes[2] == reference["000000002"].meta["altitude_m"]


def test_format_1_reads_through_the_torch_dataset(format_1):
    from synthgen.dataset.torchdata import SynthgenDataset

    ds = SynthgenDataset(format_1)
    for item, s in zip((ds[i] for i in range(len(ds))), open_dataset(format_1).iter_samples(), strict=True):
        assert np.array_equal(item["depth"], s.depth) and float(item["depth"].min()) >= 5.0


@pytest.mark.slow
def test_stream_shuffles_by_seed_and_epoch(dataset):
    from synthgen.dataset.torchdata import ShardStream

    stream = ShardStream(dataset, seed=1)
    first = [item["key"] for item in stream]
    assert sorted(first) == [f"{i:09d}" for i in range(7)]
    assert [item["key"] for item in ShardStream(dataset, seed=1)] == first  # deterministic
    orders = {tuple(first)}
    for epoch in range(1, 4):
        stream.set_epoch(epoch)
        orders.add(tuple(item["key"] for item in stream))
    assert len(orders) > 1, "the order never changes with the epoch"
    # shard by shard: each shard's samples come together
    shard_of = [int(k) // 2 for k in first]
    assert sum(a != b for a, b in zip(shard_of, shard_of[1:])) == 3
    assert [item["key"] for item in ShardStream(dataset, shuffle=False)] == [f"{i:09d}" for i in range(7)]


@pytest.mark.slow
@pytest.mark.parametrize("readers", [2, 3, 4, 5, 8])
def test_stream_readers_share_the_epoch_without_overlap(dataset, readers):
    from synthgen.dataset.torchdata import ShardStream

    stream = ShardStream(dataset, seed=3)
    parts = [stream.order(r, readers) for r in range(readers)]
    assert sorted(i for p in parts for i in p) == list(range(7))
    if readers <= 4:  # whole shards per reader
        assert all({i // 2 for i in p}.isdisjoint({i // 2 for i in q}) for p in parts for q in parts if p is not q)
    else:  # fewer shards than readers: samples are dealt out instead, nobody idle
        assert all(p for p in parts[:7])


@pytest.mark.slow
def test_stream_splits_across_dataloader_workers(dataset):
    from synthgen.dataset.torchdata import ShardStream

    loader = torch.utils.data.DataLoader(ShardStream(dataset, seed=0), batch_size=None, num_workers=2)
    keys = [item["key"] for item in loader]
    assert sorted(keys) == [f"{i:09d}" for i in range(7)]


@pytest.mark.slow
def test_stream_splits_across_distributed_ranks(dataset, monkeypatch):
    from synthgen.dataset.torchdata import ShardStream

    stream = ShardStream(dataset, seed=0)
    seen = []
    for rank in (0, 1):
        monkeypatch.setattr(torch.distributed, "is_initialized", lambda: True)
        monkeypatch.setattr(torch.distributed, "get_rank", lambda rank=rank: rank)
        monkeypatch.setattr(torch.distributed, "get_world_size", lambda: 2)
        keys = [int(item["key"]) for item in stream]
        assert keys == stream.order(rank, 2)
        seen += keys
    assert sorted(seen) == list(range(7))


def _rank_keys(rank: int, world: int, root: str, init: str, out: str) -> None:
    """One DDP process: a gloo process group, then the keys its ShardStream yields."""
    from synthgen.dataset.torchdata import ShardStream

    torch.distributed.init_process_group("gloo", init_method=init, rank=rank, world_size=world)
    try:
        Path(out, f"rank{rank}.json").write_text(json.dumps([item["key"] for item in ShardStream(root, seed=2)]))
    finally:
        torch.distributed.destroy_process_group()


@pytest.mark.slow
def test_stream_splits_across_a_real_process_group(dataset, tmp_path):
    init = f"file://{tmp_path / 'rendezvous'}"
    torch.multiprocessing.spawn(_rank_keys, args=(2, str(dataset), init, str(tmp_path)), nprocs=2)
    ranks = [json.loads((tmp_path / f"rank{r}.json").read_text()) for r in range(2)]
    assert sorted(ranks[0] + ranks[1]) == [f"{i:09d}" for i in range(7)]
    assert {int(k) // 2 for k in ranks[0]}.isdisjoint({int(k) // 2 for k in ranks[1]})  # whole shards each


@pytest.mark.slow
def test_trainer_reads_shards_through_the_torch_dataset(dataset, reference):
    from synthgen.dataset.torchdata import SynthgenDataset
    from synthgen.train.data import open_source

    source = open_source(dataset)
    assert isinstance(source.samples, SynthgenDataset)
    assert np.array_equal(source.load(3).depth, reference["000000003"].depth)


@pytest.mark.slow
def test_manifest_mismatch_is_a_clear_error(dataset, tmp_path):
    import shutil

    from synthgen.dataset.torchdata import SynthgenDataset
    from synthgen.errors import SynthgenError

    copy = Path(shutil.copytree(dataset, tmp_path / "copy"))
    manifest = json.loads((copy / "manifest.json").read_text())
    manifest["shards"][1]["num_samples"] = 3
    (copy / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(SynthgenError, match="shard-000001.tar: holds 2 samples, the manifest says 3"):
        SynthgenDataset(copy)
