"""The job's rig of sensors, and what a sample records about itself and a dataset's manifest about all of them.

A ``Rig`` is built once per job (``config.rig()``) and handed to every pose source. Each frame the source
renders becomes a ``Capture`` (the frame, its surface depth, the camera and its pose), and the frame's members
are a loop over the rig: the camera's effects first (they make the rgb member), then each sensor's
``members(capture)``: the values it adds by suffix (encoded through ``members.MEMBERS``' rows) and its entry in
the sample's JSON, under its ``key``. What a sensor states once for the whole dataset (its model, its mount)
is its ``record()``, in the manifest under the same key.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar, Protocol

import numpy as np

from synthgen.camera.alignment import MISREGISTERED_PX, misregistration_px, offset_px, subpixel_shift_px
from synthgen.camera.camfx import CameraEffects
from synthgen.camera.model import Intrinsics
from synthgen.camera.motion import FrameMotion
from synthgen.camera.pose import Pose
from synthgen.camera.rig import RigCamera
from synthgen.camera.visibility import surface_depth
from synthgen.dataset.members import encoded
from synthgen.render.session import Frame
from synthgen.rigid import world_pose

if TYPE_CHECKING:
    from synthgen.camera.trajectory import Trajectory
    from synthgen.mesh.raycast import RayCaster

REJECTION_KINDS = ("no_surface", "precheck", "render")


@dataclass(frozen=True)
class SimulatedCamera:
    """A job's camera effects (``--camera-effects``): each sample's drawn from (seed, index) alone."""

    effects: CameraEffects
    seed: int

    def record(self) -> dict[str, Any]:
        """The model, as the manifest states it."""
        return self.effects.as_dict()

    def image(
        self,
        index: int,
        rgb: np.ndarray,
        intr: Intrinsics,
        depth: np.ndarray | None = None,
        motion: FrameMotion | None = None,
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Sample ``index``'s image through the camera; with the frame's depth and the camera's motion
        around the render's instant, motion blur over a drawn exposure time (``synthgen.camera.motionblur``)."""
        if depth is not None and motion is not None:
            depth = surface_depth(depth)  # background: no surface, not blurred
        return self.effects.apply(rgb, intr, self.seed, index, depth=depth, motion=motion)

    def still_motion(self, index: int, T_local_from_cam: np.ndarray) -> FrameMotion | None:
        """A still's motion within its exposure: its pose moving at the drawn ``velocity_world`` (none
        without ``speed_mps``: a still that does not move, which an exposure time alone does not blur)."""
        if not self.effects.moves:
            return None
        return self.effects.drawn(self.seed, index).still_motion(T_local_from_cam)


@dataclass(frozen=True)
class Capture:
    """What the rig's sensors see of one rendered frame."""

    index: int
    frame: Frame
    depth: np.ndarray  # the depth member's: the render's, or its surface depth (0 where no surface)
    intr: Intrinsics
    T_local_from_cam: np.ndarray
    caster: RayCaster | None = None  # the host's mesh, for sensors that cast their own rays
    # A sequence frame: the camera's pose at absolute times ((M,) -> (M, 4, 4)) and the frame's time, for
    # what sweeps over time (a scanning sensor's columns); None for a still, seen from its one pose.
    T_local_from_cam_at: Callable[[np.ndarray], np.ndarray] | None = None
    t_s: float = 0.0
    motion: FrameMotion | None = None  # the camera's motion around the frame's instant (motion blur)
    # A sequence frame's place in its flight, for what samples the motion between frames (inertial sensors): the
    # sequence, the frame's number in it, the flown trajectory and every frame's time; None for a still.
    sequence: int | None = None
    frame_number: int | None = None
    trajectory: Trajectory | None = None
    frame_times_s: np.ndarray | None = None
    offset: np.ndarray | None = None  # the mesh's recentring: world = local + offset (None: 0)


class Sensor(Protocol):
    """One sensor of the rig: its key in the manifest and in each sample's JSON, what it states once for the
    dataset, and what it adds to each frame."""

    key: ClassVar[str]
    # (Optional) ``flat_meta = True``: its JSON entry's keys go to the sample's JSON itself, not under ``key``
    # (a sensor whose datasets have always had its entry there).

    def record(self) -> dict[str, Any]: ...

    def members(self, capture: Capture) -> tuple[dict[str, Any], dict[str, Any]]: ...


