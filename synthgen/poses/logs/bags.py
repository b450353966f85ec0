"""ROS 1 bags, ROS 2 bags (a folder, or its ``.db3``) and MCAP files, read with ``rosbags`` (the ``logs`` extra).

Poses (ROS REP 103: the world ENU, the body FLU; the pose of the child frame in its parent) from one
topic (``--topic``; the only pose topic when not given):

- ``geometry_msgs/PoseStamped``: ``pose`` at ``header.stamp``;
- ``nav_msgs/Odometry``: ``pose.pose`` at ``header.stamp``;
- ``tf2_msgs/TFMessage`` (``/tf``): the transforms whose ``child_frame_id`` is ``--frame``, in their parent.

The IMU: the ``sensor_msgs/Imu`` topic (``--imu-topic``; the only one when not given): ``angular_velocity``
and ``linear_acceleration`` in the message's frame, taken as the body's. Times are the header stamps
(the bag's receive time where a stamp is zero).
"""

from __future__ import annotations

import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from synthgen.errors import SynthgenError
from synthgen.poses.logs.flight import ImuLog, LoggedFlight, check_times

POSE_TYPES = {
    "geometry_msgs/msg/PoseStamped": "PoseStamped",
    "nav_msgs/msg/Odometry": "Odometry",
    "tf2_msgs/msg/TFMessage": "TFMessage",
}
IMU_TYPE = "sensor_msgs/msg/Imu"
SUFFIX = {"rosbag1": ".bag", "mcap": ".mcap", "rosbag2-sqlite": ".db3"}


def _rosbags() -> Any:
    try:
        import rosbags.highlevel as highlevel
        from rosbags.typesys import Stores, get_typestore
    except ImportError:
        raise SynthgenError(
            "reading ROS bags and MCAP needs rosbags: pip install 'synthgen[logs]' (or pip install rosbags)"
        ) from None
    return highlevel, get_typestore(Stores.LATEST)


@contextmanager
def _named(path: Path, kind: str) -> Iterator[Path]:
    """``path`` under the file name rosbags wants for its kind (it goes by the suffix): a link when it differs."""
    want = SUFFIX.get(kind)
    if want is None or path.is_dir() or path.suffix == want:
        yield path
        return
    with tempfile.TemporaryDirectory(prefix="synthgen-bag-") as tmp:
        link = Path(tmp) / f"log{want}"
        link.symlink_to(path.resolve())
        yield link


def _stamp_s(header: Any, fallback_ns: int) -> float:
    sec, nsec = int(header.stamp.sec), int(header.stamp.nanosec)
    return sec + nsec * 1e-9 if (sec or nsec) else fallback_ns * 1e-9


def _describe(connections: list[Any]) -> str:
    named = sorted({(c.topic, c.msgtype.split("/")[-1]) for c in connections})
    return ", ".join(f"{topic} ({kind})" for topic, kind in named) or "none"


def _pick(connections: list[Any], types: set[str], asked: str | None, what: str, flag: str, path: str) -> Any:
    """The connection of the topic asked, or the only one of the types; one line listing them otherwise."""
    fits = [c for c in connections if c.msgtype in types]
    if asked is not None:
        chosen = [c for c in fits if c.topic == asked]
        if not chosen:
            raise SynthgenError(f"{path}: no {what} topic {asked!r}; {what} topics in it: {_describe(fits)}")
        return chosen[0]
    topics = sorted({c.topic for c in fits})
    if len(topics) == 1:
        return next(c for c in fits if c.topic == topics[0])
    if not topics:
        return None
    raise SynthgenError(f"{path}: several {what} topics, give {flag}: {_describe(fits)}")


def read_bag(
    path: str, kind: str, topic: str | None = None, frame: str | None = None, imu_topic: str | None = None
) -> LoggedFlight:
    """A bag's body motion (ENU/FLU) and IMU; one SynthgenError line for a missing or ambiguous topic."""
    highlevel, typestore = _rosbags()
    p = Path(path)
    with _named(p, kind) as named:
        try:
            reader = highlevel.AnyReader([named], default_typestore=typestore)
            reader.open()
        except Exception as exc:  # rosbags' reader errors, a truncated file
            raise SynthgenError(f"{path}: not a readable {kind} ({exc.__class__.__name__}: {exc})") from None
        try:
            return _read(reader, path, kind, topic, frame, imu_topic)
        finally:
            reader.close()


