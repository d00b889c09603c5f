"""Identification on the embedded car with hidden parameters, and the logs it reads."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rosbags.rosbag1 import Writer as Ros1Writer
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Ros2Writer
from rosbags.typesys import Stores, get_typestore

from f110nav import Latency, MotionLimits
from f110nav.core.speed_loop import FirstOrder
from f110nav.logs.excite import run_excitation
from f110nav.logs.identify import IdentificationError, SpeedLog, excitation, identify
from f110nav.logs.io import LogError, read_speed_log
from f110nav.logs.recorder import typestore
from f110nav.sim import CarModel, load_car, navigation_for, run_drive

LIMITS = MotionLimits(1.0, 4.0, 4.0)


def hidden_car(seed: int) -> CarModel:
    rng = np.random.default_rng(1000 + seed)
    dead = rng.uniform(0.02, 0.25)
    split = rng.uniform(0.0, 1.0)
    loop = FirstOrder(rng.uniform(0.03, 0.3), rng.uniform(0.03, 0.3), rng.uniform(3.0, 10.0))
    return load_car("real-car").with_changes(speed_loop=loop, latency=Latency(dead * split, dead * (1.0 - split)))


@pytest.mark.parametrize("seed", range(5))
def test_hidden_parameters_are_recovered_and_the_car_stops_on_the_goal(seed: int) -> None:
    car = hidden_car(seed)
    result = identify(run_excitation(car, seed=seed))
    assert abs(result.dead_time - car.latency.total) <= 0.005
    truth, found = car.speed_loop, result.speed_loop
    assert isinstance(found, FirstOrder) and isinstance(truth, FirstOrder)
    assert found.tau_up == pytest.approx(truth.tau_up, rel=0.10)
    assert found.tau_down == pytest.approx(truth.tau_down, rel=0.10)
    # Drive with the identified profile (odometry scale known, as from --true-distance).
    profile = result.car(car).with_changes(odometry=car.odometry)
    drive = run_drive(
        navigation_for(profile, LIMITS, 20.0), car, distance=2.0, limits=LIMITS, control_rate=20.0, seed=seed
    )
    assert abs(drive.final_error_m) <= 2e-3


def test_scale_from_the_true_distance() -> None:
    car = load_car("real-car")
    log = run_excitation(car, seed=1)
    times, speeds = excitation()
    true_travel = 10.08  # the manoeuvre's distance on this car, from the simulator's truth
    from f110nav.sim import CarSimulator

    sim = CarSimulator(car, seed=1)
    from f110nav import DriveCommand

    for t, v in zip(times, speeds, strict=True):
        sim.advance_to(float(t))
        sim.send(DriveCommand(float(v), 0.0), float(t))
    sim.advance_to(float(times[-1]) + 2.0)
    true_travel = sim.travel
    result = identify(log, true_distance=true_travel)
    assert result.odometry_scale == pytest.approx(1.025, abs=2e-3)


def test_logs_that_cannot_identify_are_refused() -> None:
    t = np.arange(0, 5, 0.05)
    flat = SpeedLog(t, np.full(t.size, 0.5), t, np.full(t.size, 0.5))
    with pytest.raises(IdentificationError, match="no excitation"):
        identify(flat)
    short = SpeedLog(t[:5], t[:5], t[:5], t[:5])
    with pytest.raises(IdentificationError, match="too short"):
        identify(short)
    backwards = SpeedLog(t, np.sin(t), t[::-1].copy(), np.sin(t))
    with pytest.raises(IdentificationError, match="not increasing"):
        identify(backwards)


def _write_ros2(path: Path, plugin: StoragePlugin, log: SpeedLog) -> None:
    store = typestore()
    with Ros2Writer(path, version=8, storage_plugin=plugin) as writer:
        odom = writer.add_connection("/odom", "nav_msgs/msg/Odometry", typestore=store)
        drive = writer.add_connection(
            "/ackermann_curvature_drive", "amrl_msgs/msg/AckermannCurvatureDriveMsg", typestore=store
        )
        for when, conn, msg in _messages(store, log, odom, drive):
            writer.write(conn, when, store.serialize_cdr(msg, conn.msgtype))


def _messages(store: Any, log: SpeedLog, odom: Any, drive: Any) -> list[tuple[int, Any, Any]]:
    t = store.types
    out: list[tuple[int, Any, Any]] = []

    def header(s: float) -> object:
        ns = round(s * 1e9)
        stamp = t["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)
        extra = {"seq": 0} if "seq" in t["std_msgs/msg/Header"].__dataclass_fields__ else {}  # ROS 1 headers
        return t["std_msgs/msg/Header"](stamp=stamp, frame_id="", **extra)

    for s, v in zip(log.command_time, log.command, strict=True):
        out.append(
            (
                round(s * 1e9),
                drive,
                t["amrl_msgs/msg/AckermannCurvatureDriveMsg"](header=header(s), velocity=v, curvature=0.0),
            )
        )
    positions = log.odom_xy if log.odom_xy is not None else np.zeros((log.odom_time.size, 2))
    heading = float(np.arctan2(*(positions[-1] - positions[0])[::-1]))  # the drives here are straight
    for s, v, (px, py) in zip(log.odom_time, log.odom_speed, positions, strict=True):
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
        out.append((round(s * 1e9), odom, msg))
    return sorted(out, key=lambda m: m[0])


@pytest.mark.parametrize("plugin", [StoragePlugin.SQLITE3, StoragePlugin.MCAP])
def test_ros2_bags_written_by_rosbags_are_read(tmp_path: Path, plugin: StoragePlugin) -> None:
    log = run_excitation(load_car("ut-automata"), seed=2)
    _write_ros2(tmp_path / "bag", plugin, log)
    again = read_speed_log(tmp_path / "bag")
    assert np.allclose(again.odom_speed, log.odom_speed) and np.allclose(again.command_time, log.command_time)
    assert abs(identify(again).dead_time) <= 0.005


def _write_ros1(path: Path, log: SpeedLog) -> None:
    from rosbags.typesys import get_types_from_msg

    from f110nav.logs.definitions import custom_msg_definitions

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


def test_ros1_bags_written_by_rosbags_are_read(tmp_path: Path) -> None:
    log = run_excitation(load_car("ut-automata"), seed=3)
    path = tmp_path / "course.bag"
    _write_ros1(path, log)
    again = read_speed_log(path)
    assert again.odom_time.size == log.odom_time.size
    assert np.allclose(again.command, log.command)


def test_bad_logs_give_a_clear_error(tmp_path: Path) -> None:
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    truncated = tmp_path / "cut.mcap"
    from f110nav.logs.recorder import DriveRecorder

    with DriveRecorder(tmp_path / "full.mcap") as rec:
        run_excitation(load_car("ut-automata"), observer=rec)
    truncated.write_bytes((tmp_path / "full.mcap").read_bytes()[:5000])
    wrong = tmp_path / "wrong.csv"
    wrong.write_text("time,speed\n0,1\n")
    for path in (empty, truncated, wrong, tmp_path / "missing.mcap"):
        with pytest.raises(LogError) as info:
            read_speed_log(path)
        assert str(path.name) in str(info.value)
    # end to end: one line, exit code 2, no traceback
    out = subprocess.run(
        [sys.executable, "-m", "f110nav.cli", "identify", str(truncated)], capture_output=True, text=True, check=False
    )
    assert out.returncode == 2 and len(out.stderr.strip().splitlines()) == 1 and "Traceback" not in out.stderr


def test_excite_simulate_identify_drive_end_to_end(tmp_path: Path) -> None:
    def cli(*args: str) -> str:
        done = subprocess.run(
            [sys.executable, "-m", "f110nav.cli", *args], capture_output=True, text=True, check=True, cwd=tmp_path
        )
        return done.stdout

    cli("excite", "--out", "m.csv", "--simulate", "ex.mcap", "--car", "real-car")
    assert (tmp_path / "m.csv").read_text().startswith("t,cmd_velocity\n")
    report = cli("identify", "ex.mcap", "--out", "car.toml", "--plot", "fit.png")
    assert "170.0 ms" in report  # the real-car preset's 85 + 85 ms
    profile = load_car(tmp_path / "car.toml")
    assert profile.latency.total == pytest.approx(0.17, abs=1e-3)
    assert (tmp_path / "fit.png").read_bytes()[:4] == b"\x89PNG"
    cli("drive", "2", "--car", "car.toml", "--no-plot", "--json")


def test_replay_of_a_ros1_bag_a_ros2_bag_and_a_csv(tmp_path: Path) -> None:
    """`f110nav replay` on logs written by rosbags (and a CSV) of a drive by the course's seed."""
    seed_log = tmp_path / "seed.mcap"
    drive = [sys.executable, "-m", "f110nav.cli", "drive", "2", "--controller", "seed-1.1"]
    subprocess.run([*drive, "--record", str(seed_log), "--no-plot"], check=True, capture_output=True)
    log = read_speed_log(seed_log)
    _write_ros2(tmp_path / "ros2", StoragePlugin.SQLITE3, log)
    _write_ros1(tmp_path / "course.bag", log)
    csv_path = tmp_path / "drive.csv"
    in_force = np.searchsorted(log.command_time, log.odom_time, side="right") - 1
    sent = log.command[np.maximum(in_force, 0)]  # the command in force at each odometry message
    assert log.odom_xy is not None
    yaw = float(np.arctan2(*(log.odom_xy[-1] - log.odom_xy[0])[::-1]))  # a straight drive
    rows = [
        f"{t},{u},{x},{y},{yaw},{v}"
        for t, u, (x, y), v in zip(log.odom_time, sent, log.odom_xy, log.odom_speed, strict=True)
    ]
    csv_path.write_text("t,cmd_velocity,odom_x,odom_y,odom_theta,odom_speed\n" + "\n".join(rows) + "\n")
    for path in (seed_log, tmp_path / "ros2", tmp_path / "course.bag", csv_path):
        out = subprocess.run(
            [sys.executable, "-m", "f110nav.cli", "replay", str(path), "--goal", "2"],
            capture_output=True,
            text=True,
            check=False,
        )
        assert out.returncode == 0, (path, out.stderr)
        assert "rms (would - sent)" in out.stdout and "warning" not in out.stderr, (path, out.stderr)
