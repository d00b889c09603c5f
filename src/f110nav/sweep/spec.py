"""Sweep specifications (TOML): which scenarios to run, validated key by key.

    [sweep]
    mode = "grid"          # grid: every combination; random: `samples` draws
    samples = 1000         # random mode
    seed = 0               # random draws and the noise seeds
    repeats = 1            # grid mode: noise seeds per grid point
    engine = "auto"        # auto: batch engine where it applies; single: car by car
    chunk = 0              # scenarios per task (0: automatic)

    [axes]                 # each a list of values (random mode also {min = a, max = b})
    controller = ["f110nav", "seed-1.2"]
    distance = [0.5, 2.0]
    latency_error = {min = -0.2, max = 0.2}

    [plot]                 # heatmap axes (default: the first two axes that vary)
    x = "distance"
    y = "latency_error"

An axis left out takes its default; `latency_*`, noise and scale axes default to the preset's
values. The controller assumes latency = true latency * (1 + latency_error).

Before any scenario is built, the spec is checked as a whole: its size (refused before the
grid is expanded), and the combinations its axes make (assumed latency within its bound, speed
limits within each car's, control rates each car and controller can take, every drive within
the simulated-time bound, the extras the controllers need). In random mode a range counts
with both ends, so every drawn scenario lies within what was checked.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from functools import cache, lru_cache
from itertools import product
from pathlib import Path
from typing import Any

import numpy as np

from f110nav import checks
from f110nav.controllers import CONTROLLERS
from f110nav.core.limits import MAX_LATENCY_S, Latency, MotionLimits
from f110nav.errors import ConfigError, require_range
from f110nav.sim.car import CarModel
from f110nav.sim.presets import load_car, preset_names


@dataclass(frozen=True)
class Axis:
    """A sweep axis: its default, its allowed range [low, high] and unit (numbers only)."""

    default: object
    low: float = -math.inf
    high: float = math.inf
    unit: str = ""


#: None means "the preset's value".
AXES: dict[str, Axis] = {
    "controller": Axis("f110nav"),
    "preset": Axis("ut-automata"),
    "distance": Axis(2.0, -1e4, 1e4, "m"),
    "max_speed": Axis(1.0, 1e-3, 50.0, "m/s"),
    "max_accel": Axis(4.0, 1e-3, 100.0, "m/s^2"),
    "max_decel": Axis(4.0, 1e-3, 100.0, "m/s^2"),
    "control_rate": Axis(20.0, 1.0, 1000.0, "Hz"),
    "latency_sensor": Axis(None, 0.0, MAX_LATENCY_S, "s"),
    "latency_actuation": Axis(None, 0.0, MAX_LATENCY_S, "s"),
    "latency_error": Axis(0.0, -0.9, 2.0, "(relative)"),
    "position_noise": Axis(None, 0.0, 1.0, "m"),
    "speed_noise": Axis(None, 0.0, 1.0, "(relative)"),
    "scale_error": Axis(None, -0.5, 0.5, "(relative)"),
}
_SWEEP_KEYS = {"mode", "samples", "seed", "repeats", "engine", "chunk"}
ENGINES = ("auto", "single", "batch")
#: The most scenarios one sweep may hold (grids are counted before they are expanded).
MAX_SCENARIOS = 10**7


@dataclass(frozen=True)
class Scenario:
    """One drive of a sweep; `index` orders the CSV, `seed` drives the car's noise."""

    index: int
    seed: int
    controller: str
    preset: str
    distance: float
    max_speed: float
    max_accel: float
    max_decel: float
    control_rate: float
    latency_sensor: float | None
    latency_actuation: float | None
    latency_error: float
    position_noise: float | None
    speed_noise: float | None
    scale_error: float | None

    def car(self) -> CarModel:
        """The true car: the preset with this scenario's latency and odometry errors."""
        return _car(
            self.preset,
            self.latency_sensor,
            self.latency_actuation,
            self.position_noise,
            self.speed_noise,
            self.scale_error,
        )

    def limits(self) -> MotionLimits:
        return MotionLimits(self.max_speed, self.max_accel, self.max_decel)

    def assumed_latency(self, car: CarModel) -> Latency:
        factor = 1.0 + self.latency_error
        return Latency(car.latency.sensor * factor, car.latency.actuation * factor)

    def values(self) -> dict[str, object]:
        """The scenario's columns (None: the preset's value, written as an empty cell)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}


@dataclass(frozen=True)
class SweepSpec:
    mode: str
    scenarios: tuple[Scenario, ...]
    engine: str
    chunk: int
    plot_axes: tuple[str, str] | None
    varying: tuple[str, ...]  # axes with more than one value


def load_spec(path: Path, *, max_sim_time: float = checks.MAX_SIM_TIME_S) -> SweepSpec:
    """Read and validate a spec file; ConfigError names the offending key."""
    try:
        data = tomllib.loads(path.read_text())
    except OSError as error:
        raise ConfigError("SPEC", "a readable TOML file", f"{path} ({error.strerror})") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as error:
        raise ConfigError("SPEC", "valid TOML", f"{path}: {error}") from None
    return parse_spec(data, max_sim_time=max_sim_time)


def parse_spec(data: Mapping[str, Any], *, max_sim_time: float = checks.MAX_SIM_TIME_S) -> SweepSpec:
    for key in data:
        if key not in ("sweep", "axes", "plot"):
            raise ConfigError(key, "one of the tables [sweep], [axes], [plot]", key)
    sweep = _table(data, "sweep")
    for key in sweep:
        if key not in _SWEEP_KEYS:
            raise ConfigError(f"sweep.{key}", "one of " + ", ".join(sorted(_SWEEP_KEYS)), key)
    mode = sweep.get("mode", "grid")
    if mode not in ("grid", "random"):
        raise ConfigError("sweep.mode", '"grid" or "random"', mode)
    engine = sweep.get("engine", "auto")
    if engine not in ENGINES:
        raise ConfigError("sweep.engine", "one of " + ", ".join(ENGINES), engine)
    seed = _int(sweep, "seed", 0, 0, 2**31)
    chunk = _int(sweep, "chunk", 0, 0, 10**7)
    axes = _table(data, "axes")
    for key in axes:
        if key not in AXES:
            raise ConfigError(f"axes.{key}", "one of " + ", ".join(AXES), key)
    if mode == "grid":
        if "samples" in sweep:
            raise ConfigError(
                "sweep.samples", "only in random mode (grid mode runs every combination)", sweep["samples"]
            )
        repeats = _int(sweep, "repeats", 1, 1, 10**6)
        values = {name: _grid_values(name, axes.get(name)) for name in AXES}
        count = math.prod(len(v) for v in values.values()) * repeats
        if count > MAX_SCENARIOS:
            sizes = " x ".join(str(len(v)) for v in values.values() if len(v) > 1)
            raise ConfigError("axes", f"at most {MAX_SCENARIOS:,} scenarios in all", f"{sizes} x {repeats} = {count:,}")
        check_combinations(values, max_sim_time=max_sim_time)
        combos = list(product(*values.values()))
        rows = [dict(zip(AXES, combo, strict=True)) for combo in combos for _ in range(repeats)]
        varying = tuple(n for n, v in values.items() if len(v) > 1)
    else:
        if "repeats" in sweep:
            raise ConfigError("sweep.repeats", "only in grid mode (random mode draws `samples`)", sweep["repeats"])
        samples = _int(sweep, "samples", 100, 1, MAX_SCENARIOS)
        check_combinations({name: _candidates(name, axes.get(name)) for name in AXES}, max_sim_time=max_sim_time)
        rng = np.random.default_rng(seed)
        columns = {name: _draw(name, axes.get(name), samples, rng) for name in AXES}
        rows = [{name: columns[name][i] for name in AXES} for i in range(samples)]
        varying = tuple(n for n in AXES if isinstance(axes.get(n), dict) or len(_grid_values(n, axes.get(n))) > 1)
    scenarios = tuple(Scenario(index=i, seed=seed * 10_000_019 + i, **row) for i, row in enumerate(rows))  # type: ignore[arg-type]
    return SweepSpec(mode, scenarios, str(engine), chunk, _plot_axes(_table(data, "plot"), varying), varying)


def _table(data: Mapping[str, Any], name: str) -> dict[str, Any]:
    table = data.get(name, {})
    if not isinstance(table, dict):
        raise ConfigError(name, f"a table [{name}]", table)
    return table


def _int(table: Mapping[str, Any], key: str, default: int, low: int, high: int) -> int:
    value = table.get(key, default)
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise ConfigError(f"sweep.{key}", f"a whole number in [{low}, {high}]", value)
    return value


def _check_value(name: str, value: object, where: str) -> object:
    axis = AXES[name]
    if name == "controller":
        if value not in CONTROLLERS:
            raise ConfigError(where, "one of " + ", ".join(CONTROLLERS), value)
        return value
    if name == "preset":
        if value not in preset_names():
            raise ConfigError(where, "one of the presets " + ", ".join(preset_names()), value)
        return value
    return require_range(where, value, low=axis.low, high=axis.high, unit=axis.unit)


def _grid_values(name: str, given: object) -> list[object]:
    if given is None:
        return [AXES[name].default]
    if isinstance(given, dict):
        raise ConfigError(
            f"axes.{name}", 'a list of values in grid mode ({min, max} ranges need mode = "random")', given
        )
    items = given if isinstance(given, list) else [given]
    if not items:
        raise ConfigError(f"axes.{name}", "a non-empty list", given)
    return [_check_value(name, v, f"axes.{name}[{i}]") for i, v in enumerate(items)]


def _candidates(name: str, given: object) -> list[object]:
    """The values a random-mode axis can take: its list, or both ends of its range."""
    if isinstance(given, dict) and set(given) == {"min", "max"} and name not in ("controller", "preset"):
        return [_check_value(name, given[end], f"axes.{name}.{end}") for end in ("min", "max")]
    return _grid_values(name, given) if not isinstance(given, dict) else [AXES[name].default]


def check_combinations(values: Mapping[str, list[Any]], *, max_sim_time: float = checks.MAX_SIM_TIME_S) -> None:
    """Refuse axes that combine into a scenario no drive can run (`checks.Refused`, one line
    naming the axes). `values`: every axis' values (None: the preset's). Each check takes the
    worst corner, which a grid holds as a scenario of its own."""
    for controller in values["controller"]:
        checks.controller_extra("axes.controller", controller)
    worst_error = max(values["latency_error"])
    d = max(abs(x) for x in values["distance"])
    slowest = MotionLimits(min(values["max_speed"]), min(values["max_accel"]), min(values["max_decel"]))
    rates = (min(values["control_rate"]), max(values["control_rate"]))
    for preset in values["preset"]:
        car = _preset(preset)
        for name, own in (("latency_sensor", car.latency.sensor), ("latency_actuation", car.latency.actuation)):
            true = max(own if v is None else v for v in values[name])
            assumed = true * (1.0 + worst_error)
            if assumed > MAX_LATENCY_S:
                raise checks.Refused(
                    f"axes.{name} x (1 + axes.latency_error) must be at most {MAX_LATENCY_S:g} s (the latency the "
                    f"controller assumes), got {true:g} s x (1 + {worst_error:g}) = {assumed:g} s on {preset}"
                )
        checks.check_speed(f"axes.max_speed (preset {preset})", max(values["max_speed"]), car)
        for controller in values["controller"]:
            for rate in rates:
                option = f"axes.control_rate ({controller} on {preset})"
                checks.check_rate(option, rate, car, slowest.max_decel, controller)
        checks.check_work(
            f"a drive of {d:g} m at {slowest.max_speed:g} m/s, {slowest.max_accel:g} / {slowest.max_decel:g} m/s^2 "
            f"on {preset}",
            checks.drive_work(d, slowest, car, rates[0]),
            max_sim_time=max_sim_time,
            max_output_gb=math.inf,
            recording=False,
        )


def _draw(name: str, given: object, n: int, rng: np.random.Generator) -> list[object]:
    if isinstance(given, dict):
        if set(given) != {"min", "max"}:
            raise ConfigError(f"axes.{name}", "a list or a table {min = a, max = b}", given)
        if name in ("controller", "preset"):
            raise ConfigError(f"axes.{name}", "a list of names (no range)", given)
        low = float(_check_value(name, given["min"], f"axes.{name}.min"))  # type: ignore[arg-type]
        high = float(_check_value(name, given["max"], f"axes.{name}.max"))  # type: ignore[arg-type]
        if high < low:
            raise ConfigError(f"axes.{name}.max", f"at least axes.{name}.min ({low:g})", high)
        return [float(x) for x in rng.uniform(low, high, n)]
    values = _grid_values(name, given)
    picks = rng.integers(0, len(values), n)
    return [values[int(i)] for i in picks]


def _plot_axes(plot: Mapping[str, Any], varying: tuple[str, ...]) -> tuple[str, str] | None:
    for key in plot:
        if key not in ("x", "y"):
            raise ConfigError(f"plot.{key}", "x or y", key)
    numeric = [n for n in varying if n not in ("controller",)]
    x = plot.get("x", numeric[0] if numeric else None)
    y = plot.get("y", numeric[1] if len(numeric) > 1 else None)
    for key, value in (("x", x), ("y", y)):
        if value is not None and value not in AXES:
            raise ConfigError(f"plot.{key}", "an axis name: " + ", ".join(AXES), value)
    if x is None or y is None:
        return None
    if x == y:
        raise ConfigError("plot.y", f"an axis other than plot.x ({x})", y)
    return str(x), str(y)


@cache
def _preset(name: str) -> CarModel:
    """A preset, read once per process (random latencies make every scenario's car distinct)."""
    return load_car(name)


@lru_cache(maxsize=4096)
def _car(
    preset: str,
    sensor: float | None,
    actuation: float | None,
    position_noise: float | None,
    speed_noise: float | None,
    scale_error: float | None,
) -> CarModel:
    """One car object per distinct setting (cheap sweeps; the batch engine shares them)."""
    base = _preset(preset)
    latency = Latency(
        base.latency.sensor if sensor is None else sensor,
        base.latency.actuation if actuation is None else actuation,
    )
    given: dict[str, Any] = {"position_noise": position_noise, "speed_noise": speed_noise, "scale_error": scale_error}
    odometry = replace(base.odometry, **{k: v for k, v in given.items() if v is not None})
    return base.with_changes(latency=latency, odometry=odometry)
