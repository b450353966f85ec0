"""Third-party readers read synthgen's depth EXR as synthgen does; format-1 datasets (depth channel Z) still read.

Each reader runs as a user would run it, in its own interpreter where it needs its own set-up (OpenCV's
EXR flag before ``import cv2``, the bpy wheel, Debian's Blender), and hands the depth back as raw float32.
"""

from __future__ import annotations

import io
import json
import shutil
import subprocess
import sys
import tarfile
from pathlib import Path

import cv2
import numpy as np
import OpenEXR
import pytest

from synthgen.config import RenderConfig
from synthgen.dataset.reader import iter_shard_members, open_dataset
from synthgen.dataset.verify import verify
from synthgen.errors import SynthgenError
from synthgen.files import file_sha256
from synthgen.job.run import render
from tests.conftest import DEMO_MESH

WIDTH, HEIGHT = 64, 48


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("readers") / "ds"
    render(
        RenderConfig.of(
            mesh=str(DEMO_MESH), n=2, out=str(out), width=WIDTH, height=HEIGHT, device="cpu", shard_size=2, seed=11
        ),
        progress=False,
    )
    return out


@pytest.fixture(scope="module")
def depth_file(dataset, tmp_path_factory) -> tuple[Path, np.ndarray]:
    """The first sample's depth.exr member as a file, and the depth synthgen's own reader gives."""
    key, members = next(iter_shard_members(open_dataset(dataset).shard_paths[0]))
    path = tmp_path_factory.mktemp("exr") / f"{key}.depth.exr"
    path.write_bytes(members["depth.exr"])
    depth = next(open_dataset(dataset).iter_samples()).depth
    assert depth.shape == (HEIGHT, WIDTH) and (depth > 0).all()
    return path, depth


def python(code: str) -> list[str]:
    return [sys.executable, "-c", code]


