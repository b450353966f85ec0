"""The host renderer (``--renderer host``): its pixels against independent computations and against Cycles.

The quick tests check the host's frame against what is known without it: a plane's depth and normal
analytically, the texture lookup by scipy's own bilinear interpolation (``map_coordinates``, order 1, wrapped)
of the image turned bottom-up, a material's colour by the sRGB transfer function. The slow tests render the
same poses with Cycles (a real Blender) and with the host and compare them pixel by pixel, and the depth of
both with trimesh's exact float64 cast (``conftest.reference_depth``).
"""

from __future__ import annotations

import hashlib
import json
import tarfile
from pathlib import Path

import cv2
import numpy as np
import pytest
from scipy import ndimage

from synthgen.camera.model import Distortion, Intrinsics, rot_x, rot_y
from synthgen.config import RenderConfig
from synthgen.dataset.codec import srgb8_of
from synthgen.dataset.reader import open_dataset
from synthgen.errors import SynthgenError
from synthgen.mesh.blender import Polygons, polygon_ids
from synthgen.mesh.surface import load_surface
from synthgen.render.host import HostRenderer
from tests.conftest import (
    cli_in_process,
    grid_terrain,
    noise_texture,
    reference_depth,
    run_cli,
    wavy,
    write_ply,
    write_textured_obj,
)

REPO = Path(__file__).resolve().parents[1]
DEMO = REPO / "meshes" / "demo_site.obj"


def nadir(height_m: float, x: float = 0.0, y: float = 0.0, tilt_deg: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """T_local_from_cam of a camera ``height_m`` above (x, y), looking down (OpenCV axes: z down, x east)."""
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0]) @ rot_x(np.radians(tilt_deg[0])) @ rot_y(np.radians(tilt_deg[1]))
    T[:3, 3] = (x, y, height_m)
    return T


def angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The angle between unit vectors, exact also near 0 (atan2 of |a x b| and a . b), in degrees."""
    a64, b64 = a.astype(np.float64), b.astype(np.float64)
    return np.degrees(np.arctan2(np.linalg.norm(np.cross(a64, b64), axis=-1), np.einsum("...i,...i", a64, b64)))


def quad_obj(tmp_path: Path, texture: np.ndarray, uv_scale: float = 1.0) -> Path:
    """A 20 x 20 m quad at z = 0 with UVs (0..uv_scale) over it: more than 1 repeats the texture."""
    v = np.array([[-10.0, -10, 0], [10, -10, 0], [10, 10, 0], [-10, 10, 0]])
    path = write_textured_obj(tmp_path / "quad.obj", v, np.array([[0, 1, 2], [0, 2, 3]]), texture)
    if uv_scale != 1.0:
        text = path.read_text().splitlines()
        text = [
            f"vt {float(ln.split()[1]) * uv_scale:.6f} {float(ln.split()[2]) * uv_scale:.6f}"
            if ln.startswith("vt ")
            else ln
            for ln in text
        ]
        path.write_text("\n".join(text) + "\n")
    return path


def expected_lookup(texture: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Blender's Linear lookup by scipy: texel (i, j) centred at ((i + 0.5) / W, (j + 0.5) / H) of the image
    turned bottom-up, bilinear, REPEAT; 8-bit values rounded."""
    H, W = texture.shape[:2]
    bottom_up = texture[::-1].astype(np.float64)
    coords = [uv[:, 1] * H - 0.5, uv[:, 0] * W - 0.5]
    out = np.stack([ndimage.map_coordinates(bottom_up[..., c], coords, order=1, mode="grid-wrap") for c in range(3)])
    return np.clip(np.round(out.T), 0, 255).astype(np.uint8)


