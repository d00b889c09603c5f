"""How a car's speed follows a velocity command (its speed loop), in closed form.

The controller predicts through commands in flight and picks the command that makes the car's
*actual* speed follow the time-optimal profile; the simulator moves the car with the very same
equations. Every model is one state (the speed v [m/s]) driven by a piecewise-constant command
u [m/s], and answers three questions exactly:

- `propagate(v, u, dt)`: speed after dt and distance covered meanwhile;
- `command_for(v0, v1, dt)`: the command that takes the speed from v0 to v1 in dt;
- `max_change(dt)`: the largest speed change the loop can make in dt.

All models are odd-symmetric (v -> -v, u -> -u), so reversing needs no special case.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any, cast

from f110nav.errors import require_range

#: Root finding for commands: at most this many steps, stopping once the end speed is within
#: _SPEED_RESIDUAL [m/s] of the target or the bracket is _COMMAND_WIDTH (relative) wide.
_ROOT_STEPS = 100
_SPEED_RESIDUAL = 1e-13
_COMMAND_WIDTH = 1e-14


class SpeedLoop(ABC):
    """A speed-loop model; subclasses are frozen dataclasses with a `max_command` [m/s]."""

    max_command: float

    @property
    @abstractmethod
    def kind(self) -> str:
        """The model's name as used in car profiles."""

    @abstractmethod
    def propagate(self, v: float, u: float, dt: float) -> tuple[float, float]:
        """Speed [m/s] after `dt` [s] under command `u` [m/s], and distance [m] covered."""

    @abstractmethod
    def max_change(self, dt: float) -> float:
        """Largest |speed change| [m/s] reachable in `dt` [s] when commanded hard."""

    @property
    def lags(self) -> bool:
        """Does the speed trail a step of the command (so the prediction carries the lag and
        commands lead through it)? No for the ideal and the rate-limited loop."""
        return False

    def command_for(self, v0: float, v1: float, dt: float) -> float:
        """Command [m/s] that moves the speed from v0 to v1 in dt (nearest reachable)."""
        return self._clamp(self._bisect_command(v0, v1, dt))

    def braking_excess(self, dv: float, dt: float) -> float:
        """Distance [m] covered, beyond v_end*dt, while braking by dv toward zero in dt.

        The shape of a braking step does not depend on the absolute speed (as long as it does
        not cross zero), which makes the discrete stopping distance a closed-form sum.
        """
        if dv <= 0.0:
            return 0.0
        return self.propagate(dv, self.command_for(dv, 0.0, dt), dt)[1]

    def to_dict(self) -> dict[str, float | str]:
        """Profile form (TOML / JSON) of the model."""
        fields = {k: v for k, v in vars(self).items() if not math.isinf(v)}
        return {"model": self.kind, **fields}

    def for_planning(self) -> SpeedLoop:
        """The model the control law plans whole stops with (closed forms): this one, or a
        simpler one close to it where this one has none (see FirstOrder.rest_gain)."""
        return self

    def with_max_command(self, max_command: float) -> SpeedLoop:
        """The same loop with the car's command clamp [m/s]."""
        updated: SpeedLoop = replace(cast(Any, self), max_command=max_command)
        return updated

    def _clamp(self, u: float) -> float:
        return max(-self.max_command, min(self.max_command, u))

    def _bisect_command(self, v0: float, v1: float, dt: float) -> float:
        # v_end(u) is continuous and non-decreasing in u for every model: bracket the root, then
        # Illinois regula falsi (superlinear, never leaves the bracket) instead of plain bisection,
        # which took 80 propagations per call and made reversals cost milliseconds.
        span = abs(v1 - v0) + 1.0
        lo, hi = min(v0, v1) - span, max(v0, v1) + span
        while self.propagate(v0, lo, dt)[0] > v1 and hi - lo < 1e6:
            lo -= 4.0 * (hi - lo)
        while self.propagate(v0, hi, dt)[0] < v1 and hi - lo < 1e6:
            hi += 4.0 * (hi - lo)
        f_lo = self.propagate(v0, lo, dt)[0] - v1
        f_hi = self.propagate(v0, hi, dt)[0] - v1
        side = 0
        u = 0.5 * (lo + hi)
        for _ in range(_ROOT_STEPS):
            u = (lo * f_hi - hi * f_lo) / (f_hi - f_lo) if f_hi != f_lo else 0.5 * (lo + hi)
            if not lo < u < hi:
                u = 0.5 * (lo + hi)
            f_u = self.propagate(v0, u, dt)[0] - v1
            if abs(f_u) <= _SPEED_RESIDUAL or hi - lo <= _COMMAND_WIDTH * (1.0 + abs(u)):
                break
            if f_u < 0.0:
                lo, f_lo = u, f_u
                if side < 0:
                    f_hi *= 0.5
                side = -1
            else:
                hi, f_hi = u, f_u
                if side > 0:
                    f_lo *= 0.5
                side = 1
        return u


