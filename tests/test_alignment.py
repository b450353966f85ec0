"""Photo/render alignment against a direct computation of the NCC at every shift, written here."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from synthgen.alignment import align
from synthgen.cli import alignment_line
from synthgen.records import twin_distribution


def grad(rgb: np.ndarray) -> np.ndarray:
    grey = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY).astype(np.float64)
    return np.hypot(cv2.Sobel(grey, cv2.CV_64F, 1, 0, ksize=3), cv2.Sobel(grey, cv2.CV_64F, 0, 1, ksize=3))


def direct_ncc(photo, render, valid, dx, dy, m=5):
    """Render pixel (u, v) against photo pixel (u - dx, v - dy) over the core's valid pixels."""
    h, w = valid.shape
    a = grad(photo)[m - dy:h - m - dy, m - dx:w - m - dx][valid[m:h - m, m:w - m]]
    b = grad(render)[m:h - m, m:w - m][valid[m:h - m, m:w - m]]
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


def test_nothing_to_compare_gives_zeros():
    img = np.zeros((40, 50, 3), np.uint8)
    assert align(img, img, np.zeros((40, 50), bool)).as_dict() == {"ncc": 0.0, "shift_px": [0, 0], "best_ncc": 0.0}


def test_the_summary_tells_a_pixel_step_from_a_misregistered_shot():
    shifts = {0: [0, 0], 1: [1, 0], 2: [-1, 1], 3: [0, -3], 4: [5, 2]}
    metas = [{"index": i, "valid_fraction": 1.0, "alignment": {"ncc": 0.5, "shift_px": s, "best_ncc": 0.9}}
             for i, s in shifts.items()]
    a = twin_distribution(metas)["alignment"]
    assert a["shifted"] == [1, 2, 3, 4] and a["misregistered"] == [3, 4]
    assert alignment_line(a["shifted"], a["misregistered"]) == (
        "2 shots look misregistered, 2 px or more off their photos (first index 3: see shift_px in its JSON); "
        "2 line up best 1 px off (within the test's 1 px step)")
    assert alignment_line([1], []) == "1 line up best 1 px off (within the test's 1 px step)"
    assert alignment_line([], []) == "no shot looks shifted against its photo"
