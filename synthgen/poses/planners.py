"""Sequence planners: a ``Trajectory`` and its frame times for one (seed, sequence index).

Every planner is ``plan_KIND(settings, caster, seed, sequence, accept=None) -> FlightPlan``: the
caster is the mesh's (local frame), ``accept(T_local_from_cam) -> bool`` the per-frame check the
stills use (``mesh_only`` wraps ``synthgen.camera.visibility``'s), and a sequence depends on (seed,
sequence) only, through ``np.random.default_rng([seed, sequence, ...])`` streams: never on how many
other sequences there are or in which order they are planned.

- ``random``: a smooth flight through random waypoints inside the stills' envelope (height above
  the surface straight below within the altitude range, off-nadir angle within the tilt, any
  heading) that a small multirotor can fly (``MotionLimits``); failing segments are planned again.
- ``survey``: a lawnmower at constant altitude with forward and side overlap for a camera.
- ``orbit``: a circle around a point at a radius and height, looking at it.
- ``file``: timestamped poses (TUM or a poses CSV with a ``t`` column), splined.

Frame k of a sequence is at ``times_s[k]`` = t0 + k / rate_hz (t0 = 0 except for ``file``, whose
times are the file's own); the trajectory is defined over at least [times_s[0], times_s[-1]].
"""

from __future__ import annotations

import csv
import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NoReturn

import numpy as np
from scipy.interpolate import BPoly
from scipy.spatial.transform import Rotation

from synthgen.camera.model import Intrinsics, rays_through
from synthgen.camera.trajectory import (
    Accept,
    CirclePath,
    GimbalAttitude,
    MotionLimits,
    Trajectory,
    check_sequence_timing,
    dense_times_s,
    frame_times_s,
    gimbal_R_from_cam,
    limit_violations,
    local_from_world,
    off_nadir_deg,
    world_from_local,
)
from synthgen.camera.visibility import camera_sees_only_mesh
from synthgen.config import RenderConfig
from synthgen.errors import SynthgenError
from synthgen.mesh.raycast import RayCaster
from synthgen.poses.logs.flight import airborne_spans
from synthgen.poses.logs.place import check_over_mesh
from synthgen.poses.logs.read import read_flight
from synthgen.poses.logs.replay import LogOptions, capture_frames, captures_inside, is_log, replay

XY_DRAWS = 64  # horizontal positions tried per start candidate before it counts as "no surface below"
SEGMENT_S = 2.0  # random flight: longest time between waypoints
SEGMENT_ATTEMPTS = 40  # candidates of one segment before the planner backs up and replans the one before
DENSE_PER_S = 50.0  # samples per second at which the motion bounds are checked (besides every frame)
# Fractions of a bound the random draws aim within, leaving the rest for the curves' overshoot
# between waypoints (e.g. the acceleration of a cubic-velocity segment peaks at 4/3 of its mean).
SPEED_FRACTION, CLIMB_FRACTION, RATE_FRACTION, TILT_FRACTION = 0.85, 0.6, 0.5, 0.85
ACCEL_FRACTION, VERTICAL_ACCEL_FRACTION = 0.45, 0.25  # horizontal 5/3 x 0.45, vertical 0.42: 0.86 of the bound
HEIGHT_BAND_MARGIN_M = 2.0  # waypoint heights stay this far inside the altitude range (a tenth of it at most)
GROUND_REFERENCE_CELLS = 32  # survey/orbit: the surface sampled on this grid for the site's ground level


# --- results --------------------------------------------------------------------------------------


@dataclass
class PlanStats:
    """How a plan was found: candidates drawn, segments planned again (a failed candidate is one
    replanned segment), backtracks (a segment given up for a new one before it), and why candidates
    failed: {reason: count}."""

    attempts: int = 0
    replanned_segments: int = 0
    backtracks: int = 0
    reasons: dict[str, int] = field(default_factory=dict)

    def reject(self, reason: str) -> None:
        self.reasons[reason] = self.reasons.get(reason, 0) + 1

    def summary(self) -> str:
        return ", ".join(f"{n} {why}" for why, n in sorted(self.reasons.items(), key=lambda kv: -kv[1])) or "none"


@dataclass(frozen=True)
class FlightPlan:
    """One sequence: its trajectory, the frame times and how it was planned (``info``: the figures a
    manifest would record, e.g. a survey's speed and line spacing)."""

    kind: str
    sequence: int
    trajectory: Trajectory
    times_s: np.ndarray
    stats: PlanStats
    info: dict[str, Any] = field(default_factory=dict)

    def poses(self) -> np.ndarray:
        """(K, 4, 4) T_local_from_cam of the frames, OpenCV camera axes."""
        return self.trajectory.T_from_cam(self.times_s)


def mesh_only(caster: RayCaster, intr: Intrinsics) -> Accept:
    """The stills' pre-check as an ``Accept``: every border pixel and a grid of pixels hits the mesh."""
    return lambda T_local_from_cam: camera_sees_only_mesh(caster, T_local_from_cam, intr)


def sequence_rng(seed: int, sequence: int, *keys: int) -> np.random.Generator:
    """The stream of one sequence (and of one segment and attempt of it): keyed, never shared."""
    return np.random.default_rng([seed, sequence, *keys])


def _check_seed(seed: int, sequence: int) -> None:
    if not all(isinstance(v, (int, np.integer)) and not isinstance(v, bool) and v >= 0 for v in (seed, sequence)):
        raise SynthgenError(f"seed and sequence index must be non-negative integers, got {seed!r} {sequence!r}")


# --- the envelope ---------------------------------------------------------------------------------


def envelope_faults(
    trajectory: Trajectory, times_s: np.ndarray, caster: RayCaster, altitude_m: tuple[float, float], tilt_deg: float
) -> list[str | None]:
    """Per frame: None inside the envelope, else why not ("no surface below", "height", "tilt").

    Height: above the uppermost surface straight below the camera centre, within [lo, hi]; tilt: the
    optical axis within ``tilt_deg`` of nadir."""
    T = trajectory.T_from_cam(np.atleast_1d(times_s))
    ground = caster.surface_height(T[:, :2, 3])
    height = T[:, 2, 3] - ground
    tilt = off_nadir_deg(T[:, :3, :3])
    lo, hi = altitude_m
    faults: list[str | None] = []
    for g, h, a in zip(ground, height, tilt, strict=True):
        if not np.isfinite(g):
            faults.append("no surface below")
        elif not lo <= h <= hi:
            faults.append("height")
        elif a > tilt_deg + 1e-9:
            faults.append("tilt")
        else:
            faults.append(None)
    return faults


def _frame_fault(
    trajectory: Trajectory,
    times_s: np.ndarray,
    caster: RayCaster,
    altitude_m: tuple[float, float],
    tilt_deg: float,
    accept: Accept | None,
) -> str | None:
    """The first reason any of the frames fails, envelope before visibility (its rays cost more)."""
    if len(times_s) == 0:
        return None
    fault = next((f for f in envelope_faults(trajectory, times_s, caster, altitude_m, tilt_deg) if f), None)
    if fault or accept is None:
        return fault
    for T in trajectory.T_from_cam(times_s):
        if not accept(T):
            return "saw past the mesh"
    return None


