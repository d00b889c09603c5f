"""The navigation node stays safe at the worst moments, over a real DDS graph (loopback only):
a signal mid-drive, parameter changes mid-drive, stamps from a clock that disagrees, a second
odometry publisher."""

from __future__ import annotations

import itertools
import math
import random
import signal
import subprocess
import sys
import time
from functools import partial
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("rclpy", reason="ROS 2 not installed: scripts/test.sh installs it (CI always has it)")
pytest.importorskip("f110nav_msgs.msg", reason="interfaces not built: scripts/test.sh builds them")

from geometry_msgs.msg import PoseStamped
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters

from f110nav.ros.nav_node import AT_REST, STARTUP_ONLY, NavSettings
from f110nav.sim import load_car
from tests.ros.graph import ENV, Observer, parameter_client, start, stop

RATE = 40.0


def _sim(observer: Observer, *args: str) -> subprocess.Popen[str]:
    sim = start("sim", *args)
    assert observer.spin_until(lambda: observer.pose is not None, timeout=20), stop(sim)
    return sim


def _value(value: object) -> ParameterValue:
    if isinstance(value, bool):
        return ParameterValue(type=ParameterType.PARAMETER_BOOL, bool_value=value)
    if isinstance(value, int):
        return ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=value)
    if isinstance(value, float):
        return ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value)
    return ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=str(value))


class _Parameters:
    """Sets the node's parameters through its service, as `ros2 param set` does."""

    def __init__(self, observer: Observer) -> None:
        self.observer = observer
        self.client = parameter_client(observer)

    def set(self, **values: object) -> list[Any]:
        request = SetParameters.Request(parameters=[Parameter(name=k, value=_value(v)) for k, v in values.items()])
        future = self.client.call_async(request)
        assert self.observer.spin_until(future.done, timeout=5)
        return list(future.result().results)


def _exited(observer: Observer, process: subprocess.Popen[str]) -> bool:
    """Spin (taking every message) until `process` has exited, at most 10 s."""
    return observer.spin_until(lambda: process.poll() is not None, timeout=10)


def _in_phase(observer: Observer, phase: str) -> bool:
    return bool(observer.status.phase == phase)


def _cruising(observer: Observer) -> bool:
    """At the 1 m/s speed limit, as the node predicts, and not done."""
    return bool(abs(observer.status.predicted_speed) >= 0.95 and not observer.status.done)


def _x(observer: Observer) -> float:
    """The car's true x [m] now."""
    assert observer.pose is not None
    return observer.pose[0]


def _travel_since(observer: Observer, start_x: float) -> float:
    return _x(observer) - start_x


def test_a_signal_in_every_phase_of_a_drive_leaves_zero_as_the_last_command(observer: Observer) -> None:
    """SIGINT or SIGTERM while the 1 m/s drive speeds up, cruises (at a random moment) and brakes,
    three times each: the last command the car's DDS reader gets is exactly 0, and the car stops
    within 0.1 m of where it was when the signal went out. The moment is the node's own status
    at the signal (its phase; cruising: its predicted speed at the limit), so each is really hit."""
    rng = random.Random(12)
    sim = _sim(observer)
    nav: subprocess.Popen[str] | None = None
    hit: list[str] = []
    try:
        for trial, phase in enumerate(["accelerate", "cruise", "brake"] * 3):
            observer.status = None
            nav = start("nav", "--rate", str(RATE))
            direction = 1.0 if trial % 2 == 0 else -1.0  # back and forth: the car stays near the origin
            assert observer.send_goal(direction * 2.0), stop(nav)
            if phase == "cruise":  # at the 1 m/s limit (the law may brake or add a hair there: by speed)
                assert observer.spin_until(partial(_cruising, observer), timeout=10), (trial, phase)
                observer.spin_until(lambda: False, timeout=rng.uniform(0.0, 0.8))
                hit.append("cruise" if _cruising(observer) else observer.status.phase)
            else:
                assert observer.spin_until(partial(_in_phase, observer, phase), timeout=10), (trial, phase)
                hit.append(observer.status.phase)
            assert observer.status is not None and not observer.status.done
            observer.drive.clear()
            at_signal = _x(observer)
            signalled = time.time()
            nav.send_signal(signal.SIGINT if trial % 2 else signal.SIGTERM)
            assert _exited(observer, nav)
            observer.spin_until(lambda: False, timeout=0.4)  # the car's own stop, and late messages
            out = stop(nav)
            assert nav.returncode == 0, out
            assert observer.drive and observer.drive[-1][1] == 0.0, (trial, observer.drive[-3:])
            after = [(round(t - signalled, 3), round(v, 3)) for t, v, _ in observer.drive[-6:]]
            assert abs(_x(observer) - at_signal) <= 0.1, (trial, _x(observer) - at_signal, after, out[-800:])
    finally:
        if nav is not None:
            stop(nav)
        stop(sim)
    assert hit == ["accelerate", "cruise", "brake"] * 3, hit


