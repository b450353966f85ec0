"""``synthgen verify`` finds each kind of damage, with the line that names it, and nothing else.

The damaged datasets are built from one small real render by rewriting its WebDataset tar shards
(members ``KEY.rgb.png``, ``KEY.depth.exr``, ``KEY.json``) and, unless a case is about checksums,
putting the new shard's sha256 in the manifest, so that each case shows only its own problem.
"""

from __future__ import annotations

import hashlib
import io
import json
import shutil
import tarfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from synthgen.camera.pose import camera_rotation
from synthgen.config import RenderConfig
from synthgen.dataset.codec import decode_depth_exr, decode_png, encode_depth_exr, encode_json, encode_png
from synthgen.dataset.verify import verify
from synthgen.job.run import render
from tests.conftest import DEMO_MESH, run_cli

pytestmark = pytest.mark.slow  # a module fixture renders the dataset every test checks

Samples = list[tuple[str, dict[str, bytes]]]  # (key, {suffix: bytes}) in file order
S0, S1 = "shards/shard-000000.tar", "shards/shard-000001.tar"  # samples 0-1 and 2-3


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("verify") / "ds"
    render(
        RenderConfig.of(mesh=str(DEMO_MESH), n=4, out=str(out), shard_size=2, width=64, height=48, device="cpu"),
        progress=False,
    )
    return out


def read_tar(path: Path) -> Samples:
    samples: Samples = []
    with tarfile.open(path) as tar:
        for info in tar.getmembers():
            key, _, suffix = info.name.partition(".")
            if not samples or samples[-1][0] != key:
                samples.append((key, {}))
            data = tar.extractfile(info)
            assert data is not None
            samples[-1][1][suffix] = data.read()
    return samples


def write_tar(path: Path, samples: Samples) -> None:
    with tarfile.open(path, "w", format=tarfile.USTAR_FORMAT) as tar:
        for key, members in samples:
            for suffix, data in members.items():
                info = tarfile.TarInfo(f"{key}.{suffix}")
                info.size = len(data)
                tar.addfile(info, io.BytesIO(data))


def damaged(
    dataset: Path,
    dest: Path,
    shard: str | None = None,
    edit: Callable[[Samples], Samples] | None = None,
    manifest_edit: Callable[[dict[str, Any]], None] | None = None,
    checksum: bool = True,
) -> Path:
    """A copy of ``dataset`` whose ``shard`` is repacked through ``edit`` (its sha256 updated if ``checksum``)."""
    shutil.copytree(dataset, dest)
    manifest = json.loads((dest / "manifest.json").read_text())
    if edit is not None:
        write_tar(dest / shard, edit(read_tar(dest / shard)))
        if checksum:
            record = next(s for s in manifest["shards"] if s["path"] == shard)
            record["sha256"] = hashlib.sha256((dest / shard).read_bytes()).hexdigest()
    if manifest_edit is not None:
        manifest_edit(manifest)
    (dest / "manifest.json").write_text(json.dumps(manifest))
    return dest


def edit_meta(key: str, change: Callable[[dict[str, Any]], None]) -> Callable[[Samples], Samples]:
    def edit(samples: Samples) -> Samples:
        for k, members in samples:
            if k == key:
                meta = json.loads(members["json"])
                change(meta)
                members["json"] = encode_json(meta)
        return samples

    return edit


def set_angles(**angles: float) -> Callable[[dict[str, Any]], None]:
    """New angles with the rotation they give: only their range is wrong, not the pose's consistency."""

    def change(meta: dict[str, Any]) -> None:
        meta.update(angles)
        T = np.asarray(meta["T_world_from_cam"])
        T[:3, :3] = camera_rotation(meta["tilt_x_deg"], meta["tilt_y_deg"], meta["yaw_deg"])
        meta["T_world_from_cam"] = T.tolist()

    return change


Images = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]  # (rgb, depth) -> (rgb, depth)


def edit_images(key: str, change: Images) -> Callable[[Samples], Samples]:
    def edit(samples: Samples) -> Samples:
        for k, members in samples:
            if k == key:
                rgb, depth = change(decode_png(members["rgb.png"]), decode_depth_exr(members["depth.exr"]))
                members["rgb.png"], members["depth.exr"] = encode_png(rgb), encode_depth_exr(depth)
        return samples

    return edit


