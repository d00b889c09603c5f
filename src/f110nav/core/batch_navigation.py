"""`Navigation` on raw odometry for N one-dimensional cars at once (numpy arrays, no I/O).

The batch form of the controller for sweeps and benchmarks: the same prediction through the
commands in flight, the same control law, the same done / settle rules and the same
limit-cycle guard as `Navigation` with `estimator=None`, elementwise, so each car's
commands equal what `Navigation` would send it alone. Odometry is the signed travel along
the path (what `Navigation` gets by projecting the pose on the goal's arc). All cars of a
batch share one control rate and tick together. The estimator (Kalman filter, stamp
smoothing, jump detection) has no batch form yet.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from enum import IntEnum

import numpy as np
from numpy.typing import NDArray

from f110nav.core.batch_law import BatchPlan
from f110nav.core.control_law import StepPlan
from f110nav.core.limits import Latency, MotionLimits, validate_control_rate
from f110nav.core.navigation import (
    _FOREVER_S,
    _REST_SAMPLES,
    _SNAP,
    LATENCY_DOUBT,
    LIMIT_CYCLE_REVERSALS,
    open_loop_move,
    rest_mean_error,
)
from f110nav.core.prediction import TIME_EPS
from f110nav.core.speed_loop import SpeedLoop
from f110nav.core.vector_loop import Array, VectorLoop
from f110nav.errors import ConfigError

#: Numeric codes of the phases a batch reports (a subset of `navigation.Phase`).
BatchPhase = IntEnum("BatchPhase", "IDLE NO_ODOMETRY STALE DRIVE SETTLE DONE CORRECT")


def _rest_confirms(rest: Array, goal: Array, tolerance: float) -> NDArray[np.bool_]:
    """`navigation.rest_confirms` over arrays of the running sums (one column per car)."""
    n, st, stt, ss, sss, sts = rest
    with np.errstate(divide="ignore", invalid="ignore"):
        mean = ss / n
        spread = np.sqrt(np.maximum(sss - n * mean * mean, 0.0) / (n - 1.0)) * (1.0 + 2.0 / np.sqrt(n))
        error = spread / np.sqrt(n)
        sxx = stt - st * st / n
        slope = (sts - st * ss / n) / sxx
        span = 2.0 * np.sqrt(3.0 * sxx / n)
        about_line = np.maximum(sss - ss * ss / n - slope * slope * sxx, 0.0) / np.maximum(n - 2.0, 1.0)
        creep_error = np.sqrt(about_line / sxx) * span * (1.0 + 2.0 / np.sqrt(n))
        still = np.where(sxx > 0.0, np.abs(slope) * span <= 0.25 * tolerance + 2.0 * creep_error, True)
    ok: NDArray[np.bool_] = (
        (n >= _REST_SAMPLES) & (error <= 0.5 * tolerance) & (np.abs(goal - mean) <= tolerance) & still
    )
    return ok


class BatchNavigation:
    """N raw-odometry `Navigation`s with one control rate; inputs and outputs are arrays.

    limits, latency (what each controller assumes), loops (each car's speed-loop model as the
    controller sees it, with its command clamp), odometry_scale: one per car. tolerance [m],
    odom_timeout [s], rest_speed [m/s] and rearm_distance [m] as in `Navigation`.
    """

    def __init__(
        self,
        limits: Sequence[MotionLimits],
        latency: Sequence[Latency],
        loops: Sequence[SpeedLoop],
        control_rate: float,
        *,
        odometry_scale: Sequence[float] | None = None,
        tolerance: float = 0.001,
        odom_timeout: float = 0.25,
        rest_speed: float = 0.01,
        rearm_distance: float = 0.02,
    ) -> None:
        n = len(limits)
        if len(latency) != n or len(loops) != n:
            raise ConfigError("latency/loops", f"one per car ({n})", (len(latency), len(loops)))
        self.size = n
        self.period = 1.0 / validate_control_rate(control_rate)
        self.tolerance, self.odom_timeout = tolerance, odom_timeout
        self.rest_speed, self.rearm_distance = rest_speed, rearm_distance
        self.sensor = np.array([lat.sensor for lat in latency], dtype=float)
        self.actuation = np.array([lat.actuation for lat in latency], dtype=float)
        scale = [1.0] * n if odometry_scale is None else list(odometry_scale)
        self.scale = np.array(scale, dtype=float)
        self.loop = VectorLoop(loops)
        self.plan = BatchPlan(
            max_speed=np.array([lim.max_speed for lim in limits], dtype=float),
            max_accel=np.array([lim.max_accel for lim in limits], dtype=float),
            max_decel=np.array([lim.max_decel for lim in limits], dtype=float),
            loop=self.loop,
            period=np.full(n, self.period),
        )
        # Commands in flight: a ring of the last `slots` commands (all cars send every tick).
        longest = float(np.max(self.sensor + self.actuation, initial=0.0)) + odom_timeout
        self.slots = math.ceil(longest / self.period) + 3
        self._effect = np.full((n, self.slots), np.nan)  # s, when each command takes effect
        self._sent = np.zeros((n, self.slots))  # m/s
        self._count = 0  # commands recorded per car so far
        self.goal = np.full(n, np.nan)  # m along the path from the origin; nan: no goal
        self.origin = np.full(n, np.nan)  # m, raw odometry position the goal is measured from
        self.odom_position = np.full(n, np.nan)  # m, newest raw odometry travel
        self.odom_speed = np.zeros(n)  # m/s, newest raw odometry speed
        self.odom_stamp = np.full(n, -np.inf)  # s
        self.done = np.zeros(n, dtype=bool)
        self.phase = np.full(n, BatchPhase.IDLE, dtype=np.int8)
        self.predicted = np.zeros(n)  # m at effect time of the last command
        self.target = np.full(n, np.nan)  # m/s, the law's target of the last period (nan: held, not driven)
        # The limit-cycle guard, as in `Navigation`: reversals of the command per goal, and the
        # open-loop move under way for the (rare) cars whose guard engaged.
        # The rest window, as in `Navigation`: running sums of the odometry at rest since the car
        # came to rest (n, St, Stt, Ss, Sss, Sts; t from the first sample, kept in rest_t0).
        self.rest = np.zeros((6, n))
        self.rest_t0 = np.full(n, np.nan)
        self.reversals = np.zeros(n, dtype=np.int32)
        self.last_sign = np.zeros(n, dtype=np.int8)
        self.guard = np.zeros(n, dtype=bool)
        self.playback = np.empty(n, dtype=object)  # a list of commands [m/s] per car
        self.model = np.empty(n, dtype=object)  # each car's (limits, loop), for its open-loop moves
        for car in range(n):
            self.playback[car] = []
            self.model[car] = (limits[car], loops[car])

    def take(self, idx: NDArray[np.intp]) -> BatchNavigation:
        """The controllers of the cars at `idx` (drop finished cars from a batch)."""
        new = object.__new__(BatchNavigation)
        for name, value in vars(self).items():
            if name != "rest":
                setattr(new, name, value[idx] if isinstance(value, np.ndarray) else value)
        new.rest = self.rest[:, idx]
        new.loop = self.loop.take(idx)
        new.plan = self.plan.take(idx)
        new.size = len(idx)
        return new

    # -- inputs ---------------------------------------------------------------------------------
    def set_goal(self, distance: Array) -> None:
        """Drive `distance` [m] (signed), measured from each car's newest odometry."""
        self.goal = np.asarray(distance, dtype=float).copy()
        self.origin = self.odom_position.copy()  # nan where none yet: the first one anchors
        self.done[:] = False
        self.rest[:] = 0.0
        self.rest_t0[:] = np.nan
        self.reversals[:], self.last_sign[:], self.guard[:] = 0, 0, False
        for moves in self.playback:
            moves.clear()

    def update_odometry(self, idx: NDArray[np.intp], position: Array, speed: Array, stamp: Array) -> None:
        """Newest odometry of the cars at `idx`: travel [m], speed [m/s], stamp [s] (increasing)."""
        self.odom_position[idx] = position
        self.odom_speed[idx] = speed
        self.odom_stamp[idx] = stamp
        unanchored = idx[np.isnan(self.origin[idx]) & ~np.isnan(self.goal[idx])]
        self.origin[unanchored] = self.odom_position[unanchored]
        # The rest window (see `Navigation._watch_rest`): odometry taken while nothing drives.
        measured_at = self.odom_stamp[idx] - self.sensor[idx]
        resting = (np.abs(self.odom_speed[idx] / self.scale[idx]) <= self.rest_speed) & self._all_zero_since(
            measured_at, idx
        )
        still, moving = idx[resting], idx[~resting]
        self.rest[:, moving] = 0.0
        self.rest_t0[moving] = np.nan
        fresh = still[np.isnan(self.rest_t0[still])]
        self.rest_t0[fresh] = measured_at[resting][np.isnan(self.rest_t0[still])]
        t = self.odom_stamp[still] - self.sensor[still] - self.rest_t0[still]
        s = (self.odom_position[still] - self.origin[still]) / self.scale[still]
        s = np.where(np.isnan(s), 0.0, s)
        self.rest[:, still] += np.stack([np.ones_like(t), t, t * t, s, s * s, t * s])

    # -- the control step -----------------------------------------------------------------------
    def run(self, now: float) -> Array:
        """Velocity commands [m/s] to send at `now` [s]; call it once per control period."""
        n = self.size
        velocity = np.zeros(n)
        has = np.isfinite(self.odom_stamp)
        stale = has & (now - self.odom_stamp > self.odom_timeout)
        no_goal = np.isnan(self.goal)
        self.phase[:] = np.where(~has, BatchPhase.NO_ODOMETRY, np.where(stale, BatchPhase.STALE, BatchPhase.IDLE))
        idx = np.flatnonzero(has & ~stale & ~no_goal)
        self.target[:] = np.where(np.isin(np.arange(n), idx), self.target, np.nan)
        if idx.size:
            velocity[idx] = self._control(idx, now)
        self._record(now, velocity)
        return velocity

    def _control(self, idx: NDArray[np.intp], now: float) -> Array:
        sub = self if idx.size == self.size else self.take(idx)
        scale = sub.scale
        measured_at = sub.odom_stamp - sub.sensor
        measured = (sub.odom_position - sub.origin) / scale
        measured_speed = sub.odom_speed / scale
        position, speed = sub._predict(measured, measured_speed, measured_at, now + sub.actuation)
        zero_since = sub._all_zero_since(measured_at)
        goal = sub.goal
        to_go = goal - position
        measured_error = goal - measured
        done = sub.done & ~(np.abs(measured_error) > self.rearm_distance)
        at_rest = (np.abs(measured_speed) <= self.rest_speed) & zero_since
        guard = sub.guard
        if guard.any():  # rest despite a wrong dead time
            doubt = measured_at - LATENCY_DOUBT * (sub.sensor + sub.actuation)
            at_rest &= ~guard | sub._all_zero_since(doubt)
        roll = sub.loop.propagate(speed, np.zeros(idx.size), np.full(idx.size, _FOREVER_S))[1]
        settled = (np.abs(roll) <= 0.01 * self.tolerance) | (speed == 0.0)
        done |= settled & _rest_confirms(sub.rest, goal, self.tolerance)
        stopped = (np.abs(speed) <= self.rest_speed) & zero_since
        landing = to_go - np.where(speed != 0.0, roll, 0.0)  # where zero commands leave each car
        settle = ~done & ~guard & (np.abs(landing) <= self.tolerance) & (stopped | sub._quiet(speed))
        velocity = np.zeros(idx.size)
        drive = np.flatnonzero(~done & ~settle & ~guard)
        if drive.size:
            plan = sub.plan if drive.size == idx.size else sub.plan.take(drive)
            previous = sub.target[drive]
            snap = np.full(drive.size, _SNAP * self.tolerance)
            target = plan.target_speed(to_go[drive], speed[drive], snap, previous)
            command = plan.loop.command_for(speed[drive], target, plan.period)
            velocity[drive] = np.where(np.isfinite(command), command, 0.0)
            self._watch_for_limit_cycle(idx[drive], velocity[drive])
        phase = np.where(done, BatchPhase.DONE, np.where(settle, BatchPhase.SETTLE, BatchPhase.DRIVE))
        for i in np.flatnonzero(guard):
            moves = self.playback[idx[i]]
            if done[i]:
                moves.clear()
                continue
            decided = rest_mean_error(*sub.rest[:, i]) <= 0.5 * self.tolerance and bool(settled[i])
            left = float(goal[i] - sub.rest[3, i] / sub.rest[0, i]) if decided else float(to_go[i])
            if not moves and at_rest[i] and decided and abs(left) > self.tolerance:
                limits, loop = sub.model[i]
                car_plan = StepPlan.build(limits, loop, self.period)
                moves.extend(open_loop_move(car_plan, self.tolerance, left, float(speed[i])))
            if moves:
                velocity[i], phase[i] = moves.pop(0), BatchPhase.CORRECT
            else:
                phase[i] = BatchPhase.SETTLE
        targets = np.full(idx.size, np.nan)
        if drive.size:
            targets[drive] = target
        self.done[idx] = done
        self.predicted[idx] = position
        self.target[idx] = targets
        self.phase[idx] = phase
        return velocity

    def _watch_for_limit_cycle(self, cars: NDArray[np.intp], velocity: Array) -> None:
        """Count command reversals per car; latch the guard at LIMIT_CYCLE_REVERSALS."""
        sign = np.sign(velocity).astype(np.int8)
        last = self.last_sign[cars]
        self.reversals[cars] += (sign != 0) & (last != 0) & (sign != last)
        self.last_sign[cars] = np.where(sign != 0, sign, last)
        self.guard[cars] |= self.reversals[cars] >= LIMIT_CYCLE_REVERSALS

    def _predict(self, position: Array, speed: Array, measured_at: Array, until: Array) -> tuple[Array, Array]:
        """State at `until` pushed through the commands in flight (see `prediction.predict`)."""
        t, s, v, u = measured_at.copy(), position.copy(), speed.copy(), speed.copy()
        halted = np.zeros(self.size, dtype=bool)
        for j in range(max(self._count - self.slots, 0), self._count):
            col = j % self.slots
            effect, sent = self._effect[:, col], self._sent[:, col]
            taken = ~halted & (effect <= t + TIME_EPS)
            u = np.where(taken, sent, u)
            halted |= ~taken & (effect >= until - TIME_EPS)
            move = ~halted & ~taken
            if move.any():
                v_new, ds = self.loop.propagate(v, u, np.where(move, effect - t, 0.0))
                v, s = np.where(move, v_new, v), np.where(move, s + ds, s)
                t, u = np.where(move, effect, t), np.where(move, sent, u)
        rest = until > t
        v_end, ds = self.loop.propagate(v, u, np.where(rest, until - t, 0.0))
        return np.where(rest, s + ds, s), np.where(rest, v_end, v)

    def _all_zero_since(self, time: Array, idx: NDArray[np.intp] | None = None) -> NDArray[np.bool_]:
        """Is every command from the one in effect at `time` [s] on zero (per car, or per car at `idx`)?"""
        zero = np.ones(self.size if idx is None else idx.size, dtype=bool)
        for j in range(max(self._count - self.slots, 0), self._count):
            effect, sent = self._effect[:, j % self.slots], self._sent[:, j % self.slots]
            if idx is not None:
                effect, sent = effect[idx], sent[idx]
            zero = np.where(effect <= time + TIME_EPS, sent == 0.0, zero & (sent == 0.0))
        return zero

    def _quiet(self, speed: Array) -> NDArray[np.bool_]:
        """Would commanding 0 now move each car less than 1 % of the tolerance?"""
        negligible = 0.01 * self.tolerance
        roll = np.abs(self.loop.propagate(speed, np.zeros_like(speed), np.full(speed.shape, _FOREVER_S))[1])
        slow = (np.abs(speed) * self.period <= negligible) & (np.abs(speed) <= self.plan.down)
        quiet: NDArray[np.bool_] = slow & (roll <= negligible)
        return quiet

    def _record(self, now: float, velocity: Array) -> None:
        col = self._count % self.slots
        self._effect[:, col] = now + self.actuation
        self._sent[:, col] = velocity
        self._count += 1