def test_every_parameter_set_mid_drive_keeps_the_stop_on_the_goal(observer: Observer) -> None:
    """Every parameter set mid-drive to the value it has, then the live ones to new values: the
    stop lands within 1 mm of where an unchanged drive lands (within 2 mm of the goal: the node's
    own accuracy over DDS), no limit is exceeded, the start-up-only ones are refused by name,
    and the at-rest ones wait for the stop."""
    sim = _sim(observer)
    nav = start("nav", "--rate", str(RATE))
    try:
        params = _Parameters(observer)
        defaults = NavSettings.from_car(load_car("ut-automata"), control_rate=RATE)  # as the node runs
        start_x = _x(observer)  # at rest
        assert observer.send_goal(2.0)
        names = list(vars(defaults))
        for name in names:  # each to the value in force, spread over the drive
            results = params.set(**{name: getattr(defaults, name)})
            assert results[0].successful, (name, results[0].reason)
            observer.spin_until(lambda: False, timeout=0.04)
        assert observer.spin_until(lambda: observer.status.done, timeout=20)
        observer.spin_until(lambda: False, timeout=0.3)
        assert abs(2.0 - _travel_since(observer, start_x)) <= 2e-3
        # New values mid-drive: a lower speed limit and gentler limits, a faster control rate,
        # another tolerance and timeout, a quicker speed-loop model and a told latency.
        observer.drive.clear()
        start_x = _x(observer)
        assert observer.send_goal(-2.0)
        assert observer.spin_until(lambda: observer.status.phase == "cruise", timeout=10)
        changes: dict[str, object] = {
            "max_speed": 0.6, "max_accel": 3.0, "max_decel": 3.0, "control_rate": 50,
            "tolerance": 0.0008, "odom_timeout": 0.3, "speed_loop_accel": 10.0, "actuation_latency": 0.002,
            "wheelbase": 0.33, "max_curvature": 0.9,
        }  # fmt: skip
        lowered = math.inf
        for name, value in changes.items():
            results = params.set(**{name: value})
            assert results[0].successful, (name, results[0].reason)
            lowered = min(lowered, time.time())  # the node has the new speed limit once it answered
        for name in STARTUP_ONLY:
            results = params.set(**{name: "/elsewhere"})
            assert not results[0].successful and name in results[0].reason and "start-up" in results[0].reason
        for name in AT_REST:
            value = getattr(defaults, name)
            results = params.set(**{name: (not value) if isinstance(value, bool) else 1.0005})
            assert results[0].successful, (name, results[0].reason)
        assert observer.spin_until(lambda: observer.status.done, timeout=20)
        observer.spin_until(lambda: False, timeout=0.3)
        assert abs(-2.0 - _travel_since(observer, start_x)) <= 2e-3  # odometry_scale waited for the stop
        speeds = [v for _, v, _ in observer.drive]
        assert max(abs(v) for v in speeds) <= 1.0 + 1e-6  # the first limit, then the lower one
        # The first command from rest is the speed at the end of its hold at 4 m/s^2 (the hold:
        # the median of the last gaps between timer calls, a period give or take the timer's
        # lateness); the zero before it was sent at rest, so the time since it is no acceleration's.
        moving = next(k for k, v in enumerate(speeds) if v != 0.0)
        assert abs(speeds[moving]) <= 4.0 / RATE * 1.05, observer.drive[max(moving - 3, 0) : moving + 2]
        # From there command to command no faster than the higher of the two limits (4 m/s^2),
        # over the time between them (the node's clock, in the header): the law plans each
        # target from the last over the time that passed, so an early call steps less.
        drive = observer.drive[moving:]
        rates = [abs(b[1] - a[1]) / (b[0] - a[0]) if b[0] > a[0] else 0.0 for a, b in itertools.pairwise(drive)]
        worst = max(range(len(rates)), key=rates.__getitem__)
        around = [(round(t - lowered, 4), round(v, 4)) for t, v, _ in drive[max(worst - 3, 0) : worst + 4]]
        assert rates[worst] <= 4.0 * 1.05, (rates[worst], around)  # times after the first change [s]
        assert abs(speeds[-1]) == 0.0
        # Down to the new limit at the new deceleration (3 m/s^2 over a 20 ms hold: 0.06 m/s a
        # call), give or take two calls. Counted in the node's calls, not in seconds: each call
        # steps down by one hold's deceleration, and a node busy answering the other 18 parameter
        # sets calls late (CI: 0.6 m/s reached 0.20 s after the change, past the 0.18 s allowed).
        after = [(round(t - lowered, 4), v) for t, v, _ in observer.drive if t > lowered]
        calls = math.ceil(0.4 / (3.0 / 50)) + 2
        assert all(abs(v) <= 0.6 + 1e-6 for _, v in after[calls:]), after[: calls + 4]  # float32 on the wire
    finally:
        print("the nav node's last status:", observer.status)  # shown with a failure
        print("the nav node printed:\n" + stop(nav))
        stop(sim)


