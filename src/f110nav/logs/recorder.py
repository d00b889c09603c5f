"""Record a drive as a ROS 2 MCAP file: /odom, the drive command, the true pose and the status.

One self-contained `.mcap` file with `ros2msg` schemas embedded, so Foxglove, `ros2 bag`,
rosbags and `mcap` + `mcap-ros2-support` read it without any ROS install. Messages are written
unchunked and the file is flushed as the drive goes, so a run killed midway still leaves every
message up to its last flush readable; closing (also on Ctrl-C) writes the summary.
"""

from __future__ import annotations

import math
from pathlib import Path
from types import TracebackType
from typing import IO, Any

from f110nav.core.navigation import DriveCommand, NavStatus, learned_fields
from f110nav.logs.definitions import custom_msg_definitions
from f110nav.sim.car import OdometryMsg

#: Simulator time 0 is written as this time [s], so the warm-up before the goal stays positive.
LOG_EPOCH_S = 100.0

TOPICS = {
    "/odom": "nav_msgs/msg/Odometry",
    "/ackermann_curvature_drive": "amrl_msgs/msg/AckermannCurvatureDriveMsg",
    "/sim/true_pose": "geometry_msgs/msg/PoseStamped",
    "/nav/status": "f110nav_msgs/msg/NavStatus",
}


def typestore() -> Any:
    """rosbags' ROS 2 type store with the f110nav interfaces registered."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    types: dict[str, Any] = {}
    for name, text in custom_msg_definitions().items():
        types.update(get_types_from_msg(text, name))
    store.register(types)
    return store


class DriveRecorder:
    """Context manager writing one drive; methods take simulator times [s]."""

    def __init__(self, path: Path | str, *, epoch: float = LOG_EPOCH_S) -> None:
        """`epoch` [s] is added to every time (0 for ROS times, which are already absolute)."""
        from mcap.writer import CompressionType, Writer

        self.path = Path(path)
        self._epoch = epoch
        self._file: IO[bytes] = self.path.open("wb")
        self._store = typestore()
        self._writer = Writer(self._file, use_chunking=False, compression=CompressionType.NONE)
        self._writer.start(profile="ros2", library="f110nav")
        self._channels: dict[str, int] = {}
        for topic, typename in TOPICS.items():
            text, _ = self._store.generate_msgdef(typename, ros_version=2)
            schema = self._writer.register_schema(name=typename, encoding="ros2msg", data=text.encode())
            self._channels[topic] = self._writer.register_channel(topic=topic, message_encoding="cdr", schema_id=schema)
        self._sequence = 0
        self._last_log = 0
        self._last_flush = -math.inf
        self.closed = False

    def __enter__(self) -> DriveRecorder:
        return self

    def __exit__(
        self, kind: type[BaseException] | None, error: BaseException | None, trace: TracebackType | None
    ) -> None:
        self.close()

    # -- what a drive produces ---------------------------------------------------------------
    def odometry(self, msg: OdometryMsg) -> None:
        t = self._types
        x, y = msg.loc
        header = t.std_msgs__msg__Header(stamp=self._time(msg.stamp), frame_id="odom")
        pose = t.geometry_msgs__msg__Pose(
            position=t.geometry_msgs__msg__Point(x=x, y=y, z=0.0), orientation=_quaternion(t, msg.angle)
        )
        twist = t.geometry_msgs__msg__Twist(
            linear=t.geometry_msgs__msg__Vector3(x=msg.vel[0], y=msg.vel[1], z=0.0),
            angular=t.geometry_msgs__msg__Vector3(x=0.0, y=0.0, z=msg.ang_vel),
        )
        zeros = _zeros(36)
        odom = t.nav_msgs__msg__Odometry(
            header=header,
            child_frame_id="base_footprint",
            pose=t.geometry_msgs__msg__PoseWithCovariance(pose=pose, covariance=zeros),
            twist=t.geometry_msgs__msg__TwistWithCovariance(twist=twist, covariance=zeros),
        )
        self._write("/odom", odom, msg.stamp)

    def command(self, now: float, command: DriveCommand) -> None:
        t = self._types
        header = t.std_msgs__msg__Header(stamp=self._time(now), frame_id="base_link")
        msg = t.amrl_msgs__msg__AckermannCurvatureDriveMsg(
            header=header, velocity=float(command.velocity), curvature=float(command.curvature)
        )
        self._write("/ackermann_curvature_drive", msg, now)

    def true_pose(self, now: float, x: float, y: float, theta: float) -> None:
        t = self._types
        header = t.std_msgs__msg__Header(stamp=self._time(now), frame_id="world")
        pose = t.geometry_msgs__msg__Pose(
            position=t.geometry_msgs__msg__Point(x=x, y=y, z=0.0), orientation=_quaternion(t, theta)
        )
        self._write("/sim/true_pose", t.geometry_msgs__msg__PoseStamped(header=header, pose=pose), now)

    def status(self, now: float, status: NavStatus, command: DriveCommand) -> None:
        t = self._types
        msg = t.f110nav_msgs__msg__NavStatus(
            header=t.std_msgs__msg__Header(stamp=self._time(now), frame_id=""),
            phase=status.phase.value,
            reason=status.reason,
            goal=status.goal,
            curvature=status.curvature,
            measured_position=status.measured_position,
            predicted_position=status.predicted_position,
            predicted_speed=status.predicted_speed,
            distance_to_go=status.distance_to_go,
            command_velocity=float(command.velocity),
            done=status.done,
            rejected_odometry=status.rejected_odometry,
            **learned_fields(status),
        )
        self._write("/nav/status", msg, now)
        if now - self._last_flush >= 0.25:  # a killed run keeps what was flushed
            self._file.flush()
            self._last_flush = now

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self._writer.finish()  # type: ignore[no-untyped-call]
            self._file.close()

    # -- internals ----------------------------------------------------------------------------
    @property
    def _types(self) -> Any:
        return _TypeNamespace(self._store)

    def _time(self, time_s: float) -> Any:
        sec, nanosec = divmod(self._nanoseconds(time_s), 1_000_000_000)
        return self._types.builtin_interfaces__msg__Time(sec=sec, nanosec=nanosec)

    def _nanoseconds(self, time_s: float) -> int:
        return max(0, round((time_s + self._epoch) * 1e9))

    def _write(self, topic: str, msg: object, time_s: float) -> None:
        data = self._store.serialize_cdr(msg, TOPICS[topic])
        stamp = self._nanoseconds(time_s)
        # Log time = when written (never decreasing, as unindexed readers need); the header keeps
        # the message's own stamp (odometry arrives stamped in the past).
        self._last_log = log_time = max(stamp, self._last_log)
        self._sequence += 1
        self._writer.add_message(
            channel_id=self._channels[topic],
            log_time=log_time,
            publish_time=stamp,
            data=bytes(data),
            sequence=self._sequence,
        )


class _TypeNamespace:
    """`types.nav_msgs__msg__Odometry(...)`: message classes of a rosbags type store by name."""

    def __init__(self, store: Any) -> None:
        self._store = store

    def __getattr__(self, name: str) -> Any:
        return self._store.types[name.replace("__", "/")]


def _quaternion(types: Any, yaw: float) -> Any:
    return types.geometry_msgs__msg__Quaternion(x=0.0, y=0.0, z=math.sin(0.5 * yaw), w=math.cos(0.5 * yaw))


def _zeros(n: int) -> Any:
    import numpy as np

    return np.zeros(n, dtype=np.float64)
