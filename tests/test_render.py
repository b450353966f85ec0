"""Real Cycles renders through the whole pipeline, checked against an independent trimesh ray cast."""

from __future__ import annotations

import json
import tarfile

import numpy as np
import pytest

from synthgen.config import RenderConfig
from synthgen.dataset.reader import open_dataset
from synthgen.errors import SynthgenError
from synthgen.job.run import render
from tests.conftest import DEMO_MESH, grid_terrain, noise_texture, reference_depth, wavy, write_textured_obj

W, H = 64, 48


def small(mesh, out, **kw) -> RenderConfig:
    kw.setdefault("n", 4)
    return RenderConfig.of(mesh=str(mesh), out=str(out), width=W, height=H, device="cpu", **kw)


def assert_depth_matches_reference(dataset_dir, mesh_path, max_error_m=None, step=1, **ref_kw):
    """Every written pixel (every ``step``-th of every ``step``-th row) against the independent cast.

    Blender's smallest pixel filter (0.01 px) lets a sample land up to 0.005 px from the pixel
    centre, so at these tiny test resolutions the bound is 0.1 mm plus 0.005 px of the local
    depth slope; ``max_error_m`` adds a flat bound (sub-millimetre at the paper's 640x480).
    """
    ds = open_dataset(dataset_dir)
    count = 0
    for s in ds.iter_samples():
        h, w = ds.height, ds.width
        assert s.rgb.shape == (h, w, 3) and s.rgb.dtype == np.uint8
        assert s.depth.shape == (h, w) and s.depth.dtype == np.float32
        assert np.isfinite(s.depth).all() and (s.depth > 0).all()
        ref = reference_depth(mesh_path, s.K, s.T_world_from_cam, w, h, step=step, **ref_kw)
        assert not np.isnan(ref).any(), "a written frame sees past the mesh"
        err = np.abs(s.depth[::step, ::step] - ref)
        slope = np.hypot(*np.gradient(ref)) / step  # per pixel, not per step
        assert (err <= 1e-4 + 0.005 * slope).all(), f"sample {s.key}: depth off by up to {err.max():.5f} m"
        if max_error_m is not None:
            assert err.max() < max_error_m, f"sample {s.key}: depth off by {err.max():.5f} m"
        count += 1
    assert count == len(ds)
    return ds


@pytest.mark.slow
def test_depth_at_paper_resolution_is_sub_millimetre(tmp_path):
    """Two 640 x 480 frames, every third pixel of every third row (34,000 rays a frame: the exact
    caster is what takes the time) against the independent cast."""
    out = tmp_path / "full"
    render(RenderConfig.of(mesh=str(DEMO_MESH), out=str(out), n=2, device="cpu"), progress=False)
    ds = assert_depth_matches_reference(out, DEMO_MESH, max_error_m=1e-3, step=3)
    assert (ds.width, ds.height) == (640, 480)


@pytest.mark.slow
def test_demo_dataset_contract(tmp_path):
    out = tmp_path / "demo"
    summary = render(small(DEMO_MESH, out, n=5, shard_size=2), progress=False)
    assert summary.rendered_now == 5
    ds = assert_depth_matches_reference(out, DEMO_MESH)
    m = ds.manifest
    assert m["format"] == "synthgen-dataset" and m["format_version"] == 2 and m["num_samples"] == 5
    assert [s["num_samples"] for s in m["shards"]] == [2, 2, 1]
    fx = 4.1439 / 4.968 * W
    np.testing.assert_allclose(
        m["camera"]["K"], [[fx, 0, (W - 1) / 2], [0, 4.1439 / 3.726 * H, (H - 1) / 2], [0, 0, 1]]
    )
    with tarfile.open(out / "shards" / "shard-000000.tar") as tar:
        assert tar.getnames() == [
            "000000000.rgb.png",
            "000000000.depth.exr",
            "000000000.json",
            "000000001.rgb.png",
            "000000001.depth.exr",
            "000000001.json",
        ]
    meta = next(ds.iter_samples()).meta
    for key in (
        "index",
        "width",
        "height",
        "K",
        "T_world_from_cam",
        "altitude_m",
        "tilt_x_deg",
        "tilt_y_deg",
        "yaw_deg",
    ):
        assert key in meta
    assert 1.0 <= meta["altitude_m"] <= 51.0


@pytest.mark.slow
def test_asymmetric_principal_point(wavy_mesh, tmp_path):
    out = tmp_path / "pp"
    render(small(wavy_mesh, out, n=3, fx=50.0, fy=50.0, cx=20.3, cy=30.1, altitude=(10.0, 30.0)), progress=False)
    ds = assert_depth_matches_reference(out, wavy_mesh)
    assert ds.manifest["camera"]["K"][0][2] == 20.3 and ds.manifest["camera"]["K"][1][2] == 30.1


