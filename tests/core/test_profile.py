from __future__ import annotations

import math

import numpy as np
import pytest

from f110nav.core.limits import MotionLimits
from f110nav.core.profile import optimal_profile, optimal_time, peak_speed


def test_trapezoid_time() -> None:
    # 2 m at 1 m/s, 4 m/s^2 both ways: 0.25 s up, 0.25 s down, 1.75 m cruise.
    assert optimal_time(2.0, MotionLimits(1.0, 4.0, 4.0)) == pytest.approx(2.25)


def test_triangle_time() -> None:
    limits = MotionLimits(10.0, 2.0, 6.0)
    v = math.sqrt(2 * 1.0 * 2.0 * 6.0 / 8.0)
    assert peak_speed(1.0, limits) == pytest.approx(v)
    assert optimal_time(-1.0, limits) == pytest.approx(v / 2.0 + v / 6.0)


def test_profile_ends_at_rest_on_the_goal() -> None:
    limits = MotionLimits(3.0, 3.0, 6.0)
    t_star = optimal_time(5.0, limits)
    times = np.linspace(0.0, t_star + 1.0, 2001)
    pos, speed = optimal_profile(times, -5.0, limits)
    assert pos[-1] == pytest.approx(-5.0)
    assert speed[-1] == pytest.approx(0.0)
    assert np.max(np.abs(speed)) == pytest.approx(3.0)
    assert np.all(np.diff(pos) <= 1e-12)
