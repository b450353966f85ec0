"""``synthgen eval-realism`` and ``synthgen fit-camera``: the figures against scikit-image computed here,
and a synthetic "real camera" (known effects applied to synthetic renders, used as the twin's photos)
recovered within 5 %, with the SSIM gap narrowed on held-out shots."""

from __future__ import annotations

import io
import json
import tarfile
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from skimage.color import deltaE_ciede2000, rgb2gray, rgb2lab
from skimage.metrics import structural_similarity

from synthgen.camera.camfx import CameraEffects, vignetting_polynomial
from synthgen.camera.model import Intrinsics
from synthgen.cli import main
from synthgen.commands.realism import (
    Shot,
    evaluate,
    fit_camera,
    narrowing,
    read_shots,
    register_shot,
    shot_figures,
    split,
)
from synthgen.dataset.codec import encode_depth_exr, encode_json, encode_png
from synthgen.errors import SynthgenError

W, H = 160, 120
DEMO_TEXTURE = Path(__file__).resolve().parents[1] / "meshes" / "demo_terrain.jpg"
INTR = Intrinsics(W, H, 133.0, 133.0, 79.5, 59.5)
TRUE = CameraEffects(
    exposure_ev=0.3,
    white_balance=(1.15, 1.0, 0.85),
    vignetting=(-0.3, 0.05),
    response="gamma",
    gamma=2.0,
    noise_gain=1e-3,
    read_noise=0.01,
    blur_sigma_px=1.0,
)


def mondrian(rng: np.random.Generator) -> np.ndarray:
    """A synthetic render: rectangles of random colours (flat regions at many levels, sharp edges)."""
    img = np.empty((H, W, 3), np.uint8)
    img[:] = rng.integers(10, 250, 3)
    for _ in range(60):
        w, h = rng.integers(6, 40, 2)
        x, y = rng.integers(-10, W), rng.integers(-10, H)
        img[max(y, 0) : y + h, max(x, 0) : x + w] = rng.integers(5, 250, 3)
    return img


def valid_mask() -> np.ndarray:
    valid = np.ones((H, W), bool)
    valid[:12, :30] = False  # a corner off the mesh
    return valid


def terrain(rng: np.random.Generator) -> np.ndarray:
    """A synthetic render of real texture: a crop of the demo terrain's photo texture, reduced 4x."""
    tex = np.asarray(Image.open(DEMO_TEXTURE).convert("RGB"))
    y, x = rng.integers(0, tex.shape[0] - 4 * H), rng.integers(0, tex.shape[1] - 4 * W)
    return np.asarray(Image.fromarray(tex[y : y + 4 * H, x : x + 4 * W]).reduce(4))


def twin_shots(n: int = 8, camera: CameraEffects = TRUE, texture=mondrian) -> list[Shot]:
    rng = np.random.default_rng(0)
    shots = []
    for i in range(n):
        render = texture(rng)
        photo, _ = camera.apply(render, INTR, 99, i)
        shots.append(Shot(i, photo, render, valid_mask(), INTR))
    return shots


def test_figures_are_scikit_images_on_valid_pixels():
    rng = np.random.default_rng(1)
    render = mondrian(rng)
    photo = np.clip(render.astype(int) + rng.integers(-20, 20, render.shape), 0, 255).astype(np.uint8)
    valid = valid_mask()
    got = shot_figures(photo, render, valid)
    _, ssim_map = structural_similarity(rgb2gray(photo / 255.0), rgb2gray(render / 255.0), data_range=1.0, full=True)
    assert got["ssim"] == pytest.approx(ssim_map[valid].mean())
    de = deltaE_ciede2000(rgb2lab(photo[valid] / 255.0), rgb2lab(render[valid] / 255.0))
    assert got["ciede2000_median"] == pytest.approx(np.median(de))

    def energy(img):
        g = rgb2gray(img / 255.0)
        gx, gy = np.diff(g, axis=1)[valid[:, 1:] & valid[:, :-1]], np.diff(g, axis=0)[valid[1:] & valid[:-1]]
        return ((gx**2).sum() + (gy**2).sum()) / (gx.size + gy.size)

    assert got["sharpness_ratio"] == pytest.approx(energy(render) / energy(photo))
    same = shot_figures(render, render, valid)
    assert same["ssim"] == pytest.approx(1.0) and same["ciede2000_median"] == 0 and same["sharpness_ratio"] == 1


