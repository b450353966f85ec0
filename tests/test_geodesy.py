"""synthgen.mesh.geodesy: WGS84 into a mesh's CRS and origin, checked against the Krueger series written in
tests/dji_photos.py (no pyproj), the CRS read from ODM's coords.txt, a .prj's WKT or --crs, and the
refusal of a flight that misses the mesh."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from synthgen.errors import SynthgenError
from synthgen.mesh.geodesy import (
    check_over_mesh,
    crs_of_mesh,
    footprint_distance_m,
    mesh_from_wgs84,
    true_north_grid_azimuth_deg,
    utm_epsg,
)
from synthgen.mesh.georef import find_sidecars
from synthgen.mesh.raycast import RayCaster
from tests.dji_photos import A_WGS84, F_WGS84, convergence_deg, utm

# An ESRI .prj, as ArcGIS, Pix4D and Metashape write it, by hand (not pyproj's).
UTM32N_PRJ = (
    'PROJCS["WGS_1984_UTM_Zone_32N",GEOGCS["GCS_WGS_1984",DATUM["D_WGS_1984",SPHEROID["WGS_1984",6378137.0,'
    '298.257223563]],PRIMEM["Greenwich",0.0],UNIT["Degree",0.0174532925199433]],PROJECTION["Transverse_Mercator"],'
    'PARAMETER["False_Easting",500000.0],PARAMETER["False_Northing",0.0],PARAMETER["Central_Meridian",9.0],'
    'PARAMETER["Scale_Factor",0.9996],PARAMETER["Latitude_Of_Origin",0.0],UNIT["Meter",1.0]]'
)
POINTS = [(48.137, 9.5, 512.3), (47.2, 7.05, 30.0), (54.9, 11.8, -12.5)]  # zone 32N, up to 2.8 deg off the meridian


def test_the_hand_series_on_the_central_meridian_is_k0_times_the_meridian_arc():
    # On the central meridian the easting is the false easting, the northing k0 times the meridian arc,
    # integrated here numerically from the ellipse's radius of curvature: a check of the series itself.
    e2 = F_WGS84 * (2 - F_WGS84)
    for lat in (0.0, 30.0, 50.0, 70.0):
        phi = np.linspace(0.0, np.radians(lat), 20001)
        rho = A_WGS84 * (1 - e2) / (1 - e2 * np.sin(phi) ** 2) ** 1.5
        arc = float(np.sum((rho[1:] + rho[:-1]) / 2 * np.diff(phi)))
        E, N = utm(lat, 9.0, 32)
        assert E == pytest.approx(500_000.0, abs=1e-6)
        assert N == pytest.approx(0.9996 * arc, abs=1e-4)


@pytest.mark.parametrize("lat, lon, alt", POINTS)
def test_wgs84_lands_within_a_millimetre_of_the_hand_series(lat, lon, alt):
    offset = np.array([465_000.0, 5_247_000.0, 7.0])
    got = mesh_from_wgs84(lat, lon, alt, "EPSG:32632", offset)
    E, N = utm(lat, lon, 32)
    np.testing.assert_allclose(got[0], [E - offset[0], N - offset[1], alt - 7.0], atol=1e-3, rtol=0)


def test_the_southern_hemisphere_and_a_prj_wkt():
    E, N = utm(-33.9, 18.4, 34, north=False)
    np.testing.assert_allclose(mesh_from_wgs84(-33.9, 18.4, 5.0, "EPSG:32734")[0], [E, N, 5.0], atol=1e-3, rtol=0)
    E, N = utm(48.137, 9.5, 32)
    np.testing.assert_allclose(mesh_from_wgs84(48.137, 9.5, 0.0, UTM32N_PRJ)[0], [E, N, 0.0], atol=1e-3, rtol=0)


def test_many_points_at_once_keep_their_order():
    lat, lon, alt = (np.array(c) for c in zip(*POINTS))
    got = mesh_from_wgs84(lat, lon, alt, "EPSG:32632")
    assert got.shape == (3, 3)
    for row, (la, lo, al) in zip(got, POINTS):
        np.testing.assert_allclose(row, [*utm(la, lo, 32), al], atol=1e-3, rtol=0)


@pytest.mark.parametrize("lat, lon, _", POINTS)
def test_true_north_on_the_grid_is_minus_the_meridian_convergence(lat, lon, _):
    got = true_north_grid_azimuth_deg(lat, lon, "EPSG:32632")[0]
    assert got == pytest.approx(-convergence_deg(lat, lon, 32), abs=1e-4)


def test_utm_lines_as_odm_writes_them():
    assert utm_epsg("WGS84 UTM 32N") == "EPSG:32632"
    assert utm_epsg("WGS84 UTM 33S") == "EPSG:32733"
    assert utm_epsg("WGS 84 / UTM zone 5N") == "EPSG:32605"
    assert utm_epsg("EPSG:2056") == "EPSG:2056"
    assert utm_epsg("NAD83 UTM 10N") is None
    assert utm_epsg("WGS84 UTM 61N") is None


def _mesh(tmp_path: Path, files: dict[str, str]) -> SimpleNamespace:
    for name, text in files.items():
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text(text)
    path = tmp_path / "odm_texturing" / "site.obj"
    path.parent.mkdir(parents=True, exist_ok=True)
    return SimpleNamespace(path=path, georef=find_sidecars(path))


def test_crs_from_odm_coords_txt(tmp_path):
    mesh = _mesh(tmp_path, {"odm_georeferencing/coords.txt": "WGS84 UTM 32N\n465000 5247000\n"})
    crs = crs_of_mesh(mesh, None)
    assert crs.crs == "EPSG:32632"
    np.testing.assert_array_equal(crs.offset_m, [465_000.0, 5_247_000.0, 0.0])
    assert "coords.txt" in crs.describe()


def test_crs_from_a_prj_with_a_pix4d_offset(tmp_path):
    mesh = _mesh(
        tmp_path, {"odm_texturing/site.prj": UTM32N_PRJ, "odm_texturing/site_offset.xyz": "465000 5247000 300"}
    )
    crs = crs_of_mesh(mesh, None)
    assert crs.crs == UTM32N_PRJ
    np.testing.assert_array_equal(crs.offset_m, [465_000.0, 5_247_000.0, 300.0])


def test_a_pretty_printed_prj_is_recorded_whole(tmp_path):
    """A .prj written over many lines (pyproj's pretty WKT, as GDAL can write it): the sidecar records the
    whole WKT, which pyproj reads back as the same CRS (it recorded only the first line before)."""
    import pyproj

    pretty = pyproj.CRS.from_epsg(32632).to_wkt(pretty=True)
    assert pretty.count("\n") > 5
    mesh = _mesh(tmp_path, {"odm_texturing/site.prj": pretty})
    (sidecar,) = [g for g in mesh.georef if g["kind"] == "prj"]
    assert "\n" not in sidecar["crs"]
    assert pyproj.CRS.from_wkt(sidecar["crs"]) == pyproj.CRS.from_epsg(32632)
    assert pyproj.CRS.from_user_input(crs_of_mesh(mesh, None).crs).to_epsg() == 32632


def test_crs_flag_and_offset_flag_win(tmp_path):
    mesh = _mesh(tmp_path, {"odm_georeferencing/coords.txt": "WGS84 UTM 32N\n465000 5247000\n"})
    crs = crs_of_mesh(mesh, "EPSG:25832", (1.0, 2.0))
    assert crs.crs == "EPSG:25832" and crs.offset_m.tolist() == [1.0, 2.0, 0.0]
    assert "--crs" in crs.source and "--crs-offset" in crs.source


def test_a_mesh_without_a_crs_or_with_a_bad_one_is_one_line(tmp_path):
    with pytest.raises(SynthgenError, match=r"names no CRS .*give --crs EPSG:XXXX") as e:
        crs_of_mesh(_mesh(tmp_path / "a", {}), None)
    assert "\n" not in str(e.value)
    with pytest.raises(SynthgenError, match="not projected"):
        crs_of_mesh(_mesh(tmp_path / "b", {}), "EPSG:4326")
    with pytest.raises(SynthgenError, match="pyproj cannot read CRS"):
        crs_of_mesh(_mesh(tmp_path / "c", {}), "EPSG:999999")
    with pytest.raises(SynthgenError, match="cannot read CRS line 'Lambert 93'"):
        crs_of_mesh(_mesh(tmp_path / "d", {"odm_georeferencing/coords.txt": "Lambert 93\n1 2\n"}), None)


def test_footprint_distance_by_hand():
    bounds = np.array([[0.0, 0.0, 5.0], [10.0, 20.0, 9.0]])
    xy = np.array([[5.0, 5.0], [13.0, 5.0], [-3.0, 24.0], [10.0, 20.0]])
    np.testing.assert_allclose(footprint_distance_m(xy, bounds), [0.0, 3.0, 5.0, 0.0])


def _plane(size: float = 100.0, z: float = 50.0) -> RayCaster:
    h = size / 2
    v = np.array([[-h, -h, z], [h, -h, z], [h, h, z], [-h, h, z]])
    return RayCaster(v, np.array([[0, 1, 2], [0, 2, 3]]))


def test_a_flight_off_the_mesh_is_refused_with_its_distance():
    caster = _plane()
    world = np.array([[1000.0 + 80.0, 1000.0, 90.0], [1000.0 + 250.0, 1000.0, 90.0]])  # mesh_offset 1000, 1000, 0
    with pytest.raises(
        SynthgenError, match=r"misses the mesh.*the nearest, a.JPG, is 30.0 m from the mesh's footprint"
    ):
        check_over_mesh(["a.JPG", "b.JPG"], world, caster, np.array([1000.0, 1000.0, 0.0]), "photo folder x")
    check_over_mesh(["a.JPG"], np.array([[1010.0, 990.0, 90.0]]), caster, np.array([1000.0, 1000.0, 0.0]), "x")


def test_a_flight_below_the_surface_is_refused_naming_the_datum():
    with pytest.raises(SynthgenError, match=r"12.0 m below the mesh's surface.*--altitude-offset"):
        check_over_mesh(["a.JPG"], np.array([[0.0, 0.0, 38.0]]), _plane(), np.zeros(3), "x")
