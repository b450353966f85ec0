"""Ground truth for a real flight: ``synthgen render --poses`` renders the mesh through each shot's camera.

The "flight" is made here: photos are synthgen renders of a textured terrain at known poses through a
distorted lens, written in each source format by a writer following that format's documentation (COLMAP
text and binary, OpenSfM, Pix4D, the poses CSV); the end-to-end checks run on each. Depth is checked against an
independent trimesh ray cast through OpenCV's own undistortion of each pixel centre.
"""

from __future__ import annotations

import csv
import io
import json
import math
import shutil
import struct
from pathlib import Path

import cv2
import numpy as np
import pytest
import trimesh
from PIL import Image

from synthgen.dataset.reader import iter_shard_members, open_dataset
from synthgen.dataset.verify import verify
from tests.conftest import grid_terrain, noise_texture, reference_depth, run_cli, wavy, write_textured_obj

pytestmark = pytest.mark.slow  # module fixtures render flights through the CLI

W, H = 96, 72
LENS = {"model": "radtan", "coeffs": [-0.08, 0.02, 0.001, -0.0005]}
SHIFTED = 2  # this shot's pose is turned so that its render moves SHIFT_PX against its photo
SHIFT_PX = 3


def write_colmap_text(folder: Path, shots: list[tuple[str, np.ndarray]], K: np.ndarray, coeffs: list[float]) -> Path:
    """cameras.txt + images.txt + points3D.txt as COLMAP documents them (one OPENCV camera)."""
    folder.mkdir(parents=True)
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2] + 0.5, K[1, 2] + 0.5
    (folder / "cameras.txt").write_text(
        "# Camera list with one line of data per camera:\n#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n"
        f"1 OPENCV {W} {H} {' '.join(repr(float(v)) for v in (fx, fy, cx, cy, *coeffs))}\n"
    )
    lines = [
        "# Image list with two lines of data per image:",
        "#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME",
        "#   POINTS2D[] as (X, Y, POINT3D_ID)",
    ]
    for k, (name, T_world_from_cam) in enumerate(shots):
        T = np.linalg.inv(T_world_from_cam)  # COLMAP stores cam_from_world
        q = trimesh.transformations.quaternion_from_matrix(T)  # w, x, y, z
        lines += [f"{k + 1} {' '.join(repr(float(v)) for v in (*q, *T[:3, 3]))} 1 {name}", ""]
    (folder / "images.txt").write_text("\n".join(lines) + "\n")
    (folder / "points3D.txt").write_text("# 3D point list (empty)\n")
    return folder


def write_colmap_binary(folder: Path, shots: list[tuple[str, np.ndarray]], K: np.ndarray, coeffs: list[float]) -> Path:
    """cameras.bin + images.bin + points3D.bin in the layout of COLMAP's read_write_model.py (OPENCV = id 4)."""
    folder.mkdir(parents=True)
    params = (K[0, 0], K[1, 1], K[0, 2] + 0.5, K[1, 2] + 0.5, *coeffs)
    (folder / "cameras.bin").write_bytes(
        struct.pack("<Q", 1) + struct.pack("<iiQQ", 1, 4, W, H) + struct.pack("<8d", *params)
    )
    data = struct.pack("<Q", len(shots))
    for k, (name, T_world_from_cam) in enumerate(shots):
        T = np.linalg.inv(T_world_from_cam)
        q = trimesh.transformations.quaternion_from_matrix(T)
        data += struct.pack("<idddddddi", k + 1, *q, *T[:3, 3], 1) + name.encode() + b"\x00" + struct.pack("<Q", 0)
    (folder / "images.bin").write_bytes(data)
    (folder / "points3D.bin").write_bytes(struct.pack("<Q", 0))
    return folder


