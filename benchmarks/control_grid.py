"""The core acceptance grid, f110nav and the course's seed side by side on the same cases.

Noise-free simulator; the controllers are told the true latency (and f110nav the true speed
loop, and that it is the true one: `model_known=True`). Every combination of distance
{0.05, 0.3, 1, 2, 5, 20} m (both signs), limits {(1,4,4), (3,3,6), (6,6,2)}, rate {20, 40} Hz,
latency {(0,0), (0.085,0.085), (0.02,0.2)} s, curvature {0, 0.5, -1} 1/m and speed loop
{ideal, rate-limited 9 m/s^2, first-order}, on two plants: `exact` (ut-automata-exact: commands
act at their arrival, exact integration) and `faithful` (ut-automata: simulator.cc's 5 ms ticks,
end-of-step integration in float32, odometry at 33-40 Hz) — told only what a user could know
there (the loop, the latencies, the rate), not its discretisation.

    python benchmarks/control_grid.py            # both plants, markdown tables to stdout
    python benchmarks/control_grid.py --quick    # a 1-in-9 sample, for a smoke run
    python benchmarks/control_grid.py --plant exact
"""

from __future__ import annotations

import argparse
import itertools
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass

from f110nav import FirstOrder, Ideal, Latency, MotionLimits, Navigation, RateLimited, SpeedLoop
from f110nav.baselines import SeedCheckpoint11
from f110nav.core.navigation import Controller
from f110nav.sim import acceptance_failures, load_car, run_drive

DISTANCES = [s * d for d in (0.05, 0.3, 1.0, 2.0, 5.0, 20.0) for s in (1.0, -1.0)]
LIMITS = [(1.0, 4.0, 4.0), (3.0, 3.0, 6.0), (6.0, 6.0, 2.0)]
RATES = [20.0, 40.0]
LATENCIES = [(0.0, 0.0), (0.085, 0.085), (0.02, 0.2)]
CURVATURES = [0.0, 0.5, -1.0]
LOOPS: dict[str, SpeedLoop] = {
    "ideal": Ideal(),
    "rate-limited": RateLimited(9.0),
    "first-order": FirstOrder(tau_up=0.15, tau_down=0.10, saturation=10.0),
}
CONTROLLERS = ("f110nav", "seed-1.1")
PLANTS = {"exact": "ut-automata-exact", "faithful": "ut-automata"}
#: On the faithful plant a pass also needs no overshoot beyond this [m].
OVERSHOOT_M = 0.0002


@dataclass(frozen=True)
class Case:
    plant: str
    controller: str
    distance: float
    limits: tuple[float, float, float]
    rate: float
    latency: tuple[float, float]
    curvature: float
    loop: str


@dataclass(frozen=True)
class Outcome:
    case: Case
    error_m: float
    slack_periods: float  # (T - T* - dead time) / period
    violations: int
    passed: bool
    overshoot_m: float  # furthest past the goal


def run_case(case: Case) -> Outcome:
    limits = MotionLimits(*case.limits)
    latency = Latency(*case.latency)
    car = load_car(PLANTS[case.plant]).with_changes(speed_loop=LOOPS[case.loop], latency=latency)
    controller: Controller
    if case.controller == "f110nav":
        controller = Navigation(limits, latency, case.rate, speed_loop=car.controller_speed_loop(), model_known=True)
    else:
        controller = SeedCheckpoint11(limits, latency, control_rate=case.rate)
    result = run_drive(
        controller, car, distance=case.distance, curvature=case.curvature, limits=limits, control_rate=case.rate
    )
    slack = (result.excess_time_s - result.dead_time_s) / result.control_period_s
    sign = 1.0 if case.distance > 0 else -1.0
    overshoot = max(float((sign * (result.travel - case.distance)).max()), 0.0)
    passed = not acceptance_failures(result) and (case.plant == "exact" or overshoot <= OVERSHOOT_M)
    return Outcome(case, result.final_error_m, slack, len(result.violations), passed, overshoot)


def table(outcomes: list[Outcome], key: str) -> str:
    groups: dict[tuple[str, str, str], list[Outcome]] = {}
    for o in outcomes:
        groups.setdefault((o.case.plant, o.case.controller, getattr(o.case, key) if key else "all"), []).append(o)
    rows = [
        f"| plant | controller | {key or 'cases'} | n | pass | median abs err [mm] | max abs err [mm] "
        "| median slack [periods] | max slack [periods] | max overshoot [mm] | runs with limit violations |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for (plant, controller, group), items in sorted(
        groups.items(), key=lambda kv: (kv[0][0], CONTROLLERS.index(kv[0][1]), str(kv[0][2]))
    ):
        errors = [abs(o.error_m) * 1000 for o in items]
        slack = [o.slack_periods for o in items if abs(o.case.distance) >= 0.1]
        rows.append(
            f"| {plant} | {controller} | {group} | {len(items)} | {sum(o.passed for o in items)} "
            f"| {statistics.median(errors):.3g} | {max(errors):.3g} "
            f"| {statistics.median(slack):+.2f} | {max(slack):+.2f} | {max(o.overshoot_m for o in items) * 1000:.3g} "
            f"| {sum(o.violations > 0 for o in items)} |"
        )
    return "\n".join(rows)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="every 9th case only")
    parser.add_argument("--plant", choices=[*PLANTS, "both"], default="both")
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    plants = list(PLANTS) if args.plant == "both" else [args.plant]
    grid = [
        Case(p, c, d, lim, r, lat, k, loop)
        for p, c, d, lim, r, lat, k, loop in itertools.product(
            plants, CONTROLLERS, DISTANCES, LIMITS, RATES, LATENCIES, CURVATURES, LOOPS
        )
    ]
    if args.quick:
        grid = grid[::9]
    start = time.perf_counter()
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        outcomes = list(pool.map(run_case, grid, chunksize=16))
    elapsed = time.perf_counter() - start
    print(
        f"# Control grid: {len(grid)} drives ({len(grid) // len(CONTROLLERS) // len(plants)} cases x "
        f"{len(CONTROLLERS)} controllers x {len(plants)} plants) in {elapsed:.1f} s\n"
    )
    print(
        "pass = |stop error| <= 1 mm, no limit violation, done, and (|d| >= 0.1 m) "
        "T - T* - dead time <= 3 periods; on the faithful plant also no overshoot beyond 0.2 mm. "
        "slack = (T - T* - dead time) / control period.\n"
    )
    print(table(outcomes, ""), "\n")
    print(table(outcomes, "rate"), "\n")
    print(table(outcomes, "loop"), "\n")
    print(table(outcomes, "latency"), "\n")
    print(table(outcomes, "curvature"), "\n")
    for plant in plants:
        mine = [o for o in outcomes if o.case.controller == "f110nav" and o.case.plant == plant]
        worst = sorted(mine, key=lambda o: -abs(o.error_m))[:3]
        print(f"worst f110nav cases by |error| ({plant}):")
        for o in worst:
            print(f"- {o.case}: error {o.error_m * 1000:+.3g} mm, slack {o.slack_periods:+.2f} periods")
        failed = [o for o in mine if not o.passed]
        print(f"\nf110nav failures ({plant}): {len(failed)}")
        for o in failed[:20]:
            print(
                f"- {o.case}: error {o.error_m * 1000:+.3g} mm, slack {o.slack_periods:+.2f}, "
                f"overshoot {o.overshoot_m * 1000:.3g} mm, violations {o.violations}"
            )
        print()
    failed_any = [o for o in outcomes if o.case.controller == "f110nav" and not o.passed]
    sys.exit(1 if failed_any else 0)


if __name__ == "__main__":
    main()
