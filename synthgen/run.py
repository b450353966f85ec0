"""The main job: config -> mesh -> poses -> rendered frames -> shards -> manifest.

``render(config)`` is the typed Python API behind ``synthgen render``. It is resumable: samples
already staged or packed are kept, and since sample i depends only on (seed, i), finishing a
job later gives the bytes an uninterrupted run would have written.
"""

from __future__ import annotations

import json
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from synthgen.camera import Intrinsics
from synthgen.config import RenderConfig
from synthgen.dataset.codec import encode_depth_exr, encode_json, encode_png
from synthgen.dataset.reader import iter_shard_meta
from synthgen.dataset.writer import STATE_DIR, DatasetWriter, atomic_write, key_of
from synthgen.errors import SynthgenError
from synthgen.mesh import Mesh, load_mesh
from synthgen.poses import Pose, draw_candidate
from synthgen.progress import Progress
from synthgen.render.session import BlenderSession, Frame, SceneSpec
from synthgen.visibility import RayCaster, depth_is_valid

IN_FLIGHT = 2  # frames queued in Blender at once: the host prepares one while Blender renders one
REJECTION_KINDS = ("no_surface", "precheck", "render")


@dataclass
class Rejections:
    """Why candidates of one sample were turned down (recorded in the sample's JSON)."""

    no_surface: int = 0
    precheck: int = 0
    render: int = 0

    def as_dict(self) -> dict[str, int]:
        return {k: getattr(self, k) for k in REJECTION_KINDS}


@dataclass(frozen=True)
class RenderSummary:
    out: Path
    num_samples: int
    rendered_now: int
    stats: dict[str, Any]
    seconds: float
    manifest: dict[str, Any] = field(repr=False)


def intrinsics_of(config: RenderConfig) -> Intrinsics:
    c = config.resolved()
    assert c.fx is not None and c.fy is not None and c.cx is not None and c.cy is not None
    return Intrinsics(c.width, c.height, c.fx, c.fy, c.cx, c.cy)


class PoseSearch:
    """Finds the first acceptable candidate of a sample, counting why the others failed."""

    def __init__(self, config: RenderConfig, mesh: Mesh, caster: RayCaster, intr: Intrinsics) -> None:
        self.config, self.caster, self.intr = config, caster, intr
        self.xy_bounds = mesh.bounds[:, :2]
        self.tried = 0
        self.passed = 0
        self.rendered_background = 0

    @property
    def rejected(self) -> int:
        """Candidates turned down so far, before or after rendering."""
        return self.tried - self.passed + self.rendered_background

    def find(self, index: int, start: int, rej: Rejections) -> Pose:
        for attempt in range(start, self.config.max_attempts):
            self.tried += 1
            pose = draw_candidate(self.config, self.xy_bounds, self.caster.surface_height, index, attempt)
            if pose is None:
                rej.no_surface += 1
            elif self.config.precheck and not self.caster.sees_only_mesh(pose, self.intr):
                rej.precheck += 1
            else:
                self.passed += 1
                return pose
        rate = 100.0 * self.passed / max(self.tried, 1)
        hi = self.config.altitude[1]
        raise SynthgenError(
            f"no usable camera pose for sample {index} after {self.config.max_attempts} candidates "
            f"({rej.no_surface} had no surface below, {rej.precheck} saw past the mesh, {rej.render} rendered "
            f"background); {self.passed} of {self.tried} candidates passed so far ({rate:.2f}%). The mesh is "
            f"probably too small for the camera footprint at {hi:g} m: lower --altitude MAX or --tilt"
        )


def sample_meta(pose: Pose, intr: Intrinsics, rej: Rejections, depth: np.ndarray,
                offset: np.ndarray) -> dict[str, Any]:
    """The sample's JSON; poses and heights go back to the mesh's own (world) coordinates."""
    T = pose.T_world_from_cam.copy()
    T[:3, 3] += offset
    return {
        "index": pose.index,
        "width": intr.width,
        "height": intr.height,
        "K": intr.K.tolist(),
        "T_world_from_cam": T.tolist(),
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
    }


def encode_sample(pose: Pose, frame: Frame, intr: Intrinsics, rej: Rejections,
                  offset: np.ndarray) -> dict[str, bytes]:
    return {
        "rgb.png": encode_png(frame.rgb),
        "depth.exr": encode_depth_exr(frame.depth),
        "json": encode_json(sample_meta(pose, intr, rej, frame.depth, offset)),
    }


def distribution(metas: list[dict[str, Any]]) -> dict[str, Any]:
    """What the accepted poses look like: rejection biases them, so users must be able to see it."""
    def summary(values: list[float]) -> dict[str, float]:
        a = np.asarray(values, dtype=np.float64)
        return {"mean": float(a.mean()), "min": float(a.min()), "p5": float(np.percentile(a, 5)),
                "p50": float(np.percentile(a, 50)), "p95": float(np.percentile(a, 95)), "max": float(a.max())}

    rejected = {k: sum(m["rejected"][k] for m in metas) for k in REJECTION_KINDS}
    candidates = len(metas) + sum(rejected.values())
    return {
        "candidates": candidates,
        "acceptance_rate": len(metas) / candidates,
        "rejected": rejected,
        "altitude_m": summary([m["altitude_m"] for m in metas]),
        "off_nadir_deg": summary([m["off_nadir_deg"] for m in metas]),
        "tilt_x_deg": summary([m["tilt_x_deg"] for m in metas]),
        "tilt_y_deg": summary([m["tilt_y_deg"] for m in metas]),
        "depth_m": {"min": min(m["depth_min_m"] for m in metas), "max": max(m["depth_max_m"] for m in metas)},
    }