@pytest.mark.parametrize("texture", [mondrian, terrain], ids=["rectangles", "terrain"])
def test_noise_fitted_on_jpeg_photos_is_corrected_by_simulation(texture):
    """The known camera's photos written as JPEG 88 (OpenCV's libjpeg, as a camera's own JPEG): the noise
    fitted from the variance model alone comes out far from the truth (the JPEG removes part of the
    noise); the simulated correction brings both within 20 % (measured here: 1-12 %; uncorrected, a was 1.9-4.7x)."""
    import cv2

    import synthgen.commands.realism as realism

    rng = np.random.default_rng(0)
    shots = []
    for i in range(8):
        render = texture(rng)
        camera, _ = TRUE.apply(render, INTR, 99, i)
        ok, buf = cv2.imencode(".jpg", cv2.cvtColor(camera, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 88])
        assert ok
        photo = cv2.imdecode(buf, cv2.IMREAD_COLOR_RGB)
        shots.append(Shot(i, photo, render, valid_mask(), INTR, photo_jpeg=buf.tobytes()))
    fitting, _ = split(shots)
    fit = fit_camera(fitting)
    assert fit.jpeg_quality == 88
    bins = realism._NoiseBins.of(fitting, fit)
    level, var = bins.level, bins.variance([s.photo for s in fitting])
    a0, b0 = realism._fit_ab(level, var, fit)  # the variance model alone
    print(
        f"\n{texture.__name__}: a {fit.noise_gain:.3g} (1e-3; {a0:.3g} uncorrected), "
        f"read {fit.read_noise:.3g} (0.01; {b0:.3g})"
    )
    assert fit.noise_gain == pytest.approx(1e-3, rel=0.2)
    assert fit.read_noise == pytest.approx(0.01, rel=0.2)
    off = abs(np.log(fit.noise_gain / 1e-3)) + abs(np.log(fit.read_noise / 0.01))
    assert abs(np.log(a0 / 1e-3)) + abs(np.log(b0 / 0.01)) > 2 * off


def test_the_noise_fits_variance_model_is_the_cameras_on_flat_images():
    """The variance ``fit-camera`` models for a flat patch (the response's moments over the noise, 8-bit
    rounding before the blur, the blur's share of it, and the blur's own 8-bit rounding) against the
    camera's measured variance of flat images, within 2 %, from the shadows to the highlights."""
    from synthgen.commands.realism import _kernel_energy, _moments

    a, read, gamma, sigma = 1e-3, 0.01, 2.0, 1.0
    fx = CameraEffects(noise_gain=a, read_noise=read, response="gamma", gamma=gamma, blur_sigma_px=sigma)
    intr = Intrinsics(400, 400, 300.0, 300.0, 199.5, 199.5)
    q = 1 / (12 * 255**2)
    for code in (30, 100, 200, 240):
        S = float(((code / 255 + 0.055) / 1.055) ** 2.4)  # the render's sRGB code in linear light
        flat = np.full((400, 400, 3), code, np.uint8)
        measured = np.mean([(fx.apply(flat, intr, 0, i)[0][20:-20, 20:-20] / 255).var() for i in range(4)])
        model = _kernel_energy(sigma) * (_moments(np.array([S]), gamma, a, read**2)[1][0] + q) + q
        assert measured == pytest.approx(model, rel=0.02), code


@pytest.mark.parametrize("texture", [mondrian, terrain], ids=["rectangles", "terrain"])
def test_fit_recovers_a_known_camera_within_5_percent_and_narrows_the_gap(texture):
    shots = twin_shots(texture=texture)
    fitting, held = split(shots)
    assert [s.index for s in held] == [3, 7]
    fit = fit_camera(fitting)
    gains = 2**0.3 * np.array([1.15, 1.0, 0.85])
    np.testing.assert_allclose(fit.gains, gains, rtol=0.05)
    assert fit.gamma == pytest.approx(2.0, rel=0.05)
    r = np.array([0.5, 0.6, np.hypot(W / 2, H / 2) / 133.0])  # the fall-off 1 - V out to the corner (0.75)
    np.testing.assert_allclose(
        1 - vignetting_polynomial(r, fit.vignetting), 1 - vignetting_polynomial(r, (-0.3, 0.05)), rtol=0.05
    )
    assert fit.noise_gain == pytest.approx(1e-3, rel=0.05)
    assert fit.read_noise == pytest.approx(0.01, rel=0.05)
    assert fit.blur_sigma_px == pytest.approx(1.0, rel=0.05)
    # tighter: measured against the noise's mean, the blur is not narrowed by the noise's bias at edges
    # (against the noiseless prediction it came out 0.988 on the terrain here; now 0.997)
    assert fit.blur_sigma_px == pytest.approx(1.0, rel=0.01)
    assert fit.jpeg_quality is None  # PNG photos
    rows = dict(narrowing(fit, held, seed=0))
    before, after = rows["plain render"], rows["+ blur"]
    assert 1 - after["ssim"] < 0.7 * (1 - before["ssim"])  # the SSIM gap narrowed by 30 % or more
    assert after["ciede2000_median"] < 0.6 * before["ciede2000_median"]
    assert abs(np.log(after["sharpness_ratio"])) < 0.2 < abs(np.log(before["sharpness_ratio"]))