@pytest.mark.slow
def test_y_up_mesh_is_turned_z_up(tmp_path):
    v, f = grid_terrain(200.0, 41, wavy)
    yup = v[:, [0, 2, 1]] * [1, 1, -1]  # the same terrain written Y-up: (x, y, z) -> (x, z, -y)
    path = write_textured_obj(tmp_path / "yup.obj", yup, f, noise_texture())
    out = tmp_path / "yup_ds"
    render(small(path, out, n=3, up_axis="y", altitude=(10.0, 30.0)), progress=False)
    convert = np.array([[1.0, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1]])
    for s in open_dataset(out).iter_samples():
        # Poses are in the Z-up world: the camera looks down (-z), and stands above the ground.
        assert s.T_world_from_cam[2, 2] < -0.5
    assert_depth_matches_reference(out, path, world_from_file=convert)


@pytest.mark.slow
def test_baked_shading_shows_the_texture_colour(tmp_path):
    v, f = grid_terrain(400.0, 3)
    colour = np.array([200, 120, 40], np.uint8)
    path = write_textured_obj(tmp_path / "plain.obj", v, f, np.tile(colour, (8, 8, 1)))
    out = tmp_path / "plain_ds"
    render(small(path, out, n=2), progress=False)
    for s in open_dataset(out).iter_samples():
        assert np.abs(s.rgb.astype(int) - colour).max() <= 1


@pytest.mark.slow
def test_lit_shading_renders_and_keeps_exact_depth(wavy_mesh, tmp_path):
    out = tmp_path / "lit"
    render(small(wavy_mesh, out, n=2, shading="lit", samples=4, altitude=(10.0, 30.0)), progress=False)
    ds = assert_depth_matches_reference(out, wavy_mesh)
    for s in ds.iter_samples():
        assert s.rgb.mean() > 10  # the sun lights it
        assert 20 <= s.meta["sun_elevation_deg"] <= 70


@pytest.mark.slow
def test_mesh_with_hole_never_writes_background(tmp_path):
    # A 1.5 m hole: small enough to slip between the pre-check's grid rays from high up, so some
    # frames are rejected only after rendering and their index is drawn again.
    v, f = grid_terrain(80.0, 81, hole=(3.0, -2.0, 0.75))
    path = write_textured_obj(tmp_path / "hole.obj", v, f, noise_texture())
    out = tmp_path / "hole_ds"
    summary = render(small(path, out, n=6, altitude=(20.0, 30.0), tilt=5.0), progress=False)
    assert summary.stats["rejected"]["precheck"] > 0
    assert summary.stats["rejected"]["render"] > 0
    assert_depth_matches_reference(out, path)
    metas = [s.meta for s in open_dataset(out).iter_samples()]
    assert sum(m["rejected"]["render"] for m in metas) == summary.stats["rejected"]["render"]


def test_mesh_smaller_than_footprint_fails_clearly(tmp_path):
    v, f = grid_terrain(10.0, 3)
    path = write_textured_obj(tmp_path / "tiny.obj", v, f, noise_texture(16))
    out = tmp_path / "tiny_ds"
    with pytest.raises(SynthgenError, match=r"no usable camera pose .* passed so far \(0\.00%\)"):
        render(small(path, out, altitude=(40.0, 51.0), max_attempts=300), progress=False)
    assert not list(out.glob("shards/*")) and not list(out.glob(".synthgen/staging/*"))  # no sample written


def shard_bytes(out):
    return {p.name: p.read_bytes() for p in sorted((out / "shards").iterdir())}


@pytest.mark.slow
def test_same_seed_same_bytes_and_samples_independent_of_n(wavy_mesh, tmp_path):
    a, b, c, d = (tmp_path / x for x in "abcd")
    render(small(wavy_mesh, a, n=4, shard_size=2, seed=3), progress=False)
    render(small(wavy_mesh, b, n=4, shard_size=2, seed=3), progress=False)
    assert shard_bytes(a) == shard_bytes(b)
    assert (a / "manifest.json").read_bytes() == (b / "manifest.json").read_bytes()
    # Sample i depends only on (seed, i): a shorter job writes the same first shard.
    render(small(wavy_mesh, c, n=2, shard_size=2, seed=3), progress=False)
    assert shard_bytes(c)["shard-000000.tar"] == shard_bytes(a)["shard-000000.tar"]
    render(small(wavy_mesh, d, n=4, shard_size=2, seed=4), progress=False)
    assert shard_bytes(d)["shard-000000.tar"] != shard_bytes(a)["shard-000000.tar"]


@pytest.mark.slow
def test_rerun_resumes_and_refuses_other_settings(wavy_mesh, tmp_path):
    out = tmp_path / "resume"
    render(small(wavy_mesh, out, n=4, shard_size=2), progress=False)
    reference = shard_bytes(out)
    # Lose the last shard as if the job had been killed before packing it; the rerun redoes only that.
    (out / "shards" / "shard-000001.tar").unlink()
    (out / ".synthgen" / "shard-000001.tar.json").unlink()
    summary = render(small(wavy_mesh, out, n=4, shard_size=2), progress=False)
    assert summary.rendered_now == 2
    assert shard_bytes(out) == reference
    assert render(small(wavy_mesh, out, n=4, shard_size=2), progress=False).rendered_now == 0
    with pytest.raises(SynthgenError, match="other settings .*tilt"):
        render(small(wavy_mesh, out, n=4, shard_size=2, tilt=10.0), progress=False)
    assert json.loads((out / "manifest.json").read_text())["config"]["tilt"] == 22.5