@pytest.mark.parametrize("uv_scale", [1.0, 2.5])  # 2.5: the texture repeats, the lookup wraps at its edges
def test_texture_lookup_is_bilinear_between_texel_centres(tmp_path, uv_scale):
    texture = np.random.default_rng(3).integers(0, 256, (37, 53, 3), dtype=np.uint8)  # odd sizes: rows matter
    mesh = quad_obj(tmp_path, texture, uv_scale)
    renderer = HostRenderer(load_surface(mesh, np.eye(4)))
    intr = Intrinsics(96, 72, 60.0, 60.0, 47.5, 35.5)
    T = nadir(12.0, 0.3, -0.7, (4.0, -3.0))
    frame = renderer.render(intr, T, normals=True)
    # The hit of each pixel's ray with z = 0, in float64, and the planar UVs of write_textured_obj
    rays = intr.pixel_rays().reshape(-1, 3) @ T[:3, :3].T
    s = -T[2, 3] / rays[:, 2]
    hit = T[:3, 3] + s[:, None] * rays
    inside = (np.abs(hit[:, :2]) < 9.99).all(axis=1)
    uv = (hit[:, :2] + 10.0) / 20.0 * uv_scale
    want = expected_lookup(texture, uv[inside])
    got = frame.rgb.reshape(-1, 3)[inside]
    diff = np.abs(got.astype(int) - want.astype(int))
    assert inside.mean() > 0.9
    assert diff.max() <= 1 and (diff == 0).mean() > 0.99, (diff.max(), (diff == 0).mean())
    # depth: planar, the hit's z in the camera (s times the unit ray's z); normals: +z of the world, seen
    planar = s * intr.pixel_rays().reshape(-1, 3)[:, 2]
    np.testing.assert_allclose(frame.depth.reshape(-1)[inside], planar[inside], rtol=1e-7)
    up_cam = T[:3, :3].T @ np.array([0.0, 0.0, 1.0])
    assert angle_deg(frame.normal.reshape(-1, 3)[inside], up_cam).max() < 1e-4


