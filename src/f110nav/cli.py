"""The `f110nav` command line: thin wrapper over the core, the simulator and the reports.

Every command first checks all its options, files and the combinations its run would build
(`f110nav.checks`); bad input ends in one line naming the option and what it must be, exit
code 2, no traceback, and nothing written. Exit codes: 0 done, 2 bad input, 3 a sweep ran but
some of its scenarios failed (their rows carry the error), 130 / 143 interrupted while recording.
"""

from __future__ import annotations

import difflib
import json
import logging
import math
import os
import sys
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, NoReturn

import numpy as np
import typer
from rich.console import Console
from rich.markup import escape
from typer.core import TyperCommand

from f110nav import checks
from f110nav.checks import PLOT_SUFFIXES, Refused
from f110nav.controllers import CONTROLLERS, make_controller
from f110nav.core.limits import Latency, MotionLimits
from f110nav.core.navigation import validate_goal
from f110nav.errors import ConfigError
from f110nav.sim.car import CarModel
from f110nav.sim.closed_loop import DriveResult, check_command_timeout, run_drive
from f110nav.sim.presets import load_car, navigation_for

if TYPE_CHECKING:
    from f110nav.logs.identify import Identification, Problem
    from f110nav.logs.recorder import DriveRecorder
    from f110nav.logs.settings import DriveSettings

#: click's exceptions, wherever this typer version keeps them (click itself or typer._click).
_CLICK_ERROR: type[Exception] = next(c for c in typer.BadParameter.__mro__ if c.__name__ == "ClickException")
_USAGE_ERROR: type[Any] = next(c for c in typer.BadParameter.__mro__ if c.__name__ == "UsageError")
#: Everything after this goes to ROS (`ros nav`, `ros sim`).
ROS_ARGS = "--ros-args"


class _Command(TyperCommand):
    """A command that refuses an unknown option with the nearest known one (`--max-sped`: did you
    mean --max-speed?), even where unknown tokens are let through for negative numbers, and
    hands `--ros-args` and everything after it to ROS, nothing else."""

    def parse_args(self, ctx: Any, args: list[str]) -> list[str]:
        ros = args.index(ROS_ARGS) if ctx.allow_extra_args and ROS_ARGS in args else len(args)
        own, to_ros = args[:ros], args[ros:]
        known = sorted({name for p in self.get_params(ctx) for name in (*p.opts, *p.secondary_opts)})
        for token in own:
            if token == "--":
                break
            name = token.split("=", 1)[0]
            if name.startswith("--") and name not in known:
                close = difflib.get_close_matches(name, [k for k in known if k.startswith("--")], n=1, cutoff=0.6)
                hint = f": did you mean {close[0]}?" if close else f" (see `{ctx.command_path} --help`)"
                raise _USAGE_ERROR(f"{ctx.command_path}: no such option {name}{hint}", ctx=ctx)
        rest = super().parse_args(ctx, own)
        if ctx.allow_extra_args:
            if ctx.args:
                raise _USAGE_ERROR(
                    f"{ctx.command_path}: unexpected argument {ctx.args[0]!r} (ROS arguments go after {ROS_ARGS})",
                    ctx=ctx,
                )
            ctx.args = to_ros
        return rest


