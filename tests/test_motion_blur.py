"""Motion blur (synthgen.camera.motionblur, ``exposure_time_s`` in ``--camera-effects``): the render stays at the
exposure's middle instant and the host averages the linear image along each pixel's flow.

Checked against independent computations: a box blur of a step edge is a linear ramp whose length is
the streak L = v T f / h (speed x exposure / pixel footprint), measured from the blurred profile's edge
spread (variances add under convolution: L^2 / 12 = var(blurred) - var(sharp)); a pure yaw rate blurs
along circles by an arc of radius x angle; the per-row (rolling shutter) form against poses and
projections computed here with OpenCV (cv2.Rodrigues, cv2.projectPoints) and a bilinear sampler written
here. The render tests (slow, tiny) do the same on a Cycles render of a black and white plane and show
that depth is bit for bit the render's, the mid-exposure pose's."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from synthgen.camera.camfx import CameraEffects, srgb_to_linear
from synthgen.camera.model import Distortion, Intrinsics
from synthgen.camera.motion import FrameMotion, constant_velocity
from synthgen.camera.motionblur import MAX_TAPS, motion_blur, seen_at, taps_for
from synthgen.config import RenderConfig
from tests.conftest import opencv_rays

R_NADIR = np.diag([1.0, -1.0, -1.0])  # OpenCV camera looking straight down, x east (world x, y north, z up)


def nadir_pose(height_m: float, R_cam: np.ndarray | None = None) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R_NADIR if R_cam is None else R_NADIR @ R_cam
    T[2, 3] = height_m
    return T


def ramp_length_px(profile: np.ndarray, step_px: float = 1.0) -> float:
    """The length of a rising ramp from 0 to 1: 1 / the slope fitted (least squares) where it is between
    20 % and 80 % (the middle of a box-blurred step is a straight line of slope 1 / L wherever the box is
    longer than the sharp edge's own spread plus the resampling's, a few pixels)."""
    f = np.asarray(profile, dtype=np.float64)
    lo, hi = f[: len(f) // 8].mean(), f[-len(f) // 8 :].mean()
    f = (f - lo) / (hi - lo)
    x = np.arange(len(f)) * step_px
    mid = (f > 0.2) & (f < 0.8)
    assert mid.sum() >= 4, "too few samples on the ramp"
    return float(1.0 / np.polyfit(x[mid], f[mid], 1)[0])


# ------------------------------------------------------------------------------------------- host only
@pytest.mark.parametrize("speed_mps, exposure_s", [(8.0, 0.04), (12.0, 0.05), (30.0, 0.033)])
def test_step_edge_ramp_is_speed_times_exposure_over_footprint(speed_mps, exposure_s):
    """A step across the flight direction, a plane h below: the ramp's length is v T fx / h px."""
    intr = Intrinsics(120, 40, 100.0, 100.0, 59.5, 19.5)
    h = 5.0
    img = np.zeros((40, 120, 3), np.float32)
    img[:, 60:] = 1.0
    depth = np.full((40, 120), h, np.float32)
    motion = constant_velocity(nadir_pose(h), np.array([speed_mps, 0.0, 0.0]))
    out = motion_blur(img, depth, intr, motion, exposure_s)
    expected = speed_mps * exposure_s * intr.fx / h
    row = out.image[20, :, 0]
    measured = ramp_length_px(row)
    print(f"\nL expected {expected:.3f} px, measured {measured:.3f} px, {out.taps} taps")
    assert measured == pytest.approx(expected, rel=0.05)
    # the edge stays where the mid-exposure instant sees it: the ramp's centre at the step (u = 59.5)
    w = np.diff(row.astype(np.float64))
    assert (w * (np.arange(len(w)) + 0.5)).sum() / w.sum() == pytest.approx(59.5, abs=0.05)
    assert np.median(out.streak_px) == pytest.approx(expected, rel=1e-5)


