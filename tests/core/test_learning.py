"""The learner's fit in slices: the same scores whatever the slicing, and at fast control rates
a slice is a bounded share of the work (a whole batch took 25-50 ms per call at 1 kHz)."""

from __future__ import annotations

import math
from collections import deque
from dataclasses import replace
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import f110nav.core.learning as learning
from f110nav import MotionLimits, Navigation
from f110nav.core.speed_loop import FirstOrder, RateLimited, SpeedLoop
from tests.helpers import exact_ut

LIMITS = MotionLimits(1.0, 4.0, 4.0)


def _problems_of_a_drive(monkeypatch: pytest.MonkeyPatch, rate: float) -> list[Any]:
    from f110nav.sim import run_drive

    problems: list[Any] = []
    init = learning._Problem.__init__

    def keep(self: Any, *args: Any, **kwargs: Any) -> None:
        init(self, *args, **kwargs)
        problems.append(self)

    monkeypatch.setattr(learning._Problem, "__init__", keep)
    car = exact_ut()
    nav = Navigation(LIMITS, car.latency, rate, speed_loop=car.controller_speed_loop(), adapt=True)
    run_drive(nav, car, distance=1.0, limits=LIMITS, control_rate=rate)
    return problems


def test_a_sliced_score_is_the_whole_score(monkeypatch: pytest.MonkeyPatch) -> None:
    problems = _problems_of_a_drive(monkeypatch, 1000.0)
    assert problems, "the learner never fitted"
    problem = problems[-1]
    assert problem.segments > 40  # 1 kHz: a horizon spans ~50 entries (5 ms each) of 250 commands
    rng = np.random.default_rng(3)
    candidates = problem.told[None, :] + rng.normal(0.0, 0.05, (9, problem.told.size))
    whole = problem.cost(candidates)
    slices = problem.sliced_cost(candidates, units=len(candidates) * len(problem.t0) * 3)
    yields = 0
    while True:
        try:
            next(slices)
            yields += 1
        except StopIteration as end:
            sliced = end.value
            break
    assert yields >= 10  # it paused, every 3 segments of the horizons (not once at the end)
    np.testing.assert_array_equal(sliced, whole)


@settings(max_examples=300, deadline=None)
@given(
    v=st.floats(-4.0, 4.0),
    u=st.floats(-4.0, 4.0),
    dt=st.sampled_from([0.0, 0.001, 0.005, 0.025, 0.05, 0.2]),
    tau_up=st.floats(0.0008, 3.0),
    ratio=st.floats(0.05, 20.0),
    sat=st.floats(0.5, 80.0),
    rest=st.sampled_from([1.0, 0.5, 0.05]),
)
def test_the_vector_loop_moves_as_the_scalar_loop(
    v: float, u: float, dt: float, tau_up: float, ratio: float, sat: float, rest: float
) -> None:
    """The fit scores candidates with `_first_order_vec`; it must be `FirstOrder.propagate`,
    element by element, whichever elements finish in which pass (the arrays mix a car at rest,
    one crossing zero and the drawn one, so the compaction between passes is exercised)."""
    tau_down = min(max(tau_up * ratio, 0.0008), 3.0)
    speeds = np.array([[v, 0.0, 0.3, -1.0]])
    commands = np.array([[u, 0.0, -0.5, 2.0]])
    durations = np.array([[dt, dt, 0.05, 0.0]])
    params = [np.full((1, 1), x) for x in (tau_up, tau_down, sat, rest)]
    v_end, dist = learning._first_order_vec(speeds, commands, durations, *params)
    loop = FirstOrder(tau_up, tau_down, sat, rest_gain=rest)
    for k in range(speeds.shape[1]):
        want_v, want_d = loop.propagate(float(speeds[0, k]), float(commands[0, k]), float(durations[0, k]))
        assert v_end[0, k] == pytest.approx(want_v, rel=1e-9, abs=1e-12)
        assert dist[0, k] == pytest.approx(want_d, rel=1e-9, abs=1e-12)


# (v, u, dt, tau_up, tau_down, saturation, rest_gain): where the loop's law changes, which
# random floats almost never hit (rest, exactly 1 m/s, the 5 cm/s rest speed, a slew across it,
# zero, a saturated start).
EDGES = [
    (0.0, 1.0, 0.05, 0.2, 0.05, 20.0, 1.0),
    (0.0, -1.0, 0.05, 0.2, 0.05, 20.0, 1.0),
    (1.0, 0.5, 0.05, 0.2, 0.05, 20.0, 1.0),
    (1.0, 0.0, 0.05, 0.1, 0.05, 10.0, 0.5),
    (0.0, 0.05, 0.05, 0.1, 0.05, 10.0, 0.5),
    (1.0, 0.05, 0.05, 0.1, 0.05, 10.0, 0.5),
    (0.05, 1.0, 0.05, 0.1, 0.05, 10.0, 0.5),
    (-0.05, 0.0, 0.05, 0.1, 0.05, 10.0, 0.5),
    (0.6, 0.0, 1.5, 0.1, 0.05, 0.5, 0.5),
    (0.01, 2.06, 0.05, 0.1, 0.05, 10.0, 0.5),
    (-0.5, 1.0, 0.05, 0.2, 0.05, 100.0, 1.0),
    (1.0, -0.5, 0.05, 0.2, 0.05, 100.0, 1.0),
    (-0.5, 0.5, 0.05, 0.2, 0.05, 100.0, 0.5),
    (1.0, 3.4, 0.05, 0.3, 0.2, 7.0, 1.0),
    (1.0, 1.0, 0.05, 0.3, 0.2, 7.0, 1.0),
    (1.0, 2.0, 0.0, 0.3, 0.2, 7.0, 1.0),
]


def test_the_vector_loop_moves_as_the_scalar_loop_at_its_edges() -> None:
    """Every edge case in one array (so they finish in different passes and the compaction
    between passes is exercised), element by element against `FirstOrder.propagate`."""
    cols = np.array(EDGES).T
    v_end, dist = learning._first_order_vec(*(c.reshape(1, -1) for c in cols))
    for k, (v, u, dt, tau_up, tau_down, sat, rest) in enumerate(EDGES):
        want_v, want_d = FirstOrder(tau_up, tau_down, sat, rest_gain=rest).propagate(v, u, dt)
        assert v_end[0, k] == pytest.approx(want_v, rel=1e-12, abs=1e-15), EDGES[k]
        assert dist[0, k] == pytest.approx(want_d, rel=1e-12, abs=1e-15), EDGES[k]


#: The ESC car's loop as told (first order, 150 / 100 ms, 6 m/s^2, an 8 m/s clamp).
_ESC = FirstOrder(0.15, 0.10, 6.0, max_command=8.0)
#: A manoeuvre with a 2 s cruise at 1.5 m/s (what shows the odometry's gain): (until [s], command).
_CRUISE_LEVELS = ((0.3, 0.0), (3.0, 1.5), (3.6, 0.0), (4.2, -0.8), (5.0, 0.0))


def _learner(loop: Any = None, latency: Any = None, period: float = 0.025) -> learning.CarLearner:
    """A learner told `loop` (default: the ESC loop) and `latency` (default 85 + 85 ms)."""
    from f110nav import Latency
    from f110nav.core.odometry_noise import OdometryNoise

    return learning.CarLearner(
        _ESC if loop is None else loop,
        Latency(0.085, 0.085) if latency is None else latency,
        period,
        noise=OdometryNoise(0.001, 0.02, 0.004),
    )


def _stepped(learner: learning.CarLearner, to: float) -> None:
    """Commands as sent: at rest since long before, then a step to `to` [m/s] taking effect at t = 0."""
    learner.command(-5.0, 0.0)
    learner.command(0.0, to)


def test_fast_commands_are_recorded_one_per_five_milliseconds() -> None:
    """At 1 kHz a horizon spanned 250 commands; the learner keeps one entry per 5 ms, the mean
    of the commands in it, and a command at the same instant replaces the one before (the car
    follows the later one). Commands 5 ms apart or more (200 Hz and slower) are all kept."""
    from f110nav import Latency, RateLimited

    fast = _learner(RateLimited(9.0), Latency(0.02, 0.02), 0.001)
    for k in range(12):
        fast.command(1.0 + 0.001 * k, 0.1 * k)
    assert [t for t, _ in fast._commands] == pytest.approx([1.0, 1.005, 1.010])
    assert [u for _, u in fast._commands] == pytest.approx([0.2, 0.7, 1.05])  # means of 0-0.4, 0.5-0.9, 1.0-1.1
    fast.command(1.0115, 5.0)
    fast.command(1.0115 + 1e-12, 3.0)  # the same instant: the later command is the one in effect
    assert fast._commands[-1][1] == pytest.approx((1.0 + 1.1 + 3.0) / 3.0)
    fast.command(1.020, 2.0)
    fast.command(1.020, 3.0)
    assert fast._commands[-1] == (1.020, 3.0)
    slow = _learner(RateLimited(9.0), Latency(0.02, 0.02), 0.005)
    for k in range(12):
        slow.command(1.0 + 0.005 * k, 0.1 * k)
    assert len(slow._commands) == 12


def test_a_controller_called_faster_than_its_period_learns_in_slices(monkeypatch: pytest.MonkeyPatch) -> None:
    """`ros nav` with trigger:=odometry runs a 20 Hz Navigation on every 1 kHz odometry message:
    a fit sized for 20 Hz (a whole batch a call) took milliseconds per message and the node
    fell behind. The learner slices by the measured call interval, not the nominal period."""
    seen: list[float] = []
    sliced = learning._Problem.sliced_cost

    def spy(self: Any, candidates: Any, units: float) -> Any:
        seen.append(units)
        return sliced(self, candidates, units)

    monkeypatch.setattr(learning._Problem, "sliced_cost", spy)
    from f110nav.sim import run_drive

    car = exact_ut().with_changes(speed_loop=FirstOrder(0.2, 0.05, 9.0))  # told rate-limited: it will fit
    for called_at, finite in ((20.0, False), (1000.0, True)):
        seen.clear()
        nav = Navigation(LIMITS, car.latency, 20.0, speed_loop=car.controller_speed_loop(), adapt=True)
        result = run_drive(nav, car, distance=1.0, limits=LIMITS, control_rate=called_at)
        assert seen, "the learner never fitted"
        assert all(np.isfinite(seen)) if finite else all(np.isinf(seen))
        assert result.completed and abs(result.final_error_m) < 1e-3


class _LearnsEvery:
    """An adapter that sends the command first and gives the learner its slice only every
    `every`-th call (never, with 0): `learn()` hands over the odometry queued since."""

    def __init__(self, nav: Navigation, every: int) -> None:
        self.nav, self.every, self.calls, self.queued = nav, every, 0, 0

    def set_goal(self, distance: float, curvature: float = 0.0) -> None:
        self.nav.set_goal(distance, curvature)

    def update_odometry(self, **kwargs: Any) -> bool:
        ok = self.nav.update_odometry(**kwargs)
        self.queued = max(self.queued, len(self.nav._unobserved))
        return ok

    def run(self, now: float) -> Any:
        command = self.nav.run(now, learn=False)
        self.calls += 1
        if self.every and self.calls % self.every == 0:
            self.nav.learn()
        return command

    @property
    def done(self) -> bool:
        return self.nav.done

    @property
    def status(self) -> Any:
        return self.nav.status


def test_odometry_reaches_the_learner_off_the_command_path_and_in_order() -> None:
    """The learner's bookkeeping of each message waits for `learn()` (after the command is out):
    it must see every message, in its goal's coordinate (a new goal's shift comes after the
    messages of the old one), whenever `learn()` is called — and never pile up without it."""
    from f110nav.sim.closed_loop import run_goals

    car = exact_ut()  # told exactly: the learner confirms the told model, so every drive is the same
    horizons = []
    for every in (1, 7, 0):
        nav = Navigation(LIMITS, car.latency, 20.0, speed_loop=car.controller_speed_loop(), adapt=True)
        adapter = _LearnsEvery(nav, every)
        goals = [(1.0, 0.0), (-0.5, 0.0)]
        run_goals(adapter, car, goals=goals, limits=LIMITS, control_rate=20.0, hold=0.0)  # type: ignore[arg-type]
        learner = nav._learner
        assert learner is not None and not learner.active
        nav.learn()
        horizons.append(list(learner._data))
        assert adapter.queued <= 64
    assert len(horizons[0]) > 20
    assert horizons[1] == horizons[0]
    assert horizons[2][-10:] == horizons[0][-10:]  # handed over in bounded batches, none lost


