"""Flight logs as trajectories: PX4 ULog (``pyulog``), ROS 1 / ROS 2 bags and MCAP (``rosbags``).

``read_flight(path)`` gives a ``LoggedFlight`` in the log's own frames; ``synthgen.poses.logs.place`` puts it
on the mesh with the camera's mount; ``synthgen.poses.logs.imu_check`` compares its logged IMU with the
replay's. Frames and their conversions: ``synthgen.poses.logs.frames``. Both readers are optional (the
``logs`` extra) and imported only when a log is read.
"""

from synthgen.poses.logs.flight import ImuLog, LoggedFlight, Wgs84Reference
from synthgen.poses.logs.read import LOG_KINDS, log_kind, read_flight

__all__ = ["LOG_KINDS", "ImuLog", "LoggedFlight", "Wgs84Reference", "log_kind", "read_flight"]