def test_a_yaw_rate_blurs_along_circles_by_radius_times_angle():
    """Turning about the optical axis at w for T: a point at radius rho streaks along an arc of rho w T
    (chord 2 rho sin(w T / 2)). An edge through the principal point, blurred, read along circles of
    three radii: the ramp along the arc grows as rho w T (6, 10, 14 px)."""
    n = 161
    c = (n - 1) / 2
    intr = Intrinsics(n, n, 120.0, 120.0, c, c)
    vv = np.arange(n, dtype=np.float32)[:, None] - c
    img = np.ascontiguousarray(np.broadcast_to((vv > 0)[:, :, None], (n, n, 3)).astype(np.float32))
    depth = np.full((n, n), 10.0, np.float32)
    w, T = 4.0, 0.05  # rad/s, s: 0.2 rad over the exposure
    motion = constant_velocity(nadir_pose(10.0), np.zeros(3), angular_velocity_cam=np.array([0.0, 0.0, w]))
    out = motion_blur(img, depth, intr, motion, T)
    for rho in (30.0, 50.0, 70.0):
        step = 0.25 / rho  # a quarter pixel along the arc
        theta = np.arange(-0.3, 0.3, step)  # across the edge's crossing at angle 0 (x > 0, v rising with theta)
        mx = (c + rho * np.cos(theta)).astype(np.float32)[None]
        my = (c + rho * np.sin(theta)).astype(np.float32)[None]
        blurred = cv2.remap(out.image[:, :, 0], mx, my, cv2.INTER_LINEAR)[0]
        arc_px = ramp_length_px(blurred, 0.25)
        print(f"rho {rho:.0f}: arc ramp {arc_px:.3f} px, expected {rho * w * T:.3f}")
        assert arc_px == pytest.approx(rho * w * T, rel=0.06)
    radius = np.hypot(*np.meshgrid(np.arange(n) - c, np.arange(n) - c)).ravel()
    np.testing.assert_allclose(out.streak_px, 2 * radius * np.sin(w * T / 2), atol=1e-4)  # float32


def world_pose_at(T0: np.ndarray, v: np.ndarray, w: np.ndarray, t: float) -> np.ndarray:
    """A constant-velocity pose at t, composed here: R0 Rodrigues(w t), p0 + v t."""
    T = np.eye(4)
    T[:3, :3] = T0[:3, :3] @ cv2.Rodrigues(np.asarray(w, np.float64) * t)[0]
    T[:3, 3] = T0[:3, 3] + v * t
    return T


def bilinear_replicate(img: np.ndarray, x: float, y: float) -> np.ndarray:
    h, w = img.shape[:2]
    x0, y0 = int(np.floor(x)), int(np.floor(y))
    fx, fy = x - x0, y - y0
    out = np.zeros(img.shape[2:])
    for dx, dy, wt in ((0, 0, (1 - fx) * (1 - fy)), (1, 0, fx * (1 - fy)), (0, 1, (1 - fx) * fy), (1, 1, fx * fy)):
        out += wt * img[min(max(y0 + dy, 0), h - 1), min(max(x0 + dx, 0), w - 1)]
    return out


