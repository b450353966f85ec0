"""Rendering a list of shards in one Blender session: the unit of work every backend runs.

Any process that sees the output directory can run it: the job itself, a local worker, a Ray
task, a SLURM task. Since a shard's bytes depend only on its sample indices, whoever renders it
writes the same bytes.
"""

from __future__ import annotations

import itertools
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path

from synthgen.camera.rig import RigCamera
from synthgen.camera.rolling import RollingShutter
from synthgen.config import RenderConfig, effects_of, intrinsics_of
from synthgen.dataset.writer import DatasetWriter
from synthgen.job.output import output_error
from synthgen.mesh import warn_all
from synthgen.mesh.load import Mesh, load_mesh
from synthgen.poses.source import pose_source
from synthgen.render.session import BlenderSession, Frame, SceneSpec, View

IN_FLIGHT = 2  # frames queued in Blender at once: the host prepares one while Blender renders one

Reporter = Callable[[int, int], None]  # (newly accepted, newly rejected) frames


def scene_spec(config: RenderConfig, mesh: Mesh, faces: bool = False, cameras: tuple[RigCamera, ...] = ()) -> SceneSpec:
    """What the Blender worker builds; ``faces``: each pixel's polygon too (``Rig.needs_faces``); ``cameras``: a
    rig's other cameras, rendered beside the job's (``Rig.cameras``)."""
    blender_mesh, blender_matrix = mesh.blender_source
    return SceneSpec(
        str(blender_mesh),
        blender_matrix,
        intrinsics_of(config),
        config.render.shading,
        config.render.samples,
        config.render.device,
        config.seed,
        normals="normal" in config.output.outputs,
        custom_camera=RollingShutter.of(effects_of(config), config.seed) is not None,
        faces=faces,
        cameras=cameras,
        mesh_sha256=mesh.sha256,
    )


def session_of(config: RenderConfig, spec: SceneSpec, log_path: Path, blender: str | None) -> BlenderSession:
    """The job's renderer: a Blender process (Cycles), or the host's own (``--renderer host``)."""
    if config.render.renderer == "host":
        from synthgen.render.host import HostSession

        return HostSession(spec)  # type: ignore[return-value]  # the session's part, without a process
    return BlenderSession(spec, log_path, blender)


class StartingSession:
    """The job's renderer on its way: the host's is made on a thread from now on (its surface and BVH while
    the first pose is found: Embree's build and NumPy leave the interpreter free), Blender's when asked (its
    process starts once a pose is found, so a hopeless mesh fails before Blender starts)."""

    def __init__(self, config: RenderConfig, spec: SceneSpec, log_path: Path, blender: str | None) -> None:
        self._make = lambda: session_of(config, spec, log_path, blender)
        self._made: Future[BlenderSession] | None = None
        if config.render.renderer == "host":
            pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="synthgen-host-start")
            self._made = pool.submit(self._make)
            pool.shutdown(wait=False)

    def session(self) -> BlenderSession:
        return self._make() if self._made is None else self._made.result()

    def discard(self) -> None:
        """Close a session made early that the job will not use (nothing to render, or the first pose failed)."""
        if self._made is not None and self._made.exception() is None:
            self._made.result().close()


def render_shards(
    config: RenderConfig,
    shards: Iterable[int],
    blender: str | None = None,
    reporter: Reporter | None = None,
    log_name: str = "blender.log",
    mesh: Mesh | None = None,
) -> int:
    """Render the missing samples of ``shards`` in one Blender session, packing each shard when complete.

    ``shards`` may be a lazy iterator (a work queue); ``mesh`` saves loading it again in the
    process that already has it. Returns the frames rendered.
    """
    out = Path(config.out)
    mesh = mesh or load_mesh(config.mesh, config.up_axis)
    rig = config.rig().on_mesh(mesh, config)  # the job's sensors, built once for its sources
    spec = scene_spec(config, mesh, rig.needs_faces, rig.cameras)
    source = pose_source(config, mesh, rig)
    del mesh  # the pose checks keep what they need
    try:
        writer = DatasetWriter(out, config.n, config.output.shard_size)
    except OSError as exc:
        raise output_error(exc, out) from None
    report = reporter or (lambda accepted, rejected: None)
    # Lazy: a shard another process packed in the meantime is skipped when its turn comes. A unit (a
    # sample, or a sequence whole) is rendered again unless all of it is staged.
    todo: Iterator[int] = (
        i
        for s in shards
        if not writer.is_packed(s)
        for unit in source.units(writer.ranges[s])
        if not all(writer.is_staged(i) for i in unit)
        for i in unit
    )

    def submit_next(session: BlenderSession | None) -> View | None:
        i = next(todo, None)
        if i is None:
            return None
        before = source.rejected
        pose = source.first(i)
        report(0, source.rejected - before)
        if session is not None:
            session.submit(pose, source.row_poses(pose))
        return pose

    def store(encode: Callable[[Frame], dict[int, dict[str, bytes]]], frame: Frame) -> None:
        """Encode, stage and (when its shard is complete) pack what a frame gives: on the writer thread."""
        for index, members in encode(frame).items():
            writer.stage(index, members)
            writer.pack(writer.shard_of(index))

    upcoming = next(todo, None)
    if upcoming is None:  # all of it rendered already: no renderer to start
        return 0
    todo = itertools.chain([upcoming], todo)
    starting = StartingSession(config, spec, writer.state_dir / "logs" / log_name, blender)
    try:
        first = submit_next(None)  # a hopeless mesh fails here, before Blender starts
    except BaseException:
        starting.discard()
        raise
    if first is None:
        starting.discard()
        return 0
    stored: deque[Future] = deque()
    rendered = 0

    def settle(pending: int) -> None:
        """Collect finished writes (raising the first error), waiting until at most ``pending`` are left."""
        nonlocal rendered
        while stored and (len(stored) > pending or stored[0].done()):
            stored.popleft().result()
            rendered += 1
            report(1, 0)

    try:
        # Encoding and writing run on a thread of their own while the main thread keeps Blender
        # fed: Blender renders the next frame meanwhile instead of waiting for the host.
        with (
            ThreadPoolExecutor(max_workers=1, thread_name_prefix="synthgen-writer") as pool,
            starting.session() as session,
        ):
            warn_all(session.info.get("warnings", []))
            rig.check_session(session.info)
            session.submit(first, source.row_poses(first))
            while session.pending:
                while session.pending < IN_FLIGHT and submit_next(session) is not None:
                    pass
                pose, frame = session.receive()
                before = source.rejected
                again = source.redo(pose, frame)
                if again is not None:
                    session.submit(again, source.row_poses(again))
                    report(0, source.rejected - before)
                    continue
                stored.append(pool.submit(store, source.encoder(pose), frame))
                settle(IN_FLIGHT)
            settle(0)
    except OSError as exc:
        raise output_error(exc, out) from None
    return rendered
