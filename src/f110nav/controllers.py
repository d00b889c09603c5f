"""Every controller f110nav can drive with, by name: f110nav itself and the baselines."""

from __future__ import annotations

from f110nav.baselines import RuckigOnline, SeedCheckpoint11, SeedCheckpoint12
from f110nav.core.limits import Latency, MotionLimits
from f110nav.core.navigation import Controller
from f110nav.errors import ConfigError
from f110nav.sim.car import CarModel
from f110nav.sim.presets import navigation_for

#: f110nav (estimator on), f110nav-raw (raw odometry; the batch engine's form), the course's
#: checkpoint 1.1 and 1.2 controllers, and Ruckig re-planned every cycle.
CONTROLLERS = ("f110nav", "f110nav-raw", "seed-1.1", "seed-1.2", "ruckig")


def make_controller(
    name: str,
    *,
    car: CarModel,
    limits: MotionLimits,
    control_rate: float,
    latency: Latency | None = None,
    adapt: bool = True,
) -> Controller:
    """Controller `name` told `car`'s profile, `limits` and `latency` (default: the car's);
    `adapt`: f110nav learns the car while it drives."""
    assumed = car.latency if latency is None else latency
    if name in ("f110nav", "f110nav-raw"):
        return navigation_for(car, limits, control_rate, latency=assumed, raw=name == "f110nav-raw", adapt=adapt)
    if name == "seed-1.1":
        return SeedCheckpoint11(limits, assumed, control_rate=control_rate)
    if name == "seed-1.2":
        return SeedCheckpoint12(limits, assumed, control_rate=control_rate)
    if name == "ruckig":
        return RuckigOnline(limits, assumed, control_rate=control_rate)
    raise ConfigError("controller", "one of " + ", ".join(CONTROLLERS), name)