def test_rolling_shutter_rows_blur_from_their_own_instants():
    """Rows exposed over a readout: row r's depth is from the camera at its own time t_r, and its taps
    are at t_r + tau_k. Where those taps land, and the blurred value, against a computation here:
    undistortion and projection by OpenCV, poses by cv2.Rodrigues, a bilinear sampler of our own."""
    dist = Distortion("radtan", (-0.1, 0.02, 0.001, -0.0005))
    intr = Intrinsics(64, 48, 60.0, 61.0, 32.3, 23.6, distortion=dist)
    K = intr.K
    coeffs = np.array(dist.coeffs)
    rng = np.random.default_rng(4)
    img = rng.uniform(0, 1, (48, 64, 3)).astype(np.float32)
    img = cv2.GaussianBlur(img, (0, 0), 3.0)
    depth = rng.uniform(8.0, 12.0, (48, 64)).astype(np.float32)
    depth[:3, :5] = 0.0  # no surface: not blurred
    T0 = nadir_pose(10.0, cv2.Rodrigues(np.array([0.1, -0.05, 0.3]))[0])
    v, w = np.array([6.0, -3.0, 1.0]), np.array([0.4, -0.2, 0.8])
    motion = constant_velocity(T0, v, angular_velocity_cam=w)
    exposure, readout = 0.02, 0.03
    out = motion_blur(img, depth, intr, motion, exposure, readout)
    n = out.taps
    assert n == taps_for(float(out.streak_px.max()))
    for r, u in ((0, 10), (20, 31), (47, 63), (30, 2)):
        t_r = (r - 23.5) * readout / 48
        ray = opencv_rays(K, dist.as_dict(), np.array([float(u)]), np.array([float(r)]))[0, :2]
        X_world = world_pose_at(T0, v, w, t_r) @ np.append(depth[r, u] * np.append(ray, 1.0), 1.0)
        expected = np.zeros(3)
        for k in range(n):
            tau = ((k + 0.5) / n - 0.5) * exposure
            T_cam_from_world = np.linalg.inv(world_pose_at(T0, v, w, t_r + tau))
            rvec = cv2.Rodrigues(T_cam_from_world[:3, :3])[0]
            q = cv2.projectPoints(X_world[None, :3], rvec, T_cam_from_world[:3, 3], K, coeffs)[0][0, 0]
            expected += bilinear_replicate(img, 2 * u - q[0], 2 * r - q[1]) / n
        # and the taps' geometry itself, at the exposure's end
        T_cam_from_world = np.linalg.inv(world_pose_at(T0, v, w, t_r + exposure / 2))
        rvec = cv2.Rodrigues(T_cam_from_world[:3, :3])[0]
        q_end = cv2.projectPoints(X_world[None, :3], rvec, T_cam_from_world[:3, 3], K, coeffs)[0][0, 0]
        got = seen_at(depth, intr, motion, exposure / 2, readout)[r, u]
        np.testing.assert_allclose(got, q_end, atol=2e-4)  # float32 pixels
        # cv2.remap places its samples to 1/32 px: on this image (gradients < 0.05 / px), < 1e-3
        np.testing.assert_allclose(out.image[r, u], expected, atol=1e-3)
    np.testing.assert_array_equal(out.image[:3, :5], img[:3, :5])


def test_the_global_shutter_is_the_rolling_one_without_readout():
    intr = Intrinsics(40, 30, 40.0, 40.0, 19.5, 14.5)
    img = np.random.default_rng(0).uniform(0, 1, (30, 40, 3)).astype(np.float32)
    depth = np.full((30, 40), 6.0, np.float32)
    motion = constant_velocity(nadir_pose(6.0), np.array([5.0, 2.0, 0.0]), np.array([0.0, 0.0, 0.5]))
    a = motion_blur(img, depth, intr, motion, 0.02)
    b = motion_blur(img, depth, intr, motion, 0.02, 0.0)
    np.testing.assert_array_equal(a.image, b.image)


def test_taps():
    assert taps_for(0.0) == 2 and taps_for(0.5) == 2 and taps_for(7.2) == 9 and taps_for(1e4) == MAX_TAPS


# ---------------------------------------------------------------------------------- the effects' stage
def test_effects_add_nothing_when_off_or_still():
    """No effects, or an exposure time without motion (a still without speed_mps): the bytes go through."""
    intr = Intrinsics(40, 30, 40.0, 40.0, 19.5, 14.5)
    rgb = np.random.default_rng(1).integers(0, 256, (30, 40, 3), dtype=np.uint8)
    depth = np.full((30, 40), 6.0, np.float32)
    moving = constant_velocity(nadir_pose(6.0), np.array([5.0, 0.0, 0.0]))
    out, meta = CameraEffects().apply(rgb, intr, 0, 0, depth=depth, motion=moving)
    assert out.tobytes() == rgb.tobytes() and "motion_blur_px" not in meta
    fx = CameraEffects(exposure_time_s=0.01)
    out, meta = fx.apply(rgb, intr, 0, 0, depth=depth, motion=None)
    assert out.tobytes() == rgb.tobytes() and meta == {"response": {"kind": "srgb"}, "exposure_time_s": 0.01}


