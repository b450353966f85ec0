"""The LiDAR model against independent computations: trimesh's exact (non-Embree) caster along beams
built here from Ouster's documented formula, Ouster metadata files written here in both documented
layouts, OpenCV's projection, and poses interpolated here for a swept scan."""

from __future__ import annotations

import dataclasses
import json
import math

import cv2
import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation, Slerp

from synthgen.camera.model import Distortion, Intrinsics
from synthgen.errors import SynthgenError
from synthgen.mesh.raycast import RayCaster
from synthgen.sensors import lidar
from tests.conftest import grid_terrain, wavy

# 16 beams of an OS1-16 (gen 1) as its metadata lists them, top beam first; azimuth offsets in degrees.
ALTITUDE_16 = [16.37, 14.2, 12.06, 9.96, 7.87, 5.78, 3.7, 1.63]
ALTITUDE_16 += [-0.45, -2.53, -4.61, -6.7, -8.79, -10.89, -13.01, -15.16]
AZIMUTH_16 = [0.93, 0.94, 0.94, 0.96, 0.97, 0.98, 1.0, 1.02, 1.04, 1.06, 1.08, 1.1, 1.12, 1.15, 1.2, 1.23]


@pytest.fixture(scope="module")
def terrain() -> tuple[np.ndarray, np.ndarray]:
    return grid_terrain(200.0, 41, wavy)


def reference_caster(terrain) -> trimesh.ray.ray_triangle.RayMeshIntersector:
    return trimesh.ray.ray_triangle.RayMeshIntersector(trimesh.Trimesh(*terrain, process=False))


