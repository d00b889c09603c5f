"""The embedded car: a kinematic Ackermann car on arcs, after the UT AUTOmata simulator.

Reproduced from that simulator: a 5 ms internal step, odometry published at 40 Hz, speed
following the command under the speed loop (there: slewing at most 9 m/s^2), |v| <= 8 m/s,
|curvature| <= 1/0.98 1/m, a command older than 0.1 s counts as 0, non-finite commands are
ignored, and the odometry frame starts at a random pose. Added, because real cars have them:
sensor and actuation latency, odometry position / heading / speed noise and scale error, and
the other speed-loop models.

Two deliberate differences from the UT simulator, both to make it exact rather than
approximately right: a command takes effect at its exact arrival time (the 5 ms step is split
there instead of waiting for the next tick), and position integrates the speed exactly within a
step (UT uses the end-of-step speed for the whole step). A controller that is told the true car
can therefore be checked to the micrometre.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from f110nav.core.limits import Latency
from f110nav.core.navigation import DriveCommand
from f110nav.core.speed_loop import RateLimited, SpeedLoop
from f110nav.errors import ConfigError, require_range


@dataclass(frozen=True)
class OdometryErrors:
    """How the car's odometry differs from the truth.

    position_noise [m] and heading_noise [rad]: white noise std on each reported pose;
    speed_noise: relative std of the reported speed (0.02 = 2 %); scale_error: the odometry
    reports (1 + scale_error) times the true travel (wheel radius error).
    """

    position_noise: float = 0.0
    heading_noise: float = 0.0
    speed_noise: float = 0.0
    scale_error: float = 0.0

    def __post_init__(self) -> None:
        for name, high, unit in (("position_noise", 1.0, "m"), ("heading_noise", 1.0, "rad"), ("speed_noise", 1.0, "")):
            object.__setattr__(
                self, name, require_range(f"odometry.{name}", getattr(self, name), low=0.0, high=high, unit=unit)
            )
        object.__setattr__(
            self, "scale_error", require_range("odometry.scale_error", self.scale_error, low=-0.5, high=0.5)
        )


@dataclass(frozen=True)
class CarModel:
    """Everything the simulator needs to know about one car (a car profile)."""

    name: str = "custom"
    speed_loop: SpeedLoop = field(default_factory=lambda: RateLimited(9.0))
    latency: Latency = field(default_factory=Latency)
    max_speed: float = 8.0  # m/s, commands are clamped to it
    max_curvature: float = 1.0 / 0.98  # 1/m, commands are clamped to it
    command_timeout: float = 0.1  # s, an older command counts as 0
    step: float = 0.005  # s, internal integration step
    odom_rate: float = 40.0  # Hz, must divide the step grid
    odometry: OdometryErrors = field(default_factory=OdometryErrors)

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "max_speed", require_range("car.max_speed", self.max_speed, low=0.0, low_open=True, unit="m/s")
        )
        object.__setattr__(
            self,
            "max_curvature",
            require_range("car.max_curvature", self.max_curvature, low=0.0, low_open=True, unit="1/m"),
        )
        object.__setattr__(
            self,
            "command_timeout",
            require_range("car.command_timeout", self.command_timeout, low=0.0, low_open=True, unit="s"),
        )
        object.__setattr__(self, "step", require_range("car.step", self.step, low=1e-4, high=0.1, unit="s"))
        rate = require_range("car.odom_rate", self.odom_rate, low=0.0, high=1.0 / self.step, low_open=True, unit="Hz")
        steps = 1.0 / (rate * self.step)
        if abs(steps - round(steps)) > 1e-6:
            raise ConfigError("car.odom_rate", f"a rate whose period is a whole number of {self.step:g} s steps", rate)
        object.__setattr__(self, "odom_rate", rate)

    def controller_speed_loop(self) -> SpeedLoop:
        """The speed loop as a controller should model it: with the car's command clamp."""
        return self.speed_loop.with_max_command(self.max_speed)

    def with_changes(self, **changes: Any) -> CarModel:
        return replace(self, **changes)


@dataclass(frozen=True)
class OdometryMsg:
    """One odometry message, shaped like `Navigation.update_odometry`'s arguments."""

    loc: tuple[float, float]
    angle: float
    vel: tuple[float, float]
    ang_vel: float
    stamp: float

    def kwargs(self) -> dict[str, Any]:
        return {"loc": self.loc, "angle": self.angle, "vel": self.vel, "ang_vel": self.ang_vel, "stamp": self.stamp}


@dataclass
class SimTrace:
    """The true state at every internal step."""

    t: list[float] = field(default_factory=list)
    speed: list[float] = field(default_factory=list)  # m/s
    travel: list[float] = field(default_factory=list)  # m, signed arc length since start
    x: list[float] = field(default_factory=list)  # m, world frame
    y: list[float] = field(default_factory=list)
    theta: list[float] = field(default_factory=list)  # rad
    command: list[float] = field(default_factory=list)  # m/s, in effect at the step's end


