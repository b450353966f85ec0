"""The preview of a sequence dataset: trajectories, altitude profile and flow panels, ``--video``, and
``render --trajectory ... --dry-run`` against the poses a render uses."""

from __future__ import annotations

import json
import shutil

import cv2
import numpy as np
import pytest

from synthgen.commands.preview import dry_run, figure_max_flow, preview_dataset, preview_video
from synthgen.config import RenderConfig
from synthgen.dataset.reader import open_dataset
from synthgen.errors import SynthgenError
from synthgen.job.run import render
from synthgen.mesh.load import load_mesh
from synthgen.poses.sequence import SequenceSource
from synthgen.sensors.flow import VALID, flow_to_color
from tests.conftest import DEMO_MESH, cli_in_process, run_cli

W, H, S, K = 64, 48, 2, 4


def config(out, **kw) -> RenderConfig:
    base = dict(
        mesh=str(DEMO_MESH),
        n=S * K,
        out=str(out),
        width=W,
        height=H,
        device="cpu",
        seed=5,
        trajectory="random",
        sequences=S,
        frames=K,
        rate=10.0,
        outputs=("rgb", "depth", "flow"),
    )
    base.update(kw)
    return RenderConfig.of(**base)


@pytest.fixture(scope="module")
def flights(tmp_path_factory):
    out = tmp_path_factory.mktemp("seqpreview") / "flights"
    render(config(out), progress=False)
    return out


def crop(png: np.ndarray, box: tuple[int, int, int, int], inset: int = 3) -> np.ndarray:
    left, top, right, bottom = box
    return png[top + inset : bottom - inset, left + inset : right - inset].astype(int)


def resampled(image: np.ndarray, box: tuple[int, int, int, int], inset: int = 3) -> np.ndarray:
    left, top, right, bottom = box
    return cv2.resize(image, (right - left, bottom - top), interpolation=cv2.INTER_AREA)[inset:-inset, inset:-inset]


@pytest.mark.slow
def test_the_figure_shows_tracks_altitude_and_flow(flights, tmp_path):
    png = tmp_path / "seq.png"
    result = preview_dataset(flights, png, n=S * K)  # every frame
    img = cv2.imread(str(png))[:, :, ::-1]
    panels = result["panels"]
    assert {"trajectories", "altitude"} <= set(panels)
    assert result["num_samples"] == S * K and len(result["shown"]) == S * K
    samples = {s.key: s for s in open_dataset(flights).iter_samples()}
    max_flow = figure_max_flow(list(samples.values()))  # one scale for the figure: all frames are shown
    for key in result["shown"]:
        s = samples[key]
        assert {f"{key}.rgb", f"{key}.depth", f"{key}.flow"} <= set(panels)
        rgb = crop(img, panels[f"{key}.rgb"])
        assert np.median(np.abs(rgb - resampled(s.rgb, panels[f"{key}.rgb"]))) <= 3, f"{key}: RGB is not the sample"
        flow = crop(img, panels[f"{key}.flow"])
        if s.meta["frame"] == K - 1:
            assert s.flow is None
            assert (flow.max(axis=-1) < 30).mean() > 0.8, f"{key}: the last frame's flow panel is not black"
            continue
        assert s.flow is not None and s.flow_mask is not None
        ref = resampled(flow_to_color(s.flow, s.flow_mask, max_flow), panels[f"{key}.flow"]).astype(int)
        assert np.median(np.abs(flow - ref)) <= 4, f"{key}: the flow panel is not the flow's colours"
        # Where the flow is valid the panel shows colour (the wheel's, never black), as the reference does.
        valid = resampled((s.flow_mask == VALID).astype(np.uint8) * 255, panels[f"{key}.flow"]) == 255
        assert valid.mean() > 0.5 and flow[valid].max(axis=-1).min() > 60
    # Each sequence's track is drawn over the map in its own colour.
    track = crop(img, panels["trajectories"])
    assert track.std() > 10
    assert crop(img, panels["altitude"]).std() > 10


