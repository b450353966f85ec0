"""Flight logs written in the tests, independently of synthgen.poses.logs: a PX4 ULog writer written from PX4's
"ULog File Format" page, ROS bags and MCAP through rosbags' own writers, and a flight whose poses and IMU
are known in closed form (analytic derivatives, not synthgen's splines)."""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

GRAVITY = 9.80665

# --- ULog (https://docs.px4.io/main/en/dev_log/ulog_file_format) -------------------------------------
# Header: the 7-byte magic "ULog" 0x01 0x12 0x35, a version byte (1), a uint64 start time in microseconds.
# Then messages, each a header {uint16 msg_size (without these 3 bytes), uint8 msg_type} and its payload:
# 'B' flag bits (uint8 compat[8], uint8 incompat[8], uint64 appended_offsets[3]; first after the header),
# 'I' information (uint8 key_len, char key[key_len] = "type name", value), 'F' format ("name:type field;
# type field;..."), 'A' subscription (uint8 multi_id, uint16 msg_id, char message_name[]), which starts the
# data section, and 'D' data (uint16 msg_id, then the fields packed little-endian, no padding).
ULOG_MAGIC = b"ULog\x01\x12\x35"
PACK = {
    "uint64_t": "Q",
    "int64_t": "q",
    "uint32_t": "I",
    "int32_t": "i",
    "uint16_t": "H",
    "uint8_t": "B",
    "float": "f",
    "double": "d",
    "bool": "?",
    "char": "c",
}


def _message(kind: str, payload: bytes) -> bytes:
    return struct.pack("<HB", len(payload), ord(kind)) + payload


@dataclass
class UlogWriter:
    start_us: int = 0
    formats: list[tuple[str, list[tuple[str, str]]]] = field(default_factory=list)
    data: list[tuple[int, bytes]] = field(default_factory=list)

    def topic(self, name: str, fields: list[tuple[str, str]]) -> int:
        """A topic of ``fields`` [(type, name)], e.g. ("float[4]", "q"); returns its msg_id."""
        self.formats.append((name, fields))
        return len(self.formats) - 1

    def write(self, msg_id: int, values: dict[str, object]) -> None:
        out = b""
        for type_, name in self.formats[msg_id][1]:
            base, _, count = type_.partition("[")
            n = int(count[:-1]) if count else 1
            v = values[name]
            items = list(v) if n > 1 else [v]  # type: ignore[call-overload]
            out += struct.pack("<" + PACK[base] * n, *items)
        self.data.append((msg_id, out))

    def save(self, path: Path) -> Path:
        body = ULOG_MAGIC + bytes([1]) + struct.pack("<Q", self.start_us)
        body += _message("B", bytes(8) + bytes(8) + struct.pack("<3Q", 0, 0, 0))
        key, value = b"char[8] sys_name", b"PX4 test"
        body += _message("I", bytes([len(key)]) + key + value)
        for name, fields in self.formats:
            body += _message("F", (name + ":" + "".join(f"{t} {n};" for t, n in fields)).encode())
        for msg_id, (name, _) in enumerate(self.formats):
            body += _message("A", struct.pack("<BH", 0, msg_id) + name.encode())
        for msg_id, payload in self.data:
            body += _message("D", struct.pack("<H", msg_id) + payload)
        path.write_bytes(body)
        return path


# --- a flight known in closed form -------------------------------------------------------------------


def rot_zyx(yaw: np.ndarray, pitch: np.ndarray, roll: np.ndarray) -> np.ndarray:
    """(N, 3, 3) Rz(yaw) Ry(pitch) Rx(roll), written out."""
    cy, sy, cp, sp, cr, sr = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch), np.cos(roll), np.sin(roll)
    return np.stack(
        [
            np.stack([cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr], -1),
            np.stack([sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr], -1),
            np.stack([-sp, cp * sr, cp * cr], -1),
        ],
        axis=-2,
    )


