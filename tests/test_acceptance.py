"""The core promise, checked like Ruckig's randomized tests: random limits, distances, latencies,
curvatures and speed loops; the controller knows the true car; every drive must stop within 1 mm,
respect every limit, and finish within 3 control periods (plus dead time) of T*."""

from __future__ import annotations

import os

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from f110nav import FirstOrder, Ideal, Latency, MotionLimits, Navigation, RateLimited, SpeedLoop
from f110nav.baselines import SeedCheckpoint11
from f110nav.sim import CarModel, OdometryFaults, acceptance_failures, load_car, run_drive
from f110nav.sim.closed_loop import run_goals
from tests.helpers import exact_ut


@st.composite
def speed_loops(draw: st.DrawFn, max_accel: float) -> SpeedLoop:
    kind = draw(st.sampled_from(["ideal", "rate_limited", "first_order"]))
    if kind == "ideal":
        return Ideal()
    if kind == "rate_limited":
        return RateLimited(9.0)  # the UT AUTOmata plant
    return FirstOrder(
        tau_up=draw(st.floats(0.03, 0.3)),
        tau_down=draw(st.floats(0.03, 0.3)),
        saturation=draw(st.floats(1.5 * max_accel, 12.0)),
    )


@st.composite
def scenarios(draw: st.DrawFn) -> tuple[MotionLimits, Latency, float, float, float, SpeedLoop, int]:
    limits = MotionLimits(
        max_speed=draw(st.floats(1.0, 6.0)), max_accel=draw(st.floats(2.0, 6.0)), max_decel=draw(st.floats(2.0, 6.0))
    )
    latency = Latency(sensor=draw(st.floats(0.0, 0.1)), actuation=draw(st.floats(0.0, 0.2)))
    sign = draw(st.sampled_from([1.0, -1.0]))
    distance = sign * draw(st.floats(0.05, 20.0))
    curvature = draw(st.floats(-1.0, 1.0))
    rate = draw(st.floats(20.0, 40.0))
    loop = draw(speed_loops(max(limits.max_accel, limits.max_decel)))
    return limits, latency, distance, curvature, rate, loop, draw(st.integers(0, 2**16))


@settings(max_examples=250, deadline=None)
@given(scenarios())
def test_random_drives_stop_within_a_millimetre_in_near_minimum_time(
    scenario: tuple[MotionLimits, Latency, float, float, float, SpeedLoop, int],
) -> None:
    limits, latency, distance, curvature, rate, loop, seed = scenario
    car = exact_ut().with_changes(speed_loop=loop, latency=latency)
    nav = Navigation(
        limits=limits, latency=latency, control_rate=rate, speed_loop=car.controller_speed_loop(), model_known=True
    )
    result = run_drive(nav, car, distance=distance, curvature=curvature, limits=limits, control_rate=rate, seed=seed)
    assert acceptance_failures(result) == []
    assert "correct" not in result.control.phase  # the limit-cycle guard stays out of a known car's way


def untold_response_s(car: CarModel, told_latency: Latency, rate: float) -> float:
    """How late [s] a car may answer a brake it was not told about: its own braking lag (a
    first-order loop's tau_down; a controller told a rate limit plans none), the dead time it
    was told wrong, and two control periods and an odometry interval to notice. Past the goal
    by more than max speed times this, plus 5 cm, is a runaway."""
    lag = car.speed_loop.tau_down if isinstance(car.speed_loop, FirstOrder) else 0.0
    return lag + abs(car.latency.total - told_latency.total) + 2.0 / rate + 1.0 / car.odom_rate


@st.composite
def mismatched_cars(draw: st.DrawFn) -> tuple[CarModel, SpeedLoop, Latency, float, float, float, int]:
    """A car and what the controller is told about it, off in kind, constants and dead time;
    control calls maybe jittered, one odometry stamp maybe corrupt, either integration."""
    kind = draw(st.sampled_from(["rate_limited", "first_order", "ideal"]))
    if kind == "rate_limited":
        truth: SpeedLoop = RateLimited(draw(st.floats(5.0, 12.0)))
    elif kind == "first_order":
        # a loop that can outpace the limits it is driven at (1.5 x 4 m/s^2), as any car must
        truth = FirstOrder(draw(st.floats(0.05, 0.3)), draw(st.floats(0.05, 0.3)), draw(st.floats(6.0, 12.0)))
    else:
        truth = Ideal()
    factor = draw(st.floats(0.7, 1.3))
    if draw(st.booleans()):  # told another kind of loop
        told: SpeedLoop = RateLimited(9.0) if kind != "rate_limited" else FirstOrder(0.15, 0.1, 6.0)
    elif isinstance(truth, FirstOrder):
        told = FirstOrder(truth.tau_up * factor, truth.tau_down * factor, truth.saturation / factor)
    elif isinstance(truth, RateLimited):
        told = RateLimited(truth.accel / factor)
    else:
        told = Ideal()
    true_latency = Latency(draw(st.floats(0.0, 0.1)), draw(st.floats(0.0, 0.15)))
    rate = draw(st.sampled_from([20.0, 40.0]))
    off = draw(st.floats(0.7, 1.3))
    told_latency = Latency(
        true_latency.sensor * off, min(true_latency.actuation * off + draw(st.floats(0, 1)) / rate, 2)
    )
    faults = OdometryFaults()
    if draw(st.booleans()):
        faults = OdometryFaults(
            bad_stamp_time=draw(st.floats(0.1, 2.0)), bad_stamp_offset=draw(st.sampled_from([2.0, 1e6, -1.0]))
        )
    base = load_car(draw(st.sampled_from(["ut-automata", "ut-automata-exact"])))
    car = base.with_changes(speed_loop=truth, latency=true_latency, faults=faults)
    distance = draw(st.sampled_from([1.0, -1.0])) * draw(st.floats(0.3, 5.0))
    quantum = draw(st.sampled_from([0.0, 0.01])) if rate == 40.0 else 0.0  # a gym's 10 ms steps: 30 / 20 ms
    return car, told, told_latency, rate, distance, quantum, draw(st.integers(0, 2**16))


