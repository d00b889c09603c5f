"""Navigation's contract: validation, safety, clean ends, and driving from any state."""

from __future__ import annotations

import logging
import math
from dataclasses import replace
from typing import Any

import numpy as np
import pytest

from f110nav import ConfigError, DriveCommand, FirstOrder, Latency, MotionLimits, Navigation, Phase
from f110nav.sim import CarModel, CarSimulator, OdometryMsg, run_drive
from tests.helpers import HeldLearner, exact_ut, hold_speed, loop

LIMITS = MotionLimits(max_speed=1.0, max_accel=4.0, max_decel=4.0)
ODOM: dict[str, Any] = {"loc": (0.0, 0.0), "angle": 0.0, "vel": (0.0, 0.0), "ang_vel": 0.0}


def ut_nav(**kwargs: object) -> Navigation:
    return Navigation(limits=LIMITS, latency=Latency(0.0, 0.0), control_rate=20.0, **kwargs)  # type: ignore[arg-type]


# -- validation -------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("build", "field"),
    [
        (lambda: MotionLimits(-1.0, 4.0, 4.0), "max_speed"),
        (lambda: MotionLimits(1.0, 0.0, 4.0), "max_accel"),
        (lambda: MotionLimits(1.0, 4.0, math.nan), "max_decel"),
        (lambda: MotionLimits(math.inf, 4.0, 4.0), "max_speed"),
        (lambda: MotionLimits(1.0, 4.0, 4.0, max_curvature=-1.0), "max_curvature"),
        (lambda: Latency(sensor=-0.01), "latency.sensor"),
        (lambda: Latency(actuation=math.nan), "latency.actuation"),
        (lambda: Latency(actuation=5.0), "latency.actuation"),
        (lambda: Navigation(LIMITS, control_rate=0.0), "control_rate"),
        (lambda: Navigation(LIMITS, control_rate=-20.0), "control_rate"),
        (lambda: Navigation(LIMITS, control_rate=math.nan), "control_rate"),
        (lambda: Navigation(LIMITS, tolerance=0.0), "tolerance"),
        (lambda: Navigation(LIMITS, odom_timeout=-1.0), "odom_timeout"),
        (lambda: ut_nav().set_goal(math.nan), "distance"),
        (lambda: Navigation(MotionLimits(1, 4, 4, max_curvature=1.0)).set_goal(1.0, 2.0), "curvature"),
        (lambda: ut_nav().run(now=math.inf), "now"),
    ],
)
def test_invalid_values_name_field_and_range(build: object, field: str) -> None:
    with pytest.raises(ValueError, match="must be") as info:
        build()  # type: ignore[operator]
    assert isinstance(info.value, ConfigError)
    assert info.value.field == field
    assert str(info.value).startswith(field)
    assert "[" in info.value.allowed or "(" in info.value.allowed  # a range is stated


# -- safety -----------------------------------------------------------------------------------
def test_no_odometry_means_stop_with_a_reason() -> None:
    nav = ut_nav()
    nav.set_goal(2.0)
    assert nav.run(now=0.0) == DriveCommand(0.0, 0.0)
    assert nav.status.phase is Phase.NO_ODOMETRY
    assert "no odometry" in nav.status.reason


def test_stale_odometry_commands_zero_within_the_timeout_and_resumes() -> None:
    car = exact_ut()
    sim = CarSimulator(car, seed=3, start_time=-0.2)
    nav = ut_nav()
    nav.set_goal(3.0)
    cut = {"from": 0.6, "to": 1.2}

    def stall(msg: OdometryMsg) -> list[OdometryMsg]:
        return [] if cut["from"] < msg.stamp < cut["to"] else [msg]

    commands = loop(nav, sim, start=-0.2, stop=5.0, period=0.05, odometry=stall)
    stale = [t for t, c in commands if cut["from"] + 0.25 + 0.05 <= t < cut["to"]]
    assert stale and all(c.velocity == 0.0 for t, c in commands if t in stale)
    moving_late = [c.velocity for t, c in commands if cut["from"] + 0.25 + 0.05 <= t < cut["to"]]
    assert moving_late == [0.0] * len(moving_late)
    assert any(c.velocity > 0 for t, c in commands if t > cut["to"] + 0.05)  # drive resumes
    assert nav.done
    assert abs(3.0 - sim.travel) <= 1e-3


def test_bad_odometry_is_rejected_and_never_changes_a_command(caplog: pytest.LogCaptureFixture) -> None:
    car = exact_ut()

    def run(inject: bool) -> list[tuple[float, DriveCommand]]:
        sim = CarSimulator(car, seed=5, start_time=-0.2)
        nav = ut_nav()
        nav.set_goal(1.5)
        last: list[OdometryMsg] = []

        def corrupt(msg: OdometryMsg) -> list[OdometryMsg]:
            out = [msg]
            if inject:
                out += [
                    OdometryMsg((math.nan, 0.0), 0.0, (0.0, 0.0), 0.0, msg.stamp + 1e-3),
                    OdometryMsg(msg.loc, msg.angle, (math.inf, 0.0), 0.0, msg.stamp + 2e-3),
                    msg,  # duplicate
                ]
                if last:
                    out.append(last[0])  # out of order
            last[:] = [msg]
            return out

        return loop(nav, sim, start=-0.2, stop=3.0, period=0.05, odometry=corrupt)

    with caplog.at_level(logging.WARNING, logger="f110nav.navigation"):
        dirty = run(inject=True)
    clean = run(inject=False)
    assert dirty == clean
    messages = " ".join(r.getMessage() for r in caplog.records)
    assert "non-finite" in messages and "duplicated" in messages and "out-of-order" in messages


def test_rejection_is_reported_by_the_return_value() -> None:
    nav = ut_nav()
    assert nav.update_odometry(stamp=1.0, **ODOM)
    assert not nav.update_odometry(stamp=1.0, **ODOM)
    assert not nav.update_odometry(stamp=0.5, **ODOM)
    assert not nav.update_odometry(loc=(0.0, math.nan), angle=0.0, vel=(0.0, 0.0), ang_vel=0.0, stamp=2.0)
    assert nav.update_odometry(stamp=2.0, **ODOM)
    assert nav.status.rejected_odometry == 0  # status updates on run
    nav.run(now=2.0)
    assert nav.status.rejected_odometry == 3


# -- clean ends -------------------------------------------------------------------------------
def test_ends_with_exact_zeros_and_stays_done() -> None:
    nav = ut_nav()
    car = exact_ut()
    result = run_drive(nav, car, distance=2.0, limits=LIMITS, control_rate=20.0, hold=2.0)
    assert result.completed
    assert abs(result.final_error_m) <= 1e-3
    phases = result.control.phase
    first_done = phases.index("done")
    assert all(p == "done" for p in phases[first_done:])
    assert all(v == 0.0 for v in result.control.velocity[first_done - 1 :])  # exactly 0, no twitch
    # no creep: the car has not moved during the 2 s hold
    t_done = result.control.t[first_done]
    after = result.travel[result.t >= t_done]
    assert np.ptp(after) == 0.0


def test_a_residual_error_is_corrected_with_a_gentle_move() -> None:
    # The controller underestimates the actuation latency (and may not learn it), so it first
    # stops a little long.
    car = exact_ut().with_changes(latency=Latency(0.0, 0.03))
    nav = ut_nav(adapt=False)
    result = run_drive(nav, car, distance=1.0, limits=LIMITS, control_rate=20.0)
    assert result.completed
    assert abs(result.final_error_m) <= 1e-3
    moves_back = [v for v, p in zip(result.control.velocity, result.control.phase, strict=True) if v < 0]
    assert moves_back, "expected a correction backwards"
    assert max(abs(v) for v in moves_back) <= 0.5  # gentle: well under the speed limit
    assert not result.violations


def test_learning_the_dead_time_makes_the_correction_unneeded() -> None:
    # The same car: the learner finds the 30 ms it was not told before the car brakes.
    car = exact_ut().with_changes(latency=Latency(0.0, 0.03))
    nav = ut_nav()
    result = run_drive(nav, car, distance=1.0, limits=LIMITS, control_rate=20.0)
    assert result.completed and abs(result.final_error_m) <= 1e-3
    assert min(result.control.velocity) >= 0.0  # no move back
    assert nav.learned is not None and nav.learned.active
    assert nav.learned.dead_time == pytest.approx(0.03, abs=0.003)


# -- from any state ---------------------------------------------------------------------------
def test_negative_distance_drives_backwards() -> None:
    nav = ut_nav()
    result = run_drive(nav, exact_ut(), distance=-1.0, limits=LIMITS, control_rate=20.0)
    assert max(result.control.velocity) <= 0.0
    assert abs(result.final_error_m) <= 1e-3


def test_takes_over_a_car_that_is_already_moving() -> None:
    car = exact_ut()
    sim = CarSimulator(car, seed=2, start_time=0.0)
    nav = ut_nav()
    hold_speed(sim, nav, 0.8, until=1.0)
    nav.set_goal(1.0)
    before = sim.travel
    loop(nav, sim, start=1.0, stop=4.0, period=0.05)
    assert nav.done
    # the goal is measured from the last odometry pose at set_goal, 0-25 ms before t = 1 s
    assert sim.travel - before == pytest.approx(1.0, abs=0.8 * 0.025 + 1e-3)


