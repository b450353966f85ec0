"""The host side of a Blender render session: build the scene, feed it frames, read back RGB, depth and normals."""

from __future__ import annotations

import dataclasses
import shutil
import tempfile
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from synthgen.blender.process import WorkerProcess
from synthgen.camera.model import Intrinsics, blender_camera, blender_matrix_world, camera_shader, y_stretch
from synthgen.camera.rig import RigCamera
from synthgen.camera.visibility import BACKGROUND_DEPTH
from synthgen.dataset.codec import linear_to_srgb8, read_exr_channels
from synthgen.errors import SynthgenError

RAY_CACHE = 4  # cameras whose pixel rays a session keeps (more than the frames in flight)
NORMAL_AOV = "synthgen_true_normal"  # the colour AOV the worker writes geometric normals to (world space)
FACE_AOV = "synthgen_face"  # the value AOV the worker writes each polygon's id to (1-based; 0: no surface)
MAX_FACE_ID = 1 << 24  # ids are exact in float32 below this
# The scene template (blend_scenes/ at the top of a checkout); without it the worker builds the same scene.
TEMPLATE = Path(__file__).resolve().parents[2] / "blend_scenes" / "synthgen_template.blend"


class View(Protocol):
    """What the renderer needs of a pose (the random search's ``Pose``, a flight's ``ShotPose``)."""

    @property
    def index(self) -> int: ...

    @property
    def attempt(self) -> int: ...

    @property
    def T_local_from_cam(self) -> np.ndarray: ...  # 4x4, OpenCV camera axes, the mesh's recentred frame

    @property
    def sun_direction(self) -> np.ndarray: ...

    @property
    def intrinsics(self) -> Intrinsics | None: ...  # None: the job's camera


@dataclass(frozen=True)
class SceneSpec:
    """Everything the worker needs to build the scene, as plain values."""

    mesh: str
    local_from_file: np.ndarray
    intrinsics: Intrinsics
    shading: str
    samples: int
    device: str
    seed: int
    normals: bool = False  # write geometric normals to an AOV too (off: default renders cost nothing extra)
    faces: bool = False  # write each pixel's polygon id to an AOV too (a sensor's table per face is read by it)
    custom_camera: bool = False  # frames may come with camera shaders of their own (a rolling shutter)
    template: Path | None = TEMPLATE if TEMPLATE.is_file() else None
    # A rig's other cameras (cam1 ..): each frame is rendered through each of them after its own camera (cam0),
    # from the frame's pose times the camera's mount, T_local_from_camN = T_local_from_cam0 @ T_cam0_from_camN.
    cameras: tuple[RigCamera, ...] = ()
    mesh_sha256: str = ""  # the mesh file's as the job read it: the key of Blender's polygons (``blender_polygons``)

    def setup_request(self) -> dict[str, Any]:
        return {
            "op": "setup",
            "template": str(self.template) if self.template else None,
            "mesh": str(Path(self.mesh).resolve()),
            "local_from_file": self.local_from_file.tolist(),
            "shading": self.shading,
            "samples": self.samples,
            "device": self.device,
            "seed": self.seed,
            "normal_aov": NORMAL_AOV if self.normals else None,
            **({"face_aov": FACE_AOV} if self.faces else {}),
            "width": self.intrinsics.width,
            "height": self.intrinsics.height,
            **lens_request(self.intrinsics),
            **({"custom_camera": True} if self.custom_camera else {}),
            **({"cameras": [rig_camera_request(c) for c in self.cameras]} if self.cameras else {}),
        }


def rig_camera_request(camera: RigCamera) -> dict[str, Any]:
    """The worker's camera object of a rig's camera: its name, its resolution and its lens."""
    intr = camera.calibration
    return {"name": camera.name, "width": intr.width, "height": intr.height, **lens_request(intr)}


def lens_request(intr: Intrinsics, row_poses: np.ndarray | None = None) -> dict[str, Any]:
    """The worker's camera for these intrinsics (at the scene's resolution); ``row_poses`` (H, 4, 4)
    ``T_ref_from_row``: a rolling shutter's rows, which the custom camera casts from (pinhole or not)."""
    cam = blender_camera(intr)
    return {
        "lens_mm": cam.lens_mm,
        "sensor_width_mm": cam.sensor_width_mm,
        "shift_x": cam.shift_x,
        "shift_y": cam.shift_y,
        # A distorted lens is a custom OSL camera casting the model's rays (pinhole: Blender's own).
        "camera_shader": None if intr.is_pinhole and row_poses is None else camera_shader(intr, row_poses),
    }


