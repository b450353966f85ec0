"""Spreading a job's shards over several Blender sessions: local processes or a Ray cluster.

Workers pull shards from a queue (whoever is free takes the next), render them with
``render.shards.render_shards`` and report progress back; since a shard's bytes depend only on
its sample indices, the dataset is the same whatever ran it. The output directory must be visible to every
worker (on a cluster: a shared filesystem), as for SLURM array tasks.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import queue as queue_mod
import re
import secrets
import socket
import sys
import traceback
from collections.abc import Iterator
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

from synthgen.blender.process import die_with_parent, sigint_ignored
from synthgen.config import RenderConfig
from synthgen.dataset.writer import STATE_DIR
from synthgen.errors import SynthgenError
from synthgen.job.progress import Progress
from synthgen.job.shards import render_shards


def slurm_part() -> tuple[int, int] | None:
    """(index, count) of this SLURM array task, counted from 0 whatever the array's first id."""
    task = os.environ.get("SLURM_ARRAY_TASK_ID")
    count = os.environ.get("SLURM_ARRAY_TASK_COUNT")
    if task is None or count is None:
        return None
    first = int(os.environ.get("SLURM_ARRAY_TASK_MIN", "0"))
    return int(task) - first, int(count)


def _drain(tasks: Any) -> Iterator[int]:
    while True:
        shard = tasks.get()
        if shard is None:
            return
        yield shard


def _process_main(config: RenderConfig, tasks: Any, events: Any, blender: str | None, worker: int) -> None:
    die_with_parent()
    try:
        n = render_shards(
            config,
            _drain(tasks),
            blender,
            reporter=lambda a, r: events.put(("progress", a, r)),
            log_name=f"blender-worker{worker}.log",
        )
        events.put(("done", worker, n))
    except SynthgenError as exc:
        events.put(("error", worker, str(exc)))
    except BaseException:
        events.put(("error", worker, "crashed:\n" + traceback.format_exc()))


def render_on_processes(
    config: RenderConfig, shards: list[int], workers: int, blender: str | None, bar: Progress
) -> int:
    """``workers`` local processes, each with its own Blender session; returns frames rendered."""
    ctx = mp.get_context("spawn")
    tasks, events = ctx.Queue(), ctx.Queue()
    for s in shards:
        tasks.put(s)
    workers = min(workers, len(shards))
    for _ in range(workers):
        tasks.put(None)
    procs = [
        ctx.Process(target=_process_main, args=(config, tasks, events, blender, k), daemon=True) for k in range(workers)
    ]
    with sigint_ignored():  # Ctrl-C is the parent's to handle: it stops every worker
        for p in procs:
            p.start()
    rendered, finished = 0, 0
    try:
        while finished < workers:
            try:
                kind, a, b = events.get(timeout=1.0)
            except queue_mod.Empty:
                dead = [k for k, p in enumerate(procs) if p.exitcode not in (None, 0)]
                if dead:
                    raise SynthgenError(f"render worker {dead[0]} died (exit code {procs[dead[0]].exitcode})") from None
                continue
            if kind == "progress":
                bar.report(a, b)
            elif kind == "done":
                rendered += b
                finished += 1
            else:
                raise SynthgenError(f"render worker {a}: {b}")
    finally:
        for p in procs:
            if p.is_alive():
                p.terminate()
            p.join()
    return rendered


def _ray_task(config: RenderConfig, shard: int, blender: str | None, events: Any) -> int:
    return render_shards(
        config,
        [shard],
        blender,
        reporter=lambda a, r: events.put(("progress", a, r)),
        log_name=f"blender-shard{shard:06d}.log",
    )


def _probe_ray(address: str) -> str:
    """The host:port Ray would connect to for ``address``, checked to accept a connection within 5 s.

    ``ray.init`` keeps retrying an address where nothing listens for minutes; this turns that
    (and ``auto`` finding no cluster, or only the address file of a dead one) into one fast error.
    """
    from ray._private.services import canonicalize_bootstrap_address  # what ray.init itself resolves with

    if "://" in address:  # Ray Client, ray://host:port
        url = urlsplit(address)
        target, host, port = address, url.hostname or "", url.port or 10001
    else:
        try:
            target = canonicalize_bootstrap_address(address) or address
        except (ConnectionError, ValueError) as exc:
            raise SynthgenError(f"cannot connect to Ray at {address!r}: {exc}".splitlines()[0]) from None
        host, _, port_text = target.rpartition(":")
        host, port = host.strip("[]"), int(port_text)
    try:
        socket.create_connection((host, port), timeout=5).close()
    except OSError as exc:
        via = "" if target == address else f" (what {address!r} resolved to)"
        raise SynthgenError(f"no Ray cluster answers at {target}{via}: {exc.strerror or exc}") from None
    return target


