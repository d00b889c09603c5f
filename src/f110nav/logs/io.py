"""Read what identification and replay need from logs: MCAP / rosbag2 / ROS 1 bags and CSV.

No ROS install needed: rosbags reads every bag format (ROS 1 .bag, ROS 2 sqlite3 and MCAP
directories, single .mcap files). The CSV has the columns
`t, cmd_velocity, odom_x, odom_y, odom_theta, odom_speed` (seconds, m/s, m, m, rad, m/s).
Problems come back as one LogError naming the file and what is wrong.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from f110nav.logs.identify import SpeedLog
from f110nav.sim.car import OdometryMsg

CSV_COLUMNS = ("t", "cmd_velocity", "odom_x", "odom_y", "odom_theta", "odom_speed")
ODOM_TOPIC = "/odom"
COMMAND_TOPICS = ("/ackermann_curvature_drive", "/drive")


class LogError(ValueError):
    """A log that cannot be read as asked; the message names the file and the problem."""


@dataclass(frozen=True)
class DriveLog:
    """A recorded drive: the commands as sent and the odometry as received."""

    command_time: NDArray[np.float64]  # s
    command: NDArray[np.float64]  # m/s
    curvature: NDArray[np.float64]  # 1/m
    odometry: list[OdometryMsg]

    def speed_log(self) -> SpeedLog:
        return SpeedLog(
            self.command_time,
            self.command,
            np.array([m.stamp for m in self.odometry]),
            np.array([m.vel[0] for m in self.odometry]),
            np.array([m.loc for m in self.odometry]),
        )


def read_speed_log(path: Path | str) -> SpeedLog:
    """Commands and odometry speeds from a bag or a CSV file."""
    return read_drive_log(path).speed_log()


def read_drive_log(path: Path | str) -> DriveLog:
    """Commands and full odometry from a bag or a CSV file."""
    path = Path(path)
    if not path.exists():
        raise LogError(f"{path}: no such file")
    if path.suffix == ".csv":
        return _read_csv(path)
    return _read_bag(path)


def _read_csv(path: Path) -> DriveLog:
    try:
        with path.open(newline="", encoding="utf-8") as f:
            reader = csv.DictReader(f)
            missing = [c for c in CSV_COLUMNS if c not in (reader.fieldnames or [])]
            if missing:
                raise LogError(f"{path}: missing CSV column(s) {', '.join(missing)} (need {', '.join(CSV_COLUMNS)})")
            rows = [tuple(float(r[c]) for c in CSV_COLUMNS) for r in reader]
    except (ValueError, KeyError) as error:
        if isinstance(error, LogError):
            raise
        raise LogError(f"{path}: not a number in the CSV ({error})") from None
    if not rows:
        raise LogError(f"{path}: the CSV has no rows")
    data = np.asarray(rows)
    odometry = [OdometryMsg((x, y), th, (v, 0.0), 0.0, t) for t, _, x, y, th, v in data.tolist()]
    return DriveLog(data[:, 0], data[:, 1], np.zeros(len(data)), odometry)


def _read_bag(path: Path) -> DriveLog:
    from rosbags.highlevel import AnyReader

    from f110nav.logs.recorder import typestore

    odom: list[OdometryMsg] = []
    commands: list[tuple[float, float, float]] = []
    try:
        with AnyReader([path], default_typestore=typestore()) as reader:
            topics = {c.topic for c in reader.connections}
            if ODOM_TOPIC not in topics:
                raise LogError(f"{path}: no {ODOM_TOPIC} topic (topics: {', '.join(sorted(topics)) or 'none'})")
            command_topic = next((t for t in COMMAND_TOPICS if t in topics), None)
            if command_topic is None:
                raise LogError(f"{path}: no drive command topic ({' or '.join(COMMAND_TOPICS)})")
            wanted = [c for c in reader.connections if c.topic in (ODOM_TOPIC, command_topic)]
            for connection, timestamp, raw in reader.messages(connections=wanted):
                msg: Any = reader.deserialize(raw, connection.msgtype)
                stamp = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
                if connection.topic == ODOM_TOPIC:
                    p, q, tw = msg.pose.pose.position, msg.pose.pose.orientation, msg.twist.twist
                    yaw = math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))
                    odom.append(OdometryMsg((p.x, p.y), yaw, (tw.linear.x, tw.linear.y), tw.angular.z, stamp))
                elif hasattr(msg, "velocity"):
                    commands.append((stamp or timestamp * 1e-9, msg.velocity, msg.curvature))
                else:  # ackermann_msgs: keep the steering angle's sign convention out of it
                    commands.append((stamp or timestamp * 1e-9, msg.drive.speed, 0.0))
    except LogError:
        raise
    except Exception as error:  # rosbags raises its own types for truncated or foreign files
        raise LogError(f"{path}: cannot be read as a bag ({type(error).__name__}: {error})") from None
    if not odom or not commands:
        raise LogError(f"{path}: empty ({len(odom)} odometry, {len(commands)} command messages)")
    c = np.asarray(commands)
    return DriveLog(c[:, 0], c[:, 1], c[:, 2], odom)