def test_blur_in_linear_light_before_the_sensor():
    """The effects' image with an exposure: the render decoded to linear light, blurred, then exposure
    gain and the response, as computed here from the formulas (no noise: deterministic)."""
    intr = Intrinsics(40, 30, 40.0, 40.0, 19.5, 14.5)
    rgb = np.zeros((30, 40, 3), np.uint8)
    rgb[:, 20:] = 255
    rgb[:, 20:, 1] = 128
    depth = np.full((30, 40), 4.0, np.float32)
    motion = constant_velocity(nadir_pose(4.0), np.array([10.0, 0.0, 0.0]))
    fx = CameraEffects(exposure_time_s=0.02, exposure_ev=-0.5)
    out, meta = fx.apply(rgb, intr, 0, 0, depth=depth, motion=motion)
    lin = srgb_to_linear(rgb / 255.0).astype(np.float32)
    blurred = motion_blur(lin, depth, intr, motion, 0.02).image * 2**-0.5
    v = np.clip(blurred, 0, 1)
    expected = np.rint(255 * np.where(v <= 0.0031308, 12.92 * v, 1.055 * v ** (1 / 2.4) - 0.055))
    assert np.abs(out.astype(int) - expected).max() <= 1
    L = 10.0 * 0.02 * 40.0 / 4.0
    assert meta["motion_blur_px"]["median"] == pytest.approx(L) and meta["exposure_time_s"] == 0.02


def test_same_seed_same_bytes():
    intr = Intrinsics(40, 30, 40.0, 40.0, 19.5, 14.5)
    rgb = np.random.default_rng(2).integers(0, 256, (30, 40, 3), dtype=np.uint8)
    depth = np.full((30, 40), 6.0, np.float32)
    fx = CameraEffects(exposure_time_s=(0.005, 0.02), speed_mps=(2.0, 10.0), iso=200.0)
    from synthgen.sensors.rig import SimulatedCamera

    cam = SimulatedCamera(fx, 3)
    runs = [cam.image(5, rgb, intr, depth, cam.still_motion(5, nadir_pose(6.0))) for _ in range(2)]
    assert runs[0][0].tobytes() == runs[1][0].tobytes() and runs[0][1] == runs[1][1]
    assert runs[0][1]["velocity_world"] == list(fx.drawn(3, 5).velocity_world)
    other = cam.image(6, rgb, intr, depth, cam.still_motion(6, nadir_pose(6.0)))
    assert other[0].tobytes() != runs[0][0].tobytes()
    assert SimulatedCamera(CameraEffects(exposure_time_s=0.01), 3).still_motion(5, nadir_pose(6.0)) is None


def test_frame_motion_reference_is_identity():
    motion = FrameMotion(lambda t: np.repeat(nadir_pose(3.0)[None], len(np.atleast_1d(t)), axis=0))
    np.testing.assert_allclose(motion.T_ref_from_cam_at(np.array([0.0, 0.1])), np.repeat(np.eye(4)[None], 2, 0))


# ------------------------------------------------------------------------------------------- a render
SLOPE = 0.05  # the plane z = SLOPE x: depth changes along the flight, so a pose off mid-exposure shows in it


def edge_plane(tmp_path):
    """A 6 m plane, z = SLOPE x, black for x < 0 and white for x > 0: a sharp step across the x axis."""
    from tests.conftest import grid_terrain, write_textured_obj

    v, f = grid_terrain(6.0, 2, height_fn=lambda X, Y: SLOPE * X)
    tex = np.zeros((1024, 1024, 3), np.uint8)
    tex[:, 512:] = 255
    return write_textured_obj(tmp_path / "edge.obj", v, f, tex)


EDGE_INTR = Intrinsics(128, 48, 100.0, 100.0, 63.5, 23.5)  # the camera over the step of ``edge_plane``


