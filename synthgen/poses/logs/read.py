"""Which kind of flight log a path holds (by its content, not its name), and reading it."""

from __future__ import annotations

import functools
from pathlib import Path

from synthgen.poses.logs.flight import LoggedFlight

MAGICS = (
    (b"ULog\x01\x12\x35", "ulog"),  # PX4 ULog: the file magic of its 16-byte header
    (b"#ROSBAG V2.0\n", "rosbag1"),  # ROS 1 bag format 2.0
    (b"\x89MCAP0\r\n", "mcap"),  # MCAP's magic (a ROS 2 bag's storage, or a file of its own)
    (b"SQLite format 3\x00", "rosbag2-sqlite"),  # a ROS 2 bag's .db3
)
LOG_KINDS = ("ulog", "rosbag1", "mcap", "rosbag2-sqlite", "rosbag2")


def log_kind(path: str | Path) -> str | None:
    """``ulog``, ``rosbag1``, ``mcap``, ``rosbag2-sqlite`` (a .db3), ``rosbag2`` (a bag's folder), or None
    (not a log: a TUM or CSV pose file, or nothing readable)."""
    p = Path(path)
    if p.is_dir():
        return "rosbag2" if (p / "metadata.yaml").is_file() else None
    try:
        with open(p, "rb") as f:
            head = f.read(16)
    except OSError:
        return None
    for magic, kind in MAGICS:
        if head.startswith(magic):
            return kind
    return None


def read_flight(
    path: str | Path,
    topic: str | None = None,
    frame: str | None = None,
    imu_topic: str | None = None,
    use_gimbal: bool = True,
) -> LoggedFlight:
    """The log at ``path`` as a ``LoggedFlight`` in its own frames (a ULog's NED/FRD, a bag's ENU/FLU).
    ``use_gimbal``: whether a ULog's gimbal attitude steers the camera (False: an explicit mount wins,
    and the gimbal's logged span does not cut the flight)."""
    p = Path(path)
    stat = p.stat()
    return _read_cached(str(p), stat.st_mtime_ns, stat.st_size, topic, frame, imu_topic, use_gimbal)


@functools.lru_cache(maxsize=2)
def _read_cached(
    path: str,
    mtime_ns: int,
    size: int,
    topic: str | None,
    frame: str | None,
    imu_topic: str | None,
    use_gimbal: bool,
) -> LoggedFlight:
    kind = log_kind(path)
    if kind == "ulog":
        from synthgen.poses.logs.ulog import read_ulog

        return read_ulog(path, use_gimbal)
    if kind is None:
        raise ValueError(f"{path} is not a flight log")
    from synthgen.poses.logs.bags import read_bag

    return read_bag(path, kind, topic, frame, imu_topic)
