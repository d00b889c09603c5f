"""Settings changed mid-drive (a ROS parameter set while the car moves) keep the goal and the
progress along it: the stop lands where the unchanged drive's does, within the limits in force."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
import pytest

from f110nav import ConfigError, DriveCommand, Latency, MotionLimits, Navigation, RateLimited
from f110nav.sim import run_drive
from tests.helpers import HeldLearner, exact_ut

LIMITS = MotionLimits(max_speed=2.0, max_accel=4.0, max_decel=4.0)
RATE = 40.0


class _ChangedAt:
    """Navigation, reconfigured with `changes` at time `at` [s] of the drive."""

    def __init__(self, nav: Navigation, at: float, changes: dict[str, Any]) -> None:
        self.nav, self.at, self.changes = nav, at, changes
        self.changed = False

    def run(self, now: float) -> DriveCommand:
        if not self.changed and now >= self.at:
            self.nav.reconfigure(**self.changes)
            self.changed = True
        return self.nav.run(now)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.nav, name)


def _drive(changes: dict[str, Any] | None, at: float = 0.8, *, learned: bool | None = None) -> Any:
    """`learned`: None, the told model; else a learned one (the car's own), confirmed or not."""
    car = exact_ut()
    told = learned is None
    nav = Navigation(LIMITS, Latency(), RATE, speed_loop=car.controller_speed_loop(), model_known=told, adapt=not told)
    if learned is not None:
        nav._learner = HeldLearner(car.controller_speed_loop(), confirmed=learned)  # type: ignore[assignment]
    controller: Any = nav if changes is None else _ChangedAt(nav, at, changes)
    return run_drive(controller, car, distance=3.0, limits=LIMITS, control_rate=RATE)


def _steps(result: Any) -> np.ndarray:
    return np.diff(np.asarray(result.control.velocity))


@pytest.mark.parametrize(
    "changes",
    [
        {"limits": LIMITS},  # the values in force
        {"latency": Latency(), "speed_loop": RateLimited(9.0), "tolerance": 0.001, "odom_timeout": 0.25},
        {"limits": replace(LIMITS, max_accel=3.0)},
        {"limits": replace(LIMITS, max_decel=3.0)},
        {"limits": replace(LIMITS, max_speed=2.5)},
        {"limits": replace(LIMITS, max_curvature=0.5)},
        {"control_rate": 50.0},
        {"tolerance": 0.0005},
        {"odom_timeout": 0.5},
        {"latency": Latency(0.0, 0.0)},
        {"speed_loop": RateLimited(12.0)},
    ],
    ids=lambda c: ",".join(c),
)
def test_a_change_mid_drive_stops_where_the_unchanged_drive_does(changes: dict[str, Any]) -> None:
    base = _drive(None)
    changed = _drive(changes)
    assert base.completed and changed.completed
    assert abs(changed.final_error_m - base.final_error_m) <= 1e-3
    limits = changes.get("limits", LIMITS)
    assert max(abs(v) for v in changed.control.velocity) <= max(limits.max_speed, LIMITS.max_speed) + 1e-9
    worst = max(LIMITS.max_decel, limits.max_decel, LIMITS.max_accel, limits.max_accel)
    assert np.max(np.abs(_steps(changed))) <= worst / RATE * 1.0001


def test_the_values_in_force_change_nothing() -> None:
    base, same = _drive(None), _drive({"limits": LIMITS, "tolerance": 0.001})
    assert same.control.velocity == base.control.velocity


@pytest.mark.parametrize("learned", [None, False, True], ids=["told", "learned", "learned-confirmed"])
def test_a_lowered_speed_limit_is_reached_at_the_deceleration_limit(learned: bool | None) -> None:
    """Also with a learned model not yet confirmed, whose commands are held to the speed limit:
    held to the new one at once, the car braked from 2 m/s to 0.5 m/s in one step."""
    slow = replace(LIMITS, max_speed=0.5)
    result = _drive({"limits": slow}, at=0.8, learned=learned)  # at 2 m/s by then
    steps = _steps(result)
    assert result.completed and abs(result.final_error_m) <= 1e-3
    assert np.min(steps) >= -LIMITS.max_decel / RATE * 1.0001  # never a step down
    t = np.asarray(result.control.t)
    v = np.asarray(result.control.velocity)
    assert v[np.searchsorted(t, 0.8)] > 1.5  # it was fast when the limit came
    assert np.all(v[t >= 0.8 + (2.0 - 0.5) / LIMITS.max_decel + 2.0 / RATE] <= 0.5 + 1e-9)


def test_a_bad_value_mid_drive_is_refused_and_changes_nothing() -> None:
    car = exact_ut()
    nav = Navigation(LIMITS, Latency(), RATE, speed_loop=car.controller_speed_loop())
    nav.set_goal(1.0, 0.8)
    with pytest.raises(ConfigError, match="max_curvature"):
        nav.reconfigure(limits=replace(LIMITS, max_curvature=0.5))  # the goal turns at 0.8 1/m
    with pytest.raises(ConfigError, match="tolerance"):
        nav.reconfigure(tolerance=-1.0)
    with pytest.raises(ConfigError, match="control_rate"):
        nav.reconfigure(control_rate=0.0)
    assert nav.limits == LIMITS and nav.tolerance == 0.001 and nav.control_rate == RATE
