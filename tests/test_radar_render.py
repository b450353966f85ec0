"""``synthgen render --radar``: simulated returns stored with every sample, as real radar would be recorded.

The geometry is checked in the radar's own frame from the manifest's numbers (inside the field of view
and range, each return near the surface the camera saw along its direction), not against synthgen's
own simulation; the bytes must not depend on the number of workers.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
import yaml

from synthgen.dataset.reader import open_dataset
from synthgen.dataset.verify import verify
from tests.conftest import DEMO_MESH, run_cli

W, H = 160, 120


def render(out, *extra):
    done = run_cli(
        "render",
        "--mesh",
        str(DEMO_MESH),
        "--n",
        "4",
        "--shard-size",
        "2",
        "--width",
        str(W),
        "--height",
        str(H),
        "--altitude",
        "5",
        "15",
        "--device",
        "cpu",
        "--quiet",
        "--out",
        str(out),
        *extra,
    )
    assert done.returncode == 0, done.stderr
    return out


@pytest.fixture(scope="module")
def with_radar(tmp_path_factory):
    return render(tmp_path_factory.mktemp("radar") / "ds", "--radar", "xwr18xx-aop")


@pytest.mark.slow
def test_returns_lie_in_the_field_of_view_and_on_the_surface(with_radar):
    ds = open_dataset(with_radar)
    model, T = ds.manifest["radar"]["model"], np.asarray(ds.manifest["radar"]["T_cam_from_radar"])
    total = 0
    for s in ds.iter_samples():
        assert s.meta["radar"]["model"] == model and s.meta["radar"]["returns"] == len(s.radar)
        assert s.radar.dtype == np.float32 and s.radar.shape[1] == 5 and len(s.radar) <= model["max_points"]
        x, y, z, snr = (s.radar[:, k].astype(np.float64) for k in range(4))
        r = np.sqrt(x * x + y * y + z * z)
        assert ((r >= model["min_range_m"]) & (r <= model["max_range_m"])).all()
        assert (np.degrees(np.abs(np.arctan2(x, y))) <= model["fov_azimuth_deg"] / 2 + 1e-3).all()
        assert (np.degrees(np.abs(np.arcsin(z / r))) <= model["fov_elevation_deg"] / 2 + 1e-3).all()
        assert (snr >= model["cfar_threshold_db"] - 1e-3).all()
        # Along each return's direction from the radar the mesh lies at about its range: the angle error
        # is below half an angular cell, so allow the ground's rise across that cone.
        cam = s.radar[:, :3].astype(np.float64) @ T[:3, :3].T + T[:3, 3]
        world = cam @ s.T_world_from_cam[:3, :3].T + s.T_world_from_cam[:3, 3]
        origin = s.T_world_from_cam[:3, :3] @ T[:3, 3] + s.T_world_from_cam[:3, 3]
        for point, rng in zip(world, r):
            direction = (point - origin) / np.linalg.norm(point - origin)
            hit = _cast(origin, direction)
            slack = model["range_resolution_m"] + rng * math.radians(model["elevation_resolution_deg"] / 2)
            assert hit is not None and abs(hit - rng) <= slack, (hit, rng, slack)
        total += len(s.radar)
    assert total > 0
    assert verify(with_radar) == ([], 4)


def _cast(origin: np.ndarray, direction: np.ndarray) -> float | None:
    """Distance to the demo mesh along a ray, by trimesh's exact caster (the test's own mesh load)."""
    import trimesh

    mesh = _cast.mesh if hasattr(_cast, "mesh") else trimesh.load(str(DEMO_MESH), force="mesh", process=False)
    _cast.mesh = mesh
    loc, _, _ = mesh.ray.intersects_location(origin[None], direction[None], multiple_hits=False)
    return float(np.linalg.norm(loc[0] - origin)) if len(loc) else None


@pytest.mark.slow
def test_returns_are_the_same_whatever_the_workers(with_radar, tmp_path):
    two = render(tmp_path / "two", "--radar", "xwr18xx-aop", "--workers", "2")
    for name in ["manifest.json", "shards/shard-000000.tar", "shards/shard-000001.tar"]:
        assert (two / name).read_bytes() == (with_radar / name).read_bytes(), name


@pytest.mark.slow
def test_a_model_file_and_extrinsics_are_recorded_by_their_numbers(tmp_path):
    model = tmp_path / "short.yaml"
    model.write_text(yaml.safe_dump({"preset": "xwr18xx-aop-short", "max_points": 3}))
    T = np.eye(4)
    T[:3, 3] = [0.05, -0.02, 0.01]
    out = render(tmp_path / "ds", "--radar", str(model), "--radar-extrinsics", *map(str, T.ravel()))
    m = open_dataset(out).manifest
    assert m["radar"]["model"]["max_points"] == 3 and m["radar"]["model"]["max_range_m"] == pytest.approx(8.92)
    assert m["radar"]["T_cam_from_radar"] == T.tolist() and m["config"]["radar"]["max_points"] == 3
    for s in open_dataset(out).iter_samples():
        assert len(s.radar) <= 3 and (np.linalg.norm(s.radar[:, :3], axis=1) <= 8.92 + 1e-4).all()
    # The same directory with another model is another dataset: refused, nothing lost.
    model.write_text(yaml.safe_dump({"preset": "xwr18xx-aop-short", "max_points": 4}))
    done = run_cli(
        "render",
        "--mesh",
        str(DEMO_MESH),
        "--n",
        "4",
        "--shard-size",
        "2",
        "--width",
        str(W),
        "--height",
        str(H),
        "--altitude",
        "5",
        "15",
        "--device",
        "cpu",
        "--quiet",
        "--out",
        str(out),
        "--radar",
        str(model),
        "--radar-extrinsics",
        *map(str, T.ravel()),
    )
    assert done.returncode == 1 and "radar" in done.stderr and "other settings" in done.stderr


@pytest.mark.parametrize(
    "args, message",
    [
        (["--radar", "xwr9999"], "unknown radar preset 'xwr9999'"),
        (["--radar-extrinsics", *["0"] * 16], "--radar-extrinsics needs --radar"),
        (["--radar", "xwr18xx-aop", "--radar-extrinsics", *["1"] * 16], "must be a rigid transform"),
    ],
)
def test_bad_radar_settings_are_one_line(tmp_path, args, message):
    done = run_cli("render", "--mesh", str(DEMO_MESH), "--n", "1", "--out", str(tmp_path / "x"), *args)
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 1 and len(lines) == 1 and message in lines[0], done.stderr
    assert not (tmp_path / "x").exists()


@pytest.mark.slow
def test_preview_draws_the_stored_returns(with_radar, tmp_path):
    from synthgen.commands.preview import RADAR_RGB, radar_overlay

    shown = 0
    for s in open_dataset(with_radar).iter_samples():
        rgb, disks = radar_overlay(s, np.random.default_rng(0))
        T = np.asarray(s.meta["radar"]["T_cam_from_radar"])
        cam = s.radar[:, :3].astype(np.float64) @ T[:3, :3].T + T[:3, 3]
        uv, _ = cv2.projectPoints(cam, np.zeros(3), np.zeros(3), s.K, None)  # OpenCV's own pinhole
        uv = uv.reshape(-1, 2)
        inside = (cam[:, 2] > 0) & (np.rint(uv) >= 0).all(1) & (np.rint(uv[:, 0]) < W) & (np.rint(uv[:, 1]) < H)
        inside &= s.radar[:, 3] >= 15.0  # the painting's SNR cut
        painted = (rgb == RADAR_RGB).all(-1)
        for u, v in np.rint(uv[inside]).astype(int):
            assert painted[v, u]
        vs, us = np.nonzero(painted)  # and nothing painted farther than a disk's radius from every return
        far = np.hypot(us[:, None] - uv[inside, 0], vs[:, None] - uv[inside, 1]).min(1) if inside.any() else us
        assert (np.asarray(far) <= 5.8).all()
        assert len(disks) <= inside.sum()
        shown += len(disks)
    assert shown >= 1
    done = run_cli("preview", str(with_radar), "--png", str(tmp_path / "p.png"), "--n", "2")
    assert done.returncode == 0, done.stderr
