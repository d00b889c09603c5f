"""Replay: run the controller on a log's recorded odometry and compare with what was sent.

Everything the log holds is given to `Navigation` in the log's order, as the drive gave it:
goals, odometry (duplicated, out-of-order and outlying messages included: the controller
rejects those itself, and they are counted) and, at each recorded command, `run` at the
command's time; the controller is then told what was really sent, so its prediction follows
the logged car. On an f110nav recording with the same settings the commands come out
bit-identical; on another controller's log the comparison shows decisions, not a new drive.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from f110nav.core.navigation import Navigation
from f110nav.logs.io import DriveLog, Event


@dataclass(frozen=True)
class Replay:
    time: NDArray[np.float64]  # s, the recorded command times
    sent: NDArray[np.float64]  # m/s, what the log's controller sent
    would: NDArray[np.float64]  # m/s, what f110nav would have sent
    phases: list[str]
    goals: tuple[tuple[float, float], ...]  # (m, 1/m) as given to the controller, in order
    rejected_odometry: int  # messages the controller refused (duplicated, out of order, outliers)

    @property
    def goal(self) -> float:
        return self.goals[0][0] if self.goals else 0.0

    @property
    def identical(self) -> int:
        """Commands equal to the sent ones, bit for bit."""
        return int(np.sum(self.would == self.sent))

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


def replay(log: DriveLog, nav: Navigation, *, goal: tuple[float, float] | None = None) -> Replay:
    """What `nav` would command at each recorded command, given the log's goals and odometry.

    `goal` (distance m, curvature 1/m) replaces the log's first goal; a log without goals gets
    it just before the odometry of the first tick that sent a non-zero command.
    """
    goals, events = list(log.goals), list(log.events)
    if goal is not None and goals:
        goals[0] = goal
    elif goal is not None:
        goals, events = [goal], _with_goal_before_first_move(log, events)
    would, phases = [], []
    rejected = 0
    for kind, i in events:
        if kind == "goal":
            nav.set_goal(*goals[i])
        elif kind == "odom":
            rejected += not nav.update_odometry(**log.odometry[i].kwargs())
        else:
            would.append(nav.run(now=float(log.command_time[i])).velocity)
            phases.append(nav.status.phase.value)
            nav.override_sent(float(log.command[i]))  # the logged car got the logged command
    sent = [log.command[i] for kind, i in events if kind == "cmd"]
    times = [log.command_time[i] for kind, i in events if kind == "cmd"]
    return Replay(np.asarray(times), np.asarray(sent), np.asarray(would), phases, tuple(goals), rejected)


def _with_goal_before_first_move(log: DriveLog, events: list[Event]) -> list[Event]:
    """`events` with goal 0 where a drive would have set it: after the command before the first
    non-zero one (so before that tick's odometry)."""
    moving = [n for n, (kind, i) in enumerate(events) if kind == "cmd" and abs(log.command[i]) > 1e-9]
    first = moving[0] if moving else next(n for n, (kind, _) in enumerate(events) if kind == "cmd")
    before = [n for n in range(first) if events[n][0] == "cmd"]
    at = before[-1] + 1 if before else 0
    return [*events[:at], ("goal", 0), *events[at:]]
