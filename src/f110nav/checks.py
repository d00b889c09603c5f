"""What every command checks before it runs or writes anything: one line for the person if not.

Each check raises `Refused` with a complete one-line message naming the option, file or field
and what it must be; the CLI prints it and exits with code 2. Nothing here writes a file.
"""

from __future__ import annotations

import importlib
import math
import os
import socket
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import urlsplit

from f110nav.core.limits import MotionLimits
from f110nav.core.profile import optimal_time
from f110nav.sim.car import CarModel
from f110nav.sim.closed_loop import LIMIT_SLACK, drive_time_limit, warmup_ticks

#: Work bounds: a run that would simulate longer, or record more, is refused (override per run).
MAX_SIM_TIME_S = 3600.0
MAX_OUTPUT_GB = 1.0
#: Random seeds: what numpy's generators take on every platform.
MAX_SEED = 2**32 - 1
#: The controller's stop tolerance [m] (Navigation's default, which every command uses).
TOLERANCE_M = 0.001
#: `Navigation` stops at once when one more period at the current speed moves the car less than
#: this share of the tolerance (and, since that stop may come from two periods' fall at a high
#: rate, only from a speed the deceleration limit can take off in one period).
QUIET_SHARE = 0.01

#: The optional extras and the modules each brings (what `pip install 'f110nav[EXTRA]'` adds).
EXTRAS: dict[str, tuple[str, ...]] = {
    "plot": ("matplotlib",),
    "logs": ("rosbags", "mcap"),
    "ruckig": ("ruckig",),
    "dask": ("dask", "distributed"),
    "ros": ("rclpy", "nav_msgs", "geometry_msgs"),
    "view": ("aiohttp",),
}
#: Controllers that need an extra.
CONTROLLER_EXTRAS = {"ruckig": "ruckig"}
#: f110nav's own controllers (what `--learned` and `--raw` apply to).
F110NAV_CONTROLLERS = ("f110nav", "f110nav-raw")

PLOT_SUFFIXES = (".png", ".svg", ".pdf")


class Refused(ValueError):  # noqa: N818 (a refusal, not an error of the program)
    """A value, file or combination a command will not run with; the message is one line."""


def need_extra(extra: str, what: str) -> None:
    """Refuse `what` unless every module of `extra` imports."""
    for module in EXTRAS[extra]:
        try:
            importlib.import_module(module)
        except ImportError:
            raise Refused(
                f"{what} needs the `{extra}` extra ({module} is not installed): pip install 'f110nav[{extra}]'"
            ) from None


def need_interfaces(what: str) -> None:
    """Refuse `what` unless ROS 2 and the f110nav interface packages import."""
    need_extra("ros", what)
    from f110nav.ros.interfaces import missing_packages

    missing = missing_packages()
    if missing:
        raise Refused(f"{what} needs the interface packages {', '.join(missing)}: run `f110nav ros build-interfaces`")


def seed(option: str, value: int) -> int:
    if not 0 <= value <= MAX_SEED:
        raise Refused(f"{option} must be a whole number in [0, {MAX_SEED}], got {value}")
    return value


def number(option: str, value: float, *, low: float, high: float, low_open: bool = False, unit: str = "") -> float:
    """`value` finite and within [low, high] ((low, high] with low_open)."""
    too_low = value <= low if low_open else value < low
    if not math.isfinite(value) or too_low or value > high:
        left = "(" if low_open else "["
        raise Refused(f"{option} must be a finite number in {left}{low:g}, {high:g}]{_unit(unit)}, got {value!r}")
    return value