def _read(
    reader: Any, path: str, kind: str, topic: str | None, frame: str | None, imu_topic: str | None
) -> LoggedFlight:
    conns = list(reader.connections)
    pose_conn = _pick(conns, set(POSE_TYPES), topic, "pose", "--topic", path)
    if pose_conn is None:
        raise SynthgenError(
            f"{path}: no pose topic (PoseStamped, Odometry or TFMessage); topics in it: {_describe(conns)}"
        )
    msg_kind = POSE_TYPES[pose_conn.msgtype]
    times: list[float] = []
    xyz: list[tuple[float, float, float]] = []
    quat: list[tuple[float, float, float, float]] = []
    children: dict[str, set[str]] = {}
    for conn, stamp_ns, raw in reader.messages(connections=[c for c in conns if c.topic == pose_conn.topic]):
        msg = reader.deserialize(raw, conn.msgtype)
        if msg_kind == "TFMessage":
            for tf in msg.transforms:
                children.setdefault(tf.child_frame_id, set()).add(tf.header.frame_id)
                if tf.child_frame_id == frame:
                    tr, q = tf.transform.translation, tf.transform.rotation
                    times.append(_stamp_s(tf.header, stamp_ns))
                    xyz.append((tr.x, tr.y, tr.z))
                    quat.append((q.x, q.y, q.z, q.w))
            continue
        pose = msg.pose if msg_kind == "PoseStamped" else msg.pose.pose
        times.append(_stamp_s(msg.header, stamp_ns))
        xyz.append((pose.position.x, pose.position.y, pose.position.z))
        o = pose.orientation
        quat.append((o.x, o.y, o.z, o.w))
    if msg_kind == "TFMessage":
        listed = ", ".join(f"{c} (in {'/'.join(sorted(parents))})" for c, parents in sorted(children.items()))
        if frame is None:
            raise SynthgenError(f"{path}: {pose_conn.topic} is tf: give --frame, one of its child frames: {listed}")
        if frame not in children:
            raise SynthgenError(f"{path}: {pose_conn.topic} has no frame {frame!r}; its child frames: {listed}")
        if len(children[frame]) > 1:
            raise SynthgenError(
                f"{path}: {frame!r} has several parents on {pose_conn.topic} ({', '.join(sorted(children[frame]))})"
            )
    what = pose_conn.topic + (f" ({frame})" if msg_kind == "TFMessage" else "")
    if len(times) < 2:
        raise SynthgenError(f"{path}: {what} holds {len(times)} pose(s); a flight needs at least 2")
    t = check_times(path, what, np.array(times))
    q = np.array(quat, dtype=np.float64)
    norms = np.linalg.norm(q, axis=1)
    if not (np.isfinite(q).all() and (norms > 0.5).all()):
        raise SynthgenError(f"{path}: {what} holds an orientation that is not a rotation (quaternion norm 0)")
    imu = _read_imu(reader, conns, path, imu_topic)
    return LoggedFlight(
        kind,
        str(path),
        "ENU",
        "FLU",
        t,
        np.array(xyz, dtype=np.float64),
        Rotation.from_quat(q / norms[:, None]),
        imu=imu,
        topics={"pose": what, **({"imu": imu.source} if imu else {})},
    )


def _read_imu(reader: Any, conns: list[Any], path: str, imu_topic: str | None) -> ImuLog | None:
    conn = _pick(conns, {IMU_TYPE}, imu_topic, "IMU", "--imu-topic", path)
    if conn is None:
        return None
    times, accel, gyro = [], [], []
    for c, stamp_ns, raw in reader.messages(connections=[conn]):
        msg = reader.deserialize(raw, c.msgtype)
        times.append(_stamp_s(msg.header, stamp_ns))
        a, w = msg.linear_acceleration, msg.angular_velocity
        accel.append((a.x, a.y, a.z))
        gyro.append((w.x, w.y, w.z))
    if len(times) < 2:
        return None
    t = check_times(path, conn.topic, np.array(times))
    return ImuLog(t, np.array(accel, np.float64), np.array(gyro, np.float64), conn.topic)
