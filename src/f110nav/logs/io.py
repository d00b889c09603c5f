"""Read what identification and replay need from logs: MCAP / rosbag2 / ROS 1 bags and CSV.

No ROS install needed: rosbags reads every bag format (ROS 1 .bag, ROS 2 sqlite3 and MCAP
directories, single .mcap files). A single .mcap file that was never closed (a killed
recording) is recovered on the fly (`logs.recover`), with a note saying how much was read.

Messages are kept in the order the log holds them (for f110nav's recordings: the order the
controller got them), with the goals the log shows (/nav/goal, else changes of /nav/status) and,
from f110nav's recordings, the exact float64 times and headings (`/f110nav/exact`).

Non-finite values are never passed on: a message with a NaN or inf field is left out and
counted, with the first offending time, in `DriveLog.dropped`.

CSV logs come in two forms (see README, "Logs, replay and identifying a car"):

- command and odometry times apart: `t_cmd, cmd_velocity[, cmd_curvature], t_odom, odom_x,
  odom_y, odom_theta, odom_speed`. A row holds a command (t_cmd = when it was sent), an odometry
  message (t_odom = its stamp: when it was measured), or both; the other cells stay empty.
- one shared time: `t, cmd_velocity, odom_x, odom_y, odom_theta, odom_speed`, a command on
  every odometry row. Still read, but each command then carries its odometry row's time: a
  change shows up to one odometry period late, and identification finds up to that much less
  dead time.

Problems come back as one LogError naming the file (and line) and what is wrong.
"""

from __future__ import annotations

import csv
import math
import tempfile
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from types import TracebackType
from typing import IO, Any

import numpy as np
from numpy.typing import NDArray

from f110nav.core.navigation import DriveCommand, NavStatus
from f110nav.logs.identify import SpeedLog
from f110nav.sim.car import OdometryMsg

CSV_COLUMNS = ("t_cmd", "cmd_velocity", "t_odom", "odom_x", "odom_y", "odom_theta", "odom_speed")
CSV_OPTIONAL_COLUMNS = ("cmd_curvature",)
CSV_SHARED_TIME_COLUMNS = ("t", "cmd_velocity", "odom_x", "odom_y", "odom_theta", "odom_speed")
ODOM_TOPIC = "/odom"
COMMAND_TOPICS = ("/ackermann_curvature_drive", "/drive")
GOAL_TOPIC = "/nav/goal"
STATUS_TOPIC = "/nav/status"
#: An exact value belongs to the message before it if both agree to this [s].
_EXACT_AGREES_S = 1e-6

#: One thing the controller got: ("odom" | "cmd" | "goal", index into that list).
Event = tuple[str, int]


class LogError(ValueError):
    """A log that cannot be read as asked; the message names the file and the problem."""


@dataclass(frozen=True)
class DriveLog:
    """A recorded drive: the commands as sent, the odometry as received, the goals given.

    `events` is the order the controller got them in (empty: by time, odometry first at equal
    times). `metadata`: the recording's settings (`DriveRecorder`), if any. `dropped`: messages
    left out as non-finite; `notes`: anything else a reader of the result should know.
    """

    command_time: NDArray[np.float64]  # s
    command: NDArray[np.float64]  # m/s
    curvature: NDArray[np.float64]  # 1/m
    odometry: list[OdometryMsg]
    events: tuple[Event, ...] = ()
    goals: tuple[tuple[float, float], ...] = ()  # (distance m, curvature 1/m)
    goal_source: str = ""  # where the goals come from: GOAL_TOPIC, STATUS_TOPIC or ""
    metadata: Mapping[str, str] = field(default_factory=dict)
    dropped: tuple[str, ...] = ()
    notes: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if not self.events:
            object.__setattr__(self, "events", _by_time(self.odometry, self.command_time))

    def speed_log(self) -> SpeedLog:
        """Commands and odometry for identification: odometry in arrival order, without the
        duplicated and out-of-order messages a controller rejects (`unordered_odometry`)."""
        kept = self._ordered_odometry()
        return SpeedLog(
            self.command_time,
            self.command,
            np.array([m.stamp for m in kept]),
            np.array([m.vel[0] for m in kept]),
            np.array([m.loc for m in kept]).reshape(-1, 2),
            np.array([m.angle for m in kept]),
        )

    @property
    def unordered_odometry(self) -> int:
        """Odometry messages whose stamp is not newer than every stamp before them."""
        return len(self.odometry) - len(self._ordered_odometry())

    def _ordered_odometry(self) -> list[OdometryMsg]:
        kept: list[OdometryMsg] = []
        for msg in self.odometry:
            if not kept or msg.stamp > kept[-1].stamp:
                kept.append(msg)
        return kept


