"""How much faster than planned the speed changes between control calls that alternate.

The law keeps the speed on a ramp at the hold ends: each command, held for its hold, moves the
speed by limit x hold. Inside a hold a lagging loop does not move evenly (a first-order loop moves
most at the start, a rate limit all at once). With calls evenly spaced, any interval between
calls holds one whole hold's worth of change, wherever the dead time puts the holds; with calls
alternating (a gym stepping 10 ms physics under a 40 Hz loop: 30, 20, 30 ms) a short interval can
take the front of a long hold, and the car changes speed faster than the limit there (4 % on a
first-order ESC loop at 20 Hz). The factor here says by how much, so the plan can be derated.
"""

from __future__ import annotations

import math

from f110nav.core.speed_loop import SpeedLoop


def window_factor(loop: SpeedLoop, rate: float, holds: tuple[float, float], *, rising: bool, delay: float) -> float:
    """The worst ratio of the speed's change over one interval between calls to `rate` [m/s^2]
    x that interval.

    holds [s]: the two hold times that alternate, the first the one of the command sent at a
    call. delay [s]: from a call to its command's effect (the actuation dead time). The loop
    is driven on a ramp of `rate` at the hold ends (up if `rising`, else down), away from rest.
    1.0: the calls see no excess.
    """
    h1, h2 = holds
    sign = 1.0 if rising else -1.0
    cycle = h1 + h2
    drift = sign * rate * cycle  # m/s: the speed's change over a cycle of two holds
    # Clear of rest (where a loop may start slower): speeds above 1 m/s, and, braking, commands
    # that do not yet reverse (a loop may follow a command against its motion slower too).
    base = 1.0 if rising else 1.0 + rate * cycle  # m/s, the speed at the cycle's start
    starts: list[tuple[float, float, float]] = []  # per hold: its start [s], speed then [m/s], command
    for _ in range(2):
        starts = []
        for start, hold in ((0.0, h1), (h1, h2)):
            v0 = base + sign * rate * start
            starts.append((start, v0, loop.command_for(v0, v0 + sign * rate * hold, hold)))
        reversing = min(u for _, _, u in starts)
        if rising or reversing >= 1.0:
            break
        base += 1.0 - reversing

    def speed(x: float) -> float:
        """The speed [m/s] at x [s] from a cycle's start (any x: the cycles repeat, `drift` apart)."""
        turns = math.floor(x / cycle)
        x -= turns * cycle
        start, v0, u = starts[1] if x >= h1 else starts[0]
        return turns * drift + loop.propagate(v0, u, x - start)[0]

    worst = 1.0
    # The interval from a call to the next is its command's hold, earlier by the delay.
    for begin, length in ((-delay, h1), (h1 - delay, h2)):
        moved = sign * (speed(begin + length) - speed(begin))
        worst = max(worst, moved / (rate * length))
    return worst if worst > 1.0 + 1e-9 else 1.0  # rounding is no excess
