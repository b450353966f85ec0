"""Surface normals (``--outputs rgb,depth,normal``): real Cycles renders checked per pixel against the
face normals an independent trimesh ray cast finds through the pixel centres (OpenCV's own rays for
lenses), rotated into the OpenCV camera frame of the sample's pose and turned to face the camera.

The test mesh has large flat facets (pyramids on a tilted plane) with half its triangles wound the
other way, as photogrammetry meshes often are; pixels next to a crease are left out. Its smooth-shaded
export (``vn`` lines, ``s 1``) must give the same face normals: they are the geometry's, not the shading's.
"""

from __future__ import annotations

import json
import shutil
import tarfile
from pathlib import Path

import numpy as np
import pytest
import trimesh

from synthgen.cli import main
from synthgen.config import RenderConfig, load_yaml, make_config
from synthgen.dataset.codec import decode_normal_exr, encode_normal_exr
from synthgen.dataset.reader import open_dataset
from synthgen.dataset.verify import verify
from synthgen.dataset.wds import synthgen_decoder
from synthgen.errors import SynthgenError
from synthgen.job.run import render
from synthgen.render.session import camera_normals
from tests.conftest import (
    DEMO_MESH,
    DRONE_CAMERA,
    RIG_CAMERA,
    grid_terrain,
    noise_texture,
    opencv_rays,
    write_textured_obj,
)
from tests.test_verify import damaged, read_tar

W, H = 64, 48
NORMALS = ("rgb", "depth", "normal")
# Lenses at 64 x 48: the paper's validation rig (Kannala-Brandt) and a plumb-bob drone camera.
RIG = RIG_CAMERA.resized(W, H)
DRONE = DRONE_CAMERA.resized(W, H)
CASES = {
    "pinhole": {},
    "smooth_export": {},  # the same facets, written with vertex normals
    # fx != fy: Blender renders a stretched world (the y-stretch rig); lit, 4 samples per pixel.
    "fx_ne_fy_lit": {"fx": 50.0, "fy": 62.0, "shading": "lit", "samples": 4},
    "equidistant": RIG.settings(),
    "radtan": DRONE.settings(),
}
CREASE_DEG = 0.1  # neighbours whose reference normals differ by more: the pixel is next to a crease
TOLERANCE_DEG = 1.0


def plane(x, y):
    return 0.12 * x - 0.07 * y + 3.0


@pytest.fixture(scope="module")
def facets(tmp_path_factory) -> Path:
    """Square pyramids (base 30 m, 20 m tall) standing on a tilted 400 m plane; every other triangle
    wound backwards."""
    v, f = grid_terrain(400.0, 3, plane)
    vertices, faces = [v], [f]
    base = len(v)
    for cx in np.arange(-180.0, 181.0, 40.0):
        for cy in np.arange(-180.0, 181.0, 40.0):
            corners = [(cx - 15, cy - 15), (cx + 15, cy - 15), (cx + 15, cy + 15), (cx - 15, cy + 15)]
            pts = [(x, y, plane(x, y)) for x, y in corners] + [(cx, cy, plane(cx, cy) + 20.0)]
            vertices.append(np.array(pts))
            faces.append(base + np.array([[0, 1, 4], [1, 2, 4], [2, 3, 4], [3, 0, 4]]))
            base += 5
    F = np.concatenate(faces)
    F[::2] = F[::2, ::-1]
    return write_textured_obj(
        tmp_path_factory.mktemp("facets") / "facets.obj", np.concatenate(vertices), F, noise_texture()
    )


@pytest.fixture(scope="module")
def smooth_facets(facets) -> Path:
    """The facets as a smooth-shaded export beside them (same material): per-vertex normals averaged
    over the faces as they are wound, as an exporter computes them, ``vn`` on every corner, ``s 1``."""
    tm = trimesh.load(str(facets), force="mesh", process=False)
    path = facets.with_name("smooth.obj")
    lines = []
    for line in facets.read_text().splitlines():
        if line.startswith("usemtl"):
            lines += [f"vn {x:.6f} {y:.6f} {z:.6f}" for x, y, z in tm.vertex_normals] + ["s 1"]
        if line.startswith("f "):
            line = "f " + " ".join(f"{corner}/{corner.split('/')[0]}" for corner in line.split()[1:])
        lines.append(line)
    path.write_text("\n".join(lines) + "\n")
    return path


