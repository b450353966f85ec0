"""``synthgen verify``: is a dataset whole, and does every sample keep the contract?"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Any

import numpy as np

from synthgen.camera.model import Distortion, Intrinsics
from synthgen.dataset.kinds import kind_of
from synthgen.dataset.members import ADDED_BY, BY_SUFFIX, rows
from synthgen.dataset.reader import decode_sample, iter_shard_members, read_manifest
from synthgen.errors import SynthgenError
from synthgen.files import file_sha256

TOL = 1e-9
PINHOLE = {"model": "none", "coeffs": []}  # what samples and manifests written before lens models were meant


@functools.lru_cache(maxsize=4)  # a flight's shots may each have a camera: the recent ones
def _rays(width: int, height: int, K: tuple[float, ...], model: str, coeffs: tuple[float, ...]) -> np.ndarray:
    return Intrinsics(width, height, K[0], K[4], K[2], K[5], distortion=Distortion(model, coeffs)).pixel_rays()


def _camera_rays(camera: dict) -> np.ndarray:
    """Unit rays through the pixel centres of a camera as the manifest or a sample's JSON states it
    (normals must face against them)."""
    d = camera.get("distortion", PINHOLE)
    K = tuple(float(v) for row in camera["K"] for v in row)
    return _rays(camera["width"], camera["height"], K, d["model"], tuple(d["coeffs"]))


def _rig_promised(channel: str, config: dict[str, Any]) -> bool:
    """Whether every sample of a rig has a camera's ``channel``: its rgb and depth, its normals and labels where
    the job asks for them (instances only where a source has them)."""
    asked = (channel == "normal" and "normal" in config.get("outputs", ())) or (
        channel == "labels" and bool(config.get("labels"))
    )
    return channel in ("rgb", "depth") or asked


def verify(root: str | Path) -> tuple[list[str], int]:
    """Return (problems, samples checked); an unreadable manifest raises SynthgenError."""
    root = Path(root)
    manifest = read_manifest(root)
    config = manifest["config"]
    kind = kind_of(manifest)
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
    # A rig's other cameras (``--rig``): each camera's rgb and depth, and its normals where the job asks for them.
    rig = [c["name"] for c in manifest.get("cameras", ()) if isinstance(c, dict) and "name" in c]
    promised += [
        m.suffix
        for m in rows()
        if (m.camera in rig and _rig_promised(m.name.split(".", 1)[1], config))
        or (m.camera == "stereo" and "stereo" in manifest)
    ]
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
                cameras = {c.get("name"): c for c in s.meta.get("cameras", ()) if isinstance(c, dict)}
                stated = [{k: v for k, v in c.items() if k != "T_world_from_cam"} for c in cameras.values()]
                if isinstance(s.meta.get("stereo"), dict):  # the rectified pair's size, for its members
                    cameras["stereo"] = s.meta["stereo"]
                if rig and stated != manifest["cameras"]:
                    problems.append(f"{where}: the JSON's cameras differ from the manifest's rig")
                for suffix in members:
                    member = BY_SUFFIX[suffix]
                    if member.camera is not None and member.camera not in cameras:
                        problems.append(f"{where}: {suffix} is of {member.camera}, which the JSON's cameras lack")
                        continue
                    h, w = (
                        (H, W)
                        if member.camera is None
                        else (cameras[member.camera]["height"], cameras[member.camera]["width"])
                    )
                    problem = member.check(s.channel(member.name), h, w)
                    if problem is None and member.camera is not None and member.name.endswith(".normal"):
                        view_rays = _camera_rays(cameras[member.camera])
                        if (np.einsum("...i,...i", s.channel(member.name), view_rays) > 0).any():
                            problem = "holds normals facing away from the camera"
                    if problem is None and member.against_manifest is not None:
                        problem = member.against_manifest(s.channel(member.name), manifest)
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