# --- random ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class RandomFlight:
    """A random flight's settings. ``altitude_m`` and ``tilt_deg`` are the stills' envelope (from the
    render settings: ``from_config``); the tilt bounds the off-nadir angle itself."""

    frames: int
    rate_hz: float
    altitude_m: tuple[float, float] = (1.0, 51.0)
    tilt_deg: float = 22.5
    limits: MotionLimits = field(default_factory=MotionLimits)
    segment_s: float = SEGMENT_S
    max_attempts: int = 1000  # candidates (starts and segments) per sequence before giving up

    @classmethod
    def from_config(cls, config: RenderConfig, frames: int, rate_hz: float, **kwargs: Any) -> RandomFlight:
        lo, hi = config.search.altitude
        return cls(
            frames,
            rate_hz,
            (float(lo), float(hi)),
            float(config.search.tilt),
            max_attempts=config.search.max_attempts,
            **kwargs,
        )

    def validate(self) -> None:
        check_sequence_timing(self.frames, self.rate_hz)
        lo, hi = self.altitude_m
        if not (0 < lo <= hi):
            raise SynthgenError(f"--altitude MIN MAX must satisfy 0 < MIN <= MAX, got {lo:g} {hi:g}")
        if not (0 <= self.tilt_deg < 90):
            raise SynthgenError(f"--tilt must be in [0, 90) degrees, got {self.tilt_deg:g}")
        if not self.segment_s > 0 or self.max_attempts < 1:
            raise SynthgenError(
                f"segment_s and max_attempts must be positive, got {self.segment_s} {self.max_attempts}"
            )
        self.limits.validate()


@dataclass(frozen=True)
class _Knot:
    """The state at a waypoint: position, velocity and acceleration (world axes), the gimbal angles
    (heading, tilt_x, tilt_y; rad) with their first two derivatives, and the height aimed at."""

    t_s: float
    p: np.ndarray
    v: np.ndarray
    a: np.ndarray
    g: np.ndarray
    dg: np.ndarray
    ddg: np.ndarray
    height_m: float


def _disk(rng: np.random.Generator, radius: float) -> np.ndarray:
    """A point uniform in the disk of ``radius`` about 0."""
    r, phi = radius * math.sqrt(rng.uniform()), rng.uniform(0.0, 2 * math.pi)
    return np.array([r * math.cos(phi), r * math.sin(phi)])


def _cubic_rate_step(
    q0: np.ndarray, r0: np.ndarray, acc0: np.ndarray, r1: np.ndarray, dt: float
) -> tuple[np.ndarray, np.ndarray]:
    """(q1, acc1) such that the quintic Hermite from (q0, r0, acc0) to (q1, r1, acc1) over dt has a
    cubic rate: acc1 = (r1 - r0) / dt and q1 = q0 + dt (r0 + r1) / 2 + dt^2 (acc0 - acc1) / 12 (the
    integral of the rate's cubic Hermite). Its rate then stays between r0 and r1 but for overshoot
    of a few percent, and its acceleration within 4/3 |acc1| + 1/3 |acc0|."""
    acc1 = (r1 - r0) / dt
    return q0 + dt * (r0 + r1) / 2 + dt * dt * (acc0 - acc1) / 12, acc1


def _piece(k0: _Knot, k1: _Knot) -> tuple[Any, Any]:
    """The quintic Hermite pieces (position, angles) between two knots, as one-interval BPolys."""
    xi = [k0.t_s, k1.t_s]
    pos = BPoly.from_derivatives(xi, np.stack([np.stack([k0.p, k0.v, k0.a]), np.stack([k1.p, k1.v, k1.a])]))
    ang = BPoly.from_derivatives(xi, np.stack([np.stack([k0.g, k0.dg, k0.ddg]), np.stack([k1.g, k1.dg, k1.ddg])]))
    return pos, ang


def _joined(pieces: list[Any]) -> Any:
    """Consecutive one-interval BPolys as one: exactly the same polynomials, so what was checked piece
    by piece is what the trajectory holds."""
    breaks = [pieces[0].x[0]] + [p.x[1] for p in pieces]
    return BPoly(np.concatenate([p.c for p in pieces], axis=1), np.array(breaks))


def _trajectory(pos_pieces: list[Any], ang_pieces: list[Any]) -> Trajectory:
    pos, ang = _joined(pos_pieces), _joined(ang_pieces)
    return Trajectory(float(pos.x[0]), float(pos.x[-1]), pos, GimbalAttitude(ang))


