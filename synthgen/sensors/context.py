"""What a sensor's settings may depend on beyond their own: the job's facts (``JobFacts``)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from synthgen.camera.camfx import CameraEffects
    from synthgen.camera.model import Intrinsics
    from synthgen.camera.rig import RigCamera


@dataclass(frozen=True)
class JobFacts:
    """What a sensor's checks and record may depend on beyond its own settings."""

    effects: CameraEffects | None  # the camera's effects (a rolling shutter reads rows at their own poses)
    sequence: bool  # a sequence job (frames in time), not stills or a twin
    camera: Intrinsics | None = None  # the job's camera (cam0 of a rig), at the job's resolution
    twin: bool = False  # a twin of a flight's shots (each a photo of one camera)
    rig: tuple[RigCamera, ...] = ()  # a rig's cameras after cam0 (``--rig``), at the job's scale
