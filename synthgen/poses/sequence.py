"""Sequences: the camera flies over the mesh (``--trajectory``), frame by frame, as the robots do.

A job of S sequences of K frames renders samples ``[sK, (s+1)K)`` for sequence s, frame k at time
``plan.times_s[k]`` (k / rate from the plan's start). A sequence depends only on (seed, s): its plan
comes from ``synthgen.poses.planners`` with that key, so workers, Ray and SLURM parts render the same
bytes. Since the scene is static, what moves with the camera follows from the plan and the
rendered depth on the host: optical flow to the next frame (``synthgen.sensors.flow``), the rig's sensors
per frame as for stills (the IMU, ``synthgen.sensors.imu``, samples the trajectory's analytic derivatives
between frames). A frame's flow waits for the next frame's depth; it is then computed and encoded (its
EXR's ZIP compression is most of its cost) on a thread of its own beside the next frame's members, on the
writer thread while Blender renders the frame after: the same bytes as one after the other (``FLOW_BESIDE``).

A sequence is the unit of work: a shard holds whole sequences, and a sequence that is not wholly
staged is rendered again from its first frame (same bytes), since a frame's flow needs the next.
Depth is 0 where a rendered ray leaves the mesh (a planned flight checks every frame against the mesh
by ray cast first; the full-resolution render is the authority, and a frame it finds holes in keeps
them, counted in ``stats.frames_with_holes``), and the flow mask says so. A replay (``--trajectory
FILE``) keeps the frames its check finds seeing past the mesh, as flown (``stats.frames_past_mesh``;
``--strict`` refuses them), and without ``--frames`` renders its span (``replay_configured``).
"""

from __future__ import annotations

import dataclasses
import math
from collections import OrderedDict
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from synthgen.camera.model import Intrinsics
from synthgen.camera.motion import T_from_cam_extrapolated, along_trajectory
from synthgen.camera.pose import sun_vector
from synthgen.camera.rolling import RollingShutter
from synthgen.camera.trajectory import MotionLimits, off_nadir_deg
from synthgen.camera.visibility import surface_depth
from synthgen.config import TRAJECTORIES, RenderConfig, effects_of, intrinsics_of
from synthgen.dataset.kinds import SEQUENCE, DatasetKind
from synthgen.dataset.members import encoded
from synthgen.errors import SynthgenError
from synthgen.mesh.geodesy import crs_of_mesh
from synthgen.mesh.load import Mesh
from synthgen.mesh.raycast import RayCaster
from synthgen.poses.gsd import TextureGsd, gsd_of
from synthgen.poses.logs.imu_check import imu_check_lines
from synthgen.poses.logs.replay import LogOptions, is_log
from synthgen.poses.planners import (
    PLANNERS,
    FlightPlan,
    OrbitFlight,
    PoseFile,
    RandomFlight,
    SurveyFlight,
    mesh_only,
    replay_span,
)
from synthgen.poses.stills import pose_check_mesh
from synthgen.render.session import Frame
from synthgen.sensors.rig import (
    Capture,
    Rig,
    camera_meta,
    gsd_distribution,
)

PLANS_KEPT = 4  # plans cached per source: a worker renders its sequences one after the other
# A frame's flow (and its EXR's ZIP compression, most of its cost) is computed and encoded on a thread beside
# the next frame's members; False: one after the other, on the writer thread (the same bytes).
FLOW_BESIDE = True
SUN_STREAM = 0x53554E  # "SUN": a sequence's sun (lit shading) from a stream of its own


@dataclass(frozen=True)
class FramePose:
    """What the renderer needs of a sequence's frame (a ``View``), and where it sits in its sequence."""

    index: int
    attempt: int
    T_local_from_cam: np.ndarray  # 4x4, OpenCV camera axes, the mesh's recentred frame
    sun_direction: np.ndarray
    sequence: int
    frame: int
    t_s: float
    intrinsics: Intrinsics | None = None  # the job's camera