def write_twin(root, shots: list[Shot], jpeg_quality: int | None = None):
    """A twin dataset as docs/dataset.md describes it: one shard of samples and a manifest."""
    (root / "shards").mkdir(parents=True)
    shard = root / "shards" / "shard-000000.tar"
    with tarfile.open(shard, "w") as tar:
        for s in shots:
            key = f"{s.index:09d}"
            if jpeg_quality is None:
                photo = ("photo.png", encode_png(s.photo))
            else:
                buf = io.BytesIO()
                Image.fromarray(s.photo).save(buf, "JPEG", quality=jpeg_quality)
                photo = ("photo.jpg", buf.getvalue())
            depth = np.where(s.valid, 10.0, 0.0).astype(np.float32)
            meta = {"index": s.index, "width": W, "height": H, "K": INTR.K.tolist(), "photo": f"{key}.jpg"}
            meta["distortion"] = {"model": "none", "coeffs": []}
            for suffix, data in (
                ("rgb.png", encode_png(s.render)),
                ("depth.exr", encode_depth_exr(depth)),
                photo,
                ("json", encode_json(meta)),
            ):
                info = tarfile.TarInfo(f"{key}.{suffix}")
                info.size = len(data)
                tar.addfile(info, io.BytesIO(data))
    manifest = {
        "format": "synthgen-dataset",
        "format_version": 2,
        "kind": "twin",
        "seed": 0,
        "num_samples": len(shots),
        "camera": {"width": W, "height": H},
        "shards": [{"path": "shards/shard-000000.tar"}],
    }
    (root / "manifest.json").write_text(json.dumps(manifest))
    return root


