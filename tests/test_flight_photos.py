"""Photos where the source keeps them, in the formats it writes: an OpenDroneMap project laid out as ODM
leaves a split-merge submodel that kept only its undistorted photos (``opensfm/undistorted/reconstruction.json``,
``opensfm/undistorted/images/<shot>.tif``, no ``images/``), and 16-bit RGB TIFF photos.

The photos are synthgen renders of a textured terrain through a pinhole camera (what an undistorted
reconstruction's ``perspective`` camera with k1 = k2 = 0 is), written as TIFF by Pillow (8 bits) and
tifffile (16 bits); the dataset's PNG is decoded here by the PNG specification itself (zlib and the five
scanline filters), not by the OpenCV that wrote it.
"""

from __future__ import annotations

import json
import shutil
import struct
import zlib
from pathlib import Path

import cv2
import numpy as np
import pytest
import tifffile
from PIL import Image

from synthgen.commands.export import export
from synthgen.commands.preview import preview_dataset
from synthgen.dataset.reader import iter_shard_members, open_dataset
from synthgen.dataset.verify import verify
from tests.conftest import grid_terrain, noise_texture, run_cli, wavy, write_textured_obj
from tests.test_sfm_readers import write_opensfm

W, H, FOCAL_PX = 96, 72, 70.0
EAST, NORTH = 465_000.0, 5_247_000.0  # coords.txt
UNDISTORTED = Path("opensfm") / "undistorted"