def _validate_max_command(model: SpeedLoop) -> None:
    if not (isinstance(model.max_command, float) and math.isinf(model.max_command)):
        value = require_range("speed_loop.max_command", model.max_command, low=0.0, low_open=True, unit="m/s")
        object.__setattr__(model, "max_command", value)


@dataclass(frozen=True)
class Ideal(SpeedLoop):
    """The speed equals the command as soon as it takes effect (no lag)."""

    max_command: float = math.inf

    def __post_init__(self) -> None:
        _validate_max_command(self)

    @property
    def kind(self) -> str:
        return "ideal"

    def propagate(self, v: float, u: float, dt: float) -> tuple[float, float]:
        if dt <= 0.0:
            return v, 0.0
        u = self._clamp(u)
        return u, u * dt

    def command_for(self, v0: float, v1: float, dt: float) -> float:
        return self._clamp(v1)

    def max_change(self, dt: float) -> float:
        return math.inf

    def braking_excess(self, dv: float, dt: float) -> float:
        return 0.0


@dataclass(frozen=True)
class RateLimited(SpeedLoop):
    """The speed slews toward the command at most `accel` [m/s^2] (the UT AUTOmata simulator: 9)."""

    accel: float = 9.0
    max_command: float = math.inf

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "accel", require_range("speed_loop.accel", self.accel, low=0.0, low_open=True, unit="m/s^2")
        )
        _validate_max_command(self)

    @property
    def kind(self) -> str:
        return "rate_limited"

    def propagate(self, v: float, u: float, dt: float) -> tuple[float, float]:
        if dt <= 0.0:
            return v, 0.0
        u = self._clamp(u)
        gap = u - v
        ramp = abs(gap) / self.accel
        if ramp >= dt:
            v_end = v + math.copysign(self.accel * dt, gap)
            return v_end, 0.5 * (v + v_end) * dt
        return u, 0.5 * (v + u) * ramp + u * (dt - ramp)

    def command_for(self, v0: float, v1: float, dt: float) -> float:
        return self._clamp(v1)

    def max_change(self, dt: float) -> float:
        return self.accel * dt

    def braking_excess(self, dv: float, dt: float) -> float:
        dv = min(max(dv, 0.0), self.accel * dt)
        return dv * dv / (2.0 * self.accel)


