"""A worker process (``worker.py``, the only code importing bpy) and its pipe protocol.

The worker is a separate process, so Blender's chatter goes to a log file instead of the user's
terminal, a Blender crash cannot take the job down unexplained, and the same protocol drives the
bpy wheel or a standalone ``blender`` binary. Render sessions and the mesh readers (triangles of
formats only Blender reads) both use it.
"""

from __future__ import annotations

import contextlib
import ctypes
import json
import os
import signal
import subprocess
import sys
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from synthgen.errors import SynthgenError

WORKER_SCRIPT = Path(__file__).with_name("worker.py")


def die_with_parent() -> None:
    """Linux: have the kernel kill this process when its parent dies (even by SIGKILL).

    A killed job must not leave Blender or worker processes writing into the dataset behind it.
    """
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def _worker_child() -> None:
    """In the forked child, before exec: die with the parent, and leave Ctrl-C to the host.

    A terminal's SIGINT reaches the whole process group; the host handles it and closes the
    session in order. An ignored signal stays ignored across exec, so even Blender's start-up
    cannot be cut short into "Blender exited unexpectedly".
    """
    die_with_parent()
    signal.signal(signal.SIGINT, signal.SIG_IGN)


@contextlib.contextmanager
def sigint_ignored() -> Iterator[None]:
    """Processes started inside this block ignore SIGINT from their first instruction on (the
    main thread only can change handlers; elsewhere this does nothing)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def worker_command(blender: str | None, req_fd: int, resp_fd: int) -> list[str]:
    """How to start a worker: with this Python's bpy wheel, or with a standalone Blender binary."""
    if blender is None:
        return [sys.executable, str(WORKER_SCRIPT), str(req_fd), str(resp_fd)]
    return [
        blender,
        "-b",
        "--factory-startup",
        "--python-exit-code",
        "1",
        "-P",
        str(WORKER_SCRIPT),
        "--",
        str(req_fd),
        str(resp_fd),
    ]


class WorkerProcess:
    """A worker process (``worker.py`` in the bpy wheel's Python or in a Blender binary): JSON requests
    on one pipe, one JSON answer each on another, Blender's own output into ``log_path``."""

    def __init__(self, log_path: Path, blender: str | None = None) -> None:
        self.log_path = log_path
        log_path.parent.mkdir(parents=True, exist_ok=True)
        req_r, req_w = os.pipe()
        resp_r, resp_w = os.pipe()
        env = dict(os.environ)
        env.setdefault("PYTHONUNBUFFERED", "1")
        self._log = open(log_path, "ab")
        try:
            self._proc = subprocess.Popen(
                worker_command(blender, req_r, resp_w),
                stdin=subprocess.DEVNULL,
                stdout=self._log,
                stderr=subprocess.STDOUT,
                pass_fds=(req_r, resp_w),
                env=env,
                preexec_fn=_worker_child,
            )
        except OSError as exc:
            for fd in (req_w, resp_r):
                os.close(fd)
            self._log.close()
            raise SynthgenError(f"cannot start Blender ({blender or sys.executable}): {exc}") from None
        finally:
            os.close(req_r)
            os.close(resp_w)
        self._requests = os.fdopen(req_w, "w", encoding="utf-8", buffering=1)
        self._responses = os.fdopen(resp_r, "r", encoding="utf-8")

    def send(self, request: dict[str, Any]) -> None:
        try:
            self._requests.write(json.dumps(request) + "\n")
            self._requests.flush()
        except BrokenPipeError:
            self._fail("Blender exited unexpectedly")

    def answer(self) -> dict[str, Any]:
        line = self._responses.readline()
        if not line:
            self._fail("Blender exited unexpectedly")
        answer = json.loads(line)
        if not answer.get("ok"):
            self._fail(f"Blender failed: {answer.get('error')}")
        return answer

    def call(self, request: dict[str, Any]) -> dict[str, Any]:
        self.send(request)
        return self.answer()

    def _fail(self, message: str) -> None:
        self.close()
        raise SynthgenError(f"{message} (see {self.log_path})")

    def close(self) -> None:
        if self._proc.poll() is None:
            try:
                self._requests.write(json.dumps({"op": "quit"}) + "\n")
                self._requests.flush()
            except (BrokenPipeError, ValueError):
                pass
        for f in (self._requests, self._responses):
            try:
                f.close()
            except (BrokenPipeError, OSError):
                pass
        try:
            self._proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            self._proc.wait()
        self._log.close()

    def __enter__(self) -> WorkerProcess:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
