"""The `f110nav` command line: thin wrapper over the core, the simulator and the reports.

Bad values end in one line naming the option and its allowed range, exit code 2, no traceback.
"""

from __future__ import annotations

import json
import logging
import math
import os
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, NoReturn

import numpy as np
import typer
from rich.console import Console

from f110nav.baselines.ruckig_online import load_ruckig
from f110nav.controllers import CONTROLLERS, make_controller
from f110nav.core.limits import Latency, MotionLimits
from f110nav.core.navigation import Controller, validate_goal
from f110nav.errors import ConfigError, require_range
from f110nav.sim.car import CarModel
from f110nav.sim.closed_loop import DriveResult, run_drive
from f110nav.sim.presets import load_car, navigation_for

if TYPE_CHECKING:
    from f110nav.logs.identify import Identification, Problem
    from f110nav.logs.recorder import DriveRecorder
    from f110nav.logs.settings import DriveSettings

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


def fail(message: str) -> NoReturn:
    """One line on stderr, exit code 2."""
    err_console.print(f"[red]error:[/red] {message}", highlight=False, soft_wrap=True)
    raise typer.Exit(code=2)


def _config_error(error: ConfigError, *, assumed: bool = False, car_file: bool = False) -> NoReturn:
    option = _OPTION_OF.get(error.field, f"--car {error.field}" if car_file else error.field)
    if assumed and option in ("--sensor-latency", "--actuation-latency"):
        option = option.replace("--", "--assume-", 1)
    fail(f"{option} must be {error.allowed}, got {error.value!r}")


@app.callback()
def _root() -> None:
    """f110nav: drive an F1/10 car a commanded distance in minimum time."""


@app.command(context_settings={"ignore_unknown_options": True})
def drive(
    distance: Annotated[float, typer.Argument(help="Signed distance to drive [m] (negative: backwards).")],
    max_speed: Annotated[float, typer.Option(help="Speed limit [m/s].")] = 1.0,
    max_accel: Annotated[float, typer.Option(help="Acceleration limit [m/s^2].")] = 4.0,
    max_decel: Annotated[float, typer.Option(help="Deceleration limit [m/s^2].")] = 4.0,
    curvature: Annotated[float, typer.Option(help="Arc curvature [1/m], + = left.")] = 0.0,
    rate: Annotated[float, typer.Option(help="Control rate [Hz].")] = 20.0,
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
        str, typer.Option(help="Car preset (ut-automata, real-car) or a profile .toml file.")
    ] = "ut-automata",
    controller: Annotated[
        str,
        typer.Option(
            help="Controller: f110nav, or a baseline: seed-1.1 / seed-1.2 (the course's), ruckig (needs the extra)."
        ),
    ] = "f110nav",
    raw: Annotated[bool, typer.Option("--raw", help="f110nav on raw odometry (no state estimator).")] = False,
    adapt: Annotated[
        bool, typer.Option("--adapt/--no-adapt", help="f110nav learns the car's dead time and speed loop as it drives.")
    ] = True,
    learned: Annotated[
        Path | None, typer.Option(help="Write what f110nav learned of the car as a car profile (.toml).")
    ] = None,
    seed: Annotated[int, typer.Option(help="Random seed of the simulated car.")] = 0,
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
        float | None, typer.Option(help="Fraction of odometry messages lost.", rich_help_panel=_FAULTS)
    ] = None,
    burst_rate: Annotated[
        float | None, typer.Option(help="Chance per message of a 0.2 s loss burst.", rich_help_panel=_FAULTS)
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
    plot: Annotated[Path, typer.Option(help="Where to write the plot (PNG, SVG or PDF).")] = Path("drive.png"),
    no_plot: Annotated[bool, typer.Option("--no-plot", help="Do not write a plot.")] = False,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object instead of the table.")] = False,
    record: Annotated[
        Path | None, typer.Option(help="Record the drive as a ROS 2 MCAP file (needs the `logs` extra).")
    ] = None,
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
    if controller not in CONTROLLERS:
        fail(f"--controller: must be one of {', '.join(CONTROLLERS)}, got {controller!r}")
    try:
        profile = load_car(car)
    except ConfigError as error:
        _config_error(error, car_file=True)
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
    try:
        drive_controller = _controller(controller, limits, assumed, rate, car_model, raw=raw, adapt=adapt)
    except ConfigError as error:
        _config_error(error)
    recorder = _recorder(record, lambda settings: settings(
        source="drive", controller="f110nav-raw" if raw and controller == "f110nav" else controller,
        car=car_model, control_rate=rate, limits=limits, latency=assumed, goal=(distance, curvature), seed=seed,
        adapt=adapt,
    ))  # fmt: skip
    live = _drive_view(limits, f"drive {distance:g} m: {controller} on {car_model.name}") if view else None
    with _recording(recorder):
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
            )
        except ConfigError as error:
            _config_error(error)
    if live is not None:
        live.finish(result)
    plot_note = ""
    if not no_plot:
        plot_note = _write_plot(result, limits, plot)
    learned_note = ""
    if learned is not None:
        learned_note = _write_learned(result, car_model, learned)
    if as_json:
        summary = {"controller": controller, "car": car_model.name, **result.summary()}
        if not no_plot and not plot_note.startswith("plot skipped"):
            summary["plot"] = str(plot)
        print(json.dumps(summary), flush=True)
        if live is not None:
            live.hold()
        return
    from f110nav.report import summary_table

    console.print(summary_table(result, limits, title=f"{controller} on {car_model.name}: drive {distance:g} m"))
    for note in (plot_note, learned_note):
        if note:
            console.print(note, markup=False, highlight=False)
    if live is not None:
        live.hold()