class CarSimulator:
    """One simulated car. Send commands with `send`, move time with `advance_to`."""

    def __init__(self, car: CarModel, *, seed: int = 0, start_time: float = 0.0) -> None:
        self.car = car
        self._rng = np.random.default_rng(seed)
        self._t0 = start_time
        self._t = start_time
        self._k = 0  # internal steps done
        self._odom_every = round(1.0 / (car.odom_rate * car.step))
        self._x = self._y = self._theta = 0.0  # world pose
        self._v = 0.0
        self._travel = 0.0
        origin = self._rng.uniform(-50.0, 50.0, size=2)
        self._ox, self._oy = float(origin[0]), float(origin[1])
        self._otheta = float(self._rng.uniform(-math.pi, math.pi))
        self._u = 0.0
        self._kappa = 0.0
        self._cmd_arrival = -math.inf
        self._pending: deque[tuple[float, float, float]] = deque()
        self._outbox: deque[OdometryMsg] = deque()
        self.ignored_commands = 0
        self.trace = SimTrace()
        self._record()
        self._sample_odometry()

    @property
    def time(self) -> float:
        return self._t

    @property
    def speed(self) -> float:
        return self._v

    @property
    def travel(self) -> float:
        """True signed distance [m] driven along the path since the start."""
        return self._travel

    @property
    def pose(self) -> tuple[float, float, float]:
        """True pose (x [m], y [m], theta [rad]) in the world frame."""
        return self._x, self._y, self._theta

    def send(self, command: DriveCommand, now: float) -> None:
        """The car receives `command`, sent at `now` [s], one actuation latency later."""
        if not (math.isfinite(command.velocity) and math.isfinite(command.curvature)):
            self.ignored_commands += 1
            return
        arrival = now + self.car.latency.actuation
        self._pending.append((arrival, command.velocity, command.curvature))

    def advance_to(self, t: float) -> None:
        """Simulate up to exactly `t` [s]; a command arriving at `t` itself applies after it."""
        step = self.car.step
        while self._t < t - 1e-12:
            boundary = self._t0 + (self._k + 1) * step
            stop = min(boundary, t)
            if self._pending and self._pending[0][0] < stop - 1e-12:
                arrival, u, kappa = self._pending.popleft()
                arrival = max(arrival, self._t)
                self._move(self._t, arrival - self._t)
                self._t = arrival
                self._u = max(-self.car.max_speed, min(self.car.max_speed, u))
                self._kappa = max(-self.car.max_curvature, min(self.car.max_curvature, kappa))
                self._cmd_arrival = arrival
                continue
            self._move(self._t, stop - self._t)
            self._t = stop
            if stop >= boundary - 1e-12:
                self._t = boundary
                self._k += 1
                self._record()
                if self._k % self._odom_every == 0:
                    self._sample_odometry()

    def take_odometry(self, now: float) -> list[OdometryMsg]:
        """Odometry messages delivered by `now` [s], oldest first."""
        out = []
        while self._outbox and self._outbox[0].stamp <= now + 1e-9:
            out.append(self._outbox.popleft())
        return out

    # -- internals ------------------------------------------------------------------------
    def _move(self, t: float, dt: float) -> None:
        if dt <= 0.0:
            return
        u = self._u if t - self._cmd_arrival <= self.car.command_timeout + 1e-12 else 0.0
        self._v, ds = self.car.speed_loop.propagate(self._v, u, dt)
        self._travel += ds
        self._x, self._y, self._theta = _along_arc(self._x, self._y, self._theta, self._kappa, ds)
        scale = 1.0 + self.car.odometry.scale_error
        self._ox, self._oy, self._otheta = _along_arc(self._ox, self._oy, self._otheta, self._kappa, ds * scale)

    def _record(self) -> None:
        tr = self.trace
        tr.t.append(self.time)
        tr.speed.append(self._v)
        tr.travel.append(self._travel)
        tr.x.append(self._x)
        tr.y.append(self._y)
        tr.theta.append(self._theta)
        tr.command.append(self._u)

    def _sample_odometry(self) -> None:
        errors = self.car.odometry
        rng = self._rng
        scale = 1.0 + errors.scale_error
        x, y, theta = self._ox, self._oy, self._otheta
        speed = self._v * scale
        if errors.position_noise > 0.0:
            dx, dy = rng.normal(0.0, errors.position_noise, size=2)
            x, y = x + float(dx), y + float(dy)
        if errors.heading_noise > 0.0:
            theta += float(rng.normal(0.0, errors.heading_noise))
        if errors.speed_noise > 0.0:
            speed *= 1.0 + float(rng.normal(0.0, errors.speed_noise))
        stamp = self.time + self.car.latency.sensor
        theta = math.remainder(theta, math.tau)
        self._outbox.append(OdometryMsg((x, y), theta, (speed, 0.0), self._kappa * self._v * scale, stamp))


def _along_arc(x: float, y: float, theta: float, kappa: float, ds: float) -> tuple[float, float, float]:
    """Pose after driving ds [m] along an arc of curvature kappa [1/m] (exact)."""
    if abs(kappa) < 1e-9:
        return x + ds * math.cos(theta), y + ds * math.sin(theta), theta
    theta_new = theta + kappa * ds
    x_new = x + (math.sin(theta_new) - math.sin(theta)) / kappa
    y_new = y - (math.cos(theta_new) - math.cos(theta)) / kappa
    return x_new, y_new, theta_new