def reference_normals(
    mesh_path: Path, K: np.ndarray, distortion: dict, T_world_from_cam: np.ndarray, width: int, height: int
) -> np.ndarray:
    """Face normals hit by the ray through every pixel centre (trimesh's exact caster, OpenCV's rays),
    in the OpenCV camera frame, facing the camera; NaN where a ray misses."""
    tm = trimesh.load(str(mesh_path), force="mesh", process=False)
    u, v = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    rays = opencv_rays(K, distortion, u.ravel(), v.ravel())
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    R = T_world_from_cam[:3, :3]
    caster = trimesh.ray.ray_triangle.RayMeshIntersector(tm)
    tri, ray, _ = caster.intersects_id(
        np.tile(T_world_from_cam[:3, 3], (len(rays), 1)), rays @ R.T, multiple_hits=False, return_locations=True
    )
    normals = np.full((len(rays), 3), np.nan)
    n_cam = tm.face_normals[tri] @ R  # R^T n for each row
    n_cam *= np.where(np.sum(n_cam * rays[ray], axis=1) > 0, -1.0, 1.0)[:, None]
    normals[ray] = n_cam
    return normals.reshape(height, width, 3)


def angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle between vectors, exact near 0 too (arccos of a float32 unit vector's dot is off by 0.02 deg)."""
    return np.degrees(np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), np.sum(a * b, axis=-1)))


def away_from_creases(ref: np.ndarray) -> np.ndarray:
    """Pixels whose 8 neighbours all see the same plane as they do."""
    padded = np.pad(ref, ((1, 1), (1, 1), (0, 0)), mode="edge")
    keep = np.ones(ref.shape[:2], bool)
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            shifted = padded[1 + dy : 1 + dy + ref.shape[0], 1 + dx : 1 + dx + ref.shape[1]]
            keep &= angle_deg(ref, shifted) <= CREASE_DEG
    return keep


@pytest.mark.slow
@pytest.mark.parametrize("case", CASES)
def test_normals_are_the_ray_cast_face_normals(case, facets, request, tmp_path):
    if case == "smooth_export":
        facets = request.getfixturevalue("smooth_facets")
    out = tmp_path / case
    render(
        RenderConfig.of(
            mesh=str(facets),
            out=str(out),
            n=3,
            device="cpu",
            altitude=(12.0, 35.0),
            outputs=NORMALS,
            **{"width": W, "height": H, **CASES[case]},
        ),
        progress=False,
    )
    ds = open_dataset(out)
    kept = slopes = 0
    worst = 0.0
    for s in ds.iter_samples():
        assert s.normal is not None and s.normal.shape == (H, W, 3) and s.normal.dtype == np.float32
        ref = reference_normals(facets, s.K, s.meta["distortion"], s.T_world_from_cam, W, H)
        assert not np.isnan(ref).any(), "a written frame sees past the mesh"
        flat = away_from_creases(ref)
        err = angle_deg(s.normal.astype(np.float64), ref)[flat]
        assert err.max() < TOLERANCE_DEG, f"sample {s.key}: normals off by up to {err.max():.4f} deg"
        worst = max(worst, float(err.max()))
        kept += int(flat.sum())
        ground = np.array([-0.12, 0.07, 1.0]) / np.linalg.norm([-0.12, 0.07, 1.0]) @ s.T_world_from_cam[:3, :3]
        off_ground = np.minimum(angle_deg(ref, ground), angle_deg(ref, -ground))
        slopes += int((off_ground > 5)[flat].sum())  # pixels on pyramid faces
    print(f"\n{case}: {kept} pixels away from creases, {slopes} of them on pyramid faces; worst {worst:.5f} deg")
    assert kept > 0.6 * len(ds) * W * H and slopes > 0.05 * kept
    assert verify(out) == ([], len(ds))


