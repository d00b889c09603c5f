"""Recorded drives read back by real readers with no ROS: mcap + mcap-ros2-support, rosbags; and
recordings interrupted by signals (in-process, and real recording processes) or killed."""

from __future__ import annotations

import json
import math
import os
import random
import signal
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path
from typing import Any

import pytest
from mcap.data_stream import RecordBuilder
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Message as McapMessage
from mcap.stream_reader import StreamReader
from mcap_ros2.decoder import DecoderFactory
from rosbags.rosbag2 import Reader

from f110nav.logs.definitions import custom_msg_definitions
from f110nav.logs.excite import run_excitation
from f110nav.logs.io import read_drive_log
from f110nav.logs.recorder import EXACT_TOPIC, LOG_EPOCH_S, TOPICS, DriveRecorder, RecordingStopped, typestore
from f110nav.logs.recover import recover
from f110nav.sim import load_car
from tests.logs.helpers import cli, one_error_line, read_back, sequences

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
    log_times: list[int] = []
    with path.open("rb") as f:
        for schema, channel, message, msg in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages(
            log_time_order=False
        ):
            assert schema is not None and schema.encoding == "ros2msg" and schema.name == TOPICS[channel.topic]
            assert channel.message_encoding == "cdr"
            counts[channel.topic] += 1
            log_times.append(message.log_time)
            last[channel.topic] = msg
            if not hasattr(msg, "header"):
                continue
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            stamps.setdefault(channel.topic, []).append(stamp)
            if channel.topic != "/odom":
                assert 0 <= message.log_time - stamp < 1000  # stamped when sent, logged in write order
    assert set(counts) == set(TOPICS)
    assert log_times == sorted(set(log_times))  # strictly increasing: every reader keeps the write order
    ticks = counts["/nav/status"]
    assert counts["/ackermann_curvature_drive"] == ticks == counts["/sim/true_pose"]
    assert counts["/nav/goal"] == 1 and counts[EXACT_TOPIC] == counts["/odom"] + ticks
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
    # The settings went into the metadata record, and the log reads back in the controller's times.
    log = read_drive_log(path)
    assert (
        log.metadata["source"] == "drive"
        and log.metadata["goal"] == "2.0"
        and "real-car" in log.metadata["car_profile"]
    )
    assert log.goals == ((2.0, 0.5),) and log.command_time[0] < 0.0 < log.command_time[-1]


def test_definitions_are_the_interface_files() -> None:
    for name, text in custom_msg_definitions().items():
        package, _, typename = name.split("/")
        assert (INTERFACES / package / "msg" / f"{typename}.msg").read_text() == text


def _readable(path: Path) -> bool:
    try:
        read_back(path)
    except (AssertionError, McapError, Exception):
        return False
    return True


@pytest.mark.parametrize("defer", [True, False])
def test_a_signal_inside_a_message_write_waits_for_the_whole_record(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, defer: bool
) -> None:
    """SIGINT delivered while mcap builds a message record (between its fields): the recorder
    finishes the record, then stops; the file is complete. Without deferral (what `drive
    --record` did), the same signal leaves a half record that closing seals into the file."""
    odometry = []

    class Collect:
        def odometry(self, msg: Any) -> None:
            odometry.append(msg)

        def command(self, *args: Any) -> None: ...

        def true_pose(self, *args: Any) -> None: ...

        def status(self, *args: Any) -> None: ...

    run_excitation(load_car("real-car"), observer=Collect())
    armed = {"now": False}
    original = RecordBuilder.write8

    def write8(self: RecordBuilder, value: int) -> None:
        if armed["now"]:
            armed["now"] = False
            os.kill(os.getpid(), signal.SIGINT)  # lands between two fields of this record
        original(self, value)

    monkeypatch.setattr(RecordBuilder, "write8", write8)
    path = tmp_path / "signalled.mcap"
    recorder = DriveRecorder(path, defer_signals=defer)
    written = 0
    with pytest.raises(KeyboardInterrupt) as stopped:
        for msg in odometry:
            armed["now"] = written == 100
            recorder.odometry(msg)
            written += 1
    recorder.close()
    if defer:
        assert isinstance(stopped.value, RecordingStopped) and stopped.value.signum == signal.SIGINT
        assert written == 100  # stopped right after the 101st message, which is whole
        assert read_back(path)["/odom"] == 101
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # handlers restored
    else:
        assert not _readable(path)


