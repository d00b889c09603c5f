"""Control quality side by side: f110nav vs the course's seeds (1.1, 1.2) and Ruckig, one run.

1. The core acceptance grid (benchmarks/control_grid.py's 1944 noise-free cases), every
   controller told the true latency.
2. Monte Carlo on the `real-car` preset (0.085 + 0.085 s latency, first-order ESC lag, 2 mm
   odometry noise, 2.5 % scale error known from identification) with the controller's latency
   estimate off by -20 %, 0 and +20 %: distances 0.5, 2 and 5 m, `--seeds` noise seeds each.

Per controller: median / p95 / max |stop error|, median and max T - T*, drives with a limit
violation, drives that passed the goal by more than 1 mm, drives the controller finished.

    python benchmarks/control_quality.py               # full run, tables to stdout
    python benchmarks/control_quality.py --seeds 20    # quicker Monte Carlo
"""

from __future__ import annotations

import argparse
import itertools
import logging
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass

import numpy as np

from control_grid import CURVATURES, DISTANCES, LATENCIES, LIMITS, LOOPS, RATES
from f110nav import Latency, MotionLimits
from f110nav.controllers import make_controller
from f110nav.sim import load_car, run_drive
from f110nav.sim.batch import outcome_of
from f110nav.sweep.output import SUMMARY_COLUMNS, markdown, summary

logging.getLogger("f110nav").setLevel(logging.ERROR)  # per-drive warnings (limit cycles) would flood the table

CONTROLLERS = ("f110nav", "seed-1.1", "seed-1.2", "ruckig")
MC_DISTANCES = (0.5, 2.0, 5.0)
MC_LATENCY_FACTORS = (0.8, 1.0, 1.2)
MC_LIMITS = (2.0, 3.0, 3.0)


@dataclass(frozen=True)
class Case:
    group: str
    controller: str
    distance: float
    limits: tuple[float, float, float]
    rate: float
    latency: tuple[float, float]  # true
    factor: float  # assumed latency = factor * true
    curvature: float
    loop: str  # a LOOPS key, or "" for the preset's
    preset: str
    seed: int


def run_case(case: Case) -> dict[str, object]:
    car = load_car(case.preset).with_changes(latency=Latency(*case.latency))
    if case.loop:
        car = car.with_changes(speed_loop=LOOPS[case.loop])
    limits = MotionLimits(*case.limits)
    assumed = Latency(case.latency[0] * case.factor, case.latency[1] * case.factor)
    controller = make_controller(case.controller, car=car, limits=limits, control_rate=case.rate, latency=assumed)
    result = run_drive(
        controller, car, distance=case.distance, curvature=case.curvature, limits=limits,
        control_rate=case.rate, seed=case.seed,
    )  # fmt: skip
    row: dict[str, object] = {"group": case.group, "controller": case.controller, **outcome_of(result)}
    row["slack_periods"] = (result.excess_time_s - result.dead_time_s) / result.control_period_s
    return row


def cases(seeds: int) -> list[Case]:
    grid = [
        Case("grid", c, d, lim, r, lat, 1.0, k, loop, "ut-automata", 0)
        for c, d, lim, r, lat, k, loop in itertools.product(
            CONTROLLERS, DISTANCES, LIMITS, RATES, LATENCIES, CURVATURES, LOOPS
        )
    ]
    mc = [
        Case(f"real-car, latency x{f:g}", c, d, MC_LIMITS, 20.0, (0.085, 0.085), f, 0.0, "", "real-car", s)
        for c, f, d, s in itertools.product(CONTROLLERS, MC_LATENCY_FACTORS, MC_DISTANCES, range(seeds))
    ]
    return grid + mc


def ahead(rows: list[dict[str, object]]) -> list[str]:
    """How far f110nav is ahead of each baseline (ratios of |error|, differences of T - T*)."""

    def stats(name: str) -> tuple[float, float, float]:
        mine = [r for r in rows if r["controller"] == name]
        err = np.abs([float(r["final_error_m"]) for r in mine])  # type: ignore[arg-type]
        excess = [float(r["excess_time_s"]) for r in mine]  # type: ignore[arg-type]
        return float(np.median(err)), float(np.percentile(err, 95)), float(np.median(excess))

    ours = stats("f110nav")
    lines = []
    for name in CONTROLLERS[1:]:
        theirs = stats(name)
        lines.append(
            f"- vs {name}: median |err| {theirs[0] / max(ours[0], 1e-15):.3g}x smaller, "
            f"p95 {theirs[1] / max(ours[1], 1e-15):.3g}x smaller; median T-T* {theirs[2] - ours[2]:+.3f} s "
            f"({'f110nav faster' if ours[2] < theirs[2] else 'f110nav SLOWER' if ours[2] > theirs[2] else 'equal'})"
        )
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, default=200, help="Monte Carlo seeds per case (default 200)")
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    todo = cases(args.seeds)
    start = time.perf_counter()
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        rows = list(pool.map(run_case, todo, chunksize=16))
    elapsed = time.perf_counter() - start
    groups = list(dict.fromkeys(str(r["group"]) for r in rows))
    print(f"# Control quality: {len(rows)} drives in {elapsed:.0f} s ({args.workers} workers)\n")
    print(
        "|err| = |goal - true travel| at rest; T-T* = time to rest minus the continuous optimum (dead time "
        "included); viol. = drives with a limit violation; over. = passed the goal by > 1 mm; done = the "
        "controller finished.\n"
    )
    for group in groups:
        mine = [r for r in rows if r["group"] == group]
        print(f"## {group} ({len(mine) // len(CONTROLLERS)} drives per controller)\n")
        print(markdown(SUMMARY_COLUMNS, summary(mine)), "\n")
        print("\n".join(ahead(mine)), "\n")
        if group == "grid":
            slack = [float(r["slack_periods"]) for r in mine if r["controller"] == "f110nav"]  # type: ignore[arg-type]
            print(f"f110nav (T - T* - dead time) / period: median {np.median(slack):+.2f}, max {max(slack):+.2f}\n")


if __name__ == "__main__":
    main()