@pytest.mark.slow
def test_the_video_holds_the_sequence_side_by_side(flights, tmp_path):
    out = tmp_path / "clip.mp4"
    done = run_cli("preview", str(flights), "--video", str(out), "--sequence", "1")
    assert done.returncode == 0, done.stderr
    assert "sequence 1, 4 frames at 10 Hz" in done.stdout
    cap = cv2.VideoCapture(str(out))
    assert cap.get(cv2.CAP_PROP_FPS) == pytest.approx(10.0)
    frames = []
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        frames.append(frame[:, :, ::-1].astype(int))
    cap.release()
    assert len(frames) == K
    assert all(f.shape == (H, 3 * W, 3) for f in frames)
    clip = [s for s in open_dataset(flights).iter_samples() if s.meta["sequence"] == 1]
    max_flow = figure_max_flow(clip)
    for s, f in zip(clip, frames):
        assert np.median(np.abs(f[:, :W] - s.rgb)) <= 8  # mp4v is lossy
        if s.flow is not None:
            assert np.median(np.abs(f[:, 2 * W :] - flow_to_color(s.flow, s.flow_mask, max_flow))) <= 12
    assert (frames[-1][:, 2 * W :].max(axis=-1) < 40).mean() > 0.8  # the last frame: no flow


@pytest.mark.slow
def test_a_video_of_stills_or_of_a_missing_sequence_is_one_line(flights, tmp_path):
    with pytest.raises(SynthgenError, match="has sequences 0..1; there is no sequence 2"):
        preview_video(flights, tmp_path / "a.mp4", 2)
    stills = tmp_path / "stills"
    shutil.copytree(flights, stills)
    manifest = json.loads((stills / "manifest.json").read_text())
    manifest.pop("kind")
    (stills / "manifest.json").write_text(json.dumps(manifest))
    done = run_cli("preview", str(stills), "--video", str(tmp_path / "b.mp4"))
    assert done.returncode == 1 and done.stderr.count("\n") == 1
    assert "--video needs a sequence dataset" in done.stderr


@pytest.mark.slow
def test_the_dry_run_plans_the_rendered_poses(flights, tmp_path):
    result = dry_run(config(tmp_path / "never"), tmp_path / "dry.png")
    rendered = {(s.meta["sequence"], s.meta["frame"]): s.meta for s in open_dataset(flights).iter_samples()}
    for s in range(S):
        for k in range(K):
            T = np.asarray(rendered[s, k]["T_world_from_cam"])
            np.testing.assert_allclose(result["T_world_from_cam"][s][k], T, rtol=0, atol=1e-9)


