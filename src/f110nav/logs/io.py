"""Read what identification and replay need from logs: MCAP / rosbag2 / ROS 1 bags and CSV.

No ROS install needed: rosbags reads every bag format (ROS 1 .bag, ROS 2 sqlite3 and MCAP
directories, single .mcap files). The CSV has the columns
`t, cmd_velocity, odom_x, odom_y, odom_theta, odom_speed` (seconds, m/s, m, m, rad, m/s).
Problems come back as one LogError naming the file and what is wrong.
"""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

import numpy as np

from f110nav.logs.identify import SpeedLog

CSV_COLUMNS = ("t", "cmd_velocity", "odom_x", "odom_y", "odom_theta", "odom_speed")
ODOM_TOPIC = "/odom"
COMMAND_TOPICS = ("/ackermann_curvature_drive", "/drive")


class LogError(ValueError):
    """A log that cannot be read as asked; the message names the file and the problem."""


def read_speed_log(path: Path | str) -> SpeedLog:
    """Commands and odometry speeds from a bag or a CSV file."""
    path = Path(path)
    if not path.exists():
        raise LogError(f"{path}: no such file")
    if path.suffix == ".csv":
        return _read_csv(path)
    return _read_bag(path)


def _read_csv(path: Path) -> SpeedLog:
    try:
        with path.open(newline="", encoding="utf-8") as f:
            reader = csv.DictReader(f)
            missing = [c for c in CSV_COLUMNS if c not in (reader.fieldnames or [])]
            if missing:
                raise LogError(f"{path}: missing CSV column(s) {', '.join(missing)} (need {', '.join(CSV_COLUMNS)})")
            rows = [
                (
                    float(r["t"]),
                    float(r["cmd_velocity"]),
                    float(r["odom_speed"]),
                    float(r["odom_x"]),
                    float(r["odom_y"]),
                )
                for r in reader
            ]
    except (ValueError, KeyError) as error:
        if isinstance(error, LogError):
            raise
        raise LogError(f"{path}: not a number in the CSV ({error})") from None
    if not rows:
        raise LogError(f"{path}: the CSV has no rows")
    data = np.asarray(rows)
    return SpeedLog(data[:, 0], data[:, 1], data[:, 0].copy(), data[:, 2], data[:, 3:5].copy())


def _read_bag(path: Path) -> SpeedLog:
    from rosbags.highlevel import AnyReader

    from f110nav.logs.recorder import typestore

    odom: list[tuple[float, float, float, float]] = []
    commands: list[tuple[float, float]] = []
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
                    position = msg.pose.pose.position
                    odom.append((stamp, msg.twist.twist.linear.x, position.x, position.y))
                elif hasattr(msg, "velocity"):
                    commands.append((stamp or timestamp * 1e-9, msg.velocity))
                else:
                    commands.append((stamp or timestamp * 1e-9, msg.drive.speed))
    except LogError:
        raise
    except Exception as error:  # rosbags raises its own types for truncated or foreign files
        raise LogError(f"{path}: cannot be read as a bag ({type(error).__name__}: {error})") from None
    if not odom or not commands:
        raise LogError(f"{path}: empty ({len(odom)} odometry, {len(commands)} command messages)")
    o = np.asarray(odom)
    c = np.asarray(commands)
    return SpeedLog(c[:, 0], c[:, 1], o[:, 0], o[:, 1], o[:, 2:4].copy())
