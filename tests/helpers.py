"""A hand-rolled closed loop for tests that need to intervene between control steps."""

from __future__ import annotations

from collections.abc import Callable

from f110nav import DriveCommand, Navigation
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
) -> list[tuple[float, DriveCommand]]:
    """Run nav on sim from `start` to `stop` [s]; `odometry` may drop, alter or add messages."""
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
        k += 1
    return commands


def hold_speed(sim: CarSimulator, nav: Navigation, speed: float, *, until: float, period: float = 0.05) -> None:
    """Someone else drives the car at `speed` [m/s] until `until` [s]; nav only listens."""
    t = sim.time
    while t <= until + 1e-9:
        sim.advance_to(t)
        for msg in sim.take_odometry(t):
            nav.update_odometry(**msg.kwargs())
        sim.send(DriveCommand(speed, 0.0), t)
        t += period
    sim.advance_to(until)
    for msg in sim.take_odometry(until):
        nav.update_odometry(**msg.kwargs())


def exact_ut() -> CarModel:
    """The ut-automata car with the exact integration: micrometre checks of a known car."""
    return load_car("ut-automata-exact")
