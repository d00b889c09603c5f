"""Identification on the embedded car with hidden parameters, and the logs it reads."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag2 import StoragePlugin

from f110nav import Latency, MotionLimits
from f110nav.core.speed_loop import FirstOrder, RateLimited
from f110nav.logs.excite import run_excitation
from f110nav.logs.identify import IdentificationError, SpeedLog, excitation, identify
from f110nav.logs.io import CsvLogger
from f110nav.logs.recorder import DriveRecorder
from f110nav.sim import CarModel, load_car, navigation_for, run_drive
from tests.logs.helpers import (
    Tee,
    cli,
    one_error_line,
    write_ros1,
    write_ros2,
    write_shared_time_csv,
    write_two_time_csv,
)

LIMITS = MotionLimits(1.0, 4.0, 4.0)


def hidden_car(seed: int) -> CarModel:
    rng = np.random.default_rng(1000 + seed)
    dead = rng.uniform(0.02, 0.25)
    split = rng.uniform(0.0, 1.0)
    loop = FirstOrder(rng.uniform(0.03, 0.3), rng.uniform(0.03, 0.3), rng.uniform(3.0, 10.0))
    return load_car("real-car").with_changes(speed_loop=loop, latency=Latency(dead * split, dead * (1.0 - split)))


@pytest.mark.parametrize("seed", range(5))
def test_hidden_parameters_are_recovered_and_the_car_stops_on_the_goal(seed: int) -> None:
    car = hidden_car(seed)
    result = identify(run_excitation(car, seed=seed))
    assert abs(result.dead_time - car.latency.total) <= 0.005
    truth, found = car.speed_loop, result.speed_loop
    assert isinstance(found, FirstOrder) and isinstance(truth, FirstOrder)
    assert found.tau_up == pytest.approx(truth.tau_up, rel=0.10)
    assert found.tau_down == pytest.approx(truth.tau_down, rel=0.10)
    # Drive with the identified profile (odometry scale known, as from --true-distance).
    profile = result.car(car).with_changes(odometry=car.odometry)
    drive = run_drive(
        navigation_for(profile, LIMITS, 20.0), car, distance=2.0, limits=LIMITS, control_rate=20.0, seed=seed
    )
    assert abs(drive.final_error_m) <= 2e-3


def test_scale_from_the_true_distance() -> None:
    car = load_car("real-car")
    log = run_excitation(car, seed=1)
    times, speeds = excitation()
    true_travel = 10.08  # the manoeuvre's distance on this car, from the simulator's truth
    from f110nav.sim import CarSimulator

    sim = CarSimulator(car, seed=1)
    from f110nav import DriveCommand

    for t, v in zip(times, speeds, strict=True):
        sim.advance_to(float(t))
        sim.send(DriveCommand(float(v), 0.0), float(t))
    sim.advance_to(float(times[-1]) + 2.0)
    true_travel = sim.travel
    result = identify(log, true_distance=true_travel)
    assert result.odometry_scale == pytest.approx(1.025, abs=2e-3)


def test_logs_that_cannot_identify_are_refused() -> None:
    t = np.arange(0, 5, 0.05)
    flat = SpeedLog(t, np.full(t.size, 0.5), t, np.full(t.size, 0.5))
    with pytest.raises(IdentificationError, match="no excitation"):
        identify(flat)
    short = SpeedLog(t[:5], t[:5], t[:5], t[:5])
    with pytest.raises(IdentificationError, match="too short"):
        identify(short)
    backwards = SpeedLog(t, np.sin(t), t[::-1].copy(), np.sin(t))
    with pytest.raises(IdentificationError, match="odometry stamps are not increasing"):
        identify(backwards)
    stamps = t.copy()
    stamps[7] = math.nan  # NaN compares false: it passed the order check before
    with pytest.raises(IdentificationError, match=r"1 non-finite odometry stamp value\(s\) \(first sample 7\)"):
        identify(SpeedLog(t, np.sin(t), stamps, np.sin(t)))


def test_dead_times_up_to_one_second_are_found() -> None:
    car = load_car("real-car").with_changes(latency=Latency(0.45, 0.45))
    result = identify(run_excitation(car, seed=3))
    assert result.dead_time == pytest.approx(0.9, abs=0.005) and not result.problems


@pytest.mark.parametrize("late", [0.010, 0.025, 0.040])
def test_one_late_command_does_not_make_a_slewing_car_first_order(late: float) -> None:
    """A loaded machine delivered one command of a ROS recording late (seen in CI: the car began
    its first ramp 11 ms after the log says the command went out, 95 % of the rate-limited fit's
    squared error in those 10 samples). A first-order fit with a 15 ms lag smooths that one
    corner and won on the total error; the richer model must also win without its best block."""
    from dataclasses import replace as replaced

    car = load_car("real-car")
    car = car.with_changes(
        speed_loop=RateLimited(9.0), odometry=replaced(car.odometry, speed_noise=0.002), latency=Latency(0.0, 0.002)
    )
    log = run_excitation(car, seed=2)
    first = int(np.flatnonzero(np.diff(log.command))[0]) + 1  # the first change of level
    shifted = log.command_time.copy()
    shifted[first] -= late  # the log says it was sent `late` s before the car had it
    result = identify(replace(log, command_time=shifted))
    assert result.speed_loop.kind == "rate_limited", (result.speed_loop, result.alternatives)
    assert result.speed_loop.to_dict()["accel"] == pytest.approx(9.0, rel=0.05)
    on_time = identify(log)
    assert on_time.speed_loop.kind == "rate_limited"


def test_glitches_in_the_odometry_speed_are_named() -> None:
    """5 % of the speeds replaced by garbage: the fit is refused by the residual gate (the
    glitches pull it to the wrong model), where the clean log passes every gate."""
    log = run_excitation(load_car("real-car"), seed=6)
    assert not identify(log).problems
    rng = np.random.default_rng(6)
    speed = log.odom_speed.copy()
    hit = rng.random(speed.size) < 0.05
    speed[hit] = rng.uniform(0.0, 2.5, hit.sum())
    result = identify(replace(log, odom_speed=speed))
    gates = {p.gate for p in result.problems}
    assert "residual" in gates and result.outlier_share > 0.02
    assert any("glitches" in p.message for p in result.problems)


@pytest.fixture(scope="module")
def real_car_log() -> SpeedLog:
    return run_excitation(load_car("real-car"), seed=5)


def _with(log: SpeedLog, **changes: object) -> SpeedLog:
    return replace(log, **changes)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("name", "words"),
    [
        ("nan-speed", ["non_finite", "1 odometry message with non-finite values left out (speed x1"]),
        ("inf-command.bag", ["non_finite", "1 command message with non-finite values left out (velocity x1"]),
        ("nan-stamp.csv", ["non_finite", "(t_odom x1; first at line 7)"]),
        ("ms.csv", ["units", "odometry stamps are 25 s apart", "stamps in milliseconds? (need seconds)"]),
        ("kmh", ["units", "3.6: speeds in km/h?"]),
        ("cms.csv", ["units", "commands reach 200 m/s (plausible up to 30): not in m/s?"]),
    ],
)
def test_damaged_and_wrong_unit_logs_are_refused_in_one_line(
    tmp_path: Path, real_car_log: SpeedLog, name: str, words: list[str]
) -> None:
    log, path = real_car_log, tmp_path / name
    if name == "nan-speed":  # a ROS 2 sqlite3 bag
        speed = log.odom_speed.copy()
        speed[100] = math.nan
        write_ros2(path, StoragePlugin.SQLITE3, _with(log, odom_speed=speed))
    elif name == "inf-command.bag":  # a ROS 1 bag
        command = log.command.copy()
        command[50] = math.inf
        write_ros1(path, _with(log, command=command))
    elif name == "nan-stamp.csv":
        write_two_time_csv(path, log)
        lines = path.read_text().splitlines()
        row = lines[6].split(",")
        assert row[0] == "" and row[2]  # an odometry row
        lines[6] = ",".join([*row[:2], "nan", *row[3:]])
        path.write_text("\n".join(lines) + "\n")
    elif name == "ms.csv":
        write_two_time_csv(path, _with(log, command_time=log.command_time * 1000, odom_time=log.odom_time * 1000))
    elif name == "kmh":  # a ROS 2 MCAP folder
        write_ros2(path, StoragePlugin.MCAP, _with(log, odom_speed=log.odom_speed * 3.6))
    else:
        write_two_time_csv(path, _with(log, odom_speed=log.odom_speed * 100, command=log.command * 100))
    line = one_error_line(cli("identify", str(path), "--out", str(tmp_path / "car.toml")))
    for word in words:
        assert word in line, line
    assert line.endswith("(--force writes a profile anyway)")
    assert not (tmp_path / "car.toml").exists()


def test_force_writes_the_profile_and_warns(tmp_path: Path, real_car_log: SpeedLog) -> None:
    path = tmp_path / "kmh.csv"
    write_two_time_csv(path, _with(real_car_log, odom_speed=real_car_log.odom_speed * 3.6))
    done = cli("identify", str(path), "--out", str(tmp_path / "car.toml"), "--force", "--json")
    assert done.returncode == 0, done.stderr
    assert "warning: units: " in done.stderr and "(--force: continuing)" in done.stderr
    report = json.loads(done.stdout)
    assert report["written"] == str(tmp_path / "car.toml") and report["forced"]
    assert {p["gate"] for p in report["problems"]} >= {"units", "bound"}
    load_car(tmp_path / "car.toml")


def test_a_plain_drive_log_is_refused_with_the_parameters_it_cannot_give(tmp_path: Path) -> None:
    """Not the manoeuvre: the speed loop's saturation is never reached (not excited; it may also
    end at its bound)."""
    assert cli("drive", "2", "--car", "real-car", "--record", "drive.mcap", "--no-plot", cwd=tmp_path).returncode == 0
    done = cli("identify", "drive.mcap", "--json", cwd=tmp_path)
    line = one_error_line(done)
    assert "excitation: the manoeuvre did not excite saturation" in line
    report = json.loads(done.stdout)
    assert report["written"] is None and "excitation" in {p["gate"] for p in report["problems"]}
    assert {p["gate"] for p in report["problems"]} <= {"bound", "excitation"}
    assert not (tmp_path / "car.toml").exists()


def test_the_two_time_csv_identifies_like_the_bag_of_the_same_run_at_30_hz(tmp_path: Path) -> None:
    """One excitation run on a car with 30 Hz odometry, logged at once as an MCAP file and as a
    car's logger writes the two-time CSV: the dead times agree within 2 ms. The one-t CSV of
    the same run shortens it (a command change seen up to 33 ms late), as its note says."""
    car = load_car("real-car").with_changes(odom_rate=30.0, step=1.0 / 300.0)
    logger = CsvLogger(tmp_path / "car.csv")
    with DriveRecorder(tmp_path / "car.mcap") as recorder:
        log = run_excitation(car, seed=4, observer=Tee(recorder, logger))
    logger.close()
    write_shared_time_csv(tmp_path / "old.csv", log)
    found = {}
    for name in ("car.mcap", "car.csv", "old.csv"):
        done = cli("identify", name, "--out", f"{name}.toml", "--json", cwd=tmp_path)
        assert done.returncode == 0, done.stderr
        found[name] = json.loads(done.stdout)
    bag, two_time, one_t = (found[n]["dead_time_s"] for n in ("car.mcap", "car.csv", "old.csv"))
    assert bag == pytest.approx(car.latency.total, abs=0.002)
    assert abs(two_time - bag) <= 0.002
    assert bag - one_t > 0.01 and "one time column" in found["old.csv"]["notes"][0]
    # The profile is the logged car's odometry: its rate and noise (2 mm, 2 mrad).
    odometry = found["car.mcap"]["odometry"]
    assert odometry["rate"] == 30.0
    assert odometry["position_noise"] == pytest.approx(0.002, rel=0.25)
    assert odometry["heading_noise"] == pytest.approx(0.002, rel=0.25)
    profile = load_car(tmp_path / "car.mcap.toml")
    assert profile.odom_rate == 30.0 and profile.odometry.position_noise == odometry["position_noise"]
    assert profile.latency.total == pytest.approx(bag)


def test_excite_simulate_identify_drive_end_to_end(tmp_path: Path) -> None:
    def run(*args: str) -> str:
        done = cli(*args, cwd=tmp_path)
        assert done.returncode == 0, done.stderr
        return done.stdout

    run("excite", "--out", "m.csv", "--simulate", 'we"ird.mcap', "--car", "real-car")
    assert (tmp_path / "m.csv").read_text().startswith("t,cmd_velocity\n")
    report = run("identify", 'we"ird.mcap', "--out", "car.toml", "--plot", "fit.png")
    assert "170.0 ms" in report  # the real-car preset's 85 + 85 ms
    profile = load_car(tmp_path / "car.toml")  # a valid TOML file, the log's name escaped in it
    assert profile.name == 'identified from we"ird.mcap'
    assert profile.latency.total == pytest.approx(0.17, abs=1e-3)
    assert profile.odom_rate == 40.0 and profile.odometry.position_noise == pytest.approx(0.002, rel=0.25)
    assert (tmp_path / "fit.png").read_bytes()[:4] == b"\x89PNG"
    run("drive", "2", "--car", "car.toml", "--no-plot", "--json")
