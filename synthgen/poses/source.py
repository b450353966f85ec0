"""Where a job's poses come from, behind one small interface: the random search over the site, the
calibrated shots of a real flight, or planned flights through time (sequences). The shard loop
renders whatever the source gives.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any, Protocol, TypeVar

import numpy as np

from synthgen.config import TRAJECTORIES, RenderConfig
from synthgen.mesh.load import Mesh
from synthgen.poses import twin
from synthgen.poses.sequence import SequenceSource, replay_configured
from synthgen.poses.stills import PoseSearch
from synthgen.render.session import Frame, View
from synthgen.sensors.rig import Rig

P = TypeVar("P", bound=View)


class PoseSource(Protocol[P]):
    @property
    def rejected(self) -> int:
        """Poses turned down so far (before or after rendering), for the progress bar."""

    def units(self, indices: range) -> Iterator[range]:
        """``indices`` in the groups rendered together: a sample alone, or a sequence whole."""

    def first(self, index: int) -> P:
        """The first pose to render for sample ``index``."""

    def row_poses(self, pose: P) -> np.ndarray | None:
        """A rolling shutter's rows of ``pose``'s render, (H, 4, 4) ``T_ref_from_row`` (``synthgen.camera.rolling``);
        None: every row at the pose (a global shutter, or a camera that does not move)."""

    def redo(self, pose: P, frame: Frame) -> P | None:
        """None to keep ``frame``; else the pose to render for that sample instead."""

    def encoder(self, pose: P) -> Callable[[Frame], dict[int, dict[str, bytes]]]:
        """Called once a frame is kept: what turns it into samples' members by index (run on the writer
        thread, frames in the order they were submitted). A frame gives its own sample, or none yet and
        more later (a sequence's frame waits for the next, which its flow needs)."""


def configured(config: RenderConfig, mesh: Mesh) -> RenderConfig:
    """The job's settings completed by its source (a flight's camera and shot count, a replay's frames)."""
    if config.twin.poses:
        return twin.configured(config, mesh)
    if config.sequence.trajectory and config.sequence.trajectory not in TRAJECTORIES:
        # A pose file or flight log: without --frames, its span's frames at --rate; then plan every sequence
        # now, so that a bad file (a missing topic, times running backwards, a flight off the mesh) is one
        # line before anything is written.
        config = replay_configured(config)
        source = SequenceSource.for_mesh(config, mesh)
        for s in range(config.sequence.sequences):
            source.plan(s)
    return config  # a planned sequence's n: config.make_config; a replay's: replay_configured


def pose_source(config: RenderConfig, mesh: Mesh, rig: Rig) -> PoseSource[Any]:
    """The job's source, handed the job's rig: a flight's shots (``--poses``), sequences (``--trajectory``),
    else the random search."""
    source: PoseSource[Any]
    if config.twin.poses:
        source = twin.TwinSource(config, mesh, rig)
    elif config.sequence.trajectory:
        source = SequenceSource.for_mesh(config, mesh, rig)
    else:
        source = PoseSearch.for_mesh(config, mesh, rig)
    return source