def png_pixels(data: bytes) -> tuple[int, np.ndarray]:
    """(bit depth, H x W x 3 uint16 samples) of a non-interlaced RGB PNG, decoded as the PNG specification
    says: the IDAT chunks' zlib stream, each scanline unfiltered (None, Sub, Up, Average, Paeth)."""
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    pos, idat = 8, b""
    while pos < len(data):
        size, kind = struct.unpack(">I4s", data[pos : pos + 8])
        body = data[pos + 8 : pos + 8 + size]
        pos += 12 + size
        if kind == b"IHDR":
            width, height, depth, colour, _, _, interlace = struct.unpack(">IIBBBBB", body)
        elif kind == b"IDAT":
            idat += body
    assert colour == 2 and interlace == 0 and depth in (8, 16), (colour, interlace, depth)
    bpp, raw = 3 * depth // 8, zlib.decompress(idat)
    stride = width * bpp
    rows, prior = [], [0] * stride
    for y in range(height):
        kind, line = raw[y * (stride + 1)], raw[y * (stride + 1) + 1 : (y + 1) * (stride + 1)]
        row: list[int] = []
        for x, byte in enumerate(line):
            a, b, c = (row[x - bpp] if x >= bpp else 0), prior[x], (prior[x - bpp] if x >= bpp else 0)
            if kind == 4:
                p = a + b - c
                pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
                pred = a if pa <= pb and pa <= pc else b if pb <= pc else c
            else:
                pred = (0, a, b, (a + b) // 2)[kind]
            row.append((byte + pred) & 0xFF)
        rows.append(row)
        prior = row
    samples = np.array(rows, dtype=np.uint16).reshape(height, width, 3, depth // 8)
    return depth, (samples[..., 0] << 8 | samples[..., 1]) if depth == 16 else samples[..., 0]


def sixteen_bit(rgb: np.ndarray, seed: int) -> np.ndarray:
    """A 16-bit photo whose high bytes are ``rgb`` and whose low bytes are noise: 8 bits of it lose the noise."""
    low = np.random.default_rng(seed).integers(0, 256, rgb.shape, dtype=np.uint16)
    return rgb.astype(np.uint16) << 8 | low


@pytest.fixture(scope="module")
def odm(tmp_path_factory):
    """An ODM submodel as ODM leaves it with only its undistorted photos: the textured model (relative to
    coords.txt, as current ODM's ``_geo`` models are), coords.txt, the geocoords transformation, and the
    undistorted reconstruction (in the model's frame: ODM undistorts after export_geocoords moved it) whose
    photos are ``<shot>.tif``, 8-bit RGB TIFFs. Its photos: three pinhole renders of the model."""
    tmp = tmp_path_factory.mktemp("odm")
    project = tmp / "submodel_0001"
    v, f = grid_terrain(120.0, 31, wavy)
    (project / "odm_texturing_25d").mkdir(parents=True)
    mesh = write_textured_obj(project / "odm_texturing_25d" / "odm_textured_model_geo.obj", v, f, noise_texture(128))
    done = run_cli(
        "render",
        "--mesh",
        str(mesh),
        "--n",
        "3",
        "--width",
        str(W),
        "--height",
        str(H),
        "--fx",
        str(FOCAL_PX),
        "--fy",
        str(FOCAL_PX),
        "--cx",
        str((W - 1) / 2),
        "--cy",
        str((H - 1) / 2),
        "--altitude",
        "8",
        "20",
        "--device",
        "cpu",
        "--out",
        str(tmp / "photos_ds"),
        "--quiet",
    )
    assert done.returncode == 0, done.stderr
    samples = list(open_dataset(tmp / "photos_ds").iter_samples())
    names = [f"DJI_{18 + int(s.key):04d}.JPG" for s in samples]
    (project / "odm_georeferencing").mkdir()
    (project / "odm_georeferencing" / "coords.txt").write_text(f"WGS84 UTM 32N\n{EAST:.0f} {NORTH:.0f}\n")
    (project / "opensfm" / "undistorted" / "images").mkdir(parents=True)
    gamma, scale = np.radians(0.8), 0.99962
    M = np.eye(4)
    M[:3, :3] = np.array([[np.cos(gamma), -np.sin(gamma), 0], [np.sin(gamma), np.cos(gamma), 0], [0, 0, 1]]) @ np.diag(
        [scale, scale, 1.0]
    )
    M[:3, 3] = [EAST + 37.25, NORTH - 21.5, 12.0]
    (project / "opensfm" / "geocoords_transformation.txt").write_text(
        "\n".join(" ".join(map(repr, row)) for row in M.tolist()) + "\n"
    )
    camera = {
        "projection_type": "perspective",
        "width": W,
        "height": H,
        "focal": FOCAL_PX / max(W, H),
        "k1": 0.0,
        "k2": 0.0,
    }
    points = v[np.random.default_rng(1).choice(len(v), 300, replace=False)]
    write_opensfm(
        project / UNDISTORTED / "reconstruction.json",
        [s.T_world_from_cam for s in samples],
        names,
        {"v2 dji fc6310 4864 3648 perspective 0.6666": camera},
        points.tolist(),
    )
    for name, s in zip(names, samples):
        Image.fromarray(s.rgb).save(project / UNDISTORTED / "images" / f"{name}.tif", "TIFF")
    return {
        "project": project,
        "mesh": mesh,
        "names": names,
        "renders": [s.rgb for s in samples],
        "poses": [s.T_world_from_cam for s in samples],
        "tmp": tmp,
    }


def render(odm, out: Path, *args: str) -> str:
    done = run_cli(
        "render",
        "--mesh",
        str(odm["mesh"]),
        "--poses",
        str(odm["project"]),
        "--out",
        str(out),
        "--device",
        "cpu",
        "--quiet",
        *args,
    )
    assert done.returncode == 0, done.stderr
    return done.stderr


@pytest.fixture(scope="module")
def twin(odm):
    out = odm["tmp"] / "twin"
    return {**odm, "out": out, "stderr": render(odm, out)}


@pytest.fixture(scope="module")
def deep(odm):
    """The same shots with 16-bit RGB TIFF photos in a folder of their own, given with --images: named
    ``<shot>.TIF``, ``<shot>.tiff`` and ``<shot>.Tif`` (the case of the added format does not matter)."""
    images = odm["tmp"] / "deep"
    images.mkdir()
    photos = {}
    for k, (name, rgb, ext) in enumerate(zip(odm["names"], odm["renders"], ("TIF", "tiff", "Tif"))):
        photos[name] = sixteen_bit(rgb, k)
        tifffile.imwrite(images / f"{name}.{ext}", photos[name], photometric="rgb")
    out = odm["tmp"] / "twin16"
    return {**odm, "images": images, "photos": photos, "out": out, "stderr": render(odm, out, "--images", str(images))}


@pytest.mark.slow  # renders the ODM project's shots
def test_an_odm_submodel_with_only_undistorted_photos_renders_every_shot_with_its_photo(twin):
    """No --images: the undistorted reconstruction is read, and each shot's photo is its <shot>.tif."""
    assert "photos not found" not in twin["stderr"], twin["stderr"]
    assert "using opensfm/undistorted/reconstruction.json as written" in twin["stderr"], twin["stderr"]
    ds = open_dataset(twin["out"])
    assert ds.manifest["kind"] == "twin" and ds.manifest["stats"]["photos"] == 3
    for s, name, T in zip(ds.iter_samples(), twin["names"], twin["poses"]):
        assert s.meta["photo"] == name
        np.testing.assert_allclose(s.T_world_from_cam, T, atol=1e-6)
        tif = np.asarray(Image.open(twin["project"] / UNDISTORTED / "images" / f"{name}.tif"))
        assert s.photo.dtype == np.uint8 and np.array_equal(s.photo, tif)  # lossless: the TIFF's pixels
        assert s.meta["alignment"]["shift_px"] == [0, 0] and s.meta["alignment"]["ncc"] > 0.99, s.meta["alignment"]
    for key, members in iter_shard_members(ds.shard_paths[0]):
        assert "photo.png" in members and "photo.jpg" not in members
        depth, pixels = png_pixels(members["photo.png"])
        assert depth == 8 and np.array_equal(pixels, twin["renders"][int(key)])
    assert verify(twin["out"]) == ([], 3)


@pytest.mark.slow  # renders the ODM project's shots
def test_16_bit_tiff_photos_found_by_images_are_kept_as_16_bit_png_bit_for_bit(deep):
    assert "photos not found" not in deep["stderr"], deep["stderr"]
    ds = open_dataset(deep["out"])
    assert ds.manifest["stats"]["photos"] == 3
    for _key, members in iter_shard_members(ds.shard_paths[0]):
        name = json.loads(members["json"])["photo"]
        depth, pixels = png_pixels(members["photo.png"])
        assert depth == 16 and np.array_equal(pixels, deep["photos"][name])
    for s in ds.iter_samples():  # read back at their depth; aligned on their high bytes (the renders)
        assert s.photo.dtype == np.uint16 and np.array_equal(s.photo, deep["photos"][s.meta["photo"]])
        assert s.meta["alignment"]["shift_px"] == [0, 0] and s.meta["alignment"]["ncc"] > 0.99, s.meta["alignment"]
    assert verify(deep["out"]) == ([], 3)


@pytest.mark.slow  # renders the ODM project's shots
def test_16_bit_photos_in_export_training_and_preview(deep, tmp_path):
    """export folder: the 16-bit PNG as it is; blearn: an 8-bit JPEG of its high bytes; the trainer and eval
    read the high bytes (uint8, as RawSample's contract); preview shows them, aligned as the 8-bit render."""
    export(deep["out"], tmp_path / "folder")
    members = dict(iter_shard_members(open_dataset(deep["out"]).shard_paths[0]))
    for key, m in members.items():
        assert (tmp_path / "folder" / "photo" / f"{key}.png").read_bytes() == m["photo.png"]
    export(deep["out"], tmp_path / "blearn", fmt="blearn")
    for k, rgb in enumerate(deep["renders"]):
        jpg = cv2.imread(str(tmp_path / "blearn" / "rgb" / f"{k:05d}_rgb.jpg"))[:, :, ::-1]
        assert np.abs(jpg.astype(int) - rgb).mean() < 2.0  # JPEG 95 of the high bytes
    from synthgen.train.data import ShardSource

    source = ShardSource(deep["out"])
    for k, rgb in enumerate(deep["renders"]):
        image = source.load(k).rgb
        assert image.dtype == np.uint8 and np.array_equal(image, rgb)
    png = tmp_path / "preview.png"
    panels = preview_dataset(deep["out"], png, n=3)["panels"]
    figure = cv2.imread(str(png))[:, :, ::-1].astype(np.int64)
    for k in range(3):
        left, top, right, bottom = panels[f"{k:09d}.overlay"]
        crop = figure[top + 2 : bottom - 2, left + 2 : right - 2]
        assert np.abs(crop[..., 0] - crop[..., 1]).mean() < 1.0  # photo (red) = render (cyan): grey
        left, top, right, bottom = panels[f"{k:09d}.photo"]
        shown = figure[top + 2 : bottom - 2, left + 2 : right - 2]
        assert 20 < shown.mean() < 235  # the photo's 8 bits, not 16 bits clipped to white


@pytest.mark.slow  # renders the ODM project's shots
def test_a_16_bit_photo_resized_keeps_its_16_bits(deep):
    """--width half: the photo is reduced at 16 bits (each output pixel the mean of a 2 x 2 block)."""
    out = deep["tmp"] / "half16"
    render(deep, out, "--images", str(deep["images"]), "--width", str(W // 2), "--n", "1")
    ((_, members),) = iter_shard_members(open_dataset(out).shard_paths[0])
    depth, pixels = png_pixels(members["photo.png"])
    photo = deep["photos"][deep["names"][0]].astype(np.float64)
    block_mean = photo.reshape(H // 2, 2, W // 2, 2, 3).mean(axis=(1, 3))
    assert depth == 16 and pixels.shape == (H // 2, W // 2, 3)
    assert np.abs(pixels - block_mean).max() <= 0.5 + 1e-9  # rounded, not truncated to 8 bits


@pytest.mark.slow  # renders the ODM project's shots
def test_missing_photos_name_the_folder_and_the_names_tried(odm, tmp_path):
    """A dry run reads the photos as a render would: the warning says where the first missing one was looked for."""
    project = tmp_path / "project"
    shutil.copytree(odm["project"], project)
    first = odm["names"][0]
    (project / UNDISTORTED / "images" / f"{first}.tif").unlink()
    args = [
        "render",
        "--mesh",
        str(odm["mesh"]),
        "--poses",
        str(project),
        "--out",
        str(tmp_path / "twin"),
        "--dry-run",
        "--png",
        str(tmp_path / "dry.png"),
    ]
    done = run_cli(*args)
    assert done.returncode == 0, done.stderr
    folder = project / UNDISTORTED / "images"
    assert (
        f"synthgen: warning: 1 of 3 photos not found (first {first}: looked for {first} or "
        f"{first}.{{tif,tiff,jpg,jpeg,png}} (any case) in {folder}); those shots are rendered without a photo: "
        "give --images DIR\n"
    ) in done.stderr, done.stderr
    empty = tmp_path / "empty"
    empty.mkdir()
    done = run_cli(*args, "--images", str(empty))
    assert done.returncode == 0, done.stderr
    assert (
        f"synthgen: warning: 3 of 3 photos not found (first {first}: looked for {first} or "
        f"{first}.{{tif,tiff,jpg,jpeg,png}} (any case) in {empty}); those shots are rendered without a photo\n"
    ) in done.stderr, done.stderr


@pytest.mark.slow  # renders the ODM project's shots
def test_the_original_reconstruction_takes_images_by_their_shot_names(odm, tmp_path):
    """Beside opensfm/reconstruction.json the photos are images/<shot> as named, nothing added; the
    undistorted reconstruction, once the original is there with its images/, is read only when named."""
    project = tmp_path / "project"
    shutil.copytree(odm["project"], project)
    (project / "opensfm" / "geocoords_transformation.txt").unlink()  # one frame: no mesh needed to choose
    shutil.copy(project / UNDISTORTED / "reconstruction.json", project / "opensfm" / "reconstruction.json")
    (project / "images").mkdir()
    for name in odm["names"][1:]:
        shutil.copy(project / UNDISTORTED / "images" / f"{name}.tif", project / "images" / f"{name}.tif")
    shutil.copy(project / UNDISTORTED / "images" / f"{odm['names'][0]}.tif", project / "images" / odm["names"][0])
    from synthgen.poses.sfm import read_poses

    shots = read_poses(project / "opensfm" / "reconstruction.json").shots
    assert [s.image for s in shots] == [project / "images" / odm["names"][0], None, None]
    assert shots[1].lookup is not None and shots[1].lookup.tried() == f"{odm['names'][1]} in {project / 'images'}"
    shots = read_poses(project / UNDISTORTED / "reconstruction.json").shots
    assert [s.image for s in shots] == [project / UNDISTORTED / "images" / f"{n}.tif" for n in odm["names"]]


def test_an_added_format_is_found_in_any_case_the_usual_one_first(tmp_path):
    from synthgen.poses.sfm.common import find_image

    (tmp_path / "a.JPG.Tif").write_bytes(b"")
    (tmp_path / "b.JPG.png").write_bytes(b"")
    (tmp_path / "b.JPG.TIFF").write_bytes(b"")
    (tmp_path / "c.JPG.txt").write_bytes(b"")
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "d.jpg.jpeg").write_bytes(b"")
    assert find_image(tmp_path, "a.JPG") == tmp_path / "a.JPG.Tif"
    assert find_image(tmp_path, "b.JPG") == tmp_path / "b.JPG.TIFF"  # tif, tiff, jpg, jpeg, png: in that order
    assert find_image(tmp_path, "c.JPG") is None and find_image(tmp_path, "a.JPG", ()) is None
    assert find_image(tmp_path, "sub/d.jpg") == tmp_path / "sub" / "d.jpg.jpeg"