def multi_material_obj(tmp_path: Path) -> tuple[Path, dict[str, object]]:
    """A wavy 80 m grid in four quadrants: two atlases of their own size, a Kd colour, and a texture that is
    missing. Each textured quadrant has UVs over 0..1 of its own image."""
    v, f = grid_terrain(80.0, 33, wavy)
    centres = v[f].mean(axis=1)
    quadrant = (centres[:, 0] > 0).astype(int) + 2 * (centres[:, 1] > 0).astype(int)
    textures = {"a": noise_texture(256, seed=1), "b": noise_texture(128, seed=2)[:96]}
    for name, image in textures.items():
        cv2.imwrite(str(tmp_path / f"{name}.png"), np.ascontiguousarray(image[:, :, ::-1]))
    (tmp_path / "m.mtl").write_text(
        "newmtl a\nKd 1 1 1\nmap_Kd a.png\nnewmtl b\nKd 1 1 1\nmap_Kd b.png\n"
        "newmtl c\nKd 0.2 0.5 0.05\nnewmtl d\nKd 1 1 1\nmap_Kd gone.png\n"
    )
    lines = ["mtllib m.mtl"] + [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in v]
    k = 0
    for q, name in enumerate("abcd"):
        lines.append(f"usemtl {name}")
        for tri in f[quadrant == q]:
            corners = []
            for i in tri:
                x, y = v[i, :2]
                ox, oy = (0.0 if q % 2 else -40.0), (0.0 if q // 2 else -40.0)
                lines.append(f"vt {(x - ox) / 40.0:.6f} {(y - oy) / 40.0:.6f}")
                k += 1
                corners.append(f"{i + 1}/{k}")
            lines.append("f " + " ".join(corners))
    path = tmp_path / "m.obj"
    path.write_text("\n".join(lines) + "\n")
    return path, textures


def test_materials_of_an_obj_each_look_as_blender_imports_them(tmp_path):
    mesh, textures = multi_material_obj(tmp_path)
    surface = load_surface(mesh, np.eye(4))
    assert [m.name for m in surface.materials][1:] == ["a", "b", "c", "d"]  # [0]: faces before any usemtl
    assert any("gone.png" in w for w in surface.warnings)
    renderer = HostRenderer(surface)
    intr = Intrinsics(160, 120, 80.0, 80.0, 79.5, 59.5)
    seen = {}
    for q, (x, y) in enumerate([(-20, -20), (20, -20), (-20, 20), (20, 20)]):
        frame = renderer.render(intr, nadir(25.0, x, y))
        seen["abcd"[q]] = frame.rgb[50:70, 70:90].reshape(-1, 3)
    assert (seen["c"] == srgb8_of(np.array([0.2, 0.5, 0.05]))).all()  # Kd, linear as Blender takes it
    assert (seen["d"] == srgb8_of(np.array([0.5, 0.5, 0.5]))).all()  # the worker's neutral grey
    for name in "ab":  # each atlas its own image: the patch's colours come from it, not the other
        colours = {tuple(c) for c in seen[name][:50]}
        assert len(colours) > 10
        image = textures[name].reshape(-1, 3).astype(int)
        lo, hi = image.min(axis=0), image.max(axis=0)
        assert all((lo <= c).all() and (c <= hi).all() for c in np.array(list(colours)))


def test_vertex_colours_are_interpolated_linear(tmp_path):
    v = np.array([[-10.0, -10, 0], [10, -10, 0], [0, 10, 0]])
    colours = np.array([[255, 0, 0], [0, 255, 0], [0, 0, 255]], dtype=np.uint8)
    mesh = write_ply(tmp_path / "tri.ply", v, np.array([[0, 1, 2]]), colours)
    renderer = HostRenderer(load_surface(mesh, np.eye(4)))
    intr = Intrinsics(64, 64, 40.0, 40.0, 31.5, 31.5)
    T = nadir(15.0)
    frame = renderer.render(intr, T)
    rays = intr.pixel_rays().reshape(-1, 3) @ T[:3, :3].T
    hit = T[:3, 3] + (-T[2, 3] / rays[:, 2])[:, None] * rays
    # barycentrics of the hit in the triangle, by solving the 2 x 2 system independently
    A = np.array([v[1, :2] - v[0, :2], v[2, :2] - v[0, :2]]).T
    b1, b2 = np.linalg.solve(A, (hit[:, :2] - v[0, :2]).T)
    w = np.stack([1 - b1 - b2, b1, b2], axis=1)
    inside = (w > 0.01).all(axis=1)
    linear = np.where(colours / 255.0 <= 0.04045, colours / 255.0 / 12.92, ((colours / 255.0 + 0.055) / 1.055) ** 2.4)
    want = srgb8_of(w[inside] @ linear)
    diff = np.abs(frame.rgb.reshape(-1, 3)[inside].astype(int) - want.astype(int))
    assert inside.sum() > 500 and diff.max() <= 1


def test_the_frame_is_the_same_on_any_number_of_threads(tmp_path):
    renderer_1 = HostRenderer(load_surface(DEMO, np.eye(4)), threads=1)
    renderer_2 = HostRenderer(load_surface(DEMO, np.eye(4)), threads=2)
    intr = Intrinsics(120, 90, 70.0, 70.0, 59.5, 44.5, distortion=Distortion("radtan", (-0.2, 0.05, 0.001, -0.001)))
    T = nadir(30.0, 3.0, -5.0, (10.0, 5.0))
    a, b = renderer_1.render(intr, T, True), renderer_2.render(intr, T, True)
    for x, y in ((a.rgb, b.rgb), (a.depth, b.depth), (a.normal, b.normal)):
        assert x.tobytes() == y.tobytes()


@pytest.mark.parametrize(
    "flags, why",
    [
        (["--shading", "lit"], "lit shading"),
        (["--samples", "4"], "4 samples a pixel"),
    ],
)
def test_what_the_host_renderer_does_not_render_is_refused_early(tmp_path, flags, why):
    args = ["render", "--mesh", str(DEMO), "--n", "1", "--out", str(tmp_path / "out"), "--renderer", "host"]
    result = cli_in_process(*args, *flags)
    assert result.returncode != 0
    assert f"--renderer host does not render {why}" in result.stderr and "--renderer cycles" in result.stderr
    assert not (tmp_path / "out").exists()


def test_an_fbx_mesh_is_refused(tmp_path):
    fbx = tmp_path / "site.fbx"
    fbx.write_bytes(b"Kaydara FBX Binary")
    with pytest.raises(SynthgenError, match=r"--renderer host does not render a \.fbx mesh"):
        RenderConfig.of(mesh=str(fbx), out=str(tmp_path / "o"), n=1, renderer="host").validate()


GLTF_FROM_WORLD = np.array([[1.0, 0, 0, 0], [0, 0, 1, 0], [0, -1, 0, 0], [0, 0, 0, 1]])  # Z-up -> glTF's Y-up


def textured_glb(tmp_path: Path, look: str = "texture") -> Path:
    """The wavy 80 m grid as a binary glTF written by trimesh, Y-up: one texture repeating twice across it
    ("texture"), random vertex colours (COLOR_0, "colours") or a base colour factor alone ("colour")."""
    import trimesh
    from PIL import Image

    v, f = grid_terrain(80.0, 33, wavy)
    mesh = trimesh.Trimesh(v @ GLTF_FROM_WORLD[:3, :3].T, f, process=False)
    if look == "texture":
        uv = (v[:, :2] + 40.0) / 40.0
        mesh.visual = trimesh.visual.TextureVisuals(uv=uv, image=Image.fromarray(noise_texture(256, seed=3)))
    elif look == "colours":
        colours = np.random.default_rng(5).integers(0, 256, (len(v), 4), dtype=np.uint8)
        colours[:, 3] = 255
        mesh.visual = trimesh.visual.ColorVisuals(mesh, vertex_colors=colours)
    else:
        material = trimesh.visual.material.PBRMaterial(baseColorFactor=[0.2, 0.5, 0.05, 1.0])
        mesh.visual = trimesh.visual.TextureVisuals(material=material)
    path = tmp_path / f"site-{look}.glb"
    mesh.export(str(path))
    return path


GLTF_WRAP = {"repeat": 10497, "extend": 33071, "mirror": 33648}  # glTF's REPEAT, CLAMP_TO_EDGE, MIRRORED_REPEAT


def sampled_gltf(tmp_path: Path, wrap_s: str, wrap_t: str | None = None) -> Path:
    """``textured_glb``'s site as a .gltf beside its buffers, its texture (UVs over 0..2) through a sampler that
    wraps ``wrap_s`` across and ``wrap_t`` (default: the same) up: Blender's importer makes them its image
    node's extension (EXTEND for a clamp)."""
    import trimesh

    files = trimesh.exchange.gltf.export_gltf(trimesh.load(str(textured_glb(tmp_path))))  # .gltf and its buffers
    doc = json.loads(files.pop("model.gltf"))
    doc["samplers"] = [{"wrapS": GLTF_WRAP[wrap_s], "wrapT": GLTF_WRAP[wrap_t or wrap_s]}]
    for texture in doc["textures"]:
        texture["sampler"] = 0
    for name, data in files.items():
        (tmp_path / name).write_bytes(data)
    path = tmp_path / f"sampled-{wrap_s}-{wrap_t or wrap_s}.gltf"
    path.write_text(json.dumps(doc))
    return path


def test_gltf_samplers_give_their_extension_or_a_line(tmp_path):
    """A sampler that clamps or mirrors both axes gives the texture Blender's EXTEND or MIRROR; one that wraps its
    axes differently, or textures that wrap in two ways, are refused in one line."""
    for wrap in ("repeat", "extend", "mirror"):
        surface = load_surface(sampled_gltf(tmp_path, wrap), np.eye(4))
        assert {m.wrap for m in surface.materials if m.texture is not None} == {wrap}
    with pytest.raises(SynthgenError, match="wrap both axes alike"):
        load_surface(sampled_gltf(tmp_path, "extend", "repeat"), np.eye(4))
    path = sampled_gltf(tmp_path, "mirror")
    doc = json.loads(path.read_text())
    doc["samplers"].append({"wrapS": GLTF_WRAP["extend"], "wrapT": GLTF_WRAP["extend"]})
    doc["textures"].append({**doc["textures"][0], "sampler": 1})
    (tmp_path / "two.gltf").write_text(json.dumps(doc))
    with pytest.raises(SynthgenError, match=r"all wrap alike; two.gltf's wrap in 2 ways \(extend, mirror\)"):
        load_surface(tmp_path / "two.gltf", np.eye(4))
    with pytest.raises(SynthgenError, match="--renderer must be one of cycles, host"):
        RenderConfig.of(mesh=str(DEMO), out=str(tmp_path / "o"), n=1, renderer="eevee").validate()


def test_the_record_names_the_host_renderer_only():
    cycles = RenderConfig.of(mesh=str(DEMO), out="o", n=1).dataset_settings()
    host = RenderConfig.of(mesh=str(DEMO), out="o", n=1, renderer="host").dataset_settings()
    assert "renderer" not in cycles  # datasets of Cycles keep the record they had before the host renderer
    assert host.pop("renderer") == "host" and host == cycles


def quad_grid(n: int, size_m: float) -> tuple[np.ndarray, np.ndarray]:
    """(vertices, quads) of an n x n grid of quads over size_m, gently curved (no quad quite planar)."""
    xs = np.linspace(-size_m / 2, size_m / 2, n + 1)
    X, Y = np.meshgrid(xs, xs)
    V = np.column_stack([X.ravel(), Y.ravel(), (0.02 * X * Y + 0.3 * np.sin(X / 3)).ravel()])
    idx = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    a = idx[:-1, :-1].ravel()
    return V, np.column_stack([a, a + 1, a + n + 2, a + n + 1])


def test_each_triangle_finds_its_polygon_however_blender_split_it():
    """Quads split 0-1-2 / 0-2-3 here and along the other diagonal (1-2-3 / 1-3-0) by "Blender": every triangle
    takes its own quad's id, whichever split; a triangle of a surface Blender does not have takes none."""
    V, quads = quad_grid(12, 24.0)
    ours = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])  # triangle t of quad t % len(quads)
    order = np.random.default_rng(1).permutation(len(quads))  # Blender numbers its polygons in its own order
    theirs = np.concatenate([quads[order][:, [1, 2, 3]], quads[order][:, [1, 3, 0]]])
    of = np.tile(np.arange(len(quads)), 2)
    polygons = Polygons(V[theirs].astype(np.float32).astype(np.float64), of, np.zeros(len(quads), np.int64), ("m",))
    away = V[ours[:1]] + [0.0, 0.0, 5.0]  # 5 m above the grid
    ids = polygon_ids(np.concatenate([V[ours], away]), polygons)
    quad_of_ours = np.tile(np.arange(len(quads)), 2)
    position = np.empty(len(quads), np.int64)
    position[order] = np.arange(len(quads))  # quad q is Blender's polygon position[q]
    np.testing.assert_array_equal(ids[:-1], position[quad_of_ours] + 1)
    assert ids[-1] == 0


