"""The closed-form speed loops against brute-force integration of their differential equations."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from f110nav.core.speed_loop import FirstOrder, Ideal, RateLimited, SpeedLoop, speed_loop_from_dict
from f110nav.errors import ConfigError

speeds = st.floats(-6.0, 6.0)
durations = st.floats(0.001, 0.3)


def euler(loop: SpeedLoop, v: float, u: float, dt: float, n: int = 20000) -> tuple[float, float]:
    """Integrate dv/dt of the model with tiny steps (independent of the closed forms)."""
    h = dt / n
    dist = 0.0
    for _ in range(n):
        if isinstance(loop, RateLimited):
            dv = max(-loop.accel * h, min(loop.accel * h, u - v))
        else:
            assert isinstance(loop, FirstOrder)
            up = v == 0.0 or (u - v > 0) == (v > 0)
            tau = loop.tau_up if up else loop.tau_down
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


@settings(max_examples=200, deadline=None)
@given(
    v0=st.floats(-4.0, 4.0),
    fraction=st.floats(-1.0, 1.0),
    dt=st.sampled_from([0.025, 0.05]),
    model=st.sampled_from(["ideal", "rate", "first", "first_sat"]),
)
def test_command_for_reaches_the_target(v0: float, fraction: float, dt: float, model: str) -> None:
    loops: dict[str, SpeedLoop] = {
        "ideal": Ideal(),
        "rate": RateLimited(9.0),
        "first": FirstOrder(0.15, 0.08, 20.0),
        "first_sat": FirstOrder(0.3, 0.2, 7.0),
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


@pytest.mark.parametrize("loop", [Ideal(), RateLimited(9.0), FirstOrder(0.15, 0.1, 6.0), FirstOrder(0.3, 0.3, 3.0)])
@pytest.mark.parametrize("dv", [0.01, 0.1, 0.15])
def test_braking_excess_is_the_distance_of_a_braking_step(loop: SpeedLoop, dv: float) -> None:
    dt = 0.05
    u = loop.command_for(2.0, 2.0 - dv, dt)
    v_end, dist = loop.propagate(2.0, u, dt)
    assert v_end == pytest.approx(2.0 - dv, abs=1e-9)
    assert loop.braking_excess(dv, dt) == pytest.approx(dist - v_end * dt, abs=1e-9)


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
