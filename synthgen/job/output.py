"""A job's output directory: claiming it for one dataset, naming its parts, and finishing it.

Nothing here deletes anything. A directory is claimed by its settings (``.synthgen/settings.json``),
checked and written under a short lock so that many processes starting at once on a new
directory (SLURM array tasks, duplicates) agree on one dataset; the manifest is written last.
"""

from __future__ import annotations

import errno
import json
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from synthgen.config import RenderConfig, intrinsics_of
from synthgen.dataset.codec import encode_json
from synthgen.dataset.kinds import TWIN, kind_of
from synthgen.dataset.lock import file_lock, is_held
from synthgen.dataset.members import channel_notes
from synthgen.dataset.reader import FORMAT_VERSION, iter_shard_meta
from synthgen.dataset.writer import STATE_DIR, DatasetWriter
from synthgen.errors import SynthgenError
from synthgen.files import atomic_write
from synthgen.mesh.load import Mesh
from synthgen.poses.sequence import sequence_record
from synthgen.poses.source import SOURCES

SETTINGS = "settings.json"
JOB = "job.json"


@dataclass(frozen=True)
class Part:
    """Task ``index`` of ``count`` in a sharded job (a SLURM array): it renders shards j = index mod count."""

    index: int = 0
    count: int = 1

    def __post_init__(self) -> None:
        if not (self.count >= 1 and 0 <= self.index < self.count):
            raise SynthgenError(f"--shard-index must be in [0, --num-shards), got {self.index} of {self.count}")

    def shards(self, num_shards: int) -> list[int]:
        return [j for j in range(num_shards) if j % self.count == self.index]

    @property
    def lock_name(self) -> str:
        return "lock" if self.count == 1 else f"lock.part-{self.index}-of-{self.count}"

    def describe(self, out: Path) -> str:
        return f"{out}" + (f" (part {self.index} of {self.count})" if self.count > 1 else "")


def output_error(exc: OSError, out: Path) -> SynthgenError:
    """A failed write as one line that keeps its cause (what failed, on which file) and says what to do."""
    if exc.errno in (errno.ENOSPC, errno.EDQUOT):
        todo = "free some space and run"
    elif exc.errno in (errno.EACCES, errno.EPERM, errno.EROFS):
        todo = "make it writable and run"
    else:
        todo = "once that is fixed, run"
    where = f" ({exc.filename})" if exc.filename else ""
    return SynthgenError(
        f"cannot write to {out}: {exc.strerror or exc}{where}. The samples written so far are "
        f"kept; {todo} the same command again to resume"
    )


def settings_record(config: RenderConfig, mesh: Mesh) -> dict[str, Any]:
    """What a dataset's samples depend on: its settings, its mesh and the format they are written in."""
    return {"settings": config.dataset_settings(), "mesh_sha256": mesh.sha256, "format_version": FORMAT_VERSION}


def job_record(config: RenderConfig, mesh: Mesh) -> dict[str, Any]:
    """The manifest without its shards and stats: what ``finalize`` (or ``synthgen merge``) completes."""
    intr = intrinsics_of(config)
    flight = (
        {"kind": TWIN.name, "poses": {"path": config.twin.poses, "images": config.twin.images}}
        if config.twin.poses
        else {}
    )
    if config.sequence.trajectory:
        flight = sequence_record(config)
    return {
        **flight,
        **channel_notes(config.output.outputs),  # what the manifest says of each channel asked for (members.MEMBERS)
        **config.rig().on_mesh(mesh, config).record(),  # the camera's effects and each sensor: model, mount
        "num_samples": config.n,
        "seed": config.seed,
        "config": config.dataset_settings(),
        "mesh": {
            "path": str(config.mesh),
            "sha256": mesh.sha256,
            "up_axis": config.up_axis,
            "offset": mesh.offset.tolist(),
            "georef": mesh.georef,
        },
        "camera": {
            "width": intr.width,
            "height": intr.height,
            "K": intr.K.tolist(),
            "distortion": intr.distortion.as_dict(),
        },
    }