app = typer.Typer(
    help="Time-optimal 1-D driving for F1/10 cars: simulate, benchmark, run on ROS 2.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
console = Console()
err_console = Console(stderr=True)

#: Core field names -> the CLI option a user typed.
_OPTION_OF = {
    "max_speed": "--max-speed",
    "max_accel": "--max-accel",
    "max_decel": "--max-decel",
    "control_rate": "--rate",
    "latency.sensor": "--sensor-latency",
    "latency.actuation": "--actuation-latency",
    "distance": "DISTANCE",
    "curvature": "--curvature",
    "car": "--car",
    "drive": "--drive",
    "odometry.position_noise": "--position-noise",
    "odometry.speed_noise": "--speed-noise",
    "odometry.scale_error": "--scale-error",
    "faults.drop_rate": "--drop-rate",
    "faults.burst_rate": "--burst-rate",
    "faults.stamp_jitter": "--jitter",
    "faults.duplicate_rate": "--duplicate-rate",
    "faults.reorder_rate": "--reorder-rate",
    "faults.speed_quantum": "--speed-quantum",
    "faults.jump_time": "--jump",
    "faults.jump_x": "--jump",
    "faults.jump_y": "--jump",
    "faults.jump_theta": "--jump",
    "faults.stall_time": "--stall",
    "faults.stall_duration": "--stall",
}
_FAULTS = "Odometry errors and faults (override the car profile)"
_BOUNDS = "Work bounds"
#: Limits as the CLI accepts them (the sweep's axes take the same ranges).
MAX_LIMIT_ACCEL = 100.0  # m/s^2
MAX_DISTANCE = 1e4  # m
_MAX_SIM_TIME_HELP = "Refuse a run that would simulate longer than this [s]."
_MAX_OUTPUT_HELP = "Refuse a run that would record more than this [GB]."


def fail(message: str) -> NoReturn:
    """One line on stderr, exit code 2 (the message is shown as written: no rich markup)."""
    err_console.print(f"[red]error:[/red] {escape(message)}", highlight=False, soft_wrap=True)
    raise typer.Exit(code=2)


def _config_error(error: ConfigError, *, assumed: bool = False, car_file: bool = False) -> NoReturn:
    option = _OPTION_OF.get(error.field, f"--car {error.field}" if car_file else error.field)
    if assumed and option in ("--sensor-latency", "--actuation-latency"):
        option = option.replace("--", "--assume-", 1)
    fail(f"{option} must be {error.allowed}, got {error.value!r}")


@contextmanager
def _checked(*, car_file: bool = False) -> Iterator[None]:
    """Turn a refusal or a ConfigError raised by the checks in this block into one line."""
    try:
        yield
    except Refused as refusal:
        fail(str(refusal))
    except ConfigError as error:
        _config_error(error, car_file=car_file)


class _Progress:
    """A progress bar on stderr that shows only once the work has taken `after` seconds.

    `total` None: an activity indicator (for work that reports no progress). Off: nothing shown.
    """

    def __init__(self, description: str, total: float | None, *, enabled: bool = True, after: float = 2.0) -> None:
        from rich.progress import BarColumn, Progress, TaskProgressColumn, TextColumn, TimeElapsedColumn

        self._bar = Progress(
            TextColumn("{task.description}"),
            BarColumn(),
            TaskProgressColumn(),
            TimeElapsedColumn(),
            console=err_console,
            transient=False,
        )
        self._task = self._bar.add_task(escape(description), total=total)
        self._lock = threading.Lock()
        self._shown = False
        self._timer = threading.Timer(after, self._show) if enabled else None

    def _show(self) -> None:
        with self._lock:
            if not self._shown:
                self._shown = True
                self._bar.start()

    def update(self, completed: float) -> None:
        self._bar.update(self._task, completed=completed)

    def advance(self, amount: float) -> None:
        self._bar.advance(self._task, amount)

    def __enter__(self) -> _Progress:
        if self._timer is not None:
            self._timer.daemon = True
            self._timer.start()
        return self

    def __exit__(self, *exc: object) -> None:
        if self._timer is not None:
            self._timer.cancel()
        with self._lock:
            if self._shown:
                self._bar.stop()
            self._shown = True  # a late timer shows nothing


@app.callback()
def _root() -> None:
    """f110nav: drive an F1/10 car a commanded distance in minimum time."""


@app.command(cls=_Command, context_settings={"ignore_unknown_options": True})
def drive(
    distance: Annotated[float, typer.Argument(help="Signed distance to drive [m] (negative: backwards).")],
    max_speed: Annotated[float, typer.Option(help="Speed limit [m/s], at most the car's.")] = 1.0,
    max_accel: Annotated[float, typer.Option(help="Acceleration limit [m/s^2], at most 100.")] = 4.0,
    max_decel: Annotated[float, typer.Option(help="Deceleration limit [m/s^2], at most 100.")] = 4.0,
    curvature: Annotated[float, typer.Option(help="Arc curvature [1/m], + = left.")] = 0.0,
    rate: Annotated[
        float,
        typer.Option(
            help="Control rate [Hz]: above the rate at which the car's command timeout expires a command, "
            "at most the car's tick rate (ut integration) and what f110nav's law keeps within --max-decel."
        ),
    ] = 20.0,
    sensor_latency: Annotated[
        float | None, typer.Option(help="The car's sensor latency [s] (default: the car profile's).")
    ] = None,
    actuation_latency: Annotated[
        float | None, typer.Option(help="The car's actuation latency [s] (default: the car profile's).")
    ] = None,
    assume_sensor_latency: Annotated[
        float | None, typer.Option(help="Sensor latency the controller assumes [s] (default: the car's).")
    ] = None,
    assume_actuation_latency: Annotated[
        float | None, typer.Option(help="Actuation latency the controller assumes [s] (default: the car's).")
    ] = None,
    car: Annotated[
        str, typer.Option(help="Car preset (ut-automata, ut-automata-exact, real-car) or a profile .toml file.")
    ] = "ut-automata",
    controller: Annotated[
        str,
        typer.Option(
            help="Controller: f110nav, or a baseline: seed-1.1 / seed-1.2 (the course's), "
            "ruckig (needs the [ruckig] extra)."
        ),
    ] = "f110nav",
    raw: Annotated[bool, typer.Option("--raw", help="f110nav on raw odometry (no state estimator).")] = False,
    adapt: Annotated[
        bool, typer.Option("--adapt/--no-adapt", help="f110nav learns the car's dead time and speed loop as it drives.")
    ] = True,
    learned: Annotated[
        Path | None, typer.Option(help="Write what f110nav learned of the car as a car profile (.toml).")
    ] = None,
    seed: Annotated[int, typer.Option(help="Random seed of the simulated car [0, 2^32 - 1].")] = 0,
    position_noise: Annotated[
        float | None, typer.Option(help="Odometry position noise std [m].", rich_help_panel=_FAULTS)
    ] = None,
    speed_noise: Annotated[
        float | None, typer.Option(help="Odometry speed noise, relative std.", rich_help_panel=_FAULTS)
    ] = None,
    scale_error: Annotated[
        float | None, typer.Option(help="Odometry scale error (0.025: 2.5 % long).", rich_help_panel=_FAULTS)
    ] = None,
    drop_rate: Annotated[
        float | None, typer.Option(help="Fraction of odometry messages lost [0, 1).", rich_help_panel=_FAULTS)
    ] = None,
    burst_rate: Annotated[
        float | None, typer.Option(help="Chance per message of a 0.2 s loss burst [0, 1).", rich_help_panel=_FAULTS)
    ] = None,
    jitter: Annotated[
        float | None, typer.Option(help="Odometry stamps off by up to +-this [s].", rich_help_panel=_FAULTS)
    ] = None,
    duplicate_rate: Annotated[
        float | None, typer.Option(help="Fraction of messages sent twice.", rich_help_panel=_FAULTS)
    ] = None,
    reorder_rate: Annotated[
        float | None, typer.Option(help="Fraction of messages out of order.", rich_help_panel=_FAULTS)
    ] = None,
    speed_quantum: Annotated[
        float | None, typer.Option(help="Odometry speed rounded to this [m/s].", rich_help_panel=_FAULTS)
    ] = None,
    jump: Annotated[
        str | None, typer.Option(help="Odometry jumps: 'T,DX[,DY[,DTHETA]]' [s, m, m, rad].", rich_help_panel=_FAULTS)
    ] = None,
    stall: Annotated[
        str | None, typer.Option(help="Odometry stalls: 'T,DURATION' [s, s].", rich_help_panel=_FAULTS)
    ] = None,
    plot: Annotated[
        Path | None, typer.Option(help="Where to write the plot (.png, .svg or .pdf; needs the [plot] extra).")
    ] = None,
    no_plot: Annotated[
        bool, typer.Option("--no-plot", help="Do not write a plot (default: drive.png if matplotlib is there).")
    ] = False,
    as_json: Annotated[
        bool, typer.Option("--json", help="Print one JSON object instead of the table (no progress bar).")
    ] = False,
    record: Annotated[
        Path | None, typer.Option(help="Record the drive as a ROS 2 MCAP file (.mcap; needs the [logs] extra).")
    ] = None,
    max_sim_time: Annotated[
        float, typer.Option(help=_MAX_SIM_TIME_HELP, rich_help_panel=_BOUNDS)
    ] = checks.MAX_SIM_TIME_S,
    max_output_gb: Annotated[
        float, typer.Option(help=_MAX_OUTPUT_HELP, rich_help_panel=_BOUNDS)
    ] = checks.MAX_OUTPUT_GB,
    view: Annotated[
        bool,
        typer.Option(
            "--view",
            help="Show the drive live in the browser (http://127.0.0.1:8110/, needs the `view` extra): in real "
            "time, once the page connects; it stays on screen until Ctrl-C.",
        ),
    ] = False,
) -> None:
    """Drive DISTANCE metres on the embedded simulator and report error, time and limits."""
    # -- every check, before anything runs or is written -------------------------------------
    with _checked():
        if controller not in CONTROLLERS:
            raise Refused(f"--controller must be one of {', '.join(CONTROLLERS)}, got {controller!r}")
        if raw and controller != "f110nav":
            raise Refused(f"--raw applies to --controller f110nav only (got --controller {controller})")
        if learned is not None and not (controller in checks.F110NAV_CONTROLLERS and adapt):
            raise Refused("--learned needs a controller that learns: f110nav with --adapt")
        checks.controller_extra("--controller", controller)
        checks.seed("--seed", seed)
        _bounds(max_sim_time, max_output_gb)
    with _checked(car_file=True):
        profile = load_car(car)
    try:
        profile = _with_faults(
            profile,
            odometry={"position_noise": position_noise, "speed_noise": speed_noise, "scale_error": scale_error},
            faults={
                "drop_rate": drop_rate,
                "burst_rate": burst_rate,
                "stamp_jitter": jitter,
                "duplicate_rate": duplicate_rate,
                "reorder_rate": reorder_rate,
                "speed_quantum": speed_quantum,
                **_pairs("--jump", jump, ("jump_time", "jump_x", "jump_y", "jump_theta"), need=2),
                **_pairs("--stall", stall, ("stall_time", "stall_duration"), need=2),
            },
        )
        car_model = _car_with_latency(profile, sensor_latency, actuation_latency)
        limits = MotionLimits(
            max_speed=max_speed, max_accel=max_accel, max_decel=max_decel, max_curvature=car_model.max_curvature
        )
        validate_goal(distance, curvature, limits)
    except ConfigError as error:
        _config_error(error)
    try:
        assumed = Latency(
            sensor=car_model.latency.sensor if assume_sensor_latency is None else assume_sensor_latency,
            actuation=car_model.latency.actuation if assume_actuation_latency is None else assume_actuation_latency,
        )
    except ConfigError as error:
        _config_error(error, assumed=True)
    with _checked():
        _moving_car(car_model, {"drop_rate": drop_rate, "burst_rate": burst_rate}, car)
        checks.number("DISTANCE", distance, low=-MAX_DISTANCE, high=MAX_DISTANCE, unit="m")
        checks.check_speed("--max-speed", max_speed, car_model)
        checks.number("--max-accel", max_accel, low=0.0, high=MAX_LIMIT_ACCEL, low_open=True, unit="m/s^2")
        checks.number("--max-decel", max_decel, low=0.0, high=MAX_LIMIT_ACCEL, low_open=True, unit="m/s^2")
        checks.check_rate("--rate", rate, car_model, max_decel, "f110nav-raw" if raw else controller)
        plot_path, plot_note = _plot_output("--plot", plot, default=None if no_plot else Path("drive.png"))
        if no_plot and plot is not None:
            raise Refused("--plot and --no-plot contradict each other: give one")
        if record is not None:
            checks.output_file("--record", record, (".mcap",))
            checks.need_extra("logs", "--record")
        if learned is not None:
            checks.output_file("--learned", learned, (".toml",))
        if view:
            checks.need_extra("view", "--view")
        checks.distinct_outputs({"--plot": plot_path, "--record": record, "--learned": learned})
        work = checks.drive_work(distance, limits, car_model, rate)
        checks.check_work(
            f"drive {distance:g}", work, max_sim_time=max_sim_time, max_output_gb=max_output_gb,
            recording=record is not None,
        )  # fmt: skip
    try:
        drive_controller = make_controller(
            "f110nav-raw" if raw else controller, car=car_model, limits=limits, control_rate=rate,
            latency=assumed, adapt=adapt,
        )  # fmt: skip
    except ConfigError as error:
        _config_error(error)
    # -- the run (the recording's file appears as the drive starts) --------------------------------
    expected = work.optimal_time_s + car_model.latency.total + 0.5
    progress = _Progress(f"drive {distance:g} m (simulated s)", expected, enabled=not as_json)
    recorder = _recorder(record, lambda settings: settings(
        source="drive", controller="f110nav-raw" if raw else controller,
        car=car_model, control_rate=rate, limits=limits, latency=assumed, goal=(distance, curvature), seed=seed,
        adapt=adapt,
    ))  # fmt: skip
    live = _drive_view(limits, f"drive {distance:g} m: {controller} on {car_model.name}") if view else None
    with _recording(recorder), progress as bar:
        if recorder is not None:
            from f110nav.logs.recorder import GoalRecorder

            drive_controller = GoalRecorder(drive_controller, recorder)
        try:
            result = run_drive(
                drive_controller,
                car_model,
                distance=distance,
                curvature=curvature,
                limits=limits,
                control_rate=rate,
                seed=seed,
                observer=recorder if live is None else live.observer(recorder),
                on_tick=lambda now, _: bar.update(min(now, expected)),
            )
        except ConfigError as error:  # the checks above leave nothing for run_drive to refuse
            _config_error(error)
    if live is not None:
        live.finish(result)
    if plot_path is not None:
        plot_note = _write_plot(result, limits, plot_path)
    learned_note = ""
    if learned is not None:
        learned_note = _write_learned(result, car_model, learned)
    if as_json:
        summary = {"controller": controller, "car": car_model.name, **result.summary()}
        if plot_note.startswith("plot written"):
            summary["plot"] = str(plot_path)
        print(json.dumps(summary), flush=True)
        if live is not None:
            live.hold()
        return
    from f110nav.report import summary_table

    console.print(
        summary_table(result, limits, title=escape(f"{controller} on {car_model.name}: drive {distance:g} m"))
    )
    for note in (plot_note, learned_note):
        if note:
            console.print(note, markup=False, highlight=False)
    if live is not None:
        live.hold()


def _bounds(max_sim_time: float, max_output_gb: float) -> None:
    checks.number("--max-sim-time", max_sim_time, low=0.0, high=1e9, low_open=True, unit="s")
    checks.number("--max-output-gb", max_output_gb, low=0.0, high=1e6, low_open=True, unit="GB")


def _moving_car(car: CarModel, given: dict[str, float | None], profile: str) -> None:
    """Refuse odometry that never arrives (every message dropped, or one endless loss burst)."""
    for name, value in given.items():
        if getattr(car.faults, name) >= 1.0:
            option = f"--{name.replace('_', '-')}" if value is not None else f"--car {profile}: faults.{name}"
            raise Refused(
                f"{option} must be in [0, 1) (at 1 no odometry ever arrives), got {getattr(car.faults, name)!r}"
            )


def _plot_output(option: str, given: Path | None, *, default: Path | None = None) -> tuple[Path | None, str]:
    """The plot to write and, if a default plot is skipped, why: `given` is checked (and needs
    matplotlib); `default` is written where it can be, else skipped with a note, never refused."""
    if given is not None:
        checks.output_file(option, given, PLOT_SUFFIXES)
        checks.need_extra("plot", option)
        return given, ""
    if default is None:
        return None, ""
    try:
        checks.need_extra("plot", option)
        checks.output_file(option, default, PLOT_SUFFIXES)
    except Refused as why:
        return None, f"plot skipped: {why}"
    return default, ""


@app.command(cls=_Command)
def excite(
    out: Annotated[Path, typer.Option(help="Where to write the manoeuvre (.csv: t, cmd_velocity).")] = Path(
        "maneuver.csv"
    ),
    rate: Annotated[float, typer.Option(help="Command rate [Hz], above 1 / the car's command timeout.")] = 20.0,
    simulate: Annotated[
        Path | None,
        typer.Option(help="Also drive it on the embedded car and record this MCAP log (.mcap; the [logs] extra)."),
    ] = None,
    car: Annotated[str, typer.Option(help="Car to simulate (preset or .toml).")] = "real-car",
    seed: Annotated[int, typer.Option(help="Random seed of the simulated car [0, 2^32 - 1].")] = 0,
) -> None:
    """Write the standard identification manoeuvre (speed steps up and down, held to settle)."""
    from f110nav.logs.identify import excitation

    with _checked(car_file=True):
        profile = load_car(car)
    with _checked():
        checks.number("--rate", rate, low=1.0, high=1000.0, unit="Hz")
        _command_rate("--rate", rate, profile)
        _moving_car(profile, {"drop_rate": None, "burst_rate": None}, car)
        checks.seed("--seed", seed)
        checks.output_file("--out", out, (".csv",))
        if simulate is not None:
            checks.output_file("--simulate", simulate, (".mcap",))
            checks.need_extra("logs", "--simulate")
    times, speeds = excitation(rate)
    text = "t,cmd_velocity\n" + "".join(f"{t:.4f},{v:.4f}\n" for t, v in zip(times, speeds, strict=True))
    try:
        out.write_text(text)
    except OSError as error:
        fail(f"--out {str(out)!r} cannot be written: {error.strerror}")
    console.print(
        f"manoeuvre: {times.size} commands over {times[-1]:.1f} s written to {out}", markup=False, highlight=False
    )
    if simulate is None:
        return
    from f110nav.logs.excite import run_excitation

    progress = _Progress("simulating the manoeuvre", None)  # before the recording's file appears
    recorder = _recorder(
        simulate,
        lambda settings: settings(source="excite", controller="manoeuvre", car=profile, control_rate=rate, seed=seed),
        option="--simulate",
    )
    with _recording(recorder), progress:
        run_excitation(profile, seed=seed, rate=rate, observer=recorder)
    console.print(f"simulated on {profile.name}: log recorded to {simulate}", markup=False, highlight=False)


def _command_rate(option: str, rate: float, car: CarModel) -> None:
    """A command rate at which the car does not drop each command before the next one."""
    try:
        check_command_timeout(rate, car)
    except ConfigError as error:
        raise Refused(f"{option} must be {error.allowed}, got {rate:g}") from None


@app.command(cls=_Command)
def identify(
    log: Annotated[
        Path, typer.Argument(help="The excitation log: .mcap, a rosbag2 folder, a ROS 1 .bag ([logs] extra) or .csv.")
    ],
    out: Annotated[Path, typer.Option(help="Where to write the identified car profile (.toml).")] = Path("car.toml"),
    true_distance: Annotated[
        float | None,
        typer.Option(
            help="The distance the car really drove [m] (measured): gives the odometry scale, within "
            "50 % of what the odometry says."
        ),
    ] = None,
    plot: Annotated[
        Path | None, typer.Option(help="Plot of measured vs model speed (.png, .svg or .pdf; the [plot] extra).")
    ] = None,
    force: Annotated[
        bool,
        typer.Option(
            "--force",
            help="Write the profile although a check failed (units, residual, bound, excitation; non-finite "
            "messages are then left out): the problems become warnings.",
        ),
    ] = False,
    as_json: Annotated[
        bool, typer.Option("--json", help="Print one JSON object instead of the table (no progress bar).")
    ] = False,
) -> None:
    """Identify dead time, speed loop, odometry rate, noise and scale from one excitation log.

    Refused (exit 2, one line naming each problem, no profile written) unless --force: non-finite
    values, implausible units, a residual far above the odometry noise, parameters at their
    bounds, parameters the manoeuvre did not excite.
    """
    with _checked():
        checks.log_input("LOG", log)
        checks.output_file("--out", out, (".toml",))
        plot_path, _ = _plot_output("--plot", plot)
        checks.distinct_outputs({"LOG": log, "--out": out, "--plot": plot_path})
        if true_distance is not None:
            checks.number("--true-distance", true_distance, low=0.1, high=1e4, low_open=True, unit="m")

    from f110nav.logs.identify import IdentificationError, Problem, check_units, model_speed, odometry_travel
    from f110nav.logs.identify import identify as fit
    from f110nav.logs.io import LogError, read_drive_log
    from f110nav.logs.settings import car_profile_toml

    report: dict[str, Any] = {"log": str(log), "written": None, "forced": force, "problems": [], "notes": []}

    def stop(reason: str) -> NoReturn:
        if as_json:
            print(json.dumps({**report, "error": reason}))
        fail(f"cannot identify from {log}: {reason}")

    def refuse(problems: list[Problem]) -> None:
        """Exit 2 naming every problem, unless --force: then warn and go on."""
        report["problems"] += [{"gate": p.gate, "message": p.message} for p in problems]
        if force:
            for problem in problems:
                _warn(f"{problem} (--force: continuing)")
            return
        stop("; ".join(map(str, problems)) + " (--force writes a profile anyway)")

    try:
        drive_log = read_drive_log(log)
    except LogError as error:
        stop(str(error))
    notes = list(drive_log.notes)
    if drive_log.unordered_odometry:
        notes.append(f"{drive_log.unordered_odometry} duplicated or out-of-order odometry messages left out")
    report["notes"] = notes
    for note in notes:
        _warn(note)
    if drive_log.dropped:
        refuse([Problem("non_finite", "; ".join(drive_log.dropped))])
    speed_log = drive_log.speed_log()
    if units := check_units(speed_log):
        refuse(units)
    if true_distance is not None and (why := _odometry_scale(true_distance, odometry_travel(speed_log))):
        stop(why)
    try:
        with _Progress(f"identifying {log.name}", None, enabled=not as_json):
            result = fit(speed_log, true_distance=true_distance)
    except IdentificationError as error:
        stop(str(error))
    except ConfigError as error:
        fail(str(error))
    report.update(_identification_json(result))
    if gates := [p for p in result.problems if p.gate != "units"]:  # units: refused above
        refuse(gates)
    try:
        car_model = result.car(name=f"identified from {log.name}")
    except ConfigError as error:
        stop(f"the identified profile is out of range: {error}")
    try:
        out.write_text(car_profile_toml(car_model, description=f"identified by f110nav from {log.name}"))
    except OSError as error:
        fail(f"--out {str(out)!r} cannot be written: {error.strerror}")
    report["written"] = str(out)
    if as_json:
        print(json.dumps(report))
    else:
        console.print(_identification_table(result, log, true_distance is not None))
        console.print(f"car profile written to {out}", markup=False, highlight=False)
    if plot_path is not None:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        model = result.speed_gain * model_speed(speed_log, result.dead_time, result.speed_loop)
        fig, ax = plt.subplots(figsize=(9, 4), constrained_layout=True)
        ax.step(speed_log.command_time, speed_log.command, where="post", label="command", lw=1)
        ax.plot(speed_log.odom_time, speed_log.odom_speed, ".", ms=3, label="odometry speed")
        ax.plot(
            speed_log.odom_time, model, label=f"model ({result.speed_loop.kind}, dead {result.dead_time * 1000:.0f} ms)"
        )
        ax.set_xlabel("time [s]")
        ax.set_ylabel("speed [m/s]")
        ax.legend()
        fig.savefig(plot_path, dpi=110)
        plt.close(fig)
        if not as_json:
            console.print(f"fit plot written to {plot_path}", markup=False, highlight=False)


def _odometry_scale(true_distance: float, odometry: float) -> str:
    """Why --true-distance cannot be (a profile's odometry scale error is within +-50 %), or ''."""
    low, high = odometry / 1.5, odometry / 0.5
    if low <= true_distance <= high:
        return ""
    return (
        f"--true-distance must be in [{low:.4g}, {high:.4g}] m for this log (its odometry drove {odometry:.4g} m; "
        f"a car profile's odometry scale error is within +-50 %), got {true_distance:g}"
    )


def _identification_json(result: Identification) -> dict[str, Any]:
    def finite(value: float) -> float | None:
        return value if math.isfinite(value) else None

    odometry = result.odometry
    return {
        "dead_time_s": result.dead_time,
        "speed_loop": result.speed_loop.to_dict(),
        "speed_gain": result.speed_gain,
        "odometry_scale": result.odometry_scale,
        "rms_error_mps": result.rms_error,
        "alternatives_rms_mps": result.alternatives,
        "samples": result.samples,
        "odometry": None if odometry is None else vars(odometry),
        "standard_error": {name: finite(value) for name, value in result.uncertainty.items()},
        "residual_z_rms": result.residual_z_rms,
        "outlier_share": result.outlier_share,
    }


def _identification_table(result: Identification, log: Path, measured_scale: bool) -> Any:
    from rich.table import Table

    table = Table(title=escape(f"identified from {log}"))
    table.add_column("quantity")
    table.add_column("value", justify="right")
    table.add_column("standard error", justify="right")
    errors = result.uncertainty

    def relative(name: str) -> str:
        return f"{errors[name] * 100:.2g} %" if name in errors else ""

    dead = errors.get("dead", math.nan)
    table.add_row("dead time (sensor + actuation)", f"{result.dead_time * 1000:.1f} ms", f"{dead * 1000:.2g} ms")
    for key, value in result.speed_loop.to_dict().items():
        table.add_row(f"speed loop {key}", str(value) if isinstance(value, str) else f"{value:.4g}", relative(key))
    table.add_row(
        "odometry scale", f"{result.odometry_scale:.4f}" + ("" if measured_scale else " (no --true-distance)")
    )
    table.add_row("odometry speed / model speed", f"{result.speed_gain:.4f}")
    if result.odometry is not None:
        odo = result.odometry
        table.add_row("odometry rate", f"{odo.rate:g} Hz")
        table.add_row("odometry position noise", f"{odo.position_noise * 1000:.3g} mm")
        table.add_row("odometry heading noise", f"{odo.heading_noise:.3g} rad")
        table.add_row("odometry speed noise (relative)", f"{odo.speed_noise * 100:.3g} %")
        table.add_row("odometry stamp jitter", f"{odo.stamp_jitter * 1000:.3g} ms")
    for name, rms in result.alternatives.items():
        table.add_row(f"rms speed residual, {name}", f"{rms * 1000:.2f} mm/s")
    table.add_row("residual / expected noise (rms per sample)", f"{result.residual_z_rms:.2f}")
    table.add_row("odometry samples", str(result.samples))
    return table


@app.command(cls=_Command)
def replay(
    log: Annotated[
        Path, typer.Argument(help="A drive log: .mcap, a rosbag2 folder, a ROS 1 .bag ([logs] extra) or .csv.")
    ],
    goal: Annotated[
        float | None,
        typer.Option(help="The goal [m] (default: the log's, else the distance its odometry moved)."),
    ] = None,
    curvature: Annotated[
        float | None, typer.Option(help="Arc curvature of the goal [1/m] (default: the log's, else 0).")
    ] = None,
    car: Annotated[
        str | None,
        typer.Option(help="Car profile the controller is told (default: the recording's, else ut-automata)."),
    ] = None,
    max_speed: Annotated[
        float | None, typer.Option(help="Speed limit [m/s] (default: the recording's, else 1).")
    ] = None,
    max_accel: Annotated[
        float | None, typer.Option(help="Acceleration limit [m/s^2] (default: the recording's, else 4).")
    ] = None,
    max_decel: Annotated[
        float | None, typer.Option(help="Deceleration limit [m/s^2] (default: the recording's, else 4).")
    ] = None,
    rate: Annotated[
        float | None,
        typer.Option(help="Control rate [Hz] (default: the recording's, else from the command intervals)."),
    ] = None,
    plot: Annotated[
        Path | None,
        typer.Option(help="Plot of would-have-commanded vs sent (.png, .svg or .pdf; the [plot] extra)."),
    ] = None,
    as_json: Annotated[
        bool, typer.Option("--json", help="Print one JSON object instead of the table (no progress bar).")
    ] = False,
) -> None:
    """Re-run f110nav on a log: goals, odometry and commands in the log's order; would-command vs sent.

    On an f110nav recording the controller is rebuilt from the recording's settings (car
    profile, limits, rate, assumed latency; each overridable), so the commands come out
    bit-identical. Duplicated or out-of-order odometry is left for the controller to reject.
    """
    with _checked():
        checks.log_input("LOG", log)
        plot_path, _ = _plot_output("--plot", plot)
        checks.distinct_outputs({"LOG": log, "--plot": plot_path})
        for option, value in (("--max-speed", max_speed), ("--max-accel", max_accel), ("--max-decel", max_decel)):
            if value is not None:
                checks.number(option, value, low=0.0, high=MAX_LIMIT_ACCEL, low_open=True)
        if goal is not None:
            checks.number("--goal", goal, low=-MAX_DISTANCE, high=MAX_DISTANCE, unit="m")
        if curvature is not None:
            checks.number("--curvature", curvature, low=-MAX_LIMIT_ACCEL, high=MAX_LIMIT_ACCEL, unit="1/m")
    with _checked(car_file=True):
        given_car = None if car is None else load_car(car)

    from f110nav.logs.io import LogError, read_drive_log
    from f110nav.logs.replay import logged_travel
    from f110nav.logs.replay import replay as run_replay
    from f110nav.logs.settings import DriveSettings

    try:
        drive_log = read_drive_log(log)
    except LogError as error:
        fail(f"cannot replay {log}: {error}")
    for note in (*drive_log.notes, *drive_log.dropped):
        _warn(note)
    try:
        settings = DriveSettings.from_metadata(drive_log.metadata, where=str(log))
        profile = given_car or (settings.car if settings is not None else load_car("ut-automata"))
    except ConfigError as error:
        _config_error(error, car_file=True)
    logged = settings.limits if settings is not None else None
    latency = settings.latency if settings is not None and car is None else None  # --car: its latency
    try:
        limits = MotionLimits(
            _given(max_speed, None if logged is None else logged.max_speed, 1.0),
            _given(max_accel, None if logged is None else logged.max_accel, 4.0),
            _given(max_decel, None if logged is None else logged.max_decel, 4.0),
            max_curvature=profile.max_curvature,
        )
        intervals = np.diff(drive_log.command_time)
        measured = 1.0 / float(np.median(intervals)) if intervals.size and np.median(intervals) > 0 else 20.0
        measured = float(f"{min(measured, 1000.0):.6g}")  # 20 Hz, not 19.999999999999996
        control_rate = _given(rate, None if settings is None else settings.control_rate, measured)
        logged_goal = drive_log.goals[0] if drive_log.goals else (settings.goal if settings else None)
        goal_source = drive_log.goal_source or ("the recording's metadata" if logged_goal else "odometry travel")
        base_goal = logged_goal or (logged_travel(drive_log), 0.0)
        override: tuple[float, float] | None = None
        if goal is not None or curvature is not None or not drive_log.goals:
            override = (_given(goal, base_goal[0], 0.0), _given(curvature, base_goal[1], 0.0))
            validate_goal(*override, limits)
            if goal is not None or curvature is not None:
                goal_source = "options"
        for later in drive_log.goals[override is not None :]:
            validate_goal(*later, limits)
        raw = settings is not None and settings.controller == "f110nav-raw"
        adapt = settings.adapt if settings is not None else True
        nav = navigation_for(profile, limits, control_rate, latency=latency, raw=raw, adapt=adapt)
        with _rejections_counted_not_logged(), _Progress(f"replaying {log.name}", None, enabled=not as_json):
            result = run_replay(drive_log, nav, goal=override)
    except ConfigError as error:
        _config_error(error)
    summary = {
        "log": str(log),
        "settings": "recording" if settings is not None else "options and defaults",
        "goal_m": result.goal,
        "curvature_per_m": result.goals[0][1] if result.goals else 0.0,
        "goal_source": goal_source,
        "goals": len(result.goals),
        "control_rate_hz": control_rate,
        "commands": int(result.time.size),
        "identical": result.identical,
        "rms_difference_mps": result.rms_difference,
        "max_difference_mps": result.max_difference,
        "rejected_odometry": result.rejected_odometry,
        "dropped": list(drive_log.dropped),
        "notes": list(drive_log.notes),
        "last_phase": result.phases[-1] if result.phases else "",
    }
    if as_json:
        print(json.dumps(summary))
    else:
        from rich.table import Table

        table = Table(title=escape(f"replay of {log}"))
        table.add_column("quantity")
        table.add_column("value", justify="right")
        rows = [
            ("controller settings from", str(summary["settings"])),
            ("goal", f"{result.goal:.4f} m at {summary['curvature_per_m']:g} 1/m (from {goal_source})"),
            ("commands compared", str(result.time.size)),
            ("identical (bit for bit)", f"{result.identical} of {result.time.size}"),
            ("rms (would - sent)", f"{result.rms_difference:.4f} m/s"),
            ("max |would - sent|", f"{result.max_difference:.4f} m/s"),
        ]
        sent_peak = np.max(np.abs(result.sent)) if result.sent.size else 0.0
        would_peak = np.max(np.abs(result.would)) if result.would.size else 0.0
        rows += [
            ("peak sent / would", f"{sent_peak:.3f} / {would_peak:.3f} m/s"),
            ("odometry rejected by the controller", str(result.rejected_odometry)),
            ("last phase", result.phases[-1] if result.phases else "-"),
        ]
        for label, cell in rows:
            table.add_row(escape(label), escape(cell))
        console.print(table)
    if plot_path is not None:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(9, 4), constrained_layout=True)
        ax.step(result.time, result.sent, where="post", label="sent (log)")
        ax.step(result.time, result.would, where="post", label="f110nav would command")
        ax.set_xlabel("time [s]")
        ax.set_ylabel("velocity command [m/s]")
        ax.legend()
        fig.savefig(plot_path, dpi=110)
        plt.close(fig)
        if not as_json:
            console.print(f"plot written to {plot_path}", markup=False, highlight=False)