def members_sha256(root: Path) -> dict[str, str]:
    out = {}
    for shard in sorted((root / "shards").glob("*.tar")):
        with tarfile.open(shard) as tar:
            for m in tar.getmembers():
                data = tar.extractfile(m)
                if data is not None:
                    out[m.name] = hashlib.sha256(data.read()).hexdigest()
    return out


@pytest.mark.slow  # whole jobs, several seconds each (no Blender)
def test_a_host_job_with_every_channel_verifies_and_is_the_same_on_two_workers(tmp_path):
    """Normals, radar, LiDAR and camera effects from host frames; the dataset verifies, and two workers write
    the bytes one writes."""
    common = ["render", "--mesh", str(DEMO), "--n", "6", "--width", "96", "--height", "72", "--shard-size", "3"]
    common += ["--renderer", "host", "--outputs", "rgb,depth,normal", "--radar", "xwr18xx-aop", "--lidar", "vlp-16"]
    common += ["--camera-effects", "flir-ffy-u3-16s2c"]
    one = run_cli(*common, "--out", str(tmp_path / "one"))
    assert one.returncode == 0, one.stderr
    two = run_cli(*common, "--out", str(tmp_path / "two"), "--workers", "2")
    assert two.returncode == 0, two.stderr
    assert members_sha256(tmp_path / "one") == members_sha256(tmp_path / "two")
    check = run_cli("verify", str(tmp_path / "one"))
    assert check.returncode == 0, check.stdout + check.stderr
    manifest = json.loads((tmp_path / "one" / "manifest.json").read_text())
    assert manifest["config"]["renderer"] == "host"
    samples = list(open_dataset(tmp_path / "one").iter_samples())
    assert all(s.normal is not None and s.radar is not None and s.lidar is not None for s in samples)