@pytest.mark.slow
@pytest.mark.parametrize("shading", ["baked", "lit"])
def test_scene_template_and_code_built_scene_render_alike(wavy_mesh, tmp_path, shading):
    """blend_scenes/synthgen_template.blend is the scene the worker builds when it cannot read it."""
    import dataclasses

    from synthgen.job.shards import scene_spec
    from synthgen.mesh.load import load_mesh
    from synthgen.poses.stills import PoseSearch
    from synthgen.render.session import TEMPLATE, BlenderSession
    from synthgen.sensors.rig import Rejections

    assert TEMPLATE.is_file()
    config = small(wavy_mesh, tmp_path, shading=shading, samples=2, altitude=(10.0, 30.0)).resolved()
    mesh = load_mesh(wavy_mesh)
    search = PoseSearch.for_mesh(config, mesh)
    poses = [search.find(i, 0, Rejections()) for i in range(2)]
    frames = {}
    for template in (TEMPLATE, None):
        spec = dataclasses.replace(scene_spec(config, mesh), template=template)
        with BlenderSession(spec, tmp_path / "log.txt") as session:
            assert session.info["template"] is (template is not None)
            for pose in poses:
                session.submit(pose)
            frames[template] = [session.receive()[1] for _ in poses]
    for a, b in zip(frames[TEMPLATE], frames[None]):
        np.testing.assert_array_equal(a.depth, b.depth)
        np.testing.assert_array_equal(a.rgb, b.rgb)


@pytest.mark.slow
def test_pose_checks_on_a_proxy_keep_the_depth_exact(wavy_mesh, tmp_path, monkeypatch):
    """Huge meshes are pose-checked on a decimated proxy; the rendered depth is still the full mesh's."""
    import synthgen.mesh.proxy as proxy_module
    import synthgen.poses.stills as pose_search_module

    monkeypatch.setenv("SYNTHGEN_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(pose_search_module, "PROXY_ABOVE_FACES", 1000)  # the wavy test mesh has 3200 triangles
    monkeypatch.setattr(proxy_module, "PROXY_FACES", 800)
    out = tmp_path / "proxied"
    render(small(wavy_mesh, out, n=3, altitude=(10.0, 30.0)), progress=False)
    assert list((tmp_path / "cache").rglob("proxy.npz")), "the proxy was not used"
    assert_depth_matches_reference(out, wavy_mesh)


@pytest.mark.slow
def test_non_square_pixels(wavy_mesh, tmp_path):
    """fx != fy (every real calibration): RGB rows and depth follow K exactly (scene stretched along
    the camera's y axis, which leaves planar depth unchanged)."""
    out = tmp_path / "nonsquare"
    render(small(wavy_mesh, out, n=3, fx=50.0, fy=57.5, cx=30.2, cy=25.7, altitude=(10.0, 30.0)), progress=False)
    ds = assert_depth_matches_reference(out, wavy_mesh)
    np.testing.assert_allclose(ds.manifest["camera"]["K"], [[50.0, 0, 30.2], [0, 57.5, 25.7], [0, 0, 1]])


@pytest.mark.slow
def test_dry_run_and_render_search_the_same_bounds_on_a_proxy(wavy_mesh, tmp_path, monkeypatch):
    """Where pose checks run on a proxy, both search the full mesh's extent, not the proxy's.

    A real decimation keeps the borders, so its extent rarely differs; a cropped mesh stands in
    for the proxy here to make a difference visible."""
    import dataclasses

    import synthgen.poses.stills as pose_search_module
    from synthgen.commands.preview import sample_poses
    from synthgen.mesh.load import load_mesh
    from synthgen.poses.stills import PoseSearch

    def cropped(mesh):
        faces = mesh.faces[(mesh.vertices[mesh.faces][:, :, 0] < 60.0).all(axis=1)]
        used, compact = np.unique(faces, return_inverse=True)
        return dataclasses.replace(mesh, vertices=mesh.vertices[used], faces=compact.reshape(faces.shape))

    monkeypatch.setattr(pose_search_module, "pose_check_mesh", cropped)
    assert cropped(load_mesh(wavy_mesh)).bounds[1, 0] < 60.0
    config = small(wavy_mesh, tmp_path / "ds", n=3, altitude=(10.0, 30.0))
    mesh = load_mesh(wavy_mesh)
    np.testing.assert_array_equal(PoseSearch.for_mesh(config.resolved(), mesh).xy_bounds, mesh.bounds[:, :2])
    dry, _, _ = sample_poses(config)
    render(config, progress=False)
    metas = {s.meta["index"]: s.meta for s in open_dataset(tmp_path / "ds").iter_samples()}
    for pose in dry.poses:
        if not metas[pose.index]["rejected"]["render"]:
            np.testing.assert_array_equal(pose.T_local_from_cam, np.asarray(metas[pose.index]["T_world_from_cam"]))
