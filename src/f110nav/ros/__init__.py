"""ROS 2 adapters: the navigation node and the simulator node. Imports rclpy lazily.

Every process that starts DDS must keep discovery on loopback; `configure_environment` sets
ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST unless the caller chose otherwise.
"""

from __future__ import annotations

import os


def configure_environment() -> None:
    """Loopback-only discovery by default (ROS_LOCALHOST_ONLY alone still multicasts)."""
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
