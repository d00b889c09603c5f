"""The embedded car reproduces the UT AUTOmata simulator, plus latency and odometry errors."""

from __future__ import annotations

import math

import numpy as np
import pytest

from f110nav import DriveCommand, FirstOrder, Ideal, Latency
from f110nav.errors import ConfigError
from f110nav.sim import CarModel, CarSimulator, OdometryErrors, car_from_dict, car_to_toml, load_car, preset_names
from f110nav.sim.car import OdometryMsg
from tests.helpers import exact_ut


def drive_open_loop(sim: CarSimulator, speed: float, curvature: float, until: float, every: float = 0.05) -> None:
    t = sim.time
    while t < until - 1e-9:
        sim.send(DriveCommand(speed, curvature), t)
        t += every
        sim.advance_to(t)


def test_presets_are_shipped() -> None:
    assert {"ut-automata", "real-car"} <= set(preset_names())
    ut = load_car("ut-automata")
    assert ut.step == 0.005 and ut.odom_rate == 40.0 and ut.max_speed == 8.0
    assert ut.max_curvature == pytest.approx(1 / 0.98)
    real = load_car("real-car")
    assert real.latency == Latency(0.085, 0.085)
    assert isinstance(real.speed_loop, FirstOrder)
    assert real.odometry.scale_error == 0.025


def test_speed_slews_at_9_mps2_and_is_clamped_to_8_mps() -> None:
    sim = CarSimulator(exact_ut())
    drive_open_loop(sim, 20.0, 0.0, until=0.5)
    speeds = np.asarray(sim.trace.speed)
    assert np.max(np.diff(speeds)) == pytest.approx(9.0 * 0.005)
    drive_open_loop(sim, 20.0, 0.0, until=2.0)
    assert sim.speed == 8.0


def test_curvature_is_clamped_and_arcs_are_exact() -> None:
    sim = CarSimulator(exact_ut(), seed=1)
    drive_open_loop(sim, 1.0, 5.0, until=4.0)
    x, y, theta = sim.pose
    radius = 0.98
    # on a circle of radius 0.98 m through the origin, centred at (0, 0.98)
    assert math.hypot(x, y - radius) == pytest.approx(radius, abs=1e-9)
    assert theta == pytest.approx(sim.travel / radius, rel=1e-9)


def test_an_old_command_counts_as_zero() -> None:
    sim = CarSimulator(exact_ut())
    drive_open_loop(sim, 1.0, 0.0, until=1.0)
    assert sim.speed == 1.0
    sim.advance_to(1.0 + 0.05 + 0.1 + 1e-3)  # last command sent at 0.95 s -> stale after 1.05 s
    assert sim.speed < 1.0
    sim.advance_to(2.0)
    assert sim.speed == 0.0


def test_non_finite_commands_are_ignored() -> None:
    sim = CarSimulator(exact_ut())
    drive_open_loop(sim, 0.5, 0.0, until=0.5)
    sim.send(DriveCommand(math.nan, 0.0), 0.5)
    sim.send(DriveCommand(1.0, math.inf), 0.5)
    sim.advance_to(0.55)
    assert sim.speed == 0.5
    assert sim.ignored_commands == 2


def test_odometry_at_40_hz_from_a_random_frame() -> None:
    sims = [CarSimulator(exact_ut(), seed=s) for s in (1, 2)]
    for sim in sims:
        drive_open_loop(sim, 1.0, 0.0, until=1.0)
    msgs = [sim.take_odometry(1.0) for sim in sims]
    stamps = np.array([m.stamp for m in msgs[0]])
    assert np.allclose(np.diff(stamps), 0.025)
    assert len(stamps) == 41
    first = [m[0] for m in msgs]
    assert first[0].loc != first[1].loc  # the odometry frame starts at a random pose
    # but travel seen by odometry is the true travel
    last = msgs[0][-1]
    assert math.dist(last.loc, first[0].loc) == pytest.approx(sims[0].travel, abs=1e-9)


def test_same_seed_same_drive() -> None:
    car = load_car("real-car")
    runs = []
    for _ in range(2):
        sim = CarSimulator(car, seed=7)
        drive_open_loop(sim, 1.0, 0.3, until=1.0)
        runs.append(sim.take_odometry(1.0))
    assert runs[0] == runs[1]


def test_latencies_delay_odometry_and_commands() -> None:
    car = CarModel(speed_loop=Ideal(), latency=Latency(sensor=0.04, actuation=0.07))
    sim = CarSimulator(car)
    sim.send(DriveCommand(1.0, 0.0), 0.0)
    sim.advance_to(0.065)
    assert sim.speed == 0.0
    sim.advance_to(0.075)
    assert sim.speed == 1.0
    sim.advance_to(0.3)
    msgs: list[OdometryMsg] = sim.take_odometry(0.3)
    # a message stamped t describes the car at t - 0.04 s (until the command times out at 0.17 s)
    for m in msgs:
        if m.stamp - 0.04 > 0.17 + 0.005 + 1e-9:  # checked at 5 ms steps
            assert m.vel[0] < 1.0
            continue
        if m.stamp - 0.04 > 0.17 - 1e-9:
            continue  # the step where the timeout bites
        moving_since = 0.07 + 0.04
        assert (m.vel[0] == 1.0) == (m.stamp > moving_since + 1e-9)


def test_scale_error_and_noise_shape_the_odometry() -> None:
    car = CarModel(odometry=OdometryErrors(position_noise=0.002, scale_error=0.025))
    sim = CarSimulator(car, seed=3)
    drive_open_loop(sim, 1.0, 0.0, until=3.0)
    msgs = sim.take_odometry(3.0)
    reported = math.dist(msgs[-1].loc, msgs[0].loc)
    assert reported == pytest.approx(1.025 * sim.travel, abs=0.01)
    assert msgs[-1].vel[0] == pytest.approx(1.025)
    # position noise: residuals of a straight line fit have ~2 mm spread
    xs = np.array([m.loc for m in msgs])
    direction = (xs[-1] - xs[0]) / np.linalg.norm(xs[-1] - xs[0])
    lateral = (xs - xs[0]) @ np.array([-direction[1], direction[0]])
    assert 0.001 < float(np.std(lateral)) < 0.003


def test_profiles_round_trip_through_toml(tmp_path: object) -> None:
    import tomllib

    car = load_car("real-car")
    again = car_from_dict(tomllib.loads(car_to_toml(car)))
    assert again == car


@pytest.mark.parametrize(
    ("data", "field"),
    [
        ({"car": {"max_speed": -1.0}}, "profile: car.max_speed"),
        ({"car": {"odom_rate": 33.0}}, "profile: car.odom_rate"),
        ({"latency": {"sensor": -1.0}}, "profile: latency.sensor"),
        ({"odometry": {"scale_error": 2.0}}, "profile: odometry.scale_error"),
        ({"odometry": {"noise": 2.0}}, "profile: odometry.noise"),
        ({"speed_loop": {"model": "first_order", "tau_down": "fast"}}, "profile: speed_loop.tau_down"),
        ({"engine": {}}, "profile: engine"),
    ],
)
def test_bad_profiles_name_the_key(data: dict[str, object], field: str) -> None:
    with pytest.raises(ConfigError) as info:
        car_from_dict(data)
    assert info.value.field == field