@dataclass(frozen=True)
class Frame:
    rgb: np.ndarray  # HxWx3 uint8 sRGB
    depth: np.ndarray  # HxW float32 planar depth, metres (1e10 where nothing was hit)
    normal: np.ndarray | None = None  # HxWx3 float32 unit normals, OpenCV camera frame; None unless asked
    # HxW int64: the Blender polygon (1-based, ``export_polygons``' order) each pixel's first hit is on (the
    # depth's); 0: no surface; None unless asked
    face: np.ndarray | None = None
    # The same instant through each of the rig's other cameras (``SceneSpec.cameras``), by name, each in its own
    # camera's terms (its depth planar along its own axis, its normals in its own frame); empty without a rig.
    views: Mapping[str, Frame] = field(default_factory=dict)


def planar_depth(distance: np.ndarray, ray_z: np.ndarray) -> np.ndarray:
    """Distance along unit rays -> z of the hit point (float64 product, stored float32); background
    (1e10, nothing hit) stays background whatever the ray's slant."""
    d = distance.astype(np.float64)
    return np.where(d < BACKGROUND_DEPTH, d * ray_z, d).astype(np.float32)


def planar_depth_in_rows(distance: np.ndarray, rays: np.ndarray, T_ref_from_row: np.ndarray) -> np.ndarray:
    """A rolling-shutter render's Z pass -> each row's planar depth in that row's own camera frame.

    Cycles' Z pass of a custom camera is the distance D of the hit from the camera object's position
    (the reference pose's centre), while row r's ray leaves o = t_r along d = R_r ray (``rays``: the
    unit lens rays, OpenCV axes; (R_r, t_r) = ``T_ref_from_row[r]``). The hit is o + s d with |o + s d| = D,
    so s = -(o . d) + sqrt((o . d)^2 - |o|^2 + D^2) (the root ahead of the row), and the planar depth in
    row r's frame is s times the lens ray's z. In float64, stored float32; background stays background."""
    T = np.asarray(T_ref_from_row, dtype=np.float64)
    d = np.einsum("hij,hwj->hwi", T[:, :3, :3], rays.astype(np.float64))
    o = T[:, None, :3, 3]
    b = np.einsum("hwi,hwi->hw", np.broadcast_to(o, d.shape), d)
    D = distance.astype(np.float64)
    s = -b + np.sqrt(np.maximum(b * b - np.einsum("hwi,hwi->hw", o, o) + D * D, 0.0))
    return np.where(D < BACKGROUND_DEPTH, s * rays[..., 2], D).astype(np.float32)


def camera_normals(
    world: np.ndarray, R_world_from_cam: np.ndarray, rays: np.ndarray, stretch: float | None, surface: np.ndarray
) -> np.ndarray:
    """The worker's geometric normals (world space) -> unit normals in the OpenCV camera frame, facing the camera.

    ``R_world_from_cam`` is (3, 3), or (H, 3, 3) for a rolling shutter's rows (each row's normals in its own
    camera frame). ``stretch`` is the rig's y stretch (``camera.y_stretch``): Blender then rendered the world stretched
    by S = diag(1, s, 1) along the camera's y, whose normals are S^-T n; S^T = S turns them back.
    Facing (n . ray < 0, ``rays`` through the pixel centres) survives the stretch, since
    (S^T n') . r = n' . (S r). In float64, stored float32; (0, 0, 0) where ``surface`` is False."""
    if R_world_from_cam.ndim == 3:  # a rolling shutter's: one camera per row
        n = np.einsum("hwi,hij->hwj", world.astype(np.float64), R_world_from_cam)
    else:
        n = world.astype(np.float64) @ R_world_from_cam  # rows: n_cam = R^T n_world
    if stretch is not None:
        n[..., 1] *= stretch
    norm = np.sqrt(np.einsum("...i,...i", n, n))
    towards = np.where(np.einsum("...i,...i", n, rays) > 0, -1.0, 1.0)
    # One scale per pixel (flip / length, 0 without a surface): a third of the time of separate passes.
    scale = np.divide(towards, norm, out=np.zeros_like(norm), where=surface & (norm > 0))
    return (n * scale[..., None]).astype(np.float32)