def edge_config(path, out, **kw) -> RenderConfig:
    """A job over ``edge_plane`` through ``EDGE_INTR``, Cycles at 16 samples on the CPU."""
    i = EDGE_INTR
    camera = dict(width=i.width, height=i.height, fx=i.fx, fy=i.fy, cx=i.cx, cy=i.cy)
    return RenderConfig.of(mesh=str(path), out=str(out), device="cpu", samples=16, **camera, **kw)


def linear_red(png: bytes) -> np.ndarray:
    """An rgb member's red channel in linear light (IEC 61966-2-1 decoding, written out here)."""
    from synthgen.dataset.codec import decode_png

    c = decode_png(png).astype(np.float64)[:, :, 0] / 255.0
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def heading_along_x(fx: CameraEffects, seed: int) -> int:
    """The first sample index whose drawn heading is within 5 degrees of the x axis (the step's normal)."""
    for i in range(1000):
        v = np.asarray(fx.drawn(seed, i).velocity_world)
        if abs(v[0]) > np.cos(np.radians(5)) * np.linalg.norm(v):
            return i
    raise AssertionError("no heading near x")


@pytest.mark.slow
def test_a_render_blurs_a_step_by_speed_times_exposure_and_keeps_its_depth(tmp_path):
    """A Cycles render (128 x 48) of the step 2 m below a nadir camera, as a still moving at v for an
    exposure T (two of each): the rgb member's ramp across the step, in linear light, is
    L = |v_x| T fx / h px within 5 %, centred where the rendered (mid-exposure) pose sees the step; the
    depth member is byte for byte the one without effects, and that is a ray cast (trimesh) from the
    rendered pose, not from the exposure's start. The same seed gives the same bytes; no effects, the
    render's rgb bytes."""
    from synthgen.camera.pose import Pose
    from synthgen.dataset.codec import decode_depth_exr
    from synthgen.job.shards import scene_spec
    from synthgen.mesh.load import load_mesh
    from synthgen.render.session import BlenderSession
    from synthgen.sensors.rig import Rejections, Rig, SimulatedCamera, encode_sample
    from tests.conftest import reference_depth

    path = edge_plane(tmp_path)
    intr = EDGE_INTR
    h = 2.0
    config = edge_config(path, tmp_path / "o", n=1).resolved()
    mesh = load_mesh(path)
    assert not mesh.offset.any()
    T = nadir_pose(h)
    pose = Pose(0, 0, T, h, 0.0, 0.0, 0.0, 0.0, 60.0, 0.0)
    with BlenderSession(scene_spec(config, mesh), tmp_path / "log.txt") as session:
        session.submit(pose)
        _, frame = session.receive()
    plain = encode_sample(pose, frame, intr, Rejections(), mesh.offset)

    def linear_profile(members) -> np.ndarray:
        return linear_red(members["rgb.png"]).mean(axis=0)

    seed = 11
    for speed, exposure in ((10.0, 0.0125), (16.0, 0.025)):
        fx = CameraEffects(exposure_time_s=exposure, speed_mps=speed)
        index = heading_along_x(fx, seed)
        pose_i = Pose(index, 0, T, h, 0.0, 0.0, 0.0, 0.0, 60.0, 0.0)
        camera = SimulatedCamera(fx, seed)
        on = encode_sample(pose_i, frame, intr, Rejections(), mesh.offset, rig=Rig(camera))
        meta = json.loads(on["json"])["camera_effects"]
        v_cam = T[:3, :3].T @ np.array(meta["velocity_world"])
        expected = abs(v_cam[0]) * exposure * intr.fx / h
        profile = linear_profile(on)[10:118]
        measured = ramp_length_px(profile)
        f = (profile - profile[:12].mean()) / (profile[-12:].mean() - profile[:12].mean())
        centre = 10 + np.interp(0.5, f[20:90], np.arange(20, 90, dtype=np.float64))
        print(
            f"\nv {speed} m/s, T {exposure * 1e3:.1f} ms: L {expected:.2f} px expected, {measured:.2f} measured, "
            f"centre {centre:.2f} (step at {intr.cx}), recorded {meta['motion_blur_px']}"
        )
        assert measured == pytest.approx(expected, rel=0.05)
        assert centre == pytest.approx(intr.cx, abs=0.3)
        assert on["depth.exr"] == plain["depth.exr"]
        again = encode_sample(pose_i, frame, intr, Rejections(), mesh.offset, rig=Rig(SimulatedCamera(fx, seed)))
        assert again == on
    mid = reference_depth(path, intr.K, T, intr.width, intr.height)
    depth = decode_depth_exr(plain["depth.exr"])
    np.testing.assert_allclose(depth, mid, atol=1e-4)
    start = T.copy()
    start[:3, 3] -= np.array([16.0, 0.0, 0.0]) * 0.025 / 2  # where the exposure began
    assert np.abs(depth - reference_depth(path, intr.K, start, intr.width, intr.height)).max() > 5e-3
    off = encode_sample(pose, frame, intr, Rejections(), mesh.offset, rig=Rig(SimulatedCamera(CameraEffects(), seed)))
    assert off["rgb.png"] == plain["rgb.png"] and off["depth.exr"] == plain["depth.exr"]


