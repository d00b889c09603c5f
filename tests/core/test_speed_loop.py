"""The closed-form speed loops against brute-force integration of their differential equations."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from f110nav.core.speed_loop import FirstOrder, Ideal, RateLimited, Scaled, SpeedLoop, speed_loop_from_dict
from f110nav.errors import ConfigError

speeds = st.floats(-6.0, 6.0)
durations = st.floats(0.001, 0.3)


def euler(loop: SpeedLoop, v: float, u: float, dt: float, n: int = 20000) -> tuple[float, float]:
    """Integrate dv/dt of the model with tiny steps (independent of the closed forms)."""
    h = dt / n
    dist = 0.0
    u = max(-loop.max_command, min(loop.max_command, u))
    for _ in range(n):
        if isinstance(loop, RateLimited):
            dv = max(-loop.accel * h, min(loop.accel * h, u - v))
        else:
            assert isinstance(loop, FirstOrder)
            up = v == 0.0 or (u - v > 0) == (v > 0)
            tau = loop.tau_up if up else loop.tau_down
            if abs(v) < loop.rest_speed or u * v < 0.0:  # standing, or moving against the command
                tau /= loop.rest_gain
            dv = max(-loop.saturation, min(loop.saturation, (u - v) / tau)) * h
        dist += (v + 0.5 * dv) * h
        v += dv
    return v, dist


@settings(max_examples=60, deadline=None)
@given(v=speeds, u=speeds, dt=durations, accel=st.floats(1.0, 12.0))
def test_rate_limited_matches_integration(v: float, u: float, dt: float, accel: float) -> None:
    loop = RateLimited(accel)
    v_end, dist = loop.propagate(v, u, dt)
    v_ref, d_ref = euler(loop, v, u, dt)
    assert v_end == pytest.approx(v_ref, abs=1e-3 * accel * dt + 1e-9)
    assert dist == pytest.approx(d_ref, abs=1e-4 * max(1.0, abs(v) + abs(u)) * dt + 1e-9)


@settings(max_examples=60, deadline=None)
@given(
    v=speeds,
    u=speeds,
    dt=durations,
    tau_up=st.floats(0.03, 0.3),
    tau_down=st.floats(0.03, 0.3),
    sat=st.floats(3.0, 10.0),
)
def test_first_order_matches_integration(
    v: float, u: float, dt: float, tau_up: float, tau_down: float, sat: float
) -> None:
    loop = FirstOrder(tau_up, tau_down, sat)
    v_end, dist = loop.propagate(v, u, dt)
    v_ref, d_ref = euler(loop, v, u, dt)
    assert v_end == pytest.approx(v_ref, abs=2e-3 * max(1.0, abs(u - v)))
    assert dist == pytest.approx(d_ref, abs=2e-4 * max(1.0, abs(v) + abs(u)) * dt + 1e-7)


@settings(max_examples=60, deadline=None)
@given(
    v=st.floats(-1.0, 1.0),
    u=speeds,
    dt=durations,
    tau_up=st.floats(0.03, 0.3),
    tau_down=st.floats(0.03, 0.3),
    sat=st.floats(3.0, 10.0),
    rest_gain=st.floats(0.1, 0.9),
    rest_speed=st.floats(0.02, 0.3),
    max_command=st.floats(0.5, 8.0),
)
def test_first_order_with_a_slow_start_and_a_clamp_matches_integration(
    v: float,
    u: float,
    dt: float,
    tau_up: float,
    tau_down: float,
    sat: float,
    rest_gain: float,
    rest_speed: float,
    max_command: float,
) -> None:
    """The slow regime near rest (and against the command) and the command clamp: speeds that
    start near rest, so the segments that end at +-rest_speed and at zero are all crossed."""
    loop = FirstOrder(tau_up, tau_down, sat, max_command=max_command, rest_gain=rest_gain, rest_speed=rest_speed)
    v_end, dist = loop.propagate(v, u, dt)
    v_ref, d_ref = euler(loop, v, u, dt)
    assert v_end == pytest.approx(v_ref, abs=2e-3 * max(1.0, abs(u - v)))
    assert dist == pytest.approx(d_ref, abs=2e-4 * max(1.0, abs(v) + abs(u)) * dt + 1e-7)


@settings(max_examples=200, deadline=None)
@given(
    v0=st.floats(-4.0, 4.0),
    fraction=st.floats(-1.0, 1.0),
    dt=st.sampled_from([0.025, 0.05]),
    model=st.sampled_from(["ideal", "rate", "first", "first_sat", "first_rest", "scaled"]),
)
def test_command_for_reaches_the_target(v0: float, fraction: float, dt: float, model: str) -> None:
    loops: dict[str, SpeedLoop] = {
        "ideal": Ideal(),
        "rate": RateLimited(9.0),
        "first": FirstOrder(0.15, 0.08, 20.0),
        "first_sat": FirstOrder(0.3, 0.2, 7.0),
        "first_rest": FirstOrder(0.15, 0.1, 9.0, rest_gain=0.2, rest_speed=0.3),
        "scaled": Scaled(FirstOrder(0.2, 0.1, 9.0), 1.1),
    }
    loop = loops[model]
    v1 = v0 + fraction * min(0.3, loop.max_change(dt))  # any reachable end speed
    u = loop.command_for(v0, v1, dt)
    assert loop.propagate(v0, u, dt)[0] == pytest.approx(v1, abs=1e-9)


@settings(max_examples=100, deadline=None)
@given(
    v0=st.floats(0.3, 4.0),
    sign=st.sampled_from([1.0, -1.0]),
    up=st.booleans(),
    beyond=st.floats(1.0, 3.0),
    tau=st.floats(0.001, 0.3),
    saturation=st.floats(1.0, 12.0),
)
def test_a_target_at_or_past_saturation_gets_the_least_command_that_reaches_it(
    v0: float, sign: float, up: bool, beyond: float, tau: float, saturation: float
) -> None:
    """Every command past the knee gives the same speed: the one given is the knee itself, so a
    car quicker than its model is not sent a far one (a learned saturation below the limit
    made a root search send 0.73 m/s to a car braking at 0.45 m/s: 9 m/s^2 on the real car)."""
    loop = FirstOrder(tau, tau, saturation)
    dt = 0.025
    reach = saturation * dt
    if not up:
        v0 = max(v0, beyond * reach)  # braking to a target short of zero (crossing is not this case)
    direction = 1.0 if up else -1.0
    v0 *= sign
    v1 = v0 + sign * direction * beyond * reach
    u = loop.command_for(v0, v1, dt)
    best = loop.propagate(v0, v0 + sign * direction * 100.0, dt)[0]  # what saturation allows
    assert loop.propagate(v0, u, dt)[0] == pytest.approx(best, abs=1e-9)
    assert abs(u - v0) == pytest.approx(reach + saturation * tau, rel=1e-9)
    gentler = u - sign * direction * 1e-3
    assert abs(loop.propagate(v0, gentler, dt)[0] - v0) < abs(best - v0)  # any less falls short


@pytest.mark.parametrize(
    "loop",
    [
        Ideal(),
        RateLimited(9.0),
        FirstOrder(0.15, 0.1, 6.0),
        FirstOrder(0.3, 0.3, 3.0),
        Scaled(FirstOrder(0.15, 0.1, 6.0), 0.9),
        Scaled(RateLimited(9.0), 1.2),
    ],
    ids=repr,
)
@pytest.mark.parametrize("dv", [0.01, 0.1, 0.15])
def test_braking_excess_is_the_distance_of_a_braking_step(loop: SpeedLoop, dv: float) -> None:
    dt = 0.05
    u = loop.command_for(2.0, 2.0 - dv, dt)
    v_end, dist = loop.propagate(2.0, u, dt)
    assert v_end == pytest.approx(2.0 - dv, abs=1e-9)
    assert loop.braking_excess(dv, dt) == pytest.approx(dist - v_end * dt, abs=1e-9)


@pytest.mark.parametrize("dv", [0.01, 0.1, 0.15])
def test_braking_excess_with_a_slow_stop_is_that_of_the_last_step(dv: float) -> None:
    """Near rest the slow regime makes a braking step depend on the speed: the excess is that of
    the step that ends the stop (from dv to zero), where the slow regime is."""
    loop = FirstOrder(0.15, 0.1, 6.0, rest_gain=0.3, rest_speed=0.05)
    dt = 0.05
    u = loop.command_for(dv, 0.0, dt)
    v_end, dist = loop.propagate(dv, u, dt)
    assert v_end == pytest.approx(0.0, abs=1e-9)
    assert loop.braking_excess(dv, dt) == pytest.approx(dist, abs=1e-12)
    plain = FirstOrder(0.15, 0.1, 6.0)
    assert loop.braking_excess(dv, dt) != pytest.approx(plain.braking_excess(dv, dt), rel=1e-3)
    assert loop.braking_excess(0.0, dt) == 0.0 and loop.braking_excess(-dv, dt) == 0.0


def test_first_order_never_reaches_zero_without_a_reverse_command() -> None:
    loop = FirstOrder(0.1, 0.1, 10.0)
    v, dist = loop.propagate(1.0, 0.0, 1.0)
    assert 0.0 < v < 1e-3
    assert dist == pytest.approx(0.1 * (1.0 - math.exp(-10.0)), rel=1e-9)


def test_command_clamp_limits_what_the_car_sees() -> None:
    loop = Ideal(max_command=2.0)
    v, dist = loop.propagate(0.0, 5.0, 0.1)
    assert v == 2.0
    assert dist == pytest.approx(0.2)
    assert loop.command_for(0.0, -9.0, 0.1) == -2.0


@pytest.mark.parametrize(
    ("data", "field"),
    [
        ({"model": "warp"}, "speed_loop.model"),
        ({"model": "rate_limited", "accel": -1.0}, "speed_loop.accel"),
        ({"model": "first_order", "tau_up": 0.0}, "speed_loop.tau_up"),
        ({"model": "first_order", "saturation": float("nan")}, "speed_loop.saturation"),
        ({"model": "first_order", "tau": 0.1}, "speed_loop.tau"),
    ],
)
def test_bad_models_name_the_field(data: dict[str, object], field: str) -> None:
    with pytest.raises(ConfigError) as info:
        speed_loop_from_dict(data)
    assert info.value.field == field


def test_profile_form_round_trips() -> None:
    loop = FirstOrder(0.12, 0.08, 6.0, max_command=8.0)
    assert speed_loop_from_dict(loop.to_dict()) == loop


@settings(max_examples=60, deadline=None)
@given(v=speeds, u=speeds, dt=durations, gain=st.floats(0.5, 2.0), rate=st.booleans())
def test_scaled_is_its_inner_loop_in_the_odometry_units(v: float, u: float, dt: float, gain: float, rate: bool) -> None:
    """Odometry reading `gain` times the loop's speed: the same motion, speeds and distances
    scaled, commands not (they are the loop's)."""
    inner: SpeedLoop = RateLimited(9.0) if rate else FirstOrder(0.2, 0.1, 8.0)
    loop = Scaled(inner, gain)
    v_end, dist = loop.propagate(v * gain, u, dt)
    v_inner, d_inner = inner.propagate(v, u, dt)
    assert v_end == pytest.approx(v_inner * gain, rel=1e-12, abs=1e-12)
    assert dist == pytest.approx(d_inner * gain, rel=1e-12, abs=1e-12)
    assert loop.max_change(dt) == pytest.approx(inner.max_change(dt) * gain, rel=1e-12)
    assert loop.command_for(v * gain, v_inner * gain, dt) == pytest.approx(
        inner.command_for(v, v_inner, dt), rel=1e-9, abs=1e-9
    )


def test_planning_and_clamps_keep_the_loop_they_were_given() -> None:
    slow = FirstOrder(0.2, 0.1, 8.0, rest_gain=0.3, rest_speed=0.1)
    assert slow.for_planning() == FirstOrder(0.2, 0.1, 8.0, rest_speed=0.1)  # the plain loop: closed forms
    plain = FirstOrder(0.2, 0.1, 8.0)
    assert plain.for_planning() is plain
    scaled = Scaled(slow, 1.1)
    assert scaled.for_planning() == Scaled(slow.for_planning(), 1.1)
    unchanged = Scaled(plain, 1.1)
    assert unchanged.for_planning() is unchanged  # the same object: plans and leads are cached by identity
    assert scaled.with_max_command(3.0) == Scaled(replace(slow, max_command=3.0), 1.1)
    assert scaled.with_max_command(3.0).max_command == 3.0
    assert RateLimited(9.0).with_max_command(2.0) == RateLimited(9.0, max_command=2.0)
    assert scaled.kind == "first_order" and scaled.to_dict() == slow.to_dict()
    assert scaled != Scaled(slow, 1.2) and scaled != slow and hash(scaled) == hash(Scaled(slow, 1.1))
    assert len({Scaled(plain, g) for g in (0.9, 1.0, 1.1, 1.2)}) == 4
    assert len({hash(Scaled(plain, g)) for g in (0.9, 1.0, 1.1, 1.2)}) == 4  # a hash, not a constant


def test_profile_form_keeps_a_slow_start_and_drops_what_is_default() -> None:
    slow = FirstOrder(0.2, 0.1, 8.0, rest_gain=0.3, rest_speed=0.1)
    assert slow.to_dict() == {
        "model": "first_order", "tau_up": 0.2, "tau_down": 0.1, "saturation": 8.0, "rest_gain": 0.3, "rest_speed": 0.1,
    }  # fmt: skip
    assert speed_loop_from_dict(slow.to_dict()) == slow
    assert FirstOrder(0.2, 0.1, 8.0).to_dict() == {
        "model": "first_order",
        "tau_up": 0.2,
        "tau_down": 0.1,
        "saturation": 8.0,
    }
    assert RateLimited(9.0, max_command=4.0).to_dict() == {"model": "rate_limited", "accel": 9.0, "max_command": 4.0}
    assert Ideal().to_dict() == {"model": "ideal"}


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda: RateLimited(-1.0), "speed_loop.accel must be a finite number in (0, inf) m/s^2, got -1.0"),
        (lambda: FirstOrder(tau_up=0.0), "speed_loop.tau_up must be a finite number in (0, 10] s, got 0.0"),
        (lambda: FirstOrder(tau_down=11.0), "speed_loop.tau_down must be a finite number in (0, 10] s, got 11.0"),
        (
            lambda: FirstOrder(saturation=0.0),
            "speed_loop.saturation must be a finite number in (0, inf) m/s^2, got 0.0",
        ),
        (lambda: FirstOrder(rest_gain=0.0), "speed_loop.rest_gain must be a finite number in [0.01, 1], got 0.0"),
        (lambda: FirstOrder(rest_gain=1.5), "speed_loop.rest_gain must be a finite number in [0.01, 1], got 1.5"),
        (lambda: FirstOrder(rest_speed=0.0), "speed_loop.rest_speed must be a finite number in (0, 1] m/s, got 0.0"),
        (lambda: FirstOrder(rest_speed=2.0), "speed_loop.rest_speed must be a finite number in (0, 1] m/s, got 2.0"),
        (lambda: Ideal(max_command=0.0), "speed_loop.max_command must be a finite number in (0, inf) m/s, got 0.0"),
        (lambda: Scaled(Ideal(), 2.5), "speed_loop.gain must be a finite number in [0.5, 2], got 2.5"),
        (lambda: Scaled(Ideal(), 0.4), "speed_loop.gain must be a finite number in [0.5, 2], got 0.4"),
    ],
)
def test_bad_parameters_say_the_field_its_range_and_unit(make: object, message: str) -> None:
    with pytest.raises(ConfigError) as info:
        make()  # type: ignore[operator]
    assert str(info.value) == message
    assert info.value.field == message.split(" ", 1)[0]


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"model": "warp"}, "car.speed_loop.model must be one of ideal, rate_limited, first_order, got 'warp'"),
        (
            {"model": "ideal", "accel": 9.0},
            "car.speed_loop.accel must be one of the ideal keys: max_command, got 'accel'",
        ),
        (
            {"model": "rate_limited", "accel": 0.0},
            "car.speed_loop.accel must be a finite number in (0, inf) m/s^2, got 0.0",
        ),
    ],
)
def test_a_bad_profile_says_where_in_the_file_what_is_allowed_and_what_it_got(
    data: dict[str, object], message: str
) -> None:
    with pytest.raises(ConfigError) as info:
        speed_loop_from_dict(data, where="car.speed_loop")
    assert str(info.value) == message


