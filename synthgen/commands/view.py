"""``synthgen view``: a dataset in Rerun (https://rerun.io), the viewer robotics people already use.

Logged, in the samples' world frame (the frame of their ``T_world_from_cam``: the mesh's own coordinates turned
Z-up, world = local + the manifest's mesh offset): the mesh, shaded, textured where it has one texture and is
small enough, else decimated for display; every sample's camera as a
Pinhole (K, resolution, OpenCV axes: ``camera_xyz=RDF``) under its pose, with its RGB, depth image and, where the
dataset has them, normals (``--normals``), optical flow (Middlebury colours) and a twin's real photo; the depth
back-projected to a world point cloud coloured by RGB (every ``--point-step``-th pixel); radar returns (radar
frame -> camera by the sample's ``T_cam_from_radar`` -> world). A sequence is one camera entity on the timeline
``t``. Lenses: the image is logged as rendered (distorted) and the Pinhole is its K without distortion, which
Rerun's Pinhole cannot hold; the point cloud is back-projected through the real lens, so it is exact, and only
its overlay on the image drifts near the edges. The recording carries a layout (``blueprint``): the world in 3D
beside the first camera in 2D. rerun-sdk is an optional extra, imported only here.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import Any

import numpy as np

from synthgen.camera.model import Distortion, Intrinsics, rays_through
from synthgen.dataset.reader import Sample, decode_sample, iter_shard_members, open_dataset
from synthgen.errors import SynthgenError
from synthgen.job.progress import Progress

MISSING = "synthgen view needs rerun-sdk: pip install 'synthgen[view]'"
MESH_FACES = 100_000  # the mesh as displayed, at most
POINT_STEP = 4  # every 4th pixel, in both directions, of each depth map becomes a point


def import_rerun() -> Any:
    try:
        import rerun as rr
    except ImportError:
        raise SynthgenError(MISSING) from None
    return rr


def selected(n_samples: int, n: int | None, stride: int) -> list[int]:
    if stride < 1 or (n is not None and n < 1):
        raise SynthgenError("--n and --stride must be at least 1")
    return list(range(0, n_samples, stride))[:n]


def camera_points(sample: Sample, step: int) -> tuple[np.ndarray, np.ndarray]:
    """(world points, their RGB) of every ``step``-th pixel with depth > 0, back-projected through the lens."""
    meta = sample.meta
    K = sample.K
    lens = meta.get("distortion", {"model": "none", "coeffs": []})
    intr = Intrinsics(
        int(meta["width"]),
        int(meta["height"]),
        K[0, 0],
        K[1, 1],
        K[0, 2],
        K[1, 2],
        distortion=Distortion(lens["model"], tuple(lens["coeffs"])),
    )
    vs, us = np.mgrid[0 : intr.height : step, 0 : intr.width : step]
    us, vs = us.ravel().astype(np.float64), vs.ravel().astype(np.float64)
    depth = sample.depth[vs.astype(int), us.astype(int)].astype(np.float64)
    keep = depth > 0
    rays = rays_through(intr, us[keep], vs[keep])
    cam = rays / rays[:, 2:3] * depth[keep, None]  # planar depth: z = depth
    T = sample.T_world_from_cam
    world = cam @ T[:3, :3].T + T[:3, 3]
    return world, sample.rgb[vs[keep].astype(int), us[keep].astype(int)]


TEXTURE_PX = 1024  # the displayed texture's longer side, at most


def textured(mesh: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
    """(local vertices, faces, Rerun UVs, RGB texture) of a mesh with one texture, as trimesh reads it; else None.

    trimesh splits vertices where the UVs have seams, so these vertices are the mesh's own positions, repeated;
    they are turned Z-up and moved to the local frame as ``load_mesh`` does. OBJ/PLY/glTF UVs have v up from the
    image's bottom, Rerun's from its top: v -> 1 - v. The texture is shrunk to ``TEXTURE_PX`` for display.
    """
    import trimesh

    if mesh.path.suffix.lower() not in (".obj", ".ply", ".glb", ".gltf"):
        return None
    try:
        loaded: Any = trimesh.load(str(mesh.path), force="mesh", process=False)
        uv = np.asarray(loaded.visual.uv, dtype=np.float64)
        material = loaded.visual.material
        image = getattr(material, "image", None) or getattr(material, "baseColorTexture", None)
    except Exception:  # no UVs, no material, an unreadable texture: draw it grey
        return None
    if image is None or uv.shape != (len(loaded.vertices), 2):
        return None
    image = image.convert("RGB")
    image.thumbnail((TEXTURE_PX, TEXTURE_PX))
    M = mesh.world_from_file[:3, :3]
    vertices = np.asarray(loaded.vertices, dtype=np.float64) @ M.T - mesh.offset
    texcoords = np.stack([uv[:, 0], 1.0 - uv[:, 1]], axis=1)
    return vertices, np.asarray(loaded.faces, dtype=np.int64), texcoords, np.asarray(image)


def log_mesh(rec: Any, rr: Any, manifest: dict[str, Any], path: str | None) -> float:
    """Log the mesh; returns the diagonal of its bounding box in metres (0 where there is no mesh)."""
    import trimesh

    from synthgen.mesh.load import load_mesh
    from synthgen.mesh.proxy import decimate

    mesh_path = Path(path or manifest["mesh"]["path"])
    if not mesh_path.is_file():
        print(f"synthgen: note: no mesh at {mesh_path} (give --mesh PATH); the view has none", file=sys.stderr)
        return 0.0
    mesh = load_mesh(mesh_path, manifest["mesh"].get("up_axis", "z"))
    vertices, faces = mesh.vertices, mesh.faces
    texture = textured(mesh) if len(faces) <= MESH_FACES else None  # decimation would lose the UVs
    if texture is not None:
        vertices, faces = texture[0], texture[1]
    elif len(faces) > MESH_FACES:
        vertices, faces = decimate(vertices, faces, MESH_FACES)
    offset = np.asarray(manifest["mesh"].get("offset", [0.0, 0.0, 0.0]), dtype=np.float64)
    normals = trimesh.Trimesh(vertices, faces, process=False).vertex_normals  # without them Rerun draws it unlit
    rec.log(
        "world/mesh",
        rr.Mesh3D(
            vertex_positions=vertices + offset,
            triangle_indices=faces,
            vertex_normals=normals,
            vertex_texcoords=None if texture is None else texture[2],
            albedo_texture=None if texture is None else texture[3],
            albedo_factor=[0.75, 0.75, 0.75, 1.0] if texture is None else None,
        ),
        static=True,
    )
    return float(np.linalg.norm(mesh.bounds[1] - mesh.bounds[0]))


def plane_distance(depth: np.ndarray) -> float:
    """How far in front of the camera its image is drawn: a quarter of the median depth."""
    seen = depth[depth > 0]
    return float(np.median(seen)) / 4 if seen.size else 1.0


def log_classes(rec: Any, rr: Any, manifest: dict[str, Any]) -> None:
    """A dataset's class table (of its segmentation channel) as Rerun's annotation context: each class's name and
    colour on its segmentation images."""
    from synthgen.dataset.members import classes_of
    from synthgen.sensors.labels import class_colour

    table = [
        (int(k), str(v), class_colour(int(k)))
        for k, v in sorted(classes_of(manifest).items(), key=lambda kv: int(kv[0]))
    ]
    if table:
        infos = [rr.AnnotationInfo(id=code, label=name, color=colour) for code, name, colour in table]
        rec.log(
            "world",
            rr.AnnotationContext([rr.AnnotationInfo(id=0, label="unlabelled", color=(0, 0, 0)), *infos]),
            static=True,
        )


def log_sample(rec: Any, rr: Any, sample: Sample, sequence: bool, args: argparse.Namespace) -> np.ndarray:
    """Log one sample; returns the centroid of its world points (its camera's position where it has none)."""
    from synthgen.sensors.flow import flow_to_color

    meta = sample.meta
    if sequence:
        rec.set_time("t", duration=float(meta["t"]))
        cam, points = f"world/sequences/{meta['sequence']}/camera", f"world/sequences/{meta['sequence']}/points"
    else:
        cam, points = f"world/cameras/{sample.key}", f"world/points/{sample.key}"
    T = sample.T_world_from_cam
    rec.log(cam, rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]))
    rec.log(
        f"{cam}/image",
        rr.Pinhole(
            image_from_camera=sample.K,
            resolution=[int(meta["width"]), int(meta["height"])],
            camera_xyz=rr.ViewCoordinates.RDF,
            image_plane_distance=plane_distance(sample.depth),
        ),
    )
    rec.log(f"{cam}/image/rgb", rr.Image(sample.rgb))
    rec.log(f"{cam}/image/depth", rr.DepthImage(sample.depth, meter=1.0))
    if args.normals and sample.normal is not None:
        rec.log(f"{cam}/image/normal", rr.Image(np.round((sample.normal + 1.0) * 127.5).astype(np.uint8)))
    if sample.flow is not None:
        rec.log(f"{cam}/image/flow", rr.Image(flow_to_color(sample.flow, sample.flow_mask)))
    for channel, codes in sample.of_kind("segmentation"):  # named by the annotation context (``log_classes``)
        rec.log(f"{cam}/image/{channel.name}", rr.SegmentationImage(codes))
    if sample.photo is not None:
        from synthgen.dataset.codec import eight_bit

        rec.log(f"{cam}/image/photo", rr.Image(eight_bit(sample.photo)))
    for name, view in sample.cameras.items():  # a rig's other cameras: each a frustum on its mount under cam0's
        if name == "cam0":
            continue
        mount = np.asarray(view.meta["T_cam0_from_cam"], dtype=np.float64)
        rec.log(f"{cam}/{name}", rr.Transform3D(translation=mount[:3, 3], mat3x3=mount[:3, :3]))
        rec.log(
            f"{cam}/{name}/image",
            rr.Pinhole(
                image_from_camera=view.K,
                resolution=[int(view.meta["width"]), int(view.meta["height"])],
                camera_xyz=rr.ViewCoordinates.RDF,
                image_plane_distance=plane_distance(view.depth),
            ),
        )
        rec.log(f"{cam}/{name}/image/rgb", rr.Image(view.rgb))
        rec.log(f"{cam}/{name}/image/depth", rr.DepthImage(view.depth, meter=1.0))
    world, colours = camera_points(sample, args.point_step)
    rec.log(points, rr.Points3D(world, colors=colours, radii=rr.Radius.ui_points(2.0)))
    if sample.radar is not None and "radar" in meta:
        T_cam_from_radar = np.asarray(meta["radar"]["T_cam_from_radar"], dtype=np.float64)
        xyz = sample.radar[:, :3].astype(np.float64)
        in_cam = xyz @ T_cam_from_radar[:3, :3].T + T_cam_from_radar[:3, 3]
        rec.log(
            f"{points}/radar" if sequence else f"world/radar/{sample.key}",
            rr.Points3D(in_cam @ T[:3, :3].T + T[:3, 3], colors=[255, 40, 40], radii=rr.Radius.ui_points(6.0)),
        )
    return np.asarray(world.mean(axis=0) if len(world) else T[:3, 3], dtype=np.float64)


