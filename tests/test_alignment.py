"""Photo/render alignment against a direct computation of the NCC at every shift, written here, and
sub-pixel shifts against images drawn from a known continuous picture at known fractional offsets."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from synthgen.camera.alignment import align
from synthgen.cli import alignment_line
from synthgen.commands.preview import alignment_title
from synthgen.sensors.rig import twin_distribution


def grad(rgb: np.ndarray) -> np.ndarray:
    grey = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY).astype(np.float64)
    return np.hypot(cv2.Sobel(grey, cv2.CV_64F, 1, 0, ksize=3), cv2.Sobel(grey, cv2.CV_64F, 0, 1, ksize=3))


def direct_ncc(photo, render, valid, dx, dy, m=5):
    """Render pixel (u, v) against photo pixel (u - dx, v - dy) over the core's valid pixels."""
    h, w = valid.shape
    a = grad(photo)[m - dy : h - m - dy, m - dx : w - m - dx][valid[m : h - m, m : w - m]]
    b = grad(render)[m : h - m, m : w - m][valid[m : h - m, m : w - m]]
    a, b = a - a.mean(), b - b.mean()
    return float((a * b).sum() / np.sqrt((a * a).sum() * (b * b).sum()))


@pytest.mark.parametrize("shift", [(0, 0), (3, -2), (-5, 4)])
def test_every_shift_is_scored_as_the_direct_sum(shift):
    rng = np.random.default_rng(1)
    photo = cv2.GaussianBlur((rng.random((90, 120, 3)) * 255).astype(np.uint8), (7, 7), 2)
    dx, dy = shift
    render = np.roll(photo, (dy, dx), axis=(0, 1))  # the render's content dx right, dy down of the photo's
    render = np.clip(render * 0.7 + 30, 0, 255).astype(np.uint8)  # other exposure
    valid = np.ones((90, 120), bool)
    valid[:30, :40] = False  # no depth there
    a = align(photo, render, valid)
    assert a.shift_px == shift
    assert a.ncc == pytest.approx(direct_ncc(photo, render, valid, 0, 0), abs=1e-6)
    assert a.best_ncc == pytest.approx(direct_ncc(photo, render, valid, dx, dy), abs=1e-6)
    assert a.best_ncc > 0.95
    assert a.subpixel_shift_px == pytest.approx(shift, abs=0.011)  # an integer shift refines to itself
    assert a.best_ncc - 1e-6 <= a.subpixel_ncc <= 1.0


def waves(u: np.ndarray, v: np.ndarray, seed: int = 3) -> np.ndarray:
    """A continuous grey picture: 40 plane waves of 4 to 16 px wavelength in random directions."""
    rng = np.random.default_rng(seed)
    out = np.zeros_like(u)
    for _ in range(40):
        k = 2 * np.pi / rng.uniform(4, 16) * np.array([np.cos(a := rng.uniform(0, 2 * np.pi)), np.sin(a)])
        out += rng.uniform(0.5, 1) * np.cos(k[0] * u + k[1] * v + rng.uniform(0, 2 * np.pi))
    return out


def picture(dx: float, dy: float, gain: float = 1.0, size=(120, 160)) -> np.ndarray:
    """The picture with its content dx right and dy down, sampled at pixel centres, as 8-bit RGB."""
    v, u = np.mgrid[0 : size[0], 0 : size[1]].astype(np.float64)
    grey = waves(u - dx, v - dy)
    grey = 128 + gain * 90 * grey / np.abs(grey).max()
    return np.repeat(np.clip(np.round(grey), 0, 255).astype(np.uint8)[..., None], 3, axis=-1)


@pytest.mark.parametrize("shift", [(0.25, 0.4), (0.7, -0.25), (-1.4, 0.7), (2.6, -3.5)])
def test_a_fractional_shift_is_found_to_a_hundredth(shift):
    photo = picture(0.0, 0.0)
    render = picture(*shift, gain=0.8)  # other exposure too
    valid = np.ones(photo.shape[:2], bool)
    valid[:40, :50] = False
    a = align(photo, render, valid)
    assert a.shift_px == (round(shift[0]), round(shift[1]))
    assert a.subpixel_shift_px == pytest.approx(shift, abs=0.02), a
    assert a.best_ncc <= a.subpixel_ncc <= 1.0 and a.subpixel_ncc > 0.98