@dataclass(frozen=True)
class FirstOrder(SpeedLoop):
    """First-order lag with rate saturation: dv/dt = clip((u - v) / tau, -saturation, saturation).

    tau_up [s] applies while |v| grows (speeding up), tau_down [s] while it shrinks (braking);
    ESC speed loops and proportional speed controllers behave so. saturation [m/s^2].

    rest_gain (0, 1]: the loop's gain is this fraction of its usual one while the car stands
    (|v| < rest_speed [m/s]) or moves against the command (u and v of opposite signs), as a
    proportional loop fighting static friction or an ESC's brake-then-reverse logic does: the
    time constant there is tau / rest_gain. 1 (the default) is the plain first-order loop.
    """

    tau_up: float = 0.1
    tau_down: float = 0.1
    saturation: float = 10.0
    max_command: float = math.inf
    rest_gain: float = 1.0
    rest_speed: float = 0.05

    def __post_init__(self) -> None:
        for name in ("tau_up", "tau_down"):
            object.__setattr__(
                self,
                name,
                require_range(f"speed_loop.{name}", getattr(self, name), low=0.0, high=10.0, low_open=True, unit="s"),
            )
        object.__setattr__(
            self,
            "saturation",
            require_range("speed_loop.saturation", self.saturation, low=0.0, low_open=True, unit="m/s^2"),
        )
        object.__setattr__(self, "rest_gain", require_range("speed_loop.rest_gain", self.rest_gain, low=0.01, high=1.0))
        object.__setattr__(
            self,
            "rest_speed",
            require_range("speed_loop.rest_speed", self.rest_speed, low=0.0, high=1.0, low_open=True, unit="m/s"),
        )
        _validate_max_command(self)

    @property
    def kind(self) -> str:
        return "first_order"

    def to_dict(self) -> dict[str, float | str]:
        data = super().to_dict()
        if self.rest_gain == 1.0:  # the plain loop: its profile needs no rest keys
            data.pop("rest_gain")
            data.pop("rest_speed")
        return data

    def for_planning(self) -> SpeedLoop:
        # The slow regime near rest has no closed-form braking distance; the law plans with the
        # plain loop and the prediction (which uses this model) corrects it period by period.
        return self if self.rest_gain == 1.0 else replace(self, rest_gain=1.0)

    @property
    def lags(self) -> bool:
        return True

    def propagate(self, v: float, u: float, dt: float) -> tuple[float, float]:
        u = self._clamp(u)
        left = dt
        dist = 0.0
        sat = self.saturation
        slow = self.rest_gain < 1.0
        gap = u - v
        if not slow and dt > 0.0 and u * v >= 0.0 and gap != 0.0:
            # The common case, one exponential segment (no crossing, no slew): the loop below
            # would take the same steps, at twice the cost on the controller's hot path.
            tau = self.tau_up if (gap > 0.0) == ((v if v != 0.0 else gap) > 0.0) else self.tau_down
            if abs(gap) <= sat * tau * (1.0 + 1e-12):
                decay = math.exp(-dt / tau)
                return u + (v - u) * decay, u * dt + (v - u) * tau * (1.0 - decay)
        # Segments end where the law changes: saturated slew -> exponential, a zero crossing (up
        # and down constants swap) and, with a rest gain, |v| = rest_speed.
        for _ in range(16):
            if left <= 0.0:
                break
            gap = u - v
            if gap == 0.0:
                dist += v * left
                left = 0.0
                break
            probe = v if v != 0.0 else gap  # the side the speed is on just after now
            speeding_up = (gap > 0.0) == (probe > 0.0)
            tau = self.tau_up if speeding_up else self.tau_down
            bound = 0.0 if u * v < 0.0 else math.nan  # the next speed where the law changes
            if slow:
                edge = self.rest_speed
                if abs(v) < edge or (abs(v) == edge and not speeding_up) or u * v < 0.0:
                    tau /= self.rest_gain
                for b in (edge, -edge):
                    if (v < b < u or u < b < v) and (math.isnan(bound) or abs(b - v) < abs(bound - v)):
                        bound = b
            if abs(gap) > sat * tau * (1.0 + 1e-12):
                knee = u - math.copysign(sat * tau, gap)  # where the exponential takes over
                end = knee if math.isnan(bound) or abs(knee - v) <= abs(bound - v) else bound
                need = abs(end - v) / sat
                seg = min(left, need)
                v_new = end if seg >= need and end == bound else v + math.copysign(sat * seg, gap)
                dist += 0.5 * (v + v_new) * seg
            else:
                seg = left
                hit = False
                if not math.isnan(bound):
                    t_bound = tau * math.log((v - u) / (bound - u))
                    if t_bound <= seg:
                        seg, hit = t_bound, True
                decay = math.exp(-seg / tau)
                v_new = bound if hit else u + (v - u) * decay
                dist += u * seg + (v - u) * tau * (1.0 - decay)
            v = v_new
            left -= seg
        if left > 0.0:  # only reachable through floating-point corner cases: finish on the lag
            tau = self.tau_up
            decay = math.exp(-left / tau)
            dist += u * left + (v - u) * tau * (1.0 - decay)
            v = u + (v - u) * decay
        return v, dist

    def command_for(self, v0: float, v1: float, dt: float) -> float:
        # Closed form while unsaturated and not crossing zero: v1 = u + (v0 - u) e^(-dt/tau).
        same_side = v0 == 0.0 or v1 == 0.0 or (v0 > 0.0) == (v1 > 0.0)
        plain_gain = self.rest_gain == 1.0
        plain = plain_gain or min(abs(v0), abs(v1)) >= self.rest_speed
        if same_side and plain and dt > 0.0:
            speeding_up = abs(v1) > abs(v0)
            tau = self.tau_up if speeding_up else self.tau_down
            decay = math.exp(-dt / tau)
            u = (v1 - v0 * decay) / (1.0 - decay)
            if abs(u - v0) <= self.saturation * tau and abs(u) <= self.max_command and (plain_gain or u * v0 >= 0.0):
                return u
            reach = self.saturation * dt
            if plain_gain and abs(v1 - v0) >= reach * (1.0 - 1e-12) and (speeding_up or abs(v0) >= reach):
                # At (or past) what saturation allows: every command beyond the knee gives the
                # same speed, so give the least one (slewing the whole period ends at the knee),
                # not whichever a root search lands on: a car quicker than its model would
                # turn a far one into a step.
                step = math.copysign(1.0, v1 - v0)
                return self._clamp(v0 + step * reach + step * self.saturation * tau)
        return super().command_for(v0, v1, dt)

    def max_change(self, dt: float) -> float:
        return self.saturation * dt

    def braking_excess(self, dv: float, dt: float) -> float:
        if dv <= 0.0:
            return 0.0
        tau = self.tau_down
        decay = math.exp(-dt / tau)
        if self.rest_gain == 1.0 and dv / (1.0 - decay) <= self.saturation * tau:
            # integral of the normalised exponential step: tau - dt e^(-dt/tau) / (1 - e^(-dt/tau))
            return dv * (tau - dt * decay / (1.0 - decay))
        return super().braking_excess(dv, dt)