def decode_frame(path: str | Path, normals: bool = False, faces: str | Path | bool = False) -> Frame:
    """Read the worker's multilayer EXR as Blender wrote it: the Combined pass as 8-bit sRGB, the Z
    pass, with ``normals`` the normal AOV (world space; the session puts them in the camera's terms) and with
    ``faces`` the polygon ids of the face AOV (1-based, 0: no surface; exact integers in float32): of this file
    (True), or of the one-sample render of the same frame at that path (a render of several samples a pixel)."""
    channels = read_exr_channels(str(path))

    def find(suffix: str) -> np.ndarray:
        for name, data in channels.items():
            if name.endswith(suffix):
                return data
        raise SynthgenError(f"render {path} lacks a {suffix!r} channel (has {sorted(channels)})")

    rgb = np.stack([find("Combined.R"), find("Combined.G"), find("Combined.B")], axis=-1)
    depth = find("Depth.Z") if any(n.endswith("Depth.Z") for n in channels) else find(".Z")
    normal = np.stack([find(f"{NORMAL_AOV}.{c}") for c in "RGB"], axis=-1) if normals else None
    face = None
    if faces is True:
        face = find(f"{FACE_AOV}.X").astype(np.int64)
    elif faces:
        face = decode_frame(faces, faces=True).face
    depth = np.ascontiguousarray(depth, dtype=np.float32)
    return Frame(rgb=linear_to_srgb8(rgb), depth=depth, normal=normal, face=face)


class RayCache:
    """Unit rays through every pixel centre (OpenCV camera frame), kept for the last ``RAY_CACHE`` cameras a job
    renders (a flight may hold a camera per shot)."""

    def __init__(self) -> None:
        self._rays: dict[Intrinsics, np.ndarray] = {}

    def __call__(self, intr: Intrinsics) -> np.ndarray:
        if intr not in self._rays:
            if len(self._rays) >= RAY_CACHE:
                del self._rays[next(iter(self._rays))]
            self._rays[intr] = intr.pixel_rays()
        return self._rays[intr]


RigViewFile = tuple[str, Intrinsics, Path, np.ndarray]  # a rig camera's render of a frame: name, camera, file, pose


