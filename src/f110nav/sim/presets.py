"""Car profiles as TOML files: the shipped presets and any user file of the same shape.

A profile has the sections [car], [speed_loop], [latency] and [odometry]; every key is
optional and defaults to the UT AUTOmata simulator. `drive`, the ROS nodes and `Navigation`
(through `navigation_for`) load the same files, and identification writes them.
"""

from __future__ import annotations

import json
import math
import tomllib
from dataclasses import replace
from importlib import resources
from pathlib import Path
from typing import Any

from f110nav.core.estimator import EstimatorConfig
from f110nav.core.learning import LearnedModel
from f110nav.core.limits import Latency, MotionLimits
from f110nav.core.navigation import Navigation
from f110nav.core.speed_loop import RateLimited, speed_loop_from_dict
from f110nav.errors import ConfigError
from f110nav.sim.car import CarModel, OdometryErrors, OdometryFaults

_SECTIONS = {
    "car": {"max_speed", "max_curvature", "command_timeout", "step", "odom_rate", "integration", "tick_jitter"},
    "latency": {"sensor", "actuation"},
    "odometry": {"position_noise", "heading_noise", "speed_noise", "scale_error", "stamp"},
    "faults": set(OdometryFaults.__dataclass_fields__),
}


#: What a profile's speed loop must state (a model's physics is never filled in by defaults).
_SPEED_LOOP_NEEDS = {"rate_limited": ("accel",), "first_order": ("tau_up", "tau_down", "saturation")}


def preset_names() -> list[str]:
    """Names of the shipped presets."""
    folder = resources.files("f110nav.sim") / "presets"
    return sorted(p.name.removesuffix(".toml") for p in folder.iterdir() if p.name.endswith(".toml"))


def load_car(name_or_path: str | Path) -> CarModel:
    """A shipped preset by name (e.g. "real-car") or a profile file path ending in .toml."""
    text, where = _read(str(name_or_path))
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise ConfigError(where, "valid TOML", str(error)) from None
    return car_from_dict(data, where=where)


def car_from_dict(data: dict[str, Any], *, where: str = "profile") -> CarModel:
    """Build a CarModel from a parsed profile; unknown keys are errors, not silently dropped."""
    known = {"name", "description", "speed_loop", *_SECTIONS}
    for key in data:
        if key not in known:
            raise ConfigError(f"{where}: {key}", "one of the sections " + ", ".join(sorted(known)), key)
    sections: dict[str, dict[str, Any]] = {}
    for section, keys in _SECTIONS.items():
        values = data.get(section, {})
        if not isinstance(values, dict):
            raise ConfigError(f"{where}: [{section}]", "a table", values)
        for key in values:
            if key not in keys:
                raise ConfigError(f"{where}: {section}.{key}", "one of " + ", ".join(sorted(keys)), key)
        sections[section] = values
    for key in ("name", "description"):
        if key in data and not isinstance(data[key], str):
            raise ConfigError(f"{where}: {key}", 'a string (in quotes: name = "my-car")', data[key])
    loop_data = data.get("speed_loop", {"model": "rate_limited"})
    if not isinstance(loop_data, dict):
        raise ConfigError(f"{where}: [speed_loop]", "a table", loop_data)
    try:
        loop = speed_loop_from_dict(loop_data) if loop_data else RateLimited(9.0)
        if "speed_loop" in data:
            _complete(loop_data)
        return CarModel(
            name=str(data.get("name", where)),
            speed_loop=loop,
            latency=Latency(**sections["latency"]),
            odometry=OdometryErrors(**sections["odometry"]),
            faults=OdometryFaults(**sections["faults"]),
            **sections["car"],
        )
    except ConfigError as error:
        raise ConfigError(f"{where}: {error.field}", error.allowed, error.value) from None


def _complete(loop: dict[str, Any]) -> None:
    """A speed loop states its model's physics: none of it is filled in by defaults."""
    model = str(loop.get("model"))
    needs = _SPEED_LOOP_NEEDS.get(model, ())
    for key in needs:
        if key not in loop:
            raise ConfigError(f"speed_loop.{key}", f"given (a {model} speed loop needs {', '.join(needs)})", None)


