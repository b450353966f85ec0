"""``synthgen view``: the recording read back with Rerun's own reader (rerun.chunk.RrdReader), never by pixels."""

from __future__ import annotations

import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest

from synthgen import open_dataset
from synthgen.commands.view import MISSING
from synthgen.config import RenderConfig
from synthgen.job.run import render
from tests.conftest import DEMO_MESH, REPO, run_cli

rr = pytest.importorskip("rerun")


def read_recording(path: Path) -> dict[str, dict[str, list]]:
    """entity path -> component column -> its rows (each a list of instances), over every chunk."""
    from rerun.chunk import RrdReader

    out: dict[str, dict[str, list]] = defaultdict(lambda: defaultdict(list))
    for chunk in RrdReader(path).stream():
        batch = chunk.to_record_batch()
        for name in batch.schema.names:
            if ":" in name:
                out[chunk.entity_path][name] += batch.column(name).to_pylist()
    return out


def blueprint_views(path: Path) -> dict[str, tuple[str, str, list[str]]]:
    """view entity -> (kind, origin, contents query) of the file's blueprint store."""
    from rerun.chunk import RrdReader

    reader = RrdReader(path)
    (store,) = reader.blueprints()
    fields: dict[str, dict[str, list[str]]] = defaultdict(dict)
    for chunk in reader.stream(store=store):
        batch = chunk.to_record_batch()
        for name in batch.schema.names:
            if name.startswith(("ViewBlueprint:", "ViewContents:")):
                fields[chunk.entity_path.removesuffix("/ViewContents")][name] = batch.column(name).to_pylist()[0]
    return {
        e: (f["ViewBlueprint:class_identifier"][0], f["ViewBlueprint:space_origin"][0], f["ViewContents:query"])
        for e, f in fields.items()
    }