@contextmanager
def _rejections_counted_not_logged() -> Iterator[None]:
    """The controller's one warning per rejected odometry message, left out (replay counts them)."""

    def keep(record: logging.LogRecord) -> bool:
        return not record.getMessage().startswith("rejected ")

    handlers = logging.getLogger().handlers
    for handler in handlers:
        handler.addFilter(keep)
    try:
        yield
    finally:
        for handler in handlers:
            handler.removeFilter(keep)


def _given(option: float | None, logged: float | None, default: float) -> float:
    """The option if given, else the log's value, else the default."""
    return option if option is not None else (logged if logged is not None else default)


logs_app = typer.Typer(help="Log tools: recover a recording that was never closed.", no_args_is_help=True)
app.add_typer(logs_app, name="logs")


@logs_app.command("recover", cls=_Command)
def logs_recover(
    broken: Annotated[Path, typer.Argument(help="An MCAP file that was never closed (a killed recording).")],
    fixed: Annotated[Path, typer.Argument(help="Where to write the recovered, closed MCAP file (.mcap).")],
) -> None:
    """Copy every whole message of BROKEN into FIXED, a closed MCAP file every reader opens."""
    with _checked():
        checks.input_file("BROKEN", broken, (".mcap",))
        checks.output_file("FIXED", fixed, (".mcap",))
        if fixed.exists() and fixed.resolve() == broken.resolve():
            raise Refused("FIXED must be another file than BROKEN")
        checks.need_extra("logs", "logs recover")
    from f110nav.logs.recover import RecoveryError, recover

    try:
        found = recover(broken, fixed)
    except RecoveryError as error:
        fail(str(error))
    except OSError as error:
        fail(f"cannot recover {broken} into {fixed}: {error.strerror}")
    per_topic = ", ".join(f"{topic} {n}" for topic, n in found.messages.items())
    console.print(
        f"{found.describe(broken)}\n{fixed}: {found.message_count} messages ({per_topic or 'none'})",
        soft_wrap=True,
        highlight=False,
        markup=False,
    )


