"""Compute cost: microseconds per control step, and simulator throughput single vs batch.

1. us per control step of f110nav (with its estimator, and on raw odometry; learning on and
   off), the course's seeds and Ruckig, in closed-loop drives on the `real-car` preset: the
   command (odometry updates + `run(learn=False)`: what delays the command) and, apart, the
   slice of learning `learn()` does after it (the ROS node calls it once the command is out);
   Ruckig's own `update` call is timed in the same process.
2. Throughput in car-steps per second (one car-step = 5 ms of one simulated car, with its
   controller at 20 Hz): `run_drive` car by car vs the batch engine at N = 1, 100, 10 000 and
   100 000 cars (f110nav-raw on `ut-automata-exact`, random 0.5-5 m goals), and peak memory
   (tracemalloc, separate run). Then a 100 000-scenario `f110nav sweep` on 2 worker processes.

    python benchmarks/compute.py
    python benchmarks/compute.py --max-cars 10000   # quicker
"""

from __future__ import annotations

import argparse
import logging
import math
import time
import tracemalloc
from collections.abc import Sequence
from typing import Any, cast

import numpy as np

from f110nav import Latency, MotionLimits
from f110nav.controllers import make_controller
from f110nav.core.navigation import Controller, DriveCommand, Navigation
from f110nav.sim import load_car, run_drive
from f110nav.sim.batch import DriveSpec, run_batch
from f110nav.sim.closed_loop import warmup_ticks
from f110nav.sweep import parse_spec, plan_chunks, run_local
from f110nav.sweep.output import markdown

logging.getLogger("f110nav").setLevel(logging.ERROR)  # per-drive warnings would bury the tables

LIMITS = MotionLimits(2.0, 3.0, 3.0)
RATE = 20.0


class Timed:
    """A controller wrapper that times each tick: the command (the odometry updates before
    `run`, and `run` without learning), then the learning slice after it (Navigation only)."""

    def __init__(self, inner: Controller) -> None:
        self.inner = inner
        self.ticks_ns: list[int] = []
        self.learn_ns: list[int] = []
        self._pending = 0
        self._learns = isinstance(inner, Navigation)

    def set_goal(self, distance: float, curvature: float = 0.0) -> None:
        self.inner.set_goal(distance, curvature)

    def update_odometry(
        self, loc: Sequence[float], angle: float, vel: Sequence[float], ang_vel: float, stamp: float
    ) -> bool:
        t = time.perf_counter_ns()
        ok = self.inner.update_odometry(loc, angle, vel, ang_vel, stamp)
        self._pending += time.perf_counter_ns() - t
        return ok

    def run(self, now: float) -> DriveCommand:
        t = time.perf_counter_ns()
        if not self._learns:
            command = self.inner.run(now)
            self.ticks_ns.append(self._pending + time.perf_counter_ns() - t)
            self._pending = 0
            return command
        nav = cast(Navigation, self.inner)
        command = nav.run(now, learn=False)
        sent = time.perf_counter_ns()
        nav.learn()
        self.learn_ns.append(time.perf_counter_ns() - sent)
        self.ticks_ns.append(self._pending + sent - t)
        self._pending = 0
        return command

    @property
    def done(self) -> bool:
        return self.inner.done

    @property
    def status(self) -> Any:
        return self.inner.status


class TimedRuckig:
    """Times Ruckig's own `update` call inside the baseline."""

    def __init__(self, otg: Any) -> None:
        self.otg = otg
        self.calls_ns: list[int] = []

    def update(self, inp: Any, out: Any) -> Any:
        t = time.perf_counter_ns()
        result = self.otg.update(inp, out)
        self.calls_ns.append(time.perf_counter_ns() - t)
        return result


def _stats(ns: list[int]) -> list[str]:
    """median / p99 / max [us] of tick times in ns ("-" when there are none)."""
    if not ns:
        return ["-", "-", "-"]
    us = np.array(ns) / 1000.0
    return [f"{np.median(us):.1f}", f"{np.percentile(us, 99):.1f}", f"{us.max():.0f}"]


def step_costs(drives: int) -> list[list[str]]:
    """Rows: controller, ticks, command median / p99 / max us, learning slice median / p99 / max
    us, command + learning median, f110nav's command median over this one's."""
    car = load_car("real-car")
    samples: dict[str, tuple[list[int], list[int]]] = {}
    ruckig_calls: list[int] = []
    for name in (
        "f110nav",
        "f110nav, adapt=False",
        "f110nav-raw",
        "f110nav-raw, adapt=False",
        "seed-1.1",
        "seed-1.2",
        "ruckig",
    ):
        samples[name] = ([], [])
        controller, fixed, _ = name.partition(", adapt=False")
        for seed in range(drives):
            inner = make_controller(controller, car=car, limits=LIMITS, control_rate=RATE, adapt=not fixed)
            if name == "ruckig":
                timer = TimedRuckig(inner._otg)  # type: ignore[attr-defined]
                inner._otg = timer  # type: ignore[attr-defined]
                ruckig_calls_of_drive = timer.calls_ns
            timed = Timed(inner)
            run_drive(timed, car, distance=0.5 + seed % 5, limits=LIMITS, control_rate=RATE, seed=seed)
            samples[name][0].extend(timed.ticks_ns)
            samples[name][1].extend(timed.learn_ns)
            if name == "ruckig":
                ruckig_calls += ruckig_calls_of_drive
    samples["(Ruckig's own update call)"] = (ruckig_calls, [])
    ours = float(np.median(samples["f110nav"][0]))
    rows = []
    for name, (ns, learn_ns) in samples.items():
        total = np.array(ns) + (np.array(learn_ns) if learn_ns else 0)
        rows.append(
            [
                name,
                str(len(ns)),
                *_stats(ns),
                *_stats(learn_ns),
                f"{np.median(total) / 1000.0:.1f}",
                f"{ours / float(np.median(ns)):.2f}",
            ]
        )
    return rows


