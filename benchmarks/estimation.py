"""Stop accuracy on a faulty real car: f110nav with and without its estimator and its learning, and the seeds.

The `real-car` preset (85 + 85 ms latency, first-order ESC, 2.5 % odometry scale error) with
the odometry faults of each scenario, 2 m at 1 m/s (4 m/s^2 both ways), 20 Hz, one drive per
seed. Every controller is told the car profile (f110nav: latency, speed loop, odometry scale
and noise; the seeds: the latency, which is all they take).

    python benchmarks/estimation.py               # 240 seeds per scenario and controller
    python benchmarks/estimation.py --seeds 40    # quicker
"""

from __future__ import annotations

import argparse
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass

import numpy as np

from f110nav import MotionLimits
from f110nav.baselines import SeedCheckpoint11, SeedCheckpoint12
from f110nav.core.navigation import Controller
from f110nav.sim import CarModel, OdometryErrors, OdometryFaults, load_car, navigation_for, run_drive

LIMITS = MotionLimits(1.0, 4.0, 4.0)
RATE = 20.0
NOISE = OdometryErrors(position_noise=0.002, heading_noise=0.002, speed_noise=0.02, scale_error=0.025)
SCENARIOS = {
    "acceptance: 2 mm, 2 %, 5 % drops, +-10 ms jitter": OdometryFaults(drop_rate=0.05, stamp_jitter=0.01),
    "all faults: + bursts, duplicates, reordering, 1 cm speed quantum, 1 m jump": OdometryFaults(
        drop_rate=0.05,
        stamp_jitter=0.01,
        burst_rate=0.01,
        burst_length=0.15,
        duplicate_rate=0.05,
        reorder_rate=0.05,
        speed_quantum=0.01,
        jump_time=1.0,
        jump_x=1.0,
    ),
}
CONTROLLERS = ("f110nav", "f110nav --fixed", "f110nav --raw", "seed-1.1", "seed-1.2")
#: The seeds are split into this many batches: the spread of a figure over them shows how far a
#: run on other seeds may move it (a drive near the goal is a lottery of corrections).
BATCHES = 4


@dataclass(frozen=True)
class Job:
    scenario: str
    controller: str
    seed: int


def make_car(scenario: str) -> CarModel:
    return load_car("real-car").with_changes(odometry=NOISE, faults=SCENARIOS[scenario])


def run(job: Job) -> tuple[Job, float, float, bool]:
    car = make_car(job.scenario)
    controller: Controller
    if job.controller.startswith("f110nav"):
        controller = navigation_for(
            car, LIMITS, RATE, raw=job.controller.endswith("--raw"), adapt=not job.controller.endswith("--fixed")
        )
    elif job.controller == "seed-1.1":
        controller = SeedCheckpoint11(LIMITS, car.latency, RATE)
    else:
        controller = SeedCheckpoint12(LIMITS, car.latency, RATE)
    result = run_drive(controller, car, distance=2.0, limits=LIMITS, control_rate=RATE, seed=job.seed)
    return job, abs(result.final_error_m), result.excess_time_s, result.completed


def _spread(values: np.ndarray, q: float) -> str:
    """The q-th percentile of each batch of the seeds alone: [lowest - highest]."""
    batches = [np.percentile(b, q) for b in np.array_split(values, BATCHES) if len(b)]
    return f"[{min(batches):.2f} - {max(batches):.2f}]"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, default=240)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    jobs = [Job(s, c, seed) for s in SCENARIOS for c in CONTROLLERS for seed in range(args.seeds)]
    start = time.perf_counter()
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        results = list(pool.map(run, jobs, chunksize=8))
    elapsed = time.perf_counter() - start
    print(f"# Estimation: {len(jobs)} drives ({args.seeds} seeds per row) in {elapsed:.1f} s\n")
    print(
        "2 m at 1 m/s on `real-car` + faults, 20 Hz; T* = 2.25 s, dead time 0.17 s. "
        "done = the controller reported done before the time limit (2 T* + 5 s). `--fixed`: not "
        f"learning (adapt=False). Brackets: the lowest and highest value over {BATCHES} batches of "
        "the seeds, each taken alone.\n"
    )
    for scenario in SCENARIOS:
        print(f"### {scenario}\n")
        print("| controller | p50 abs err [mm] | p95 abs err [mm] | max abs err [mm] ", end="")
        print("| p50 T-T* [s] | p95 T-T* [s] | done |")
        print("|---|---|---|---|---|---|---|")
        for controller in CONTROLLERS:
            rows = [r for r in results if r[0].scenario == scenario and r[0].controller == controller]
            err = np.array([r[1] for r in rows]) * 1000
            slack = np.array([r[2] for r in rows])
            done = sum(r[3] for r in rows)
            print(
                f"| {controller} | {np.median(err):.2f} | {np.percentile(err, 95):.2f} | {err.max():.2f} "
                f"| {np.median(slack):.3f} {_spread(slack, 50)} | {np.percentile(slack, 95):.3f} {_spread(slack, 95)} "
                f"| {done}/{len(rows)} |"
            )
        print()


if __name__ == "__main__":
    main()