def test_goal_inside_the_stopping_distance_brakes_and_comes_back() -> None:
    limits = MotionLimits(3.0, 3.0, 6.0)
    car = exact_ut()
    sim = CarSimulator(car, seed=4, start_time=0.0)
    nav = Navigation(limits=limits, latency=Latency(), control_rate=40.0)
    hold_speed(sim, nav, 3.0, until=1.5)
    nav.set_goal(0.2)  # stopping from 3 m/s takes 0.75 m
    start = sim.travel
    loop(nav, sim, start=1.5, stop=5.0, period=0.025)
    speeds = np.asarray(sim.trace.speed)[np.asarray(sim.trace.t) >= 1.5]
    assert speeds.min() < 0.0  # it came back
    assert nav.done
    # the goal is set from the latest odometry (0-25 ms old at 3 m/s)
    assert sim.travel - start == pytest.approx(0.2, abs=3.0 * 0.025 + 1e-3)
    assert abs(sim.travel - start - 0.2 - (nav.status.measured_position - 0.2)) < 0.08


def test_a_goal_changed_mid_drive_is_honoured() -> None:
    car = exact_ut().with_changes(latency=Latency(0.085, 0.085))
    nav = Navigation(limits=LIMITS, latency=car.latency, control_rate=20.0)

    def carrot(now: float, controller: object) -> None:
        if abs(now - 1.0) < 1e-9:
            nav.set_goal(0.5)

    result = run_drive(nav, car, distance=3.0, limits=LIMITS, control_rate=20.0, on_tick=carrot)
    assert result.completed
    # The new goal is 0.5 m from the pose in the newest odometry at t = 1 s: measured at
    # 0.9 s (40 Hz samples, delivered 85 ms late), when the car was already ~0.8 m along.
    anchor = result.travel[int(np.argmin(np.abs(result.t - 0.9)))]
    assert anchor > 0.5
    assert result.travel[-1] - anchor == pytest.approx(0.5, abs=1e-3)
    assert not result.violations


def test_first_order_loop_model_is_used_for_the_command() -> None:
    loop_model = FirstOrder(0.15, 0.1, 8.0)
    car = CarModel(speed_loop=loop_model, latency=Latency(0.085, 0.085))
    nav = Navigation(limits=LIMITS, latency=car.latency, control_rate=20.0, speed_loop=car.controller_speed_loop())
    result = run_drive(nav, car, distance=2.0, limits=LIMITS, control_rate=20.0)
    assert abs(result.final_error_m) <= 1e-3
    # to make a lagging car accelerate at 4 m/s^2 the command must lead the speed
    assert max(result.control.velocity) > LIMITS.max_speed
    assert result.max_speed_mps <= LIMITS.max_speed + 1e-9
    assert not result.violations


@pytest.mark.parametrize("confirmed", [False, True])
def test_a_learned_model_not_yet_confirmed_never_commands_past_the_speed_limit(confirmed: bool) -> None:
    car = exact_ut()
    nav = Navigation(limits=LIMITS, latency=car.latency, control_rate=20.0, adapt=True)
    nav._learner = HeldLearner(FirstOrder(0.2, 0.2, 30.0, rest_gain=0.2), confirmed)  # type: ignore[assignment]
    result = run_drive(nav, car, distance=2.0, limits=LIMITS, control_rate=20.0)
    peak = float(np.max(np.abs(result.control.velocity)))
    if confirmed:  # a confirmed model leads as far as it needs: here 5x from rest
        assert peak > 2.0 * LIMITS.max_speed
    else:  # the rate-limited car it really is then stays within the limit
        assert peak <= LIMITS.max_speed and result.max_speed_mps <= LIMITS.max_speed + 1e-9


@pytest.mark.parametrize(
    "speed_loop", [None, FirstOrder(tau_up=0.15, tau_down=0.1, saturation=6.0), FirstOrder(0.06, 0.25, 3.0)]
)
@pytest.mark.parametrize(("distance", "start_speed"), [(0.002, 0.0), (-0.0013, 0.0), (1.5, 0.0), (0.01, -0.004)])
def test_open_loop_corrections_land_on_the_model_exactly(speed_loop: Any, distance: float, start_speed: float) -> None:
    """The limit-cycle guard's move, played through the speed-loop model, ends at rest on its
    distance: a car whose loop is modelled right lands there whatever its dead time."""
    nav = Navigation(MotionLimits(2.0, 3.0, 3.0), control_rate=20.0, speed_loop=speed_loop, estimator=None)
    commands = list(nav._open_loop_move(distance, start_speed))
    assert commands and commands[-1] == 0.0
    speed, moved = start_speed, 0.0
    for command in commands:
        speed, step = nav.speed_loop.propagate(speed, command, nav.period)
        moved += step
        assert abs(speed) <= 2.0 + 1e-9
    rolls_on = nav.speed_loop.propagate(speed, 0.0, 100.0)[1]
    assert moved + rolls_on == pytest.approx(distance, abs=1e-5)


@pytest.mark.parametrize("speed_loop", [None, FirstOrder(tau_up=0.15, tau_down=0.1, saturation=6.0)])
@pytest.mark.parametrize("distance", [1.0, -0.01])
@pytest.mark.parametrize(
    ("calls", "holds"), [((0.0, 0.06, 0.1, 0.16, 0.2, 0.26), (0.04, 0.06)), ((0.0, 0.06, 0.1, 0.16, 0.2), (0.06, 0.04))]
)
def test_open_loop_corrections_are_timed_as_the_calls_alternate(
    speed_loop: Any, distance: float, calls: tuple[float, ...], holds: tuple[float, float]
) -> None:
    """Calls 60 / 40 ms apart at 20 Hz: the move is planned for the holds it will get, the
    next one first, and played so it lands on its distance within 0.25 mm (0.18 mm at worst
    here: its braking is planned a nominal period at a time). Planned for even 50 ms holds and
    played as they come, it missed by up to 0.9 mm (rate-limited) and 3.8 mm (first order)."""
    from collections import deque

    nav = Navigation(MotionLimits(2.0, 3.0, 3.0), control_rate=20.0, speed_loop=speed_loop, estimator=None)
    nav._calls = deque(calls, maxlen=nav._calls.maxlen)
    commands = list(nav._open_loop_move(distance, 0.0))
    assert commands and commands[-1] == 0.0
    speed, moved = 0.0, 0.0
    for k, command in enumerate(commands):
        speed, step = nav.speed_loop.propagate(speed, command, holds[k % 2])
        moved += step
    moved += nav.speed_loop.propagate(speed, 0.0, 100.0)[1]
    assert moved == pytest.approx(distance, abs=0.25e-3)


def test_an_open_loop_move_below_resolution_plays_nothing_and_holds_default_to_a_period() -> None:
    from f110nav.core.navigation import open_loop_move

    nav = Navigation(MotionLimits(2.0, 3.0, 3.0), control_rate=20.0, speed_loop=FirstOrder(0.15, 0.1, 6.0))
    assert open_loop_move(nav._plan, nav.tolerance, 1e-7, 0.0) == []
    assert open_loop_move(nav._plan, nav.tolerance, 0.3, 0.0) == open_loop_move(
        nav._plan, nav.tolerance, 0.3, 0.0, [0.05]
    )


def test_the_guards_correction_is_planned_one_command_per_call(monkeypatch: pytest.MonkeyPatch) -> None:
    """At 1 kHz an open-loop move is 1200 commands: planned whole in one `run` it stalled the
    node 30 ms. It is planned as it is played, and it is the very same move."""
    import f110nav.core.control_law as control_law
    from f110nav.core.navigation import open_loop_move

    nav = Navigation(MotionLimits(1.0, 4.0, 4.0), control_rate=1000.0, estimator=None)
    whole = open_loop_move(nav._plan, nav.tolerance, 1.0, 0.0, [nav.period])
    assert len(whole) > 1000
    calls = 0
    target_speed = control_law.StepPlan.target_speed

    def counted(self: Any, *args: Any, **kwargs: Any) -> float:
        nonlocal calls
        calls += 1
        return target_speed(self, *args, **kwargs)

    monkeypatch.setattr(control_law.StepPlan, "target_speed", counted)
    steps = nav._open_loop_move(1.0, 0.0)
    first = [next(steps), next(steps)]
    assert calls == 2  # one law step per command played
    assert first + list(steps) == whole


@pytest.mark.parametrize("distance", [0.5, 2.0, -5.0])
@pytest.mark.parametrize("speed", [1.0, 3.0])
def test_control_calls_alternating_30_and_20_ms_neither_reverse_nor_cost_time(distance: float, speed: float) -> None:
    """A gym stepping 10 ms physics under a 40 Hz loop calls 30, 20, 30 ms apart. Each target
    may change from the last by what the limits allow between the two targets' moments; limited
    by the gap before the call instead, every 30 ms hold braked as little as a 20 ms one and the
    car overshot and reversed (35 periods late at 3 m/s)."""
    limits = MotionLimits(max_speed=speed, max_accel=4.0, max_decel=4.0)
    nav = Navigation(limits, Latency(0.0, 0.0), 40.0)
    result = run_drive(nav, exact_ut(), distance=distance, limits=limits, control_rate=40.0, call_quantum=0.01)
    sign = math.copysign(1.0, distance)
    assert float(np.max(sign * (result.travel - distance))) <= 2e-4  # never past the goal: no reversal
    assert abs(result.final_error_m) <= 1e-3 and result.completed
    assert (result.excess_time_s - result.dead_time_s) * 40.0 <= 3.0


def _rest_sums(times: np.ndarray, positions: np.ndarray) -> tuple[float, ...]:
    t = times - times[0]
    return (float(len(t)), float(t.sum()), float((t * t).sum()), float(positions.sum()),
            float((positions * positions).sum()), float((t * positions).sum()))  # fmt: skip


