"""A sensor declared outside the package, in this file alone, gets its member end to end: the render writes
it, the reader reads it, ``synthgen verify`` checks it and ``synthgen preview`` shows it.

The toy is a thermometer: each pixel's surface temperature, 20 degC less 0.5 degC per metre of depth along
the optical axis (so the test knows every value from the depth member alone), written as
``<key>.temp.npy``; its JSON entry holds the frame's coldest and warmest pixel, and the manifest its model and
mount. The job names it by its import path, ``--sensor tests.test_toy_sensor:Thermometer``; the render runs
with two local workers, spawned processes that import it again by that path.
"""

from __future__ import annotations

import io
import json
import shutil
import subprocess
import sys
import tarfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import pytest

from synthgen.dataset.codec import decode_npy, encode_npy
from synthgen.dataset.members import Channel
from synthgen.errors import SynthgenError
from synthgen.sensors.mount import Mount

REPO = Path(__file__).resolve().parents[1]
SPEC = "tests.test_toy_sensor:Thermometer"
AMBIENT_C, LAPSE_C_PER_M = 20.0, 0.5


def _temperatures(value: Any, height: int, width: int) -> str | None:
    if not (isinstance(value, np.ndarray) and value.shape == (height, width) and value.dtype == np.float32):
        return f"is not a {width}x{height} float32 image"
    return None if np.isfinite(value).all() else "holds non-finite temperatures"


@dataclass(frozen=True)
class Thermometer:
    """The toy sensor: a plain class with what the rig asks of a sensor."""

    key: ClassVar[str] = "temp"
    channels: ClassVar[tuple[Channel, ...]] = (
        Channel(
            "temp",
            "temp.npy",
            decode_npy,
            _temperatures,
            False,
            "a toy thermometer's surface temperatures, float32 H x W, degC",
            encode=encode_npy,
            source="host:tests/test_toy_sensor.py from depth",
            asked_by=f"--sensor {SPEC}",
        ),
    )
    mount: ClassVar[Mount] = Mount("temp", np.eye(4))
    T_cam_from_temp: np.ndarray

    @classmethod
    def of(cls, config: Any) -> Thermometer:
        return cls(cls.mount.T_cam_from_sensor(None))

    def record(self) -> dict[str, Any]:
        return {"model": "toy thermometer", "ambient_c": AMBIENT_C, "T_cam_from_temp": self.T_cam_from_temp.tolist()}

    def members(self, capture: Any) -> tuple[dict[str, Any], dict[str, Any]]:
        t = (AMBIENT_C - LAPSE_C_PER_M * capture.depth).astype(np.float32)
        return {"temp.npy": t}, {"min_c": float(t.min()), "max_c": float(t.max())}


@pytest.fixture(autouse=True)
def the_package_s_own_table():
    """Loading the toy adds its row to the process's table: taken out again after each test, so that the
    other tests of the session see the table the package declares."""
    from synthgen.dataset.members import drop_added
    from synthgen.sensors.plugins import load_sensor

    yield
    drop_added()
    load_sensor.cache_clear()


def synthgen(*args: str) -> subprocess.CompletedProcess:
    """``python -m synthgen`` from the repository's root, where ``tests`` is importable by its path."""
    return subprocess.run(
        [sys.executable, "-m", "synthgen", *args], cwd=REPO, capture_output=True, text=True, timeout=600
    )