def _interrupt(tmp_path: Path, name: str, args: list[str], sig: int, delay: float) -> tuple[int, str, str, Path]:
    """Start a recording process, signal it `delay` s after its file has its header and a few
    dozen messages (however slowly a loaded machine runs it); exit code, stdout, stderr and the
    file."""
    path = tmp_path / f"{name}.mcap"
    process = subprocess.Popen(
        [sys.executable, "-m", "f110nav.cli", *args, str(path)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path,
    )  # fmt: skip
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and (not path.exists() or path.stat().st_size < 20_000):
        time.sleep(0.01)
    time.sleep(delay)
    process.send_signal(sig)
    out, err = process.communicate(timeout=30)
    return process.returncode, out, err, path


DRIVE = ["drive", "3000", "--max-sim-time", "7000", "--no-plot", "--json", "--record"]  # long: to be interrupted
EXCITE = ["excite", "--out", "m.csv", "--simulate"]


def test_ctrl_c_and_sigterm_at_random_times_leave_complete_files(tmp_path: Path) -> None:
    """A few real recording processes signalled at random moments (benchmarks/recording_safety.py
    runs 50): every file has its summary and every message decodes with mcap and rosbags."""
    rng = random.Random(13)
    runs = [("a", DRIVE, signal.SIGINT), ("b", EXCITE, signal.SIGINT), ("c", DRIVE, signal.SIGTERM)]
    for name, args, sig in runs:
        code, out, err, path = _interrupt(tmp_path, name, args, sig, rng.uniform(0.0, 0.4))
        counts = read_back(path)
        if code in (0, -sig):  # the excitation run may finish first: then nothing was interrupted
            # (-sig: the signal came while the interpreter was exiting, its handlers already reset)
            assert args is EXCITE and "log recorded to" in out, (name, code, out, err)
            continue
        assert code == 128 + sig, (name, code, err)
        assert "recording closed" in err and f"{sum(counts.values())} messages in" in err
        assert counts["/odom"] > 10 and counts["/ackermann_curvature_drive"] > 5


def test_a_killed_recording_is_recovered_message_for_message(tmp_path: Path) -> None:
    """SIGKILL a real recording process: `f110nav logs recover` restores every message whose
    record reached the disk, replay reads the broken file directly with a warning."""
    path = tmp_path / "killed.mcap"
    process = subprocess.Popen(
        [sys.executable, "-m", "f110nav.cli", *DRIVE, str(path)], stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and (not path.exists() or path.stat().st_size < 150_000):
        time.sleep(0.01)
    time.sleep(random.Random(7).uniform(0.0, 0.3))
    process.send_signal(signal.SIGKILL)
    process.wait(timeout=10)
    with pytest.raises(Exception):  # noqa: B017 - rosbags refuses it in its own words
        Reader(path).open()
    # Independently of the recovery: mcap's stream reader sees the whole records, then the cut.
    streamed = []
    with pytest.raises(Exception), path.open("rb") as f:  # noqa: B017
        for record in StreamReader(f).records:
            if isinstance(record, McapMessage):
                streamed.append(record)
    fixed = tmp_path / "fixed.mcap"
    done = cli("logs", "recover", str(path), str(fixed))
    assert done.returncode == 0 and "was not closed" in done.stdout, done.stderr
    counts = read_back(fixed)
    recovered = sum(counts.values())
    numbers = sequences(fixed)
    assert numbers == list(range(1, recovered + 1))  # none missing in between
    assert recovered in (len(streamed), len(streamed) - 1)  # the stream reader also returns a cut last message
    report = recover(path, tmp_path / "again.mcap")
    assert report.total_bytes - report.valid_bytes < 2000  # less than one record was left behind
    assert counts["/odom"] > 200 and counts["/nav/goal"] == 1
    replayed = cli("replay", str(path), "--json")
    assert replayed.returncode == 0 and "was not closed" in replayed.stderr, replayed.stderr
    result = json.loads(replayed.stdout)
    assert result["commands"] == counts["/ackermann_curvature_drive"]
    assert result["identical"] >= result["commands"] - 1  # the last command's exact record may be cut off


def test_recover_refuses_what_it_cannot_recover(tmp_path: Path) -> None:
    text = tmp_path / "notes.mcap"
    text.write_text("not a recording\n")
    assert "not an MCAP file" in one_error_line(cli("logs", "recover", str(text), str(tmp_path / "out.mcap")))
    same = one_error_line(cli("logs", "recover", str(text), str(text)))
    assert "another file" in same
    assert "does not exist" in one_error_line(cli("logs", "recover", str(tmp_path / "nope.mcap"), str(text)))
