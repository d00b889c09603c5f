"""Controllers against cars they were NOT told about: the robustness matrix.

Each row is one way the car differs from what the controller is told (the speed loop's kind,
its constants, the dead time, the odometry's scale, rate, timing and stamps, the control calls,
one corrupt stamp), on two base cars: the faithful UT AUTOmata simulator ("ut": rate-limited
9 m/s^2, no latency, simulator.cc's ticks and publication) and an ESC car ("esc": first-order
loop, 85 + 85 ms dead time). Every row drives 0.5 / 2 / 5 m at 1 and 3 m/s at 20 and 40 Hz,
then a second goal back to the start with the same controller object (what learning buys).

    python benchmarks/robustness.py                  # the whole matrix (a few minutes on 2 cores)
    python benchmarks/robustness.py --quick          # one distance, one speed, one rate
    python benchmarks/robustness.py --controllers f110nav,seed-1.2 --rows esc

Columns: false done (done reported while the odometry-observable error is beyond 3 mm or the
car still moves), runaways (past the goal by more than 0.2 m, or never at rest), |error| in mm
(goal minus the travel the odometry can observe: with an untold scale error the true travel
differs by that scale, which nothing on board can see), slack = (T - T* - dead time) / control
period, with T* the minimum time of the true travel that odometry goal asks for (the goal / the
odometry's scale as corrected: a car whose odometry reads 3 % short must truly drive 3 % farther,
within the same true limits), limit excess = how far the true motion went beyond a speed, acceleration or
deceleration limit [%]. "2nd" columns: the second goal of the same controller.
"""

from __future__ import annotations

import argparse
import itertools
import logging
import sys
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from f110nav import FirstOrder, Latency, MotionLimits, Navigation, RateLimited, SpeedLoop
from f110nav.baselines import RuckigOnline, SeedCheckpoint11, SeedCheckpoint12
from f110nav.core.estimator import EstimatorConfig
from f110nav.core.navigation import Controller
from f110nav.core.profile import optimal_time
from f110nav.sim import CarModel, DriveResult, OdometryFaults, load_car
from f110nav.sim.closed_loop import run_goals

DISTANCES = (0.5, 2.0, 5.0)
SPEEDS = (1.0, 3.0)
RATES = (20.0, 40.0)
ACCEL = 4.0
CONTROLLERS = ("f110nav", "f110nav-fixed", "f110nav-raw", "seed-1.1", "seed-1.2", "ruckig")
#: Beyond this odometry-observable error [m] a "done" is false.
FALSE_DONE_M = 0.003
#: Past the goal by more than this [m]: a runaway.
RUNAWAY_M = 0.2


@dataclass(frozen=True)
class Told:
    """What the controller is told about the car."""

    loop: SpeedLoop
    latency: Latency
    scale: float = 1.0


@dataclass(frozen=True)
class Row:
    base: str
    name: str
    car: Callable[[float], CarModel]  # the true car for a control period [s]
    told: Told
    call_quantum: float = 0.0  # fraction of the control period (0: regular calls)


def _base(name: str) -> tuple[CarModel, Told]:
    if name == "ut":
        car = load_car("ut-automata")
        return car, Told(RateLimited(9.0), Latency())
    loop = FirstOrder(tau_up=0.15, tau_down=0.10, saturation=6.0)
    car = load_car("ut-automata-exact").with_changes(name="esc", speed_loop=loop, latency=Latency(0.085, 0.085))
    return car, Told(loop, Latency(0.085, 0.085))


def _scaled(loop: SpeedLoop, factor: float) -> SpeedLoop:
    """The loop with its time constants x factor and its rates / factor (all 'factor' slower)."""
    if isinstance(loop, FirstOrder):
        return replace(
            loop, tau_up=loop.tau_up * factor, tau_down=loop.tau_down * factor, saturation=loop.saturation / factor
        )
    if isinstance(loop, RateLimited):
        return replace(loop, accel=loop.accel / factor)
    return loop


