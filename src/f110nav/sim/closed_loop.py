"""The closed loop: a controller driving the embedded car, and what the drive measured.

The controller runs at its control rate on the simulator's clock; odometry reaches it when the
car delivers it (after sensor latency) and its commands reach the car one actuation latency
later. Before the goal the car stands for a moment so that odometry is flowing when the goal
arrives at t = 0, as on a real car.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from f110nav.core.learning import LearnedModel
from f110nav.core.limits import MotionLimits, validate_control_rate
from f110nav.core.navigation import Controller, DriveCommand, NavStatus
from f110nav.core.profile import optimal_time
from f110nav.errors import ConfigError, require_range
from f110nav.sim.car import CarModel, CarSimulator, OdometryMsg

#: Below this true speed [m/s] the car counts as at rest (0.1 mm/s).
REST_SPEED_MPS = 1e-4
#: Numerical slack on the speed limit [m/s] (a micrometre per second).
SPEED_SLACK_MPS = 1e-6
#: Relative slack on the acceleration limits when checking a drive (the issue's 1 %).
LIMIT_SLACK = 0.01


class DriveObserver(Protocol):
    """Sees everything a drive produces (a recorder, a live plot); simulator times [s]."""

    def odometry(self, msg: OdometryMsg) -> None: ...

    def command(self, now: float, command: DriveCommand) -> None: ...

    def true_pose(self, now: float, x: float, y: float, theta: float) -> None: ...

    def status(self, now: float, status: NavStatus, command: DriveCommand) -> None: ...


@dataclass
class ControlTrace:
    """What the controller did at each control tick."""

    t: list[float] = field(default_factory=list)
    true_speed: list[float] = field(default_factory=list)  # m/s, the car's at the tick
    true_travel: list[float] = field(default_factory=list)  # m, the car's since the goal
    velocity: list[float] = field(default_factory=list)  # m/s commanded
    measured: list[float] = field(default_factory=list)  # m, the controller's estimate of its progress
    odometry: list[float] = field(default_factory=list)  # m, raw odometry progress (scale-corrected)
    jumps: list[int] = field(default_factory=list)  # odometry jumps absorbed (re-anchorings) so far
    predicted: list[float] = field(default_factory=list)  # m at effect time
    predicted_speed: list[float] = field(default_factory=list)  # m/s at effect time
    phase: list[str] = field(default_factory=list)


@dataclass(frozen=True)
class DriveResult:
    """The numbers of one drive (SI units; times from the goal at t = 0)."""

    distance: float
    curvature: float
    final_error_m: float  # goal minus true travel
    odometry_error_m: float  # goal minus raw odometry travel (scale-corrected, never re-anchored)
    time_s: float  # when the car came to rest for good
    optimal_time_s: float  # T* from the limits
    max_speed_mps: float
    max_accel_mps2: float  # peak |speed| rise over a control period / period
    max_decel_mps2: float
    violations: tuple[str, ...]
    completed: bool  # the controller reported done before the time limit
    control_period_s: float
    dead_time_s: float  # true sensor + actuation latency
    t: NDArray[np.float64]
    speed: NDArray[np.float64]
    travel: NDArray[np.float64]
    control: ControlTrace
    learned: LearnedModel | None = None  # what the controller learned of the car, if it learns

    @property
    def reanchors(self) -> int:
        """Odometry jumps the controller re-anchored on during the drive."""
        return (self.control.jumps[-1] - self.control.jumps[0]) if self.control.jumps else 0

    @property
    def excess_time_s(self) -> float:
        return self.time_s - self.optimal_time_s

    def summary(self) -> dict[str, object]:
        """The JSON-able numbers."""
        return {
            "distance_m": self.distance,
            "curvature_per_m": self.curvature,
            "final_error_m": self.final_error_m,
            "odometry_error_m": self.odometry_error_m,
            "time_s": self.time_s,
            "optimal_time_s": self.optimal_time_s,
            "excess_time_s": self.excess_time_s,
            "dead_time_s": self.dead_time_s,
            "control_period_s": self.control_period_s,
            "max_speed_mps": self.max_speed_mps,
            "max_accel_mps2": self.max_accel_mps2,
            "max_decel_mps2": self.max_decel_mps2,
            "violations": list(self.violations),
            "completed": self.completed,
            "reanchors": self.reanchors,
            "learned": None if self.learned is None else self.learned.as_dict(),
        }


def run_drive(
    controller: Controller,
    car: CarModel,
    *,
    distance: float,
    limits: MotionLimits,
    control_rate: float,
    curvature: float = 0.0,
    seed: int = 0,
    max_time: float | None = None,
    hold: float = 0.5,
    warmup: float = 0.5,
    on_tick: Callable[[float, Controller], None] | None = None,
    observer: DriveObserver | None = None,
    call_quantum: float = 0.0,
) -> DriveResult:
    """Drive `distance` [m] along `curvature` [1/m] with `controller` on `car`; measure it.

    `limits` are the ones the drive is judged by (T*, violations); `hold` [s] is how long the
    car must stay put after the controller says done, to show that nothing creeps; `warmup`
    [s] how long the car stands with odometry flowing before the goal. `on_tick`
    is called before each control step (after odometry), e.g. to change the goal mid-drive;
    `observer` sees every odometry message, command, true pose and status (e.g. a recorder).
    `call_quantum` [s]: the controller runs on a coarser clock, as under a gym that steps its
    physics every `call_quantum` s: each call waits for the first multiple of it at or after
    its due time (40 Hz on 10 ms: calls 30, 20, 30, 20 ms apart).
    """
    return run_goals(
        controller,
        car,
        goals=[(distance, curvature)],
        limits=limits,
        control_rate=control_rate,
        seed=seed,
        max_time=max_time,
        hold=hold,
        warmup=warmup,
        on_tick=on_tick,
        observer=observer,
        call_quantum=call_quantum,
    )[0]


def drive_time_limit(t_star: float, car: CarModel) -> float:
    """How long [s] a goal may take before the drive counts as not done: twice the optimum,
    the car's dead time and 5 s to settle (a correction from rest)."""
    return 2.0 * t_star + car.latency.total + 5.0