@pytest.mark.slow
def test_a_sensor_declared_here_is_rendered_read_verified_and_previewed(tmp_path: Path):
    out = tmp_path / "toy"
    job = f"--mesh meshes/demo_terrain.obj --n 3 --shard-size 2 --width 32 --height 24 --sensor {SPEC}".split()
    done = synthgen("render", *job, "--workers", "2", "--out", str(out), "--quiet")
    assert done.returncode == 0, done.stderr

    # The shards hold the member, packed before the JSON, in every sample.
    for shard in sorted((out / "shards").glob("*.tar")):
        with tarfile.open(shard) as tar:
            names = tar.getnames()
        for key in {n.partition(".")[0] for n in names}:
            assert names.index(f"{key}.temp.npy") < names.index(f"{key}.json")

    # The reader, once the sensor is loaded, decodes it into Sample.extra; every value follows from the depth.
    from synthgen.dataset.reader import open_dataset
    from synthgen.sensors.plugins import load_recorded

    manifest = json.loads((out / "manifest.json").read_text())
    load_recorded(manifest)
    samples = list(open_dataset(out).iter_samples())
    assert len(samples) == 3
    for s in samples:
        expected = (AMBIENT_C - LAPSE_C_PER_M * s.depth).astype(np.float32)
        np.testing.assert_array_equal(s.extra["temp"], expected)
        assert s.channel("temp") is s.extra["temp"]
        assert s.meta["temp"] == {"min_c": float(expected.min()), "max_c": float(expected.max())}
    assert manifest["temp"]["model"] == "toy thermometer" and manifest["temp"]["T_cam_from_temp"] == np.eye(4).tolist()
    # The job's record names the sensor (a dataset resumes only with it), as does the manifest's config.
    assert json.loads((out / ".synthgen" / "settings.json").read_text())["settings"]["sensors"] == [SPEC]
    assert manifest["config"]["sensors"] == [SPEC]

    # synthgen verify checks it against its row; synthgen preview names it under each sample's depth.
    checked = synthgen("verify", str(out))
    assert checked.returncode == 0, checked.stderr
    broken = tmp_path / "broken"  # the same dataset, its first sample's member taken out of its shard
    shutil.copytree(out, broken)
    shard = sorted((broken / "shards").glob("*.tar"))[0]
    with tarfile.open(shard) as tar:
        kept = [(m, tar.extractfile(m).read()) for m in tar.getmembers() if m.name != "000000000.temp.npy"]
    with tarfile.open(shard, "w") as tar:
        for m, data in kept:
            tar.addfile(m, io.BytesIO(data))
    flagged = synthgen("verify", str(broken))
    assert flagged.returncode == 1 and "sample 000000000: lacks temp.npy" in flagged.stderr, flagged.stderr
    shown = synthgen("preview", str(out), "--png", str(tmp_path / "preview.png"))
    assert shown.returncode == 0, shown.stderr
    assert (tmp_path / "preview.png").stat().st_size > 0
    from matplotlib.figure import Figure

    from synthgen.commands.preview import _draw_sample

    fig = Figure()
    ax_rgb, ax_depth = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    _draw_sample(fig, ax_rgb, ax_depth, samples[0], np.random.default_rng(0))
    assert ax_depth.get_title().endswith("; temp 24x32")


def test_a_bad_sensor_path_is_one_line_and_writes_nothing(tmp_path: Path):
    from tests.conftest import cli_in_process

    for spec, needle in (
        ("tests.test_toy_sensor", "--sensor takes MODULE:CLASS"),
        ("tests.no_such_module:Thermometer", "cannot import tests.no_such_module"),
        ("tests.test_toy_sensor:Barometer", "no Barometer in tests.test_toy_sensor"),
        ("tests.test_toy_sensor:AMBIENT_C", "AMBIENT_C lacks key, channels, of, record, members"),
    ):
        out = tmp_path / spec.replace(":", "_")
        result = cli_in_process(
            "render", "--mesh", str(REPO / "meshes/demo_terrain.obj"), "--n", "1", "--sensor", spec, "--out", str(out)
        )
        lines = result.stderr.strip().splitlines()
        assert result.returncode != 0 and len(lines) == 1 and needle in lines[0], result.stderr
        assert not out.exists()


def test_the_added_row_is_checked_and_packed_before_the_json():
    """Loading the sensor adds its row to the table: verify runs its check, the writer packs it before the JSON,
    and adding it again changes nothing."""
    from synthgen.dataset.members import rows
    from synthgen.sensors.plugins import load_sensor

    load_sensor(SPEC)
    row = next(m for m in rows() if m.suffix == "temp.npy")
    assert row.check(np.zeros((24, 32), np.float32), 24, 32) is None
    assert row.check(np.zeros((12, 32), np.float32), 24, 32) == "is not a 32x24 float32 image"
    assert [m.suffix for m in rows()][-1] == "json"  # added rows are packed before the JSON
    count = len(rows())
    load_sensor.cache_clear()
    load_sensor(SPEC)  # registers the same row again: nothing changes
    assert len(rows()) == count


def test_a_row_that_takes_a_suffix_or_a_name_is_refused():
    from synthgen.dataset.members import BY_SUFFIX, register

    lidar = BY_SUFFIX["lidar.npy"]
    with pytest.raises(SynthgenError, match="cannot be added: its name or suffix is taken"):
        register(Channel("lidar2", "lidar.npy", lidar.decode, lidar.check, False, "a second LiDAR"), "lidar2")
    with pytest.raises(SynthgenError, match="cannot be added: its name or suffix is taken"):
        register(Channel("lidar", "lidar2.npy", lidar.decode, lidar.check, False, "a second LiDAR"), "lidar2")