def run_reader(cmd: list[str], exr: Path, out: Path) -> np.ndarray:
    """Run a reader (it reads sys.argv[-2], writes raw float32 rows top to bottom to sys.argv[-1])."""
    done = subprocess.run([*cmd, str(exr), str(out)], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout + done.stderr
    return np.fromfile(out, "<f4")


@pytest.mark.slow
def test_opencv_reads_depth(depth_file, tmp_path):
    exr, depth = depth_file
    code = """
import os, sys
os.environ["OPENCV_IO_ENABLE_OPENEXR"] = "1"
import cv2
image = cv2.imread(sys.argv[-2], cv2.IMREAD_UNCHANGED)
assert image.dtype.name == "float32" and image.ndim == 2, (image.dtype, image.shape)
image.astype("<f4").tofile(sys.argv[-1])
"""
    assert np.array_equal(run_reader(python(code), exr, tmp_path / "d").reshape(depth.shape), depth)


@pytest.mark.slow
def test_openexr_reads_depth(depth_file):
    exr, depth = depth_file
    with OpenEXR.File(str(exr)) as f:
        channels = f.channels()
        assert list(channels) == ["Y"]
        assert np.array_equal(channels["Y"].pixels, depth)


@pytest.mark.slow
def test_imageio_reads_depth(depth_file, tmp_path):
    """imageio's OpenCV plugin always; its default EXR plugin (FreeImage) where the library is installed."""
    exr, depth = depth_file
    code = """
import os, sys
os.environ["OPENCV_IO_ENABLE_OPENEXR"] = "1"
import cv2, imageio.v3 as iio
image = iio.imread(sys.argv[-2], plugin="opencv", flags=cv2.IMREAD_UNCHANGED)
assert image.dtype.name == "float32" and image.ndim == 2, (image.dtype, image.shape)
image.astype("<f4").tofile(sys.argv[-1])
"""
    assert np.array_equal(run_reader(python(code), exr, tmp_path / "cv").reshape(depth.shape), depth)
    freeimage = """
import sys, imageio.v3 as iio
from imageio.plugins._freeimage import fi
if not fi.has_lib():
    sys.exit(3)
image = iio.imread(sys.argv[-2])  # the default for .exr: FreeImage
assert image.dtype.name == "float32" and image.ndim == 2, (image.dtype, image.shape)
image.astype("<f4").tofile(sys.argv[-1])
"""
    done = subprocess.run(
        [*python(freeimage), str(exr), str(tmp_path / "fi")], capture_output=True, text=True, timeout=300
    )
    if done.returncode == 3:
        pytest.skip("no FreeImage library (apt-get install libfreeimage3) for imageio's default EXR plugin")
    assert done.returncode == 0, done.stderr
    assert np.array_equal(np.fromfile(tmp_path / "fi", "<f4").reshape(depth.shape), depth)


# Blender's image pixels are RGBA floats, bottom row first; a grey image repeats its value in R, G and B.
BLENDER_CODE = """
import bpy, struct, sys
image = bpy.data.images.load(sys.argv[-2])
width, height = image.size
assert image.channels == 4 and image.is_float, (image.channels, image.is_float)
pixels = image.pixels[:]
grey = [pixels[4 * i + c] for i in range(width * height) for c in range(3)]
rows = [grey[3 * width * y: 3 * width * (y + 1)] for y in reversed(range(height))]
with open(sys.argv[-1], "wb") as f:
    for row in rows:
        f.write(struct.pack("<%df" % len(row), *row))
"""


def _blender_grey(raw: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    rgb = raw.reshape(*shape, 3)
    assert np.array_equal(rgb[..., 0], rgb[..., 1]) and np.array_equal(rgb[..., 0], rgb[..., 2])
    return rgb[..., 0]


@pytest.mark.slow
def test_bpy_reads_depth(depth_file, tmp_path):
    exr, depth = depth_file
    raw = run_reader(python(BLENDER_CODE), exr, tmp_path / "bpy")
    assert np.array_equal(_blender_grey(raw, depth.shape), depth)


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("blender") is None, reason="no standalone blender on the PATH")
def test_standalone_blender_reads_depth(depth_file, tmp_path):
    exr, depth = depth_file
    script = tmp_path / "read.py"
    script.write_text(BLENDER_CODE)
    exe = [shutil.which("blender"), "-b", "--factory-startup", "--python-exit-code", "1", "-P", str(script), "--"]
    raw = run_reader(exe, exr, tmp_path / "blender")
    assert np.array_equal(_blender_grey(raw, depth.shape), depth)


# -- format 1 --------------------------------------------------------------------------------------


def format_1_dataset(root: Path, n: int = 3) -> list[tuple[np.ndarray, np.ndarray]]:
    """A format-1 dataset as docs/dataset.md describes it, written without synthgen: one float32 channel ``Z``
    per depth EXR, 8-bit sRGB PNGs, a JSON per sample, one USTAR shard, a manifest with format_version 1."""
    rng = np.random.default_rng(0)
    K = [[50.0, 0.0, (WIDTH - 1) / 2], [0.0, 50.0, (HEIGHT - 1) / 2], [0.0, 0.0, 1.0]]
    T = [[1.0, 0.0, 0.0, 0.0], [0.0, -1.0, 0.0, 0.0], [0.0, 0.0, -1.0, 20.0], [0.0, 0.0, 0.0, 1.0]]  # nadir
    (root / "shards").mkdir(parents=True)
    shard = root / "shards" / "shard-000000.tar"
    truth = []
    with tarfile.open(shard, "w", format=tarfile.USTAR_FORMAT) as tar:
        for i in range(n):
            rgb = rng.integers(0, 256, (HEIGHT, WIDTH, 3), dtype=np.uint8)
            depth = rng.uniform(5, 40, (HEIGHT, WIDTH)).astype(np.float32)
            exr = root / "tmp.exr"
            with OpenEXR.File(
                {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}, {"Z": depth}
            ) as f:
                f.write(str(exr))
            meta = {
                "index": i,
                "width": WIDTH,
                "height": HEIGHT,
                "K": K,
                "T_world_from_cam": T,
                "altitude_m": 20.0,
                "tilt_x_deg": 0.0,
                "tilt_y_deg": 0.0,
                "yaw_deg": 0.0,
            }
            members = {
                "rgb.png": cv2.imencode(".png", rgb[:, :, ::-1])[1].tobytes(),
                "depth.exr": exr.read_bytes(),
                "json": json.dumps(meta).encode(),
            }
            for suffix, data in members.items():
                info = tarfile.TarInfo(f"{i:09d}.{suffix}")
                info.size = len(data)
                tar.addfile(info, io.BytesIO(data))
            truth.append((rgb, depth))
    (root / "tmp.exr").unlink()
    manifest = {
        "format": "synthgen-dataset",
        "format_version": 1,
        "num_samples": n,
        "seed": 0,
        "config": {"altitude": [1.0, 51.0], "tilt": 22.5, "yaw": 180.0},
        "camera": {"width": WIDTH, "height": HEIGHT, "K": K},
        "shards": [{"path": "shards/shard-000000.tar", "num_samples": n, "sha256": file_sha256(shard)}],
    }
    (root / "manifest.json").write_text(json.dumps(manifest))
    return truth


def test_format_1_dataset_still_reads(tmp_path):
    truth = format_1_dataset(tmp_path / "v1")
    samples = list(open_dataset(tmp_path / "v1").iter_samples())
    assert len(samples) == len(truth)
    for s, (rgb, depth) in zip(samples, truth):
        assert np.array_equal(s.rgb, rgb) and np.array_equal(s.depth, depth)
    problems, checked = verify(tmp_path / "v1")
    assert problems == [] and checked == len(truth)


def test_unknown_format_version_is_refused(tmp_path):
    format_1_dataset(tmp_path / "v9", n=1)
    manifest = json.loads((tmp_path / "v9" / "manifest.json").read_text())
    manifest["format_version"] = 9
    (tmp_path / "v9" / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(SynthgenError, match="format_version 9 is not supported"):
        open_dataset(tmp_path / "v9")


def test_what_a_dataset_holds_is_read_from_its_manifest_in_one_place(tmp_path):
    """``Dataset.kind``, ``frames_per_sequence``, ``has_photos`` and ``needs_sequences``: what the trainer,
    the viewer and the clips ask instead of the manifest's kind."""
    from synthgen.dataset.reader import Dataset
    from synthgen.errors import SynthgenError

    stills = Dataset(tmp_path, {"num_samples": 3})  # a manifest from before kinds: stills
    seq = Dataset(tmp_path, {"kind": "sequence", "sequence": {"frames": 5, "sequences": 2, "rate_hz": 10.0}})
    twin = Dataset(tmp_path, {"kind": "twin"})
    assert (stills.kind, seq.kind, twin.kind) == ("stills", "sequence", "twin")
    assert (stills.frames_per_sequence, seq.frames_per_sequence, twin.frames_per_sequence) == (None, 5, None)
    assert (stills.has_photos, seq.has_photos, twin.has_photos) == (False, False, True)
    assert seq.needs_sequences("no clips") == 5
    with pytest.raises(SynthgenError, match=r"holds no sequences \(kind 'twin'\): no clips$"):
        twin.needs_sequences("no clips")
