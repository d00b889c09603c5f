"""The `f110nav` command line: thin wrapper over the core, the simulator and the reports.

Bad values end in one line naming the option and its allowed range, exit code 2, no traceback.
"""

from __future__ import annotations

import json
import sys
from dataclasses import replace
from pathlib import Path
from typing import Annotated, NoReturn

import typer
from rich.console import Console

from f110nav.baselines import SeedCheckpoint11
from f110nav.core.limits import Latency, MotionLimits
from f110nav.core.navigation import Controller, Navigation, validate_goal
from f110nav.errors import ConfigError
from f110nav.sim.car import CarModel
from f110nav.sim.closed_loop import run_drive
from f110nav.sim.presets import load_car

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
}
_CONTROLLERS = ("f110nav", "seed-1.1")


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
    controller: Annotated[str, typer.Option(help="Controller: f110nav or seed-1.1 (the course baseline).")] = "f110nav",
    seed: Annotated[int, typer.Option(help="Random seed of the simulated car.")] = 0,
    plot: Annotated[Path, typer.Option(help="Where to write the plot (PNG, SVG or PDF).")] = Path("drive.png"),
    no_plot: Annotated[bool, typer.Option("--no-plot", help="Do not write a plot.")] = False,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object instead of the table.")] = False,
) -> None:
    """Drive DISTANCE metres on the embedded simulator and report error, time and limits."""
    if controller not in _CONTROLLERS:
        fail(f"--controller: must be one of {', '.join(_CONTROLLERS)}, got {controller!r}")
    try:
        profile = load_car(car)
    except ConfigError as error:
        _config_error(error, car_file=True)
    try:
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
        result = run_drive(
            _controller(controller, limits, assumed, rate, car_model),
            car_model,
            distance=distance,
            curvature=curvature,
            limits=limits,
            control_rate=rate,
            seed=seed,
        )
    except ConfigError as error:
        _config_error(error)
    plot_note = ""
    if not no_plot:
        plot_note = _write_plot(result, limits, plot, f"{controller} on {car_model.name}")
    if as_json:
        summary = {"controller": controller, "car": car_model.name, **result.summary()}
        if not no_plot and not plot_note.startswith("plot skipped"):
            summary["plot"] = str(plot)
        print(json.dumps(summary))
        return
    from f110nav.report import summary_table

    console.print(summary_table(result, limits, title=f"{controller} on {car_model.name}: drive {distance:g} m"))
    if plot_note:
        console.print(plot_note)


def _car_with_latency(car: CarModel, sensor: float | None, actuation: float | None) -> CarModel:
    if sensor is None and actuation is None:
        return car
    latency = Latency(
        sensor=car.latency.sensor if sensor is None else sensor,
        actuation=car.latency.actuation if actuation is None else actuation,
    )
    return replace(car, latency=latency)


def _controller(name: str, limits: MotionLimits, latency: Latency, rate: float, car: CarModel) -> Controller:
    if name == "seed-1.1":
        return SeedCheckpoint11(limits, latency, control_rate=rate)
    return Navigation(limits=limits, latency=latency, control_rate=rate, speed_loop=car.controller_speed_loop())


def _write_plot(result: object, limits: MotionLimits, path: Path, title: str) -> str:
    try:
        import matplotlib  # noqa: F401

        from f110nav.report import plot_drive
    except ImportError:
        return "plot skipped: matplotlib is not installed (pip install 'f110nav[plot]')"
    from f110nav.sim.closed_loop import DriveResult

    assert isinstance(result, DriveResult)
    if path.suffix.lower() not in (".png", ".svg", ".pdf"):
        fail(f"--plot: must end in .png, .svg or .pdf, got {str(path)!r}")
    plot_drive(result, limits, path, title="")
    return f"plot written to {path}"


#: click's ClickException, wherever this typer version keeps it (click itself or typer._click).
_CLICK_ERROR: type[Exception] = next(c for c in typer.BadParameter.__mro__ if c.__name__ == "ClickException")


def main() -> None:
    """Console entry point: click's usage errors become one line too."""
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