_SWEEP_CAPTION = (
    "viol.: drives with a limit violation; over.: passed the goal by > 1 mm; done: controller finished; "
    "failed: scenarios that did not run (their CSV rows carry the error)"
)
#: Exit code of a sweep that ran but in which some scenarios failed.
SWEEP_FAILED_EXIT = 3


@app.command(cls=_Command)
def sweep(
    spec: Annotated[Path, typer.Argument(help="Sweep spec (.toml): [sweep], [axes], [plot] tables.")],
    out: Annotated[Path, typer.Option(help="CSV with one row per drive (.csv).")] = Path("results.csv"),
    plot: Annotated[
        Path | None, typer.Option(help="Heatmap of error and T - T* (.png, .svg or .pdf; the [plot] extra).")
    ] = None,
    executor: Annotated[str, typer.Option(help="local (this machine's cores) or dask (the [dask] extra).")] = "local",
    scheduler: Annotated[
        str | None, typer.Option(help="Dask scheduler address (default: a LocalCluster on 127.0.0.1).")
    ] = None,
    workers: Annotated[int, typer.Option(help="Worker processes (local pool or LocalCluster), [1, 256].")] = 2,
    max_sim_time: Annotated[
        float, typer.Option(help="Refuse a spec with a drive that would simulate longer than this [s].")
    ] = checks.MAX_SIM_TIME_S,
) -> None:
    """Run every scenario of SPEC; write the CSV, print a summary table, optionally a heatmap.

    A scenario that fails becomes a CSV row with its error; the others run. Exit code 0: every
    scenario ran; 3: some failed (counted in the table's "failed" column); 2: bad input.
    """
    from f110nav.sweep import EXECUTORS, load_spec, plan_chunks, run_dask, run_local
    from f110nav.sweep.output import SUMMARY_COLUMNS, failed, summary, write_csv, write_heatmap

    with _checked():
        checks.input_file("SPEC", spec, (".toml",))
        if executor not in EXECUTORS:
            raise Refused(f"--executor must be one of {', '.join(EXECUTORS)}, got {executor!r}")
        if scheduler is not None and executor != "dask":
            raise Refused("--scheduler needs --executor dask")
        if not 1 <= workers <= 256:
            raise Refused(f"--workers must be a whole number in [1, 256], got {workers}")
        checks.number("--max-sim-time", max_sim_time, low=0.0, high=1e9, low_open=True, unit="s")
        checks.output_file("--out", out, (".csv",))
        plot_path, _ = _plot_output("--plot", plot)
        checks.distinct_outputs({"SPEC": spec, "--out": out, "--plot": plot_path})
        if executor == "dask":
            checks.need_extra("dask", "--executor dask")
            if scheduler is not None:
                checks.scheduler_reachable(scheduler)
    try:
        parsed = load_spec(spec, max_sim_time=max_sim_time)
        tasks = plan_chunks(parsed.scenarios, parsed.engine, parsed.chunk)
    except ConfigError as error:
        fail(f"{spec}: {error.field} must be {error.allowed}, got {error.value!r}")
    except Refused as refusal:
        fail(f"{spec}: {refusal}")
    if plot_path is not None and parsed.plot_axes is None:
        fail(f"--plot needs two axes: set [plot] x and y in {spec} (or vary two axes)")
    with _Progress(f"sweep ({executor}, scenarios)", len(parsed.scenarios)) as bar:
        try:
            if executor == "dask":
                rows = run_dask(tasks, scheduler=scheduler, workers=workers, progress=bar.advance)
            else:
                rows = run_local(tasks, workers=workers, progress=bar.advance)
        except (ConfigError, OSError) as error:
            fail(f"--executor {executor}: {error}")
    try:
        write_csv(rows, out)
    except OSError as error:
        fail(f"--out {str(out)!r} cannot be written: {error.strerror}")
    from rich.table import Table

    table = Table(title=escape(f"{spec.name}: {len(rows)} drives -> {out}"), caption=_SWEEP_CAPTION)
    for name in SUMMARY_COLUMNS:
        table.add_column(name, justify="left" if name == "controller" else "right", no_wrap=name == "controller")
    for line in summary(rows):
        table.add_row(*map(escape, line))
    console.print(table)
    if plot_path is not None and parsed.plot_axes is not None:
        write_heatmap(rows, *parsed.plot_axes, plot_path)
        console.print(f"heatmap: {plot_path}", markup=False, highlight=False)
    if lost := failed(rows):
        _warn(
            f"{len(lost)} of {len(rows)} scenarios failed (first: scenario {lost[0]['index']}, {lost[0]['error']}); "
            f"their rows in {out} carry the error (exit code {SWEEP_FAILED_EXIT})"
        )
        raise typer.Exit(code=SWEEP_FAILED_EXIT)