def specs_for(n: int) -> list[DriveSpec]:
    car = load_car("ut-automata-exact").with_changes(latency=Latency(0.085, 0.085))  # the batch engine's integration
    rng = np.random.default_rng(0)
    return [DriveSpec(float(d), LIMITS, car) for d in rng.uniform(0.5, 5.0, n)]


def single_throughput(n: int) -> float:
    """Car-steps per second of run_drive, car by car."""
    steps, start = 0, time.perf_counter()
    for spec in specs_for(n):
        nav = make_controller("f110nav-raw", car=spec.car, limits=spec.limits, control_rate=RATE)
        result = run_drive(nav, spec.car, distance=spec.distance, limits=spec.limits, control_rate=RATE)
        period = 1.0 / RATE
        steps += round((result.control.t[-1] + warmup_ticks(0.5, spec.car, period) * period) / spec.car.step)
    return steps / (time.perf_counter() - start)


def batch_run(n: int, *, memory: bool) -> tuple[float, float, float]:
    """(car-steps per second, seconds, peak MiB or nan) of one batch of n cars."""
    specs = specs_for(n)
    if memory:
        tracemalloc.start()
    start = time.perf_counter()
    out = run_batch(specs, RATE)
    elapsed = time.perf_counter() - start
    peak = math.nan
    if memory:
        peak = tracemalloc.get_traced_memory()[1] / 2**20
        tracemalloc.stop()
    return float(out["car_steps"].sum()) / elapsed, elapsed, peak


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--drives", type=int, default=20, help="drives per controller for the step costs")
    parser.add_argument("--max-cars", type=int, default=100_000)
    args = parser.parse_args()
    print("# Compute\n")
    rows = step_costs(args.drives)
    print(f"## Control step cost (real-car, {args.drives} drives per controller, 20 Hz)\n")
    header = (
        "controller",
        "ticks",
        "command median us",
        "p99 us",
        "max us",
        "learning median us",
        "p99 us",
        "max us",
        "command + learning median us",
        "f110nav command median / this",
    )
    print(markdown(header, rows), "\n")
    single = single_throughput(20)
    print("## Simulator + controller throughput (f110nav-raw, ut-automata-exact, 0.5-5 m goals)\n")
    table = [["run_drive, car by car", "20", f"{single / 1e6:.3f}", "-", "1.0", "-"]]
    for n in (1, 100, 10_000, 100_000):
        if n > args.max_cars:
            continue
        rate, elapsed, _ = batch_run(n, memory=False)
        _, _, peak = batch_run(n, memory=True) if n <= 100_000 else (0, 0, math.nan)
        table.append(
            [f"batch, N = {n}", str(n), f"{rate / 1e6:.3f}", f"{elapsed:.2f}", f"{rate / single:.1f}", f"{peak:.0f}"]
        )
    print(markdown(("engine", "cars", "M car-steps/s", "wall s", "x run_drive", "peak MiB"), table), "\n")
    n = min(100_000, args.max_cars)
    spec = parse_spec(
        {
            "sweep": {"mode": "random", "samples": n, "seed": 1},
            "axes": {
                "controller": ["f110nav-raw"],
                "preset": ["ut-automata-exact"],  # the batch engine's integration (ut-automata: car by car)
                "distance": {"min": -5.0, "max": 5.0},
                "max_speed": {"min": 0.5, "max": 3.0},
                "latency_sensor": {"min": 0.0, "max": 0.1},
                "latency_actuation": {"min": 0.0, "max": 0.2},
            },
        }
    )
    start = time.perf_counter()
    rows_out = run_local(plan_chunks(spec.scenarios, spec.engine), workers=2)
    elapsed = time.perf_counter() - start
    worst = max(abs(float(r["final_error_m"])) for r in rows_out)  # type: ignore[arg-type]
    print(
        f"Sweep of {n} random scenarios (f110nav-raw on ut-automata-exact, distance +-5 m, speed limit 0.5-3 m/s, "
        "latencies 0-0.1 / "
        f"0-0.2 s) on 2 worker processes: {elapsed:.1f} s ({n / elapsed:.0f} drives/s); worst |stop error| "
        f"{worst * 1000:.2g} mm."
    )


if __name__ == "__main__":
    main()