@app.command()
def excite(
    out: Annotated[Path, typer.Option(help="Where to write the manoeuvre (CSV: t, cmd_velocity).")] = Path(
        "maneuver.csv"
    ),
    rate: Annotated[float, typer.Option(help="Command rate [Hz].")] = 20.0,
    simulate: Annotated[
        Path | None, typer.Option(help="Also drive it on the embedded car and record this MCAP log.")
    ] = None,
    car: Annotated[str, typer.Option(help="Car to simulate (preset or .toml).")] = "real-car",
    seed: Annotated[int, typer.Option(help="Random seed of the simulated car.")] = 0,
) -> None:
    """Write the standard identification manoeuvre (speed steps up and down, held to settle)."""
    from f110nav.logs.identify import excitation

    try:
        require_range("--rate", rate, low=1.0, high=1000.0, unit="Hz")
    except ConfigError as error:
        fail(str(error))
    times, speeds = excitation(rate)
    out.write_text("t,cmd_velocity\n" + "".join(f"{t:.4f},{v:.4f}\n" for t, v in zip(times, speeds, strict=True)))
    console.print(f"manoeuvre: {times.size} commands over {times[-1]:.1f} s written to {out}")
    if simulate is None:
        return
    from f110nav.logs.excite import run_excitation

    try:
        profile = load_car(car)
    except ConfigError as error:
        _config_error(error, car_file=True)
    recorder = _recorder(
        simulate,
        lambda settings: settings(source="excite", controller="manoeuvre", car=profile, control_rate=rate, seed=seed),
        option="--simulate",
    )
    with _recording(recorder):
        run_excitation(profile, seed=seed, rate=rate, observer=recorder)
    console.print(f"simulated on {profile.name}: log recorded to {simulate}")


@app.command()
def identify(
    log: Annotated[Path, typer.Argument(help="The excitation log: .mcap, a rosbag2 folder, a ROS 1 .bag or .csv.")],
    out: Annotated[Path, typer.Option(help="Where to write the identified car profile (.toml).")] = Path("car.toml"),
    true_distance: Annotated[
        float | None, typer.Option(help="The distance the car really drove [m] (measured): gives the odometry scale.")
    ] = None,
    plot: Annotated[Path | None, typer.Option(help="Plot of measured vs model speed (PNG/SVG/PDF).")] = None,
    force: Annotated[
        bool,
        typer.Option(
            "--force",
            help="Write the profile although a check failed (units, residual, bound, excitation; non-finite "
            "messages are then left out): the problems become warnings.",
        ),
    ] = False,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object instead of the table.")] = False,
) -> None:
    """Identify dead time, speed loop, odometry rate, noise and scale from one excitation log.

    Refused (exit 2, one line naming each problem, no profile written) unless --force: non-finite
    values, implausible units, a residual far above the odometry noise, parameters at their
    bounds, parameters the manoeuvre did not excite.
    """
    from f110nav.logs.identify import IdentificationError, Problem, check_units, model_speed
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
    try:
        result = fit(speed_log, true_distance=true_distance)
    except IdentificationError as error:
        stop(str(error))
    except ConfigError as error:
        fail(str(error))
    report.update(_identification_json(result))
    if gates := [p for p in result.problems if p.gate != "units"]:  # units: refused above
        refuse(gates)
    car_model = result.car(name=f"identified from {log.name}")
    try:
        out.write_text(car_profile_toml(car_model, description=f"identified by f110nav from {log.name}"))
    except OSError as error:
        fail(f"--out {str(out)!r} cannot be written: {error.strerror}")
    report["written"] = str(out)
    if as_json:
        print(json.dumps(report))
    else:
        console.print(_identification_table(result, log, true_distance is not None))
        console.print(f"car profile written to {out}")
    if plot is not None:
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
        fig.savefig(plot, dpi=110)
        plt.close(fig)
        if not as_json:
            console.print(f"fit plot written to {plot}")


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

    table = Table(title=f"identified from {log}")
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


