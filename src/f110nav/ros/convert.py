"""Message conversion between ROS 2 types and the core's plain values (no node logic)."""

from __future__ import annotations

import math
from typing import Any


def seconds_to_stamp(seconds: float, stamp: Any) -> Any:
    """Fill builtin_interfaces/Time `stamp` from seconds (floor to whole nanoseconds)."""
    total = math.floor(seconds * 1e9 + 0.5)
    stamp.sec, stamp.nanosec = divmod(total, 1_000_000_000)
    return stamp


def yaw_of(q: Any) -> float:
    """Yaw [rad] of a geometry_msgs/Quaternion."""
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def set_yaw(q: Any, yaw: float) -> Any:
    q.x, q.y, q.z, q.w = 0.0, 0.0, math.sin(0.5 * yaw), math.cos(0.5 * yaw)
    return q


def curvature_to_steering(curvature: float, wheelbase: float) -> float:
    """Ackermann (bicycle) steering angle [rad] for a curvature [1/m]: atan(L k)."""
    return math.atan(wheelbase * curvature)


def steering_to_curvature(steering_angle: float, wheelbase: float) -> float:
    """Curvature [1/m] of a steering angle [rad]: tan(delta) / L."""
    return math.tan(steering_angle) / wheelbase
