"""The demo site (meshes/demo_site.*): its script writes the committed files, its texels are at most 3 cm
everywhere (by the project's texel code and by an independent reading of the OBJ), and it renders with
detail that the old demo terrain's 0.29 m texels cannot show."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import cv2
import numpy as np
import pytest

from tests.conftest import DEMO_MESH, REPO

SITE = REPO / "meshes" / "demo_site.obj"
MAX_TEXEL_M = 0.03


def make_site():
    spec = importlib.util.spec_from_file_location("make_site", REPO / "meshes" / "make_site.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_script_writes_the_committed_mesh(tmp_path):
    """The OBJ and MTL as ``make_site.main`` writes them (its first steps: the atlas is drawn last)."""
    site = make_site()
    rng = np.random.default_rng(site.SEED)
    height = site.heightfield(rng)
    site.write_obj(tmp_path, height, *site.layout(rng))
    for name in ("demo_site.obj", "demo_site.mtl"):
        assert (tmp_path / name).read_bytes() == (REPO / "meshes" / name).read_bytes(), name
    total = sum((REPO / "meshes" / n).stat().st_size for n in ("demo_site.obj", "demo_site.mtl", "demo_site.jpg"))
    assert total < 6e6  # small in the repository


@pytest.mark.slow  # no Blender, but 7-17 s of FFTs on 2 cores
def test_the_script_writes_the_committed_files(tmp_path):
    make_site().main(["--out", str(tmp_path)])
    for name in ("demo_site.obj", "demo_site.mtl", "demo_site.jpg"):
        assert (tmp_path / name).read_bytes() == (REPO / "meshes" / name).read_bytes(), name


def test_inspect_says_the_paper_recipe_fits(tmp_path):
    """``synthgen inspect``: one textured material, no holes, and whole views at every tilt within the
    paper's 22.5 deg from well above its 51 m (so most poses there see only mesh)."""
    import json
    import subprocess
    import sys

    done = subprocess.run(
        [sys.executable, "-m", "synthgen.cli", "inspect", "--mesh", str(SITE), "--json"],
        capture_output=True,
        text=True,
        check=True,
    )
    report = json.loads(done.stdout)
    assert report["faces"] == 20_000 and len(report["textures_found"]) == 1 and not report["textures_missing"]
    assert report["hole_fraction"] == 0.0 and report["footprint_area_m2"] == pytest.approx(600.0**2, rel=1e-3)
    assert report["max_full_view_altitude_m"]["tilt_22.5"] > 2 * 51.0


