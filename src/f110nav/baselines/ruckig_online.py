"""Ruckig, the standard online time-optimal trajectory generator, as a closed-loop baseline.

Each cycle: the measured position along the path and the measured speed in, the goal at rest
as the target, max_velocity / max_acceleration / min_acceleration set, no jerk limit; the
command is `new_velocity`, Ruckig's velocity one control period ahead. Ruckig knows nothing of
latency or of the speed loop: that is the point of comparing against it. Position is measured
along the goal's arc (`ArcTracker`), and a negative goal is driven in a mirrored coordinate so
that max_acceleration always speeds the car up, as for f110nav. Needs the `ruckig` extra.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from f110nav.baselines.seed_checkpoint_1_1 import mirrored_status
from f110nav.core.arc import ArcTracker
from f110nav.core.limits import Latency, MotionLimits, validate_control_rate
from f110nav.core.navigation import DriveCommand, NavStatus, Phase
from f110nav.errors import ConfigError

#: Below this measured speed [m/s] a finished trajectory counts as done.
REST_SPEED_MPS = 0.01


def load_ruckig() -> Any:
    """The ruckig module, or a ConfigError telling how to install it."""
    try:
        import ruckig
    except ImportError:
        raise ConfigError("controller", "the ruckig extra installed: pip install 'f110nav[ruckig]'", "ruckig") from None
    return ruckig


class RuckigOnline:
    """Ruckig's online trajectory, re-planned from odometry every cycle, behind `Controller`."""

    def __init__(self, limits: MotionLimits, latency: Latency | None = None, control_rate: float = 20.0) -> None:
        rk = load_ruckig()
        self.limits = limits
        self.period = 1.0 / validate_control_rate(control_rate)
        self._result_kind = rk.Result
        self._otg = rk.Ruckig(1, self.period)
        self._input = rk.InputParameter(1)
        self._output = rk.OutputParameter(1)
        inp = self._input
        inp.max_velocity = [limits.max_speed]
        inp.max_acceleration = [limits.max_accel]
        inp.min_acceleration = [-limits.max_decel]
        inp.max_jerk = [math.inf]
        inp.target_velocity = [0.0]
        inp.target_acceleration = [0.0]
        self._goal: float | None = None
        self._sign = 1.0
        self._curvature = 0.0
        self._tracker: ArcTracker | None = None
        self._pose: tuple[float, float, float] | None = None
        self._position = 0.0  # m along the arc, toward the goal
        self._speed = 0.0  # m/s, toward the goal
        self._done = False
        self._status = NavStatus(Phase.IDLE, "no goal", 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, False, 0)

    def set_goal(self, distance: float, curvature: float = 0.0) -> None:
        self._goal = abs(distance)
        self._sign = 1.0 if distance >= 0 else -1.0
        self._curvature = curvature
        self._done = False
        self._tracker = None if self._pose is None else ArcTracker(*self._pose, curvature)
        self._position = 0.0

    def update_odometry(
        self, loc: Sequence[float], angle: float, vel: Sequence[float], ang_vel: float, stamp: float
    ) -> bool:
        x, y = float(loc[0]), float(loc[1])
        self._pose = (x, y, float(angle))
        if self._goal is not None:
            if self._tracker is None:
                self._tracker = ArcTracker(x, y, float(angle), self._curvature)
            self._position = self._sign * self._tracker.progress(x, y)
        self._speed = self._sign * float(vel[0])
        return True

    @property
    def done(self) -> bool:
        return self._done

    @property
    def status(self) -> NavStatus:
        return self._status

    def run(self, now: float) -> DriveCommand:
        if self._goal is None or self._tracker is None:
            return DriveCommand(0.0, self._curvature)
        inp, out = self._input, self._output
        inp.current_position = [self._position]
        inp.current_velocity = [self._speed]
        inp.current_acceleration = [0.0]
        inp.target_position = [self._goal]
        result = self._otg.update(inp, out)
        if result in (self._result_kind.Working, self._result_kind.Finished):
            velocity = float(out.new_velocity[0])
            reason = ""
        else:  # Ruckig refused the input (it reports why): stop safely
            velocity, reason = 0.0, f"ruckig: {result}"
        finished = result == self._result_kind.Finished
        self._done = finished and abs(self._speed) < REST_SPEED_MPS
        phase = Phase.DONE if self._done else (Phase.BRAKE if abs(velocity) < abs(self._speed) else Phase.ACCELERATE)
        self._status = mirrored_status(
            phase, reason, self._sign, self._goal, self._curvature, self._position, self._speed, velocity, self._done
        )
        return DriveCommand(self._sign * velocity, self._curvature)
