"""Notices what only a test marked ``slow`` may do: start Blender, start Ray, train a model.

Test-only code, in no package: the pytest process imports it (``tests/slow_check.py``), and so does
every Python subprocess the tests start, through ``sitecustomize.py`` beside it on ``PYTHONPATH``.
A ``synthgen render`` CLI subprocess, its ``--workers`` processes and a ``python -m synthgen train``
are then noticed where they really start Blender or train, not guessed from their command line (a
``synthgen render`` that fails on a bad setting starts no Blender and is a fast test).

What counts, in any process:

- Blender: a process started on synthgen's render worker (``synthgen/blender/worker.py``, the bpy
  wheel's worker of every render session and mesh export) or a ``blender*`` binary; ``import bpy``.
- Ray: ``ray.init``, a Ray daemon (``gcs_server``, ``raylet``), ``ray start``.
- training: ``synthgen.train.loop.train`` reaching its training loop.

Each process reads its mode from ``SYNTHGEN_TEST_TIER`` when something happens: ``forbid`` notes it
and refuses (raises before the process starts or the loop runs), ``record`` notes it and lets it run,
anything else does nothing. A note is one line ``<what>\\t<detail>\\t<pid>`` appended to the file named
by ``SYNTHGEN_TEST_TIER_LOG``, whichever process wrote it.
"""

from __future__ import annotations

import functools
import importlib.abc
import importlib.machinery
import os
import shlex
import subprocess
import sys
from collections.abc import Callable
from typing import Any

MODE_VAR = "SYNTHGEN_TEST_TIER"
LOG_VAR = "SYNTHGEN_TEST_TIER_LOG"
FORBID, RECORD = "forbid", "record"
BLENDER, RAY, TRAINING = "starts Blender", "starts Ray", "trains a model"

WORKER_SCRIPT = os.path.join("synthgen", "blender", "worker.py")
RAY_DAEMONS = {"gcs_server", "raylet", "plasma_store", "ray"}


class NotMarkedSlow(RuntimeError):
    """Raised where a process that is not allowed to starts Blender, Ray or training."""


def _raise(what: str, detail: str) -> None:
    raise NotMarkedSlow(f"{what} ({detail}) in a test not marked slow")


# What ``forbid`` calls after the note: the pytest plugin swaps in a one-line pytest failure.
refuse: Callable[[str, str], None] = _raise


def mode() -> str | None:
    return os.environ.get(MODE_VAR)


def notice(what: str, detail: str) -> None:
    """Note ``what`` happened in this process; in ``forbid`` mode, refuse it."""
    current = mode()
    if current not in (FORBID, RECORD):
        return
    log = os.environ.get(LOG_VAR)
    if log:
        line = "\t".join(part.replace("\t", " ").replace("\n", " ") for part in (what, detail, str(os.getpid())))
        line += "\n"
        with open(log, "a", encoding="utf-8") as f:  # one short append per line: processes do not interleave
            f.write(line)
    if current == FORBID:
        refuse(what, detail)


def classify(args: Any) -> tuple[str, str] | None:
    """What starting a process on ``args`` (as ``subprocess.Popen`` takes them) counts as, or None."""
    if isinstance(args, (str, bytes, os.PathLike)):
        text = os.fsdecode(args)
        try:
            argv = shlex.split(text)
        except ValueError:
            argv = text.split()
    else:
        argv = [os.fsdecode(a) for a in args]
    if not argv:
        return None
    name = os.path.basename(argv[0])
    command = shlex.join(argv)
    if len(command) > 160:
        command = command[:157] + "..."
    if any(a.endswith(WORKER_SCRIPT) for a in argv):
        return BLENDER, f"the render worker: {command}"
    if name.startswith("blender"):
        return BLENDER, f"a blender binary: {command}"
    if name in RAY_DAEMONS or "ray.scripts.scripts" in argv:
        return RAY, command
    return None


_original_popen_init = subprocess.Popen.__init__


def _guarded_popen_init(self: subprocess.Popen, args: Any, *rest: Any, **kwargs: Any) -> None:
    found = classify(args)
    if found is not None:
        notice(*found)
    env = kwargs.get("env")
    if env is not None and mode() is not None:  # a test's own environment: the child watches itself all the same
        kwargs["env"] = _watched_env(env)
    _original_popen_init(self, args, *rest, **kwargs)