@pytest.mark.slow
def test_normals_face_the_camera_and_are_unit(facets, tmp_path):
    """Every pixel, creases included: unit length, n . ray < 0 for OpenCV's ray through the centre."""
    out = tmp_path / "ds"
    render(
        RenderConfig.of(
            mesh=str(facets), out=str(out), n=2, device="cpu", altitude=(12.0, 35.0), outputs=NORMALS, **RIG.settings()
        ),
        progress=False,
    )
    for s in open_dataset(out).iter_samples():
        u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
        rays = opencv_rays(s.K, s.meta["distortion"], u.ravel(), v.ravel()).reshape(H, W, 3)
        assert (np.sum(s.normal * rays, axis=-1) < 0).all()
        np.testing.assert_allclose(np.linalg.norm(s.normal, axis=-1), 1.0, atol=1e-6)


def demo(out: Path, blender: str | None = None, **kw) -> Path:
    render(
        RenderConfig.of(mesh=str(DEMO_MESH), out=str(out), n=2, device="cpu", width=32, height=24, shard_size=2, **kw),
        progress=False,
        blender=blender,
    )
    return out


@pytest.fixture(scope="module")
def demo_default(tmp_path_factory) -> Path:
    return demo(tmp_path_factory.mktemp("default") / "ds")


@pytest.fixture(scope="module")
def demo_normals(tmp_path_factory) -> Path:
    return demo(tmp_path_factory.mktemp("normals") / "ds", outputs=NORMALS)


@pytest.mark.slow
def test_manifest_names_the_frame_and_readers_decode_normals(demo_normals):
    ds = open_dataset(demo_normals)
    assert ds.manifest["config"]["outputs"] == list(NORMALS)
    assert "OpenCV camera" in ds.manifest["normal"]["frame"] and ds.manifest["normal"]["no_surface"] == [0, 0, 0]
    with tarfile.open(demo_normals / "shards" / "shard-000000.tar") as tar:
        assert tar.getnames()[:4] == [
            "000000000.rgb.png",
            "000000000.depth.exr",
            "000000000.normal.exr",
            "000000000.json",
        ]
        data = tar.extractfile("000000000.normal.exr").read()
    first = next(ds.iter_samples())
    np.testing.assert_array_equal(synthgen_decoder(".normal.exr", data), first.normal)
    # Looking down at terrain from above: normals point back at the camera, against its z axis.
    assert (first.normal[..., 2] < 0).all()


@pytest.mark.slow
def test_verify_finds_missing_and_flipped_normals(demo_normals, tmp_path):
    shard = "shards/shard-000000.tar"

    def drop(samples):
        del samples[0][1]["normal.exr"]
        return samples

    def flip(samples):
        samples[1][1]["normal.exr"] = encode_normal_exr(-decode_normal_exr(samples[1][1]["normal.exr"]))
        return samples

    assert verify(demo_normals) == ([], 2)
    assert verify(damaged(demo_normals, tmp_path / "dropped", shard, drop))[0] == [
        f"{shard}: sample 000000000: lacks normal.exr, which the manifest's outputs promise"
    ]
    assert verify(damaged(demo_normals, tmp_path / "flipped", shard, flip))[0] == [
        f"{shard}: sample 000000001: normal.exr holds normals facing away from the camera"
    ]


@pytest.mark.slow
def test_asking_for_normals_changes_nothing_else(demo_default, demo_normals):
    """RGB, depth and the JSON of every sample are the bytes the default job writes."""
    default = read_tar(demo_default / "shards" / "shard-000000.tar")
    with_normals = read_tar(demo_normals / "shards" / "shard-000000.tar")
    assert [k for k, _ in default] == [k for k, _ in with_normals] == ["000000000", "000000001"]
    for (_, a), (_, b) in zip(default, with_normals):
        assert sorted(b) == sorted([*a, "normal.exr"])
        assert all(a[suffix] == b[suffix] for suffix in a)