def ouster_beam(alt_deg: float, az_deg: float, m: int, W: int, n_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """(origin, unit direction) of beam (altitude, azimuth) in measurement column m, from the manual's
    "Lidar Range to XYZ": x = (r - n) cos(te + ta) cos(phi) + n cos(te), ..., z = (r - n) sin(phi)."""
    te = 2 * math.pi * (1 - m / W)
    ta = -2 * math.pi * az_deg / 360
    phi = 2 * math.pi * alt_deg / 360
    n = n_mm / 1000
    origin = np.array([n * math.cos(te), n * math.sin(te), 0.0])
    direction = np.array([math.cos(te + ta) * math.cos(phi), math.sin(te + ta) * math.cos(phi), math.sin(phi)])
    return origin, direction


def sideways(height: float) -> np.ndarray:
    """A LiDAR 'height' m above the grid's centre, spin axis horizontal (z_lidar = world x), tilted 20 deg."""
    R = Rotation.from_euler("y", 90, degrees=True) * Rotation.from_euler("x", 20, degrees=True)
    T = np.eye(4)
    T[:3, :3] = R.as_matrix()
    T[:3, 3] = [3.0, -2.0, height]
    return T


def reference_ranges(caster, model, T_world_from_lidar_of_col, rings, cols):
    """Ranges along the beams (ring, column) cast by trimesh's exact caster (NaN: no hit), and the hits'
    incidence cosines."""
    W = model.columns
    origins, dirs = [], []
    for i, m in zip(rings, cols):
        o, d = ouster_beam(model.altitude_deg[i], model.azimuth_deg[i], m, W, model.lidar_origin_to_beam_origin_mm)
        T = T_world_from_lidar_of_col(m)
        origins.append(T[:3, :3] @ o + T[:3, 3])
        dirs.append(T[:3, :3] @ d)
    origins, dirs = np.array(origins), np.array(dirs)
    loc, ray, tri = caster.intersects_location(origins, dirs, multiple_hits=False)
    r = np.full(len(rings), np.nan)
    cos_i = np.full(len(rings), np.nan)
    r[ray] = np.linalg.norm(loc - origins[ray], axis=1) + model.lidar_origin_to_beam_origin_mm / 1000
    cos_i[ray] = np.abs(np.einsum("ij,ij->i", caster.mesh.face_normals[tri], dirs[ray]))
    return r, cos_i


def small_ouster(**kw) -> lidar.LidarModel:
    return dataclasses.replace(
        lidar.PRESETS["os1-64"], name="test", altitude_deg=tuple(ALTITUDE_16), azimuth_deg=tuple(AZIMUTH_16), **kw
    )


def test_every_point_is_the_first_hit_along_its_beam(terrain):
    model = small_ouster(columns=256, max_range_m=60.0, grazing_dropout_deg=80.0)
    T = sideways(20.0)
    points = lidar.scan(model, RayCaster(*terrain), T, rng=None)
    assert points.dtype == np.float32 and points.shape[1] == 7 and len(points) > 500
    W, rate = model.columns, model.scan_rate_hz
    cols = np.rint(points[:, 6] * W * rate).astype(int)
    rings = points[:, 5].astype(int)
    np.testing.assert_allclose(points[:, 6], cols / (W * rate), atol=1e-7)
    ref, _ = reference_ranges(reference_caster(terrain), model, lambda m: T, rings, cols)
    np.testing.assert_allclose(points[:, 3], ref, atol=1e-3)
    # x y z: the point at that range along the documented beam
    for k in range(0, len(points), 97):
        n_mm = model.lidar_origin_to_beam_origin_mm
        o, d = ouster_beam(ALTITUDE_16[rings[k]], AZIMUTH_16[rings[k]], cols[k], W, n_mm)
        want = o + (points[k, 3] - n_mm / 1000) * d
        np.testing.assert_allclose(points[k, :3], want, atol=1e-4)
    assert (points[:, 4] >= math.cos(math.radians(80)) - 1e-6).all() and (points[:, 4] <= 1 + 1e-6).all()


def test_no_beam_is_missed_and_dropouts_follow_the_limits(terrain):
    """Every beam of a sample: a point where the exact caster hits within the range limits below the
    grazing angle, none elsewhere."""
    model = small_ouster(columns=128, max_range_m=45.0, grazing_dropout_deg=75.0)
    T = sideways(15.0)
    points = lidar.scan(model, RayCaster(*terrain), T, rng=None)
    got = {(int(r), int(round(t * model.columns * model.scan_rate_hz))) for r, t in points[:, 5:7]}
    rings, cols = np.meshgrid(np.arange(16), np.arange(0, 128, 3))
    ref, cos_i = reference_ranges(reference_caster(terrain), model, lambda m: T, rings.ravel(), cols.ravel())
    with np.errstate(invalid="ignore"):
        expected = (ref >= model.min_range_m) & (ref <= model.max_range_m) & (cos_i >= math.cos(math.radians(75)))
    clear = ~np.isclose(cos_i, math.cos(math.radians(75)), atol=1e-6) & ~np.isclose(ref, 45.0, atol=1e-3)
    for r, c, e, ok in zip(rings.ravel(), cols.ravel(), expected, clear):
        if ok:
            assert ((int(r), int(c)) in got) == bool(e), (r, c)
    assert expected.sum() > 50 and (~expected & np.isfinite(ref)).sum() > 10  # both kinds of beams occur


def test_range_noise_is_gaussian_of_the_models_sigma(terrain):
    model = small_ouster(columns=512, range_noise_m=0.05)
    caster = RayCaster(*terrain)
    clean = lidar.scan(model, caster, sideways(20.0), rng=None)
    noisy = lidar.scan(model, caster, sideways(20.0), rng=np.random.default_rng(3))
    assert len(clean) == len(noisy)
    err = noisy[:, 3].astype(np.float64) - clean[:, 3]
    assert abs(err.mean()) < 0.005 and 0.045 < err.std() < 0.055
    # the point moves along its beam: its distance from the beam's origin grows by the noise
    shift = np.linalg.norm(noisy[:, :3].astype(np.float64) - clean[:, :3], axis=1)
    np.testing.assert_allclose(shift, np.abs(err), atol=2e-4)


def _legacy_metadata() -> dict:
    """The flat layout of firmware 1.x metadata (what ouster_example's sensor_info JSON held)."""
    return {
        "hostname": "os1-991900123456.local",
        "prod_line": "OS-1-16",
        "prod_sn": "991900123456",
        "build_rev": "v1.13.0",
        "lidar_mode": "2048x10",
        "timestamp_mode": "TIME_FROM_INTERNAL_OSC",
        "beam_altitude_angles": ALTITUDE_16,
        "beam_azimuth_angles": AZIMUTH_16,
        "imu_to_sensor_transform": [1, 0, 0, 6.253, 0, 1, 0, -11.775, 0, 0, 1, 7.645, 0, 0, 0, 1],
        "lidar_to_sensor_transform": [-1, 0, 0, 0, 0, -1, 0, 0, 0, 0, 1, 36.18, 0, 0, 0, 1],
        "lidar_origin_to_beam_origin_mm": 12.163,
    }


def _nested_metadata() -> dict:
    """The nested layout of firmware 2.x and later (beam_intrinsics, config_params, sensor_info)."""
    return {
        "beam_intrinsics": {
            "beam_altitude_angles": ALTITUDE_16,
            "beam_azimuth_angles": AZIMUTH_16,
            "beam_to_lidar_transform": [1, 0, 0, 12.163, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1],
            "lidar_origin_to_beam_origin_mm": 12.163,
        },
        "config_params": {"lidar_mode": "2048x10", "udp_port_lidar": 7502},
        "sensor_info": {"prod_line": "OS-1-16", "prod_sn": "991900123456"},
        "lidar_data_format": {"columns_per_frame": 2048, "pixels_per_column": 16},
    }


@pytest.mark.parametrize("layout", [_legacy_metadata, _nested_metadata])
def test_an_ouster_metadata_file_gives_its_documented_beams(tmp_path, layout):
    path = tmp_path / "meta.json"
    path.write_text(json.dumps(layout(), indent=4))
    model = lidar.load_model(path)
    assert (model.columns, model.scan_rate_hz, model.beams) == (2048, 10.0, 16)
    assert model.lidar_origin_to_beam_origin_mm == 12.163
    b = lidar.beams(model)
    r = 25.0  # metres: the point at this range, by the manual's formula and by the model's beams
    for m, i in [(0, 0), (1, 15), (511, 7), (1024, 3), (2047, 12)]:
        o, d = ouster_beam(ALTITUDE_16[i], AZIMUTH_16[i], m, 2048, 12.163)
        k = m * 16 + i
        np.testing.assert_allclose(b.origins[k] + (r - 0.012163) * b.directions[k], o + (r - 0.012163) * d, atol=1e-9)
        assert b.ring[k] == i and b.t_s[k] == pytest.approx(m / (2048 * 10))


def test_metadata_without_the_beam_origin_takes_ousters_default_for_its_line(tmp_path):
    data = _nested_metadata()
    del data["beam_intrinsics"]["lidar_origin_to_beam_origin_mm"]
    data["sensor_info"]["prod_line"] = "OS-0-128"
    path = tmp_path / "os0.json"
    path.write_text(json.dumps(data))
    model = lidar.load_model(path)
    assert model.lidar_origin_to_beam_origin_mm == 27.67 and model.max_range_m == lidar.PRESETS["os0-128"].max_range_m


def test_project_matches_opencv_through_a_radtan_lens():
    cam = Intrinsics(640, 480, 520.0, 515.0, 322.0, 238.0, distortion=Distortion("radtan", (-0.21, 0.05, 1e-3, -5e-4)))
    rng = np.random.default_rng(0)
    points = np.column_stack([rng.uniform(2, 30, 2000), rng.uniform(-15, 15, 2000), rng.uniform(-12, 12, 2000)])
    R = Rotation.from_euler("xyz", [3, -4, 2], degrees=True).as_matrix() @ lidar.T_CAM_FROM_LIDAR[:3, :3]
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, [0.05, -0.02, 0.1]
    uvz = lidar.project(points, cam, T)
    rvec, _ = cv2.Rodrigues(R)
    D = np.array([-0.21, 0.05, 1e-3, -5e-4])
    uv_cv, _ = cv2.projectPoints(points.reshape(-1, 1, 3), rvec, T[:3, 3], cam.K, D)
    uv_cv = uv_cv.reshape(-1, 2)
    z = (points @ R.T + T[:3, 3])[:, 2]
    inside = (z > 0) & (np.rint(uv_cv) >= 0).all(1) & (np.rint(uv_cv[:, 0]) < 640) & (np.rint(uv_cv[:, 1]) < 480)
    assert inside.sum() > 300 and (~inside).sum() > 100
    np.testing.assert_array_equal(np.isfinite(uvz[:, 0]), inside)
    np.testing.assert_allclose(uvz[inside, :2], uv_cv[inside], atol=1e-6)
    np.testing.assert_allclose(uvz[inside, 2], z[inside], atol=1e-9)
    depth = lidar.sparse_depth(points, cam, T)
    assert depth.shape == (480, 640) and 0 < np.count_nonzero(depth) <= inside.sum()
    u, v = np.rint(uv_cv[inside]).astype(int).T
    assert np.all(depth[v, u] <= z[inside] + 1e-5)


def test_a_swept_scan_casts_each_column_from_its_own_pose(terrain):
    """The sensor flies 20 m/s and yaws during the scan: each column's range is the exact cast from the
    pose interpolated (here, by scipy's Slerp and linear position) at the column's time."""
    model = small_ouster(columns=128, max_range_m=80.0)
    T0, T1 = sideways(20.0), sideways(20.0)
    T1[:3, 3] += [2.0, 0.5, -0.3]  # 0.1 s later
    T1[:3, :3] = Rotation.from_euler("z", 8, degrees=True).as_matrix() @ T1[:3, :3]
    slerp = Slerp([0.0, 0.1], Rotation.from_matrix([T0[:3, :3], T1[:3, :3]]))

    def pose(t: np.ndarray) -> np.ndarray:
        T = np.tile(np.eye(4), (len(t), 1, 1))
        T[:, :3, :3] = slerp(t).as_matrix()
        T[:, :3, 3] = T0[:3, 3] + (t / 0.1)[:, None] * (T1[:3, 3] - T0[:3, 3])
        return T

    caster = RayCaster(*terrain)
    swept = lidar.scan(model, caster, pose, rng=None)
    W, rate = model.columns, model.scan_rate_hz
    cols = np.rint(swept[:, 6] * W * rate).astype(int)
    rings = swept[:, 5].astype(int)
    ref, _ = reference_ranges(
        reference_caster(terrain), model, lambda m: pose(np.array([m / (W * rate)]))[0], rings, cols
    )
    np.testing.assert_allclose(swept[:, 3], ref, atol=1e-3)
    static = lidar.scan(model, caster, T0, rng=None)  # the motion shows: the same beams read other ranges
    both = {(int(r), int(round(t * W * rate))): rr for r, t, rr in static[:, [5, 6, 3]]}
    moved = [abs(rr - both[k]) for k, rr in zip(zip(rings, cols), swept[:, 3]) if k in both]
    assert np.max(moved) > 0.5


def test_presets_and_the_rosette():
    for name, model in lidar.PRESETS.items():
        assert lidar.load_model(name.upper()) is model
        b = lidar.beams(model)
        np.testing.assert_allclose(np.linalg.norm(b.directions, axis=1), 1.0, atol=1e-12)
        assert len(b.t_s) == model.rays_per_scan and b.t_s.max() < model.scan_period_s
    avia = lidar.PRESETS["livox-avia"]
    d = lidar.beams(avia).directions
    az, el = np.degrees(np.arctan2(d[:, 1], d[:, 0])), np.degrees(np.arcsin(d[:, 2]))
    assert np.abs(az).max() <= 70.4 / 2 + 1e-9 and np.abs(el).max() <= 77.2 / 2 + 1e-9
    assert np.abs(az).max() > 30 and np.abs(el).max() > 33  # it fills its field of view
    later = lidar.beams(avia, 0.1).directions  # non-repetitive: the next scan traces other directions
    assert np.abs(later - d).max() > 0.1
    vlp = lidar.PRESETS["vlp-16"]
    assert sorted(vlp.altitude_deg) == list(range(-15, 16, 2))


def test_a_yaml_model_overrides_its_preset(tmp_path):
    path = tmp_path / "mine.yaml"
    path.write_text("preset: os1-128\nmax_range_m: 60\nrange_noise_m: 0.01\n")
    model = lidar.load_model(path)
    assert (model.name, model.beams, model.max_range_m, model.range_noise_m) == ("mine", 128, 60, 0.01)
    assert model.as_dict()["altitude_deg"] == list(model.altitude_deg)


def _one_line(exc: pytest.ExceptionInfo) -> str:
    text = str(exc.value)
    assert "\n" not in text
    return text


def test_bad_inputs_are_one_line_each(tmp_path, terrain):
    meta = _nested_metadata()
    del meta["beam_intrinsics"]["beam_altitude_angles"]
    path = tmp_path / "nobeams.json"
    path.write_text(json.dumps(meta))
    with pytest.raises(SynthgenError) as exc:
        lidar.load_model(path)
    assert "no beam angles" in _one_line(exc)

    bent = np.eye(4)
    bent[0, 1] = 0.2  # a shear, not a rotation
    with pytest.raises(SynthgenError) as exc:
        lidar.project(np.zeros((3, 3)), Intrinsics(64, 48, 50.0, 50.0, 31.5, 23.5), bent)
    assert "rigid" in _one_line(exc)
    with pytest.raises(SynthgenError) as exc:
        lidar.scan(lidar.PRESETS["vlp-16"], RayCaster(*terrain), bent, rng=None)
    assert "rigid" in _one_line(exc)

    for field in ("min_range_m", "max_range_m"):
        with pytest.raises(SynthgenError) as exc:
            dataclasses.replace(lidar.PRESETS["os1-64"], **{field: 0.0})
        assert field in _one_line(exc)
    bad = tmp_path / "bad.yaml"
    bad.write_text("preset: vlp-16\nmax_range_m: -5\n")
    with pytest.raises(SynthgenError) as exc:
        lidar.load_model(bad)
    assert "max_range_m must be a positive number" in _one_line(exc)
    with pytest.raises(SynthgenError) as exc:
        lidar.load_model("hdl-64")
    assert "unknown lidar preset" in _one_line(exc)


def test_without_embree_the_scan_is_the_same(terrain, monkeypatch):
    """trimesh's pure-numpy caster (what RayCaster falls back to without Embree) gives the same points."""
    model = small_ouster(columns=64)
    embree = lidar.scan(model, RayCaster(*terrain), sideways(20.0), rng=None)
    monkeypatch.setattr(
        "synthgen.mesh.raycast._intersector", lambda tm: trimesh.ray.ray_triangle.RayMeshIntersector(tm)
    )
    exact = lidar.scan(model, RayCaster(*terrain), sideways(20.0), rng=None)
    np.testing.assert_array_equal(embree[:, 5:], exact[:, 5:])
    np.testing.assert_allclose(embree[:, :5], exact[:, :5], atol=1e-4)


def test_a_config_file_names_the_lidar_and_its_extrinsics(tmp_path):
    from synthgen.config import RenderConfig, load_yaml

    T = np.eye(4)
    T[:3, 3] = [0.1, 0.0, -0.05]
    path = tmp_path / "job.yaml"
    path.write_text(f"lidar: OS0-128\nlidar-extrinsics: {T.ravel().tolist()}\n")
    config = RenderConfig.of(mesh="m.obj", n=1, out="o", **load_yaml(path))
    loaded = config.sensors.lidar.load()
    assert loaded is not None
    model, T_cam_from_lidar = loaded
    assert model is lidar.PRESETS["os0-128"] and np.array_equal(T_cam_from_lidar, T)
    assert config.dataset_settings()["lidar_extrinsics"] == T.ravel().tolist()
    path.write_text("lidar: vlp-16\nlidar_extrinsics: [1, 0, 0]\n")
    with pytest.raises(SynthgenError) as exc:
        RenderConfig.of(mesh="m.obj", n=1, out="o", **load_yaml(path)).sensors.lidar.load()
    assert "takes the 16 numbers" in _one_line(exc)


def test_broken_metadata_files_are_one_line(tmp_path):
    meta = _legacy_metadata()
    del meta["lidar_mode"]
    (tmp_path / "nomode.json").write_text(json.dumps(meta))
    (tmp_path / "badmode.json").write_text(json.dumps({**_legacy_metadata(), "lidar_mode": "fast"}))
    (tmp_path / "broken.json").write_text("{ not json")
    for name, message in [
        ("nomode.json", "has no lidar_mode"),
        ("badmode.json", "lidar_mode must be COLUMNSxHZ"),
        ("broken.json", "is not valid JSON"),
        ("missing.json", "does not exist"),
    ]:
        with pytest.raises(SynthgenError) as exc:
            lidar.load_model(tmp_path / name)
        assert message in _one_line(exc)


def test_a_model_file_without_a_base_starts_from_os1_64(tmp_path):
    path = tmp_path / "wide.yaml"
    path.write_text("altitude_deg: [10, 0, -10]\ncolumns: 512\n")
    model = lidar.load_model(path)
    assert (model.name, model.altitude_deg, model.azimuth_deg, model.columns) == ("wide", (10, 0, -10), (0, 0, 0), 512)
    assert model.max_range_m == lidar.PRESETS["os1-64"].max_range_m
    # a record reads back
    assert lidar.LidarModel.from_dict(lidar.PRESETS["vlp-16"].as_dict()) == lidar.PRESETS["vlp-16"]
