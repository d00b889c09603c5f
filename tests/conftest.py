"""Test-wide settings: headless plotting, and loopback-only DDS for any ROS 2 test."""

from __future__ import annotations

import os

from f110nav.ros import PROFILE_VARIABLES, configure_environment

os.environ.setdefault("MPLBACKEND", "Agg")
# Every process a test starts inherits these: DDS discovery and traffic stay on loopback, and a
# per-run domain keeps parallel runs on one machine apart.
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", str(10 + os.getpid() % 200))
# Local mode (Fast DDS bound to 127.0.0.1, f110nav's profile) for this process and all it starts,
# whatever the shell had.
for variable in ("F110NAV_NETWORK", *PROFILE_VARIABLES):
    os.environ.pop(variable, None)
configure_environment(network=False)
