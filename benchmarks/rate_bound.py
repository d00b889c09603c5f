"""Where f110nav's law stops keeping the deceleration limit as the control rate rises.

Noise-free drives on `ut-automata-exact` (commands act at their arrival, speed integrated
exactly, so the peak per control period is the car's own) at rates around
`checks.law_max_rate(b)` = sqrt(1.01 b / (0.01 x tolerance)), twelve distances each; and, for
contrast, the `ut-automata` plant above its 200 Hz tick rate, where the peak per control period
divides one 5 ms tick's speed change by a shorter period (a measurement of
sim/closed_loop._check_limits, not the car: each tick changes the speed by at most b x 5 ms).

    python benchmarks/rate_bound.py
"""

from __future__ import annotations

import numpy as np

from f110nav.checks import law_max_rate
from f110nav.core.limits import MotionLimits
from f110nav.sim import load_car, navigation_for, run_drive

DISTANCES = np.linspace(0.05, 0.6, 12)


def peaks(car_name: str, decel: float, rate: float) -> tuple[int, float, float]:
    """Drives beyond the limit (1 % slack), worst peak / limit (per control period, as the drive
    reports it), worst fall per simulator step over the step's own duration / limit (a "ut"
    plant changes speed once per tick; on the exact car the speed loop moves within a period
    faster than the limit by design, so that column is only given for the ut plant)."""
    car = load_car(car_name)
    limits = MotionLimits(min(1.0, 2.0 * decel), 4.0, decel)
    bad, worst, worst_tick = 0, 0.0, 0.0
    for d in DISTANCES:
        result = run_drive(navigation_for(car, limits, rate), car, distance=float(d), limits=limits, control_rate=rate)
        bad += result.max_decel_mps2 > 1.01 * decel
        worst = max(worst, result.max_decel_mps2 / decel)
        fall = -np.diff(np.abs(result.speed)) / np.diff(result.t)  # every simulator step
        worst_tick = max(worst_tick, float(fall.max(initial=0.0)) / decel)
    return bad, worst, worst_tick


def main() -> None:
    print("| car | max_decel [m/s^2] | rate [Hz] | rate / bound | drives beyond the limit | worst peak / limit "
          "(per control period) | worst per 5 ms tick / limit |")  # fmt: skip
    print("|---|---|---|---|---|---|---|")
    for decel in (4.0, 1.0, 0.25):
        bound = law_max_rate(decel)
        for factor in (0.9, 1.0, 1.03, 1.1, 1.3):
            rate = round(bound * factor, 1)
            if rate > 1000.0:
                continue
            bad, worst, _ = peaks("ut-automata-exact", decel, rate)
            print(f"| ut-automata-exact | {decel:g} | {rate:g} | {factor:.2f} | {bad}/{DISTANCES.size} | {worst:.3f} "
                  "| - |")  # fmt: skip
    for rate in (200.0, 400.0, 1000.0):
        bad, worst, tick = peaks("ut-automata", 4.0, rate)
        print(f"| ut-automata | 4 | {rate:g} | - | {bad}/{DISTANCES.size} | {worst:.3f} | {tick:.3f} |")


if __name__ == "__main__":
    main()
