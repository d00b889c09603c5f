"""The pip-only tools over a real DDS graph (loopback only): `f110nav ros sim` and `f110nav ros nav`
as OS processes, driven by the real `f110nav ros goal|status|param` commands, each its own process.
This process only watches the simulator's true pose."""

from __future__ import annotations

import itertools
import json
import math
import os
import selectors
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from typing import Any

import pytest

rclpy = pytest.importorskip("rclpy", reason="ROS 2 not installed: scripts/test.sh installs it (CI always has it)")
f110nav_msgs = pytest.importorskip(
    "f110nav_msgs.msg", reason="interfaces not built: scripts/test.sh runs `f110nav ros build-interfaces`"
)

from geometry_msgs.msg import PoseStamped  # noqa: E402

from f110nav.ros.tools import change_key  # noqa: E402

ENV = {**os.environ, "PYTHONUNBUFFERED": "1"}
assert ENV["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST" and ENV.get("ROS_DOMAIN_ID"), "see tests/conftest.py"
ROS = [sys.executable, "-m", "f110nav.cli", "ros"]


def tool(*args: str, timeout: float = 60.0) -> subprocess.CompletedProcess[str]:
    """Run one `f110nav ros ...` command to its end."""
    return subprocess.run([*ROS, *args], env=ENV, capture_output=True, text=True, timeout=timeout, check=False)


def start(*args: str) -> subprocess.Popen[str]:
    return subprocess.Popen([*ROS, *args], env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def first_line(process: subprocess.Popen[str], timeout: float = 30.0) -> str:
    """The first line a process prints (a status watcher prints once it hears the node)."""
    assert process.stdout is not None
    with selectors.DefaultSelector() as selector:
        selector.register(process.stdout, selectors.EVENT_READ)
        assert selector.select(timeout), f"nothing printed within {timeout:g} s"
    return process.stdout.readline()


def stop(process: subprocess.Popen[str], sig: int = signal.SIGINT) -> tuple[str, str]:
    """Signal a process this test started (by its pid), wait for it; its stdout and stderr."""
    if process.poll() is None:
        process.send_signal(sig)
    try:
        out, err = process.communicate(timeout=15)
    except subprocess.TimeoutExpired:
        process.kill()
        out, err = process.communicate()
    return out, err


class Pose:
    """The simulator's true pose (world frame), as the car really is."""

    def __init__(self) -> None:
        if not rclpy.ok():
            rclpy.init()
        self.node = rclpy.create_node(f"tools_test_{os.getpid()}")
        self.pose: tuple[float, float, float] | None = None
        self.node.create_subscription(PoseStamped, "/sim/true_pose", self._on_pose, 10)

    def _on_pose(self, msg: Any) -> None:
        q = msg.pose.orientation
        yaw = math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))
        self.pose = (msg.pose.position.x, msg.pose.position.y, yaw)

    def now(self, settle: float = 0.3) -> tuple[float, float, float]:
        """The pose after spinning `settle` seconds (the newest one then)."""
        deadline = time.monotonic() + settle
        while time.monotonic() < deadline or self.pose is None:
            rclpy.spin_once(self.node, timeout_sec=0.02)
            assert time.monotonic() < deadline + 20, "no /sim/true_pose"
        return self.pose

    def close(self) -> None:
        self.node.destroy_node()


@pytest.fixture(scope="module")
def graph() -> Iterator[Pose]:
    """A simulator and a navigation node (40 Hz), ready: the node answers a parameter request."""
    sim = start("sim")
    nav = start("nav", "--rate", "40")
    pose = Pose()
    try:
        ready = tool("param", "max_speed", "--timeout", "30")
        assert ready.returncode == 0, ready.stderr + stop(nav)[1] + stop(sim)[1]
        pose.now()
        yield pose
    finally:
        pose.close()
        stop(nav)
        stop(sim)


def travelled(before: tuple[float, float, float], after: tuple[float, float, float]) -> float:
    """Signed distance along the heading of `before` (straight goals)."""
    return (after[0] - before[0]) * math.cos(before[2]) + (after[1] - before[1]) * math.sin(before[2])


def test_goal_wait_drives_the_car_and_status_prints_each_change_once(graph: Pose) -> None:
    text = start("status", "--timeout", "60")
    as_json = start("status", "--json", "--timeout", "60")
    heard = first_line(text), first_line(as_json)  # both watchers hear the node: nothing is missed now
    before = graph.now()
    done = tool("goal", "1.2", "--wait")
    after = graph.now(0.5)
    out, err = stop(text)
    json_out, json_err = stop(as_json)
    out, json_out = heard[0] + out, heard[1] + json_out

    assert done.returncode == 0, done.stderr
    lines = done.stdout.strip().splitlines()
    assert lines[0] == "goal +1.200 m, curvature +0.000 1/m delivered on /nav/goal (to /f110nav_nav)"
    assert " done " in lines[-1] and "goal +1.200 m" in lines[-1]
    assert abs(travelled(before, after) - 1.2) <= 2e-3  # the car really drove there

    # SIGINT ends a watcher cleanly; one line per change, never the same status twice in a row.
    assert "Traceback" not in err + json_err and not err.strip()
    records = [json.loads(line) for line in json_out.strip().splitlines()]
    fields = set(f110nav_msgs.NavStatus.get_fields_and_field_types()) - {"header"}
    assert records and all(set(r) == fields | {"stamp", "frame_id"} for r in records)
    ours = [r for r in records if r["goal"] == 1.2]
    phases = [r["phase"] for r in ours]
    assert {"accelerate", "cruise", "brake", "done"} <= set(phases) and phases[-1] == "done"
    keys = [change_key(_Msg(r)) for r in records]
    assert all(a != b for a, b in itertools.pairwise(keys))
    text_lines = [line for line in out.strip().splitlines() if "goal +1.200 m" in line]
    assert [line.split()[1] for line in text_lines] == phases  # the same changes, as text


