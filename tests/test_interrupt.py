"""Never lose what was rendered: interrupt jobs at random moments, then resume to the same bytes.

Each trial starts a fresh job in its own process group with SIGINT at its default (as a shell
starts a foreground job), watches its output directory, and at a random moment (right after a
shard appears, right after a sample is staged, or after a random delay) either sends SIGINT to
the whole group, as a terminal's Ctrl-C does, or SIGKILLs a Blender worker so that an exception
is raised in the render worker. Everything packed or staged before that moment must still be
there afterwards, and running the same command again must give the bytes of an uninterrupted run.
"""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.conftest import REPO, grid_terrain, noise_texture, run_cli, wavy, write_textured_obj

pytestmark = pytest.mark.slow  # render jobs interrupted and resumed

TRIALS = 6  # each a fresh job, stopped and resumed (about 9 s); 12 took 2-3 min a test, 20 took 3 min


def job_args(mesh: Path, out: Path, workers: int) -> list[str]:
    return [
        "render",
        "--mesh",
        str(mesh),
        "--n",
        "10",
        "--shard-size",
        "2",
        "--width",
        "32",
        "--height",
        "24",
        "--device",
        "cpu",
        "--altitude",
        "5",
        "20",
        "--out",
        str(out),
        "--workers",
        str(workers),
        "--quiet",
    ]


def dataset_bytes(out: Path) -> dict[str, bytes]:
    files = {p.name: p.read_bytes() for p in sorted((out / "shards").iterdir())}
    files["manifest.json"] = (out / "manifest.json").read_bytes()
    return files


@pytest.fixture(scope="module")
def mesh(tmp_path_factory) -> Path:
    v, f = grid_terrain(120.0, 25, wavy)
    return write_textured_obj(tmp_path_factory.mktemp("mesh") / "site.obj", v, f, noise_texture(64))


@pytest.fixture(scope="module")
def reference(mesh, tmp_path_factory) -> dict[str, bytes]:
    out = tmp_path_factory.mktemp("reference") / "ds"
    result = run_cli(*job_args(mesh, out, 1))
    assert result.returncode == 0, result.stderr
    return dataset_bytes(out)


def snapshot(out: Path) -> tuple[dict[str, bytes], set[int]]:
    """(packed shards and their bytes, indices of staged samples) as they are now."""
    shards = {}
    for p in (out / "shards").glob("*.tar") if (out / "shards").is_dir() else []:
        try:
            shards[p.name] = p.read_bytes()
        except FileNotFoundError:
            pass
    staging = out / ".synthgen" / "staging"
    staged = {int(p.name.split(".")[0]) for p in staging.glob("*.json")} if staging.is_dir() else set()
    return shards, staged


def descendants(pid: int) -> list[int]:
    """Every live process below ``pid`` (read from /proc: no third-party process library needed)."""
    children: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                ppid = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            children.setdefault(ppid, []).append(int(entry.name))
    found, todo = [], [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            found.append(child)
            todo.append(child)
    return found


def blender_workers(pid: int) -> list[int]:
    out = []
    for child in descendants(pid):
        try:
            if b"worker.py" in Path(f"/proc/{child}/cmdline").read_bytes():
                out.append(child)
        except OSError:
            pass
    return out


def start_job(mesh: Path, out: Path, workers: int) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "synthgen.cli", *job_args(mesh, out, workers)],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),  # as a shell's foreground job
    )


def wait_for_moment(proc: subprocess.Popen, out: Path, rng: random.Random, needs_worker: bool) -> str:
    """Wait for a random moment of the job's life; returns what it was."""
    kind = rng.choice(["after a pack", "after a staged sample", "after a delay"])
    k = rng.randint(1, 4)
    delay = rng.uniform(0.0, 2.0)
    deadline = time.monotonic() + 120
    started = None
    workers_up = not needs_worker  # walking /proc takes milliseconds: only until the workers are seen
    while proc.poll() is None and time.monotonic() < deadline:
        if started is None and (out / ".synthgen" / "job.json").exists():
            started = time.monotonic()  # the job has claimed its output: from here on it is "running"
        if started is not None and not workers_up:
            workers_up = bool(blender_workers(proc.pid))
        if started is not None and workers_up:
            if kind == "after a pack" and len(list((out / "shards").glob("*.tar"))) >= k:
                return f"{kind} ({k} shards)"
            if kind == "after a staged sample" and len(list((out / ".synthgen" / "staging").glob("*.json"))) >= 1:
                return kind
            if kind == "after a delay" and time.monotonic() - started >= delay:
                return f"{kind} ({delay:.2f} s)"
        time.sleep(0.001)
    return "the job ended first"


def check_nothing_lost(before: tuple[dict[str, bytes], set[int]], out: Path, shard_size: int = 2) -> None:
    shards_before, staged_before = before
    shards_after, staged_after = snapshot(out)
    for name, data in shards_before.items():
        assert shards_after.get(name) == data, f"packed {name} was lost or changed"
    for i in staged_before:
        assert i in staged_after or f"shard-{i // shard_size:06d}.tar" in shards_after, f"staged sample {i} was lost"


def no_processes_left(pid: int) -> None:
    time.sleep(0.3)
    assert descendants(pid) == [], "processes of the stopped job keep running"


def run_trials(mesh, reference, tmp_path, stop: str, seed: int) -> list[str]:
    rng = random.Random(seed)
    seen = []
    for trial in range(TRIALS):
        out = tmp_path / f"trial{trial}"
        workers = rng.choice([1, 2])
        proc = start_job(mesh, out, workers)
        try:
            moment = wait_for_moment(proc, out, rng, needs_worker=stop == "worker")
            before = snapshot(out)
            if stop == "sigint":
                try:
                    os.killpg(proc.pid, signal.SIGINT)
                except ProcessLookupError:  # the job ended between the moment and the signal
                    moment = "the job ended first"
            else:
                victims = blender_workers(proc.pid)
                if victims:
                    os.kill(rng.choice(victims), signal.SIGKILL)
            _, stderr = proc.communicate(timeout=120)
        finally:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
        seen.append(f"{moment}, {workers} worker(s): exit {proc.returncode}")
        where = f"trial {trial} ({seen[-1]}): {stderr}"
        assert "Traceback" not in stderr, where
        if not (out / "manifest.json").exists():  # the stop landed before the job finished
            last = stderr.strip().splitlines()[-1]
            if stop == "sigint":
                assert proc.returncode == 130 and "interrupted; run the same command again to resume" in last, where
            else:
                assert proc.returncode == 1 and "Blender exited unexpectedly" in last, where
                log = last.rsplit("(see ", 1)[1].rstrip(")")
                assert Path(log).is_file(), f"the log the error names is gone: {where}"
        check_nothing_lost(before, out)
        no_processes_left(proc.pid)
        resumed = run_cli(*job_args(mesh, out, 1))
        assert resumed.returncode == 0, f"{where}\nresume: {resumed.stderr}"
        assert dataset_bytes(out) == reference, where
    return seen


def test_ctrl_c_at_random_moments_loses_nothing(mesh, reference, tmp_path):
    seen = run_trials(mesh, reference, tmp_path, "sigint", seed=14)
    assert sum("exit 130" in s for s in seen) >= TRIALS // 2, seen  # most stops land mid-job
    assert any("after a pack" in s and "exit 130" in s for s in seen), seen


def test_a_worker_dying_at_random_moments_loses_nothing(mesh, reference, tmp_path):
    seen = run_trials(mesh, reference, tmp_path, "worker", seed=15)
    assert sum(s.endswith("exit 1") for s in seen) >= TRIALS // 2, seen