@pytest.mark.slow
def test_a_sequence_blurs_along_its_trajectory(tmp_path):
    """A 3-frame sequence (128 x 48, 20 Hz) flying over the step at 8 m/s, 2 m up, a 20 ms exposure: in
    every frame the ramp is 8 x 0.02 x 100 / 2 = 8 px within 5 %, centred where each frame's own pose
    sees the step (u = cx - 100 x / 2); frame 0 too, at the trajectory's first instant, half of whose
    exposure lies before it (the motion carries on past the trajectory's start)."""
    from synthgen.job.run import render

    path = edge_plane(tmp_path)
    tum = tmp_path / "line.txt"
    times = np.arange(0.0, 0.5001, 0.05)
    tum.write_text("".join(f"{t:.3f} {-0.4 + 8.0 * t:.6f} 0 2 1 0 0 0\n" for t in times))  # qx = 1: nadir
    fx_file = tmp_path / "blur.yaml"
    fx_file.write_text("exposure_time_s: 0.02\n")
    out = tmp_path / "seq"
    cfg = edge_config(path, out, n=3, trajectory=str(tum), sequences=1, frames=3, camera_effects=str(fx_file))
    render(cfg, progress=False)
    members = read_tar(out / "shards" / "shard-000000.tar")
    for k in (0, 1, 2):
        key = next(n[: -len(".json")] for n in members if n.endswith(".json") and json.loads(members[n])["frame"] == k)
        meta = json.loads(members[key + ".json"])
        profile = linear_red(members[key + ".rgb.png"]).mean(axis=0)
        x = -0.4 + 8.0 * meta["t"]
        step_u = 63.5 - 100.0 * x / 2.0
        window = profile[int(step_u) - 30 : int(step_u) + 31]
        measured = ramp_length_px(window)
        f = (window - window[:8].mean()) / (window[-8:].mean() - window[:8].mean())
        centre = int(step_u) - 30 + np.interp(0.5, f[15:46], np.arange(15, 46, dtype=np.float64))
        print(
            f"\nframe {k}: L {measured:.2f} px (8 expected), centre {centre:.2f} ({step_u:.2f}), "
            f"{meta['camera_effects']['motion_blur_px']}, v {meta['velocity_world']}"
        )
        assert meta["velocity_world"] == pytest.approx([8.0, 0.0, 0.0], abs=1e-6)
        assert measured == pytest.approx(8.0, rel=0.05)
        assert centre == pytest.approx(step_u, abs=0.3)


def read_tar(path):
    import tarfile

    with tarfile.open(path) as tar:
        return {m.name: tar.extractfile(m).read() for m in tar if m.isfile()}