def write_opensfm(folder: Path, shots: list[tuple[str, np.ndarray]], K: np.ndarray, coeffs: list[float]) -> Path:
    """reconstruction.json as OpenSfM writes it: a brown camera in normalised image coordinates (the
    larger side = 1, origin at the image centre), shots as axis-angle + translation of cam_from_world."""
    folder.mkdir(parents=True, exist_ok=True)
    s = float(max(W, H))
    k1, k2, p1, p2 = coeffs
    camera = {
        "projection_type": "brown",
        "width": W,
        "height": H,
        "focal_x": K[0, 0] / s,
        "focal_y": K[1, 1] / s,
        "c_x": (K[0, 2] - (W - 1) / 2) / s,
        "c_y": (K[1, 2] - (H - 1) / 2) / s,
        "k1": k1,
        "k2": k2,
        "k3": 0.0,
        "p1": p1,
        "p2": p2,
    }
    out = {}
    for name, T_world_from_cam in shots:
        T = np.linalg.inv(T_world_from_cam)
        out[name] = {
            "rotation": cv2.Rodrigues(T[:3, :3])[0].ravel().tolist(),
            "translation": T[:3, 3].tolist(),
            "camera": "v2 test brown",
        }
    path = folder / "reconstruction.json"
    path.write_text(json.dumps([{"cameras": {"v2 test brown": camera}, "shots": out, "points": {}}]))
    return path


def write_pix4d(folder: Path, shots: list[tuple[str, np.ndarray]], K: np.ndarray, coeffs: list[float]) -> Path:
    """*_calibrated_camera_parameters.txt (+ *_offset.xyz) as Pix4D documents it: per image K (pixels from the
    top-left), R1 R2 R3, T1 T2, the camera position and R with m = K [R | -R t] X.

    Pix4D's lens acts on PATB coordinates x_h = X'/Z', y_h = Y'/Z' (X' right, Y' up, looking down -Z'):
    x_h = -a and y_h = b for OpenCV's a = x/z, b = y/z; putting these into its formula
    x_hd = (1 + R1 r^2 + ...) x_h + 2 T1 x_h y_h + T2 (r^2 + 2 x_h^2), u = -f x_hd + c_x, and comparing
    with OpenCV's plumb bob gives T1 = p1, T2 = -p2.
    """
    folder.mkdir(parents=True)
    assert K[0, 0] == K[1, 1]  # Pix4D has one focal length
    k1, k2, p1, p2 = coeffs
    lines = [
        "fileName imageWidth imageHeight",
        "camera matrix K [3x3]",
        "radial distortion [3x1]",
        "tangential distortion [2x1]",
        "camera position t [3x1]",
        "camera rotation R [3x3]",
        "camera model m = K [R|-Rt] X",
        "",
    ]
    for name, T in shots:
        R = T[:3, :3].T
        lines += [
            f"{name} {W} {H}",
            *(" ".join(repr(float(v)) for v in row) for row in K),
            f"{k1!r} {k2!r} 0.0",
            f"{p1!r} {-p2!r}",
            " ".join(repr(float(v)) for v in T[:3, 3]),
            *(" ".join(repr(float(v)) for v in row) for row in R),
        ]
    path = folder / "site_calibrated_camera_parameters.txt"
    path.write_text("\n".join(lines) + "\n")
    (folder / "site_offset.xyz").write_text("2684000.000 1247000.000 400.000\n")
    return path


def write_csv(folder: Path, shots: list[tuple[str, np.ndarray]], K: np.ndarray, coeffs: list[float]) -> Path:
    """The poses CSV as docs/real-flights.md documents it: image, size, K, T_world_from_cam row-major, the lens."""
    folder.mkdir(parents=True)
    head = [
        "image",
        "width",
        "height",
        "fx",
        "fy",
        "cx",
        "cy",
        *(f"T{r}{c}" for r in range(4) for c in range(4)),
        "distortion_model",
        "distortion",
    ]
    rows = [
        [name, W, H, K[0, 0], K[1, 1], K[0, 2], K[1, 2], *T.ravel().tolist(), "radtan", " ".join(map(repr, coeffs))]
        for name, T in shots
    ]
    path = folder / "flight.csv"
    with open(path, "w", newline="") as f:
        csv.writer(f).writerows([head, *rows])
    return path


