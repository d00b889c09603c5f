"""What the live view shows, as a stream of small JSON-able items: pure, no server, no clock.

Every source (an in-process drive, a ROS 2 graph, a recorded log) feeds the same `Timeline`
with odometry, commands, true poses, statuses and goals in its own time [s]; the timeline cuts
them into goals (a new goal starts a new segment of the history), puts paths into the goal's
frame (x along the heading at the goal, y to the left, where the planned arc starts), measures
progress along the arc (`core.arc`), attaches the time-optimal profile when the limits are
known, derives the events a person wants pointed out (stale, rejected odometry, re-anchors,
limit cycle, learned model, goal reached) and thins fast streams so a page keeps up (a 1 kHz
odometry stream becomes at most one point per `odom_interval`; a car at rest one a second).

Items (`k` is the kind; `T` the source time [s]; `g` the goal's index, `t` the time since it):

- `goal`: d [m], c [1/m], the planned arc and, with limits, the T* profile;
- `odom`: x, y [m] in the goal frame, v [m/s], w (the stamp as wall time [ms], if known),
  r (when it reached the view, wall ms);
- `true`: x, y (goal frame), p (arc progress [m]), v, and X, Y, th (the world pose);
- `cmd`: v [m/s], c [1/m]; `status`: the controller's status fields; `event`: level, text;
- `limits`: the limits (once known or changed); `end`: text (the source finished).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from f110nav.core.arc import ArcTracker, arc_step
from f110nav.core.limits import MotionLimits
from f110nav.core.profile import optimal_profile, optimal_time

Item = dict[str, Any]

#: At rest (nothing moved by more than this [m]), a stream is shown once a second only.
_STILL_M = 1e-6
_STILL_INTERVAL_S = 1.0
#: Points of the planned arc and of the T* profile sent with a goal.
_ARC_POINTS = 101
_PROFILE_POINTS = 201
#: Goals kept in the history (older ones are dropped whole).
MAX_GOALS = 100


@dataclass(frozen=True)
class StatusView:
    """The controller's status as the page shows it (the NavStatus message's fields)."""

    phase: str
    reason: str
    goal: float
    curvature: float
    measured_position: float
    predicted_position: float
    predicted_speed: float
    distance_to_go: float
    command_velocity: float
    done: bool
    rejected_odometry: int
    odometry_position: float = 0.0
    jumps: int = 0
    learned: str = ""
    learned_dead_time: float = math.nan
    learned_active: bool = False

    @classmethod
    def of_message(cls, msg: Any) -> StatusView:
        """From a NavStatus message (rclpy's, or rosbags' from a log): same field names."""
        return cls(**{name: getattr(msg, name) for name in cls.__dataclass_fields__ if hasattr(msg, name)})

    @classmethod
    def of_fields(cls, fields: Mapping[str, Any]) -> StatusView:
        return cls(**{name: fields[name] for name in cls.__dataclass_fields__ if name in fields})


def _finite(value: float) -> float | None:
    """JSON has no NaN: unknown numbers go out as null."""
    return float(value) if math.isfinite(value) else None


class _Thinning:
    """Keep a sample if `interval` [s] passed since the last kept one (at rest: a second)."""

    def __init__(self, interval: float) -> None:
        self.interval = interval
        self.last_t = -math.inf
        self.last_xy = (math.inf, math.inf)

    def keep(self, t: float, x: float, y: float) -> bool:
        still = abs(x - self.last_xy[0]) < _STILL_M and abs(y - self.last_xy[1]) < _STILL_M
        if t - self.last_t < (_STILL_INTERVAL_S if still else self.interval) and t >= self.last_t:
            return False
        self.last_t, self.last_xy = t, (x, y)
        return True

    def reset(self) -> None:
        self.last_t, self.last_xy = -math.inf, (math.inf, math.inf)


class _Frame:
    """A goal's frame: poses relative to the pose at the goal, and progress along its arc."""

    def __init__(self, x: float, y: float, theta: float, curvature: float) -> None:
        self.x0, self.y0, self.c, self.s = x, y, math.cos(theta), math.sin(theta)
        self.arc = ArcTracker(x, y, theta, curvature)

    def local(self, x: float, y: float) -> tuple[float, float]:
        dx, dy = x - self.x0, y - self.y0
        return self.c * dx + self.s * dy, -self.s * dx + self.c * dy


@dataclass
class _Goal:
    index: int
    start: float  # source time [s]
    distance: float
    curvature: float
    odom_frame: _Frame | None
    true_frame: _Frame | None
    true_last: tuple[float, float] | None = None  # (t, progress) of the last true sample shown