@app.command(context_settings={"ignore_unknown_options": True, "allow_extra_args": True})
def view(
    ctx: typer.Context,
    log: Annotated[
        Path | None,
        typer.Argument(help="A recorded drive to replay with a time slider (.mcap, a bag, .csv); none: live ROS 2."),
    ] = None,
    port: Annotated[
        int | None, typer.Option(help="Port to serve on (default 8110, or any free one if it is taken; 0: any).")
    ] = None,
    host: Annotated[
        str, typer.Option(help="Address to serve on; anything but 127.0.0.1 exposes the page to the network.")
    ] = "127.0.0.1",
    nav_node: Annotated[str, typer.Option(help="Name of the navigation node whose limits to show.")] = "f110nav_nav",
    wheelbase: Annotated[float, typer.Option(help="Wheelbase for /drive steering angles [m].")] = 0.324,
    nice: Annotated[
        int,
        typer.Option(
            help="Lower the view's CPU priority by this much (0-19; 0 keeps it): the view yields the CPU to the "
            "car's nodes on the same machine."
        ),
    ] = 10,
    idle: Annotated[
        bool,
        typer.Option(
            help="Run the view in Linux's SCHED_IDLE class: only on CPU time the car's nodes leave (a woken node "
            "preempts it at once; the page may lag on a busy machine)."
        ),
    ] = False,
    cpu: Annotated[
        int | None,
        typer.Option(
            help="Pin the view and its DDS threads to this CPU: with `ros nav --cpu` on another, the view keeps "
            "off the node's CPU."
        ),
    ] = None,
) -> None:
    """Watch drives in the browser: live from a ROS 2 graph (`ros nav`, `ros sim`, a car) or a log replayed.

    Extra arguments go to ROS (e.g. --ros-args -r __ns:=/car1).
    """

    if port is not None and not 0 <= port <= 65535:
        fail(f"--port must be a whole number in [0, 65535], got {port}")
    if not 0 <= nice <= 19:
        fail(f"--nice must be a whole number in [0, 19], got {nice}")
    _check_cpu(cpu)
    if log is not None and not log.exists():
        fail(f"LOG {str(log)!r}: no such file or folder")
    try:
        from f110nav.view.app import MissingExtraError, exposure_warning, require, serve_log, serve_ros

        require()
    except MissingExtraError as error:
        fail(f"f110nav view {error}")
    warning = exposure_warning(host)
    if warning:
        _warn(warning)

    def say(line: str) -> None:
        console.print(line, markup=False, highlight=False, soft_wrap=True)

    try:
        if log is not None:
            from f110nav.view.sources import LogError

            try:
                serve_log(log, host=host, port=port, say=say, nice=nice, idle=idle, cpu=cpu, warn=_warn)
            except LogError as error:
                fail(f"cannot show {log}: {error}")
        else:
            try:
                import rclpy  # noqa: F401
            except ImportError:
                fail("f110nav view without a LOG listens to ROS 2 and needs rclpy: pip install 'f110nav[ros]'")
            serve_ros(host=host, port=port, nav_node=nav_node, wheelbase=wheelbase, args=["f110nav", *ctx.args],
                      say=say, nice=nice, idle=idle, cpu=cpu, warn=_warn)  # fmt: skip
    except OSError as error:
        fail(f"cannot serve the view on {host}:{port}: {error.strerror or error}")