EYE_ELEVATION_DEG = 35.0  # the 3D view's first eye: this far above the horizon, looking at the first sample
EYE_DISTANCE = 6.0  # ... from this many times the first camera's distance to its points' centroid


def eye_position_world(T_world_from_cam: np.ndarray, look_target_world: np.ndarray, scene_m: float = 0.0) -> np.ndarray:
    """Where the 3D view's eye starts: behind the camera (against its heading), ``EYE_ELEVATION_DEG`` up, Z up.

    At ``EYE_DISTANCE`` times the camera's distance from the target, and at least 10 m and an eighth of
    ``scene_m`` (the mesh's diagonal), so the first frustum, its image and its point cloud are in the middle of
    the view with their neighbours and the site around them.
    """
    forward_world = T_world_from_cam[:3, 2]  # OpenCV: the camera looks along its +z
    back = -np.array([forward_world[0], forward_world[1], 0.0])
    if np.linalg.norm(back) < 1e-6:  # looking straight down: come from -y (south)
        back = np.array([0.0, -1.0, 0.0])
    back /= np.linalg.norm(back)
    elevation = np.radians(EYE_ELEVATION_DEG)
    direction = np.cos(elevation) * back + np.array([0.0, 0.0, np.sin(elevation)])
    distance = max(EYE_DISTANCE * float(np.linalg.norm(T_world_from_cam[:3, 3] - look_target_world)), 10.0, scene_m / 8)
    return np.asarray(look_target_world + distance * direction, dtype=np.float64)


