"""What the log tests share: bags written by rosbags' own writers, CSV logs written as a user's
logger would, reading a recording back with every reader, and running the real CLI."""

from __future__ import annotations

import subprocess
import sys
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.rosbag1 import Writer as Ros1Writer
from rosbags.rosbag2 import Reader as Ros2Reader
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Ros2Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from f110nav import DriveCommand, NavStatus
from f110nav.core.navigation import learned_fields
from f110nav.logs.definitions import custom_msg_definitions
from f110nav.logs.identify import SpeedLog
from f110nav.logs.recorder import LOG_EPOCH_S, typestore

#: Times written to bags: ROS times, so the simulator's warm-up (t < 0) stays positive.
OFFSET_S = LOG_EPOCH_S


def cli(*args: str, cwd: Path | None = None, timeout: float = 180) -> subprocess.CompletedProcess[str]:
    """Run `f110nav ARGS` as a user would (this environment's package), never raising."""
    return subprocess.run(
        [sys.executable, "-m", "f110nav.cli", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=timeout,
        check=False,
    )


def one_error_line(done: subprocess.CompletedProcess[str]) -> str:
    """The refusal of a command: exit code 2, one line on stderr starting with error:, no traceback."""
    lines = [line for line in done.stderr.strip().splitlines() if not line.startswith("warning:")]
    assert done.returncode == 2, (done.returncode, done.stderr)
    assert len(lines) == 1 and lines[0].startswith("error:") and "Traceback" not in done.stderr, done.stderr
    return lines[0]


# -- reading a recording back with every reader -------------------------------------------
def read_back(path: Path) -> Counter[str]:
    """Messages per topic, read (and every one decoded) by mcap + mcap-ros2-support with the
    file's summary, and by rosbags; both must agree with the summary's statistics."""
    counts: Counter[str] = Counter()
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None, f"{path}: no summary"
        for _, channel, _, decoded in reader.iter_decoded_messages():
            assert decoded is not None
            counts[channel.topic] += 1
    assert sum(counts.values()) == summary.statistics.message_count, (counts, summary.statistics)
    store = typestore()
    again: Counter[str] = Counter()
    with Ros2Reader(path) as bag:
        for connection, _, raw in bag.messages():
            store.deserialize_cdr(raw, connection.msgtype)
            again[connection.topic] += 1
        assert {c.topic: c.msgcount for c in bag.connections if c.msgcount} == dict(again)
    assert again == counts
    return counts


def sequences(path: Path) -> list[int]:
    """The MCAP sequence numbers of a closed file's messages, in file order."""
    with path.open("rb") as f:
        return [message.sequence for _, _, message in make_reader(f).iter_messages(log_time_order=False)]


# -- bags written by rosbags ----------------------------------------------------------------
def write_ros2(
    path: Path, plugin: StoragePlugin, log: SpeedLog, *, status: list[tuple[float, Any]] | None = None
) -> None:
    """A ROS 2 bag (sqlite3 or MCAP folder) of `log`'s /odom and commands (and /nav/status)."""
    store = typestore()
    with Ros2Writer(path, version=8, storage_plugin=plugin) as writer:
        odom = writer.add_connection("/odom", "nav_msgs/msg/Odometry", typestore=store)
        drive = writer.add_connection(
            "/ackermann_curvature_drive", "amrl_msgs/msg/AckermannCurvatureDriveMsg", typestore=store
        )
        messages = _messages(store, log, odom, drive)
        if status:
            conn = writer.add_connection("/nav/status", "f110nav_msgs/msg/NavStatus", typestore=store)
            messages += [(round((t + OFFSET_S) * 1e9) + 1, conn, msg) for t, msg in status]  # just after its command
            messages.sort(key=lambda m: m[0])
        for when, conn, msg in messages:
            writer.write(conn, when, store.serialize_cdr(msg, conn.msgtype))


def write_ros1(path: Path, log: SpeedLog) -> None:
    """A ROS 1 bag of `log`'s /odom and commands, as the course cars record them."""
    ros1 = get_typestore(Stores.ROS1_NOETIC)
    text = custom_msg_definitions()["amrl_msgs/msg/AckermannCurvatureDriveMsg"]
    ros1.register(get_types_from_msg(text, "amrl_msgs/msg/AckermannCurvatureDriveMsg"))
    with Ros1Writer(path) as writer:
        odom = writer.add_connection("/odom", "nav_msgs/msg/Odometry", typestore=ros1)
        drive = writer.add_connection(
            "/ackermann_curvature_drive", "amrl_msgs/msg/AckermannCurvatureDriveMsg", typestore=ros1
        )
        for when, conn, msg in _messages(ros1, log, odom, drive):
            writer.write(conn, when, ros1.serialize_ros1(msg, conn.msgtype))


def status_message(store: Any, t: float, status: NavStatus, command: DriveCommand) -> Any:
    types = store.types
    ns = round((t + OFFSET_S) * 1e9)
    return types["f110nav_msgs/msg/NavStatus"](
        header=types["std_msgs/msg/Header"](
            stamp=types["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9), frame_id=""
        ),
        phase=status.phase.value, reason=status.reason, goal=status.goal, curvature=status.curvature,
        measured_position=status.measured_position, predicted_position=status.predicted_position,
        predicted_speed=status.predicted_speed, distance_to_go=status.distance_to_go,
        command_velocity=command.velocity, done=status.done, rejected_odometry=status.rejected_odometry,
        **learned_fields(status),
    )  # fmt: skip


def _messages(store: Any, log: SpeedLog, odom: Any, drive: Any) -> list[tuple[int, Any, Any]]:
    t = store.types
    out: list[tuple[int, Any, Any]] = []

    def header(s: float) -> object:
        ns = round((s + OFFSET_S) * 1e9)
        stamp = t["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)
        extra = {"seq": 0} if "seq" in t["std_msgs/msg/Header"].__dataclass_fields__ else {}  # ROS 1 headers
        return t["std_msgs/msg/Header"](stamp=stamp, frame_id="", **extra)

    for s, v in zip(log.command_time, log.command, strict=True):
        msg = t["amrl_msgs/msg/AckermannCurvatureDriveMsg"](header=header(s), velocity=v, curvature=0.0)
        out.append((round((s + OFFSET_S) * 1e9), drive, msg))
    positions = log.odom_xy if log.odom_xy is not None else np.zeros((log.odom_time.size, 2))
    straight = float(np.arctan2(*(positions[-1] - positions[0])[::-1]))  # without headings: a straight drive
    headings = log.odom_theta if log.odom_theta is not None else np.full(log.odom_time.size, straight)
    for s, v, (px, py), heading in zip(log.odom_time, log.odom_speed, positions, headings, strict=True):
        vec = t["geometry_msgs/msg/Vector3"]
        twist = t["geometry_msgs/msg/Twist"](linear=vec(x=v, y=0.0, z=0.0), angular=vec(x=0.0, y=0.0, z=0.0))
        pose = t["geometry_msgs/msg/Pose"](
            position=t["geometry_msgs/msg/Point"](x=float(px), y=float(py), z=0.0),
            orientation=t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=np.sin(heading / 2), w=np.cos(heading / 2)),
        )
        msg = t["nav_msgs/msg/Odometry"](
            header=header(s), child_frame_id="base_footprint",
            pose=t["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
            twist=t["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=np.zeros(36)),
        )  # fmt: skip
        out.append((round((s + OFFSET_S) * 1e9), odom, msg))
    return sorted(out, key=lambda m: m[0])


# -- CSV logs --------------------------------------------------------------------------------
TWO_TIME_HEADER = "t_cmd,cmd_velocity,t_odom,odom_x,odom_y,odom_theta,odom_speed"


class Tee:
    """Several DriveObservers as one."""

    def __init__(self, *observers: Any) -> None:
        self._observers = observers

    def __getattr__(self, name: str) -> Callable[..., None]:
        def call(*args: Any) -> None:
            for observer in self._observers:
                getattr(observer, name)(*args)

        return call


def write_shared_time_csv(path: Path, log: SpeedLog, *, header: str | None = None) -> None:
    """The one-`t` form: one row per odometry message with the command in force when it arrived."""
    assert log.odom_xy is not None
    in_force = np.searchsorted(log.command_time, log.odom_time, side="right") - 1
    sent = log.command[np.maximum(in_force, 0)]
    theta = log.odom_theta if log.odom_theta is not None else np.zeros(log.odom_time.size)
    rows = [
        _csv(t, u, x, y, th, v)
        for t, u, (x, y), th, v in zip(log.odom_time, sent, log.odom_xy, theta, log.odom_speed, strict=True)
    ]
    path.write_text((header or "t,cmd_velocity,odom_x,odom_y,odom_theta,odom_speed") + "\n" + "\n".join(rows) + "\n")


def write_two_time_csv(path: Path, log: SpeedLog) -> None:
    """The two-time form from a SpeedLog: commands and odometry merged by time, one per row."""
    assert log.odom_xy is not None
    theta = log.odom_theta if log.odom_theta is not None else np.zeros(log.odom_time.size)
    rows = [(float(t), _csv(t, v, "", "", "", "", "")) for t, v in zip(log.command_time, log.command, strict=True)]
    rows += [
        (float(t), _csv("", "", t, x, y, th, v))
        for t, (x, y), th, v in zip(log.odom_time, log.odom_xy, theta, log.odom_speed, strict=True)
    ]
    rows.sort(key=lambda row: row[0])
    path.write_text(TWO_TIME_HEADER + "\n" + "\n".join(text for _, text in rows) + "\n")


def _csv(*cells: object) -> str:
    """One CSV row, numbers written exactly (repr of the float), empty cells as given."""
    return ",".join(cell if isinstance(cell, str) else repr(float(cell)) for cell in cells)  # type: ignore[arg-type]
