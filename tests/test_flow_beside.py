"""A sequence's flow is computed and encoded on a thread beside the next frame's members
(``synthgen.poses.sequence.FLOW_BESIDE``): the bytes must be those of the plain, one-after-the-other path.

The flow EXR is read back here by a parser of its own (the EXR layout, Python's zlib, the ZIP codec's
predictor and byte split written out from the OpenEXR file-layout document), which shows what the
overlap rests on: ZIP compresses each block of 16 scanlines by itself, so a block's bytes depend only on
its pixels. The sequence encoder is run on the demo mesh without Blender (frames from synthgen's own ray
cast), with the overlap and without it; tests/test_sequence.py holds a real render to the same.
"""

from __future__ import annotations

import struct
import threading
import zlib
from pathlib import Path

import numpy as np
import OpenEXR
import pytest

import synthgen.dataset.codec as codec
import synthgen.poses.sequence as sequence
import synthgen.sensors.flow as flow_sensor
from synthgen.dataset.codec import decode_flow_exr, encode_depth_exr, encode_flow_exr, encode_png
from synthgen.mesh.load import load_mesh
from synthgen.render.session import Frame
from tests.test_sequence import sequence_config

ZIP_LINES = 16  # scanlines per block of ZIP compression (ZIPS: 1)
# (width, height): a pixel, rows below, at and past one block, heights that are not a multiple of 16.
SIZES = [(1, 1), (7, 5), (16, 16), (33, 17), (64, 47), (97, 71), (640, 481)]


def test_flow_exr_bytes_do_not_depend_on_the_thread_that_encodes():
    """Flows encoded two at a time on threads, beside depth EXRs and PNGs on the writer's thread as a
    sequence job does it, are byte for byte the flows encoded one after the other on this thread."""
    rng = np.random.default_rng(7)
    flows = []
    for w, h in SIZES:
        f = rng.normal(0.0, 30.0, (h, w, 2)).astype(np.float32)
        f[rng.random((h, w)) < 0.2] = 0.0  # no surface: zero flow
        flows.append(f)
    plain = [encode_flow_exr(f) for f in flows]
    beside: dict[int, bytes] = {}

    def encode_flows(indices: range) -> None:
        for i in indices:
            beside[i] = encode_flow_exr(flows[i])

    threads = [threading.Thread(target=encode_flows, args=(range(k, len(flows), 2),)) for k in (0, 1)]
    for t in threads:
        t.start()
    for f in flows:  # the writer's own work meanwhile: the frame's depth and RGB
        encode_depth_exr(f[..., 0])
        encode_png(np.zeros((*f.shape[:2], 3), np.uint8))
    for t in threads:
        t.join()
    assert [beside[i] for i in range(len(flows))] == plain
    for f, data in zip(flows, plain, strict=True):
        np.testing.assert_array_equal(decode_flow_exr(data), f)


def file_exr(tmp_path, channels: dict[str, np.ndarray]) -> bytes:
    """The EXR as the codec wrote it before: OpenEXR writes a file, which is read back."""
    path = tmp_path / "plain.exr"
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    with OpenEXR.File(header, {k: np.ascontiguousarray(v, np.float32) for k, v in channels.items()}) as f:
        f.write(str(path))
    return path.read_bytes()


@pytest.mark.parametrize("size", SIZES)
def test_exr_bytes_written_to_memory_are_the_files_bytes(tmp_path, size):
    """Depth (Y), normals (R G B) and flow (Y A) written to memory are byte for byte OpenEXR's file."""
    w, h = size
    rng = np.random.default_rng(w * h)
    depth = rng.uniform(1.0, 200.0, (h, w)).astype(np.float32)
    normals = rng.normal(0.0, 1.0, (h, w, 3)).astype(np.float32)
    flow = rng.normal(0.0, 30.0, (h, w, 2)).astype(np.float32)
    assert codec.encode_depth_exr(depth) == file_exr(tmp_path, {"Y": depth})
    assert codec.encode_normal_exr(normals) == file_exr(tmp_path, {c: normals[..., i] for i, c in enumerate("RGB")})
    assert encode_flow_exr(flow) == file_exr(tmp_path, {"Y": flow[..., 0], "A": flow[..., 1]})