class PairSensor(Protocol):
    """A sensor of a sequence's frame pairs: what it adds to a frame once the next frame is seen (optical flow
    to the next frame); its JSON entry's keys go to the frame's JSON itself."""

    key: ClassVar[str]

    def pair_members(self, capture: Capture, following: Capture) -> tuple[dict[str, bytes], dict[str, Any]]: ...


@dataclass(frozen=True)
class Rig:
    """A job's camera effects and sensors, built once from its settings (``RenderConfig.rig()``), their entries
    in a sample's JSON in this order."""

    camera: SimulatedCamera | None = None
    sensors: tuple[Sensor, ...] = ()
    pairs: tuple[PairSensor, ...] = ()  # a sequence's: each frame waits for the next (``pair_members``)

    def sensor(self, key: str) -> Sensor | None:
        return next((s for s in self.sensors if s.key == key), None)

    @property
    def cameras(self) -> tuple[RigCamera, ...]:
        """The cameras every frame is rendered through beside the job's: each sensor's ``views`` (a rig's cam1 ..,
        a stereo pair's rectified cameras), in the sensors' order."""
        return tuple(c for s in self.sensors for c in getattr(s, "views", ()))

    @property
    def needs_faces(self) -> bool:
        """Whether a sensor reads each pixel's polygon (the render's face AOV, ``Frame.face``)."""
        return any(getattr(s, "needs_faces", False) for s in self.sensors)

    def on_mesh(self, mesh: Any, config: Any) -> Rig:
        """The rig with each sensor that prepares itself on the job's mesh (``on_mesh(mesh, config)``: a table
        per face) prepared; what a job renders with, and what its manifest records."""
        prepared = tuple(s.on_mesh(mesh, config) if hasattr(s, "on_mesh") else s for s in self.sensors)
        return Rig(self.camera, prepared, self.pairs)

    def check_session(self, info: dict[str, Any]) -> None:
        """Each sensor that depends on what the render's Blender imported checks its setup's answer (``info``)."""
        for s in self.sensors:
            if hasattr(s, "check_session"):
                s.check_session(info)

    @property
    def scans_mesh(self) -> bool:
        """Whether a sensor casts rays into the host's mesh (its shots need the caster)."""
        return any(getattr(s, "casts_rays", False) for s in self.sensors)

    def pair_members(self, capture: Capture, following: Capture) -> tuple[dict[str, bytes], dict[str, Any]]:
        """What the pair sensors add to a frame (``capture``) once the next (``following``) is seen: its members,
        encoded, and its JSON's entries."""
        members: dict[str, bytes] = {}
        meta: dict[str, Any] = {}
        for sensor in self.pairs:
            added, entry = sensor.pair_members(capture, following)
            members.update(added)
            meta.update(entry)
        return members, meta

    def record(self) -> dict[str, Any]:
        """The manifest's entries of the camera's effects and the sensors, by key."""
        records = {s.key: s.record() for s in self.sensors}
        if self.camera is not None:
            records["camera_effects"] = self.camera.record()
        return records

    def still_motion(self, index: int, T_local_from_cam: np.ndarray) -> FrameMotion | None:
        """A still's motion within its exposure, where the camera's effects move it (``SimulatedCamera``)."""
        return None if self.camera is None else self.camera.still_motion(index, T_local_from_cam)

    def frame_members(self, capture: Capture) -> tuple[dict[str, bytes], dict[str, Any]]:
        """The members a frame gives (all but the JSON) and what its JSON says of them.

        With camera effects the rgb member holds the effects' image (a PNG: JPEG, where the effects
        include it, is applied and decoded again, so the member's format never changes); with the camera's
        ``motion`` around the frame's instant, blurred over the drawn exposure (depth stays the render's)."""
        meta: dict[str, Any] = {}
        rgb = capture.frame.rgb
        if self.camera is not None:
            rgb, meta["camera_effects"] = self.camera.image(
                capture.index, rgb, capture.intr, capture.depth, capture.motion
            )
        values: dict[str, Any] = {"rgb.png": rgb, "depth.exr": capture.depth}
        if capture.frame.normal is not None:
            values["normal.exr"] = capture.frame.normal
        for sensor in self.sensors:
            added, entry = sensor.members(capture)
            if getattr(sensor, "flat_meta", False):
                meta.update(entry)
            else:
                meta[sensor.key] = entry
            values.update(added)
        return encoded(values), meta


