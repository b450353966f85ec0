"""``--refine-poses`` on twins as hard as real ones (``tests/hard_twins.py``): photos from a finer texture
through a real camera's effects at the true poses, the twin a decimated mesh with a coarser texture, its
SfM poses off by 0.1-0.5 m and 0.1-0.5 deg. Checked against the truth the stand-ins were made from, and
the image-level registration by OpenCV's own projection of the twin's surface through both poses."""

from __future__ import annotations

import hashlib
import json

import cv2
import numpy as np
import pytest

from synthgen.dataset.reader import open_dataset
from tests.conftest import DEMO_MESH, cli_in_process, opencv_rays, run_cli
from tests.hard_twins import make_hard_twin, pose_error

# Measured on these stand-ins (25 December 2026, with the blur matched): 0.17-0.55 cm and 0.0065-0.0211 deg
# per shot, medians per lens 0.0069-0.0134 deg. What is left is mostly the twin's own error (its decimated
# surface is 0.2 cm off the true one in the median): with the photos' own mesh as the twin, 36 shots of
# benchmarks/refine_trial.py give 0.0057 deg in the median, 0.0206 at worst.
POSITION_M = 0.02
ANGLE_DEG = 0.02  # the median over a flight's shots
MAX_ANGLE_DEG = 0.04  # each shot
SHIFT_PX = 0.1


