"""The embedded car simulator (pure Python + numpy) and the closed loop around a controller."""

from f110nav.sim.car import CarModel, CarSimulator, OdometryErrors, OdometryFaults, OdometryMsg
from f110nav.sim.closed_loop import DriveResult, acceptance_failures, run_drive
from f110nav.sim.presets import (
    car_from_dict,
    car_to_toml,
    estimator_config_for,
    load_car,
    navigation_for,
    preset_names,
)

__all__ = [
    "CarModel",
    "CarSimulator",
    "DriveResult",
    "OdometryErrors",
    "OdometryFaults",
    "OdometryMsg",
    "acceptance_failures",
    "car_from_dict",
    "car_to_toml",
    "estimator_config_for",
    "load_car",
    "navigation_for",
    "preset_names",
    "run_drive",
]
