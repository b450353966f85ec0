"""The radar model (synthgen.sensors.radar) against scenes built here: depth maps of planes by ray-plane
intersection through K^-1, in the radar frame of the rig's extrinsics, and the radar equation by hand."""

from __future__ import annotations

import ast
import dataclasses
from pathlib import Path

import cv2
import numpy as np
import pytest

from synthgen.camera.model import Distortion
from synthgen.errors import SynthgenError
from synthgen.sensors.radar import (
    PRESETS,
    T_CAM_FROM_RADAR,
    RadarModel,
    fmcw_range_resolution_m,
    load_model,
    normals_from_depth,
    simulate,
)

W, H = 320, 240
K = np.array([[500.0, 0.0, 159.5], [0.0, 500.0, 119.5], [0.0, 0.0, 1.0]])
MODEL = dataclasses.replace(PRESETS["xwr18xx-aop"], pixel_step=1, false_alarms_per_frame=0.0)
DR = MODEL.range_resolution_m
R_CR, T_CR = T_CAM_FROM_RADAR[:3, :3], T_CAM_FROM_RADAR[:3, 3]
RIG_FISHEYE = Distortion(
    "equidistant", (-0.12935247711303535, 0.06833088389569625, -0.0995869958615853, 0.04717896330175957)
)  # the rig's lens (radarmeetsvision's script)


def camera_rays(K: np.ndarray = K, width: int = W, height: int = H, lens: Distortion | None = None) -> np.ndarray:
    """H x W x 3 rays (z = 1) through the pixel centres: K^-1 [u v 1], or OpenCV's fisheye undistortion."""
    u, v = np.meshgrid(np.arange(width, dtype=float), np.arange(height, dtype=float))
    if lens is None:
        return np.stack([u, v, np.ones_like(u)], -1) @ np.linalg.inv(K).T
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-12)
    ab = cv2.fisheye.undistortPoints(
        np.stack([u, v], -1).reshape(-1, 1, 2), K, np.array(lens.coeffs), criteria=criteria
    ).reshape(height, width, 2)
    return np.concatenate([ab, np.ones((height, width, 1))], -1)


def tilt_about_x(deg: float) -> np.ndarray:
    """The radar-frame normal, facing the radar (-y), tilted away by ``deg`` about the radar's x axis."""
    a = np.radians(deg)
    return np.array([0.0, -np.cos(a), np.sin(a)])


def plane_depth(
    centre: np.ndarray,
    normal: np.ndarray,
    half_size: float | None = None,
    K: np.ndarray = K,
    width: int = W,
    height: int = H,
    lens: Distortion | None = None,
) -> np.ndarray:
    """Planar depth of a plane (or a square plate of half side ``half_size``) given in the radar frame;
    0 where the pixel's ray misses it."""
    c, m = R_CR @ centre + T_CR, R_CR @ normal
    rays = camera_rays(K, width, height, lens)
    s = (m @ c) / (rays @ m)  # ray z = 1, so s is the planar depth
    depth = np.where(s > 0, s, 0.0)
    if half_size is not None:
        e1 = np.cross(m, [0.0, 1.0, 0.0] if abs(m[1]) < 0.9 else [1.0, 0.0, 0.0])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(m, e1)
        offset = depth[..., None] * rays - c
        on = (np.abs(offset @ e1) <= half_size) & (np.abs(offset @ e2) <= half_size)
        depth = np.where(on, depth, 0.0)
    return depth.astype(np.float32)


