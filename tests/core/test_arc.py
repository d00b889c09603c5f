from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from f110nav.core.arc import ArcTracker


def pose_on_arc(x0: float, y0: float, th0: float, k: float, s: float) -> tuple[float, float]:
    if k == 0.0:
        return x0 + s * math.cos(th0), y0 + s * math.sin(th0)
    th = th0 + k * s
    return x0 + (math.sin(th) - math.sin(th0)) / k, y0 - (math.cos(th) - math.cos(th0)) / k


@settings(max_examples=100, deadline=None)
@given(
    x0=st.floats(-50, 50),
    y0=st.floats(-50, 50),
    th0=st.floats(-math.pi, math.pi),
    k=st.sampled_from([0.0, 0.5, -1.0, 1.02, 1e-4]),
    total=st.floats(-25.0, 25.0),
)
def test_progress_follows_the_arc_through_many_turns(x0: float, y0: float, th0: float, k: float, total: float) -> None:
    tracker = ArcTracker(x0, y0, th0, k)
    steps = 400
    for i in range(1, steps + 1):
        s = total * i / steps
        x, y = pose_on_arc(x0, y0, th0, k, s)
        assert tracker.progress(x, y) == pytest.approx(s, abs=1e-6)


def test_straight_line_distance_is_not_arc_progress() -> None:
    # Half a circle of radius 1: the chord is 2 m, the arc pi m.
    tracker = ArcTracker(0.0, 0.0, 0.0, 1.0)
    for i in range(1, 101):
        x, y = pose_on_arc(0.0, 0.0, 0.0, 1.0, math.pi * i / 100)
        progress = tracker.progress(x, y)
    assert progress == pytest.approx(math.pi)
    assert math.hypot(x, y) == pytest.approx(2.0)
