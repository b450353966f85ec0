"""A stereo pair of a rig (``--stereo A B``): its rectified images and their exact disparity.

``cv2.stereoRectify`` (``cv2.fisheye.stereoRectify`` for two equidistant lenses) gives the pair's rectifying
rotations R1, R2 and the rectified cameras' projections P1, P2 (``CALIB_ZERO_DISPARITY``, ``alpha = 0``: every
rectified pixel inside both cameras' views). Instead of resampling the two renders, the rectified pair is
rendered itself: two pinhole cameras of K = P1[:3, :3] at ``T_cam0_from_left = T_cam0_from_A @ [R1^T | 0]`` and
``T_cam0_from_right = T_cam0_from_B @ [R2^T | 0]``, so its images are as sharp as any render and its disparity
is exact per pixel: ``d = fx B / Z`` from the left view's planar depth Z, with B = -P2[0, 3] / fx; a surface
point seen at (u, v) on the left is at (u - d, v) on the right. Members ``stereo.left.png``,
``stereo.right.png`` and ``stereo.disparity.exr`` (float32 pixels); the JSON's ``stereo`` holds the pair, K, the
baseline and both rectified poses. Both rectified cameras obey the sky rule, as the rig's own do.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from synthgen.camera.model import NO_DISTORTION, Intrinsics
from synthgen.camera.rig import RigCamera
from synthgen.errors import SynthgenError
from synthgen.rigid import world_pose
from synthgen.settings import Group

if TYPE_CHECKING:
    from synthgen.sensors.context import JobFacts
    from synthgen.sensors.rig import Capture

LEFT, RIGHT = "stereo.left", "stereo.right"  # the rectified cameras' names (their members' and the render's)


def rotation_only(R: np.ndarray) -> np.ndarray:
    """A 4 x 4 of a rotation alone."""
    T = np.eye(4)
    T[:3, :3] = R
    return T


@dataclass(frozen=True)
class Rectification:
    """A rectified pair: its names, the rectified pinhole camera (the same K and size for both), the baseline and
    each rectified camera's mount on cam0."""

    pair: tuple[str, str]
    camera: Intrinsics
    baseline_m: float
    T_cam0_from_left: np.ndarray
    T_cam0_from_right: np.ndarray

    @classmethod
    def of(cls, pair: tuple[str, str], cameras: dict[str, tuple[Intrinsics, np.ndarray]]) -> Rectification:
        """Rectify the pair (``cameras``: each camera's lens and ``T_cam0_from_cam`` by name); one line for a pair
        of two sizes, or one above the other."""
        import cv2  # OpenCV: only for a job with a stereo pair (the CLI starts without it)

        (intr_a, T_a), (intr_b, T_b) = cameras[pair[0]], cameras[pair[1]]
        if (intr_a.width, intr_a.height) != (intr_b.width, intr_b.height):
            raise SynthgenError(
                f"--stereo {pair[0]} {pair[1]}: the pair is {intr_a.width}x{intr_a.height} and "
                f"{intr_b.width}x{intr_b.height}; a stereo pair is of one size"
            )
        T_b_from_a = np.linalg.solve(T_b, T_a)  # p_B = R p_A + t, as cv2.stereoRectify takes them
        R, t = T_b_from_a[:3, :3], T_b_from_a[:3, 3].reshape(3, 1)
        size = (intr_a.width, intr_a.height)
        fisheye = intr_a.distortion.model == intr_b.distortion.model == "equidistant"
        if fisheye:
            R1, R2, P1, P2, _ = cv2.fisheye.stereoRectify(
                intr_a.K, _coeffs(intr_a), intr_b.K, _coeffs(intr_b), size, R, t, cv2.fisheye.CALIB_ZERO_DISPARITY,
                balance=0.0,
            )  # fmt: skip
        else:  # radtan or pinhole; a mixed pair rectifies as pinholes (the rectified cameras are rendered anyway)
            mixed = "equidistant" in (intr_a.distortion.model, intr_b.distortion.model)
            D_a, D_b = (np.zeros(4), np.zeros(4)) if mixed else (_coeffs(intr_a), _coeffs(intr_b))
            R1, R2, P1, P2, *_ = cv2.stereoRectify(
                intr_a.K, D_a, intr_b.K, D_b, size, R, t, flags=cv2.CALIB_ZERO_DISPARITY, alpha=0.0
            )
        if abs(P2[1, 3]) > 1e-9 * max(1.0, abs(P2[0, 3])) or not P2[0, 3] < 0:
            raise SynthgenError(
                f"--stereo {pair[0]} {pair[1]}: {pair[1]} is not to the right of {pair[0]} (OpenCV rectifies this "
                f"pair {'one above the other' if abs(P2[1, 3]) > abs(P2[0, 3]) else 'the other way round'}): name "
                "the left camera first, of a pair side by side"
            )
        fx = float(P1[0, 0])
        camera = Intrinsics(
            size[0], size[1], fx, float(P1[1, 1]), float(P1[0, 2]), float(P1[1, 2]), distortion=NO_DISTORTION
        )
        return cls(
            pair,
            camera,
            float(-P2[0, 3] / fx),
            T_a @ rotation_only(np.asarray(R1).T),
            T_b @ rotation_only(np.asarray(R2).T),
        )

    def views(self) -> tuple[RigCamera, RigCamera]:
        from synthgen.camera.calibration import CameraCalibration

        c = self.camera
        rectified = CameraCalibration(c.width, c.height, c.fx, c.fy, c.cx, c.cy, "rectified " + " ".join(self.pair))
        return RigCamera(LEFT, rectified, self.T_cam0_from_left), RigCamera(RIGHT, rectified, self.T_cam0_from_right)

    def as_dict(self) -> dict[str, Any]:
        return {
            "pair": list(self.pair),
            "width": self.camera.width,
            "height": self.camera.height,
            "K": self.camera.K.tolist(),
            "baseline_m": self.baseline_m,
            "T_cam0_from_left": self.T_cam0_from_left.tolist(),
            "T_cam0_from_right": self.T_cam0_from_right.tolist(),
        }


