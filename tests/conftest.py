"""Test-wide settings: headless plotting, and loopback-only DDS for any ROS 2 test."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from hypothesis import settings

from f110nav.ros import PROFILE_VARIABLES, configure_environment

os.environ.setdefault("MPLBACKEND", "Agg")
# Every process a test starts inherits these: DDS discovery and traffic stay on loopback, and a
# per-run domain keeps parallel runs on one machine apart. Domains 1-101 only: above 101 the
# domain's RTPS ports lie in Linux's ephemeral range (32768-60999), where any socket the kernel
# numbers may take one by chance (tests/ros/test_network.py once saw a sender socket on one).
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 97))
# Local mode (Fast DDS bound to 127.0.0.1, f110nav's profile) for this process and all it starts,
# whatever the shell had.
for variable in ("F110NAV_NETWORK", *PROFILE_VARIABLES):
    os.environ.pop(variable, None)
configure_environment(network=False)

# No unit test is timed (speed lives in benchmarks/): a loaded machine may take its time. The
# random cases are the same in every run (a fixed seed, as Ruckig's randomized tests use), so a
# run's verdict is the code's, not the draw's; F110NAV_EXPLORE=1 draws new ones (a failure
# prints the case to add as an explicit regression).
settings.register_profile("f110nav", deadline=None, derandomize=os.environ.get("F110NAV_EXPLORE") != "1")
settings.load_profile("f110nav")

# scripts/test.sh runs the suite on two xdist workers: one gets every test whose timing is part
# of what it tests (the DDS graph, the browser, the 2 s refusal bound, the benchmark CLI's), the
# other everything else at the lowest CPU priority (nice 19, inherited by what its tests start),
# so it mostly takes the CPU the first leaves idle (SCHED_IDLE starved it: 10 min instead of 5).
# Each worker has a DDS domain of its own.
_TIMED = ("ros", "view", "test_bad_inputs.py", "test_benchmark_cli.py")
_HERE = Path(__file__).parent
_WORKER = os.environ.get("PYTEST_XDIST_WORKER")
if _WORKER is not None:
    _domain = int(os.environ["ROS_DOMAIN_ID"]) + 1 + int(_WORKER.removeprefix("gw"))
    os.environ["ROS_DOMAIN_ID"] = str(1 + (_domain - 1) % 101)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        timed = Path(item.path).relative_to(_HERE).parts[0] in _TIMED
        item.add_marker(pytest.mark.xdist_group("dds" if timed else "cpu"))


def pytest_runtest_setup(item: pytest.Item) -> None:
    group = item.get_closest_marker("xdist_group")
    if _WORKER is None or group is None or group.args[0] != "cpu" or os.nice(0) == 19:
        return
    os.nice(19 - os.nice(0))
