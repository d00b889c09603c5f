"""ROS 2 adapters: the navigation node, the simulator node and the pip-only tools. Imports rclpy lazily.

Every process that starts DDS must keep discovery on loopback; `configure_environment` sets
ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST unless the caller chose otherwise, and binds Fast DDS to
the loopback interface (local mode, the default) unless the caller asked for the network.
"""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Any

#: The Fast DDS profile of local mode: one UDPv4 transport restricted to 127.0.0.1.
LOOPBACK_PROFILE = Path(__file__).resolve().with_name("fastdds_localhost.xml")
#: Where Fast DDS 3.x (Kilted, the pip wheels) and 2.x (Humble, Iron, Jazzy) look for a profile file.
PROFILE_VARIABLES = ("FASTDDS_DEFAULT_PROFILES_FILE", "FASTRTPS_DEFAULT_PROFILES_FILE")
#: Distros whose Fast DDS (2.x) reads only FASTRTPS_DEFAULT_PROFILES_FILE (3.x warns that it is deprecated).
_FASTDDS_2_DISTROS = ("humble", "iron", "jazzy")
#: `--network` as an environment variable (inherited by what the process starts).
NETWORK_VARIABLE = "F110NAV_NETWORK"


def configure_environment(*, network: bool | None = None) -> bool:
    """Set up DDS before rclpy starts; returns True for network mode.

    Local mode (the default): ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST unless already set (plain
    ROS_LOCALHOST_ONLY still multicasts), and Fast DDS's default profile file is the loopback
    profile, so no socket it receives on is bound to another interface - unless you set your own
    profile file (FASTDDS_DEFAULT_PROFILES_FILE or FASTRTPS_DEFAULT_PROFILES_FILE), which is left
    alone. Network mode (`network=True`, or F110NAV_NETWORK=1): Fast DDS's own transports on
    every interface, and discovery range SUBNET unless ROS_AUTOMATIC_DISCOVERY_RANGE is already
    set. `network=None` keeps what this process (or its parent) chose.
    """
    if network is None:
        network = os.environ.get(NETWORK_VARIABLE) == "1"
    own = str(LOOPBACK_PROFILE)
    if network:
        os.environ[NETWORK_VARIABLE] = "1"
        for variable in PROFILE_VARIABLES:
            if os.environ.get(variable) == own:  # inherited from a local-mode parent, not chosen
                del os.environ[variable]
        os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "SUBNET")
        return True
    if not any(os.environ.get(variable) for variable in PROFILE_VARIABLES):
        os.environ["FASTDDS_DEFAULT_PROFILES_FILE"] = own
        if os.environ.get("ROS_DISTRO", "").lower() in _FASTDDS_2_DISTROS:
            os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] = own
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    return False


def startup_error(error: BaseException) -> str:
    """rclpy's multi-line startup error (RCLError) as one line, with a hint for DDS-Security."""
    text = " ".join(part.strip() for part in str(error).splitlines() if part.strip())
    text = re.sub(r",? at /[^,]*:\d+", "", text)  # the C sources' file:line trail
    if "security" in text.lower() and os.environ.get("ROS_SECURITY_ENABLE", "").lower() == "true":
        text += (
            " (ROS_SECURITY_ENABLE=true, but rmw_fastrtps from pip is built without DDS-Security;"
            " unset it, or use a ROS 2 distro built with security)"
        )
    return f"DDS could not start: {text}"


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


def new_executor(*, events: bool) -> Any:
    """rclpy's EventsExecutor (`events`, where this rclpy has it: a C++ event queue, no wait set
    rebuilt per message) or its SingleThreadedExecutor."""
    if events:
        try:
            from rclpy.experimental.events_executor import EventsExecutor

            return EventsExecutor()
        except ImportError:  # older rclpy
            pass
    from rclpy.executors import SingleThreadedExecutor

    return SingleThreadedExecutor()


def spin_until_signalled(node: Any, *, period: float = 0.05, events: bool = False) -> None:
    """Spin `node` until SIGINT/SIGTERM, then return (so the caller can still publish).

    `events`: rclpy's EventsExecutor (lower message latency, where this rclpy has it) instead of
    the SingleThreadedExecutor, which keeps fast timers (the simulator's 5 ms step) on time. The
    signal handler only sets a flag, checked between spins.
    """
    import signal

    from rclpy.executors import ExternalShutdownException

    executor = new_executor(events=events)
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