def _coeffs(intr: Intrinsics) -> np.ndarray:
    return np.asarray(intr.distortion.coeffs or (0.0, 0.0, 0.0, 0.0), dtype=np.float64)


@dataclass(frozen=True)
class StereoConfig(Group):
    """A stereo pair of the rig (``--stereo A B``): the left camera first."""

    KEYS: ClassVar[dict[str, str]] = {"pair": "stereo"}

    pair: tuple[str, ...] = ()

    @staticmethod
    def add_arguments(p: argparse._ActionsContainer) -> None:
        p.add_argument(
            "--stereo",
            nargs=2,
            metavar=("LEFT", "RIGHT"),
            help="two cameras of --rig as a stereo pair (e.g. cam0 cam1): stereo.left.png, stereo.right.png "
            "(rectified) and stereo.disparity.exr (exact, in pixels)",
        )

    def rectification(self, job: JobFacts) -> Rectification:
        assert job.camera is not None
        cameras = {"cam0": (job.camera, np.eye(4)), **{c.name: (c.calibration, c.T_cam0_from_cam) for c in job.rig}}
        return Rectification.of((self.pair[0], self.pair[1]), cameras)

    def check(self, job: JobFacts) -> None:
        if not self.pair:
            return
        if not (
            isinstance(self.pair, (tuple, list)) and len(self.pair) == 2 and all(isinstance(n, str) for n in self.pair)
        ):
            raise SynthgenError(f"--stereo takes two camera names, got {self.pair!r}")
        if not job.rig:
            raise SynthgenError("--stereo names two cameras of a rig: it needs --rig FILE")
        known = ["cam0", *(c.name for c in job.rig)]
        unknown = [n for n in self.pair if n not in known]
        if unknown or self.pair[0] == self.pair[1]:
            why = f"the rig has no {', '.join(unknown)}" if unknown else "a pair is two cameras"
            raise SynthgenError(f"--stereo {' '.join(self.pair)}: {why} (it has {', '.join(known)})")
        self.rectification(job)

    def record(self, settings: dict[str, Any], job: JobFacts) -> None:
        """The pair's names, only while a pair is given (the record of datasets before stereo pairs)."""
        if not settings["stereo"]:
            settings.pop("stereo")

    def sensor(self, seed: int, job: JobFacts) -> StereoPair | None:
        return StereoPair(self.rectification(job)) if self.pair else None


@dataclass(frozen=True)
class StereoPair:
    """The rectified pair's render (two views, ``Rig.cameras``) and its members."""

    key: ClassVar[str] = "stereo"
    rectification: Rectification

    @property
    def views(self) -> tuple[RigCamera, RigCamera]:
        return self.rectification.views()

    def record(self) -> dict[str, Any]:
        return self.rectification.as_dict()

    def members(self, capture: Capture) -> tuple[dict[str, Any], dict[str, Any]]:
        from synthgen.camera.visibility import surface_depth  # the ray caster's module: not at the CLI's start

        r = self.rectification
        left, right = capture.frame.views[LEFT], capture.frame.views[RIGHT]
        depth = surface_depth(left.depth).astype(np.float64)  # a still's: every pixel (the sky rule)
        d = np.divide(r.camera.fx * r.baseline_m, depth, out=np.zeros_like(depth), where=depth > 0)
        disparity = d.astype(np.float32)  # 0 where a sequence's frame sees past the mesh
        offset = np.zeros(3) if capture.offset is None else capture.offset
        poses = {}
        for name, T in (("T_world_from_left", r.T_cam0_from_left), ("T_world_from_right", r.T_cam0_from_right)):
            poses[name] = world_pose(capture.T_local_from_cam @ T, offset).tolist()
        entry = {
            "pair": list(r.pair),
            "width": r.camera.width,
            "height": r.camera.height,
            "K": r.camera.K.tolist(),
            "baseline_m": r.baseline_m,
            **poses,
        }
        return {"stereo.left.png": left.rgb, "stereo.right.png": right.rgb, "stereo.disparity.exr": disparity}, entry