def render_twin(twin, out, *extra):
    done = run_cli(
        "render", "--mesh", str(twin.twin_mesh), "--poses", str(twin.sfm_poses), "--images", str(twin.images),
        "--out", str(out), "--device", "cpu", "--refine-poses", *extra,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    return done.stderr


def image_error_px(sample, T_true: np.ndarray) -> float:
    """Mean distance (px) between where the twin's surface lands through the refined pose and through the
    true one: every 7th pixel with depth lifted to the world by OpenCV's undistortion, projected back by
    ``cv2.projectPoints`` (``cv2.fisheye.projectPoints`` for an equidistant lens) from the true pose."""
    h, w = sample.depth.shape
    v, u = np.mgrid[3:h:7, 3:w:7]
    keep = sample.depth[v, u] > 0
    u, v = u[keep].astype(np.float64), v[keep].astype(np.float64)
    lens = sample.meta["distortion"]
    rays = opencv_rays(sample.K, lens, u, v)
    X_cam = rays * sample.depth[v.astype(int), u.astype(int)][:, None]
    T = sample.T_world_from_cam
    X_world = X_cam @ T[:3, :3].T + T[:3, 3]
    T_cam_from_world = np.linalg.inv(T_true)
    rvec = cv2.Rodrigues(np.ascontiguousarray(T_cam_from_world[:3, :3]))[0]
    tvec = T_cam_from_world[:3, 3].copy()
    D = np.asarray(lens["coeffs"], dtype=np.float64)
    pts = X_world.reshape(-1, 1, 3)
    if lens["model"] == "equidistant":
        uv, _ = cv2.fisheye.projectPoints(pts, rvec, tvec.reshape(3, 1), sample.K, D)
    else:
        uv, _ = cv2.projectPoints(pts, rvec, tvec, sample.K, D if D.size else None)
    uv = uv.reshape(-1, 2)
    return float(np.hypot(uv[:, 0] - u, uv[:, 1] - v).mean())


@pytest.mark.slow
@pytest.mark.parametrize("lens", ["pinhole", "radtan", "equidistant"])
def test_refinement_recovers_the_true_pose_through_each_lens(tmp_path, lens):
    twin = make_hard_twin(tmp_path / "flight", 3, lens, seed={"pinhole": 0, "radtan": 1, "equidistant": 2}[lens])
    summary = render_twin(twin, tmp_path / "twin")
    assert "refined" in summary, summary
    samples = list(open_dataset(tmp_path / "twin").iter_samples())
    assert len(samples) == 3
    angles = []
    for s, T_true, T_sfm, (err_m, err_deg) in zip(samples, twin.T_true, twin.T_sfm, twin.errors):
        r = s.meta["refinement"]
        np.testing.assert_allclose(s.meta["T_world_from_cam_sfm"], T_sfm, rtol=0, atol=1e-9)
        assert r["flag"] is None, r
        got_m, got_deg = pose_error(s.T_world_from_cam, T_true)
        angles.append(got_deg)
        assert got_m < POSITION_M and got_deg < MAX_ANGLE_DEG, (lens, s.key, got_m, got_deg, r)
        # The correction moves the pose by no more than the error it corrects (and by about that).
        assert r["correction_m"] <= err_m + POSITION_M and r["correction_deg"] <= err_deg + MAX_ANGLE_DEG, r
        assert abs(r["correction_m"] - err_m) < POSITION_M, (r, err_m)
        # The render now lines up with its photo: by synthgen's own registration and by OpenCV's projection.
        assert np.hypot(*r["after"]["subpixel_shift_px"]) < SHIFT_PX, r
        assert np.hypot(*r["before"]["subpixel_shift_px"]) > 1.0, r
        assert r["after"]["ncc"] > r["before"]["ncc"]
        assert image_error_px(s, T_true) < SHIFT_PX, (lens, s.key)
        assert r["inliers"] >= 100 and 2 <= r["rounds"] <= 5, r
    assert np.median(angles) < ANGLE_DEG, angles


@pytest.mark.slow
def test_refinement_is_the_same_on_two_workers_and_a_bound_keeps_the_sfm_pose(tmp_path):
    twin = make_hard_twin(tmp_path / "flight", 2, "pinhole", seed=5)
    render_twin(twin, tmp_path / "one")
    render_twin(twin, tmp_path / "two", "--workers", "2")

    def digest(d):
        return [hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted((d / "shards").glob("*.tar"))]

    assert digest(tmp_path / "one") == digest(tmp_path / "two")
    settings = json.loads((tmp_path / "one" / ".synthgen" / "settings.json").read_text())["settings"]
    assert settings["refine_poses"] is True and settings["refine_max"] == [1.0, 2.0]

    from synthgen.commands.preview import alignment_title

    metas = [s.meta for s in open_dataset(tmp_path / "one").iter_samples()]
    before = np.median([np.hypot(*m["refinement"]["before"]["subpixel_shift_px"]) for m in metas])
    assert f"refined: {before:.2f} -> " in alignment_title(metas), alignment_title(metas)
    done = cli_in_process("preview", str(tmp_path / "one"), "--png", str(tmp_path / "one.png"))
    assert done.returncode == 0 and (tmp_path / "one.png").stat().st_size > 10_000, done.stderr

    summary = render_twin(twin, tmp_path / "bounded", "--refine-max", "0.05", "0.05")
    assert "flagged" in summary, summary
    assert "2 flagged" in alignment_title([s.meta for s in open_dataset(tmp_path / "bounded").iter_samples()])
    for s, T_sfm in zip(open_dataset(tmp_path / "bounded").iter_samples(), twin.T_sfm):
        r = s.meta["refinement"]
        assert r["flag"].startswith("correction") and "beyond --refine-max 0.05 0.05" in r["flag"], r
        np.testing.assert_allclose(s.T_world_from_cam, T_sfm, rtol=0, atol=1e-9)
        assert r["correction_m"] == 0.0 and r["after"] == r["before"]


@pytest.mark.parametrize(
    "args, needle",
    [
        (["--n", "2", "--refine-poses"], "--refine-poses registers a twin's shots to their photos: it needs --poses"),
        (
            ["--trajectory", "random", "--sequences", "1", "--frames", "2", "--refine-poses"],
            "--refine-poses registers a twin's shots to their photos: it needs --poses",
        ),
        (["--n", "2", "--refine-max", "1", "2"], "--refine-max bounds --refine-poses's corrections"),
        (["--n", "2", "--refine-poses", "--refine-max", "0", "2"], "--refine-max takes metres > 0"),
        (["--n", "2", "--refine-poses", "--refine-max", "1", "90"], "--refine-max takes metres > 0"),
    ],
)
def test_refinement_outside_a_twin_is_one_line_and_writes_nothing(tmp_path, args, needle):
    out = tmp_path / "out"
    result = cli_in_process("render", "--mesh", str(DEMO_MESH), "--out", str(out), *args)
    lines = result.stderr.strip().splitlines()
    assert result.returncode != 0 and len(lines) == 1 and needle in lines[0], lines
    assert not out.exists()


def test_a_twin_without_refinement_records_what_it_did_before():
    from synthgen.config import RenderConfig

    plain = RenderConfig.of(mesh="m.obj", n=0, out="o", poses="p.csv").dataset_settings()
    assert "refine_poses" not in plain and "refine_max" not in plain
    refined = RenderConfig.of(mesh="m.obj", n=0, out="o", poses="p.csv", refine_poses=True).dataset_settings()
    assert refined["refine_poses"] is True and refined["refine_max"] == [1.0, 2.0]


@pytest.mark.parametrize("blurred", ["photo", "render"])
def test_the_direct_alignment_blurs_the_sharper_image_to_the_others(blurred):
    """A texture and the same texture through a 1.2 px Gaussian (OpenCV's): whichever of photo and render
    is the sharp one gets the extra blur nearest 1.2 px, and the other none; the same images unblurred
    get none."""
    from synthgen.camera.refine import MATCH_BLURS_PX, _matched

    rng = np.random.default_rng(4)
    sharp = cv2.resize(rng.uniform(0, 255, (60, 80)).astype(np.float32), (320, 240), interpolation=cv2.INTER_CUBIC)
    soft = cv2.GaussianBlur(sharp, (0, 0), 1.2)
    sharp, soft = (np.clip(a, 0, 255).astype(np.uint8) for a in (sharp, soft))
    v, u = np.mgrid[10:230:2, 10:310:2]
    u, v = u.ravel(), v.ravel()
    uv = np.column_stack([u, v]).astype(np.float64)
    photo, render = (soft, sharp) if blurred == "photo" else (sharp, soft)
    _, _, (extra_photo, extra_render) = _matched(photo, render, u, v, uv)
    nearest = min(MATCH_BLURS_PX, key=lambda b: abs(b - 1.2))
    assert (extra_photo, extra_render) == ((0.0, nearest) if blurred == "photo" else (nearest, 0.0))
    assert _matched(sharp, sharp, u, v, uv)[2] == (0.0, 0.0)