@pytest.mark.slow  # whole jobs, several seconds each (no Blender)
def test_a_host_sequence_has_flow_imu_and_motion_blur(tmp_path):
    args = ["render", "--mesh", str(DEMO), "--trajectory", "random", "--sequences", "1", "--frames", "4"]
    args += ["--rate", "10", "--width", "96", "--height", "72", "--outputs", "rgb,depth,flow", "--imu", "200"]
    args += ["--camera-effects", "flir-ffy-u3-16s2c", "--renderer", "host", "--out", str(tmp_path / "seq")]
    result = run_cli(*args)
    assert result.returncode == 0, result.stderr
    check = run_cli("verify", str(tmp_path / "seq"))
    assert check.returncode == 0, check.stdout + check.stderr
    samples = sorted(open_dataset(tmp_path / "seq").iter_samples(), key=lambda s: s.key)
    assert sum(s.flow is not None for s in samples) == 3 and all(s.imu is not None for s in samples[1:])
    assert all("motion_blur" in s.meta or "exposure_time_s" in json.dumps(s.meta) for s in samples)


# --- against Cycles ------------------------------------------------------------------------------------


def render_both(tmp_path: Path, mesh: Path, *flags: str) -> tuple[list, list]:
    """The same job rendered by Cycles and by the host: the same poses (the search does not render)."""
    out = {}
    for renderer in ("cycles", "host"):
        root = tmp_path / renderer
        args = ["render", "--mesh", str(mesh), "--n", "3", "--width", "160", "--height", "120", "--out", str(root)]
        result = run_cli(*args, "--outputs", "rgb,depth,normal", "--renderer", renderer, *flags)
        assert result.returncode == 0, result.stderr
        out[renderer] = sorted(open_dataset(root).iter_samples(), key=lambda s: s.key)
    return out["cycles"], out["host"]