class CsvLogger:
    """Write the two-time CSV as things happen: a row per command (t_cmd: when it was sent) and
    a row per odometry message (t_odom: its stamp). A `DriveObserver`, or call it from any loop."""

    def __init__(self, path: Path | str) -> None:
        self.path = Path(path)
        self._file: IO[str] = self.path.open("w", encoding="utf-8", newline="")
        self._file.write(",".join(CSV_COLUMNS) + ",cmd_curvature\n")

    def __enter__(self) -> CsvLogger:
        return self

    def __exit__(
        self, kind: type[BaseException] | None, error: BaseException | None, trace: TracebackType | None
    ) -> None:
        self.close()

    def odometry(self, msg: OdometryMsg) -> None:
        x, y = msg.loc
        self._row("", "", msg.stamp, x, y, msg.angle, msg.vel[0], "")

    def command(self, now: float, command: DriveCommand) -> None:
        self._row(now, command.velocity, "", "", "", "", "", command.curvature)

    def true_pose(self, now: float, x: float, y: float, theta: float) -> None:
        """Not part of the log (a real car has no true pose)."""

    def status(self, now: float, status: NavStatus, command: DriveCommand) -> None:
        """Not part of the log."""

    def close(self) -> None:
        self._file.close()

    def _row(self, *cells: float | str) -> None:
        self._file.write(",".join(c if isinstance(c, str) else repr(float(c)) for c in cells) + "\n")


def read_speed_log(path: Path | str) -> SpeedLog:
    """Commands and odometry speeds from a bag or a CSV file."""
    return read_drive_log(path).speed_log()


def read_drive_log(path: Path | str) -> DriveLog:
    """Commands, full odometry and goals from a bag or a CSV file."""
    path = Path(path)
    if not path.exists():
        raise LogError(f"{path}: no such file")
    if path.suffix == ".csv":
        return _read_csv(path)
    if path.is_file() and path.suffix == ".mcap":
        from f110nav.logs.recover import RecoveryError, ends_with_magic, recover

        if not ends_with_magic(path):
            with tempfile.TemporaryDirectory(prefix="f110nav-recover-") as folder:
                fixed = Path(folder) / path.name
                try:
                    found = recover(path, fixed)
                except RecoveryError as error:
                    raise LogError(str(error)) from None
                log = _read_bag(fixed, shown_as=path)
            note = found.describe(path) + f"; `f110nav logs recover {path} FIXED.mcap` writes a closed copy"
            return _with_notes(log, [note])
    return _read_bag(path)


def read_metadata(path: Path) -> dict[str, str]:
    """The `DriveRecorder` metadata record of a single .mcap file ({} if none)."""
    from mcap.reader import make_reader

    from f110nav.logs.recorder import METADATA_NAME

    if not (path.is_file() and path.suffix == ".mcap"):
        return {}
    with path.open("rb") as f:
        for record in make_reader(f).iter_metadata():
            if record.name == METADATA_NAME:
                return dict(record.metadata)
    return {}