_SHORT_20HZ = pytest.param(
    20.0,
    0.5,
    marks=pytest.mark.xfail(
        strict=True,
        reason="issue 11: 5.4 % past the limit; the fit's speeding-up constant from 7 horizons is 1.7x too "
        "slow, the prediction it makes of the commands in flight 0.12 m/s too low, and a braking command "
        "leading from that speed brakes harder (not learning: 7.4 % at 40 Hz)",
    ),
)


@pytest.mark.parametrize(("rate", "distance"), [_SHORT_20HZ, (20.0, 1.0), (20.0, 2.0), (40.0, 0.5), (40.0, 1.0)])
def test_braking_uses_the_told_constant_until_the_car_is_seen_braking(rate: float, distance: float) -> None:
    """An ESC car (first-order loop, told exactly) whose dead time is 30 % longer than told:
    the fit trades the untold dead time for a slower loop. Its braking constant, carried as
    the told ratio to the fitted speeding-up one, led the first braking past the deceleration
    limit by 42 %; until braking is seen every learned model brakes with the told constant."""
    from f110nav import Latency
    from f110nav.core.navigation import Phase
    from f110nav.sim import run_drive

    loop = FirstOrder(tau_up=0.15, tau_down=0.10, saturation=6.0)
    told = Latency(0.085, 0.085)
    car = exact_ut().with_changes(speed_loop=loop, latency=Latency(0.085 * 1.3, 0.085 * 1.3))
    limits = MotionLimits(3.0, 4.0, 4.0)
    nav = Navigation(limits, told, rate, speed_loop=loop.with_max_command(8.0), adapt=True)
    before_braking: list[FirstOrder] = []
    braking_since: list[float] = []

    def watch(t: float, nav: Any) -> None:
        if nav.status.phase == Phase.BRAKE and not braking_since:
            braking_since.append(t)
        # The odometry shows the braking a dead time and a horizon after it is commanded.
        if nav._learner.active and (not braking_since or t < braking_since[0] + 0.3):
            before_braking.append(nav._learner.loop())

    result = run_drive(nav, car, distance=distance, limits=limits, control_rate=rate, seed=3, on_tick=watch)
    fitted = {(m.tau_up, m.tau_down) for m in before_braking}
    if rate == 20.0:  # at 40 Hz the fit moves the loop only once braking is seen
        assert any(up != pytest.approx(0.15, rel=0.05) for up, _ in fitted), "the fit never moved the loop"
    assert all(down == pytest.approx(0.10, rel=1e-9) for _, down in fitted)
    assert result.completed and abs(result.final_error_m) < 1e-3
    assert result.max_accel_mps2 <= 1.01 * limits.max_accel
    assert result.max_decel_mps2 <= 1.01 * limits.max_decel


def test_a_car_told_exactly_keeps_its_model_under_stamp_jitter() -> None:
    """The `real-car` profile told exactly, its odometry stamps jittered by +-10 ms (and 5 %
    dropped): the horizons' ends are timed to that error, so the told model explains them to the
    noise and a fit to the jitter is not used instead (6 of these 12 drives did, told model
    scored up to 5.7 x the noise, before the time error was part of the horizons' noise)."""
    from f110nav.sim import OdometryErrors, OdometryFaults, load_car, navigation_for, run_drive

    odometry = OdometryErrors(position_noise=0.002, heading_noise=0.002, speed_noise=0.02, scale_error=0.025)
    car = load_car("real-car").with_changes(odometry=odometry, faults=OdometryFaults(drop_rate=0.05, stamp_jitter=0.01))
    limits = MotionLimits(1.0, 4.0, 4.0)
    active, scores = 0, []
    for seed in range(12):
        nav = navigation_for(car, limits, 20.0)
        result = run_drive(nav, car, distance=2.0, limits=limits, control_rate=20.0, seed=seed)
        assert result.completed
        learner = nav._learner
        assert learner is not None
        active += learner.active
        scores.append(learner.model().score_told)
    assert active <= 3
    assert max(scores) <= 4.0


def test_a_new_model_keeps_the_stamp_clock() -> None:
    """The stamp clock is what the stamps showed of the sensor's clock: a learned model changes
    nothing of it (restarted, its first messages passed the stamps' jitter through unsmoothed)."""
    from f110nav import Latency
    from f110nav.sim import run_drive

    loop = FirstOrder(tau_up=0.15, tau_down=0.10, saturation=6.0)
    car = exact_ut().with_changes(speed_loop=loop, latency=Latency(0.085 * 1.3, 0.085 * 1.3))
    limits = MotionLimits(3.0, 4.0, 4.0)
    nav = Navigation(limits, Latency(0.085, 0.085), 20.0, speed_loop=loop.with_max_command(8.0), adapt=True)
    clocks: list[Any] = []

    def watch(t: float, nav: Any) -> None:
        if nav._estimator.clock is not (clocks[-1] if clocks else None):
            clocks.append(nav._estimator.clock)

    run_drive(nav, car, distance=1.0, limits=limits, control_rate=20.0, on_tick=watch)
    learner = nav._learner
    assert learner is not None and learner.active  # the model changed during the drive
    assert len(clocks) == 1 and clocks[0] is not None


@pytest.mark.parametrize("distance", [0.5, 2.0])
def test_a_learned_model_leads_fully_only_once_two_fits_agree_on_it(distance: float) -> None:
    """An ESC car whose dead time is 30 % shorter than told, at 40 Hz: the 12-horizon fit trades
    the dead time for a loop 40 % slower than the car's and explains the data to 1.2x the noise;
    led fully through it (as confirmed), the car accelerated 5.3 % past the limit."""
    from f110nav import Latency
    from f110nav.sim import run_drive

    loop = FirstOrder(tau_up=0.15, tau_down=0.10, saturation=6.0)
    car = exact_ut().with_changes(speed_loop=loop, latency=Latency(0.085 * 0.7, 0.085 * 0.7))
    limits = MotionLimits(1.0, 4.0, 4.0)
    nav = Navigation(limits, Latency(0.085, 0.085), 40.0, speed_loop=loop.with_max_command(8.0), adapt=True)
    result = run_drive(nav, car, distance=distance, limits=limits, control_rate=40.0)
    assert result.completed and abs(result.final_error_m) < 1e-3
    assert result.max_accel_mps2 <= 1.01 * limits.max_accel
    assert result.max_decel_mps2 <= 1.01 * limits.max_decel
    learner = nav._learner
    assert learner is not None and learner.active and learner.confirmed  # it did learn the car


def _esc_drive_leads(dead_scale: float, distance: float) -> list[tuple[int, bool, float, str]]:
    """Drive the ESC car (dead time x `dead_scale` of the told 85 + 85 ms) `distance` at 3 m/s,
    40 Hz: per control tick (horizons fitted on, full lead?, target speed [m/s], phase)."""
    from f110nav import Latency
    from f110nav.sim import run_drive

    loop = FirstOrder(tau_up=0.15, tau_down=0.10, saturation=6.0)
    car = exact_ut().with_changes(speed_loop=loop, latency=Latency(0.085 * dead_scale, 0.085 * dead_scale))
    limits = MotionLimits(3.0, 4.0, 4.0)
    nav = Navigation(limits, Latency(0.085, 0.085), 40.0, speed_loop=loop.with_max_command(8.0), adapt=True)
    ticks: list[tuple[int, bool, float, str]] = []
    leads: list[bool] = []  # what the command of this tick was led through: the model in use?
    lead_loop = nav._lead_loop

    def spy() -> Any:
        lead = lead_loop()
        leads.append(lead is nav._loop)
        return lead

    nav._lead_loop = spy  # type: ignore[method-assign]

    def watch(_t: float, controller: object) -> None:
        assert isinstance(controller, Navigation) and controller._learner is not None
        status = controller.status
        full = leads[-1] if leads else False
        leads.clear()
        ticks.append((controller._learner._fitted_on, full, status.target_speed, status.phase.value))

    result = run_drive(nav, car, distance=distance, limits=limits, control_rate=40.0, on_tick=watch)
    assert result.completed and abs(result.final_error_m) < 1e-3
    return ticks


def test_the_told_model_leads_fully_once_one_fit_confirms_it() -> None:
    """The ESC car told the truth (2 m at 3 m/s, 40 Hz): the first fit's six horizons confirm
    the told model (nothing of it was fitted to them), and the next command leads fully. It
    waited for twelve: 0.15 s more at a third of the lead, 3 periods of the first goal."""
    ticks = _esc_drive_leads(1.0, 2.0)
    first = next(k for k, (n, *_rest) in enumerate(ticks) if n >= 6)  # the tick the fit ended on
    assert ticks[first][0] < 12
    assert ticks[first + 1][1] and ticks[first + 1][3] == "accelerate"
    assert not any(full for _n, full, _v, _p in ticks[: first + 1])


def test_a_refit_that_moves_only_a_saturation_above_the_limits_keeps_the_full_lead() -> None:
    """The ESC car with its dead time 30 % shorter than told (5 m at 3 m/s, 40 Hz): the fits
    put the loop's saturation at 9.95, then 6.7 m/s^2 (true 6), both above the 4 m/s^2 limit
    where they never bind. Counted as a disagreement, the refit unconfirmed the model and the
    car went back to a third of the lead for 0.5 s (14 periods late); once the lead is full
    it now stays full until the planned speed reaches the speed limit."""
    ticks = _esc_drive_leads(0.7, 5.0)
    speeding = [(n, full) for n, full, v, phase in ticks if phase == "accelerate" and v < 2.999]
    first = next(k for k, (_n, full) in enumerate(speeding) if full)
    assert all(full for _n, full in speeding[first:])
    assert speeding[-1][0] > speeding[first][0]  # a refit came in between


def test_a_jump_of_raw_odometry_is_not_learned_as_motion() -> None:
    """Raw odometry (no estimator to re-anchor) jumps 1 m forward mid-drive: the horizons that
    span the jump are no motion of the car. Fitted, they made a loop of 1.5 ms 'explain' 2e4 x
    the noise, and corrections played through it never ended the drive."""
    from f110nav.sim import OdometryErrors, OdometryFaults, load_car, navigation_for, run_drive

    odometry = OdometryErrors(position_noise=0.002, heading_noise=0.002, speed_noise=0.02)
    car = load_car("real-car").with_changes(odometry=odometry, faults=OdometryFaults(jump_time=1.0, jump_x=1.0))
    limits = MotionLimits(1.0, 4.0, 4.0)
    nav = navigation_for(car, limits, 20.0, raw=True)
    result = run_drive(nav, car, distance=2.0, limits=limits, control_rate=20.0, seed=22)
    assert result.completed
    learner = nav._learner
    assert learner is not None
    nav.learn()
    rows = np.array(learner._data)
    trapezoid = 0.5 * (rows[:, 1] + rows[:, 5]) * (rows[:, 2] - rows[:, 0])
    assert np.max(np.abs(rows[:, 4] - trapezoid)) < 0.1
    assert learner.model().score_told < 10.0


def _drive_a_manoeuvre(nav: Navigation, loop: FirstOrder) -> tuple[list[float], list[float]]:
    """The car gets an open-loop manoeuvre (`override_sent`) while `nav` has a goal of 20 m:
    what `nav` predicted at each 50 ms tick, and the car's true speed at each tick."""
    from f110nav import DriveCommand, Latency
    from f110nav.sim.car import CarSimulator

    sim = CarSimulator(exact_ut().with_changes(speed_loop=loop, latency=Latency(0.05, 0.05)), seed=0, start_time=0.0)
    manoeuvre = [(0.3, 0.0), (1.8, 1.0), (2.8, 0.3), (4.3, 1.5), (6.0, 0.0), (7.0, -0.8), (8.5, 0.0)]
    nav.set_goal(20.0, 0.0)  # the controller would drive on: its commands differ from the car's
    predicted, true = [], []
    for k in range(170):
        now = 0.05 * k
        sim.advance_to(now)
        true.append(sim.speed)
        for msg in sim.take_odometry(now):
            nav.update_odometry(**msg.kwargs())
        nav.run(now=now)
        predicted.append(nav.status.predicted_speed)
        speed = next(v for end, v in manoeuvre if now < end)
        nav.override_sent(speed)
        sim.send(DriveCommand(speed, 0.0), now)
    return predicted, true