@app.command()
def replay(
    log: Annotated[Path, typer.Argument(help="A drive log: .mcap, a rosbag2 folder, a ROS 1 .bag or .csv.")],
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
    plot: Annotated[Path | None, typer.Option(help="Plot of would-have-commanded vs sent.")] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object instead of the table.")] = False,
) -> None:
    """Re-run f110nav on a log: goals, odometry and commands in the log's order; would-command vs sent.

    On an f110nav recording the controller is rebuilt from the recording's settings (car
    profile, limits, rate, assumed latency; each overridable), so the commands come out
    bit-identical. Duplicated or out-of-order odometry is left for the controller to reject.
    """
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
        profile = settings.car if car is None and settings is not None else load_car(car or "ut-automata")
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
        with _rejections_counted_not_logged():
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

        table = Table(title=f"replay of {log}")
        table.add_column("quantity")
        table.add_column("value", justify="right")
        table.add_row("controller settings from", str(summary["settings"]))
        table.add_row("goal", f"{result.goal:.4f} m at {summary['curvature_per_m']:g} 1/m (from {goal_source})")
        table.add_row("commands compared", str(result.time.size))
        table.add_row("identical (bit for bit)", f"{result.identical} of {result.time.size}")
        table.add_row("rms (would - sent)", f"{result.rms_difference:.4f} m/s")
        table.add_row("max |would - sent|", f"{result.max_difference:.4f} m/s")
        sent_peak = np.max(np.abs(result.sent)) if result.sent.size else 0.0
        would_peak = np.max(np.abs(result.would)) if result.would.size else 0.0
        table.add_row("peak sent / would", f"{sent_peak:.3f} / {would_peak:.3f} m/s")
        table.add_row("odometry rejected by the controller", str(result.rejected_odometry))
        table.add_row("last phase", result.phases[-1] if result.phases else "-")
        console.print(table)
    if plot is not None:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(9, 4), constrained_layout=True)
        ax.step(result.time, result.sent, where="post", label="sent (log)")
        ax.step(result.time, result.would, where="post", label="f110nav would command")
        ax.set_xlabel("time [s]")
        ax.set_ylabel("velocity command [m/s]")
        ax.legend()
        fig.savefig(plot, dpi=110)
        plt.close(fig)
        if not as_json:
            console.print(f"plot written to {plot}")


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


@logs_app.command("recover")
def logs_recover(
    broken: Annotated[Path, typer.Argument(help="An MCAP file that was never closed (a killed recording).")],
    fixed: Annotated[Path, typer.Argument(help="Where to write the recovered, closed MCAP file.")],
) -> None:
    """Copy every whole message of BROKEN into FIXED, a closed MCAP file every reader opens."""
    from f110nav.logs.recover import RecoveryError, recover

    if not broken.is_file():
        fail(f"BROKEN {str(broken)!r} is not a file")
    if fixed.exists() and fixed.resolve() == broken.resolve():
        fail("FIXED must be another file than BROKEN")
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
    )


_SWEEP_CAPTION = "viol.: drives with a limit violation; over.: passed the goal by > 1 mm; done: controller finished"