def test_a_dry_run_plans_what_the_render_would_and_renders_nothing(tmp_path):
    png = tmp_path / "dry.png"
    out = tmp_path / "never"
    done = cli_in_process(
        "render", "--mesh", str(DEMO_MESH), "--trajectory", "random", "--sequences", str(S), "--frames", str(K),
        "--rate", "10", "--width", str(W), "--height", str(H), "--seed", "5", "--outputs", "rgb,depth,flow",
        "--out", str(out), "--dry-run", "--png", str(png),
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert f"dry run: {S} sequences x {K} frames planned" in done.stderr and str(png) in done.stderr
    assert not out.exists()
    img = cv2.imread(str(png))
    assert img is not None and img.shape[1] == 1600

    cfg = config(out)
    result = dry_run(cfg, tmp_path / "again.png")
    assert set(result["panels"]) == {"trajectories", "altitude"}
    assert result["attempts"] >= S and result["num_samples"] == S * K
    mesh = load_mesh(cfg.mesh, cfg.up_axis)
    source = SequenceSource.for_mesh(cfg, mesh)  # the render's source: its first pose of every frame
    for i in range(S * K):
        pose = source.first(i)
        T = pose.T_local_from_cam.copy()
        T[:3, 3] += mesh.offset
        np.testing.assert_array_equal(result["T_world_from_cam"][pose.sequence][pose.frame], T)
    assert not out.exists()


@pytest.mark.parametrize(
    "args, message",
    [
        ([], "needs --png FILE, --video FILE.mp4 or both"),
        (["--png", "a.png", "--sequence", "1"], "--sequence picks the sequence of --video"),
        (["--video", "a.mp4"], "not a synthgen dataset"),
    ],
)
def test_bad_preview_arguments_are_one_line(tmp_path, args, message):
    done = cli_in_process("preview", str(tmp_path / "nowhere"), *[str(tmp_path / a) if "." in a else a for a in args])
    assert done.returncode == 1 and done.stderr.count("\n") == 1, done.stderr
    assert message in done.stderr


def test_a_bad_sequence_dry_run_is_one_line(tmp_path):
    done = cli_in_process(
        "render", "--mesh", str(DEMO_MESH), "--trajectory", "random", "--frames", "1", "--out",
        str(tmp_path / "x"), "--dry-run", "--png", str(tmp_path / "x.png"),
    )  # fmt: skip
    assert done.returncode == 1 and done.stderr.count("\n") == 1, done.stderr
    assert "--frames must be at least 2" in done.stderr
    assert not (tmp_path / "x.png").exists()


@pytest.mark.slow
def test_a_sequence_with_lidar_paints_each_frames_scan_over_its_rgb(tmp_path):
    """The same flights with and without --lidar (the scan is the host's: RGB and poses are the same), the
    figure of each: the RGB panels differ where the frame's points project (cv2.projectPoints here, from
    the stored LiDAR-frame points and T_cam_from_lidar) and hardly anywhere else."""
    plain_out, lidar_out = tmp_path / "plain", tmp_path / "lidar"
    kw = dict(sequences=1, frames=2, n=2, outputs=("rgb", "depth"))
    render(config(plain_out, **kw), progress=False)
    render(config(lidar_out, lidar="os1-64", **kw), progress=False)
    figures = {}
    for name, out in (("plain", plain_out), ("lidar", lidar_out)):
        png = tmp_path / f"{name}.png"
        result = preview_dataset(out, png, n=2)
        figures[name] = (cv2.imread(str(png))[:, :, ::-1].astype(int), result["panels"])
    (with_scan, panels), (without, plain_panels) = figures["lidar"], figures["plain"]
    assert panels == plain_panels
    for s in open_dataset(lidar_out).iter_samples():
        box = panels[f"{s.key}.rgb"]
        left, top, right, bottom = box
        diff = np.abs(with_scan[top:bottom, left:right] - without[top:bottom, left:right]).sum(axis=-1)
        T = np.asarray(s.meta["lidar"]["T_cam_from_lidar"])
        cam = s.lidar[:, :3].astype(np.float64) @ T[:3, :3].T + T[:3, 3]
        cam = cam[cam[:, 2] > 0]
        uv = cv2.projectPoints(cam, np.zeros(3), np.zeros(3), s.K, None)[0].reshape(-1, 2)
        inside = (np.rint(uv) >= 0).all(1) & (np.rint(uv[:, 0]) < W) & (np.rint(uv[:, 1]) < H)
        assert inside.sum() > 20, f"{s.key}: too few points in view to tell"
        # imshow puts pixel (u, v)'s centre at (u + 0.5, v + 0.5) / (W, H) of the panel's box
        x = np.clip(((uv[inside, 0] + 0.5) * (right - left) / W).astype(int), 0, right - left - 1)
        y = np.clip(((uv[inside, 1] + 0.5) * (bottom - top) / H).astype(int), 0, bottom - top - 1)
        near = np.zeros_like(diff, dtype=bool)
        for dy in (-1, 0, 1):
            for dx in (-1, 0, 1):
                near[np.clip(y + dy, 0, bottom - top - 1), np.clip(x + dx, 0, right - left - 1)] = True
        changed = diff > 30
        assert changed[near].mean() > 0.3, f"{s.key}: the points are not drawn where they project"
        assert changed[~near].mean() < 0.02, f"{s.key}: the panel changed away from the points"
