"""The course's checkpoint 1.2 controller ("Strategy 2" latency compensation), as a baseline.

As the same team later described it: each cycle take position and speed at the last sensor
read; predict them to the current time with the last commanded acceleration over the
sensor-to-control latency, then to actuation time over the control-to-actuation latency (both
0.085 s on their car); if the predicted stopping position (v^2 / 2D) reaches the target,
decelerate at v^2 / (2 * remaining), else accelerate at max_accel. Position is the path length
summed from odometry increments, so arcs are measured right; it drives forwards only, and a
negative goal is driven by mirroring the sign.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from f110nav.baselines.seed_checkpoint_1_1 import SeedController
from f110nav.core.limits import Latency, MotionLimits
from f110nav.core.navigation import Phase

#: The team's latencies [s]: sensor-to-control and control-to-actuation.
SEED_LATENCY = Latency(sensor=0.085, actuation=0.085)


class SeedCheckpoint12(SeedController):
    """Checkpoint 1.2's Strategy 2 with the `Navigation` interface."""

    def __init__(self, limits: MotionLimits, latency: Latency | None = None, control_rate: float = 20.0) -> None:
        super().__init__(limits, control_rate)
        self.latency = SEED_LATENCY if latency is None else latency
        self._last_accel = 0.0
        self._travelled = 0.0
        self._previous: tuple[float, float] | None = None

    def set_goal(self, distance: float, curvature: float = 0.0) -> None:
        super().set_goal(distance, curvature)
        self._last_accel = 0.0
        self._travelled = 0.0
        self._previous = self._loc

    def update_odometry(
        self, loc: Sequence[float], angle: float, vel: Sequence[float], ang_vel: float, stamp: float
    ) -> bool:
        super().update_odometry(loc, angle, vel, ang_vel, stamp)
        if self._active and self._loc is not None:
            if self._previous is not None:
                self._travelled += math.dist(self._loc, self._previous)
            self._previous = self._loc
        return True

    def _control(self) -> tuple[float, Phase, float]:
        lim = self.limits
        sense, act = self.latency.sensor, self.latency.actuation
        speed, accel = self._speed, self._last_accel
        current_speed = speed + accel * sense
        current_position = self._travelled + speed * sense + 0.5 * accel * sense**2
        position = current_position + current_speed * act
        stop_position = position + current_speed**2 / (2.0 * lim.max_decel)
        if stop_position >= self._target:
            remaining = self._target - position
            if remaining > 0.0:
                accel = -(current_speed**2) / (2.0 * remaining)
                output = current_speed
            else:
                accel, output = 0.0, 0.0
            phase = Phase.BRAKE
            self._braking = True
        else:
            accel, output, phase = lim.max_accel, self._output, Phase.ACCELERATE
        self._last_accel = accel
        return min(lim.max_speed, max(0.0, output + accel * self.period)), phase, self._travelled