def test_a_wrong_type_for_any_parameter_is_refused_naming_it_and_its_range(observer: Observer) -> None:
    sim = _sim(observer)
    nav = start("nav", "--rate", str(RATE))
    try:
        params = _Parameters(observer)
        for name, value in vars(NavSettings()).items():
            wrong: object = "fast" if isinstance(value, float) else (3 if isinstance(value, (bool, str)) else None)
            results = params.set(**{name: wrong})
            assert not results[0].successful, name
            reason = results[0].reason
            assert reason.startswith(name + " must be "), reason
            if isinstance(value, float):
                assert " in [" in reason or " in (" in reason, reason  # the range
            elif isinstance(value, bool):
                assert "true or false" in reason, reason
        assert params.set(max_speed=2)[0].successful  # an integer is a number
        assert params.set(max_speed=-1.0)[0].reason == "max_speed must be a finite number in (0, inf) m/s, got -1.0"
    finally:
        stop(nav)
        stop(sim)


def _profile(tmp_path: Path, faults: str) -> str:
    path = tmp_path / "car.toml"
    path.write_text(f'name = "faulty"\n[faults]\n{faults}\n', encoding="utf-8")
    return str(path)


def _warnings(output: str, text: str) -> int:
    return sum(1 for line in output.splitlines() if text in line)


def test_one_future_stamp_is_refused_once_and_the_drive_goes_on(observer: Observer, tmp_path: Path) -> None:
    sim = _sim(observer, "--car", _profile(tmp_path, "bad_stamp_time = 1.5\nbad_stamp_offset = 1000.0"))
    nav = start("nav", "--rate", str(RATE))
    try:
        start_x = _x(observer)
        assert observer.send_goal(3.0)
        assert observer.spin_until(lambda: observer.status.done, timeout=20)
        observer.spin_until(lambda: False, timeout=0.3)
        assert abs(3.0 - _travel_since(observer, start_x)) <= 2e-3
        assert max(v for _, v, _ in observer.drive) <= 1.0 + 1e-6
    finally:
        out = stop(nav)
        stop(sim)
    assert _warnings(out, "ahead of the controller's clock") <= 1, out


