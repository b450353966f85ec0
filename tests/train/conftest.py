"""Fixtures for the trainer's tests: tiny datasets rendered by synthgen itself, two CPU threads."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

os.environ.setdefault("HF_HUB_OFFLINE", "1")
torch = pytest.importorskip("torch", reason="the training extra (pip install -e .[train]) is not installed")
torch.set_num_threads(2)

REPO = Path(__file__).resolve().parents[2]
DEMO_MESH = REPO / "meshes" / "demo_terrain.obj"
WIDTH, HEIGHT = 64, 48
INPUT_SIZE = 42  # the tiny tests' network input: 64x48 -> 56x42, cropped to 42x42 for training
MAX_DEPTH = 200.0  # the demo terrain's views reach ~90 m


def _render(out: Path, n: int, seed: int) -> Path:
    from synthgen.config import RenderConfig
    from synthgen.job.run import render

    render(
        RenderConfig.of(mesh=str(DEMO_MESH), n=n, out=str(out), width=WIDTH, height=HEIGHT, seed=seed, shard_size=4),
        progress=False,
    )
    return out


@pytest.fixture(scope="session")
def rendered(tmp_path_factory) -> Path:
    """8 real rendered samples, 64x48, in two shards (read-only: copy before corrupting)."""
    return _render(tmp_path_factory.mktemp("train_ds") / "site", n=8, seed=0)


@pytest.fixture(scope="session")
def rendered_val(tmp_path_factory) -> Path:
    return _render(tmp_path_factory.mktemp("val_ds") / "val_site", n=4, seed=1)


@pytest.fixture
def dataset_copy(rendered, tmp_path) -> Path:
    """A private copy of the rendered dataset that a test may damage."""
    return Path(shutil.copytree(rendered, tmp_path / "copy"))