def _watched_env(env: Any) -> dict[Any, Any]:
    """``env`` with this process's mode, log and guard folder (first on PYTHONPATH) added."""
    env = dict(env)
    bytes_keys = any(isinstance(k, bytes) for k in env)
    for name in (MODE_VAR, LOG_VAR):
        if name in os.environ:
            env[os.fsencode(name) if bytes_keys else name] = (
                os.fsencode(os.environ[name]) if bytes_keys else os.environ[name]
            )
    key = b"PYTHONPATH" if bytes_keys else "PYTHONPATH"
    here = os.path.dirname(os.path.abspath(__file__))
    paths = os.fsdecode(env.get(key, "")).split(os.pathsep) if env.get(key) else []
    if here not in paths:
        joined = os.pathsep.join([here, *paths])
        env[key] = os.fsencode(joined) if bytes_keys else joined
    return env


def _noticing(what: str, detail: str) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """A wrapper of a function that notices ``what`` before it runs (same name, so pickled the same)."""

    def wrap(original: Callable[..., Any]) -> Callable[..., Any]:
        @functools.wraps(original)
        def noticing(*args: Any, **kwargs: Any) -> Any:
            notice(what, detail)
            return original(*args, **kwargs)

        return noticing

    return wrap


# Modules whose functions are wrapped once imported: name -> (attribute, wrapper).
_WRAP: dict[str, tuple[str, Callable[[Callable[..., Any]], Callable[..., Any]]]] = {
    "synthgen.train.loop": ("_train", _noticing(TRAINING, "synthgen.train.loop.train")),  # train()'s loop
    "ray": ("init", _noticing(RAY, "ray.init")),
}


def _wrap(module: Any) -> None:
    attr, wrapper = _WRAP[module.__name__]
    original = getattr(module, attr, None)
    if original is not None and not hasattr(original, "__wrapped__"):
        setattr(module, attr, wrapper(original))


class _WrappingLoader(importlib.abc.Loader):
    """Runs the module as its own loader would, then wraps the function ``_WRAP`` names."""

    def __init__(self, loader: importlib.abc.Loader) -> None:
        self._loader = loader

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> Any:
        return self._loader.create_module(spec)

    def exec_module(self, module: Any) -> None:
        self._loader.exec_module(module)
        _wrap(module)

    def __getattr__(self, name: str) -> Any:  # get_source, get_filename, ...: tracebacks still show source
        return getattr(self._loader, name)


class _Finder(importlib.abc.MetaPathFinder):
    """Notes ``import bpy``; hands out the modules of ``_WRAP`` through a wrapping loader."""

    def find_spec(self, fullname: str, path: Any, target: Any = None) -> importlib.machinery.ModuleSpec | None:
        if fullname == "bpy":
            notice(BLENDER, "import bpy")
            return None
        if fullname not in _WRAP:
            return None
        for finder in sys.meta_path:
            if finder is self or not hasattr(finder, "find_spec"):
                continue
            spec = finder.find_spec(fullname, path, target)
            if spec is not None:
                if spec.loader is not None and hasattr(spec.loader, "exec_module"):
                    spec.loader = _WrappingLoader(spec.loader)
                return spec
        return None


_FINDER = _Finder()


def install() -> None:
    """Watch this process (idempotent); modules of ``_WRAP`` imported already are wrapped now."""
    if subprocess.Popen.__init__ is not _guarded_popen_init:
        subprocess.Popen.__init__ = _guarded_popen_init  # type: ignore[method-assign]
    if _FINDER not in sys.meta_path:
        sys.meta_path.insert(0, _FINDER)
    for name in _WRAP:
        if name in sys.modules:
            _wrap(sys.modules[name])


def uninstall() -> None:
    """Stop watching new processes and imports (wrapped functions stay wrapped, and idle without a mode)."""
    subprocess.Popen.__init__ = _original_popen_init  # type: ignore[method-assign]
    if _FINDER in sys.meta_path:
        sys.meta_path.remove(_FINDER)