def _drive_view(limits: MotionLimits, title: str) -> Any:
    """`drive --view`: the page, up and waiting for a browser (a one-line error without the extra)."""

    try:
        from f110nav.view.app import DriveView, MissingExtraError, require

        require()
    except MissingExtraError as error:
        fail(f"--view {error}")
    try:
        live = DriveView(
            limits=limits, title=title, host="127.0.0.1", port=None,
            say=lambda line: err_console.print(line, markup=False, highlight=False, soft_wrap=True),
        )  # fmt: skip
    except OSError as error:
        fail(f"--view cannot serve on 127.0.0.1: {error.strerror or error}")
    live.wait_for_page(timeout=30.0)
    return live


ros_app = typer.Typer(help="ROS 2 nodes: the navigation node for a car, and the simulator node.", no_args_is_help=True)
app.add_typer(ros_app, name="ros")


@ros_app.command("build-interfaces", cls=_Command)
def ros_build_interfaces() -> None:
    """Build amrl_msgs, ackermann_msgs, tf2_msgs and f110nav_msgs into this environment if missing."""
    with _checked():
        checks.need_extra("ros", "ros build-interfaces")
    from f110nav.ros.interfaces import InterfaceBuildError, ensure_interfaces

    try:
        ensure_interfaces(log=lambda line: console.print(line, markup=False, highlight=False))
    except InterfaceBuildError as error:
        fail(str(error))


_ROS_ONLY = {"ignore_unknown_options": True, "allow_extra_args": True}