def test_rest_is_confirmed_through_odometry_noise_but_not_through_a_creep() -> None:
    """The creep test allows two standard errors of the creep itself (the slope's, from the
    spread about the fitted line): with the mean's standard error, 2 mm noise refused a car
    standing 1.1 mm off for 7 s in one drive of 240; with the spread about the mean, a creep
    inflated its own allowance."""
    from f110nav.core.navigation import rest_confirms

    times = np.arange(0.0, 6.0, 0.025)
    refused = 0
    for seed in range(200):  # standing 0.3 mm short, 2 mm noise: a 2-sigma test refuses ~5 %
        positions = 1.9997 + np.random.default_rng(seed).normal(0.0, 0.002, times.size)
        refused += not rest_confirms(*_rest_sums(times, positions), goal=2.0, tolerance=0.001)
    assert refused <= 20
    # A creep of 0.6 mm across 12 samples, no noise, mean on the goal: refused.
    few = times[:12]
    creep = 2.0 + 0.0006 * (few - few.mean()) / (few[-1] - few[0])
    assert not rest_confirms(*_rest_sums(few, creep), goal=2.0, tolerance=0.001)


def test_two_loops_are_the_same_model_within_half_a_percent_of_every_constant() -> None:
    """A learned model this close to the one in use is not swapped in (`_close_loops`)."""
    from f110nav import RateLimited
    from f110nav.core.navigation import _close_loops
    from f110nav.core.speed_loop import Scaled

    fo = FirstOrder(0.15, 0.10, 6.0)
    assert _close_loops(RateLimited(9.0), RateLimited(9.0 * 1.004))
    assert not _close_loops(RateLimited(9.0), RateLimited(9.0 * 1.006))
    assert _close_loops(fo, FirstOrder(0.15 * 1.004, 0.10 * 0.996, 6.0))
    assert not _close_loops(fo, FirstOrder(0.15, 0.10 * 1.006, 6.0))
    assert not _close_loops(fo, FirstOrder(0.15, 0.10, 6.0, rest_gain=0.5, rest_speed=0.1))  # a rest gain more
    assert not _close_loops(fo, RateLimited(6.0)) and not _close_loops(RateLimited(6.0), fo)
    assert _close_loops(Scaled(fo, 1.03), Scaled(FirstOrder(0.15 * 1.004, 0.10, 6.0), 1.0305))
    assert not _close_loops(Scaled(fo, 1.03), Scaled(fo, 1.032))  # the gain 0.002 apart
    assert not _close_loops(Scaled(fo, 1.03), Scaled(FirstOrder(0.16, 0.10, 6.0), 1.03))
    assert not _close_loops(Scaled(fo, 1.03), fo) and not _close_loops(fo, Scaled(fo, 1.03))


class _StatusLog:
    """Navigation, with its status after every `run` kept."""

    def __init__(self, nav: Navigation) -> None:
        self.nav = nav
        self.seen: list[Any] = []

    def run(self, now: float) -> DriveCommand:
        command = self.nav.run(now)
        self.seen.append(self.nav.status)
        return command

    def __getattr__(self, name: str) -> Any:
        return getattr(self.nav, name)


@pytest.mark.parametrize(
    ("speed_loop", "told_factor", "last_wait", "moves"),
    [
        (None, 0.75, "limit cycle: coming to rest before a correction", True),
        (FirstOrder(0.15, 0.10, 6.0), 1.2, "at rest within tolerance, confirming", False),
    ],
)
def test_the_limit_cycle_guard_reports_each_step_of_its_correction(
    speed_loop: Any, told_factor: float, last_wait: str, moves: bool
) -> None:
    """Told the dead time 25 % short or 20 % long, not learning, on raw odometry: the drive
    cycles around the goal, the guard latches, and the status says so step by step (what the
    page and /nav/status show): come to rest, correct open loop, confirm, done."""
    car = exact_ut().with_changes(latency=Latency(0.085, 0.085))
    if speed_loop is not None:
        car = car.with_changes(speed_loop=speed_loop)
    limits = MotionLimits(1.0, 2.0, 2.0)
    told = Latency(0.085 * told_factor, 0.085 * told_factor)
    nav = Navigation(limits, told, 20.0, speed_loop=car.controller_speed_loop(), estimator=None, adapt=False)
    log = _StatusLog(nav)
    result = run_drive(log, car, distance=0.4, limits=limits, control_rate=20.0)
    assert result.completed and abs(result.final_error_m) <= 1e-3
    steps = [(s.phase.value, s.reason) for s in log.seen]
    latched = steps.index(("brake", "limit cycle near the goal: correcting open loop from rest"))
    waits = [i for i, step in enumerate(steps) if step == ("settle", "limit cycle: coming to rest before a correction")]
    corrections = [i for i, step in enumerate(steps) if step == ("correct", "open-loop correction from rest")]
    assert waits and latched < waits[0]
    assert bool(corrections) == moves  # a move open loop, or the car came to rest on the goal
    assert not corrections or waits[0] < corrections[0]  # a correction starts from rest, never before
    first = len(steps) - len(result.control.t)  # the trace starts at the goal
    assert steps[first - 1][0] == "idle" and log.seen[first].goal == 0.4  # warm-up, then the goal
    true_speed = np.asarray(result.control.true_speed)
    for i in corrections:
        if steps[i - 1][0] == "settle":  # the first command of a move: the car stood still
            assert abs(true_speed[i - first]) <= nav.rest_speed
    assert last_wait in [reason for phase, reason in steps if phase == "settle"]
    assert steps[-1] == ("done", "at rest at the goal")
    travel = np.asarray(result.control.true_travel)
    after = [i for i in range(latched + 1, len(steps)) if steps[i][0] in ("settle", "correct", "done")]
    for i in after:  # every wait, confirmation, correction and the end report the prediction
        status = log.seen[i]
        assert status.distance_to_go == pytest.approx(0.4 - status.predicted_position, abs=1e-9)
        assert abs(status.predicted_position - travel[i - first]) <= 0.01  # where the car is, within its last moves
        assert abs(status.predicted_speed - true_speed[i - first]) <= 0.2  # how fast, within a move's speeds


@pytest.mark.parametrize(
    ("settings", "message"),
    [
        ({"odometry_scale": 0.4}, "odometry_scale must be a finite number in [0.5, 2], got 0.4"),
        ({"odometry_scale": 2.1}, "odometry_scale must be a finite number in [0.5, 2], got 2.1"),
        ({"tolerance": 0.0}, "tolerance must be a finite number in (0, 1] m, got 0.0"),
        ({"tolerance": 1.5}, "tolerance must be a finite number in (0, 1] m, got 1.5"),
        ({"odom_timeout": 0.0}, "odom_timeout must be a finite number in (0, 10] s, got 0.0"),
        ({"odom_timeout": 10.5}, "odom_timeout must be a finite number in (0, 10] s, got 10.5"),
        ({"rest_speed": -0.1}, "rest_speed must be a finite number in [0, 1] m/s, got -0.1"),
        ({"rest_speed": 1.5}, "rest_speed must be a finite number in [0, 1] m/s, got 1.5"),
        ({"rearm_distance": 0.0005}, "rearm_distance must be a finite number in [0.001, inf) m, got 0.0005"),
        ({"max_stamp_lead": -1.0}, "max_stamp_lead must be a finite number in [0, 10] s, got -1.0"),
        ({"max_stamp_lead": 11.0}, "max_stamp_lead must be a finite number in [0, 10] s, got 11.0"),
        ({"command_timeout": 0.0}, "command_timeout must be a finite number in (0, 10] s, got 0.0"),
        ({"command_timeout": 10.5}, "command_timeout must be a finite number in (0, 10] s, got 10.5"),
        (
            {"control_rate": 20.0, "command_timeout": 0.04},
            "control_rate must be above 25 Hz: a period of 0.05 s outlasts the car's command timeout of 0.04 s, "
            "got 20.0",
        ),
        ({"adapt": "yes"}, "adapt must be true or false, got 'yes'"),
        ({"model_known": 1}, "model_known must be true or false, got 1"),
    ],
)
def test_every_setting_out_of_range_is_refused_naming_it_its_range_and_unit(
    settings: dict[str, Any], message: str
) -> None:
    with pytest.raises(ConfigError) as refused:
        Navigation(MotionLimits(1.0, 2.0, 2.0), **settings)
    assert str(refused.value) == message
    assert refused.value.field == next(iter(settings))


def test_every_setting_at_the_ends_of_its_range_is_taken_as_given() -> None:
    ends = [
        {"odometry_scale": 0.5, "tolerance": 1.0, "rearm_distance": 1.0, "odom_timeout": 10.0, "rest_speed": 0.0},
        {"odometry_scale": 2.0, "tolerance": 0.0005, "rearm_distance": 0.0005, "rest_speed": 1.0},
        {"max_stamp_lead": 10.0, "command_timeout": 10.0, "control_rate": 1000.0, "adapt": False, "model_known": True},
        {"max_stamp_lead": 0.0},
        {"control_rate": 25.0001, "command_timeout": 0.04},  # a period just inside the car's timeout
    ]
    for settings in ends:
        nav = Navigation(MotionLimits(1.0, 2.0, 2.0), **settings)  # type: ignore[arg-type]
        for name, value in settings.items():
            assert getattr(nav, name) == value, name


