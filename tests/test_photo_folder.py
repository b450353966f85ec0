"""``--poses PHOTO_DIR``: drone JPEGs placed by their own EXIF GPS and DJI XMP gimbal angles, no SfM.

The photos are written here (tests/dji_photos.py: EXIF by piexif, XMP as DJI lays it out); positions are
checked against the Krueger series (no pyproj) minus coords.txt's origin, orientations against rotations
built by hand from each photo's heading, tilt and roll and the meridian convergence.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

from synthgen.errors import SynthgenError
from synthgen.mesh.load import load_mesh
from synthgen.mesh.raycast import RayCaster
from synthgen.poses.sfm import Placement, read_poses
from synthgen.poses.sfm.photos import R_enu_from_cam_dji_gimbal, dji_tags, read_tags, xmp_packet
from tests.conftest import (
    cli_in_process,
    grid_terrain,
    noise_texture,
    reference_depth,
    run_cli,
    wavy,
    write_textured_obj,
)
from tests.dji_photos import convergence_deg, utm, write_dji_jpeg

LAT0, LON0, ZONE = 48.137, 9.5, 32  # 0.5 deg east of zone 32's meridian: the grid is turned 0.37 deg
GROUND_M = 100.0  # the terrain's mean height in the mesh's file
E0, N0 = (round(v) for v in utm(LAT0, LON0, ZONE))  # coords.txt's origin
W, H = 64, 48


def latlon(east_m: float, north_m: float) -> tuple[float, float]:
    """A WGS84 point about (east, north) metres from the site's centre (only roughly: truth is utm() of it)."""
    return LAT0 + north_m / 111_200.0, LON0 + east_m / (111_200.0 * math.cos(math.radians(LAT0)))


def truth_position(lat: float, lon: float, alt: float) -> np.ndarray:
    E, N = utm(lat, lon, ZONE)
    return np.array([E - E0, N - N0, alt])