def test_a_command_overridden_is_what_the_learner_fits_the_car_to() -> None:
    """`override_sent`: the car got an open-loop manoeuvre (ros nav --maneuver, a replayed log, a
    joystick), not the controller's commands. The prediction runs through what it got (to the
    micrometre per second with the car's own model), and the learner fits the car to it: fitted
    to the commands the car never got, it learned a loop of 3 s (the car's is 0.25 s)."""
    from f110nav import Latency
    from f110nav.core.speed_loop import Scaled

    car_loop = FirstOrder(0.25, 0.15, 6.0)
    limits = MotionLimits(2.0, 4.0, 4.0)
    exact = Navigation(limits, Latency(0.05, 0.05), 20.0, speed_loop=car_loop, adapt=False, estimator=None)
    predicted, true = _drive_a_manoeuvre(exact, car_loop)
    # Each prediction is of the speed when the next command takes effect: one tick (50 ms) on.
    assert max(abs(p - t) for p, t in zip(predicted[:-1], true[1:], strict=True)) < 1e-6

    told = FirstOrder(0.12, 0.08, 6.0, max_command=8.0)  # twice as fast as the car
    nav = Navigation(limits, Latency(0.05, 0.05), 20.0, speed_loop=told, adapt=True)
    _drive_a_manoeuvre(nav, car_loop)
    for _ in range(200):
        nav.learn()
    learner = nav._learner
    assert learner is not None and learner.active
    fitted = learner.loop()
    fitted = fitted.inner if isinstance(fitted, Scaled) else fitted
    assert isinstance(fitted, FirstOrder)
    assert fitted.tau_up == pytest.approx(0.25, rel=0.05)
    assert fitted.tau_down == pytest.approx(0.15, rel=0.05)


def test_the_lead_while_unconfirmed_is_that_of_a_loop_a_third_as_slow() -> None:
    """Until the data confirm it, a command leads as for the model's loop a third as slow (its
    rate x 3), through the odometry's gain if one was learned; a lag below a 5 ms tick a third
    as long is no lag (led as an ideal loop); a rate limit leads as it is."""
    from f110nav import Latency, RateLimited
    from f110nav.core.odometry_noise import OdometryNoise
    from f110nav.core.speed_loop import Ideal, Scaled

    learner = learning.CarLearner(RateLimited(9.0), Latency(), 0.025, noise=OdometryNoise(0.002, 0.02, 0.005))
    base = FirstOrder(0.15, 0.09, 6.0, max_command=8.0, rest_gain=0.3, rest_speed=0.1)
    lead = learner._slower_lead(base)
    assert isinstance(lead, FirstOrder)
    assert (lead.tau_up, lead.tau_down, lead.saturation) == pytest.approx((0.05, 0.03, 18.0), rel=1e-12)
    assert (lead.rest_gain, lead.max_command) == (0.3, learner._max_command)
    scaled = learner._slower_lead(Scaled(base, 0.97))
    assert isinstance(scaled, Scaled) and scaled.gain == 0.97 and scaled.inner == lead
    assert isinstance(learner._slower_lead(FirstOrder(0.01, 0.011, 6.0)), Ideal)  # 3.3 and 3.7 ms
    assert isinstance(learner._slower_lead(FirstOrder(0.011, 0.01, 6.0)), Ideal)
    assert isinstance(learner._slower_lead(FirstOrder(0.013, 0.01, 6.0)), FirstOrder)  # 4.3 ms up: a lag
    assert isinstance(learner._slower_lead(FirstOrder(0.01, 0.013, 6.0)), FirstOrder)
    assert learner._slower_lead(RateLimited(9.0)) == RateLimited(9.0)


def test_the_learned_model_reports_what_was_fitted_and_how_well() -> None:
    """Before any fit: nothing learned, no confidence. After a drive on an ESC car told
    exactly but for its odometry, which reads 3 % short: the dead time and the loop as told,
    the odometry's gain apart from the loop, and a confidence that is 1 / the fit's score."""

    from f110nav import Latency
    from f110nav.sim import OdometryErrors
    from f110nav.sim.closed_loop import run_goals

    loop = FirstOrder(0.15, 0.10, 6.0)
    car = exact_ut().with_changes(
        speed_loop=loop, latency=Latency(0.085, 0.085), odometry=OdometryErrors(scale_error=-0.03)
    )
    limits = MotionLimits(3.0, 4.0, 4.0)
    nav = Navigation(limits, Latency(0.085, 0.085), 40.0, speed_loop=loop, adapt=True)
    assert nav._learner is not None
    first = nav._learner.model()
    assert (first.samples, first.active, first.confidence, first.odometry_gain) == (0, False, 0.0, 1.0)
    assert math.isnan(first.score_learned) and math.isnan(first.score_told)
    assert first.dead_time == pytest.approx(0.17, abs=1e-12) and first.speed_loop.kind == "first_order"
    run_goals(nav, car, goals=[(5.0, 0.0)], limits=limits, control_rate=40.0)
    learner = nav._learner
    model = learner.model()
    best = learner._best
    assert model.active and model.samples == learner._fitted_on > 0
    assert model.dead_time == pytest.approx(0.17 + float(best[0]), abs=1e-12)
    assert abs(model.dead_time - 0.17) <= 0.005
    assert model.odometry_gain == pytest.approx(math.exp(float(best[5])), rel=1e-12)
    assert 0.965 <= model.odometry_gain <= 0.975  # the odometry reads 3 % short
    assert isinstance(model.speed_loop, FirstOrder)  # the loop apart from the gain: as told
    assert model.speed_loop.tau_up == pytest.approx(0.15, rel=0.05)
    assert model.speed_loop.tau_down == pytest.approx(0.10, rel=0.05)
    assert model.score_learned == learner._score_learned < model.score_told == learner._score_told
    assert model.confidence == pytest.approx(min(1.0, 1.0 / model.score_learned), rel=1e-12)
    assert nav.status.learned == model
    # Told the dead time 30 ms short (the esc car's own odometry): the total it shows.
    late = car.with_changes(latency=Latency(0.085, 0.115), odometry=OdometryErrors())
    nav = Navigation(limits, Latency(0.085, 0.085), 40.0, speed_loop=loop, adapt=True)
    run_goals(nav, late, goals=[(5.0, 0.0)], limits=limits, control_rate=40.0)
    assert nav._learner is not None and nav._learner.model().active
    assert abs(nav._learner.model().dead_time - 0.2) <= 0.005


def test_a_loop_is_judged_by_how_far_it_missed_the_newest_horizons() -> None:
    """`misses`: the mean squared miss of the newest horizons' speeds, in units of their
    noise (what `_sync_model` asks mid-braking). The car's own loop misses by about the noise,
    one that brakes three times slower by far more; only the newest `horizons` count."""
    from f110nav import Latency
    from f110nav.sim.closed_loop import run_goals

    loop = FirstOrder(0.15, 0.10, 6.0)
    car = exact_ut().with_changes(speed_loop=loop, latency=Latency(0.085, 0.085))
    limits = MotionLimits(3.0, 4.0, 4.0)
    nav = Navigation(limits, Latency(0.085, 0.085), 40.0, speed_loop=loop, adapt=True)
    run_goals(nav, car, goals=[(2.0, 0.0)], limits=limits, control_rate=40.0)
    learner = nav._learner
    assert learner is not None and len(learner._data) > 20
    own = learner.misses(loop, horizons=20)
    slow_brake = learner.misses(FirstOrder(0.15, 0.30, 6.0), horizons=20)
    # the newest 20 are braking and rest: how the loop speeds up does not count there
    speeds_up_faster = learner.misses(FirstOrder(0.05, 0.10, 6.0), horizons=20)
    assert own <= 2.0 and slow_brake > learning._SURPRISE and speeds_up_faster <= 2.0
    assert learner.misses(FirstOrder(0.15, 0.30, 6.0), horizons=1) != slow_brake  # its own horizons
    empty = learning.CarLearner(loop, Latency(0.085, 0.085), 0.025, noise=learner.noise)
    assert empty.misses(loop) == 0.0  # nothing seen: nothing missed


_MANOEUVRE = ((0.3, 0.0), (1.0, 1.5), (1.6, 0.6), (2.6, 2.0), (3.4, 0.0), (4.0, -0.8), (5.0, 0.0))


def _feed(
    learner: learning.CarLearner,
    car: FirstOrder,
    dead_time: float,
    told_dead_time: float,
    start: float = 0.0,
    *,
    levels: tuple[tuple[float, float], ...] = _MANOEUVRE,
    gain: float = 1.0,
) -> None:
    """An open-loop manoeuvre at 40 Hz from `start` [s] (5 s long, at rest at its end; `levels`:
    (until [s], command [m/s])) on a car whose loop is `car` and whose commands take effect
    `dead_time` [s] after they are sent (odometry stamped at measurement, reading `gain` x the
    truth): the learner gets each command as the told dead time has it, and the odometry's
    position and speed at each odometry time."""
    period = 0.025
    sent = [next(u for end, u in levels if k * period < end) for k in range(round(5.0 / period))]
    events = sorted(
        [(start + k * period + dead_time, 0, u) for k, u in enumerate(sent)]
        + [(start + j * period + 0.0113, 1, 0.0) for j in range(round(5.0 / period))]
    )
    t, v, s, u = start, 0.0, 0.0, 0.0
    for k, command in enumerate(sent):
        learner.command(start + k * period + told_dead_time, command)
    for when, kind, value in events:
        v, ds = car.propagate(v, u, when - t)
        t, s = when, s + ds
        if kind == 0:
            u = value
        else:
            learner.observe(t, gain * s, gain * v)


def _fit(learner: learning.CarLearner, *, full: bool, interval: float | None = None) -> None:
    for _ in range(20000):
        if learner.step(full=full, interval=interval):
            return
    raise AssertionError("the fit never finished")


def test_a_full_fit_finds_the_car_it_was_not_told() -> None:
    """What a fit finds, apart from any drive: told a loop 25 % quicker and a dead time 20 ms
    short, the full fit at rest recovers the car's dead time to a millisecond and its speeding
    up, braking and saturation to a few percent, and explains the data far better than the told
    model. A quick fit (the dead time and the loop's constants only, on the newest 32 horizons:
    the last braking) finds the dead time and the braking constant those horizons show."""
    from f110nav import Latency
    from f110nav.core.odometry_noise import OdometryNoise

    car = FirstOrder(0.20, 0.12, 6.0, max_command=8.0)
    told = FirstOrder(0.15, 0.09, 6.0, max_command=8.0)
    noise = OdometryNoise(0.001, 0.01, 0.001)
    learner = learning.CarLearner(told, Latency(0.0, 0.08), 0.025, noise=noise)
    _feed(learner, car, dead_time=0.10, told_dead_time=0.08)
    assert len(learner._data) > 2 * learning._FIT_HORIZONS // 3
    _fit(learner, full=True)
    model = learner.model()
    assert learner.active and model.active
    assert model.dead_time == pytest.approx(0.10, abs=0.001)
    fitted = model.speed_loop
    assert isinstance(fitted, FirstOrder) and model.odometry_gain == 1.0
    assert fitted.tau_up == pytest.approx(0.20, rel=0.03)
    assert fitted.tau_down == pytest.approx(0.12, rel=0.05)
    assert fitted.saturation == pytest.approx(6.0, rel=0.05)
    assert fitted.rest_gain == 1.0
    assert model.score_learned < 0.01 * model.score_told
    assert model.score_told > learning._TOLD_OFF

    quick = learning.CarLearner(told, Latency(0.0, 0.08), 0.025, noise=noise)
    _feed(quick, car, dead_time=0.10, told_dead_time=0.08)
    _fit(quick, full=False)
    got = quick.model()
    assert got.active and got.samples == learning._QUICK_HORIZONS
    assert isinstance(got.speed_loop, FirstOrder)
    assert got.dead_time == pytest.approx(0.10, abs=0.002)
    assert got.speed_loop.tau_down == pytest.approx(0.12, rel=0.03)
    assert got.score_learned < 0.01 * got.score_told