class _RandomPlanner:
    """The search of one random sequence: waypoints one segment at a time, each candidate from its own
    stream (seed, sequence, waypoint, attempt), checked on its own frames before the next is drawn."""

    def __init__(self, s: RandomFlight, caster: RayCaster, seed: int, sequence: int, accept: Accept | None) -> None:
        self.s, self.caster, self.seed, self.sequence, self.accept = s, caster, seed, sequence, accept
        self.times = frame_times_s(s.frames, s.rate_hz)
        duration = float(self.times[-1])
        self.segments = max(1, math.ceil(duration / s.segment_s - 1e-9))
        self.knot_times = np.linspace(0.0, duration, self.segments + 1)
        lo, hi = s.altitude_m
        margin = min(HEIGHT_BAND_MARGIN_M, 0.1 * (hi - lo))
        self.band = (lo + margin, hi - margin)
        self.stats = PlanStats()

    def frames_between(self, t0: float, t1: float, first: bool) -> np.ndarray:
        tol = 1e-9
        keep = (self.times > t0 + tol) & (self.times <= t1 + tol)
        if first:
            keep |= np.abs(self.times - t0) <= tol
        return self.times[keep]

    def draw_start(self, rng: np.random.Generator) -> tuple[_Knot | None, str | None]:
        (x0, y0, _), (x1, y1, _) = self.caster.bounds
        xy = np.column_stack([rng.uniform(x0, x1, XY_DRAWS), rng.uniform(y0, y1, XY_DRAWS)])
        height = float(rng.uniform(*self.band))
        tilt = _disk(rng, math.radians(self.s.tilt_deg) * TILT_FRACTION)
        heading = float(rng.uniform(-math.pi, math.pi))
        lim = self.s.limits
        v_h = _disk(rng, lim.max_speed_mps * SPEED_FRACTION * 0.5)
        yaw_rate = float(rng.uniform(-1, 1)) * math.radians(lim.max_yaw_rate_dps) * RATE_FRACTION * 0.5
        ground = self.caster.surface_height(xy)
        hits = np.flatnonzero(np.isfinite(ground))
        if len(hits) == 0:
            return None, "no surface below"
        k = int(hits[0])
        p = np.array([xy[k, 0], xy[k, 1], ground[k] + height])
        zero = np.zeros(3)
        knot = _Knot(
            0.0,
            p,
            np.array([v_h[0], v_h[1], 0.0]),
            zero,
            np.array([heading, tilt[0], tilt[1]]),
            np.array([yaw_rate, 0.0, 0.0]),
            zero,
            height,
        )
        T = np.eye(4)
        T[:3, :3] = gimbal_R_from_cam(knot.g[:1], knot.g[1:2], knot.g[2:])[0]
        T[:3, 3] = p
        if self.accept is not None and not self.accept(T):
            return None, "saw past the mesh"
        return knot, None

    def draw_next(self, k0: _Knot, t1: float, rng: np.random.Generator) -> tuple[_Knot | None, str | None]:
        """The next waypoint: random changes of the horizontal velocity, the height aimed at, the heading
        rate and the tilt, each within a fraction of its bound (what the curves' overshoot leaves)."""
        s, lim = self.s, self.s.limits
        dt = t1 - k0.t_s
        # every draw comes first: each candidate reads its stream alike, whatever fails
        dv = _disk(rng, lim.max_accel_mps2 * ACCEL_FRACTION * dt)
        dh = float(rng.uniform(-1, 1)) * lim.max_climb_mps * CLIMB_FRACTION * dt
        heading_rate = float(rng.uniform(-1, 1)) * math.radians(lim.max_yaw_rate_dps) * RATE_FRACTION
        tilt_aim = _disk(rng, math.radians(s.tilt_deg) * TILT_FRACTION)

        v1 = k0.v[:2] + dv
        speed = float(np.hypot(*v1))
        if speed > lim.max_speed_mps * SPEED_FRACTION:
            v1 *= lim.max_speed_mps * SPEED_FRACTION / speed
            speed = lim.max_speed_mps * SPEED_FRACTION
        p1, a1 = _cubic_rate_step(k0.p[:2], k0.v[:2], k0.a[:2], v1, dt)
        ahead = p1 + v1 * speed / (2 * lim.max_accel_mps2 * ACCEL_FRACTION)  # where it could stop
        ground, ground_ahead = self.caster.surface_height(np.stack([p1, ahead]))
        if not np.isfinite(ground):
            return None, "no surface below"
        if not np.isfinite(ground_ahead):
            return None, "heading off the mesh"
        # vertical: climb towards the height aimed at, its speed and its change bounded
        height_aim = min(max(k0.height_m + dh, self.band[0]), self.band[1])
        climb = lim.max_climb_mps * CLIMB_FRACTION
        vz = min(max((ground + height_aim - k0.p[2]) / dt, -climb), climb)
        dvz = lim.max_accel_mps2 * VERTICAL_ACCEL_FRACTION * dt
        vz = min(max(vz, k0.v[2] - dvz), k0.v[2] + dvz)
        z1, az1 = _cubic_rate_step(k0.p[2:], k0.v[2:], k0.a[2:], np.array([vz]), dt)
        if not s.altitude_m[0] <= float(z1[0]) - ground <= s.altitude_m[1]:
            return None, "height"
        heading, heading_acc = _cubic_rate_step(k0.g[:1], k0.dg[:1], k0.ddg[:1], np.array([heading_rate]), dt)
        # tilt: rest to rest between points of the tilt disk, which holds the whole piece (convex, and a
        # rest-to-rest quintic runs straight), at a peak rate 1.875 |step| / dt within the bound
        step = tilt_aim - k0.g[1:]
        reach = math.radians(lim.max_tilt_rate_dps) * RATE_FRACTION * dt / 1.875
        if np.hypot(*step) > reach:
            step *= reach / np.hypot(*step)
        zero2 = np.zeros(2)
        return _Knot(
            t1,
            np.array([p1[0], p1[1], z1[0]]),
            np.array([v1[0], v1[1], vz]),
            np.array([a1[0], a1[1], az1[0]]),
            np.concatenate([heading, k0.g[1:] + step]),
            np.concatenate([[heading_rate], zero2]),
            np.concatenate([heading_acc, zero2]),
            height_aim,
        ), None

    def segment_fault(self, k0: _Knot, k1: _Knot, first: bool) -> tuple[tuple[Any, Any], str | None]:
        pos, ang = _piece(k0, k1)
        piece = Trajectory(k0.t_s, k1.t_s, pos, GimbalAttitude(ang))
        broken = limit_violations(piece, dense_times_s(k0.t_s, k1.t_s, DENSE_PER_S), self.s.limits)
        if broken:
            return (pos, ang), next(iter(broken))
        frames = self.frames_between(k0.t_s, k1.t_s, first)
        return (pos, ang), _frame_fault(piece, frames, self.caster, self.s.altitude_m, self.s.tilt_deg, self.accept)

    def plan(self) -> FlightPlan:
        knots: list[_Knot] = []
        pieces: list[tuple[Any, Any]] = []
        tries = [0] * (self.segments + 1)  # candidates drawn per waypoint (its next attempt's key)
        stats = self.stats
        while len(knots) <= self.segments:
            k = len(knots)
            if stats.attempts >= self.s.max_attempts:
                self.fail(knots)
            if k > 0 and tries[k] >= SEGMENT_ATTEMPTS:  # stuck: give the segment before up as well
                tries[k] = 0
                knots.pop()
                if pieces:
                    pieces.pop()
                stats.backtracks += 1
                continue
            rng = sequence_rng(self.seed, self.sequence, k, tries[k])
            tries[k] += 1
            stats.attempts += 1
            if k == 0:
                start, why = self.draw_start(rng)
                if start is None:
                    stats.reject(why or "?")
                    continue
                knots.append(start)
                continue
            nxt, why = self.draw_next(knots[-1], float(self.knot_times[k]), rng)
            if nxt is not None:
                piece, why = self.segment_fault(knots[-1], nxt, first=k == 1)
            if nxt is None or why is not None:
                stats.reject(why or "?")
                stats.replanned_segments += 1
                continue
            knots.append(nxt)
            pieces.append(piece)
        traj = _trajectory([p for p, _ in pieces], [a for _, a in pieces])
        return FlightPlan(
            "random",
            self.sequence,
            traj,
            self.times,
            stats,
            {"segments": self.segments, "segment_s": float(self.knot_times[1])},
        )

    def fail(self, knots: list[_Knot]) -> NoReturn:
        s, stats = self.s, self.stats
        (x0, y0, _), (x1, y1, _) = self.caster.bounds
        lo, hi = s.altitude_m
        where = (
            f"the mesh spans {x1 - x0:.1f} x {y1 - y0:.1f} m and the flight asks {lo:g}-{hi:g} m above it "
            f"with the optical axis within {s.tilt_deg:g} deg of nadir"
        )
        top = max(stats.reasons, key=lambda why: stats.reasons[why], default="")
        advice = ADVICE.get(top, ADVICE["saw past the mesh"])
        if not knots:
            raise SynthgenError(
                f"random flight {self.sequence}: no start pose after {stats.attempts} candidates "
                f"({stats.summary()}); {where}: {advice}"
            )
        reached = float(self.knot_times[len(knots) - 1])
        raise SynthgenError(
            f"random flight {self.sequence}: no flight of {s.frames} frames after {stats.attempts} candidates "
            f"(got {reached:g} s of {self.times[-1]:g} s; rejected: {stats.summary()}); {where} "
            f"at up to {s.limits.max_speed_mps:g} m/s: {advice}"
        )


