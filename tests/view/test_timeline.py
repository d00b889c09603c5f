"""The view's timeline: what a page is sent for simulated drives (no server, no browser)."""

from __future__ import annotations

import math
import subprocess
import sys
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import pytest

from f110nav import MotionLimits
from f110nav.core.profile import optimal_time
from f110nav.sim import load_car, navigation_for, run_drive
from f110nav.sim.closed_loop import run_goals
from f110nav.view.sources import DriveFeed, read_log
from f110nav.view.timeline import Item, StatusView, Timeline

LIMITS = MotionLimits(max_speed=1.0, max_accel=4.0, max_decel=4.0)


class Collect:
    def __init__(self) -> None:
        self.items: list[Item] = []

    def publish(self, items: Sequence[Item]) -> None:
        self.items.extend(items)

    def kind(self, k: str, goal: int | None = None) -> list[Item]:
        return [i for i in self.items if i["k"] == k and (goal is None or i.get("g") == goal)]


class PoseTap(DriveFeed):
    """The feed, plus every true pose the simulator reported (what the test compares with)."""

    def __init__(self, sink: Collect) -> None:
        super().__init__(sink, limits=LIMITS, speed=math.inf)
        self.poses: list[tuple[float, float, float, float]] = []

    def true_pose(self, now: float, x: float, y: float, theta: float) -> None:
        self.poses.append((now, x, y, theta))
        super().true_pose(now, x, y, theta)


def test_two_goals_make_a_history_whose_paths_end_at_the_true_pose() -> None:
    car = load_car("ut-automata-exact")  # float64 poses: the comparison can be exact
    sink = Collect()
    feed = PoseTap(sink)
    nav = navigation_for(car, LIMITS, 20.0)
    goals = [(1.5, 0.0), (-1.0, 0.5)]
    results = run_goals(nav, car, goals=goals, limits=LIMITS, control_rate=20.0, observer=feed, seed=3)
    assert [(g["d"], g["c"]) for g in sink.kind("goal")] == goals
    for index, ((distance, _), result) in enumerate(zip(goals, results, strict=True)):
        goal = sink.kind("goal", index)[0]
        assert goal["profile"]["T_star"] == pytest.approx(optimal_time(distance, LIMITS))
        assert goal["arc"]["x"][0] == 0.0 and len(goal["arc"]["x"]) > 50
        done = [e for e in sink.kind("event", index) if e["text"].startswith("goal reached")]
        assert len(done) == 1, sink.kind("event", index)
        # Progress along the arc of the last true point is the drive's true travel.
        last = sink.kind("true", index)[-1]
        assert last["p"] == pytest.approx(distance - result.final_error_m, abs=1e-9)
        assert sink.kind("status", index)[-1]["done"]
    # The newest true point is the car's last pose, in world and (by the arc) in the goal frame.
    final = sink.kind("true")[-1]
    _, x, y, theta = feed.poses[-1]
    assert (final["X"], final["Y"], final["th"]) == (x, y, theta)
    k = goals[-1][1]
    assert final["x"] == pytest.approx(math.sin(k * final["p"]) / k, abs=1e-9)
    assert final["y"] == pytest.approx((1 - math.cos(k * final["p"])) / k, abs=1e-9)


def test_fast_odometry_is_thinned_and_a_car_at_rest_is_shown_once_a_second() -> None:
    timeline = Timeline(limits=LIMITS)
    timeline.odometry(0.0, 0.0, 0.0, 0.0, 0.0)
    timeline.status(0.0, _status("accelerate", goal=1.0))
    shown = []
    for i in range(1, 1001):  # 1 s at 1 kHz, moving at 1 m/s
        shown += timeline.odometry(i * 1e-3, i * 1e-3, 0.0, 0.0, 1.0)
    assert 95 <= len(shown) <= 101  # one per 10 ms
    still = []
    for i in range(1001, 4001):  # 3 s at rest
        still += timeline.odometry(i * 1e-3, 1.0, 0.0, 0.0, 0.0)
    assert 3 <= len(still) <= 5
    assert still[0]["x"] == 1.0  # the stop itself is shown at once
    statuses = [timeline.status(1.0 + i * 0.05, _status("done", goal=1.0, done=True)) for i in range(60)]
    assert 3 <= sum(len(s) for s in statuses) <= 7  # 3 s of an unchanged status at rest (+ its event)


