"""The course's checkpoint 1.1 controller, implemented as its progress report states it.

Kept as the baseline to beat, faults included: each 20 Hz step it takes speed = |odometry
velocity| and X0 = straight-line distance from the start, predicts `next_position = X0 +
speed * 0.1 s` (its latency term), and tests

    stop_position = next_position + speed * t_stop + 1/2 * D * t_stop^2,  t_stop = speed / D

which overestimates the stopping distance three-fold (the correct term is -1/2 D t^2), so it
brakes early. If stop_position > target it commands speed - speed^2 / (2 remaining) * dt,
else its previous output + A * dt, clamped to [0, S_max]. Straight-line distance is wrong on
arcs, and the report drives forwards only: a negative goal is driven by mirroring the sign.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from f110nav.core.limits import Latency, MotionLimits, validate_control_rate
from f110nav.core.navigation import DriveCommand, NavStatus, Phase

#: The report's latency term [s].
LATENCY_TERM_S = 0.1


def mirrored_status(
    phase: Phase,
    reason: str,
    sign: float,
    goal: float,
    curvature: float,
    position: float,
    speed: float,
    target_speed: float,
    done: bool,
) -> NavStatus:
    """The status of a baseline that drives a negative goal as a mirrored positive one: its
    goal [m], position [m], speed and target speed [m/s] toward the goal, signed back."""
    return NavStatus(
        phase, reason, sign * goal, curvature, sign * position, sign * position,
        sign * speed, sign * (goal - position), sign * target_speed, done, 0,
    )  # fmt: skip


class SeedController:
    """What the course's controllers share: the `Navigation` interface around `_control`."""

    def __init__(self, limits: MotionLimits, control_rate: float = 20.0) -> None:
        self.limits = limits
        self.period = 1.0 / validate_control_rate(control_rate)
        self._target = 0.0
        self._sign = 1.0
        self._curvature = 0.0
        self._start: tuple[float, float] | None = None
        self._loc: tuple[float, float] | None = None
        self._speed = 0.0
        self._output = 0.0
        self._braking = False
        self._active = False
        self._done = False
        self._status = NavStatus(Phase.IDLE, "no goal", 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, False, 0)

    def set_goal(self, distance: float, curvature: float = 0.0) -> None:
        self._target = abs(distance)
        self._sign = 1.0 if distance >= 0 else -1.0
        self._curvature = curvature
        self._start = self._loc
        self._output = 0.0
        self._braking = False
        self._active = True
        self._done = False

    def update_odometry(
        self, loc: Sequence[float], angle: float, vel: Sequence[float], ang_vel: float, stamp: float
    ) -> bool:
        self._loc = (float(loc[0]), float(loc[1]))
        self._speed = math.hypot(float(vel[0]), float(vel[1]))
        if self._active and self._start is None:
            self._start = self._loc
        return True

    @property
    def done(self) -> bool:
        return self._done

    @property
    def status(self) -> NavStatus:
        return self._status

    def run(self, now: float) -> DriveCommand:
        if not self._active or self._loc is None or self._start is None:
            return DriveCommand(0.0, self._curvature)
        self._output, phase, position = self._control()
        if self._braking and self._output == 0.0 and self._speed < 0.01:
            self._done = True
            phase = Phase.DONE
        self._status = mirrored_status(
            phase, "", self._sign, self._target, self._curvature, position, self._speed, self._output, self._done
        )
        return DriveCommand(self._sign * self._output, self._curvature)

    def _control(self) -> tuple[float, Phase, float]:
        """(new output speed [m/s], phase, position [m]) for this cycle."""
        raise NotImplementedError


class SeedCheckpoint11(SeedController):
    """Checkpoint 1.1's algorithm with the `Navigation` interface (latency argument ignored)."""

    def __init__(self, limits: MotionLimits, latency: Latency | None = None, control_rate: float = 20.0) -> None:
        super().__init__(limits, control_rate)

    def _control(self) -> tuple[float, Phase, float]:
        assert self._loc is not None and self._start is not None
        lim = self.limits
        dt = self.period
        position = math.dist(self._loc, self._start)  # X0: straight-line distance
        speed = self._speed
        next_position = position + speed * LATENCY_TERM_S
        time_to_stop = speed / lim.max_decel
        stop_position = next_position + speed * time_to_stop + 0.5 * lim.max_decel * time_to_stop**2
        if stop_position > self._target:
            self._braking = True
            remaining = max(0.0, self._target - position)
            if remaining > 0.0:
                decel = -(speed**2) / (2.0 * remaining)
                return max(0.0, speed + decel * dt), Phase.BRAKE, position
            return 0.0, Phase.BRAKE, position
        return min(lim.max_speed, self._output + lim.max_accel * dt), Phase.ACCELERATE, position