def test_zero_time_changes_nothing() -> None:
    for loop in (Ideal(), RateLimited(9.0), FirstOrder(0.2, 0.1, 8.0), FirstOrder(rest_gain=0.2)):
        assert loop.propagate(1.5, 3.0, 0.0) == (1.5, 0.0)


def _root_search_cases(seed: int, slow: bool) -> list[tuple[FirstOrder, float, float, float]]:
    """Loops whose command has no closed form (a slow start from rest): (loop, v0, v1, dt),
    `slow` ones so sluggish that the command lies far outside the first bracket."""
    import random

    rng = random.Random(seed)
    cases = []
    for _ in range(600):
        if slow:
            loop = FirstOrder(rng.uniform(0.5, 3.0), rng.uniform(0.5, 3.0), 50.0, rest_gain=rng.uniform(0.1, 0.9))
        else:
            loop = FirstOrder(
                rng.uniform(0.05, 0.4), rng.uniform(0.05, 0.4), rng.uniform(3.0, 12.0),
                rest_gain=rng.uniform(0.1, 0.9), rest_speed=rng.uniform(0.02, 0.3),
            )  # fmt: skip
        v0, dt = rng.uniform(-2.0, 2.0), rng.choice([0.01, 0.025, 0.05])
        cases.append((loop, v0, v0 + rng.uniform(-1.0, 1.0) * min(0.5, loop.max_change(dt)), dt))
    return cases


