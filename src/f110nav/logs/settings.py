"""What a recording says about how it was driven, and car profiles as TOML text.

A `DriveRecorder` metadata record holds `DriveSettings`: the car profile the controller was
told (TOML), its limits, control rate and assumed latency, the controller and the goal, so
`replay` can rebuild the very controller of the drive. Profiles are written with the name and
description escaped (`sim.presets.car_to_toml` puts them between quotes as they are, and a log
named `we"ird.mcap` made invalid TOML).
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass

from f110nav.core.limits import Latency, MotionLimits
from f110nav.errors import ConfigError
from f110nav.sim.car import CarModel
from f110nav.sim.presets import car_from_dict, car_to_toml


def car_profile_toml(car: CarModel, *, description: str = "") -> str:
    """The profile text of `car` (name and description escaped)."""
    return car_to_toml(car, description=description)


def car_from_toml(text: str, *, where: str) -> CarModel:
    """The car of a profile's TOML text; ConfigError naming `where` if it is not one."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise ConfigError(where, "valid TOML", str(error)) from None
    return car_from_dict(data, where=where)


@dataclass(frozen=True)
class DriveSettings:
    """How a recorded drive's controller was configured (what `replay` needs to rebuild it)."""

    source: str  # drive, excite, ros nav
    controller: str  # f110nav, f110nav-raw, a baseline's name, or "manoeuvre" (open loop)
    car: CarModel  # the profile the controller was told (excite: the simulated car)
    control_rate: float  # Hz
    limits: MotionLimits | None = None  # None: open loop, no limits
    latency: Latency | None = None  # what the controller assumed (None: the car's)
    goal: tuple[float, float] | None = None  # (m, 1/m) given at the start, if any
    seed: int | None = None  # of the simulated car
    adapt: bool = True  # f110nav learned the car while driving

    def to_metadata(self) -> dict[str, str]:
        """String pairs for an MCAP metadata record."""
        values = {
            "source": self.source,
            "controller": self.controller,
            "car_profile": car_profile_toml(self.car),
            "control_rate": repr(self.control_rate),
        }
        if self.limits is not None:
            limits = self.limits
            values.update(
                max_speed=repr(limits.max_speed),
                max_accel=repr(limits.max_accel),
                max_decel=repr(limits.max_decel),
                max_curvature=repr(limits.max_curvature),
            )
        if self.latency is not None:
            values.update(
                assumed_sensor_latency=repr(self.latency.sensor), assumed_actuation_latency=repr(self.latency.actuation)
            )
        if self.goal is not None:
            values.update(goal=repr(self.goal[0]), curvature=repr(self.goal[1]))
        if self.seed is not None:
            values["seed"] = str(self.seed)
        values["adapt"] = "true" if self.adapt else "false"
        return values

    @classmethod
    def from_metadata(cls, data: Mapping[str, str], *, where: str) -> DriveSettings | None:
        """The settings of a recording's metadata (None if it has none); ConfigError naming the
        field if they are damaged."""
        if "car_profile" not in data:
            return None

        def number(key: str) -> float:
            try:
                value = float(data[key])
            except (KeyError, ValueError):
                raise ConfigError(f"{where}: metadata {key}", "a number", data.get(key)) from None
            if not math.isfinite(value):
                raise ConfigError(f"{where}: metadata {key}", "a finite number", value)
            return value

        limits = latency = None
        try:
            if "max_speed" in data:
                limits = MotionLimits(
                    number("max_speed"), number("max_accel"), number("max_decel"), number("max_curvature")
                )
            if "assumed_sensor_latency" in data:
                latency = Latency(number("assumed_sensor_latency"), number("assumed_actuation_latency"))
        except ConfigError as error:
            raise ConfigError(f"{where}: metadata {error.field}", error.allowed, error.value) from None
        return cls(
            source=data.get("source", ""),
            controller=data.get("controller", ""),
            car=car_from_toml(data["car_profile"], where=f"{where}: metadata car_profile"),
            control_rate=number("control_rate"),
            limits=limits,
            latency=latency,
            goal=(number("goal"), number("curvature")) if "goal" in data else None,
            seed=int(data["seed"]) if data.get("seed", "").lstrip("-").isdigit() else None,
            adapt=data.get("adapt", "true") != "false",
        )