def planner_settings(config: RenderConfig, intr: Intrinsics, mesh: Mesh) -> Any:
    """The planner's settings for the job's ``--trajectory``."""
    kind = config.sequence.trajectory
    limits = MotionLimits(
        max_speed_mps=config.sequence.max_speed,
        max_accel_mps2=config.sequence.max_accel,
        max_yaw_rate_dps=config.sequence.max_yaw_rate,
    )
    if kind == "random":
        return RandomFlight.from_config(config, config.sequence.frames, config.sequence.rate, limits=limits)
    if kind == "survey":
        speed = 8.0 if config.sequence.flight_speed is None else config.sequence.flight_speed
        return SurveyFlight(
            config.sequence.frames,
            config.sequence.rate,
            intr,
            height_m=config.sequence.flight_height,
            speed_mps=speed,
            limits=limits,
        )
    if kind == "orbit":
        speed = 5.0 if config.sequence.flight_speed is None else config.sequence.flight_speed
        return OrbitFlight(
            config.sequence.frames,
            config.sequence.rate,
            radius_m=config.sequence.orbit_radius,
            height_m=config.sequence.flight_height,
            speed_mps=speed,
            limits=limits,
        )
    assert kind is not None
    ox, oy, oz = (float(v) for v in mesh.offset)
    crs: str | None = None
    crs_offset = (0.0, 0.0, 0.0)
    if config.log.anchor is None and (config.placement.crs or any(g.get("crs") for g in mesh.georef)) and is_log(kind):
        mesh_crs = crs_of_mesh(
            mesh, config.placement.crs, config.placement.crs_offset
        )  # a log's WGS84 reference goes through it
        crs, crs_offset = (
            mesh_crs.crs,
            (float(mesh_crs.offset_m[0]), float(mesh_crs.offset_m[1]), float(mesh_crs.offset_m[2])),
        )
    log = LogOptions(
        crs=crs,
        crs_offset_m=crs_offset,
        topic=config.log.topic,
        frame=config.log.frame,
        imu_topic=config.log.imu_topic,
        anchor=config.log.anchor,
        camera_mount=config.log.camera_mount,
        at=config.log.at,
        altitude_offset_m=config.placement.altitude_offset or 0.0,
    )
    span = None if config.log.span is None else (float(config.log.span[0]), float(config.log.span[1]))
    return PoseFile(
        kind,
        config.sequence.frames,
        config.sequence.rate,
        offset_m=(ox, oy, oz),
        log=log,
        span_s=span,
        strict=config.log.strict,
    )


def replay_configured(config: RenderConfig) -> RenderConfig:
    """A replay's settings without ``--frames``: its span (``--span``, else the airborne span of a ULog with a
    land detector, else the whole file) at ``--rate``, in ``--sequences`` equal parts. The span's frames lie
    at exact 1/rate steps from its start, floor((t1 - t0) rate) + 1 of them; sequence s takes K = that // S
    of them from frame sK (the last few, fewer than S, are left out). With ``--at captures``, the captures
    inside the span, K = their count // S. The span and K go into the settings (and so the record)."""
    assert config.sequence.trajectory is not None
    if config.sequence.frames:  # --frames K: as given (from the file's first pose, or from --span's start)
        return config
    log = LogOptions(
        topic=config.log.topic,
        frame=config.log.frame,
        imu_topic=config.log.imu_topic,
        camera_mount=config.log.camera_mount,
    )
    if config.log.at == "captures":
        log = dataclasses.replace(log, at="captures")
    given = None if config.log.span is None else (float(config.log.span[0]), float(config.log.span[1]))
    span = replay_span(config.sequence.trajectory, log, given)
    total = span.captures if span.captures is not None else span.frames(config.sequence.rate)
    K = total // config.sequence.sequences
    if K < 2:
        what = "camera captures" if span.captures is not None else f"frames at {config.sequence.rate:g} Hz"
        raise SynthgenError(
            f"the replayed span of {config.sequence.trajectory}, {span.t0_s:.3f}-{span.t1_s:.3f} s ({span.why}), holds "
            f"{total} {what}: too few for {config.sequence.sequences} sequence(s) of at least 2 frames (give fewer "
            "--sequences, a higher --rate or a longer --span)"
        )
    return config.replace(frames=K, n=config.sequence.sequences * K, span=(span.t0_s, span.t1_s))