def warmup_ticks(warmup: float, car: CarModel, period: float) -> int:
    """Control periods run before the first goal: `warmup` [s] plus what the first odometry
    needs to arrive."""
    return math.ceil((max(warmup, 0.0) + car.latency.sensor + 2.0 / car.odom_rate + car.step) / period)


def run_goals(
    controller: Controller,
    car: CarModel,
    *,
    goals: Sequence[tuple[float, float]],
    limits: MotionLimits,
    control_rate: float,
    seed: int = 0,
    max_time: float | None = None,
    hold: float = 0.5,
    warmup: float = 0.5,
    on_tick: Callable[[float, Controller], None] | None = None,
    observer: DriveObserver | None = None,
    call_quantum: float = 0.0,
) -> list[DriveResult]:
    """`run_drive` for several (distance [m], curvature [1/m]) goals in a row, one controller
    and one car throughout: each goal is set once the previous one was done for `hold` s (or
    ran out of time), and measured from its own start (its times from 0 at its goal)."""
    check_command_timeout(control_rate, car)
    period = 1.0 / control_rate
    quantum = require_range("call_quantum", call_quantum, low=0.0, high=period, unit="s")
    ticks = warmup_ticks(warmup, car, period)
    sim = CarSimulator(car, seed=seed, start_time=-ticks * period)
    results: list[DriveResult] = []
    k = -ticks
    for index, (distance, curvature) in enumerate(goals):
        t_star = optimal_time(distance, limits)
        limit = max_time if max_time is not None else drive_time_limit(t_star, car)
        trace = ControlTrace()
        done_at: float | None = None
        start: float | None = None
        while True:
            now = k * period
            if quantum > 0.0:
                now = math.ceil(now / quantum - 1e-9) * quantum
            sim.advance_to(now)
            if k >= 0 and start is None:
                start = now
                controller.set_goal(distance, curvature)
            for msg in sim.take_odometry(now):
                controller.update_odometry(**msg.kwargs())
                if observer is not None:
                    observer.odometry(msg)
            if on_tick is not None and k >= 0:
                on_tick(now, controller)
            command = controller.run(now=now)
            sim.send(command, now)
            if observer is not None:
                observer.command(now, command)
                observer.true_pose(now, *sim.pose)
                observer.status(now, controller.status, command)
            k += 1
            if start is None:
                continue
            status = controller.status
            trace.t.append(now - start)
            trace.true_speed.append(sim.speed)
            trace.true_travel.append(sim.travel)
            trace.velocity.append(command.velocity)
            trace.measured.append(status.measured_position)
            trace.odometry.append(status.odometry_position)
            trace.jumps.append(status.jumps)
            trace.predicted.append(status.predicted_position)
            trace.predicted_speed.append(status.predicted_speed)
            trace.phase.append(status.phase.value)
            if controller.done and done_at is None:
                done_at = now
            elif not controller.done:
                done_at = None
            if (done_at is not None and now - done_at >= hold) or now - start >= limit:
                break
        assert start is not None
        last = index == len(goals) - 1
        end = math.inf if last else now
        result = _measure(sim, trace, distance, curvature, limits, t_star, start, end, completed=done_at is not None)
        results.append(replace(result, learned=controller.status.learned))
    return results


def check_command_timeout(control_rate: float, car: CarModel) -> None:
    """Refuse a control period at or beyond the car's command timeout: every command would
    expire before the next one arrives (the car stops and starts every period)."""
    rate = validate_control_rate(control_rate)
    if 1.0 / rate >= car.command_timeout:
        allowed = (
            f"above {1.0 / car.command_timeout:g} Hz: the car drops a command older than "
            f"its command timeout of {car.command_timeout:g} s"
        )
        raise ConfigError("control_rate", allowed, control_rate)