def rows() -> list[Row]:
    out: list[Row] = []
    for base in ("ut", "esc"):
        car, told = _base(base)
        lat = car.latency

        def same(_period: float, car: CarModel = car) -> CarModel:
            return car

        def with_(car: CarModel = car, **changes: object) -> Callable[[float], CarModel]:
            return lambda _period: car.with_changes(**changes)

        def odo(car: CarModel = car, **changes: Any) -> Callable[[float], CarModel]:
            return lambda _period: car.with_changes(odometry=replace(car.odometry, **changes))

        def fault(car: CarModel = car, **changes: float) -> Callable[[float], CarModel]:
            return lambda _period: car.with_changes(faults=OdometryFaults(**changes))

        def dead(car: CarModel = car, sign: float = 1.0) -> Callable[[float], CarModel]:
            def build(period: float) -> CarModel:
                actuation = max(0.0, car.latency.actuation + sign * period)
                return car.with_changes(latency=Latency(car.latency.sensor, actuation))

            return build

        other_kind = FirstOrder(0.2053, 0.0474, 9.51) if base == "ut" else RateLimited(9.0)
        slow_start = FirstOrder(0.15, 0.10, 6.0, rest_gain=0.2, rest_speed=0.1)
        out += [
            Row(base, "told the truth", same, told),
            Row(base, f"loop kind: car {other_kind.kind}", with_(speed_loop=other_kind), told),
            Row(base, "loop kind: car first-order, 5x slower from rest", with_(speed_loop=slow_start), told),
            Row(base, "loop constants 30 % slower", with_(speed_loop=_scaled(car.speed_loop, 1.3)), told),
            Row(base, "loop constants 30 % faster", with_(speed_loop=_scaled(car.speed_loop, 0.7)), told),
            Row(base, "dead time +30 %", with_(latency=Latency(lat.sensor * 1.3, lat.actuation * 1.3)), told)
            if lat.total
            else Row(base, "dead time +30 ms", with_(latency=Latency(0.0, 0.03)), told),
            Row(base, "dead time -30 %", with_(latency=Latency(lat.sensor * 0.7, lat.actuation * 0.7)), told)
            if lat.total
            else Row(base, "dead time 0, told 30 ms", same, replace(told, latency=Latency(0.0, 0.03))),
            Row(base, "dead time +1 period", dead(sign=1.0), told),
            Row(base, "dead time -1 period", dead(sign=-1.0), told)
            if lat.total
            else Row(base, "dead time 0, told +1 period", same, told),
            Row(base, "odometry scale +3 %", odo(scale_error=0.03), told),
            Row(base, "odometry scale -3 %", odo(scale_error=-0.03), told),
            Row(base, "stamped at measurement", odo(stamp="measurement"), told),
            Row(base, "control calls 1.2 / 0.8 periods apart", same, told, call_quantum=0.4),
            Row(base, "one stamp +2 s", fault(bad_stamp_time=0.6, bad_stamp_offset=2.0), told),
            Row(base, "one stamp +1e6 s", fault(bad_stamp_time=0.6, bad_stamp_offset=1e6), told),
            Row(base, "one stamp -1 s", fault(bad_stamp_time=0.6, bad_stamp_offset=-1.0), told),
        ]
        if base == "esc":
            out.append(Row(base, "simulator.cc ticks and publication", with_(integration="ut", tick_jitter=1e-4), told))
    return out


def _told_for(row: Row, period: float) -> Told:
    if row.name == "dead time 0, told +1 period":
        return replace(row.told, latency=Latency(0.0, period))
    return row.told


def make(name: str, told: Told, limits: MotionLimits, rate: float) -> Controller:
    if name.startswith("f110nav"):
        return Navigation(
            limits,
            told.latency,
            rate,
            speed_loop=told.loop.with_max_command(8.0),
            estimator=None if name == "f110nav-raw" else EstimatorConfig(),
            odometry_scale=told.scale,
            adapt=name != "f110nav-fixed",
        )
    if name == "seed-1.1":
        return SeedCheckpoint11(limits, told.latency, control_rate=rate)
    if name == "seed-1.2":
        return SeedCheckpoint12(limits, told.latency, control_rate=rate)
    return RuckigOnline(limits, told.latency, control_rate=rate)


