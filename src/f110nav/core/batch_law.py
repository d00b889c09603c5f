"""The discrete-time time-optimal law of `control_law.StepPlan`, for N cars at once.

Same equations, same bisection, elementwise: each car's bisection stops when its own bracket
is below 1e-13 m/s (as the scalar loop does), so a car's answer does not depend on which other
cars share its batch.
"""

from __future__ import annotations

import numpy as np

from f110nav.core.control_law import LAG_ALLOWANCE_S
from f110nav.core.vector_loop import Array, VectorLoop

_ROOT_STEPS = 64


class BatchPlan:
    """Per-car period, speed steps and cap (the arrays of `StepPlan`), fixed for a batch."""

    def __init__(
        self, *, max_speed: Array, max_accel: Array, max_decel: Array, loop: VectorLoop, period: Array
    ) -> None:
        reach = loop.max_change(period)
        self.period = period
        self.up = np.minimum(max_accel * period, reach)
        self.down = np.minimum(max_decel * period, reach)
        self.max_speed = np.minimum(max_speed, loop.max_command())
        self.loop = loop
        self.full_step_excess = loop.braking_excess(self.down, period)

    def take(self, idx: np.ndarray) -> BatchPlan:
        new = object.__new__(BatchPlan)
        new.period, new.up, new.down = self.period[idx], self.up[idx], self.down[idx]
        new.max_speed, new.full_step_excess = self.max_speed[idx], self.full_step_excess[idx]
        new.loop = self.loop.take(idx)
        return new

    def braking_displacement(self, speed: Array) -> Array:
        """Signed distance [m] covered braking from `speed` to rest, `down` per period."""
        v = np.abs(speed)
        n = np.floor(v / self.down)
        r = np.maximum(v - n * self.down, 0.0)
        total = self.period * (n * v - self.down * n * (n + 1) / 2.0)
        total = total + (n * self.full_step_excess + self.loop.braking_excess(r, self.period))
        return np.where(v == 0.0, 0.0, np.copysign(total, speed))

    def stop_position(self, v0: Array, v1: Array) -> Array:
        """Where each car stops [m from now] if this period ends at v1 and then brakes hard."""
        u = self.loop.command_for(v0, v1, self.period)
        return self.loop.propagate(v0, u, self.period)[1] + self.braking_displacement(v1)

    def reachable(self, v0: Array, span: float | None = None) -> tuple[Array, Array]:
        """Lowest and highest period-end speeds [m/s] allowed from v0 (speed cap is hard);
        after `span` [s] instead of a period if given (as `StepPlan.reachable`'s hold)."""
        cap = self.max_speed
        up, down = self.up, self.down
        if span is not None:
            reach = self.loop.max_change(np.full_like(self.period, span))
            up = np.minimum(self.up * span / self.period, reach)
            down = np.minimum(self.down * span / self.period, reach)
        hi = np.minimum(_rise(v0, up, down), cap)
        lo = np.maximum(-_rise(-v0, up, down), -cap)
        over = lo > hi
        at_cap = np.copysign(cap, v0)
        return np.where(over, at_cap, lo), np.where(over, at_cap, hi)

    def target_speed(self, remaining: Array, v0: Array, snap: Array, previous: Array | None = None) -> Array:
        """Period-end speeds [m/s] reaching `remaining` [m] in minimum time (see StepPlan);
        `previous`: last period's targets (nan: none), which bound this period's as there."""
        lo, hi = self.reachable(v0)
        if previous is not None:
            known = ~np.isnan(previous)
            before = np.where(known, previous, 0.0)
            lo_prev, hi_prev = self.reachable(before)
            trailing = known & (self.period < LAG_ALLOWANCE_S)  # StepPlan's rule...
            if trailing.any():  # ...for lagless loops (the mask is not built at 20-40 Hz)
                trailing &= ~self.loop.lags()
            if trailing.any():
                lo_lag, hi_lag = self.reachable(before, LAG_ALLOWANCE_S)
                trailing &= np.maximum(lo, lo_lag) <= np.minimum(hi, hi_lag)
            agree = known & ~trailing & (np.maximum(lo, lo_prev) <= np.minimum(hi, hi_prev))
            lo = np.where(trailing, lo_prev, np.where(agree, np.maximum(lo, lo_prev), lo))
            hi = np.where(trailing, hi_prev, np.where(agree, np.minimum(hi, hi_prev), hi))
        stop_now = (lo <= 0.0) & (hi >= 0.0)  # can stop within this period: does that land on the goal?
        can = np.flatnonzero(stop_now)
        if can.size:
            plan = self if can.size == v0.size else self.take(can)
            landing = plan.stop_position(v0[can], np.zeros(can.size))
            stop_now[can] = np.abs(landing - remaining[can]) <= snap[can]
        hi_short = self.stop_position(v0, hi) <= remaining
        lo_long = self.stop_position(v0, lo) >= remaining
        out = np.where(stop_now, 0.0, np.where(hi_short, hi, lo))
        open_ = np.flatnonzero(~stop_now & ~hi_short & ~lo_long)
        if open_.size:
            out[open_] = self.take(open_)._bisect(remaining[open_], v0[open_], lo[open_], hi[open_])
        return out

    def _bisect(self, remaining: Array, v0: Array, lo: Array, hi: Array) -> Array:
        lo, hi = lo.copy(), hi.copy()
        live = np.ones(lo.shape, dtype=bool)
        for _ in range(_ROOT_STEPS):
            mid = 0.5 * (lo + hi)
            short = self.stop_position(v0, mid) <= remaining
            lo = np.where(live & short, mid, lo)
            hi = np.where(live & ~short, mid, hi)
            live &= ~(hi - lo <= 1e-13)
            if not live.any():
                break
        return lo


def _rise(v0: Array, up: Array, down: Array) -> Array:
    """Highest speed after one period from v0: brake toward 0 at `down`, then speed up at `up`."""
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(v0 >= 0.0, v0 + up, np.where(v0 + down <= 0.0, v0 + down, (1.0 + v0 / down) * up))
