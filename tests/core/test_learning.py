"""The learner's fit in slices: the same scores whatever the slicing, and at fast control rates
a slice is a bounded share of the work (a whole batch took 25-50 ms per call at 1 kHz)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import f110nav.core.learning as learning
from f110nav import MotionLimits, Navigation
from f110nav.core.speed_loop import FirstOrder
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
    assert problem.segments > 100  # 1 kHz: a horizon spans hundreds of commands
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
