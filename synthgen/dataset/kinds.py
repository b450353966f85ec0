"""The kinds of dataset synthgen writes, one spec each: what a dataset of the kind is, for every reader.

A dataset's manifest names its kind (``kind``; datasets without one are stills). ``DatasetKind`` says what
a reader may expect of it: what makes one (``made_by``), what each sample's JSON holds, whether its depth has
holes, whether each sample has a camera of its own or a real photo, whether its samples are sequences of
frames in time, and the checks ``synthgen verify`` runs on its poses and on the whole dataset. The readers
(the reader's ``Dataset``, verify, export, the trainer, the viewer, the card) ask the spec, not the kind's
name; the writer's side (the pose source, the manifest's statistics, the summary, the preview and dry run)
is keyed by the same spec (``synthgen.poses.source.SOURCES`` and the tables beside it).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from synthgen.camera.pose import camera_rotation
from synthgen.errors import SynthgenError

TOL = 1e-9
Samples = dict[int, tuple[dict[str, Any], set[str]]]  # index -> (its JSON, its members' suffixes)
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


def _sequence_problems(manifest: dict[str, Any], samples: Samples) -> list[str]:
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


@dataclass(frozen=True)
class DatasetKind:
    """One kind of dataset (the manifest's ``kind``) and what its readers may expect of it."""

    name: str  # the manifest's kind
    about: str  # what it is, in a few words
    made_by: str  # what ``synthgen render`` is given to make one ("" for the default, random stills)
    meta_keys: tuple[str, ...]  # what every sample's JSON holds (verify reads them)
    holes: bool  # depth may be 0 where the ray left the mesh, and valid_fraction says how much is not
    own_cameras: bool  # each sample may have a camera of its own (a flight's shots)
    photos: bool  # samples may hold the real photo they twin (``photo.png`` / ``photo.jpg``)
    sequences: bool  # runs of consecutive samples are sequences of frames in time
    summary_unit: str  # what the render's summary times ("per accepted frame")
    poses: Callable[[dict[str, Any], dict[str, Any]], list[str]] | None = None  # verify: a pose against the settings
    dataset: Callable[[dict[str, Any], Samples], list[str]] | None = None  # verify: the whole dataset's checks

    def __hash__(self) -> int:
        return hash(self.name)


STILLS = DatasetKind(
    "stills",
    "random still poses over the mesh (the paper's search)",
    "",
    META_KEYS,
    holes=False,
    own_cameras=False,
    photos=False,
    sequences=False,
    summary_unit="per accepted frame",
    poses=_pose_problems,
)
TWIN = DatasetKind(
    "twin",
    "a real flight's shots, each with its photo",
    "--poses SOURCE",
    TWIN_META_KEYS,
    holes=True,
    own_cameras=True,
    photos=True,
    sequences=False,
    summary_unit="per frame",
)
SEQUENCE = DatasetKind(
    "sequence",
    "sequences of frames flown through time",
    "--trajectory KIND|FILE",
    SEQUENCE_META_KEYS,
    holes=True,
    own_cameras=False,
    photos=False,
    sequences=True,
    summary_unit="per frame",
    dataset=_sequence_problems,
)
KINDS: dict[str, DatasetKind] = {k.name: k for k in (STILLS, TWIN, SEQUENCE)}


def kind_named(name: str) -> DatasetKind:
    """The spec of a kind by its name; one line for a name synthgen does not write."""
    if name not in KINDS:
        raise SynthgenError(f"unknown dataset kind {name!r} (synthgen writes {', '.join(KINDS)})")
    return KINDS[name]


def kind_of(manifest: dict[str, Any]) -> DatasetKind:
    """The kind of the dataset a manifest describes (stills where it names none: datasets before kinds)."""
    return kind_named(str(manifest.get("kind", STILLS.name)))
