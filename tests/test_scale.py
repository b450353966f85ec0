"""Scale-out: every way of spreading a job writes the bytes of one clean single-process run."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from synthgen.config import RenderConfig
from synthgen.dataset.lock import OutputLock
from synthgen.dataset.reader import open_dataset
from synthgen.job.run import render
from tests.conftest import DEMO_MESH, RAY_AT_EVERYONES_NICENESS, REPO, run_cli

pytestmark = pytest.mark.slow  # multi-worker, SLURM-array, Ray and standalone-Blender render jobs

ARGS = [
    "--mesh",
    str(DEMO_MESH),
    "--n",
    "12",
    "--shard-size",
    "3",
    "--width",
    "64",
    "--height",
    "48",
    "--device",
    "cpu",
]
DEBIAN_BLENDER = shutil.which("blender")


def config(out: Path, n: int = 12) -> RenderConfig:
    return RenderConfig.of(mesh=str(DEMO_MESH), n=n, out=str(out), shard_size=3, width=64, height=48, device="cpu")


def dataset_bytes(out: Path) -> dict[str, bytes]:
    files = {p.name: p.read_bytes() for p in sorted((out / "shards").iterdir())}
    files["manifest.json"] = (out / "manifest.json").read_bytes()
    return files


@pytest.fixture(scope="module")
def clean_run(tmp_path_factory) -> dict[str, bytes]:
    out = tmp_path_factory.mktemp("clean") / "ds"
    render(config(out), progress=False)
    return dataset_bytes(out)


def test_two_workers_equal_one_process(clean_run, tmp_path):
    out = tmp_path / "w2"
    result = run_cli("render", *ARGS, "--out", str(out), "--workers", "2")
    assert result.returncode == 0, result.stderr
    assert dataset_bytes(out) == clean_run
    assert sorted(p.name for p in (out / ".synthgen" / "logs").iterdir()) == [
        "blender-worker0.log",
        "blender-worker1.log",
    ]


def test_sigkill_during_two_worker_run_then_resume(tmp_path):
    # 150 samples: long enough that the kill lands mid-job even on a loaded machine.
    reference = tmp_path / "reference"
    render(config(reference, n=150), progress=False)
    out = tmp_path / "killed"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "synthgen.cli",
            "render",
            *ARGS,
            "--n",
            "150",
            "--out",
            str(out),
            "--workers",
            "2",
            "--quiet",
        ],
        cwd=REPO,
        stderr=subprocess.PIPE,
        start_new_session=True,
    )
    staging = out / ".synthgen" / "staging"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:  # kill once some samples are staged but the job is not done
        if staging.is_dir() and len(list(staging.glob("*.json"))) >= 2:
            break
        time.sleep(0.02)
    proc.kill()  # SIGKILL to the parent only: its workers and Blender must die with it
    proc.wait()
    assert not (out / "manifest.json").exists()
    time.sleep(1.0)
    leftover = subprocess.run(["pgrep", "-f", f"synthgen-frames|{out}"], capture_output=True, text=True)
    assert leftover.stdout.strip() == "", "orphaned worker processes keep running"
    result = run_cli("render", *ARGS, "--n", "150", "--out", str(out), "--workers", "2")
    assert result.returncode == 0, result.stderr
    assert dataset_bytes(out) == dataset_bytes(reference)


def test_ray_backend_equals_one_process(clean_run, tmp_path, monkeypatch):
    pytest.importorskip("ray")
    for name, value in RAY_AT_EVERYONES_NICENESS.items():
        monkeypatch.setenv(name, value)
    out = tmp_path / "ray"
    summary = render(config(out), progress=False, workers=2, backend="ray")
    assert summary.rendered_now == 12
    assert dataset_bytes(out) == clean_run


def test_slurm_array_and_merge_equal_one_run(clean_run, tmp_path):
    out = tmp_path / "slurm"
    env = {**os.environ, "SLURM_ARRAY_TASK_COUNT": "2", "SLURM_ARRAY_TASK_MIN": "1"}
    first = subprocess.run(
        [sys.executable, "-m", "synthgen.cli", "render", *ARGS, "--out", str(out)],
        cwd=REPO,
        capture_output=True,
        text=True,
        env={**env, "SLURM_ARRAY_TASK_ID": "1"},
    )
    assert first.returncode == 0, first.stderr
    assert "part 0 of 2 done" in first.stderr
    assert sorted(p.name for p in (out / "shards").iterdir()) == ["shard-000000.tar", "shard-000002.tar"]
    early = run_cli("merge", str(out))
    assert early.returncode == 1
    assert "2 of 4 shards are not finished yet: shard-000001 (samples 3-5), shard-000003 (samples 9-11)" in early.stderr
    second = run_cli("render", *ARGS, "--out", str(out), "--shard-index", "1", "--num-shards", "2")
    assert second.returncode == 0, second.stderr
    merged = run_cli("merge", str(out))
    assert merged.returncode == 0, merged.stderr
    assert dataset_bytes(out) == clean_run


@pytest.mark.skipif(DEBIAN_BLENDER is None, reason="needs a standalone blender binary (apt-get install blender)")
def test_standalone_blender_matches_bpy_wheel(tmp_path):
    wheel, binary = tmp_path / "wheel", tmp_path / "binary"
    render(config(wheel), progress=False)
    result = run_cli("render", *ARGS, "--out", str(binary), "--blender", DEBIAN_BLENDER)
    assert result.returncode == 0, result.stderr
    log = (binary / ".synthgen" / "logs" / "blender.log").read_text()
    assert "Blender 3." in log or "Blender 4." in log or "Blender 5." in log
    a, b = list(open_dataset(wheel).iter_samples()), list(open_dataset(binary).iter_samples())
    assert len(a) == len(b) == 12
    for sa, sb in zip(a, b):
        np.testing.assert_array_equal(sa.T_world_from_cam, sb.T_world_from_cam)
        assert np.abs(sa.depth - sb.depth).max() < 1e-3
        assert np.abs(sa.rgb.astype(int) - sb.rgb.astype(int)).mean() < 2.0


def test_concurrent_writer_refused_and_stale_lock_taken_over(tmp_path):
    out = tmp_path / "locked"
    render(config(out), progress=False)
    (out / "manifest.json").unlink()
    lock = OutputLock(out / ".synthgen" / "lock", str(out))
    lock.acquire()
    try:
        result = run_cli("render", *ARGS, "--out", str(out))
    finally:
        lock.release()
    assert result.returncode == 1
    assert f"another synthgen job (pid {os.getpid()}" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
    assert not (out / "manifest.json").exists()
    # A lock file left by a process that died: taken over, with a note.
    (out / ".synthgen" / "lock").write_text(json.dumps({"pid": 999999, "host": "gone"}))
    result = run_cli("render", *ARGS, "--out", str(out), "--quiet")
    assert result.returncode == 0, result.stderr
    assert "taking over the lock of pid 999999" in result.stderr


def test_a_live_second_job_is_refused(tmp_path):
    out = tmp_path / "live"
    # Long enough (minutes) to be alive throughout; it is killed once the second job has been refused.
    first = subprocess.Popen(
        [sys.executable, "-m", "synthgen.cli", "render", *ARGS, "--n", "5000", "--out", str(out), "--quiet"],
        cwd=REPO,
        stderr=subprocess.PIPE,
        text=True,
    )
    lock = out / ".synthgen" / "lock"
    try:
        deadline = time.monotonic() + 120
        while str(first.pid) not in (lock.read_text() if lock.exists() else ""):  # the first holds the lock
            assert time.monotonic() < deadline and first.poll() is None, "the first job never took the lock"
            time.sleep(0.05)
        second = run_cli("render", *ARGS, "--n", "5000", "--out", str(out))
        assert first.poll() is None  # still running: the refusal was for a live writer
        assert second.returncode == 1
        assert f"another synthgen job (pid {first.pid}" in second.stderr and "is writing" in second.stderr
    finally:
        first.kill()
        first.wait()


def test_verify_passes_and_catches_corruption(tmp_path):
    out = tmp_path / "v"
    render(config(out), progress=False)
    ok = run_cli("verify", str(out))
    assert ok.returncode == 0, ok.stderr
    assert "OK, 12 samples verified" in ok.stderr
    shard = out / "shards" / "shard-000001.tar"
    data = bytearray(shard.read_bytes())
    data[600:700] = b"\x00" * 100  # inside the first member's PNG
    shard.write_bytes(bytes(data))
    bad = run_cli("verify", str(out))
    assert bad.returncode == 1
    assert "shard-000001.tar: sha256 differs" in bad.stderr
    assert "problem(s)" in bad.stderr.splitlines()[-1]
    # A sample whose pose was edited out of range.
    manifest = json.loads((out / "manifest.json").read_text())
    manifest["config"]["altitude"] = [30.0, 31.0]
    (out / "manifest.json").write_text(json.dumps(manifest))
    assert "outside 30..31" in run_cli("verify", str(out)).stderr


@pytest.fixture
def tiny_disk(tmp_path):
    mount = tmp_path / "disk"
    mount.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=160k", "tmpfs", str(mount)]).returncode != 0:
        pytest.skip("cannot mount a small tmpfs here (needs root)")
    yield mount
    subprocess.run(["umount", "-l", str(mount)])


def test_disk_full_is_clear_and_resumable(clean_run, tiny_disk, tmp_path):
    out = tiny_disk / "ds"
    result = run_cli("render", *ARGS, "--out", str(out), "--n", "12")
    assert result.returncode == 1
    last = result.stderr.strip().splitlines()[-1]
    assert "No space left on device" in last and "run the same command again to resume" in last
    assert "Traceback" not in result.stderr
    assert not (out / "manifest.json").exists()
    moved = tmp_path / "bigger"
    shutil.copytree(out, moved)  # the user frees space: here, by moving the job to a bigger disk
    resumed = run_cli("render", *ARGS, "--out", str(moved))
    assert resumed.returncode == 0, resumed.stderr
    assert dataset_bytes(moved) == clean_run


def test_a_write_error_keeps_its_cause(tmp_path):
    """Only a full disk is reported as one: any other failed write names its own cause and file."""
    out = tmp_path / "ds"
    assert run_cli("render", *ARGS, "--n", "4", "--out", str(out), "--quiet").returncode == 0
    (out / "manifest.json").unlink()
    shutil.rmtree(out / "shards")
    (out / "shards").write_text("not a directory")
    result = run_cli("render", *ARGS, "--n", "4", "--out", str(out))
    assert result.returncode == 1 and "Traceback" not in result.stderr
    line = result.stderr.strip().splitlines()[-1]
    assert f"cannot write to {out}: File exists ({out / 'shards'})" in line, line
    assert "No space" not in line and "free some space" not in line
    assert "once that is fixed, run the same command again to resume" in line