def test_a_car_told_exactly_keeps_its_told_model() -> None:
    """The same manoeuvre on the car it was told: the told model explains it to the last
    digits, so no fit replaces it, quick or full, and nothing is learned."""
    from f110nav import Latency
    from f110nav.core.odometry_noise import OdometryNoise

    car = FirstOrder(0.20, 0.12, 6.0, max_command=8.0)
    for full in (True, False):
        learner = learning.CarLearner(car, Latency(0.0, 0.1), 0.025, noise=OdometryNoise(0.0002, 0.01, 0.001))
        _feed(learner, car, dead_time=0.10, told_dead_time=0.10)
        _fit(learner, full=full)
        assert not learner.active and learner.offset == 0.0 and learner.loop() is car
        assert learner.model().score_told < 1e-6


def test_a_fit_sliced_for_fast_calls_finds_what_the_whole_fit_finds() -> None:
    """Called at 1 kHz (`interval`), a fit runs in slices a thousandth of the work each; what
    it finds is the fit run whole, to the last bit, and a learned model in use competes in it
    (scored in slices too)."""
    from f110nav import Latency
    from f110nav.core.odometry_noise import OdometryNoise

    car = FirstOrder(0.20, 0.12, 6.0, max_command=8.0)
    told = FirstOrder(0.15, 0.09, 6.0, max_command=8.0)
    fits = []
    for interval in (None, 0.001):
        learner = learning.CarLearner(told, Latency(0.0, 0.08), 0.025, noise=OdometryNoise(0.001, 0.01, 0.001))
        _feed(learner, car, dead_time=0.10, told_dead_time=0.08)
        _fit(learner, full=True, interval=interval)
        _feed(learner, car, dead_time=0.10, told_dead_time=0.08, start=5.0)  # more of the same car
        _fit(learner, full=True, interval=interval)
        # the second fit found nothing better than the model in use: that settles it
        fits.append((learner._best.copy(), learner._score_told, learner._score_learned, learner.active))
        assert learner._settled is True and learner.confirmed
    (whole, *scores), (sliced, *sliced_scores) = fits
    assert np.array_equal(whole, sliced) and scores == sliced_scores
    assert scores[2] and scores[1] < 0.01 * scores[0]


def test_a_learned_model_gives_way_when_the_told_one_explains_the_newest_data() -> None:
    """Fitted to a car 25 % slower with a 20 ms longer dead time, the learner uses what it
    learned; then the car drives as it was told (a loop retuned, a wrong first impression):
    once the data window holds only that, the told model explains it clearly better, and the
    learner goes back to it, its dead time and loop as told."""
    from f110nav import Latency
    from f110nav.core.odometry_noise import OdometryNoise

    told = FirstOrder(0.15, 0.09, 6.0, max_command=8.0)
    learner = learning.CarLearner(told, Latency(0.0, 0.08), 0.025, noise=OdometryNoise(0.001, 0.01, 0.001))
    _feed(learner, FirstOrder(0.20, 0.12, 6.0, max_command=8.0), dead_time=0.10, told_dead_time=0.08)
    _fit(learner, full=True)
    assert learner.active and learner.offset == pytest.approx(0.02, abs=0.001)
    for k in range(1, 4):  # 3 manoeuvres of the told car push the other out of the fit's window
        _feed(learner, told, dead_time=0.08, told_dead_time=0.08, start=5.0 * k)
    _fit(learner, full=True)
    assert not learner.active
    assert learner.offset == 0.0 and learner.loop() is told
    assert learner.model().score_told < 1e-3


def test_the_cruise_reads_the_odometry_gain() -> None:
    """`_cruise_gain`: steady horizons' distance over what the command in effect covers (the
    median), at the learned dead time; none from fewer than 6 horizons, nor under commands
    below 0.2 m/s; within the gain's bounds."""
    commands = np.array([[0.0, 0.0], [1.0, 2.0], [3.0, 0.1]])
    span = 0.2

    def rows(gain: float, starts: Any) -> Any:
        return np.array([[t0, 2.0 * gain, t0 + span, 0.0, gain * 2.0 * span, 2.0 * gain, 0.0, 0.0] for t0 in starts])

    steady = rows(0.97, np.linspace(1.2, 2.6, 7))
    steady[0, 4] *= 1.5  # one horizon off (a bump): the median holds
    assert learning._cruise_gain(steady, commands, 0.0) == pytest.approx(0.97, rel=1e-12)
    assert learning._cruise_gain(steady[:5], commands, 0.0) is None  # too few
    # at a dead time 0.5 s longer, the first two horizons' command in effect is still 0
    assert learning._cruise_gain(steady, commands, 0.5) is None
    assert learning._cruise_gain(rows(0.97, np.linspace(3.2, 4.0, 7)), commands, 0.0) is None  # 0.1 m/s
    assert learning._cruise_gain(rows(0.5, np.linspace(1.2, 2.6, 7)), commands, 0.0) == pytest.approx(0.8)
    assert learning._cruise_gain(rows(2.0, np.linspace(1.2, 2.6, 7)), commands, 0.0) == pytest.approx(1.25)


def test_a_speeding_up_command_leads_through_the_model_in_use() -> None:
    """The lead is the model the controller plans with, not a newer fit it has not adopted:
    fully while that model is the learner's own and confirmed, or the told one and its score
    confirms it; else as a loop a third as slow. On the UT car whose odometry reads 3 % short
    (5 m at 3 m/s, 20 Hz, there and back), the fit at rest learned the gain while the second
    goal still drove on the told rate limit, and a lead through the fit asked 3.09 m/s."""
    from f110nav import Latency, RateLimited
    from f110nav.core.estimator import EstimatorConfig
    from f110nav.core.odometry_noise import OdometryNoise
    from f110nav.sim import load_car
    from f110nav.sim.closed_loop import run_goals

    told = FirstOrder(0.15, 0.09, 6.0, max_command=8.0)
    learner = learning.CarLearner(told, Latency(0.0, 0.08), 0.025, noise=OdometryNoise(0.001, 0.01, 0.001))
    _feed(learner, FirstOrder(0.20, 0.12, 6.0, max_command=8.0), dead_time=0.10, told_dead_time=0.08)
    _fit(learner, full=True)
    _feed(learner, FirstOrder(0.20, 0.12, 6.0, max_command=8.0), dead_time=0.10, told_dead_time=0.08, start=5.0)
    _fit(learner, full=True)
    assert learner.active and learner.confirmed
    held = learner.loop()
    third = learner._slower_lead(told)
    assert learner.lead_loop(held, known=False, current=True) is held
    assert learner.lead_loop(told, known=False, current=False) == third  # the told model: off by 30x its noise
    assert learner.lead_loop(told, known=True, current=False) is told
    older = FirstOrder(0.3, 0.2, 6.0, max_command=8.0)
    assert learner.lead_loop(older, known=False, current=False) == learner._slower_lead(older)
    exact = learning.CarLearner(told, Latency(0.0, 0.08), 0.025, noise=OdometryNoise(0.001, 0.01, 0.001))
    _feed(exact, told, dead_time=0.08, told_dead_time=0.08)
    _fit(exact, full=True)
    assert not exact.active and exact.lead_loop(told, known=False, current=False) is told  # confirmed by its score

    car = load_car("ut-automata")
    car = car.with_changes(odometry=replace(car.odometry, scale_error=-0.03))
    limits = MotionLimits(3.0, 4.0, 4.0)
    nav = Navigation(
        limits, Latency(), 20.0, speed_loop=RateLimited(9.0).with_max_command(8.0), estimator=EstimatorConfig()
    )
    results = run_goals(nav, car, goals=[(5.0, 0.0), (-5.0, 0.0)], limits=limits, control_rate=20.0, seed=79260)
    for result in results:
        assert result.completed and result.max_speed_mps <= 3.0 * 1.001


@pytest.mark.parametrize(
    ("told", "car", "dead_time"),
    [
        (RateLimited(9.0).with_max_command(8.0), FirstOrder(0.2053, 0.0474, 9.51, max_command=8.0), 0.0),
        (FirstOrder(0.15, 0.09, 6.0, max_command=8.0), FirstOrder(0.30, 0.05, 6.0, max_command=8.0), 0.12),
    ],
    ids=["first-order told rate-limited", "2x slower up, 2x quicker braking"],
)
def test_a_full_fit_finds_a_car_whose_speed_and_braking_are_both_off(
    told: SpeedLoop, car: FirstOrder, dead_time: float
) -> None:
    """Told a rate limit, the car is the first-order loop of the UT row `loop kind: car
    first_order`; or told a loop 2x quicker speeding up and 2x slower braking than the car.
    Searched one parameter at a time, the full fit ended at 0.15 / 0.077 s (12x the noise)
    and 0.22 / 0.067 s (6.6x); it now finds both constants and the dead time and explains the
    noise-free manoeuvre to within the noise."""
    from f110nav import Latency
    from f110nav.core.odometry_noise import OdometryNoise

    told_dead = 0.0 if dead_time == 0.0 else 0.08
    learner = learning.CarLearner(told, Latency(0.0, told_dead), 0.025, noise=OdometryNoise(0.001, 0.01, 0.001))
    _feed(learner, car, dead_time=dead_time, told_dead_time=told_dead)
    _fit(learner, full=True)
    model = learner.model()
    fitted = model.speed_loop
    assert learner.active and isinstance(fitted, FirstOrder)
    assert model.dead_time == pytest.approx(dead_time, abs=0.001)
    assert fitted.tau_up == pytest.approx(car.tau_up, rel=0.04)
    assert fitted.tau_down == pytest.approx(car.tau_down, rel=0.08)
    assert model.score_learned <= learning._CONFIRMED


def test_one_full_fit_reads_the_odometry_gain_off_a_cruise() -> None:
    """A cruise shows the odometry's gain (its distance against the command's), which nothing
    else separates from a slower loop: one full fit, after a 2 s cruise of a car told exactly
    but for odometry reading 3 % short, finds the gain (its refinement alone reaches 2.7 %)
    and the told loop and dead time. Without the cruise the gain stays 1."""
    from f110nav import Latency
    from f110nav.core.odometry_noise import OdometryNoise
    from f110nav.core.speed_loop import Scaled

    car = FirstOrder(0.15, 0.10, 6.0, max_command=8.0)
    learner = learning.CarLearner(car, Latency(0.0, 0.1), 0.025, noise=OdometryNoise(0.0002, 0.01, 0.001))
    _feed(learner, car, dead_time=0.1, told_dead_time=0.1, levels=_CRUISE_LEVELS, gain=0.97)
    assert len(learner._cruise) >= learning._MIN_HORIZONS
    _fit(learner, full=True)
    model = learner.model()
    assert model.active and model.odometry_gain == pytest.approx(0.97, abs=0.002)
    assert model.dead_time == pytest.approx(0.1, abs=0.002)
    assert isinstance(model.speed_loop, FirstOrder)
    assert model.speed_loop.tau_up == pytest.approx(0.15, rel=0.03)
    assert isinstance(learner.loop(), Scaled)

    short = ((0.3, 0.0), (0.8, 1.5), (1.4, 0.0), (2.0, -0.8), (5.0, 0.0))  # no cruise
    learner = learning.CarLearner(car, Latency(0.0, 0.1), 0.025, noise=OdometryNoise(0.0002, 0.01, 0.001))
    _feed(learner, car, dead_time=0.1, told_dead_time=0.1, levels=short, gain=0.97)
    _fit(learner, full=True)
    assert learner.model().odometry_gain == 1.0


# -- the learner's parts, one by one ------------------------------------------------------------


def test_a_learned_model_as_json_and_as_a_line() -> None:
    """The status topic's JSON carries every field under its unit's name; the line for a
    person names the loop's constants to four digits (not its kind or clamp twice), the
    odometry's gain only beyond 0.3 % off, and whether the model is in use."""
    loop = FirstOrder(0.1504, 0.10, 6.0, max_command=8.0)
    model = learning.LearnedModel(0.1724, loop, 0.97, 0.5, 33, True, 7.25, 0.0142)
    assert model.as_dict() == {
        "dead_time_s": 0.1724,
        "speed_loop": {
            "model": "first_order",
            "tau_up": 0.1504,
            "tau_down": 0.1,
            "saturation": 6.0,
            "max_command": 8.0,
        },
        "odometry_gain": 0.97,
        "confidence": 0.5,
        "horizons": 33,
        "active": True,
        "score_told": 7.25,
        "score_learned": 0.0142,
    }
    assert model.describe() == (
        "learned: dead time 172.4 ms, first_order loop (tau_up 0.1504, tau_down 0.1, saturation 6), "
        "odometry reads -3.0 % of the loop's speed, fit to 0.014 x noise (told model: 7.2), 33 horizons, in use"
    )
    from f110nav.core.speed_loop import RateLimited

    quiet = learning.LearnedModel(0.0, RateLimited(9.0), 1.003, 0.0, 0, False, 2.0, 1.0)
    assert quiet.describe() == (
        "learned: dead time 0.0 ms, rate_limited loop (accel 9), fit to 1 x noise (told model: 2), "
        "0 horizons, not in use"
    )
    assert "odometry reads +0.4 %" in replace(quiet, odometry_gain=1.0035).describe()
    assert "odometry reads -10.0 % of the loop's speed" in replace(quiet, odometry_gain=0.9).describe()


