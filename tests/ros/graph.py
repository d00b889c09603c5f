"""Helpers for tests over a real ROS 2 graph (loopback only): `f110nav ros sim` / `ros nav` as OS
processes, and an observer node in the test process."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from typing import Any

import pytest

rclpy = pytest.importorskip("rclpy", reason="ROS 2 not installed: scripts/test.sh installs it (CI always has it)")
pytest.importorskip(
    "f110nav_msgs.msg", reason="interfaces not built: scripts/test.sh runs `f110nav ros build-interfaces`"
)

import amrl_msgs.msg  # noqa: E402
import f110nav_msgs.msg  # noqa: E402
from geometry_msgs.msg import PoseStamped  # noqa: E402

ENV = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "PYTHONUNBUFFERED": "1"}
assert ENV.get("ROS_DOMAIN_ID"), "tests/conftest.py gives every run its own domain"


def start(*args: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "f110nav.cli", "ros", *args],
        env=ENV,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


def stop(process: subprocess.Popen[str], sig: int = signal.SIGINT) -> str:
    if process.poll() is None:
        process.send_signal(sig)
        try:
            process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            process.kill()
    return process.stdout.read() if process.stdout else ""


class Observer:
    """Subscribes to what the nodes publish; spins until a condition holds."""

    def __init__(self) -> None:
        if not rclpy.ok():
            rclpy.init()
        self.node = rclpy.create_node(f"observer_{os.getpid()}")
        self.pose: tuple[float, float, float] | None = None
        self.status: Any = None
        self.drive: list[tuple[float, float, float]] = []  # (publish time [s], velocity, curvature)
        self.node.create_subscription(PoseStamped, "/sim/true_pose", self._on_pose, 10)
        self.node.create_subscription(f110nav_msgs.msg.NavStatus, "/nav/status", self._on_status, 10)
        self.node.create_subscription(
            amrl_msgs.msg.AckermannCurvatureDriveMsg, "/ackermann_curvature_drive", self._on_drive, 50
        )
        self.goal_pub = self.node.create_publisher(f110nav_msgs.msg.DriveGoal, "/nav/goal", 10)

    def _on_pose(self, msg: Any) -> None:
        q = msg.pose.orientation
        yaw = math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))
        self.pose = (msg.pose.position.x, msg.pose.position.y, yaw)

    def _on_status(self, msg: Any) -> None:
        self.status = msg

    def _on_drive(self, msg: Any) -> None:
        # The node's own publish time (system clock), so delays on this side do not count.
        sent = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
        self.drive.append((sent, msg.velocity, msg.curvature))

    def spin_until(self, condition: Callable[[], bool], timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            rclpy.spin_once(self.node, timeout_sec=0.02)
            if condition():
                return True
        return False

    def send_goal(self, distance: float, curvature: float = 0.0, *, timeout: float = 15.0) -> bool:
        """Publish a goal once matched, and again only if the node never showed it.

        A goal is relative to where the car is when it arrives, so it must not be repeated once
        received; volatile QoS can drop one sent right after matching, hence the wait and retry.
        """
        goal = f110nav_msgs.msg.DriveGoal(distance=distance, curvature=curvature)
        deadline = time.monotonic() + timeout
        if not self.spin_until(lambda: self.goal_pub.get_subscription_count() >= 1, timeout=timeout):
            return False
        self.spin_until(lambda: False, timeout=0.5)  # let matching settle both ways
        while time.monotonic() < deadline:
            self.goal_pub.publish(goal)
            if self.spin_until(lambda: self.status is not None and self.status.goal == distance, timeout=1.0):
                return True
        return False

    def travel(self, curvature: float) -> float:
        """True distance along the arc from the sim's start pose (world origin)."""
        assert self.pose is not None
        x, _, yaw = self.pose
        return x if curvature == 0.0 else yaw / curvature

    def close(self) -> None:
        self.node.destroy_node()


def parameter_client(observer: Observer, node: str = "f110nav_nav") -> Any:
    """A SetParameters client of `node` that has had an answer. A service can be "available"
    before its answers can reach the client (DDS matches the request and the response topics
    apart; on a loaded machine the first answer can be lost): an empty request, repeated until
    answered, before any that is tested."""
    from rcl_interfaces.srv import SetParameters

    client = observer.node.create_client(SetParameters, f"/{node}/set_parameters")
    assert client.wait_for_service(timeout_sec=15), f"/{node}/set_parameters never appeared"
    for _ in range(8):
        future = client.call_async(SetParameters.Request(parameters=[]))
        if observer.spin_until(future.done, timeout=2):
            return client
    raise AssertionError(f"/{node}/set_parameters never answered an empty request")
