"""Camera effects (``--camera-effects``, synthgen.camera.camfx): each effect against its definition, computed
here from the definitions (IEC 61966-2-1's sRGB formulas, the Poisson-Gaussian variance law, the
vignetting polynomial on radii from OpenCV's own undistortion, Pillow's JPEG encoder), determinism, bad
input, and one tiny render with effects on and off."""

from __future__ import annotations

import dataclasses
import io
import json
import tarfile

import cv2
import numpy as np
import pytest
from PIL import Image

from synthgen.camera.camfx import (
    PRESETS,
    CameraEffects,
    Response,
    encode_8bit,
    jpeg_quality_of,
    jpeg_round_trip,
    load_effects,
    standard_normal,
    vignetting_map,
)
from synthgen.camera.model import Distortion, Intrinsics
from synthgen.cli import main
from synthgen.errors import SynthgenError
from tests.conftest import cli_in_process

W, H = 320, 240
PINHOLE = Intrinsics(W, H, 267.0, 267.0, 159.5, 119.5)
LENS = Intrinsics(W, H, 260.0, 262.0, 161.0, 118.0, distortion=Distortion("radtan", (-0.2, 0.05, 0.001, -0.0005)))
IDENTITY = ((0.0, 0.0), (1.0, 1.0))  # a linear response: 8-bit code = round(255 x)


def srgb_decode(c: np.ndarray) -> np.ndarray:
    v = np.asarray(c, dtype=np.float64) / 255.0
    return np.where(v <= 0.04045, v / 12.92, ((v + 0.055) / 1.055) ** 2.4)


def srgb_encode(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0, 1)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * x ** (1 / 2.4) - 0.055)


def flat(code: int, w: int = W, h: int = H) -> np.ndarray:
    return np.full((h, w, 3), code, dtype=np.uint8)


def write(tmp_path, text: str, name: str = "fx.yaml"):
    path = tmp_path / name
    path.write_text(text)
    return path


# ------------------------------------------------------------------------------------------------ noise
@pytest.mark.parametrize("a, read", [(2e-4, 2e-3), (1e-3, 5e-3)])
def test_noise_variance_follows_the_poisson_gaussian_law_in_linear_light(a, read):
    """var(y) = a x + b on flat images, measured in linear light (float), within 3 %."""
    drawn = CameraEffects(noise_gain=a, read_noise=read).draw(np.random.default_rng(0))
    for x in (0.02, 0.1, 0.3, 0.6, 0.85):
        y = drawn.linear_stage(np.full((H, W, 3), x, np.float32), PINHOLE, np.random.default_rng(1))
        assert abs(y.mean() - x) < 1e-3
        assert abs(y.var() / (a * x + read**2) - 1) < 0.03, x


def test_noise_variance_in_the_8_bit_image():
    """End to end through a linear response table: code variance = 255^2 (a x + b) + 1/12 (rounding)."""
    a, read = 1e-3, 4e-3
    fx = CameraEffects(noise_gain=a, read_noise=read, response="table", response_table=IDENTITY)
    for code in (60, 120, 180, 220):
        out, meta = fx.apply(flat(code), PINHOLE, seed=3, index=code)
        x = float(srgb_decode(code))
        expected = 255**2 * (a * x + read**2) + 1 / 12
        assert abs(out.astype(np.float64).var() / expected - 1) < 0.03, code
        assert meta["noise_gain"] == a and meta["read_noise"] == read


def test_normal_deviates_are_standard_normal():
    """The noise's deviates against the standard library's normal distribution: moments, quantiles, the
    largest distance between the two distribution functions (256 levels: a staircase of steps of 1/256,
    so within 1/512 of the normal's, sampling aside), and the tails cut where the docs say (2.9 sigma)."""
    import statistics

    nd = statistics.NormalDist()
    z = standard_normal(np.random.default_rng(0), (1000, 1000)).astype(np.float64)
    assert abs(z.mean()) < 0.003 and abs(z.var() - 1) < 0.005
    p = np.array([0.01, 0.1, 0.3, 0.5, 0.7, 0.9, 0.99])
    want = [nd.inv_cdf(q) for q in p]
    np.testing.assert_allclose(np.quantile(z, p), want, atol=0.02)
    levels, counts = np.unique(z, return_counts=True)
    assert len(levels) == 256
    from scipy.stats import chisquare

    assert chisquare(counts).pvalue > 1e-3  # the 8-bit uniforms: every level equally likely
    below = np.cumsum(counts) / z.size  # the deviates' distribution function at each level
    assert np.abs(below - np.array([nd.cdf(v) for v in levels])).max() < 1 / 512 + 0.002
    assert 2.85 < -levels[0] == levels[-1] < 2.95
    again = standard_normal(np.random.default_rng(0), (1000, 1000))
    assert again.tobytes() == z.astype(np.float32).tobytes()
    # n not a multiple of 8 draws through Generator.bytes: the same bytes as the fast path's
    odd = standard_normal(np.random.default_rng(0), (3, 5))
    assert odd.shape == (3, 5) and odd.dtype == np.float32
    np.testing.assert_array_equal(odd.ravel(), standard_normal(np.random.default_rng(0), (16,))[:15])


