"""--backend ray against real Ray: private instance or joined cluster, clear errors, failing tasks.

Every test runs Ray under its own RAY_TMPDIR (a fresh short directory), so its sessions, its
address file and its processes are its own: the fixture kills exactly those processes (found by
that variable in their environment) and fails if any survive. Nobody else's Ray is touched.
"""

from __future__ import annotations

import os
import re
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from synthgen.job.run import render
from tests.conftest import RAY_AT_EVERYONES_NICENESS, REPO
from tests.test_scale import config, dataset_bytes

pytest.importorskip("ray")

# Ray: every test but test_nothing_listening_is_one_fast_line starts a Ray instance, and that one
# imports Ray in five CLI runs (about 25 s on 2 cores).
pytestmark = pytest.mark.slow

N6 = [
    "--mesh",
    str(REPO / "meshes" / "demo_terrain.obj"),
    "--n",
    "6",
    "--shard-size",
    "3",
    "--width",
    "64",
    "--height",
    "48",
    "--device",
    "cpu",
]
RAY = ["--backend", "ray", "--workers", "2"]


def ray_processes(tmpdir: str) -> list[int]:
    """Pids of live processes started with RAY_TMPDIR=tmpdir: this test's Ray, no one else's."""
    needle = f"RAY_TMPDIR={tmpdir}".encode()
    pids = []
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit() or int(proc.name) == os.getpid():
            continue
        try:
            env = (proc / "environ").read_bytes()
        except OSError:  # gone, or a zombie
            continue
        if needle in env.split(b"\0"):
            pids.append(int(proc.name))
    return pids


def kill_ray(tmpdir: str) -> None:
    """SIGKILL this test's Ray processes by pid (``ray stop`` would stop every Ray on the machine)."""
    deadline = time.monotonic() + 20
    while (pids := ray_processes(tmpdir)) and time.monotonic() < deadline:
        for pid in pids:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        time.sleep(0.2)


@pytest.fixture
def ray_env():
    """Environment for synthgen and ``ray start`` with a private Ray temp dir, cleaned up afterwards."""
    tmp = tempfile.mkdtemp(prefix="sgray-", dir="/tmp")  # short: Ray's socket paths must fit 107 bytes
    home = Path(tmp) / "home"  # Ray >= 2.59 keeps its token in ~/.ray: a home of the test's own
    home.mkdir()
    env = {**os.environ, "RAY_TMPDIR": tmp, "RAY_USAGE_STATS_ENABLED": "0", "PYTHONPATH": str(REPO), "HOME": str(home)}
    env.update(RAY_AT_EVERYONES_NICENESS)
    for name in ("RAY_ADDRESS", "RAY_AUTH_TOKEN", "RAY_AUTH_TOKEN_PATH"):
        env.pop(name, None)
    yield env
    kill_ray(tmp)
    leftover = ray_processes(tmp)
    shutil.rmtree(tmp, ignore_errors=True)
    assert not leftover, f"Ray processes left running: {leftover}"


def cli(env: dict[str, str], *args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "synthgen.cli", "render", *args, "--quiet"],
        capture_output=True,
        text=True,
        cwd=REPO,
        env=env,
        timeout=300,
    )


def start_cluster(env: dict[str, str]) -> int:
    """``ray start --head`` of 2 CPUs on a free port; returns the port. The cluster's token goes into
    ``env`` (Ray >= 2.61 authenticates every cluster), as a user puts it on every node and client."""
    env["RAY_AUTH_TOKEN"] = secrets.token_hex(32)
    with socket.socket() as s:
        s.bind(("", 0))
        port = s.getsockname()[1]
    started = subprocess.run(
        [
            sys.executable,
            "-m",
            "ray.scripts.scripts",
            "start",
            "--head",
            "--num-cpus",
            "2",
            "--port",
            str(port),
            "--include-dashboard=false",
            "--disable-usage-stats",
        ],
        capture_output=True,
        text=True,
        env=env,
        cwd=REPO,
        timeout=120,
    )
    assert started.returncode == 0, started.stderr
    return port


@pytest.fixture(scope="module")
def clean6(tmp_path_factory) -> dict[str, bytes]:
    """The bytes of a single-process run of the same 6-sample job."""
    out = tmp_path_factory.mktemp("clean6") / "ds"
    render(config(out, n=6), progress=False)
    return dataset_bytes(out)


def test_private_instance_beside_a_running_cluster_and_auto_joins_it(clean6, ray_env, tmp_path):
    port = start_cluster(ray_env)
    # No --ray-address: a private instance, although Ray would find the running cluster.
    private = cli(ray_env, *N6, *RAY, "--out", str(tmp_path / "private"))
    assert private.returncode == 0, private.stderr
    assert "joined" not in private.stderr
    assert dataset_bytes(tmp_path / "private") == clean6
    joined = cli(ray_env, *N6, *RAY, "--ray-address", "auto", "--out", str(tmp_path / "joined"))
    assert joined.returncode == 0, joined.stderr
    joined_line = rf"^synthgen: joined the Ray cluster at \S+:{port} \(2 CPUs\)$"
    assert re.search(joined_line, joined.stderr, re.M), joined.stderr
    assert dataset_bytes(tmp_path / "joined") == clean6