# -- CSV ------------------------------------------------------------------------------------
class _Dropped:
    """Counts of messages left out as non-finite: which fields, and the first place."""

    def __init__(self, kind: str) -> None:
        self.kind = kind
        self.fields: dict[str, int] = {}
        self.count = 0
        self.first = ""

    def check(self, values: Mapping[str, float], where: str) -> bool:
        """True if every value is finite; else count the message (and remember the first)."""
        bad = [name for name, value in values.items() if not math.isfinite(value)]
        if not bad:
            return True
        self.count += 1
        for name in bad:
            self.fields[name] = self.fields.get(name, 0) + 1
        if not self.first:
            self.first = where
        return False

    def describe(self) -> list[str]:
        if not self.count:
            return []
        fields = ", ".join(f"{name} x{n}" for name, n in self.fields.items())
        plural = "s" if self.count > 1 else ""
        return [
            f"{self.count} {self.kind} message{plural} with non-finite values left out ({fields}; first {self.first})"
        ]


def _cell(path: Path, line: int, name: str, text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise LogError(f"{path}, line {line}, column {name}: not a number ({text!r})") from None


def _read_csv(path: Path) -> DriveLog:
    try:
        text = path.read_text(encoding="utf-8-sig")  # a byte-order mark is not part of the first name
    except (OSError, UnicodeDecodeError) as error:
        raise LogError(f"{path}: cannot be read as UTF-8 text ({error})") from None
    reader = csv.reader(text.splitlines())
    header = [name.strip() for name in next(reader, [])]
    columns: tuple[str, ...] = CSV_COLUMNS
    shared = False
    if "t_cmd" in header or "t_odom" in header:
        pass
    elif "t" in header:
        columns, shared = CSV_SHARED_TIME_COLUMNS, True
    else:
        raise LogError(
            f"{path}: not a log CSV: the header needs {', '.join(CSV_COLUMNS)} "
            f"(or the one-time form {', '.join(CSV_SHARED_TIME_COLUMNS)}); it has {', '.join(header) or 'nothing'}"
        )
    missing = [c for c in columns if c not in header]
    if missing:
        raise LogError(f"{path}: missing CSV column(s) {', '.join(missing)} (need {', '.join(columns)})")
    index = {name: header.index(name) for name in (*columns, *CSV_OPTIONAL_COLUMNS) if name in header}
    odom_names = ("t_odom" if not shared else "t", "odom_x", "odom_y", "odom_theta", "odom_speed")
    cmd_names = ("t_cmd" if not shared else "t", "cmd_velocity", *(c for c in CSV_OPTIONAL_COLUMNS if c in index))
    commands: list[tuple[float, float, float]] = []
    odometry: list[OdometryMsg] = []
    events: list[Event] = []
    bad_odom, bad_cmd = _Dropped("odometry"), _Dropped("command")
    for row in reader:
        line = reader.line_num
        if not any(cell.strip() for cell in row):
            continue
        if len(row) != len(header):
            raise LogError(f"{path}, line {line}: {len(row)} fields, but the header has {len(header)}")
        cells = {name: row[i].strip() for name, i in index.items()}
        odom = _part(path, line, cells, odom_names)
        cmd = _part(path, line, cells, cmd_names)
        if odom is None and cmd is None:
            raise LogError(f"{path}, line {line}: neither a command nor an odometry message")
        row_events: list[Event] = []
        if odom is not None:
            t, x, y, theta, v = (odom[n] for n in odom_names)
            if bad_odom.check(odom, f"at line {line}"):
                odometry.append(OdometryMsg((x, y), theta, (v, 0.0), 0.0, t))
                row_events.append(("odom", len(odometry) - 1))
        if cmd is not None:
            values = (cmd[cmd_names[0]], cmd["cmd_velocity"], cmd.get("cmd_curvature", 0.0))
            if bad_cmd.check(cmd, f"at line {line}"):
                commands.append(values)
                # A command sent before the odometry on its row was measured goes first.
                cmd_first = odom is not None and not shared and values[0] < odom[odom_names[0]]
                row_events.insert(0 if cmd_first else len(row_events), ("cmd", len(commands) - 1))
        events.extend(row_events)
    dropped = bad_odom.describe() + bad_cmd.describe()
    if not odometry or not commands:
        raise LogError(
            f"{path}: the CSV has {len(odometry)} usable odometry and {len(commands)} command rows"
            + (f" ({'; '.join(dropped)})" if dropped else "")
        )
    notes = []
    if shared:
        period = float(np.median(np.diff([m.stamp for m in odometry]))) if len(odometry) > 1 else math.nan
        notes.append(
            f"{path.name} has one time column: each command carries its odometry row's time, so a change "
            f"shows up to one odometry period ({period * 1000:.1f} ms here) late and identification finds up "
            "to that much less dead time; log t_cmd and t_odom apart (README)"
        )
    c = np.asarray(commands)
    return DriveLog(c[:, 0], c[:, 1], c[:, 2], odometry, tuple(events), dropped=tuple(dropped), notes=tuple(notes))


def _part(path: Path, line: int, cells: Mapping[str, str], names: Iterable[str]) -> dict[str, float] | None:
    """The numbers of one message on a row (None if all its cells are empty)."""
    names = tuple(names)
    given = [n for n in names if cells.get(n, "")]
    if not given:
        return None
    if len(given) != len(names):
        empty = [n for n in names if n not in given]
        raise LogError(f"{path}, line {line}: {', '.join(given)} given but {', '.join(empty)} empty")
    return {n: _cell(path, line, n, cells[n]) for n in names}


def _by_time(odometry: list[OdometryMsg], command_time: NDArray[np.float64]) -> tuple[Event, ...]:
    """Odometry and commands merged by time, odometry first at equal times."""
    keyed = [(m.stamp, 0, i) for i, m in enumerate(odometry)] + [(float(t), 1, i) for i, t in enumerate(command_time)]
    return tuple(("odom" if kind == 0 else "cmd", i) for _, kind, i in sorted(keyed))


# -- bags -----------------------------------------------------------------------------------
def _read_bag(path: Path, *, shown_as: Path | None = None) -> DriveLog:
    from rosbags.highlevel import AnyReader

    from f110nav.logs.recorder import EXACT_TOPIC, typestore

    name = shown_as or path
    try:
        metadata = read_metadata(path)
        epoch = float(metadata.get("epoch_s", 0.0))
    except Exception as error:  # mcap raises its own types for damaged files
        raise LogError(f"{name}: cannot be read as MCAP ({type(error).__name__}: {error})") from None
    odom: list[OdometryMsg] = []
    commands: list[tuple[float, float, float]] = []
    goals: list[tuple[float, float]] = []
    events: list[Event] = []
    bad_odom, bad_cmd = _Dropped("odometry"), _Dropped("command")
    try:
        with AnyReader([path], default_typestore=typestore()) as reader:
            topics = {c.topic for c in reader.connections}
            if ODOM_TOPIC not in topics:
                raise LogError(f"{name}: no {ODOM_TOPIC} topic (topics: {', '.join(sorted(topics)) or 'none'})")
            command_topic = next((t for t in COMMAND_TOPICS if t in topics), None)
            if command_topic is None:
                raise LogError(f"{name}: no drive command topic ({' or '.join(COMMAND_TOPICS)})")
            goal_topic = GOAL_TOPIC if GOAL_TOPIC in topics else STATUS_TOPIC
            wanted = [c for c in reader.connections if c.topic in (ODOM_TOPIC, command_topic, goal_topic, EXACT_TOPIC)]
            last: Event | None = None  # the message an exact value may belong to
            tick_start = 0  # where in `events` the current control tick began (after the last status)
            for connection, timestamp, raw in reader.messages(connections=wanted):
                msg: Any = reader.deserialize(raw, connection.msgtype)
                topic = connection.topic
                if topic == EXACT_TOPIC:
                    _apply_exact(last, msg.data, odom, commands)
                    last = None
                    continue
                last = None
                if topic == goal_topic and topic == GOAL_TOPIC:
                    if math.isfinite(msg.distance) and math.isfinite(msg.curvature):
                        goals.append((float(msg.distance), float(msg.curvature)))
                        events.append(("goal", len(goals) - 1))
                    continue
                if topic == goal_topic:  # /nav/status: a new goal shows from the tick it was set on
                    shown = (float(msg.goal), float(msg.curvature))
                    new = shown != (goals[-1] if goals else (0.0, 0.0))
                    if msg.phase != "idle" and new and all(map(math.isfinite, shown)):
                        goals.append(shown)
                        events.insert(tick_start, ("goal", len(goals) - 1))
                    tick_start = len(events)
                    continue
                stamp = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec - epoch
                where = f"at {stamp:.3f} s"
                if topic == ODOM_TOPIC:
                    p, q, tw = msg.pose.pose.position, msg.pose.pose.orientation, msg.twist.twist
                    yaw = math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))
                    values = {
                        "x": p.x,
                        "y": p.y,
                        "yaw": yaw,
                        "speed": tw.linear.x,
                        "vy": tw.linear.y,
                        "wz": tw.angular.z,
                    }
                    if bad_odom.check(values, where):
                        odom.append(OdometryMsg((p.x, p.y), yaw, (tw.linear.x, tw.linear.y), tw.angular.z, stamp))
                        events.append(last := ("odom", len(odom) - 1))
                    continue
                if not msg.header.stamp.sec and not msg.header.stamp.nanosec:
                    stamp = timestamp * 1e-9 - epoch  # unstamped commands: when they were logged
                if hasattr(msg, "velocity"):
                    command = (stamp, float(msg.velocity), float(msg.curvature))
                else:  # ackermann_msgs: keep the steering angle's sign convention out of it
                    command = (stamp, float(msg.drive.speed), 0.0)
                if bad_cmd.check({"velocity": command[1], "curvature": command[2]}, where):
                    commands.append(command)
                    events.append(last := ("cmd", len(commands) - 1))
    except LogError:
        raise
    except Exception as error:  # rosbags raises its own types for truncated or foreign files
        raise LogError(f"{name}: cannot be read as a bag ({type(error).__name__}: {error})") from None
    dropped = bad_odom.describe() + bad_cmd.describe()
    if not odom or not commands:
        raise LogError(
            f"{name}: {len(odom)} usable odometry and {len(commands)} command messages"
            + (f" ({'; '.join(dropped)})" if dropped else "")
        )
    c = np.asarray(commands)
    return DriveLog(
        c[:, 0],
        c[:, 1],
        c[:, 2],
        odom,
        tuple(events),
        tuple(goals),
        goal_topic if goals else "",
        metadata,
        tuple(dropped),
    )


def _apply_exact(
    last: Event | None, values: Any, odom: list[OdometryMsg], commands: list[tuple[float, float, float]]
) -> None:
    """Replace the rounded time (and heading) of the message just read with the exact ones."""
    if last is None:
        return
    kind, i = last
    if kind == "odom" and len(values) == 2:
        msg = odom[i]
        stamp, angle = float(values[0]), float(values[1])
        if abs(stamp - msg.stamp) <= _EXACT_AGREES_S and abs(math.remainder(angle - msg.angle, math.tau)) <= 1e-6:
            odom[i] = OdometryMsg(msg.loc, angle, msg.vel, msg.ang_vel, stamp)
    elif kind == "cmd" and len(values) == 3:
        t, velocity, curvature = (float(v) for v in values)
        logged = commands[i]
        close = abs(velocity - logged[1]) <= 1e-6 * max(1.0, abs(velocity)) and abs(curvature - logged[2]) <= 1e-6
        if abs(t - logged[0]) <= _EXACT_AGREES_S and close:
            commands[i] = (t, velocity, curvature)


def _with_notes(log: DriveLog, notes: list[str]) -> DriveLog:
    return replace(log, notes=(*log.notes, *notes))
