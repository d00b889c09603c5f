"""Commands in flight and the forward prediction through them.

A command sent at time t takes effect at t + actuation latency and holds until the next one
takes effect. Odometry describes the car `sensor` seconds before its stamp. So the state when the
next command takes effect is the measured state pushed through every command whose effect
window overlaps (measurement time, now + actuation latency], under the speed-loop model.
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass

from f110nav.core.speed_loop import SpeedLoop

#: Times closer than this [s] are the same instant (a command due at a measurement's time acts
#: after it, as the simulator and a sampled car see it).
TIME_EPS = 1e-9


@dataclass(frozen=True)
class SentCommand:
    effect_time: float  # s, when the car starts to follow it
    velocity: float  # m/s


class CommandHistory:
    """The commands sent recently, with the time each takes effect (sorted, bisect look-ups)."""

    def __init__(self, horizon: float) -> None:
        self._horizon = horizon  # s of history worth keeping behind the newest measurement
        self._times: list[float] = []  # effect times [s], non-decreasing
        self._sent: list[SentCommand] = []
        self._start = 0  # entries before this index are dropped (compacted lazily)
        self._deleted = 0  # entries deleted from the front of the lists so far
        # Index (counting deleted ones) of the newest non-zero command, -1 if none: "all zero
        # since" is one comparison (asked several times a message, on the command's path).
        self._last_nonzero = -1

    def record(self, effect_time: float, velocity: float) -> None:
        if velocity != 0.0:
            self._last_nonzero = self._deleted + len(self._sent)
        self._times.append(effect_time)
        self._sent.append(SentCommand(effect_time, velocity))

    def replace_last(self, velocity: float) -> None:
        """The newest command was not sent as computed: this velocity [m/s] was."""
        if len(self._sent) > self._start:
            self._sent[-1] = SentCommand(self._sent[-1].effect_time, velocity)
            newest = self._deleted + len(self._sent) - 1
            if velocity != 0.0:
                self._last_nonzero = newest
            elif self._last_nonzero == newest:
                nonzero = [i for i, cmd in enumerate(self._sent) if cmd.velocity != 0.0]
                self._last_nonzero = self._deleted + nonzero[-1] if nonzero else -1

    def retime(self, shift: float, horizon: float | None = None) -> None:
        """Every command takes effect `shift` [s] later than recorded (the actuation dead time
        was re-told); `horizon` [s]: keep this much history from now on."""
        self._times = [t + shift for t in self._times]
        self._sent = [SentCommand(c.effect_time + shift, c.velocity) for c in self._sent]
        if horizon is not None:
            self._horizon = horizon

    def clear(self) -> None:
        self._times.clear()
        self._sent.clear()
        self._start = self._deleted = 0
        self._last_nonzero = -1

    def commands_since(self, time: float) -> list[SentCommand]:
        """The command in effect at `time` (if known) followed by all that take effect later."""
        self._prune(time - self._horizon)
        first = bisect.bisect_right(self._times, time + TIME_EPS, lo=self._start) - 1
        return self._sent[max(first, self._start) :]

    def known_at(self, time: float) -> bool:
        """Is the command in effect at `time` one we sent (not an assumption)?"""
        return len(self._sent) > self._start and self._times[self._start] <= time + TIME_EPS

    def all_zero_since(self, time: float) -> bool:
        """True if the command in effect at `time` and every later one is exactly 0."""
        self._prune(time - self._horizon)
        first = bisect.bisect_right(self._times, time + TIME_EPS, lo=self._start) - 1
        return self._last_nonzero < self._deleted + max(first, self._start)

    def _prune(self, before: float) -> None:
        """Forget commands superseded before `before` [s] (keep the one in effect then)."""
        keep_from = bisect.bisect_right(self._times, before, lo=self._start) - 1
        if keep_from > self._start:
            self._start = keep_from
        if self._start > 256 and self._start > len(self._times) // 2:
            del self._times[: self._start], self._sent[: self._start]
            self._deleted += self._start
            self._start = 0


def predict(
    *,
    position: float,
    speed: float,
    measured_at: float,
    until: float,
    history: CommandHistory,
    loop: SpeedLoop,
) -> tuple[float, float]:
    """Position [m] and speed [m/s] at `until` [s], from a measurement at `measured_at` [s].

    Before the first recorded command the car is assumed to hold its measured speed, so a car
    that was already moving when the controller started is predicted correctly.
    """
    (s, v), _ = _predict_lanes(position, speed, None, measured_at, until, history, loop)
    return s, v


def predict_perturbed(
    *,
    position: float,
    speed: float,
    perturbed_speed: float,
    measured_at: float,
    until: float,
    history: CommandHistory,
    loop: SpeedLoop,
) -> tuple[tuple[float, float], tuple[float, float]]:
    """`predict` from `speed` and from `perturbed_speed` in one walk through the commands:
    (position, speed) of each, exactly as two `predict` calls give them (the estimator's
    finite-difference linearisation, at half the cost)."""
    lanes = _predict_lanes(position, speed, perturbed_speed, measured_at, until, history, loop)
    assert lanes[1] is not None
    return lanes[0], lanes[1]


def _predict_lanes(
    position: float,
    speed: float,
    other: float | None,
    measured_at: float,
    until: float,
    history: CommandHistory,
    loop: SpeedLoop,
) -> tuple[tuple[float, float], tuple[float, float] | None]:
    """`predict` from `speed`, and from `other` too unless None, through the same commands."""
    t, s, v = measured_at, position, speed
    s2 = position
    v2 = other if other is not None else 0.0
    u = speed  # before the first command the car holds its measured speed (each lane its own)
    u2 = v2
    for cmd in history.commands_since(measured_at):
        if cmd.effect_time <= t + TIME_EPS:
            u = u2 = cmd.velocity
            continue
        if cmd.effect_time >= until - TIME_EPS:
            break  # a command taking effect at `until` itself acts after it (left limit)
        v, ds = loop.propagate(v, u, cmd.effect_time - t)
        s += ds
        if other is not None:
            v2, ds2 = loop.propagate(v2, u2, cmd.effect_time - t)
            s2 += ds2
        t = cmd.effect_time
        u = u2 = cmd.velocity
    if until > t:
        v, ds = loop.propagate(v, u, until - t)
        s += ds
        if other is not None:
            v2, ds2 = loop.propagate(v2, u2, until - t)
            s2 += ds2
    return (s, v), ((s2, v2) if other is not None else None)
