"""The texture's resolution against the camera's: texel footprints, view GSDs, --max-blur, the dry run's curve.

Every expectation is analytic: a plane of known size under a texture of known pixel count has a known
texel footprint, and a nadir camera at height h with focal length f sees h / f metres per pixel.
"""

from __future__ import annotations

import json
import math
import re
import tarfile
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from synthgen.camera.model import R_WORLD_FROM_NADIR_CAM, Intrinsics
from synthgen.camera.visibility import sees_only_mesh
from synthgen.config import RenderConfig, make_config
from synthgen.mesh.load import load_mesh
from synthgen.mesh.raycast import RayCaster
from synthgen.mesh.texels import obj_texels
from synthgen.poses.gsd import GSD_KEYS, view_gsd
from synthgen.poses.stills import PoseSearch, draw_candidate
from synthgen.sensors.rig import distribution, sample_meta
from tests.conftest import cli_in_process, write_ply

SIZE_M = 100.0  # the plane's side
TEXTURE_PX = 1000  # its texture's side: 0.1 m per texel
TEXEL_M = SIZE_M / TEXTURE_PX
FX = 200.0  # the tests' camera: 64 x 48 px


def write_image(path: Path, width: int, height: int) -> None:
    rng = np.random.default_rng(0)
    Image.fromarray(rng.integers(0, 256, (height, width, 3), dtype=np.uint8)).save(path)


def write_plane(path: Path, size_m: float = SIZE_M, texture_px: tuple[int, int] = (TEXTURE_PX, TEXTURE_PX)) -> Path:
    """A square plane at z = 0 over [0, size]^2, split into 10 x 10 quads (two triangles each), UVs over [0, 1]^2."""
    n = 11
    xs = np.linspace(0.0, size_m, n)
    lines = [f"mtllib {path.stem}.mtl"]
    lines += [f"v {x:.6f} {y:.6f} 0" for y in xs for x in xs]
    lines += [f"vt {x / size_m:.6f} {y / size_m:.6f}" for y in xs for x in xs]
    lines.append("usemtl plane")
    for j in range(n - 1):
        for i in range(n - 1):
            a = j * n + i + 1
            lines.append(f"f {a}/{a} {a + 1}/{a + 1} {a + n + 1}/{a + n + 1}")
            lines.append(f"f {a}/{a} {a + n + 1}/{a + n + 1} {a + n}/{a + n}")
    path.write_text("\n".join(lines) + "\n")
    write_image(path.with_name(f"{path.stem}.png"), *texture_px)
    path.with_suffix(".mtl").write_text(f"newmtl plane\nKd 1 1 1\nmap_Kd {path.stem}.png\n")
    return path


def camera(fx: float = FX, fy: float | None = None) -> Intrinsics:
    return Intrinsics(64, 48, fx, fy if fy is not None else fx, 31.5, 23.5)