def test_fit_camera_command_reads_the_jpeg_quality_and_writes_an_effects_file(tmp_path, capsys):
    camera = CameraEffects(exposure_ev=-0.4, white_balance=(0.9, 1.0, 1.1), response="gamma", gamma=2.2)
    twin = write_twin(tmp_path / "twin", twin_shots(4, camera), jpeg_quality=87)
    assert main(["fit-camera", str(twin), "--out", str(tmp_path / "camera.yaml")]) == 0
    out = capsys.readouterr().out
    assert "held out" in out and "+ jpeg" in out
    from synthgen.camera.camfx import load_effects

    fitted = load_effects(str(tmp_path / "camera.yaml"))
    assert fitted.jpeg_quality == 87
    assert fitted.exposure_ev == pytest.approx(-0.4, abs=0.05)  # through JPEG: looser than 5 %
    shots, _ = read_shots(twin)
    assert evaluate(shots, fitted)["total"]["ssim"] > evaluate(shots)["total"]["ssim"]
    # eval-realism with and without the fitted camera, per shot and in total
    assert main(["eval-realism", str(twin), "--json", str(tmp_path / "gap.json")]) == 0
    plain = json.loads((tmp_path / "gap.json").read_text())
    assert main(["eval-realism", str(twin), "--camera-effects", str(tmp_path / "camera.yaml")]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(plain["shots"]) == 4 and lines[-1].startswith("total")
    assert len([x for x in lines if x.startswith("shot ")]) == 8


def test_a_dataset_without_photos_is_refused(tmp_path):
    twin = write_twin(tmp_path / "twin", twin_shots(1))
    with tarfile.open(twin / "shards" / "shard-000000.tar") as tar:
        kept = [(m, tar.extractfile(m).read()) for m in tar if "photo" not in m.name]
    with tarfile.open(twin / "shards" / "shard-000000.tar", "w") as tar:
        for m, data in kept:
            tar.addfile(m, io.BytesIO(data))
    with pytest.raises(SynthgenError, match="holds no shot with a photo"):
        read_shots(twin)


@pytest.mark.slow
def test_fit_camera_on_a_rendered_twin(tmp_path):
    """The whole path: stills of the demo terrain rendered, the known camera applied to them as the
    photos of a twin of the same poses (a poses CSV), the twin rendered by synthgen, then fit-camera."""
    import csv

    from synthgen.config import RenderConfig
    from synthgen.dataset.reader import open_dataset
    from synthgen.job.run import render
    from tests.conftest import DEMO_MESH

    w, h = 96, 72
    common = {"mesh": str(DEMO_MESH), "device": "cpu", "width": w, "height": h, "fx": 80.0, "fy": 80.0}
    render(RenderConfig.of(out=str(tmp_path / "stills"), n=8, seed=2, altitude=(5.0, 15.0), **common), progress=False)
    images = tmp_path / "images"
    images.mkdir()
    rows = [["image", "width", "height", "fx", "fy", "cx", "cy", *(f"T{r}{c}" for r in range(4) for c in range(4))]]
    for s in open_dataset(tmp_path / "stills").iter_samples():
        photo, _ = TRUE.apply(s.rgb, Intrinsics(w, h, s.K[0, 0], s.K[1, 1], s.K[0, 2], s.K[1, 2]), 99, int(s.key))
        Image.fromarray(photo).save(images / f"{s.key}.png")
        rows.append([f"{s.key}.png", w, h, *(s.K[0, 0], s.K[1, 1], s.K[0, 2], s.K[1, 2]), *s.T_world_from_cam.ravel()])
    with open(tmp_path / "twin.csv", "w", newline="") as f:
        csv.writer(f).writerows(rows)
    twin = tmp_path / "twin"
    render(
        RenderConfig.of(out=str(twin), n=0, poses=str(tmp_path / "twin.csv"), images=str(images), **common),
        progress=False,
    )
    assert main(["fit-camera", str(twin), "--out", str(tmp_path / "camera.yaml")]) == 0
    from synthgen.camera.camfx import load_effects

    fitted = load_effects(str(tmp_path / "camera.yaml"))
    assert fitted.exposure_ev == pytest.approx(0.3, abs=0.05)
    assert fitted.gamma == pytest.approx(2.0, rel=0.05)
    assert fitted.blur_sigma_px == pytest.approx(1.0, rel=0.1)
    shots, _ = read_shots(twin)
    held = split(shots)[1]
    assert evaluate(held, fitted)["total"]["ssim"] > evaluate(held)["total"]["ssim"]

    # The twin rendered again with the fitted camera: its rgb members carry the effects (drawn per shot,
    # recorded in the JSON), its photos stay the files they were, and its renders' colours are nearer
    # the photos' (CIEDE2000 median on valid pixels, computed here by scikit-image).
    fitted_twin = tmp_path / "fitted"
    render(
        RenderConfig.of(
            out=str(fitted_twin),
            n=0,
            poses=str(tmp_path / "twin.csv"),
            images=str(images),
            camera_effects=str(tmp_path / "camera.yaml"),
            **common,
        ),
        progress=False,
    )
    plain = {s.key: s for s in open_dataset(twin).iter_samples()}
    with_fx = list(open_dataset(fitted_twin).iter_samples())
    assert len(with_fx) == len(plain) == 8
    gains = []
    for s in with_fx:
        p = plain[s.key]
        assert np.array_equal(s.photo, p.photo)  # the photo member is the photo, untouched
        assert np.array_equal(s.depth, p.depth)  # effects change the rgb member only
        assert not np.array_equal(s.rgb, p.rgb)
        assert s.meta["camera_effects"]["exposure_ev"] == pytest.approx(fitted.exposure_ev)
        expected, _ = fitted.apply(p.rgb, Intrinsics(w, h, *s.K[[0, 1, 0, 1], [0, 1, 2, 2]]), 0, int(s.key))
        assert np.array_equal(s.rgb, expected)  # the same effects the host model gives the plain render
        valid = s.depth > 0
        lab = [rgb2lab(img)[valid] for img in (s.photo, p.rgb, s.rgb)]
        de_plain = float(np.median(deltaE_ciede2000(lab[0], lab[1])))
        de_fitted = float(np.median(deltaE_ciede2000(lab[0], lab[2])))
        gains.append(de_plain - de_fitted)
    assert min(gains) > 0.2 and np.median(gains) > 1.0  # every shot nearer the photo; most by a unit or more


def textured_twin_shots(n: int = 8, shift: tuple[float, float] = (2.3, -1.7), valid_rows: int = H) -> list[Shot]:
    """A twin as photogrammetry gives one: the photo the known camera's image of a fine texture (crops of
    the demo terrain's photo texture), the render that texture reduced 4x and enlarged again (blurrier than
    the photo, textured everywhere) and moved by ``shift`` px (a misregistration); depth on the top
    ``valid_rows`` rows only."""
    import cv2

    rng = np.random.default_rng(0)
    shots = []
    for i in range(n):
        fine = terrain(rng)
        photo, _ = TRUE.apply(fine, INTR, 99, i)
        small = cv2.resize(fine, (W // 4, H // 4), interpolation=cv2.INTER_AREA)
        coarse = cv2.resize(small, (W, H), interpolation=cv2.INTER_LINEAR)
        move = np.float32([[1, 0, shift[0]], [0, 1, shift[1]]])
        render = cv2.warpAffine(coarse, move, (W, H), borderMode=cv2.BORDER_REFLECT)
        valid = valid_mask()
        valid[valid_rows:] = False
        shots.append(Shot(i, photo, render, valid, INTR))
    return shots


def test_fit_on_a_textured_misregistered_twin_whose_render_is_blurrier():
    """Few flat pixels that match, a render blurrier than its photo and 2.9 px off it: the renders are
    warped onto their photos (the flow's median within 0.3 px of the shift), the photometry fitted on
    local means (gains and gamma within 3 %), blur left at 0 with the sharpness ratio and a note, and the
    held-out colour gap narrowed."""
    shots = textured_twin_shots()
    fitting, held = split(shots)
    fit = fit_camera(fitting)
    shift = float(np.hypot(2.3, -1.7))
    assert all(r.warped and abs(r.median_px - shift) < 0.3 and r.registered_share > 0.8 for r in fit.registration)
    assert fit.photometry_on == "local means"
    np.testing.assert_allclose(fit.gains, 2**0.3 * np.array([1.15, 1.0, 0.85]), rtol=0.03)
    assert fit.gamma == pytest.approx(2.0, rel=0.03)
    assert fit.blur_sigma_px == 0.0 and fit.sharpness_ratio < 0.8  # measured 0.62
    assert any("blurrier than the photos" in note and f"{fit.sharpness_ratio:.2f}" in note for note in fit.notes)
    rows = dict(narrowing(fit, held, seed=0))
    assert rows["+ vignetting"]["ciede2000_median"] < 0.6 * rows["plain render"]["ciede2000_median"]


def test_a_twin_with_too_little_depth_is_refused_with_the_share():
    shots = textured_twin_shots(4, valid_rows=int(0.15 * H))  # 12 % of the pixels (the corner is off too)
    share = sum(s.valid.sum() for s in shots) / sum(s.valid.size for s in shots)
    with pytest.raises(SynthgenError, match=rf"only {100 * share:.0f} % of the fitting shots' pixels have depth: "):
        fit_camera(shots)
    fit_camera(textured_twin_shots(4, valid_rows=int(0.3 * H)))  # 27 %: fitted


@pytest.fixture(scope="module")
def hard_twins(tmp_path_factory):
    """Two hard twins of 8 shots (tests/hard_twins.py, JPEG photos): the SfM poses as they come (renders
    3-8.5 px off their photos) and as refined (0.1-0.4 px)."""
    from tests.hard_twins import SMALL_ANGLE_ERROR_DEG, SMALL_POSITION_ERROR_M, make_hard_twin, render_twin

    out = {}
    for name, errors in (("sfm", {}), ("refined", {"position_error_m": SMALL_POSITION_ERROR_M,
                                                    "angle_error_deg": SMALL_ANGLE_ERROR_DEG})):  # fmt: skip
        folder = tmp_path_factory.mktemp(f"hard-{name}")
        tw = make_hard_twin(folder, 8, photo_format="jpg", **errors)
        out[name] = render_twin(tw, folder / "twin")
    return out


@pytest.mark.slow
@pytest.mark.parametrize("which", ["sfm", "refined"])
def test_fit_camera_on_a_hard_twin(hard_twins, which):
    """Photos through tests/hard_twins.CAMERA from a 2 cm texture at the true poses, the twin a decimated
    mesh with an 8 cm texture at poses off by known errors: gains and gamma within 3 % (measured: 0.4 %),
    the vignetting's fall-off within 15 %, JPEG 90 read from the photos, blur 0 with the note (the render is
    blurrier), the held-out colour gap narrowed (by half where the poses were refined, or once the held-out
    renders are warped onto their photos) and the SSIM raised by the photometric effects there."""
    from tests.hard_twins import CAMERA

    shots, seed = read_shots(hard_twins[which])
    fitting, held = split(shots)
    fit = fit_camera(fitting, seed)
    truth = CameraEffects.from_dict(CAMERA)
    print(f"\n{which}: gains {fit.gains} gamma {fit.gamma:.4f} vignetting {fit.vignetting} a {fit.noise_gain:.3g} "
          f"read {fit.read_noise:.3g} sharpness {fit.sharpness_ratio:.3f}")  # fmt: skip
    np.testing.assert_allclose(fit.gains, 2**truth.exposure_ev * np.array(truth.white_balance), rtol=0.03)
    assert fit.gamma == pytest.approx(truth.gamma, rel=0.03)
    r = np.array([0.5, np.hypot(160, 120) / 300.0])
    np.testing.assert_allclose(
        1 - vignetting_polynomial(r, fit.vignetting), 1 - vignetting_polynomial(r, truth.vignetting), rtol=0.15
    )
    assert fit.jpeg_quality == 90
    assert fit.blur_sigma_px == 0.0 and fit.sharpness_ratio < 1 and fit.notes
    assert any(r.warped for r in fit.registration) == (which == "sfm")
    rows = dict(narrowing(fit, held, seed))
    before, after = rows["plain render"], rows["+ jpeg"]
    assert after["ciede2000_median"] < (0.5 if which == "refined" else 0.9) * before["ciede2000_median"]
    if which == "sfm":  # the held-out renders are 3-8.5 px off: compared once warped onto their photos too
        rows = dict(narrowing(fit, [register_shot(s)[0] for s in held], seed))
        before, after = rows["plain render"], rows["+ jpeg"]
        assert after["ciede2000_median"] < 0.5 * before["ciede2000_median"]
    assert rows["+ vignetting"]["ssim"] > before["ssim"]


def test_fit_camera_command_says_what_it_warped_and_why_blur_is_0(tmp_path, capsys):
    twin = write_twin(tmp_path / "twin", textured_twin_shots(4))
    assert main(["fit-camera", str(twin), "--out", str(tmp_path / "camera.yaml")]) == 0
    out = capsys.readouterr().out
    import re

    flows = re.search(r"3 renders were off their photos \(median flow ([\d.]+), ([\d.]+), ([\d.]+) px\): warped", out)
    assert flows and all(abs(float(f) - np.hypot(2.3, 1.7)) < 0.3 for f in flows.groups())
    assert "photometry fitted on local means" in out
    assert "note: the renders are blurrier than the photos (sharpness 0." in out
    from synthgen.camera.camfx import load_effects

    assert load_effects(str(tmp_path / "camera.yaml")).blur_sigma_px is None


def test_a_render_with_no_near_flat_pixel_still_fits_its_noise():
    """A render textured at every pixel (a +-4 code checkerboard over it: no 5 x 5 window within 6 codes)
    fits its noise where it is smoothest (within 12 codes) instead of refusing."""
    import synthgen.commands.realism as realism

    shots = []
    board = np.where((np.add.outer(np.arange(H), np.arange(W)) % 2) == 0, 4, -4)[..., None]
    for s in textured_twin_shots(4, shift=(0.0, 0.0)):
        render = np.clip(s.render.astype(int) + board, 0, 255).astype(np.uint8)
        shots.append(Shot(s.index, s.photo, render, s.valid, s.intr))
    assert not any(realism.flat_mask(s.render, s.valid, 5, 6)[s.valid].any() for s in shots)
    fit = fit_camera(shots)
    assert fit.noise_gain > 0
    np.testing.assert_allclose(fit.gains, 2**0.3 * np.array([1.15, 1.0, 0.85]), rtol=0.05)
