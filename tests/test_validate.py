"""Every check of ``RenderConfig.validate``, ``make_config`` and ``load_yaml``: each bad value gets
the one-line message that names the setting to fix."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from synthgen.config import RenderConfig, load_yaml, make_config
from synthgen.errors import SynthgenError

BASE = {"mesh": "m.obj", "n": 10, "out": "o"}


@pytest.mark.parametrize(
    "change, message",
    [
        ({"n": 0}, "--n must be a positive number of samples, got 0"),
        ({"altitude": (0.0, 5.0)}, "--altitude MIN MAX must satisfy 0 < MIN <= MAX, got 0 5"),
        ({"altitude": (6.0, 5.0)}, "--altitude MIN MAX must satisfy 0 < MIN <= MAX, got 6 5"),
        ({"tilt": 90.0}, "--tilt must be in [0, 90) degrees, got 90"),
        ({"tilt": -1.0}, "--tilt must be in [0, 90) degrees, got -1"),
        ({"yaw": 180.5}, "--yaw must be in [0, 180] degrees, got 180.5"),
        ({"yaw": -1.0}, "--yaw must be in [0, 180] degrees, got -1"),
        ({"up_axis": "x"}, "--up-axis must be one of z, y, got 'x'"),
        ({"width": 0}, "--width and --height must be positive, got 0x480"),
        ({"height": -1}, "--width and --height must be positive, got 640x-1"),
        ({"fx": 0.0}, "--fx must be positive, got 0"),
        ({"fy": -2.0}, "--fy must be positive, got -2"),
        ({"fx": float("nan")}, "--fx must be positive, got nan"),
        ({"samples": 0}, "--samples must be at least 1, got 0"),
        ({"shading": "flat"}, "--shading must be one of baked, lit, got 'flat'"),
        ({"device": "tpu"}, "--device must be one of cpu, gpu, auto, optix, cuda, got 'tpu'"),
        ({"shard_size": 0}, "--shard-size must be at least 1, got 0"),
        ({"max_attempts": 0}, "max_attempts must be at least 1, got 0"),
        ({"sun_elevation": 0.0}, "sun_elevation must be in (0, 90] degrees, got 0"),
        ({"sun_elevation": 90.5}, "sun_elevation must be in (0, 90] degrees, got 90.5"),
    ],
)
def test_validate_names_the_bad_setting(change, message):
    with pytest.raises(SynthgenError) as err:
        RenderConfig.of(**{**BASE, **change}).validate()
    assert str(err.value) == message


@pytest.mark.parametrize(
    "change",
    [
        {},
        {"altitude": (5.0, 5.0)},
        {"tilt": 0.0},
        {"yaw": 180.0},
        {"up_axis": "y"},
        {"sun_elevation": 90.0},
    ],
)
def test_validate_accepts_the_edges_of_each_range(change):
    RenderConfig.of(**{**BASE, **change}).validate()


@pytest.mark.parametrize(
    "settings, message",
    [
        ({"n": 5}, "missing required setting(s): --mesh, --out"),
        ({**BASE, "n": None}, "missing required setting(s): --n"),
        ({**BASE, "bogus": 1}, "bad settings: unexpected setting(s) 'bogus'"),
        ({**BASE, "altitude": (1.0, 2.0, 3.0)}, "--altitude takes MIN MAX, got [1.0, 2.0, 3.0]"),
        ({**BASE, "tilt": 95.0}, "--tilt must be in [0, 90) degrees, got 95"),  # make_config validates
    ],
)
def test_make_config_errors(settings, message):
    with pytest.raises(SynthgenError) as err:
        make_config(settings)
    assert str(err.value) == message


def test_make_config_leaves_unset_settings_at_their_defaults():
    config = make_config({**BASE, "tilt": None, "width": 64})
    assert (config.search.tilt, config.camera.width) == (22.5, 64)


def load_error(path: Path) -> str:
    with pytest.raises(SynthgenError) as err:
        load_yaml(path)
    return str(err.value)


def test_load_yaml_errors(tmp_path):
    assert load_error(tmp_path / "none.yaml") == f"config file {tmp_path / 'none.yaml'} does not exist"
    bad = tmp_path / "bad.yaml"
    bad.write_text("tilt: [1, 2\n")
    message = load_error(bad)
    assert re.fullmatch(rf"config file {re.escape(str(bad))} is not valid YAML: [^\n]+", message), message
    listed = tmp_path / "list.yaml"
    listed.write_text("- tilt\n- 10\n")
    assert load_error(listed) == f"config file {listed} must hold a mapping of settings, not list"
    unknown = tmp_path / "unknown.yaml"
    unknown.write_text("tilt: 10\ntlit: 12\n")
    assert load_error(unknown) == f"config file {unknown}: unknown setting 'tlit'"


def test_load_yaml_reads_dashed_keys_and_altitude_lists(tmp_path):
    good = tmp_path / "good.yaml"
    good.write_text("shard-size: 7\naltitude: [2, 9]\n")
    assert load_yaml(good) == {"shard_size": 7, "altitude": (2, 9)}
    empty = tmp_path / "empty.yaml"
    empty.write_text("")
    assert load_yaml(empty) == {}
