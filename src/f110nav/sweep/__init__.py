"""Sweeps: many scenarios from a TOML spec, run locally or on Dask, written as CSV and a heatmap."""

from f110nav.sweep.engine import plan_chunks, run_task
from f110nav.sweep.executors import EXECUTORS, run_dask, run_local
from f110nav.sweep.spec import AXES, Scenario, SweepSpec, load_spec, parse_spec

__all__ = [
    "AXES",
    "EXECUTORS",
    "Scenario",
    "SweepSpec",
    "load_spec",
    "parse_spec",
    "plan_chunks",
    "run_dask",
    "run_local",
    "run_task",
]
