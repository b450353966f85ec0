"""Real photogrammetry-style meshes through real Cycles renders, each checked against an independent cast.

Built here: multi-material OBJs with textures in sub-folders, absolute and Windows paths and a
missing file; vertex-colour PLYs (binary and ASCII); GLB; UTM-offset copies; holes; FBX and .blend
written by Blender itself. Depth must match trimesh's float64 cast of the original file, in the
file's own (UTM) coordinates; RGB must show the right texture or vertex colour per pixel.
"""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import trimesh

from synthgen.dataset.reader import open_dataset
from synthgen.errors import SynthgenError
from synthgen.job.run import render
from synthgen.mesh.gltf import WORLD_FROM_GLTF
from synthgen.mesh.load import load_mesh
from tests.conftest import grid_terrain, noise_texture, run_cli, wavy, write_glb, write_ply, write_textured_obj
from tests.test_render import assert_depth_matches_reference, small

UTM = np.array([466123.37, 5160456.81, 1500.0])  # fractional, as real surveys are
GREY_SRGB = 188  # linear 0.5 shown through the Standard view transform
COLOURS = {"a": (200, 40, 40), "b": (40, 200, 40), "c": (40, 40, 200), "d": None}  # d's texture is missing


@pytest.fixture(autouse=True)
def _cache(tmp_path, monkeypatch):
    monkeypatch.setenv("SYNTHGEN_CACHE", str(tmp_path / "cache"))


def hit_faces(vertices, faces, K, T, width, height) -> np.ndarray:
    """Index of the triangle each pixel centre sees (float64 trimesh cast), -1 on a miss."""
    caster = trimesh.ray.ray_triangle.RayMeshIntersector(trimesh.Trimesh(vertices, faces, process=False))
    u, v = np.meshgrid(np.arange(width, dtype=float), np.arange(height, dtype=float))
    d = np.stack([u.ravel(), v.ravel(), np.ones(u.size)], 1) @ np.linalg.inv(K).T @ T[:3, :3].T
    tri, ray = caster.intersects_id(
        np.tile(T[:3, 3], (len(d), 1)), d / np.linalg.norm(d, axis=1, keepdims=True), multiple_hits=False
    )
    out = np.full(len(d), -1)
    out[ray] = tri
    return out.reshape(height, width)


def assert_colours(ds, vertices, faces, expected_rgb: np.ndarray, tol: int = 3) -> set[tuple]:
    """Rendered RGB against the colour of the triangle the reference cast hits (NaN rows: not checked).

    Returns the expected colours that were seen."""
    seen = set()
    for s in ds.iter_samples():
        hit = hit_faces(vertices, faces, s.K, s.T_world_from_cam, ds.width, ds.height)
        want = expected_rgb[hit]
        checked = ~np.isnan(want[..., 0])
        bad = (np.abs(s.rgb.astype(float) - want) > tol).any(axis=-1) & checked
        assert checked.sum() > 0.5 * checked.size
        assert bad.sum() <= 2, f"sample {s.key}: {bad.sum()} pixels show the wrong colour"
        seen |= {tuple(c) for c in want[checked].reshape(-1, 3)}
    return seen


def write_atlas_obj(d: Path, vertices: np.ndarray, faces: np.ndarray) -> tuple[Path, np.ndarray]:
    """Four materials by quadrant: a relative sub-folder texture, an absolute path, a Windows path, a missing file."""
    (d / "textures").mkdir(parents=True)
    for name, rgb in COLOURS.items():
        if rgb is not None:
            target = d / "textures" / f"{name}.png" if name != "c" else d / "c.png"
            cv2.imwrite(str(target), np.full((16, 16, 3), rgb[::-1], np.uint8))
    (d / "site.mtl").write_text(
        "newmtl a\nKd 1 1 1\nmap_Kd -s 1 1 1 textures/a.png\n"
        f"newmtl b\nKd 1 1 1\nmap_Kd {(d / 'textures' / 'b.png').resolve()}\n"
        "newmtl c\nKd 1 1 1\nmap_Kd C:\\Users\\pilot\\export\\c.png\n"
        "newmtl d\nKd 0.9 0.1 0.9\nmap_Kd textures/d_lost.png\n"
    )
    centre = vertices[faces].mean(axis=1) - vertices.mean(axis=0)
    quadrant = np.array(["a", "b", "c", "d"])[(centre[:, 0] > 0) * 1 + (centre[:, 1] > 0) * 2]
    lines = ["mtllib site.mtl"] + [f"v {x!r} {y!r} {z!r}" for x, y, z in vertices] + ["vt 0.5 0.5"]
    for name in COLOURS:
        lines.append(f"usemtl {name}")
        lines += [f"f {a + 1}/1 {b + 1}/1 {c + 1}/1" for a, b, c in faces[quadrant == name]]
    path = d / "site.obj"
    path.write_text("\n".join(lines) + "\n")
    expected = np.array([COLOURS[q] or (GREY_SRGB,) * 3 for q in quadrant], dtype=float)
    return path, np.vstack([expected, np.full((1, 3), np.nan)])  # the last row: rays that miss


