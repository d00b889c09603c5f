"""A hand-rolled closed loop for tests that need to intervene between control steps."""

from __future__ import annotations

from collections.abc import Callable

from f110nav import DriveCommand, Navigation
from f110nav.core.navigation import NavStatus
from f110nav.core.speed_loop import SpeedLoop
from f110nav.sim import CarModel, CarSimulator, OdometryMsg, load_car

Filter = Callable[[OdometryMsg], list[OdometryMsg]]


def loop(
    nav: Navigation,
    sim: CarSimulator,
    *,
    start: float,
    stop: float,
    period: float,
    odometry: Filter | None = None,
    before: Callable[[float], None] | None = None,
    statuses: list[NavStatus] | None = None,
) -> list[tuple[float, DriveCommand]]:
    """Run nav on sim from `start` to `stop` [s]; `odometry` may drop, alter or add messages;
    `statuses`, if given, gets nav's status after each call."""
    commands = []
    k = round(start / period)
    while k * period <= stop + 1e-9:
        now = k * period
        sim.advance_to(now)
        for msg in sim.take_odometry(now):
            for delivered in odometry(msg) if odometry else [msg]:
                nav.update_odometry(**delivered.kwargs())
        if before is not None:
            before(now)
        cmd = nav.run(now=now)
        sim.send(cmd, now)
        commands.append((now, cmd))
        if statuses is not None:
            statuses.append(nav.status)
        k += 1
    return commands


def hold_speed(sim: CarSimulator, nav: Navigation, speed: float, *, until: float, period: float = 0.05) -> None:
    """Someone else drives the car at `speed` [m/s] until `until` [s]; nav only listens (each
    message received when taken: a nav that ran before would otherwise judge the messages by
    its last call's clock and refuse them as stamped in the future)."""
    t = sim.time
    while t <= until + 1e-9:
        sim.advance_to(t)
        for msg in sim.take_odometry(t):
            nav.update_odometry(**msg.kwargs(), received=t)
        sim.send(DriveCommand(speed, 0.0), t)
        t += period
    sim.advance_to(until)
    for msg in sim.take_odometry(until):
        nav.update_odometry(**msg.kwargs(), received=until)


def exact_ut() -> CarModel:
    """The ut-automata car with the exact integration: micrometre checks of a known car."""
    return load_car("ut-automata-exact")


class HeldLearner:
    """A learner that holds `loop` as what it learned, confirmed or not, and learns nothing
    more: a first-order loop with a slow start from rest is what timing jitter over DDS once
    made the learner see in a rate-limited car. Put it in as `nav._learner`."""

    active, offset = True, 0.0

    def __init__(self, loop: SpeedLoop, confirmed: bool) -> None:
        self.confirmed = confirmed
        self._loop = loop

    def loop(self) -> SpeedLoop:
        return self._loop

    def lead_loop(self, in_use: SpeedLoop, *, known: bool, current: bool) -> SpeedLoop:
        return in_use

    def misses(self, loop: object) -> float:
        return 0.0

    def model(self) -> None:
        return None

    def step(self, *, full: bool, interval: float | None = None) -> bool:
        return False

    def command(self, *args: object) -> None: ...
    def observe(self, *args: object, **kwargs: object) -> None: ...
    def shift(self, offset: float) -> None: ...
    def forget_recent(self) -> None: ...
