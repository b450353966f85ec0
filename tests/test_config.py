"""Settings: the paper's camera as the default, at any resolution."""

import math

import pytest

from synthgen.config import RenderConfig


@pytest.mark.parametrize("w, h", [(640, 480), (64, 48), (160, 90), (1280, 720)])
def test_default_camera_is_the_papers_lens_with_square_pixels(w, h):
    c = RenderConfig.of(mesh="m.obj", n=1, out="o", width=w, height=h).resolved()
    assert c.camera.fx == c.camera.fy
    # Horizontal field of view of a 4.1439 mm lens on a 4.968 mm wide sensor, whatever the size.
    assert 2 * math.degrees(math.atan(w / 2 / c.camera.fx)) == pytest.approx(
        2 * math.degrees(math.atan(4.968 / 2 / 4.1439))
    )
    assert (c.camera.cx, c.camera.cy) == ((w - 1) / 2, (h - 1) / 2)
    if (w, h) == (640, 480):  # the paper's 4:3 sensor gives the same fy from its height
        assert c.camera.fy == pytest.approx(4.1439 / 3.726 * 480, rel=1e-6)


def test_explicit_fx_sets_fy_unless_given():
    c = RenderConfig.of(mesh="m.obj", n=1, out="o", fx=400.0).resolved()
    assert c.camera.fy == 400.0
    assert RenderConfig.of(mesh="m.obj", n=1, out="o", fx=400.0, fy=401.0).resolved().camera.fy == 401.0