def test_parameters_become_a_clean_loop() -> None:
    """`_as_loop`: lags both below 4 ms are a rate limit at the saturation; a gain from rest
    counts only below 0.7, an odometry gain only beyond 0.3 % from 1; the braking constant is
    the speeding-up one times the ratio, within 0.8 ms and 3 s."""

    from f110nav.core.speed_loop import RateLimited, Scaled

    learner = _learner()

    def loop(tau_up: float, ratio: float = 1.0, sat: float = 6.0, rest: float = 1.0, gain: float = 1.0) -> Any:
        return learner._as_loop(np.log(np.array([1.0, tau_up, ratio, sat, rest, gain])))

    def same(a: Any, b: Any) -> bool:  # the same kind and values, to the rounding of exp(log(x))
        return (
            type(a) is type(b)
            and a.to_dict().keys() == b.to_dict().keys()
            and all(
                x == y if isinstance(x, str) else x == pytest.approx(y, rel=1e-12)
                for x, y in zip(a.to_dict().values(), b.to_dict().values(), strict=True)
            )
        )

    assert same(loop(0.0039), RateLimited(6.0, max_command=8.0))
    assert same(loop(0.0039, ratio=1.03), FirstOrder(0.0039, 0.0039 * 1.03, 6.0, max_command=8.0))  # 4.02 ms braking
    assert same(loop(0.0039 * 1.03, ratio=1 / 1.03), FirstOrder(0.0039 * 1.03, 0.0039, 6.0, max_command=8.0))
    assert same(loop(0.0041), FirstOrder(0.0041, 0.0041, 6.0, max_command=8.0))
    assert same(loop(0.0039, rest=0.5), FirstOrder(0.0039, 0.0039, 6.0, max_command=8.0, rest_gain=0.5))
    slow_start = loop(0.15, ratio=0.5, rest=0.69)
    assert isinstance(slow_start, FirstOrder) and slow_start.rest_gain == pytest.approx(0.69)
    assert slow_start.tau_down == pytest.approx(0.075)
    assert same(loop(0.15, rest=0.71), FirstOrder(0.15, 0.15, 6.0, max_command=8.0))
    assert loop(0.15, ratio=1e-4).tau_down == 0.0008 and loop(2.0, ratio=10.0).tau_down == 3.0
    assert same(loop(0.15, gain=1.0029), FirstOrder(0.15, 0.15, 6.0, max_command=8.0))
    scaled = loop(0.15, gain=0.9969)
    assert isinstance(scaled, Scaled) and scaled.gain == pytest.approx(0.9969) and same(scaled.inner, loop(0.15))
    assert math.isclose(loop(0.15, gain=1.0031).gain, 1.0031)


def test_saturations_above_the_limits_agree_whatever_they_are() -> None:
    """`_agree` with the controller's larger limit: saturations above it never bind, so they
    agree at any distance; at or below it they must be within 10 % as before (log 9.95 / 6.7
    m/s^2 is 0.40, the refit that had sent an ESC drive back to a third of the lead)."""
    a, b = np.zeros(6), np.zeros(6)
    a[3], b[3] = math.log(9.95), math.log(6.7)
    assert not learning._agree(a, b)
    assert learning._agree(a, b, rate_cap=4.0)
    assert learning._agree(a, b, rate_cap=6.7)
    assert learning._agree(a, b, rate_cap=7.2)  # 9.95 counts as 7.2: 7 % from 6.7
    assert not learning._agree(a, b, rate_cap=8.0)  # ... as 8.0: 18 % from 6.7
    b[3] = math.log(6.0)
    c = b.copy()
    c[3] = math.log(6.0 * math.exp(0.101))
    assert not learning._agree(b, c, rate_cap=20.0)  # both below the cap: 10 % as without it
    assert learning._agree(b, c, rate_cap=6.0)


def test_two_fits_agree_within_5_ms_10_percent_and_1_percent() -> None:
    """`_agree`: the dead times within 5 ms, each of the loop's four log parameters within 0.1,
    the odometry's log gain within 0.01 (both ends inside)."""
    base = np.zeros(6)
    assert learning._agree(base, base)
    for k, limit in enumerate((0.005, 0.1, 0.1, 0.1, 0.1, 0.01)):
        for sign in (1.0, -1.0):
            moved = base.copy()
            moved[k] = sign * limit
            assert learning._agree(base, moved), (k, sign)
            moved[k] = sign * limit * 1.01
            assert not learning._agree(base, moved), (k, sign)


def test_the_prior_is_the_told_model_and_how_far_it_may_be_off() -> None:
    """`_prior`: a first-order loop's own constants (lag known to a factor e^0.5); a rate limit
    or an ideal loop as a lag of 1 ms known only to e^3, saturating at the rate (at most 60);
    the dead time known to 30 % of the told one, at least a period; an odometry gain as told."""

    from f110nav import Latency
    from f110nav.core.speed_loop import Ideal, RateLimited, Scaled

    mean, sd = learning._prior(FirstOrder(0.2, 0.05, 6.0, rest_gain=0.3), Latency(0.1, 0.1), 0.025)
    assert mean == pytest.approx([0.0, math.log(0.2), math.log(0.25), math.log(6.0), math.log(0.3), 0.0])
    assert list(sd) == pytest.approx([0.06, 0.5, 0.7, 0.4, 1.0, 0.03])
    mean, sd = learning._prior(RateLimited(9.0), Latency(), 0.05)
    assert mean == pytest.approx([0.0, math.log(0.001), 0.0, math.log(9.0), 0.0, 0.0])
    assert list(sd) == pytest.approx([0.05, 3.0, 0.7, 0.4, 1.0, 0.03])
    assert learning._prior(RateLimited(80.0), Latency(), 0.05)[0][3] == pytest.approx(math.log(60.0))
    assert learning._prior(Ideal(), Latency(), 0.05)[0][3] == pytest.approx(math.log(60.0))
    mean, _ = learning._prior(Scaled(FirstOrder(0.15, 0.15, 6.0), 0.97), Latency(0.1, 0.1), 0.025)
    assert mean[5] == pytest.approx(math.log(0.97)) and mean[1] == pytest.approx(math.log(0.15))


def test_the_other_kinds_of_loop_near_the_told_one() -> None:
    """`_kinds`: a rate limit (1 ms, braking alike) and lags of 50, 150 and 300 ms keeping the
    told braking proportion; every other parameter as the centre, which stays as it was."""

    centre = np.array([0.01, math.log(0.15), math.log(0.5), math.log(6.0), math.log(0.3), math.log(0.97)])
    kept = centre.copy()
    kinds = learning._kinds(centre)
    assert [math.exp(p[1]) for p in kinds] == pytest.approx([0.001, 0.05, 0.15, 0.3])
    assert [p[2] for p in kinds] == pytest.approx([0.0, math.log(0.5), math.log(0.5), math.log(0.5)])
    for p in kinds:
        assert list(p[[0, 3, 4, 5]]) == list(centre[[0, 3, 4, 5]])
    assert np.array_equal(centre, kept)


def test_the_learners_bounds_follow_the_told_dead_time_and_period() -> None:
    """The dead-time offset may go 60 % of the told dead time either way, at least two periods,
    never below no dead time at all (5 ms spare); a horizon is the dead time and a period, at
    least two periods and 50 ms; the told model sits inside the bounds."""

    from f110nav import Latency
    from f110nav.core.speed_loop import RateLimited

    learner = _learner(latency=Latency(0.085, 0.085), period=0.025)
    assert learner._lower[0] == pytest.approx(-0.102) and learner._upper[0] == pytest.approx(0.102)
    assert learner._horizon == pytest.approx(0.195)
    short = _learner(latency=Latency(0.0, 0.03), period=0.05)  # two periods: 0.1 s
    assert short._lower[0] == pytest.approx(-0.035) and short._upper[0] == pytest.approx(0.1)
    assert short._horizon == pytest.approx(0.1)
    none = _learner(loop=RateLimited(9.0), latency=Latency(), period=0.01)
    assert none._lower[0] == pytest.approx(-0.005) and none._upper[0] == pytest.approx(0.02)
    assert none._horizon == pytest.approx(0.05)
    assert list(learner._lower[1:]) == pytest.approx(
        [math.log(0.0008), math.log(0.05), math.log(0.5), math.log(0.05), math.log(0.8)]
    )
    upper = [math.log(3.0), math.log(20.0), math.log(80.0), 0.0, math.log(1.25)]
    assert list(learner._upper[1:]) == pytest.approx(upper)
    huge = _learner(loop=FirstOrder(5.0, 5.0, 6.0, max_command=8.0))  # beyond 3 s: the told model clipped in
    assert huge._told[1] == pytest.approx(math.log(3.0))
    tiny = _learner(loop=FirstOrder(0.0005, 0.0005, 0.3, max_command=8.0))  # below 0.8 ms and 0.5 m/s^2
    assert tiny._told[1] == pytest.approx(math.log(0.0008)) and tiny._told[3] == pytest.approx(math.log(0.5))


def test_candidates_are_bounded_and_brake_as_pinned() -> None:
    """`_bound`: with a braking pin every candidate's braking constant is the pinned one (its
    ratio follows its own speeding-up constant); every parameter is clipped into the bounds."""

    learner = _learner()
    p = np.array([[0.5, math.log(0.2), 0.0, math.log(6.0), 0.0, 0.0], [0.0, math.log(0.05), 9.0, 0.0, 0.0, 0.0]])
    free = learner._bound(p, None)
    assert free[0, 0] == learner._upper[0] and free[1, 2] == learner._upper[2] and free[0, 1] == p[0, 1]
    low = learner._bound(-10.0 * np.ones((1, 6)), None)
    assert np.array_equal(low[0], learner._lower)
    pinned = learner._bound(p, math.log(0.1))
    assert np.exp(pinned[:, 1] + pinned[:, 2]) == pytest.approx([0.1, 0.1])
    assert np.array_equal(p[1], [0.0, math.log(0.05), 9.0, 0.0, 0.0, 0.0])  # the input untouched


def _horizon_row(v0: float, dv: float) -> tuple[float, float, float, float, float, float, float, float]:
    return (0.0, v0, 0.2, dv, 0.1, v0 + dv, 0.0, 0.0)


def test_braking_is_pinned_to_the_told_constant_until_three_horizons_show_it() -> None:
    """`_braking_pin`: a told first-order loop pins braking to its own constant until the data
    hold three horizons slowing by more than 5 cm/s + 10 % of their speed (either direction);
    a told rate limit pins nothing, and neither does an empty window."""

    from f110nav.core.speed_loop import RateLimited, Scaled

    learner = _learner()
    assert learner._braking_pin() is None  # no data
    learner._data.extend([_horizon_row(1.0, 0.5)] * 10 + [_horizon_row(0.0, -0.5)] * 3)  # backwards from rest
    assert learner._braking_pin() == pytest.approx(math.log(0.10))
    learner._data.extend([_horizon_row(1.0, -0.16), _horizon_row(-1.0, 0.16)])
    learner._data.append(_horizon_row(2.0, -0.25))  # exactly at its threshold: not braking
    assert learner._braking_pin() == pytest.approx(math.log(0.10))
    learner._data.append(_horizon_row(2.0, -0.26))
    assert learner._braking_pin() is None
    scaled = _learner(loop=Scaled(FirstOrder(0.15, 0.12, 6.0), 0.97))
    scaled._data.append(_horizon_row(1.0, 0.5))
    assert scaled._braking_pin() == pytest.approx(math.log(0.12))
    rate_limited = _learner(loop=RateLimited(9.0))
    rate_limited._data.append(_horizon_row(1.0, 0.5))
    assert rate_limited._braking_pin() is None