def output_file(option: str, path: Path, suffixes: Iterable[str]) -> Path:
    """A file this command may create or overwrite: right suffix, not a folder, its folder there."""
    allowed = tuple(suffixes)
    shown = str(path)
    if path.exists() and path.is_dir():
        raise Refused(f"{option} must name a file, got {shown!r}: that is a folder")
    if path.suffix.lower() not in allowed:
        raise Refused(f"{option} must end in {_either(allowed)}, got {shown!r}")
    parent = Path(os.path.abspath(path)).parent  # noqa: PTH100 (no symlinks resolved)
    if not parent.is_dir():
        blocker = next((p for p in (parent, *parent.parents) if p.exists()), None)
        if blocker is not None and not blocker.is_dir():
            raise Refused(f"{option} {shown!r} cannot be written: {str(blocker)!r} is a file, not a folder")
        raise Refused(f"{option} {shown!r} cannot be written: folder {str(path.parent)!r} does not exist")
    if path.exists() and not os.access(path, os.W_OK):
        raise Refused(f"{option} {shown!r} cannot be written: permission denied")
    if not path.exists() and not os.access(parent, os.W_OK | os.X_OK):
        raise Refused(f"{option} {shown!r} cannot be written: folder {str(path.parent)!r} is not writable")
    return path


def distinct_outputs(outputs: dict[str, Path | None]) -> None:
    """No two outputs of one command are the same file."""
    seen: dict[str, str] = {}
    for option, path in outputs.items():
        if path is None:
            continue
        key = str(path.resolve())
        if key in seen:
            raise Refused(f"{option} and {seen[key]} must be different files, both are {str(path)!r}")
        seen[key] = option


def input_file(option: str, path: Path, suffixes: Iterable[str] = (), *, folder_ok: bool = False) -> Path:
    """An existing, readable input (a file with one of `suffixes`, or a folder if allowed)."""
    allowed = tuple(suffixes)
    shown = str(path)
    if not path.exists():
        raise Refused(f"{option} {shown!r} does not exist")
    if path.is_dir():
        if not folder_ok:
            raise Refused(f"{option} must be a file, got {shown!r}: that is a folder")
    elif allowed and path.suffix.lower() not in allowed:
        kinds = _either(allowed) + (" or a rosbag2 folder" if folder_ok else "")
        raise Refused(f"{option} must be {kinds}, got {shown!r}")
    if not os.access(path, os.R_OK):
        raise Refused(f"{option} {shown!r} cannot be read: permission denied")
    return path


def log_input(option: str, path: Path) -> Path:
    """A log `replay` / `identify` can read, with the extra its format needs."""
    input_file(option, path, (".mcap", ".bag", ".csv"), folder_ok=True)
    if path.is_dir() or path.suffix.lower() != ".csv":
        need_extra("logs", f"reading {path.suffix or 'a rosbag2 folder'} logs")
    return path


def scheduler_reachable(address: str, *, timeout: float = 0.5) -> None:
    """A Dask scheduler address that accepts a connection (tcp or tls: host:port)."""
    parts = urlsplit(address if "://" in address else f"tcp://{address}")
    if parts.scheme not in ("tcp", "tls"):
        return  # other protocols (inproc, ucx): left to Dask
    try:
        host, port = parts.hostname, parts.port
    except ValueError:
        host, port = None, None
    if not host or port is None:
        raise Refused(f"--scheduler must be HOST:PORT or tcp://HOST:PORT, got {address!r}")
    try:
        with socket.create_connection((host, port), timeout=timeout):
            pass
    except OSError as error:
        reason = error.strerror or type(error).__name__
        raise Refused(
            f"--scheduler {address!r} is not reachable ({reason}): start the scheduler or leave it out"
        ) from None


def controller_extra(option: str, controller: str) -> None:
    extra = CONTROLLER_EXTRAS.get(controller)
    if extra is not None:
        need_extra(extra, f"{option} {controller}")


# -- the rate and the limits a drive may use ----------------------------------------------------
def law_max_rate(max_decel: float, tolerance: float = TOLERANCE_M) -> float:
    """The control rate [Hz] above which stopping at once, as soon as a period at the current
    speed v moves less than QUIET_SHARE of the tolerance, would brake beyond `max_decel`: the
    last braking speeds are at most two periods' fall (v < 2 b T), so that stop exceeds b (1 +
    slack) once (1 + slack) b T^2 < 0.01 tol. The law now also requires v <= b T for it, so it
    keeps the limit above this rate too (benchmarks/rate_bound.py measures both sides).
    """
    return math.sqrt((1.0 + LIMIT_SLACK) * max_decel / (QUIET_SHARE * tolerance))