@settings(max_examples=int(os.environ.get("F110NAV_EXAMPLES", "100")), deadline=None)
@given(mismatched_cars())
def test_a_car_the_controller_was_not_told_about_is_never_run_away_nor_falsely_done(
    case: tuple[CarModel, SpeedLoop, Latency, float, float, float, int],
) -> None:
    _never_run_away_nor_falsely_done(case)


def test_a_loop_braking_five_times_slower_than_it_speeds_up_settles_in_time() -> None:
    """Found by a random draw of the test above: limit-cycle corrections until the time limit,
    2.6 mm off at 0.12 m/s, while the 30 ms holds of alternating calls could only brake as much
    as the 20 ms ones (the change from the previous target was limited by the gap before the
    call, not the time between the two targets)."""
    truth = FirstOrder(tau_up=0.058760877513776524, tau_down=0.2942157885038661, saturation=7.25)
    car = load_car("ut-automata-exact").with_changes(
        speed_loop=truth, latency=Latency(0.04395516771094751, 0.04513280027623912)
    )
    told_latency = Latency(0.05484703029434811, 0.05779992590651474)
    _never_run_away_nor_falsely_done((car, RateLimited(9.0), told_latency, 40.0, 0.5818776811113434, 0.01, 0))


def test_a_loop_braking_three_times_slower_than_told_is_adopted_early_in_the_braking() -> None:
    """Found by the test above on a newer Hypothesis: told rate-limited, a first-order loop that
    brakes 3.4x slower than it speeds up went 0.63 m past the goal (0.54 m allowed): with the
    configured 2 % speed noise on exact odometry, the learner's braking misses were 'only' 6
    noise units, and the slow braking was adopted 25 periods into it."""
    car = load_car("ut-automata-exact").with_changes(
        speed_loop=FirstOrder(0.05, 0.16899692123956578, 6.0), latency=Latency(0.0, 0.0)
    )
    _never_run_away_nor_falsely_done((car, RateLimited(9.0), Latency(0.0, 0.0), 40.0, 1.1793844300961671, 0.0, 0))


def _never_run_away_nor_falsely_done(case: tuple[CarModel, SpeedLoop, Latency, float, float, float, int]) -> None:
    car, told, told_latency, rate, distance, quantum, seed = case
    limits = MotionLimits(max_speed=2.0, max_accel=4.0, max_decel=4.0)
    nav = Navigation(limits, told_latency, rate, speed_loop=told.with_max_command(car.max_speed))
    results = run_goals(
        nav, car, goals=[(distance, 0.0), (-distance, 0.0)], limits=limits, control_rate=rate, seed=seed,
        call_quantum=quantum,
    )  # fmt: skip
    for index, result in enumerate(results):
        commands = np.asarray(result.control.velocity)
        if index and not results[index - 1].completed:
            break  # a goal set while the car still moves is measured from where odometry last saw it
        assert np.all(np.isfinite(commands)) and np.max(np.abs(commands)) <= car.max_speed
        # No runaway: the overshoot stays bounded (a loop far slower than told brakes late, once)
        # and at the end of the drive's time the car is near the goal, at rest or slow: a loop far
        # slower than told may still be creeping through a millimetre correction then.
        sign = 1.0 if result.distance > 0 else -1.0
        overshoot = float(np.max(sign * (result.travel - result.distance)))
        assert overshoot <= limits.max_speed * untold_response_s(car, told_latency, rate) + 0.05
        assert abs(float(result.speed[-1])) <= 0.1 and abs(result.final_error_m) <= 0.05
        if result.completed:  # done means at rest on the goal, as odometry (here: the truth) shows it
            assert abs(result.final_error_m) <= 3e-3 and abs(float(result.speed[-1])) <= 1e-3


def test_the_seed_baseline_misses_the_same_targets() -> None:
    # The checks can fail: the course's algorithm brakes early and overshoots by centimetres.
    limits = MotionLimits(1.0, 4.0, 4.0)
    result = run_drive(SeedCheckpoint11(limits), exact_ut(), distance=2.0, limits=limits, control_rate=20.0)
    failures = acceptance_failures(result)
    assert any("stop error" in f for f in failures)
    assert any("T - T*" in f for f in failures)