@pytest.mark.slow
def test_utm_obj_with_hole_keeps_depth_exact_and_poses_in_utm(tmp_path):
    v, f = grid_terrain(200.0, 41, wavy, hole=(30.0, 20.0, 3.0))
    path = write_textured_obj(tmp_path / "utm.obj", v + UTM, f, noise_texture())
    # What recentring saves: float32 storage of the raw numbers is off by up to 0.15 m here.
    assert np.abs((v + UTM).astype(np.float32) - (v + UTM)).max() > 0.1
    out = tmp_path / "ds"
    render(small(path, out, n=3, altitude=(5.0, 30.0)), progress=False)
    ds = assert_depth_matches_reference(out, path)  # the reference casts in UTM, float64
    np.testing.assert_array_equal(ds.manifest["mesh"]["offset"], np.round(UTM))
    for s in ds.iter_samples():
        t = s.T_world_from_cam[:3, 3]
        assert np.abs(t[:2] - UTM[:2]).max() < 100 and 1500 < t[2] < 1540
        assert abs(s.meta["ground_z_m"] - 1500) < 6


def test_small_coordinates_are_not_copied(wavy_mesh):
    mesh = load_mesh(wavy_mesh)
    assert not mesh.offset.any() and mesh.render_path is None


@pytest.mark.slow
def test_multi_material_obj_textures_found_or_grey(tmp_path, capfd):
    v, f = grid_terrain(120.0, 25, wavy)
    path, expected = write_atlas_obj(tmp_path / "site", v + UTM, f)
    out = tmp_path / "ds"
    render(small(path, out, n=8, altitude=(20.0, 40.0), tilt=5.0), progress=False)
    err = capfd.readouterr().err
    warnings = [ln for ln in err.splitlines() if ln.startswith("synthgen: warning:")]
    assert len(warnings) == 1 and "d_lost.png" in warnings[0], err
    ds = assert_depth_matches_reference(out, path)
    seen = assert_colours(ds, v + UTM, f, expected)
    assert len(seen) == 4  # every material, the grey (never pink) one included, was seen and right


@pytest.mark.slow
def test_missing_mtl_warns_and_renders_grey(tmp_path):
    v, f = grid_terrain(200.0, 21, wavy)
    path = tmp_path / "nomtl.obj"
    path.write_text(
        "mtllib gone.mtl\n"
        + "".join(f"v {x} {y} {z}\n" for x, y, z in v)
        + "usemtl m\n"
        + "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in f)
    )
    out = tmp_path / "ds"
    r = run_cli(
        "render",
        "--mesh",
        str(path),
        "--n",
        "1",
        "--out",
        str(out),
        "--width",
        "32",
        "--height",
        "24",
        "--device",
        "cpu",
        "--altitude",
        "5",
        "20",
        "--quiet",
    )
    assert r.returncode == 0, r.stderr
    assert r.stderr.count("synthgen: warning:") == 1 and "gone.mtl" in r.stderr and "Traceback" not in r.stderr
    s = next(open_dataset(out).iter_samples())
    assert np.abs(s.rgb.astype(int) - GREY_SRGB).max() <= 1


def _two_colour(v):
    colours = np.where(v[:, :1] < v[:, 0].mean(), [[220, 30, 30]], [[30, 30, 220]]).astype(np.uint8)
    return colours


