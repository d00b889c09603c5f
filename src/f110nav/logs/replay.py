"""Replay: run the controller on a log's recorded odometry and compare with what was sent.

The odometry is fed to `Navigation` in stamp order and, at each recorded command time, the
controller is asked what it would command then; it is then told what was really sent, so its
prediction follows the logged car. Open loop: the car in the log did what the recorded commands
made it do, so the comparison shows decisions, not a new drive.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from f110nav.core.navigation import Navigation
from f110nav.logs.io import DriveLog


@dataclass(frozen=True)
class Replay:
    time: NDArray[np.float64]  # s, the recorded command times
    sent: NDArray[np.float64]  # m/s, what the log's controller sent
    would: NDArray[np.float64]  # m/s, what f110nav would have sent
    phases: list[str]
    goal: float  # m

    @property
    def rms_difference(self) -> float:
        return float(np.sqrt(np.mean((self.would - self.sent) ** 2))) if self.time.size else 0.0

    @property
    def max_difference(self) -> float:
        return float(np.max(np.abs(self.would - self.sent))) if self.time.size else 0.0


def logged_travel(log: DriveLog) -> float:
    """Straight-line distance [m] between the first and last odometry poses (the log's move)."""
    first, last = log.odometry[0].loc, log.odometry[-1].loc
    return float(np.hypot(last[0] - first[0], last[1] - first[1]))


def replay(log: DriveLog, nav: Navigation, *, goal: float, curvature: float = 0.0) -> Replay:
    """What `nav` would command at each recorded command time, given the recorded odometry."""
    odometry = sorted(log.odometry, key=lambda m: m.stamp)
    moving = np.flatnonzero(np.abs(log.command) > 1e-9)
    start = float(log.command_time[moving[0]]) if moving.size else float(log.command_time[0])
    j = 0
    goal_set = False
    would, phases = [], []
    for t, sent in zip(log.command_time, log.command, strict=True):
        while j < len(odometry) and odometry[j].stamp <= t:
            nav.update_odometry(**odometry[j].kwargs())
            j += 1
        if not goal_set and t >= start:
            nav.set_goal(goal, curvature)
            goal_set = True
        would.append(nav.run(now=float(t)).velocity)
        phases.append(nav.status.phase.value)
        nav.override_sent(float(sent))  # the logged car got the logged command
    return Replay(log.command_time.copy(), log.command.copy(), np.asarray(would), phases, goal)