CASES = {
    "demo, pinhole": (None, ()),
    "demo, radtan": (None, ("--distortion-model", "radtan", "--distortion", "-0.25", "0.08", "0.001", "-0.002")),
    "demo, equidistant": (None, ("--distortion-model", "equidistant", "--distortion", "0.05", "-0.01", "0.002", "0")),
    "four materials": ("multi", ()),
    "vertex colours (PLY)": ("ply", ()),
    # A still moving at 8 m/s read out in 20 ms: each row from its own pose, depth and normals in its frame.
    "demo, rolling shutter": ("rolling", ("--distortion-model", "radtan", "--distortion", "-0.25", "0.08", "0", "0")),
    "glTF binary (GLB)": ("glb", ()),
    "glTF, vertex colours": ("glb colours", ()),
    "glTF, a base colour": ("glb colour", ()),
    # UVs over 0..2: past 1 the texture's edge texels stretch out (a sampler's CLAMP_TO_EDGE), or it comes back
    # mirrored (MIRRORED_REPEAT)
    "glTF, a clamped texture": ("gltf extend", ()),
    "glTF, a mirrored texture": ("gltf mirror", ()),
}


@pytest.mark.slow
@pytest.mark.parametrize("case", list(CASES))
def test_the_host_renderer_makes_cycles_pixels(tmp_path, case):
    which, flags = CASES[case]
    if which == "multi":
        mesh, _ = multi_material_obj(tmp_path)
    elif which == "ply":
        v, f = grid_terrain(80.0, 33, wavy)
        rng = np.random.default_rng(5)
        mesh = write_ply(tmp_path / "c.ply", v, f, rng.integers(0, 256, (len(v), 3), dtype=np.uint8))
    elif which is not None and which.startswith("glb"):
        mesh = textured_glb(tmp_path, (which.split() + ["texture"])[1])
    elif which is not None and which.startswith("gltf"):
        mesh = sampled_gltf(tmp_path, which.split()[1])
    else:
        mesh = DEMO
    if which == "rolling":
        (tmp_path / "rolling.yaml").write_text("readout_time_s: 0.02\nspeed_mps: 8\n")
        flags = (*flags, "--camera-effects", str(tmp_path / "rolling.yaml"))
    cycles, host = render_both(tmp_path, mesh, *flags)
    for c, h in zip(cycles, host):
        np.testing.assert_array_equal(c.T_world_from_cam, h.T_world_from_cam)
        diff = np.abs(c.rgb.astype(int) - h.rgb.astype(int)).max(axis=-1)
        assert (diff <= 2).mean() >= 0.99, f"{case}: {100 * (diff <= 2).mean():.2f}% of pixels within 2 codes"
        surface = (c.depth > 0) & (h.depth > 0)
        # Metres. Cycles' float32 hit is up to ~0.2 mm off at 50 m (the exact cast below), so the two agree to that;
        # over 1 mm only where the two see another surface (an edge through the pixel centre), rarely.
        dd = np.abs(c.depth - h.depth)[surface]
        assert np.percentile(dd, 99.5) < 5e-4 and (dd > 1e-3).mean() < 0.001, f"{case}: {np.percentile(dd, 99.5)}"
        ang = angle_deg(c.normal[surface], h.normal[surface])
        assert np.percentile(ang, 99) < 0.01, f"{case}: normals {np.percentile(ang, 99):.4f} deg at the 99th pct"
        if which == "rolling":  # every row's own pose: the exact cast below is of one pose
            same = {k: v for k, v in c.meta.items() if not k.startswith("depth_")}  # depth_min_m ...: float32's
            assert same == {k: v for k, v in h.meta.items() if not k.startswith("depth_")}  # the readout, the motion
            continue
        # Both against trimesh's float64 cast through OpenCV's rays, every 4th pixel: the host's depth is
        # float32's rounding of it; Cycles' own float32 hit is further off.
        dist = c.meta.get("distortion")
        size = (c.meta["width"], c.meta["height"])
        turn = np.linalg.inv(GLTF_FROM_WORLD) if str(which).startswith("gl") else None  # its file is Y-up
        ref = reference_depth(mesh, np.asarray(c.meta["K"]), c.T_world_from_cam, *size, turn, dist, step=4)
        seen = np.isfinite(ref) & surface[::4, ::4]
        host_err = np.abs(h.depth[::4, ::4][seen] - ref[seen])
        cycles_err = np.abs(c.depth[::4, ::4][seen] - ref[seen])
        assert np.percentile(host_err, 99.5) < 1e-5, f"{case}: host {np.percentile(host_err, 99.5) * 1e3:.4f} mm"
        assert host_err.max() < 1e-3  # no pixel on another surface than the exact cast's
        assert np.median(host_err) <= np.median(cycles_err) + 1e-7