def test_a_horizon_is_informative_only_if_a_command_could_change_the_speed_visibly() -> None:
    """`_informative`: the commands in effect over the horizon (the one at its start
    included) must differ from its start speed, or among themselves, by more than three sigma
    of the speed noise and 1 % of the speed; no command yet: nothing to learn."""

    learner = _learner()
    visible = 3.0 * math.sqrt(learner.noise.speed_var(2.0)) + 0.02
    assert not learner._informative(0.0, 1.0, 2.0)  # no command
    learner.command(0.0, 2.0)
    assert not learner._informative(0.5, 1.0, 2.0)  # a steady cruise at its command
    for share, seen in ((1.01, True), (0.99, False), (-1.01, True), (-0.99, False)):
        away = _learner()
        away.command(0.0, 2.0 + share * visible)
        assert away._informative(0.5, 1.0, 2.0) == seen, share
    learner.command(0.8, 2.0 + 1.01 * visible)  # a step within the horizon
    assert learner._informative(0.5, 1.0, 2.0) and not learner._informative(0.5, 0.79, 2.0)
    assert learner._informative(0.9, 1.0, 2.0)  # its own start's command counts
    for share, seen in ((0.6, True), (0.45, False)):  # each level within sight of the start, apart by 1.2 / 0.9
        levels = _learner()
        levels.command(0.0, 2.0 - share * visible)
        levels.command(0.8, 2.0 + share * visible)
        assert levels._informative(0.5, 1.0, 2.0) == seen, share
    assert not learner._informative(-1.0, -0.5, 0.0)  # before any command took effect


def test_the_noise_the_data_show_and_a_horizons_miss_variance() -> None:
    """`_noise_share`: the score of the model in use, within [0.05, 1], once the fit saw two
    fits' worth of horizons (else, and before any fit, the whole configured noise).
    `_miss_var`: both speed readings' noise, 3 % of the change, the ends' time error."""
    learner = _learner()
    assert learner._noise_share() == 1.0
    learner._fitted_on, learner._score_told = 12, 0.3
    assert learner._noise_share() == pytest.approx(0.3)
    learner._score_told = 0.01
    assert learner._noise_share() == 0.05
    learner._score_told = 5.0
    assert learner._noise_share() == 1.0
    learner._active, learner._score_learned = True, 0.2
    assert learner._noise_share() == pytest.approx(0.2)
    learner._fitted_on = 11
    assert learner._noise_share() == 1.0
    expected = 2.0 * learner.noise.speed_var(1.5) + (0.03 * 0.5) ** 2 + 1e-4
    assert learner._miss_var(1.5, 0.5, 1e-4) == pytest.approx(expected, rel=1e-12)


def test_what_the_controller_reads_of_the_learner() -> None:
    """`confirmed` needs a score of at most 4: the told model's on at least 6 horizons (one
    fit's), a learned one's on at least 12 and two fits that agree; `offset` is the learned
    dead-time offset while active, else 0; `loop()` is the told loop until then, and the
    learned one cached while it stands."""
    learner = _learner()
    assert not learner.confirmed and learner.offset == 0.0 and learner.loop() is learner.told_loop
    learner._fitted_on, learner._score_told = 6, 4.0
    assert learner.confirmed
    learner._score_told = 4.01
    assert not learner.confirmed
    learner._score_told, learner._fitted_on = 1.0, 5
    assert not learner.confirmed
    learner._fitted_on = 11
    learner._active, learner._score_learned, learner._best = True, 1.0, learner._told.copy()
    learner._best[0] = 0.02
    learner._settled = True
    assert not learner.confirmed and learner.offset == pytest.approx(0.02)  # 11 horizons
    learner._fitted_on, learner._settled = 12, False
    assert not learner.confirmed
    learner._score_learned, learner._settled = 4.01, True
    assert not learner.confirmed
    learner._score_learned = 4.0
    assert learner.confirmed
    first = learner.loop()
    assert learner.loop() is first and first == _ESC
    learner._best[1] += 0.1
    assert learner.loop() is not first and learner.loop().tau_up == pytest.approx(0.15 * np.exp(0.1))


def test_odometry_out_of_order_or_across_a_jump_makes_no_horizon() -> None:
    """`observe`: a message no later than the last is dropped; a horizon's distance beyond
    5 cm + what its two speeds allow is a jump, which leaves only the newest message to start
    from; `shift` moves what is kept to a new goal's arc and `forget_recent` drops it."""
    learner = _learner()
    learner.command(-1.0, 1.0)
    for k in range(12):  # 1 m/s, steady: cruise horizons only (none informative)
        learner.observe(0.025 * k, 0.025 * k, 1.0)
    learner.observe(0.1, 5.0, 1.0)  # earlier than the last: ignored
    assert learner._recent[-1][:3] == (0.275, 0.275, 1.0)
    kept = len(learner._recent)
    learner.shift(-0.5)
    assert [r[1] for r in learner._recent] == pytest.approx([0.025 * k - 0.5 for k in range(12 - kept, 12)])
    cruises = len(learner._cruise)
    learner.observe(0.3, 0.3 - 0.5 + 0.051, 1.0)  # 5.1 cm ahead of the motion: a jump
    assert len(learner._recent) == 1 and len(learner._cruise) == cruises
    learner.forget_recent()
    assert not learner._recent


def _observe_motion(learner: learning.CarLearner, times: Any, accel: float) -> None:
    """Odometry of a car speeding up at `accel` [m/s^2] from rest at t = 0 (exact readings)."""
    for t in times:
        learner.observe(float(t), 0.5 * accel * float(t) ** 2, accel * float(t))


def test_a_horizon_row_is_what_its_two_ends_measured() -> None:
    """`observe`: a horizon runs from the oldest message at least a horizon (dead time + a
    period: 0.195 s) back to the newest; its row holds both ends' times and speeds, the change
    and the distance, and the variance the ends' time errors add (each end's time variance
    times the odometry's own acceleration, or speed, there, squared)."""
    learner = _learner()
    learner.noise.time_std = 0.01
    _stepped(learner, 1.0)
    _observe_motion(learner, [0.025 * k for k in range(8)], 2.0)  # up to 0.175 s: no horizon yet
    assert not learner._data
    _observe_motion(learner, [0.2], 2.0)
    assert len(learner._data) == 1
    t0, v0, t1, dv, ds, v1, var_dv, var_ds = learner._data[0]
    assert (t0, v0, t1) == (0.0, 0.0, 0.2)
    assert (dv, ds, v1) == pytest.approx((0.4, 0.04, 0.4), rel=1e-12)
    assert var_dv == pytest.approx(1e-4 * 2.0**2 * 2, rel=1e-9)
    assert var_ds == pytest.approx(1e-4 * 0.4**2, rel=1e-9)
    _observe_motion(learner, [0.2049], 2.0)  # within 5 ms of the last horizon's end: none
    assert len(learner._data) == 1
    _observe_motion(learner, [0.2051], 2.0)
    assert len(learner._data) == 2 and learner._data[1][0] == 0.0  # 0.025 is not a horizon back yet
    _observe_motion(learner, [0.225], 2.0)
    assert learner._data[2][0] == 0.025 and learner._data[2][2] == 0.225


def test_a_horizon_starts_only_under_commands_the_learner_sent() -> None:
    """No horizon whose start lies within the dead-time search (0.102 s) of the first command
    recorded: what was in effect before it is unknown."""
    learner = _learner()
    learner.command(0.0, 1.0)
    _observe_motion(learner, [0.025 * k for k in range(14)], 2.0)  # horizons from 0 .. 0.125 s
    assert [row[0] for row in learner._data] == pytest.approx([0.125])  # the first 0.102 s past 0.0 (+ the grid)
    sent_earlier = _learner()
    sent_earlier.command(-0.11, 0.0)
    sent_earlier.command(0.0, 1.0)
    _observe_motion(sent_earlier, [0.025 * k for k in range(14)], 2.0)
    assert [row[0] for row in sent_earlier._data] == pytest.approx([0.0, 0.025, 0.05, 0.075, 0.1, 0.125])


def test_a_horizon_the_model_misses_by_far_calls_for_a_refit_now() -> None:
    """A horizon the model in use misses by more than 16 x the noise makes the quick refit due
    at once (20 new horizons' worth), unless a fit is under way; one it explains counts once."""

    told = _ESC
    times = [0.025 * k for k in range(9)]
    as_told = _learner(loop=told)
    _stepped(as_told, 1.0)
    for t in times:  # the told loop's own response to the step, exactly
        as_told.observe(t, t - 0.15 * (1.0 - math.exp(-t / 0.15)), 1.0 - math.exp(-t / 0.15))
    assert len(as_told._data) == 1 and as_told._new == 1
    slower = _learner(loop=told)
    _stepped(slower, 1.0)
    _observe_motion(slower, times, 2.0)  # 0.4 m/s after 0.2 s, where the told loop is at 0.74
    assert len(slower._data) == 1 and slower._new == learning._REFIT_AFTER
    busy = _learner(loop=told)
    _stepped(busy, 1.0)
    busy._fit = iter(())
    _observe_motion(busy, times, 2.0)
    assert busy._new == 1
    faster = _learner(loop=told)
    _stepped(faster, 1.0)
    _observe_motion(faster, times, 5.0)  # 1.0 m/s after 0.2 s: ahead of the told loop
    assert faster._new == learning._REFIT_AFTER

    def told_response(learner: learning.CarLearner, late: float, error: float) -> None:
        _stepped(learner, 1.0)
        for t in times:  # the told loop, `late` [s] late, its last speed `error` off
            x = max(t - late, 0.0)
            v = 1.0 - math.exp(-x / 0.15) + (error if t == times[-1] else 0.0)
            learner.observe(t, x - 0.15 * (1.0 - math.exp(-x / 0.15)), v)

    active = _learner(loop=told)  # the learned dead time 100 ms longer: predicted from 100 ms earlier
    active._active, active._best = True, active._told.copy()
    active._best[0] = 0.1
    told_response(active, 0.1, 0.0)
    assert len(active._data) == 1 and active._new == 1
    for share, new in ((None, 1), (0.05, learning._REFIT_AFTER)):  # a miss of ~4 x the noise
        near = _learner(loop=told)
        if share is not None:  # the data show a twentieth of the noise configured
            near._fitted_on, near._score_told = 12, share
        told_response(near, 0.0, 0.062)
        assert near._new == new, share


def test_old_commands_are_dropped_two_seconds_before_the_oldest_horizon() -> None:
    """The commands kept reach 2 s before the oldest horizon kept (before any horizon: before
    the newest message), and always the one in effect then."""
    sent = (-5.0, -4.0, -3.0, 1.0, 1.3, 1.6)
    learner = _learner()
    for t in sent:
        learner.command(t, 1.0 + t / 10)
    _observe_motion(learner, [1.0 + 0.025 * k for k in range(9)], 5.0)  # from 5 m/s at 1 s
    assert [t for t, _ in learner._commands] == [-3.0, 1.0, 1.3, 1.6]
    assert learner._data[0][:2] == (1.0, 5.0)
    _observe_motion(learner, [3.5], 5.0)  # 2.5 s on, the oldest horizon still starts at 1 s
    assert [t for t, _ in learner._commands] == [-3.0, 1.0, 1.3, 1.6]
    fresh = _learner()
    for t in sent:
        fresh.command(t, 1.0 + t / 10)
    fresh.observe(3.5, 0.0, 0.0)  # no horizon yet: 2 s before this message
    assert [t for t, _ in fresh._commands] == [1.3, 1.6]


