"""The check of the ``slow`` mark (tests/slow_check.py), on an inner test run of its own.

Each inner test that is not marked slow is refused before Blender or Ray really starts, so the whole
inner run costs a few seconds: imports, a pose search and one CLI start. That a ``synthgen render``
failing before Blender starts is no render is shown by the fast tier itself (tests/test_cli.py).
"""

from __future__ import annotations

import os
import sys

import pytest

from tests.conftest import DEMO_MESH, REPO
from tests.slow_check import GUARD_DIR, slow_guard

HOW = "but is not marked slow: mark it @pytest.mark.slow"

INNER_CONFTEST = f"""
import subprocess, sys
import pytest

pytest_plugins = ["tests.slow_check"]
DEMO = {str(DEMO_MESH)!r}
TINY = ["--mesh", DEMO, "--n", "1", "--width", "32", "--height", "24", "--device", "cpu", "--quiet"]


@pytest.fixture(scope="session")
def rendered(tmp_path_factory):
    from synthgen.blender.process import WorkerProcess  # what every render session starts

    with WorkerProcess(tmp_path_factory.mktemp("logs") / "blender.log"):
        pass


@pytest.fixture(scope="session")
def blender_ran(tmp_path_factory):
    # A stand-in "blender" (it only exits 0): what the check sees is that one was started.
    fake = tmp_path_factory.mktemp("bin") / "blender"
    fake.write_text("#!/bin/sh\\nexit 0\\n")
    fake.chmod(0o755)
    subprocess.run([str(fake)], check=True)
    return fake
"""

INNER_TESTS = """
import subprocess, sys
import pytest
from conftest import DEMO, TINY


def test_render_in_process(tmp_path):
    from synthgen.config import RenderConfig
    from synthgen.job.run import render

    render(RenderConfig.of(mesh=DEMO, n=1, out=str(tmp_path / "ds"), width=32, height=24, device="cpu"), progress=False)


def test_render_caught_by_the_test(tmp_path):
    from synthgen.blender.process import WorkerProcess

    try:
        WorkerProcess(tmp_path / "blender.log").close()
    except BaseException:
        pass


def test_cli_render(tmp_path):
    done = subprocess.run([sys.executable, "-m", "synthgen.cli", "render", *TINY, "--out", str(tmp_path / "ds")],
                          capture_output=True, text=True)
    assert done.returncode != 0  # refused in the subprocess; the check reports it


def test_shared_fixture_renders_in_setup(rendered):
    pass


@pytest.mark.slow
def test_slow_may_start_blender(blender_ran):
    pass


def test_reuses_a_fixture_that_started_blender(blender_ran):
    pass  # computed for the slow test above: nothing starts now, and it fails all the same


def test_ray_start():
    subprocess.run([sys.executable, "-m", "ray.scripts.scripts", "start", "--head"], check=True)

"""


@pytest.mark.slow  # an inner pytest run of its own: 12 s
def test_the_check_fails_tests_that_start_blender_or_ray_unmarked(pytester, monkeypatch):
    # The inner run keeps its own notes: none of this test's mode and log reach it.
    monkeypatch.delenv(slow_guard.MODE_VAR, raising=False)
    monkeypatch.delenv(slow_guard.LOG_VAR, raising=False)
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]))
    pytester.makeini("[pytest]\nmarkers =\n    slow: slow\n")
    pytester.makeconftest(INNER_CONFTEST)
    pytester.makepyfile(test_inner=INNER_TESTS)
    result = pytester.runpytest_subprocess(
        "-p", "no:cacheprovider", "-p", "no:cov", "-rfEp", "--durations=4", timeout=300
    )
    out = result.stdout.str()
    outcomes = result.parseoutcomes()
    assert (outcomes.get("passed"), outcomes.get("failed"), outcomes.get("errors")) == (1, 4, 2), out
    worker = "starts Blender (the render worker: *synthgen/blender/worker.py *)"
    result.stdout.fnmatch_lines_random(
        [
            f"test_inner.py::test_render_in_process {worker} {HOW}*",
            f"test_inner.py::test_render_caught_by_the_test {worker} {HOW}*",
            f"test_inner.py::test_cli_render {worker} in a subprocess {HOW}*",
            f"test_inner.py::test_shared_fixture_renders_in_setup {worker} {HOW}*",
            "test_inner.py::test_reuses_a_fixture_that_started_blender uses fixture 'blender_ran', which "
            f"starts Blender (a blender binary: */blender), {HOW}*",
            f"test_inner.py::test_ray_start starts Ray (* -m ray.scripts.scripts start --head) {HOW}*",
            "FAILED test_inner.py::test_render_in_process*",
            "FAILED test_inner.py::test_render_caught_by_the_test*",
            "FAILED test_inner.py::test_cli_render*",
            "FAILED test_inner.py::test_ray_start*",
            "ERROR test_inner.py::test_shared_fixture_renders_in_setup*",  # in setup: the fixture renders
            "ERROR test_inner.py::test_reuses_a_fixture_that_started_blender*",
            "PASSED test_inner.py::test_slow_may_start_blender",
        ]
    )
    assert "During handling" not in out and "Traceback" not in out, out  # one line each


def test_training_is_noticed_where_the_loop_starts(tmp_path, monkeypatch):
    """``train`` reaches its loop through ``_train``, wrapped on import (here, in CLI runs and under torchrun)."""
    loop = pytest.importorskip("synthgen.train.loop", reason="the training extra is not installed")
    assert hasattr(loop._train, "__wrapped__")
    log = tmp_path / "notes"
    monkeypatch.setenv(slow_guard.LOG_VAR, str(log))  # notes of this call only, recorded not refused
    monkeypatch.setenv(slow_guard.MODE_VAR, slow_guard.RECORD)
    with pytest.raises(AttributeError):  # the real loop, on no settings at all
        loop._train(*[None] * 9)
    assert log.read_text().split("\t")[:2] == [slow_guard.TRAINING, "synthgen.train.loop.train"]


@pytest.mark.parametrize(
    "argv, what",
    [
        ([sys.executable, str(REPO / "synthgen" / "blender" / "worker.py"), "3", "4"], slow_guard.BLENDER),
        (["/usr/bin/blender", "-b", "--factory-startup"], slow_guard.BLENDER),
        ("blender --version", slow_guard.BLENDER),
        (["/x/ray/core/src/ray/gcs/gcs_server", "--port=0"], slow_guard.RAY),
        ([sys.executable, "-m", "ray.scripts.scripts", "start"], slow_guard.RAY),
        ([sys.executable, "-m", "synthgen.cli", "render", "--n", "3"], None),  # noticed where it starts Blender
        ([sys.executable, "-m", "synthgen", "train"], None),  # noticed where it starts its loop
        (["pgrep", "-f", "blender"], None),
    ],
)
def test_what_counts_as_starting_blender_or_ray(argv, what):
    found = slow_guard.classify(argv)
    assert (found[0] if found else None) == what


def test_subprocesses_load_the_guard():
    assert str(GUARD_DIR) in os.environ["PYTHONPATH"].split(os.pathsep)
    assert os.environ[slow_guard.MODE_VAR] == slow_guard.FORBID  # this test is not marked slow