def test_a_new_controller_reports_no_goal_then_no_odometry() -> None:
    nav = Navigation(MotionLimits(1.0, 2.0, 2.0))
    status = nav.status
    assert (status.phase, status.reason, status.done, status.rejected_odometry, status.jumps) == (
        Phase.IDLE, "no goal", False, 0, 0,
    )  # fmt: skip
    numbers = [status.goal, status.curvature, status.measured_position, status.predicted_position]
    numbers += [status.predicted_speed, status.distance_to_go, status.target_speed, status.odometry_position]
    assert numbers == [0.0] * 8 and status.learned is None and not nav.done
    assert nav.run(0.0) == DriveCommand(0.0, 0.0)
    status = nav.status
    assert (status.phase, status.reason) == (Phase.NO_ODOMETRY, "no odometry received yet")
    numbers = [status.goal, status.measured_position, status.predicted_position, status.distance_to_go]
    numbers += [status.predicted_speed, status.target_speed, status.odometry_position]
    assert numbers == [0.0] * 7  # nothing known: nothing made up
    fresh = Navigation(MotionLimits(1.0, 2.0, 2.0))
    fresh.override_sent(0.0)  # a safety layer's zero before any command: nothing to learn from
    assert not fresh._unobserved
    nav.override_sent(0.0)  # after the first (zero) command: that one was overridden
    nav.set_goal(0.3)
    assert nav.update_odometry(**ODOM, stamp=0.05, received=0.05)
    assert nav.run(0.05).velocity > 0.0


@pytest.mark.parametrize("estimator", [True, False])
def test_one_wrong_stamp_is_outvoted_by_the_messages_in_order_after_it(
    estimator: bool, caplog: pytest.LogCaptureFixture
) -> None:
    """A stamp ahead of the stream (within max_stamp_lead, so taken) makes every correct message
    after it out of order. Three refused in a row that are in order among themselves outvote
    it: the third is taken, and the stream with it; the estimator starts afresh, and the rest
    window with it. A refused message out of order among the refused (a duplicate) starts the
    count again, and so does a message taken on its own merits."""
    nav = ut_nav(max_stamp_lead=1.0) if estimator else ut_nav(max_stamp_lead=1.0, estimator=None)

    def odom(stamp: float) -> bool:
        return nav.update_odometry(**ODOM, stamp=stamp, received=stamp)

    assert all(odom(0.025 * k) for k in range(10))
    assert nav.update_odometry(**ODOM, stamp=1.15, received=0.25)  # 0.9 s ahead: taken
    first = nav._estimator
    assert [odom(0.275), odom(0.3)] == [False, False]
    assert not odom(0.3)  # a duplicate among the refused: the count starts again, from it
    assert not odom(0.325)
    assert nav._last_stamp == 1.15 and nav._estimator is first
    with caplog.at_level(logging.WARNING, logger="f110nav.navigation"):
        assert odom(0.35)  # the third in order: the wrong stamp is outvoted
    assert [r.getMessage() for r in caplog.records if "wrong" in r.getMessage()] == [
        "odometry stamp 1.150000 s was wrong: 3 later messages are in order before it; accepting them"
    ]
    assert nav._last_stamp == 0.35
    if estimator:
        from f110nav.core.estimator import ArcEstimator

        assert isinstance(nav._estimator, ArcEstimator) and nav._estimator is not first
    else:
        assert nav._estimator is None
    assert nav._rest.samples == 1  # the window starts again with the message taken
    assert odom(0.375) and not odom(0.36)  # then in order as usual

    # A message taken on its own merits clears the refused ones: three more are needed.
    assert nav.update_odometry(**ODOM, stamp=2.0, received=1.5)
    assert [odom(1.5), odom(1.525)] == [False, False]
    assert nav.update_odometry(**ODOM, stamp=2.01, received=1.53)
    assert [odom(1.55), odom(1.575)] == [False, False]
    assert odom(1.6)


def test_the_next_hold_is_predicted_from_the_recent_call_times() -> None:
    """`_call_pattern`: the nominal period until five calls are known; then the last gap of a
    steady clock (to 0.1 % of the period), the gap before last of one that alternates (30, 20,
    30 ms: the next is the one two back) with both holds, and the median of an irregular one."""
    from collections import deque

    nav = ut_nav()  # 20 Hz: a period of 50 ms

    def pattern(*times: float) -> tuple[float, tuple[float, float] | None]:
        nav._calls = deque(times, maxlen=nav._calls.maxlen)
        nav._hold_cache = None
        return nav._call_pattern()

    assert pattern(0.0, 0.03, 0.05, 0.08) == (0.05, None)  # four calls: too few
    hold, alternation = pattern(0.0, 0.04, 0.08, 0.12, 0.16)
    assert hold == pytest.approx(0.04) and alternation is None
    jitter = 0.99e-3 * 0.05  # within 0.1 % of the period: steady, the last gap
    hold, alternation = pattern(0.0, 0.04, 0.08, 0.12, 0.16 + jitter)
    assert hold == pytest.approx(0.04 + jitter, rel=1e-9) and alternation is None
    hold, alternation = pattern(0.0, 0.04, 0.08, 0.12, 0.16 + 1.01e-3 * 0.05)  # not steady, not alternating
    assert alternation is None and hold == pytest.approx(0.04, rel=1e-9)
    hold, alternation = pattern(0.0, 0.03, 0.05, 0.08, 0.10, 0.13)
    assert hold == pytest.approx(0.02) and alternation == pytest.approx((0.02, 0.03))
    hold, alternation = pattern(0.0, 0.03, 0.05, 0.08, 0.10)
    assert hold == pytest.approx(0.03) and alternation == pytest.approx((0.03, 0.02))
    hold, alternation = pattern(0.0, 0.01, 0.05, 0.12, 0.13, 0.21)  # gaps 10, 40, 70, 10, 80 ms
    assert hold == pytest.approx(0.04) and alternation is None
    hold, alternation = pattern(0.0, 0.01, 0.04, 0.06, 0.09, 0.11)  # 10, 30, 20, 30, 20: the first breaks it
    assert hold == pytest.approx(0.02) and alternation is None
    # Only the last nine calls count: a clock that slowed from 50 to 25 ms has its new hold.
    nav._calls = deque(maxlen=nav._calls.maxlen)
    for now in [0.05 * k for k in range(30)] + [1.45 + 0.025 * k for k in range(1, 9)]:
        nav._calls.append(now)
    nav._hold_cache = None
    hold, alternation = nav._call_pattern()
    assert hold == pytest.approx(0.025) and alternation is None
    # The answer is kept for the same calls only: a later last call is asked anew.
    nav._calls = deque([0.0, 0.04, 0.08, 0.12, 0.16], maxlen=nav._calls.maxlen)
    nav._hold_cache = None
    assert nav._call_pattern()[0] == pytest.approx(0.04)
    nav._calls.pop()
    nav._calls.append(0.16 + 0.5e-3 * 0.05)  # still steady: the new last gap
    assert nav._call_pattern()[0] == pytest.approx(0.04 + 0.5e-3 * 0.05, rel=1e-9)
    # Asked again before the next call: the same answer, from the cache.
    nav._calls.append(0.26)
    nav._hold_cache = (len(nav._calls), nav._calls[-1], nav.period, 0.123, None)
    assert nav._call_pattern() == (0.123, None) and nav._hold_time() == 0.123


def _at(nav: Navigation, stamp: float, x: float, y: float = 0.0, theta: float = 0.0, v: float = 0.0) -> bool:
    """One odometry message at `stamp`, received then: pose (x, y, theta), body speed v."""
    return nav.update_odometry(loc=(x, y), angle=theta, vel=(v, 0.0), ang_vel=0.0, stamp=stamp, received=stamp)


@pytest.mark.parametrize("curvature", [0.0, 0.5])
def test_an_odometry_jump_re_anchors_the_arc_where_the_car_was(
    curvature: float, caplog: pytest.LogCaptureFixture
) -> None:
    """After 0.3 m along its arc, on odometry that reads 1.25 x the travel (told so), the car
    stands and the odometry's frame jumps by 1 m: the first message beyond any plausible motion
    is refused as an outlier, the second with the same offset is the jump. The arc is
    re-anchored through the new pose at the progress the estimate had, so progress goes on from
    0.3 m in the new frame; raw odometry (never re-anchored) has the jump in it; the jump is
    counted, noted and logged."""
    from f110nav.sim import OdometryErrors

    car = exact_ut().with_changes(odometry=OdometryErrors(scale_error=0.25))
    nav = Navigation(LIMITS, car.latency, 20.0, speed_loop=car.controller_speed_loop(), odometry_scale=1.25)
    run_drive(nav, car, distance=0.3, curvature=curvature, limits=LIMITS, control_rate=20.0)
    assert nav.done and nav._odom is not None
    odom, stamp, clock = nav._odom, nav._last_stamp, nav._clock
    before = nav._measured
    assert before == pytest.approx(0.3, abs=1e-3)
    x, y = odom.x + 1.0, odom.y

    def jumped(k: int) -> bool:
        return nav.update_odometry(
            loc=(x, y), angle=odom.theta, vel=(0.0, 0.0), ang_vel=0.0, stamp=stamp + 0.05 * k, received=clock + 0.05 * k
        )

    with caplog.at_level(logging.WARNING, logger="f110nav.navigation"):
        assert not jumped(1)  # beyond any plausible motion: an outlier
        assert nav.jumps == 0 and nav._note == f"odometry outlier at {stamp + 0.05:.3f} s rejected"
        assert caplog.records[-1].getMessage() == (
            f"rejected outlier odometry at stamp {stamp + 0.05:.6f} s (far from the prediction)"
        )
        assert nav._learner is not None and len(nav._learner._recent) > 1
        assert jumped(2)  # the same offset again: the frame jumped
    assert nav.jumps == 1
    assert len(nav._learner._recent) == 0  # no horizon of the learner may span the jump
    assert nav._measured == pytest.approx(before, abs=1e-4)
    import re

    note = re.fullmatch(r"odometry jumped by ([+-]\d\.\d{3}) m at (\d+\.\d{3}) s; re-anchored", nav._note)
    assert note is not None and 0.5 <= abs(float(note[1])) <= 1.0  # 1 m of frame / 1.25, seen along the arc
    assert float(note[2]) == pytest.approx(stamp + 0.1, abs=1e-3)
    assert any(r.getMessage() == nav._note for r in caplog.records)
    nav.run(clock + 0.1)
    assert nav.status.jumps == 1 and nav.status.measured_position == pytest.approx(before, abs=1e-4)
    assert jumped(3) and nav._measured == pytest.approx(before, abs=1e-4)  # the new frame holds
    raw_jump = nav._raw - before
    assert abs(raw_jump) >= 0.5  # raw: the jump is in it (1 m of frame, seen along the arc)
    x += 1.0  # and again: counted again
    assert not jumped(4) and jumped(5) and nav.jumps == 2