@app.command()
def sweep(
    spec: Annotated[Path, typer.Argument(help="Sweep spec (.toml): [sweep], [axes], [plot] tables.")],
    out: Annotated[Path, typer.Option(help="CSV with one row per drive.")] = Path("results.csv"),
    plot: Annotated[Path | None, typer.Option(help="Heatmap of error and T - T* (PNG, SVG or PDF).")] = None,
    executor: Annotated[str, typer.Option(help="local (this machine's cores) or dask.")] = "local",
    scheduler: Annotated[
        str | None, typer.Option(help="Dask scheduler address (default: a LocalCluster on 127.0.0.1).")
    ] = None,
    workers: Annotated[int, typer.Option(help="Worker processes (local pool or LocalCluster).")] = 2,
) -> None:
    """Run every scenario of SPEC; write the CSV, print a summary table, optionally a heatmap."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from f110nav.sweep import EXECUTORS, load_spec, plan_chunks, run_dask, run_local
    from f110nav.sweep.output import SUMMARY_COLUMNS, summary, write_csv, write_heatmap

    if executor not in EXECUTORS:
        fail(f"--executor must be one of {', '.join(EXECUTORS)}, got {executor!r}")
    if scheduler is not None and executor != "dask":
        fail("--scheduler needs --executor dask")
    if not 1 <= workers <= 256:
        fail(f"--workers must be a whole number in [1, 256], got {workers}")
    try:
        parsed = load_spec(spec)
        tasks = plan_chunks(parsed.scenarios, parsed.engine, parsed.chunk)
    except ConfigError as error:
        fail(f"{spec}: {error.field} must be {error.allowed}, got {error.value!r}")
    if plot is not None and parsed.plot_axes is None:
        fail(f"--plot needs two axes: set [plot] x and y in {spec} (or vary two axes)")
    if plot is not None and plot.suffix.lower() not in (".png", ".svg", ".pdf"):
        fail(f"--plot must end in .png, .svg or .pdf, got {str(plot)!r}")
    if plot is not None:
        try:
            import matplotlib  # noqa: F401
        except ImportError:
            fail("--plot needs matplotlib: pip install 'f110nav[plot]'")
    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
    with Progress(*columns, console=err_console, transient=False) as bar:
        job = bar.add_task(f"sweep ({executor})", total=len(parsed.scenarios))

        def advance(n: int) -> None:
            bar.advance(job, n)

        try:
            if executor == "dask":
                rows = run_dask(tasks, scheduler=scheduler, workers=workers, progress=advance)
            else:
                rows = run_local(tasks, workers=workers, progress=advance)
        except ConfigError as error:
            fail(f"{error.field} must be {error.allowed}")
    write_csv(rows, out)
    from rich.table import Table

    table = Table(title=f"{spec.name}: {len(rows)} drives -> {out}", caption=_SWEEP_CAPTION)
    for name in SUMMARY_COLUMNS:
        table.add_column(name, justify="left" if name == "controller" else "right", no_wrap=name == "controller")
    for line in summary(rows):
        table.add_row(*line)
    console.print(table)
    if plot is not None and parsed.plot_axes is not None:
        write_heatmap(rows, *parsed.plot_axes, plot)
        console.print(f"heatmap: {plot}")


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
) -> None:
    """Watch drives in the browser: live from a ROS 2 graph (`ros nav`, `ros sim`, a car) or a log replayed.

    Extra arguments go to ROS (e.g. --ros-args -r __ns:=/car1).
    """
    from rich.markup import escape

    if port is not None and not 0 <= port <= 65535:
        fail(f"--port must be a whole number in [0, 65535], got {port}")
    if log is not None and not log.exists():
        fail(f"LOG {str(log)!r}: no such file or folder")
    try:
        from f110nav.view.app import MissingExtraError, exposure_warning, require, serve_log, serve_ros

        require()
    except MissingExtraError as error:
        fail(escape(f"f110nav view {error}"))
    warning = exposure_warning(host)
    if warning:
        _warn(warning)

    def say(line: str) -> None:
        console.print(line, markup=False, highlight=False, soft_wrap=True)

    try:
        if log is not None:
            from f110nav.view.sources import LogError

            try:
                serve_log(log, host=host, port=port, say=say)
            except LogError as error:
                fail(escape(f"cannot show {log}: {error}"))
        else:
            try:
                import rclpy  # noqa: F401
            except ImportError:
                fail(escape("f110nav view without a LOG listens to ROS 2 and needs rclpy: pip install 'f110nav[ros]'"))
            serve_ros(host=host, port=port, nav_node=nav_node, wheelbase=wheelbase, args=["f110nav", *ctx.args],
                      say=say)  # fmt: skip
    except OSError as error:
        fail(f"cannot serve the view on {host}:{port}: {error.strerror or error}")


def _drive_view(limits: MotionLimits, title: str) -> Any:
    """`drive --view`: the page, up and waiting for a browser (a one-line error without the extra)."""
    from rich.markup import escape

    try:
        from f110nav.view.app import DriveView, MissingExtraError, require

        require()
    except MissingExtraError as error:
        fail(escape(f"--view {error}"))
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


@ros_app.command("build-interfaces")
def ros_build_interfaces() -> None:
    """Build amrl_msgs, ackermann_msgs, tf2_msgs and f110nav_msgs into this environment if missing."""
    from f110nav.ros.interfaces import InterfaceBuildError, ensure_interfaces

    try:
        ensure_interfaces(log=console.print)
    except InterfaceBuildError as error:
        fail(str(error))


@ros_app.command("nav", context_settings={"ignore_unknown_options": True, "allow_extra_args": True})
def ros_nav(
    ctx: typer.Context,
    goal: Annotated[float | None, typer.Option(help="Drive this far [m] as soon as odometry arrives.")] = None,
    curvature: Annotated[float, typer.Option(help="Curvature of the --goal arc [1/m].")] = 0.0,
    car: Annotated[str, typer.Option(help="Car profile the controller is told (preset or .toml).")] = "ut-automata",
    drive: Annotated[str, typer.Option(help="Drive convention: amrl or ackermann.")] = "amrl",
    max_speed: Annotated[float, typer.Option(help="Speed limit [m/s].")] = 1.0,
    max_accel: Annotated[float, typer.Option(help="Acceleration limit [m/s^2].")] = 4.0,
    max_decel: Annotated[float, typer.Option(help="Deceleration limit [m/s^2].")] = 4.0,
    rate: Annotated[float, typer.Option(help="Control rate [Hz].")] = 20.0,
    raw: Annotated[bool, typer.Option("--raw", help="No state estimator.")] = False,
    record: Annotated[Path | None, typer.Option(help="Record odometry, commands and status (.mcap).")] = None,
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
) -> None:
    """The navigation node (extra arguments go to ROS, e.g. --ros-args -p wheelbase:=0.33)."""
    from f110nav.ros.nav_node import NavSettings, run_nav_node

    try:
        profile = load_car(car)
    except ConfigError as error:
        _config_error(error, car_file=True)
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
    if record is not None and record.suffix != ".mcap":
        fail(f"--record must end in .mcap, got {str(record)!r}")
    if cpu is not None:
        if not hasattr(os, "sched_getaffinity"):
            fail("--cpu needs Linux (CPU affinity); leave it out here")
        allowed = sorted(os.sched_getaffinity(0))
        if cpu not in allowed:
            fail(f"--cpu must be one of the CPUs this process may use ({', '.join(map(str, allowed))}), got {cpu}")
    plan = None
    if maneuver is not None:
        try:
            data = np.loadtxt(maneuver, delimiter=",", skiprows=1, ndmin=2)
            plan = (data[:, 0], data[:, 1])
        except (OSError, ValueError, IndexError) as error:
            fail(f"--maneuver {str(maneuver)!r} is not a t,cmd_velocity CSV ({error})")
    try:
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


@ros_app.command("sim", context_settings={"ignore_unknown_options": True, "allow_extra_args": True})
def ros_sim(
    ctx: typer.Context,
    car: Annotated[
        str, typer.Option(help="Car preset (ut-automata, real-car) or a profile .toml file.")
    ] = "ut-automata",
    seed: Annotated[int, typer.Option(help="Random seed of the simulated car.")] = 0,
    sim_time: Annotated[bool, typer.Option("--sim-time", help="Publish /clock (run nodes with use_sim_time).")] = False,
    wheelbase: Annotated[float, typer.Option(help="Wheelbase for /drive steering angles [m].")] = 0.324,
) -> None:
    """The simulator node: /odom, /sim/true_pose and /tf out; both drive conventions in."""
    from f110nav.ros.sim_node import run_sim_node

    try:
        profile = load_car(car)
    except ConfigError as error:
        _config_error(error, car_file=True)
    run_sim_node(profile, seed=seed, wheelbase=wheelbase, sim_time=sim_time, args=["f110nav", *ctx.args])


def _recorder(
    path: Path | None, settings: Callable[[type[DriveSettings]], DriveSettings], *, option: str = "--record"
) -> DriveRecorder | None:
    """A signal-safe recorder for `path` (None: no recording) with the drive's settings."""
    if path is None:
        return None
    if path.suffix != ".mcap":
        fail(f"{option} must end in .mcap, got {str(path)!r}")
    try:
        from f110nav.logs.recorder import DriveRecorder
        from f110nav.logs.settings import DriveSettings
    except ImportError:
        fail(f"{option} needs rosbags and mcap: pip install 'f110nav[logs]'")
    try:
        return DriveRecorder(path, metadata=settings(DriveSettings).to_metadata())
    except ImportError:
        fail(f"{option} needs rosbags and mcap: pip install 'f110nav[logs]'")
    except OSError as error:
        fail(f"{option} {str(path)!r} cannot be written: {error.strerror}")


