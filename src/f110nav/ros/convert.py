"""Message conversion between ROS 2 types and the core's plain values (no node logic)."""

from __future__ import annotations

import math
from typing import Any, NamedTuple


class Stamp(NamedTuple):
    """builtin_interfaces/Time, exactly (no float round trip)."""

    sec: int
    nanosec: int

    @property
    def seconds(self) -> float:
        return self.sec + 1e-9 * self.nanosec

    @classmethod
    def of_seconds(cls, seconds: float) -> Stamp:
        """Nearest whole nanosecond."""
        sec, nanosec = divmod(math.floor(seconds * 1e9 + 0.5), 1_000_000_000)
        return cls(sec, nanosec)


def seconds_to_stamp(seconds: float, stamp: Any) -> Any:
    """Fill builtin_interfaces/Time `stamp` from seconds (nearest whole nanosecond)."""
    stamp.sec, stamp.nanosec = Stamp.of_seconds(seconds)
    return stamp


def quaternion_yaw(x: float, y: float, z: float, w: float) -> float:
    """Yaw [rad] of the rotation (x, y, z, w)."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def yaw_of(q: Any) -> float:
    """Yaw [rad] of a geometry_msgs/Quaternion."""
    return quaternion_yaw(q.x, q.y, q.z, q.w)


def set_yaw(q: Any, yaw: float) -> Any:
    q.x, q.y, q.z, q.w = 0.0, 0.0, math.sin(0.5 * yaw), math.cos(0.5 * yaw)
    return q


def curvature_to_steering(curvature: float, wheelbase: float) -> float:
    """Ackermann (bicycle) steering angle [rad] for a curvature [1/m]: atan(L k)."""
    return math.atan(wheelbase * curvature)


def steering_to_curvature(steering_angle: float, wheelbase: float) -> float:
    """Curvature [1/m] of a steering angle [rad]: tan(delta) / L."""
    return math.tan(steering_angle) / wheelbase