@pytest.mark.slow
@pytest.mark.skipif(
    shutil.which("blender") is None, reason="needs a standalone blender binary (apt-get install blender)"
)
def test_standalone_blender_writes_the_same_normals(demo_normals, tmp_path):
    """Debian's Blender 3.4 names the AOV's output differently; its normals are the bpy wheel's."""
    binary = demo(tmp_path / "binary", blender=shutil.which("blender"), outputs=NORMALS)
    for a, b in zip(open_dataset(demo_normals).iter_samples(), open_dataset(binary).iter_samples()):
        np.testing.assert_allclose(b.normal, a.normal, atol=1e-6)


@pytest.mark.slow
def test_default_outputs_write_no_normals_and_record_no_outputs(demo_default, tmp_path):
    """The default keeps datasets as they were: no normal members, no outputs key in any record."""
    with tarfile.open(demo_default / "shards" / "shard-000000.tar") as tar:
        assert not [n for n in tar.getnames() if "normal" in n]
    manifest = json.loads((demo_default / "manifest.json").read_text())
    settings = json.loads((demo_default / ".synthgen" / "settings.json").read_text())
    assert "outputs" not in manifest["config"] and "normal" not in manifest and "outputs" not in settings["settings"]
    assert all(s.normal is None for s in open_dataset(demo_default).iter_samples())
    out = shutil.copytree(demo_default, tmp_path / "ds")
    with pytest.raises(SynthgenError, match=r"other settings \(outputs\)"):  # not resumed into a mixed dataset
        demo(out, outputs=NORMALS)


@pytest.mark.parametrize(
    "flag, message",
    [
        (
            "rgb,normal",
            "synthgen: error: --outputs must include rgb and depth (every sample has both), got rgb,normal: add depth",
        ),
        (
            "rgb,depth,normals",
            "synthgen: error: --outputs: unknown output(s) 'normals' (synthgen writes rgb, depth, normal, flow)",
        ),
    ],
)
def test_bad_outputs_are_one_line_errors(flag, message, tmp_path, capsys):
    assert main(["render", "--mesh", "m.obj", "--n", "1", "--out", str(tmp_path / "o"), "--outputs", flag]) == 1
    assert capsys.readouterr().err == message + "\n"


def test_outputs_from_yaml_in_any_order(tmp_path):
    (tmp_path / "a.yaml").write_text("outputs: [normal, depth, rgb]\n")
    (tmp_path / "b.yaml").write_text("outputs: rgb,depth,normal\n")
    for name in ("a.yaml", "b.yaml"):
        config = make_config({"mesh": "m.obj", "n": 1, "out": "o", **load_yaml(tmp_path / name)})
        assert config.dataset_settings()["outputs"] == list(NORMALS)


def test_stretched_world_normals_map_back():
    """The y-stretch rig: a triangle's normal in the stretched world (by cross product of its stretched
    edges, in world axes) comes back as the unstretched triangle's normal, facing the camera."""
    rng = np.random.default_rng(0)
    R, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    s = 1.3
    tri = rng.normal(size=(3, 3)) + [0.0, 0.0, 10.0]  # camera frame, in front of the camera
    stretched = tri * [1.0, s, 1.0]
    n_world = np.cross(stretched[1] - stretched[0], stretched[2] - stretched[0]) @ R.T
    ray = tri.mean(0) / np.linalg.norm(tri.mean(0))
    got = camera_normals(n_world.reshape(1, 1, 3), R, ray.reshape(1, 1, 3), s, np.ones((1, 1), bool))[0, 0]
    want = np.cross(tri[1] - tri[0], tri[2] - tri[0])
    want *= -np.sign(want @ ray) / np.linalg.norm(want)
    np.testing.assert_allclose(got, want, atol=1e-6)
    none = camera_normals(n_world.reshape(1, 1, 3), R, ray.reshape(1, 1, 3), s, np.zeros((1, 1), bool))
    assert none.tolist() == [[[0.0, 0.0, 0.0]]]
