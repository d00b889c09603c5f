"""`f110nav replay`: a recorded drive re-run exactly, goals from the log, the controller's own
rejections counted; and logs of another controller written by rosbags (ROS 1, ROS 2) and CSV."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.rosbag2 import StoragePlugin

from f110nav import DriveCommand, MotionLimits, NavStatus
from f110nav.controllers import make_controller
from f110nav.logs.identify import SpeedLog
from f110nav.logs.io import read_drive_log, read_speed_log
from f110nav.logs.recorder import typestore
from f110nav.logs.replay import replay
from f110nav.logs.settings import DriveSettings
from f110nav.sim import OdometryMsg, load_car, navigation_for, run_drive
from tests.logs.helpers import cli, status_message, write_ros1, write_ros2, write_shared_time_csv, write_two_time_csv

NOISY_CURVED = [
    "2.5", "--car", "real-car", "--curvature", "0.6", "--speed-noise", "0.02", "--jitter", "0.004",
    "--duplicate-rate", "0.05", "--reorder-rate", "0.05", "--drop-rate", "0.05", "--seed", "4",
]  # fmt: skip


@pytest.fixture(scope="module")
def noisy_drive(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("replay") / "real-car.mcap"
    done = cli("drive", *NOISY_CURVED, "--record", str(path), "--no-plot", "--json")
    assert done.returncode == 0 and json.loads(done.stdout)["completed"], done.stderr
    return path


def _last_status(path: Path) -> Any:
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        statuses = [msg for _, channel, _, msg in reader.iter_decoded_messages() if channel.topic == "/nav/status"]
    return statuses[-1]


def test_replay_of_a_recorded_real_car_drive_with_noise_and_a_curvature_is_bit_exact(noisy_drive: Path) -> None:
    """No options: the goal, curvature and controller settings come from the recording; the
    duplicated and out-of-order odometry the drive had is rejected by the controller again."""
    done = cli("replay", str(noisy_drive), "--json")
    assert done.returncode == 0, done.stderr
    result = json.loads(done.stdout)
    assert result["commands"] > 60 and result["identical"] == result["commands"]
    assert result["max_difference_mps"] == 0.0 and result["settings"] == "recording"
    assert (result["goal_m"], result["curvature_per_m"], result["goal_source"]) == (2.5, 0.6, "/nav/goal")
    assert result["last_phase"] == "done"
    drive_rejected = _last_status(noisy_drive).rejected_odometry
    assert result["rejected_odometry"] == drive_rejected > 5  # duplicated and out-of-order ones


def test_replay_feeds_the_goal_before_its_ticks_odometry(noisy_drive: Path) -> None:
    """The drive sets the goal at tick 0 before that tick's odometry; replaying the goal after
    it (what replay did) changes the commands."""
    log = read_drive_log(noisy_drive)
    settings = DriveSettings.from_metadata(log.metadata, where="test")
    assert settings is not None and settings.limits is not None
    car, limits = settings.car, settings.limits  # the noise given on the command line included

    def identical(events: tuple[tuple[str, int], ...]) -> int:
        return replay(replace(log, events=events), navigation_for(car, limits, 20.0)).identical

    events = log.events
    at = events.index(("goal", 0))
    assert events[at + 1][0] == "odom"  # the tick's odometry follows the goal
    late = (*events[:at], events[at + 1], ("goal", 0), *events[at + 2 :])
    commands = sum(kind == "cmd" for kind, _ in events)
    assert identical(events) == commands
    assert identical(late) < commands


def _curved_drive_logged(tmp_path: Path) -> tuple[SpeedLog, list[tuple[float, Any]], float]:
    """A 2 m drive on a 0.5 1/m arc on the real car, as a ROS 2 bag without /nav/goal would hold it."""
    car = load_car("real-car")
    limits = MotionLimits(1.0, 4.0, 4.0, car.max_curvature)
    odometry: list[OdometryMsg] = []
    commands: list[tuple[float, float]] = []
    status: list[tuple[float, Any]] = []
    store = typestore()

    class Observer:
        def odometry(self, msg: OdometryMsg) -> None:
            odometry.append(msg)

        def command(self, now: float, command: DriveCommand) -> None:
            commands.append((now, command.velocity))

        def true_pose(self, *args: Any) -> None: ...

        def status(self, now: float, status_now: NavStatus, command: DriveCommand) -> None:
            status.append((now, status_message(store, now, status_now, command)))

    nav = make_controller("f110nav", car=car, limits=limits, control_rate=20.0)
    run_drive(nav, car, distance=2.0, curvature=0.5, limits=limits, control_rate=20.0, observer=Observer())
    c = np.asarray(commands)
    log = SpeedLog(
        c[:, 0], c[:, 1], np.array([m.stamp for m in odometry]), np.array([m.vel[0] for m in odometry]),
        np.array([m.loc for m in odometry]), np.array([m.angle for m in odometry]),
    )  # fmt: skip
    chord = float(np.hypot(*(log.odom_xy[-1] - log.odom_xy[0])))  # type: ignore[index]
    return log, status, chord


def test_goal_and_curvature_come_from_nav_status(tmp_path: Path) -> None:
    """A bag with /nav/status but no /nav/goal (another recorder): the curved drive replays as
    the arc it was, not as its chord at curvature 0."""
    log, status, chord = _curved_drive_logged(tmp_path)
    write_ros2(tmp_path / "with-status", StoragePlugin.SQLITE3, log, status=status)
    write_ros2(tmp_path / "without", StoragePlugin.SQLITE3, log)
    done = cli("replay", str(tmp_path / "with-status"), "--car", "real-car", "--json")
    assert done.returncode == 0, done.stderr
    result = json.loads(done.stdout)
    assert (result["goal_m"], result["curvature_per_m"], result["goal_source"]) == (2.0, 0.5, "/nav/status")
    assert result["max_difference_mps"] < 1e-4  # float32 commands and nanosecond stamps: close, not exact
    assert result["last_phase"] == "done"
    bare = json.loads(cli("replay", str(tmp_path / "without"), "--car", "real-car", "--json").stdout)
    assert bare["goal_source"] == "odometry travel" and bare["goal_m"] == pytest.approx(chord)
    assert chord == pytest.approx(4.0 * np.sin(0.5) * 1.025, rel=0.01)  # the 2 m arc's chord, odometry's scale
    assert bare["curvature_per_m"] == 0.0


def test_replay_of_a_ros1_bag_a_ros2_bag_and_csv_of_another_controller(tmp_path: Path) -> None:
    """`f110nav replay` on logs written by rosbags (and CSV) of a drive by the course's seed."""
    seed_log = tmp_path / "seed.mcap"
    assert cli("drive", "2", "--controller", "seed-1.1", "--record", str(seed_log), "--no-plot").returncode == 0
    log = read_speed_log(seed_log)
    write_ros2(tmp_path / "ros2", StoragePlugin.SQLITE3, log)
    write_ros1(tmp_path / "course.bag", log)
    write_two_time_csv(tmp_path / "drive.csv", log)
    write_shared_time_csv(tmp_path / "old.csv", log)
    results = {}
    for path in (seed_log, tmp_path / "ros2", tmp_path / "course.bag", tmp_path / "drive.csv", tmp_path / "old.csv"):
        done = cli("replay", str(path), "--goal", "2", "--json")
        assert done.returncode == 0, (path, done.stderr)
        results[path.name] = json.loads(done.stdout)
        if path.name == "old.csv":
            assert "warning: old.csv has one time column" in done.stderr
        else:
            assert "warning" not in done.stderr, (path, done.stderr)
    seed = results["seed.mcap"]
    assert seed["goal_m"] == 2.0 and seed["settings"] == "recording" and seed["identical"] < seed["commands"]
    for name in ("ros2", "course.bag", "drive.csv"):  # the same odometry and commands, another container
        assert results[name]["commands"] == seed["commands"]
        assert results[name]["max_difference_mps"] > 0.1  # the seed drives differently from f110nav


def test_a_drive_logged_as_two_time_csv_replays_bit_for_bit(tmp_path: Path) -> None:
    """The CSV form keeps what replay needs: every command and odometry message in the order they
    happened, with their own times and full float64 values (as `CsvLogger` writes them)."""
    from f110nav.logs.io import CsvLogger

    car = load_car("real-car")
    limits = MotionLimits(1.0, 4.0, 4.0, car.max_curvature)
    nav = make_controller("f110nav", car=car, limits=limits, control_rate=20.0)
    with CsvLogger(tmp_path / "drive.csv") as logger:
        run_drive(nav, car, distance=2.0, curvature=0.5, limits=limits, control_rate=20.0, observer=logger)
    args = ["--goal", "2", "--curvature", "0.5", "--car", "real-car", "--json"]  # the rate from the intervals
    done = cli("replay", str(tmp_path / "drive.csv"), *args)
    assert done.returncode == 0, done.stderr
    result = json.loads(done.stdout)
    assert result["commands"] > 50 and result["identical"] == result["commands"]
    assert read_drive_log(tmp_path / "drive.csv").curvature.max() == 0.5