@pytest.mark.parametrize("skew", [5.0, -5.0])
def test_a_car_clock_5_s_off_never_moves_the_car(observer: Observer, tmp_path: Path, skew: float) -> None:
    """Stamps 5 s ahead are refused (the node's clock says they cannot be), 5 s behind are
    stale: either way every command is 0, with one warning line for the cause and one for the stop."""
    sim = _sim(observer, "--car", _profile(tmp_path, f"clock_offset = {skew}"))
    nav = start("nav", "--rate", str(RATE))
    try:
        x0 = _x(observer)
        assert observer.send_goal(2.0)
        # The node has heard the car (on a loaded machine DDS can take seconds to match the two):
        # refused as future-stamped, or stale.
        if skew > 0:
            heard = observer.spin_until(lambda: observer.status.rejected_odometry > 0, timeout=15)
        else:
            heard = observer.spin_until(lambda: observer.status.phase == "stale", timeout=15)
        assert heard, observer.status
        observer.spin_until(lambda: False, timeout=2.0)
        assert observer.drive and all(v == 0.0 for _, v, _ in observer.drive)
        assert abs(_x(observer) - x0) <= 1e-6
        assert observer.status.phase in ("stale", "no_odometry")
    finally:
        out = stop(nav)
        stop(sim)
    assert _warnings(out, "commanding 0") == 1, out
    if skew > 0:
        assert _warnings(out, "ahead of the controller's clock") == 1, out


def test_a_second_odometry_publisher_is_ignored_by_name(observer: Observer) -> None:
    """Another simulator starts publishing /odom mid-drive (its car elsewhere in its odometry
    frame): the node keeps following the first, says so once naming the second, and stops on
    the goal as the first car's true pose shows."""
    sim = _sim(observer)
    nav = start("nav", "--rate", str(RATE))
    other = None
    try:
        start_x = _x(observer)
        assert observer.send_goal(5.0)
        remaps = ("-r", "__node:=other_sim", "-r", "/sim/true_pose:=/other/pose")
        other = start("sim", "--seed", "7", "--ros-args", *remaps)
        other_pose: list[object] = []
        observer.node.create_subscription(PoseStamped, "/other/pose", other_pose.append, 10)
        assert observer.spin_until(lambda: bool(other_pose), timeout=20)
        assert not observer.status.done  # the second publisher is there mid-drive
        assert observer.spin_until(lambda: observer.status.done, timeout=30)
        observer.spin_until(lambda: False, timeout=0.3)
        assert abs(5.0 - _travel_since(observer, start_x)) <= 2e-3
        assert observer.status.rejected_odometry == 0
    finally:
        out = stop(nav)
        print("the nav node's last status:", observer.status)  # shown with a failure
        print("the nav node printed:\n" + out)
        if other is not None:
            stop(other)
        stop(sim)
    lines = [line for line in out.splitlines() if "has another publisher" in line]
    assert len(lines) == 1 and "other_sim" in lines[0], out


@pytest.mark.parametrize(
    ("parameter", "message"),
    [
        ("max_speed:=-1.0", "parameter max_speed must be a finite number in (0, inf) m/s, got -1.0"),
        ("control_rate:=nan", "parameter control_rate must be a finite number in (0, 1000] Hz, got nan"),
        ("wheelbase:=-0.3", "parameter wheelbase must be a finite number in (0, 10] m, got -0.3"),
        ("trigger:=sometimes", "parameter trigger must be timer or odometry, got 'sometimes'"),
        ("estimator:=3", "parameter estimator must be true or false, got 3"),
        ("max_sped:=2.0", "parameter max_sped must be one the node declares (did you mean max_speed?), got 2.0"),
    ],
)
def test_a_bad_start_up_parameter_is_one_line_and_exit_2(parameter: str, message: str) -> None:
    done = subprocess.run(
        [sys.executable, "-m", "f110nav.cli", "ros", "nav", "--ros-args", "-p", parameter],
        env=ENV, capture_output=True, text=True, timeout=60, check=False,
    )  # fmt: skip
    assert done.returncode == 2, done.stdout + done.stderr
    assert done.stderr.strip().splitlines() == [f"error: {message}"], done.stderr