def test_a_sequence_with_a_stills_speed_is_one_line(tmp_path):
    from tests.conftest import cli_in_process

    effects = tmp_path / "fast.yaml"
    effects.write_text("exposure_time_s: 0.01\nspeed_mps: 5\n")
    argv = ["render", "--mesh", "x.obj", "--out", str(tmp_path / "o"), "--n", "4", "--trajectory", "random"]
    result = cli_in_process(*argv, "--frames", "2", "--sequences", "2", "--camera-effects", str(effects))
    assert result.returncode == 1
    assert result.stderr.strip() == (
        "synthgen: error: camera effects fast: speed_mps is a still's speed; a sequence's frames move along its "
        "trajectory (leave speed_mps out)"
    )
    assert not (tmp_path / "o").exists()


@pytest.mark.slow
def test_a_rolling_shutter_render_blurs_each_row_over_its_own_exposure(tmp_path):
    """Rolling shutter and motion blur together on a Cycles render (128 x 48, each row from its own pose,
    30 ms readout), moving at about 16 m/s along x with a 12.5 ms exposure: in every row the step's ramp
    is L = |v_x| T fx / h (10 px) and is centred where that row's pose sees the step, u_r = cx - fx v_x
    t_r / h (a skew of -0.5 px per row): the median ramp within 5 %, the fitted skew within 2 %."""
    import dataclasses

    from synthgen.camera.motion import row_times_s
    from synthgen.camera.pose import Pose
    from synthgen.camera.rolling import RollingShutter
    from synthgen.job.shards import scene_spec
    from synthgen.mesh.load import load_mesh
    from synthgen.render.session import BlenderSession
    from synthgen.sensors.rig import Rejections, Rig, SimulatedCamera, encode_sample

    path = edge_plane(tmp_path)
    intr = EDGE_INTR
    h, readout, exposure, seed = 2.0, 0.03, 0.0125, 11
    config = edge_config(path, tmp_path / "o", n=1).resolved()
    mesh = load_mesh(path)
    fx = CameraEffects(exposure_time_s=exposure, readout_time_s=readout, speed_mps=16.0)
    index = heading_along_x(fx, seed)
    T = nadir_pose(h)
    rows = RollingShutter(fx, seed).still(index, T, intr.height)
    assert rows is not None
    pose = Pose(index, 0, T, h, 0.0, 0.0, 0.0, 0.0, 60.0, 0.0)
    spec = dataclasses.replace(scene_spec(config, mesh), custom_camera=True)
    with BlenderSession(spec, tmp_path / "log.txt") as session:
        session.submit(pose, rows)
        _, frame = session.receive()
    on = encode_sample(pose, frame, intr, Rejections(), mesh.offset, rig=Rig(SimulatedCamera(fx, seed)))
    meta = json.loads(on["json"])["camera_effects"]

    vx = float(np.array(meta["velocity_world"])[0])  # camera x is world x
    expected_L = abs(vx) * exposure * intr.fx / h
    lin = linear_red(on["rgb.png"])
    t_r = row_times_s(intr.height, readout)
    lengths, centres = [], []
    for r in range(intr.height):
        u_r = intr.cx - intr.fx * vx * t_r[r] / h
        lo = int(u_r) - 20
        window = lin[r, lo : lo + 41]
        lengths.append(ramp_length_px(window))
        f = (window - window[:6].mean()) / (window[-6:].mean() - window[:6].mean())
        centres.append(lo + np.interp(0.5, f[8:33], np.arange(8, 33, dtype=np.float64)))
    skew = np.polyfit(np.arange(intr.height), np.array(centres), 1)[0]
    predicted = -intr.fx * vx * (readout / intr.height) / h
    print(
        f"\nramp median {np.median(lengths):.2f} px ({expected_L:.2f} expected), skew {skew:.4f} px/row "
        f"({predicted:.4f}), {meta['motion_blur_px']}"
    )
    assert np.median(lengths) == pytest.approx(expected_L, rel=0.05)
    assert skew == pytest.approx(predicted, rel=0.02)
    residual = np.array(centres) - (intr.cx - intr.fx * vx * t_r / h)
    assert np.abs(residual).max() < 0.5
