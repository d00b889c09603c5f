"""The discrete law: limits per period, exact stops, and no time wasted."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from f110nav.core.control_law import StepPlan
from f110nav.core.limits import MotionLimits
from f110nav.core.speed_loop import FirstOrder, Ideal, RateLimited, SpeedLoop

LOOPS: list[SpeedLoop] = [Ideal(), RateLimited(9.0), FirstOrder(0.12, 0.08, 12.0)]


def rollout(plan: StepPlan, remaining: float, v0: float, periods: int = 4000) -> tuple[float, float, int]:
    """Apply the law period after period, exactly as the car would; return where it stops."""
    s, v = 0.0, v0
    for n in range(periods):
        target = plan.target_speed(remaining - s, v)
        lo, hi = plan.reachable(v)
        assert lo - 1e-12 <= target <= hi + 1e-12
        u = plan.loop.command_for(v, target, plan.period)
        v, ds = plan.loop.propagate(v, u, plan.period)
        s += ds
        if abs(v) < 1e-12 and abs(remaining - s) < 1e-9:
            return s, v, n
    return s, v, periods


@pytest.mark.parametrize("loop", LOOPS)
def test_reachable_respects_the_limits(loop: SpeedLoop) -> None:
    plan = StepPlan.build(MotionLimits(2.0, 4.0, 6.0), loop, 0.05)
    assert plan.reachable(0.0) == pytest.approx((-0.2, 0.2))
    assert plan.reachable(1.0) == pytest.approx((0.7, 1.2))
    assert plan.reachable(2.0) == pytest.approx((1.7, 2.0))
    # Through zero: brake 0.1 m/s (a sixth of the period at 6 m/s^2), then 5/6 of 0.2 backwards.
    assert plan.reachable(0.1)[0] == pytest.approx(-(1 - 0.1 / 0.3) * 0.2)


@settings(max_examples=150, deadline=None)
@given(
    distance=st.floats(-20.0, 20.0).filter(lambda d: abs(d) > 1e-3),
    v0=st.floats(-3.0, 3.0),
    loop=st.sampled_from(LOOPS),
    period=st.sampled_from([0.025, 0.05]),
)
def test_law_stops_exactly_from_any_state(distance: float, v0: float, loop: SpeedLoop, period: float) -> None:
    plan = StepPlan.build(MotionLimits(3.0, 3.0, 6.0), loop, period)
    s, _, n = rollout(plan, distance, v0)
    assert n < 4000
    assert s == pytest.approx(distance, abs=1e-9)


def test_law_is_time_optimal_within_a_period() -> None:
    limits = MotionLimits(1.0, 4.0, 4.0)
    for loop in LOOPS:
        plan = StepPlan.build(limits, loop, 0.05)
        _, _, periods = rollout(plan, 2.0, 0.0)
        # T* = 2.25 s; the discrete optimum may not be shorter, and the law wastes < 2 periods.
        assert 2.25 - 0.05 <= periods * 0.05 <= 2.25 + 2 * 0.05


def test_braking_distance_exceeds_the_continuous_one_by_half_a_period() -> None:
    plan = StepPlan.build(MotionLimits(5.0, 4.0, 4.0), Ideal(), 0.05)
    v = 2.0  # continuous: v^2 / 2b = 0.5 m; discrete steps of 0.2 m/s held 0.05 s each
    assert plan.braking_displacement(v) == pytest.approx(0.05 * sum(2.0 - 0.2 * j for j in range(1, 11)))
    assert plan.braking_displacement(-v) == -plan.braking_displacement(v)


@pytest.mark.parametrize("loop", LOOPS, ids=lambda loop: type(loop).__name__)
@pytest.mark.parametrize("hold", [0.03, 0.07])
def test_a_hold_other_than_the_period_is_planned_for_that_hold(loop: SpeedLoop, hold: float) -> None:
    """Calls that alternate hold a command 30 or 70 ms under a 50 ms period: the target is the
    speed whose stop, after that hold, lands on the goal (not the one a period's hold would)."""
    plan = StepPlan.build(MotionLimits(3.0, 4.0, 4.0), loop, 0.05)
    v0 = 2.0
    wanted = v0 - 0.9 * 4.0 * hold  # braking at 90 % of the limit: beyond a period's reach in 70 ms
    remaining = plan.stop_position(v0, wanted, hold)
    target = plan.target_speed(remaining, v0, hold=hold)
    assert target == pytest.approx(wanted, abs=1e-6)
    assert abs(plan.target_speed(remaining, v0) - wanted) > 1e-3  # the period's hold is another speed
    if not isinstance(loop, FirstOrder):
        return  # an ideal loop or a rate limit stops from 0.1 m/s as far in any hold
    # Stopping within this hold lands within snap of the goal: stop exactly.
    slow = 0.1
    assert plan.reachable(slow, hold)[0] <= 0.0
    at_stop = plan.stop_position(slow, 0.0, hold)
    assert plan.target_speed(at_stop + 1e-4, slow, hold=hold, snap=2e-4) == 0.0
    assert abs(plan.stop_position(slow, 0.0) - at_stop) > 3e-4  # only this hold's stop is that close


@pytest.mark.parametrize("loop", LOOPS, ids=lambda loop: type(loop).__name__)
def test_the_root_search_takes_a_handful_of_evaluations(loop: SpeedLoop) -> None:
    """Illinois regula falsi: about 6 evaluations of the stop where bisection took about 42 (a
    braking period through a first-order loop cost milliseconds). Over 200 goals whose target
    lies inside the reachable speeds (so the search runs); a root on a kink of the braking
    distance can still take bisection's count, so the median and the mean are bounded."""
    rng = np.random.default_rng(1)
    counts = []
    for _ in range(200):
        plan = StepPlan.build(MotionLimits(3.0, 4.0, 4.0), loop, 0.05)
        hold = (None, 0.03, 0.07)[int(rng.integers(3))]
        v0 = float(rng.uniform(0.3, 3.0))
        lo, hi = plan.reachable(v0, hold)
        remaining = plan.stop_position(v0, float(rng.uniform(lo, hi)), hold)
        calls = 0
        stop_position = plan.stop_position

        def counted(*args: float | None, stop_position: Callable[..., float] = stop_position) -> float:
            nonlocal calls
            calls += 1
            return stop_position(*args)

        object.__setattr__(plan, "stop_position", counted)
        plan.target_speed(remaining, v0, hold=hold)
        counts.append(calls)
    assert np.median(counts) <= 8 and np.mean(counts) <= 10, (np.median(counts), np.mean(counts))


@pytest.mark.parametrize("gain", [0.97, 1.0, 1.03])
def test_a_scaled_loop_is_planned_within_the_limits_whatever_the_scale_is_of(gain: float) -> None:
    """Odometry reading `gain` x the loop's speed is a scale error of the odometry (the car
    moves at the loop's speed) or of the loop (at what odometry reads): the plan, in odometry
    units, keeps both within the limits (limits x min(1, gain))."""
    from f110nav.core.speed_loop import Scaled

    limits = MotionLimits(3.0, 4.0, 5.0)
    plan = StepPlan.build(limits, Scaled(RateLimited(9.0), gain), 0.025)
    factor = min(1.0, gain)
    assert plan.max_speed == pytest.approx(3.0 * factor, rel=1e-12)
    assert plan.up == pytest.approx(4.0 * 0.025 * factor, rel=1e-12)
    assert plan.down == pytest.approx(5.0 * 0.025 * factor, rel=1e-12)


@pytest.mark.parametrize("scale_error", [-0.03, 0.03])
def test_a_car_whose_odometry_reads_off_stays_within_its_true_limits_on_a_model_that_knows(
    scale_error: float,
) -> None:
    """Told the odometry's gain (as learning finds it), the car's true motion stays within the
    limits: 3 % past the speed limit when the odometry reads 3 % short, planned unscaled."""
    from f110nav import Latency, Navigation
    from f110nav.core.speed_loop import Scaled
    from f110nav.sim import OdometryErrors, load_car, run_drive

    car = load_car("ut-automata-exact")
    car = car.with_changes(odometry=OdometryErrors(scale_error=scale_error))
    limits = MotionLimits(3.0, 4.0, 4.0)
    told = Scaled(car.controller_speed_loop(), 1.0 + scale_error)
    nav = Navigation(limits, Latency(), 40.0, speed_loop=told, model_known=True, adapt=False, estimator=None)
    result = run_drive(nav, car, distance=5.0, limits=limits, control_rate=40.0)
    assert result.completed and abs(result.odometry_error_m) <= 1e-3
    assert result.max_speed_mps <= 3.0 * (1.0 + 1e-9)
    assert result.max_accel_mps2 <= 4.0 * (1.0 + 1e-6) and result.max_decel_mps2 <= 4.0 * (1.0 + 1e-6)
    gain = 1.0 + scale_error
    assert result.max_speed_mps >= 3.0 * min(1.0, gain) / gain * 0.999  # and no slower than that


# Exact binary fractions (a = b = 5 m/s^2 at 25 ms: 0.125 m/s a period) so that ranges which
# touch, touch exactly.
EXACT = StepPlan.build(MotionLimits(2.0, 5.0, 5.0), RateLimited(40.0), 0.025)


def test_a_car_above_the_speed_limit_is_brought_back_to_it_at_once() -> None:
    """Pushed past the limit, both ends of the reachable speeds sit at the limit on the side
    the car is on (not a range that lets it stay above)."""
    assert EXACT.reachable(2.5) == (2.0, 2.0)
    assert EXACT.reachable(-2.5) == (-2.0, -2.0)
    assert EXACT.target_speed(100.0, 2.5) == 2.0


def test_a_longer_hold_reaches_further_in_proportion() -> None:
    assert EXACT.reachable(1.0, 0.05) == (0.75, 1.25)  # two periods' change in a 50 ms hold
    assert EXACT.reachable(1.0, 0.0125) == (0.9375, 1.0625)


def test_the_previous_target_bounds_the_change_where_the_two_overlap() -> None:
    """The prediction says 1.0 m/s, the previous target was 1.0625: the target moves from both
    by no more than a period's change, so braking hard ends at 1.0625 - 0.125, not 1.0 - 0.125
    (and speeding up at 1.125, the prediction's reach)."""
    near, far = 0.05, 100.0
    assert EXACT.target_speed(near, 1.0, previous=1.0625) == 0.9375
    assert EXACT.target_speed(near, 1.0) == 0.875
    assert EXACT.target_speed(far, 1.0, previous=1.0625) == 1.125
    # The other side: the previous target below the prediction.
    assert EXACT.target_speed(far, 1.0, previous=0.9375) == 1.0625
    # Ranges that meet in one speed: that speed.
    assert EXACT.target_speed(near, 1.0, previous=1.25) == 1.125
    # Ranges apart: the prediction wins.
    assert EXACT.target_speed(near, 1.0, previous=1.5) == 0.875


def test_the_change_from_the_previous_target_is_limited_to_the_time_since_it() -> None:
    """A call bunched 12.5 ms after the last one, holding a full period: the target moves from
    the previous one by what 12.5 ms allow, from the prediction by a period's change."""
    assert EXACT.target_speed(100.0, 1.0, previous=1.0, since=0.0125) == 1.0625
    assert EXACT.target_speed(0.05, 1.0, previous=1.0, since=0.0125) == 0.9375
    # Over a 50 ms hold, the previous target's reach is that hold's.
    assert EXACT.target_speed(100.0, 1.0, hold=0.05, previous=1.0) == 1.25
    assert EXACT.target_speed(100.0, 1.0, hold=0.05, previous=0.875) == 1.125


def test_a_lowered_speed_limit_is_ramped_down_to_at_the_deceleration_limit() -> None:
    """A previous target of 3 m/s with a 2 m/s limit: 3 - 0.125 this period (over a bunched
    12.5 ms, half that), never a step to the new limit, and never more than braking needs."""
    assert EXACT.target_speed(100.0, 3.0, previous=3.0) == 2.875
    assert EXACT.target_speed(100.0, 3.0, previous=3.0, since=0.0125) == 2.9375
    assert EXACT.target_speed(100.0, 2.125, previous=2.125) == 2.0  # the ramp ends at the limit
    assert EXACT.target_speed(-100.0, -3.0, previous=-3.0) == -2.875
    # Near the goal the same: braking is bounded by the deceleration limit either way.
    assert EXACT.target_speed(0.1, 3.0, previous=3.0) == 2.875


def test_calls_closer_than_the_lag_allowance_follow_the_previous_targets_ramp() -> None:
    """Calls 5 ms apart on a loop that does not lag: a car taking commands at its own tick
    trails the previous target by more than 5 ms of change; while it trails by no more than the
    allowance, the target follows the previous one's ramp, not the prediction's reach."""
    plan = StepPlan.build(MotionLimits(2.0, 4.0, 4.0), RateLimited(9.0), 0.005)
    previous, trailing = 1.0, 1.0 - 0.05  # 12.5 ms of change behind: within the 25 ms allowance
    assert plan.target_speed(100.0, trailing, previous=previous) == pytest.approx(previous + 0.02)
    # Beyond the allowance the prediction's own reach stands.
    assert plan.target_speed(100.0, 1.0 - 0.2, previous=previous) == pytest.approx(0.8 + 0.02)
    # A lagging loop model trails by its lag already: its prediction is what it reaches.
    lagging = StepPlan.build(MotionLimits(2.0, 4.0, 4.0), FirstOrder(0.05, 0.05, 40.0), 0.005)
    assert lagging.target_speed(100.0, trailing, previous=previous) == pytest.approx(trailing + 0.02)


def test_stopping_from_exactly_one_periods_braking_snaps_to_zero() -> None:
    """At exactly a period's braking from rest (either way), a stop within snap of the goal is
    the exact zero, not a speed a root search lands near it."""
    for v0 in (0.125, -0.125):
        stop = EXACT.stop_position(v0, 0.0)
        assert EXACT.target_speed(stop + 1e-4 * np.sign(v0), v0, snap=2e-4) == 0.0


@pytest.mark.parametrize("v", [0.3, 1.0, 1.7])
def test_the_braking_displacement_is_the_distance_the_loop_brakes_in(v: float) -> None:
    """A first-order loop braked `down` a period (its command leading), the last period the
    remainder: the distance it covers is what the plan says, remainder included."""
    plan = StepPlan.build(MotionLimits(2.0, 4.0, 4.0), FirstOrder(0.12, 0.08, 12.0), 0.05)
    speed, covered = v, 0.0
    while speed > 0.0:
        target = max(speed - plan.down, 0.0)
        u = plan.loop.command_for(speed, target, plan.period)
        speed, ds = plan.loop.propagate(speed, u, plan.period)
        covered += ds
        speed = 0.0 if abs(speed) < 1e-12 else speed
    assert v % plan.down > 1e-3  # a remainder, braked in the last period
    assert plan.braking_displacement(v) == pytest.approx(covered, abs=1e-12)


def test_a_lowered_limit_keeps_the_hold_the_previous_target_and_the_snap() -> None:
    """Ramping down to a lowered limit is still the law: over a 50 ms hold it may brake two
    periods' worth near the goal; a prediction a little under the previous target moves from
    that target; a car the prediction finds slow stops exactly within snap."""
    assert EXACT.target_speed(0.1, 2.125, hold=0.05, previous=2.125) == 1.875
    assert EXACT.target_speed(0.1, 2.9375, previous=3.0) == 2.875
    slow = 0.1
    stop = EXACT.stop_position(slow, 0.0)
    assert EXACT.target_speed(stop + 1e-4, slow, snap=2e-4, previous=3.0) == 0.0


@pytest.mark.parametrize("loop", LOOPS, ids=lambda loop: type(loop).__name__)
def test_a_goal_exactly_at_the_reach_of_a_short_hold_is_that_reach(loop: SpeedLoop) -> None:
    """A 30 ms hold under a 50 ms period, the goal exactly where speeding up all that hold
    (then braking) stops: the target is the top of that hold's reach, to the bit — judged by
    the hold's stop, not the period's (which lies beyond the goal)."""
    plan = StepPlan.build(MotionLimits(3.0, 4.0, 4.0), loop, 0.05)
    v0, hold = 1.0, 0.03
    hi = plan.reachable(v0, hold)[1]
    remaining = plan.stop_position(v0, hi, hold)
    assert plan.stop_position(v0, hi) > remaining + 1e-3
    assert plan.target_speed(remaining, v0, hold=hold) == hi