@dataclass(frozen=True)
class Case:
    row: int
    controller: str
    distance: float
    speed: float
    rate: float


@dataclass(frozen=True)
class Outcome:
    case: Case
    error_mm: tuple[float, float]  # first goal, second goal
    slack: tuple[float, float]  # periods
    false_done: tuple[bool, bool]
    runaway: tuple[bool, bool]
    excess: tuple[float, float]  # % beyond a limit


def _judge(
    result: DriveResult, car: CarModel, told: Told, limits: MotionLimits
) -> tuple[float, float, bool, bool, float]:
    seen = (1.0 + car.odometry.scale_error) / told.scale  # odometry travel per true travel, as corrected
    travel = result.travel * seen
    error = result.distance - float(travel[-1])
    sign = 1.0 if result.distance >= 0 else -1.0
    past = float(np.max(sign * (travel - result.distance), initial=0.0))
    at_rest = abs(float(result.speed[-1])) <= 1e-3
    runaway = past > RUNAWAY_M or not at_rest
    false_done = result.completed and (abs(error) > FALSE_DONE_M or not at_rest)
    t_star = optimal_time(result.distance / seen, limits)  # the true travel the odometry goal asks for
    slack = (result.time_s - t_star - result.dead_time_s) / result.control_period_s
    excess = max(
        result.max_speed_mps / limits.max_speed,
        result.max_accel_mps2 / limits.max_accel,
        result.max_decel_mps2 / limits.max_decel,
    )
    return abs(error) * 1000.0, slack, false_done, runaway, max(excess - 1.0, 0.0) * 100.0


def run_case(case: Case) -> Outcome:
    logging.disable(logging.WARNING)  # per-drive warnings (stale, outliers) are expected here
    row = rows()[case.row]
    period = 1.0 / case.rate
    car = row.car(period)
    told = _told_for(row, period)
    limits = MotionLimits(case.speed, ACCEL, ACCEL)
    controller = make(case.controller, told, limits, case.rate)
    results = run_goals(
        controller,
        car,
        goals=[(case.distance, 0.0), (-case.distance, 0.0)],
        limits=limits,
        control_rate=case.rate,
        seed=case.row * 7919 + int(case.distance * 10) + int(case.rate),
        call_quantum=row.call_quantum * period,
    )
    judged = [_judge(r, car, told, limits) for r in results]
    return Outcome(
        case,
        error_mm=(judged[0][0], judged[1][0]),
        slack=(judged[0][1], judged[1][1]),
        false_done=(judged[0][2], judged[1][2]),
        runaway=(judged[0][3], judged[1][3]),
        excess=(judged[0][4], judged[1][4]),
    )


def _p(values: list[float], q: float) -> float:
    return float(np.percentile(values, q)) if values else float("nan")