@pytest.mark.parametrize("slow", [False, True])
def test_the_root_search_reaches_the_target_in_a_few_propagations(slow: bool) -> None:
    """Where a command has no closed form it is found by a bracketed Illinois search: to 1e-9
    m/s of the target, in a handful of propagations (10-11 median; bisection takes ~50), also
    when the command lies far outside the first bracket (a loop of seconds: u ~ 10x the target)."""
    calls = 0
    original = FirstOrder.propagate

    def counting(self: FirstOrder, v: float, u: float, dt: float) -> tuple[float, float]:
        nonlocal calls
        calls += 1
        return original(self, v, u, dt)

    counts = []
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(FirstOrder, "propagate", counting)
        for loop, v0, v1, dt in _root_search_cases(7, slow):
            calls = 0
            u = loop.command_for(v0, v1, dt)
            searched = calls
            assert original(loop, v0, u, dt)[0] == pytest.approx(v1, abs=1e-9), (loop, v0, v1, dt)
            if searched:
                counts.append(searched)
    assert len(counts) >= 100  # the search itself was exercised, not only the closed forms
    assert sum(counts) / len(counts) <= 16.0
    assert max(counts) <= 70


SLOW_START = FirstOrder(0.1, 0.05, 10.0, rest_gain=0.5, rest_speed=0.05)


