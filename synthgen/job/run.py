"""The main job: config -> mesh -> poses -> rendered frames -> shards -> manifest.

``render(config)`` is the typed Python API behind ``synthgen render``. The unit of work is a
shard (``synthgen.job.shards``); ``synthgen.job.parallel`` spreads shards over local processes or
a Ray cluster, and ``Part`` selects a SLURM array task's share. It is resumable: samples already
staged or packed are kept, and since sample i depends only on (seed, i), finishing a job later,
or with another number of workers, gives the bytes an uninterrupted single-process run would
have written. Nothing a job has written is ever deleted, whatever stops it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from synthgen.config import RenderConfig, checked
from synthgen.dataset.lock import OutputLock
from synthgen.dataset.writer import DatasetWriter
from synthgen.errors import SynthgenError
from synthgen.job import parallel
from synthgen.job.output import Part, finalize, open_output, output_error, prepare_output
from synthgen.job.progress import Progress
from synthgen.job.shards import render_shards
from synthgen.mesh.load import load_mesh
from synthgen.poses.gsd import texel_footprints
from synthgen.poses.source import configured
from synthgen.poses.stills import pose_check_mesh


@dataclass(frozen=True)
class RenderSummary:
    """What a call of ``render`` did; ``manifest`` and ``stats`` are None while other parts are unfinished."""

    out: Path
    num_samples: int
    rendered_now: int
    stats: dict[str, Any] | None
    seconds: float
    manifest: dict[str, Any] | None = field(repr=False)


def render(
    config: RenderConfig,
    progress: bool = True,
    blender: str | None = None,
    workers: int = 1,
    backend: str = "local",
    ray_address: str | None = None,
    part: Part = Part(),
) -> RenderSummary:
    """Render (or finish rendering) the dataset ``config`` describes; returns what was written.

    ``workers`` Blender sessions run at once (processes here, or Ray tasks with ``backend="ray"``);
    ``part`` restricts the job to one SLURM array task's shards. The manifest is written when the
    last shard is done, by whichever part finishes it (or later by ``synthgen merge``).
    """
    t0 = time.monotonic()
    if workers < 1:
        raise SynthgenError(f"--workers must be at least 1, got {workers}")
    if backend not in ("local", "ray"):
        raise SynthgenError(f"--backend must be local or ray, got {backend!r}")
    config.validate()
    mesh = load_mesh(config.mesh, config.up_axis)
    config = checked(configured(config, mesh))
    if config.search.max_blur is not None:
        texel_footprints(config, mesh)  # a mesh without a texture: one line, before anything is written
    # The sensors that prepare on the mesh (a table per face, cached for every worker): an input that does not
    # fit the mesh is one line, before anything is written.
    config.rig().on_mesh(mesh, config)
    out = Path(config.out)
    state = open_output(out)
    in_process = backend == "local" and workers == 1
    rendered = 0
    with OutputLock(state / part.lock_name, part.describe(out)) as lock:
        prepare_output(config, mesh, out, lock.path)
        if not in_process:
            pose_check_mesh(mesh)  # a huge mesh's proxy is decimated once here, not by every worker at once
        own_mesh = mesh if in_process else None  # other processes load their own: don't hold a copy here
        del mesh
        try:
            writer = DatasetWriter(out, config.n, config.output.shard_size)
            writer.pack_ready()
        except OSError as exc:
            raise output_error(exc, out) from None
        mine = part.shards(len(writer.ranges))
        shards = [s for s in mine if not writer.is_packed(s)]
        left = sum(1 for s in shards for i in writer.ranges[s] if not writer.is_staged(i))
        total = sum(len(writer.ranges[s]) for s in mine)
        bar = Progress(total, initial=total - left, enabled=progress)
        try:
            if left and backend == "ray":
                rendered = parallel.render_on_ray(config, shards, workers, blender, ray_address, bar)
            elif left and not in_process:
                rendered = parallel.render_on_processes(config, shards, workers, blender, bar)
            elif left:
                rendered = render_shards(config, shards, blender, reporter=bar.report, mesh=own_mesh)
        finally:
            bar.close()
        done = all(writer.is_packed(s) for s in range(len(writer.ranges)))
        manifest = finalize(out) if done else None
    return RenderSummary(
        out, config.n, rendered, manifest["stats"] if manifest else None, time.monotonic() - t0, manifest
    )