@dataclass
class Rejections:
    """Why candidates of one sample were turned down (recorded in the sample's JSON)."""

    no_surface: int = 0
    precheck: int = 0
    render: int = 0
    blur: int | None = None  # blurrier than --max-blur; None (not in the JSON) without it

    def as_dict(self) -> dict[str, int]:
        out = {k: getattr(self, k) for k in REJECTION_KINDS}
        return out if self.blur is None else {**out, "blur": self.blur}


def camera_meta(index: int, intr: Intrinsics, T_local_from_cam: np.ndarray, offset: np.ndarray) -> dict[str, Any]:
    """What every sample's JSON says of its camera; the pose goes back to the mesh's own (world) coordinates."""
    T = world_pose(T_local_from_cam, offset)
    return {
        "index": index,
        "width": intr.width,
        "height": intr.height,
        "K": intr.K.tolist(),
        "distortion": intr.distortion.as_dict(),
        "T_world_from_cam": T.tolist(),
    }


def sample_meta(pose: Pose, intr: Intrinsics, rej: Rejections, depth: np.ndarray, offset: np.ndarray) -> dict[str, Any]:
    """The sample's JSON; heights go back to the mesh's own (world) coordinates too."""
    return {
        **camera_meta(pose.index, intr, pose.T_local_from_cam, offset),
        "altitude_m": pose.altitude_m,
        "ground_z_m": pose.ground_z + float(offset[2]),
        "tilt_x_deg": pose.tilt_x_deg,
        "tilt_y_deg": pose.tilt_y_deg,
        "yaw_deg": pose.yaw_deg,
        "off_nadir_deg": pose.off_nadir_deg,
        "sun_elevation_deg": pose.sun_elevation_deg,
        "sun_azimuth_deg": pose.sun_azimuth_deg,
        "depth_min_m": float(depth.min()),
        "depth_max_m": float(depth.max()),
        "attempt": pose.attempt,
        "rejected": rej.as_dict(),
        **(pose.gsd or {}),
    }


def encode_sample(
    pose: Pose,
    frame: Frame,
    intr: Intrinsics,
    rej: Rejections,
    offset: np.ndarray,
    rig: Rig = Rig(),
    caster: RayCaster | None = None,
) -> dict[str, bytes]:
    """A still sample's members by suffix (the writer packs them in ``members.MEMBERS`` order)."""
    T = pose.T_local_from_cam
    seen = Capture(
        pose.index, frame, frame.depth, intr, T, caster, motion=rig.still_motion(pose.index, T), offset=offset
    )
    members, meta = rig.frame_members(seen)
    return {**members, **encoded({"json": {**sample_meta(pose, intr, rej, frame.depth, offset), **meta}})}


def distribution(metas: list[dict[str, Any]]) -> dict[str, Any]:
    """What the accepted poses look like: rejection biases them, so users must be able to see it."""

    def summary(values: list[float]) -> dict[str, float]:
        a = np.asarray(values, dtype=np.float64)
        return {
            "mean": float(a.mean()),
            "min": float(a.min()),
            "p5": float(np.percentile(a, 5)),
            "p50": float(np.percentile(a, 50)),
            "p95": float(np.percentile(a, 95)),
            "max": float(a.max()),
        }

    kinds = (*REJECTION_KINDS, "blur") if any("blur" in m["rejected"] for m in metas) else REJECTION_KINDS
    rejected = {k: sum(m["rejected"].get(k, 0) for m in metas) for k in kinds}
    candidates = len(metas) + sum(rejected.values())
    return {
        **gsd_distribution(metas),
        "candidates": candidates,
        "acceptance_rate": len(metas) / candidates,
        "rejected": rejected,
        "altitude_m": summary([m["altitude_m"] for m in metas]),
        "off_nadir_deg": summary([m["off_nadir_deg"] for m in metas]),
        "tilt_x_deg": summary([m["tilt_x_deg"] for m in metas]),
        "tilt_y_deg": summary([m["tilt_y_deg"] for m in metas]),
        "depth_m": {"min": min(m["depth_min_m"] for m in metas), "max": max(m["depth_max_m"] for m in metas)},
    }


