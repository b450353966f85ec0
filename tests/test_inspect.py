"""``synthgen inspect``: its figures checked against what the test mesh is by construction."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from synthgen.camera.model import Intrinsics
from synthgen.commands.footprint import reach_per_metre
from tests.conftest import cli_in_process, grid_terrain, noise_texture, write_textured_obj

UTM = np.array([466123.37, 5160456.81, 1500.0])


@pytest.fixture(autouse=True)
def _cache(tmp_path, monkeypatch):
    monkeypatch.setenv("SYNTHGEN_CACHE", str(tmp_path / "cache"))


def test_reach_of_the_paper_camera():
    intr = Intrinsics(640, 480, 533.84, 533.84, 319.5, 239.5)
    # Nadir: half the image diagonal over the focal length.
    assert reach_per_metre(intr, 0.0) == pytest.approx(np.hypot(319.5, 239.5) / 533.84)
    assert reach_per_metre(intr, 22.5) > reach_per_metre(intr, 0.0)


def test_inspect_60m_patch_reports_what_fits(tmp_path):
    v, f = grid_terrain(60.0, 61, hole=(10.0, 10.0, 2.0))  # flat, 1 m grid, a 4 x 4 m hole
    path = write_textured_obj(tmp_path / "patch.obj", v + UTM, f, noise_texture(32))
    (tmp_path / "patch.mtl").write_text("newmtl m\nmap_Kd lost.png\n")
    png = tmp_path / "map.png"
    r = cli_in_process("inspect", "--mesh", str(path), "--json", "--png", str(png), "--clean")
    assert r.returncode == 0, r.stderr
    rep = json.loads(r.stdout)
    assert (rep["vertices"], rep["faces"]) == (
        61 * 61 - 9,
        2 * 60 * 60 - 32,
    )  # the 9 vertices inside the hole are unused
    assert rep["textures_missing"] == ["lost.png"] and "lost.png" in r.stderr  # reported and warned
    np.testing.assert_allclose(rep["bounds_min"], UTM + [-30, -30, 0], atol=1e-6)
    assert rep["offset"] == [466123.0, 5160457.0, 1500.0]
    assert rep["footprint_area_m2"] == pytest.approx(3600 - 16, rel=0.01)
    assert rep["hole_fraction"] == pytest.approx(16 / 3600, rel=0.1)
    # The largest disc avoiding the hole (x, y in [8, 12]) and the edges: centre (c, c) on the diagonal
    # away from the hole, touching two edges and the hole's corner: 30 + c = sqrt(2) (8 - c).
    c = (8 * np.sqrt(2) - 30) / (1 + np.sqrt(2))
    intr = Intrinsics(640, 480, 4.1439 / 4.968 * 640, 4.1439 / 3.726 * 480, 319.5, 239.5)
    nadir = rep["max_full_view_altitude_m"]["nadir"]
    assert nadir == pytest.approx((30 + c) / reach_per_metre(intr, 0.0), rel=0.02)
    assert rep["max_full_view_altitude_m"]["tilt_22.5"] < nadir
    assert rep["cleaning"] == {"vertices_removed": 0, "faces_removed": 0}
    image = cv2.imread(str(png))
    assert image is not None and image.shape[0] > 200


def test_inspect_text_warns_when_the_default_altitude_cannot_fit(tmp_path):
    v, f = grid_terrain(60.0, 31)
    path = write_textured_obj(tmp_path / "p.obj", v, f, noise_texture(32))
    r = cli_in_process("inspect", "--mesh", str(path))
    assert r.returncode == 0, r.stderr
    # No hole: the disc is the inscribed one, radius 30 m (less half a grid cell).
    expected = 30.0 / (np.hypot(319.5, 239.5) / (4.1439 / 4.968 * 640))
    line = next(ln for ln in r.stdout.splitlines() if ln.startswith("full view"))
    nadir = float(line.split("fits up to ")[1].split(" m")[0])
    assert nadir == pytest.approx(expected, rel=0.01)
    assert "lower --altitude MAX" in r.stdout
    bad = cli_in_process("inspect", "--mesh", str(tmp_path / "none.obj"))
    assert bad.returncode == 1 and bad.stderr.startswith("synthgen: error:") and "Traceback" not in bad.stderr


def test_inspect_takes_the_mesh_as_its_argument(tmp_path):
    """``synthgen inspect MESH``, as a newcomer types it, reports as ``--mesh MESH`` does; no mesh, or two
    different ones, is one line."""
    from tests.conftest import cli_in_process

    v, f = grid_terrain(60.0, 31)
    path = write_textured_obj(tmp_path / "p.obj", v, f, noise_texture(32))
    plain = cli_in_process("inspect", str(path), "--json")
    assert plain.returncode == 0, plain.stderr
    assert plain.stdout == cli_in_process("inspect", "--mesh", str(path), "--json").stdout
    assert cli_in_process("inspect", str(path), "--mesh", str(path), "--json").stdout == plain.stdout
    for args in ((), (str(path), "--mesh", str(tmp_path / "q.obj"))):
        bad = cli_in_process("inspect", *args)
        assert bad.returncode == 1 and "inspect takes one mesh" in bad.stderr, bad.stderr
        assert bad.stderr.count("\n") == 1
