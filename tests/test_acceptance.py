"""The core promise, checked like Ruckig's randomized tests: random limits, distances, latencies,
curvatures and speed loops; the controller knows the true car; every drive must stop within 1 mm,
respect every limit, and finish within 3 control periods (plus dead time) of T*."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st

from f110nav import FirstOrder, Ideal, Latency, MotionLimits, Navigation, RateLimited, SpeedLoop
from f110nav.baselines import SeedCheckpoint11
from f110nav.sim import acceptance_failures, run_drive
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


@settings(max_examples=120, deadline=None)
@given(scenarios(), st.floats(0.7, 1.3))
def test_a_wrong_latency_estimate_still_ends_at_rest_on_the_goal(
    scenario: tuple[MotionLimits, Latency, float, float, float, SpeedLoop, int], factor: float
) -> None:
    """Told sensor and actuation latency off by up to 30 %, the deadbeat law can limit-cycle at
    the goal; the guard then stops and corrects open loop from rest, so every drive finishes.

    On raw odometry: with the estimator, a model this far off can also fool its jump detector
    (a false re-anchoring of ~2 cm; see the README roadmap)."""
    limits, latency, distance, curvature, rate, loop, seed = scenario
    car = exact_ut().with_changes(speed_loop=loop, latency=latency)
    told = Latency(sensor=latency.sensor * factor, actuation=latency.actuation * factor)
    nav = Navigation(
        limits=limits, latency=told, control_rate=rate, speed_loop=car.controller_speed_loop(), estimator=None
    )
    result = run_drive(nav, car, distance=distance, curvature=curvature, limits=limits, control_rate=rate, seed=seed)
    assert result.completed, result.summary()
    # Corrections end anywhere in the tolerance band as the (noisy) odometry sees it.
    assert abs(result.final_error_m) <= 2 * nav.tolerance
    assert result.excess_time_s <= result.dead_time_s + 8.0  # slow loops come to rest slowly, once per correction


def test_the_seed_baseline_misses_the_same_targets() -> None:
    # The checks can fail: the course's algorithm brakes early and overshoots by centimetres.
    limits = MotionLimits(1.0, 4.0, 4.0)
    result = run_drive(SeedCheckpoint11(limits), exact_ut(), distance=2.0, limits=limits, control_rate=20.0)
    failures = acceptance_failures(result)
    assert any("stop error" in f for f in failures)
    assert any("T - T*" in f for f in failures)