def car_to_toml(car: CarModel, *, description: str = "") -> str:
    """The profile file for `car` (what `load_car` reads back)."""
    lines = [f"name = {_toml_string(car.name)}"]
    if description:
        lines.append(f"description = {_toml_string(description)}")
    lines += [
        "",
        "[car]",
        f"max_speed = {car.max_speed!r}",
        f"max_curvature = {car.max_curvature!r}",
        f"command_timeout = {car.command_timeout!r}",
        f"step = {car.step!r}",
        f"odom_rate = {car.odom_rate!r}",
        f'integration = "{car.integration}"',
        f"tick_jitter = {car.tick_jitter!r}",
        "",
        "[speed_loop]",
    ]
    for key, value in car.speed_loop.to_dict().items():
        lines.append(f'{key} = "{value}"' if isinstance(value, str) else f"{key} = {value!r}")
    lines += [
        "",
        "[latency]",
        f"sensor = {car.latency.sensor!r}",
        f"actuation = {car.latency.actuation!r}",
        "",
        "[odometry]",
    ]
    for key in ("position_noise", "heading_noise", "speed_noise", "scale_error"):
        lines.append(f"{key} = {getattr(car.odometry, key)!r}")
    lines.append(f'stamp = "{car.odometry.stamp}"')
    changed = {k: v for k, v in vars(car.faults).items() if v != getattr(OdometryFaults(), k)}
    if changed:
        lines += ["", "[faults]"] + [f"{k} = {_toml_float(v)}" for k, v in changed.items()]
    return "\n".join(lines) + "\n"


def _toml_string(text: str) -> str:
    """A TOML basic string: JSON's escapes are valid TOML for every character (a log named
    we"ird.mcap gives a valid profile)."""
    return json.dumps(text, ensure_ascii=False)


def _toml_float(value: float) -> str:
    return "inf" if value == math.inf else repr(value)


def _read(name_or_path: str) -> tuple[str, str]:
    if name_or_path.endswith(".toml") or "/" in name_or_path:
        path = Path(name_or_path)
        try:
            return path.read_text(encoding="utf-8"), str(path)
        except OSError as error:
            raise ConfigError(str(path), "a readable .toml file", error.strerror) from None
    folder = resources.files("f110nav.sim") / "presets"
    preset = folder / f"{name_or_path}.toml"
    if not preset.is_file():
        raise ConfigError("car", "a preset (" + ", ".join(preset_names()) + ") or a .toml file", name_or_path)
    return preset.read_text(encoding="utf-8"), name_or_path


def learned_car(car: CarModel, learned: LearnedModel) -> CarModel:
    """`car` with what a Navigation learned of it: the dead time (the sensor latency kept, the
    rest actuation), the speed loop, and an odometry gain as the odometry's scale error (the
    speed loop is taken to follow its commands; `identify --true-distance` tells for sure)."""
    total = max(learned.dead_time, 0.0)
    sensor = min(car.latency.sensor, total)
    odometry = replace(car.odometry, scale_error=(1.0 + car.odometry.scale_error) * learned.odometry_gain - 1.0)
    return car.with_changes(
        name=f"{car.name}-learned",
        latency=Latency(sensor=sensor, actuation=total - sensor),
        speed_loop=learned.speed_loop.with_max_command(math.inf),
        odometry=odometry,
    )


def estimator_config_for(car: CarModel) -> EstimatorConfig:
    """What a car profile says about its odometry noise, as the estimator's assumptions.

    Floors keep the filter from trusting a noise-free profile absolutely (a real car never is).
    """
    base = EstimatorConfig()
    return replace(
        base,
        position_noise=max(car.odometry.position_noise, 0.0005),
        speed_noise=max(car.odometry.speed_noise, 0.005),
        speed_noise_floor=max(car.faults.speed_quantum / math.sqrt(12.0), 0.002),
        stamp_jitter=max(car.faults.stamp_jitter / math.sqrt(3.0), 0.001),
    )


def navigation_for(
    car: CarModel,
    limits: MotionLimits,
    control_rate: float,
    *,
    latency: Latency | None = None,
    raw: bool = False,
    **options: Any,
) -> Navigation:
    """A Navigation told what the profile knows: latency, speed loop, odometry scale and noise.

    `latency` overrides the profile's (a controller that believes other values); `raw=True`
    drives on raw odometry instead of the estimator. Other keywords go to Navigation.
    """
    options.setdefault("command_timeout", car.command_timeout)
    return Navigation(
        limits=limits,
        latency=car.latency if latency is None else latency,
        control_rate=control_rate,
        speed_loop=car.controller_speed_loop(),
        estimator=None if raw else estimator_config_for(car),
        odometry_scale=1.0 + car.odometry.scale_error,
        **options,
    )