class Timeline:
    """Turns a source's messages into view items (see the module docstring); not thread-safe.

    `wall_ms(T)`: the wall-clock time [ms since the epoch] of source time T, if the source's
    clock is the wall clock (or paced to it); the page measures odometry-to-screen latency from it.
    """

    def __init__(
        self,
        *,
        limits: MotionLimits | None = None,
        wall_ms: Callable[[float], float | None] | None = None,
        odom_interval: float = 0.01,
        pose_interval: float = 0.02,
    ) -> None:
        self.limits = limits
        self._wall_ms = wall_ms or (lambda _t: None)
        self._odom = _Thinning(odom_interval)
        self._pose = _Thinning(pose_interval)
        self._status_last: tuple[float, StatusView] | None = None
        self._status_shown: StatusView | None = None
        self._goal: _Goal | None = None
        self._pending: tuple[float, float] | None = None  # a goal message not yet in a status
        self._odom_pose: tuple[float, float, float] | None = None  # newest, source frame
        self._true_pose: tuple[float, float, float] | None = None
        self._shown_at = -math.inf
        self._status_interval = odom_interval
        self.last_time = -math.inf

    # -- inputs ----------------------------------------------------------------------------
    def set_limits(self, limits: MotionLimits | None, time: float) -> list[Item]:
        if limits == self.limits:
            return []
        self.limits = limits
        time = time if math.isfinite(time) else 0.0
        items: list[Item] = [{"k": "limits", "T": time, **({} if limits is None else _limits(limits))}]
        if self._goal is not None and limits is not None:  # the goal under way gets its T* now
            items.append({"k": "profile", "T": time, "g": self._goal.index, **_profile(self._goal.distance, limits)})
        return items

    def goal(self, distance: float, curvature: float, time: float) -> list[Item]:
        """A goal was sent (`/nav/goal`): its segment starts with the first status showing it."""
        self._pending = (float(distance), float(curvature))
        return []

    def begin(self, distance: float, curvature: float, time: float) -> list[Item]:
        """Start a goal's segment now, for a source that has no status to show it (a car's bag)."""
        return self._start_goal(time, float(distance), float(curvature))

    def odometry(
        self, time: float, x: float, y: float, theta: float, speed: float, *, received_ms: float | None = None
    ) -> list[Item]:
        self._odom_pose = (x, y, theta)
        self._seen(time)
        goal = self._goal
        if goal is None or goal.odom_frame is None or not self._odom.keep(time, x, y):
            return []
        lx, ly = goal.odom_frame.local(x, y)
        wall = self._wall_ms(time)
        return [
            {"k": "odom", "T": time, "g": goal.index, "t": time - goal.start, "x": lx, "y": ly, "v": speed,
             "w": wall, "r": received_ms}
        ]  # fmt: skip

    def true_pose(self, time: float, x: float, y: float, theta: float) -> list[Item]:
        self._true_pose = (x, y, theta)
        self._seen(time)
        goal = self._goal
        if goal is None or goal.true_frame is None or not self._pose.keep(time, x, y):
            return []
        lx, ly = goal.true_frame.local(x, y)
        progress = goal.true_frame.arc.progress(x, y)
        t = time - goal.start
        speed = None
        if goal.true_last is not None and t > goal.true_last[0]:
            speed = (progress - goal.true_last[1]) / (t - goal.true_last[0])
        goal.true_last = (t, progress)
        return [
            {"k": "true", "T": time, "g": goal.index, "t": t, "x": lx, "y": ly, "p": progress, "v": speed,
             "X": x, "Y": y, "th": theta}
        ]  # fmt: skip

    def command(self, time: float, velocity: float, curvature: float) -> list[Item]:
        self._seen(time)
        goal = self._goal
        if goal is None:
            return []
        return [{"k": "cmd", "T": time, "g": goal.index, "t": time - goal.start, "v": velocity, "c": curvature}]

    def status(self, time: float, status: StatusView) -> list[Item]:
        self._seen(time)
        items: list[Item] = []
        target = (float(status.goal), float(status.curvature))
        goal = self._goal
        current = None if goal is None else (goal.distance, goal.curvature)
        no_goal = target == (0.0, 0.0) and status.phase in ("idle", "no_odometry", "stale")
        if not no_goal and status.phase != "idle" and (target == self._pending or target != current):
            items += self._start_goal(time, *target)
            goal = self._goal
        if target == self._pending:
            self._pending = None
        previous = self._status_shown
        self._status_last = (time, status)
        events = self._events(time, previous, status)
        if previous is not None and not events and not items and previous.phase == status.phase:
            # Thinned like the streams: at rest (nothing changes) once a second.
            still = _same_state(previous, status)
            if time - self._shown_at < (_STILL_INTERVAL_S if still else self._status_interval):
                return []
        self._status_shown, self._shown_at = status, time
        return [*items, *events, self._status_item(time, status)]

    def end(self, time: float, text: str) -> list[Item]:
        items = []
        if self._status_last is not None and self._status_last[1] is not self._status_shown:
            items.append(self._status_item(*self._status_last))
        return [*items, {"k": "end", "T": time, "text": text}]

    # -- internals -------------------------------------------------------------------------
    def _seen(self, time: float) -> None:
        self.last_time = max(self.last_time, time)

    def _start_goal(self, time: float, distance: float, curvature: float) -> list[Item]:
        index = 0 if self._goal is None else self._goal.index + 1
        odom = None if self._odom_pose is None else _Frame(*self._odom_pose, curvature)
        true = None if self._true_pose is None else _Frame(*self._true_pose, curvature)
        self._goal = _Goal(index, time, distance, curvature, odom, true)
        self._odom.reset()
        self._pose.reset()
        item: Item = {"k": "goal", "T": time, "g": index, "t": 0.0, "d": distance, "c": curvature}
        item["arc"] = _arc(distance, curvature)
        if self.limits is not None:
            item["profile"] = _profile(distance, self.limits)
        items = [item]
        if true is not None:  # the car where the goal begins: the first point of its true path
            items += self.true_pose(time, *(self._true_pose or (0.0, 0.0, 0.0)))
        return items

    def _status_item(self, time: float, status: StatusView) -> Item:
        goal = self._goal
        fields = {k: (_finite(v) if isinstance(v, float) else v) for k, v in asdict(status).items()}
        return {"k": "status", "T": time, "g": -1 if goal is None else goal.index,
                "t": 0.0 if goal is None else time - goal.start, **fields}  # fmt: skip

    def _events(self, time: float, before: StatusView | None, now: StatusView) -> list[Item]:
        """What changed that a person should be told, as event items."""
        goal = self._goal
        out: list[Item] = []

        def event(level: str, text: str) -> None:
            out.append({"k": "event", "T": time, "g": -1 if goal is None else goal.index,
                        "t": 0.0 if goal is None else time - goal.start, "level": level, "text": text})  # fmt: skip

        was = before.phase if before is not None else ""
        if now.phase in ("stale", "no_odometry") and was != now.phase and now.phase != "idle":
            if goal is not None:
                event("warn", f"{now.phase.replace('_', ' ')}: {now.reason or 'commanding 0'}")
        elif was in ("stale", "no_odometry") and now.phase not in ("stale", "no_odometry", "idle"):
            event("info", "odometry is fresh again")
        if before is not None and now.rejected_odometry > before.rejected_odometry:
            n = now.rejected_odometry - before.rejected_odometry
            event("warn", f"{n} odometry message{'s' if n > 1 else ''} rejected ({now.rejected_odometry} so far)")
        if before is not None and now.jumps > before.jumps:
            event("warn", f"odometry jump: re-anchored ({now.jumps} so far)")
        if now.phase == "correct" and was != "correct":
            event("warn", "limit cycle: correcting open loop from rest")
        if now.learned_active and not (before is not None and before.learned_active):
            event("info", f"learned model in use: {now.learned}")
        if now.done and not (before is not None and before.done) and goal is not None:
            event("ok", f"goal reached: {goal.distance:+.3f} m")
        return out


