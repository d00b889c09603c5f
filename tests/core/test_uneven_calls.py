"""Calls that alternate (30 / 20 ms): no interval between calls sees the speed change faster
than the limits, on a lagging loop whose holds the dead time shifts against the calls."""

from __future__ import annotations

import itertools
import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

import f110nav.core.navigation as navigation
from f110nav import Latency, MotionLimits, Navigation
from f110nav.core.speed_loop import FirstOrder, RateLimited, SpeedLoop
from f110nav.core.uneven_calls import window_factor
from f110nav.sim import run_drive
from tests.helpers import exact_ut


def _brute_force(loop: SpeedLoop, rate: float, holds: tuple[float, float], delay: float, rising: bool) -> float:
    """The same ratio from a fine simulation of several holds (1e-4 s steps), no profile tables."""
    sign, dt = (1.0 if rising else -1.0), 1e-4
    cycles = 8
    v = 1.0 if rising else 30.0 + cycles * rate * sum(holds)  # never near rest, braking never reversing
    speeds, hold_ends, t, k = [v], [0.0], 0.0, 0
    while t < cycles * sum(holds) - 1e-9:
        hold = holds[k % 2]
        u = loop.command_for(v, v + sign * rate * hold, hold)
        for _ in range(round(hold / dt)):
            v = loop.propagate(v, u, dt)[0]
            speeds.append(v)
        t, k = t + hold, k + 1
        hold_ends.append(t)

    def speed_at(x: float) -> float:
        return speeds[round(x / dt)]

    worst = 1.0
    first = 2 + 2 * math.ceil(delay / sum(holds))  # windows whose start the simulation covers
    for start, end in itertools.pairwise(hold_ends[first:-1]):  # the calls: holds, earlier by the delay
        moved = sign * (speed_at(end - delay) - speed_at(start - delay))
        worst = max(worst, moved / (rate * (end - start)))
    return worst


@given(
    tau_up=st.floats(0.03, 0.3),
    tau_down=st.floats(0.03, 0.3),
    rest_gain=st.sampled_from([1.0, 0.2]),
    period=st.sampled_from([0.025, 0.05, 0.2]),
    delay_periods=st.integers(0, 12),
    rising=st.booleans(),
)
def test_the_factor_is_what_a_fine_simulation_of_the_calls_sees(
    tau_up: float, tau_down: float, rest_gain: float, period: float, delay_periods: int, rising: bool
) -> None:
    """Any first-order loop, a slow start from rest included (the ramp runs clear of rest), at
    40, 20 and 5 Hz, with any delay."""
    loop = FirstOrder(tau_up=tau_up, tau_down=tau_down, saturation=50.0, rest_gain=rest_gain, rest_speed=0.1)
    holds = (round(1.2 * period, 4), round(0.8 * period, 4))
    delay = delay_periods * period / 5  # whole steps of the simulation (1e-4 s)
    factor = window_factor(loop, 4.0, holds, rising=rising, delay=delay)
    assert factor == pytest.approx(_brute_force(loop, 4.0, holds, delay, rising), abs=2e-3)


def test_even_calls_or_an_even_loop_see_no_excess() -> None:
    esc = FirstOrder(tau_up=0.15, tau_down=0.10, saturation=6.0)
    assert window_factor(esc, 4.0, (0.05, 0.05), rising=False, delay=0.085) == 1.0
    assert window_factor(esc, 4.0, (0.06, 0.04), rising=False, delay=0.0) == 1.0  # holds on the calls
    assert window_factor(RateLimited(9.0), 4.0, (0.06, 0.04), rising=False, delay=0.0) == 1.0
    # All the change early in a hold: a 40 ms interval (its command 60 ms late) takes a 60 ms
    # hold's 0.24 m/s.
    assert window_factor(RateLimited(9.0), 4.0, (0.06, 0.04), rising=False, delay=0.06) == pytest.approx(1.5)
    assert 1.03 < window_factor(esc, 4.0, (0.06, 0.04), rising=False, delay=0.085) < 1.05


@pytest.mark.parametrize("rate", [20.0, 40.0])
def test_alternating_calls_keep_the_true_motion_within_the_limits(rate: float, monkeypatch: pytest.MonkeyPatch) -> None:
    """An ESC car told exactly, the calls 1.2 / 0.8 periods apart: without the derating the
    car braked 3.7-4.0 % past the limit between calls."""
    loop = FirstOrder(tau_up=0.15, tau_down=0.10, saturation=6.0)
    car = exact_ut().with_changes(speed_loop=loop, latency=Latency(0.085, 0.085))
    limits = MotionLimits(3.0, 4.0, 4.0)

    def drive() -> tuple[float, float, float]:
        nav = Navigation(limits, Latency(0.085, 0.085), rate, speed_loop=loop.with_max_command(8.0), adapt=False)
        result = run_drive(nav, car, distance=2.0, limits=limits, control_rate=rate, seed=1, call_quantum=0.4 / rate)
        assert result.completed and abs(result.final_error_m) < 1e-3
        return result.max_accel_mps2, result.max_decel_mps2, result.excess_time_s

    accel, decel, excess_time = drive()
    assert accel <= 1.01 * limits.max_accel and decel <= 1.01 * limits.max_decel
    monkeypatch.setattr(navigation, "window_factor", lambda *_args, **_kw: 1.0)
    _, undrated_decel, undrated_time = drive()
    assert undrated_decel > 1.03 * limits.max_decel  # what the test guards against
    assert excess_time - undrated_time <= 3.0 / rate  # and what it costs: a few periods at most
    assert math.isfinite(excess_time)


@pytest.mark.parametrize("tau_down", [0.6, 1.0, 2.0])
def test_a_loop_braking_slower_than_its_lead_is_judged_clear_of_rest(tau_down: float) -> None:
    """A loop that brakes with a lag far longer than a hold: its braking commands lead the
    speed by metres per second (4 m/s^2 x 1 s), so a ramp started at 1.2 m/s would command
    reversing; the ramp is moved up until its lowest command is 1 m/s, clear of rest (where
    a slow start changes the loop), and the factor is what a fine simulation far from rest
    sees."""
    loop = FirstOrder(tau_up=0.15, tau_down=tau_down, saturation=50.0, rest_gain=0.2, rest_speed=0.1)
    holds, delay = (0.06, 0.04), 0.085
    factor = window_factor(loop, 4.0, holds, rising=False, delay=delay)
    assert factor == pytest.approx(_brute_force(loop, 4.0, holds, delay, rising=False), abs=2e-3)
    assert factor > 1.0
