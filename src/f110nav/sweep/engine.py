"""Running a sweep's scenarios: car by car (`run_drive`) or many at once (the batch engine).

The batch engine evaluates `f110nav-raw` (the controller's batch form); every other
controller runs car by car. A scenario's row depends only on the scenario (its seed included),
never on the chunk or worker that ran it, so every executor gives the same CSV.

A scenario that fails becomes a row with its `error` (the outcome columns empty) and the others
go on; nothing but plain rows crosses a process boundary.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from f110nav.controllers import make_controller
from f110nav.errors import ConfigError
from f110nav.sim.batch import OUTCOME_FIELDS, DriveSpec, outcome_of, run_batch, unsupported
from f110nav.sim.closed_loop import DriveResult, run_drive
from f110nav.sweep.spec import Scenario

BATCH_CONTROLLER = "f110nav-raw"
_BATCH_CHUNK = 5000
_SINGLE_CHUNK = 16

Row = dict[str, object]


def batchable(scenario: Scenario) -> bool:
    """Can the batch engine run this scenario (its controller, rate and faults)?"""
    return scenario.controller == BATCH_CONTROLLER and unsupported(scenario.car(), scenario.control_rate) is None


def plan_chunks(scenarios: Sequence[Scenario], engine: str, chunk: int = 0) -> list[tuple[str, list[Scenario]]]:
    """Split scenarios into (engine, scenarios) tasks, deterministically."""
    batch: dict[float, list[Scenario]] = {}
    single: list[Scenario] = []
    for s in scenarios:
        if engine != "single" and batchable(s):
            batch.setdefault(s.control_rate, []).append(s)
        elif engine == "batch":
            raise ConfigError(
                "sweep.engine",
                f'"auto" or "single" for this sweep (the batch engine runs {BATCH_CONTROLLER} at rates '
                "whose period is a whole number of simulator steps, with no faults but drops)",
                f"batch (scenario {s.index}: {s.controller} at {s.control_rate:g} Hz)",
            )
        else:
            single.append(s)
    tasks: list[tuple[str, list[Scenario]]] = []
    for group in batch.values():
        size = chunk or _BATCH_CHUNK
        tasks += [("batch", group[i : i + size]) for i in range(0, len(group), size)]
    size = chunk or _SINGLE_CHUNK
    tasks += [("single", single[i : i + size]) for i in range(0, len(single), size)]
    return tasks


def run_task(task: tuple[str, list[Scenario]]) -> list[Row]:
    """Rows of one task (a picklable top-level function, for process pools and Dask); a
    scenario that fails gives a row with its error instead of an outcome."""
    engine, scenarios = task
    if engine == "batch":
        try:
            return _run_batch(scenarios)
        except Exception as error:  # one bad car must not cost the others: drive them one by one
            if len(scenarios) == 1:
                return [failed_row(scenarios[0], error, "batch")]
            return [row for s in scenarios for row in run_task(("batch", [s]))]
    rows = []
    for s in scenarios:
        try:
            rows.append(_row(s, outcome_of(_drive(s)), "single"))
        except Exception as error:
            rows.append(failed_row(s, error, "single"))
    return rows


def failed_row(s: Scenario, error: BaseException | str, engine: str) -> Row:
    """The row of a scenario that did not run: its columns, empty outcomes and the error."""
    row: Row = dict(s.values())
    row.update(dict.fromkeys(OUTCOME_FIELDS, math.nan))
    row["slack_periods"] = math.nan
    row["engine"] = engine
    row["error"] = error if isinstance(error, str) else describe(error)
    return row


def describe(error: BaseException) -> str:
    """One line for an error, as a CSV cell: its type and message."""
    text = " ".join(str(error).split())
    return f"{type(error).__name__}: {text}" if text else type(error).__name__


def _drive(s: Scenario) -> DriveResult:
    car = s.car()
    limits = s.limits()
    controller = make_controller(
        s.controller, car=car, limits=limits, control_rate=s.control_rate, latency=s.assumed_latency(car)
    )
    return run_drive(controller, car, distance=s.distance, limits=limits, control_rate=s.control_rate, seed=s.seed)


def _run_batch(scenarios: Sequence[Scenario]) -> list[Row]:
    specs = []
    for s in scenarios:
        car = s.car()
        specs.append(DriveSpec(s.distance, s.limits(), car, latency=s.assumed_latency(car), seed=s.seed))
    out = run_batch(specs, scenarios[0].control_rate)
    return [_row(s, {k: float(out[k][i]) for k in OUTCOME_FIELDS}, "batch") for i, s in enumerate(scenarios)]


def _row(s: Scenario, outcome: dict[str, float], engine: str) -> Row:
    row: Row = dict(s.values())
    row.update(outcome)
    period = outcome["control_period_s"]
    row["slack_periods"] = (outcome["excess_time_s"] - outcome["dead_time_s"]) / period if period else math.nan
    row["engine"] = engine
    row["error"] = ""
    return row
