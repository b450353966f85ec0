"""The search for each sample's pose: candidates in order until one passes the ray-cast checks.

Render and dry run build it the same way (``PoseSearch.for_mesh``), so a dry run shows the poses
a render writes: the same candidates, bounds and caster.

Candidate ``attempt`` of sample ``index`` is drawn from its own random stream keyed by
(seed, index, attempt): a sample never depends on how many candidates other samples rejected,
so the dataset is the same whatever the order or the number of workers.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterator
from typing import Any, ClassVar

import numpy as np

from synthgen.camera.model import Intrinsics
from synthgen.camera.pose import Pose, camera_rotation
from synthgen.camera.rolling import RollingShutter
from synthgen.camera.visibility import camera_sees_only_mesh, depth_is_valid, sees_only_mesh
from synthgen.config import RenderConfig, effects_of, intrinsics_of
from synthgen.dataset.kinds import STILLS, DatasetKind
from synthgen.errors import SynthgenError
from synthgen.mesh import proxy
from synthgen.mesh.load import Mesh
from synthgen.mesh.raycast import RayCaster
from synthgen.poses.gsd import TextureGsd, gsd_of
from synthgen.render.session import Frame
from synthgen.sensors.rig import Rejections, Rig, distribution, encode_sample

XY_DRAWS = 64  # horizontal positions tried per candidate before it counts as "no surface below"
SurfaceFn = Callable[[np.ndarray], np.ndarray]  # (N, 2) xy -> (N,) height of the uppermost surface, NaN if none

# Above this many triangles pose checks run on the mesh's cached proxy. Below it the exact mesh is
# cheaper: decimating 5 M triangles takes more memory than Embree's BVH of them, and only pays
# where every worker and every later job of a huge mesh saves loading its full BVH.
PROXY_ABOVE_FACES = 10_000_000


def pose_check_mesh(mesh: Mesh) -> Mesh:
    """What the ray caster gets; the rendered full-resolution depth check stays authoritative."""
    return proxy.proxy(mesh, proxy.PROXY_FACES) if len(mesh.faces) > PROXY_ABOVE_FACES else mesh


class PoseSearch:
    """Finds the first acceptable candidate of a sample, counting why the others failed.

    As a ``PoseSource`` it also redraws a sample whose render saw background, and records each
    sample's rejections in its JSON.
    """

    kind: ClassVar[DatasetKind] = STILLS

    @staticmethod
    def statistics(metas: list[dict[str, Any]]) -> dict[str, Any]:
        """What the manifest states of the samples: the poses' distribution (``distribution``)."""
        return distribution(metas)

    def __init__(
        self,
        config: RenderConfig,
        mesh: Mesh,
        caster: RayCaster,
        intr: Intrinsics,
        gsd: TextureGsd | None = None,
        rig: Rig | None = None,
    ) -> None:
        self.config, self.caster, self.intr = config, caster, intr
        # The full mesh's texel footprints and caster (``gsd_of``), where the job records or bounds the blur
        # ratio; the checks may cast against a proxy.
        self.gsd = gsd
        self.xy_bounds = mesh.bounds[:, :2]
        self.offset = mesh.offset
        self.rig = config.rig() if rig is None else rig  # the job's, handed over; built here for a dry run
        self.rolling = RollingShutter.of(effects_of(config), config.seed)
        self.tried = 0
        self.passed = 0
        self.rendered_background = 0
        self._rejections: dict[int, Rejections] = {}  # of the samples between first() and encoder()

    @classmethod
    def for_mesh(cls, config: RenderConfig, mesh: Mesh, rig: Rig | None = None) -> PoseSearch:
        """Candidates over the full mesh's extent, checked on what ``pose_check_mesh`` gives."""
        checks = pose_check_mesh(mesh)
        caster = RayCaster(checks.vertices, checks.faces)
        gsd = gsd_of(config, mesh, caster if checks is mesh else None)  # the full mesh's, not a proxy's
        return cls(config, mesh, caster, intrinsics_of(config), gsd, rig)

    @staticmethod
    def configured(config: RenderConfig, mesh: Mesh) -> RenderConfig:
        """The settings as given: the random search completes none."""
        return config

    def new_rejections(self) -> Rejections:
        """A sample's counts: with a blur count only where ``--max-blur`` is given (else its JSON is as before)."""
        return Rejections(blur=None if self.config.search.max_blur is None else 0)

    @property
    def rejected(self) -> int:
        """Candidates turned down so far, before or after rendering."""
        return self.tried - self.passed + self.rendered_background

    def first(self, index: int) -> Pose:
        self._rejections[index] = self.new_rejections()
        return self.find(index, 0, self._rejections[index])

    def row_poses(self, pose: Pose) -> np.ndarray | None:
        """Each candidate's own rows: the sample's drawn velocity from that candidate's pose."""
        return None if self.rolling is None else self.rolling.still(pose.index, pose.T_local_from_cam, self.intr.height)

    def redo(self, pose: Pose, frame: Frame) -> Pose | None:
        """None when the render is kept; the next candidate when the pre-check missed a hole (in any camera of
        a rig)."""
        if depth_is_valid(frame.depth) and all(depth_is_valid(view.depth) for view in frame.views.values()):
            return None
        rej = self._rejections[pose.index]
        rej.render += 1
        self.rendered_background += 1
        return self.find(pose.index, pose.attempt + 1, rej)

    def units(self, indices: range) -> Iterator[range]:
        return (range(i, i + 1) for i in indices)

    def encoder(self, pose: Pose) -> Callable[[Frame], dict[int, dict[str, bytes]]]:
        rej, intr, offset, rig, caster = self._rejections.pop(pose.index), self.intr, self.offset, self.rig, self.caster
        return lambda frame: {pose.index: encode_sample(pose, frame, intr, rej, offset, rig, caster)}

    def _sees_only_mesh(self, pose: Pose) -> bool:
        """The pre-check of the sky rule: the job's camera, then each of a rig's other cameras from its mount."""
        if not sees_only_mesh(self.caster, pose, self.intr):
            return False
        return all(
            camera_sees_only_mesh(self.caster, pose.T_local_from_cam @ c.T_cam0_from_cam, c.calibration)
            for c in self.rig.cameras
        )

    def find(self, index: int, start: int, rej: Rejections) -> Pose:
        for attempt in range(start, self.config.search.max_attempts):
            self.tried += 1
            pose = draw_candidate(self.config, self.xy_bounds, self.caster.surface_height, index, attempt)
            if pose is None:
                rej.no_surface += 1
            elif self.config.search.precheck and not self._sees_only_mesh(pose):
                rej.precheck += 1
            elif self.gsd is not None:
                gsd = self.gsd.of_view(pose.T_local_from_cam, self.intr)
                limit = self.config.search.max_blur
                if limit is not None and not (gsd.blur_ratio is not None and gsd.blur_ratio <= limit):
                    rej.blur = (rej.blur or 0) + 1
                    continue
                self.passed += 1
                return dataclasses.replace(pose, gsd=gsd.as_dict())
            else:
                self.passed += 1
                return pose
        rate = 100.0 * self.passed / max(self.tried, 1)
        lo, hi = self.config.search.altitude
        blur = f", {rej.blur} blurrier than --max-blur {self.config.search.max_blur:g}" if rej.blur is not None else ""
        hint = (
            f"the texture is too coarse for the camera at {lo:g} m: raise --altitude MIN or --max-blur (the dry "
            "run with --max-blur draws the ratio against altitude)"
            if rej.blur and rej.blur >= rej.no_surface + rej.precheck + rej.render
            else f"the mesh is probably too small for the camera footprint at {hi:g} m: lower --altitude MAX or --tilt"
        )
        raise SynthgenError(
            f"no usable camera pose for sample {index} after {self.config.search.max_attempts} candidates "
            f"({rej.no_surface} had no surface below, {rej.precheck} saw past the mesh, {rej.render} rendered "
            f"background{blur}); {self.passed} of {self.tried} candidates passed so far ({rate:.2f}%). "
            f"{hint[0].upper()}{hint[1:]}"
        )