ADVICE = {  # what to change, by the commonest reason candidates failed
    "saw past the mesh": "lower --altitude MAX or --tilt, or use a larger mesh",
    "heading off the mesh": "lower --altitude MAX or --tilt, or use a larger mesh",
    "no surface below": "use a mesh with more surface inside its extent",
    "height": "a smooth flight cannot keep that close to this surface: widen --altitude",
    **dict.fromkeys(
        ("speed", "climb", "acceleration", "yaw rate", "tilt rate", "tilt"),
        "the motion limits are too tight for this terrain: raise them or widen --altitude",
    ),
}


def plan_random(
    settings: RandomFlight, caster: RayCaster, seed: int, sequence: int, accept: Accept | None = None
) -> FlightPlan:
    """A random flight of ``settings.frames`` frames at ``settings.rate_hz`` (see ``RandomFlight``).

    Waypoints every ``segment_s`` at most, joined by quintic Hermite pieces (C2 position and angles).
    A candidate segment is kept when its dense samples meet the ``MotionLimits`` and each of its
    frames is inside the envelope and passes ``accept``; otherwise it is drawn again, and after
    ``SEGMENT_ATTEMPTS`` failures the segment before it is replanned too. SynthgenError after
    ``max_attempts`` candidates, naming the figures."""
    settings.validate()
    _check_seed(seed, sequence)
    return _RandomPlanner(settings, caster, seed, sequence, accept).plan()


# --- survey ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SurveyFlight:
    """A lawnmower at constant altitude: ``height_m`` above the site's ground level (the median of the
    surface heights over the mesh, as a survey app flies at a height above take-off), lines at
    ``line_heading_deg`` (compass, clockwise from +Y; None: drawn per sequence), the camera's image top
    pointing along the flight and pitched forward by ``tilt_deg`` (0: nadir). Speed: ``speed_mps``,
    lowered where consecutive frames at ``rate_hz`` would overlap less than ``forward_overlap``;
    lines ``side_overlap`` apart in the footprint's narrower width."""

    frames: int
    rate_hz: float
    intrinsics: Intrinsics
    height_m: float = 40.0
    speed_mps: float = 8.0
    forward_overlap: float = 0.8
    side_overlap: float = 0.7
    tilt_deg: float = 0.0
    line_heading_deg: float | None = None
    limits: MotionLimits = field(default_factory=MotionLimits)
    margin_m: float = 1.0  # the footprint stays this far inside the mesh's extent
    min_clearance_m: float = 1.0  # the camera stays this far above the surface below

    def validate(self) -> None:
        check_sequence_timing(self.frames, self.rate_hz)
        for name in ("height_m", "speed_mps", "min_clearance_m"):
            if not getattr(self, name) > 0:
                raise SynthgenError(f"survey {name} must be positive, got {getattr(self, name)!r}")
        for name in ("forward_overlap", "side_overlap"):
            if not 0 <= getattr(self, name) < 1:
                raise SynthgenError(f"survey {name} must be in [0, 1), got {getattr(self, name)!r}")
        if not 0 <= self.tilt_deg < 90:
            raise SynthgenError(f"survey tilt_deg must be in [0, 90), got {self.tilt_deg!r}")
        self.limits.validate()


FOOTPRINT_EDGE_POINTS = 33  # per side of the image's outline


def image_outline(intr: Intrinsics) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points along the image's outer edges (pixel edges, not centres: u from -0.5 to width - 0.5):
    (u, v, side) with side 0 top, 1 bottom, 2 left, 3 right; each side's middle point in the middle."""
    s = np.linspace(0.0, 1.0, FOOTPRINT_EDGE_POINTS)
    u = -0.5 + s * intr.width
    v = -0.5 + s * intr.height
    us = np.concatenate([u, u, np.full_like(v, -0.5), np.full_like(v, intr.width - 0.5)])
    vs = np.concatenate([np.full_like(u, -0.5), np.full_like(u, intr.height - 0.5), v, v])
    return us, vs, np.repeat(np.arange(4), FOOTPRINT_EDGE_POINTS)