def blueprint(cameras: list[str], sequence: bool, look_target_world: np.ndarray, eye_world: np.ndarray) -> Any:
    """The layout: the world in 3D, large, beside one camera's RGB (with the 3D content projected into it) and depth.

    ``cameras`` are the camera entities logged; the first one's image is shown in 2D, and the 3D eye starts at
    ``eye_world`` looking at ``look_target_world``. The 3D view leaves out every camera's depth image, which Rerun
    would draw again as a depth-coloured cloud through the undistorted Pinhole: ``world/points`` is that cloud,
    in the RGB, through the real lens. A sequence keeps its time panel open to scrub ``t``, stills collapse it,
    and the side panels start collapsed either way.
    """
    import rerun.blueprint as rrb

    image = f"{cameras[0]}/image"
    eye = rrb.EyeControls3D(position=eye_world, look_target=look_target_world, eye_up=[0.0, 0.0, 1.0])
    world = ["$origin/**"] + [f"- {camera}/image/depth" for camera in cameras]
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(origin="world", contents=world, name="world", eye_controls=eye),
            rrb.Vertical(
                rrb.Spatial2DView(origin=image, contents=["$origin/**", "- $origin/depth"], name="camera: rgb"),
                rrb.Spatial2DView(origin=image, contents=["$origin/depth"], name="camera: depth"),
            ),
            column_shares=[3, 1],
        ),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="expanded" if sequence else "collapsed"),
    )