def test_bindings_that_write_files_only_get_a_file(tmp_path, monkeypatch):
    """OpenEXR bindings whose ``File.write`` takes a file name only (it refuses a stream with TypeError, as
    pybind11 refuses any argument no overload takes): the codec writes through a file, the same bytes."""

    class FileOnly:
        def __init__(self, *args):
            self.file = OpenEXR.File(*args)

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self.file.__exit__(*exc)

        def write(self, target):
            tried.append(type(target))
            if not isinstance(target, str):
                raise TypeError("write(): incompatible function arguments")
            self.file.write(target)

    tried: list[type] = []
    flow = np.random.default_rng(3).normal(0.0, 30.0, (33, 17, 2)).astype(np.float32)
    in_memory = encode_flow_exr(flow)
    monkeypatch.setattr(codec, "OpenEXR", type("Bindings", (), {**vars(OpenEXR), "File": FileOnly}))
    assert encode_flow_exr(flow) == in_memory == file_exr(tmp_path, {"Y": flow[..., 0], "A": flow[..., 1]})
    assert tried[-1] is str and len(tried) == 2  # the stream, refused, then the file


def exr_blocks(data: bytes) -> tuple[dict[str, bytes], list[tuple[int, bytes]]]:
    """A single-part scanline EXR's header attributes (raw values) and its chunks (first line, stored bytes)."""
    assert data[:4] == b"\x76\x2f\x31\x01"  # the magic number
    assert struct.unpack_from("<I", data, 4)[0] & 0xFF == 2  # version 2, no flags: single-part scanline
    pos, attrs = 8, {}
    while data[pos] != 0:
        name_end = data.index(b"\0", pos)
        type_end = data.index(b"\0", name_end + 1)
        (size,) = struct.unpack_from("<i", data, type_end + 1)
        attrs[data[pos:name_end].decode()] = data[type_end + 5 : type_end + 5 + size]
        pos = type_end + 5 + size
    pos += 1
    xmin, ymin, xmax, ymax = struct.unpack("<4i", attrs["dataWindow"])
    blocks = -(-(ymax - ymin + 1) // ZIP_LINES)
    offsets = struct.unpack_from(f"<{blocks}Q", data, pos)
    chunks = []
    for off in offsets:
        y, size = struct.unpack_from("<ii", data, off)
        chunks.append((y, data[off + 8 : off + 8 + size]))
    return attrs, chunks


def unzip_block(stored: bytes, raw_size: int) -> bytes:
    """The ZIP codec's inverse: zlib, then the predictor (each byte the previous plus it, less 128), then
    the split (the block's even bytes first, its odd bytes after) woven back. A block that would not
    shrink is stored as it is."""
    if len(stored) == raw_size:
        return stored
    t = np.frombuffer(zlib.decompress(stored), np.uint8).astype(np.int64)
    assert len(t) == raw_size
    t[1:] -= 128
    split = (np.cumsum(t) % 256).astype(np.uint8)
    out = np.empty(raw_size, np.uint8)
    half = (raw_size + 1) // 2
    out[0::2], out[1::2] = split[:half], split[half:]
    return out.tobytes()


@pytest.mark.parametrize("size", SIZES)
def test_each_block_of_16_scanlines_is_compressed_alone(size):
    """Every chunk of the flow EXR decompresses by itself to its 16 lines (fewer in the last block):
    per line, channel A (dv) then Y (du), little-endian float32. That independence is what makes the bytes
    the same whoever compresses which block when."""
    w, h = size
    flow = np.random.default_rng(h).normal(0.0, 5.0, (h, w, 2)).astype(np.float32)
    attrs, chunks = exr_blocks(encode_flow_exr(flow))
    assert attrs["compression"] == b"\x03"  # ZIP_COMPRESSION: 16 lines a block
    assert [y for y, _ in chunks] == list(range(0, h, ZIP_LINES))
    for y, stored in chunks:
        lines = min(ZIP_LINES, h - y)
        raw = np.frombuffer(unzip_block(stored, lines * w * 2 * 4), "<f4").reshape(lines, 2, w)
        np.testing.assert_array_equal(raw[:, 0], flow[y : y + lines, :, 1])  # A = dv
        np.testing.assert_array_equal(raw[:, 1], flow[y : y + lines, :, 0])  # Y = du


W, H = 97, 71  # odd, and 71 rows: four blocks of 16 and one of 7


@pytest.fixture(scope="module")
def source_and_frames():
    """A 2-sequence, 4-frame random flight's source on the demo mesh and its frames: planar depth from the
    source's own ray caster through every pixel centre, RGB from the depth (Blender is not started)."""
    config = sequence_config(Path("unused"), width=W, height=H)
    mesh = load_mesh(config.mesh)
    make = lambda: sequence.SequenceSource.for_mesh(config, mesh)  # noqa: E731
    src = make()
    frames = []
    for i in range(8):
        pose = src.first(i)
        T = pose.T_local_from_cam
        rays = src.intr.pixel_rays().reshape(-1, 3)  # unit rays, OpenCV axes
        dirs = rays @ T[:3, :3].T
        hits, idx = src.caster.first_hits(np.tile(T[:3, 3], (len(dirs), 1)), dirs)
        depth = np.full(len(dirs), 1e10)
        depth[idx] = (hits - T[:3, 3]) @ T[:3, 2]
        depth = depth.reshape(H, W).astype(np.float32)
        rgb = np.clip(np.stack([depth % 256, depth * 3 % 256, depth * 7 % 256], -1), 0, 255).astype(np.uint8)
        frames.append(Frame(rgb, depth))
    return make, frames


def encode_all(source, frames) -> dict[int, dict[str, bytes]]:
    """Every frame through the source's encoder, in order, as the writer thread calls it."""
    out: dict[int, dict[str, bytes]] = {}
    for i, frame in enumerate(frames):
        for index, members in source.encoder(source.first(i))(frame).items():
            assert index not in out
            out[index] = members
    return out


def test_the_sequence_encoder_writes_the_serial_bytes(source_and_frames, monkeypatch):
    make, frames = source_and_frames
    beside = encode_all(make(), frames)
    monkeypatch.setattr(sequence, "FLOW_BESIDE", False)
    serial = encode_all(make(), frames)
    assert sorted(beside) == list(range(8))
    assert beside == serial
    for i, members in beside.items():
        has_flow = i % 4 != 3  # a sequence's last frame has no next frame
        assert ("flow.exr" in members) == has_flow == ("flow_mask.png" in members)
        assert (b'"flow_valid_fraction"' in members["json"]) == has_flow
    # The flow is the frames' own: not zero, and valid on most of the terrain.
    flow = decode_flow_exr(beside[0]["flow.exr"])
    assert np.abs(flow).max() > 0.1


def test_an_error_in_the_flow_thread_is_raised_and_leaves_its_frame_undone(source_and_frames, monkeypatch):
    """The flow thread's error reaches the writer's call (the job stops with it), and the frame whose flow
    failed is not handed out: a staged frame is always whole."""
    make, frames = source_and_frames
    src = make()
    calls = []

    def failing(*args, **kwargs):
        calls.append(threading.current_thread().name)
        raise RuntimeError("flow failed")

    monkeypatch.setattr(flow_sensor, "forward_flow", failing)  # what the rig's flow sensor computes with
    assert src.encoder(src.first(0))(frames[0]) == {}  # held for the next frame's depth
    with pytest.raises(RuntimeError, match="flow failed"):
        src.encoder(src.first(1))(frames[1])
    assert calls and calls[0].startswith("synthgen-flow")  # it did run beside, on its own thread