def planner_kind(config: RenderConfig) -> str:
    assert config.sequence.trajectory is not None
    return (
        config.sequence.trajectory
        if config.sequence.trajectory in PLANNERS and config.sequence.trajectory != "file"
        else "file"
    )


@dataclass
class _Held:
    """A rendered frame waiting for the next one (its flow needs the next frame's depth)."""

    pose: FramePose
    capture: Capture  # what the rig saw of it
    members: dict[str, bytes]
    meta: dict[str, Any]


@dataclass
class SequenceSource:
    """The ``PoseSource`` of a sequence job: sample i is frame i mod K of sequence i // K."""

    kind: ClassVar[DatasetKind] = SEQUENCE

    config: RenderConfig
    caster: RayCaster
    intr: Intrinsics
    offset: np.ndarray
    settings: Any
    rig: Rig
    rejected: int = 0
    gsd: TextureGsd | None = None  # --texture-gsd: the full mesh's caster and texel footprints
    rolling: RollingShutter | None = None
    _plans: OrderedDict[int, FlightPlan] = field(default_factory=OrderedDict)
    _held: dict[int, _Held] = field(default_factory=dict)  # by sequence: touched on the writer thread only

    @staticmethod
    def statistics(metas: list[dict[str, Any]]) -> dict[str, Any]:
        """The flights' distribution (``sequence_distribution``)."""
        return sequence_distribution(metas)

    @classmethod
    def configured(cls, config: RenderConfig, mesh: Mesh) -> RenderConfig:
        """A pose file or flight log: without --frames, its span's frames at --rate; then every sequence planned
        now, so that a bad file (a missing topic, times running backwards, a flight off the mesh) is one line
        before anything is written. A planned flight's settings as given (its n: ``config.make_config``)."""
        if config.sequence.trajectory in TRAJECTORIES:
            return config
        config = replay_configured(config)
        source = cls.for_mesh(config, mesh)
        for s in range(config.sequence.sequences):
            source.plan(s)
        return config

    @classmethod
    def for_mesh(cls, config: RenderConfig, mesh: Mesh, rig: Rig | None = None) -> SequenceSource:
        checks = pose_check_mesh(mesh)
        intr = intrinsics_of(config)
        caster = RayCaster(checks.vertices, checks.faces)
        return cls(
            config,
            caster,
            intr,
            mesh.offset,
            planner_settings(config, intr, mesh),
            config.rig() if rig is None else rig,
            gsd=gsd_of(config, mesh, caster if checks is mesh else None),
            rolling=RollingShutter.of(effects_of(config), config.seed),
        )

    @property
    def frames(self) -> int:
        return self.config.sequence.frames

    def units(self, indices: range) -> Iterator[range]:
        """Whole sequences: a shard holds whole ones, and one is rendered whole or not at all."""
        K = self.frames
        for s in range(indices.start // K, -(-indices.stop // K)):
            yield range(s * K, (s + 1) * K)

    def plan(self, sequence: int) -> FlightPlan:
        """The sequence's plan, made once."""
        if sequence not in self._plans:
            accept = mesh_only(self.caster, self.intr) if self.config.search.precheck else None
            plan = PLANNERS[planner_kind(self.config)](self.settings, self.caster, self.config.seed, sequence, accept)
            self._plans[sequence] = plan
            while len(self._plans) > PLANS_KEPT:
                self._plans.popitem(last=False)
        return self._plans[sequence]

    def sun(self, sequence: int) -> np.ndarray:
        c = self.config
        rng = np.random.default_rng([c.seed, sequence, SUN_STREAM])
        el = float(rng.uniform(20.0, 70.0)) if c.render.sun_elevation is None else float(c.render.sun_elevation)
        az = float(rng.uniform(0.0, 360.0)) if c.render.sun_azimuth is None else float(c.render.sun_azimuth)
        return sun_vector(el, az)

    def first(self, index: int) -> FramePose:
        sequence, frame = divmod(index, self.frames)
        plan = self.plan(sequence)
        t = float(plan.times_s[frame])
        T = plan.trajectory.T_from_cam(np.array([t]))[0]
        return FramePose(index, 0, T, self.sun(sequence), sequence, frame, t)

    def row_poses(self, pose: FramePose) -> np.ndarray | None:
        """A rolling shutter's rows along the sequence's trajectory, around the frame's time."""
        if self.rolling is None:
            return None
        plan = self.plan(pose.sequence)
        return self.rolling.along(pose.index, plan.trajectory, pose.t_s, self.intr.height)

    def redo(self, pose: FramePose, frame: Frame) -> FramePose | None:
        return None  # the plan checked every frame; holes the render finds stay, with depth 0 there

    def encoder(self, pose: FramePose) -> Callable[[Frame], dict[int, dict[str, bytes]]]:
        plan = self.plan(pose.sequence)

        def encode(frame: Frame) -> dict[int, dict[str, bytes]]:
            seen = self._capture(pose, plan, frame, surface_depth(frame.depth))
            if not self.rig.pairs:
                return {pose.index: self._finish(self._frame(pose, plan, seen))}
            done: dict[int, dict[str, bytes]] = {}
            before = self._held.pop(pose.sequence, None)
            if before is None:
                held = self._frame(pose, plan, seen)
            elif not FLOW_BESIDE:
                held = self._frame(pose, plan, seen)
                self._add_pair(before, *self.rig.pair_members(before.capture, seen))
            else:
                # The previous frame's flow and its encoding on a thread of their own, beside this frame's
                # members: both are pure functions of their inputs (the same bytes as one after the
                # other), both spend their time in OpenCV, NumPy and OpenEXR, which release the GIL, and
                # the frame counts as done only once both have returned (an error in either is raised here).
                with ThreadPoolExecutor(max_workers=1, thread_name_prefix="synthgen-flow") as beside:
                    flowed = beside.submit(self.rig.pair_members, before.capture, seen)
                    held = self._frame(pose, plan, seen)
                    self._add_pair(before, *flowed.result())
            if before is not None:
                done[before.pose.index] = self._finish(before)
            if pose.frame == self.frames - 1:
                done[pose.index] = self._finish(held)
            else:
                self._held[pose.sequence] = held
            return done

        return encode

    @staticmethod
    def _add_pair(held: _Held, members: dict[str, bytes], meta: dict[str, Any]) -> None:
        held.members.update(members)
        held.meta.update(meta)

    def _capture(self, pose: FramePose, plan: FlightPlan, frame: Frame, depth: np.ndarray) -> Capture:
        """What the rig sees of a frame; ``depth`` is its surface depth (``surface_depth``)."""
        camera = self.rig.camera
        motion = None  # motion blur: the trajectory around the frame's instant
        if camera is not None and camera.effects.moves:
            motion = along_trajectory(plan.trajectory, pose.t_s)
        # What sweeps over time (a scanning sensor's columns) is seen from the pose at its own time, carried on
        # past the plan's ends.
        T_at = swept_poses(plan) if self.rig.scans_mesh else None
        return Capture(
            pose.index,
            frame,
            depth,
            self.intr,
            pose.T_local_from_cam,
            self.caster,
            T_at,
            pose.t_s,
            motion,
            sequence=pose.sequence,
            frame_number=pose.frame,
            trajectory=plan.trajectory,
            frame_times_s=plan.times_s,
            offset=self.offset,
        )

    def _frame(self, pose: FramePose, plan: FlightPlan, seen: Capture) -> _Held:
        """A frame's members but those of the rig's pair sensors (its flow), and its JSON."""
        depth = seen.depth
        members, extra = self.rig.frame_members(seen)
        t = np.array([pose.t_s])
        R = pose.T_local_from_cam[:3, :3]
        ground = float(self.caster.surface_height(pose.T_local_from_cam[None, :2, 3])[0])
        valid = depth > 0
        meta: dict[str, Any] = {
            **camera_meta(pose.index, self.intr, pose.T_local_from_cam, self.offset),
            "sequence": pose.sequence,
            "frame": pose.frame,
            "t": pose.t_s,
            "velocity_world": plan.trajectory.velocity(t)[0].tolist(),
            "angular_velocity_cam": plan.trajectory.angular_velocity_cam(t)[0].tolist(),
            "altitude_m": float(pose.T_local_from_cam[2, 3] - ground) if math.isfinite(ground) else None,
            "off_nadir_deg": float(off_nadir_deg(R[None])[0]),
            "valid_fraction": float(valid.mean()),
            "depth_min_m": float(depth[valid].min()) if valid.any() else None,
            "depth_max_m": float(depth[valid].max()) if valid.any() else None,
            **extra,
        }
        if pose.frame == 0:  # how the sequence was planned, once per sequence
            meta["plan"] = {
                "kind": plan.kind,
                "attempts": plan.stats.attempts,
                "replanned_segments": plan.stats.replanned_segments,
                "rejected": dict(plan.stats.reasons),
                **plan.info,
            }
        if self.gsd is not None:
            meta.update(self.gsd.of_view(pose.T_local_from_cam, self.intr).as_dict())
        return _Held(pose, seen, members, meta)

    def _finish(self, held: _Held) -> dict[str, bytes]:
        return {**held.members, **encoded({"json": held.meta})}


def swept_poses(plan: FlightPlan) -> Callable[[np.ndarray], np.ndarray]:
    """A swept sensor's pose at absolute times: the trajectory's, and past its ends the end's pose moving on at
    the end's velocity and angular velocity (``T_from_cam_extrapolated``, as the camera's exposure does)."""
    trajectory = plan.trajectory
    return lambda t: T_from_cam_extrapolated(trajectory, t)


def sequence_record(config: RenderConfig) -> dict[str, Any]:
    """What the manifest says of a sequence job."""
    return {
        "kind": SEQUENCE.name,
        "sequence": {
            "trajectory": config.sequence.trajectory,
            "sequences": config.sequence.sequences,
            "frames": config.sequence.frames,
            "rate_hz": config.sequence.rate,
            **({"at": "captures"} if config.log.at == "captures" else {}),
        },
    }


def sequence_distribution(metas: list[dict[str, Any]]) -> dict[str, Any]:
    """A sequence dataset's summary: the envelope flown, and how the sequences were planned."""

    def summary(values: Iterable[float | None]) -> dict[str, float] | None:
        a = np.asarray([v for v in values if v is not None], dtype=np.float64)
        if not len(a):
            return None
        return {
            "mean": float(a.mean()),
            "min": float(a.min()),
            "p50": float(np.percentile(a, 50)),
            "max": float(a.max()),
        }

    plans = [m["plan"] for m in metas if "plan" in m]
    rejected: dict[str, int] = {}
    for p in plans:
        for why, count in p["rejected"].items():
            rejected[why] = rejected.get(why, 0) + count
    checks = [p["imu_check"] for p in plans if p.get("imu_check")]
    spans = [p["span"] for p in plans if p.get("span")]
    past = [p["frames_past_mesh"]["count"] for p in plans if p.get("frames_past_mesh")]
    return {
        **gsd_distribution(metas),
        **({"imu_check": checks[0]} if checks else {}),  # the whole log's: one for every sequence
        **({"replay": spans[0]} if spans else {}),  # the window replayed (one for every sequence)
        **({"frames_past_mesh": sum(past)} if past else {}),  # what the replay's pose check found
        "sequences": len({m["sequence"] for m in metas}),
        "frames": len(metas),
        "frames_with_holes": sum(1 for m in metas if m["valid_fraction"] < 1.0),
        "altitude_m": summary(m["altitude_m"] for m in metas),
        "off_nadir_deg": summary(m["off_nadir_deg"] for m in metas),
        "speed_mps": summary(float(np.linalg.norm(m["velocity_world"])) for m in metas),
        "plans": {
            "attempts": sum(p["attempts"] for p in plans),
            "replanned_segments": sum(p["replanned_segments"] for p in plans),
            "rejected": rejected,
        },
    }


def replay_line(span: dict[str, Any], cfg: dict[str, Any], sequences: int, frames: int) -> str:
    """Which window of the file a replay rendered, and why: the summary's and the dry run's line."""
    (t0, t1), (lo, hi) = span["t_s"], span["logged_s"]
    at = "at its camera's captures" if cfg.get("at") == "captures" else f"at {cfg['rate']:g} Hz"
    parts = f"{sequences} sequences of {frames // max(sequences, 1)} frames" if sequences > 1 else f"{frames} frames"
    return (
        f"replayed {t0:.2f}-{t1:.2f} s of the {span.get('of', 'log')} ({span['from']}; its poses span "
        f"{lo:.2f}-{hi:.2f} s) {at}, {parts}"
    )


def past_mesh_words(count: int, replay: bool, planned: bool = False, frames: int | None = None) -> str:
    """A sequence's frames that see past the mesh, in words (a replay renders them; --strict refuses);
    ``planned``: as the dry run's pose check found them (before rendering), of ``frames``."""
    if planned:
        every = (
            "; every frame does: is the log placed over the mesh as flown? (--anchor X Y [H], --altitude-offset M)"
            if count == frames
            else ""
        )
        return (
            f"{count} frame(s) see past the mesh by the pose check: rendered as flown, with depth 0 where no surface "
            f"is (--strict refuses them){every}"
        )
    why = (
        ": a replay renders what was flown (valid_fraction in their JSON says how much has depth; --strict "
        "refuses them)"
        if replay
        else ""
    )
    return f"{count} frames see past the mesh somewhere (depth 0 there, flow mask 3){why}"


def sequence_report(stats: dict[str, Any], cfg: dict[str, Any] | None = None) -> list[str]:
    """The job summary's lines for a sequence dataset (``cfg``: the manifest's settings)."""
    alt, speed, nadir, plans = stats["altitude_m"], stats["speed_mps"], stats["off_nadir_deg"], stats["plans"]
    cfg = cfg or {}
    lines = [
        f"{stats['sequences']} sequences, {stats['frames']} frames; planned in {plans['attempts']} candidates, "
        f"{plans['replanned_segments']} segments planned again"
        + (f" ({', '.join(f'{n} {why}' for why, n in sorted(plans['rejected'].items()))})" if plans["rejected"] else "")
    ]
    if stats.get("replay") and "rate" in cfg:
        lines.append(replay_line(stats["replay"], cfg, stats["sequences"], stats["frames"]))
    if alt is not None:
        lines.append(
            f"altitude above ground [m]: mean {alt['mean']:.1f}, min {alt['min']:.1f}, max {alt['max']:.1f}; "
            f"speed [m/s]: mean {speed['mean']:.1f}, max {speed['max']:.1f}; off-nadir [deg]: max "
            f"{nadir['max']:.1f}"
        )
    if stats["frames_with_holes"]:
        replay = cfg.get("trajectory") not in (None, *TRAJECTORIES)
        lines.append(past_mesh_words(stats["frames_with_holes"], replay))
    if stats.get("imu_check"):
        lines += imu_check_lines(stats["imu_check"])
    return lines
