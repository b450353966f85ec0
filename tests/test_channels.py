"""The channel table (``synthgen.dataset.members.MEMBERS``): every channel's codec round trip, its declared
augmentation hooks against geometry worked out here by hand, the reader's and the trainer's fields against
the table, the manifest's notes, and the docs' table of channels.

Flow under a flip or a resize is checked against image pairs moved by hand (the pixels of frame b found where
the moved flow says) and against flows written from the motion's own formula in the moved frames.
"""

from __future__ import annotations

import ast
import dataclasses
import io
from pathlib import Path

import cv2
import numpy as np
import pytest

from synthgen.config import OUTPUTS
from synthgen.dataset.members import BY_SUFFIX, CHANNELS, MEMBERS, channel_notes, channel_table, encoded
from synthgen.dataset.reader import Sample
from synthgen.dataset.writer import DatasetWriter
from synthgen.train.data import (
    PIXEL_FIELDS,
    RawSample,
    SampleConfig,
    augmented,
    flipped,
    network_size,
    open_source,
    resized,
)

H, W = 24, 32
DOCS = Path(__file__).resolve().parents[1] / "docs" / "dataset.md"
COPIED = {"photo.jpg"}  # members written as their source's file is (a flight's JPEG): no encoder of their own


def _unit(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    n = rng.normal(size=(*shape, 3)).astype(np.float32)
    return n / np.linalg.norm(n, axis=-1, keepdims=True)


def examples() -> dict[str, object]:
    """A value each channel with an encoder holds, one that passes its check: a new channel adds one here."""
    rng = np.random.default_rng(7)
    t = np.cumsum(rng.uniform(0.001, 0.01, 5))
    return {
        "rgb.png": rng.integers(0, 256, (H, W, 3), dtype=np.uint8),
        "depth.exr": rng.uniform(1.0, 50.0, (H, W)).astype(np.float32),
        "normal.exr": _unit(rng, (H, W)),
        "radar.npy": rng.normal(size=(6, 5)).astype(np.float32),
        "lidar.npy": np.column_stack(
            [rng.normal(size=(6, 3)), rng.uniform(1, 50, 6), rng.uniform(0, 1, 6), np.arange(6), np.arange(6) * 1e-4]
        ).astype(np.float32),
        "flow.exr": rng.normal(scale=4.0, size=(H, W, 2)).astype(np.float32),
        "flow_mask.png": rng.integers(0, 4, (H, W), dtype=np.uint8),
        "imu.npy": np.column_stack([t, rng.normal(size=(5, 6))]),
        "labels.png": rng.integers(0, 300, (H, W)).astype(np.uint16),
        "instances.png": rng.integers(0, 65536, (H, W), dtype=np.uint16),
        "photo.png": rng.integers(0, 65536, (H, W, 3), dtype=np.uint16),
        "json": {"index": 3, "K": [[1.0, 0.0, 2.0], [0.0, 1.0, 3.0], [0.0, 0.0, 1.0]], "name": "x"},
    }


def test_every_channel_has_an_encoder_whose_bytes_decode_to_the_value():
    values = examples()
    assert set(values) | COPIED == {m.suffix for m in MEMBERS}, "a channel without an example, or without an encoder"
    for suffix, data in encoded(values).items():
        m = BY_SUFFIX[suffix]
        decoded = m.decode(data)
        assert m.check(decoded, H, W) is None, suffix
        if isinstance(decoded, np.ndarray):
            assert decoded.dtype == values[suffix].dtype and np.array_equal(decoded, values[suffix]), suffix
        else:
            assert decoded == values[suffix], suffix
        assert m.encode is not None and m.encode(values[suffix]) == data, f"{suffix}: not deterministic"
    with pytest.raises(ValueError, match="photo.jpg"):
        encoded({"photo.jpg": values["rgb.png"]})


def test_encoders_write_the_documented_formats():
    """The bytes in the formats the docs name, read by NumPy's own and OpenCV's readers."""
    values = examples()
    data = encoded(values)
    imu = np.load(io.BytesIO(data["imu.npy"]))
    assert imu.dtype == np.float64 and np.array_equal(imu, values["imu.npy"])
    assert np.load(io.BytesIO(data["radar.npy"])).dtype == np.float32
    mask = cv2.imdecode(np.frombuffer(data["flow_mask.png"], np.uint8), cv2.IMREAD_UNCHANGED)
    assert mask.ndim == 2 and np.array_equal(mask, values["flow_mask.png"])
    for suffix in ("labels.png", "instances.png"):  # single-channel 16-bit PNGs, as OpenCV and Pillow read them
        codes = cv2.imdecode(np.frombuffer(data[suffix], np.uint8), cv2.IMREAD_UNCHANGED)
        assert codes.dtype == np.uint16 and np.array_equal(codes, values[suffix])
        from PIL import Image

        assert np.array_equal(np.asarray(Image.open(io.BytesIO(data[suffix]))), values[suffix])


def test_every_channel_declares_where_it_comes_from_and_images_their_hooks():
    for m in MEMBERS:
        assert m.source.split(":")[0] in ("render", "host", "file"), m.suffix
        assert m.asked_by and m.about, m.suffix
        assert (m.flip_horizontal is None) == (m.resize is None), f"{m.suffix}: a flip without a resize, or back"
    images = {m.name for m in MEMBERS if m.image}
    assert images == {"rgb", "depth", "normal", "flow", "flow_mask", "labels", "instances", "photo"}


def test_the_reader_s_sample_has_a_field_per_channel():
    fields = {f.name for f in dataclasses.fields(Sample)} - {"key", "extra"}  # extra: channels added (--sensor)
    assert fields == {m.name for m in MEMBERS}, "Sample's fields and the channel table differ"


def test_the_trainer_moves_every_image_channel_it_carries_by_its_hooks():
    raw_fields = {f.name for f in dataclasses.fields(RawSample)}
    assert {"flow", "flow_mask", "normal"} <= set(PIXEL_FIELDS)
    for name, ch in PIXEL_FIELDS.items():
        assert name in raw_fields and ch.image
    assert PIXEL_FIELDS["radar"] is CHANNELS["depth"]  # the radar image moves as depth does


def test_docs_table_lists_every_channel():
    text = DOCS.read_text()
    assert channel_table() in text, (
        "docs/dataset.md's table of channels is not members.channel_table()'s: paste "
        "`python -c 'from synthgen.dataset.members import channel_table; print(channel_table())'` there"
    )
    for m in MEMBERS:
        assert f"| `{m.suffix}` | `{m.name}` |" in text


def test_the_manifest_notes_come_from_the_table():
    assert channel_notes(("rgb", "depth")) == {}
    assert set(channel_notes(("rgb", "depth", "normal"))) == {"normal"}
    flow = channel_notes(("rgb", "depth", "flow"))["flow"]
    assert set(flow) == {"flow.exr", "flow_mask.png", "last_frame"}
    assert flow["flow_mask.png"] == {
        "0": "valid",
        "1": "leaves the next image",
        "2": "occluded in the next frame",
        "3": "no surface",
    }


# -- flow under a flip and a resize --------------------------------------------------------------------------


def _motion(u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Where pixel (u, v) of frame a is in frame b: a zoom, a shear and a shift (any smooth motion would do)."""
    return 1.04 * u + 0.05 * v - 2.5, 0.98 * v + 0.02 * u + 1.25


def test_a_flip_of_the_pair_gives_the_flow_of_the_flipped_pair():
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    ub, vb = _motion(u, v)
    flow = np.stack([ub - u, vb - v], axis=-1).astype(np.float32)
    # the flipped pair: pixel u of flipped a is pixel W-1-u of a, which goes to ub there, at W-1-ub in flipped b
    ub_f, vb_f = _motion(W - 1 - u, v)
    expected = np.stack([(W - 1 - ub_f) - u, vb_f - v], axis=-1)
    got = CHANNELS["flow"].flip_horizontal(flow)
    np.testing.assert_allclose(got, expected, atol=1e-5)
    assert np.array_equal(CHANNELS["flow"].flip_horizontal(got), flow)  # twice: as it was


def test_flipped_flow_finds_the_pixels_of_the_flipped_image_pair():
    """Frame b is frame a moved by (5, -2) px: where the flipped flow points in flipped b is flipped a's pixel."""
    rng = np.random.default_rng(1)
    a = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
    du, dv = 5, -2
    b = np.zeros_like(a)
    b[max(dv, 0) : H + min(dv, 0), max(du, 0) : W + min(du, 0)] = a[max(-dv, 0) : H - max(dv, 0), : W - du]
    flow = np.zeros((H, W, 2), np.float32)
    flow[..., 0], flow[..., 1] = du, dv
    raw = RawSample(a, np.ones((H, W), np.float32), None, flow=flow)
    f = flipped(raw)
    fb = b[:, ::-1]
    assert f.flow is not None
    for y in range(2, H - 2):
        for x in range(W - du):  # pixels that stay in the image
            tx, ty = x + int(f.flow[y, x, 0]), y + int(f.flow[y, x, 1])
            if 0 <= tx < W and 0 <= ty < H:
                assert np.array_equal(fb[ty, tx], f.rgb[y, x])


def test_a_resize_scales_flow_by_the_size_ratio_of_each_axis():
    """A camera moving across a plane at 20 m: flow (fx tx, fy ty) / Z; at twice (and three times) the pixels
    the focal lengths are twice (three times) as long, and so is the flow."""
    fx, fy, Z, tx, ty = 30.0, 28.0, 20.0, -1.5, 0.8
    flow = np.empty((H, W, 2), np.float32)
    flow[..., 0], flow[..., 1] = -fx * tx / Z, -fy * ty / Z  # points move against the camera
    for sy, sx in ((2, 2), (2, 3), (0.5, 0.5)):
        size = (int(H * sy), int(W * sx))
        got = CHANNELS["flow"].resize(flow, size)
        assert got.shape == (*size, 2) and got.dtype == np.float32
        np.testing.assert_allclose(got[..., 0], -(fx * sx) * tx / Z, rtol=1e-6)
        np.testing.assert_allclose(got[..., 1], -(fy * sy) * ty / Z, rtol=1e-6)


def test_resized_flow_finds_the_pixels_of_the_resized_image_pair():
    rng = np.random.default_rng(2)
    a = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
    b = np.roll(a, (1, 3), axis=(0, 1))  # b[v + 1, u + 3] = a[v, u]
    flow = np.zeros((H, W, 2), np.float32)
    flow[..., 0], flow[..., 1] = 3, 1
    size = (2 * H, 2 * W)
    a2, b2 = (cv2.resize(x, size[::-1], interpolation=cv2.INTER_NEAREST) for x in (a, b))
    f2 = CHANNELS["flow"].resize(flow, size)
    m2 = CHANNELS["flow_mask"].resize(np.zeros((H, W), np.uint8), size)
    assert m2.shape == size and m2.dtype == np.uint8
    for y in range(0, 2 * H - 2):
        for x in range(0, 2 * W - 6):
            assert np.array_equal(b2[y + int(f2[y, x, 1]), x + int(f2[y, x, 0])], a2[y, x])


def test_a_flip_negates_a_normal_s_x_and_keeps_it_facing_the_camera():
    rng = np.random.default_rng(3)
    K = np.array([[30.0, 0, (W - 1) / 2], [0, 30.0, (H - 1) / 2], [0, 0, 1]])  # centred: the flip maps rays to rays
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    rays = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], axis=-1)
    n = _unit(rng, (H, W))
    n = np.where((np.einsum("...i,...i", n, rays) > 0)[..., None], -n, n).astype(np.float32)  # facing the camera
    got = CHANNELS["normal"].flip_horizontal(n)
    for y, x in ((0, 0), (5, 7), (H - 1, W - 1)):
        assert np.array_equal(got[y, x], n[y, W - 1 - x] * np.array([-1, 1, 1], np.float32))
    assert (np.einsum("...i,...i", got, rays) < 0).all()
    assert BY_SUFFIX["normal.exr"].check(got, H, W) is None