def rate_range(car: CarModel, max_decel: float, controller: str, *, simulated: bool = True) -> tuple[float, float, str]:
    """Accepted control rates (lowest, exclusive; highest, inclusive) [Hz] and why the top.

    `simulated`: the embedded car is driven, so a "ut" plant's tick rate bounds it too.
    """
    low = 1.0 / car.command_timeout
    high, why = 1000.0, "the highest control rate"
    if simulated and car.integration == "ut" and 1.0 / car.step < high:
        high, why = 1.0 / car.step, f"{car.name} takes one command per {car.step * 1000:g} ms tick"
    return low, high, why


def check_rate(
    option: str, rate: float, car: CarModel, max_decel: float, controller: str, *, simulated: bool = True
) -> None:
    low, high, why = rate_range(car, max_decel, controller, simulated=simulated)
    if not (math.isfinite(rate) and low < rate <= high):
        raise Refused(
            f"{option} must be in ({low:g}, {high:g}] Hz here, got {rate:g} (below: every command expires, "
            f"{car.name}'s command timeout is {car.command_timeout:g} s; above: {why})"
        )


def check_speed(option: str, max_speed: float, car: CarModel) -> None:
    if not (math.isfinite(max_speed) and 0.0 < max_speed <= car.max_speed):
        raise Refused(
            f"{option} must be in (0, {car.max_speed:g}] m/s ({car.name} clamps commands to car.max_speed "
            f"{car.max_speed:g} m/s), got {max_speed:g}"
        )


# -- work bounds -------------------------------------------------------------------------------
#: Bytes a recording takes per odometry message (/odom + its /f110nav/exact record) and per
#: control tick (command, exact, true pose, status), MCAP framing included; measured on drives
#: (tests/test_checks.py holds the estimate to the real size).
ODOM_BYTES = 870
TICK_BYTES = 600


@dataclass(frozen=True)
class Work:
    """What a drive would cost: simulated seconds (at most) and bytes recorded (at most)."""

    sim_time_s: float
    optimal_time_s: float
    record_bytes: float


def drive_work(distance: float, limits: MotionLimits, car: CarModel, control_rate: float) -> Work:
    """`run_drive`'s longest run: its warm-up, then its time limit (2 T* + dead time + 5 s)."""
    t_star = optimal_time(distance, limits)
    period = 1.0 / control_rate
    seconds = warmup_ticks(0.5, car, period) * period + drive_time_limit(t_star, car)
    return Work(seconds, t_star, recording_bytes(seconds, control_rate, car.odom_rate))


def recording_bytes(seconds: float, control_rate: float, odom_rate: float) -> float:
    return seconds * (odom_rate * ODOM_BYTES + control_rate * TICK_BYTES) + 16_384.0


def check_work(what: str, work: Work, *, max_sim_time: float, max_output_gb: float, recording: bool) -> None:
    if work.sim_time_s > max_sim_time:
        raise Refused(
            f"{what} would simulate up to {_seconds(work.sim_time_s)} (T* {_seconds(work.optimal_time_s)}, "
            f"time limit 2 T* + 5 s), beyond the bound of {_seconds(max_sim_time)}: "
            "raise it with --max-sim-time SECONDS, or ask for a shorter drive"
        )
    size = work.record_bytes / 1e9
    if recording and size > max_output_gb:
        raise Refused(
            f"{what} would record up to {size:.3g} GB, beyond the bound of {max_output_gb:g} GB: "
            "raise it with --max-output-gb GB, or record a shorter drive"
        )


def _seconds(value: float) -> str:
    if not math.isfinite(value):
        return "forever"
    if value >= 3600.0:
        return f"{value:.4g} s ({value / 3600.0:.3g} h)"
    return f"{value:.4g} s"


def _unit(unit: str) -> str:
    return f" {unit}" if unit else ""


def _either(options: tuple[str, ...]) -> str:
    return options[0] if len(options) == 1 else ", ".join(options[:-1]) + " or " + options[-1]
