"""ROS 2 adapters: the navigation node and the simulator node. Imports rclpy lazily.

Every process that starts DDS must keep discovery on loopback; `configure_environment` sets
ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST unless the caller chose otherwise.
"""

from __future__ import annotations

import os
from typing import Any


def configure_environment() -> None:
    """Loopback-only discovery by default (ROS_LOCALHOST_ONLY alone still multicasts)."""
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")


ODOMETRY_QUEUE = 50  # messages: 50 ms at 1 kHz, 1.25 s at 40 Hz


def odometry_qos() -> Any:
    """Best effort like `qos_profile_sensor_data` (matches every odometry driver), but a queue of
    ODOMETRY_QUEUE: a scheduling hiccup of a few milliseconds at 1 kHz loses no message (the
    estimator uses them all; sensor data's queue of 5 dropped some)."""
    from rclpy.qos import QoSProfile, qos_profile_sensor_data

    return QoSProfile(
        reliability=qos_profile_sensor_data.reliability,
        durability=qos_profile_sensor_data.durability,
        history=qos_profile_sensor_data.history,
        depth=ODOMETRY_QUEUE,
    )


def spin_until_signalled(node: Any, *, period: float = 0.05, events: bool = False) -> None:
    """Spin `node` until SIGINT/SIGTERM, then return (so the caller can still publish).

    `events`: rclpy's EventsExecutor (lower message latency, where this rclpy has it) instead of
    the SingleThreadedExecutor, which keeps fast timers (the simulator's 5 ms step) on time. The
    signal handler only sets a flag, checked between spins.
    """
    import signal

    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

    executor: Any = SingleThreadedExecutor()
    if events:
        try:
            from rclpy.experimental.events_executor import EventsExecutor

            executor = EventsExecutor()
        except ImportError:  # older rclpy
            pass
    executor.add_node(node)
    stop = {"requested": False}

    def request_stop(signum: int, frame: object) -> None:
        stop["requested"] = True

    signal.signal(signal.SIGINT, request_stop)
    signal.signal(signal.SIGTERM, request_stop)
    try:
        while not stop["requested"]:
            executor.spin_once(timeout_sec=period)
    except ExternalShutdownException:
        pass
    finally:
        executor.remove_node(node)