def nadir(x: float, y: float, h: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R_WORLD_FROM_NADIR_CAM
    T[:3, 3] = [x, y, h]
    return T


def settings(mesh: Path, out: Path, **kw) -> RenderConfig:
    base = {"mesh": str(mesh), "n": 12, "out": str(out), "width": 64, "height": 48, "fx": FX, "tilt": 0.0}
    return make_config({**base, **kw}).resolved()


@pytest.fixture(scope="module")
def plane(tmp_path_factory) -> Path:
    return write_plane(tmp_path_factory.mktemp("plane") / "plane.obj")


def test_texel_footprint_of_a_plane(plane):
    texels = load_mesh(plane).texels
    assert texels.note == ""
    np.testing.assert_allclose(texels.footprint_m, TEXEL_M, rtol=1e-9)


def test_two_materials_negative_indices_and_polygons(tmp_path):
    """Two halves of a 100 x 100 m square, each UV-mapped over [0, 1]^2, under textures of 500 x 1000 px
    (0.1 m per texel) and 250 x 500 px (0.2 m); materials interleaved, one half as a quad with negative
    indices (read by trimesh for the host, fanned here); an untextured strip has none."""
    write_image(tmp_path / "fine.png", 500, 1000)
    write_image(tmp_path / "coarse.png", 250, 500)
    (tmp_path / "two.mtl").write_text(
        "newmtl fine\nmap_Kd fine.png\nnewmtl coarse\nKd 1 1 1\nmap_Kd -s 1 1 1 coarse.png\nnewmtl bare\nKd 1 0 0\n"
    )
    obj = """mtllib two.mtl
v 0 0 0
v 50 0 0
v 50 100 0
v 0 100 0
vt 0 0
vt 1 0
vt 1 1
vt 0 1
v 100 0 0
v 110 0 0
v 110 100 0
usemtl fine
f 1/1 2/2 3/3
usemtl coarse
v 50 0 0
v 100 0 0
v 100 100 0
v 50 100 0
f -4/-4 -3/-3 -2/-2 -1/-1
usemtl fine
f 1/1 3/3 4/4
usemtl bare
f 5 6 7
"""
    (tmp_path / "two.obj").write_text(obj)
    mesh = load_mesh(tmp_path / "two.obj")
    centre_x = mesh.vertices[mesh.faces][:, :, 0].mean(axis=1) + mesh.offset[0]
    expected = np.where(centre_x < 50, 0.1, np.where(centre_x < 100, 0.2, np.nan))
    assert len(mesh.faces) == 5
    np.testing.assert_allclose(mesh.texels.footprint_m, expected, rtol=1e-9)


def test_negative_indices_count_from_their_line(tmp_path):
    """OBJ's relative indices refer to the vertices read so far, not to the file's last one."""
    write_image(tmp_path / "t.png", 10, 10)
    (tmp_path / "r.mtl").write_text("newmtl t\nmap_Kd t.png\n")
    (tmp_path / "r.obj").write_text(
        "mtllib r.mtl\nusemtl t\nv 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 0 1\nf -3/-3 -2/-2 -1/-1\n"
        "v 5 5 0\nv 7 5 0\nv 5 7 0\nvt 0 0\nvt 0.5 0\nvt 0 0.5\nf -3/-3 -2/-2 -1/-1\n"
    )
    tri, fp, note = obj_texels(tmp_path / "r.obj")
    np.testing.assert_array_equal(tri, [[[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[5, 5, 0], [7, 5, 0], [5, 7, 0]]])
    np.testing.assert_allclose(fp, [0.1, 0.4], rtol=1e-12)  # sqrt(0.5 / (0.5 * 100)), sqrt(2 / (0.125 * 100))


def test_ply_uvs_through_trimesh(tmp_path):
    write_image(tmp_path / "t.png", 200, 100)
    v = np.array([[0, 0, 0], [10, 0, 0], [10, 10, 0], [0, 10, 0]], dtype=float)
    write_ply(tmp_path / "p.ply", v, np.array([[0, 1, 2], [0, 2, 3]]), uv=v[:, :2] / 10, texture="t.png")
    np.testing.assert_allclose(load_mesh(tmp_path / "p.ply").texels.footprint_m, math.sqrt(100 / 20000), rtol=1e-6)


@pytest.mark.parametrize("h", [5.0, 20.0, 40.0])
@pytest.mark.parametrize("fy", [None, 300.0])
def test_nadir_view_gsd(plane, h, fy):
    mesh = load_mesh(plane)
    intr = camera(FX, fy)
    f = math.sqrt(FX * (fy or FX))
    gsd = view_gsd(RayCaster(mesh.vertices, mesh.faces), mesh.texels.footprint_m, nadir(50.0, 50.0, h), intr)
    assert gsd.pixel_gsd_m == pytest.approx(h / f, rel=1e-9)
    assert gsd.texture_gsd_m == pytest.approx(TEXEL_M, rel=1e-9)
    assert gsd.blur_ratio == pytest.approx(TEXEL_M * f / h, rel=1e-9)
    assert set(gsd.as_dict()) == set(GSD_KEYS)


def test_max_blur_rejects_poses_below_the_crossing(plane, tmp_path):
    """With tilt 0 over a flat plane, ratio = texel * f / h: --max-blur R accepts exactly the poses at
    h >= h* = texel * f / R; every candidate below it (that saw only mesh) is counted as a blur rejection."""
    R = 1.0
    h_star = TEXEL_M * FX / R
    config = settings(plane, tmp_path / "o", max_blur=R)
    mesh = load_mesh(plane)
    search = PoseSearch.for_mesh(config, mesh)
    metas = []
    for i in range(config.n):
        rej = search.new_rejections()
        pose = search.find(i, 0, rej)
        assert pose.altitude_m >= h_star
        assert pose.gsd is not None and pose.gsd["blur_ratio"] == pytest.approx(h_star / pose.altitude_m, rel=1e-9)
        # the same candidates, judged here by altitude alone
        below = 0
        for attempt in range(pose.attempt):
            c = draw_candidate(config, mesh.bounds[:, :2], search.caster.surface_height, i, attempt)
            if c is not None and sees_only_mesh(search.caster, c, search.intr) and c.altitude_m < h_star:
                below += 1
        assert rej.blur == below
        metas.append(sample_meta(pose, search.intr, rej, np.full((48, 64), pose.altitude_m), mesh.offset))
    stats = distribution(metas)
    assert stats["rejected"]["blur"] == sum(m["rejected"]["blur"] for m in metas) > 0
    ratios = [h_star / m["altitude_m"] for m in metas]
    assert stats["blur_ratio"]["median"] == pytest.approx(float(np.median(ratios)), rel=1e-9)
    assert stats["blur_ratio"]["max"] <= R
    assert stats["texture_gsd_m"]["median"] == pytest.approx(TEXEL_M)
    assert stats["candidates"] == len(metas) + sum(stats["rejected"].values())


def test_defaults_record_nothing_new(plane, tmp_path):
    """Without the flags: no blur count, no GSD keys, no settings; the texture is never read."""
    config = settings(plane, tmp_path / "o")
    mesh = load_mesh(plane)
    search = PoseSearch.for_mesh(config, mesh)
    rej = search.new_rejections()
    pose = search.find(0, 0, rej)
    meta = sample_meta(pose, search.intr, rej, np.ones((48, 64)), mesh.offset)
    assert set(meta["rejected"]) == {"no_surface", "precheck", "render"}
    assert not set(GSD_KEYS) & set(meta)
    assert "texels" not in mesh.__dict__  # the cached property never ran
    assert "blur_ratio" not in distribution([meta])
    assert not {"texture_gsd", "max_blur"} & set(config.dataset_settings())
    recorded = settings(plane, tmp_path / "o", texture_gsd=True)
    assert recorded.dataset_settings()["texture_gsd"] is True
    pose = PoseSearch.for_mesh(recorded, load_mesh(plane)).find(0, 0, rej)
    assert pose.gsd is not None and pose.gsd["blur_ratio"] == pytest.approx(TEXEL_M * FX / pose.altitude_m)
    assert settings(plane, tmp_path / "o", max_blur=2).dataset_settings()["max_blur"] == 2


@pytest.mark.parametrize("value", ["0", "-1", "nan"])
def test_max_blur_must_be_positive(plane, tmp_path, value):
    r = cli_in_process("render", "--mesh", str(plane), "--n", "1", "--out", str(tmp_path / "o"), "--max-blur", value)
    assert r.returncode != 0
    assert r.stderr.strip().count("\n") == 0 and "--max-blur must be a positive ratio" in r.stderr


def test_max_blur_needs_a_texture(tmp_path):
    (tmp_path / "bare.obj").write_text("v 0 0 0\nv 100 0 0\nv 100 100 0\nv 0 100 0\nf 1 2 3\nf 1 3 4\n")
    args = ("render", "--mesh", str(tmp_path / "bare.obj"), "--n", "1", "--out", str(tmp_path / "o"), "--tilt", "0")
    r = cli_in_process(*args, "--max-blur", "1", "--dry-run", "--png", str(tmp_path / "d.png"))
    assert r.returncode != 0 and r.stderr.strip().count("\n") == 0
    assert "--max-blur needs a textured mesh" in r.stderr and "no UVs" in r.stderr
    r = cli_in_process(*args, "--max-blur", "1", "--quiet")  # a render stops before it writes anything
    assert r.returncode != 0 and "--max-blur needs a textured mesh" in r.stderr
    assert not (tmp_path / "o").exists()
    r = cli_in_process(*args, "--texture-gsd", "--dry-run", "--png", str(tmp_path / "d.png"))  # recorded: a warning
    assert r.returncode == 0 and "recorded as null" in r.stderr


def test_max_blur_is_for_random_stills(plane, tmp_path):
    r = cli_in_process(
        "render", "--mesh", str(plane), "--out", str(tmp_path / "o"), "--trajectory", "random", "--frames", "3",
        "--max-blur", "1",
    )  # fmt: skip
    assert r.returncode != 0 and "--max-blur rejects random still poses" in r.stderr


def test_dry_run_draws_the_ratio_against_altitude(plane, tmp_path):
    R = 2.0
    png = tmp_path / "dry.png"
    r = cli_in_process(
        "render", "--mesh", str(plane), "--n", "4", "--out", str(tmp_path / "o"), "--width", "64", "--height", "48",
        "--fx", str(FX), "--tilt", "0", "--max-blur", str(R), "--dry-run", "--png", str(png),
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    blur_png = tmp_path / "dry-blur.png"
    assert blur_png.is_file() and Image.open(blur_png).size[0] > 100
    found = {}
    for m in re.finditer(r"blur ratio <= ([\d.]+) at ([\d.]+)\.\.([\d.]+) m above ground \((\d+) of (\d+)", r.stderr):
        found[float(m.group(1))] = (float(m.group(2)), float(m.group(3)), int(m.group(4)), int(m.group(5)))
    assert set(found) == {1.0, R}
    for limit, (lo, hi, k, n) in found.items():
        h_star = TEXEL_M * FX / limit  # 20 m at ratio 1, 10 m at 2
        assert h_star <= lo < h_star + 1.5 and hi <= 51.0
        assert 0 < k < n
    assert "blurrier than --max-blur" in r.stderr


@pytest.mark.slow
def test_render_records_the_ratio_and_verifies(plane, tmp_path):
    from synthgen.cli import report
    from synthgen.dataset.verify import verify
    from synthgen.job.run import render

    config = settings(plane, tmp_path / "ds", n=3, max_blur=1.0, shard_size=2)
    summary = render(config, progress=False)
    problems, _ = verify(tmp_path / "ds")
    assert problems == []
    metas = []
    for shard in sorted((tmp_path / "ds" / "shards").glob("*.tar")):
        with tarfile.open(shard) as tar:
            metas += [json.loads(tar.extractfile(m).read()) for m in tar.getmembers() if m.name.endswith(".json")]
    assert len(metas) == 3
    for m in metas:
        assert m["blur_ratio"] == pytest.approx(TEXEL_M * FX / m["altitude_m"], rel=1e-6) and m["blur_ratio"] <= 1.0
        assert m["pixel_gsd_m"] == pytest.approx(m["altitude_m"] / FX, rel=1e-6)
        assert m["texture_gsd_m"] == pytest.approx(TEXEL_M)
        assert "blur" in m["rejected"]
    assert summary.stats is not None and summary.stats["rejected"]["blur"] == sum(m["rejected"]["blur"] for m in metas)
    assert "blur ratio (texture GSD / pixel GSD): median" in report(summary)
    # the preview's panel titles say each sample's ratio
    from matplotlib.figure import Figure

    from synthgen.commands.preview import _draw_sample
    from synthgen.dataset.reader import open_dataset

    sample = next(open_dataset(tmp_path / "ds").iter_samples())
    fig = Figure()
    ax_rgb, ax_depth = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    _draw_sample(fig, ax_rgb, ax_depth, sample, np.random.default_rng(0))
    assert f"blur {sample.meta['blur_ratio']:.1f}x" in ax_depth.get_title()


def test_verify_holds_samples_to_max_blur():
    from synthgen.dataset.kinds import KINDS

    check = KINDS["stills"].poses
    assert check is not None
    meta = {"altitude_m": 30.0, "tilt_x_deg": 0.0, "tilt_y_deg": 0.0, "yaw_deg": 0.0}
    meta["T_world_from_cam"] = nadir(0, 0, 30).tolist()
    config = {"altitude": [1, 51], "tilt": 0.0, "yaw": 180.0}
    assert check({**meta, "blur_ratio": 3.0}, config) == []  # no bound: any ratio, or none
    assert check(meta, {**config, "max_blur": 2.0}) == ["blur_ratio None not at most --max-blur 2"]
    bounded = {**config, "max_blur": 2.0}
    assert check({**meta, "blur_ratio": 3.0}, bounded) == ["blur_ratio 3.0 not at most --max-blur 2"]
    assert check({**meta, "blur_ratio": 1.5}, {**config, "max_blur": 2.0}) == []


@pytest.mark.slow
def test_a_flights_shots_record_the_ratio(plane, tmp_path):
    """--texture-gsd on a twin: each shot's ratio from its own pose (nadir at 10 and 30 m: 2 and 0.67)."""
    from synthgen.job.run import render

    header = ["image", "width", "height", "fx", "fy", "cx", "cy"] + [f"T{r}{c}" for r in range(4) for c in range(4)]
    rows = [",".join(header)]
    for k, h in enumerate((10.0, 30.0)):
        T = nadir(40.0 + 10 * k, 50.0, h)
        rows.append(",".join([f"shot{k}.jpg", "64", "48", str(FX), str(FX), "31.5", "23.5", *map(repr, T.ravel())]))
    (tmp_path / "poses.csv").write_text("\n".join(rows) + "\n")
    config = make_config({"mesh": str(plane), "out": str(tmp_path / "twin"), "poses": str(tmp_path / "poses.csv"),
                          "texture_gsd": True})  # fmt: skip
    summary = render(config, progress=False)
    metas = []
    for shard in sorted((tmp_path / "twin" / "shards").glob("*.tar")):
        with tarfile.open(shard) as tar:
            metas += [json.loads(tar.extractfile(m).read()) for m in tar.getmembers() if m.name.endswith(".json")]
    for m, h in zip(sorted(metas, key=lambda m: m["index"]), (10.0, 30.0)):
        assert m["pixel_gsd_m"] == pytest.approx(h / FX, rel=1e-6)
        assert m["blur_ratio"] == pytest.approx(TEXEL_M * FX / h, rel=1e-6)
    assert summary.stats is not None and summary.stats["blur_ratio"]["max"] == pytest.approx(2.0, rel=1e-6)


def test_malformed_uvs_give_no_footprint_and_a_reason(tmp_path):
    write_image(tmp_path / "t.png", 10, 10)
    (tmp_path / "m.mtl").write_text("newmtl t\nmap_Kd t.png\n")
    (tmp_path / "m.obj").write_text("mtllib m.mtl\nusemtl t\nv 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 zero\nf 1/1 2/1 3/1\n")
    texels = load_mesh(tmp_path / "m.obj").texels
    assert not texels.textured and "UVs not readable" in texels.note


def test_gltf_base_colour_texture(tmp_path):
    """A 10 x 10 m square (glTF's Y-up: in x-z) under a 200 x 100 px base colour texture over UV [0, 1]^2."""
    import trimesh
    from trimesh.visual import TextureVisuals
    from trimesh.visual.material import PBRMaterial

    v = np.array([[0, 0, 0], [10, 0, 0], [10, 0, -10], [0, 0, -10]], dtype=float)
    uv = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], dtype=float)
    visual = TextureVisuals(uv=uv, material=PBRMaterial(baseColorTexture=Image.new("RGB", (200, 100))))
    trimesh.Trimesh(v, [[0, 1, 2], [0, 2, 3]], visual=visual, process=False).export(tmp_path / "t.glb")
    np.testing.assert_allclose(load_mesh(tmp_path / "t.glb").texels.footprint_m, math.sqrt(100 / 20000), rtol=1e-6)


@pytest.mark.slow
def test_a_sequences_frames_record_the_ratio(plane, tmp_path):
    """--texture-gsd on a nadir survey 20 m over the plane: every frame sees texel * f / 20 = 1."""
    from synthgen.dataset.verify import verify
    from synthgen.job.run import render

    config = make_config({
        "mesh": str(plane), "out": str(tmp_path / "seq"), "trajectory": "survey", "frames": 3, "flight_height": 20.0,
        "flight_speed": 2.0, "width": 64, "height": 48, "fx": FX, "texture_gsd": True,
    })  # fmt: skip
    summary = render(config, progress=False)
    assert verify(tmp_path / "seq")[0] == []
    metas = []
    for shard in sorted((tmp_path / "seq" / "shards").glob("*.tar")):
        with tarfile.open(shard) as tar:
            metas += [json.loads(tar.extractfile(m).read()) for m in tar.getmembers() if m.name.endswith(".json")]
    assert len(metas) == 3
    for m in metas:
        assert m["off_nadir_deg"] == pytest.approx(0.0, abs=1e-6)
        assert m["pixel_gsd_m"] == pytest.approx(m["altitude_m"] / FX, rel=1e-6)
        assert m["blur_ratio"] == pytest.approx(TEXEL_M * FX / m["altitude_m"], rel=1e-6)
        assert m["altitude_m"] == pytest.approx(20.0, rel=1e-6)
    assert summary.stats is not None and summary.stats["blur_ratio"]["median"] == pytest.approx(1.0, rel=1e-6)


def test_on_a_proxy_the_gsd_is_cast_on_the_full_mesh(tmp_path, monkeypatch):
    """Pose checks on a decimated proxy (huge meshes): the footprints are the full mesh's triangles', so the
    GSD is cast on the full mesh. Left half 0.1 m texels, right half 0.2 m: a nadir view over each."""
    import synthgen.mesh.proxy as proxy_module
    import synthgen.poses.stills as pose_search_module

    n = 21
    xs = np.linspace(0.0, 100.0, n)
    lines = ["mtllib h.mtl"]
    lines += [f"v {x:.6f} {y:.6f} 0" for y in xs for x in xs]
    lines += [f"vt {x / 50.0 % 1.0 if x < 50 else (x - 50) / 50.0:.6f} {y / 100.0:.6f}" for y in xs for x in xs]
    for name, cols in (("fine", range(0, 10)), ("coarse", range(10, 20))):
        lines.append(f"usemtl {name}")
        for j in range(n - 1):
            for i in cols:
                a = j * n + i + 1
                t = [a, a + 1, a + n + 1, a + n]
                if i == 9:  # the seam's right column: u = 1 on the fine half's texture (relative indices)
                    lines.append(f"vt 1 {j / 20:.6f}\nvt 1 {(j + 1) / 20:.6f}")
                    t = [a, -2, -1, a + n]
                v = [a, a + 1, a + n + 1, a + n]
                lines.append(" ".join(["f", *(f"{v[k]}/{t[k]}" for k in (0, 1, 2))]))
                lines.append(" ".join(["f", *(f"{v[k]}/{t[k]}" for k in (0, 2, 3))]))
    (tmp_path / "h.obj").write_text("\n".join(lines) + "\n")
    write_image(tmp_path / "fine.png", 500, 1000)  # 50 x 100 m over [0, 1]^2: 0.1 m
    write_image(tmp_path / "coarse.png", 250, 500)  # 0.2 m
    (tmp_path / "h.mtl").write_text("newmtl fine\nmap_Kd fine.png\nnewmtl coarse\nmap_Kd coarse.png\n")
    mesh = load_mesh(tmp_path / "h.obj")
    centre_x = mesh.vertices[mesh.faces][:, :, 0].mean(axis=1) + mesh.offset[0]
    np.testing.assert_allclose(mesh.texels.footprint_m, np.where(centre_x < 50, 0.1, 0.2), rtol=1e-9)
    monkeypatch.setattr(pose_search_module, "PROXY_ABOVE_FACES", 100)
    monkeypatch.setattr(proxy_module, "PROXY_FACES", 60)
    search = PoseSearch.for_mesh(settings(tmp_path / "h.obj", tmp_path / "o", texture_gsd=True), mesh)
    assert search.gsd is not None
    assert len(search.caster._mesh.faces) < len(mesh.faces) and search.gsd.caster is not search.caster
    assert len(search.gsd.caster._mesh.faces) == len(mesh.faces) == len(search.gsd.texel_m)
    for x, texel in ((25.0, 0.1), (75.0, 0.2)):
        T = nadir(x - mesh.offset[0], 50.0 - mesh.offset[1], 10.0 - mesh.offset[2])
        assert view_gsd(search.gsd.caster, search.gsd.texel_m, T, search.intr).texture_gsd_m == pytest.approx(texel)