def read_obj(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Positions, texcoords and the (v, vt) index triples of every triangle, straight from the text."""
    v, vt, fv, ft = [], [], [], []
    for line in path.read_text().splitlines():
        head, _, rest = line.partition(" ")
        if head == "v":
            v.append([float(x) for x in rest.split()[:3]])
        elif head == "vt":
            vt.append([float(x) for x in rest.split()[:2]])
        elif head == "f":
            corners = [c.split("/") for c in rest.split()]
            assert len(corners) == 3
            fv.append([int(c[0]) - 1 for c in corners])
            ft.append([int(c[1]) - 1 for c in corners])
    return np.array(v), np.array(vt), np.array(fv), np.array(ft)


def test_texels_are_at_most_3_cm_everywhere():
    from synthgen.mesh.load import load_mesh

    # the project's own texel code (what --texture-gsd and --max-blur use)
    mesh = load_mesh(SITE, "z")
    fp = mesh.texels.footprint_m
    assert len(fp) == len(mesh.faces) == 20_000 and np.isfinite(fp).all()
    assert fp.max() <= MAX_TEXEL_M and fp.min() > 0.02
    # independently: each triangle's map from texels to metres (its Jacobian), from the OBJ's text and the
    # atlas's decoded pixels; its larger singular value bounds a texel's extent in every direction
    v, vt, fv, ft = read_obj(SITE)
    h, w = cv2.imread(str(SITE.with_suffix(".jpg"))).shape[:2]
    xyz, px = v[fv], vt[ft] * np.array([w, h])
    E = np.stack([xyz[:, 1] - xyz[:, 0], xyz[:, 2] - xyz[:, 0]], axis=2)  # (F, 3, 2) metres per edge
    T = np.stack([px[:, 1] - px[:, 0], px[:, 2] - px[:, 0]], axis=2)  # (F, 2, 2) texels per edge
    J = E @ np.linalg.inv(T)  # metres per texel, (F, 3, 2)
    longest = np.linalg.svd(J, compute_uv=False)[:, 0]
    assert longest.max() <= MAX_TEXEL_M
    # the area footprint (sqrt of metres^2 per texel) agrees with the project's, triangle by triangle
    area = np.sqrt(np.abs(np.linalg.det(np.transpose(J, (0, 2, 1)) @ J)) ** 0.5)
    order_file = np.lexsort(np.round(xyz.reshape(len(xyz), 9), 3).T[::-1])
    order_mesh = np.lexsort(np.round(mesh.vertices[mesh.faces].reshape(len(fp), 9), 3).T[::-1])
    assert np.allclose(area[order_file], fp[order_mesh], rtol=1e-4)
    # each triangle's UVs lie inside one patch (a slot less its border): no texel comes from another patch
    size, border = 512, 16
    corner = np.floor(px.mean(axis=1) / size) * size  # (F, 2) the slot's lower corner
    inside = (px >= corner[:, None] + border - 0.01) & (px <= corner[:, None] + size - border + 0.01)
    assert inside.all()


def test_cells_of_a_field_join_without_a_seam():
    """Across an edge between two cells of one field the atlas, read through each cell's UVs, shows the
    same texture (the patches are periodic and share their border); across a field's edge it need not."""
    site = make_site()
    rng = np.random.default_rng(site.SEED)
    site.heightfield(rng)
    slot, turn, flip = site.layout(rng)
    atlas = cv2.imread(str(SITE.with_suffix(".jpg")))[::-1].astype(np.float32)  # row 0: v = 0
    n = site.CELLS
    q = site.QUADS
    _, vt, _, _ = read_obj(SITE)
    uv = vt.reshape(n, n, q + 1, q + 1, 2)  # cell (row j, column i), its grid point (t, s)

    def sample(j: int, i: int, s: np.ndarray, t: np.ndarray) -> np.ndarray:
        c = uv[j, i]  # the cell's UVs are an affine map of (s, t): read it off three corners
        p = c[0, 0] + np.outer(s, c[0, q] - c[0, 0]) + np.outer(t, c[q, 0] - c[0, 0])
        mx, my = (
            (p[:, 0] * atlas.shape[1] - 0.5).astype(np.float32),
            (p[:, 1] * atlas.shape[0] - 0.5).astype(np.float32),
        )
        return cv2.remap(atlas, mx[None], my[None], cv2.INTER_LINEAR)[0]

    along = np.linspace(0.02, 0.98, 60)
    same, other = [], []
    for j in range(n):
        for i in range(n - 1):
            a = sample(j, i, np.full(60, 1.0), along)  # the edge, read from the west
            b = sample(j, i + 1, np.full(60, 0.0), along)  # and from the east
            gap = float(np.abs(a - b).mean())
            kind = lambda k: site.PATCHES[k].removesuffix("_b")  # noqa: E731
            one_field = kind(slot[j, i]) == kind(slot[j, i + 1]) and (turn[j, i], flip[j, i]) == (
                turn[j, i + 1],
                flip[j, i + 1],
            )
            (same if one_field and kind(slot[j, i]) not in ("road_cross", "track_cross") else other).append(gap)
    assert len(same) > 1000 and len(other) > 100
    assert np.percentile(same, 99) < 2.0  # JPEG noise at most (the border is one 16 px JPEG block: none here)
    assert np.median(other) > 3 * np.median(same)


def high_frequency(rgb: np.ndarray) -> float:
    """RMS of the grey image less its 2 px Gaussian blur, relative to its mean: detail finer than ~4 px."""
    grey = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY).astype(np.float64)
    return float(np.sqrt(np.mean((grey - cv2.GaussianBlur(grey, (0, 0), 2.0)) ** 2)) / grey.mean())


@pytest.mark.slow
def test_the_site_renders_detail_at_10_m(tmp_path):
    from synthgen.config import RenderConfig
    from synthgen.dataset.reader import open_dataset
    from synthgen.job.run import render

    energy = {}
    for mesh in (SITE, DEMO_MESH):
        out = tmp_path / mesh.stem
        config = RenderConfig.of(
            mesh=str(mesh), n=3, out=str(out), altitude=(10.0, 10.0), tilt=0.0, width=160, height=120, device="cpu"
        )
        render(config, progress=False)
        energy[mesh.stem] = [high_frequency(s.rgb) for s in open_dataset(out).iter_samples()]
    # 160 x 120 px of the paper's camera at 10 m: 7.5 cm pixels, 3 per 29 cm texel of the old demo
    assert min(energy["demo_site"]) > 4 * max(energy["demo_terrain"]), energy


def test_the_view_shows_the_site_with_its_uvs():
    """``synthgen view`` draws the site textured: trimesh splits its vertices along the cells' UV seams, and
    every corner keeps the position and UV the OBJ gives it (Rerun's v from the top)."""
    from synthgen.commands.view import TEXTURE_PX, textured
    from synthgen.mesh.load import load_mesh

    shown = textured(load_mesh(SITE, "z"))
    assert shown is not None
    vertices, faces, texcoords, image = shown
    assert len(faces) == 20_000 and image.shape == (TEXTURE_PX, TEXTURE_PX, 3)
    v, vt, fv, ft = read_obj(SITE)
    ours = np.concatenate([v[fv].reshape(-1, 3), vt[ft].reshape(-1, 2)], axis=1)
    theirs = np.concatenate(
        [vertices[faces].reshape(-1, 3), np.stack([texcoords[:, 0], 1 - texcoords[:, 1]], 1)[faces].reshape(-1, 2)],
        axis=1,
    )
    key = lambda a: np.unique(np.round(a * [100, 100, 100, 1e5, 1e5]).astype(np.int64), axis=0)  # noqa: E731
    assert np.array_equal(key(ours), key(theirs))
    assert len(vertices) > len(v)  # split along the seams
