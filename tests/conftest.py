"""Shared test fixtures: small meshes written to disk, and an independent depth reference.

Tests that start Blender, Ray or training are marked ``slow``; ``tests/slow_check.py`` fails any
that is not (``pytest -m "not slow"`` is the fast tier).
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import trimesh

from synthgen.camera.calibration import CameraCalibration
from synthgen.camera.model import Distortion

pytest_plugins = ["pytester", "tests.slow_check"]  # pytester: tests/test_slow_check.py runs inner suites

REPO = Path(__file__).resolve().parents[1]
DEMO_MESH = REPO / "meshes" / "demo_terrain.obj"
# Ray starts its task workers at niceness 15 (its ``worker_niceness``), and Blender inherits it: beside the other
# pytest worker's renders a Ray task got a sliver of a core, and one test of two small Ray jobs took 405 s instead
# of 47 (2 CPU burners beside it: 183 s for one job, 32 s with this). The tests hold Ray's bytes and messages, not
# its scheduling, so its workers run at everyone's niceness.
RAY_AT_EVERYONES_NICENESS = {"RAY_worker_niceness": "0"}
REFERENCE_CHUNK = 4_000  # rays per call of trimesh's exact caster in reference_depth


def write_textured_obj(path: Path, vertices: np.ndarray, faces: np.ndarray, texture_rgb: np.ndarray) -> Path:
    """An OBJ + MTL + PNG texture with planar UVs over the x/y extent (as photogrammetry exports have)."""
    lo, hi = vertices[:, :2].min(0), vertices[:, :2].max(0)
    uv = (vertices[:, :2] - lo) / (hi - lo)
    tex = path.with_suffix(".png")
    cv2.imwrite(str(tex), np.ascontiguousarray(texture_rgb[:, :, ::-1]))
    mtl = path.with_suffix(".mtl")
    mtl.write_text(f"newmtl m\nKd 1 1 1\nmap_Kd {tex.name}\n")
    lines = [f"mtllib {mtl.name}"]
    lines += [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in vertices]
    lines += [f"vt {u:.6f} {v:.6f}" for u, v in uv]
    lines.append("usemtl m")
    lines += [f"f {a + 1}/{a + 1} {b + 1}/{b + 1} {c + 1}/{c + 1}" for a, b, c in faces]
    path.write_text("\n".join(lines) + "\n")
    return path


def grid_terrain(size: float, n: int, height_fn=None, hole: tuple[float, float, float] | None = None):
    """A (n x n)-vertex grid over [-size/2, size/2]^2; ``hole`` = (x, y, half-width) drops faces there."""
    xs = np.linspace(-size / 2, size / 2, n)
    X, Y = np.meshgrid(xs, xs)
    Z = height_fn(X, Y) if height_fn else np.zeros_like(X)
    vertices = np.column_stack([X.ravel(), Y.ravel(), Z.ravel()])
    faces = []
    for j in range(n - 1):
        for i in range(n - 1):
            a = j * n + i
            quad = [(a, a + 1, a + n + 1), (a, a + n + 1, a + n)]
            if hole is not None:
                cx, cy = vertices[[a, a + 1, a + n, a + n + 1], :2].mean(0)
                if abs(cx - hole[0]) < hole[2] and abs(cy - hole[1]) < hole[2]:
                    continue
            faces += quad
    return vertices, np.array(faces)


def noise_texture(size: int = 256, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return cv2.resize(rng.integers(0, 256, (32, 32, 3), dtype=np.uint8), (size, size), interpolation=cv2.INTER_LINEAR)


def wavy(X, Y):
    return 3.0 * np.sin(X / 7.0) + 2.0 * np.cos(Y / 5.0)


EXACT = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-15)


def opencv_rays(K: np.ndarray, distortion: dict | None, us: np.ndarray, vs: np.ndarray) -> np.ndarray:
    """z = 1 rays through pixels (u, v) by OpenCV's own undistortion, iterated to convergence
    (``distortion`` as samples record it: {"model", "coeffs"}; None or model none: the pinhole)."""
    pts = np.stack([us, vs], axis=-1).reshape(-1, 1, 2).astype(np.float64)
    model = distortion["model"] if distortion else "none"
    D = np.array(distortion["coeffs"] if distortion else [], dtype=np.float64)
    if model == "equidistant":
        xy = cv2.fisheye.undistortPoints(pts, K, D, criteria=EXACT)
    elif model == "radtan":
        xy = cv2.undistortPointsIter(pts, K, D, None, None, EXACT)
    else:
        xy = cv2.undistortPoints(pts, K, None)
    xy = xy.reshape(-1, 2)
    return np.column_stack([xy, np.ones(len(xy))])


def reference_depth(
    mesh_path: Path,
    K: np.ndarray,
    T_world_from_cam: np.ndarray,
    width: int,
    height: int,
    world_from_file: np.ndarray | None = None,
    distortion: dict | None = None,
    step: int = 1,
    offset_px: tuple[float, float] = (0.0, 0.0),
) -> np.ndarray:
    """Planar depth through every pixel centre by trimesh's exact float64 caster, from K, the lens
    (OpenCV's undistortion) and the pose only; with ``step``, through every step-th pixel of every
    step-th row only (the image's ``[::step, ::step]``); with ``offset_px`` (du, dv), through each pixel
    centre moved by that much.

    Independent of synthgen: its own mesh load, its own rays. NaN where a ray misses.
    """
    tm = trimesh.load(str(mesh_path), force="mesh", process=False)
    if world_from_file is not None:
        tm.apply_transform(world_from_file)
    caster = trimesh.ray.ray_triangle.RayMeshIntersector(tm)
    u, v = np.meshgrid(np.arange(0, width, step, dtype=np.float64), np.arange(0, height, step, dtype=np.float64))
    u, v = u + offset_px[0], v + offset_px[1]
    if distortion is None:
        pix = np.stack([u.ravel(), v.ravel(), np.ones(u.size)], axis=1)
        d_cam = pix @ np.linalg.inv(K).T  # z = 1: the ray scale is the planar depth
    else:
        d_cam = opencv_rays(K, distortion, u.ravel(), v.ravel())
    d_world = d_cam @ T_world_from_cam[:3, :3].T
    norm = np.linalg.norm(d_world, axis=1)
    origin = T_world_from_cam[:3, 3]
    depth = np.full(len(d_world), np.nan)
    for start in range(0, len(d_world), REFERENCE_CHUNK):  # the exact caster's memory grows with the rays
        part = slice(start, start + REFERENCE_CHUNK)
        dirs = d_world[part] / norm[part, None]
        loc, ray_idx, _ = caster.intersects_location(np.tile(origin, (len(dirs), 1)), dirs, multiple_hits=False)
        depth[start + ray_idx] = np.linalg.norm(loc - origin, axis=1) / norm[part][ray_idx]
    return depth.reshape(u.shape)


def run_cli(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "synthgen.cli", *args], capture_output=True, text=True, cwd=cwd or REPO, timeout=600
    )


def cli_in_process(*args: str) -> subprocess.CompletedProcess:
    """``synthgen ARGS`` run by ``synthgen.cli.main`` in this process, its exit status and output captured
    as ``run_cli`` captures them: for the many runs that fail before rendering (bad settings, files or
    directories), where a new interpreter's start-up would be most of the test's time. An exception that
    escapes ``main`` (which a user would see as a traceback) fails the test as it is raised."""
    import contextlib
    import io

    from synthgen.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(list(args))
        except SystemExit as exc:  # argparse's usage errors and --help
            code = exc.code if isinstance(exc.code, int) else 1
    return subprocess.CompletedProcess(["synthgen", *args], code, out.getvalue(), err.getvalue())


@pytest.fixture(scope="session")
def wavy_mesh(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("wavy")
    v, f = grid_terrain(200.0, 41, wavy)
    return write_textured_obj(d / "wavy.obj", v, f, noise_texture())


def write_ply(
    path: Path,
    vertices: np.ndarray,
    faces: np.ndarray,
    colours: np.ndarray | None = None,
    uv: np.ndarray | None = None,
    texture: str | None = None,
    binary: bool = True,
) -> Path:
    """A PLY with float64 vertices (as georeferenced exports need), optional uchar colours and s/t UVs."""
    props = [("x", "f8", "double"), ("y", "f8", "double"), ("z", "f8", "double")]
    if uv is not None:
        props += [("s", "f4", "float"), ("t", "f4", "float")]
    if colours is not None:
        props += [("red", "u1", "uchar"), ("green", "u1", "uchar"), ("blue", "u1", "uchar")]
    header = ["ply", f"format {'binary_little_endian' if binary else 'ascii'} 1.0"]
    header += [f"comment TextureFile {texture}"] if texture else []
    header += [f"element vertex {len(vertices)}"] + [f"property {t} {n}" for n, _, t in props]
    header += [f"element face {len(faces)}", "property list uchar int vertex_indices", "end_header"]
    rows = np.zeros(len(vertices), dtype=[(n, "<" + d) for n, d, _ in props])
    rows["x"], rows["y"], rows["z"] = vertices.T
    if uv is not None:
        rows["s"], rows["t"] = uv.T
    if colours is not None:
        rows["red"], rows["green"], rows["blue"] = colours.T
    with open(path, "wb") as f:
        f.write(("\n".join(header) + "\n").encode())
        if binary:
            f.write(rows.tobytes())
            tri = np.zeros(len(faces), dtype=[("n", "u1"), ("i", "<i4", 3)])
            tri["n"], tri["i"] = 3, faces
            f.write(tri.tobytes())
        else:
            f.write("".join(" ".join(repr(x.item()) for x in r) + "\n" for r in rows).encode())
            f.write("".join(f"3 {a} {b} {c}\n" for a, b, c in faces).encode())
    return path


def write_glb(path: Path, vertices_gltf: np.ndarray, faces: np.ndarray, translation=(0.0, 0.0, 0.0)) -> Path:
    """A one-node GLB: float32 positions (Y-up, glTF's own frame) under a float64 node translation."""
    import json
    import struct

    pos = np.ascontiguousarray(vertices_gltf, dtype="<f4")
    idx = np.ascontiguousarray(faces, dtype="<u4").ravel()
    blob = idx.tobytes() + pos.tobytes()
    doc = {
        "asset": {"version": "2.0"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0, "translation": [float(t) for t in translation]}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 1}, "indices": 0}]}],
        "buffers": [{"byteLength": len(blob)}],
        "bufferViews": [
            {"buffer": 0, "byteLength": idx.nbytes, "target": 34963},
            {"buffer": 0, "byteOffset": idx.nbytes, "byteLength": pos.nbytes, "target": 34962},
        ],
        "accessors": [
            {"bufferView": 0, "componentType": 5125, "count": idx.size, "type": "SCALAR"},
            {
                "bufferView": 1,
                "componentType": 5126,
                "count": len(pos),
                "type": "VEC3",
                "min": pos.min(0).tolist(),
                "max": pos.max(0).tolist(),
            },
        ],
    }
    js = json.dumps(doc).encode()
    js += b" " * (-len(js) % 4)
    body = struct.pack("<II", len(js), 0x4E4F534A) + js + struct.pack("<II", len(blob), 0x004E4942) + blob
    path.write_bytes(struct.pack("<4sII", b"glTF", 2, 12 + len(body)) + body)
    return path