def headless() -> bool:
    return sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def view(args: argparse.Namespace) -> int:
    rr = import_rerun()
    ds = open_dataset(args.dir)
    wanted = set(selected(len(ds), args.n, args.stride))
    rec = rr.RecordingStream("synthgen", recording_id=str(Path(args.dir).resolve()))
    rrd = args.rrd or (f"{str(args.dir).rstrip('/')}.rrd" if headless() else None)
    if rrd:
        rec.save(rrd)
    else:
        rec.spawn()
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    scene_m = log_mesh(rec, rr, ds.manifest, args.mesh)
    log_classes(rec, rr, ds.manifest)
    sequence = ds.frames_per_sequence is not None
    progress = Progress(len(wanted), desc="view", enabled=not args.quiet)
    index, cameras, start = 0, dict[str, None](), (np.zeros(3), np.zeros(3))  # cameras: an ordered set
    for shard in ds.shard_paths:
        for key, members in iter_shard_members(shard):
            if index in wanted:
                sample = ds.checked(decode_sample(key, members, where=f"{shard.name}: "), f"{shard.name}: ")
                target = log_sample(rec, rr, sample, sequence, args)
                camera = f"world/sequences/{sample.meta['sequence']}/camera" if sequence else f"world/cameras/{key}"
                if not cameras:
                    start = (target, eye_position_world(sample.T_world_from_cam, target, scene_m))
                    if not rrd:  # a live viewer gets the layout at once, and again at the end with every camera
                        rec.send_blueprint(blueprint([camera], sequence, *start))
                cameras[camera] = None
                progress.report(1, 0)
            index += 1
    progress.close()
    if cameras and (rrd or len(cameras) > 1):
        rec.send_blueprint(blueprint(list(cameras), sequence, *start))
    rec.flush()
    if rrd:
        print(f"wrote {rrd}: {len(wanted)} samples (open it with: rerun {rrd})", file=sys.stderr)
    return 0


def register(sub: Any) -> None:
    p = sub.add_parser(
        "view",
        help="see a dataset in 3D in Rerun: mesh, cameras, images, depth as points",
        description="Log a dataset to Rerun: the mesh, every sample's camera (pinhole, pose, RGB, depth), depth "
        "as a world point cloud, normals, flow, radar and a twin's photos; sequences on the timeline t. Spawns "
        "the viewer, or writes a recording (--rrd, or DIR.rrd where no display is). Needs 'synthgen[view]'.",
    )
    p.add_argument("dir", metavar="DIR")
    p.add_argument("--rrd", metavar="FILE", help="write a recording file instead of spawning the viewer")
    p.add_argument("--n", type=int, metavar="N", help="log at most N samples")
    p.add_argument("--stride", type=int, default=1, metavar="K", help="log every K-th sample (1)")
    p.add_argument("--mesh", metavar="PATH", help="the mesh to show (default: the manifest's mesh path)")
    p.add_argument("--normals", action="store_true", help="log the normals too (datasets with normal.exr)")
    p.add_argument(
        "--point-step", type=int, default=POINT_STEP, metavar="S", help=f"every S-th pixel as a point ({POINT_STEP})"
    )
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.set_defaults(func=view)