def test_a_fit_starts_when_enough_new_horizons_are_due() -> None:
    """`step`: no fit on fewer than 6 horizons; while driving, a quick fit once the new
    horizons reach half those of the last fit (at least 6, at most 20); standing, a full fit on
    any new horizon. A fit started resets the count, and `step` is True when it finishes."""
    from f110nav import Latency

    told = _ESC
    learner = _learner(loop=told, latency=Latency(0.0, 0.08))
    _feed(learner, told, dead_time=0.08, told_dead_time=0.08)
    rows = list(learner._data)
    assert len(rows) > 40

    def starts(data: int, new: int, fitted_on: int, *, full: bool = False) -> bool:
        learner._fit = None
        learner._data.clear()
        learner._data.extend(rows[:data])
        learner._new, learner._fitted_on = new, fitted_on
        assert learner.step(full=full) is False  # nothing finished in this call
        started = learner._fit is not None
        assert learner._new == (0 if started else new)
        return started

    assert not starts(5, 20, 0) and starts(6, 6, 0) and not starts(6, 5, 0)
    assert not starts(40, 5, 10) and starts(40, 6, 10)  # half of 10 is below the 6 at least
    assert not starts(40, 14, 30) and starts(40, 15, 30) and starts(40, 15, 31)  # half of 31: 15
    assert not starts(40, 19, 100) and starts(40, 20, 100)
    assert starts(40, 1, 100, full=True) and not starts(40, 0, 100, full=True)
    assert not starts(5, 1, 0, full=True)
    learner._fit = None
    learner._data.clear()
    learner._data.extend(rows)
    learner._new, learner._fitted_on = 6, 0
    calls = 1
    while not learner.step(full=False) and calls < 100:
        calls += 1
    assert learner._fit is None and 2 <= calls < 100  # a quick fit takes several calls
    assert learner._fitted_on == learning._QUICK_HORIZONS  # the newest 32 horizons


def test_a_fit_under_way_restarts_when_the_calls_come_twice_as_fast() -> None:
    """A fit sliced for one cadence is started over, sliced for the new one, once `step` is
    called at less than half its interval (a measured interval counts below half a period
    only), and counts as due at once."""
    from f110nav import Latency

    told = _ESC
    learner = _learner(loop=told, latency=Latency(0.0, 0.08))
    _feed(learner, told, dead_time=0.08, told_dead_time=0.08)
    learner._new = 6
    learner.step(full=False)
    first = learner._fit
    assert first is not None and learner._fit_cadence == 0.025
    learner.step(full=False, interval=0.0125)  # not below half the period: the period
    assert learner._fit is first and learner._fit_cadence == 0.025
    learner.step(full=False, interval=0.012)
    assert learner._fit is not first and learner._fit_cadence == 0.012 and learner._new == 0
    second = learner._fit
    learner.step(full=False, interval=0.006)  # exactly half of 12 ms: the same fit
    assert learner._fit is second
    learner.step(full=False, interval=0.0059)
    assert learner._fit is not second and learner._fit_cadence == 0.0059


def test_the_model_and_the_lead_are_computed_once_per_fit() -> None:
    """`model()` and `lead_loop` are read every control call: each is built once and kept
    until a fit (or another model in use) changes it."""
    from f110nav import Latency

    told = _ESC
    learner = _learner(loop=told, latency=Latency(0.0, 0.08))
    before = learner.model()
    assert learner.model() is before and before.samples == 0
    lead = learner.lead_loop(told, known=False, current=True)
    assert learner.lead_loop(told, known=False, current=True) is lead == learner._slower_lead(told)
    other = FirstOrder(0.3, 0.2, 6.0, max_command=8.0)
    assert learner.lead_loop(other, known=False, current=False) == learner._slower_lead(other)
    _feed(learner, FirstOrder(0.2, 0.12, 6.0, max_command=8.0), dead_time=0.1, told_dead_time=0.08)
    _fit(learner, full=True)
    after = learner.model()
    assert after is not before and after.samples == learner._fitted_on > 0 and learner.model() is after


def test_a_horizon_reaches_exactly_one_horizon_back() -> None:
    """On times exact in binary (16 Hz, 62.5 ms told dead time: a 0.125 s horizon), a horizon
    starts at the message exactly one horizon back, not the one before it; a message at the
    same time as the last is dropped (its acceleration would divide by zero)."""
    from f110nav import Latency
    from f110nav.core.speed_loop import RateLimited

    learner = _learner(loop=RateLimited(9.0), latency=Latency(0.0, 0.0625), period=0.0625)
    assert learner._horizon == 0.125
    learner.command(-1.0, 0.0)
    learner.command(0.0, 2.0)
    _observe_motion(learner, [0.0, 0.0625, 0.125], 2.0)
    assert [row[:3] for row in learner._data] == [(0.0, 0.0, 0.125)]
    _observe_motion(learner, [0.125], 2.0)  # again: dropped
    assert len(learner._recent) == 3
    _observe_motion(learner, [0.1875, 0.25], 2.0)
    assert [row[0] for row in learner._data] == [0.0, 0.0625, 0.125]


def test_the_model_states_its_confidence_as_the_inverse_of_its_fit() -> None:
    """Confidence 1 / the learned fit's score (at most 1), 0 before any fit."""
    learner = _learner()
    learner._score_learned, learner._fitted_on = 4.0, 20
    assert learner.model().confidence == 0.25
    learner._model, learner._score_learned = None, 0.5
    assert learner.model().confidence == 1.0


def test_the_slower_lead_keeps_the_clamp_and_the_rest_regime() -> None:
    """A third of the lag, three times the saturation, the same gain from rest, the learner's
    command clamp and the plain loop's rest speed."""
    learner = _learner(loop=FirstOrder(0.15, 0.12, 6.0, max_command=8.0))
    lead = learner._slower_lead(FirstOrder(0.3, 0.09, 4.0, rest_gain=0.5, rest_speed=0.2))
    assert lead == FirstOrder(0.3 / 3.0, 0.09 / 3.0, 12.0, max_command=8.0, rest_gain=0.5, rest_speed=0.05)


def test_misses_is_the_mean_squared_speed_miss_in_noise_units() -> None:
    """`misses` over the newest horizons: each horizon's speed predicted from its start
    through the commands (at the learned dead-time offset), missed by (v_pred - v)^2 over its
    variance, averaged, over the noise share."""

    told = _ESC
    learner = _learner(loop=told)
    _stepped(learner, 0.8)  # below the saturation's reach (6 m/s^2 x 0.15 s): exponential
    rows = [(0.0, 0.0, 0.2, 0.4, 0.04, 0.4, 1e-4, 0.0), (0.1, 0.2, 0.3, 0.5, 0.1, 0.7, 0.0, 0.0)]
    learner._data.extend(rows)

    def miss(v_pred: float, row: tuple[float, ...]) -> float:
        return (v_pred - row[5]) ** 2 / learner._miss_var(row[5], row[3], row[6])

    def response(v0: float, seconds: float) -> float:  # the told loop from v0 under the 0.8 m/s step
        return 0.8 + (v0 - 0.8) * math.exp(-seconds / 0.15)

    first = miss(response(0.0, 0.2), rows[0])
    second = miss(response(0.2, 0.2), rows[1])
    assert learner.misses(told, horizons=1) == pytest.approx(second, rel=1e-9)
    assert learner.misses(told, horizons=2) == pytest.approx((first + second) / 2, rel=1e-9)
    assert learner.misses(told) == pytest.approx((first + second) / 2, rel=1e-9)  # all there are
    more = _learner(loop=told)
    _stepped(more, 0.8)
    more._data.extend([rows[0]] * 2 + [rows[1]] * 4)
    assert more.misses(told) == pytest.approx(second, rel=1e-9)  # the newest four by default
    learner._fitted_on, learner._score_told = 12, 0.5
    assert learner.misses(told, horizons=2) == pytest.approx((first + second) / 2 / 0.5, rel=1e-9)
    learner._active, learner._score_learned, learner._best = True, 0.5, learner._told.copy()
    learner._best[0] = 0.05  # the learned dead time 50 ms longer: the horizons as 50 ms earlier
    later = miss(response(0.0, 0.15), rows[0])
    assert learner.misses(told, horizons=2) == pytest.approx((later + miss(response(0.2, 0.2), rows[1])) / 2 / 0.5)


def test_the_cruise_gain_at_its_edges() -> None:
    """`_cruise_gain` at the edges of what it counts: exactly six horizons; a horizon starting
    at a command's effect time runs under that command; the first command counts; horizons
    before any command, or under a command below 0.2 m/s, do not (0.2 itself does); no
    command at all: no gain."""
    span = 0.2

    def rows(gain: float, starts: Any, speed: float = 2.0) -> Any:
        v = speed * gain
        return np.array([[t0, v, t0 + span, 0.0, v * span, v, 0.0, 0.0] for t0 in starts])

    starts = np.array([1.0, 1.2, 1.4, 1.6, 1.8, 2.0])
    at_effect = np.array([[0.0, 0.0]] + [[t, 2.0] for t in starts])  # each horizon starts as its command takes effect
    assert learning._cruise_gain(rows(0.97, starts), at_effect, 0.0) == pytest.approx(0.97, rel=1e-12)
    first_only = np.array([[1.0, 2.0]])
    assert learning._cruise_gain(rows(0.97, starts), first_only, 0.0) == pytest.approx(0.97, rel=1e-12)
    assert learning._cruise_gain(rows(0.97, starts[:5]), first_only, 0.0) is None
    assert learning._cruise_gain(rows(0.97, starts), np.array([]), 0.0) is None
    before = np.concatenate([rows(0.97, starts), rows(1.2, np.linspace(0.0, 0.9, 7))])  # before the first command
    assert learning._cruise_gain(before, first_only, 0.0) == pytest.approx(0.97, rel=1e-12)
    slow = np.array([[1.0, 0.2]])
    assert learning._cruise_gain(rows(0.97, starts, speed=0.2), slow, 0.0) == pytest.approx(0.97, rel=1e-12)
    assert learning._cruise_gain(rows(0.97, starts, speed=0.1999), np.array([[1.0, 0.1999]]), 0.0) is None


def test_each_end_of_a_horizon_is_read_off_by_its_own_time_error_and_acceleration() -> None:
    """The variance a horizon's ends add: the first message's time variance times the
    acceleration between the first two messages, squared, plus the last message's times the
    acceleration between the last two (here they differ: v = 0.5 + 10 t^2, time errors 10 / 30
    ms); the distance's, each end's time variance times its speed squared."""
    learner = _learner()
    _stepped(learner, 1.0)
    times = [0.025 * k for k in range(9)]
    for k, t in enumerate(times):
        learner.noise.time_std = 0.01 if k == 0 else (0.03 if k == len(times) - 1 else 0.02)
        learner.observe(t, 0.5 * t + 10.0 * t**3 / 3.0, 0.5 + 10.0 * t**2)
    (row,) = learner._data
    first = (10.0 * 0.025**2 - 0.0) / 0.025
    last = (10.0 * 0.2**2 - 10.0 * 0.175**2) / 0.025
    assert row[6] == pytest.approx(1e-4 * first**2 + 9e-4 * last**2, rel=1e-9)
    assert row[7] == pytest.approx(1e-4 * 0.5**2 + 9e-4 * 0.9**2, rel=1e-9)


def test_a_jump_is_a_distance_no_motion_between_the_two_speeds_explains() -> None:
    """Over a horizon from 0.5 to 1.5 m/s in 0.2 s a distance may miss the trapezoid by
    5 cm + half the speed change x the span (0.15 m) before it is a jump; after a jump the
    newest message alone is kept, to start the next horizon from."""

    def after(miss: float) -> tuple[int, list[float]]:
        learner = _learner()
        _stepped(learner, 1.5)
        learner.observe(0.0, 0.0, 0.5)
        learner.observe(0.1, 0.1, 1.0)
        learner.observe(0.2, 0.2 + miss, 1.5)
        return len(learner._data), [r[0] for r in learner._recent]

    assert after(0.149) == (1, [0.0, 0.1, 0.2])
    assert after(-0.149) == (1, [0.0, 0.1, 0.2])
    assert after(0.151) == (0, [0.2])
    assert after(-0.151) == (0, [0.2])


def _one_horizon(v0: float, v1: float, commands: tuple[tuple[float, float], ...] = ()) -> learning.CarLearner:
    """A learner that saw one horizon (0 .. 0.2 s) from v0 to v1 [m/s] under `commands` (by
    default, one command of v0 since long before: a steady, uninformative one)."""
    learner = _learner()
    for t, u in commands or ((-5.0, v0),):
        learner.command(t, u)
    learner.observe(0.0, 0.0, v0)
    learner.observe(0.2, 0.1 * (v0 + v1), v1)
    return learner


