"""``synthgen verify``: is a dataset whole, and does every sample keep the contract?"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from synthgen.camera.model import Distortion, Intrinsics
from synthgen.camera.pose import camera_rotation
from synthgen.dataset.members import ADDED_BY, BY_SUFFIX, rows
from synthgen.dataset.reader import decode_sample, iter_shard_members, read_manifest
from synthgen.errors import SynthgenError
from synthgen.files import file_sha256

TOL = 1e-9
PINHOLE = {"model": "none", "coeffs": []}  # what samples and manifests written before lens models were meant
# What the checks below read from a sample's JSON: without one of them the sample cannot be checked.
META_KEYS = ("index", "K", "T_world_from_cam", "altitude_m", "tilt_x_deg", "tilt_y_deg", "yaw_deg")
TWIN_META_KEYS = ("index", "K", "T_world_from_cam", "photo", "valid_fraction")  # a flight's shots: poses as given
SEQUENCE_META_KEYS = (
    "index",
    "K",
    "T_world_from_cam",
    "sequence",
    "frame",
    "t",
    "velocity_world",
    "angular_velocity_cam",
    "valid_fraction",
)
TIME_TOL_S = 1e-9


def _pose_problems(meta: dict, config: dict) -> list[str]:
    """Poses must lie in the configured ranges, and the rotation must be the one its angles give."""
    out = []
    lo, hi = config["altitude"]
    if not lo - TOL <= meta["altitude_m"] <= hi + TOL:
        out.append(f"altitude {meta['altitude_m']:.3f} m outside {lo:g}..{hi:g}")
    for name, bound in (("tilt_x_deg", config["tilt"]), ("tilt_y_deg", config["tilt"]), ("yaw_deg", config["yaw"])):
        if abs(meta[name]) > bound + TOL:
            out.append(f"{name} {meta[name]:.3f} outside +-{bound:g}")
    T = np.asarray(meta["T_world_from_cam"], dtype=np.float64)
    R = camera_rotation(meta["tilt_x_deg"], meta["tilt_y_deg"], meta["yaw_deg"])
    if T.shape != (4, 4) or not np.allclose(T[:3, :3], R, atol=1e-9) or not np.allclose(T[3], [0, 0, 0, 1]):
        out.append("T_world_from_cam does not match its tilt and yaw angles")
    bound = config.get("max_blur")  # --max-blur: every sample states its blur ratio, at most the bound
    if bound is not None and not (meta.get("blur_ratio") is not None and meta["blur_ratio"] <= bound + TOL):
        out.append(f"blur_ratio {meta.get('blur_ratio')} not at most --max-blur {bound:g}")
    return out


@functools.lru_cache(maxsize=4)  # a flight's shots may each have a camera: the recent ones
def _rays(width: int, height: int, K: tuple[float, ...], model: str, coeffs: tuple[float, ...]) -> np.ndarray:
    return Intrinsics(width, height, K[0], K[4], K[2], K[5], distortion=Distortion(model, coeffs)).pixel_rays()


def _camera_rays(camera: dict) -> np.ndarray:
    """Unit rays through the pixel centres of a camera as the manifest or a sample's JSON states it
    (normals must face against them)."""
    d = camera.get("distortion", PINHOLE)
    K = tuple(float(v) for row in camera["K"] for v in row)
    return _rays(camera["width"], camera["height"], K, d["model"], tuple(d["coeffs"]))


@dataclass(frozen=True)
class KindChecks:
    """What differs in checking the samples of one kind of dataset (the manifest's ``kind``)."""

    meta_keys: tuple[str, ...]
    holes: bool  # depth may be 0 where the ray left the mesh, and valid_fraction says how much is not
    own_cameras: bool  # each sample may have a camera of its own (a flight's shots)
    poses: Callable[[dict[str, Any], dict[str, Any]], list[str]] | None  # the poses against the settings
    dataset: Callable[[dict[str, Any], dict[int, tuple[dict[str, Any], set[str]]]], list[str]] | None = None


def _sequence_problems(manifest: dict[str, Any], samples: dict[int, tuple[dict[str, Any], set[str]]]) -> list[str]:
    """Every sequence whole and in order, its times 1/rate apart, flow on all its frames but the last."""
    seq = manifest["sequence"]
    K, rate = int(seq["frames"]), float(seq["rate_hz"])
    flow = "flow" in manifest["config"].get("outputs", ())
    out = []
    for s in range(int(seq["sequences"])):
        frames = [samples.get(i) for i in range(s * K, (s + 1) * K)]
        if any(f is None for f in frames):
            continue  # a missing sample is named once, below
        metas = [m for m, _ in frames]  # type: ignore[misc]
        if [(m["sequence"], m["frame"]) for m in metas] != [(s, k) for k in range(K)]:
            out.append(f"sequence {s}: its samples are not its frames 0..{K - 1} in order")
            continue
        steps = np.diff([m["t"] for m in metas])
        if seq.get("at") != "captures" and np.abs(steps - 1.0 / rate).max() > TIME_TOL_S:  # captures: the log's
            out.append(f"sequence {s}: frame times do not step by 1/rate = {1.0 / rate:g} s")
        for k, (_, members) in enumerate(frames):  # type: ignore[misc]
            has = {"flow.exr", "flow_mask.png"} & members
            want = flow and k < K - 1
            if want and has != {"flow.exr", "flow_mask.png"}:
                out.append(f"sequence {s} frame {k}: lacks its flow (flow.exr and flow_mask.png)")
            elif not want and has:
                out.append(
                    f"sequence {s} frame {k}: holds flow, which "
                    + ("the last frame has no next frame for" if flow else "the job did not ask for")
                )
    return out


KINDS = {
    "stills": KindChecks(META_KEYS, holes=False, own_cameras=False, poses=_pose_problems),
    "twin": KindChecks(TWIN_META_KEYS, holes=True, own_cameras=True, poses=None),
    "sequence": KindChecks(SEQUENCE_META_KEYS, holes=True, own_cameras=False, poses=None, dataset=_sequence_problems),
}


def verify(root: str | Path) -> tuple[list[str], int]:
    """Return (problems, samples checked); an unreadable manifest raises SynthgenError."""
    root = Path(root)
    manifest = read_manifest(root)
    config = manifest["config"]
    kind = KINDS[manifest.get("kind", "stills")]
    K = np.asarray(manifest["camera"]["K"])
    W, H = manifest["camera"]["width"], manifest["camera"]["height"]
    # Members the job's outputs promise every sample (datasets of the default outputs record none), the
    # simulated sensors its settings name (each by a setting of its member's name) and the sensors
    # declared outside the package whose record the manifest holds (under the sensor's key).
    promised = [
        m.suffix
        for m in rows()
        if (m.name in config.get("outputs", ()) or config.get(m.name) is not None or ADDED_BY.get(m.suffix) in manifest)
        and not m.required
        and kind.dataset is None
    ]  # a kind with checks of its own checks what its samples hold
    found: dict[int, tuple[dict[str, Any], set[str]]] = {}
    normals = "normal.exr" in promised
    problems: list[str] = []
    seen: set[int] = set()
    for shard in manifest["shards"]:
        path = root / shard["path"]
        name = shard["path"]
        if not path.is_file():
            problems.append(f"{name}: missing")
            continue
        if file_sha256(path) != shard["sha256"]:
            problems.append(f"{name}: sha256 differs from the manifest (corrupted or replaced)")
        count = 0
        try:
            for key, members in iter_shard_members(path):
                count += 1
                where = f"{name}: sample {key}"
                if not key.isdigit():
                    problems.append(f"{where}: the key is not a sample index")
                    continue
                if int(key) in seen:  # by key: a JSON index that differs is its own problem below
                    problems.append(f"{where}: duplicate sample")
                seen.add(int(key))
                try:
                    s = decode_sample(key, members)
                except SynthgenError as exc:
                    problems.append(f"{name}: {exc}")
                    continue
                lacking = [k for k in kind.meta_keys if k not in s.meta]
                if lacking:
                    problems.append(f"{where}: JSON lacks {', '.join(lacking)}")
                    continue
                index = s.meta["index"]
                if index != int(key):
                    problems.append(f"{where}: JSON index {index} differs from its key")
                for suffix in members:
                    member = BY_SUFFIX[suffix]
                    problem = member.check(s.channel(member.name), H, W)
                    if problem:
                        problems.append(f"{where}: {suffix} {problem}")
                lacking = [suffix for suffix in promised if suffix not in members]
                if lacking:
                    problems.append(f"{where}: lacks {', '.join(lacking)}, which the manifest's outputs promise")
                rays = _camera_rays(s.meta if kind.own_cameras else manifest["camera"]) if normals else None
                if (
                    rays is not None
                    and s.normal is not None
                    and s.normal.shape == rays.shape
                    and (np.einsum("...i,...i", s.normal, rays) > 0).any()
                ):
                    problems.append(f"{where}: normal.exr holds normals facing away from the camera")
                found[int(key)] = (s.meta, set(members))
                if kind.holes:  # 0 where the ray leaves the mesh
                    if not (np.isfinite(s.depth).all() and (s.depth >= 0).all()):
                        problems.append(f"{where}: depth has non-finite or negative pixels")
                    elif abs(float((s.depth > 0).mean()) - s.meta["valid_fraction"]) > 1e-9:
                        problems.append(f"{where}: valid_fraction differs from the depth's")
                elif not (np.isfinite(s.depth).all() and (s.depth > 0).all()):
                    problems.append(f"{where}: depth has non-finite or non-positive pixels")
                # A flight's shots may each have their own camera (the manifest's is the first shot's).
                if not kind.own_cameras and (s.K.shape != K.shape or not np.allclose(s.K, K)):
                    problems.append(f"{where}: K differs from the manifest's camera")
                if not kind.own_cameras and s.meta.get("distortion", PINHOLE) != manifest["camera"].get(
                    "distortion", PINHOLE
                ):
                    problems.append(f"{where}: distortion differs from the manifest's camera")
                if kind.poses is not None:
                    problems += [f"{where}: {p}" for p in kind.poses(s.meta, config)]
        except SynthgenError as exc:
            problems.append(str(exc))
        if count != shard["num_samples"]:
            problems.append(f"{name}: holds {count} samples, manifest says {shard['num_samples']}")
    if kind.dataset is not None:
        problems += kind.dataset(manifest, found)
    missing = sorted(set(range(manifest["num_samples"])) - seen)
    if missing:
        problems.append(f"{len(missing)} sample(s) missing, first {missing[0]:09d}")
    return problems, len(seen)