@pytest.mark.slow
def test_host_labels_are_cycles_labels_on_a_mesh_of_quads(tmp_path):
    """Labels by material on a mesh of (not quite planar) quads, which Blender's import splits in its own way: the
    host's label image is Cycles' but where a pixel centre lies on an edge between two polygons, and it records
    the same labels; its depth is the polygon's the label names (labels where depth is)."""
    V, quads = quad_grid(24, 48.0)
    checker = ((quads[:, 0] % 25) // 3 + (quads[:, 0] // 25) // 3) % 2  # 3 x 3-quad squares of two materials
    lines = ["mtllib two.mtl"] + [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in V]
    for name, which in (("grass", checker == 0), ("roof", checker == 1)):
        lines.append(f"usemtl {name}")
        lines += ["f " + " ".join(str(i + 1) for i in q) for q in quads[which]]
    (tmp_path / "two.mtl").write_text("newmtl grass\nKd 0.2 0.6 0.2\nnewmtl roof\nKd 0.7 0.2 0.2\n")
    mesh = tmp_path / "two.obj"
    mesh.write_text("\n".join(lines) + "\n")
    (tmp_path / "classes.yaml").write_text("grass: ground\nroof: 6\n")
    out = {}
    for renderer in ("cycles", "host"):
        args = ["render", "--mesh", str(mesh), "--n", "2", "--width", "96", "--height", "72", "--altitude", "12", "20"]
        args += ["--labels", str(tmp_path / "classes.yaml"), "--renderer", renderer, "--out", str(tmp_path / renderer)]
        result = run_cli(*args)
        assert result.returncode == 0, result.stderr
        out[renderer] = sorted(open_dataset(tmp_path / renderer).iter_samples(), key=lambda s: s.key)
    for c, h in zip(out["cycles"], out["host"]):
        assert c.labels is not None and h.labels is not None
        assert {2, 6} <= set(np.unique(h.labels).tolist())
        assert (h.labels != c.labels).mean() < 0.005, (h.labels != c.labels).mean()
        assert ((h.labels > 0) == (h.depth > 0)).all()
        assert h.meta["labels"]["classes"] == c.meta["labels"]["classes"]


@pytest.mark.slow  # whole jobs, several seconds each (no Blender)
def test_a_host_twin_renders_a_flight_s_shots(tmp_path):
    """A flight's shots (``--poses``, each with its own camera) through the host: the poses exported from a
    host dataset come back as its frames."""
    args = ["render", "--mesh", str(DEMO), "--n", "3", "--width", "96", "--height", "72", "--renderer", "host"]
    assert run_cli(*args, "--out", str(tmp_path / "stills")).returncode == 0
    exported = run_cli("export", str(tmp_path / "stills"), "--format", "folder", "--out", str(tmp_path / "ex"))
    assert exported.returncode == 0, exported.stderr
    poses = str(tmp_path / "ex" / "poses.csv")
    twin = run_cli(
        "render", "--mesh", str(DEMO), "--poses", poses, "--out", str(tmp_path / "twin"), "--renderer", "host"
    )
    assert twin.returncode == 0, twin.stderr
    assert run_cli("verify", str(tmp_path / "twin")).returncode == 0
    stills = {s.key: s for s in open_dataset(tmp_path / "stills").iter_samples()}
    for shot in open_dataset(tmp_path / "twin").iter_samples():
        match = min(stills.values(), key=lambda s: np.abs(s.T_world_from_cam - shot.T_world_from_cam).max())
        np.testing.assert_allclose(shot.T_world_from_cam, match.T_world_from_cam, atol=1e-6)
        assert (shot.rgb == match.rgb).mean() > 0.999 and np.abs(shot.depth - match.depth).max() < 1e-4


def test_an_obj_s_geometry_is_parsed_once_and_kept(tmp_path, monkeypatch):
    monkeypatch.setenv("SYNTHGEN_CACHE", str(tmp_path / "cache"))
    mesh, _ = multi_material_obj(tmp_path)
    first = load_surface(mesh, np.eye(4))
    kept = list((tmp_path / "cache" / "surface").glob("*/geometry.npz"))
    assert len(kept) == 1
    (tmp_path / "m.mtl").write_text((tmp_path / "m.mtl").read_text().replace("Kd 0.2 0.5 0.05", "Kd 0.9 0.1 0.1"))
    again = load_surface(mesh, np.eye(4))  # from the cache: the same triangles, the MTL read afresh
    for name in ("vertices", "faces", "uv", "material"):
        np.testing.assert_array_equal(getattr(first, name), getattr(again, name))
    assert [m.name for m in again.materials] == [m.name for m in first.materials]
    assert again.materials[3].colour_linear == (0.9, 0.1, 0.1)
    shifted = np.eye(4)  # another matrix: an entry of its own
    shifted[:3, 3] = (1.0, 2.0, 3.0)
    np.testing.assert_allclose(load_surface(mesh, shifted).vertices, first.vertices + (1.0, 2.0, 3.0))
    assert len(list((tmp_path / "cache" / "surface").glob("*/geometry.npz"))) == 2


@pytest.mark.slow  # a whole job (no Blender)
def test_a_host_rig_renders_every_camera_through_its_own_lens(tmp_path):
    """A Kalibr camchain of a radtan cam0 and an equidistant cam1 on its mount: each camera's depth against an
    independent cast (OpenCV's undistortion, trimesh) from the pose the test chains itself."""
    import yaml

    from synthgen.dataset.verify import verify
    from tests.conftest import DEMO_MESH, DRONE_CAMERA, RIG_CAMERA
    from tests.test_lens import independent_depth
    from tests.test_rig import T_CAM0_FROM_CAM1, kalibr

    chain = tmp_path / "camchain.yaml"
    chain.write_text(
        yaml.safe_dump({"cam0": kalibr(DRONE_CAMERA), "cam1": kalibr(RIG_CAMERA.resized(640, 480), T_CAM0_FROM_CAM1)})
    )
    out = tmp_path / "ds"
    args = ["render", "--mesh", str(DEMO_MESH), "--rig", str(chain), "--width", "64", "--n", "2"]
    result = run_cli(
        *args, "--altitude", "25", "45", "--outputs", "rgb,depth,normal", "--renderer", "host", "--out", str(out)
    )
    assert result.returncode == 0, result.stderr
    assert verify(out) == ([], 2)
    for s in open_dataset(out).iter_samples():
        cam0, cam1 = s.cameras["cam0"], s.cameras["cam1"]
        chained = cam0.T_world_from_cam @ T_CAM0_FROM_CAM1
        for view, intr, T in (
            (cam0, DRONE_CAMERA.resized(64), cam0.T_world_from_cam),
            (cam1, RIG_CAMERA.resized(32), chained),
        ):
            err = np.abs(view.depth.astype(np.float64) - independent_depth(DEMO_MESH, intr, T))
            assert np.median(err) < 1e-5 and np.percentile(err, 99) < 1e-4, (view.name, err.max())