@ros_app.command("nav", cls=_Command, context_settings=_ROS_ONLY)
def ros_nav(
    ctx: typer.Context,
    goal: Annotated[float | None, typer.Option(help="Drive this far [m] as soon as odometry arrives.")] = None,
    curvature: Annotated[float, typer.Option(help="Curvature of the --goal arc [1/m].")] = 0.0,
    car: Annotated[str, typer.Option(help="Car profile the controller is told (preset or .toml).")] = "ut-automata",
    drive: Annotated[str, typer.Option(help="Drive convention: amrl or ackermann.")] = "amrl",
    max_speed: Annotated[float, typer.Option(help="Speed limit [m/s], at most the car's.")] = 1.0,
    max_accel: Annotated[float, typer.Option(help="Acceleration limit [m/s^2], at most 100.")] = 4.0,
    max_decel: Annotated[float, typer.Option(help="Deceleration limit [m/s^2], at most 100.")] = 4.0,
    rate: Annotated[
        float, typer.Option(help="Control rate [Hz], up to what f110nav's law keeps within --max-decel.")
    ] = 20.0,
    raw: Annotated[bool, typer.Option("--raw", help="No state estimator.")] = False,
    record: Annotated[
        Path | None, typer.Option(help="Record odometry, commands and status (.mcap; the [logs] extra).")
    ] = None,
    maneuver: Annotated[
        Path | None, typer.Option(help="Send this manoeuvre CSV (t, cmd_velocity) open loop (`f110nav excite`).")
    ] = None,
    cpu: Annotated[
        int | None, typer.Option(help="Pin the node and its DDS threads to this CPU (lower, steadier latency).")
    ] = None,
    adapt: Annotated[
        bool, typer.Option("--adapt/--no-adapt", help="Learn the car's dead time and speed loop as it drives.")
    ] = True,
    learned: Annotated[
        Path | None, typer.Option(help="On exit, write what was learned of the car as a car profile (.toml).")
    ] = None,
    network: Annotated[
        bool,
        typer.Option(
            "--network", help="A real car: DDS on every interface, discovery SUBNET (README: Network exposure)."
        ),
    ] = False,
) -> None:
    """The navigation node (ROS arguments go after --ros-args, e.g. --ros-args -p wheelbase:=0.33)."""
    with _checked(car_file=True):
        profile = load_car(car)
    with _checked():
        checks.check_speed("--max-speed", max_speed, profile)
        checks.number("--max-accel", max_accel, low=0.0, high=MAX_LIMIT_ACCEL, low_open=True, unit="m/s^2")
        checks.number("--max-decel", max_decel, low=0.0, high=MAX_LIMIT_ACCEL, low_open=True, unit="m/s^2")
        if maneuver is None:
            controller = "f110nav-raw" if raw else "f110nav"
            checks.check_rate("--rate", rate, profile, max_decel, controller, simulated=False)
        if record is not None:
            checks.output_file("--record", record, (".mcap",))
            checks.need_extra("logs", "--record")
        if learned is not None:
            checks.output_file("--learned", learned, (".toml",))
        if maneuver is not None:
            checks.input_file("--maneuver", maneuver, (".csv",))
        checks.distinct_outputs({"--record": record, "--learned": learned})
    from f110nav.ros.nav_node import NavSettings

    settings = NavSettings.from_car(
        profile, drive=drive, max_speed=max_speed, max_accel=max_accel, max_decel=max_decel,
        control_rate=rate, estimator=not raw, adapt=adapt,
    )  # fmt: skip
    try:
        nav = settings.build(profile)
        if goal is not None:
            validate_goal(goal, curvature, nav.limits)
    except ConfigError as error:
        _config_error(error)
    _check_cpu(cpu)
    plan = None
    if maneuver is not None:
        plan = _maneuver(maneuver)
    with _checked():
        checks.need_interfaces("ros nav")
    from f110nav.ros.nav_node import run_nav_node

    _dds_mode(network)
    try:
        with _dds_startup():
            run_nav_node(
                settings,
                goal=None if goal is None else (goal, curvature),
                car=profile,
                args=["f110nav", *ctx.args],
                record=None if record is None else str(record),
                maneuver=plan,
                cpu=cpu,
                learned=None if learned is None else str(learned),
            )
    except ConfigError as error:  # a --ros-args -p value the node refuses
        fail(f"parameter {error}")


def _check_cpu(cpu: int | None) -> None:
    """`--cpu`: one this process may use, or a one-line error naming those it may."""
    from f110nav.cpu import cpu_problem

    problem = None if cpu is None else cpu_problem("--cpu", cpu)
    if problem is not None:
        fail(problem)


def _maneuver(path: Path) -> tuple[Any, Any]:
    """(times [s], speeds [m/s]) of a t,cmd_velocity CSV (`f110nav excite`): finite, times increasing."""
    shown = f"--maneuver {str(path)!r}"
    try:
        header = path.read_text(encoding="utf-8-sig").partition("\n")[0]
        data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2, encoding="utf-8-sig")
    except (OSError, ValueError, UnicodeDecodeError) as error:
        fail(f"{shown} is not a t,cmd_velocity CSV ({' '.join(str(error).split())})")
    if [name.strip() for name in header.split(",")] != ["t", "cmd_velocity"] or data.shape[1] != 2:
        fail(f"{shown} must have the header t,cmd_velocity and two numbers a row (as `f110nav excite` writes)")
    times, speeds = data[:, 0], data[:, 1]
    if times.size == 0 or not (np.all(np.isfinite(data)) and np.all(np.diff(times) > 0)):
        fail(f"{shown} must hold finite rows with increasing times t")
    return times, speeds


@ros_app.command("sim", cls=_Command, context_settings=_ROS_ONLY)
def ros_sim(
    ctx: typer.Context,
    car: Annotated[
        str, typer.Option(help="Car preset (ut-automata, ut-automata-exact, real-car) or a profile .toml file.")
    ] = "ut-automata",
    seed: Annotated[int, typer.Option(help="Random seed of the simulated car [0, 2^32 - 1].")] = 0,
    sim_time: Annotated[bool, typer.Option("--sim-time", help="Publish /clock (run nodes with use_sim_time).")] = False,
    wheelbase: Annotated[float, typer.Option(help="Wheelbase for /drive steering angles [m], (0, 10].")] = 0.324,
    network: Annotated[
        bool,
        typer.Option(
            "--network", help="A real car: DDS on every interface, discovery SUBNET (README: Network exposure)."
        ),
    ] = False,
) -> None:
    """The simulator node: /odom, /sim/true_pose and /tf out; both drive conventions in (ROS arguments
    go after --ros-args)."""
    with _checked(car_file=True):
        profile = load_car(car)
    with _checked():
        checks.seed("--seed", seed)
        checks.number("--wheelbase", wheelbase, low=0.0, high=10.0, low_open=True, unit="m")
        checks.need_interfaces("ros sim")
    from f110nav.ros.sim_node import run_sim_node

    _dds_mode(network)
    with _dds_startup():
        run_sim_node(profile, seed=seed, wheelbase=wheelbase, sim_time=sim_time, args=["f110nav", *ctx.args])


def _dds_mode(network: bool) -> None:
    """Local mode (loopback only), or with --network DDS on every interface (discovery SUBNET unless
    ROS_AUTOMATIC_DISCOVERY_RANGE says otherwise, which is kept and noted)."""
    from f110nav.ros import configure_environment

    preset = os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE")
    configure_environment(network=True if network else None)
    if network and preset and preset != "SUBNET":
        _warn(f"--network: ROS_AUTOMATIC_DISCOVERY_RANGE={preset} from the environment is kept (discovery: {preset})")


@contextmanager
def _dds_startup() -> Iterator[None]:
    """rclpy's startup errors (RCLError: e.g. DDS-Security asked for but not built in) as one line."""
    try:
        yield
    except Exception as error:
        if type(error).__name__ != "RCLError":
            raise
        from f110nav.ros import startup_error

        fail(startup_error(error))


#: Fields the ROS tools name -> the argument or option a user typed.
_TOOL_OPTION_OF = {"distance": "DISTANCE", "curvature": "--curvature", "timeout": "--timeout", "count": "--count"}


def _run_tool(what: str, check: Callable[[], None], action: Callable[[], int]) -> NoReturn:
    """Run a `ros goal|status|param` tool: `check` its arguments (nothing started yet), then that
    ROS 2 and the interfaces import, then `action`. Errors are one line: a bad argument or a
    missing extra exit 2, what the graph did not do (ToolError) its code, usually 1."""
    from f110nav.ros.tools import ToolError

    try:
        check()
    except ConfigError as error:
        fail(f"{_TOOL_OPTION_OF.get(error.field, error.field)} must be {error.allowed}, got {error.value!r}")
    with _checked():
        checks.need_interfaces(what)
    try:
        code = action()
    except ConfigError as error:  # checked against the graph: a limit of the receiving node
        fail(f"{_TOOL_OPTION_OF.get(error.field, error.field)} must be {error.allowed}, got {error.value!r}")
    except ToolError as error:
        err_console.print(f"[red]error:[/red] {escape(str(error))}", highlight=False, soft_wrap=True)
        raise typer.Exit(code=error.code) from None
    raise typer.Exit(code=code)