def _vertex_colour_expected(colours, faces):
    same = (colours[faces] == colours[faces][:, :1]).all(axis=(1, 2))
    expected = np.where(same[:, None], colours[faces[:, 0]].astype(float), np.nan)
    return np.vstack([expected, np.full((1, 3), np.nan)])


@pytest.mark.slow
@pytest.mark.parametrize("binary,offset", [(True, np.zeros(3)), (False, UTM)], ids=["binary", "ascii-utm"])
def test_vertex_colour_ply(tmp_path, binary, offset):
    v, f = grid_terrain(120.0, 25, wavy)
    colours = _two_colour(v)
    path = write_ply(tmp_path / "vc.ply", v + offset, f, colours=colours, binary=binary)
    out = tmp_path / "ds"
    render(small(path, out, n=2, altitude=(10.0, 30.0), tilt=5.0), progress=False)
    ds = assert_depth_matches_reference(out, path)
    np.testing.assert_array_equal(ds.manifest["mesh"]["offset"], np.round(offset))
    assert_colours(ds, v + offset, f, _vertex_colour_expected(colours, f))


@pytest.mark.slow
def test_glb_y_up_with_utm_node_translation(tmp_path):
    v, f = grid_terrain(160.0, 33, wavy)
    local_gltf = np.column_stack([v[:, 0], v[:, 2], -v[:, 1]])  # Z-up world -> glTF's Y-up
    utm_gltf = (UTM[0], UTM[2], -UTM[1])
    path = write_glb(tmp_path / "site.glb", local_gltf, f, translation=utm_gltf)
    mesh = load_mesh(path)
    np.testing.assert_allclose(mesh.vertices + mesh.offset, v + UTM, atol=1e-4)  # Z-up, UTM, float64
    out = tmp_path / "ds"
    render(small(path, out, n=3, altitude=(5.0, 30.0)), progress=False)
    assert_depth_matches_reference(out, path, world_from_file=WORLD_FROM_GLTF)


BLENDER_EXPORT = """
import sys, bpy
src, fbx, blend = sys.argv[1:4]
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.wm.obj_import(filepath=src, forward_axis="Y", up_axis="Z")
bpy.ops.export_scene.fbx(filepath=fbx, path_mode="COPY")
bpy.ops.wm.save_as_mainfile(filepath=blend)
"""


@pytest.mark.slow
def test_fbx_and_blend_projects(wavy_mesh, tmp_path):
    fbx, blend = tmp_path / "site.fbx", tmp_path / "site.blend"
    subprocess.run(
        [sys.executable, "-c", BLENDER_EXPORT, str(wavy_mesh), str(fbx), str(blend)],
        check=True,
        capture_output=True,
        timeout=300,
    )
    for path in (fbx, blend):
        out = tmp_path / f"ds-{path.suffix[1:]}"
        render(small(path, out, n=2, altitude=(10.0, 30.0)), progress=False)
        ds = assert_depth_matches_reference(out, wavy_mesh)  # the OBJ Blender wrote them from
        assert np.ptp(next(ds.iter_samples()).rgb) > 50  # the texture came along


def _truncated_ply(tmp_path):
    v, f = grid_terrain(10.0, 5)
    data = write_ply(tmp_path / "t.ply", v, f).read_bytes()
    (tmp_path / "t.ply").write_bytes(data[:-40])
    return tmp_path / "t.ply", "is truncated"


def _empty_glb(tmp_path):
    path = write_glb(tmp_path / "e.glb", np.zeros((3, 3)), np.array([[0, 1, 2]]))
    doc_start = path.read_bytes()
    js = json.dumps({"asset": {"version": "2.0"}, "nodes": [{}], "scenes": [{"nodes": [0]}]}).encode()
    js += b" " * (-len(js) % 4)
    import struct

    body = struct.pack("<II", len(js), 0x4E4F534A) + js
    path.write_bytes(doc_start[:4] + struct.pack("<II", 2, 12 + len(body)) + body)
    return path, "holds no meshes"


def _nan_obj(tmp_path):
    path = tmp_path / "nan.obj"
    path.write_text("v 0 0 0\nv 1 0 nan\nv 1 1 0\nf 1 2 3\n")
    return path, "non-finite"