def test_a_resize_keeps_depth_and_masks_to_values_they_held():
    depth = np.where(np.arange(W) < W // 2, 10.0, 40.0).astype(np.float32)[None].repeat(H, 0)
    out = CHANNELS["depth"].resize(depth, (37, 51))
    assert set(np.unique(out)) <= {10.0, 40.0}  # no depth between the two surfaces
    mask = (np.arange(H * W).reshape(H, W) % 4).astype(np.uint8)
    assert set(np.unique(CHANNELS["flow_mask"].resize(mask, (37, 51)))) <= {0, 1, 2, 3}


def test_training_augmentation_carries_flow_and_its_mask():
    flow = np.zeros((H, W, 2), np.float32)
    flow[..., 0], flow[..., 1] = 3.0, 1.0
    mask = np.zeros((H, W), np.uint8)
    mask[:, -2:] = 1  # the right edge leaves the next image
    normal = np.zeros((H, W, 3), np.float32)
    normal[..., 0], normal[..., 2] = 0.6, -0.8
    raw = RawSample(
        np.zeros((H, W, 3), np.uint8), np.ones((H, W), np.float32), None, normal=normal, flow=flow, flow_mask=mask
    )
    cfg = SampleConfig(input_size=14)
    signs = set()
    for seed in range(12):
        out = augmented(raw, cfg, np.random.default_rng(seed))
        assert out.flow is not None and out.flow_mask is not None and out.normal is not None
        assert out.flow.shape == (14, 14, 2) and out.flow_mask.shape == (14, 14)
        height, width = network_size(H, W, 14)  # then a 14 x 14 crop
        sy, sx = height / H, width / W
        du = np.unique(out.flow[..., 0])
        assert len(du) == 1 and abs(abs(du[0]) - 3.0 * sx) < 1e-6
        np.testing.assert_allclose(out.flow[..., 1], 1.0 * sy, rtol=1e-6)
        assert np.all(out.normal[..., 0] == np.float32(0.6) * np.sign(du[0]))  # the flip negates both x's
        signs.add(bool(du[0] > 0))
    assert signs == {True, False}
    small = resized(raw, (12, 16))
    assert small.flow is not None and np.allclose(small.flow, [1.5, 0.5])
    assert small.camera is None and small.returns is None  # what no hook moves is dropped


def test_a_sequence_dataset_s_flow_reaches_the_trainer(tmp_path):
    """A dataset written here from the contract (no render): ShardSource.load carries flow and its mask."""
    rng = np.random.default_rng(4)
    values = examples()
    K = [[30.0, 0.0, (W - 1) / 2], [0.0, 30.0, (H - 1) / 2], [0.0, 0.0, 1.0]]
    writer = DatasetWriter(tmp_path, 2, 2)
    for i in range(2):
        meta = {"index": i, "K": K, "T_world_from_cam": np.eye(4).tolist(), "sequence": 0, "frame": i}
        members = {
            "rgb.png": values["rgb.png"],
            "depth.exr": rng.uniform(1, 9, (H, W)).astype(np.float32),
            "json": meta,
        }
        if i == 0:
            members |= {"flow.exr": values["flow.exr"], "flow_mask.png": values["flow_mask.png"]}
        writer.stage(i, encoded(members))
    assert writer.pack(0)
    writer.write_manifest(
        {
            "num_samples": 2,
            "kind": "sequence",
            "sequence": {"frames": 2},
            "mesh": {"path": "none.obj", "sha256": "0" * 64},
            "camera": {"width": W, "height": H, "K": K, "distortion": {"model": "none", "coeffs": []}},
        }
    )
    source = open_source(tmp_path)
    first, last = source.load(0), source.load(1)
    assert first.flow is not None and np.array_equal(first.flow, values["flow.exr"])
    assert first.flow_mask is not None and np.array_equal(first.flow_mask, values["flow_mask.png"])
    assert last.flow is None and last.flow_mask is None  # the last frame of a sequence has none


def test_the_outputs_a_job_may_ask_for_are_the_table_s():
    assert tuple(dict.fromkeys(m.output for m in MEMBERS if m.output)) == OUTPUTS


def test_the_makers_of_members_encode_through_the_table():
    """The modules that turn frames into members use ``members.encoded``, not the codec's encoders by name."""
    package = Path(__file__).resolve().parents[1] / "synthgen"
    for name in ("sensors/rig.py", "poses/sequence.py", "poses/twin.py"):
        tree = ast.parse((package / name).read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.module == "synthgen.dataset.codec":
                named = [a.name for a in node.names if a.name.startswith("encode_")]
                assert not named, f"synthgen/{name} imports {', '.join(named)}: encode by the channel's row"
