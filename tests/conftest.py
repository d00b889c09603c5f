"""Test-wide settings: headless plotting, and loopback-only DDS for any ROS 2 test."""

from __future__ import annotations

import os

os.environ.setdefault("MPLBACKEND", "Agg")
# Every process a test starts inherits these: DDS discovery and traffic stay on loopback, and a
# per-run domain keeps parallel runs on one machine apart.
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", str(10 + os.getpid() % 200))