def test_a_steady_cruise_is_kept_for_the_gain_one_per_horizon() -> None:
    """An uninformative horizon is kept as a cruise (for the odometry's gain) if it starts at
    0.2 m/s or more and its speed holds within 2 % + 5 mm/s, either direction; cruises do not
    overlap (the next starts where the last ended, or later); nothing else is kept."""
    for v0, v1, kept in (
        (1.0, 1.0, 1), (0.2, 0.2, 1), (0.19, 0.19, 0), (-1.0, -1.0, 1), (-1.0, -1.026, 0),
        (1.0, 1.024, 1), (1.0, 1.026, 0), (1.0, 0.977, 1), (1.0, 0.974, 0), (2.0, 2.045, 1), (2.0, 2.047, 0),
    ):  # fmt: skip
        learner = _one_horizon(v0, v1)
        assert (len(learner._data), len(learner._cruise)) == (0, kept), (v0, v1)
    learner = _one_horizon(1.0, 1.0)
    learner.observe(0.225, 0.225, 1.0)  # from 0.0 again: overlaps the cruise kept
    assert len(learner._cruise) == 1
    learner.observe(0.4, 0.4, 1.0)  # from 0.2, where the last ended
    assert [row[0] for row in learner._cruise] == [0.0, 0.2] and not learner._data


def test_the_command_before_a_horizon_counts_while_the_dead_time_may_still_hold_it() -> None:
    """A horizon starting as a new command takes effect (at the told dead time) is informative
    if the command before it differs: with the dead time uncertain, the older one may still act."""
    learner = _one_horizon(1.0, 1.0, commands=((-5.0, 0.0), (0.0, 1.0)))
    assert (len(learner._data), len(learner._cruise)) == (1, 0)
    learner = _one_horizon(1.0, 1.0, commands=((-5.0, 0.0), (-0.11, 1.0)))  # beyond the search (0.102 s)
    assert (len(learner._data), len(learner._cruise)) == (0, 1)


def test_a_fit_is_sliced_for_the_interval_measured_only_below_half_a_period() -> None:
    """A fit started with a measured call interval of zero, or of half the period or more, is
    sliced for the period; below half the period, for the interval."""
    from f110nav import Latency

    told = _ESC
    for interval, cadence in ((0.0, 0.025), (0.0125, 0.025), (0.0124, 0.0124), (None, 0.025)):
        learner = _learner(loop=told, latency=Latency(0.0, 0.08))
        _feed(learner, told, dead_time=0.08, told_dead_time=0.08)
        learner.step(full=False, interval=interval)
        assert learner._fit is not None and learner._fit_cadence == cadence, interval


def test_a_full_fit_weighs_each_horizon_as_misses_judges_it(monkeypatch: pytest.MonkeyPatch) -> None:
    """The full fit scores the newest 80 horizons and the cruises from the first of them on;
    each horizon's speed weighs by the variance `misses` judges it by (both readings' noise,
    3 % of the change, the ends' time error), its distance by both positions' noise, 3 % of
    the change over the span, 0.1 % of the distance and the ends' time error."""
    from f110nav import Latency

    problems: list[Any] = []
    init = learning._Problem.__init__

    def keep(self: Any, data: Any, *args: Any, **kwargs: Any) -> None:
        init(self, data, *args, **kwargs)
        problems.append((self, data))

    monkeypatch.setattr(learning._Problem, "__init__", keep)
    told = _ESC
    learner = _learner(loop=told, latency=Latency(0.0, 0.1))
    learner.noise.time_std = 0.004
    for start in (0.0, 5.0, 10.0):
        _feed(learner, told, dead_time=0.1, told_dead_time=0.1, start=start, levels=_CRUISE_LEVELS, gain=0.97)
    _fit(learner, full=True)
    problem, data = problems[-1]
    newest = np.array(learner._data)[-learning._FIT_HORIZONS :]
    cruises = np.array(learner._cruise)
    assert cruises[0, 0] < newest[0, 0] <= cruises[-1, 0]  # some cruises before the fit's window, some in it
    expected = np.concatenate([newest, cruises[cruises[:, 0] >= newest[0, 0]]])
    assert np.array_equal(data, expected)
    noise = learner.noise
    miss_var = [learner._miss_var(row[5], row[3], row[6]) for row in data]
    assert 1.0 / problem.w_v == pytest.approx(miss_var, rel=1e-12)
    span = data[:, 2] - data[:, 0]
    change = (0.03 * np.abs(data[:, 3]) * span) ** 2
    distance_var = 2.0 * noise.position_var + change + (0.001 * data[:, 4]) ** 2 + data[:, 7]
    assert 1.0 / problem.w_s == pytest.approx(distance_var, rel=1e-12)


@pytest.mark.parametrize("full", [True, False])
def test_a_fit_before_any_braking_keeps_the_told_braking_constant(full: bool) -> None:
    """Speeding up only (two steps up, no braking): every candidate, the grid's and the
    refinement's, brakes with the told constant, so the fit's braking constant is the told
    one to the last bits while its speeding-up constant follows the car (a loop 33 % slower).
    A quick fit moves neither the gain from rest nor the odometry's gain."""

    from f110nav import Latency
    from f110nav.core.odometry_noise import OdometryNoise

    told = _ESC
    car = FirstOrder(0.20, 0.30, 6.0, max_command=8.0)  # brakes three times slower: not seen
    learner = learning.CarLearner(told, Latency(0.0, 0.08), 0.025, noise=OdometryNoise(0.001, 0.01, 0.001))
    _feed(learner, car, dead_time=0.08, told_dead_time=0.08, levels=((0.3, 0.0), (1.5, 1.0), (5.0, 1.5)))
    assert learner._braking_pin() == pytest.approx(math.log(0.10))
    _fit(learner, full=full)
    best = learner._best
    assert math.exp(best[1] + best[2]) == pytest.approx(0.10, rel=1e-12)
    assert learner.active and math.exp(best[1]) == pytest.approx(0.20, rel=0.05)
    if not full:
        assert list(best[4:]) == list(learner._told[4:])


def _problem_of_a_manoeuvre(
    told: FirstOrder, levels: tuple[tuple[float, float], ...] = _MANOEUVRE
) -> tuple[learning.CarLearner, learning._Problem]:
    """A learner fed one manoeuvre of a car 25 % slower than told, and the problem of its fit."""
    from f110nav import Latency

    learner = _learner(loop=told, latency=Latency(0.0, 0.08))
    _feed(learner, FirstOrder(0.2, 0.12, 6.0, max_command=8.0), dead_time=0.1, told_dead_time=0.08, levels=levels)
    data = np.array(learner._data)
    noise = np.ones(len(data))
    problem = learning._Problem(
        data, np.array(learner._commands), noise, noise, learner._told, learner._prior_sd, 8.0, 0.2
    )
    return learner, problem


def test_a_family_member_scores_as_the_loop_it_stands_for() -> None:
    """The vector score of a candidate at the told dead time (no gain, no slow start) is the
    scalar score of the loop `_as_loop` makes of it, plus the prior: the same horizons pushed
    through the same commands (clamped alike to the car's 8 m/s), braking constants clipped
    alike (0.8 ms .. 3 s)."""
    told = _ESC
    beyond = ((0.3, 0.0), (1.5, 9.0), (3.0, 0.0), (4.0, -9.0), (5.0, 0.0))  # commands past the 8 m/s clamp
    at_once = ((1.0, 1.0), (2.0, 0.0), (5.0, 0.0))  # moving under the first command recorded
    for levels in (_MANOEUVRE, beyond, at_once):
        _scores_alike(told, levels)


def _scores_alike(told: FirstOrder, levels: tuple[tuple[float, float], ...]) -> None:

    learner, problem = _problem_of_a_manoeuvre(told, levels)
    ln = math.log
    for tau_up, ratio, sat in (
        (0.15, 2 / 3, 6.0),
        (0.2, 0.6, 6.0),
        (0.05, 3.0, 2.0),
        (2.0, 20.0, 20.0),
        (0.01, 0.05, 6.0),
    ):
        p = np.array([0.0, ln(tau_up), ln(ratio), ln(sat), 0.0, 0.0])
        prior = float(np.sum((p - learner._told) ** 2 / learner._prior_sd**2))
        scalar = learning._run_whole(problem.sliced_exact_cost(learner._as_loop(p), math.inf))
        assert float(problem.cost(p[None, :])[0]) == pytest.approx(scalar + prior, rel=1e-9), (tau_up, ratio)


def test_the_prior_costs_one_unit_per_standard_deviation_squared() -> None:
    """With no horizons a candidate's score is its prior alone: zero at the told model, one
    for each parameter one standard deviation off, four at two."""
    told = _ESC
    learner, _ = _problem_of_a_manoeuvre(told)
    empty = learning._Problem(
        np.zeros((0, 8)),
        np.array(learner._commands),
        np.ones(0),
        np.ones(0),
        learner._told,
        learner._prior_sd,
        8.0,
        0.2,
    )
    for k in range(6):
        for sigmas in (1.0, -2.0):
            p = learner._told.copy()
            p[k] += sigmas * learner._prior_sd[k]
            assert float(empty.cost(np.array([learner._told, p]))[1]) == pytest.approx(sigmas**2, rel=1e-12), k
    assert float(empty.cost(learner._told[None, :])[0]) == 0.0


def test_a_slice_of_a_score_is_the_work_it_was_given() -> None:
    """A scalar score yields after each `units` / (20 x segments) horizons (at least one), and
    unsliced (infinite units) never; a vector score after each `units` / (candidates x
    horizons + 800) segments (at least one), and once at the end of the batch (unsliced: only
    then)."""

    told = _ESC
    _, problem = _problem_of_a_manoeuvre(told)
    n, segments = len(problem.t0), problem.segments

    def slices(steps: Any) -> int:
        count = 0
        while True:
            try:
                next(steps)
            except StopIteration:
                return count
            count += 1

    for per in (1, 3, 7):
        assert slices(problem.sliced_exact_cost(told, 20.0 * segments * per)) == math.ceil(n / per) - 1
    assert slices(problem.sliced_exact_cost(told, 1.0)) == n - 1  # at least one horizon a slice
    assert slices(problem.sliced_exact_cost(told, math.inf)) == 0
    candidates = np.array([problem.told] * 4)
    per_pass = 4 * n + 800
    counts = [slices(problem.sliced_cost(candidates, per_pass * per + 0.5)) for per in (1, 2, segments)]
    assert counts[0] > counts[1] > counts[2] == 1, counts  # one segment a slice, two, all
    assert slices(problem.sliced_cost(candidates, 1.0)) == counts[0]  # at least one segment a slice
    assert slices(problem.sliced_cost(candidates, math.inf)) == 1


def test_a_command_is_recorded_once_and_a_reversal_always() -> None:
    """The same command again (to the last bits) adds no entry; its opposite is a new one."""
    learner = _learner()
    learner.command(0.0, 2.0)
    learner.command(0.1, 2.0)
    learner.command(0.2, -2.0)
    learner.command(0.3, -2.0 * (1.0 + 1e-12))
    assert learner._commands == deque([(0.0, 2.0), (0.2, -2.0)])


def test_the_learner_keeps_the_newest_240_horizons_and_40_cruises() -> None:
    """A car that lives long: the oldest horizons and cruises go first, so the memory and a
    fit's work stay bounded."""
    from f110nav import Latency

    told = _ESC
    learner = _learner(loop=told, latency=Latency(0.0, 0.08))
    for k in range(8):
        _feed(learner, told, dead_time=0.08, told_dead_time=0.08, start=5.0 * k, levels=_CRUISE_LEVELS)
    assert len(learner._data) == learning._WINDOW == 240 and len(learner._cruise) == learning._CRUISE == 40
    assert learner._data[0][0] > 5.0 and learner._cruise[0][0] > 5.0


def test_a_surprise_allows_three_percent_of_the_speeds_change() -> None:
    """The variance a surprise is judged against counts the model's 3 % of the speed's change
    over the horizon, not of the speeds: from 1 m/s a step to 2.5 m/s the told loop puts at
    2.105 m/s after 0.2 s, and 0.33 m/s short of that is a surprise (35 x the variance; it would
    be 11.5 x with 3 % of the speeds' sum)."""

    told = FirstOrder(0.15, 0.10, 50.0, max_command=8.0)
    learner = _learner(loop=told)
    learner.command(-5.0, 1.0)
    learner.command(0.0, 2.5)
    v1 = 2.5 - 1.5 * math.exp(-0.2 / 0.15) - 0.33
    learner.observe(0.0, 0.0, 1.0)
    learner.observe(0.2, 0.1 * (1.0 + v1), v1)
    assert len(learner._data) == 1 and learner._new == learning._REFIT_AFTER
