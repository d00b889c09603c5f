"""benchmarks/ros_latency.py has a real command line: --help describes it and starts nothing."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "ros_latency.py"


def run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, str(SCRIPT), *args], capture_output=True, text=True, timeout=60, check=False)


def test_help_is_help_and_runs_nothing() -> None:
    began = time.monotonic()
    result = run("--help")
    assert result.returncode == 0 and time.monotonic() - began < 20
    for option in ("--quick", "--runs", "--no-pin", "--profile", "--max-load", "--nodes", "--rates"):
        assert option in result.stdout
    assert "--echo-node" not in result.stdout  # internal
    assert "CPU pinning" not in result.stdout  # no measurement ran


def test_bad_options_are_one_line() -> None:
    result = run("--runs", "0")
    assert result.returncode == 2 and result.stderr.strip().splitlines()[-1].endswith(
        "error: --runs must be an integer >= 1, got 0"
    )
    assert run("--profile", "wide").returncode == 2


def test_bad_node_and_rate_lists_name_the_option_and_the_choices() -> None:
    nodes = run("--nodes", "events,fast")
    assert nodes.returncode == 2
    assert nodes.stderr.strip().splitlines()[-1].endswith("error: --nodes: 'fast' is not one of echo, events, single")
    rates = run("--rates", "40,100")
    assert rates.returncode == 2 and rates.stderr.strip().splitlines()[-1].endswith(
        "error: --rates: '100' is not one of 40, 1000"
    )