@pytest.fixture(scope="module")
def stills(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("view") / "ds"
    render(
        RenderConfig.of(
            mesh=str(DEMO_MESH), n=4, out=str(out), width=64, height=48, device="cpu", shard_size=2, seed=5
        ),
        progress=False,
    )
    return out


@pytest.mark.slow
def test_view_logs_mesh_cameras_and_points(stills, tmp_path):
    rrd = tmp_path / "v.rrd"
    done = run_cli("view", str(stills), "--rrd", str(rrd), "--point-step", "3")
    assert done.returncode == 0, done.stderr
    rec = read_recording(rrd)
    samples = list(open_dataset(stills).iter_samples())
    cameras = sorted(e for e in rec if e.startswith("/world/cameras/") and e.count("/") == 3)
    assert cameras == [f"/world/cameras/{s.key}" for s in samples]
    mesh = rec["/world/mesh"]
    # The demo mesh's texture, its UVs read here from the OBJ (each face's `v/vt` are the same index in this file;
    # OBJ's v runs up from the image's bottom, Rerun's down from its top) and looked up by position.
    lines = [line.split() for line in DEMO_MESH.read_text().splitlines()]
    uv_of = {
        tuple(round(float(c), 3) for c in v[1:4]): (float(t[1]), float(t[2]))
        for v, t in zip([line for line in lines if line[:1] == ["v"]], [line for line in lines if line[:1] == ["vt"]])
    }
    positions, texcoords = (
        np.asarray(mesh["Mesh3D:vertex_positions"][0]),
        np.asarray(mesh["Mesh3D:vertex_texcoords"][0]),
    )
    assert len(positions) == len(uv_of) == len(texcoords)
    want_uv = np.array([uv_of[tuple(np.round(p, 3))] for p in positions])
    assert np.allclose(texcoords, np.stack([want_uv[:, 0], 1 - want_uv[:, 1]], axis=1), atol=1e-6)
    assert len(mesh["Mesh3D:vertex_normals"][0]) == len(positions)
    assert mesh["Mesh3D:albedo_texture_format"][0][0]["width"] == 1024  # the 2048 px JPEG, shrunk for display
    for s in samples:
        cam = rec[f"/world/cameras/{s.key}"]
        T = s.T_world_from_cam
        assert np.allclose(cam["Transform3D:translation"][0][0], T[:3, 3], atol=1e-4)
        R = np.asarray(cam["Transform3D:mat3x3"][0][0]).reshape(3, 3, order="F")  # Rerun's Mat3x3: column-major
        assert np.allclose(R, T[:3, :3], atol=1e-6)
        pin = rec[f"/world/cameras/{s.key}/image"]
        assert np.allclose(np.asarray(pin["Pinhole:image_from_camera"][0][0]).reshape(3, 3, order="F"), s.K)
        assert pin["Pinhole:resolution"][0][0] == [64.0, 48.0]
        assert f"/world/cameras/{s.key}/image/rgb" in rec and f"/world/cameras/{s.key}/image/depth" in rec
    # One point cloud against the depth back-projected here: planar depth times K^-1 [u v 1], posed.
    s = samples[1]
    vs, us = np.mgrid[0:48:3, 0:64:3]
    z = s.depth[vs, us].astype(np.float64).ravel()
    cam_pts = np.linalg.inv(s.K) @ np.stack([us.ravel() * 1.0, vs.ravel() * 1.0, np.ones(z.size)]) * z
    want = (s.T_world_from_cam[:3, :3] @ cam_pts).T + s.T_world_from_cam[:3, 3]
    got = np.asarray(rec[f"/world/points/{s.key}"]["Points3D:positions"][0])
    assert got.shape == want.shape and np.allclose(got, want, atol=1e-3)
    colours = np.asarray(rec[f"/world/points/{s.key}"]["Points3D:colors"][0], dtype=np.uint32)
    rgb = s.rgb[vs, us].reshape(-1, 3).astype(np.uint32)
    assert np.array_equal(colours, (rgb[:, 0] << 24) | (rgb[:, 1] << 16) | (rgb[:, 2] << 8) | 0xFF)
    # The layout, read back from the file's blueprint store: the world in 3D beside the first camera in 2D.
    views = blueprint_views(rrd)
    assert sorted(views.values()) == sorted(
        [
            ("3D", "world", ["$origin/**"] + [f"- world/cameras/{s.key}/image/depth" for s in samples]),
            ("2D", f"world/cameras/{samples[0].key}/image", ["$origin/**", "- $origin/depth"]),
            ("2D", f"world/cameras/{samples[0].key}/image", ["$origin/depth"]),
        ]
    )


@pytest.mark.slow
def test_view_n_and_stride(stills, tmp_path):
    rrd = tmp_path / "v.rrd"
    done = run_cli("view", str(stills), "--rrd", str(rrd), "--stride", "2", "--n", "1", "--quiet")
    assert done.returncode == 0, done.stderr
    cameras = sorted(e for e in read_recording(rrd) if e.startswith("/world/cameras/") and e.count("/") == 3)
    assert cameras == ["/world/cameras/000000000"]
    done = run_cli("view", str(stills), "--rrd", str(rrd), "--stride", "3", "--quiet")
    cameras = sorted(e for e in read_recording(rrd) if e.startswith("/world/cameras/") and e.count("/") == 3)
    assert cameras == ["/world/cameras/000000000", "/world/cameras/000000003"]


def test_view_without_rerun_says_what_to_install(tmp_path):
    code = "import sys; sys.modules['rerun'] = None; from synthgen.cli import main; sys.exit(main(sys.argv[1:]))"
    done = subprocess.run(
        [sys.executable, "-c", code, "view", str(tmp_path)], capture_output=True, text=True, cwd=REPO, timeout=120
    )
    assert done.returncode == 1
    assert done.stderr.strip().splitlines() == [f"synthgen: error: {MISSING}"]


@pytest.mark.slow
def test_view_sequence_on_the_timeline(tmp_path):
    from tests.test_hf import RENDER

    out = tmp_path / "seq"
    done = run_cli(*RENDER, "--out", str(out))
    assert done.returncode == 0, done.stderr
    rrd = tmp_path / "s.rrd"
    done = run_cli("view", str(out), "--rrd", str(rrd), "--normals", "--quiet")
    assert done.returncode == 0, done.stderr
    rec = read_recording(rrd)
    samples = list(open_dataset(out).iter_samples())
    cam = rec["/world/sequences/0/camera"]
    assert {origin for kind, origin, _ in blueprint_views(rrd).values()} == {"world", "world/sequences/0/camera/image"}
    assert len(cam["Transform3D:translation"]) == len(samples) == 3  # one entity, a row per frame
    for row, s in zip(cam["Transform3D:translation"], samples):
        assert np.allclose(row[0], s.T_world_from_cam[:3, 3], atol=1e-4)
    assert len(rec["/world/sequences/0/camera/image/flow"]["Image:buffer"]) == 2  # the last frame has no flow
    assert len(rec["/world/sequences/0/camera/image/normal"]["Image:buffer"]) == 3
    radar = rec["/world/sequences/0/points/radar"]["Points3D:positions"]
    s = samples[0]
    T_cr = np.asarray(s.meta["radar"]["T_cam_from_radar"])
    xyz = s.radar[:, :3].astype(np.float64) @ T_cr[:3, :3].T + T_cr[:3, 3]
    assert np.allclose(radar[0], xyz @ s.T_world_from_cam[:3, :3].T + s.T_world_from_cam[:3, 3], atol=1e-3)
    from rerun.chunk import RrdReader

    assert any("t" in c.timeline_names for c in RrdReader(rrd).stream() if c.entity_path.startswith("/world/seq"))


def test_eye_starts_behind_the_first_camera_and_above():
    from synthgen.commands.view import EYE_DISTANCE, EYE_ELEVATION_DEG, eye_position_world

    # A camera at (10, 0, 50) looking north-east and 30 deg down: OpenCV z forward, y down, x right.
    down = np.radians(30.0)
    forward = np.array([np.cos(down) * np.sqrt(0.5), np.cos(down) * np.sqrt(0.5), -np.sin(down)])
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    T = np.eye(4)
    T[:3, :3] = np.stack([right, np.cross(forward, right), forward], axis=1)
    T[:3, 3] = [10.0, 0.0, 50.0]
    target = np.array([40.0, 30.0, 20.0])
    eye = eye_position_world(T, target)
    v = eye - target
    assert np.isclose(np.linalg.norm(v), EYE_DISTANCE * np.linalg.norm(T[:3, 3] - target))
    assert np.isclose(np.degrees(np.arcsin(v[2] / np.linalg.norm(v))), EYE_ELEVATION_DEG)
    assert np.allclose(v[:2] / np.linalg.norm(v[:2]), [-np.sqrt(0.5), -np.sqrt(0.5)])  # behind: south-west
    # Straight down (nadir, image up = north): from the south; never closer than 10 m.
    nadir = np.diag([1.0, -1.0, -1.0, 1.0])
    nadir[:3, 3] = [0.0, 0.0, 1.0]
    eye = eye_position_world(nadir, np.zeros(3))
    assert np.isclose(np.linalg.norm(eye), 10.0) and eye[0] == 0 and eye[1] < 0 < eye[2]
    assert np.isclose(np.linalg.norm(eye_position_world(nadir, np.zeros(3), scene_m=800.0)), 100.0)  # a big site
