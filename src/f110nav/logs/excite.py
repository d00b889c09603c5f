"""Drive the excitation manoeuvre open-loop on the embedded car and collect what it logs."""

from __future__ import annotations

import numpy as np

from f110nav.core.navigation import DriveCommand, NavStatus, Phase
from f110nav.logs.identify import SpeedLog, excitation
from f110nav.sim.car import CarModel, CarSimulator
from f110nav.sim.closed_loop import DriveObserver

_IDLE = NavStatus(Phase.IDLE, "excitation manoeuvre", 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, False, 0)


def run_excitation(
    car: CarModel, *, seed: int = 0, rate: float = 20.0, observer: DriveObserver | None = None
) -> SpeedLog:
    """Send the manoeuvre's commands to the simulated car; return commands and odometry speeds."""
    times, speeds = excitation(rate)
    sim = CarSimulator(car, seed=seed, start_time=0.0)
    odom_t: list[float] = []
    odom_v: list[float] = []
    odom_xy: list[tuple[float, float]] = []
    odom_theta: list[float] = []
    for t, v in zip(times, speeds, strict=True):
        sim.advance_to(float(t))
        for msg in sim.take_odometry(float(t)):
            odom_t.append(msg.stamp)
            odom_v.append(msg.vel[0])
            odom_xy.append(msg.loc)
            odom_theta.append(msg.angle)
            if observer is not None:
                observer.odometry(msg)
        command = DriveCommand(float(v), 0.0)
        sim.send(command, float(t))
        if observer is not None:
            observer.command(float(t), command)
            observer.true_pose(float(t), *sim.pose)
            observer.status(float(t), _IDLE, command)
    # Let the car come to rest and the last odometry arrive before the log ends.
    end = float(times[-1]) + 1.0 + car.latency.total
    sim.send(DriveCommand(0.0, 0.0), float(times[-1]))
    sim.advance_to(end)
    for msg in sim.take_odometry(end):
        odom_t.append(msg.stamp)
        odom_v.append(msg.vel[0])
        odom_xy.append(msg.loc)
        odom_theta.append(msg.angle)
        if observer is not None:
            observer.odometry(msg)
    return SpeedLog(
        times.astype(float),
        speeds.astype(float),
        np.asarray(odom_t),
        np.asarray(odom_v),
        np.asarray(odom_xy),
        np.asarray(odom_theta),
    )
