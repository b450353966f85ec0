"""Twins as hard as real ones, for ``--refine-poses`` and ``fit-camera`` on real photos.

A real twin differs from its photos in every way at once, so these stand-ins do too:

- the site: SITE_M across, gentle hills with blocks standing 3-9 m on them (parallax, as buildings give),
  textured with detail at every scale down to FINE_TEXEL_M (2 cm: finer than the twin's pixels);
- the "photos": that site rendered at the *true* poses through a real camera's effects (``CAMERA``: exposure,
  white balance, vignetting, gamma, Poisson-Gaussian noise, blur, JPEG), written as files a flight would hold;
- the twin's mesh: the same site decimated to about a fifth of its faces (quadric edge collapse, as
  photogrammetry exports are), its texture reduced REDUCE times (8 cm texels: blurrier than the photos);
- the twin's poses ("SfM"): the true ones moved by known errors, POSITION_ERROR_M and ANGLE_ERROR_DEG.

Nothing here uses synthgen's pose or camera code: the poses are built from angles, the lenses are OpenCV's,
and the renders come from ``synthgen render`` as a user runs it.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pymeshlab
import yaml

from synthgen.dataset.reader import open_dataset
from tests.conftest import grid_terrain, run_cli, write_textured_obj

SITE_M = 48.0
GRID = 97  # vertices per side: 0.5 m
FINE_PX = 2400  # 2 cm texels
REDUCE = 4  # the twin's texture: 8 cm texels
FINE_TEXEL_M = SITE_M / FINE_PX
W, H, FOCAL_PX = 320, 240, 300.0  # 56 deg across
ALTITUDE_M = (11.0, 16.0)  # 3.7 to 5.3 cm per pixel
TILT_DEG = 12.0
POSITION_ERROR_M = (0.1, 0.5)
ANGLE_ERROR_DEG = (0.1, 0.5)
SMALL_POSITION_ERROR_M = (0.005, 0.02)  # as after pose refinement: 0.1-0.5 px here
SMALL_ANGLE_ERROR_DEG = (0.005, 0.02)
LENSES = {
    "pinhole": {"model": "none", "coeffs": []},
    "radtan": {"model": "radtan", "coeffs": [-0.12, 0.03, 0.0008, -0.0006]},
    "equidistant": {"model": "equidistant", "coeffs": [0.02, -0.01, 0.004, -0.001]},
}
# The "real camera" of the photos: a gamma response, colour gains, vignetting, noise, a 1 px blur and JPEG.
CAMERA = {
    "name": "hard-twin-camera",
    "exposure_ev": 0.25,
    "white_balance": [1.12, 1.0, 0.88],
    "vignetting": [-0.25, 0.04],
    "response": "gamma",
    "gamma": 2.0,
    "noise_gain": 8e-4,
    "read_noise": 0.006,
    "blur_sigma_px": 0.8,
    "jpeg_quality": 90,
}
# Blocks standing on the hills: centre x, y, half sizes x, y (m), height (m).
BLOCKS = (
    (-9.0, 6.0, 4.0, 3.0, 6.0),
    (8.0, -7.0, 3.0, 5.0, 9.0),
    (5.0, 10.0, 2.5, 2.5, 3.0),
    (-6.0, -9.0, 5.0, 2.0, 4.5),
)


def site_height(X: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """Hills with flat-roofed blocks on them (walls one grid step wide)."""
    Z = 1.2 * np.sin(X / 6.0) + 0.9 * np.cos(Y / 7.0) + 0.02 * X
    step = SITE_M / (GRID - 1)
    for cx, cy, hx, hy, height in BLOCKS:
        inside = np.clip((hx - np.abs(X - cx)) / step + 0.5, 0, 1) * np.clip((hy - np.abs(Y - cy)) / step + 0.5, 0, 1)
        Z = Z + height * inside
    return Z


def site_texture(px: int = FINE_PX, seed: int = 3) -> np.ndarray:
    """Earth tones with detail at every scale: brightness noise from 6 m down to 2 texels, a little colour
    at the large scales (fields, soil), and tracks, stones and marks of many sizes."""
    rng = np.random.default_rng(seed)
    light = np.zeros((px, px), np.float32)
    for cells, amp in ((8, 40.0), (32, 28.0), (128, 20.0), (512, 16.0), (px // 2, 10.0)):
        light += amp * cv2.resize(
            rng.normal(0.0, 1.0, (cells, cells)).astype(np.float32), (px, px), interpolation=cv2.INTER_CUBIC
        )
    tint = np.zeros((px, px, 3), np.float32)
    for cells, amp in ((6, 18.0), (24, 8.0)):
        tint += amp * cv2.resize(
            rng.normal(0.0, 1.0, (cells, cells, 3)).astype(np.float32), (px, px), interpolation=cv2.INTER_CUBIC
        )
    img = np.array([118.0, 108.0, 84.0], np.float32) + light[..., None] + tint
    out = np.clip(img, 0, 255).astype(np.uint8)
    palette = ((70, 65, 58), (180, 170, 150), (95, 110, 60), (140, 120, 90), (215, 210, 200), (50, 48, 45))
    for _ in range(500):  # marks of many sizes: corners for feature detectors, edges for the blur
        x, y = (int(c) for c in rng.integers(0, px, 2))
        colour = tuple(int(c) + int(rng.integers(-15, 16)) for c in palette[int(rng.integers(len(palette)))])
        kind, size = rng.integers(0, 3), int(rng.integers(4, 60))
        if kind == 0:
            cv2.rectangle(out, (x, y), (x + size, y + int(rng.integers(4, 60))), colour, -1)
        elif kind == 1:
            cv2.circle(out, (x, y), size // 2, colour, -1)
        else:
            dx, dy = (int(c) for c in rng.integers(-200, 201, 2))
            cv2.line(out, (x, y), (x + dx, y + dy), colour, int(rng.integers(2, 9)))
    return out


def write_sites(folder: Path) -> tuple[Path, Path]:
    """(the photos' site: fine mesh and texture, the twin's: decimated mesh and reduced texture)."""
    folder.mkdir(parents=True, exist_ok=True)
    vertices, faces = grid_terrain(SITE_M, GRID, site_height)
    texture = site_texture()
    fine = write_textured_obj(folder / "fine.obj", vertices, faces, texture)
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(vertices, faces))
    ms.meshing_decimation_quadric_edge_collapse(
        targetfacenum=len(faces) // 5, preserveboundary=True, boundaryweight=10.0, preservenormal=True,
        optimalplacement=False, planarquadric=True,
    )  # fmt: skip
    m = ms.current_mesh()
    coarse_v, coarse_f = np.asarray(m.vertex_matrix(), np.float64), np.asarray(m.face_matrix(), np.int64)
    small = cv2.resize(texture, (FINE_PX // REDUCE, FINE_PX // REDUCE), interpolation=cv2.INTER_AREA)
    # The same planar UVs over the same extent (boundary kept), so the reduced texture lies where the fine one did.
    assert np.allclose(coarse_v[:, :2].min(0), vertices[:, :2].min(0)) and np.allclose(
        coarse_v[:, :2].max(0), vertices[:, :2].max(0)
    )
    coarse = write_textured_obj(folder / "twin.obj", coarse_v, coarse_f, small)
    return fine, coarse


def rotation(axis: np.ndarray, angle_rad: float) -> np.ndarray:
    return cv2.Rodrigues(np.asarray(axis, np.float64) / np.linalg.norm(axis) * angle_rad)[0]


def true_poses(n: int, seed: int) -> list[np.ndarray]:
    """T_world_from_cam (OpenCV axes) over the site's middle, ALTITUDE_M above z = 0, any heading, tilted
    up to TILT_DEG."""
    rng = np.random.default_rng(seed)
    down = np.diag([1.0, -1.0, -1.0])  # camera z along world -z, image x east
    poses = []
    for _ in range(n):
        heading = rotation([0, 0, 1], rng.uniform(-math.pi, math.pi))
        tilt_axis = np.array([*rng.normal(size=2), 0.0])
        tilt = rotation(tilt_axis, math.radians(rng.uniform(0, TILT_DEG)))
        T = np.eye(4)
        T[:3, :3] = tilt @ heading @ down
        T[:3, 3] = [*rng.uniform(-6, 6, 2), rng.uniform(*ALTITUDE_M)]
        poses.append(T)
    return poses


def perturbed(
    T: np.ndarray,
    rng: np.random.Generator,
    position_error_m: tuple[float, float] = POSITION_ERROR_M,
    angle_error_deg: tuple[float, float] = ANGLE_ERROR_DEG,
) -> tuple[np.ndarray, float, float]:
    """(T moved by a known error, its position error in m, its angle error in deg): a random direction and
    a random axis, each of a magnitude uniform in ``position_error_m`` and ``angle_error_deg``."""
    dt = rng.normal(size=3)
    dt *= rng.uniform(*position_error_m) / np.linalg.norm(dt)
    angle = rng.uniform(*angle_error_deg)
    out = T.copy()
    out[:3, :3] = rotation(rng.normal(size=3), math.radians(angle)) @ T[:3, :3]
    out[:3, 3] += dt
    return out, float(np.linalg.norm(dt)), float(angle)


POSE_HEADER = [
    "image", "width", "height", "fx", "fy", "cx", "cy", *(f"T{r}{c}" for r in range(4) for c in range(4)),
    "distortion_model", "distortion",
]  # fmt: skip


def write_poses_csv(
    path: Path, names: list[str], poses: list[np.ndarray], lens: dict, size: tuple[int, int, float] = (W, H, FOCAL_PX)
) -> Path:
    w, h, f = size
    rows = [
        [name, w, h, f, f, (w - 1) / 2, (h - 1) / 2, *map(repr, T.ravel().tolist()),
         lens["model"], " ".join(map(repr, lens["coeffs"]))]
        for name, T in zip(names, poses)
    ]  # fmt: skip
    with open(path, "w", newline="") as f:
        csv.writer(f).writerows([POSE_HEADER, *rows])
    return path


@dataclass(frozen=True)
class HardTwin:
    twin_mesh: Path  # decimated, reduced texture
    sfm_poses: Path  # the poses CSV the twin renders from (perturbed)
    images: Path  # the photos
    names: list[str]
    T_true: list[np.ndarray]  # T_world_from_cam the photos were taken from
    T_sfm: list[np.ndarray]
    errors: list[tuple[float, float]]  # (m, deg) each SfM pose is off by
    lens: dict


def make_hard_twin(
    folder: Path,
    n: int,
    lens: str = "pinhole",
    seed: int = 0,
    size: tuple[int, int, float] = (W, H, FOCAL_PX),
    position_error_m: tuple[float, float] = POSITION_ERROR_M,
    angle_error_deg: tuple[float, float] = ANGLE_ERROR_DEG,
    photo_format: str = "png",
) -> HardTwin:
    """A flight of ``n`` shots: photos at the true poses through CAMERA, the SfM poses off by known errors;
    ``size``: width, height and focal length of the camera (pixels).

    ``photo_format`` "jpg" writes each photo as the camera's own JPEG file (CAMERA's quality, OpenCV's
    libjpeg: the same pixels as "png", which holds the decoded JPEG losslessly), as real cameras do;
    smaller errors (``SMALL_POSITION_ERROR_M``, ``SMALL_ANGLE_ERROR_DEG``) stand for poses refined
    against the photos."""
    fine, coarse = write_sites(folder / "site")
    jpg = photo_format == "jpg"
    names = [f"IMG_{i:04d}.{'jpg' if jpg else 'png'}" for i in range(n)]
    T_true = true_poses(n, seed)
    truth_csv = write_poses_csv(folder / "true.csv", names, T_true, LENSES[lens], size)
    camera = folder / "camera.yaml"
    camera.write_text(yaml.safe_dump({k: v for k, v in CAMERA.items() if not (jpg and k == "jpeg_quality")}))
    shots = folder / "photos_render"
    done = run_cli(
        "render", "--mesh", str(fine), "--poses", str(truth_csv), "--camera-effects", str(camera),
        "--out", str(shots), "--device", "cpu", "--quiet",
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    images = folder / "images"
    images.mkdir()
    for s in open_dataset(shots).iter_samples():
        quality = [cv2.IMWRITE_JPEG_QUALITY, int(CAMERA["jpeg_quality"])] if jpg else []
        cv2.imwrite(str(images / s.meta["photo"]), np.ascontiguousarray(s.rgb[:, :, ::-1]), quality)
    rng = np.random.default_rng([seed, 1])
    moved = [perturbed(T, rng, position_error_m, angle_error_deg) for T in T_true]
    T_sfm = [m[0] for m in moved]
    sfm_csv = write_poses_csv(folder / "sfm.csv", names, T_sfm, LENSES[lens], size)
    return HardTwin(coarse, sfm_csv, images, names, T_true, T_sfm, [(m[1], m[2]) for m in moved], LENSES[lens])


def render_twin(tw: HardTwin, out: Path, poses: Path | None = None) -> Path:
    """``synthgen render`` of the twin (its mesh at its SfM poses, or at ``poses``) beside its photos."""
    done = run_cli(
        "render", "--mesh", str(tw.twin_mesh), "--poses", str(poses or tw.sfm_poses), "--images", str(tw.images),
        "--out", str(out), "--device", "cpu", "--quiet",
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    return out


def pose_error(T: np.ndarray, T_ref: np.ndarray) -> tuple[float, float]:
    """(position error m, angle error deg) of T against T_ref."""
    R = T[:3, :3].T @ T_ref[:3, :3]
    angle = math.degrees(math.acos(float(np.clip((np.trace(R) - 1) / 2, -1, 1))))
    return float(np.linalg.norm(T[:3, 3] - T_ref[:3, 3])), angle
