"""Half-finished datasets written by an older synthgen resume with this one, to the bytes of a fresh job.

``tests/fixtures/old_datasets`` holds jobs that synthgen 461ded9 started and that were stopped once their
first shard was packed (killed, Ctrl-C'd, or a SLURM array's first task of two); how they were made and how
to make them again is in ``tests/fixtures/make_old_datasets.py``, and ``jobs.json`` beside them records each
job's command, how it was stopped and what it had left. A dataset resumes only if the settings it recorded
(``.synthgen/settings.json``) are the ones this version derives from the same command, so these tests guard
the recorded settings and the manifest byte for byte, whatever moves inside the package. They use only the
command line (``python -m synthgen``), never the package's modules.

Each fixture is copied and completed with the command that made it (less an array task's
``--shard-index``/``--num-shards``), then:

- it resumes: exit 0 and no refusal, and the shards the old job packed are still the same files (same
  bytes, same inode: not written again);
- ``.synthgen/settings.json`` and ``.synthgen/job.json`` keep the old version's bytes;
- the samples the old job had staged are packed with the old bytes;
- ``synthgen verify`` passes;
- the folder holds the same files, byte for byte, as a fresh job of the same command by this version, except
  the job's own bookkeeping (``NOT_COMPARED``).
"""

from __future__ import annotations

import difflib
import hashlib
import json
import shlex
import shutil
import subprocess
import sys
import tarfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
FIXTURES = REPO / "tests" / "fixtures" / "old_datasets"
RECORD = json.loads((FIXTURES / "jobs.json").read_text())
JOBS: dict[str, dict] = RECORD["jobs"]
# What differs between two runs of one job by design, so is not compared: Blender's log (its timings and temp
# paths), the lock files (empty, or the pid and host of the last job; which exist depends on how the job ran:
# an array task's is lock.part-0-of-2), and temporary files a killed job left in .synthgen/tmp.
NOT_COMPARED = (".synthgen/logs/", ".synthgen/tmp/", ".synthgen/locks/", ".synthgen/lock", ".synthgen/prepare.lock")


def synthgen(*args: str) -> subprocess.CompletedProcess:
    """``python -m synthgen ARGS`` from the repository's root, where the jobs' mesh path (relative) points."""
    return subprocess.run(
        [sys.executable, "-m", "synthgen", *args], cwd=REPO, capture_output=True, text=True, timeout=600
    )


def render(args: str, out: Path) -> subprocess.CompletedProcess:
    return synthgen("render", *shlex.split(args), "--out", str(out), "--quiet")


def text_diff(old: bytes, now: bytes) -> str:
    return "".join(difflib.unified_diff(old.decode().splitlines(True), now.decode().splitlines(True), "old", "now"))


def compared_files(root: Path) -> dict[str, str]:
    """sha256 of every file under ``root`` but the bookkeeping, by path relative to it."""
    found = {}
    for path in sorted(root.rglob("*")):
        rel = path.relative_to(root).as_posix()
        if path.is_file() and not rel.startswith(NOT_COMPARED):
            found[rel] = hashlib.sha256(path.read_bytes()).hexdigest()
    return found


def describe_difference(a: Path, b: Path, rel: str) -> str:
    """A readable account of how one file differs: a diff of JSON text, the members of a tar."""
    if not (a / rel).exists() or not (b / rel).exists():
        return f"{rel}: only in {'the resumed' if (a / rel).exists() else 'the fresh'} dataset"
    if rel.endswith((".json", ".md")):
        lines = difflib.unified_diff(
            (a / rel).read_text().splitlines(), (b / rel).read_text().splitlines(), "resumed", "fresh", lineterm=""
        )
        return f"{rel}:\n" + "\n".join(list(lines)[:60])
    if rel.endswith(".tar"):
        members = [tar_members(a / rel), tar_members(b / rel)]
        differ = sorted(k for k in members[0].keys() | members[1].keys() if members[0].get(k) != members[1].get(k))
        return f"{rel}: members differ: {differ or 'none (the tar headers do)'}"
    return f"{rel}: bytes differ"


