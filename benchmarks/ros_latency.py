"""Odometry-in to command-out latency of the navigation node, over DDS on loopback.

Starts `f110nav ros nav` as its own process with trigger=odometry (one command per odometry
message), publishes a stream of odometry at 40 Hz and at 1 kHz from this process, and times
each drive command from the odometry it answers (with trigger=odometry the command's header
carries that odometry's stamp). This process spins an EventsExecutor between sends, so its own
receive path adds little. Loss counts odometry messages never answered, after both directions
matched (plus a warm-up).

    python benchmarks/ros_latency.py
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from typing import Any

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"  # never leave loopback
os.environ.setdefault("ROS_DOMAIN_ID", str(100 + os.getpid() % 100))

import amrl_msgs.msg
import numpy as np
import rclpy
from nav_msgs.msg import Odometry
from rclpy.experimental.events_executor import EventsExecutor
from rclpy.qos import qos_profile_sensor_data


def measure(executor: Any, pub: Any, received: dict[int, float], rate: float, count: int) -> tuple[list[float], int]:
    """Publish `count` odometry messages at `rate` [Hz]; latencies [s] of the answers, and losses."""
    sent: dict[int, float] = {}
    period = 1.0 / rate
    start = time.perf_counter()
    for i in range(count):
        target = start + i * period
        while (now := time.perf_counter()) < target:
            executor.spin_once(timeout_sec=min(target - now, 0.0005))
        msg = Odometry()
        stamp_ns = time.time_ns()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
        msg.pose.pose.orientation.w = 1.0
        sent[round(stamp_ns / 10_000)] = time.perf_counter()
        pub.publish(msg)
    settle = time.perf_counter() + 1.0
    while time.perf_counter() < settle:
        executor.spin_once(timeout_sec=0.01)
    # A stamp goes through float seconds in the node (~0.2 us error): allow the neighbour bin.
    answered = {k: next((received[j] for j in (k, k - 1, k + 1) if j in received), None) for k in sent}
    latencies = [r - sent[k] for k, r in answered.items() if r is not None]
    return latencies, len(sent) - len(latencies)


def main() -> None:
    nav = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "f110nav.cli",
            "ros",
            "nav",
            "--ros-args",
            "-p",
            "trigger:=odometry",
            "-p",
            "executor:=events",
            "-p",
            "odom_timeout:=10.0",
        ],
        env=os.environ.copy(),
    )
    rclpy.init()
    node = rclpy.create_node("latency_probe")
    received: dict[int, float] = {}

    def on_drive(msg: Any) -> None:
        # With trigger=odometry the command's header carries the stamp of the odometry it answers.
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        received.setdefault(round(stamp / 10_000), time.perf_counter())  # 10 us bins: float stamps

    pub = node.create_publisher(Odometry, "/odom", qos_profile_sensor_data)
    node.create_subscription(amrl_msgs.msg.AckermannCurvatureDriveMsg, "/ackermann_curvature_drive", on_drive, 1000)
    executor = EventsExecutor()
    executor.add_node(node)
    try:
        deadline = time.perf_counter() + 20
        while (pub.get_subscription_count() < 1 or node.count_publishers("/ackermann_curvature_drive") < 1) and (
            time.perf_counter() < deadline
        ):
            executor.spin_once(timeout_sec=0.05)
        measure(executor, pub, received, 40.0, 40)  # warm-up: both directions matched
        rows = []
        for rate, count in ((40.0, 400), (1000.0, 5000)):
            received.clear()
            latencies, lost = measure(executor, pub, received, rate, count)
            ms = np.array(latencies) * 1000
            rows.append((rate, count, np.percentile(ms, 50), np.percentile(ms, 99), ms.max(), lost))
        print("| odometry rate | messages | p50 [ms] | p99 [ms] | max [ms] | lost |")
        print("|---|---|---|---|---|---|")
        for rate, count, p50, p99, mx, lost in rows:
            print(f"| {rate:g} Hz | {count} | {p50:.3f} | {p99:.3f} | {mx:.3f} | {lost} |")
    finally:
        nav.send_signal(signal.SIGINT)
        nav.wait(timeout=10)
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
