"""Calls far faster than the car takes commands: `ros nav` with trigger:=odometry on 1 kHz
odometry (benchmarks/ros_latency.py's 1 kHz phase), in process. The faithful UT AUTOmata car
takes the newest command at its own 5 ms tick and moves its pose only then, so the car trails
1 ms targets by up to 5 ms it was never told of."""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest

from f110nav import DriveCommand, Navigation
from f110nav.ros.nav_node import NavSettings
from f110nav.sim import CarSimulator, load_car


@cache
def _goals_at_1khz(control_rate: float, adapt: bool) -> tuple[list[float], list[str], np.ndarray, np.ndarray]:
    """Goals of +1, -1, +1, -1 m, 2 s each, run at 1 kHz with odometry at 1 kHz (the pose as the
    car last moved it, stamped when sent) and commands 0.3 ms in flight; the stop errors [m],
    phases at each goal's end, and the car's speed [m/s] at each call and the call times [s]."""
    car = load_car("ut-automata")
    settings = NavSettings.from_car(car, trigger="odometry", control_rate=control_rate, adapt=adapt)
    nav: Navigation = settings.build(car)
    sim = CarSimulator(car, seed=1)
    in_flight: list[tuple[float, DriveCommand]] = []
    errors, phases, speeds, times = [], [], [], []
    total, sign = 0.0, 1.0
    for k in range(8001):
        t = k * 1e-3
        while in_flight and in_flight[0][0] <= t:
            sim.send(in_flight.pop(0)[1], t)
        if k % 2000 == 0:
            if k:
                errors.append(sim.travel - total)
                phases.append(nav.status.phase.value)
            if k == 8000:
                break
            total += sign
            nav.set_goal(sign, 0.0)
            sign = -sign
        sim.advance_to(t)
        x, y, theta = sim.pose
        nav.update_odometry((x, y), theta, (sim.speed, 0.0), 0.0, t, received=t)
        in_flight.append((t + 3e-4, nav.run(t)))
        speeds.append(sim.speed)
        times.append(t)
    return errors, phases, np.asarray(speeds), np.asarray(times)


LEARNED_LAG = pytest.mark.xfail(
    strict=True,
    reason="issue 11: 8.5 % past the limit over 25 ms (17.5 % before the lead went through the model in use); "
    "at 1 kHz the learner fits the car's 5 ms tick as a "
    "first-order loop (tau_down ~5 ms), and braking commands led through it overshoot at each tick",
)


@pytest.mark.parametrize("control_rate", [20.0, 1000.0])
@pytest.mark.parametrize("adapt", [False, True], ids=["fixed", "learning"])
def test_calls_at_1khz_on_a_car_with_a_5ms_tick_stop_on_the_goal(control_rate: float, adapt: bool) -> None:
    """Each goal done within a millimetre before the next: the law restarted every call from
    the trailing speed once braked at 2.6 of 4 m/s^2, overshot by 60 mm and never came to rest."""
    errors, phases, _, _ = _goals_at_1khz(control_rate, adapt)
    assert phases == ["done"] * 4, (phases, errors)
    assert max(abs(e) for e in errors) <= 1e-3, errors


@pytest.mark.parametrize(
    ("control_rate", "adapt"),
    [(20.0, False), (1000.0, False), (20.0, True), pytest.param(1000.0, True, marks=LEARNED_LAG)],
)
def test_calls_at_1khz_on_a_car_with_a_5ms_tick_keep_the_limits(control_rate: float, adapt: bool) -> None:
    """The car's speed over any 25 ms changes by no more than the 4 m/s^2 limits allow (+1 %)."""
    _, _, speeds, times = _goals_at_1khz(control_rate, adapt)
    window = 25  # calls, 25 ms
    rates = np.abs(speeds[window:] - speeds[:-window]) / (times[window:] - times[:-window])
    assert rates.max() <= 4.0 * 1.01, rates.max()


@pytest.mark.parametrize("adapt", [False, True], ids=["fixed", "learning"])
def test_a_first_order_car_called_at_1khz_keeps_the_limits(adapt: bool) -> None:
    """A lagging loop's prediction trails by its lag already: the ramp rule is not for it. Applied
    to it, a learned model's lead through the gap saturated this car at 8 m/s^2 (limit 4)."""
    from f110nav import FirstOrder, Latency, MotionLimits
    from f110nav.sim import run_drive

    loop = FirstOrder(0.03, 0.02, 8.0)
    car = load_car("ut-automata-exact").with_changes(speed_loop=loop, latency=Latency(0.0, 0.0))
    limits = MotionLimits(2.0, 4.0, 4.0)
    nav = Navigation(limits, Latency(0.0, 0.0), 1000.0, speed_loop=loop.with_max_command(8.0), adapt=adapt)
    result = run_drive(nav, car, distance=2.0, limits=limits, control_rate=1000.0)
    assert result.completed and abs(result.final_error_m) <= 1e-3
    assert result.max_accel_mps2 <= 1.01 * limits.max_accel and result.max_decel_mps2 <= 1.01 * limits.max_decel
