"""Record a drive as a ROS 2 MCAP file: /odom, the drive command, the true pose, the status and goals.

One self-contained `.mcap` file with `ros2msg` schemas embedded, so Foxglove, `ros2 bag`,
rosbags and `mcap` + `mcap-ros2-support` read it without any ROS install. Messages are written
unchunked and the file is flushed as the drive goes, so a run killed midway still leaves every
message up to its last flush readable (`f110nav logs recover`).

Signal-safe: while a recorder is open, SIGINT and SIGTERM only mark the recorder; the signal
takes effect (as `RecordingStopped`, a KeyboardInterrupt) once the message being written is
complete, so closing always seals whole records and writes the summary.

Log times are the write order (strictly increasing), so every reader returns the messages in
the order the controller saw them. ROS messages round (stamps to whole nanoseconds, amrl commands
to float32); the exact float64 values the controller got and sent follow on `/f110nav/exact`,
so `replay` can re-run a drive bit for bit.
"""

from __future__ import annotations

import math
import signal
import threading
from collections import Counter
from collections.abc import Mapping, Sequence
from pathlib import Path
from types import FrameType, TracebackType
from typing import IO, Any

from f110nav.core.navigation import Controller, DriveCommand, NavStatus, learned_fields
from f110nav.logs.definitions import custom_msg_definitions
from f110nav.sim.car import OdometryMsg

#: Simulator time 0 is written as this time [s], so the warm-up before the goal stays positive.
LOG_EPOCH_S = 100.0
#: The float64 values ROS messages carry only rounded (stamps to the nanosecond, the heading as
#: a quaternion, amrl commands as float32): after each /odom message [stamp s, yaw rad] as the
#: controller got it, after each command [time s, velocity m/s, curvature 1/m] as it sent it.
#: Times without the epoch.
EXACT_TOPIC = "/f110nav/exact"
#: Name of the MCAP metadata record with the drive's settings (see `logs.io.read_metadata`).
METADATA_NAME = "f110nav"

TOPICS = {
    "/odom": "nav_msgs/msg/Odometry",
    "/ackermann_curvature_drive": "amrl_msgs/msg/AckermannCurvatureDriveMsg",
    "/sim/true_pose": "geometry_msgs/msg/PoseStamped",
    "/nav/status": "f110nav_msgs/msg/NavStatus",
    "/nav/goal": "f110nav_msgs/msg/DriveGoal",
    EXACT_TOPIC: "std_msgs/msg/Float64MultiArray",
}
_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def typestore() -> Any:
    """rosbags' ROS 2 type store with the f110nav interfaces registered."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    types: dict[str, Any] = {}
    for name, text in custom_msg_definitions().items():
        types.update(get_types_from_msg(text, name))
    store.register(types)
    return store


class RecordingStopped(KeyboardInterrupt):
    """SIGINT or SIGTERM arrived while recording; raised once the record being written is whole."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


class _DeferredSignals:
    """SIGINT / SIGTERM handlers that only note the signal (main thread only; else a no-op)."""

    def __init__(self) -> None:
        self.pending: int | None = None
        self._previous: dict[int, Any] = {}
        if threading.current_thread() is threading.main_thread():
            for signum in _SIGNALS:
                self._previous[signum] = signal.signal(signum, self._note)

    def _note(self, signum: int, frame: FrameType | None) -> None:
        if self.pending is None:
            self.pending = signum

    def raise_pending(self) -> None:
        if self.pending is not None:
            signum, self.pending = self.pending, None
            raise RecordingStopped(signum)

    def restore(self) -> None:
        """Put the previous handlers back (unless someone replaced ours); deliver a signal that
        arrived while closing to them."""
        for signum, previous in self._previous.items():
            if signal.getsignal(signum) == self._note:
                signal.signal(signum, previous)
        self._previous.clear()
        if self.pending is not None:
            signum, self.pending = self.pending, None
            signal.raise_signal(signum)


