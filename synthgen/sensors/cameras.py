"""A rig's other cameras (``--rig FILE``): each renders every frame from its mount on cam0, through its own lens.

The file is a Kalibr camchain or a synthgen rig (``synthgen.camera.rig``). Its cam0 is the job's camera (the CLI
takes its lens and resolution, as ``--camera`` does); the others are this sensor. Each is a mount,
``T_cam0_from_camN``, and a lens at its own resolution, scaled by the factor the job's ``--width`` scales cam0 by.
Blender renders each frame through cam0 and then each of them in turn, from ``T_local_from_cam0 @
T_cam0_from_camN`` (``SceneSpec.cameras``); a sample holds ``camN.rgb.png``, ``camN.depth.exr`` and, where the
job asks for normals, ``camN.normal.exr`` (``members.RIG_ROWS``), and its JSON's ``cameras`` lists each camera's
K, lens, size, ``T_world_from_cam`` and ``T_cam0_from_cam``. Every camera obeys the sky rule (the pose search
checks and redraws on each), and the pose envelope (altitude, tilt) is cam0's.
"""

from __future__ import annotations

import argparse
import dataclasses
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from synthgen.camera.model import Intrinsics
from synthgen.camera.rig import RigCamera, load_rig
from synthgen.errors import SynthgenError
from synthgen.rigid import world_pose
from synthgen.settings import Group

if TYPE_CHECKING:
    from synthgen.sensors.context import JobFacts
    from synthgen.sensors.rig import Capture


def camera_record(intr: Intrinsics) -> dict[str, Any]:
    """What a record and a sample's JSON say of a camera's lens: its size, K and distortion."""
    return {"width": intr.width, "height": intr.height, "K": intr.K.tolist(), "distortion": intr.distortion.as_dict()}


def rig_cameras(path: str, camera: Intrinsics | None) -> tuple[RigCamera, ...]:
    """The rig file's cameras after cam0, each scaled by the factor that takes the file's cam0 to the job's
    camera (``camera``, None: as calibrated); one line where a camera cannot be imaged at that scale."""
    cameras = load_rig(path)
    cam0 = cameras[0].calibration
    if camera is None or camera.width == cam0.width:
        return cameras[1:]
    scale = camera.width / cam0.width
    out = []
    for cam in cameras[1:]:
        width = cam.calibration.width * scale
        if abs(width - round(width)) > 1e-6:
            raise SynthgenError(
                f"--rig {path}: --width {camera.width} scales cam0 ({cam0.width} px wide) by {scale:g}, which makes "
                f"{cam.name} {width:g} px wide: pick a width that scales every camera to whole pixels"
            )
        out.append(dataclasses.replace(cam, calibration=cam.calibration.resized(width=round(width))))
    return tuple(out)


@dataclass(frozen=True)
class CamerasConfig(Group):
    """A job's rig file (``--rig``): its cam0 is the job's camera, the others render beside it."""

    KEYS: ClassVar[dict[str, str]] = {"rig": "rig"}

    rig: str | None = None

    @staticmethod
    def add_arguments(p: argparse._ActionsContainer) -> None:
        p.add_argument(
            "--rig",
            metavar="FILE",
            help="a rig of cameras: a Kalibr camchain (T_cn_cnm1) or a synthgen rig (T_cam0_from_camN); cam0 is the "
            "job's camera, each other camera N writes camN.rgb.png and camN.depth.exr through its own lens",
        )

    def check(self, job: JobFacts) -> None:
        """The rig file read and its cameras scaled, and a job a rig renders (stills and sequences); before the
        output folder is made."""
        if self.rig is None:
            return
        if not isinstance(self.rig, str):
            raise SynthgenError(f"--rig takes a file, got {self.rig!r}")
        if job.twin:
            raise SynthgenError("--rig: a twin's shots are photos of one camera each; render a rig as stills")
        if job.effects is not None:
            raise SynthgenError("--rig with --camera-effects is not supported yet: render the rig's cameras ideal")
        if not job.rig:
            raise SynthgenError(f"--rig {self.rig} has cam0 alone: a rig renders two cameras or more")

    def record(self, settings: dict[str, Any], job: JobFacts) -> None:
        """The other cameras' numbers (not the file's name), only while a rig is given (the record of datasets
        before rigs)."""
        if self.rig is None:
            settings.pop("rig")
        else:
            settings["rig"] = RigCameras(job.rig).record()

    def sensor(self, seed: int, job: JobFacts) -> RigCameras | None:
        return None if self.rig is None else RigCameras(job.rig)


@dataclass(frozen=True)
class RigCameras:
    """The rig's cameras after cam0: each frame's views through them (``Frame.views``) become their members."""

    key: ClassVar[str] = "cameras"
    cameras: tuple[RigCamera, ...]

    @property
    def views(self) -> tuple[RigCamera, ...]:
        """The cameras the render adds for this sensor (``Rig.cameras``): the rig's own."""
        return self.cameras

    def record(self) -> list[dict[str, Any]]:
        """Each camera as the manifest states it: name, lens, size and mount."""
        return [
            {"name": c.name, **camera_record(c.calibration), "T_cam0_from_cam": c.T_cam0_from_cam.tolist()}
            for c in self.cameras
        ]

    def members(self, capture: Capture) -> tuple[dict[str, Any], list[dict[str, Any]]]:
        """``camN.rgb.png``, ``camN.depth.exr`` (and ``camN.normal.exr``) of each view, and the JSON's entry: each
        camera's lens, size and pose in the mesh's own (world) coordinates."""
        from synthgen.camera.visibility import surface_depth  # the ray caster's module: not at the CLI's start

        views = capture.frame.views
        offset = np.zeros(3) if capture.offset is None else capture.offset
        values: dict[str, Any] = {}
        entry = []
        for camera in self.cameras:
            view = views[camera.name]
            values[f"{camera.name}.rgb.png"] = view.rgb
            # a sequence's frames keep what they see past the mesh, as 0 (its cam0's depth does the same)
            values[f"{camera.name}.depth.exr"] = view.depth if capture.sequence is None else surface_depth(view.depth)
            if view.normal is not None:
                values[f"{camera.name}.normal.exr"] = view.normal
            T_world_from_cam = world_pose(capture.T_local_from_cam @ camera.T_cam0_from_cam, offset)
            entry.append(
                {
                    "name": camera.name,
                    **camera_record(camera.calibration),
                    "T_world_from_cam": T_world_from_cam.tolist(),
                    "T_cam0_from_cam": camera.T_cam0_from_cam.tolist(),
                }
            )
        return values, entry