def _start_ray(ray: Any, address: str | None, workers: int) -> None:
    """Join the cluster at ``address``, or start a private local Ray of ``workers`` CPUs when it is
    None or ``local`` (as Ray spells it).

    The private instance ignores any cluster on this machine (``ray start --head``, or the address
    file a killed one leaves in /tmp/ray): a job never lands on someone else's cluster unasked. It
    gets a random token of its own (Ray >= 2.59 authenticates local instances) unless
    ``RAY_AUTH_TOKEN`` is set; ``render_on_ray`` restores the environment when it shuts Ray down.
    Joining a cluster uses the token Ray finds (``RAY_AUTH_TOKEN``, ``RAY_AUTH_TOKEN_PATH`` or
    ``~/.ray/auth_token``).
    Failing to start or to connect is one SynthgenError line.
    """
    options: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False, "logging_level": "ERROR"}
    if address in (None, "local"):
        if not os.environ.get("RAY_AUTH_TOKEN"):  # Ray >= 2.59 would write one into ~/.ray, and say so
            os.environ["RAY_AUTH_TOKEN"] = secrets.token_hex(32)
        try:
            ray.init(address="local", num_cpus=workers, **options)
        except (OSError, RuntimeError, ValueError) as exc:
            raise SynthgenError(f"cannot start a local Ray instance: {exc}".splitlines()[0]) from None
        return
    target = _probe_ray(address)
    try:
        ray.init(address=target, **options)
    except (OSError, RuntimeError, ValueError) as exc:
        raise SynthgenError(f"cannot connect to the Ray cluster at {target}: {exc}".splitlines()[0]) from None
    cpus = int(ray.cluster_resources().get("CPU", 0))
    print(f"synthgen: joined the Ray cluster at {target} ({cpus} CPUs)", file=sys.stderr)


def _task_failure(exc: Exception, config: RenderConfig, shard: int) -> SynthgenError:
    """One line for a failed shard: a SynthgenError's own message in full (users act on it); for any
    other crash, where its traceback was written and where Blender's output is."""
    name = f"shard-{shard:06d}"
    cause = getattr(exc, "cause", None)
    if isinstance(cause, SynthgenError):
        return SynthgenError(f"Ray task for {name} failed: {cause}")
    logs = Path(config.out) / STATE_DIR / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    error_log = logs / f"ray-{name}.error.log"
    text = re.sub(r"\x1b\[[0-9;]*m", "", str(exc)).strip()  # Ray colours the task's name
    error_log.write_text(text + "\n")
    what = f"{type(cause).__name__}: {cause}".splitlines()[0] if cause is not None else text.splitlines()[-1]
    blender_log = logs / f"blender-shard{shard:06d}.log"
    also = f"; Blender's output is in {blender_log}" if blender_log.exists() else ""
    return SynthgenError(f"Ray task for {name} crashed ({what}); traceback in {error_log}{also}")


def render_on_ray(
    config: RenderConfig, shards: list[int], workers: int, blender: str | None, address: str | None, bar: Progress
) -> int:
    """One Ray task per shard, on the cluster at ``address`` (else ``RAY_ADDRESS``) or on a private
    local Ray of ``workers`` CPUs; returns frames rendered."""
    try:
        import ray
        from ray.util.queue import Queue
    except ImportError:
        raise SynthgenError("--backend ray needs Ray: pip install 'synthgen[ray]'") from None
    started = not ray.is_initialized()
    token = os.environ.get("RAY_AUTH_TOKEN")
    try:
        if started:
            _start_ray(ray, address or os.environ.get("RAY_ADDRESS") or None, workers)
        events = Queue()
        task = ray.remote(num_cpus=1, max_retries=0)(_ray_task)
        shard_of = {task.remote(config, s, blender, events): s for s in shards}
        pending = list(shard_of)
        rendered = 0
        while pending:
            ready, pending = ray.wait(pending, num_returns=1, timeout=0.5)
            while not events.empty():
                _, a, b = events.get()
                bar.report(a, b)
            for ref in ready:
                try:
                    rendered += ray.get(ref)
                except ray.exceptions.RayError as exc:
                    for other in pending:
                        ray.cancel(other, force=True)
                    raise _task_failure(exc, config, shard_of[ref]) from None
        while not events.empty():
            _, a, b = events.get()
            bar.report(a, b)
        return rendered
    finally:
        if started:
            ray.shutdown()
            if token is None:
                os.environ.pop("RAY_AUTH_TOKEN", None)
            else:
                os.environ["RAY_AUTH_TOKEN"] = token