def test_odometry_is_taken_in_its_own_scale() -> None:
    """odometry_scale: odometry that reads 1.25 x the travel. Its positions and speeds are
    divided by it everywhere: the measured and the raw progress, and what the learner sees."""
    nav = Navigation(LIMITS, Latency(0.0, 0.0), 20.0, odometry_scale=1.25, estimator=None)
    nav.set_goal(2.0)
    for k in range(5):
        assert _at(nav, 0.05 * k, 1.25 * 0.1 * k, v=1.25 * 2.0)
    seen = [entry for entry in nav._unobserved if not math.isnan(entry[2])]
    assert [position for _, position, _ in seen] == pytest.approx([0.1 * k for k in range(5)])
    assert all(speed == pytest.approx(2.0) for _, _, speed in seen)
    nav.run(0.25)
    assert nav._measured == pytest.approx(0.4) and nav._raw == pytest.approx(0.4)
    assert nav.status.odometry_position == pytest.approx(0.4)
    assert nav._odom is not None and nav._measurement()[2] == pytest.approx(2.0)


def test_bad_odometry_is_refused_with_the_reason(caplog: pytest.LogCaptureFixture) -> None:
    """Each refusal says why: malformed, a duplicate (the same stamp) and an out-of-order stamp
    apart, a stamp ahead of the clock (by how much, and the bound; once), a bad arrival time
    (a ConfigError naming `received` and its unit)."""
    nav = ut_nav()
    with caplog.at_level(logging.WARNING, logger="f110nav.navigation"):
        assert not nav.update_odometry(loc=(0.0,), angle=0.0, vel=(0.0, 0.0), ang_vel=0.0, stamp=0.0)
        assert _at(nav, 1.0, 0.0)
        assert not _at(nav, 1.0, 0.0)
        assert not _at(nav, 0.5, 0.0)
    messages = [r.getMessage() for r in caplog.records]
    assert messages == [
        "rejected malformed odometry (loc and vel need two numbers)",
        "rejected duplicated odometry stamp 1.000000 s (last 1.000000 s)",
        "rejected out-of-order odometry stamp 0.500000 s (last 1.000000 s)",
    ]
    caplog.clear()
    nav.run(2.0)  # the clock: 2.0 s; a message without `received` is due by the next call (2.05 s)
    with caplog.at_level(logging.WARNING, logger="f110nav.navigation"):
        assert nav.update_odometry(**ODOM, stamp=2.05 + 0.1 - 1e-6)  # within the 0.1 s bound
        assert not nav.update_odometry(**ODOM, stamp=2.05 + 0.6)
        assert not nav.update_odometry(**ODOM, stamp=2.05 + 0.7)  # refused silently
    assert [r.getMessage() for r in caplog.records] == [
        "rejected odometry stamped +0.600 s ahead of the controller's clock (bound 0.1 s); "
        "further ones are refused silently"
    ]
    assert not nav.update_odometry(**ODOM, stamp=3.0, received=2.9 - 0.1)  # 0.2 s ahead of its arrival
    assert nav.update_odometry(**ODOM, stamp=5.0, received=4.95)  # its arrival, not the clock, is the bound
    assert nav.update_odometry(**ODOM, stamp=6.1, received=6.0)  # exactly at the bound: taken
    with pytest.raises(ConfigError, match=r"^received must be a finite number in \(-inf, inf\) s, got nan$"):
        nav.update_odometry(**ODOM, stamp=4.0, received=math.nan)


def test_odometry_goes_stale_by_its_arrival_time() -> None:
    """Staleness is judged on arrival too: messages that arrived (`received`) longer than
    odom_timeout before `now` are stale whatever their stamps say."""
    nav = ut_nav(odom_timeout=0.25)
    nav.set_goal(1.0)
    for k in range(5):  # stamped 0.09 s after they arrive (within the 0.1 s bound)
        assert nav.update_odometry(**ODOM, stamp=0.09 + 0.05 * k, received=0.05 * k)
    nav.run(0.2 + 0.24)
    fresh = nav.status
    nav.run(0.2 + 0.26)  # 0.17 s after the last stamp, 0.26 s after it arrived
    stale = nav.status
    assert fresh.phase is not Phase.STALE
    assert stale.phase is Phase.STALE and "old by arrival" in stale.reason


def test_the_status_reports_positions_from_where_the_goal_was_set() -> None:
    """NavStatus after a second goal, set where the first ended: positions count from there,
    the distance to go from the prediction, the curvature, the jumps and what was learned;
    and the estimate moved with the coordinate, so the second drive sees no jump."""
    car = exact_ut()
    sim = CarSimulator(car, seed=1, start_time=-0.2)
    nav = Navigation(LIMITS, car.latency, 20.0, speed_loop=car.controller_speed_loop(), adapt=True)
    assert nav.run(-0.25).velocity == 0.0 and nav.status.measured_position == 0.0  # nothing known yet
    nav.set_goal(0.6)
    loop(nav, sim, start=-0.2, stop=2.0, period=0.05)
    assert nav.done
    nav.set_goal(-0.4, 0.5)
    nav.run(2.05)  # before the next odometry message
    status = nav.status
    assert (status.goal, status.curvature, status.done, status.jumps) == (-0.4, 0.5, False, 0)
    assert abs(status.measured_position) <= 1e-3 and abs(status.predicted_position) <= 1e-3
    assert status.distance_to_go == pytest.approx(status.goal - status.predicted_position, abs=1e-12)
    assert status.odometry_position == 0.0
    assert status.learned is not None and status.learned.samples > 0
    loop(nav, sim, start=2.1, stop=5.0, period=0.05)
    assert nav.done and nav.status.jumps == 0 and nav.status.rejected_odometry == 0
    assert abs(sim.travel - 0.2) <= nav.tolerance
    assert nav.status.odometry_position == pytest.approx(-0.4, abs=nav.tolerance)


def test_a_new_goal_within_the_rearm_distance_is_driven_not_done_at_once() -> None:
    nav, sim = _done(0.5, seed=2)
    nav.set_goal(0.01)  # within rearm_distance (2 cm) of where the car stands
    assert not nav.done
    commands = loop(nav, sim, start=2.05, stop=3.5, period=0.05)
    assert commands[0][1].velocity > 0.0 and nav.done
    assert abs(sim.travel - 0.51) <= nav.tolerance


def test_the_limit_cycle_guard_latches_on_the_fourth_reversal(caplog: pytest.LogCaptureFixture) -> None:
    """Sign changes of the command are counted one each; a zero command changes no sign; the
    fourth reversal latches the guard, once, with its warning."""
    nav = ut_nav()
    with caplog.at_level(logging.WARNING, logger="f110nav.navigation"):
        for velocity, reversals in [(0.5, 0), (0.0, 0), (-0.2, 1), (0.0, 1), (-0.1, 1), (0.3, 2), (-0.3, 3)]:
            nav._watch_for_limit_cycle(velocity)
            assert nav._reversals == reversals and not nav._cycle_guard
        nav._watch_for_limit_cycle(0.1)
        assert nav._reversals == 4 and nav._cycle_guard
        nav._watch_for_limit_cycle(-0.1)
        backwards = ut_nav()  # a first command backwards reverses nothing, before or after a goal
        backwards._watch_for_limit_cycle(-0.5)
        assert backwards._reversals == 0
        backwards.set_goal(1.0)
        backwards._watch_for_limit_cycle(0.5)
        backwards.set_goal(-1.0)
        backwards._watch_for_limit_cycle(-0.5)
        assert backwards._reversals == 0
    assert [r.getMessage() for r in caplog.records] == [
        "limit cycle near the goal: correcting open loop from rest (the latency or speed-loop model is off)"
    ]


def test_the_lead_asks_the_learner_whether_the_model_in_use_is_its_own() -> None:
    """`_lead_loop` tells the learner the model in use and whether it is the learner's own:
    the same object, or the same model within 0.5 % at the same dead time (within 0.1 ms)."""
    calls: list[tuple[object, bool, bool]] = []

    class Asked(HeldLearner):
        def lead_loop(self, in_use: Any, *, known: bool, current: bool) -> Any:
            calls.append((in_use, known, current))
            return in_use

    in_use = FirstOrder(0.15, 0.10, 6.0)
    nav = Navigation(LIMITS, Latency(0.05, 0.05), 20.0, speed_loop=in_use, adapt=True)
    nav._loop = in_use
    for held, offset, current in [
        (in_use, 0.0, True),
        (FirstOrder(0.1504, 0.1003, 6.02), 0.0, True),
        (FirstOrder(0.1504, 0.1003, 6.02), 0.9e-4, True),
        (FirstOrder(0.1504, 0.1003, 6.02), 1.1e-4, False),
        (FirstOrder(0.152, 0.10, 6.0), 0.0, False),
        (FirstOrder(0.1504, 0.1003, 6.02), 1e-4, True),  # 0.1 ms apart: the same dead time
    ]:
        learner = Asked(held, confirmed=True)
        learner.offset = offset
        nav._learner = learner  # type: ignore[assignment]
        assert nav._lead_loop() is in_use
        assert calls[-1] == (in_use, nav.model_known, current)
    nav._offset = 0.01  # both moved the dead time by 10 ms: the same
    learner = Asked(FirstOrder(0.1504, 0.1003, 6.02), confirmed=True)
    learner.offset = 0.01
    nav._learner = learner  # type: ignore[assignment]
    nav._lead_loop()
    assert calls[-1][2] is True
    nav._learner = None
    assert nav._lead_loop() is in_use


