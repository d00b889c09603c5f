"""The continuous-time optimum: the yardstick T* every drive is measured against.

From rest to rest over distance d with limits (v_max, a, b): accelerate at a, cruise at v_max,
brake at b. If d < v_max^2/(2a) + v_max^2/(2b) the cruise vanishes and the peak speed is
sqrt(2 d a b / (a + b)) (a triangular profile).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from f110nav.core.limits import MotionLimits


def stopping_distance(speed: float, decel: float) -> float:
    """Distance [m] to stop from `speed` [m/s] at constant `decel` [m/s^2]: v^2 / (2 b)."""
    return speed * speed / (2.0 * decel)


def peak_speed(distance: float, limits: MotionLimits) -> float:
    """Highest speed [m/s] of the time-optimal rest-to-rest profile over |distance|."""
    a, b = limits.max_accel, limits.max_decel
    return min(limits.max_speed, math.sqrt(2.0 * abs(distance) * a * b / (a + b)))


def optimal_time(distance: float, limits: MotionLimits) -> float:
    """T* [s]: the minimum time to travel |distance| [m] from rest to rest within the limits."""
    d = abs(distance)
    a, b = limits.max_accel, limits.max_decel
    v = peak_speed(d, limits)
    cruise = (d - stopping_distance(v, a) - stopping_distance(v, b)) / v if v > 0 else 0.0
    return v / a + max(cruise, 0.0) + v / b


def optimal_profile(
    times: NDArray[np.float64], distance: float, limits: MotionLimits, *, start: float = 0.0
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Position [m] and speed [m/s] of the time-optimal profile at `times` [s] (signed by distance)."""
    d = abs(distance)
    sign = 1.0 if distance >= 0 else -1.0
    a, b = limits.max_accel, limits.max_decel
    v = peak_speed(d, limits)
    t1 = v / a
    t3 = optimal_time(d, limits)
    t2 = t3 - v / b
    t = np.clip(np.asarray(times, dtype=float) - start, 0.0, t3)
    speed = np.where(t < t1, a * t, np.where(t < t2, v, v - b * (t - t2)))
    pos_accel = 0.5 * a * t**2
    pos_cruise = 0.5 * a * t1**2 + v * (t - t1)
    tail = t - t2
    pos_brake = 0.5 * a * t1**2 + v * (t2 - t1) + v * tail - 0.5 * b * tail**2
    position = np.where(t < t1, pos_accel, np.where(t < t2, pos_cruise, pos_brake))
    return sign * position, sign * np.maximum(speed, 0.0)
