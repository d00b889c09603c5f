"""A real ROS 2 graph over DDS (loopback only): `f110nav ros sim` and `f110nav ros nav` as two OS
processes, observed by a third node in this test process."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("rclpy", reason="ROS 2 not installed: scripts/test.sh installs it (CI always has it)")
pytest.importorskip("f110nav_msgs.msg", reason="interfaces not built: scripts/test.sh builds them")

import amrl_msgs.msg
import f110nav_msgs.msg

from tests.ros.graph import ENV, Observer, parameter_client, start, stop


def seconds_to_zero_after_killing(observer: Observer, sim: subprocess.Popen[str]) -> float:
    """Drive off, SIGKILL the odometry source mid-drive; how long until the node commands 0 [s]."""
    assert observer.send_goal(2.0)
    assert observer.spin_until(lambda: bool(observer.drive) and observer.drive[-1][1] > 0.5, timeout=10)
    killed = time.time()
    stop(sim, signal.SIGKILL)
    zero = observer.spin_until(lambda: observer.drive[-1][1] == 0.0, timeout=2)
    assert zero, f"no zero command 2 s after the odometry source died; the last: {observer.drive[-3:]}"
    return next(t for t, v, _ in observer.drive if t >= killed and v == 0.0) - killed


def drive_once(observer: Observer, distance: float, curvature: float) -> float:
    sim = start("sim")
    assert observer.spin_until(lambda: observer.pose is not None, timeout=20), stop(sim)
    nav = start("nav", "--goal", str(distance), "--curvature", str(curvature), "--rate", "40")
    try:
        done = observer.spin_until(lambda: observer.status is not None and observer.status.done, timeout=30)
        assert done, stop(nav) + stop(sim)
        observer.spin_until(lambda: False, timeout=0.3)
        return distance - observer.travel(curvature)
    finally:
        stop(nav)
        stop(sim)


def test_drives_two_metres_over_dds_and_stops_within_2_mm(observer: Observer) -> None:
    assert abs(drive_once(observer, 2.0, 0.0)) <= 2e-3


def test_drives_backwards_on_an_arc(observer: Observer) -> None:
    assert abs(drive_once(observer, -1.0, 0.5)) <= 2e-3


def test_goal_changed_mid_drive_stale_odometry_and_sigint(observer: Observer) -> None:
    sim = start("sim")
    assert observer.spin_until(lambda: observer.pose is not None, timeout=20), stop(sim)
    nav = start("nav", "--rate", "40")
    try:
        # The first goal by topic too: once it is honoured both directions have matched, so the
        # change below is not raced by DDS discovery (which can take seconds here).
        assert observer.send_goal(3.0)
        assert observer.spin_until(lambda: observer.pose is not None and observer.pose[0] > 0.3, timeout=20)
        assert observer.send_goal(0.3)
        assert observer.spin_until(lambda: observer.status.done, timeout=20)
        assert observer.pose is not None and observer.pose[0] < 2.0  # the 3 m goal was replaced
        # Odometry source dies while driving: the command must be 0 within 0.3 s.
        assert seconds_to_zero_after_killing(observer, sim) <= 0.3
        # SIGINT: the node publishes a zero command before it exits.
        observer.drive.clear()
        nav.send_signal(signal.SIGINT)
        # Keep taking messages while it exits (once, waiting without spinning, none arrived: unread
        # samples of a writer whose process has ended seem to be lost with its shared memory).
        assert observer.spin_until(lambda: nav.poll() is not None, timeout=10) and nav.returncode == 0
        observer.spin_until(lambda: False, timeout=0.5)
        assert observer.drive and observer.drive[-1][1] == 0.0
    except AssertionError:
        print("the nav node printed:\n" + stop(nav))  # shown with the failure
        raise
    finally:
        stop(nav)
        stop(sim)


def test_odometry_triggered_node_answers_each_message_and_still_stops_safely(observer: Observer) -> None:
    """trigger:=odometry with the EventsExecutor, pinned to one CPU (the low-latency setup of
    benchmarks/ros_latency.py): every command carries the stamp of the odometry it answers, the
    drive is as exact, and the watchdog timer still commands 0 once odometry stops."""
    from nav_msgs.msg import Odometry
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    odometry: set[tuple[int, int]] = set()
    answers: list[tuple[tuple[int, int], float]] = []
    deep = QoSProfile(depth=500, reliability=ReliabilityPolicy.BEST_EFFORT)  # this busy observer must not drop
    observer.node.create_subscription(
        Odometry, "/odom", lambda m: odometry.add((m.header.stamp.sec, m.header.stamp.nanosec)), deep
    )
    observer.node.create_subscription(
        amrl_msgs.msg.AckermannCurvatureDriveMsg, "/ackermann_curvature_drive",
        lambda m: answers.append(((m.header.stamp.sec, m.header.stamp.nanosec), m.velocity)), 500,
    )  # fmt: skip
    sim = start("sim")
    assert observer.spin_until(lambda: observer.pose is not None, timeout=20), stop(sim)
    cpu = max(os.sched_getaffinity(0))
    nav = start(
        "nav", "--rate", "40", "--cpu", str(cpu), "--ros-args", "-p", "trigger:=odometry", "-p", "executor:=events"
    )
    try:
        assert observer.send_goal(1.5)  # once matched both ways: from here on nothing is missed
        threads = list(Path(f"/proc/{nav.pid}/task").iterdir())
        assert len(threads) > 3  # rclpy and DDS threads, all on the one CPU
        assert {os.sched_getaffinity(int(thread.name)) == {cpu} for thread in threads} == {True}
        answers.clear()
        assert observer.spin_until(lambda: observer.status.done, timeout=30)
        observer.spin_until(lambda: False, timeout=0.3)
        assert abs(1.5 - observer.travel(0.0)) <= 2e-3
        # Zero commands may come from the watchdog before odometry reaches the node; every
        # command that moves the car answers one odometry message.
        moving = [stamp for stamp, velocity in answers if velocity != 0.0]
        unanswered = [stamp for stamp in moving if stamp not in odometry]
        assert len(moving) > 40 and not unanswered, f"{len(unanswered)} of {len(moving)} answer no odometry"
        assert seconds_to_zero_after_killing(observer, sim) <= 0.3
    except AssertionError:
        print("the nav node printed:\n" + stop(nav))  # shown with the failure
        raise
    finally:
        stop(nav)
        stop(sim)


def test_bad_parameters_and_malformed_goals_are_rejected_while_driving(observer: Observer) -> None:
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters

    sim = start("sim")
    assert observer.spin_until(lambda: observer.pose is not None, timeout=20), stop(sim)
    nav = start("nav", "--goal", "1.0", "--rate", "40")
    try:
        client = parameter_client(observer)
        bad = Parameter(name="max_speed", value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=-1.0))
        future = client.call_async(SetParameters.Request(parameters=[bad]))
        assert observer.spin_until(future.done, timeout=5)
        result = future.result().results[0]
        assert not result.successful
        assert "max_speed" in result.reason and "(0, inf)" in result.reason
        assert observer.spin_until(lambda: observer.goal_pub.get_subscription_count() >= 1, timeout=10)
        observer.spin_until(lambda: False, timeout=0.3)  # matched both ways
        for _ in range(3):
            observer.goal_pub.publish(f110nav_msgs.msg.DriveGoal(distance=math.nan, curvature=0.0))
            observer.goal_pub.publish(f110nav_msgs.msg.DriveGoal(distance=1.0, curvature=50.0))
            observer.spin_until(lambda: False, timeout=0.1)
        assert observer.spin_until(lambda: observer.status is not None and observer.status.done, timeout=20)
        assert observer.status.goal == 1.0
        assert abs(1.0 - observer.travel(0.0)) <= 2e-3
        assert max(v for _, v, _ in observer.drive) <= 1.0 + 1e-6  # the old max_speed held
    finally:
        stop(nav)
        stop(sim)


def test_the_node_drives_the_manoeuvre_and_its_recording_identifies_the_car(tmp_path: Path, observer: Observer) -> None:
    from f110nav.logs.identify import identify
    from f110nav.logs.io import read_speed_log

    maneuver, log = tmp_path / "maneuver.csv", tmp_path / "ros.mcap"
    subprocess.run([sys.executable, "-m", "f110nav.cli", "excite", "--out", str(maneuver)], check=True, env=ENV)
    sim = start("sim")
    assert observer.spin_until(lambda: observer.pose is not None, timeout=20), stop(sim)
    nav = start("nav", "--maneuver", str(maneuver), "--record", str(log), "--rate", "20")
    try:
        # 10.8 s of manoeuvre; wait until the car has stopped at its end.
        assert observer.spin_until(lambda: observer.pose is not None and observer.pose[0] > 7.0, timeout=30)
        observer.spin_until(lambda: False, timeout=3.0)
    finally:
        stop(nav)
        stop(sim)
    result = identify(read_speed_log(log))
    assert result.speed_loop.kind == "rate_limited"  # the UT AUTOmata car slews at 9 m/s^2
    assert result.speed_loop.to_dict()["accel"] == pytest.approx(9.0, rel=0.1)
    assert result.dead_time < 0.03  # no latency in the car: only DDS and the 5 ms step


def test_the_nodes_recording_survives_sigterm_and_sigint_and_replays_bit_for_bit(
    tmp_path: Path, observer: Observer
) -> None:
    """`ros nav --record`: SIGTERM after a drive and SIGINT in the middle of one both close the
    file with its summary (mcap and rosbags read every message); replaying the first gives the
    node's commands bit for bit (same goal, odometry and command order as the node had)."""
    import json

    from tests.logs.helpers import cli, read_back

    sim = start("sim")
    assert observer.spin_until(lambda: observer.pose is not None, timeout=20), stop(sim)
    first, second = tmp_path / "first.mcap", tmp_path / "second.mcap"
    nav = start("nav", "--goal", "1.0", "--curvature", "0.5", "--rate", "40", "--record", str(first))
    try:
        assert observer.spin_until(lambda: observer.status is not None and observer.status.done, timeout=30)
        nav.send_signal(signal.SIGTERM)
        assert observer.spin_until(lambda: nav.poll() is not None, timeout=10) and nav.returncode == 0
        counts = read_back(first)
        assert counts["/odom"] > 40 and counts["/nav/goal"] == 1 and counts["/ackermann_curvature_drive"] > 20
        replayed = cli("replay", str(first), "--json")
        assert replayed.returncode == 0, replayed.stderr
        result = json.loads(replayed.stdout)
        assert (result["goal_m"], result["curvature_per_m"], result["settings"]) == (1.0, 0.5, "recording")
        assert result["identical"] == result["commands"] and result["last_phase"] == "done"
        observer.status = None
        nav = start("nav", "--rate", "40", "--record", str(second))
        assert observer.send_goal(3.0)
        assert observer.spin_until(lambda: observer.status.phase == "cruise", timeout=10)
        observer.spin_until(lambda: False, timeout=0.5)  # half a second of cruising: >= 20 odometry messages
        assert observer.status.phase == "cruise" and not observer.status.done
        nav.send_signal(signal.SIGINT)
        assert observer.spin_until(lambda: nav.poll() is not None, timeout=10) and nav.returncode == 0
        counts = read_back(second)
        assert counts["/odom"] > 20 and counts["/nav/goal"] == 1
    finally:
        stop(nav)
        stop(sim)