def write_odm(folder: Path, shots: list[tuple[str, np.ndarray]], K: np.ndarray, coeffs: list[float]) -> Path:
    """An OpenDroneMap project whose textured model is relative to coords.txt (current ODM): a topocentric
    opensfm/reconstruction.json, opensfm/geocoords_transformation.txt (topocentric -> UTM: grid convergence
    and the UTM point scale in its 3x3) and odm_georeferencing/coords.txt; sparse points on the surface."""
    east, north, gamma, scale = 465_000.0, 5_247_000.0, math.radians(0.8), 0.99962
    rot = np.array([[math.cos(gamma), -math.sin(gamma), 0], [math.sin(gamma), math.cos(gamma), 0], [0, 0, 1.0]])
    A, b = rot @ np.diag([scale, scale, 1.0]), np.array([east + 37.25, north - 21.5, 12.0])
    (folder / "odm_georeferencing").mkdir(parents=True)
    (folder / "odm_georeferencing" / "coords.txt").write_text(f"WGS84 UTM 32N\n{east:.0f} {north:.0f}\n")
    M = np.eye(4)
    M[:3, :3], M[:3, 3] = A, b
    opensfm = folder / "opensfm"
    opensfm.mkdir()
    (opensfm / "geocoords_transformation.txt").write_text("\n".join(" ".join(map(repr, r)) for r in M.tolist()))
    offset = np.array([east, north, 0.0])  # mesh = UTM - coords.txt

    def topo(world: np.ndarray) -> np.ndarray:
        return (world + offset - b) @ np.linalg.inv(A).T

    topo_shots = []
    for name, T in shots:  # the camera that A's rotation and b carry onto T
        P = np.eye(4)
        P[:3, :3], P[:3, 3] = rot.T @ T[:3, :3], topo(T[:3, 3])
        topo_shots.append((name, P))
    write_opensfm(opensfm, topo_shots, K, coeffs)
    mesh = trimesh.load(str(folder.parent / "site.obj"), force="mesh", process=False)
    points = topo(mesh.vertices[np.random.default_rng(1).choice(len(mesh.vertices), 300, replace=False)])
    recon = json.loads((opensfm / "reconstruction.json").read_text())
    recon[0]["points"] = {str(i): {"coordinates": p.tolist(), "color": [128, 128, 128]} for i, p in enumerate(points)}
    (opensfm / "reconstruction.json").write_text(json.dumps(recon))
    return folder


WRITERS = {
    "colmap-txt": write_colmap_text,
    "colmap-bin": write_colmap_binary,
    "opensfm": write_opensfm,
    "pix4d": write_pix4d,
    "csv": write_csv,
    "odm": write_odm,
}


def turned(T: np.ndarray, degrees: float) -> np.ndarray:
    """The same camera turned about its own y axis (OpenCV: down): the image content moves sideways."""
    a = math.radians(degrees)
    R = np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])
    out = T.copy()
    out[:3, :3] = T[:3, :3] @ R
    return out


@pytest.fixture(scope="module")
def photos(tmp_path_factory):
    """A textured terrain and four synthgen renders of it through LENS at known poses: the flight's photos."""
    tmp = tmp_path_factory.mktemp("flight")
    v, f = grid_terrain(120.0, 31, wavy)
    mesh = write_textured_obj(tmp / "site.obj", v, f, noise_texture(128))
    done = run_cli(
        "render",
        "--mesh",
        str(mesh),
        "--n",
        "4",
        "--width",
        str(W),
        "--height",
        str(H),
        "--device",
        "cpu",
        "--altitude",
        "8",
        "20",
        "--distortion-model",
        LENS["model"],
        "--distortion",
        *map(str, LENS["coeffs"]),
        "--out",
        str(tmp / "photos_ds"),
        "--quiet",
    )
    assert done.returncode == 0, done.stderr
    images = tmp / "images"
    images.mkdir()
    shots, truth = [], []
    for s in open_dataset(tmp / "photos_ds").iter_samples():
        name = f"IMG_{int(s.key):04d}.png"
        (images / name).write_bytes(_png(s.rgb))
        T = s.T_world_from_cam
        truth.append(T)
        shots.append((name, turned(T, math.degrees(math.atan(SHIFT_PX / s.K[0, 0]))) if int(s.key) == SHIFTED else T))
    K = np.array(open_dataset(tmp / "photos_ds").manifest["camera"]["K"])
    return {"mesh": mesh, "shots": shots, "truth": truth, "images": images, "K": K, "tmp": tmp}