def plane_range(direction: np.ndarray, centre: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """Distance from the radar along unit directions to the plane (radar frame)."""
    return (normal @ centre) / (direction @ normal)


def angles(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    r = np.linalg.norm(points, axis=1)
    return r, np.degrees(np.arctan2(points[:, 0], points[:, 1])), np.degrees(np.arcsin(points[:, 2] / r))


def predicted_snr_db(model: RadarModel, centre: np.ndarray, normal: np.ndarray, half_size: float) -> float:
    """The radar equation of the module's docstring integrated over a square plate (400 x 400 patches):
    sum of (gamma cos + rho cos^k) dA / R^4, each patch at its own incidence and range."""
    e1 = np.cross(normal, [0.0, 0.0, 1.0] if abs(normal[2]) < 0.9 else [1.0, 0.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(normal, e1)
    s = (np.arange(400) + 0.5) / 400 * 2 * half_size - half_size
    a, b = np.meshgrid(s, s)
    points = centre + a[..., None] * e1 + b[..., None] * e2
    r = np.linalg.norm(points, axis=-1)
    c = np.abs(points @ normal) / r
    k = np.log(0.5) / np.log(np.cos(np.radians(model.specular_width_deg)))
    sigma0 = 10 ** (model.diffuse_gamma_db / 10) * c + 10 ** (model.specular_peak_db / 10) * c**k
    power = np.sum(sigma0 * (2 * half_size / 400) ** 2 / r**4)
    return float(10 * np.log10(1 + 10 ** (model.snr_ref_db / 10) * power * 10.0**4))  # over CFAR's noise 1


def run(
    depth: np.ndarray, model: RadarModel = MODEL, seed: int = 0, jitter: bool = False, normal: np.ndarray | None = None
) -> np.ndarray:
    """simulate() with the depth's normals estimated, or ``normal`` (radar frame) stored at every pixel."""
    normals = None if normal is None else np.broadcast_to((R_CR @ normal).astype(np.float32), (H, W, 3))
    return simulate(depth, K, normals, model, T_CAM_FROM_RADAR, np.random.default_rng(seed), jitter=jitter)


SCENES = [  # (centre, normal) in the radar frame: facing, tilted, ground-like far below the boresight
    (np.array([0.0, 6.0, 0.0]), tilt_about_x(0)),
    (np.array([0.3, 5.0, -0.2]), tilt_about_x(25)),
    (np.array([0.0, 9.0, 0.0]), np.array([0.3, -0.8, 0.52]) / np.linalg.norm([0.3, -0.8, 0.52])),
]


@pytest.mark.parametrize("centre, normal", SCENES)
def test_every_return_before_jitter_lies_within_one_range_resolution_of_the_surface(centre, normal):
    returns = run(plane_depth(centre, normal))
    assert len(returns) >= 1
    assert returns.dtype == np.float32 and returns.shape[1] == 5
    r = np.linalg.norm(returns[:, :3], axis=1)
    surface = plane_range(returns[:, :3] / r[:, None], centre, normal)
    assert np.all(np.abs(r - surface) <= DR), (r, surface)


def test_returns_through_the_rigs_fisheye_lie_on_the_surface():
    centre, normal = SCENES[1]
    depth = plane_depth(centre, normal, lens=RIG_FISHEYE)
    returns = simulate(depth, K, None, MODEL, T_CAM_FROM_RADAR, np.random.default_rng(0), RIG_FISHEYE, jitter=False)
    assert len(returns) >= 1
    r = np.linalg.norm(returns[:, :3], axis=1)
    assert np.all(np.abs(r - plane_range(returns[:, :3] / r[:, None], centre, normal)) <= DR)
    # the same depth read as a pinhole's is another surface: the lens matters
    bent = normals_from_depth(depth, K)
    assert np.nanmax(np.degrees(np.arccos(np.clip(bent.reshape(-1, 3) @ (R_CR @ normal), -1, 1)))) > 1.0


def test_no_return_outside_the_field_of_view_or_past_the_maximum_range():
    wide = np.array([[60.0, 0.0, 159.5], [0.0, 60.0, 119.5], [0.0, 0.0, 1.0]])  # 140 x 127 deg camera
    model = dataclasses.replace(
        MODEL,
        fov_azimuth_deg=40.0,
        fov_elevation_deg=30.0,
        max_range_m=5.5,
        false_alarms_per_frame=3.0,
        snr_ref_db=70.0,
        pixel_step=2,
    )
    depth = plane_depth(np.array([0.0, 3.0, 0.0]), tilt_about_x(0), K=wide)
    count = 0
    for seed in range(40):
        returns = simulate(depth, wide, None, model, T_CAM_FROM_RADAR, np.random.default_rng(seed))
        r, az, el = angles(returns[:, :3].astype(np.float64))
        count += len(returns)
        assert np.all(np.abs(az) <= 20.0 + 1e-3) and np.all(np.abs(el) <= 15.0 + 1e-3)
        assert np.all(r <= 5.5 + 1e-4) and np.all(r >= model.min_range_m - 1e-4)
    assert count > 40
    # a wall beyond the maximum range returns nothing (no false alarms asked for)
    far = plane_depth(np.array([0.0, 8.0, 0.0]), tilt_about_x(0), K=wide)
    quiet = dataclasses.replace(model, false_alarms_per_frame=0.0)
    assert len(simulate(far, wide, None, quiet, T_CAM_FROM_RADAR, np.random.default_rng(0))) == 0


def test_power_falls_as_the_fourth_power_of_range():
    half, normal = 0.05, tilt_about_x(0)
    snr = {}
    for bins in (8, 16):  # plates centred on range-bin centres, so each lies in one cell
        centre = np.array([0.0, bins * DR, 0.0])
        returns = run(plane_depth(centre, normal, half_size=half), normal=normal)  # plate edges kept: normals given
        assert len(returns) == 1
        snr[bins] = float(returns[0, 3])
        assert snr[bins] == pytest.approx(predicted_snr_db(MODEL, centre, normal, half), abs=0.3)
    assert snr[8] - snr[16] == pytest.approx(40 * np.log10(2), abs=0.3)


def test_a_plate_tilted_away_is_weaker_as_the_model_predicts():
    half, centre = 0.08, np.array([0.0, 8 * DR, 0.0])
    snrs = []
    for tilt in (0.0, 10.0, 20.0, 40.0):
        normal = tilt_about_x(tilt)
        returns = run(plane_depth(centre, normal, half_size=half), normal=normal)
        assert len(returns) == 1
        snrs.append(float(returns[0, 3]))
        assert snrs[-1] == pytest.approx(predicted_snr_db(MODEL, centre, normal, half), abs=0.3), tilt
    assert snrs == sorted(snrs, reverse=True)


def test_a_plate_tilted_away_gives_fewer_and_weaker_returns_as_predicted():
    """At 9.8 m a 0.3 m plate facing the radar is predicted 10 dB over the 15 dB threshold, tilted 60 deg
    away (specular lobe gone) 7 dB under it: detected in most frames, then only where speckle lifts it
    (a 7 dB excess of an exponential has probability e^-5 per frame, more with CFAR's noisy estimate)."""
    half, centre = 0.15, np.array([0.0, 40 * DR, 0.0])
    counts = {}
    for tilt in (0.0, 60.0):
        normal = tilt_about_x(tilt)
        depth = plane_depth(centre, normal, half_size=half)
        predicted = predicted_snr_db(MODEL, centre, normal, half)
        mean = run(depth, normal=normal)
        if predicted >= MODEL.cfar_threshold_db:
            assert len(mean) == 1 and mean[0, 3] == pytest.approx(predicted, abs=0.5)
        else:
            assert len(mean) == 0
        counts[tilt] = sum(len(run(depth, seed=s, jitter=True, normal=normal)) for s in range(20))
    assert (
        predicted_snr_db(MODEL, centre, tilt_about_x(0.0), half)
        > 20
        > 10
        > predicted_snr_db(MODEL, centre, tilt_about_x(60.0), half)
    )
    assert counts[0.0] >= 12 and counts[60.0] <= 2


def test_the_same_seed_gives_the_same_returns():
    depth = plane_depth(*SCENES[1])
    model = dataclasses.replace(MODEL, false_alarms_per_frame=1.0)
    a = run(depth, model, seed=3, jitter=True)
    assert np.array_equal(a, run(depth, model, seed=3, jitter=True))
    assert any(not np.array_equal(a, run(depth, model, seed=s, jitter=True)) for s in range(4, 8))


def test_no_surface_no_returns():
    for depth in (np.zeros((H, W), np.float32), np.full((H, W), np.nan, np.float32)):
        returns = run(depth, jitter=True)
        assert returns.shape == (0, 5) and returns.dtype == np.float32


@pytest.mark.parametrize("lens", [None, RIG_FISHEYE])
@pytest.mark.parametrize("normal", [np.array([0.0, 0.0, -1.0]), np.array([0.4, -0.3, -0.866])])
def test_normals_from_depth_match_the_planes_normal(normal, lens):
    normal = normal / np.linalg.norm(normal)
    c = np.array([0.2, -0.1, 4.0])
    rays = camera_rays(lens=lens)
    depth = ((normal @ c) / (rays @ normal)).astype(np.float32)
    n = normals_from_depth(depth, K, lens or Distortion())
    error = np.degrees(np.arccos(np.clip(n.reshape(-1, 3) @ normal, -1, 1)))
    assert error.max() < 0.1  # facing the camera: the analytic normal here points towards it


def test_stored_normals_give_the_estimated_ones_returns():
    centre, normal = SCENES[1]
    depth = plane_depth(centre, normal)
    np.testing.assert_allclose(run(depth), run(depth, normal=normal), atol=0.05)


def test_the_rigs_extrinsics_are_a_rotation():
    R = T_CAM_FROM_RADAR[:3, :3]
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-6)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-6)
    # the radar's boresight (y) looks along the camera's optical axis (z), its z up (camera -y)
    assert R[:, 1] @ [0, 0, 1] > 0.999 and R[:, 2] @ [0, -1, 0] > 0.999


def test_presets_yaml_and_errors(tmp_path):
    aop = load_model("xwr18xx-aop")
    assert aop is PRESETS["xwr18xx-aop"] and dataclasses.replace(RadarModel(), name="xwr18xx-aop") == aop
    assert aop.range_resolution_m == pytest.approx(299_792_458 / (2 * 614.4492e6)) == pytest.approx(0.244, abs=1e-3)
    assert aop.cfar_threshold_db == 15.0 and aop.max_range_m == 62.5
    assert fmcw_range_resolution_m(3.2e9) == pytest.approx(0.0468, abs=1e-4)
    path = tmp_path / "radar.yaml"
    path.write_text("preset: xwr18xx-aop-short\nmax-points: 3\ncfar_threshold_db: 12\n")
    model = load_model(path)
    assert model.max_points == 3 and model.cfar_threshold_db == 12 and model.max_range_m == 8.92
    assert model.name == "radar"  # named after its file
    assert RadarModel.from_dict(model.as_dict()) == model
    path.write_text("preset: xwr18xx-aop\nmax_rnage_m: 3\n")
    with pytest.raises(SynthgenError, match="unknown key 'max_rnage_m'"):
        load_model(path)
    path.write_text("range_resolution_m: -1\n")
    with pytest.raises(SynthgenError, match="range_resolution_m must be a positive number"):
        load_model(path)
    with pytest.raises(SynthgenError, match="unknown radar preset 'awr9'"):
        load_model("awr9")
    with pytest.raises(SynthgenError, match="need 0 <= min_range_m < max_range_m"):
        RadarModel(min_range_m=70.0)
    with pytest.raises(SynthgenError, match="max_points must be an integer >= 1, got 2.5"):
        RadarModel.from_dict({"max_points": 2.5})
    with pytest.raises(SynthgenError, match="snr_ref_db must be a number"):
        RadarModel.from_dict({"snr_ref_db": True})


def test_the_module_needs_only_numpy_and_the_camera_model():
    """No Blender, torch, OpenCV or PyYAML at import (yamlfile imports PyYAML only when a file is read)."""
    tree = ast.parse((Path(__file__).resolve().parents[1] / "synthgen" / "sensors" / "radar.py").read_text())
    modules = set()
    for node in tree.body:  # module level only
        if isinstance(node, ast.Import):
            modules |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            modules.add(node.module)
    assert modules == {
        "__future__",
        "dataclasses",
        "functools",
        "pathlib",
        "typing",
        "numpy",
        "synthgen.camera.model",
        "synthgen.errors",
        "synthgen.sensors.mount",  # numpy and the rigidity check
        "synthgen.settings",  # the standard library's dataclasses only
        "synthgen.yamlfile",
    }
    yamlfile = ast.parse((Path(__file__).resolve().parents[1] / "synthgen" / "yamlfile.py").read_text())
    assert not any(isinstance(n, ast.Import) and any(a.name == "yaml" for a in n.names) for n in yamlfile.body)