def _same_state(a: StatusView, b: StatusView) -> bool:
    """Equal field by field (NaN equal to NaN: an unknown that stays unknown)."""
    return all(
        x == y or (isinstance(x, float) and isinstance(y, float) and math.isnan(x) and math.isnan(y))
        for x, y in zip(asdict(a).values(), asdict(b).values(), strict=True)
    )


def _limits(limits: MotionLimits) -> dict[str, float | None]:
    return {
        "max_speed": limits.max_speed,
        "max_accel": limits.max_accel,
        "max_decel": limits.max_decel,
        "max_curvature": _finite(limits.max_curvature),
    }


def _arc(distance: float, curvature: float) -> dict[str, list[float]]:
    """The planned path in the goal frame: the arc from the start to the goal."""
    xs, ys = [], []
    for s in np.linspace(0.0, distance, _ARC_POINTS):
        dx, dy, _ = arc_step(curvature, float(s))
        xs.append(dx)
        ys.append(dy)
    return {"x": xs, "y": ys}


def _profile(distance: float, limits: MotionLimits) -> dict[str, Any]:
    """The time-optimal rest-to-rest profile (position and speed against time since the goal)."""
    t_star = optimal_time(distance, limits)
    times = np.linspace(0.0, t_star, _PROFILE_POINTS)
    position, speed = optimal_profile(times, distance, limits)
    return {"T_star": t_star, "t": times.tolist(), "p": position.tolist(), "v": speed.tolist(), **_limits(limits)}
