"""The discrete-time time-optimal control law.

Commands are held for one control period T, so the optimum is a sequence of period-end speeds:
each period the speed may rise by at most `up` = a*T or fall by at most `down` = b*T (or what the
speed loop can do in T, whichever is less). Each period we pick the *largest* end speed from
which braking at `down` per period still stops exactly at the goal: the greedy choice is optimal
for this monotone problem, and solving it exactly (rather than testing a continuous stopping
distance, as the course's seed did) is what makes the car stop on the goal without braking early.

The stop position of a choice v1 is f(v1) = d(v0 -> v1) + B(v1), where d is the distance of the
period itself under the speed loop and B the discrete braking distance,
B(v) = T (n v - down n (n + 1) / 2) + n x(down) + x(r), n = floor(v / down), r = v - n down,
with x the braking excess of the loop (see `SpeedLoop.braking_excess`). f is continuous and
increasing, so a bracketing root search finds the exact root.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from f110nav.core.limits import MotionLimits
from f110nav.core.speed_loop import Scaled, SpeedLoop

_ROOT_STEPS = 64
#: A stop this close short of the goal [m] ends the root search (far below the 1e-9 m of the grid).
_STOP_RESIDUAL = 1e-13
#: A car may trail the targets by this long [s] and still be on their ramp (`target_speed`): a
#: plant's own tick (simulator.cc's 5 ms) and a few milliseconds of dead time it was not told.
#: Calls this far apart or more judge the disagreement by their own hold alone, and so does a
#: lagging loop model (its prediction trails by the lag; a command leading through the gap on
#: top of it saturated a first-order car at 1 kHz).
LAG_ALLOWANCE_S = 0.025


@dataclass(frozen=True)
class StepPlan:
    """What the law needs, fixed for a given limits / speed loop / period (compute once)."""

    period: float  # s
    up: float  # largest speed rise per period [m/s]
    down: float  # largest speed fall per period [m/s]
    max_speed: float  # m/s
    full_step_excess: float  # braking excess x(down) [m]
    loop: SpeedLoop

    @classmethod
    def build(cls, limits: MotionLimits, loop: SpeedLoop, period: float) -> StepPlan:
        loop = loop.for_planning()
        reach = loop.max_change(period)
        # Odometry that reads `gain` x the loop's speed: a scale error of the odometry (the car
        # moves at the loop's speed) or of the loop (at what odometry reads). Within the limits
        # either way: planned in odometry units, limits x min(1, gain).
        scale = min(1.0, loop.gain) if isinstance(loop, Scaled) else 1.0
        up = min(limits.max_accel * period * scale, reach)
        down = min(limits.max_decel * period * scale, reach)
        max_speed = min(limits.max_speed * scale, loop.max_command)
        return cls(period, up, down, max_speed, loop.braking_excess(down, period), loop)

    def braking_displacement(self, speed: float) -> float:
        """Signed distance [m] covered braking from `speed` to rest, `down` per period."""
        v = abs(speed)
        if v == 0.0:
            return 0.0
        n = math.floor(v / self.down)
        r = max(v - n * self.down, 0.0)
        total = self.period * (n * v - self.down * n * (n + 1) / 2.0)
        total += n * self.full_step_excess + self.loop.braking_excess(r, self.period)
        return math.copysign(total, speed)

    def period_distance(self, v0: float, v1: float, hold: float | None = None) -> float:
        """Distance [m] of one period (or `hold` [s]) whose speed goes from v0 to v1 under the loop."""
        dt = self.period if hold is None else hold
        u = self.loop.command_for(v0, v1, dt)
        return self.loop.propagate(v0, u, dt)[1]

    def reachable(self, v0: float, hold: float | None = None) -> tuple[float, float]:
        """Lowest and highest speeds [m/s] allowed after `hold` [s] (default: one period) from v0.

        The speed limit is a hard cap: a car found above it (pushed) is commanded back to it at
        once; a limit lowered under a drive is ramped down to instead (`target_speed`'s previous).
        """
        cap = self.max_speed
        up, down = self.up, self.down
        if hold is not None and hold != self.period:
            reach = self.loop.max_change(hold)
            up = min(self.up * hold / self.period, reach)
            down = min(self.down * hold / self.period, reach)
        hi = min(_rise(v0, up, down), cap)
        lo = max(-_rise(-v0, up, down), -cap)
        if lo > hi:  # over the limit: both ends at the cap on the side the car is on
            lo = hi = math.copysign(cap, v0)
        return lo, hi

    def stop_position(self, v0: float, v1: float, hold: float | None = None) -> float:
        """Where the car stops [m from now] if this period (`hold` [s] long) ends at v1 and then
        brakes hard, a period at a time."""
        return self.period_distance(v0, v1, hold) + self.braking_displacement(v1)

    def target_speed(
        self,
        remaining: float,
        v0: float,
        *,
        snap: float = 0.0,
        hold: float | None = None,
        previous: float | None = None,
        since: float | None = None,
    ) -> float:
        """Speed [m/s] at the end of this command's hold (`hold` [s], default one period) that
        reaches `remaining` [m] in minimum time from speed v0.

        `snap` [m]: if stopping within this period lands within snap of the goal, stop (exact 0).
        `previous` [m/s]: the target of the period before. The targets themselves then change
        by no more than the limits allow, so a prediction that is a little off (the car's speed
        is known only through odometry and a model) cannot turn into a step beyond them; if the
        two disagree by more than a period's change, the prediction wins. A previous target
        above the speed limit (the limit was lowered mid-drive) comes down to it at the
        deceleration limit, never in a step. `since` [s]: the time from the previous target's
        moment (the end of its hold) to this one's, when shorter than the hold (calls bunched by
        a busy executor): the change from it is limited to what the limits allow in that time.
        Calls closer together than `LAG_ALLOWANCE_S` follow the previous target's ramp alone
        while the prediction trails it by no more than that much time's change, unless the loop
        model lags: a car that takes commands at its own tick cannot follow 1 ms steps, only
        their ramp.
        """
        span = self.period if hold is None else hold  # how long this target holds [s]
        if since is not None and since < span:
            span = max(since, 0.0)
        if abs(span - self.period) <= 1e-12:
            span = self.period
        if previous is not None and abs(previous) > self.max_speed:
            ramp = max(abs(previous) - self.down * span / self.period, self.max_speed)
            return replace(self, max_speed=ramp)._target_speed(remaining, v0, snap, hold, previous, span)
        return self._target_speed(remaining, v0, snap, hold, previous, span)

    def _target_speed(
        self,
        remaining: float,
        v0: float,
        snap: float,
        hold: float | None,
        previous: float | None,
        span: float,
    ) -> float:
        if hold is not None and abs(hold - self.period) <= 1e-12:
            hold = None
        lo, hi = self.reachable(v0, hold)
        if previous is not None:
            lo_prev, hi_prev = self.reachable(previous, None if span == self.period else span)
            trails = span < LAG_ALLOWANCE_S and not self.loop.lags
            if trails and _overlap(self.reachable(previous, LAG_ALLOWANCE_S), (lo, hi)):
                # Calls 1 ms apart: a car that takes commands at its own 5 ms tick, or a few ms
                # late, trails the ramp by more than one call's change. Bounded by its trailing
                # speed as well, braking fell to 2.6 of 4 m/s^2 and overshot by 60 mm.
                lo, hi = lo_prev, hi_prev
            elif _overlap((lo_prev, hi_prev), (lo, hi)):
                lo, hi = max(lo, lo_prev), min(hi, hi_prev)
        if lo <= 0.0 <= hi and abs(self.stop_position(v0, 0.0, hold) - remaining) <= snap:
            return 0.0
        f_hi = self.stop_position(v0, hi, hold) - remaining
        if f_hi <= 0.0:
            return hi
        f_lo = self.stop_position(v0, lo, hold) - remaining
        if f_lo >= 0.0:
            return lo
        # Illinois regula falsi on the continuous, increasing f: the bracket keeps f(lo) <= 0 <
        # f(hi) as bisection's did, in 6-11 evaluations (median 6 on the real-car drives) instead of
        # about 45 (a braking period with a first-order loop cost milliseconds). It ends on the
        # same width, or on a speed whose stop lies within _STOP_RESIDUAL short of the goal.
        side = 0
        for _ in range(_ROOT_STEPS):
            mid = (lo * f_hi - hi * f_lo) / (f_hi - f_lo)
            if not lo < mid < hi:
                mid = 0.5 * (lo + hi)
            f_mid = self.stop_position(v0, mid, hold) - remaining
            if f_mid <= 0.0:
                lo, f_lo = mid, f_mid
                if f_mid >= -_STOP_RESIDUAL:
                    break
                if side < 0:
                    f_hi *= 0.5
                side = -1
            else:
                hi, f_hi = mid, f_mid
                if side > 0:
                    f_lo *= 0.5
                side = 1
            if hi - lo <= 1e-13:
                break
        return lo


def _rise(v0: float, up: float, down: float) -> float:
    """Highest speed after one period from v0: brake toward 0 at `down`, then speed up at `up`."""
    if v0 >= 0.0:
        return v0 + up
    if v0 + down <= 0.0:
        return v0 + down
    return (1.0 + v0 / down) * up


def _overlap(a: tuple[float, float], b: tuple[float, float]) -> bool:
    return max(a[0], b[0]) <= min(a[1], b[1])
