"""The learner's fit in slices: the same scores whatever the slicing, and at fast control rates
a slice is a bounded share of the work (a whole batch took 25-50 ms per call at 1 kHz)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

import f110nav.core.learning as learning
from f110nav import MotionLimits, Navigation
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
