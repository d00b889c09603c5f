"""Identification on the embedded car with hidden parameters, then driving with what it found.

20 cars drawn at random: dead time 0.02-0.25 s (split at random between sensor and actuation),
first-order speed loop with time constants 0.03-0.3 s up and down and saturation 3-10 m/s^2,
the real-car odometry (2 mm noise, 2.5 % scale error). Each drives `f110nav excite` once; the
log is identified; then 2 m at 1 m/s is driven with the identified profile and, for contrast,
with the default `real-car` profile (85 + 85 ms, tau 0.15 / 0.10 s, saturation 6).

Then the same 20 cars with 30 Hz odometry, each manoeuvre logged twice (the simulator is
deterministic: the same run) as an MCAP file and as the two-time CSV (`CsvLogger`), and once in
the one-time CSV form (a command on each odometry row: the one in force when it arrived). Dead
time from each, and 2 m driven with each profile.

    python benchmarks/identification.py
"""

from __future__ import annotations

import logging
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path

import numpy as np

from f110nav import DriveCommand, FirstOrder, Latency, MotionLimits
from f110nav.logs.excite import run_excitation
from f110nav.logs.identify import excitation, identify
from f110nav.logs.io import CsvLogger, read_speed_log
from f110nav.logs.recorder import DriveRecorder
from f110nav.sim import CarModel, CarSimulator, load_car, navigation_for, run_drive

LIMITS = MotionLimits(1.0, 4.0, 4.0)
CARS = 20
logging.getLogger("f110nav").setLevel(logging.ERROR)  # per-drive warnings (limit cycles) would flood the table


def hidden_car(seed: int) -> CarModel:
    rng = np.random.default_rng(seed)
    dead = rng.uniform(0.02, 0.25)
    split = rng.uniform(0.0, 1.0)
    loop = FirstOrder(rng.uniform(0.03, 0.3), rng.uniform(0.03, 0.3), rng.uniform(3.0, 10.0))
    return load_car("real-car").with_changes(speed_loop=loop, latency=Latency(dead * split, dead * (1 - split)))


def true_travel(car: CarModel, seed: int) -> float:
    """What a tape measure says the manoeuvre drove (the simulator's truth)."""
    sim = CarSimulator(car, seed=seed)
    times, speeds = excitation()
    for t, v in zip(times, speeds, strict=True):
        sim.advance_to(float(t))
        sim.send(DriveCommand(float(v), 0.0), float(t))
    sim.advance_to(float(times[-1]) + 3.0)
    return sim.travel


def run(seed: int) -> tuple[float, ...]:
    car = hidden_car(seed)
    start = time.perf_counter()
    found = identify(run_excitation(car, seed=seed), true_distance=true_travel(car, seed))
    seconds = time.perf_counter() - start
    assert isinstance(car.speed_loop, FirstOrder)
    loop = found.speed_loop
    tau_up = getattr(loop, "tau_up", float("nan"))
    tau_down = getattr(loop, "tau_down", float("nan"))
    identified = found.car(car)
    errors = []
    for profile in (identified, load_car("real-car")):
        nav = navigation_for(profile, LIMITS, 20.0)
        result = run_drive(nav, car, distance=2.0, limits=LIMITS, control_rate=20.0, seed=seed)
        errors.append(abs(result.final_error_m))
    return (
        abs(found.dead_time - car.latency.total),
        abs(tau_up / car.speed_loop.tau_up - 1.0),
        abs(tau_down / car.speed_loop.tau_down - 1.0),
        abs(found.odometry_scale - 1.025),
        errors[0],
        errors[1],
        seconds,
    )


def csv_and_bag(seed: int) -> tuple[float, ...]:
    """30 Hz odometry: dead-time error [s] from the bag, the two-time CSV and the one-time CSV, and
    per profile (scale from the tape-measured distance) the stop error [m] and the peak speed over
    the limit [m/s] driving 2 m."""
    car = hidden_car(seed).with_changes(odom_rate=30.0, step=1.0 / 300.0)
    with tempfile.TemporaryDirectory() as folder:
        bag, csv = Path(folder) / "run.mcap", Path(folder) / "run.csv"
        with DriveRecorder(bag) as recorder:
            run_excitation(car, seed=seed, observer=recorder)
        with CsvLogger(csv) as logger:
            run_excitation(car, seed=seed, observer=logger)
        logs = [read_speed_log(bag), read_speed_log(csv)]
    in_force = np.searchsorted(logs[0].command_time, logs[0].odom_time, side="right") - 1
    logs.append(replace(logs[0], command_time=logs[0].odom_time, command=logs[0].command[np.maximum(in_force, 0)]))
    out = []
    travel = true_travel(car, seed)
    for log in logs:
        found = identify(log, true_distance=travel)
        nav = navigation_for(found.car(car), LIMITS, 20.0)
        result = run_drive(nav, car, distance=2.0, limits=LIMITS, control_rate=20.0, seed=seed)
        out += [found.dead_time - car.latency.total, abs(result.final_error_m), result.max_speed_mps - LIMITS.max_speed]
    return tuple(out)


def main() -> None:
    start = time.perf_counter()
    with ProcessPoolExecutor(max_workers=2) as pool:
        rows = np.array(list(pool.map(run, range(CARS))))
    print(f"# Identification: {CARS} hidden cars in {time.perf_counter() - start:.1f} s\n")
    print("| quantity | median | max | target |")
    print("|---|---|---|---|")
    names = [
        ("dead time error [ms]", 1000.0, "<= 5 ms"),
        ("tau_up relative error [%]", 100.0, "<= 10 %"),
        ("tau_down relative error [%]", 100.0, "<= 10 %"),
        ("odometry scale error [%]", 100.0, ""),
        ("stop error, identified profile [mm]", 1000.0, "<= 2 mm"),
        ("stop error, default real-car profile [mm]", 1000.0, "(contrast)"),
        ("identification time [s]", 1.0, ""),
    ]
    for j, (name, scale, target) in enumerate(names):
        print(f"| {name} | {np.median(rows[:, j]) * scale:.3f} | {np.max(rows[:, j]) * scale:.3f} | {target} |")

    start = time.perf_counter()
    with ProcessPoolExecutor(max_workers=2) as pool:
        logged = np.array(list(pool.map(csv_and_bag, range(CARS))))
    print(f"\n# The same cars at 30 Hz odometry, logged as MCAP and as CSV: {time.perf_counter() - start:.1f} s\n")
    print("| log | dead time error [ms] median / max | vs the bag [ms] max | stop error [mm] max | over 1 m/s [mm/s] |")
    print("|---|---|---|---|---|")
    for k, name in enumerate(("MCAP file", "two-time CSV (t_cmd, t_odom)", "one-time CSV (t)")):
        dead, stop, over = logged[:, 3 * k], logged[:, 3 * k + 1], logged[:, 3 * k + 2]
        versus = np.max(np.abs(dead - logged[:, 0])) * 1000
        print(
            f"| {name} | {np.median(dead) * 1000:+.2f} / {dead[np.argmax(np.abs(dead))] * 1000:+.2f} | {versus:.2f} "
            f"| {np.max(stop) * 1000:.2f} | {max(np.max(over), 0.0) * 1000:.1f} |"
        )


if __name__ == "__main__":
    main()
