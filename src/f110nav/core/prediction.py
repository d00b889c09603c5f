"""Commands in flight and the forward prediction through them.

A command sent at time t takes effect at t + actuation latency and holds until the next one
takes effect. Odometry describes the car `sensor` seconds before its stamp. So the state when the
next command takes effect is the measured state pushed through every command whose effect
window overlaps (measurement time, now + actuation latency], under the speed-loop model.
"""

from __future__ import annotations

from collections import deque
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
    """The commands sent recently, with the time each takes effect."""

    def __init__(self, horizon: float) -> None:
        self._horizon = horizon  # s of history worth keeping behind the newest measurement
        self._sent: deque[SentCommand] = deque()

    def record(self, effect_time: float, velocity: float) -> None:
        self._sent.append(SentCommand(effect_time, velocity))

    def clear(self) -> None:
        self._sent.clear()

    def commands_since(self, time: float) -> list[SentCommand]:
        """The command in effect at `time` (if known) followed by all that take effect later."""
        sent = self._sent
        # Drop what can no longer matter: commands superseded before (time - horizon).
        while len(sent) >= 2 and sent[1].effect_time <= time - self._horizon:
            sent.popleft()
        start = 0
        for i, cmd in enumerate(sent):
            if cmd.effect_time <= time + TIME_EPS:
                start = i
            else:
                break
        return list(sent)[start:]

    def known_at(self, time: float) -> bool:
        """Is the command in effect at `time` one we sent (not an assumption)?"""
        return bool(self._sent) and self._sent[0].effect_time <= time + TIME_EPS

    def all_zero_since(self, time: float) -> bool:
        """True if the command in effect at `time` and every later one is exactly 0."""
        return all(cmd.velocity == 0.0 for cmd in self.commands_since(time))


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
    t, s, v = measured_at, position, speed
    commands = history.commands_since(measured_at)
    u = speed
    for cmd in commands:
        if cmd.effect_time <= t + TIME_EPS:
            u = cmd.velocity
            continue
        if cmd.effect_time >= until - TIME_EPS:
            break  # a command taking effect at `until` itself acts after it (left limit)
        v, ds = loop.propagate(v, u, cmd.effect_time - t)
        s += ds
        t = cmd.effect_time
        u = cmd.velocity
    if until > t:
        v, ds = loop.propagate(v, u, until - t)
        s += ds
    return s, v
