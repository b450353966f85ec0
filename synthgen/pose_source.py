"""Where a job's poses come from, behind one small interface: the random search over the site, or
the calibrated shots of a real flight. The shard loop renders whatever the source gives.
"""

from __future__ import annotations

from typing import Any, Callable, Protocol, TypeVar

from synthgen import flight
from synthgen.config import RenderConfig
from synthgen.mesh import Mesh
from synthgen.pose_search import PoseSearch
from synthgen.render.session import Frame, View

P = TypeVar("P", bound=View)


class PoseSource(Protocol[P]):
    @property
    def rejected(self) -> int:
        """Poses turned down so far (before or after rendering), for the progress bar."""

    def first(self, index: int) -> P:
        """The first pose to render for sample ``index``."""

    def redo(self, pose: P, frame: Frame) -> P | None:
        """None to keep ``frame``; else the pose to render for that sample instead."""

    def encoder(self, pose: P) -> Callable[[Frame], dict[str, bytes]]:
        """Called once a frame is kept: what turns it into the sample's members (run on the writer thread)."""


def configured(config: RenderConfig, mesh: Mesh) -> RenderConfig:
    """The job's settings completed by its source (a flight's camera and shot count)."""
    return flight.configured(config, mesh) if config.poses else config


def pose_source(config: RenderConfig, mesh: Mesh) -> PoseSource[Any]:
    """The job's source: a flight's shots (``--poses``), else the random search."""
    source: PoseSource[Any] = flight.FlightSource(config, mesh) if config.poses else PoseSearch.for_mesh(config, mesh)
    return source