class _Msg:
    """A JSON status record seen as a message (for `change_key`)."""

    def __init__(self, record: dict[str, Any]) -> None:
        self.phase, self.done, self.reason = record["phase"], record["done"], record["reason"]


def test_goal_is_checked_against_the_nodes_turning_limit_and_needs_a_subscriber(graph: Pose) -> None:
    sharp = tool("goal", "1", "--curvature", "50")
    assert sharp.returncode == 2 and not sharp.stdout
    assert sharp.stderr.strip() == (
        "error: --curvature must be a finite number in [-1.02041, 1.02041] 1/m (max_curvature of /f110nav_nav),"
        " got 50.0"
    )
    nowhere = tool("goal", "1", "--topic", "/nowhere", "--timeout", "1")
    assert nowhere.returncode == 1
    assert nowhere.stderr.startswith("error: no subscriber on /nowhere within 1 s")
    assert len(nowhere.stderr.strip().splitlines()) == 1


def test_goal_wait_interrupted_leaves_the_goal_with_the_node(graph: Pose) -> None:
    waiting = start("goal", "-2.0", "--wait")
    assert waiting.stdout is not None
    assert "delivered" in waiting.stdout.readline()
    time.sleep(0.3)
    _, err = stop(waiting)
    assert waiting.returncode == 130 and "Traceback" not in err
    assert err.strip() == "error: interrupted by SIGINT: the node still drives to the goal"
    assert tool("goal", "0", "--wait").returncode == 0  # replaced: the car stops where it is now


def test_param_gets_sets_and_shows_the_nodes_refusal(graph: Pose) -> None:
    assert tool("param", "max_speed").stdout == "max_speed = 1.0 (double)\n"
    changed = tool("param", "max_speed", "0.8")
    assert changed.returncode == 0 and changed.stdout == "max_speed = 0.8 (was 1.0)\n"
    assert tool("param", "max_speed").stdout == "max_speed = 0.8 (double)\n"
    # Refused by the node's own validation: its reason, one line, exit code 1, old value kept.
    refused = tool("param", "max_speed", "-1")
    assert refused.returncode == 1 and not refused.stdout
    assert refused.stderr.startswith("error: /f110nav_nav refused max_speed = -1: ")
    assert "max_speed" in refused.stderr.split(": ", 2)[2] and "(0, inf)" in refused.stderr
    assert len(refused.stderr.strip().splitlines()) == 1
    assert tool("param", "max_speed").stdout == "max_speed = 0.8 (double)\n"
    wrong_type = tool("param", "max_speed", "fast")
    assert wrong_type.returncode == 1 and "max_speed" in wrong_type.stderr
    # An integer for a double parameter goes as a double (ros2 param set would be refused).
    assert tool("param", "max_speed", "1").stdout == "max_speed = 1.0 (was 0.8)\n"
    assert tool("param", "adapt").stdout == "adapt = true (bool)\n"
    missing = tool("param", "no_such_parameter")
    assert missing.returncode == 1 and missing.stderr == "error: /f110nav_nav has no parameter 'no_such_parameter'\n"


def test_param_of_an_unknown_node_fails_after_its_timeout() -> None:
    began = time.monotonic()
    result = tool("param", "max_speed", "2", "--node", "nobody", "--timeout", "2")
    assert result.returncode == 1 and time.monotonic() - began < 10
    assert result.stderr.startswith("error: no node /nobody answers parameter requests within 2 s")
    assert len(result.stderr.strip().splitlines()) == 1


def test_bad_arguments_are_one_line_before_any_dds() -> None:
    for args, message in [
        (("goal", "nan"), "DISTANCE must be a finite number in [-10000, 10000] m, got nan"),
        (("goal", "20000"), "DISTANCE must be a finite number in [-10000, 10000] m, got 20000.0"),
        (("goal", "1", "--curvature", "inf"), "--curvature must be a finite number in (-inf, inf) 1/m, got inf"),
        (("goal", "1", "--timeout", "0"), "--timeout must be a finite number in (0, inf) s, got 0.0"),
        (("status", "--count", "0"), "--count must be an integer >= 1, got 0"),
        (("status", "--timeout", "-1"), "--timeout must be a finite number in (0, inf) s, got -1.0"),
        (
            ("param", "max_speed", "--tmeout", "3"),
            "f110nav ros param: no such option --tmeout: did you mean --timeout?",
        ),
    ]:
        began = time.monotonic()
        result = tool(*args)
        assert (result.returncode, result.stdout, result.stderr) == (2, "", f"error: {message}\n"), args
        assert time.monotonic() - began < 2.0, args  # issue 14's bound on a refusal


def test_status_with_no_node_ends_after_its_timeout_and_ctrl_c_is_clean() -> None:
    lonely = tool("status", "--topic", "/nobody/status", "--timeout", "1")
    assert lonely.returncode == 1
    assert lonely.stderr.startswith("error: no status on /nobody/status within 1 s")
    watcher = start("status", "--topic", "/nobody/status")
    time.sleep(2.0)
    out, err = stop(watcher)
    assert watcher.returncode == 0 and not out and not err