def table(outcomes: list[Outcome], controllers: list[str]) -> tuple[str, int]:
    all_rows = rows()
    head = (
        "| car | row | controller | n | false done | runaways | p50 / p95 / max abs err [mm] "
        "| p50 / p95 slack [periods] | limit excess max [%] | 2nd: p95 err [mm] | 2nd: p50 / p95 slack "
        "| 2nd: false done |"
    )
    lines = [head, "|" + "---|" * 12]
    failing = 0
    groups: dict[tuple[int, str], list[Outcome]] = {}
    for o in outcomes:
        groups.setdefault((o.case.row, o.case.controller), []).append(o)
    for (r, name), items in sorted(groups.items(), key=lambda kv: (kv[0][0], controllers.index(kv[0][1]))):
        row = all_rows[r]
        err = [o.error_mm[0] for o in items]
        err2 = [o.error_mm[1] for o in items]
        slack = [o.slack[0] for o in items if o.case.distance >= 0.1]
        slack2 = [o.slack[1] for o in items if o.case.distance >= 0.1]
        false_done = sum(o.false_done[0] for o in items)
        runaways = sum(o.runaway[0] or o.runaway[1] for o in items)
        excess = max(max(o.excess) for o in items)
        false2 = sum(o.false_done[1] for o in items)
        ok = (
            false_done + false2 + runaways == 0
            and _p(err, 95) <= 3.0
            and _p(err2, 95) <= 3.0
            and excess <= 1.0
            and _p(slack, 95) <= 10.0
            and _p(slack2, 95) <= 3.0
        )
        if name == "f110nav" and not ok:
            failing += 1
        mark = "" if ok or name != "f110nav" else " **x**"
        lines.append(
            f"| {row.base} | {row.name}{mark} | {name} | {len(items)} | {false_done} | {runaways} "
            f"| {_p(err, 50):.3g} / {_p(err, 95):.3g} / {max(err):.3g} | {_p(slack, 50):+.1f} / {_p(slack, 95):+.1f} "
            f"| {excess:.1f} | {_p(err2, 95):.3g} | {_p(slack2, 50):+.1f} / {_p(slack2, 95):+.1f} | {false2} |"
        )
    return "\n".join(lines), failing


def per_drive(outcomes: list[Outcome], controllers: list[str]) -> str:
    """Counts over every drive of the matrix: a row's pass or fail can turn on one drive of
    twelve, these move less."""
    lines = [
        "| controller | drives | 1st: excess > 1 % | 2nd: excess > 1 % | summed excess [%] "
        "| 1st: slack > 10 periods | 1st: abs err > 3 mm | runaways or never at rest |",
        "|" + "---|" * 8,
    ]
    for name in controllers:
        items = [o for o in outcomes if o.case.controller == name]
        lines.append(
            f"| {name} | {len(items)} | {sum(o.excess[0] > 1.0 for o in items)} "
            f"| {sum(o.excess[1] > 1.0 for o in items)} | {sum(o.excess[0] for o in items):.0f} "
            f"| {sum(o.slack[0] > 10.0 for o in items if o.case.distance >= 0.1)} "
            f"| {sum(o.error_mm[0] > 3.0 for o in items)} | {sum(o.runaway[0] or o.runaway[1] for o in items)} |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="2 m at 3 m/s, 40 Hz only")
    parser.add_argument("--controllers", default=",".join(CONTROLLERS), help="comma-separated subset")
    parser.add_argument("--rows", default="", help="only rows whose base or name contains this")
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    controllers = [c for c in args.controllers.split(",") if c]
    unknown = set(controllers) - set(CONTROLLERS)
    if unknown:
        parser.error(f"--controllers: unknown {sorted(unknown)}; choose from {', '.join(CONTROLLERS)}")
    distances, speeds, rates = ((2.0,), (3.0,), (40.0,)) if args.quick else (DISTANCES, SPEEDS, RATES)
    selected = [i for i, r in enumerate(rows()) if args.rows in r.base or args.rows in r.name]
    cases = [
        Case(r, c, d, v, f) for r, c, d, v, f in itertools.product(selected, controllers, distances, speeds, rates)
    ]
    start = time.perf_counter()
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        outcomes = list(pool.map(run_case, cases, chunksize=4))
    elapsed = time.perf_counter() - start
    print(f"# Robustness matrix: {len(cases)} two-goal drives in {elapsed:.0f} s\n")
    text, failing = table(outcomes, controllers)
    print(text)
    print("\n## Per drive (first goals unless marked 2nd)\n")
    print(per_drive(outcomes, controllers))
    if "f110nav" in controllers:
        print(
            f"\nf110nav rows missing a target (0 false done / runaways, p95 err <= 3 mm, excess <= 1 %, "
            f"p95 slack <= 10 / 3 periods): {failing}"
        )
    sys.exit(1 if failing else 0)


if __name__ == "__main__":
    main()