def ground_footprint_m(intr: Intrinsics, height_m: float, tilt_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """Where the image's outline meets flat ground ``height_m`` below the camera, heading 0 (image top
    towards +Y), pitched forward by ``tilt_deg``: ((N, 2) ground points relative to the nadir point,
    (N,) side of each, as ``image_outline``)."""
    us, vs, side = image_outline(intr)
    R = gimbal_R_from_cam(np.zeros(1), np.radians([tilt_deg]), np.zeros(1))[0]
    d = rays_through(intr, us, vs) @ R.T
    if not (d[:, 2] < -1e-6).all():
        raise SynthgenError(f"at a tilt of {tilt_deg:g} deg the top of the image sees the horizon: lower the tilt")
    return d[:, :2] * (-height_m / d[:, 2:3]), side


def survey_footprint(intr: Intrinsics, height_m: float, tilt_deg: float) -> tuple[float, float, float]:
    """(along-track length at the image's middle column, across-track width of the trapezoid's shorter
    parallel side, farthest reach from the nadir point), metres on flat ground."""
    ground, side = ground_footprint_m(intr, height_m, tilt_deg)
    mid = FOOTPRINT_EDGE_POINTS // 2
    top, bottom = ground[side == 0], ground[side == 1]
    along = float(top[mid, 1] - bottom[mid, 1])
    across = float(min(np.ptp(top[:, 0]), np.ptp(bottom[:, 0])))
    return along, across, float(np.hypot(ground[:, 0], ground[:, 1]).max())


def _ground_levels(caster: RayCaster) -> tuple[float, float]:
    """(median, highest) of the surface heights on a grid over the mesh's extent."""
    (x0, y0, _), (x1, y1, _) = caster.bounds
    g = np.linspace(0.0, 1.0, GROUND_REFERENCE_CELLS)
    X, Y = np.meshgrid(x0 + g * (x1 - x0), y0 + g * (y1 - y0))
    z = caster.surface_height(np.column_stack([X.ravel(), Y.ravel()]))
    if not np.isfinite(z).any():
        raise SynthgenError("the mesh has no surface to fly over")
    return float(np.nanmedian(z)), float(np.nanmax(z))


def _clip_line(origin: np.ndarray, u: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[float, float] | None:
    """[s0, s1] of origin + s u inside the box [lo, hi] (2-D), or None."""
    s0, s1 = -math.inf, math.inf
    for i in range(2):
        if abs(u[i]) < 1e-12:
            if not lo[i] <= origin[i] <= hi[i]:
                return None
            continue
        a, b = (lo[i] - origin[i]) / u[i], (hi[i] - origin[i]) / u[i]
        s0, s1 = max(s0, min(a, b)), min(s1, max(a, b))
    return (s0, s1) if s1 > s0 else None


def _turn_duration(offset: np.ndarray, direction: np.ndarray, speed: float, limits: MotionLimits) -> float:
    """The shortest quintic U-turn (along ``direction`` at ``speed`` -> back at ``speed``, ``offset`` away,
    heading through +-180 deg) that keeps every bound, found by lengthening it 5 % at a time."""
    zero = np.zeros(2)
    t = max(1.875 * 180.0 / (0.9 * limits.max_yaw_rate_dps), 1e-3)  # a rest-to-rest quintic's peak rate
    for _ in range(400):
        pos = BPoly.from_derivatives([0, t], [[zero, speed * direction, zero], [offset, -speed * direction, zero]])
        s = np.linspace(0, t, 129)
        v, a = pos(s, 1), pos(s, 2)
        if (
            np.linalg.norm(a, axis=1).max() <= 0.9 * limits.max_accel_mps2
            and np.linalg.norm(v, axis=1).max() <= limits.max_speed_mps
        ):
            return t
        t *= 1.05
    raise SynthgenError(f"no U-turn at {speed:g} m/s over {np.linalg.norm(offset):.1f} m within the motion limits")


SURVEY_FITS = 20  # tries at shrinking the lines until every turn stays inside the area


def _survey_lines(
    offsets: np.ndarray, u: np.ndarray, w: np.ndarray, lo: np.ndarray, hi: np.ndarray, bulge: float
) -> list[tuple[np.ndarray, np.ndarray]]:
    """(start, end) of each line inside the box, its ends pulled in by a turn's overshoot."""
    lines = []
    for o in offsets:
        span = _clip_line(o * w, u, lo, hi)
        if span is not None and span[1] - span[0] > 2 * bulge + 1e-6:
            lines.append((o * w + (span[0] + bulge) * u, o * w + (span[1] - bulge) * u))
    return lines


def _lawnmower(
    lines: list[tuple[np.ndarray, np.ndarray]], speed: float, heading_rad: float, limits: MotionLimits
) -> tuple[list[float], list[np.ndarray], list[np.ndarray], list[float]]:
    """Knots (times, xy, velocity, heading) of the lines flown in turn, back and forth, U-turns between."""
    times: list[float] = []
    pos: list[np.ndarray] = []
    vel: list[np.ndarray] = []
    head: list[float] = []
    t, psi = 0.0, heading_rad
    for j, (a, b) in enumerate(lines):
        start, end = (a, b) if j % 2 == 0 else (b, a)
        if j > 0:  # a U-turn from the last line's end, turning right (heading + 180) or left
            offset, before = start - pos[-1], vel[-1] / speed
            t += _turn_duration(offset, before, speed, limits)
            psi += math.pi if offset @ np.array([before[1], -before[0]]) > 0 else -math.pi
        times += [t, t + float(np.linalg.norm(end - start)) / speed]
        pos += [start, end]
        vel += [speed * (end - start) / np.linalg.norm(end - start)] * 2
        head += [psi, psi]
        t = times[-1]
    return times, pos, vel, head


def plan_survey(
    settings: SurveyFlight, caster: RayCaster, seed: int, sequence: int, accept: Accept | None = None
) -> FlightPlan:
    """A lawnmower over the mesh (see ``SurveyFlight``); the sequence's frames are a window of it that
    starts at a random time, on lines at a random heading when none is set.

    Lines run straight at constant speed; each U-turn is one quintic Hermite piece (C2 throughout),
    long enough to keep the acceleration and the yaw rate within the limits. The area flown is the
    mesh's extent less the footprint's reach, so every frame sees only mesh over a full rectangle;
    ``accept``, the clearance and the limits are checked on every frame all the same, and a frame
    that fails is a SynthgenError (a survey is not redrawn). The overlaps hold over the highest
    surface sampled (where the footprint is smallest) and the reach is taken over the mesh's lowest
    point (where it is largest)."""
    s = settings
    s.validate()
    _check_seed(seed, sequence)
    rng = sequence_rng(seed, sequence)
    heading_deg = float(rng.uniform(0.0, 360.0)) if s.line_heading_deg is None else float(s.line_heading_deg)
    reverse = bool(rng.integers(0, 2))
    (x0, y0, z_low), (x1, y1, _) = caster.bounds
    ground, top = _ground_levels(caster)
    z = ground + s.height_m
    if z - top < s.min_clearance_m:
        raise SynthgenError(
            f"a survey {s.height_m:g} m above the ground level ({ground:.1f} m) passes "
            f"{z - top:.1f} m above the highest surface ({top:.1f} m): raise height_m"
        )
    # overlap where the footprint is smallest, over the highest surface; the area where it is largest
    along, across, _ = survey_footprint(s.intrinsics, z - top, s.tilt_deg)
    speed = min(s.speed_mps, (1 - s.forward_overlap) * along * s.rate_hz, s.limits.max_speed_mps)
    spacing = (1 - s.side_overlap) * across
    _, _, reach = survey_footprint(s.intrinsics, z - z_low, s.tilt_deg)  # over the mesh's lowest point
    inset = reach + s.margin_m
    lo, hi = np.array([x0 + inset, y0 + inset]), np.array([x1 - inset, y1 - inset])
    if not (lo < hi).all():
        raise SynthgenError(
            f"the mesh ({x1 - x0:.1f} x {y1 - y0:.1f} m) is too small for a survey at "
            f"{s.height_m:g} m: the camera's footprint reaches {reach:.1f} m from its nadir point: "
            "lower height_m"
        )
    h = math.radians(heading_deg)
    u, w = np.array([math.sin(h), math.cos(h)]), np.array([math.cos(h), -math.sin(h)])  # along; to its right
    corners = np.array([[lo[0], lo[1]], [hi[0], lo[1]], [lo[0], hi[1]], [hi[0], hi[1]]])
    wmin, wmax = float((corners @ w).min()), float((corners @ w).max())
    n_lines = int((wmax - wmin) // spacing) + 1
    offsets = (wmin + wmax) / 2 + (np.arange(n_lines) - (n_lines - 1) / 2) * spacing
    if reverse:
        offsets = offsets[::-1]
    t_std = _turn_duration(spacing * w, u, speed, s.limits)
    std = BPoly.from_derivatives(
        [0, t_std], [[np.zeros(2), speed * u, np.zeros(2)], [spacing * w, -speed * u, np.zeros(2)]]
    )
    bulge = float((std(np.linspace(0, t_std, 257)) @ u).max())  # how far a turn overshoots a line's end
    shrink = 0.0  # more, where turns between lines of unequal ends still leave the area
    for _ in range(SURVEY_FITS):
        lines = _survey_lines(offsets, u, w, lo + shrink, hi - shrink, bulge)
        if not lines:
            raise SynthgenError(
                f"the survey area is too small for a line with turns at {speed:g} m/s "
                f"(turns overshoot {bulge:.1f} m): lower the speed or the height"
            )
        times, pos, vel, head = _lawnmower(lines, speed, h, s.limits)
        xy = BPoly.from_derivatives(times, [[p, v, np.zeros(2)] for p, v in zip(pos, vel, strict=True)])
        dense = xy(dense_times_s(times[0], times[-1], 10.0))
        excess = max(float((lo - dense).max()), float((dense - hi).max()), 0.0)
        if excess <= 1e-9:
            break
        shrink += excess + 0.01
    else:
        raise SynthgenError(
            f"no survey pattern at {speed:g} m/s keeps inside the area the footprint allows: "
            "lower the speed or the height"
        )
    t = times[-1]
    total = t
    duration = (s.frames - 1) / s.rate_hz
    if duration > total + 1e-9:
        raise SynthgenError(
            f"the survey ({len(lines)} lines at {speed:.2f} m/s) takes {total:.1f} s; "
            f"{s.frames} frames at {s.rate_hz:g} Hz need {duration:.1f} s: fewer frames, a higher "
            f"rate or a larger mesh"
        )
    t_off = float(rng.uniform(0.0, total - duration))
    xi = np.array(times) - t_off
    zero3 = np.zeros(3)
    pos_bp = BPoly.from_derivatives(
        xi, [[np.array([p[0], p[1], z]), np.array([v[0], v[1], 0.0]), zero3] for p, v in zip(pos, vel, strict=True)]
    )
    tilt = math.radians(s.tilt_deg)
    ang_bp = BPoly.from_derivatives(xi, [[np.array([psi, tilt, 0.0]), zero3, zero3] for psi in head])
    traj = Trajectory(0.0, duration, pos_bp, GimbalAttitude(ang_bp))
    plan = FlightPlan(
        "survey",
        sequence,
        traj,
        frame_times_s(s.frames, s.rate_hz),
        PlanStats(attempts=1),
        {
            "line_heading_deg": heading_deg % 360.0,
            "speed_mps": speed,
            "line_spacing_m": spacing,
            "lines": len(lines),
            "footprint_along_m": along,
            "footprint_across_m": across,
            "altitude_m": z,
            "start_s": t_off,
            "survey_s": total,
        },
    )
    _check_fixed_plan(plan, caster, s.limits, s.min_clearance_m, accept, f"survey {sequence}", "the height or speed")
    return plan


def _check_fixed_plan(
    plan: FlightPlan,
    caster: RayCaster,
    limits: MotionLimits,
    clearance_m: float,
    accept: Accept | None,
    what: str,
    fix: str,
) -> None:
    """SynthgenError when a planned (not searched) sequence breaks a bound, flies too low or a frame
    fails ``accept``: such a plan is not redrawn, its settings are changed."""
    traj, times = plan.trajectory, plan.times_s
    broken = limit_violations(traj, dense_times_s(traj.t_start_s, traj.t_end_s, DENSE_PER_S), limits)
    if broken:
        name, (worst, bound) = next(iter(broken.items()))
        raise SynthgenError(f"{what}: its {name} reaches {worst:.3g}, above the bound {bound:g}: change {fix}")
    T = plan.poses()
    clearance = T[:, 2, 3] - caster.surface_height(T[:, :2, 3])
    low = np.flatnonzero(clearance < clearance_m)
    if len(low):
        i = int(low[0])
        raise SynthgenError(
            f"{what}: frame {i} (t = {times[i]:.2f} s) is {clearance[i]:.2f} m above the surface "
            f"below, less than {clearance_m:g} m: change {fix}"
        )
    if accept is not None:
        bad = [i for i, Ti in enumerate(T) if not accept(Ti)]
        if bad:
            raise SynthgenError(
                f"{what}: {len(bad)} of {len(T)} frames see past the mesh (the first at t = "
                f"{times[bad[0]]:.2f} s): change {fix}"
            )


# --- orbit ----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class OrbitFlight:
    """A circle of ``radius_m`` at ``height_m`` above the surface at ``centre_xy`` (local frame; None: the
    centre of the mesh's extent), at ``speed_mps``, the camera looking at that surface point with its
    image top towards it. Start bearing and direction are drawn per sequence."""

    frames: int
    rate_hz: float
    radius_m: float = 30.0
    height_m: float = 40.0
    speed_mps: float = 5.0
    centre_xy: tuple[float, float] | None = None
    limits: MotionLimits = field(default_factory=MotionLimits)
    min_clearance_m: float = 1.0

    def validate(self) -> None:
        check_sequence_timing(self.frames, self.rate_hz)
        for name in ("radius_m", "height_m", "speed_mps"):
            if not getattr(self, name) > 0:
                raise SynthgenError(f"orbit {name} must be positive, got {getattr(self, name)!r}")
        self.limits.validate()


def plan_orbit(
    settings: OrbitFlight, caster: RayCaster, seed: int, sequence: int, accept: Accept | None = None
) -> FlightPlan:
    """An orbit (see ``OrbitFlight``): analytic circle, heading turning at the orbit's rate and a fixed
    pitch atan(radius / height), so the optical axis passes through the centre at every instant.
    SynthgenError when the speed, centripetal acceleration v^2/r or turn rate v/r break the limits,
    or a frame is too low or fails ``accept``."""
    s = settings
    s.validate()
    _check_seed(seed, sequence)
    rng = sequence_rng(seed, sequence)
    phase = float(rng.uniform(0.0, 2 * math.pi))
    sense = 1.0 if rng.integers(0, 2) else -1.0
    if s.centre_xy is None:
        (x0, y0, _), (x1, y1, _) = caster.bounds
        cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    else:
        cx, cy = (float(c) for c in s.centre_xy)
    cz = float(caster.surface_height(np.array([[cx, cy]]))[0])
    if not math.isfinite(cz):
        raise SynthgenError(f"orbit centre ({cx:.1f}, {cy:.1f}) has no surface below it")
    rate = sense * s.speed_mps / s.radius_m
    duration = (s.frames - 1) / s.rate_hz
    path = CirclePath((cx, cy, cz + s.height_m), s.radius_m, phase, rate)
    psi0 = phase + math.pi  # the image top towards the centre
    pitch = math.atan2(s.radius_m, s.height_m)
    ang = BPoly.from_derivatives(
        [0.0, duration],
        [
            [[psi0, pitch, 0.0], [rate, 0.0, 0.0], [0.0, 0.0, 0.0]],
            [[psi0 + rate * duration, pitch, 0.0], [rate, 0.0, 0.0], [0.0, 0.0, 0.0]],
        ],
    )
    traj = Trajectory(0.0, duration, path, GimbalAttitude(ang))
    plan = FlightPlan(
        "orbit",
        sequence,
        traj,
        frame_times_s(s.frames, s.rate_hz),
        PlanStats(attempts=1),
        {
            "centre_m": [cx, cy, cz],
            "start_bearing_deg": math.degrees(phase),
            "clockwise": sense > 0,
            "off_nadir_deg": math.degrees(pitch),
        },
    )
    _check_fixed_plan(
        plan, caster, s.limits, s.min_clearance_m, accept, f"orbit {sequence}", "the radius, height or speed"
    )
    return plan


# --- poses from a file ----------------------------------------------------------------------------

TUM_COLUMNS = "t tx ty tz qx qy qz qw"
QUATERNION_NORM_TOL = 1e-3  # files print quaternions to a few digits; farther from unit is not a rotation


def _checked_series(
    path: Path, times: list[float], T: list[np.ndarray], lines: list[int]
) -> tuple[np.ndarray, np.ndarray]:
    if len(times) < 2:
        raise SynthgenError(f"pose file {path} holds {len(times)} pose(s); a trajectory needs at least 2")
    t = np.array(times)
    steps = np.flatnonzero(~(np.diff(t) > 0))
    if len(steps):
        i = int(steps[0]) + 1
        raise SynthgenError(
            f"pose file {path} line {lines[i]}: time {t[i]!r} does not increase (the pose before is at {t[i - 1]!r})"
        )
    return t, np.stack(T)


def read_tum(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """A TUM RGB-D trajectory: lines ``t tx ty tz qx qy qz qw`` (``#`` comments), each the time (s), the
    camera's optical centre and the orientation of its optical frame (x right, y down, z forward:
    OpenCV axes) relative to the world, quaternion scalar last. -> ((N,) times, (N, 4, 4) T_world_from_cam)."""
    p = Path(path)
    try:
        text = p.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise SynthgenError(f"pose file {p}: cannot read it ({exc.__class__.__name__})") from None
    times: list[float] = []
    poses: list[np.ndarray] = []
    lines: list[int] = []
    for n, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        cells = line.replace(",", " ").split()
        try:
            values = [float(c) for c in cells]
        except ValueError:
            raise SynthgenError(
                f"pose file {p} line {n}: expected numbers ({TUM_COLUMNS}), got {line[:60]!r}"
            ) from None
        if len(values) != 8:
            raise SynthgenError(f"pose file {p} line {n}: expected 8 numbers ({TUM_COLUMNS}), got {len(values)}")
        if not np.isfinite(values).all():
            raise SynthgenError(f"pose file {p} line {n}: not a finite number in {line[:60]!r}")
        q = np.array(values[4:])
        norm = float(np.linalg.norm(q))
        if abs(norm - 1) > QUATERNION_NORM_TOL:
            raise SynthgenError(f"pose file {p} line {n}: the quaternion qx qy qz qw has norm {norm:.4g}, not 1")
        T = np.eye(4)
        T[:3, :3] = Rotation.from_quat(q / norm).as_matrix()
        T[:3, 3] = values[1:4]
        times.append(values[0])
        poses.append(T)
        lines.append(n)
    return _checked_series(p, times, poses, lines)


POSE_CSV_COLUMNS = ("t", *(f"T{r}{c}" for r in range(4) for c in range(4)))


def read_timed_csv(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """A poses CSV (``synthgen.poses.sfm.csvfile``'s columns, T00..T33 = T_world_from_cam row-major, OpenCV
    axes) with a ``t`` column of times in seconds; other columns are ignored."""
    p = Path(path)
    try:
        with open(p, newline="") as f:
            rows = list(csv.DictReader(f, skipinitialspace=True))
            names = [n.strip() for n in (rows[0].keys() if rows else [])]
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise SynthgenError(f"pose file {p}: cannot read it as CSV ({exc.__class__.__name__})") from None
    missing = [c for c in POSE_CSV_COLUMNS if c not in names]
    if rows and missing:
        raise SynthgenError(
            f"pose file {p}: the header lacks {', '.join(missing[:4])}{' ...' * (len(missing) > 4)} "
            f"(a timed poses CSV has t and T00..T33)"
        )
    times: list[float] = []
    poses: list[np.ndarray] = []
    lines: list[int] = []
    for n, row in enumerate(rows, start=2):
        row = {k.strip(): v for k, v in row.items() if k is not None}
        try:
            values = [float(row[c]) for c in POSE_CSV_COLUMNS]
        except (TypeError, ValueError) as exc:
            raise SynthgenError(f"pose file {p} line {n}: {exc}") from None
        if not np.isfinite(values).all():
            raise SynthgenError(f"pose file {p} line {n}: not a finite number in t, T00..T33")
        T = np.array(values[1:]).reshape(4, 4)
        R = T[:3, :3]
        if not (
            np.allclose(T[3], [0, 0, 0, 1]) and np.allclose(R.T @ R, np.eye(3), atol=1e-6) and np.linalg.det(R) > 0
        ):
            raise SynthgenError(
                f"pose file {p} line {n}: T00..T33 must be a rigid transform (rotation, translation, 0 0 0 1)"
            )
        times.append(values[0])
        poses.append(T)
        lines.append(n)
    return _checked_series(p, times, poses, lines)


def read_timed_poses(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """``read_timed_csv`` for a .csv file, ``read_tum`` for anything else."""
    return read_timed_csv(path) if Path(path).suffix.lower() == ".csv" else read_tum(path)


@dataclass(frozen=True)
class PoseFile:
    """Poses from ``path`` (TUM or timed CSV, in the mesh's world coordinates; ``offset_m`` the mesh's
    offset, world = local + offset). Sequence s holds frames k = 0 .. frames - 1 at
    t_first + (s frames + k) / rate_hz: consecutive windows of the file, t_first its first pose's time or,
    with ``span_s``, the span's start (the frames must then lie inside the span).

    A replay is a record of what was flown: a frame that sees past the mesh is kept (rendered with depth 0
    where no surface is) and counted in the plan's ``frames_past_mesh``; ``strict`` refuses it instead."""

    path: str
    frames: int
    rate_hz: float
    offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    log: LogOptions = LogOptions()  # a flight log's options (``synthgen.poses.logs.replay``)
    span_s: tuple[float, float] | None = None  # (T0, T1) on the file's clock; None: from its first pose
    strict: bool = False

    def validate(self) -> None:
        check_sequence_timing(self.frames, self.rate_hz)


SPAN_TOL_S = 1e-9
AIRBORNE = "the airborne span: PX4 vehicle_land_detected"


@dataclass(frozen=True)
class ReplaySpan:
    """The window of a pose file or log a replay renders, and why: ``--span``, a ULog's airborne span (its
    land detector's ``landed`` false), or the whole file. ``logged_s``: the span of its poses; ``captures``:
    the camera's logged instants inside the window (``--at captures``; None otherwise)."""

    t0_s: float
    t1_s: float
    why: str
    logged_s: tuple[float, float]
    captures: int | None = None
    source: str = "log"  # log | pose file

    def frames(self, rate_hz: float) -> int:
        """Frames at exact 1/rate steps from the window's start that lie inside it: floor((t1 - t0) rate) + 1
        (a step within 1e-9 of the end counts as inside)."""
        return math.floor((self.t1_s - self.t0_s) * rate_hz + 1e-9) + 1

    def record(self) -> dict[str, Any]:
        return {"t_s": [self.t0_s, self.t1_s], "from": self.why, "logged_s": list(self.logged_s), "of": self.source}


def replay_span(path: str, log: LogOptions, span_s: tuple[float, float] | None = None) -> ReplaySpan:
    """The window a replay of ``path`` renders: ``span_s`` (``--span``, inside the poses), else a ULog's
    airborne span (the longest, where it took off more than once), else the file's whole span."""
    captures = None
    if is_log(path):
        flight = read_flight(path, log.topic, log.frame, log.imu_topic, log.camera_mount is None)
        times = flight.times_s
    else:
        flight, times = None, read_timed_poses(path)[0]
    lo, hi = float(times[0]), float(times[-1])
    what = f"{path}'s poses span {lo:.3f}-{hi:.3f} s (the log's own clock, as the frames' t)"
    if span_s is not None:
        t0, t1 = float(span_s[0]), float(span_s[1])
        if t0 < lo - SPAN_TOL_S or t1 > hi + SPAN_TOL_S:
            raise SynthgenError(f"--span {t0:g} {t1:g} is not inside the logged poses: {what}")
        why = "--span"
    elif flight is not None and flight.landed is not None:
        spans = airborne_spans(flight)
        if not spans:
            raise SynthgenError(
                f"{path}: its vehicle_land_detected never says airborne (landed false) while poses are logged; "
                f"{what}: give --span T0 T1, or --frames K to replay from the first pose"
            )
        t0, t1 = max(spans, key=lambda ab: ab[1] - ab[0])
        why = AIRBORNE if len(spans) == 1 else f"{AIRBORNE}, the longest of its {len(spans)} flights"
    else:
        t0, t1 = lo, hi
        why = (
            "the whole file"
            if flight is None
            else "the whole log" + (": no vehicle_land_detected" if flight.source == "ulog" else "")
        )
    if log.at == "captures" and flight is not None:
        captures = len(captures_inside(path, flight, (t0, t1)))
    return ReplaySpan(t0, t1, why, (lo, hi), captures, "log" if flight is not None else "pose file")


def plan_file(
    settings: PoseFile, caster: RayCaster | None, seed: int, sequence: int, accept: Accept | None = None
) -> FlightPlan:
    """The file's poses as a trajectory (``Trajectory.through_poses``), one window of it per sequence.
    ``seed`` plays no part. ``accept``, when given, is checked on every frame (SynthgenError)."""
    s = settings
    s.validate()
    _check_seed(seed, sequence)
    offset = np.array(s.offset_m, dtype=np.float64)
    info: dict[str, Any] = {}
    captures: np.ndarray | None = None
    if is_log(s.path):
        if caster is None:
            raise ValueError("a flight log is placed on the mesh: plan_file needs its caster")
        surface, bounds = _surface_world(caster, offset)
        rep = replay(s.path, s.log, surface, bounds)
        times, T_world, info = rep.times_s, rep.T_world_from_cam, rep.info
        if s.log.at == "captures":
            captures = capture_frames(s.path, rep.flight, s.frames, sequence, s.span_s)
    else:
        if s.log.given():
            raise SynthgenError(
                f"{', '.join(s.log.given())}: for flight logs (PX4 ULog, ROS bags, MCAP); {s.path} is a TUM / "
                "CSV pose file"
            )
        times, T_world = read_timed_poses(s.path)
    traj = Trajectory.through_poses(times, local_from_world(T_world, offset))
    span = None
    if s.span_s is not None:  # the window replayed, and why (recorded only where one is: older jobs keep theirs)
        span = replay_span(s.path, s.log, s.span_s)
        try:
            default: ReplaySpan | None = replay_span(s.path, s.log)
        except SynthgenError:  # a land detector that never said airborne: the span is --span's
            default = None
        if (
            default is not None
            and abs(default.t0_s - span.t0_s) <= SPAN_TOL_S
            and abs(default.t1_s - span.t1_s) <= SPAN_TOL_S
        ):
            span = dataclasses.replace(span, why=default.why)
        info = {**info, "span": span.record()}
    start, end = (float(times[0]), float(times[-1])) if span is None else (span.t0_s, span.t1_s)
    if captures is not None:
        frames = captures
    else:
        t0 = start + sequence * s.frames / s.rate_hz
        frames = frame_times_s(s.frames, s.rate_hz, t0)
    if frames[-1] > end + SPAN_TOL_S:
        if span is not None:
            raise SynthgenError(
                f"the replayed span of {s.path}, {start:.3f}-{end:.3f} s ({span.why}), holds "
                f"{span.frames(s.rate_hz)} frames at {s.rate_hz:g} Hz; sequence {sequence} of {s.frames} frames "
                f"needs {frames[-1] - start:.2f} s of it"
            )
        raise SynthgenError(
            f"pose file {s.path} spans {times[-1] - times[0]:.2f} s; sequence {sequence} of {s.frames} "
            f"frames at {s.rate_hz:g} Hz needs {frames[-1] - times[0]:.2f} s of it"
        )
    plan = FlightPlan("file", sequence, traj, frames, PlanStats(attempts=1), {"poses": len(times), **info})
    if info and caster is not None:
        surface, bounds = _surface_world(caster, offset)
        check_over_mesh(s.path, frames, world_from_local(plan.poses(), offset), surface, bounds)
    if accept is not None:
        bad = [i for i, Ti in enumerate(plan.poses()) if not accept(Ti)]
        if bad and s.strict:
            raise SynthgenError(
                f"pose file {s.path}: {len(bad)} of {len(frames)} frames of sequence {sequence} see "
                f"past the mesh (the first at t = {frames[bad[0]]:.3f} s)"
            )
        if bad:  # a record of what was flown: rendered with depth 0 where no surface is, and counted
            plan.info["frames_past_mesh"] = {"count": len(bad), "frames": bad, "t_s": [float(frames[i]) for i in bad]}
    return plan


def _surface_world(caster: RayCaster, offset: np.ndarray) -> tuple[Callable[[np.ndarray], np.ndarray], np.ndarray]:
    """The mesh's surface height and extent in its world coordinates (a flight log's placement works there)."""

    def surface(xy_world: np.ndarray) -> np.ndarray:
        return caster.surface_height(np.asarray(xy_world, np.float64) - offset[:2]) + offset[2]

    return surface, caster.bounds + offset


Planner = Callable[..., FlightPlan]
PLANNERS: dict[str, Planner] = {"random": plan_random, "survey": plan_survey, "orbit": plan_orbit, "file": plan_file}