def _print(line: str) -> None:
    print(line, flush=True)


@ros_app.command("goal", cls=_Command, context_settings={"ignore_unknown_options": True})
def ros_goal(
    distance: Annotated[float, typer.Argument(help="Distance to drive [m] along the arc (negative: backwards).")],
    curvature: Annotated[float, typer.Option(help="Arc curvature [1/m], + = left.")] = 0.0,
    topic: Annotated[str, typer.Option(help="Goal topic (f110nav_msgs/DriveGoal).")] = "/nav/goal",
    status_topic: Annotated[str, typer.Option(help="Status topic, for --wait.")] = "/nav/status",
    wait: Annotated[bool, typer.Option("--wait", help="Wait until the status reports this goal done.")] = False,
    timeout: Annotated[
        float, typer.Option(help="How long to wait for a subscriber, the acknowledgement and (--wait) each status [s].")
    ] = 10.0,
) -> None:
    """Send one goal to the navigation node (delivered: acknowledged by every subscriber), then exit."""
    from f110nav.ros.tools import check_goal, send_goal

    _run_tool(
        "ros goal",
        lambda: check_goal(distance, curvature, timeout),
        lambda: send_goal(
            distance, curvature, topic=topic, status_topic=status_topic, wait=wait, timeout=timeout, echo=_print
        ),
    )


@ros_app.command("status", cls=_Command)
def ros_status(
    as_json: Annotated[bool, typer.Option("--json", help="One JSON object per change, with every field.")] = False,
    topic: Annotated[str, typer.Option(help="Status topic (f110nav_msgs/NavStatus).")] = "/nav/status",
    count: Annotated[int | None, typer.Option(help="End after this many changes.")] = None,
    timeout: Annotated[float | None, typer.Option(help="End after this many seconds.")] = None,
) -> None:
    """Print the navigation node's status, one line per change of phase, done or reason (Ctrl-C ends)."""
    from f110nav.ros.tools import check_watch, watch_status

    _run_tool(
        "ros status",
        lambda: check_watch(count, timeout),
        lambda: watch_status(topic=topic, as_json=as_json, count=count, timeout=timeout, echo=_print),
    )


@ros_app.command("param", cls=_Command, context_settings={"ignore_unknown_options": True})
def ros_param(
    name: Annotated[str, typer.Argument(help="Parameter name, e.g. max_speed.")],
    value: Annotated[
        str | None, typer.Argument(help="New value, read as `ros2 param set` reads it (true, 2, 2.5, text).")
    ] = None,
    node: Annotated[str, typer.Option(help="The node whose parameter it is.")] = "f110nav_nav",
    timeout: Annotated[float, typer.Option(help="How long to wait for the node's parameter services [s].")] = 10.0,
) -> None:
    """Get a node's parameter, or set it through the node's parameter service (a refusal shows the node's reason)."""
    from f110nav.ros.tools import check_timeout, parameter

    _run_tool(
        "ros param",
        lambda: check_timeout(timeout),
        lambda: parameter(name, value, node=node, timeout=timeout, echo=_print),
    )


def _recorder(
    path: Path | None, settings: Callable[[type[DriveSettings]], DriveSettings], *, option: str = "--record"
) -> DriveRecorder | None:
    """A signal-safe recorder for `path` (None: no recording) with the drive's settings (the
    path and the extra were checked before)."""
    if path is None:
        return None
    from f110nav.logs.recorder import DriveRecorder
    from f110nav.logs.settings import DriveSettings

    try:
        return DriveRecorder(path, metadata=settings(DriveSettings).to_metadata())
    except OSError as error:
        fail(f"{option} {str(path)!r} cannot be written: {error.strerror}")


@contextmanager
def _recording(recorder: DriveRecorder | None) -> Iterator[None]:
    """Close `recorder` however the block ends; on SIGINT / SIGTERM (deferred by the recorder
    until the record being written is whole) say what the file holds and exit 128 + signal."""
    if recorder is None:
        yield
        return
    from f110nav.logs.recorder import RecordingStopped

    try:
        yield
    except RecordingStopped as stop:
        recorder.close()
        err_console.print(
            f"interrupted by {stop}: recording closed, {recorder.summary()}", highlight=False, soft_wrap=True,
            markup=False,
        )  # fmt: skip
        raise typer.Exit(code=128 + stop.signum) from None
    finally:
        recorder.close()


def _warn(message: str) -> None:
    err_console.print(f"[yellow]warning:[/yellow] {escape(message)}", highlight=False, soft_wrap=True)


def _car_with_latency(car: CarModel, sensor: float | None, actuation: float | None) -> CarModel:
    if sensor is None and actuation is None:
        return car
    latency = Latency(
        sensor=car.latency.sensor if sensor is None else sensor,
        actuation=car.latency.actuation if actuation is None else actuation,
    )
    return replace(car, latency=latency)


def _write_learned(result: DriveResult, car: CarModel, path: Path) -> str:
    """Write the learned model as a car profile; the line to print."""
    from f110nav.sim.presets import car_to_toml, learned_car

    if result.learned is None:
        return "learned car profile not written: the controller learned nothing"
    profile = learned_car(car, result.learned)
    description = result.learned.describe()
    try:
        path.write_text(car_to_toml(profile, description=description), encoding="utf-8")
    except OSError as error:
        fail(f"--learned: cannot write {path}: {error.strerror}")
    return f"learned car profile written to {path}"


def _with_faults(car: CarModel, *, odometry: dict[str, float | None], faults: dict[str, float | None]) -> CarModel:
    """The profile with the odometry errors and faults given on the command line."""
    odo: dict[str, Any] = {k: v for k, v in odometry.items() if v is not None}
    flt: dict[str, Any] = {k: v for k, v in faults.items() if v is not None}
    return replace(car, odometry=replace(car.odometry, **odo), faults=replace(car.faults, **flt))


def _pairs(option: str, text: str | None, names: tuple[str, ...], *, need: int) -> dict[str, float]:
    """Parse 'A,B[,C...]' into the named fields (at least `need` numbers)."""
    if text is None:
        return {}
    try:
        values = [float(part) for part in text.split(",")]
    except ValueError:
        fail(f"{option} must be {need} to {len(names)} comma-separated numbers ({', '.join(names)}), got {text!r}")
    if not need <= len(values) <= len(names):
        fail(f"{option} must be {need} to {len(names)} comma-separated numbers ({', '.join(names)}), got {text!r}")
    return dict(zip(names, values, strict=False))


def _write_plot(result: DriveResult, limits: MotionLimits, path: Path) -> str:
    from f110nav.report import plot_drive

    plot_drive(result, limits, path, title="")
    return f"plot written to {path}"


def command() -> Any:
    """The click command behind `f110nav`, every help text escaped for rich (so `[m/s]` and
    `[logs]` show as written, not as markup)."""
    root = typer.main.get_command(app)

    def escape_all(cmd: Any) -> None:
        for attr in ("help", "short_help", "epilog"):
            if isinstance(getattr(cmd, attr, None), str):
                setattr(cmd, attr, escape(getattr(cmd, attr)))
        for param in cmd.params:
            if isinstance(getattr(param, "help", None), str):
                param.help = escape(param.help)
        for sub in getattr(cmd, "commands", {}).values():
            escape_all(sub)

    escape_all(root)
    return root


def main() -> None:
    """Console entry point: click's usage errors become one line too."""
    logging.basicConfig(level=logging.WARNING, format="warning: %(message)s")
    try:
        code = command()(standalone_mode=False, prog_name="f110nav")
    except typer.Exit as done:
        sys.exit(done.exit_code)
    except _CLICK_ERROR as error:
        message = " ".join(str(getattr(error, "format_message", error.__str__)()).split())
        if not message:  # bare `f110nav`: the help was shown
            sys.exit(0)
        err_console.print(f"[red]error:[/red] {escape(message)}", highlight=False, soft_wrap=True)
        sys.exit(2)
    except (KeyboardInterrupt, typer.Abort):
        sys.exit(130)
    sys.exit(code if isinstance(code, int) else 0)


if __name__ == "__main__":
    main()
