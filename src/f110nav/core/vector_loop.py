"""The speed-loop models over numpy arrays: one car per element, the same equations.

The batch controller and the batch simulator evaluate thousands of cars at once; each function
here mirrors its scalar twin in `speed_loop` operation for operation, so a car gives the same
numbers alone or in a batch (up to numpy's last-bit differences in exp/log). Ideal is the
rate-limited model with an infinite rate (its equations reduce to the ideal ones exactly).
Cars of different models may share a batch: each model runs on its own subset.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from f110nav.core.speed_loop import (
    _COMMAND_WIDTH,
    _ROOT_STEPS,
    _SPEED_RESIDUAL,
    FirstOrder,
    Ideal,
    RateLimited,
    SpeedLoop,
)

Array = NDArray[np.float64]


@dataclass(frozen=True)
class _RateParams:
    accel: Array  # m/s^2 (inf: ideal)
    max_command: Array  # m/s

    def take(self, idx: NDArray[np.intp]) -> _RateParams:
        return _RateParams(self.accel[idx], self.max_command[idx])


@dataclass(frozen=True)
class _FirstOrderParams:
    tau_up: Array  # s
    tau_down: Array  # s
    saturation: Array  # m/s^2
    max_command: Array  # m/s

    def take(self, idx: NDArray[np.intp]) -> _FirstOrderParams:
        return _FirstOrderParams(self.tau_up[idx], self.tau_down[idx], self.saturation[idx], self.max_command[idx])


class VectorLoop:
    """N speed loops (any mix of models) evaluated elementwise on float64 arrays."""

    def __init__(self, loops: Sequence[SpeedLoop]) -> None:
        n = len(loops)
        self.size = n
        rate_idx = [i for i, lp in enumerate(loops) if isinstance(lp, (Ideal, RateLimited))]
        first_idx = [i for i, lp in enumerate(loops) if isinstance(lp, FirstOrder)]
        if len(rate_idx) + len(first_idx) != n:
            unknown = next(lp for lp in loops if not isinstance(lp, (Ideal, RateLimited, FirstOrder)))
            raise TypeError(f"no vector form for speed loop {unknown!r}")
        self._rate_idx = np.asarray(rate_idx, dtype=np.intp)
        self._first_idx = np.asarray(first_idx, dtype=np.intp)
        rate = [loops[i] for i in rate_idx]
        first = [loops[i] for i in first_idx]
        self._rate = _RateParams(
            np.array([lp.accel if isinstance(lp, RateLimited) else math.inf for lp in rate], dtype=float),
            np.array([lp.max_command for lp in rate], dtype=float),
        )
        self._first = _FirstOrderParams(
            np.array([lp.tau_up for lp in first if isinstance(lp, FirstOrder)], dtype=float),
            np.array([lp.tau_down for lp in first if isinstance(lp, FirstOrder)], dtype=float),
            np.array([lp.saturation for lp in first if isinstance(lp, FirstOrder)], dtype=float),
            np.array([lp.max_command for lp in first], dtype=float),
        )
        self._pure = "rate" if not first_idx else ("first" if not rate_idx else "")

    def take(self, idx: NDArray[np.intp]) -> VectorLoop:
        """The loops of the cars at `idx` (in that order)."""
        new = object.__new__(VectorLoop)
        new.size = len(idx)
        kind = np.full(self.size, -1, dtype=np.intp)
        pos = np.zeros(self.size, dtype=np.intp)
        kind[self._rate_idx], pos[self._rate_idx] = 0, np.arange(len(self._rate_idx))
        kind[self._first_idx], pos[self._first_idx] = 1, np.arange(len(self._first_idx))
        picked_kind, picked_pos = kind[idx], pos[idx]
        new._rate_idx = np.flatnonzero(picked_kind == 0)
        new._first_idx = np.flatnonzero(picked_kind == 1)
        new._rate = self._rate.take(picked_pos[new._rate_idx])
        new._first = self._first.take(picked_pos[new._first_idx])
        new._pure = "rate" if not new._first_idx.size else ("first" if not new._rate_idx.size else "")
        return new

    # -- the three questions of SpeedLoop, plus the braking excess ----------------------------
    def propagate(self, v: Array, u: Array, dt: Array) -> tuple[Array, Array]:
        """Speeds [m/s] after dt [s] under commands u [m/s], and distances [m] covered."""
        return self._split2(_rate_propagate, _first_propagate, v, u, dt)

    def command_for(self, v0: Array, v1: Array, dt: Array) -> Array:
        """Commands [m/s] that move each speed from v0 to v1 in dt."""
        return self._split1(_rate_command_for, _first_command_for, v0, v1, dt)

    def lags(self) -> NDArray[np.bool_]:
        """Per car: does its loop lag (first order; `SpeedLoop.lags`)?"""
        out = np.zeros(self.size, dtype=bool)
        out[self._first_idx] = True
        return out

    def max_change(self, dt: Array) -> Array:
        """Largest |speed change| [m/s] each loop can make in dt [s]."""
        out = np.empty(self.size)
        out[self._rate_idx] = self._rate.accel * dt[self._rate_idx]
        out[self._first_idx] = self._first.saturation * dt[self._first_idx]
        return out

    def max_command(self) -> Array:
        out = np.empty(self.size)
        out[self._rate_idx] = self._rate.max_command
        out[self._first_idx] = self._first.max_command
        return out

    def braking_excess(self, dv: Array, dt: Array) -> Array:
        """Distance [m] beyond v_end * dt covered while braking by dv toward zero in dt."""
        return self._split1(_rate_braking_excess, _first_braking_excess, dv, dt)

    # -- dispatch ------------------------------------------------------------------------------
    def _split1(self, rate_fn: Callable[..., Array], first_fn: Callable[..., Array], *args: Array) -> Array:
        if self._pure == "rate":
            return rate_fn(self._rate, *args)
        if self._pure == "first":
            return first_fn(self._first, *args)
        out = np.empty(self.size)
        r, f = self._rate_idx, self._first_idx
        out[r] = rate_fn(self._rate, *(a[r] for a in args))
        out[f] = first_fn(self._first, *(a[f] for a in args))
        return out

    def _split2(
        self,
        rate_fn: Callable[..., tuple[Array, Array]],
        first_fn: Callable[..., tuple[Array, Array]],
        *args: Array,
    ) -> tuple[Array, Array]:
        if self._pure == "rate":
            return rate_fn(self._rate, *args)
        if self._pure == "first":
            return first_fn(self._first, *args)
        a, b = np.empty(self.size), np.empty(self.size)
        r, f = self._rate_idx, self._first_idx
        a[r], b[r] = rate_fn(self._rate, *(x[r] for x in args))
        a[f], b[f] = first_fn(self._first, *(x[f] for x in args))
        return a, b


# -- rate-limited (and ideal) -------------------------------------------------------------------
def _rate_propagate(p: _RateParams, v: Array, u: Array, dt: Array) -> tuple[Array, Array]:
    u = np.clip(u, -p.max_command, p.max_command)
    gap = u - v
    with np.errstate(invalid="ignore", divide="ignore"):
        ramp = np.abs(gap) / p.accel
        slew = ramp >= dt
        v_slew = v + np.copysign(p.accel * dt, gap)
        v_end = np.where(slew, v_slew, u)
        dist = np.where(slew, 0.5 * (v + v_slew) * dt, 0.5 * (v + u) * ramp + u * (dt - ramp))
    still = dt <= 0.0
    return np.where(still, v, v_end), np.where(still, 0.0, dist)


def _rate_command_for(p: _RateParams, v0: Array, v1: Array, dt: Array) -> Array:
    return np.clip(v1, -p.max_command, p.max_command)


def _rate_braking_excess(p: _RateParams, dv: Array, dt: Array) -> Array:
    with np.errstate(invalid="ignore"):
        step = np.minimum(np.maximum(dv, 0.0), p.accel * dt)
        excess = step * step / (2.0 * p.accel)
    return np.where(dv <= 0.0, 0.0, excess)


# -- first order with saturation ----------------------------------------------------------------
def _first_propagate(p: _FirstOrderParams, v: Array, u: Array, dt: Array) -> tuple[Array, Array]:
    u = np.clip(u, -p.max_command, p.max_command)
    v = np.array(v, dtype=float, copy=True)
    left = np.array(dt, dtype=float, copy=True)
    dist = np.zeros_like(v)
    sat = p.saturation
    with np.errstate(invalid="ignore", divide="ignore"):
        for _ in range(8):
            act = left > 0.0
            if not act.any():
                break
            gap = u - v
            flat = act & (gap == 0.0)
            dist = np.where(flat, dist + v * left, dist)
            left = np.where(flat, 0.0, left)
            act &= ~flat
            speeding_up = (v == 0.0) | ((gap > 0.0) == (v > 0.0))
            tau = np.where(speeding_up, p.tau_up, p.tau_down)
            crosses = ~speeding_up & (u * v < 0.0)
            saturated = np.abs(gap) > sat * tau * (1.0 + 1e-12)
            # saturated slew
            seg_s = np.minimum(left, (np.abs(gap) - sat * tau) / sat)
            hit_s = crosses & (np.abs(v) / sat <= seg_s)
            seg_s = np.where(hit_s, np.abs(v) / sat, seg_s)
            v_s = np.where(hit_s, 0.0, v + np.copysign(sat * seg_s, gap))
            d_s = 0.5 * (v + v_s) * seg_s
            # exponential approach
            t_zero = tau * np.log((v - u) / -u)
            hit_e = crosses & (t_zero <= left)
            seg_e = np.where(hit_e, t_zero, left)
            decay = np.exp(-seg_e / tau)
            v_e = np.where(hit_e, 0.0, u + (v - u) * decay)
            d_e = u * seg_e + (v - u) * tau * (1.0 - decay)
            v = np.where(act, np.where(saturated, v_s, v_e), v)
            dist = np.where(act, dist + np.where(saturated, d_s, d_e), dist)
            left = np.where(act, left - np.where(saturated, seg_s, seg_e), left)
        rest = left > 0.0  # floating-point corner cases: finish on the lag, as the scalar form
        if rest.any():
            decay = np.exp(-left / p.tau_up)
            dist = np.where(rest, dist + (u * left + (v - u) * p.tau_up * (1.0 - decay)), dist)
            v = np.where(rest, u + (v - u) * decay, v)
    return v, dist


def _first_command_for(p: _FirstOrderParams, v0: Array, v1: Array, dt: Array) -> Array:
    same_side = (v0 == 0.0) | (v1 == 0.0) | ((v0 > 0.0) == (v1 > 0.0))
    speeding_up = np.abs(v1) > np.abs(v0)
    tau = np.where(speeding_up, p.tau_up, p.tau_down)
    with np.errstate(invalid="ignore", divide="ignore"):
        decay = np.exp(-dt / tau)
        u = (v1 - v0 * decay) / (1.0 - decay)
    closed = same_side & (dt > 0.0) & (np.abs(u - v0) <= p.saturation * tau) & (np.abs(u) <= p.max_command)
    if closed.all():
        return u
    # At (or past) saturation's reach: the least command that slews the whole period (as
    # FirstOrder.command_for).
    reach = p.saturation * dt
    step = np.sign(v1 - v0)
    saturated = ~closed & same_side & (dt > 0.0) & (np.abs(v1 - v0) >= reach * (1.0 - 1e-12))
    saturated &= speeding_up | (np.abs(v0) >= reach)
    least = np.clip(v0 + step * reach + step * p.saturation * tau, -p.max_command, p.max_command)
    out = np.where(saturated, least, u)
    idx = np.flatnonzero(~closed & ~saturated)
    if idx.size:
        sub = p.take(idx)
        out[idx] = np.clip(_first_bisect_command(sub, v0[idx], v1[idx], dt[idx]), -sub.max_command, sub.max_command)
    return out


def _first_bisect_command(p: _FirstOrderParams, v0: Array, v1: Array, dt: Array) -> Array:
    def end_speed(u: Array) -> Array:
        return _first_propagate(p, v0, u, dt)[0]

    span = np.abs(v1 - v0) + 1.0
    lo, hi = np.minimum(v0, v1) - span, np.maximum(v0, v1) + span
    grow = (end_speed(lo) > v1) & (hi - lo < 1e6)
    while grow.any():
        lo = np.where(grow, lo - 4.0 * (hi - lo), lo)
        grow &= (end_speed(lo) > v1) & (hi - lo < 1e6)
    grow = (end_speed(hi) < v1) & (hi - lo < 1e6)
    while grow.any():
        hi = np.where(grow, hi + 4.0 * (hi - lo), hi)
        grow &= (end_speed(hi) < v1) & (hi - lo < 1e6)
    # Illinois regula falsi, each car stopping on its own test (as SpeedLoop._bisect_command).
    f_lo, f_hi = end_speed(lo) - v1, end_speed(hi) - v1
    side = np.zeros(v0.shape)
    u = 0.5 * (lo + hi)
    live = np.ones(v0.shape, dtype=bool)
    for _ in range(_ROOT_STEPS):
        with np.errstate(invalid="ignore", divide="ignore"):
            guess = np.where(f_hi != f_lo, (lo * f_hi - hi * f_lo) / (f_hi - f_lo), 0.5 * (lo + hi))
        guess = np.where((lo < guess) & (guess < hi), guess, 0.5 * (lo + hi))
        u = np.where(live, guess, u)
        f_u = end_speed(u) - v1
        live &= ~((np.abs(f_u) <= _SPEED_RESIDUAL) | (hi - lo <= _COMMAND_WIDTH * (1.0 + np.abs(u))))
        if not live.any():
            break
        low = live & (f_u < 0.0)
        high = live & ~(f_u < 0.0)
        f_hi = np.where(low & (side < 0), 0.5 * f_hi, f_hi)
        f_lo = np.where(high & (side > 0), 0.5 * f_lo, f_lo)
        lo, f_lo = np.where(low, u, lo), np.where(low, f_u, f_lo)
        hi, f_hi = np.where(high, u, hi), np.where(high, f_u, f_hi)
        side = np.where(low, -1.0, np.where(high, 1.0, side))
    return u


def _first_braking_excess(p: _FirstOrderParams, dv: Array, dt: Array) -> Array:
    tau = p.tau_down
    with np.errstate(invalid="ignore", divide="ignore"):
        decay = np.exp(-dt / tau)
        closed_form = dv * (tau - dt * decay / (1.0 - decay))
        closed = dv / (1.0 - decay) <= p.saturation * tau
    out = np.where(dv <= 0.0, 0.0, closed_form)
    slow = np.flatnonzero((dv > 0.0) & ~closed)
    if slow.size:
        sub = p.take(slow)
        d, t = dv[slow], dt[slow]
        u = _first_command_for(sub, d, np.zeros_like(d), t)
        out[slow] = _first_propagate(sub, d, u, t)[1]
    return out