def test_address_file_of_a_killed_cluster(clean6, ray_env, tmp_path):
    port = start_cluster(ray_env)
    kill_ray(ray_env["RAY_TMPDIR"])
    address_file = Path(ray_env["RAY_TMPDIR"]) / "ray" / "ray_current_cluster"
    assert address_file.read_text().strip().endswith(f":{port}")  # left behind by the dead cluster
    result = cli(ray_env, *N6, *RAY, "--out", str(tmp_path / "ds"))
    assert result.returncode == 0, result.stderr
    assert dataset_bytes(tmp_path / "ds") == clean6
    local = cli(ray_env, *N6, *RAY, "--ray-address", "local", "--out", str(tmp_path / "local"))  # Ray's name for it
    assert local.returncode == 0, local.stderr
    assert dataset_bytes(tmp_path / "local") == clean6
    others = subprocess.run(["pgrep", "-f", "gcs_server"], capture_output=True, text=True).stdout.split()
    if not others:  # with no live cluster on the machine, "auto" means the address file's dead one
        t0 = time.monotonic()
        auto = cli(ray_env, *N6, *RAY, "--ray-address", "auto", "--out", str(tmp_path / "auto"))
        assert auto.returncode == 1
        assert re.fullmatch(
            rf"synthgen: error: no Ray cluster answers at \S+:{port} \(what 'auto' resolved to\): "
            r"Connection refused\n",
            auto.stderr,
        ), auto.stderr
        assert time.monotonic() - t0 < 30


def test_nothing_listening_is_one_fast_line(ray_env, tmp_path):
    expected = (
        r"synthgen: error: no Ray cluster answers at (\S+:1 \(what '127.0.0.1:1' resolved to\)|"
        r"ray://127\.0\.0\.1:1): Connection refused\n"
    )
    for env, flag in (
        (ray_env, ["--ray-address", "127.0.0.1:1"]),
        ({**ray_env, "RAY_ADDRESS": "127.0.0.1:1"}, []),
        (ray_env, ["--ray-address", "ray://127.0.0.1:1"]),
    ):  # Ray Client
        t0 = time.monotonic()
        result = cli(env, *N6, *RAY, *flag, "--out", str(tmp_path / "ds"))
        assert result.returncode == 1
        assert re.fullmatch(expected, result.stderr), result.stderr  # Ray alone retries for minutes
        assert time.monotonic() - t0 < 30
    if not subprocess.run(["pgrep", "-f", "gcs_server"], capture_output=True).stdout:  # no Ray head on this machine
        auto = cli(ray_env, *N6, *RAY, "--ray-address", "auto", "--out", str(tmp_path / "ds"))
        assert auto.returncode == 1
        assert (
            auto.stderr.startswith(
                "synthgen: error: cannot connect to Ray at 'auto': Could not find any running Ray instance."
            )
            and auto.stderr.count("\n") == 1
        ), auto.stderr


def fake_blender(path: Path, body: str) -> str:
    path.write_text(f"#!{sys.executable}\nimport os, sys\n{body}\n")
    path.chmod(0o755)
    return str(path)


def test_failing_task_names_its_shard_and_blender_log(ray_env, tmp_path):
    blender = fake_blender(tmp_path / "blender", 'print("fake-blender: not Blender")\nsys.exit(1)')
    out = tmp_path / "ds"
    result = cli(ray_env, *N6, *RAY, "--blender", blender, "--out", str(out))
    assert result.returncode == 1
    m = re.fullmatch(
        r"synthgen: error: Ray task for shard-(\d{6}) failed: Blender exited unexpectedly "
        rf"\(see {re.escape(str(out))}/\.synthgen/logs/blender-shard(\d{{6}})\.log\)\n",
        result.stderr,
    )
    assert m and m[1] == m[2], result.stderr  # the whole of stderr: nothing from Ray about tokens
    assert not (Path(ray_env["HOME"]) / ".ray").exists()  # the private instance's token stays in the job
    assert "fake-blender: not Blender" in (out / ".synthgen" / "logs" / f"blender-shard{m[1]}.log").read_text()


def test_crashing_task_keeps_its_traceback(ray_env, tmp_path):
    # Answers the render request with garbage: the host's JSON decoding crashes inside the task.
    blender = fake_blender(
        tmp_path / "blender", 'print("fake-blender: answering garbage")\nos.write(int(sys.argv[-1]), b"garbage\\n")'
    )
    out = tmp_path / "ds"
    result = cli(ray_env, *N6, *RAY, "--blender", blender, "--out", str(out))
    assert result.returncode == 1
    logs = out / ".synthgen" / "logs"
    at = re.escape(str(logs))
    m = re.fullmatch(
        r"synthgen: error: Ray task for shard-(\d{6}) crashed \(JSONDecodeError: Expecting value: "
        rf"line 1 column 1 \(char 0\)\); traceback in {at}/ray-shard-(\d{{6}})\.error\.log; "
        rf"Blender's output is in {at}/blender-shard(\d{{6}})\.log\n",
        result.stderr,
    )
    assert m and m[1] == m[2] == m[3], result.stderr
    trace = (logs / f"ray-shard-{m[1]}.error.log").read_text()
    assert "synthgen/blender/process.py" in trace and "in answer" in trace
    assert trace.rstrip().endswith("json.decoder.JSONDecodeError: Expecting value: line 1 column 1 (char 0)")
    assert "fake-blender: answering garbage" in (logs / f"blender-shard{m[1]}.log").read_text()