def _measure(
    sim: CarSimulator,
    control: ControlTrace,
    distance: float,
    curvature: float,
    limits: MotionLimits,
    t_star: float,
    start: float,
    end: float,
    *,
    completed: bool,
) -> DriveResult:
    """The numbers of the goal set at `start` [s] and left at `end` [s] (simulator time)."""
    t_all = np.asarray(sim.trace.t)
    first = int(np.searchsorted(t_all, start - 1e-9))
    stop = int(np.searchsorted(t_all, end + 1e-9)) if math.isfinite(end) else t_all.size
    t = t_all[first:stop] - start
    speed = np.asarray(sim.trace.speed)[first:stop]
    at_goal = control.true_travel[0]  # the simulator stood at the goal's tick itself
    travel = np.asarray(sim.trace.travel)[first:stop] - at_goal
    control.true_travel[:] = [x - at_goal for x in control.true_travel]
    moving = np.flatnonzero(np.abs(speed) > REST_SPEED_MPS)
    time_s = (
        float(t[moving[-1] + 1]) if moving.size and moving[-1] + 1 < t.size else (float(t[-1]) if moving.size else 0.0)
    )
    peak_speed, peak_accel, peak_decel, violations = _check_limits(
        speed, np.asarray(control.true_speed), np.asarray(control.t), limits
    )
    odometry_error = distance - control.odometry[-1] if control.odometry else distance
    period = float(np.median(np.diff(control.t))) if len(control.t) > 1 else 0.0
    return DriveResult(
        distance=distance,
        curvature=curvature,
        final_error_m=float(distance - travel[-1]),
        odometry_error_m=float(odometry_error),
        time_s=time_s,
        optimal_time_s=t_star,
        max_speed_mps=peak_speed,
        max_accel_mps2=peak_accel,
        max_decel_mps2=peak_decel,
        violations=tuple(violations),
        completed=completed,
        control_period_s=period,
        dead_time_s=sim.car.latency.total,
        t=t,
        speed=speed,
        travel=travel,
        control=control,
    )


def _check_limits(
    speed: NDArray[np.float64], tick_speed: NDArray[np.float64], tick_time: NDArray[np.float64], limits: MotionLimits
) -> tuple[float, float, float, list[str]]:
    """Peak |speed| (every step), and peak rise / fall of |speed| between control ticks [m/s^2]."""
    peak_speed = float(np.max(np.abs(speed))) if speed.size else 0.0
    violations = []
    if peak_speed > limits.max_speed + SPEED_SLACK_MPS:
        violations.append(f"speed {peak_speed:.4f} m/s > max_speed {limits.max_speed:g}")
    if tick_speed.size < 2:
        return peak_speed, 0.0, 0.0, violations
    v0, v1 = tick_speed[:-1], tick_speed[1:]
    dt = np.diff(tick_time)
    same_side = v0 * v1 >= 0.0
    change = ((np.abs(v1) - np.abs(v0)) / dt)[same_side]
    peak_accel = float(max(change.max(initial=0.0), 0.0))
    peak_decel = float(max(-change.min(initial=0.0), 0.0))
    slack = 1.0 + LIMIT_SLACK
    if peak_accel > limits.max_accel * slack:
        violations.append(f"accel {peak_accel:.3f} m/s^2 > max_accel {limits.max_accel:g}")
    if peak_decel > limits.max_decel * slack:
        violations.append(f"decel {peak_decel:.3f} m/s^2 > max_decel {limits.max_decel:g}")
    # An interval through zero both brakes and speeds up: its time must fit both at the limits.
    crossing = ~same_side
    need = np.abs(v0[crossing]) / limits.max_decel + np.abs(v1[crossing]) / limits.max_accel
    over = need - dt[crossing] * slack
    if over.size and float(over.max()) > 0.0:
        worst = int(np.argmax(over))
        violations.append(
            f"reversal faster than the limits allow ({float(need[worst]):.3f} s > {float(dt[crossing][worst]):.3f} s)"
        )
    return peak_speed, peak_accel, peak_decel, violations


def acceptance_failures(result: DriveResult, *, tolerance: float = 1e-3, max_periods: float = 3.0) -> list[str]:
    """Why a noise-free drive misses the core targets (empty if it meets them).

    |stop error| <= tolerance; no limit violation; done before the time limit; and, for moves of
    0.1 m or more, T - T* - dead time <= max_periods control periods.
    """
    failures = list(result.violations)
    if abs(result.final_error_m) > tolerance:
        failures.append(f"stop error {result.final_error_m * 1000:+.3f} mm > {tolerance * 1000:g} mm")
    if not result.completed:
        failures.append("not done before the time limit")
    slack = result.excess_time_s - result.dead_time_s
    if abs(result.distance) >= 0.1 and slack > max_periods * result.control_period_s + 1e-9:
        failures.append(f"T - T* - dead time = {slack:.3f} s > {max_periods:g} periods")
    return failures