def test_an_adapter_that_never_calls_learn_hands_odometry_over_in_batches() -> None:
    """Odometry waits for `learn()` in a list; an adapter that never calls it hands the list
    to the learner once it holds _UNOBSERVED_MAX entries, not one later."""
    from f110nav.core import navigation

    nav = ut_nav()
    for k in range(navigation._UNOBSERVED_MAX - 1):
        assert _at(nav, 0.01 * k, 0.0)
    assert len(nav._unobserved) == navigation._UNOBSERVED_MAX - 1
    assert _at(nav, 0.01 * navigation._UNOBSERVED_MAX, 0.0)
    assert nav._unobserved == []


# -- what each hold reports, and when it holds ------------------------------------------------
def _drive_statuses(nav: Navigation, sim: CarSimulator, *, start: float, stop: float, period: float) -> list[Any]:
    """(time [s], command, status) at every call of a drive on `sim`."""
    statuses: list[Any] = []
    commands = loop(nav, sim, start=start, stop=stop, period=period, statuses=statuses)
    return [(t, c, s) for (t, c), s in zip(commands, statuses, strict=True)]


def _done(goal: float, seed: int) -> tuple[Navigation, CarSimulator]:
    """A controller told the exact car, done with `goal` [m] (driven from -0.2 to 2 s)."""
    car = exact_ut()
    sim = CarSimulator(car, seed=seed, start_time=-0.2)
    nav = Navigation(LIMITS, car.latency, 20.0, speed_loop=car.controller_speed_loop(), adapt=False)
    nav.set_goal(goal)
    loop(nav, sim, start=-0.2, stop=2.0, period=0.05)
    assert nav.done
    return nav, sim


def test_a_stop_on_the_goal_waits_for_the_late_odometry_reporting_the_prediction() -> None:
    """Odometry 0.1 s late: the prediction has the car stopped on the goal while the odometry
    still shows it 14 mm short. The hold says so, and reports the prediction, not the odometry;
    then the odometry confirms it and it is done, reporting the car at rest on the goal."""
    latency = Latency(0.1, 0.0)
    car = exact_ut().with_changes(latency=latency)
    nav = Navigation(LIMITS, latency, 20.0, speed_loop=car.controller_speed_loop(), adapt=False)
    nav.set_goal(1.0)
    trace = _drive_statuses(nav, CarSimulator(car, seed=1, start_time=-0.2), start=-0.2, stop=2.0, period=0.05)
    assert {s.reason for _, _, s in trace if s.phase in (Phase.ACCELERATE, Phase.CRUISE, Phase.BRAKE)} == {""}
    waiting = [s for _, _, s in trace if s.phase is Phase.SETTLE]
    assert waiting and {s.reason for s in waiting} == {"stopped at the goal, waiting for odometry"}
    assert waiting[0].measured_position < 1.0 - 0.01  # the odometry, 0.1 s behind
    done = [s for _, _, s in trace if s.phase is Phase.DONE]
    assert done and {s.reason for s in done} == {"at rest at the goal"}
    for status in waiting + done:
        assert abs(status.distance_to_go) <= nav.tolerance
        assert status.distance_to_go == status.goal - status.predicted_position
        assert isinstance(status.predicted_speed, float) and abs(status.predicted_speed) <= nav.rest_speed
    assert all(c.velocity == 0.0 for _, c, s in trace if s.phase in (Phase.SETTLE, Phase.DONE))
    # Every message went through the stamp clock with what it measured (its motion test).
    assert nav._estimator is not None and nav._estimator.clock is not None
    assert nav._estimator.clock._motion_samples > 10


@pytest.mark.parametrize("past", [0.0015, 0.00102])
def test_a_car_at_rest_a_little_past_the_goal_averages_its_odometry_before_correcting(past: float) -> None:
    """Standing 1.5 or 1.02 mm past the goal (tolerance 1 mm) with the estimator not yet sure
    of the position (its std above half the tolerance): zero commands while the odometry is
    averaged, then a correction backwards once it is sure (even within 3 sigma of the
    tolerance). Raw odometry is taken as sure at once."""

    def stand(estimated: bool) -> list[tuple[DriveCommand, Any]]:
        nav = ut_nav(adapt=False) if estimated else ut_nav(adapt=False, estimator=None)
        nav.set_goal(-past)  # from the first message's position
        calls = []
        for k in range(12):
            assert nav.update_odometry(**ODOM, stamp=0.05 * k, received=0.05 * k)
            calls.append((nav.run(0.05 * k), nav.status))
        return calls

    calls = stand(estimated=True)
    waited = [s for _, s in calls if s.reason == "at rest: averaging odometry before a correction"]
    assert len(waited) >= 3
    assert [s.phase for _, s in calls[: len(waited)]] == [Phase.SETTLE] * len(waited)  # first, and in a row
    assert all(c.velocity == 0.0 for c, _ in calls[: len(waited)])
    assert all(s.distance_to_go == pytest.approx(-past, abs=1e-9) and s.predicted_speed == 0.0 for s in waited)
    assert calls[len(waited)][0].velocity < 0.0  # then sure: back onto the goal
    assert stand(estimated=False)[0][0].velocity < 0.0


@pytest.mark.parametrize("push", [0.05, 0.01])
def test_a_car_pushed_after_done_returns_only_beyond_the_rearm_distance(push: float) -> None:
    """Done, then someone pushes the car `push` [m] on: beyond rearm_distance (0.02 m) it
    drives back onto the goal; within it, it stays done and still."""
    nav, sim = _done(1.0, seed=3)
    hold_speed(sim, nav, 0.2, until=2.0 + push / 0.2)  # someone else pushes; nav listens
    hold_speed(sim, nav, 0.0, until=3.0)
    assert abs(sim.travel - 1.0 - push) <= 1e-3
    commands = loop(nav, sim, start=3.0, stop=6.0, period=0.05)
    assert nav.done and nav.status.rejected_odometry == 0  # every pushed message was heard
    if push > nav.rearm_distance:
        assert min(c.velocity for _, c in commands) < 0.0 and abs(sim.travel - 1.0) <= nav.tolerance
    else:
        assert all(c.velocity == 0.0 for _, c in commands) and abs(sim.travel - 1.0 - push) <= 1e-3


def test_a_non_finite_command_is_never_sent(monkeypatch: pytest.MonkeyPatch) -> None:
    """Defensive: should the loop model ever return nan, the car gets a zero with the reason,
    and the status still reports the prediction (the car cruising at the speed limit)."""
    from f110nav.core.speed_loop import RateLimited

    car = exact_ut()
    sim = CarSimulator(car, seed=3, start_time=-0.2)
    nav = Navigation(LIMITS, Latency(0.0, 0.05), 20.0, speed_loop=car.controller_speed_loop(), adapt=False)
    nav.set_goal(3.0)
    loop(nav, sim, start=-0.2, stop=0.8, period=0.05)
    assert nav.status.phase is Phase.CRUISE
    monkeypatch.setattr(RateLimited, "command_for", lambda *_args: math.nan)
    sim.advance_to(0.85)
    for msg in sim.take_odometry(0.85):
        nav.update_odometry(**msg.kwargs())
    assert nav.run(0.85) == DriveCommand(0.0, 0.0)
    status = nav.status
    assert (status.phase, status.reason) == (Phase.STALE, "internal error: non-finite command")
    assert status.predicted_speed == pytest.approx(1.0)
    # 50 ms of actuation latency ahead of the odometry: the prediction, not the measurement.
    assert status.predicted_position - status.measured_position == pytest.approx(0.05, abs=1e-6)


def test_a_call_bunched_after_the_last_steps_by_the_time_between_them() -> None:
    """A busy executor calls 5 ms after the last call of a 40 Hz loop: the target moves on by
    5 ms of acceleration, not a whole period's, and the ramp goes on as if the call had not
    been there (every target 4 m/s^2 from the start, the limit reached on time)."""
    car = exact_ut()
    sim = CarSimulator(car, seed=3, start_time=-0.2)
    nav = Navigation(LIMITS, car.latency, 40.0, speed_loop=car.controller_speed_loop(), adapt=False)
    nav.set_goal(2.0)
    times = [-0.2 + 0.025 * k for k in range(14)]
    times.insert(6, times[5] + 0.005)
    targets = []
    for now in times:
        sim.advance_to(now)
        for msg in sim.take_odometry(now):
            nav.update_odometry(**msg.kwargs())
        command = nav.run(now)
        sim.send(command, now)
        targets.append(nav.status.target_speed)
    # Each target holds until a period after its call: 4 m/s^2 up to that moment.
    assert targets == pytest.approx([min(4.0 * (now + 0.2 + 0.025), 1.0) for now in times], abs=1e-9)


