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


def spin_until_signalled(node: Any, *, period: float = 0.05) -> None:
    """Spin `node` until SIGINT/SIGTERM, then return (so the caller can still publish).

    rclpy's EventsExecutor where this rclpy has it (lower latency), else the
    SingleThreadedExecutor; the signal handler only sets a flag, checked between spins.
    """
    import signal

    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

    try:
        from rclpy.experimental.events_executor import EventsExecutor

        executor: Any = EventsExecutor()
    except ImportError:  # older rclpy
        executor = SingleThreadedExecutor()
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
