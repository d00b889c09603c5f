"""Recorded drives read back by real readers with no ROS: mcap + mcap-ros2-support, rosbags."""

from __future__ import annotations

import json
import math
import signal
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap.records import Message as McapMessage
from mcap.stream_reader import StreamReader
from mcap_ros2.decoder import DecoderFactory
from rosbags.rosbag2 import Reader

from f110nav.logs.definitions import custom_msg_definitions
from f110nav.logs.recorder import LOG_EPOCH_S, TOPICS, typestore

INTERFACES = Path(__file__).resolve().parents[2] / "interfaces"


def record(tmp_path: Path, *args: str) -> tuple[Path, dict[str, object]]:
    path = tmp_path / "run.mcap"
    out = subprocess.run(
        [sys.executable, "-m", "f110nav.cli", "drive", *args, "--record", str(path), "--json", "--no-plot"],
        capture_output=True, text=True, timeout=120, check=True,
    )  # fmt: skip
    return path, json.loads(out.stdout)


def test_round_trip_with_mcap_and_rosbags(tmp_path: Path) -> None:
    path, summary = record(tmp_path, "2", "--curvature", "0.5", "--car", "real-car", "--drop-rate", "0.05")
    counts: Counter[str] = Counter()
    stamps: dict[str, list[int]] = {}
    last: dict[str, object] = {}
    with path.open("rb") as f:
        for schema, channel, message, msg in make_reader(
            f, decoder_factories=[DecoderFactory()]
        ).iter_decoded_messages():
            assert schema is not None and schema.encoding == "ros2msg" and schema.name == TOPICS[channel.topic]
            assert channel.message_encoding == "cdr"
            counts[channel.topic] += 1
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            stamps.setdefault(channel.topic, []).append(stamp)
            if channel.topic != "/odom":
                assert stamp == message.log_time  # commands, poses and status are stamped when sent
            last[channel.topic] = msg
    assert set(counts) == set(TOPICS)
    ticks = counts["/nav/status"]
    assert counts["/ackermann_curvature_drive"] == ticks == counts["/sim/true_pose"]
    # 40 Hz odometry at 20 Hz control, 5 % of it dropped
    assert 1.6 * ticks < counts["/odom"] < 2.0 * ticks
    for topic, values in stamps.items():
        assert values == sorted(values), topic
    status = last["/nav/status"]
    assert status.phase == "done" and status.done  # type: ignore[attr-defined]
    assert last["/ackermann_curvature_drive"].velocity == 0.0  # type: ignore[attr-defined]
    # The true pose at the end is the drive's: 2 m along a 2 m radius arc = 1 rad of heading.
    q = last["/sim/true_pose"].pose.orientation  # type: ignore[attr-defined]
    final_error = float(summary["final_error_m"])  # type: ignore[arg-type]
    assert 2 * q.z * q.w == pytest.approx(math.sin((2.0 - final_error) * 0.5), abs=1e-3)
    store = typestore()
    with Reader(path) as bag:
        assert {c.topic: c.msgtype for c in bag.connections} == TOPICS
        assert {c.topic: c.msgcount for c in bag.connections} == dict(counts)
        for connection, timestamp, raw in bag.messages():
            msg = store.deserialize_cdr(raw, connection.msgtype)
            assert timestamp >= LOG_EPOCH_S * 1e9 - 2e9
            assert type(msg).__name__ == connection.msgtype.replace("/", "__")


def test_definitions_are_the_interface_files() -> None:
    for name, text in custom_msg_definitions().items():
        package, _, typename = name.split("/")
        assert (INTERFACES / package / "msg" / f"{typename}.msg").read_text() == text


def _long_drive(tmp_path: Path) -> tuple[subprocess.Popen[str], Path]:
    path = tmp_path / "long.mcap"
    process = subprocess.Popen(
        [sys.executable, "-m", "f110nav.cli", "drive", "3000", "--record", str(path), "--no-plot", "--json"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and (not path.exists() or path.stat().st_size < 200_000):
        time.sleep(0.1)
    assert process.poll() is None, "the drive ended before it could be interrupted"
    return process, path


def test_a_killed_recording_is_still_readable(tmp_path: Path) -> None:
    process, path = _long_drive(tmp_path)
    process.send_signal(signal.SIGKILL)
    process.wait(timeout=10)
    topics: Counter[str] = Counter()
    with path.open("rb") as f:
        try:
            for record in StreamReader(f, skip_magic=False).records:
                if isinstance(record, McapMessage):
                    topics[str(record.channel_id)] += 1
        except Exception:  # the file ends mid-record: everything before it is intact
            pass
    assert sum(topics.values()) > 500 and len(topics) == 4  # ~200 KB of messages survived


def test_ctrl_c_leaves_a_complete_file(tmp_path: Path) -> None:
    process, path = _long_drive(tmp_path)
    process.send_signal(signal.SIGINT)
    assert process.wait(timeout=20) == 130
    with Reader(path) as bag:
        assert sum(c.msgcount for c in bag.connections) > 500
    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
        assert summary is not None and summary.statistics is not None
        assert summary.statistics.message_count > 500
    assert path.stat().st_size > 200_000