def test_stale_odometry_jumps_and_learning_become_events() -> None:
    base = load_car("ut-automata")
    car = replace(base, faults=replace(base.faults, stall_time=0.4, stall_duration=0.5, jump_time=1.2, jump_x=0.5))
    sink = Collect()
    nav = navigation_for(car, LIMITS, 20.0)
    run_drive(nav, car, distance=3.0, limits=LIMITS, control_rate=20.0, observer=DriveFeed(sink, limits=LIMITS,
              speed=math.inf))  # fmt: skip
    texts = [e["text"] for e in sink.kind("event")]
    assert any(t.startswith("stale") for t in texts), texts
    assert "odometry is fresh again" in texts
    assert any(t.startswith("odometry jump: re-anchored") for t in texts), texts
    assert any(t.startswith("goal reached") for t in texts), texts
    warn = [e for e in sink.kind("event") if e["level"] == "warn"]
    assert warn and all(e["g"] == 0 for e in warn)


def test_a_goal_message_starts_a_new_segment_even_for_the_same_distance() -> None:
    timeline = Timeline(limits=LIMITS)
    timeline.odometry(0.0, 0.0, 0.0, 0.0, 0.0)
    assert timeline.status(0.0, _status("no_odometry", goal=0.0)) and not timeline.goal(1.0, 0.0, 0.0)
    first = timeline.status(0.05, _status("accelerate", goal=1.0))
    assert [i["g"] for i in first if i["k"] == "goal"] == [0]
    timeline.status(2.0, _status("done", goal=1.0, done=True))
    assert not [i for i in timeline.status(2.5, _status("done", goal=1.0, done=True)) if i["k"] == "goal"]
    timeline.goal(1.0, 0.0, 3.0)  # the same goal again: a second drive
    again = timeline.status(3.05, _status("accelerate", goal=1.0))
    assert [i["g"] for i in again if i["k"] == "goal"] == [1]


def test_limits_learned_later_give_the_goal_under_way_its_profile() -> None:
    timeline = Timeline()
    timeline.odometry(0.0, 0.0, 0.0, 0.0, 0.0)
    (goal, *_) = timeline.status(0.0, _status("accelerate", goal=2.0))
    assert goal["k"] == "goal" and "profile" not in goal
    items = timeline.set_limits(LIMITS, 0.5)
    assert [i["k"] for i in items] == ["limits", "profile"]
    assert items[1]["T_star"] == pytest.approx(optimal_time(2.0, LIMITS))
    assert timeline.set_limits(LIMITS, 0.6) == []


def test_the_core_and_the_cli_import_without_the_view_extra() -> None:
    code = (
        "import sys; sys.modules['aiohttp'] = None\n"
        "import f110nav, f110nav.cli, f110nav.view.timeline, f110nav.view.sources, f110nav.view.app\n"
        "from f110nav.view.app import MissingExtraError, require\n"
        "try:\n    require()\nexcept MissingExtraError as e:\n    print(e)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "needs aiohttp: pip install 'f110nav[view]'"


def _status(phase: str, *, goal: float, done: bool = False) -> StatusView:
    return StatusView(phase, "", goal, 0.0, 0.0, 0.0, 0.0, goal, 0.0, done, 0)


def test_a_log_without_goals_or_status_is_shown_as_one_drive(tmp_path: Path) -> None:
    """A car's log has odometry and commands only: one segment, as far as the odometry went."""
    from f110nav.logs.io import CsvLogger

    car = load_car("ut-automata-exact")
    path = tmp_path / "car.csv"
    with CsvLogger(path) as log:
        result = run_drive(navigation_for(car, LIMITS, 20.0), car, distance=1.0, limits=LIMITS, control_rate=20.0,
                           observer=log)  # fmt: skip
    items, describe = read_log(path)
    goals = [i for i in items if i["k"] == "goal"]
    assert len(goals) == 1 and goals[0]["d"] == pytest.approx(1.0 - result.odometry_error_m, abs=1e-3)
    odometry = [i for i in items if i["k"] == "odom"]
    assert len(odometry) > 40 and odometry[-1]["x"] == pytest.approx(goals[0]["d"], abs=1e-9)
    assert items[-1]["k"] == "end" and describe["source"] == "log car.csv"