def open_output(out: Path) -> Path:
    """Make sure ``out`` can hold a synthgen dataset and has its state directory; returns that."""
    if out.exists() and not out.is_dir():
        raise SynthgenError(f"output path {out} exists and is not a directory")
    # One listing, not an is_dir() then a listing: another job may create the state directory between the two.
    names = {p.name for p in out.iterdir()} if out.is_dir() else set()
    if names and STATE_DIR not in names:
        raise SynthgenError(f"output directory {out} is not empty and holds no synthgen dataset; use another --out")
    state = out / STATE_DIR
    try:
        state.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise SynthgenError(f"cannot write to output directory {out}: {exc.strerror or exc}") from None
    return state


def holds_samples(out: Path) -> bool:
    return any((out / "shards").glob("*.tar")) or any((out / STATE_DIR / "staging").glob("*.json"))


def prepare_output(config: RenderConfig, mesh: Mesh, out: Path, own_lock: Path) -> None:
    """Claim ``out`` for this dataset (call holding ``own_lock``, this part's lock).

    A directory holding samples of other settings, or in use by a job of other settings, is
    refused: two datasets are never mixed. One that holds no sample yet (a job that failed before
    its first sample) takes the new settings, with a note.
    """
    state = out / STATE_DIR
    record = settings_record(config, mesh)
    with file_lock(state / "prepare.lock"):
        try:
            old = json.loads((state / SETTINGS).read_text())
        except (FileNotFoundError, json.JSONDecodeError):
            old = None
        if old is not None and old != record:
            diff = sorted(
                k
                for k in set(old["settings"]) | set(record["settings"])
                if old["settings"].get(k) != record["settings"].get(k)
            )
            if old["mesh_sha256"] != record["mesh_sha256"]:
                diff.insert(0, "mesh (a different file)")
            if old.get("format_version", 1) != FORMAT_VERSION:  # e.g. half a job of an older synthgen
                diff.insert(0, f"format_version {old.get('format_version', 1)}, this synthgen writes {FORMAT_VERSION}")
            running = [p for p in state.glob("lock*") if p != own_lock and is_held(p)]
            if holds_samples(out) or running:
                raise SynthgenError(
                    f"output directory {out} holds a dataset made with other settings ({', '.join(diff)}); "
                    "use another --out or delete it"
                )
            print(
                f"synthgen: note: {out} held no samples yet; its settings ({', '.join(diff)}) are replaced",
                file=sys.stderr,
            )
        try:
            atomic_write(state / SETTINGS, encode_json(record))
            atomic_write(state / JOB, encode_json(job_record(config, mesh)))
        except OSError as exc:
            raise output_error(exc, out) from None


def finalize(out: Path) -> dict[str, Any]:
    """Write the manifest once every shard is packed (``synthgen merge``); else name what is missing."""
    state = out / STATE_DIR
    try:
        job = json.loads((state / JOB).read_text())
    except FileNotFoundError:
        raise SynthgenError(f"{out} holds no synthgen job (no {STATE_DIR}/{JOB})") from None
    try:
        writer = DatasetWriter(out, job["num_samples"], job["config"]["shard_size"])
        writer.pack_ready()
        missing = [s for s in range(len(writer.ranges)) if not writer.is_packed(s)]
        if missing:
            names = ", ".join(
                f"shard-{s:06d} (samples {writer.ranges[s].start}-{writer.ranges[s].stop - 1})" for s in missing[:10]
            )
            more = f" and {len(missing) - 10} more" if len(missing) > 10 else ""
            raise SynthgenError(f"{len(missing)} of {len(writer.ranges)} shards are not finished yet: {names}{more}")
        metas = [m for s in range(len(writer.ranges)) for m in iter_shard_meta(writer.shard_path(s))]
        stats = SOURCES[kind_of(job)].statistics(metas)  # what the kind's manifest states of its samples
        return writer.write_manifest({**job, "stats": stats})
    except OSError as exc:
        raise output_error(exc, out) from None