class Scaled(SpeedLoop):
    """`inner`, seen through odometry that reads `gain` times the loop's speed (a wheel-radius
    error of the odometry, or a speed loop that settles off its command): speeds and distances
    in the odometry's units, commands in the loop's. Learned online (`core.learning`)."""

    def __init__(self, inner: SpeedLoop, gain: float) -> None:
        self.inner = inner
        self.gain = require_range("speed_loop.gain", gain, low=0.5, high=2.0)
        self.max_command = inner.max_command

    @property
    def kind(self) -> str:
        return self.inner.kind

    def propagate(self, v: float, u: float, dt: float) -> tuple[float, float]:
        g = self.gain
        v_end, dist = self.inner.propagate(v / g, u, dt)
        return v_end * g, dist * g

    def command_for(self, v0: float, v1: float, dt: float) -> float:
        return self.inner.command_for(v0 / self.gain, v1 / self.gain, dt)

    def max_change(self, dt: float) -> float:
        return self.inner.max_change(dt) * self.gain

    @property
    def lags(self) -> bool:
        return self.inner.lags

    def braking_excess(self, dv: float, dt: float) -> float:
        return self.inner.braking_excess(dv / self.gain, dt) * self.gain

    def to_dict(self) -> dict[str, float | str]:
        return self.inner.to_dict()

    def with_max_command(self, max_command: float) -> SpeedLoop:
        return Scaled(self.inner.with_max_command(max_command), self.gain)

    def for_planning(self) -> SpeedLoop:
        inner = self.inner.for_planning()
        return self if inner is self.inner else Scaled(inner, self.gain)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Scaled) and other.inner == self.inner and other.gain == self.gain

    def __hash__(self) -> int:
        return hash((self.inner, self.gain))

    def __repr__(self) -> str:
        return f"Scaled({self.inner!r}, gain={self.gain!r})"


def speed_loop_from_dict(data: Mapping[str, object], *, where: str = "speed_loop") -> SpeedLoop:
    """Build a model from its profile form, e.g. {"model": "first_order", "tau_up": 0.12, ...}."""
    from f110nav.errors import ConfigError

    kinds: dict[str, type[SpeedLoop]] = {"ideal": Ideal, "rate_limited": RateLimited, "first_order": FirstOrder}
    kind = data.get("model")
    if kind not in kinds:
        raise ConfigError(f"{where}.model", "one of " + ", ".join(kinds), kind)
    cls = kinds[str(kind)]
    allowed = set(cls.__dataclass_fields__)  # type: ignore[attr-defined]
    params = {k: v for k, v in data.items() if k != "model"}
    for key in params:
        if key not in allowed:
            raise ConfigError(f"{where}.{key}", f"one of the {kind} keys: " + ", ".join(sorted(allowed)), key)
    try:
        return cls(**params)
    except ConfigError as error:
        raise ConfigError(error.field.replace("speed_loop", where, 1), error.allowed, error.value) from None