def axes(heading_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """(forward, right) on the grid of a compass heading: clockwise from true north, grid turned by convergence."""
    a = math.radians(heading_deg)
    return np.array([math.sin(a), math.cos(a), 0.0]), np.array([math.cos(a), -math.sin(a), 0.0])


def hand_R(yaw: float, pitch: float, roll: float, lat: float, lon: float) -> np.ndarray:
    """Columns x (image right), y (image down), z (optical axis) in the grid's east-north-up, by hand."""
    fwd, right = axes(yaw - convergence_deg(lat, lon, ZONE))
    up = np.array([0.0, 0.0, 1.0])
    p, r = math.radians(pitch), math.radians(roll)
    z = math.cos(p) * fwd + math.sin(p) * up  # pitch up positive: -90 looks straight down
    x0 = right  # before roll, the image's right stays horizontal
    y0 = np.cross(z, x0)
    x = math.cos(r) * x0 + math.sin(r) * y0  # roll positive: right side down (x tips towards image-down)
    y = np.cross(z, x)
    return np.column_stack([x, y, z])


def angle_deg(A: np.ndarray, B: np.ndarray) -> float:
    return math.degrees(math.acos(min(1.0, (np.trace(A.T @ B) - 1) / 2)))


def test_hand_rotations_of_the_dji_convention():
    east, north, up = np.eye(3)
    R = R_enu_from_cam_dji_gimbal(0.0, -90.0, 0.0)  # nadir, heading north: right east, image top north
    np.testing.assert_allclose(R, np.column_stack([east, -north, -up]), atol=1e-12)
    R = R_enu_from_cam_dji_gimbal(90.0, 0.0, 0.0)  # forward, heading east: right south, down down
    np.testing.assert_allclose(R, np.column_stack([-north, -up, east]), atol=1e-12)
    R = R_enu_from_cam_dji_gimbal(0.0, 0.0, 90.0)  # forward north, rolled right side down
    np.testing.assert_allclose(R, np.column_stack([-up, -east, north]), atol=1e-12)
    R = R_enu_from_cam_dji_gimbal(180.0, -30.0, 0.0)  # heading south, 30 deg below the horizon
    s, c = math.sin(math.radians(30)), math.cos(math.radians(30))
    np.testing.assert_allclose(R[:, 2], -c * north - s * up, atol=1e-12)
    np.testing.assert_allclose(R[:, 0], -east, atol=1e-12)
    for yaw, pitch, roll in [(12.3, -61.0, 4.0), (-152.4, -89.9, 0.0), (250.0, 10.0, -7.5)]:
        np.testing.assert_allclose(
            R_enu_from_cam_dji_gimbal(yaw, pitch, roll), hand_R(yaw, pitch, roll, LAT0, 9.0), atol=1e-12
        )


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    """A 200 m wavy terrain, ODM-style: odm_texturing/site.obj relative to odm_georeferencing/coords.txt."""
    root = tmp_path_factory.mktemp("site")
    (root / "odm_georeferencing").mkdir()
    (root / "odm_georeferencing" / "coords.txt").write_text(f"WGS84 UTM {ZONE}N\n{E0} {N0}\n")
    (root / "odm_texturing").mkdir()
    v, f = grid_terrain(200.0, 21, wavy)
    v[:, 2] += GROUND_M
    return write_textured_obj(root / "odm_texturing" / "site.obj", v, f, noise_texture(64))


SHOTS = [  # name, east, north (m from the centre), absolute altitude, relative altitude, gimbal yaw, pitch, roll
    ("DJI_0001.JPG", -20.0, 10.0, 160.0, 58.0, 0.0, -90.0, 0.0),
    ("DJI_0002.JPG", 5.0, -15.0, 158.5, 56.5, 90.0, -60.0, 2.0),
    ("DJI_0003.JPG", 25.0, 20.0, 161.25, 59.25, -152.4, -89.9, -1.5),
]


def write_flight(folder: Path, shots=SHOTS, **kw) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(0)
    for name, e, n, alt, rel, yaw, pitch, roll in shots:
        lat, lon = latlon(e, n)
        rgb = rng.integers(0, 255, (H, W, 3), dtype=np.uint8)
        write_dji_jpeg(folder / name, lat, lon, alt, (yaw, pitch, roll), rel, (W, H), rgb=rgb, **kw)
    return folder


def placement(site: Path, **kw) -> Placement:
    mesh = load_mesh(site)
    return Placement(mesh, RayCaster(mesh.vertices, mesh.faces), mesh.offset, report=False, **kw)


def test_the_written_tags_read_back(tmp_path):
    path = write_dji_jpeg(tmp_path / "a.jpg", -33.5, -70.25, 512.5, (-152.4, -89.9, 0.0), 60.2)
    tags = read_tags(path)
    assert tags.lat_deg == pytest.approx(-33.5, abs=1e-10) and tags.lon_deg == pytest.approx(-70.25, abs=1e-10)
    assert tags.gps_altitude_m == 512.5 and tags.focal_35mm == 24 and (tags.width, tags.height) == (64, 48)
    assert tags.dji["GimbalYawDegree"] == -152.4 and tags.dji["RelativeAltitude"] == 60.2
    assert tags.dji["FlightPitchDegree"] == -4.1
    assert b"drone-dji:GimbalPitchDegree" in (xmp_packet(path.read_bytes()) or b"")
    # the same properties written as elements, not attributes, read the same
    packet = (
        b'<x:xmpmeta xmlns:x="adobe:ns:meta/"><rdf:RDF xmlns:rdf="http://www.w3.org/1999/02/22-rdf-syntax-ns#">'
        b'<rdf:Description xmlns:drone-dji="http://www.dji.com/drone-dji/1.0/">'
        b"<drone-dji:GimbalYawDegree>+45.5</drone-dji:GimbalYawDegree></rdf:Description></rdf:RDF></x:xmpmeta>"
    )
    assert dji_tags(packet) == {"GimbalYawDegree": 45.5}
    low = read_tags(write_dji_jpeg(tmp_path / "b.jpg", 31.5, 35.5, -430.5))  # below sea level: GPSAltitudeRef 1
    assert low.gps_altitude_m == -430.5 and low.lat_deg == pytest.approx(31.5, abs=1e-10)


def test_without_pyproj_the_error_is_one_line(site, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "pyproj", None)  # import pyproj raises ImportError
    with pytest.raises(SynthgenError, match=r"needs pyproj: pip install 'synthgen\[geo\]'"):
        read_poses(write_flight(tmp_path / "photos"), placement=placement(site))


def test_each_photo_is_a_shot_at_its_gps_position_and_gimbal_attitude(site, tmp_path):
    folder = write_flight(tmp_path / "photos")
    rec = read_poses(folder, placement=placement(site))
    assert [s.name for s in rec.shots] == [s[0] for s in SHOTS]
    for shot, (name, e, n, alt, _, yaw, pitch, roll) in zip(rec.shots, SHOTS):
        lat, lon = latlon(e, n)
        np.testing.assert_allclose(shot.T_world_from_cam[:3, 3], truth_position(lat, lon, alt), atol=1e-3, rtol=0)
        assert angle_deg(shot.T_world_from_cam[:3, :3], hand_R(yaw, pitch, roll, lat, lon)) < 0.01
        assert shot.image == folder / name
        f = 24 / math.hypot(36, 24) * math.hypot(W, H)  # 35 mm equivalent over the diagonal
        intr = shot.intrinsics
        assert (intr.width, intr.height, intr.fx, intr.fy) == (W, H, pytest.approx(f), pytest.approx(f))
        assert (intr.cx, intr.cy) == ((W - 1) / 2, (H - 1) / 2) and intr.is_pinhole


def test_relative_altitudes_start_at_the_surface_below_the_first_photo_plus_the_offset(site, tmp_path):
    folder = write_flight(tmp_path / "photos")
    rec = read_poses(folder, placement=placement(site, altitude_reference="relative", altitude_offset_m=1.5))
    lat, lon = latlon(SHOTS[0][1], SHOTS[0][2])
    first = truth_position(lat, lon, 0.0)
    mesh = trimesh.load(str(site), force="mesh", process=False)  # the surface by trimesh's own caster
    hit, _, _ = mesh.ray.intersects_location([[first[0], first[1], 1000.0]], [[0.0, 0.0, -1.0]], multiple_hits=False)
    home = float(hit[0, 2])
    for shot, (_, e, n, _, rel, *_) in zip(rec.shots, SHOTS):
        lat, lon = latlon(e, n)
        np.testing.assert_allclose(
            shot.T_world_from_cam[:3, 3], truth_position(lat, lon, home + rel + 1.5), atol=1e-3, rtol=0
        )
    # a height origin (Pix4D's offset.xyz, --crs-offset E N H) moves absolute altitudes, not relative ones
    lifted = read_poses(folder, placement=placement(site, altitude_reference="relative", crs_offset=(E0, N0, 40.0)))
    assert lifted.shots[1].T_world_from_cam[2, 3] == pytest.approx(rec.shots[1].T_world_from_cam[2, 3] - 1.5, abs=1e-9)


def test_the_altitude_offset_and_the_crs_flags_move_the_flight(site, tmp_path):
    folder = write_flight(tmp_path / "photos")
    moved = read_poses(folder, placement=placement(site, altitude_offset_m=-2.0, crs_offset=(E0 + 3.0, N0, 0.0)))
    lat, lon = latlon(SHOTS[0][1], SHOTS[0][2])
    expected = truth_position(lat, lon, SHOTS[0][3] - 2.0) - [3.0, 0.0, 0.0]
    np.testing.assert_allclose(moved.shots[0].T_world_from_cam[:3, 3], expected, atol=1e-3, rtol=0)


def _one_line(exc: pytest.ExceptionInfo) -> str:
    assert "\n" not in str(exc.value)
    return str(exc.value)


def test_a_photo_without_gps_is_refused_naming_it(site, tmp_path):
    folder = write_flight(tmp_path / "photos")
    write_dji_jpeg(folder / "DJI_0004.JPG", None, None, None, (0.0, -90.0, 0.0), size=(W, H))
    with pytest.raises(SynthgenError) as e:
        read_poses(folder, placement=placement(site))
    assert "photo DJI_0004.JPG" in _one_line(e) and "no GPS position (EXIF GPSLatitude)" in str(e.value)


def test_a_photo_without_gimbal_angles_or_altitude_is_refused(site, tmp_path):
    folder = write_flight(tmp_path / "a")
    lat, lon = latlon(0, 0)
    write_dji_jpeg(folder / "DJI_0004.JPG", lat, lon, 150.0, None, size=(W, H))
    with pytest.raises(SynthgenError, match=r"DJI_0004.JPG .* no gimbal angles \(XMP drone-dji:GimbalYawDegree"):
        read_poses(folder, placement=placement(site))
    with pytest.raises(SynthgenError, match=r"no relative altitude \(XMP drone-dji:RelativeAltitude\)"):
        read_poses(folder, placement=placement(site, altitude_reference="relative"))


def test_a_folder_without_photos_is_refused(site, tmp_path):
    (tmp_path / "empty").mkdir()
    (tmp_path / "empty" / "notes.txt").write_text("no photos here")
    with pytest.raises(SynthgenError) as e:
        read_poses(tmp_path / "empty", placement=placement(site))
    assert "holding none of" in _one_line(e) and "a folder of drone photos (*.jpg with EXIF GPS" in str(e.value)


def test_a_flight_off_the_mesh_is_refused_with_its_distance(site, tmp_path):
    far = [(n, e + 1000.0, no, a, r, y, p, ro) for n, e, no, a, r, y, p, ro in SHOTS]
    folder = write_flight(tmp_path / "photos", far)
    with pytest.raises(SynthgenError) as e:
        read_poses(folder, placement=placement(site))
    message = _one_line(e)
    lat, lon = latlon(far[0][1], far[0][2])
    distance = truth_position(lat, lon, 0.0)[0] - 100.0  # the footprint ends at x = 100
    assert "misses the mesh" in message and f"DJI_0001.JPG, is {distance:.1f} m from the mesh's footprint" in message


def test_a_flight_below_the_surface_names_the_datum(site, tmp_path):
    folder = write_flight(tmp_path / "photos")
    with pytest.raises(SynthgenError, match=r"below the mesh's surface .*--altitude-offset"):
        read_poses(folder, placement=placement(site, altitude_offset_m=-100.0))


def test_placement_flags_with_another_source_are_refused(site, tmp_path):
    (tmp_path / "poses.csv").write_text("image,width,height\n")
    with pytest.raises(SynthgenError, match=r"--crs, --altitude-offset place a photo folder's GPS positions"):
        read_poses(tmp_path / "poses.csv", placement=placement(site, crs="EPSG:32632", altitude_offset_m=1.0))


def test_the_command_line_refuses_bad_folders_and_writes_nothing(site, tmp_path):
    no_gps = write_flight(tmp_path / "no_gps")
    write_dji_jpeg(no_gps / "DJI_0009.JPG", None, None, None, size=(W, H))
    empty = tmp_path / "empty"
    empty.mkdir()
    far = write_flight(tmp_path / "far", [(n, e, no + 5000.0, a, r, y, p, ro) for n, e, no, a, r, y, p, ro in SHOTS])
    for folder, expected in [(no_gps, "no GPS position"), (empty, "holding none of"), (far, "misses the mesh")]:
        out = tmp_path / f"out_{folder.name}"
        done = cli_in_process(
            "render", "--mesh", str(site), "--poses", str(folder), "--out", str(out), "--device", "cpu"
        )
        assert done.returncode != 0
        errors = [ln for ln in done.stderr.splitlines() if ln.startswith("synthgen: error:")]
        assert len(errors) == 1 and expected in errors[0], done.stderr
        assert not out.exists()


@pytest.mark.slow
def test_a_photo_folder_renders_a_twin_at_the_photos_poses(site, tmp_path):
    folder = write_flight(tmp_path / "photos")
    out = tmp_path / "twin"
    done = run_cli(
        "render", "--mesh", str(site), "--poses", str(folder), "--out", str(out), "--device", "cpu", "--quiet"
    )
    assert done.returncode == 0, done.stderr
    from synthgen.dataset.reader import open_dataset

    ds = open_dataset(out)
    assert ds.manifest["kind"] == "twin" and len(ds) == len(SHOTS)
    for s, (name, e, n, alt, _, yaw, pitch, roll) in zip(ds.iter_samples(), SHOTS):
        lat, lon = latlon(e, n)
        meta = json.loads(json.dumps(s.meta))
        assert meta["photo"] == name
        np.testing.assert_allclose(s.T_world_from_cam[:3, 3], truth_position(lat, lon, alt), atol=1e-3, rtol=0)
        assert angle_deg(s.T_world_from_cam[:3, :3], hand_R(yaw, pitch, roll, lat, lon)) < 0.01
        assert s.photo is not None and s.photo.shape == (H, W, 3)
        ref = reference_depth(site, s.K, s.T_world_from_cam, W, H)
        both = np.isfinite(ref) & (s.depth > 0)
        assert both.mean() > 0.9
        assert np.median(np.abs(s.depth[both] - ref[both])) < 1e-3


def test_a_mesh_in_absolute_utm_with_a_prj_takes_the_photos_in_utm(tmp_path):
    """No origin: the file holds whole UTM coordinates (recentred on loading), its CRS in an ESRI .prj."""
    from tests.test_geodesy import UTM32N_PRJ

    v, f = grid_terrain(200.0, 11, wavy)
    v += [E0, N0, GROUND_M]
    mesh_path = write_textured_obj(tmp_path / "utm.obj", v, f, noise_texture(16))
    mesh_path.with_suffix(".prj").write_text(UTM32N_PRJ)
    folder = write_flight(tmp_path / "photos")
    rec = read_poses(folder, placement=placement(mesh_path))
    assert load_mesh(mesh_path).offset.any()  # recentred: world = local + offset
    for shot, (_, e, n, alt, *_) in zip(rec.shots, SHOTS):
        lat, lon = latlon(e, n)
        np.testing.assert_allclose(
            shot.T_world_from_cam[:3, 3], truth_position(lat, lon, alt) + [E0, N0, 0], atol=1e-3, rtol=0
        )


def test_a_dry_run_maps_a_photo_folder(site, tmp_path):
    folder = write_flight(tmp_path / "photos")
    png = tmp_path / "map.png"
    done = cli_in_process(
        "render",
        "--mesh",
        str(site),
        "--poses",
        str(folder),
        "--out",
        str(tmp_path / "o"),
        "--dry-run",
        "--png",
        str(png),
        "--altitude-offset",
        "0.5",
    )
    assert done.returncode == 0, done.stderr
    assert png.is_file() and "3 photos placed by GPS in EPSG:32632" in done.stderr


def test_placement_settings_are_checked_and_recorded_only_when_given(tmp_path):
    from synthgen.config import RenderConfig, load_yaml, make_config

    with pytest.raises(SynthgenError, match=r"--crs, --altitude-offset place a photo folder's GPS .*--poses PHOTO_DIR"):
        make_config({"mesh": "m.obj", "n": 3, "out": "o", "crs": "EPSG:32632", "altitude_offset": 2.0})
    with pytest.raises(SynthgenError, match="--altitude-reference must be one of absolute, relative"):
        make_config({"mesh": "m.obj", "out": "o", "poses": "p", "altitude_reference": "amsl"})
    with pytest.raises(SynthgenError, match=r"--crs-offset takes E N \[H\]"):
        make_config({"mesh": "m.obj", "out": "o", "poses": "p", "crs_offset": (1.0,)})
    (tmp_path / "c.yaml").write_text("crs: EPSG:32632\ncrs-offset: [465000, 5247000]\naltitude_reference: relative\n")
    config = make_config({"mesh": "m.obj", "out": "o", "poses": "p", **load_yaml(tmp_path / "c.yaml")})
    record = config.dataset_settings()
    assert record["crs"] == "EPSG:32632" and record["crs_offset"] == [465000, 5247000]
    assert record["altitude_reference"] == "relative" and "altitude_offset" not in record
    plain = RenderConfig.of(mesh="m.obj", n=0, out="o", poses="p").dataset_settings()
    assert not {"crs", "crs_offset", "altitude_reference", "altitude_offset"} & set(plain)


def test_focal_length_from_the_focal_plane_resolution_and_a_broken_xmp_packet():
    from synthgen.poses.sfm.photos import PhotoTags, focal_px

    # 8.8 mm at 1 px per 2.41 um (FocalPlaneXResolution 4150.6 px/cm = 415.06 px/mm): fx = 3652.5 px
    tags = PhotoTags(Path("a.jpg"), 5472, 3648, 1.0, 2.0, 3.0, 8.8, None, 415.06, {})
    assert focal_px(tags) == pytest.approx(8.8 * 415.06)
    with pytest.raises(SynthgenError, match=r"photo a.jpg has no focal length .*FocalLengthIn35mmFilm"):
        focal_px(PhotoTags(Path("a.jpg"), 64, 48, 1.0, 2.0, 3.0, 8.8, None, None, {}))
    assert dji_tags(b'<x:xmpmeta drone-dji:GimbalYawDegree="+1.5" drone-dji:Note="x" <broken') == {
        "GimbalYawDegree": 1.5
    }
