"""The log readers: bags written by rosbags' own writers (ROS 1, ROS 2 sqlite3 and MCAP), CSV in
both forms, non-finite values, and the CSV mistakes users make."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag2 import StoragePlugin

from f110nav.logs.excite import run_excitation
from f110nav.logs.identify import SpeedLog, identify
from f110nav.logs.io import LogError, read_drive_log, read_speed_log
from f110nav.logs.recorder import DriveRecorder
from f110nav.sim import load_car
from tests.logs.helpers import (
    TWO_TIME_HEADER,
    cli,
    one_error_line,
    write_ros1,
    write_ros2,
    write_shared_time_csv,
    write_two_time_csv,
)


@pytest.fixture(scope="module")
def excitation_log() -> SpeedLog:
    return run_excitation(load_car("ut-automata"), seed=2)


@pytest.mark.parametrize("plugin", [StoragePlugin.SQLITE3, StoragePlugin.MCAP])
def test_ros2_bags_written_by_rosbags_are_read(tmp_path: Path, plugin: StoragePlugin, excitation_log: SpeedLog) -> None:
    log = excitation_log
    write_ros2(tmp_path / "bag", plugin, log)
    again = read_speed_log(tmp_path / "bag")
    assert np.allclose(again.odom_speed, log.odom_speed) and np.allclose(again.command_time - 100.0, log.command_time)
    assert abs(identify(again).dead_time) <= 0.005


def test_ros1_bags_written_by_rosbags_are_read(tmp_path: Path, excitation_log: SpeedLog) -> None:
    path = tmp_path / "course.bag"
    write_ros1(path, excitation_log)
    again = read_speed_log(path)
    assert again.odom_time.size == excitation_log.odom_time.size
    assert np.allclose(again.command, excitation_log.command)


def _damaged(log: SpeedLog) -> SpeedLog:
    """Odometry speed NaN at sample 100, +inf at 200; one command -inf."""
    speed, command = log.odom_speed.copy(), log.command.copy()
    speed[100], speed[200], command[50] = math.nan, math.inf, -math.inf
    return replace(log, odom_speed=speed, command=command)


@pytest.mark.parametrize("kind", ["ros1", "sqlite3", "mcap"])
def test_every_bag_reader_leaves_non_finite_values_out_and_counts_them(
    tmp_path: Path, kind: str, excitation_log: SpeedLog
) -> None:
    damaged = _damaged(excitation_log)
    path = tmp_path / ("course.bag" if kind == "ros1" else "bag")
    if kind == "ros1":
        write_ros1(path, damaged)
    else:
        write_ros2(path, StoragePlugin.SQLITE3 if kind == "sqlite3" else StoragePlugin.MCAP, damaged)
    log = read_drive_log(path)
    assert (
        len(log.odometry) == excitation_log.odom_time.size - 2 and log.command.size == excitation_log.command.size - 1
    )
    assert all(math.isfinite(m.vel[0]) for m in log.odometry) and np.isfinite(log.command).all()
    first = excitation_log.odom_time[100] + 100.0
    assert log.dropped == (
        f"2 odometry messages with non-finite values left out (speed x2; first at {first:.3f} s)",
        f"1 command message with non-finite values left out (velocity x1; first at "
        f"{excitation_log.command_time[50] + 100.0:.3f} s)",
    )


def test_a_recording_with_non_finite_odometry_is_read_without_it(tmp_path: Path) -> None:
    """f110nav's own recorder writes what the controller got, NaN included; readers drop it."""
    car = load_car("ut-automata")
    path = tmp_path / "nan.mcap"

    class Corrupt:
        def __init__(self, recorder: DriveRecorder) -> None:
            self.recorder, self.n = recorder, 0

        def odometry(self, msg: object) -> None:
            self.n += 1
            if self.n == 30:
                msg = replace(msg, loc=(math.nan, 0.0))  # type: ignore[type-var]
            self.recorder.odometry(msg)  # type: ignore[arg-type]

        def __getattr__(self, name: str) -> object:
            return getattr(self.recorder, name)

    with DriveRecorder(path) as recorder:
        run_excitation(car, observer=Corrupt(recorder))  # type: ignore[arg-type]
    log = read_drive_log(path)
    assert len(log.dropped) == 1 and log.dropped[0].startswith(
        "1 odometry message with non-finite values left out (x x1"
    )