def _not_a_ply(tmp_path):
    path = tmp_path / "junk.ply"
    path.write_bytes(b"\x00\x01garbage" * 10)
    return path, "not a PLY file"


@pytest.mark.parametrize("make", [_truncated_ply, _empty_glb, _nan_obj, _not_a_ply])
def test_bad_input_gives_one_line_errors(tmp_path, make):
    path, words = make(tmp_path)
    with pytest.raises(SynthgenError) as exc:
        load_mesh(path)
    assert words in str(exc.value) and "\n" not in str(exc.value)


def test_bad_input_on_the_command_line_has_no_traceback(tmp_path):
    path, _ = _truncated_ply(tmp_path)
    r = run_cli("render", "--mesh", str(path), "--n", "1", "--out", str(tmp_path / "o"), "--quiet")
    assert r.returncode == 1 and "Traceback" not in r.stderr
    assert r.stderr.strip().count("\n") == 0 and r.stderr.startswith("synthgen: error:")


def test_sidecars_are_found(tmp_path):
    v, f = grid_terrain(10.0, 5)
    d = tmp_path / "odm_texturing"
    d.mkdir()
    path = write_textured_obj(d / "odm_textured_model_geo.obj", v, f, noise_texture(16))
    (tmp_path / "odm_georeferencing").mkdir()
    (tmp_path / "odm_georeferencing" / "coords.txt").write_text("WGS84 UTM 32N\n466000 5160000\n")
    (d / "odm_textured_model_geo.prj").write_text('PROJCS["WGS 84 / UTM zone 32N"]\n')
    georef = {g["kind"]: g for g in load_mesh(path).georef}
    assert georef["odm_coords"]["crs"] == "WGS84 UTM 32N" and georef["odm_coords"]["offset"] == [466000, 5160000]
    assert georef["prj"]["crs"].startswith("PROJCS")


def test_proxy_is_cached_and_close_to_the_surface(tmp_path):
    from synthgen.mesh.proxy import clean, proxy
    from synthgen.mesh.raycast import RayCaster

    v, f = grid_terrain(200.0, 101, wavy, hole=(20.0, 20.0, 5.0))
    mesh = load_mesh(write_textured_obj(tmp_path / "p.obj", v, f, noise_texture(16)))
    small_mesh = proxy(mesh, target_faces=4000)
    assert len(small_mesh.faces) <= 4000 and small_mesh.sha256 == mesh.sha256
    assert np.array_equal(proxy(mesh, target_faces=4000).vertices, small_mesh.vertices)  # from the cache
    xy = np.random.default_rng(0).uniform(-95, 95, (2000, 2))
    full, approx = (
        RayCaster(mesh.vertices, mesh.faces).surface_height(xy),
        RayCaster(small_mesh.vertices, small_mesh.faces).surface_height(xy),
    )
    both = ~np.isnan(full) & ~np.isnan(approx)
    assert both.mean() > 0.95 and np.abs(full - approx)[both].max() < 0.5  # heights within decimetres
    doubled = dataclasses.replace(
        mesh,
        vertices=np.vstack([mesh.vertices, mesh.vertices[:5]]),
        faces=np.vstack([mesh.faces, mesh.faces[:7], [[0, 0, 1]]]),
    )
    _, report = clean(doubled)
    assert (report.vertices_removed, report.faces_removed) == (5, 8)


@pytest.mark.slow
def test_textured_ply_shows_its_texture_file(tmp_path):
    """PLY exports name their texture in a ``comment TextureFile`` line, with per-vertex s, t UVs."""
    v, f = grid_terrain(400.0, 9)
    uv = (v[:, :2] - v[:, :2].min(0)) / np.ptp(v[:, :2], axis=0)
    colour = np.array([40, 160, 210], np.uint8)
    cv2.imwrite(str(tmp_path / "tex.png"), np.tile(colour[::-1], (8, 8, 1)))
    path = write_ply(tmp_path / "textured.ply", v, f, uv=uv, texture="tex.png")
    out = tmp_path / "ds"
    render(small(path, out, n=2), progress=False)
    ds = assert_depth_matches_reference(out, path)
    for s in ds.iter_samples():
        assert np.abs(s.rgb.astype(int) - colour).max() <= 1