def _settings_record(config: RenderConfig, mesh: Mesh) -> dict[str, Any]:
    return {"settings": config.dataset_settings(), "mesh_sha256": mesh.sha256}


def prepare_output(config: RenderConfig, mesh: Mesh) -> tuple[Path, bool]:
    """Check the output directory can take this dataset; returns (path, whether we created it).

    A directory holding a dataset of other settings is refused: two datasets are never mixed.
    """
    out = Path(config.out)
    if out.exists() and not out.is_dir():
        raise SynthgenError(f"output path {out} exists and is not a directory")
    record = _settings_record(config, mesh)
    settings_file = out / STATE_DIR / "settings.json"
    if out.exists():
        if settings_file.exists():
            old = json.loads(settings_file.read_text())
            if old != record:
                diff = sorted(k for k in set(old["settings"]) | set(record["settings"])
                              if old["settings"].get(k) != record["settings"].get(k))
                if old["mesh_sha256"] != record["mesh_sha256"]:
                    diff.insert(0, "mesh (a different file)")
                raise SynthgenError(
                    f"output directory {out} holds a dataset made with other settings ({', '.join(diff)}); "
                    "use another --out or delete it"
                )
        elif any(out.iterdir()):
            raise SynthgenError(f"output directory {out} is not empty and holds no synthgen dataset; use another --out")
    created = not out.exists()
    try:
        (out / STATE_DIR).mkdir(parents=True, exist_ok=True)
        atomic_write(settings_file, encode_json(record))
    except OSError as exc:
        if created:
            shutil.rmtree(out, ignore_errors=True)
        raise SynthgenError(f"cannot write to output directory {out}: {exc.strerror or exc}") from None
    return out, created


def render(config: RenderConfig, progress: bool = True, blender: str | None = None) -> RenderSummary:
    """Render (or finish rendering) the dataset ``config`` describes; returns what was written."""
    t0 = time.monotonic()
    config.validate()
    config = config.resolved()
    intr = intrinsics_of(config)
    mesh = load_mesh(config.mesh, config.up_axis)
    blender_mesh, blender_matrix = mesh.blender_source
    spec = SceneSpec(str(blender_mesh), blender_matrix, intr, config.shading, config.samples, config.device,
                     config.seed)
    spec.setup_request()  # fails early on a camera Blender cannot represent
    out, created = prepare_output(config, mesh)
    writer = DatasetWriter(out, config.n, config.shard_size)
    writer.pack_ready()
    todo = [i for i in range(config.n) if i not in writer.done_indices()]
    rendered = 0
    try:
        if todo:
            rendered = _render_indices(config, mesh, intr, spec, writer, todo, progress, blender)
    except BaseException:
        if created and rendered == 0 and not any(writer.staging.iterdir()):
            shutil.rmtree(out, ignore_errors=True)
        raise
    metas = [m for s in range(len(writer.ranges)) for m in iter_shard_meta(writer.shard_path(s))]
    stats = distribution(metas)
    manifest = writer.write_manifest({
        "num_samples": config.n,
        "seed": config.seed,
        "config": config.dataset_settings(),
        "mesh": {"path": str(config.mesh), "sha256": mesh.sha256, "up_axis": config.up_axis,
                 "offset": mesh.offset.tolist()},
        "camera": {"width": intr.width, "height": intr.height, "K": intr.K.tolist()},
        "stats": stats,
    })
    return RenderSummary(out, config.n, rendered, stats, time.monotonic() - t0, manifest)


def _render_indices(config: RenderConfig, mesh: Mesh, intr: Intrinsics, spec: SceneSpec, writer: DatasetWriter,
                    todo: list[int], progress: bool, blender: str | None) -> int:
    caster = RayCaster(mesh)
    search = PoseSearch(config, mesh, caster, intr)
    rejections = {i: Rejections() for i in todo}
    queue = list(reversed(todo))
    first = search.find(queue[-1], 0, rejections[queue[-1]])  # a hopeless mesh fails before Blender starts
    bar = Progress(config.n, initial=config.n - len(todo), enabled=progress)
    rendered = 0
    state = writer.state_dir
    try:
        with BlenderSession(spec, state / "scratch", state / "logs" / "blender.log", blender) as session:
            session.submit(first)
            queue.pop()
            while queue or session.pending:
                while queue and session.pending < IN_FLIGHT:
                    i = queue.pop()
                    session.submit(search.find(i, 0, rejections[i]))
                    bar.set_rejected(search.rejected)
                pose, frame = session.receive()
                rej = rejections[pose.index]
                if not depth_is_valid(frame.depth):  # the pre-check missed a hole: draw this index again
                    rej.render += 1
                    search.rendered_background += 1
                    session.submit(search.find(pose.index, pose.attempt + 1, rej))
                    bar.set_rejected(search.rejected)
                    continue
                writer.stage(pose.index, encode_sample(pose, frame, intr, rej, mesh.offset))
                writer.pack_shard_of(pose.index)
                rendered += 1
                bar.accept()
    finally:
        bar.close()
    return rendered
