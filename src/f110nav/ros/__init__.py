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
