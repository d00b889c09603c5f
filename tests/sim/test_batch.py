"""The batch engine drives each car exactly as run_drive drives it alone (noise-free: 1e-9 m)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from f110nav import FirstOrder, Ideal, Latency, MotionLimits, Navigation, RateLimited, SpeedLoop
from f110nav.errors import ConfigError
from f110nav.sim import OdometryErrors, OdometryFaults, run_drive
from f110nav.sim.batch import OUTCOME_FIELDS, DriveSpec, outcome_of, run_batch
from tests.helpers import exact_ut

LOOPS: list[SpeedLoop] = [Ideal(), RateLimited(9.0), FirstOrder(tau_up=0.15, tau_down=0.1, saturation=10.0)]
#: How close the two engines must agree, per field (times in s, distances in m, speeds m/s).
TOLERANCE = dict.fromkeys(OUTCOME_FIELDS, 1e-09) | {"max_accel_mps2": 1e-7, "max_decel_mps2": 1e-7}


def single(spec: DriveSpec, rate: float) -> dict[str, float]:
    nav = Navigation(
        spec.limits,
        spec.assumed_latency,
        rate,
        speed_loop=spec.assumed_loop,
        estimator=None,
        odometry_scale=spec.assumed_scale,
        adapt=False,
    )
    result = run_drive(nav, spec.car, distance=spec.distance, limits=spec.limits, control_rate=rate, seed=spec.seed)
    return outcome_of(result)


def assert_same(specs: list[DriveSpec], rate: float) -> None:
    batch = run_batch(specs, rate)
    for i, spec in enumerate(specs):
        alone = single(spec, rate)
        for name in OUTCOME_FIELDS:
            assert abs(batch[name][i] - alone[name]) <= TOLERANCE[name], (name, spec, batch[name][i], alone[name])


@pytest.mark.parametrize("rate", [20.0, 100.0])  # 100 Hz: calls closer than the law's lag allowance
def test_the_core_grid_gives_the_single_car_results(rate: float) -> None:
    specs = []
    for d, lim, lat, loop in itertools.product(
        [0.05, -0.3, 2.0, -5.0], [(1, 4, 4), (6, 6, 2)], [(0.0, 0.0), (0.085, 0.085), (0.02, 0.2)], LOOPS
    ):
        car = exact_ut().with_changes(speed_loop=loop, latency=Latency(*lat))
        specs.append(DriveSpec(d, MotionLimits(*lim), car))
    assert_same(specs, rate)
    assert np.max(np.abs(run_batch(specs, rate)["final_error_m"])) < 1e-6


@settings(max_examples=12, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.floats(0.05, 5.0),  # |distance|
            st.sampled_from([1.0, -1.0]),
            st.floats(0.5, 5.0),  # max speed
            st.floats(1.0, 6.0),  # accel
            st.floats(1.0, 6.0),  # decel
            st.floats(0.0, 0.12),  # sensor latency
            st.floats(0.0, 0.2),  # actuation latency
            st.integers(0, 2),  # speed loop
            st.floats(-0.03, 0.03),  # odometry scale error (known to the controller)
        ),
        min_size=1,
        max_size=4,
    ),
    st.sampled_from([20.0, 40.0, 100.0]),
)
def test_random_cars_latencies_and_rates_match(cases: list[tuple[float, ...]], rate: float) -> None:
    """The controller knows the car (as in the core acceptance test). With a wrong latency
    model a drive can end in a limit cycle around the goal, where the done / settle thresholds
    turn last-bit differences (the single-car controller projects a 2-D pose 50 m from the
    origin; numpy's exp is not the C library's) into different decisions: there the engines
    agree statistically, not to 1e-9 m."""
    specs = []
    for dist, sign, vmax, acc, dec, sensor, act, loop, scale in cases:
        car = exact_ut().with_changes(
            speed_loop=LOOPS[int(loop)], latency=Latency(sensor, act), odometry=OdometryErrors(scale_error=scale)
        )
        specs.append(DriveSpec(sign * dist, MotionLimits(vmax, acc, dec), car))
    assert_same(specs, rate)


def test_wrong_latency_models_end_the_same_way_through_the_limit_cycle_guard() -> None:
    """Latency estimates 20-30 % off, slow loops included: the batch form of the guard (stop,
    then open-loop moves from rest) sends each car what `Navigation` sends it alone."""
    specs = []
    loops = [*LOOPS, FirstOrder(tau_up=0.06, tau_down=0.25, saturation=3.0)]
    for d, factor, loop, lat in itertools.product(
        [0.4, -1.0, 2.0], [0.75, 0.8, 1.2, 1.3], loops, [(0.0, 0.125), (0.085, 0.085)]
    ):
        car = exact_ut().with_changes(speed_loop=loop, latency=Latency(*lat))
        told = Latency(lat[0] * factor, lat[1] * factor)
        specs.append(DriveSpec(d, MotionLimits(1.0, 2.0, 2.0), car, latency=told))
    assert_same(specs, 20.0)
    batch = run_batch(specs, 20.0)
    assert batch["completed"].all() and np.max(np.abs(batch["final_error_m"])) <= 1e-3


def test_a_noisy_drive_does_not_depend_on_its_batch() -> None:
    noisy = OdometryErrors(position_noise=0.002, speed_noise=0.02, scale_error=0.02)
    car = exact_ut().with_changes(odometry=noisy, faults=OdometryFaults(drop_rate=0.05))
    limits = MotionLimits(1.0, 3.0, 3.0)
    specs = [DriveSpec(0.3 + 0.1 * i, limits, car, seed=i) for i in range(8)]
    together = run_batch(specs, 20.0)
    alone = run_batch(specs[5:6], 20.0)
    reordered = run_batch(specs[::-1], 20.0)
    for name in OUTCOME_FIELDS:
        assert together[name][5] == alone[name][0] == reordered[name][2]
    # and the noise is there: different seeds, different results
    assert len(set(together["final_error_m"].round(12))) == len(specs)


def test_the_batch_refuses_what_it_cannot_model() -> None:
    car = exact_ut()
    limits = MotionLimits(1.0, 3.0, 3.0)
    with pytest.raises(ConfigError, match="control_rate"):
        run_batch([DriveSpec(1.0, limits, car)], 30.0)  # 33.3 ms is not a whole number of 5 ms steps
    jittery = car.with_changes(faults=OdometryFaults(stamp_jitter=0.01))
    with pytest.raises(ConfigError, match="faults"):
        run_batch([DriveSpec(1.0, limits, jittery)], 20.0)
    assert run_batch([], 20.0)["final_error_m"].size == 0