@pytest.mark.parametrize(
    ("loop", "v", "u", "dt"),
    [
        (FirstOrder(0.2, 0.05, 20.0), 0.0, 1.0, 0.05),  # from rest forwards: the speeding-up constant
        (FirstOrder(0.2, 0.05, 20.0), 0.0, -1.0, 0.05),  # and backwards
        (FirstOrder(0.2, 0.05, 20.0), 1.0, 0.5, 0.05),  # braking from exactly 1 m/s: the braking one
        (SLOW_START, 1.0, 0.0, 0.05),  # braking to a stop, above the rest speed: the usual gain
        (SLOW_START, 0.0, 0.05, 0.05),  # a command exactly at the rest speed, from below
        (SLOW_START, 1.0, 0.05, 0.05),  # and from above
        # Slewing down past the rest speed, where the slower gain ends the slew (its knee, 0.025
        # m/s, lies beyond): from 0.05 m/s on, the lag.
        (FirstOrder(0.1, 0.05, 0.5, rest_gain=0.5, rest_speed=0.05), 0.6, 0.0, 1.5),
    ],
)
def test_the_loop_at_its_edges_matches_integration(loop: FirstOrder, v: float, u: float, dt: float) -> None:
    """Exact speeds where the loop's law changes (rest, the rest speed, a command at it, a slew
    across it), which random floats almost never hit."""
    v_end, dist = loop.propagate(v, u, dt)
    v_ref, d_ref = euler(loop, v, u, dt)
    assert v_end == pytest.approx(v_ref, abs=1e-4 * max(1.0, abs(u - v)))
    assert dist == pytest.approx(d_ref, abs=1e-5 * max(1.0, dt / 0.05))