@contextmanager
def _recording(recorder: DriveRecorder | None) -> Iterator[None]:
    """Close `recorder` however the block ends; on SIGINT / SIGTERM (deferred by the recorder
    until the record being written is whole) say what the file holds and exit 128 + signal."""
    from f110nav.logs.recorder import RecordingStopped

    try:
        yield
    except RecordingStopped as stop:
        if recorder is None:
            raise
        recorder.close()
        err_console.print(
            f"interrupted by {stop}: recording closed, {recorder.summary()}", highlight=False, soft_wrap=True
        )
        raise typer.Exit(code=128 + stop.signum) from None
    finally:
        if recorder is not None:
            recorder.close()


def _warn(message: str) -> None:
    err_console.print(f"[yellow]warning:[/yellow] {message}", highlight=False, soft_wrap=True)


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
        fail("--learned needs a controller that learns (f110nav with --adapt)")
    profile = learned_car(car, result.learned)
    description = result.learned.describe()
    try:
        path.write_text(car_to_toml(profile, description=description), encoding="utf-8")
    except OSError as error:
        fail(f"--learned: cannot write {path}: {error.strerror}")
    return f"learned car profile written to {path}"


def _controller(
    name: str,
    limits: MotionLimits,
    latency: Latency,
    rate: float,
    car: CarModel,
    *,
    raw: bool = False,
    adapt: bool = True,
) -> Controller:
    if name == "f110nav" and raw:
        name = "f110nav-raw"
    if name == "ruckig":
        try:
            load_ruckig()
        except ConfigError as error:
            fail(f"--controller ruckig needs {error.allowed}")
    return make_controller(name, car=car, limits=limits, control_rate=rate, latency=latency, adapt=adapt)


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
    try:
        import matplotlib  # noqa: F401

        from f110nav.report import plot_drive
    except ImportError:
        return "plot skipped: matplotlib is not installed (pip install 'f110nav[plot]')"
    if path.suffix.lower() not in (".png", ".svg", ".pdf"):
        fail(f"--plot: must end in .png, .svg or .pdf, got {str(path)!r}")
    plot_drive(result, limits, path, title="")
    return f"plot written to {path}"


#: click's ClickException, wherever this typer version keeps it (click itself or typer._click).
_CLICK_ERROR: type[Exception] = next(c for c in typer.BadParameter.__mro__ if c.__name__ == "ClickException")


def main() -> None:
    """Console entry point: click's usage errors become one line too."""
    logging.basicConfig(level=logging.WARNING, format="warning: %(message)s")
    try:
        code = app(standalone_mode=False)
    except typer.Exit as done:
        sys.exit(done.exit_code)
    except _CLICK_ERROR as error:
        message = str(getattr(error, "format_message", error.__str__)())
        if not message:  # bare `f110nav`: the help was shown
            sys.exit(0)
        err_console.print(f"[red]error:[/red] {message}", highlight=False, soft_wrap=True)
        sys.exit(2)
    except (KeyboardInterrupt, typer.Abort):
        sys.exit(130)
    sys.exit(code if isinstance(code, int) else 0)


if __name__ == "__main__":
    main()