def tar_members(path: Path) -> dict[str, bytes]:
    with tarfile.open(path) as tar:
        return {m.name: tar.extractfile(m).read() for m in tar.getmembers() if m.isfile()}  # type: ignore[union-attr]


@pytest.fixture(scope="module")
def fresh(tmp_path_factory):
    """A fresh job of a completing command, rendered by this version once per command (two fixtures share one)."""
    done: dict[str, Path] = {}

    def get(args: str) -> Path:
        if args not in done:
            out = tmp_path_factory.mktemp("fresh") / "ds"
            result = render(args, out)
            assert result.returncode == 0, result.stderr
            done[args] = out
        return done[args]

    return get


def test_the_fixtures_are_old_and_unfinished():
    """What the tests below rest on: each fixture is a job of the old version that stopped part-way."""
    assert RECORD["made_by"]["commit"].startswith("461ded9")
    assert sorted(p.name for p in FIXTURES.iterdir() if p.is_dir()) == sorted(JOBS)
    for name, job in JOBS.items():
        d = FIXTURES / name
        assert not (d / "manifest.json").exists(), f"{name} is finished: there is nothing to resume"
        assert (d / ".synthgen" / "settings.json").exists() and (d / "shards" / "shard-000000.tar").exists(), name
        assert sorted(p.name for p in (d / "shards").iterdir()) == [
            f"shard-{s:06d}.tar" for s in job["state_when_stopped"]["packed"]
        ], name


@pytest.mark.slow  # renders with Blender
@pytest.mark.parametrize("name", sorted(JOBS))
def test_an_old_job_resumes_to_a_fresh_jobs_bytes(name, tmp_path, fresh):
    job = JOBS[name]
    out = tmp_path / name
    shutil.copytree(FIXTURES / name, out)
    state = out / ".synthgen"
    settings, job_record = (state / "settings.json").read_bytes(), (state / "job.json").read_bytes()
    old_shards = {p.name: (p.read_bytes(), p.stat().st_ino, p.stat().st_mtime_ns) for p in (out / "shards").iterdir()}
    staged = {p.name: p.read_bytes() for p in (state / "staging").iterdir()} if (state / "staging").is_dir() else {}
    assert sorted({k.partition(".")[0] for k in staged}) == sorted(
        {k.partition(".")[0] for k in job["state_when_stopped"]["staged"]}
    )

    result = render(job["complete_with"], out)
    assert result.returncode == 0, f"{name} did not resume: {result.stderr}"
    assert "other settings" not in result.stderr and "are replaced" not in result.stderr, result.stderr
    assert (out / "manifest.json").exists()

    for file, old in ((".synthgen/settings.json", settings), (".synthgen/job.json", job_record)):
        now = (out / file).read_bytes()
        assert now == old, f"{file} changed:\n{text_diff(old, now)}"
    for shard, (data, inode, mtime) in old_shards.items():
        now = (out / "shards" / shard).stat()
        assert (out / "shards" / shard).read_bytes() == data, f"the old {shard} changed"
        assert (now.st_ino, now.st_mtime_ns) == (inode, mtime), f"the old {shard} was written again"
    assert not any((state / "staging").iterdir()), "staged files left after the job finished"
    shard_size = json.loads(settings)["settings"]["shard_size"]
    for member, data in staged.items():
        shard = int(member.partition(".")[0]) // shard_size
        assert tar_members(out / "shards" / f"shard-{shard:06d}.tar")[member] == data, f"staged {member} changed"

    checked = synthgen("verify", str(out))
    assert checked.returncode == 0, checked.stdout + checked.stderr

    reference = fresh(job["complete_with"])
    ours, theirs = compared_files(out), compared_files(reference)
    differ = sorted(k for k in ours.keys() | theirs.keys() if ours.get(k) != theirs.get(k))
    assert not differ, "\n".join(describe_difference(out, reference, rel) for rel in differ)
    assert {"manifest.json", "README.md", ".synthgen/settings.json", ".synthgen/job.json"} <= ours.keys()