@dataclass(frozen=True)
class AnalyticFlight:
    """Body poses R_world_from_body = Rz(yaw) Ry(pitch) Rx(roll) about the world's axes (NED/FRD for PX4's
    aviation angles, ENU/FLU for ROS's), positions and the IMU the body measures, all in closed form."""

    up: float  # -1: NED (z down), +1: ENU (z up)
    height_m: float = 30.0

    def angles(self, t: np.ndarray, nu: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        w = (0.6, 0.9, 1.3)
        if nu == 0:
            return 0.4 * t + 0.3 * np.sin(w[0] * t), 0.12 * np.sin(w[1] * t + 0.2), 0.1 * np.sin(w[2] * t)
        return 0.4 + 0.3 * w[0] * np.cos(w[0] * t), 0.12 * w[1] * np.cos(w[1] * t + 0.2), 0.1 * w[2] * np.cos(w[2] * t)

    def position(self, t: np.ndarray, nu: int = 0) -> np.ndarray:
        a, b, c = 0.25, 0.35, 0.5
        if nu == 0:
            z = self.height_m + 2 * np.sin(c * t)
            return np.stack([20 * np.sin(a * t), 12 * np.sin(b * t + 0.4), self.up * z], -1)
        if nu == 2:
            return np.stack(
                [-20 * a * a * np.sin(a * t), -12 * b * b * np.sin(b * t + 0.4), self.up * -2 * c * c * np.sin(c * t)],
                -1,
            )
        raise ValueError(nu)

    def R_world_from_body(self, t: np.ndarray) -> np.ndarray:
        return rot_zyx(*self.angles(t, 0))

    def gyro_body(self, t: np.ndarray) -> np.ndarray:
        """omega_body of Z-Y-X Euler angles: (roll' - yaw' sin p, pitch' cos r + yaw' sin r cos p,
        -pitch' sin r + yaw' cos r cos p)."""
        _, p, r = self.angles(t, 0)
        dy, dp, dr = self.angles(t, 1)
        return np.stack(
            [
                dr - dy * np.sin(p),
                dp * np.cos(r) + dy * np.sin(r) * np.cos(p),
                -dp * np.sin(r) + dy * np.cos(r) * np.cos(p),
            ],
            -1,
        )

    def accel_body(self, t: np.ndarray) -> np.ndarray:
        """Specific force R^T (a - g_world): g_world = (0, 0, -up g)."""
        g = np.array([0.0, 0.0, -self.up * GRAVITY])
        return np.einsum("nji,nj->ni", self.R_world_from_body(t), self.position(t, 2) - g)


def quat_wxyz(R: np.ndarray) -> np.ndarray:
    """(N, 3, 3) -> (N, 4) Hamilton w x y z, w >= 0 (Shepperd's method via the largest diagonal term)."""
    from scipy.spatial.transform import Rotation

    q = Rotation.from_matrix(R).as_quat()  # x y z w: only a container here; the angles are the test's
    q = q[:, [3, 0, 1, 2]]
    return q * np.sign(q[:, :1] + 1e-300)


# --- PX4 and ROS logs of it ---------------------------------------------------------------------------

LOCAL_POSITION = [
    ("uint64_t", "timestamp"),
    ("float", "x"),
    ("float", "y"),
    ("float", "z"),
    ("double", "ref_lat"),
    ("double", "ref_lon"),
    ("float", "ref_alt"),
    ("bool", "xy_global"),
]
ATTITUDE = [("uint64_t", "timestamp"), ("float[4]", "q")]
CAPTURE = [("uint64_t", "timestamp"), ("uint32_t", "seq")]
SENSOR_COMBINED = [
    ("uint64_t", "timestamp"),
    ("float[3]", "gyro_rad"),
    ("uint32_t", "gyro_integral_dt"),
    ("int32_t", "accelerometer_timestamp_relative"),
    ("float[3]", "accelerometer_m_s2"),
]
# PX4's GimbalDeviceAttitudeStatus.msg (a subset of its fields; ULog readers take the format as written)
GIMBAL_STATUS = [
    ("uint64_t", "timestamp"),
    ("uint8_t", "target_system"),
    ("uint8_t", "target_component"),
    ("uint16_t", "device_flags"),
    ("float[4]", "q"),
    ("float", "delta_yaw"),
    ("uint8_t", "gimbal_device_id"),
]
# PX4's VehicleLandDetected.msg (a subset of its fields)
LAND_DETECTED = [
    ("uint64_t", "timestamp"),
    ("bool", "freefall"),
    ("bool", "ground_contact"),
    ("bool", "maybe_landed"),
    ("bool", "landed"),
]
REF = (47.3977, 8.5456, 488.0)


@dataclass(frozen=True)
class TakeOffFlight(AnalyticFlight):
    """A flight as a real log holds it: standing on the ground (height 0, level) until ``climb_s[0]``, then a
    climb to ``height_m`` (a quintic smoothstep over ``climb_s``) drifting north at ``drift_mps``, heading
    ``yaw`` throughout; and a brief attitude swing: the roll rising to ``swing_deg`` and back as a raised cosine
    over ``swing_s`` (start, end). Positions and attitudes in closed form (NED/FRD; no IMU)."""

    up: float = -1.0
    height_m: float = 30.0
    climb_s: tuple[float, float] = (1.0, 3.0)
    drift_mps: float = 2.0
    yaw: float = 0.3
    swing_deg: float = 98.0
    swing_s: tuple[float, float] = (3.8, 4.2)

    def position(self, t: np.ndarray, nu: int = 0) -> np.ndarray:
        if nu != 0:
            raise ValueError(nu)
        t = np.asarray(t, dtype=np.float64)
        a, b = self.climb_s
        s = np.clip((t - a) / (b - a), 0.0, 1.0)
        h = self.height_m * (10 * s**3 - 15 * s**4 + 6 * s**5)
        north = self.drift_mps * np.maximum(t - a, 0.0)
        return np.stack([north, np.zeros_like(t), self.up * h], -1)

    def roll(self, t: np.ndarray) -> np.ndarray:
        a, b = self.swing_s
        inside = (t >= a) & (t <= b)
        return np.where(inside, np.radians(self.swing_deg) * (1 - np.cos(2 * np.pi * (t - a) / (b - a))) / 2, 0.0)

    def R_world_from_body(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=np.float64)
        return rot_zyx(np.full_like(t, self.yaw), np.zeros_like(t), self.roll(t))


def us(t: np.ndarray) -> np.ndarray:
    return np.round(np.asarray(t) * 1e6).astype(np.int64)


def write_px4_log(
    path: Path,
    pose_times_s: np.ndarray,
    flight: AnalyticFlight | None = None,
    attitude_times_s: np.ndarray | None = None,
    imu_times_s: np.ndarray | None = None,
    capture_times_s: np.ndarray | None = None,
    position: bool = True,
    attitude: bool = True,
    imu_frame_flu: bool = False,
    in_time_order: bool = True,
    gimbal: tuple[np.ndarray, np.ndarray, int] | None = None,
    land_detected: tuple[np.ndarray, np.ndarray] | None = None,
) -> Path:
    """A ULog of ``flight`` (NED/FRD): vehicle_local_position and vehicle_attitude, camera_capture and
    sensor_combined where asked. ``imu_frame_flu`` writes the IMU in the wrong body frame (a frame mistake).
    ``gimbal``: (times s, (N, 4) q w x y z, device_flags) as gimbal_device_attitude_status.
    ``land_detected``: (times s, landed bools) as vehicle_land_detected messages."""
    flight = flight or AnalyticFlight(up=-1.0)
    w = UlogWriter(start_us=int(us(pose_times_s[0])))
    events: list[tuple[int, int, dict[str, object]]] = []
    if position:
        lp = w.topic("vehicle_local_position", LOCAL_POSITION)
        for ti, p in zip(us(pose_times_s), flight.position(us(pose_times_s) / 1e6)):
            events.append(
                (
                    int(ti),
                    lp,
                    dict(
                        timestamp=int(ti),
                        x=p[0],
                        y=p[1],
                        z=p[2],
                        ref_lat=REF[0],
                        ref_lon=REF[1],
                        ref_alt=REF[2],
                        xy_global=True,
                    ),
                )
            )
    if attitude:
        at = w.topic("vehicle_attitude", ATTITUDE)
        ta = us(pose_times_s if attitude_times_s is None else attitude_times_s)
        for ti, q in zip(ta, quat_wxyz(flight.R_world_from_body(ta / 1e6))):
            events.append((int(ti), at, dict(timestamp=int(ti), q=q)))
    if capture_times_s is not None:
        cc = w.topic("camera_capture", CAPTURE)
        for k, ti in enumerate(us(capture_times_s)):
            events.append((int(ti), cc, dict(timestamp=int(ti), seq=k)))
    if gimbal is not None:
        gs = w.topic("gimbal_device_attitude_status", GIMBAL_STATUS)
        for ti, q in zip(us(gimbal[0]), gimbal[1]):
            values = dict(timestamp=int(ti), target_system=1, target_component=154, device_flags=gimbal[2], q=q)
            events.append((int(ti), gs, {**values, "delta_yaw": float("nan"), "gimbal_device_id": 1}))
    if land_detected is not None:
        ld = w.topic("vehicle_land_detected", LAND_DETECTED)
        for ti, landed in zip(us(land_detected[0]), land_detected[1]):
            values = dict(timestamp=int(ti), freefall=False, ground_contact=bool(landed), maybe_landed=bool(landed))
            events.append((int(ti), ld, {**values, "landed": bool(landed)}))
    if imu_times_s is not None:
        sc = w.topic("sensor_combined", SENSOR_COMBINED)
        ti = us(imu_times_s)
        gyro, acc = flight.gyro_body(ti / 1e6), flight.accel_body(ti / 1e6)
        if imu_frame_flu:
            gyro, acc = gyro * [1, -1, -1], acc * [1, -1, -1]
        for t1, g, a in zip(ti, gyro, acc):
            events.append(
                (
                    int(t1),
                    sc,
                    dict(
                        timestamp=int(t1),
                        gyro_rad=g,
                        gyro_integral_dt=5000,
                        accelerometer_timestamp_relative=0,
                        accelerometer_m_s2=a,
                    ),
                )
            )
    for _, msg_id, values in sorted(events, key=lambda e: (e[0], e[1])) if in_time_order else events:
        w.write(msg_id, values)
    return w.save(path)


def write_ros_bag(
    path: Path,
    kind: str,
    pose_times_s: np.ndarray,
    flight: AnalyticFlight | None = None,
    msg: str = "PoseStamped",
    topic: str = "/pose",
    imu_times_s: np.ndarray | None = None,
    extra_topics: tuple[str, ...] = (),
    imu_frame_frd: bool = False,
) -> Path:
    """A ROS 1 bag (kind "rosbag1"), a ROS 2 bag folder (sqlite3) or one with MCAP storage ("mcap") of
    ``flight`` (ENU/FLU) through rosbags' writers and serialisers. ``msg``: PoseStamped, Odometry or
    TFMessage (map -> base_link, with a second child frame beside it)."""
    from rosbags.typesys import Stores, get_typestore

    flight = flight or AnalyticFlight(up=1.0)
    ros1 = kind == "rosbag1"
    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    if "tf2_msgs/msg/TFMessage" not in ts.types:  # Noetic's store leaves tf2_msgs out: its one-line definition
        from rosbags.typesys import get_types_from_msg

        ts.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms", "tf2_msgs/msg/TFMessage"))
    T = ts.types
    Time, Header = T["builtin_interfaces/msg/Time"], T["std_msgs/msg/Header"]
    Point, Quat, Vec3 = T["geometry_msgs/msg/Point"], T["geometry_msgs/msg/Quaternion"], T["geometry_msgs/msg/Vector3"]
    Pose = T["geometry_msgs/msg/Pose"]

    def header(t_ns: int, frame: str) -> object:
        stamp = Time(sec=t_ns // 10**9, nanosec=t_ns % 10**9)
        return Header(seq=0, stamp=stamp, frame_id=frame) if ros1 else Header(stamp=stamp, frame_id=frame)

    def serialize(m: object, msgtype: str) -> bytes:
        return ts.serialize_ros1(m, msgtype) if ros1 else ts.serialize_cdr(m, msgtype)

    messages: list[tuple[int, str, object, str]] = []
    t_ns = np.round(np.asarray(pose_times_s) * 1e9).astype(np.int64)
    P = flight.position(t_ns / 1e9)
    Q = quat_wxyz(flight.R_world_from_body(t_ns / 1e9))
    for ti, p, q in zip(t_ns, P, Q):
        ti = int(ti)
        pose = Pose(position=Point(x=p[0], y=p[1], z=p[2]), orientation=Quat(x=q[1], y=q[2], z=q[3], w=q[0]))
        if msg == "PoseStamped":
            m = T["geometry_msgs/msg/PoseStamped"](header=header(ti, "map"), pose=pose)
        elif msg == "Odometry":
            cov = np.zeros(36)
            m = T["nav_msgs/msg/Odometry"](
                header=header(ti, "odom"),
                child_frame_id="base_link",
                pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=cov),
                twist=T["geometry_msgs/msg/TwistWithCovariance"](
                    twist=T["geometry_msgs/msg/Twist"](
                        linear=Vec3(x=0.0, y=0.0, z=0.0), angular=Vec3(x=0.0, y=0.0, z=0.0)
                    ),
                    covariance=cov,
                ),
            )
        else:
            tf = T["geometry_msgs/msg/TransformStamped"]
            Transform = T["geometry_msgs/msg/Transform"]
            body = tf(
                header=header(ti, "map"),
                child_frame_id="base_link",
                transform=Transform(translation=Vec3(x=p[0], y=p[1], z=p[2]), rotation=pose.orientation),
            )
            cam = tf(
                header=header(ti, "base_link"),
                child_frame_id="camera",
                transform=Transform(translation=Vec3(x=0.1, y=0.0, z=0.0), rotation=Quat(x=0.0, y=0.0, z=0.0, w=1.0)),
            )
            m = T["tf2_msgs/msg/TFMessage"](transforms=[body, cam])
        messages.append(
            (
                ti,
                topic,
                m,
                {
                    "PoseStamped": "geometry_msgs/msg/PoseStamped",
                    "Odometry": "nav_msgs/msg/Odometry",
                    "TFMessage": "tf2_msgs/msg/TFMessage",
                }[msg],
            )
        )
    for extra in extra_topics:
        for ti, p in zip(t_ns[:3], P[:3]):
            pose = Pose(position=Point(x=p[0], y=p[1], z=p[2]), orientation=Quat(x=0.0, y=0.0, z=0.0, w=1.0))
            m = T["geometry_msgs/msg/PoseStamped"](header=header(int(ti), "map"), pose=pose)
            messages.append((int(ti), extra, m, "geometry_msgs/msg/PoseStamped"))
    if imu_times_s is not None:
        ti_ns = np.round(np.asarray(imu_times_s) * 1e9).astype(np.int64)
        gyro, acc = flight.gyro_body(ti_ns / 1e9), flight.accel_body(ti_ns / 1e9)
        if imu_frame_frd:
            gyro, acc = gyro * [1, -1, -1], acc * [1, -1, -1]
        Imu = T["sensor_msgs/msg/Imu"]
        for ti, g, a in zip(ti_ns, gyro, acc):
            m = Imu(
                header=header(int(ti), "imu_link"),
                orientation=Quat(x=0.0, y=0.0, z=0.0, w=1.0),
                orientation_covariance=np.zeros(9),
                angular_velocity=Vec3(x=g[0], y=g[1], z=g[2]),
                angular_velocity_covariance=np.zeros(9),
                linear_acceleration=Vec3(x=a[0], y=a[1], z=a[2]),
                linear_acceleration_covariance=np.zeros(9),
            )
            messages.append((int(ti), "/imu", m, "sensor_msgs/msg/Imu"))
    messages.sort(key=lambda e: e[0])
    if ros1:
        from rosbags.rosbag1 import Writer as Writer1

        with Writer1(path) as writer:
            conns: dict[str, object] = {}
            for ti, top, m, msgtype in messages:
                if top not in conns:
                    conns[top] = writer.add_connection(top, msgtype, typestore=ts)
                writer.write(conns[top], ti, serialize(m, msgtype))  # type: ignore[arg-type]
        return path
    from rosbags.rosbag2 import StoragePlugin
    from rosbags.rosbag2 import Writer as Writer2

    storage = StoragePlugin.MCAP if kind == "mcap" else StoragePlugin.SQLITE3
    with Writer2(path, version=9, storage_plugin=storage) as writer:
        conns = {}
        for ti, top, m, msgtype in messages:
            if top not in conns:
                conns[top] = writer.add_connection(top, msgtype, typestore=ts)
            writer.write(conns[top], ti, serialize(m, msgtype))  # type: ignore[arg-type]
    return path


# The take-off log's land detector: on the ground until 1.5 s, airborne until 5.2 s (messages on each change
# and repeated now and then, as PX4 publishes them); its poses at 50 Hz over 0..6 s.
TAKEOFF_LANDED_S = np.array([0.0, 0.5, 1.0, 1.5, 2.5, 3.5, 4.5, 5.2, 5.7])
TAKEOFF_LANDED = np.array([True, True, True, False, False, False, False, True, True])
TAKEOFF_POSES_S = np.round(np.arange(0.0, 6.0 + 1e-9, 0.02), 6)


def write_takeoff_log(path: Path, flight: TakeOffFlight | None = None, **kwargs: object) -> Path:
    """A ULog as a real flight's begins: on the ground, the take-off, the climb, a brief attitude swing (98 deg
    of roll over 3.8..4.2 s), with vehicle_land_detected saying airborne over 1.5..5.2 s."""
    return write_px4_log(
        path,
        TAKEOFF_POSES_S,
        flight or TakeOffFlight(),
        land_detected=(TAKEOFF_LANDED_S, TAKEOFF_LANDED),
        **kwargs,  # type: ignore[arg-type]
    )
