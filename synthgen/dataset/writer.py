"""Writing a dataset crash-safely: staged samples, atomically renamed shards, then the manifest.

Each finished sample is staged as its own files (the JSON last, as the commit mark); a shard is
packed only when all its samples are staged, into a temp file that is fsynced and renamed. A
reader therefore never sees half a shard, and a killed job resumes from the staged samples.
Tar members carry fixed metadata, so the same samples always give the same shard bytes.
"""

from __future__ import annotations

import io
import json
import os
import tarfile
from pathlib import Path
from typing import Any, Iterable

from synthgen.dataset.codec import encode_json
from synthgen.dataset.reader import FORMAT, FORMAT_VERSION, MEMBER_SUFFIXES
from synthgen.mesh import file_sha256

STATE_DIR = ".synthgen"


def key_of(index: int) -> str:
    return f"{index:09d}"


def shard_name(shard: int) -> str:
    return f"shard-{shard:06d}.tar"


def fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def atomic_write(path: Path, data: bytes) -> None:
    """Write via a temp file in the same directory, fsync, rename: all or nothing."""
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)  # a full disk must not also keep the half-written copy
        raise
    fsync_dir(path.parent)


def shard_ranges(n: int, shard_size: int) -> list[range]:
    return [range(s, min(s + shard_size, n)) for s in range(0, n, shard_size)]


class DatasetWriter:
    """Owns OUT/shards, OUT/.synthgen/staging and OUT/manifest.json of one dataset."""

    def __init__(self, root: Path, n: int, shard_size: int) -> None:
        self.root = root
        self.shards_dir = root / "shards"
        self.state_dir = root / STATE_DIR
        self.staging = self.state_dir / "staging"
        self.ranges = shard_ranges(n, shard_size)
        for d in (self.shards_dir, self.staging):
            d.mkdir(parents=True, exist_ok=True)

    # -- samples ---------------------------------------------------------------------------------
    def _staged(self, index: int, suffix: str) -> Path:
        return self.staging / f"{key_of(index)}.{suffix}"

    def stage(self, index: int, members: dict[str, bytes]) -> None:
        """Stage one sample; the JSON goes last, so a sample counts only once all of it is on disk."""
        for suffix in MEMBER_SUFFIXES:
            atomic_write(self._staged(index, suffix), members[suffix])

    def is_staged(self, index: int) -> bool:
        return self._staged(index, "json").exists()

    # -- shards ----------------------------------------------------------------------------------
    def shard_path(self, shard: int) -> Path:
        return self.shards_dir / shard_name(shard)

    def _record_path(self, shard: int) -> Path:
        return self.state_dir / f"{shard_name(shard)}.json"

    def is_packed(self, shard: int) -> bool:
        return self.shard_path(shard).exists() and self._record_path(shard).exists()

    def pack_ready(self) -> list[int]:
        """Pack every shard whose samples are all staged; returns the shards packed now."""
        packed = []
        for s, r in enumerate(self.ranges):
            if not self.is_packed(s) and all(self.is_staged(i) for i in r):
                self._pack(s, r)
                packed.append(s)
        return packed

    def pack_shard_of(self, index: int) -> bool:
        """Pack the shard holding ``index`` if all its samples are staged now."""
        shard = index // (self.ranges[0].stop - self.ranges[0].start)
        r = self.ranges[shard]
        if self.is_packed(shard) or not all(self.is_staged(i) for i in r):
            return False
        self._pack(shard, r)
        return True

    def _pack(self, shard: int, indices: Iterable[int]) -> None:
        final = self.shard_path(shard)
        tmp = final.with_name(f".{final.name}.tmp")
        count = 0
        try:
            with open(tmp, "wb") as raw:
                with tarfile.open(fileobj=raw, mode="w", format=tarfile.USTAR_FORMAT) as tar:
                    for i in indices:
                        for suffix in MEMBER_SUFFIXES:
                            data = self._staged(i, suffix).read_bytes()
                            info = tarfile.TarInfo(f"{key_of(i)}.{suffix}")
                            info.size, info.mode, info.mtime = len(data), 0o644, 0
                            tar.addfile(info, io.BytesIO(data))
                        count += 1
                raw.flush()
                os.fsync(raw.fileno())
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
        record = {"path": f"shards/{final.name}", "num_samples": count, "sha256": file_sha256(tmp)}
        atomic_write(self._record_path(shard), encode_json(record))
        os.replace(tmp, final)
        fsync_dir(final.parent)
        for i in indices:
            for suffix in MEMBER_SUFFIXES:
                self._staged(i, suffix).unlink(missing_ok=True)

    def shard_records(self) -> list[dict[str, Any]]:
        return [json.loads(self._record_path(s).read_bytes()) for s in range(len(self.ranges))]

    # -- manifest --------------------------------------------------------------------------------
    def write_manifest(self, body: dict[str, Any]) -> dict[str, Any]:
        manifest = {"format": FORMAT, "format_version": FORMAT_VERSION, **body, "shards": self.shard_records()}
        atomic_write(self.root / "manifest.json", encode_json(manifest))
        return manifest
