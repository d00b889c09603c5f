"""The embedded car: a kinematic Ackermann car on arcs, after the UT AUTOmata simulator.

Reproduced from that simulator: a 5 ms internal step, odometry published at 40 Hz, speed
following the command under the speed loop (there: slewing at most 9 m/s^2), |v| <= 8 m/s,
|curvature| <= 1/0.98 1/m, a command older than 0.1 s counts as 0, non-finite commands are
ignored, and the odometry frame starts at a random pose. Added, because real cars have them:
sensor and actuation latency, odometry position / heading / speed noise and scale error, and
the other speed-loop models.

Two integrations (`CarModel.integration`):

- "ut" (the `ut-automata` preset): `simulator.cc` as it is. The loop ticks every 5 ms (waking a
  little late each time, `tick_jitter`), takes the newest command that has arrived by the tick,
  steps the speed and moves by the END-of-step speed times the step, in float32; odometry is
  published, stamped with the tick's time, when strictly more than 1/odom_rate s have passed
  since the last publication (so every 5th or 6th tick at 40 Hz: 33-40 Hz).
- "exact": a command takes effect at its exact arrival time (the step is split there) and
  position integrates the speed exactly within a step; odometry every 1/odom_rate s. A
  controller told the true car can be checked to the micrometre on it.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from f110nav.core.arc import arc_step
from f110nav.core.limits import Latency
from f110nav.core.navigation import DriveCommand
from f110nav.core.prediction import TIME_EPS
from f110nav.core.speed_loop import RateLimited, SpeedLoop
from f110nav.errors import ConfigError, require_range, validate_fields

#: How odometry is stamped: "publication" — when it is sent, i.e. the state is the sensor
#: latency older than its stamp (f110nav's definition of sensor latency); "measurement" — when
#: the state was measured, though it is still delivered the sensor latency later.
STAMP_MODES = ("publication", "measurement")
#: The car's integration scheme (see the module docstring).
INTEGRATIONS = ("exact", "ut")


@dataclass(frozen=True)
class OdometryErrors:
    """How the car's odometry differs from the truth.

    position_noise [m] and heading_noise [rad]: white noise std on each reported pose;
    speed_noise: relative std of the reported speed (0.02 = 2 %); scale_error: the odometry
    reports (1 + scale_error) times the true travel (wheel radius error); stamp: one of
    STAMP_MODES.
    """

    position_noise: float = 0.0
    heading_noise: float = 0.0
    speed_noise: float = 0.0
    scale_error: float = 0.0
    stamp: str = "publication"

    def __post_init__(self) -> None:
        ranges = {
            "position_noise": (0.0, 1.0, "m"),
            "heading_noise": (0.0, 1.0, "rad"),
            "speed_noise": (0.0, 1.0, ""),
            "scale_error": (-0.5, 0.5, ""),
        }
        validate_fields(self, "odometry", ranges)
        if self.stamp not in STAMP_MODES:
            raise ConfigError("odometry.stamp", "one of " + ", ".join(STAMP_MODES), self.stamp)


@dataclass(frozen=True)
class OdometryFaults:
    """Faults injected into the odometry stream (all off by default).

    drop_rate: fraction of messages lost at random; burst_rate: chance per message that a burst
    of losses starts, lasting burst_length [s]; stamp_jitter [s]: stamps off by up to +-this
    (uniform); duplicate_rate / reorder_rate: fraction of messages sent twice / swapped with the
    next one; speed_quantum [m/s]: reported speed rounded to this step; jump_time [s] with
    jump_x, jump_y [m] (forward, left in the car's frame) and jump_theta [rad]: the odometry
    jumps once by this much; stall_time
    [s] and stall_duration [s]: no messages at all in that window.
    """

    drop_rate: float = 0.0
    burst_rate: float = 0.0
    burst_length: float = 0.2
    stamp_jitter: float = 0.0
    duplicate_rate: float = 0.0
    reorder_rate: float = 0.0
    speed_quantum: float = 0.0
    jump_time: float = math.inf
    jump_x: float = 0.0
    jump_y: float = 0.0
    jump_theta: float = 0.0
    stall_time: float = math.inf
    stall_duration: float = 0.0
    bad_stamp_time: float = math.inf
    bad_stamp_offset: float = 0.0
    clock_offset: float = 0.0  # s: every stamp this far off the controller's clock (a car clock that disagrees)

    def __post_init__(self) -> None:
        ranges = {
            "drop_rate": (0.0, 1.0, ""),
            "burst_rate": (0.0, 1.0, ""),
            "duplicate_rate": (0.0, 1.0, ""),
            "reorder_rate": (0.0, 1.0, ""),
            "burst_length": (0.0, 10.0, "s"),
            "stamp_jitter": (0.0, 0.1, "s"),
            "speed_quantum": (0.0, 1.0, "m/s"),
            "jump_x": (-1e4, 1e4, "m"),
            "jump_y": (-1e4, 1e4, "m"),
            "jump_theta": (-math.pi, math.pi, "rad"),
            "stall_duration": (0.0, 1e4, "s"),
            "bad_stamp_offset": (-1e7, 1e7, "s"),
            "clock_offset": (-1e6, 1e6, "s"),
        }
        validate_fields(self, "faults", ranges)
        for name in ("jump_time", "stall_time", "bad_stamp_time"):
            value = getattr(self, name)
            if not (isinstance(value, float) and value == math.inf):
                value = require_range(f"faults.{name}", value, low=-1e6, high=1e6, unit="s (or inf: never)")
            object.__setattr__(self, name, value)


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
    faults: OdometryFaults = field(default_factory=OdometryFaults)
    integration: str = "exact"  # one of INTEGRATIONS
    tick_jitter: float = 0.0  # s, "ut" only: each tick wakes up to this much late (uniform)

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
        if self.integration not in INTEGRATIONS:
            raise ConfigError("car.integration", "one of " + ", ".join(INTEGRATIONS), self.integration)
        jitter = require_range("car.tick_jitter", self.tick_jitter, low=0.0, high=0.5 * self.step, unit="s")
        object.__setattr__(self, "tick_jitter", jitter)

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
        self._outbox: deque[tuple[float, OdometryMsg]] = deque()  # (delivery time, message)
        self._held: OdometryMsg | None = None  # a message waiting to be delivered out of order
        self._burst_until = -math.inf
        self._jumped = False
        self._bad_stamped = False
        self.ignored_commands = 0
        self.trace = SimTrace()
        self._ut = car.integration == "ut"
        if self._ut:
            # simulator.cc's loop: its own phase against the controller's clock, float32 state,
            # the odometry frame's origin within +-10 m as it draws it.
            self._phase = float(self._rng.uniform(0.0, car.step))
            self._next_tick = start_time + self._phase
            self._last_publication = -math.inf
            f32 = np.float32
            self._ox, self._oy, self._otheta = (
                float(f32(self._ox / 5.0)),
                float(f32(self._oy / 5.0)),
                float(f32(self._otheta)),
            )
            self._record()
            return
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
        """Simulate up to exactly `t` [s]; a command arriving at `t` itself applies after it.

        With the "ut" integration the state moves in ticks: after this call it is the state of
        the last tick at or before `t`.
        """
        if self._ut:
            self._advance_ut(t)
            return
        step = self.car.step
        while self._t < t - 1e-12:
            boundary = self._t0 + (self._k + 1) * step
            stop = min(boundary, t)
            if self._pending and self._pending[0][0] < stop - TIME_EPS:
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
        while self._outbox and self._outbox[0][0] <= now + 1e-9:
            out.append(self._outbox.popleft()[1])
        return out

    # -- internals ------------------------------------------------------------------------
    def _advance_ut(self, t: float) -> None:
        """simulator.cc's RunIteration for every tick up to `t`: commands, Update, publication."""
        car = self.car
        f32 = np.float32
        dt = f32(car.step)
        timeout = car.command_timeout
        loop = car.speed_loop
        while self._next_tick <= t + 1e-12:
            tick = self._next_tick
            while self._pending and self._pending[0][0] <= tick + TIME_EPS:
                # spin_some: the subscription keeps one message, so the newest arrival wins
                _, self._u, self._kappa = self._pending.popleft()
                self._cmd_arrival = tick
            if tick > self._cmd_arrival + timeout:
                self._u = 0.0
            desired = f32(max(-car.max_speed, min(car.max_speed, self._u)))
            kappa = f32(max(-car.max_curvature, min(car.max_curvature, self._kappa)))
            v = f32(self._v)
            if isinstance(loop, RateLimited):
                dv_max = dt * f32(loop.accel)
                v = f32(v + f32(max(-dv_max, min(dv_max, desired - v))))
            else:
                v = f32(loop.propagate(float(v), float(desired), float(dt))[0])
            dist = f32(v * dt)
            self._v = float(v)
            self._travel += float(dist)
            self._x, self._y, self._theta = _ut_move(self._x, self._y, self._theta, kappa, dist)
            odom_dist = dist if car.odometry.scale_error == 0.0 else f32(dist * f32(1.0 + car.odometry.scale_error))
            self._ox, self._oy, self._otheta = _ut_move(self._ox, self._oy, self._otheta, kappa, odom_dist)
            self._t = tick
            self._k += 1
            self._record()
            if self._last_publication < tick - 1.0 / car.odom_rate:
                self._sample_odometry()
                self._last_publication = tick
            wake = float(self._rng.uniform(0.0, car.tick_jitter)) if car.tick_jitter > 0.0 else 0.0
            self._next_tick = self._t0 + self._phase + self._k * car.step + wake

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
        faults = self.car.faults
        rng = self._rng
        now = self.time
        if not self._jumped and now >= faults.jump_time:
            # The jump is given in the car's frame: jump_x forward along the path, jump_y left.
            self._jumped = True
            c, s = math.cos(self._otheta), math.sin(self._otheta)
            self._ox += c * faults.jump_x - s * faults.jump_y
            self._oy += s * faults.jump_x + c * faults.jump_y
            self._otheta += faults.jump_theta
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
        if faults.speed_quantum > 0.0:
            speed = round(speed / faults.speed_quantum) * faults.speed_quantum
        delivery = now + self.car.latency.sensor
        stamp = delivery if errors.stamp == "publication" else now
        stamp += faults.clock_offset
        if faults.stamp_jitter > 0.0:
            stamp += float(rng.uniform(-faults.stamp_jitter, faults.stamp_jitter))
        if not self._bad_stamped and now >= faults.bad_stamp_time:
            self._bad_stamped = True
            stamp += faults.bad_stamp_offset
        msg = OdometryMsg((x, y), math.remainder(theta, math.tau), (speed, 0.0), self._kappa * self._v * scale, stamp)
        if self._lost(now, faults):
            return
        out = [msg, msg] if faults.duplicate_rate > 0.0 and rng.random() < faults.duplicate_rate else [msg]
        if self._held is not None:
            out.append(self._held)  # the held message arrives after its successor
            self._held = None
        elif faults.reorder_rate > 0.0 and rng.random() < faults.reorder_rate:
            self._held, out = out[0], out[1:]
        self._outbox.extend((delivery, m) for m in out)

    def _lost(self, now: float, faults: OdometryFaults) -> bool:
        """Is the message sampled at `now` lost (stall, burst or random drop)?"""
        rng = self._rng
        if faults.stall_time <= now < faults.stall_time + faults.stall_duration:
            return True
        if now < self._burst_until:
            return True
        if faults.burst_rate > 0.0 and rng.random() < faults.burst_rate:
            self._burst_until = now + faults.burst_length
            return True
        return faults.drop_rate > 0.0 and bool(rng.random() < faults.drop_rate)


def _ut_move(x: float, y: float, theta: float, kappa: np.float32, dist: np.float32) -> tuple[float, float, float]:
    """One tick of simulator.cc's motion, in float32: straight below |curvature| 1e-3 1/m."""
    f32 = np.float32
    if abs(kappa) < f32(1e-3):
        dx, dy, dtheta = dist, f32(0.0), f32(0.0)
    else:
        r = f32(1.0) / kappa
        dtheta = f32(dist * kappa)
        dx, dy = f32(r * f32(math.sin(dtheta))), f32(r * f32(1.0 - f32(math.cos(dtheta))))
    c, s = f32(math.cos(theta)), f32(math.sin(theta))
    new_x = f32(f32(x) + f32(c * dx - s * dy))
    new_y = f32(f32(y) + f32(s * dx + c * dy))
    return float(new_x), float(new_y), float(f32(math.remainder(float(f32(theta) + dtheta), math.tau)))


def _along_arc(x: float, y: float, theta: float, kappa: float, ds: float) -> tuple[float, float, float]:
    """Pose after driving ds [m] along an arc of curvature kappa [1/m] (exact, any curvature)."""
    dx, dy, dtheta = arc_step(kappa, ds)
    c, s = math.cos(theta), math.sin(theta)
    return x + c * dx - s * dy, y + s * dx + c * dy, theta + dtheta
