"""Settings changed mid-drive (a ROS parameter set while the car moves) keep the goal and the
progress along it: the stop lands where the unchanged drive's does, within the limits in force."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np
import pytest

from f110nav import ConfigError, DriveCommand, Latency, MotionLimits, Navigation, RateLimited
from f110nav.sim import run_drive
from f110nav.sim.closed_loop import run_goals
from tests.helpers import HeldLearner, exact_ut

LIMITS = MotionLimits(max_speed=2.0, max_accel=4.0, max_decel=4.0)
RATE = 40.0


class _ChangedAt:
    """Navigation, reconfigured with `changes` at time `at` [s] of the drive; `watch(nav)` is
    called just before and just after the change (what it returns is kept in `seen`)."""

    def __init__(
        self, nav: Navigation, at: float, changes: dict[str, Any], watch: Callable[[Navigation], Any] | None = None
    ) -> None:
        self.nav, self.at, self.changes, self.watch = nav, at, changes, watch
        self.changed = False
        self.seen: list[Any] = []

    def run(self, now: float) -> DriveCommand:
        if not self.changed and now >= self.at:
            if self.watch is not None:
                self.seen.append(self.watch(self.nav))
            self.nav.reconfigure(**self.changes)
            if self.watch is not None:
                self.seen.append(self.watch(self.nav))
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
    bad: list[dict[str, Any]] = [{"speed_loop": "esc"}, {"latency": 0.1}, {"odom_timeout": 0.0}]
    for change in bad:
        with pytest.raises(ConfigError) as refused:
            nav.reconfigure(**change)
        assert refused.value.field == next(iter(change))
    assert nav.limits == LIMITS and nav.tolerance == 0.001 and nav.control_rate == RATE
    assert nav.speed_loop == car.controller_speed_loop() and nav.latency == Latency() and nav.odom_timeout == 0.25
    nav.reconfigure(tolerance=0.05)  # above the rearm distance (2 cm): that follows it
    assert (nav.tolerance, nav.rearm_distance) == (0.05, 0.05)
    timed = Navigation(LIMITS, Latency(), RATE, command_timeout=0.5)  # the car's own timeout
    with pytest.raises(ConfigError, match=r"control_rate .*outlasts the car's command timeout of 0\.5 s"):
        timed.reconfigure(control_rate=1.5)
    assert timed.control_rate == RATE


def _held(nav: Navigation) -> dict[str, Any]:
    """What a controller holds that its settings decide (the told car, the plan, the jump
    threshold, the history's horizon, the learner's and the estimator's told model)."""
    learner, estimator = nav._learner, nav._estimator
    return {
        "limits": nav.limits, "latency": nav.latency, "speed_loop": nav.speed_loop, "loop in use": nav._loop,
        "control_rate": nav.control_rate, "period": nav.period, "tolerance": nav.tolerance,
        "odom_timeout": nav.odom_timeout, "rearm_distance": nav.rearm_distance,
        "command_timeout": nav.command_timeout, "plan": nav._plan, "jump threshold": nav._jump_threshold,
        "history horizon": nav._history._horizon, "offset": nav._offset,
        "learner": None if learner is None else (learner.told_loop, learner.told_latency, learner.period),
        "learner's rate cap": None if learner is None else learner.rate_cap,
        "estimator": None if estimator is None else (estimator.config, estimator._loop, estimator.jump_threshold),
    }  # fmt: skip


_TOLD = {"latency": Latency(0.02, 0.03), "speed_loop": RateLimited(9.0), "control_rate": 40.0}


@pytest.mark.parametrize("estimator", [True, False], ids=["estimator", "raw"])
@pytest.mark.parametrize("adapt", [True, False], ids=["adapt", "fixed"])
@pytest.mark.parametrize(
    "changes",
    [
        {"latency": Latency(0.02, 0.06)},
        {"latency": Latency(0.05, 0.03)},
        {"speed_loop": RateLimited(6.0)},
        {"limits": replace(LIMITS, max_speed=3.0)},
        {"limits": replace(LIMITS, max_decel=6.5)},
        {"control_rate": 25.0},
        {"tolerance": 0.004},
        {"odom_timeout": 0.4},
        {"latency": Latency(0.0, 0.1), "speed_loop": RateLimited(7.0), "control_rate": 50.0, "tolerance": 0.015},
    ],
    ids=lambda c: ",".join(c),
)
def test_a_reconfigured_controller_holds_what_one_built_with_its_settings_holds(
    changes: dict[str, Any], adapt: bool, estimator: bool
) -> None:
    """Mid-drive, on a second goal: every setting and what it decides is the new one's. What
    was learned of the car stays only while the told car (latency, speed loop) is unchanged."""
    from f110nav.core.control_law import StepPlan
    from f110nav.core.estimator import EstimatorConfig

    config = EstimatorConfig() if estimator else None
    build = {"limits": LIMITS, **_TOLD, "adapt": adapt, "estimator": config, "command_timeout": 0.5}
    nav = Navigation(**build)  # type: ignore[arg-type]
    # the first goal took 1.3 s; the second ends near 3.6 s
    controller = _ChangedAt(nav, 2.5, changes, watch=lambda n: (n.status.phase.value, _held(n)))
    results = run_goals(controller, exact_ut(), goals=[(1.0, 0.0), (-1.5, 0.0)], limits=LIMITS, control_rate=40.0)
    (phase, before), (_, held) = controller.seen
    assert phase in ("accelerate", "brake") and all(r.completed for r in results)
    expected = _held(Navigation(**{**build, **changes}))
    if "latency" not in changes and "speed_loop" not in changes:  # what was in use stays
        for name in ("loop in use", "offset"):
            expected[name] = before[name]
        expected["plan"] = StepPlan.build(expected["limits"], before["loop in use"], expected["period"])
        expected["learner"] = before["learner"]  # kept as it was: the car did not change
        if estimator:
            expected["estimator"] = (config, before["loop in use"], expected["estimator"][2])
    assert held == expected, {k: (held[k], expected[k]) for k in held if held[k] != expected[k]}


def test_a_retold_actuation_latency_moves_the_commands_in_flight_by_the_change() -> None:
    """The commands already sent take effect that much later (the car did not change; what
    the controller knows of when they act did), and the drive still stops on the goal."""
    car = exact_ut().with_changes(latency=Latency(0.0, 0.06))
    nav = Navigation(LIMITS, Latency(0.0, 0.03), RATE, speed_loop=car.controller_speed_loop(), adapt=False)
    watched = _ChangedAt(
        nav, 0.8, {"latency": Latency(0.0, 0.06)}, watch=lambda n: [c.effect_time for c in n._history._sent]
    )
    result = run_drive(watched, car, distance=3.0, limits=LIMITS, control_rate=RATE)
    before, after = watched.seen
    assert len(before) > 5 and np.allclose(np.subtract(after, before), 0.03, atol=1e-12)
    assert nav.latency == Latency(0.0, 0.06)
    assert result.completed and abs(result.final_error_m) <= 1e-3


def test_a_goal_turning_exactly_as_tight_as_the_new_limit_is_kept() -> None:
    """The curvature limit holds the goal in progress to at most the limit (equal is allowed);
    a tighter goal is refused with the reason and the value."""
    nav = Navigation(LIMITS, Latency(), RATE)
    nav.set_goal(1.0, 0.8)
    nav.reconfigure(limits=replace(LIMITS, max_curvature=0.8))
    assert nav.limits.max_curvature == 0.8
    with pytest.raises(ConfigError) as refused:
        nav.reconfigure(limits=replace(LIMITS, max_curvature=0.79))
    text = str(refused.value)
    assert refused.value.field == "max_curvature"
    assert "at least 0.8 1/m while the goal in progress turns that tight" in text
    assert "0.79" in text