def candidate_rng(seed: int, index: int, attempt: int) -> np.random.Generator:
    return np.random.default_rng([seed, index, attempt])


def draw_candidate(
    config: RenderConfig, xy_bounds: np.ndarray, surface: SurfaceFn, index: int, attempt: int
) -> Pose | None:
    """One candidate pose, or None when none of its horizontal positions has a surface below."""
    rng = candidate_rng(config.seed, index, attempt)
    (x0, y0), (x1, y1) = xy_bounds
    xy = np.column_stack([rng.uniform(x0, x1, XY_DRAWS), rng.uniform(y0, y1, XY_DRAWS)])
    lo, hi = config.search.altitude
    altitude = float(rng.uniform(lo, hi))
    tx, ty = (float(v) for v in rng.uniform(-config.search.tilt, config.search.tilt, 2))
    yaw = float(rng.uniform(-config.search.yaw, config.search.yaw))
    sun_el = (
        float(rng.uniform(20.0, 70.0)) if config.render.sun_elevation is None else float(config.render.sun_elevation)
    )
    sun_az = float(rng.uniform(0.0, 360.0)) if config.render.sun_azimuth is None else float(config.render.sun_azimuth)
    ground = surface(xy)
    hits = np.flatnonzero(np.isfinite(ground))
    if len(hits) == 0:
        return None
    k = int(hits[0])
    gz = float(ground[k])
    T = np.eye(4)
    T[:3, :3] = camera_rotation(tx, ty, yaw)
    T[:3, 3] = [xy[k, 0], xy[k, 1], gz + altitude]
    return Pose(index, attempt, T, altitude, gz, tx, ty, yaw, sun_el, sun_az)
