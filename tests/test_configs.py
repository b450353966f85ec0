"""The shipped presets: they load, carry the paper's numbers, and render through the CLI."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from synthgen.config import RenderConfig, load_yaml, make_config
from synthgen.dataset.reader import open_dataset
from tests.conftest import DEMO_MESH, REPO, run_cli

CONFIGS = REPO / "configs"
PRESETS = sorted(p.name for p in CONFIGS.glob("*.yaml"))
TRAINING_SITES = ["road_area.yaml", "rhone_glacier.yaml", "rural_area.yaml", "mountain_area.yaml"]


def loaded(name: str) -> RenderConfig:
    return make_config({"n": 1, **load_yaml(CONFIGS / name), "mesh": "site.obj", "out": "out"}).resolved()


def test_the_expected_presets_exist_and_are_documented():
    assert set(PRESETS) == {"paper_camera.yaml", "rhone_validation_flight.yaml", *TRAINING_SITES}
    for name in PRESETS:
        text = (CONFIGS / name).read_text()
        assert text.startswith("#") and f"--config configs/{name}" in text, name


@pytest.mark.parametrize("name", TRAINING_SITES)
def test_training_sites_follow_the_papers_recipe(name):
    c = loaded(name)
    assert (c.n, c.search.altitude, c.search.tilt, c.search.yaw) == (10000, (1.0, 51.0), 22.5, 180.0)
    assert (c.camera.width, c.camera.height) == (640, 480)
    assert c.camera.fx == pytest.approx(4.1439 / 4.968 * 640) and c.camera.fy == pytest.approx(4.1439 / 3.726 * 480)


def test_paper_camera_is_the_default_camera_spelled_out():
    c, default = loaded("paper_camera.yaml"), RenderConfig.of(mesh="site.obj", n=1, out="out").resolved()
    assert (c.camera.width, c.camera.height, c.camera.fx, c.camera.fy, c.camera.cx, c.camera.cy) == (
        default.camera.width,
        default.camera.height,
        default.camera.fx,
        default.camera.fy,
        default.camera.cx,
        default.camera.cy,
    )
    assert c.camera.fx == pytest.approx(4.143903289 / 4.968 * 640, abs=1e-3)  # the published config's lens


def test_rhone_validation_flight_is_narrower_with_the_3_5_mm_lens():
    c = loaded("rhone_validation_flight.yaml")
    assert c.search.tilt == pytest.approx(math.degrees(0.1745), abs=0.01) and c.search.yaw == 180.0 and c.n == 2000
    assert c.camera.fx == c.camera.fy == pytest.approx(3.5 / 4.96 * 640) == pytest.approx(3.5 / 3.72 * 480)
    assert (c.camera.cx, c.camera.cy) == (319.5, 239.5)


@pytest.mark.slow
@pytest.mark.parametrize("name", PRESETS)
def test_preset_renders_through_the_cli(name, tmp_path):
    out = tmp_path / "ds"
    r = run_cli(
        "render",
        "--config",
        f"configs/{name}",
        "--mesh",
        str(DEMO_MESH),
        "--n",
        "1",
        "--out",
        str(out),
        "--device",
        "cpu",
        "--quiet",
    )
    assert r.returncode == 0, r.stderr
    settings = open_dataset(out).manifest["config"]
    expected = loaded(name)
    assert (
        settings["tilt"] == expected.search.tilt and settings["fx"] == expected.camera.fx and settings["width"] == 640
    )
    assert json.loads(Path(out / "manifest.json").read_text())["num_samples"] == 1