def test_two_time_csv_keeps_command_and_odometry_times(tmp_path: Path, excitation_log: SpeedLog) -> None:
    path = tmp_path / "car.csv"
    write_two_time_csv(path, excitation_log)
    log = read_drive_log(path)
    assert np.array_equal(log.command_time, excitation_log.command_time)
    assert np.array_equal([m.stamp for m in log.odometry], excitation_log.odom_time)
    assert not log.notes and not log.dropped
    # Commands and odometry in file order, which here is time order.
    times = [log.command_time[i] if kind == "cmd" else log.odometry[i].stamp for kind, i in log.events]
    assert times == sorted(times) and len(times) == excitation_log.command.size + excitation_log.odom_time.size


def test_a_row_with_both_puts_a_command_sent_before_its_odometry_first(tmp_path: Path) -> None:
    """A gym logged correctly: the action sent at t and the observation that step returns (the car
    at t + dt) on one row; and a car logging the command it sends after the odometry it used."""
    path = tmp_path / "gym.csv"
    path.write_text(
        TWO_TIME_HEADER
        + "\n0.00,0.5,0.05,0.0,0.0,0.0,0.0\n0.05,1.0,0.10,0.01,0.0,0.0,0.2\n0.15,1.0,0.12,0.02,0,0,0.3\n"
    )
    log = read_drive_log(path)
    assert log.events == (("cmd", 0), ("odom", 0), ("cmd", 1), ("odom", 1), ("odom", 2), ("cmd", 2))


def test_the_one_time_csv_is_read_with_its_bias_stated(tmp_path: Path, excitation_log: SpeedLog) -> None:
    path = tmp_path / "old.csv"
    write_shared_time_csv(path, excitation_log)
    log = read_drive_log(path)
    assert log.command.size == excitation_log.odom_time.size  # a command on every odometry row
    period_ms = 1000.0 * float(np.median(np.diff(excitation_log.odom_time)))
    assert len(log.notes) == 1 and f"one odometry period ({period_ms:.1f} ms here) late" in log.notes[0]
    assert "t_cmd and t_odom" in log.notes[0]


def test_csv_headers_with_spaces_and_a_byte_order_mark(tmp_path: Path, excitation_log: SpeedLog) -> None:
    spaced = tmp_path / "spaced.csv"
    write_shared_time_csv(spaced, excitation_log, header="t, cmd_velocity, odom_x, odom_y, odom_theta, odom_speed")
    bom = tmp_path / "bom.csv"
    write_two_time_csv(bom, excitation_log)
    bom.write_bytes("\ufeff".encode() + bom.read_bytes().replace(b",", b" , ", 7))
    assert read_drive_log(spaced).command.size == excitation_log.odom_time.size
    again = read_drive_log(bom)
    assert np.array_equal(again.command_time, excitation_log.command_time)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("0,1,,,,,\n0.1,1,0.1,0,0\n", "line 3: 5 fields, but the header has 7"),
        ("0,1,,,,,\n0.1,1,0.1,0,0,0,abc\n", "line 3, column odom_speed: not a number ('abc')"),
        ("0,1,,,,,\n,,0.1,0,0,,0.2\n", "line 3: t_odom, odom_x, odom_y, odom_speed given but odom_theta empty"),
        ("0,1,,,,,\n,,,,,,\n\n,2,,,,,\n", "line 5: cmd_velocity given but t_cmd empty"),
        ("0,1,,,,,\n", "the CSV has 0 usable odometry and 1 command rows"),
    ],
)
def test_csv_mistakes_name_the_line(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "bad.csv"
    path.write_text(TWO_TIME_HEADER + "\n" + text)
    with pytest.raises(LogError) as info:
        read_drive_log(path)
    assert str(info.value) == f"{path}{',' if message.startswith('line') else ':'} {message}"
    # end to end: one line, exit code 2, no traceback
    assert message in one_error_line(cli("identify", str(path), "--out", str(tmp_path / "car.toml")))
    assert not (tmp_path / "car.toml").exists()


def test_a_csv_with_neither_form_says_what_it_needs(tmp_path: Path) -> None:
    path = tmp_path / "wrong.csv"
    path.write_text("time,speed\n0,1\n")
    with pytest.raises(LogError, match="the header needs t_cmd, cmd_velocity, t_odom") as info:
        read_drive_log(path)
    assert "it has time, speed" in str(info.value)


def test_bad_files_give_a_clear_error(tmp_path: Path) -> None:
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    truncated = tmp_path / "cut.mcap"
    with DriveRecorder(tmp_path / "full.mcap") as rec:
        run_excitation(load_car("ut-automata"), observer=rec)
    truncated.write_bytes((tmp_path / "full.mcap").read_bytes()[:5000])  # header and schemas only
    for path in (empty, truncated, tmp_path / "missing.mcap"):
        with pytest.raises(LogError) as info:
            read_speed_log(path)
        assert str(path.name) in str(info.value)
    assert "cut.mcap" in one_error_line(cli("identify", str(truncated)))