@pytest.mark.parametrize(
    ("loop", "v0", "v1"),
    [
        (FirstOrder(0.2, 0.05, 100.0), -0.5, 1.0),  # across zero, to exactly 1 m/s
        (FirstOrder(0.2, 0.05, 100.0), 1.0, -0.5),  # across zero, from exactly 1 m/s
        (FirstOrder(1.0, 0.8, 50.0), -0.5, 0.5),  # a slow loop across zero: a far command
        (FirstOrder(1.0, 0.8, 50.0), 0.5, -0.5),
        # A saturated start with the end within a period's slew (0.35 m/s): the lag's command
        # would pass the saturation, so it slews first.
        (FirstOrder(0.3, 0.2, 7.0), 1.0, 1.335),
        (FirstOrder(0.3, 0.2, 7.0), 1.335, 1.0),
    ],
)
def test_command_for_reaches_targets_at_the_edges(loop: FirstOrder, v0: float, v1: float) -> None:
    dt = 0.05
    assert abs(v1 - v0) < loop.max_change(dt)
    u = loop.command_for(v0, v1, dt)
    assert loop.propagate(v0, u, dt)[0] == pytest.approx(v1, abs=1e-9)


def test_a_zero_hold_gets_a_finite_command() -> None:
    """Two calls at one instant: nothing can change in no time, and the command is still a
    number (the closed form would divide by zero)."""
    for loop in (FirstOrder(0.2, 0.05, 20.0), RateLimited(9.0)):
        assert math.isfinite(loop.command_for(1.0, 1.2, 0.0))


def test_a_braking_step_beyond_the_loops_reach_is_what_it_can_do() -> None:
    loop = RateLimited(8.0)
    assert loop.braking_excess(5.0, 0.05) == loop.braking_excess(0.4, 0.05)


def test_an_unknown_key_lists_the_keys_allowed() -> None:
    with pytest.raises(ConfigError) as error:
        speed_loop_from_dict({"model": "rate_limited", "accel": 9.0, "tau": 0.1})
    assert str(error.value) == "speed_loop.tau must be one of the rate_limited keys: accel, max_command, got 'tau'"
