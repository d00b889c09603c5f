"""N one-dimensional cars and their controllers in one numpy loop: sweeps at millions of steps/s.

The batch runs the closed loop of `run_drive` — same car model, same event timing (a command
acts at its exact arrival time, position integrates exactly within a 5 ms step), same
controller (`BatchNavigation`, i.e. `Navigation` on raw odometry) and the same measurements —
for cars that move along their path only (no pose, no lidar). Noise-free, a car's result
equals `run_drive`'s to within 1e-9 m (tests/sim/test_batch.py). Noise comes from a
counter-based generator keyed by each drive's seed, so a drive's result does not depend on
which batch (or Dask worker) ran it; it is not the single-car simulator's random stream.

Limits of the batch form: one control rate and one simulator step per batch, the control
period a whole number of steps; odometry errors are position noise (along the path), speed
noise and scale error, and the only fault is random message loss (`faults.drop_rate`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from f110nav.core.batch_navigation import BatchNavigation
from f110nav.core.limits import Latency, MotionLimits
from f110nav.core.prediction import TIME_EPS
from f110nav.core.profile import optimal_time
from f110nav.core.speed_loop import FirstOrder, SpeedLoop
from f110nav.core.vector_loop import Array, VectorLoop
from f110nav.errors import ConfigError
from f110nav.sim.car import CarModel, OdometryFaults
from f110nav.sim.closed_loop import LIMIT_SLACK, REST_SPEED_MPS, SPEED_SLACK_MPS, DriveResult

#: Drop finished cars from the arrays once they are this fraction of the batch.
_COMPACT_FRACTION = 0.25
_SUPPORTED_FAULTS = {"drop_rate"}


@dataclass(frozen=True)
class DriveSpec:
    """One drive of a sweep: the goal, the judged limits, the true car and what the controller assumes.

    latency / speed_loop / odometry_scale: the controller's model (default: the car's true
    latency, speed loop and 1 + scale error, as `navigation_for` tells it); seed: noise stream.
    """

    distance: float  # m, signed
    limits: MotionLimits
    car: CarModel
    latency: Latency | None = None
    speed_loop: SpeedLoop | None = None
    odometry_scale: float | None = None
    seed: int = 0

    @property
    def assumed_latency(self) -> Latency:
        return self.car.latency if self.latency is None else self.latency

    @property
    def assumed_loop(self) -> SpeedLoop:
        return self.car.controller_speed_loop() if self.speed_loop is None else self.speed_loop

    @property
    def assumed_scale(self) -> float:
        return 1.0 + self.car.odometry.scale_error if self.odometry_scale is None else self.odometry_scale


#: The per-drive numbers both engines report (a row of a sweep).
OUTCOME_FIELDS = (
    "final_error_m",
    "time_s",
    "optimal_time_s",
    "excess_time_s",
    "dead_time_s",
    "control_period_s",
    "max_speed_mps",
    "max_accel_mps2",
    "max_decel_mps2",
    "overshoot_m",
    "violations",
    "completed",
)


def outcome_of(result: DriveResult) -> dict[str, float]:
    """The `OUTCOME_FIELDS` of a single-car drive."""
    sign = 1.0 if result.distance >= 0 else -1.0
    overshoot = float(np.max(sign * result.travel, initial=0.0)) - abs(result.distance)
    return {
        "final_error_m": result.final_error_m,
        "time_s": result.time_s,
        "optimal_time_s": result.optimal_time_s,
        "excess_time_s": result.excess_time_s,
        "dead_time_s": result.dead_time_s,
        "control_period_s": result.control_period_s,
        "max_speed_mps": result.max_speed_mps,
        "max_accel_mps2": result.max_accel_mps2,
        "max_decel_mps2": result.max_decel_mps2,
        "overshoot_m": max(overshoot, 0.0),
        "violations": float(len(result.violations)),
        "completed": float(result.completed),
    }


def run_batch(
    specs: Sequence[DriveSpec], control_rate: float, *, hold: float = 0.5, warmup: float = 0.5
) -> dict[str, Array]:
    """Drive every spec as `run_drive` would (on raw odometry); arrays of `OUTCOME_FIELDS`,
    plus `car_steps`: the simulator steps each car took (warm-up included)."""
    if not specs:
        return {name: np.zeros(0) for name in (*OUTCOME_FIELDS, "car_steps")}
    return _Batch(specs, control_rate, hold=hold, warmup=warmup).run()


def unsupported(car: CarModel, control_rate: float) -> ConfigError | None:
    """Why the batch engine cannot drive `car` at `control_rate` (None: it can)."""
    if car.integration != "exact":
        return ConfigError(
            "car.integration", '"exact" in the batch engine (use the single-car engine)', car.integration
        )
    if isinstance(car.speed_loop, FirstOrder) and car.speed_loop.rest_gain != 1.0:
        return ConfigError(
            "speed_loop.rest_gain", "1 in the batch engine (use the single-car engine)", car.speed_loop.rest_gain
        )
    if car.odometry.stamp != "publication":
        return ConfigError("odometry.stamp", '"publication" in the batch engine', car.odometry.stamp)
    clean = OdometryFaults()
    changed = {k for k in OdometryFaults.__dataclass_fields__ if getattr(car.faults, k) != getattr(clean, k)}
    if changed - _SUPPORTED_FAULTS:
        return ConfigError("faults", "only drop_rate in the batch engine (use the single-car engine)", sorted(changed))
    per_step = 1.0 / (control_rate * car.step)
    if abs(per_step - round(per_step)) > 1e-9 or round(per_step) < 1:
        allowed = f"a rate whose period is a whole number of {car.step:g} s steps (batch engine)"
        return ConfigError("control_rate", allowed, control_rate)
    return None


def _check(specs: Sequence[DriveSpec], control_rate: float) -> tuple[float, int]:
    step = specs[0].car.step
    for car in {id(s.car): s.car for s in specs}.values():  # cars are usually shared
        if car.step != step:
            raise ConfigError("car.step", f"the same simulator step in one batch ({step:g} s)", car.step)
        error = unsupported(car, control_rate)
        if error is not None:
            raise error
    return step, round(1.0 / (control_rate * step))


class _Batch:
    """The state of one batch run; arrays are per live car, `ids` maps them to the specs."""

    def __init__(self, specs: Sequence[DriveSpec], control_rate: float, *, hold: float, warmup: float) -> None:
        n = len(specs)
        self.period = 1.0 / control_rate
        self.step, self.per_tick = _check(specs, control_rate)
        self.hold = hold
        cars = [s.car for s in specs]
        loops = {id(s.car): s.car.controller_speed_loop() for s in specs if s.speed_loop is None}
        self.nav = BatchNavigation(
            [s.limits for s in specs],
            [s.assumed_latency for s in specs],
            [loops[id(s.car)] if s.speed_loop is None else s.speed_loop for s in specs],
            control_rate,
            odometry_scale=[s.assumed_scale for s in specs],
        )
        self.loop = VectorLoop([c.speed_loop for c in cars])

        def arr(values: Sequence[float]) -> Array:
            return np.array(values, dtype=float)

        self.ids = np.arange(n)
        self.distance = arr([s.distance for s in specs])
        self.toward = np.where(self.distance >= 0.0, 1.0, -1.0)  # sign of travel toward the goal
        self.sensor = arr([c.latency.sensor for c in cars])
        self.actuation = arr([c.latency.actuation for c in cars])
        self.car_max_speed = arr([c.max_speed for c in cars])
        self.timeout = arr([c.command_timeout for c in cars])
        self.scale = 1.0 + arr([c.odometry.scale_error for c in cars])
        self.position_noise = arr([c.odometry.position_noise for c in cars])
        self.speed_noise = arr([c.odometry.speed_noise for c in cars])
        self.drop_rate = arr([c.faults.drop_rate for c in cars])
        self.seed = np.array([s.seed for s in specs], dtype=np.uint64)
        self.max_speed = arr([s.limits.max_speed for s in specs])
        self.max_accel = arr([s.limits.max_accel for s in specs])
        self.max_decel = arr([s.limits.max_decel for s in specs])
        t_star = arr([optimal_time(s.distance, s.limits) for s in specs])
        self.limit = 2.0 * t_star + self.sensor + self.actuation + 5.0
        # Warm-up as run_drive does it, per car; the batch starts at the earliest and each car
        # samples odometry on its own phase (as if its simulator had started at its own time).
        warm = [
            math.ceil((max(warmup, 0.0) + c.latency.sensor + 2.0 / c.odom_rate + c.step) / self.period) for c in cars
        ]
        self.first_tick = -max(warm)
        self.t0 = self.first_tick * self.period
        self.start = -self.first_tick * self.per_tick  # boundary index of t = 0
        self.odom_every = np.array([round(1.0 / (c.odom_rate * c.step)) for c in cars], dtype=np.int64)
        self.odom_phase = (np.array(warm, dtype=np.int64) - max(warm)) * -self.per_tick
        # True state.
        self.v = np.zeros(n)
        self.travel = np.zeros(n)
        self.odom_travel = np.zeros(n)
        self.u = np.zeros(n)
        self.cmd_arrival = np.full(n, -np.inf)
        self.next_cmd = np.full(n, self.first_tick, dtype=np.int64)  # tick index of the next pending command
        self.sent_ring = max(2, math.ceil(float(np.max(self.actuation)) / self.period) + 3)
        self.sent = np.zeros((n, self.sent_ring))
        # Odometry in flight: a ring per car of (delivery time, travel, speed).
        self.odom_ring = max(2, math.ceil(float(np.max(self.sensor)) * max(c.odom_rate for c in cars)) + 3)
        self.odom_time = np.zeros((n, self.odom_ring))
        self.odom_pos = np.zeros((n, self.odom_ring))
        self.odom_vel = np.zeros((n, self.odom_ring))
        self.odom_written = np.zeros(n, dtype=np.int64)
        self.odom_read = np.zeros(n, dtype=np.int64)
        self.odom_count = np.zeros(n, dtype=np.uint64)  # samples taken (noise counter)
        # Measurements since the goal (t >= 0).
        self.at_goal = np.zeros(n)
        self.peak_speed = np.zeros(n)
        self.peak_travel = np.zeros(n)  # signed toward the goal
        self.last_moving = np.full(n, -1, dtype=np.int64)  # boundary index of the last moving sample
        self.prev_tick_speed = np.full(n, np.nan)
        self.peak_rise = np.zeros(n)
        self.peak_fall = np.zeros(n)
        self.reversal_need = np.zeros(n)
        self.done_at = np.full(n, np.nan)
        self.live = np.ones(n, dtype=bool)
        self.out = {name: np.zeros(n) for name in (*OUTCOME_FIELDS, "car_steps")}
        self.out["optimal_time_s"][:] = t_star
        self.out["dead_time_s"][:] = self.sensor + self.actuation
        self.out["control_period_s"][:] = self.period

    # -- the loop ---------------------------------------------------------------------------------
    def run(self) -> dict[str, Array]:
        j = 0  # boundary index; time t0 + j * step
        tick = self.first_tick
        while self.ids.size:
            now = tick * self.period
            self._tick(tick, now, j)
            if not self.ids.size:
                break
            for _ in range(self.per_tick):
                self._step(j, tick)
                j += 1
            tick += 1
        self.out["excess_time_s"] = self.out["time_s"] - self.out["optimal_time_s"]
        return self.out

    def _tick(self, tick: int, now: float, j: int) -> None:
        nav = self.nav
        if tick == 0:
            self.at_goal = self.travel.copy()
            nav.set_goal(self.distance)
            self._watch(j)
        self._deliver(now)
        velocity = nav.run(now)
        self.sent[:, tick % self.sent_ring] = velocity
        if tick < 0:
            return
        speed = self.v
        prev = self.prev_tick_speed
        seen = ~np.isnan(prev)
        same_side = seen & (prev * speed >= 0.0)
        change = np.abs(speed) - np.abs(prev)
        self.peak_rise = np.where(same_side, np.maximum(self.peak_rise, change), self.peak_rise)
        self.peak_fall = np.where(same_side, np.maximum(self.peak_fall, -change), self.peak_fall)
        need = np.abs(prev) / self.max_decel + np.abs(speed) / self.max_accel
        self.reversal_need = np.where(seen & ~same_side, np.maximum(self.reversal_need, need), self.reversal_need)
        self.prev_tick_speed = speed.copy()
        self.done_at = np.where(nav.done, np.where(np.isnan(self.done_at), now, self.done_at), np.nan)
        held = (now - self.done_at) >= self.hold  # nan compares False
        finished = self.live & (held | (now >= self.limit))
        if finished.any():
            self._finish(np.flatnonzero(finished), j)

    def _step(self, j: int, tick: int) -> None:
        """Move every car from boundary j to j + 1, applying commands at their arrival times."""
        t_next = self.t0 + (j + 1) * self.step
        cur = np.full(self.ids.size, self.t0 + j * self.step)
        while True:
            arrival = self.next_cmd * self.period + self.actuation
            due = np.flatnonzero((self.next_cmd <= tick) & (arrival < t_next - TIME_EPS))
            if not due.size:
                break
            at = np.maximum(arrival[due], cur[due])
            self._move(due, cur[due], at - cur[due])
            cur[due] = at
            cmd = self.sent[due, self.next_cmd[due] % self.sent_ring]
            limit = self.car_max_speed[due]
            self.u[due] = np.maximum(-limit, np.minimum(limit, cmd))
            self.cmd_arrival[due] = at
            self.next_cmd[due] += 1
        self._move(None, cur, t_next - cur)
        if j + 1 > self.start:
            self._watch(j + 1)
        sample = np.flatnonzero((j + 1 - self.odom_phase) % self.odom_every == 0)
        if sample.size:
            self._sample(sample, t_next)

    def _move(self, idx: NDArray[np.intp] | None, t: Array, dt: Array) -> None:
        sel = slice(None) if idx is None else idx
        fresh = t - self.cmd_arrival[sel] <= self.timeout[sel] + 1e-12
        u = np.where(fresh, self.u[sel], 0.0)
        loop = self.loop if idx is None else self.loop.take(idx)
        v, ds = loop.propagate(self.v[sel], u, dt)
        self.v[sel] = v
        self.travel[sel] = self.travel[sel] + ds
        self.odom_travel[sel] = self.odom_travel[sel] + ds * self.scale[sel]

    def _watch(self, boundary: int) -> None:
        """Measurements at a step boundary (the goal's, t = 0, and every later one)."""
        speed = np.abs(self.v)
        self.peak_speed = np.maximum(self.peak_speed, speed)
        self.last_moving = np.where(speed > REST_SPEED_MPS, boundary, self.last_moving)
        self.peak_travel = np.maximum(self.peak_travel, self.toward * (self.travel - self.at_goal))

    def _sample(self, idx: NDArray[np.intp], now: float) -> None:
        count = self.odom_count[idx]
        self.odom_count[idx] = count + np.uint64(1)
        seed = self.seed[idx]
        if self.drop_rate[idx].any():
            kept = _uniform(seed, count, 0) >= self.drop_rate[idx]
            idx, count, seed = idx[kept], count[kept], seed[kept]
        position = self.odom_travel[idx]
        speed = self.v[idx] * self.scale[idx]
        # Zero noise adds exactly zero: skipping the draws then changes no number.
        if self.position_noise[idx].any():
            position = position + self.position_noise[idx] * _normal(seed, count, 1)
        if self.speed_noise[idx].any():
            speed = speed * (1.0 + self.speed_noise[idx] * _normal(seed, count, 3))
        col = self.odom_written[idx] % self.odom_ring
        self.odom_time[idx, col] = now + self.sensor[idx]
        self.odom_pos[idx, col] = position
        self.odom_vel[idx, col] = speed
        self.odom_written[idx] += 1

    def _deliver(self, now: float) -> None:
        """Hand each car's delivered odometry to its controller, oldest first (as `run_drive`
        does: the controller's rest window counts every message)."""
        rows = np.arange(self.ids.size)
        for _ in range(self.odom_ring):
            pending = self.odom_read < self.odom_written
            col = self.odom_read % self.odom_ring
            arrived = np.flatnonzero(pending & (self.odom_time[rows, col] <= now + 1e-9))
            if not arrived.size:
                break
            col = col[arrived]
            self.nav.update_odometry(
                arrived, self.odom_pos[arrived, col], self.odom_vel[arrived, col], self.odom_time[arrived, col]
            )
            self.odom_read[arrived] += 1

    def _finish(self, idx: NDArray[np.intp], j: int) -> None:
        """Write the outcome of the cars at `idx`, which end their drive at boundary j."""
        ids = self.ids[idx]
        out = self.out
        last = self.last_moving[idx]
        # As run_drive: at rest from the boundary after the last moving one (or the end).
        time_s = self.t0 + self.step * np.minimum(last + 1, j).astype(float)
        out["time_s"][ids] = np.where(last >= 0, time_s, 0.0)
        out["final_error_m"][ids] = self.distance[idx] - (self.travel[idx] - self.at_goal[idx])
        out["max_speed_mps"][ids] = self.peak_speed[idx]
        out["max_accel_mps2"][ids] = self.peak_rise[idx] / self.period
        out["max_decel_mps2"][ids] = self.peak_fall[idx] / self.period
        out["overshoot_m"][ids] = np.maximum(self.peak_travel[idx] - np.abs(self.distance[idx]), 0.0)
        slack = 1.0 + LIMIT_SLACK
        violations = (
            (self.peak_speed[idx] > self.max_speed[idx] + SPEED_SLACK_MPS).astype(float)
            + (out["max_accel_mps2"][ids] > self.max_accel[idx] * slack)
            + (out["max_decel_mps2"][ids] > self.max_decel[idx] * slack)
            + (self.reversal_need[idx] > self.period * slack)
        )
        out["violations"][ids] = violations
        out["completed"][ids] = ~np.isnan(self.done_at[idx])
        out["car_steps"][ids] = j
        self.live[idx] = False
        if not self.live.any() or (~self.live).mean() >= _COMPACT_FRACTION:
            self._keep(np.flatnonzero(self.live))

    def _keep(self, idx: NDArray[np.intp]) -> None:
        """Drop the finished cars from every per-car array."""
        shape = self.ids.shape
        for name, value in list(vars(self).items()):
            if isinstance(value, np.ndarray) and value.shape[:1] == shape:
                setattr(self, name, value[idx])
        self.loop = self.loop.take(idx)
        self.nav = self.nav.take(idx)


# -- a counter-based random stream: the same numbers for a drive in any batch ------------------
_MASK = np.uint64(0xFFFFFFFFFFFFFFFF)


def _mix(x: NDArray[np.uint64]) -> NDArray[np.uint64]:
    """splitmix64 finaliser."""
    with np.errstate(over="ignore"):
        x = (x ^ (x >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        x = (x ^ (x >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        return x ^ (x >> np.uint64(31))


def _uniform(seed: NDArray[np.uint64], counter: NDArray[np.uint64], stream: int) -> Array:
    """Uniform numbers in [0, 1) from (seed, counter, stream)."""
    with np.errstate(over="ignore"):
        key = _mix(seed * np.uint64(0x9E3779B97F4A7C15) + np.uint64(stream))
        bits = _mix(key ^ (counter * np.uint64(0xD1B54A32D192ED03)))
    result: Array = (bits >> np.uint64(11)).astype(float) * (1.0 / 9007199254740992.0)
    return result


def _normal(seed: NDArray[np.uint64], counter: NDArray[np.uint64], stream: int) -> Array:
    """Standard normal numbers (Box-Muller on streams `stream` and `stream + 1`)."""
    u1 = 1.0 - _uniform(seed, counter, stream)  # (0, 1]
    u2 = _uniform(seed, counter, stream + 1)
    result: Array = np.sqrt(-2.0 * np.log(u1)) * np.cos(2.0 * np.pi * u2)
    return result