def set_depth_pixel(value: float) -> Images:
    def change(rgb: np.ndarray, depth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        depth[5, 7] = value
        return rgb, depth

    return change


def nudge_yaw(meta: dict[str, Any]) -> None:
    meta["yaw_deg"] -= np.sign(meta["yaw_deg"]) * 1.0  # still in range, but no longer T's angle


def bump_K(meta: dict[str, Any]) -> None:
    meta["K"][0][0] += 1.0


def drop(key: str) -> Callable[[Samples], Samples]:
    return lambda samples: [(k, m) for k, m in samples if k != key]


def rename(key: str, new: str) -> Callable[[Samples], Samples]:
    return lambda samples: [(new if k == key else k, m) for k, m in samples]


def shard_count(index: int, n: int) -> Callable[[dict[str, Any]], None]:
    def change(manifest: dict[str, Any]) -> None:
        manifest["shards"][index]["num_samples"] = n

    return change


CASES = {
    "K": (
        dict(shard=S0, edit=edit_meta("000000001", bump_K)),
        [f"{S0}: sample 000000001: K differs from the manifest's camera"],
    ),
    # Back to back, the reader takes the two member sets for one sample: only the count shows it.
    "adjacent duplicate": (
        dict(shard=S1, edit=lambda s: [s[0], s[0]]),
        [f"{S1}: holds 1 samples, manifest says 2", "1 sample(s) missing, first 000000003"],
    ),
    "duplicate": (
        dict(shard=S1, edit=lambda s: [*s, s[0]], manifest_edit=shard_count(1, 3)),
        [f"{S1}: sample 000000002: duplicate sample"],
    ),
    "missing": (
        dict(shard=S1, edit=drop("000000003"), manifest_edit=shard_count(1, 1)),
        ["1 sample(s) missing, first 000000003"],
    ),
    "pose": (
        dict(shard=S0, edit=edit_meta("000000000", nudge_yaw)),
        [f"{S0}: sample 000000000: T_world_from_cam does not match its tilt and yaw angles"],
    ),
    "altitude": (
        dict(shard=S0, edit=edit_meta("000000001", lambda m: m.update(altitude_m=60.0))),
        [f"{S0}: sample 000000001: altitude 60.000 m outside 1..51"],
    ),
    "tilt": (
        dict(shard=S1, edit=edit_meta("000000002", set_angles(tilt_y_deg=-30.0))),
        [f"{S1}: sample 000000002: tilt_y_deg -30.000 outside +-22.5"],
    ),
    "yaw": (
        dict(shard=S1, edit=edit_meta("000000003", set_angles(yaw_deg=200.0))),
        [f"{S1}: sample 000000003: yaw_deg 200.000 outside +-180"],
    ),
    "size": (
        dict(shard=S0, edit=edit_images("000000001", lambda rgb, d: (rgb[:24, :32].copy(), d[:24, :32].copy()))),
        [
            f"{S0}: sample 000000001: rgb.png is 32x24, manifest says 64x48",
            f"{S0}: sample 000000001: depth.exr is 32x24, manifest says 64x48",
        ],
    ),
    "nan depth": (
        dict(shard=S0, edit=edit_images("000000000", set_depth_pixel(np.nan))),
        [f"{S0}: sample 000000000: depth has non-finite or non-positive pixels"],
    ),
    "zero depth": (
        dict(shard=S0, edit=edit_images("000000000", set_depth_pixel(0.0))),
        [f"{S0}: sample 000000000: depth has non-finite or non-positive pixels"],
    ),
    # Not also a "duplicate sample": key 3 is there once (verify used to compare the JSON index with keys seen).
    "index": (
        dict(shard=S1, edit=edit_meta("000000003", lambda m: m.update(index=2))),
        [f"{S1}: sample 000000003: JSON index 2 differs from its key"],
    ),
    "count": (dict(manifest_edit=shard_count(1, 3)), [f"{S1}: holds 2 samples, manifest says 3"]),
    "sha256": (
        dict(shard=S0, edit=edit_meta("000000000", lambda m: m.update(sun_azimuth_deg=1.0)), checksum=False),
        [f"{S0}: sha256 differs from the manifest (corrupted or replaced)"],
    ),
    # These two crashed verify with a traceback (int(key), meta[...]) before.
    "bad key": (
        dict(shard=S0, edit=rename("000000001", "extra")),
        [f"{S0}: sample extra: the key is not a sample index", "1 sample(s) missing, first 000000001"],
    ),
    "lacks a member": (
        dict(shard=S0, edit=lambda s: [s[0], (s[1][0], {"json": s[1][1]["json"]})]),
        [f"{S0}: sample 000000001 lacks rgb.png, depth.exr"],
    ),  # and is not also "missing"
    "JSON lacks": (
        dict(shard=S0, edit=edit_meta("000000000", lambda m: m.pop("altitude_m"))),
        [f"{S0}: sample 000000000: JSON lacks altitude_m"],
    ),
}


@pytest.mark.parametrize("case", CASES)
def test_verify_reports_exactly_the_damage(dataset, tmp_path, case):
    how, expected = CASES[case]
    problems, _ = verify(damaged(dataset, tmp_path / "ds", **how))
    assert problems == expected


def test_missing_shard(dataset, tmp_path):
    out = damaged(dataset, tmp_path / "ds")
    (out / S1).unlink()
    assert verify(out) == ([f"{S1}: missing", "2 sample(s) missing, first 000000002"], 2)


def test_untouched_and_repacked_copies_pass(dataset, tmp_path):
    assert verify(dataset) == ([], 4)
    repacked = damaged(dataset, tmp_path / "repacked", shard=S0, edit=lambda s: s)  # the helpers change nothing
    assert verify(repacked) == ([], 4)
    ok = run_cli("verify", str(repacked))
    assert ok.returncode == 0 and ok.stderr == f"{repacked}: OK, 4 samples verified\n", ok.stderr


def test_cli_prints_each_problem_then_one_error_line(dataset, tmp_path):
    how, expected = CASES["K"]
    out = damaged(dataset, tmp_path / "ds", **how)
    result = run_cli("verify", str(out))
    assert result.returncode == 1
    assert result.stderr.splitlines() == [f"{out}: {expected[0]}", f"synthgen: error: 1 problem(s) in {out}"]