def test_a_peak_at_the_edge_of_the_search_is_refined_inwards_only():
    a = align(picture(0.0, 0.0), picture(5.3, 0.2), np.ones((120, 160), bool))
    assert a.shift_px == (5, 0) and a.subpixel_shift_px[0] == 5.0
    assert a.subpixel_shift_px[1] == pytest.approx(0.2, abs=0.05)


def test_nothing_to_compare_gives_zeros():
    img = np.zeros((40, 50, 3), np.uint8)
    assert align(img, img, np.zeros((40, 50), bool)).as_dict() == {
        "ncc": 0.0,
        "shift_px": [0, 0],
        "best_ncc": 0.0,
        "subpixel_shift_px": [0.0, 0.0],
        "subpixel_ncc": 0.0,
    }


def test_a_photo_without_texture_keeps_its_integer_shift():
    grey = np.full((60, 80, 3), 120, np.uint8)
    assert align(grey, grey, np.ones((60, 80), bool)).as_dict() == {
        "ncc": 0.0,
        "shift_px": [0, 0],
        "best_ncc": 0.0,
        "subpixel_shift_px": [0.0, 0.0],
        "subpixel_ncc": 0.0,
    }


def test_the_summary_gives_the_median_shift_and_names_the_misregistered_shots():
    """Misregistered: 1.5 px or more, Euclidean (1.1, 1.1 is 1.56 px off though neither axis is 1.5)."""
    shifts = {0: [0.61, 0.5], 1: [0.71, 0.46], 2: [0.55, 0.62], 3: [1.1, 1.1], 4: [1.4, 0.2], 5: [-3.2, 0.4]}
    metas = [
        {
            "index": i,
            "photo": f"IMG_{i}.JPG",
            "valid_fraction": 1.0,
            "alignment": {
                "ncc": 0.5,
                "shift_px": [round(x), round(y)],
                "best_ncc": 0.9,
                "subpixel_shift_px": [x, y],
                "subpixel_ncc": 0.95,
            },
        }
        for i, (x, y) in shifts.items()
    ]
    a = twin_distribution(metas)["alignment"]
    assert a["misregistered"] == [3, 5] and a["misregistered_photos"] == ["IMG_3.JPG", "IMG_5.JPG"]
    assert a["subpixel_shift_median_px"] == pytest.approx([(0.61 + 0.71) / 2, (0.46 + 0.5) / 2])  # 6 shots
    assert a["shifted"] == [0, 1, 2, 3, 4, 5]  # integer best shifts not zero, as before
    assert alignment_line(a) == (
        "median sub-pixel shift [+0.66, +0.48] px (the render 0.66 px right, 0.48 px down of the photo); "
        "2 shots look misregistered, 1.5 px or more off the photo: 3 (IMG_3.JPG), 5 (IMG_5.JPG) "
        "(see subpixel_shift_px in the shot's JSON)"
    )
    assert alignment_title(metas) == "median shift [+0.66, +0.48] px\n1.5+ px off: 2 (3, 5)"  # the preview's
    assert alignment_title([{"valid_fraction": 1.0, "alignment": None}]) == "no photo aligned"  # a dry run's
    one = twin_distribution(metas[:1] + metas[5:])["alignment"]
    assert alignment_line(one).endswith(
        "1 shot looks misregistered, 1.5 px or more off the photo: 5 (IMG_5.JPG) "
        "(see subpixel_shift_px in the shot's JSON)"
    )
    none = twin_distribution(
        [{**m, "alignment": {**m["alignment"], "subpixel_shift_px": [-0.3, -0.04]}} for m in metas[:3]]
    )["alignment"]
    assert alignment_line(none) == (
        "median sub-pixel shift [-0.30, -0.04] px (the render 0.30 px left, 0.04 px up "
        "of the photo); no shot 1.5 px or more off its photo"
    )


def test_datasets_written_before_subpixel_shifts_count_their_integer_shifts():
    shifts = {0: [0, 0], 1: [1, 0], 2: [-1, 1], 3: [0, -3], 4: [5, 2]}
    metas = [
        {
            "index": i,
            "photo": f"{i}.png",
            "valid_fraction": 1.0,
            "alignment": {"ncc": 0.5, "shift_px": s, "best_ncc": 0.9},
        }
        for i, s in shifts.items()
    ]
    a = twin_distribution(metas)["alignment"]
    assert a["shifted"] == [1, 2, 3, 4] and a["misregistered"] == [3, 4]  # as the 2 px integer bound had it
    assert a["subpixel_shift_median_px"] == [0.0, 0.0]