def gsd_distribution(metas: list[dict[str, Any]]) -> dict[str, Any]:
    """Median, min and max of the samples' blur ratio and GSDs (synthgen.poses.gsd), where they record them."""
    if not any("blur_ratio" in m for m in metas):
        return {}

    def spread(key: str) -> dict[str, float] | None:
        a = np.array([m[key] for m in metas if m.get(key) is not None], dtype=np.float64)
        return {"median": float(np.median(a)), "min": float(a.min()), "max": float(a.max())} if len(a) else None

    return {key: spread(key) for key in ("blur_ratio", "texture_gsd_m", "pixel_gsd_m")}


def twin_meta(
    index: int,
    photo: str,
    T_local_from_cam: np.ndarray,
    intr: Intrinsics,
    depth: np.ndarray,
    offset: np.ndarray,
    altitude_m: float | None,
    alignment: dict[str, Any] | None,
) -> dict[str, Any]:
    """A real shot's JSON: its photo's name, how much of it has depth, and how photo and render align."""
    valid = depth > 0
    return {
        **camera_meta(index, intr, T_local_from_cam, offset),
        "photo": photo,
        "altitude_m": altitude_m,
        "valid_fraction": float(valid.mean()),
        "depth_min_m": float(depth[valid].min()) if valid.any() else None,
        "depth_max_m": float(depth[valid].max()) if valid.any() else None,
        "alignment": alignment,
    }


def twin_distribution(metas: list[dict[str, Any]]) -> dict[str, Any]:
    """A twin dataset's summary: how much of each photo has depth, and how well photos and renders align.

    ``subpixel_shift_median_px`` is the median of the shots' sub-pixel shifts, per axis (a constant
    offset across shots shows there); ``misregistered`` lists the shots (index, and photo in
    ``misregistered_photos``) whose sub-pixel shift is ``MISREGISTERED_PX`` or more long; ``shifted``
    those whose integer best shift is not zero.
    """
    valid = np.array([m["valid_fraction"] for m in metas])
    aligned = [m for m in metas if m["alignment"] is not None]
    ncc = np.array([m["alignment"]["ncc"] for m in aligned])
    shifts = np.array([subpixel_shift_px(m["alignment"]) for m in aligned]).reshape(-1, 2)
    off = sorted(
        (m for m in aligned if misregistration_px(m["alignment"]) >= MISREGISTERED_PX), key=lambda m: m["index"]
    )
    return {
        **gsd_distribution(metas),
        "shots": len(metas),
        "photos": len(aligned),
        "valid_fraction": {"mean": float(valid.mean()), "min": float(valid.min())},
        "alignment": {
            "ncc_median": float(np.median(ncc)) if len(ncc) else None,
            "ncc_min": float(ncc.min()) if len(ncc) else None,
            "subpixel_shift_median_px": np.median(shifts, axis=0).tolist() if len(shifts) else None,
            "shifted": sorted(m["index"] for m in aligned if offset_px(m["alignment"]) > 0),
            "misregistered": [m["index"] for m in off],
            "misregistered_photos": [m["photo"] for m in off],
        },
        **refinement_distribution(metas),
    }


def refinement_distribution(metas: list[dict[str, Any]]) -> dict[str, Any]:
    """--refine-poses: the shots' registration before and after, their corrections and the flagged ones
    (nothing for a twin rendered without it, whose manifest stays as it was)."""
    refined = [m for m in metas if "refinement" in m]
    if not refined:
        return {}

    def median(key: str, sub: str | None = None) -> float:
        values = [m["refinement"][key] if sub is None else m["refinement"][key][sub] for m in refined]
        if sub == "subpixel_shift_px":
            values = [float(np.hypot(*v)) for v in values]
        return float(np.median(values))

    flagged = sorted((m for m in refined if m["refinement"]["flag"]), key=lambda m: m["index"])
    return {
        "refinement": {
            "shots": len(refined),
            "shift_median_px": {
                "before": median("before", "subpixel_shift_px"),
                "after": median("after", "subpixel_shift_px"),
            },
            "ncc_median": {"before": median("before", "ncc"), "after": median("after", "ncc")},
            "correction_median": {"m": median("correction_m"), "deg": median("correction_deg")},
            "flagged": [m["index"] for m in flagged],
            "flags": [m["refinement"]["flag"] for m in flagged],
        }
    }