def render_radar_flights(out: Path) -> Path:
    """2 random-flight sequences of 5 frames, 64 x 48 at 10 Hz, with flow, the IMU and stored radar returns."""
    from synthgen.config import RenderConfig
    from synthgen.job.run import render

    cfg = RenderConfig.of(
        mesh=str(DEMO_MESH),
        n=10,
        out=str(out),
        width=64,
        height=48,
        device="cpu",
        trajectory="random",
        sequences=2,
        frames=5,
        rate=10.0,
        outputs=("rgb", "depth", "flow"),
        imu=100.0,
        radar="xwr18xx-aop",
    )
    render(cfg, progress=False)
    return out


@pytest.fixture(scope="session")
def radar_flights(tmp_path_factory) -> Path:
    """A small rendered sequence dataset with stored radar (read-only), shared by the clip and radar-over-time tests."""
    return render_radar_flights(tmp_path_factory.mktemp("radar_flights") / "flights")


# The paper's validation rig (Kannala-Brandt at 1280 x 960) and a typical drone camera calibrated by OpenCV
# (plumb bob, 5 coefficients): tests resize them to their own image size (``.resized(W, H)``).
RIG_CAMERA = CameraCalibration(
    1280,
    960,
    1200.43,
    1201.83,
    634.10,
    432.22,
    "rig",
    distortion=Distortion("equidistant", (-0.12935, 0.06833, -0.09959, 0.04718)),
)
DRONE_CAMERA = CameraCalibration(
    1280,
    960,
    1067.31,
    1069.8,
    641.2,
    478.9,
    "drone",
    distortion=Distortion("radtan", (-0.2834, 0.0981, 0.00027, -0.00041, -0.0152)),
)
