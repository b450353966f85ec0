"""Previews of a real rendered dataset, and the dry run against the poses a real render used."""

from __future__ import annotations

import argparse
import subprocess
import sys

import cv2
import numpy as np
import pytest
from matplotlib import colormaps

from synthgen.commands.preview import DPI, ROW_IN, TOP_IN, WIDTH_IN, dry_run, preview_dataset, register, sample_poses
from synthgen.config import RenderConfig
from synthgen.dataset.reader import open_dataset
from synthgen.errors import SynthgenError
from synthgen.job.run import render
from tests.conftest import DEMO_MESH, REPO

W, H, N = 64, 48, 10


def config(out) -> RenderConfig:
    return RenderConfig.of(
        mesh=str(DEMO_MESH), n=N, out=str(out), width=W, height=H, device="cpu", seed=3, shard_size=4
    )


@pytest.fixture(scope="session")
def dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("preview") / "ds"
    render(config(out), progress=False)
    return out


def panel_and_reference(png: np.ndarray, box: tuple[int, int, int, int], image: np.ndarray, inset: int = 3):
    """The panel's pixels and the image resampled onto them, both without the frame."""
    left, top, right, bottom = box
    ref = cv2.resize(image, (right - left, bottom - top), interpolation=cv2.INTER_AREA)
    return (
        png[top + inset : bottom - inset, left + inset : right - inset].astype(int),
        ref[inset:-inset, inset:-inset].astype(int),
    )


def crop(png: np.ndarray, box: tuple[int, int, int, int], inset: int = 3) -> np.ndarray:
    left, top, right, bottom = box
    return png[top + inset : bottom - inset, left + inset : right - inset]


def red_pixels(img: np.ndarray) -> int:
    r, g, b = (img[..., i].astype(int) for i in range(3))
    return int(((r > 200) & (g < 90) & (b < 90)).sum())


@pytest.mark.slow
def test_preview_png_has_the_size_and_panels(dataset, tmp_path):
    png = tmp_path / "preview.png"
    result = preview_dataset(dataset, png, n=6, seed=1)
    img = cv2.imread(str(png))[:, :, ::-1]
    assert img.shape == (round((TOP_IN + 2 * ROW_IN) * DPI), round(WIDTH_IN * DPI), 3)  # 6 samples = 2 rows of 4
    assert result["num_samples"] == N and len(result["shown"]) == 6
    panels = result["panels"]
    assert {"map", "altitude", "tilt", "depth"} <= set(panels)

    samples = {s.key: s for s in open_dataset(dataset).iter_samples()}
    for key in result["shown"]:
        s = samples[key]
        rgb, ref = panel_and_reference(img, panels[f"{key}.rgb"], s.rgb)
        # The median ignores the radar markers drawn over the image.
        assert np.median(np.abs(rgb - ref)) <= 3, f"{key}: the RGB panel is not the sample"
        assert red_pixels(rgb) > 0, f"{key}: no radar disk drawn"
        norm = (s.depth - s.depth.min()) / (s.depth.max() - s.depth.min())
        coloured = (colormaps["viridis"](norm)[:, :, :3] * 255).astype(np.uint8)
        depth, ref = panel_and_reference(img, panels[f"{key}.depth"], coloured)
        assert np.median(np.abs(depth - ref)) <= 6, f"{key}: the depth panel is not the depth in viridis"

    assert red_pixels(crop(img, panels["map"])) >= N  # a marker per camera over the terrain
    for name in ("altitude", "tilt", "depth"):
        assert crop(img, panels[name]).std() > 10, f"histogram {name} is empty"


@pytest.mark.slow
def test_same_seed_same_picture_and_errors(dataset, tmp_path):
    a, b = tmp_path / "a.png", tmp_path / "b.png"
    assert preview_dataset(dataset, a, n=4)["shown"] == preview_dataset(dataset, b, n=4)["shown"]
    assert a.read_bytes() == b.read_bytes()
    with pytest.raises(SynthgenError, match="not a synthgen dataset"):
        preview_dataset(tmp_path, tmp_path / "c.png")
    with pytest.raises(SynthgenError, match="at least 1"):
        preview_dataset(dataset, tmp_path / "c.png", n=0)
    # Without its mesh the preview still draws everything but the terrain background.
    result = preview_dataset(dataset, tmp_path / "d.png", n=2, mesh=tmp_path / "gone.obj")
    assert (tmp_path / "d.png").is_file() and len(result["shown"]) == 2


@pytest.mark.slow
def test_dry_run_gives_the_poses_of_a_real_render(dataset, tmp_path):
    ds = open_dataset(dataset)
    run, mesh, _ = sample_poses(config(tmp_path / "never_written"))
    metas = {s.meta["index"]: s.meta for s in ds.iter_samples()}
    for pose in run.poses:
        meta = metas[pose.index]
        if meta["rejected"]["render"]:
            continue  # the render's post-check drew this sample again: the only expected difference
        T_world = pose.T_local_from_cam.copy()
        T_world[:3, 3] += mesh.offset  # poses are sampled in the mesh's local frame, written in the world's
        np.testing.assert_array_equal(T_world, np.asarray(meta["T_world_from_cam"]))
        assert pose.altitude_m == meta["altitude_m"] and pose.attempt == meta["attempt"]

    png = tmp_path / "dry.png"
    result = dry_run(config(tmp_path / "never_written"), str(png))
    assert not (tmp_path / "never_written").exists()
    stats = ds.manifest["stats"]
    render_rejections = stats["rejected"]["render"]
    assert result["candidates"] == stats["candidates"] - render_rejections
    assert result["rejected"]["precheck"] == stats["rejected"]["precheck"]
    assert result["acceptance_rate"] == pytest.approx(N / result["candidates"])
    img = cv2.imread(str(png))
    assert img.shape == (round(TOP_IN * DPI), round(WIDTH_IN * DPI), 3)
    assert red_pixels(crop(img[:, :, ::-1], result["panels"]["map"])) >= N


def test_preview_needs_no_torch():
    code = "import sys, synthgen.commands.preview; sys.exit('torch' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code], cwd=REPO).returncode == 0


@pytest.mark.slow
def test_preview_subcommand(dataset, tmp_path, capsys):
    parser = argparse.ArgumentParser()
    register(parser.add_subparsers())
    args = parser.parse_args(["preview", str(dataset), "--png", str(tmp_path / "p.png"), "--n", "3"])
    assert args.func(args) == 0
    assert "3 of 10 samples shown" in capsys.readouterr().out
    assert cv2.imread(str(tmp_path / "p.png")).shape[:2] == (round((TOP_IN + ROW_IN) * DPI), round(WIDTH_IN * DPI))
