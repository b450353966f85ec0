"""Where a job's poses come from, behind one small interface: the random search over the site, the
calibrated shots of a real flight, or planned flights through time (sequences). The shard loop
renders whatever the source gives.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any, Protocol, TypeVar

import numpy as np

from synthgen.config import RenderConfig
from synthgen.dataset.kinds import DatasetKind
from synthgen.mesh.load import Mesh
from synthgen.poses.sequence import SequenceSource
from synthgen.poses.stills import PoseSearch
from synthgen.poses.twin import TwinSource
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


class SourceKind(Protocol):
    """A pose source's class: the kind of dataset it makes, and what that kind's job needs of it beyond its
    poses: the settings it completes (``configured``), the manifest's statistics of its samples, and the
    source itself for a mesh."""

    @property
    def kind(self) -> DatasetKind: ...

    @staticmethod
    def statistics(metas: list[dict[str, Any]]) -> dict[str, Any]: ...

    @staticmethod
    def configured(config: RenderConfig, mesh: Mesh) -> RenderConfig: ...

    @classmethod
    def for_mesh(cls, config: RenderConfig, mesh: Mesh, rig: Rig | None = None) -> PoseSource[Any]: ...


# Each kind of dataset (``synthgen.dataset.kinds``) by the source that makes it.
SOURCES: dict[DatasetKind, SourceKind] = {c.kind: c for c in (PoseSearch, TwinSource, SequenceSource)}


def configured(config: RenderConfig, mesh: Mesh) -> RenderConfig:
    """The job's settings completed by its source (a flight's camera and shot count, a replay's frames)."""
    return SOURCES[config.kind].configured(config, mesh)


def pose_source(config: RenderConfig, mesh: Mesh, rig: Rig) -> PoseSource[Any]:
    """The job's source, handed the job's rig: a flight's shots (``--poses``), sequences (``--trajectory``),
    else the random search (``SOURCES``, by ``config.kind``)."""
    return SOURCES[config.kind].for_mesh(config, mesh, rig)