class BlenderSession(WorkerProcess):
    """One Blender process that imports the mesh once and renders many frames.

    ``submit`` queues a frame and ``receive`` waits for the oldest one, so the host can prepare
    the next frame while Blender renders the current one.
    """

    def __init__(self, spec: SceneSpec, log_path: Path, blender: str | None = None) -> None:
        super().__init__(log_path, blender)
        self.spec = spec
        # Frames pass through local temp space, not the dataset's disk: a full dataset disk then
        # fails in synthgen's own writes, with a clear message, rather than inside Blender.
        self.scratch = Path(tempfile.mkdtemp(prefix="synthgen-frames-"))
        # (pose, file, camera, rolling rows, each rig camera's view of it)
        self._pending: list[tuple[View, Path, Intrinsics, np.ndarray | None, list[RigViewFile]]] = []
        self._camera: Intrinsics | None = spec.intrinsics  # what the worker's camera is now (None: a rolling one)
        # Unit rays through every pixel centre: a custom camera's Z pass is the distance along them (their z makes
        # it planar), and normals face the camera along them.
        self.rays = RayCache()
        self.info = self.call(spec.setup_request())

    def submit(self, pose: View, row_poses: np.ndarray | None = None) -> None:
        """Queue a frame; a pose with intrinsics of its own (a flight's shot) gets its camera first.

        ``row_poses`` (H, 4, 4) ``T_ref_from_row``: a rolling shutter, each row cast from its own pose
        (``synthgen.camera.rolling``): the frame gets a camera shader of its own (Cycles compiles each)."""
        path = self.scratch / f"frame-{pose.index:09d}-{pose.attempt}.exr"
        intr = pose.intrinsics or self.spec.intrinsics
        if (intr.width, intr.height) != (self.spec.intrinsics.width, self.spec.intrinsics.height):
            raise ValueError(f"a pose of {intr.width}x{intr.height} in a scene of another size")
        stretch = y_stretch(intr) if row_poses is None else None  # the custom camera takes fx != fy
        request = {
            "op": "render",
            "matrix_world": blender_matrix_world(pose.T_local_from_cam).tolist(),
            "y_stretch": None if stretch is None else {"camera": pose.T_local_from_cam.tolist(), "factor": stretch},
            "sun": pose.sun_direction.tolist(),
            "path": str(path),
            **({"faces_path": str(self._faces_path(path))} if self._faces_path(path) else {}),
        }
        if row_poses is not None:
            request["lens"] = lens_request(intr, row_poses)
            self._camera = None  # the next frame without a rolling shutter sets its camera again
        elif intr != self._camera:
            request["lens"] = lens_request(intr)
            self._camera = intr
        self.send(request)
        views: list[RigViewFile] = []
        for camera in self.spec.cameras:  # the rig's other cameras, in turn, at the same instant
            if row_poses is not None:
                raise ValueError("a rig's cameras render without a rolling shutter")
            T_local_from_camN = pose.T_local_from_cam @ camera.T_cam0_from_cam
            view_path = path.with_name(f"{path.stem}.{camera.name}.exr")
            factor = y_stretch(camera.calibration)
            self.send(
                {
                    "op": "render",
                    "camera": camera.name,
                    "matrix_world": blender_matrix_world(T_local_from_camN).tolist(),
                    "y_stretch": None if factor is None else {"camera": T_local_from_camN.tolist(), "factor": factor},
                    "sun": pose.sun_direction.tolist(),
                    "path": str(view_path),
                    **({"faces_path": str(self._faces_path(view_path))} if self._faces_path(view_path) else {}),
                }
            )
            views.append((camera.name, camera.calibration, view_path, T_local_from_camN))
        self._pending.append((pose, path, intr, row_poses, views))

    def _faces_path(self, path: Path) -> Path | None:
        """Where the worker renders a frame's face AOV again at one sample (a render of several samples a pixel
        averages it over the polygons its samples see; the depth is the first sample's)."""
        return path.with_suffix(".faces.exr") if self.spec.faces and self.spec.samples > 1 else None

    @property
    def pending(self) -> int:
        return len(self._pending)

    def receive(self) -> tuple[View, Frame]:
        """The oldest submitted frame, decoded (with its views through the rig's other cameras); its scratch files
        are removed."""
        pose, path, intr, rows, views = self._pending.pop(0)
        self.answer()
        frame = self._decoded(path, intr, pose.T_local_from_cam, rows)
        seen = {}
        for name, view_intr, view_path, T_local_from_camN in views:
            self.answer()
            seen[name] = self._decoded(view_path, view_intr, T_local_from_camN, None)
        return pose, dataclasses.replace(frame, views=seen)

    def _decoded(self, path: Path, intr: Intrinsics, T_local_from_cam: np.ndarray, rows: np.ndarray | None) -> Frame:
        """A rendered frame in its camera's terms: planar depth, normals in the camera's frame."""
        faces = self._faces_path(path)
        try:
            frame = decode_frame(path, self.spec.normals, faces or self.spec.faces)
        finally:
            path.unlink(missing_ok=True)
            if faces is not None:
                faces.unlink(missing_ok=True)
        R_world_from_cam = T_local_from_cam[:3, :3] if rows is None else T_local_from_cam[:3, :3] @ rows[:, :3, :3]
        normal = (
            None
            if frame.normal is None
            else camera_normals(
                frame.normal,
                R_world_from_cam,
                self.rays(intr),
                y_stretch(intr) if rows is None else None,
                frame.depth < BACKGROUND_DEPTH,
            )
        )
        if rows is not None:
            depth = planar_depth_in_rows(frame.depth, self.rays(intr), rows)
        else:
            depth = frame.depth if intr.is_pinhole else planar_depth(frame.depth, self.rays(intr)[..., 2])
        return Frame(frame.rgb, depth, normal, frame.face)

    def close(self) -> None:
        super().close()
        shutil.rmtree(self.scratch, ignore_errors=True)

    def __enter__(self) -> BlenderSession:
        return self