def test_run_calls_further_apart_than_the_command_timeout_are_warned_about_once(
    caplog: pytest.LogCaptureFixture,
) -> None:
    nav = Navigation(LIMITS, control_rate=20.0, command_timeout=0.125)
    with caplog.at_level(logging.WARNING, logger="f110nav.navigation"):
        for now in (0.0, 0.125, 0.25):  # exactly the timeout apart, not beyond it
            nav.run(now)
        assert not caplog.records
        nav.run(0.5)
        nav.run(0.55)
        nav.run(1.0)
    assert [r.getMessage() for r in caplog.records] == [
        "run() calls 0.250 s apart: longer than the car's command timeout (0.125 s), it stops between them"
    ]


def test_a_control_period_as_long_as_the_command_timeout_is_refused() -> None:
    with pytest.raises(ConfigError) as refused:
        Navigation(LIMITS, control_rate=25.0, command_timeout=0.04)
    assert refused.value.field == "control_rate"
    assert "outlasts the car's command timeout of 0.04 s" in str(refused.value)


@pytest.mark.parametrize(
    ("settings", "message"),
    [
        ({"limits": 1.0}, "limits must be a MotionLimits, got 1.0"),
        ({"latency": 0.1}, "latency must be a Latency, got 0.1"),
        ({"speed_loop": "esc"}, "speed_loop must be a SpeedLoop (Ideal, RateLimited or FirstOrder), got 'esc'"),
        ({"estimator": True}, "estimator must be an EstimatorConfig or None (raw odometry), got True"),
    ],
)
def test_a_wrong_kind_of_object_is_refused_naming_the_argument_and_the_kind(
    settings: dict[str, Any], message: str
) -> None:
    field, value = next(iter(settings.items()))
    with pytest.raises(ConfigError) as refused:
        Navigation(**({"limits": LIMITS} | settings))  # type: ignore[arg-type]
    assert (str(refused.value), refused.value.field, refused.value.value) == (message, field, value)


def test_run_refuses_a_time_that_is_not_a_finite_number_in_seconds() -> None:
    with pytest.raises(ConfigError) as refused:
        ut_nav().run(now=math.nan)
    assert str(refused.value) == "now must be a finite number in (-inf, inf) s, got nan"


def test_the_defaults() -> None:
    """What a user gets without saying: 20 Hz, 1 mm, 0.25 s, 1 cm/s, 2 cm, learning on."""
    nav = Navigation(LIMITS)
    got = (nav.control_rate, nav.tolerance, nav.odom_timeout, nav.rest_speed, nav.rearm_distance, nav.adapt)
    assert got == (20.0, 0.001, 0.25, 0.01, 0.02, True)
    assert (nav.odometry_scale, nav.max_stamp_lead, nav.command_timeout, nav.latency) == (1.0, 0.1, None, Latency())


@pytest.mark.parametrize("received", [True, False])
def test_stale_odometry_says_how_old_and_by_which_clock(received: bool) -> None:
    """Stamps 0.09 s ahead of the calls (within the 0.1 s bound), then nothing: stale by
    arrival 0.25 s after the last message arrived, told when it arrived or not (then it
    arrived at the next call). Stamps that are old say so."""
    nav = ut_nav(odom_timeout=0.25)
    nav.set_goal(1.0)
    for k in range(5):
        now = 0.05 * k
        assert nav.update_odometry(**ODOM, stamp=now + 0.09, received=now if received else None)
        nav.run(now)
    nav.run(0.2 + 0.25)
    assert nav.status.phase is not Phase.STALE
    nav.run(0.2 + 0.26)
    assert (nav.status.phase, nav.status.reason) == (
        Phase.STALE, "odometry is 0.260 s old by arrival (its stamps are no guide) (timeout 0.25 s)",
    )  # fmt: skip
    nav = ut_nav(odom_timeout=0.25)
    assert nav.update_odometry(**ODOM, stamp=0.0, received=0.0)  # as old by either clock
    nav.run(0.3)
    assert (nav.status.phase, nav.status.reason) == (Phase.STALE, "odometry is 0.300 s old (timeout 0.25 s)")


def test_fresh_odometry_without_a_goal_is_idle() -> None:
    nav = ut_nav()
    assert nav.update_odometry(**ODOM, stamp=0.0, received=0.0)
    assert nav.run(0.05) == DriveCommand(0.0, 0.0)
    assert (nav.status.phase, nav.status.reason) == (Phase.IDLE, "no goal")


def test_goals_out_of_range_are_refused_with_the_range_and_unit() -> None:
    with pytest.raises(ConfigError) as far:
        ut_nav().set_goal(20_000.0)
    assert str(far.value) == "distance must be a finite number in [-10000, 10000] m, got 20000.0"
    with pytest.raises(ConfigError) as tight:
        Navigation(MotionLimits(1.0, 4.0, 4.0, max_curvature=1.0)).set_goal(1.0, 2.0)
    assert str(tight.value) == "curvature must be a finite number in [-1, 1] 1/m, got 2.0"


# -- the rest window's statistics, against numpy on the samples themselves ---------------------
@pytest.mark.parametrize("n", [3, 4, 5, 12, 40])
def test_the_rest_windows_errors_are_the_textbook_standard_errors(n: int) -> None:
    """rest_mean_error: the samples' std (n - 1) inflated by 1 + 2 / sqrt(n), over sqrt(n); inf
    below four samples. creep_error: the fitted slope's standard error (residuals about the
    line, n - 2, at least 1) times the span, inflated the same way."""
    from f110nav.core.navigation import creep_error, rest_mean_error

    rng = np.random.default_rng(n)
    times = np.sort(rng.uniform(0.0, 2.0, n))
    positions = 1.0 + rng.normal(0.0, 0.002, n) + rng.uniform(-0.003, 0.003) * times
    sums = _rest_sums(times, positions)
    inflate = 1.0 + 2.0 / math.sqrt(n)
    if n < 4:
        assert rest_mean_error(*sums) == math.inf
    else:
        expected = positions.std(ddof=1) * inflate / math.sqrt(n)
        assert rest_mean_error(*sums) == pytest.approx(expected, rel=1e-6)
    t = times - times[0]
    slope, intercept = np.polyfit(t, positions, 1)
    residuals = positions - (slope * t + intercept)
    sxx = float(((t - t.mean()) ** 2).sum())
    slope_error = math.sqrt(float((residuals**2).sum()) / max(n - 2, 1) / sxx)
    span = 0.7
    got = creep_error(sums[0], sums[2] - sums[1] ** 2 / n, sums[3], sums[4], float(slope), span)
    assert got == pytest.approx(slope_error * span * inflate, rel=1e-5)


@pytest.mark.parametrize(("creep", "confirmed"), [(0.24, True), (0.26, False), (-0.26, False)])
def test_a_noiseless_creep_is_refused_beyond_a_quarter_of_the_tolerance_across_the_window(
    creep: float, confirmed: bool
) -> None:
    """No noise, the mean on the goal: only the creep across the window decides, its length
    from the spread of the times (2 sqrt(3) standard deviations: the whole window for evenly
    spaced samples, a little more for few)."""
    from f110nav.core.navigation import rest_confirms

    times = np.arange(20) * 0.025
    span = 2.0 * math.sqrt(3.0) * times.std()
    positions = 2.0 + creep * 0.001 / span * (times - times.mean())
    assert rest_confirms(*_rest_sums(times, positions), goal=2.0, tolerance=0.001) is confirmed


def test_a_rest_window_is_judged_by_its_mean_and_how_well_it_is_known() -> None:
    """Mean 0.8 mm from the goal (tolerance 1 mm) and known to 0.3 mm: confirmed; 1.2 mm
    off, or known only to 0.6 mm (over half the tolerance): not; samples all at one instant
    show no creep."""
    from f110nav.core.navigation import rest_confirms, rest_mean_error

    times = np.arange(16) * 0.025
    noise = np.tile([1.0, -1.0], 8)  # std ~1.03, no slope to speak of: creep well inside
    for offset, std, confirmed in ((0.0008, 0.0003, True), (0.0012, 0.0003, False), (0.0, 0.0006, False)):
        positions = 2.0 + offset + noise * std * math.sqrt(16) / (1.0 + 2.0 / 4.0) / 1.0328
        sums = _rest_sums(times, positions)
        assert rest_mean_error(*sums) == pytest.approx(std, rel=0.01)
        assert rest_confirms(*sums, goal=2.0, tolerance=0.001) is confirmed, (offset, std)
    same = _rest_sums(np.zeros(5), np.full(5, 2.0005))
    assert rest_confirms(*same, goal=2.0, tolerance=0.001)


