"""Sources of the live view that need no ROS: an in-process drive, and a recorded log.

`DriveFeed` is a `DriveObserver`: `run_drive(..., observer=DriveFeed(hub))` shows the drive
while it runs. The simulator runs far faster than real time, so the feed paces it to the wall
clock (a person should see the car move as it would): each control tick waits until its
simulator time has come. `read_log` turns a recording into the same items, for the time slider.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any, Protocol

from f110nav.core.limits import MotionLimits
from f110nav.core.navigation import DriveCommand, NavStatus, learned_fields
from f110nav.sim.car import OdometryMsg
from f110nav.view.timeline import Item, StatusView, Timeline


class Sink(Protocol):
    """Where items go (the server's hub)."""

    def publish(self, items: Sequence[Item]) -> None: ...


class DriveFeed:
    """A drive observer that feeds a timeline, paced to the wall clock at `speed` x real time
    (`math.inf`: not paced, as fast as the simulator runs)."""

    def __init__(self, sink: Sink, *, limits: MotionLimits | None, speed: float = 1.0) -> None:
        self._sink = sink
        self._speed = speed
        self._origin: tuple[float, float] | None = None  # (simulator s, wall s) at the first tick
        self.timeline = Timeline(limits=limits, wall_ms=self._wall_ms)

    def _wall_ms(self, sim_time: float) -> float | None:
        if self._origin is None or math.isinf(self._speed):
            return None
        return 1000.0 * (self._origin[1] + (sim_time - self._origin[0]) / self._speed)

    def _pace(self, now: float) -> None:
        if math.isinf(self._speed):
            return
        if self._origin is None:
            self._origin = (now, time.time())
            return
        wait = self._origin[1] + (now - self._origin[0]) / self._speed - time.time()
        if wait > 0.0:
            time.sleep(wait)

    def odometry(self, msg: OdometryMsg) -> None:
        if self._origin is not None:
            self._pace(msg.stamp)  # not shown before it was measured
        self._sink.publish(
            self.timeline.odometry(msg.stamp, *msg.loc, msg.angle, msg.vel[0], received_ms=time.time() * 1000.0)
        )

    def command(self, now: float, command: DriveCommand) -> None:
        self._pace(now)  # the tick happens now on the wall clock: its command, pose and status follow
        self._sink.publish(self.timeline.command(now, command.velocity, command.curvature))

    def true_pose(self, now: float, x: float, y: float, theta: float) -> None:
        self._sink.publish(self.timeline.true_pose(now, x, y, theta))

    def status(self, now: float, status: NavStatus, command: DriveCommand) -> None:
        fields = {**vars(status), **learned_fields(status), "phase": status.phase.value}
        view = StatusView.of_fields({**fields, "command_velocity": command.velocity})
        self._sink.publish(self.timeline.status(now, view))

    def end(self, text: str) -> None:
        self._sink.publish(self.timeline.end(self.timeline.last_time, text))


class Fanout:
    """Several drive observers as one (a recorder and the view)."""

    def __init__(self, *observers: Any) -> None:
        self._observers = [o for o in observers if o is not None]

    def odometry(self, msg: OdometryMsg) -> None:
        for o in self._observers:
            o.odometry(msg)

    def command(self, now: float, command: DriveCommand) -> None:
        for o in self._observers:
            o.command(now, command)

    def true_pose(self, now: float, x: float, y: float, theta: float) -> None:
        for o in self._observers:
            o.true_pose(now, x, y, theta)

    def status(self, now: float, status: NavStatus, command: DriveCommand) -> None:
        for o in self._observers:
            o.status(now, status, command)


class LogError(ValueError):
    """A log the view cannot show; the message names the file and the problem."""


def read_log(path: Path) -> tuple[list[Item], dict[str, str]]:
    """Every item of a recorded drive in the log's order, and a description of it.

    Odometry, commands and goals come from the log reader `replay` and `identify` use
    (`logs.io.read_drive_log`: MCAP, rosbag2, ROS 1 bags, CSV; unclosed MCAP recovered; exact
    values); status and true pose, which only an f110nav recording has, from the bag itself.
    """
    from f110nav.logs.io import LogError as ReadError
    from f110nav.logs.io import read_drive_log
    from f110nav.logs.settings import DriveSettings

    try:
        log = read_drive_log(path)
        settings = DriveSettings.from_metadata(log.metadata, where=str(path))
    except (ReadError, ValueError) as error:
        raise LogError(str(error)) from None
    extra = _statuses_and_poses(path, log.metadata) if path.suffix != ".csv" else []
    limits = None if settings is None else settings.limits
    timeline = Timeline(limits=limits)
    events: list[tuple[float, int, Callable[[], list[Item]]]] = []
    order = 0

    def at(stamp: float, action: Callable[[], list[Item]]) -> None:
        nonlocal order
        events.append((stamp, order, action))
        order += 1

    # The controller's order (goal, odometry, command) with the status and true pose of each tick
    # placed by time after that tick's command.
    last = -math.inf
    for kind, i in log.events:
        if kind == "odom":
            msg = log.odometry[i]
            last = max(last, msg.stamp)
            at(last, _bind(timeline.odometry, msg.stamp, *msg.loc, msg.angle, msg.vel[0]))
        elif kind == "cmd":
            t = float(log.command_time[i])
            last = max(last, t)
            at(last, _bind(timeline.command, t, float(log.command[i]), float(log.curvature[i])))
        else:
            d, c = log.goals[i]
            at(last, _bind(timeline.goal, d, c, last))
    if not log.goals and not any(topic == "status" for topic, _, _ in extra) and log.odometry:
        # A log without goals or statuses (a car's bag, a CSV): one segment from the first
        # odometry, towards the recorded goal or else as far as the odometry went.
        first, final = log.odometry[0], log.odometry[-1]
        goal = settings.goal if settings is not None and settings.goal is not None else None
        if goal is None:
            dx, dy = final.loc[0] - first.loc[0], final.loc[1] - first.loc[1]
            goal = (math.cos(first.angle) * dx + math.sin(first.angle) * dy, 0.0)
        at(-math.inf, lambda: timeline.odometry(first.stamp, *first.loc, first.angle, first.vel[0]))
        at(-math.inf, _bind(timeline.begin, goal[0], goal[1], first.stamp))
    merged = sorted(events + [(t, n + order, action) for n, (t, action) in enumerate(_extra_actions(timeline, extra))])
    items: list[Item] = []
    for _, _, action in merged:
        items += action()
    if items:
        items += timeline.end(timeline.last_time, f"end of {path.name}")
    describe = {"source": f"log {path.name}", "notes": "; ".join((*log.notes, *log.dropped))}
    if settings is not None:
        describe["settings"] = f"{settings.source}: {settings.controller} on {settings.car.name}"
    return items, describe


def _bind(function: Callable[..., list[Item]], *args: Any) -> Callable[[], list[Item]]:
    return lambda: function(*args)


def _extra_actions(
    timeline: Timeline, extra: Iterable[tuple[str, float, Any]]
) -> list[tuple[float, Callable[[], list[Item]]]]:
    """Status and true pose records as timeline calls at their times."""
    out: list[tuple[float, Callable[[], list[Item]]]] = []
    for topic, stamp, value in extra:
        if topic == "status":
            out.append((stamp, _bind(timeline.status, stamp, value)))
        else:
            out.append((stamp, _bind(timeline.true_pose, stamp, *value)))
    return out


def _statuses_and_poses(path: Path, metadata: Mapping[str, str]) -> list[tuple[str, float, Any]]:
    """(/nav/status as StatusView | /sim/true_pose as (x, y, theta), at its stamp minus the
    recording's epoch) from a bag; nothing if it has neither."""
    from rosbags.highlevel import AnyReader

    from f110nav.logs.recorder import typestore

    epoch = float(metadata.get("epoch_s", 0.0))
    out: list[tuple[str, float, Any]] = []
    source = path
    cleanup = None
    if path.is_file() and path.suffix == ".mcap":
        from f110nav.logs.recover import ends_with_magic, recover

        if not ends_with_magic(path):  # a killed recording: what it holds (the reader said so)
            import tempfile

            cleanup = tempfile.TemporaryDirectory(prefix="f110nav-view-")
            source = Path(cleanup.name) / path.name
            recover(path, source)
    try:
        with AnyReader([source], default_typestore=typestore()) as reader:
            wanted = [c for c in reader.connections if c.topic in ("/nav/status", "/sim/true_pose")]
            for connection, _, raw in reader.messages(connections=wanted):
                msg: Any = reader.deserialize(raw, connection.msgtype)
                stamp = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec - epoch
                if connection.topic == "/nav/status":
                    out.append(("status", stamp, StatusView.of_message(msg)))
                else:
                    p, q = msg.pose.position, msg.pose.orientation
                    yaw = math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))
                    out.append(("true", stamp, (float(p.x), float(p.y), yaw)))
    except Exception as error:  # rosbags raises its own types for damaged files
        raise LogError(f"{path}: cannot be read as a bag ({type(error).__name__}: {error})") from None
    finally:
        if cleanup is not None:
            cleanup.cleanup()
    return out
