"""Motion limits and latencies: the numbers a user tunes, validated once at construction."""

from __future__ import annotations

import math
from dataclasses import dataclass

from f110nav.errors import require_range

#: Latencies above this are almost certainly a unit mistake (ms given as s).
MAX_LATENCY_S = 2.0


@dataclass(frozen=True)
class MotionLimits:
    """Limits of the commanded motion along the path.

    max_speed [m/s], max_accel [m/s^2] (speeding up), max_decel [m/s^2] (slowing down, a
    positive number), max_curvature [1/m] (goals beyond it are refused).
    """

    max_speed: float
    max_accel: float
    max_decel: float
    max_curvature: float = math.inf

    def __post_init__(self) -> None:
        for name, unit in (("max_speed", "m/s"), ("max_accel", "m/s^2"), ("max_decel", "m/s^2")):
            value = require_range(name, getattr(self, name), low=0.0, low_open=True, unit=unit)
            object.__setattr__(self, name, value)
        curvature = self.max_curvature
        if not (isinstance(curvature, float) and math.isinf(curvature) and curvature > 0):
            curvature = require_range("max_curvature", curvature, low=0.0, low_open=True, unit="1/m")
        object.__setattr__(self, "max_curvature", curvature)


@dataclass(frozen=True)
class Latency:
    """Dead times of the loop [s].

    sensor: how much older the state an odometry message describes is than its stamp (encoder
    filtering, driver delay). actuation: from sending a command until the car starts to follow it.
    """

    sensor: float = 0.0
    actuation: float = 0.0

    def __post_init__(self) -> None:
        for name in ("sensor", "actuation"):
            value = require_range(f"latency.{name}", getattr(self, name), low=0.0, high=MAX_LATENCY_S, unit="s")
            object.__setattr__(self, name, value)

    @property
    def total(self) -> float:
        """Sensor plus actuation dead time [s]."""
        return self.sensor + self.actuation


def validate_control_rate(rate: object) -> float:
    """Control rates in (0, 1000] Hz; above that the odometry is the bottleneck anyway."""
    return require_range("control_rate", rate, low=0.0, high=1000.0, low_open=True, unit="Hz")