def test_a_learned_model_is_adopted_at_rest_and_mid_drive_only_when_it_is_worth_it() -> None:
    """`_sync_model`: at rest any new model is taken (the estimator restarts with it, keeping
    the stamp clock fitted so far); under an open-loop correction never; driving, only a model
    that explains the car clearly better than the told one; mid-braking, only one that needs
    more room to stop (over 2 %) or one that explains a braking the model in use misses by far."""
    from f110nav.core.navigation import NavStatus
    from f110nav.core.speed_loop import RateLimited

    class Fitted(HeldLearner):
        def __init__(self, loop: Any, score_told: float, misses: dict[Any, float]) -> None:
            super().__init__(loop, confirmed=True)
            self.score_told, self._misses = score_told, misses

        def model(self) -> Any:
            return self

        def misses(self, loop: object) -> float:
            return self._misses.get(loop, 0.0)

    told = RateLimited(9.0)

    def adopts(phase: Phase, new: Any, *, score_told: float = 0.0, miss_told: float = 0.0, miss_new: float = 0) -> bool:
        nav = Navigation(LIMITS, Latency(0.02, 0.02), 20.0, speed_loop=told)
        for k in range(6):  # a stamp clock with something fitted
            nav.update_odometry(**ODOM, stamp=0.05 * k, received=0.05 * k)
        nav._learner = Fitted(new, score_told, {told: miss_told, new: miss_new})  # type: ignore[assignment]
        nav._status = NavStatus(phase, "", 1.0, 0.0, 0.0, 0.0, 1.0, 0.5, 1.0, False, 0)
        estimator = nav._estimator
        assert estimator is not None
        changed = nav._sync_model()
        assert changed == (nav._loop is new)
        if changed:
            assert nav._plan.loop is new and nav._estimator is not estimator
            assert nav._estimator is not None and nav._estimator.clock is estimator.clock
        else:
            assert nav._loop is told and nav._estimator is estimator
        return changed

    slow = RateLimited(3.0)  # brakes at 3 of 4 m/s^2: a third more room
    assert adopts(Phase.DONE, slow) and adopts(Phase.IDLE, RateLimited(8.0))
    assert not adopts(Phase.CORRECT, slow, score_told=1e9)
    assert not adopts(Phase.CRUISE, slow, score_told=49.0) and adopts(Phase.CRUISE, slow, score_told=51.0)
    assert adopts(Phase.BRAKE, slow, score_told=51.0)
    assert not adopts(Phase.BRAKE, RateLimited(8.0), score_told=51.0, miss_told=15.0)  # the same room
    assert adopts(Phase.BRAKE, RateLimited(8.0), score_told=51.0, miss_told=17.0, miss_new=4.0)
    assert not adopts(Phase.BRAKE, RateLimited(8.0), score_told=51.0, miss_told=17.0, miss_new=4.5)


def test_future_stamped_odometry_is_counted_each_time_and_noted() -> None:
    nav = ut_nav()
    nav.set_goal(1.0)
    assert nav.update_odometry(**ODOM, stamp=0.0, received=0.0)
    nav.run(0.0)
    for stamp in (0.2, 0.3):  # 0.15 s and more ahead of their arrival (bound 0.1 s)
        assert not nav.update_odometry(**ODOM, stamp=stamp, received=0.05)
    nav.run(0.05)
    assert (nav.status.rejected_odometry, nav.status.reason) == (2, "future-stamped odometry refused")


def test_the_rest_window_keeps_the_sums_of_its_samples_from_its_first_time() -> None:
    from f110nav.core.navigation import _RestWindow

    rng = np.random.default_rng(4)
    times = 7.0 + np.cumsum(rng.uniform(0.02, 0.03, 12))
    positions = 1.0 + rng.normal(0.0, 0.001, 12)
    window = _RestWindow()
    for t, s in zip(times, positions, strict=True):
        window.add(float(t), float(s))
    assert window.samples == 12
    assert window._sums == pytest.approx(_rest_sums(times, positions), rel=1e-12)


def test_a_car_is_settled_only_once_its_loop_rolls_it_no_further_than_a_hundredth_of_the_tolerance() -> None:
    lagging = Navigation(LIMITS, speed_loop=FirstOrder(0.2, 0.2, 6.0), estimator=None)  # rolls on v * 0.2 s
    assert lagging._settled(0.0) and lagging._settled(0.04e-3)  # 8 um, 1 % of 1 mm: 10 um
    assert not lagging._settled(0.06e-3) and not lagging._settled(-2.5e-3)


def test_the_raw_odometry_is_timed_with_the_learned_dead_time_too() -> None:
    nav = Navigation(LIMITS, Latency(0.03, 0.02), 20.0, estimator=None)
    assert nav.update_odometry(**ODOM, stamp=1.0, received=1.0)
    nav._offset = 0.015  # learned: 15 ms more dead time than told
    assert nav._measurement()[0] == pytest.approx(1.0 - 0.03 - 0.015, abs=1e-12)


@pytest.mark.parametrize(
    ("speed", "target", "phase"),
    [
        (0.0, 0.5, Phase.ACCELERATE), (0.5, 0.6, Phase.ACCELERATE), (-0.5, -0.6, Phase.ACCELERATE),
        (0.5, 0.4, Phase.BRAKE), (0.5, -0.1, Phase.BRAKE), (-0.5, 0.0, Phase.BRAKE),
        (1.0, 1.0, Phase.CRUISE), (1.0, 1.0 + 1e-10, Phase.CRUISE), (0.0, 0.0, Phase.CRUISE),
    ],
)  # fmt: skip
def test_the_phase_says_whether_the_target_speeds_up_slows_down_or_holds(
    speed: float, target: float, phase: Phase
) -> None:
    from f110nav.core.navigation import _phase

    assert _phase(speed, target) is phase


def test_speeding_up_leads_through_the_learners_lead_loop_and_braking_through_the_model_in_use() -> None:
    """A command that speeds the car up is led through `lead_loop` (here a first-order loop the
    learner might fear the car is), one that slows it down through the model in use: less lead
    braking would overshoot. From rest counts as speeding up."""
    from f110nav.core.speed_loop import SpeedLoop

    class Leading(HeldLearner):
        def __init__(self, loop: SpeedLoop, lead: SpeedLoop) -> None:
            super().__init__(loop, confirmed=True)
            self._lead = lead

        def lead_loop(self, in_use: SpeedLoop, *, known: bool, current: bool) -> SpeedLoop:
            return self._lead

    car = exact_ut()
    told, lead = car.controller_speed_loop(), FirstOrder(0.1, 0.1, 30.0)
    nav = Navigation(LIMITS, car.latency, 20.0, speed_loop=told)
    nav._learner = Leading(told, lead)  # type: ignore[assignment]
    nav.set_goal(1.0)
    trace = _drive_statuses(nav, CarSimulator(car, seed=3, start_time=-0.2), start=-0.2, stop=1.5, period=0.05)
    assert trace[0][2].predicted_speed == 0.0 and trace[0][2].phase is Phase.ACCELERATE
    led = {Phase.ACCELERATE: lead, Phase.BRAKE: told, Phase.CRUISE: told}
    for phase, loop_used in led.items():
        calls = [(c, s) for _, c, s in trace if s.phase is phase]
        assert calls, phase
        for command, status in calls:
            expected = loop_used.command_for(status.predicted_speed, status.target_speed, 0.05)
            assert command.velocity == pytest.approx(expected, abs=1e-12), (phase, status)
    braking = [(c, s) for _, c, s in trace if s.phase is Phase.BRAKE and s.target_speed > 0.0]
    assert any(lead.command_for(s.predicted_speed, s.target_speed, 0.05) != c.velocity for c, s in braking)


def test_an_outlier_across_the_circle_leaves_the_arc_unwrapped_where_it_was() -> None:
    """On an arc of 1 m radius, one pose a little more than half a turn on: refused as an
    outlier, and only evaluated, not committed. Committed, the next good pose unwrapped a whole
    turn back (2 pi m) and the arc was re-anchored."""
    car = exact_ut()
    limits = MotionLimits(1.0, 4.0, 4.0, max_curvature=1.0)

    def drive(inject: bool) -> tuple[list[tuple[float, DriveCommand]], Navigation]:
        sim = CarSimulator(car, seed=5, start_time=-0.2)
        nav = Navigation(limits, car.latency, 20.0, speed_loop=car.controller_speed_loop(), adapt=False)
        nav.set_goal(1.5, 1.0)
        injected: list[bool] = []

        def across(msg: OdometryMsg) -> list[OdometryMsg]:
            if not inject or msg.stamp <= 0.5 or injected:
                return [msg]
            injected.append(True)
            (x, y), heading = msg.loc, msg.angle
            cx, cy = x - math.sin(heading), y + math.cos(heading)  # the centre, 1 m to the left
            phi = heading + math.pi / 2 + 0.02  # from the centre: half a turn and 0.02 rad on
            far = OdometryMsg(
                (cx + math.cos(phi), cy + math.sin(phi)), heading + math.pi + 0.02, msg.vel, 0.0, msg.stamp + 1e-3
            )
            return [msg, far]

        return loop(nav, sim, start=-0.2, stop=3.0, period=0.05, odometry=across), nav

    dirty, nav = drive(inject=True)
    clean, _ = drive(inject=False)
    assert (nav.status.rejected_odometry, nav.status.jumps, nav.done) == (1, 0, True)
    assert [t for t, _ in dirty] == [t for t, _ in clean]
    assert max(abs(a.velocity - b.velocity) for (_, a), (_, b) in zip(dirty, clean, strict=True)) <= 1e-12


@pytest.mark.parametrize(("offset", "jump"), [(0.19, False), (0.21, True)])
def test_an_odometry_offset_is_a_jump_only_beyond_what_a_plausible_motion_explains(offset: float, jump: bool) -> None:
    """Done on the goal, then the odometry moves `offset` [m] along the path and stays there.
    The jump threshold is the car at full speed (1 m/s) for the dead time it may have beyond
    the model (here none) plus three periods (0.15 s), plus 5 cm: 0.2 m. Beyond it: a jump,
    re-anchored, the car stays where it is; within it, the odometry is believed and the car
    driven back onto the goal as the odometry sees it."""
    nav, sim = _done(1.0, seed=3)

    def moved(msg: OdometryMsg) -> list[OdometryMsg]:
        along = (offset * math.cos(msg.angle), offset * math.sin(msg.angle))
        return [replace(msg, loc=(msg.loc[0] + along[0], msg.loc[1] + along[1]))] if msg.stamp > 2.5 else [msg]

    loop(nav, sim, start=2.05, stop=6.0, period=0.05, odometry=moved)
    assert nav.done and nav.status.jumps == int(jump)
    assert sim.travel == pytest.approx(1.0 if jump else 1.0 - offset, abs=nav.tolerance)
