"""Many jobs released at the same instant on one new directory: SLURM array parts and plain duplicates.

Each process imports synthgen, says it is ready, and waits on a barrier file; all start when it
appears. Every run must end with the full dataset or a clear one-line refusal, and the dataset
must be the bytes of one clean run: nothing lost, nothing mixed.
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.conftest import REPO, grid_terrain, noise_texture, run_cli, wavy, write_textured_obj

pytestmark = pytest.mark.slow  # render jobs started at once

TRIALS = 6  # each four fresh jobs at once (about 8 s); 12 took 1.8-2.4 min, 20 took 2.7 min
LAUNCHER = """
import os, sys, time
import synthgen.cli, synthgen.job.run  # everything imported before the barrier
ready, go = sys.argv[1], sys.argv[2]
parent = os.getppid()
open(ready, "w").close()
while not os.path.exists(go):
    if os.getppid() != parent:  # the test died before the barrier opened: do not outlive it
        sys.exit(3)
    time.sleep(0.0005)
sys.exit(synthgen.cli.main(sys.argv[3:]))
"""
REFUSAL = "is writing"  # another synthgen job (pid ... on ...) is writing OUT


@pytest.fixture(scope="module")
def mesh(tmp_path_factory) -> Path:
    v, f = grid_terrain(120.0, 25, wavy)
    return write_textured_obj(tmp_path_factory.mktemp("mesh") / "site.obj", v, f, noise_texture(64))


def args(mesh: Path, out: Path) -> list[str]:
    return [
        "render",
        "--mesh",
        str(mesh),
        "--n",
        "6",
        "--shard-size",
        "1",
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
        "--quiet",
    ]


def dataset_bytes(out: Path) -> dict[str, bytes]:
    files = {p.name: p.read_bytes() for p in sorted((out / "shards").iterdir())}
    files["manifest.json"] = (out / "manifest.json").read_bytes()
    return files


def test_four_jobs_at_once_on_a_new_directory(mesh, tmp_path):
    ref = tmp_path / "reference"
    assert run_cli(*args(mesh, ref)).returncode == 0
    reference = dataset_bytes(ref)
    mixes = [["--shard-index", "0", "--num-shards", "2"], ["--shard-index", "1", "--num-shards", "2"], [], []]
    outcomes = []
    for trial in range(TRIALS):
        out = tmp_path / f"trial{trial}" / "ds"  # neither it nor its parent exists yet
        sync = tmp_path / f"sync{trial}"
        sync.mkdir()
        procs = [
            subprocess.Popen(
                [sys.executable, "-c", LAUNCHER, str(sync / f"ready{k}"), str(sync / "go"), *args(mesh, out), *extra],
                cwd=REPO,
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
            )
            for k, extra in enumerate(mixes)
        ]
        try:
            deadline = time.monotonic() + 120
            while not all((sync / f"ready{k}").exists() for k in range(len(procs))):
                assert time.monotonic() < deadline, "a launcher never got ready"
                time.sleep(0.01)
            (sync / "go").touch()
            results = [(p.wait(timeout=300), p.stderr.read()) for p in procs]
        finally:  # whatever failed above, no launcher is left waiting on the barrier or rendering
            for p in procs:
                if p.poll() is None:
                    p.kill()
                p.wait()
                p.stdout.close()
                p.stderr.close()
        for code, err in results:
            where = f"trial {trial}: exit {code}: {err}"
            assert "Traceback" not in err, where
            if code != 0:
                lines = err.strip().splitlines()
                assert code == 1 and len(lines) == 1 and lines[0].startswith("synthgen: error: "), where
                assert REFUSAL in lines[0], where
        outcomes.append(sum(code == 0 for code, _ in results))
        # Whoever finished last wrote the manifest; if none saw the end, merge writes it.
        if not (out / "manifest.json").exists():
            merged = run_cli("merge", str(out))
            assert merged.returncode == 0, f"trial {trial}: {merged.stderr}"
        assert dataset_bytes(out) == reference, f"trial {trial}"
        assert sorted(p.name for p in (out / "shards").iterdir()) == [f"shard-{s:06d}.tar" for s in range(6)]
        assert not list((out / ".synthgen" / "staging").iterdir()), f"trial {trial}: staged leftovers"
    assert min(outcomes) >= 3, outcomes  # both parts and one of the duplicates always ran