def test_iso_reads_the_preset_table():
    fx = CameraEffects.from_dict({"preset": "dji-mini-2", "iso": 400})
    d = fx.draw(np.random.default_rng(0))
    # DJI's table: 4,500 e- of full scale at ISO 100 and 2.5 e- of read noise, both scaled by ISO / 100
    assert d.noise_gain == pytest.approx(4 / 4500) and d.read_noise == pytest.approx(4 * 2.5 / 4500)


# ----------------------------------------------------------------------------------------- vignetting
@pytest.mark.parametrize("intr", [PINHOLE, LENS], ids=["pinhole", "radtan"])
def test_vignetting_is_its_polynomial_of_the_distorted_normalised_radius(intr):
    k = (-0.3, 0.08, -0.01)
    fx = CameraEffects(vignetting=k, response="table", response_table=IDENTITY)
    out, _ = fx.apply(flat(200, intr.width, intr.height), intr, seed=0, index=0)
    u, v = np.meshgrid(np.arange(intr.width), np.arange(intr.height))
    r2 = ((u - intr.cx) / intr.fx) ** 2 + ((v - intr.cy) / intr.fy) ** 2
    expected = 255 * srgb_decode(200) * (1 + k[0] * r2 + k[1] * r2**2 + k[2] * r2**3)
    assert np.abs(out[..., 1] - expected).max() <= 0.51
    assert out[0, 0, 0] < out[intr.height // 2, intr.width // 2, 0]


def test_cos4_vignetting_follows_the_rays_of_the_lens():
    """cos^4 of the ray's angle, the rays from OpenCV's own undistortion of every pixel."""
    u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    pts = np.stack([u.ravel(), v.ravel()], axis=-1)[:, None, :]
    d = LENS.distortion.coeffs
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    xy = cv2.undistortPointsIter(pts, LENS.K, np.array(d[:4]), None, None, criteria)
    xy = xy.reshape(H, W, 2)
    cos4 = (1.0 / (1.0 + (xy**2).sum(-1))) ** 2
    np.testing.assert_allclose(vignetting_map(LENS, "cos4"), cos4, atol=1e-5)


# -------------------------------------------------------------------------------- exposure and balance
def test_exposure_and_white_balance_are_exact_gains_in_linear_light():
    fx = CameraEffects(exposure_ev=-0.7, white_balance=(1.2, 1.0, 0.8))
    lin = np.random.default_rng(0).uniform(0, 1, (H, W, 3)).astype(np.float32)
    out = fx.draw(np.random.default_rng(0)).linear_stage(lin.copy(), PINHOLE, None)
    gains = 2**-0.7 * np.array([1.2, 1.0, 0.8])
    np.testing.assert_allclose(out, lin * gains, rtol=1e-6)
    # and in the 8-bit image, through the sRGB response: within the 16-bit lookup's half code
    codes = np.arange(256, dtype=np.uint8)[None, :, None].repeat(3, axis=2)
    img, meta = fx.apply(codes, Intrinsics(256, 1, 100.0, 100.0, 127.5, 0.0), seed=0, index=0)
    expected = 255 * srgb_encode(srgb_decode(np.arange(256))[:, None] * gains)
    assert np.abs(img[0] - expected).max() <= 0.52
    assert meta["exposure_ev"] == -0.7 and meta["white_balance"] == [1.2, 1.0, 0.8]


# ----------------------------------------------------------------------------------------- response
@pytest.mark.parametrize(
    "response",
    [Response("srgb"), Response("gamma", 1.8), Response("table", table=((0, 0), (0.1, 0.3), (0.5, 0.75), (1, 1)))],
    ids=["srgb", "gamma", "table"],
)
def test_response_round_trip(response):
    x = np.linspace(0, 1, 1001)
    np.testing.assert_allclose(response.decode(response.encode(x)), x, atol=1e-12)
    assert np.all(np.diff(response.encode(x)) > 0)


def test_responses_against_their_definitions():
    x = np.linspace(0, 1, 101)
    np.testing.assert_allclose(Response("srgb").encode(x), srgb_encode(x), atol=1e-12)
    np.testing.assert_allclose(Response("gamma", 2.2).encode(x), x ** (1 / 2.2), atol=1e-12)
    fx = CameraEffects(response="gamma", gamma=2.2)  # the render's sRGB re-encoded by a 2.2 gamma camera
    codes = np.arange(256, dtype=np.uint8)[None, :, None].repeat(3, axis=2)
    img, _ = fx.apply(codes, Intrinsics(256, 1, 100.0, 100.0, 127.5, 0.0), seed=0, index=0)
    assert np.abs(img[0, :, 0] - 255 * srgb_decode(np.arange(256)) ** (1 / 2.2)).max() <= 0.52


@pytest.mark.parametrize("response", [Response("srgb"), *(Response("gamma", g) for g in (0.6, 1.0, 1.8, 2.2, 2.8))])
def test_the_8_bit_codes_are_the_rounded_curve(response):
    """``encode_8bit`` per pixel in float32 against the curve's definition in float64 here (IEC 61966-2-1's
    formulas, x^(1/gamma)): every code is round(255 encode(x)) (half to even), but within 1e-4 of a half
    code; below 0 and above 1 the image saturates. Dense in the sRGB toe and around its end."""
    rng = np.random.default_rng(5)
    x = np.concatenate(
        [
            np.linspace(-0.05, 1.3, 400_000),
            np.linspace(0.0, 0.01, 200_000),  # sRGB's straight segment and where the power takes over
            rng.uniform(0, 1, 200_000) ** 4,  # the dark end, where a gamma is steep
            [0.0, 1.0, 0.0031308, np.nextafter(np.float32(0.0031308), 1)],
        ]
    ).astype(np.float32)
    # an H x W x 3 image, as the effects give it, each channel in another order (a step that treated the
    # channels alike, or only the first, would show)
    img = np.stack([np.roll(x, 100_003 * c) for c in range(3)], axis=-1)[None]
    codes = encode_8bit(img.copy(), response)
    assert codes.dtype == np.uint8 and codes.shape == img.shape
    for c in range(3):
        xc = img[0, :, c]
        ref = xc.astype(np.float64).clip(0, 1)
        exact = 255 * (srgb_encode(ref) if response.kind == "srgb" else ref ** (1 / response.gamma))
        off = codes[0, :, c] != np.rint(exact)
        assert np.abs(exact[off] - np.floor(exact[off]) - 0.5).max(initial=0) < 1e-4, (response, c)
        assert off.mean() < 1e-4
        assert codes[0, xc <= 0, c].max() == 0 and codes[0, xc >= 1, c].min() == 255


def test_a_measured_table_is_looked_up_at_16_bits():
    """A response table: linear quantised to 16 bits (round half up), then its 8-bit code there."""
    table = Response("table", table=((0, 0), (0.1, 0.3), (0.5, 0.75), (1, 1)))
    x = np.linspace(-0.1, 1.1, 300_000).astype(np.float32)
    level = np.clip(np.floor(x.astype(np.float64) * 65535 + 0.5), 0, 65535)
    t = np.asarray(table.table)
    want = np.rint(255 * np.interp(level / 65535, t[:, 0], t[:, 1]))
    codes = encode_8bit(x.reshape(1, -1, 1).repeat(3, axis=2), table)[0, :, 0]
    np.testing.assert_array_equal(codes, want)


def test_an_ideal_camera_changes_no_byte():
    rgb = np.random.default_rng(0).integers(0, 256, (H, W, 3), dtype=np.uint8)
    out, meta = CameraEffects().apply(rgb, PINHOLE, seed=0, index=0)
    assert out is rgb and meta == {"response": {"kind": "srgb"}}


# ----------------------------------------------------------------------------------------- blur, JPEG
def test_gaussian_blur_spreads_an_edge_by_its_sigma():
    img = np.zeros((H, W, 3), np.uint8)
    img[:, W // 2 :] = 255
    out, _ = CameraEffects(blur_sigma_px=1.5).apply(img, PINHOLE, seed=0, index=0)
    row = out[H // 2, :, 0].astype(np.float64) / 255
    from math import erf, sqrt

    edge = W // 2 - 0.5  # between the last dark and the first bright pixel
    expected = [0.5 * (1 + erf((u - edge) / (1.5 * sqrt(2)))) for u in range(W)]
    assert np.abs(row - expected).max() < 0.02  # the sampled Gaussian against the continuous one


def test_psf_is_the_kernel():
    psf = np.zeros((5, 5))
    psf[2, 0] = psf[2, 4] = 1.0  # a double image two pixels either side
    img = np.zeros((H, W, 3), np.uint8)
    img[100, 100] = 200
    out, meta = CameraEffects(psf=tuple(map(tuple, psf))).apply(img, PINHOLE, seed=0, index=0)
    assert out[100, 98, 0] == out[100, 102, 0] == 100 and out[100, 100, 0] == 0
    assert meta["psf_shape"] == [5, 5]


@pytest.mark.parametrize("quality", [30, 75, 90, 95])
def test_jpeg_quality_is_read_back_from_pillows_jpeg(quality):
    """Pillow (libjpeg's standard tables) writes the JPEG; its quality is estimated from its table."""
    buf = io.BytesIO()
    Image.fromarray(np.random.default_rng(0).integers(0, 256, (64, 64, 3), dtype=np.uint8)).save(
        buf, "JPEG", quality=quality
    )
    assert jpeg_quality_of(buf.getvalue()) == quality


def test_jpeg_effect_loses_more_at_lower_quality():
    u, v = np.meshgrid(np.arange(W), np.arange(H))
    img = np.dstack([(127 + 100 * np.sin(u / 3.0 + v / 7.0))] * 3).astype(np.uint8)
    errors = [np.abs(jpeg_round_trip(img, q).astype(int) - img).mean() for q in (30, 70, 95)]
    assert errors[0] > errors[1] > errors[2] > 0
    out, meta = CameraEffects(jpeg_quality=70).apply(img, PINHOLE, seed=0, index=0)
    pil = np.asarray(Image.open(io.BytesIO(cv2.imencode(".jpg", img[:, :, ::-1], [cv2.IMWRITE_JPEG_QUALITY, 70])[1])))
    np.testing.assert_array_equal(out, pil)  # the JPEG's pixels as another decoder reads them
    assert meta["jpeg_quality"] == 70


# -------------------------------------------------------------------------------------- determinism
def test_same_seed_same_bytes_other_index_other_draw():
    fx = PRESETS["dji-mini-2"]
    rgb = np.random.default_rng(0).integers(0, 256, (H, W, 3), dtype=np.uint8)
    a, meta_a = fx.apply(rgb, PINHOLE, seed=7, index=3)
    b, meta_b = fx.apply(rgb, PINHOLE, seed=7, index=3)
    c, meta_c = fx.apply(rgb, PINHOLE, seed=7, index=4)
    d, meta_d = fx.apply(rgb, PINHOLE, seed=8, index=3)
    assert a.tobytes() == b.tobytes() and meta_a == meta_b
    assert meta_a != meta_c and meta_a != meta_d and a.tobytes() != c.tobytes()
    for meta in (meta_a, meta_c, meta_d):
        assert -0.5 <= meta["exposure_ev"] <= 0.5 and 90 <= meta["jpeg_quality"] <= 95
        assert 100 <= meta["iso"] <= 800 and 0.4 <= meta["blur_sigma_px"] <= 0.9
    json.dumps(meta_a)


STRIPPED = {
    "gamma, cos4": CameraEffects(
        exposure_ev=0.2, vignetting="cos4", noise_gain=5e-4, read_noise=2e-3, response="gamma", gamma=2.2
    ),
    "table": CameraEffects(white_balance=(1.1, 1.0, 0.9), noise_gain=1e-3, response="table", response_table=IDENTITY),
}


@pytest.mark.parametrize("name", ["gamma, cos4", "table", "dji-mini-2", "flir-ffy-u3-16s2c"])
def test_the_strips_change_the_cost_not_the_values(name, monkeypatch):
    """The linear steps run ``STRIP_ROWS`` rows at a time: any strip height (one row, one not dividing
    the frame, the whole frame) gives the same bytes, noise included (drawn once in pixel order)."""
    import synthgen.camera.camfx as camfx

    fx = PRESETS.get(name) or STRIPPED[name]
    rgb = np.random.default_rng(1).integers(0, 256, (H + 3, W - 1, 3), dtype=np.uint8)
    intr = Intrinsics(W - 1, H + 3, 267.0, 268.0, 158.7, 121.2)
    outs = []
    for rows in (1, 7, H + 3, 10_000):
        monkeypatch.setattr(camfx, "STRIP_ROWS", rows)
        outs.append(fx.apply(rgb, intr, seed=5, index=2)[0].tobytes())
    assert len(set(outs)) == 1


def test_presets_and_files_load(tmp_path):
    for name in PRESETS:
        assert load_effects(name) == PRESETS[name]
    path = write(tmp_path, "preset: flir-ffy-u3-16s2c\njpeg_quality: [80, 90]\nvignetting: cos4\n")
    fx = load_effects(str(path))
    assert fx.jpeg_quality == (80, 90) and fx.vignetting == "cos4" and fx.name == "fx"
    assert fx.iso == PRESETS["flir-ffy-u3-16s2c"].iso
    assert CameraEffects.from_dict(fx.as_dict()) == fx  # the manifest's record rebuilds the model


# ------------------------------------------------------------------------------------------ bad input
@pytest.mark.parametrize(
    "text, message",
    [
        ("exposure: 1\n", "unknown key 'exposure'"),
        ("blur_sigma_px: -1\n", "blur_sigma_px must not be negative"),
        ("noise_gain: [0.1, -0.1]\n", "noise_gain range [lo, hi] needs lo <= hi"),
        ("read_noise: -0.01\n", "read_noise must not be negative"),
        ("response: table\nresponse_table: [[0, 0], [0.5, 0.7], [0.6, 0.6], [1, 1]]\n", "must be monotonic"),
        ("white_balance: [1, 1]\n", "white_balance takes 3 gains"),
        ("jpeg_quality: 120\n", "jpeg_quality must be in 1-100"),
        ("preset: canon\n", "unknown camera effects preset 'canon'"),
        ("psf: [[1, -1]]\n", "psf must be non-negative"),
    ],
)
def test_bad_effects_files_are_one_line_errors(tmp_path, text, message):
    path = write(tmp_path, text)
    with pytest.raises(SynthgenError, match=message.replace("[", r"\[").replace("]", r"\]")) as exc:
        load_effects(str(path))
    assert "\n" not in str(exc.value)


def test_the_render_command_refuses_a_bad_effects_file_in_one_line(tmp_path, capsys):
    path = write(tmp_path, "exposure_ev: 0\nshutter: 1\n")
    argv = ["render", "--mesh", "m.obj", "--n", "1", "--out", str(tmp_path / "o"), "--camera-effects", str(path)]
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "unknown key 'shutter'" in err


# --------------------------------------------------------------------------------------- the pipeline
def read_tar(path):
    with tarfile.open(path) as tar:
        return {m.name: tar.extractfile(m).read() for m in tar if m.isfile()}


@pytest.mark.slow
def test_a_render_with_effects_off_and_on(tmp_path):
    """Two 64x48 samples rendered three times: default, with an effects file that changes nothing, and
    with the DJI preset. Off: every byte of rgb and depth the default's; on: the rgb is the preset
    applied to the default's rgb with the sample's (seed, index), its draws in the JSON, its model in
    the manifest; the default's records name no camera effects at all."""
    from synthgen.config import RenderConfig
    from synthgen.dataset.codec import decode_png
    from synthgen.job.run import render
    from tests.conftest import DEMO_MESH

    def job(out, **kw):
        cfg = RenderConfig.of(mesh=str(DEMO_MESH), out=str(out), n=2, device="cpu", width=64, height=48, seed=5, **kw)
        render(cfg, progress=False)
        return read_tar(out / "shards" / "shard-000000.tar"), json.loads((out / "manifest.json").read_text())

    default, m_default = job(tmp_path / "default")
    off, m_off = job(tmp_path / "off", camera_effects=str(write(tmp_path, "{}\n", "off.yaml")))
    on, m_on = job(tmp_path / "on", camera_effects="dji-mini-2")
    settings = json.loads((tmp_path / "default" / ".synthgen" / "settings.json").read_text())
    assert "camera_effects" not in m_default and "camera_effects" not in m_default["config"]
    assert "camera_effects" not in settings["settings"]
    assert m_on["camera_effects"] == PRESETS["dji-mini-2"].as_dict()
    intr = Intrinsics(64, 48, *(m_on["camera"]["K"][i][j] for i, j in ((0, 0), (1, 1), (0, 2), (1, 2))))
    for name in default:
        if name.endswith((".rgb.png", ".depth.exr")):
            assert off[name] == default[name]
        if name.endswith(".json"):
            a, b, c = (json.loads(x[name]) for x in (default, off, on))
            assert "camera_effects" not in a and {**b, "camera_effects": None} == {**a, "camera_effects": None}
            expected, drawn = PRESETS["dji-mini-2"].apply(
                decode_png(default[name.replace(".json", ".rgb.png")]), intr, 5, a["index"]
            )
            assert c["camera_effects"] == drawn
            np.testing.assert_array_equal(decode_png(on[name.replace(".json", ".rgb.png")]), expected)
            assert on[name.replace(".json", ".depth.exr")] == default[name.replace(".json", ".depth.exr")]


@pytest.mark.parametrize(
    "fields, message",
    [
        ({"exposure_time_s": -0.01}, "exposure_time_s must not be negative, got -0.01"),
        ({"readout_time_s": [-0.01, 0.02]}, "readout_time_s must not be negative"),
        (
            {"readout_time_s": 0.05, "frame_rate_hz": 30},
            "readout_time_s 0.05 s is longer than the frame interval 0.0333333 s (frame_rate_hz 30)",
        ),
        (
            {"exposure_time_s": [0.01, 0.04], "frame_rate_hz": 30},
            "exposure_time_s 0.04 s is longer than the frame interval",
        ),
        ({"speed_mps": [5, 2]}, "speed_mps range [lo, hi] needs lo <= hi"),
    ],
)
def test_bad_motion_settings_are_one_line(fields, message):
    with pytest.raises(SynthgenError) as err:
        CameraEffects.from_dict(fields, where="camera effects file cam.yaml")
    assert message in str(err.value) and "\n" not in str(err.value)


def test_readout_longer_than_a_sequences_frame_interval_is_one_line(tmp_path):
    effects = tmp_path / "rs.yaml"
    effects.write_text("readout_time_s: 0.03\n")
    argv = ["render", "--mesh", "x.obj", "--out", str(tmp_path / "o"), "--n", "4", "--trajectory", "random"]
    result = cli_in_process(
        *argv, "--frames", "2", "--sequences", "2", "--rate", "50", "--camera-effects", str(effects)
    )
    assert result.returncode == 1
    assert result.stderr.strip() == (
        "synthgen: error: camera effects rs: readout_time_s 0.03 s is longer than the frame interval 0.02 s (--rate 50)"
    )
    assert not (tmp_path / "o").exists()


def test_motion_draws_leave_earlier_draws_as_they_were():
    """Adding the motion keys to an effects file must not change what its other keys draw."""
    base = CameraEffects(exposure_ev=(-1.0, 1.0), blur_sigma_px=(0.2, 0.9))
    moving = dataclasses.replace(base, exposure_time_s=(0.001, 0.01), speed_mps=(2.0, 8.0))
    a, b = base.drawn(7, 3), moving.drawn(7, 3)
    assert (a.exposure_ev, a.blur_sigma_px) == (b.exposure_ev, b.blur_sigma_px)
    assert 0.001 <= b.exposure_time_s <= 0.01
    speed = float(np.hypot(*b.velocity_world[:2]))
    assert 2.0 <= speed <= 8.0 and b.velocity_world[2] == 0.0
    assert "velocity_world" not in a.as_dict() and "exposure_time_s" not in a.as_dict()


def test_the_response_table_equals_the_response_at_every_level():
    """``_lut`` evaluates only near its staircase's steps: every one of its 65536 entries must still be
    the response's own 8-bit code there (sRGB, gammas from 0.3 to 3, measured tables)."""
    from synthgen.camera.camfx import LUT_LEVELS, Response, _codes, _lut

    gammas = np.random.default_rng(0).uniform(0.3, 3.0, 60)
    responses = [Response(), *(Response("gamma", float(g)) for g in gammas)]
    responses += [Response("table", table=((0, 0), (0.1, 0.3), (0.5, 0.8), (1, 1)))]
    responses += [Response("table", table=((0, 0), (0.9, 0.01), (1, 1)))]
    levels = np.arange(LUT_LEVELS)
    for response in responses:
        np.testing.assert_array_equal(_lut(response), _codes(response, levels), err_msg=str(response))