def render_twin(photos, fmt: str, out: Path) -> dict:
    source = WRITERS[fmt](photos["tmp"] / f"model-{out.name}", photos["shots"], photos["K"], LENS["coeffs"])
    done = run_cli(
        "render",
        "--mesh",
        str(photos["mesh"]),
        "--poses",
        str(source),
        "--images",
        str(photos["images"]),
        "--out",
        str(out),
        "--device",
        "cpu",
        "--quiet",
    )
    assert done.returncode == 0, done.stderr
    return {**photos, "out": out, "model": source}


@pytest.fixture(scope="module")
def flight(photos):
    return render_twin(photos, "colmap-txt", photos["tmp"] / "twin")


@pytest.fixture(scope="module", params=list(WRITERS))
def each_format(photos, request):
    return render_twin(photos, request.param, photos["tmp"] / f"twin-{request.param}")


def _png(rgb: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(".png", np.ascontiguousarray(rgb[:, :, ::-1]))
    assert ok
    return buf.tobytes()


def test_every_shot_is_rendered_at_its_pose_with_its_lens(each_format):
    flight = each_format
    ds = open_dataset(flight["out"])
    assert ds.manifest["kind"] == "twin" and len(ds) == 4
    lens = ds.manifest["camera"]["distortion"]
    pad = lambda c: list(c) + [0.0] * (8 - len(c))  # noqa: E731 (OpenSfM's brown and Pix4D carry a k3 of 0)
    assert lens["model"] == LENS["model"] and pad(lens["coeffs"]) == pad(LENS["coeffs"])
    for s, (name, T) in zip(ds.iter_samples(), flight["shots"]):
        assert s.meta["photo"] == name
        assert np.abs(s.T_world_from_cam[:3, 3] - T[:3, 3]).max() < 1e-3  # 1 mm
        cos = (np.trace(s.T_world_from_cam[:3, :3].T @ T[:3, :3]) - 1) / 2
        assert math.degrees(math.acos(min(1.0, cos))) < 0.01
        np.testing.assert_allclose(s.K, flight["K"], atol=1e-9)


def test_depth_matches_an_independent_ray_cast_and_is_zero_off_the_mesh(each_format):
    flight = each_format
    for s in open_dataset(flight["out"]).iter_samples():
        ref = reference_depth(flight["mesh"], s.K, s.T_world_from_cam, W, H, distortion=s.meta["distortion"])
        hit = np.isfinite(ref)
        assert hit.mean() > 0.5
        assert (s.depth[~hit] == 0).all()
        both = hit & (s.depth > 0)
        assert both.mean() > 0.97 * hit.mean()  # silhouette pixels may differ
        assert np.median(np.abs(s.depth[both] - ref[both])) < 1e-3
        assert s.meta["valid_fraction"] == pytest.approx((s.depth > 0).mean())


def test_alignment_is_exact_for_true_poses_and_reports_a_turned_one(each_format):
    flight = each_format
    metas = [s.meta for s in open_dataset(flight["out"]).iter_samples()]
    K = flight["K"]
    for m in metas:
        a = m["alignment"]
        if m["index"] == SHIFTED:
            # Where the turned camera sees the point its photo shows at the image centre, by projection.
            T_true, T_turned = flight["truth"][SHIFTED], flight["shots"][SHIFTED][1]
            p_cam = np.array([0.0, 0.0, 15.0])
            p_world = T_true[:3, :3] @ p_cam + T_true[:3, 3]
            q = np.linalg.inv(T_turned) @ np.append(p_world, 1.0)
            du = K[0, 0] * q[0] / q[2]
            assert abs(du) == pytest.approx(SHIFT_PX, abs=0.05)
            assert a["shift_px"] == [round(du), 0], a
            assert a["best_ncc"] > a["ncc"] + 0.1
        else:
            assert a["shift_px"] == [0, 0] and a["ncc"] > 0.99, a
    stats = open_dataset(flight["out"]).manifest["stats"]
    assert stats["alignment"]["shifted"] == stats["alignment"]["misregistered"] == [SHIFTED] and stats["photos"] == 4


def test_the_photo_is_kept_beside_the_render(flight):
    for s in open_dataset(flight["out"]).iter_samples():
        assert s.photo is not None and s.photo.shape == (H, W, 3)
    assert verify(flight["out"]) == ([], 4)


def test_a_missing_photo_is_a_warning_and_the_shot_still_renders(flight, tmp_path):
    images = tmp_path / "images"
    shutil.copytree(flight["images"], images)
    (images / "IMG_0001.png").unlink()
    done = run_cli(
        "render",
        "--mesh",
        str(flight["mesh"]),
        "--poses",
        str(flight["model"]),
        "--images",
        str(images),
        "--out",
        str(tmp_path / "twin"),
        "--device",
        "cpu",
        "--quiet",
        "--n",
        "2",
    )
    assert done.returncode == 0, done.stderr
    assert (
        "1 of 2 photos not found (first IMG_0001.png: looked for IMG_0001.png or "
        f"IMG_0001.png.{{tif,tiff,jpg,jpeg,png}} (any case) in {images}); those shots are rendered without a "
        "photo\n"
    ) in done.stderr, done.stderr
    first, second = open_dataset(tmp_path / "twin").iter_samples()
    assert first.photo is not None and second.photo is None and second.meta["alignment"] is None


def test_half_the_size_scales_the_camera_and_the_photos(flight, tmp_path):
    done = run_cli(
        "render",
        "--mesh",
        str(flight["mesh"]),
        "--poses",
        str(flight["model"]),
        "--images",
        str(flight["images"]),
        "--out",
        str(tmp_path / "half"),
        "--device",
        "cpu",
        "--quiet",
        "--n",
        "1",
        "--width",
        str(W // 2),
    )
    assert done.returncode == 0, done.stderr
    s = next(open_dataset(tmp_path / "half").iter_samples())
    K = flight["K"]
    assert s.depth.shape == (H // 2, W // 2) and s.photo.shape == (H // 2, W // 2, 3)
    np.testing.assert_allclose(s.K[0], [K[0, 0] / 2, 0, (K[0, 2] + 0.5) / 2 - 0.5], atol=1e-9)
    assert json.loads((tmp_path / "half" / "manifest.json").read_text())["camera"]["width"] == W // 2


def test_a_reconstruction_off_the_mesh_is_refused_with_its_fit(flight, tmp_path):
    """Sparse points 30 m above the surface: the frame does not fit the mesh; one line says by how much."""
    model = tmp_path / "model"
    shutil.copytree(flight["model"], model)
    tm = trimesh.load(str(flight["mesh"]), force="mesh", process=False)
    top = tm.vertices[np.random.default_rng(0).choice(len(tm.vertices), 200, replace=False)] + [0.0, 0.0, 30.0]
    (model / "points3D.txt").write_text(
        "".join(f"{k + 1} {x!r} {y!r} {z!r} 128 128 128 0.5 1 0\n" for k, (x, y, z) in enumerate(top))
    )
    done = run_cli(
        "render",
        "--mesh",
        str(flight["mesh"]),
        "--poses",
        str(model),
        "--out",
        str(tmp_path / "twin"),
        "--device",
        "cpu",
        "--quiet",
    )
    assert done.returncode == 1
    error = [line for line in done.stderr.splitlines() if line.startswith("synthgen: error:")]
    assert len(error) == 1 and "0% of 200 sparse points within 1 m" in error[0], done.stderr
    assert not (tmp_path / "twin" / "manifest.json").exists()


def test_two_workers_write_the_same_bytes(flight, tmp_path):
    args = [
        "render",
        "--mesh",
        str(flight["mesh"]),
        "--poses",
        str(flight["model"]),
        "--images",
        str(flight["images"]),
        "--device",
        "cpu",
        "--quiet",
        "--shard-size",
        "1",
    ]
    assert run_cli(*args, "--out", str(tmp_path / "two"), "--workers", "2").returncode == 0
    one = run_cli(*args, "--out", str(tmp_path / "one"))
    assert one.returncode == 0, one.stderr
    for name in ["manifest.json"] + [f"shards/shard-{s:06d}.tar" for s in range(4)]:
        assert (tmp_path / "one" / name).read_bytes() == (tmp_path / "two" / name).read_bytes(), name


def test_preview_shows_photo_render_depth_and_overlay_per_shot(flight, tmp_path):
    """The overlay is photo in red, render in cyan: grey where they agree, coloured fringes for the turned shot."""
    png = tmp_path / "twin.png"
    done = run_cli("preview", str(flight["out"]), "--png", str(png), "--n", "4")
    assert done.returncode == 0, done.stderr
    image = cv2.imread(str(png))[:, :, ::-1].astype(np.int64)
    from synthgen.commands.preview import preview_dataset

    panels = preview_dataset(flight["out"], tmp_path / "again.png", n=4)["panels"]
    for key in [f"{i:09d}" for i in range(4)]:
        assert {f"{key}.{p}" for p in ("photo", "render", "depth", "overlay")} <= set(panels)

    def colour(key: str) -> float:
        left, top, right, bottom = panels[f"{key}.overlay"]
        crop = image[top + 2 : bottom - 2, left + 2 : right - 2]
        return float(np.abs(crop[..., 0] - crop[..., 1]).mean())

    aligned = [colour(f"{i:09d}") for i in range(4) if i != SHIFTED]
    assert colour(f"{SHIFTED:09d}") > 3 * max(aligned), (colour(f"{SHIFTED:09d}"), aligned)


def test_a_flight_writes_normals_when_asked(flight, tmp_path):
    done = run_cli(
        "render",
        "--mesh",
        str(flight["mesh"]),
        "--poses",
        str(flight["model"]),
        "--images",
        str(flight["images"]),
        "--out",
        str(tmp_path / "twin"),
        "--device",
        "cpu",
        "--quiet",
        "--n",
        "1",
        "--outputs",
        "rgb,depth,normal",
    )
    assert done.returncode == 0, done.stderr
    s = next(open_dataset(tmp_path / "twin").iter_samples())
    seen = s.depth > 0
    assert s.normal is not None and np.allclose(np.linalg.norm(s.normal[seen], axis=-1), 1.0, atol=1e-4)
    assert (s.normal[seen][:, 2] < 0).mean() > 0.99  # a terrain seen from above faces the camera (-z)
    assert verify(tmp_path / "twin") == ([], 1)


def test_shots_with_cameras_of_their_own(photos, tmp_path):
    """COLMAP gives every image its own camera by default: each shot renders through its own K and lens."""
    other = {"model": "radtan", "coeffs": [-0.02, 0.005, -0.0008, 0.0006]}
    done = run_cli(
        "render",
        "--mesh",
        str(photos["mesh"]),
        "--n",
        "2",
        "--seed",
        "5",
        "--width",
        str(W),
        "--height",
        str(H),
        "--fx",
        "70.0",
        "--fy",
        "71.5",
        "--cx",
        "46.2",
        "--cy",
        "36.1",
        "--distortion-model",
        other["model"],
        "--distortion",
        *map(str, other["coeffs"]),
        "--device",
        "cpu",
        "--altitude",
        "8",
        "20",
        "--out",
        str(tmp_path / "photos2"),
        "--quiet",
    )
    assert done.returncode == 0, done.stderr
    images = tmp_path / "images"
    shutil.copytree(photos["images"], images)
    cams = {"1": (photos["K"], LENS["coeffs"])}
    shots = [(name, T, "1") for name, T in photos["shots"]]
    for s in open_dataset(tmp_path / "photos2").iter_samples():
        name = f"OTHER_{int(s.key):04d}.png"
        (images / name).write_bytes(_png(s.rgb))
        cams[str(2 + int(s.key))] = (s.K, other["coeffs"])
        shots.append((name, s.T_world_from_cam, str(2 + int(s.key))))
    model = tmp_path / "sparse"
    model.mkdir()
    (model / "cameras.txt").write_text(
        "".join(
            f"{i} OPENCV {W} {H} "
            f"{' '.join(repr(float(v)) for v in (K[0, 0], K[1, 1], K[0, 2] + 0.5, K[1, 2] + 0.5, *c))}\n"
            for i, (K, c) in cams.items()
        )
    )
    lines = []
    for k, (name, T_world_from_cam, cam) in enumerate(shots):
        T = np.linalg.inv(T_world_from_cam)
        q = trimesh.transformations.quaternion_from_matrix(T)
        lines += [f"{k + 1} {' '.join(repr(float(v)) for v in (*q, *T[:3, 3]))} {cam} {name}", ""]
    (model / "images.txt").write_text("\n".join(lines) + "\n")
    done = run_cli(
        "render",
        "--mesh",
        str(photos["mesh"]),
        "--poses",
        str(model),
        "--images",
        str(images),
        "--out",
        str(tmp_path / "twin"),
        "--device",
        "cpu",
        "--quiet",
    )
    assert done.returncode == 0, done.stderr
    by_name = {name: (T, cams[cam]) for name, T, cam in shots}
    seen = set()
    for s in open_dataset(tmp_path / "twin").iter_samples():
        T, (K, coeffs) = by_name[s.meta["photo"]]
        np.testing.assert_allclose(s.K, K, atol=1e-9)
        assert s.meta["distortion"] == {"model": "radtan", "coeffs": coeffs}
        ref = reference_depth(photos["mesh"], s.K, s.T_world_from_cam, W, H, distortion=s.meta["distortion"])
        both = np.isfinite(ref) & (s.depth > 0)
        assert both.mean() > 0.9 and np.median(np.abs(s.depth[both] - ref[both])) < 1e-3
        a = s.meta["alignment"]
        if not s.meta["photo"].endswith(f"{SHIFTED:04d}.png") or s.meta["photo"].startswith("OTHER"):
            assert a["shift_px"] == [0, 0] and a["ncc"] > 0.99, (s.meta["photo"], a)
        seen.add(s.meta["photo"][:5])
    assert seen == {"IMG_0", "OTHER"}
    assert verify(tmp_path / "twin") == ([], 6)


def test_a_dry_run_of_a_flight_maps_its_shots_without_rendering(flight, tmp_path):
    png = tmp_path / "dry.png"
    done = run_cli(
        "render",
        "--mesh",
        str(flight["mesh"]),
        "--poses",
        str(flight["model"]),
        "--out",
        str(tmp_path / "twin"),
        "--dry-run",
        "--png",
        str(png),
    )
    assert done.returncode == 0, done.stderr
    assert "dry run: 4 shots" in done.stderr and png.read_bytes()[:4] == b"\x89PNG"
    assert not (tmp_path / "twin").exists()
    # the coverage it reports is a ray cast's: every shot of this flight sees mesh in every grid cell
    assert "fills 100% of a view on average (min 100%)" in done.stderr, done.stderr


def jpeg_flight(flight, folder: Path, orientation: int | None = None) -> tuple[Path, Path]:
    """(model, images) of the flight with its photos as JPEGs (written by Pillow, with an EXIF orientation
    tag when given: the stored pixels stay the camera's)."""
    images = folder / "jpeg"
    images.mkdir()
    for png in sorted(flight["images"].glob("*.png")):
        img = Image.open(png)
        exif = img.getexif()
        if orientation is not None:
            exif[0x0112] = orientation
        img.save(images / png.with_suffix(".jpg").name, "JPEG", quality=92, exif=exif)
    model = folder / "model"
    model.mkdir()
    for name in ("cameras.txt", "points3D.txt"):
        shutil.copy(flight["model"] / name, model / name)
    (model / "images.txt").write_text((flight["model"] / "images.txt").read_text().replace(".png", ".jpg"))
    return model, images


def test_jpeg_photos_are_kept_as_they_are_or_resized_as_jpeg(flight, tmp_path):
    """Drone photos are JPEGs: at their own size the member is the file's bytes; resized, a JPEG again."""
    model, images = jpeg_flight(flight, tmp_path)
    for size, out in ((None, "full"), (W // 2, "half")):
        args = ["--width", str(size)] if size else []
        done = run_cli(
            "render",
            "--mesh",
            str(flight["mesh"]),
            "--poses",
            str(model),
            "--images",
            str(images),
            "--out",
            str(tmp_path / out),
            "--device",
            "cpu",
            "--quiet",
            "--n",
            "2",
            *args,
        )
        assert done.returncode == 0, done.stderr
        for key, members in iter_shard_members(open_dataset(tmp_path / out).shard_paths[0]):
            assert "photo.jpg" in members and members["photo.jpg"][:2] == b"\xff\xd8"
            if size is None:
                assert members["photo.jpg"] == (images / f"IMG_{int(key):04d}.jpg").read_bytes()
        for s in open_dataset(tmp_path / out).iter_samples():
            assert s.photo.shape == s.rgb.shape
            assert s.meta["alignment"]["shift_px"] == [0, 0] and s.meta["alignment"]["ncc"] > 0.9, s.meta["alignment"]


def test_an_exif_orientation_is_not_applied_and_not_kept(flight, tmp_path):
    """A photo tagged "rotate 90" (EXIF 6) holds the pixels the reconstruction calibrated, as OpenSfM and
    COLMAP read them: it renders aligned, and its member is written without the tag, so that a reader that
    applies tags (OpenCV's default) gets the same pixels."""
    model, images = jpeg_flight(flight, tmp_path, orientation=6)
    assert cv2.imread(str(images / "IMG_0000.jpg")).shape == (W, H, 3)  # what a tag-applying reader sees
    done = run_cli(
        "render",
        "--mesh",
        str(flight["mesh"]),
        "--poses",
        str(model),
        "--images",
        str(images),
        "--out",
        str(tmp_path / "twin"),
        "--device",
        "cpu",
        "--quiet",
        "--n",
        "2",
    )
    assert done.returncode == 0, done.stderr
    for _key, members in iter_shard_members(open_dataset(tmp_path / "twin").shard_paths[0]):
        data = members["photo.jpg"]
        assert Image.open(io.BytesIO(data)).getexif().get(0x0112, 1) == 1
        assert cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR).shape == (H, W, 3)
    for s in open_dataset(tmp_path / "twin").iter_samples():
        assert s.photo.shape == (H, W, 3)
        assert s.meta["alignment"]["shift_px"] == [0, 0] and s.meta["alignment"]["ncc"] > 0.9, s.meta["alignment"]


def test_a_photo_of_another_shape_than_its_camera_is_refused(flight, tmp_path):
    """A photo turned by another tool (stored 72 x 96 for a 96 x 72 camera) is not this camera's picture."""
    images = tmp_path / "images"
    shutil.copytree(flight["images"], images)
    turned = cv2.rotate(cv2.imread(str(images / "IMG_0001.png")), cv2.ROTATE_90_CLOCKWISE)
    cv2.imwrite(str(images / "IMG_0001.png"), turned)
    done = run_cli(
        "render",
        "--mesh",
        str(flight["mesh"]),
        "--poses",
        str(flight["model"]),
        "--images",
        str(images),
        "--out",
        str(tmp_path / "twin"),
        "--device",
        "cpu",
        "--quiet",
    )
    assert done.returncode == 1, done.stderr
    assert f"IMG_0001.png is {H}x{W} (as stored), but the camera of shot IMG_0001.png is {W}x{H}" in done.stderr
    assert not (tmp_path / "twin").exists()
