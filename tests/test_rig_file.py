"""A rig of cameras from a Kalibr camchain or a synthgen rig file: lenses kept, the chain walked the right way."""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation

from synthgen.camera.rig import load_rig
from synthgen.errors import SynthgenError

RADTAN = {"distortion_model": "radtan", "distortion_coeffs": [-0.28, 0.07, 0.0002, 1.8e-05]}
EQUIDISTANT = {"distortion_model": "equidistant", "distortion_coeffs": [-0.013, 0.050, -0.045, 0.012]}


def camera(fx: float, size: tuple[int, int], lens: dict) -> dict:
    return {"camera_model": "pinhole", "intrinsics": [fx, fx * 1.002, size[0] / 2 - 3.5, size[1] / 2 + 2.25],
            "resolution": list(size), "rostopic": "/cam/image_raw", **lens}  # fmt: skip


def body_from_cameras(seed: int, n: int) -> list[np.ndarray]:
    """n cameras on a body, each turned and shifted at random (T_body_from_camN)."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        T = np.eye(4)
        T[:3, :3] = Rotation.from_rotvec(rng.normal(0, 0.6, 3)).as_matrix()
        T[:3, 3] = rng.uniform(-0.3, 0.3, 3)
        out.append(T)
    return out


def write(path, data) -> str:
    path.write_text(yaml.safe_dump(data))
    return str(path)


def test_camchain_chain_is_walked_from_cam0(tmp_path):
    """Kalibr's T_cn_cnm1 takes camera n-1's coordinates to camera n's; the rig's T_cam0_from_camN must take a
    point seen by camera N to where cam0 sees it, which the test checks through the body frame instead."""
    body = body_from_cameras(5, 3)
    lenses = [RADTAN, EQUIDISTANT, RADTAN]
    chain = {}
    for n in range(3):
        entry = camera(400.0 + 50 * n, (640, 480) if n < 2 else (320, 240), lenses[n])
        entry["T_cam_imu"] = np.linalg.inv(body[n]).tolist()  # Kalibr's camchain-imucam keys, read past
        entry["timeshift_cam_imu"] = -8.1e-05
        if n:
            T_cn_cnm1 = np.linalg.solve(body[n], body[n - 1])  # cam(n-1) -> body -> cam(n)
            entry["T_cn_cnm1"] = T_cn_cnm1.tolist()
            entry["cam_overlaps"] = [n - 1]
        chain[f"cam{n}"] = entry
    rig = load_rig(write(tmp_path / "camchain.yaml", chain))

    assert [c.name for c in rig] == ["cam0", "cam1", "cam2"]
    points_body = np.random.default_rng(1).uniform(-5, 5, (20, 3))
    in_cam0 = (np.linalg.inv(body[0]) @ np.c_[points_body, np.ones(20)].T)[:3]
    for n, cam in enumerate(rig):
        in_camN = np.linalg.inv(body[n]) @ np.c_[points_body, np.ones(20)].T
        np.testing.assert_allclose((cam.T_cam0_from_cam @ in_camN)[:3], in_cam0, atol=1e-9)
        assert cam.calibration.distortion.model == lenses[n]["distortion_model"]
        assert cam.calibration.distortion.coeffs == tuple(lenses[n]["distortion_coeffs"])
        assert (cam.calibration.width, cam.calibration.fx) == (640 if n < 2 else 320, 400.0 + 50 * n)


def test_kalibr_example_stereo_pair_puts_cam1_to_the_right(tmp_path):
    """The camchain of Kalibr's documentation (a forward stereo pair, cam1 the right camera): T_c1_c0 moves
    cam0's points 0.11 m to the left, so cam1 sits 0.11 m along cam0's x axis (right, OpenCV axes)."""
    chain = {
        "cam0": camera(461.629, (752, 480), RADTAN),
        "cam1": {
            **camera(458.655, (752, 480), EQUIDISTANT),
            "T_cn_cnm1": [
                [0.99998854, 0.00216014, 0.00427195, -0.11003785],
                [-0.00221074, 0.99992702, 0.01187697, 0.00045792],
                [-0.00424598, -0.01188627, 0.99992034, -0.00064487],
                [0.0, 0.0, 0.0, 1.0],
            ],
        },
    }
    cam0, cam1 = load_rig(write(tmp_path / "chain.yaml", chain))
    np.testing.assert_array_equal(cam0.T_cam0_from_cam, np.eye(4))
    centre = cam1.T_cam0_from_cam[:3, 3]
    assert centre[0] == pytest.approx(0.110, abs=0.001) and abs(centre[1]) < 0.002 and abs(centre[2]) < 0.002
    # both look the same way, within a degree
    assert cam1.T_cam0_from_cam[:3, 2] @ np.array([0, 0, 1.0]) > np.cos(np.radians(1))


def test_synthgen_rig_gives_each_mount_directly(tmp_path):
    """A synthgen rig: T_cam0_from_camN as rows, as 16 numbers or as an OpenCV matrix, kept as given."""
    body = body_from_cameras(9, 4)
    mounts = [np.linalg.solve(body[0], body[n]) for n in range(4)]
    rig_file = {"cam0": camera(300.0, (320, 240), RADTAN)}
    for n, form in zip((1, 2, 3), ("rows", "flat", "opencv")):
        T = mounts[n]
        value = {
            "rows": T.tolist(),
            "flat": T.ravel().tolist(),
            "opencv": {"rows": 4, "cols": 4, "data": T.ravel().tolist()},
        }
        rig_file[f"cam{n}"] = {**camera(280.0, (320, 240), EQUIDISTANT), f"T_cam0_from_cam{n}": value[form]}
    rig = load_rig(write(tmp_path / "rig.yaml", rig_file))
    for n, cam in enumerate(rig):
        np.testing.assert_allclose(cam.T_cam0_from_cam, mounts[n], atol=1e-12)


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda d: d.pop("cam0"), "has no cam0"),
        (lambda d: d.update(cam3=d.pop("cam2")), "numbers its cameras cam0, cam1, cam3"),
        (lambda d: d["cam2"].pop("T_cn_cnm1"), "cam2 has no T_cn_cnm1"),
        (lambda d: d["cam0"].update(T_cn_cnm1=np.eye(4).tolist()), "cam0 is the rig's reference"),
        (lambda d: d["cam2"].update(T_cam0_from_cam2=d["cam2"].pop("T_cn_cnm1")), "mixes Kalibr's T_cn_cnm1 (cam1)"),
        (lambda d: d["cam1"].update(T_cn_cnm1=(2 * np.eye(4)).tolist()), "cam1's T_cn_cnm1 must be a rigid"),
        (lambda d: d["cam1"].update(T_cn_cnm1=[1, 2, 3]), "cam1's T_cn_cnm1 must be 16 numbers"),
        (lambda d: d["cam1"].update(camera_model="omni"), "kalibr cam1 of"),
        (lambda d: d.update(cam1="left"), "cam1 must be a mapping"),
    ],
)
def test_bad_rig_files_are_one_line(tmp_path, change, message):
    chain = {f"cam{n}": camera(400.0, (640, 480), RADTAN) for n in range(3)}
    for n in (1, 2):
        chain[f"cam{n}"]["T_cn_cnm1"] = np.eye(4).tolist()
    change(chain)
    with pytest.raises(SynthgenError, match=None) as exc:
        load_rig(write(tmp_path / "bad.yaml", chain))
    text = str(exc.value)
    assert message in text and "\n" not in text, text


def test_a_file_that_is_no_rig(tmp_path):
    with pytest.raises(SynthgenError, match="does not exist"):
        load_rig(tmp_path / "none.yaml")
    with pytest.raises(SynthgenError, match="has no cam0.*camera_matrix"):
        load_rig(write(tmp_path / "opencv.yaml", {"camera_matrix": [1, 0, 0, 0, 1, 0, 0, 0, 1]}))