class DriveRecorder:
    """Context manager writing one drive; methods take simulator times [s].

    `epoch` [s] is added to every ROS time (0 for ROS times, which are already absolute);
    `metadata` goes into one MCAP metadata record (`METADATA_NAME`) at the start;
    `defer_signals` (default) makes the recorder signal-safe as described in the module docstring.
    """

    def __init__(
        self,
        path: Path | str,
        *,
        epoch: float = LOG_EPOCH_S,
        metadata: Mapping[str, str] | None = None,
        defer_signals: bool = True,
    ) -> None:
        from mcap.writer import CompressionType, Writer

        self._store = typestore()  # before anything that must be undone: needs rosbags
        self.path = Path(path)
        self._epoch = epoch
        self._signals = _DeferredSignals() if defer_signals else None
        try:
            self._file: IO[bytes] = self.path.open("wb")
        except BaseException:
            if self._signals is not None:
                self._signals.restore()
            raise
        self._writer = Writer(self._file, use_chunking=False, compression=CompressionType.NONE)
        self._writer.start(profile="ros2", library="f110nav")
        self._channels: dict[str, int] = {}
        for topic, typename in TOPICS.items():
            text, _ = self._store.generate_msgdef(typename, ros_version=2)
            schema = self._writer.register_schema(name=typename, encoding="ros2msg", data=text.encode())
            self._channels[topic] = self._writer.register_channel(topic=topic, message_encoding="cdr", schema_id=schema)
        self._writer.add_metadata(METADATA_NAME, {"epoch_s": repr(epoch), **(metadata or {})})
        self._file.flush()
        self._sequence = 0
        self._last_log = 0
        self._last_flush = -math.inf
        self.counts: Counter[str] = Counter()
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
        zeros = _floats([0.0] * 36)
        odom = t.nav_msgs__msg__Odometry(
            header=header,
            child_frame_id="base_footprint",
            pose=t.geometry_msgs__msg__PoseWithCovariance(pose=pose, covariance=zeros),
            twist=t.geometry_msgs__msg__TwistWithCovariance(twist=twist, covariance=zeros),
        )
        self._write("/odom", odom, msg.stamp)
        self._exact(msg.stamp, float(msg.stamp), float(msg.angle))
        self._check_signals()

    def command(self, now: float, command: DriveCommand) -> None:
        t = self._types
        header = t.std_msgs__msg__Header(stamp=self._time(now), frame_id="base_link")
        msg = t.amrl_msgs__msg__AckermannCurvatureDriveMsg(
            header=header, velocity=float(command.velocity), curvature=float(command.curvature)
        )
        self._write("/ackermann_curvature_drive", msg, now)
        self._exact(now, float(now), float(command.velocity), float(command.curvature))
        self._check_signals()

    def goal(self, distance: float, curvature: float) -> None:
        """A goal given to the controller, in order with everything else (no time of its own)."""
        msg = self._types.f110nav_msgs__msg__DriveGoal(distance=float(distance), curvature=float(curvature))
        self._write("/nav/goal", msg, None)
        self._check_signals()

    def true_pose(self, now: float, x: float, y: float, theta: float) -> None:
        t = self._types
        header = t.std_msgs__msg__Header(stamp=self._time(now), frame_id="world")
        pose = t.geometry_msgs__msg__Pose(
            position=t.geometry_msgs__msg__Point(x=x, y=y, z=0.0), orientation=_quaternion(t, theta)
        )
        self._write("/sim/true_pose", t.geometry_msgs__msg__PoseStamped(header=header, pose=pose), now)
        self._check_signals()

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
        self._check_signals()

    def close(self) -> None:
        """Write the summary and close the file (signals still deferred until it is done)."""
        if not self.closed:
            self.closed = True
            try:
                self._writer.finish()  # type: ignore[no-untyped-call]
                self._file.close()
            finally:
                if self._signals is not None:
                    self._signals.restore()

    def summary(self) -> str:
        """One line: how many messages per topic went to the file."""
        topics = ", ".join(f"{topic} {n}" for topic, n in self.counts.items())
        return f"{sum(self.counts.values())} messages in {self.path} ({topics})"

    # -- internals ----------------------------------------------------------------------------
    @property
    def _types(self) -> Any:
        return _TypeNamespace(self._store)

    def _time(self, time_s: float) -> Any:
        sec, nanosec = divmod(self._nanoseconds(time_s), 1_000_000_000)
        return self._types.builtin_interfaces__msg__Time(sec=sec, nanosec=nanosec)

    def _nanoseconds(self, time_s: float) -> int:
        value = (time_s + self._epoch) * 1e9
        return max(0, round(value)) if math.isfinite(value) else 0

    def _exact(self, time_s: float, *values: float) -> None:
        msg = self._types.std_msgs__msg__Float64MultiArray(
            layout=self._types.std_msgs__msg__MultiArrayLayout(dim=[], data_offset=0), data=_floats(values)
        )
        self._write(EXACT_TOPIC, msg, time_s)

    def _write(self, topic: str, msg: object, time_s: float | None) -> None:
        data = self._store.serialize_cdr(msg, TOPICS[topic])
        # Log time = write order (strictly increasing, so readers keep it); the header keeps the
        # message's own stamp (odometry arrives stamped in the past).
        stamp = self._last_log + 1 if time_s is None else self._nanoseconds(time_s)
        self._last_log = log_time = max(stamp, self._last_log + 1)
        self._sequence += 1
        self._writer.add_message(
            channel_id=self._channels[topic],
            log_time=log_time,
            publish_time=stamp,
            data=bytes(data),
            sequence=self._sequence,
        )
        self.counts[topic] += 1

    def _check_signals(self) -> None:
        if self._signals is not None:
            self._signals.raise_pending()


class GoalRecorder:
    """`controller` with every accepted `set_goal` written to `recorder` (/nav/goal) where it
    happened among the odometry and commands, so `replay` sets goals exactly where the drive did."""

    def __init__(self, controller: Controller, recorder: DriveRecorder) -> None:
        self._inner = controller
        self._recorder = recorder

    def set_goal(self, distance: float, curvature: float = 0.0) -> None:
        self._inner.set_goal(distance, curvature)
        self._recorder.goal(distance, curvature)

    def update_odometry(
        self, loc: Sequence[float], angle: float, vel: Sequence[float], ang_vel: float, stamp: float
    ) -> bool:
        return self._inner.update_odometry(loc, angle, vel, ang_vel, stamp)

    def run(self, now: float) -> DriveCommand:
        return self._inner.run(now)

    @property
    def done(self) -> bool:
        return self._inner.done

    @property
    def status(self) -> NavStatus:
        return self._inner.status


class _TypeNamespace:
    """`types.nav_msgs__msg__Odometry(...)`: message classes of a rosbags type store by name."""

    def __init__(self, store: Any) -> None:
        self._store = store

    def __getattr__(self, name: str) -> Any:
        return self._store.types[name.replace("__", "/")]


def _quaternion(types: Any, yaw: float) -> Any:
    return types.geometry_msgs__msg__Quaternion(x=0.0, y=0.0, z=math.sin(0.5 * yaw), w=math.cos(0.5 * yaw))


def _floats(values: Sequence[float]) -> Any:
    import numpy as np

    return np.asarray(values, dtype=np.float64)
