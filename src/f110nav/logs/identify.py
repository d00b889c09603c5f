"""Identify a car from one excitation run: dead time, speed loop and odometry scale.

The course tuned latency by trial and error ("increase it until the car stops short"). Here a
standard manoeuvre of speed steps (`excitation`) is driven once; the log's commands and odometry
speeds are fitted by simulating each speed-loop model through the commands, delayed by a dead
time, and minimising the squared speed error (coordinate descent, golden-section per parameter,
from a grid start). The winning model, the dead time and, given the measured true distance, the
odometry scale go into a car profile that `drive`, `ros nav` and `navigation_for` load.
Pure numpy: no I/O here (see `logs.io` for reading logs).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from functools import partial

import numpy as np
from numpy.typing import NDArray

from f110nav.core.limits import Latency
from f110nav.core.speed_loop import FirstOrder, RateLimited, SpeedLoop
from f110nav.errors import ConfigError
from f110nav.sim.car import CarModel

#: Speed levels [m/s] of the standard manoeuvre and how long each is held [s].
EXCITATION_LEVELS = (0.0, 0.5, 1.0, 0.2, 1.5, 0.6, 2.0, 1.0, 0.0)
EXCITATION_HOLD_S = 1.2


class IdentificationError(ValueError):
    """The log cannot identify the car; the message says why (no excitation, too short...)."""


@dataclass(frozen=True)
class SpeedLog:
    """What identification needs: the commands as sent and the odometry speed as measured."""

    command_time: NDArray[np.float64]  # s, when each command was sent
    command: NDArray[np.float64]  # m/s
    odom_time: NDArray[np.float64]  # s, odometry stamps
    odom_speed: NDArray[np.float64]  # m/s, as odometry reports it
    odom_xy: NDArray[np.float64] | None = None  # m, odometry positions (n x 2), when logged


@dataclass(frozen=True)
class Identification:
    dead_time: float  # s, sensor + actuation
    speed_loop: SpeedLoop
    rms_error: float  # m/s, measured vs model speed
    alternatives: dict[str, float]  # model -> rms [m/s]
    odometry_scale: float  # odometry travel / true travel (1.0 when not measured)
    samples: int
    speed_gain: float = 1.0  # odometry speed / model speed: the scale error seen in speed

    def car(self, base: CarModel | None = None, *, name: str = "identified") -> CarModel:
        """A car profile with what was identified (the rest from `base`)."""
        base = CarModel() if base is None else base
        return replace(
            base,
            name=name,
            speed_loop=self.speed_loop,
            latency=Latency(sensor=0.0, actuation=self.dead_time),
            odometry=replace(base.odometry, scale_error=self.odometry_scale - 1.0),
        )


def excitation(rate: float = 20.0) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The standard manoeuvre: (times [s], commanded speeds [m/s]) at `rate` Hz."""
    n = round(EXCITATION_HOLD_S * rate)
    speeds = np.repeat(np.asarray(EXCITATION_LEVELS, dtype=float), n)
    return np.arange(speeds.size) / rate, speeds


def model_speed(log: SpeedLog, dead_time: float, loop: SpeedLoop) -> NDArray[np.float64]:
    """Speed the model predicts at each odometry stamp (starting from the first measurement)."""
    effects = log.command_time + dead_time
    out = np.empty(log.odom_time.size)
    t = float(log.odom_time[0])
    v = float(log.odom_speed[0])
    i = int(np.searchsorted(effects, t, side="right"))
    u = float(log.command[i - 1]) if i > 0 else 0.0
    out[0] = v
    for k in range(1, log.odom_time.size):
        target = float(log.odom_time[k])
        while i < effects.size and effects[i] <= target:
            v, _ = loop.propagate(v, u, float(effects[i]) - t)
            t = float(effects[i])
            u = float(log.command[i])
            i += 1
        v, _ = loop.propagate(v, u, target - t)
        t = target
        out[k] = v
    return out


def identify(log: SpeedLog, *, true_distance: float | None = None, max_dead_time: float = 0.4) -> Identification:
    """Fit dead time and speed loop to `log`; refuse, with the reason, if it cannot."""
    _check(log)
    fits = {
        "rate_limited": _fit(log, "rate_limited", max_dead_time),
        "first_order": _fit(log, "first_order", max_dead_time),
    }
    rms = {name: fit[2] for name, fit in fits.items()}
    # The simpler model wins unless the richer one is clearly better.
    best = "rate_limited" if rms["rate_limited"] <= 1.05 * rms["first_order"] else "first_order"
    dead, loop, error, gain = fits[best]
    scale = 1.0
    if true_distance is not None:
        if not (math.isfinite(true_distance) and true_distance > 0.1):
            raise ConfigError("--true-distance", "a finite distance > 0.1 m", true_distance)
        scale = odometry_travel(log) / true_distance
    return Identification(dead, loop, error, rms, scale, int(log.odom_time.size), speed_gain=gain)


def odometry_travel(log: SpeedLog) -> float:
    """Distance [m] odometry says was driven.

    From the positions when logged (the manoeuvre is driven straight: from the mean pose at
    rest before to the mean pose at rest after, so position noise averages out); else the speed
    integrated over the stamps.
    """
    if log.odom_xy is not None and len(log.odom_xy) >= 2:
        # Average the poses while standing before and after (the manoeuvre starts and ends at rest).
        moving = np.flatnonzero(np.abs(log.odom_speed) > 1e-3)
        if moving.size:
            first, last = int(moving[0]), int(moving[-1])
            start = log.odom_xy[: max(first, 1)].mean(axis=0)
            end = log.odom_xy[last + 1 :].mean(axis=0) if last + 1 < len(log.odom_xy) else log.odom_xy[-1]
            return float(np.hypot(*(end - start)))
    return float(np.trapezoid(np.abs(log.odom_speed), log.odom_time))


# -- fitting ---------------------------------------------------------------------------------
_GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0


def _check(log: SpeedLog) -> None:
    if log.odom_time.size < 40 or log.command_time.size < 10:
        raise IdentificationError(
            f"too short: {log.odom_time.size} odometry and {log.command_time.size} command messages "
            "(need at least 40 and 10; drive the whole `f110nav excite` manoeuvre)"
        )
    if np.any(np.diff(log.odom_time) <= 0) or np.any(np.diff(log.command_time) < 0):
        raise IdentificationError("stamps are not increasing: the log is out of order or has duplicates")
    levels = np.unique(np.round(log.command, 3))
    if levels.size < 3 or np.ptp(log.command) < 0.2:
        raise IdentificationError(
            f"no excitation: the commands take {levels.size} distinct value(s) spanning "
            f"{np.ptp(log.command):.3f} m/s (need speed steps: use `f110nav excite`)"
        )
    if np.ptp(log.odom_speed) < 0.1:
        raise IdentificationError("the car did not move: odometry speed never changed by 0.1 m/s")


def _build(kind: str, p: dict[str, float]) -> SpeedLoop:
    if kind == "rate_limited":
        return RateLimited(accel=p["accel"])
    return FirstOrder(tau_up=p["tau_up"], tau_down=p["tau_down"], saturation=p["saturation"])


def _fit(log: SpeedLog, kind: str, max_dead: float) -> tuple[float, SpeedLoop, float, float]:
    """Best of a few starts (short and long time constants, weak and strong saturation)."""
    starts = [(0.05, 3.0), (0.05, 12.0), (0.3, 3.0), (0.3, 12.0)] if kind == "first_order" else [(0.1, 9.0)]
    fits = [_fit_from(log, kind, max_dead, tau, sat) for tau, sat in starts]
    return min(fits, key=lambda fit: fit[2])


def _fit_from(
    log: SpeedLog, kind: str, max_dead: float, tau: float, sat: float
) -> tuple[float, SpeedLoop, float, float]:
    bounds = {
        "dead": (0.0, max_dead),
        "accel": (0.3, 40.0),
        "tau_up": (0.005, 2.0),
        "tau_down": (0.005, 2.0),
        "saturation": (0.3, 40.0),
        "gain": (0.8, 1.25),
    }
    loop_names = ["accel"] if kind == "rate_limited" else ["tau_up", "tau_down", "saturation"]
    names = ["dead", *loop_names, "gain"]
    p = {"dead": 0.1, "accel": sat, "tau_up": tau, "tau_down": tau, "saturation": sat, "gain": 1.0}

    def cost(q: dict[str, float]) -> float:
        # Odometry reports gain x the true speed (its scale error): the model runs in true speed.
        residual = q["gain"] * model_speed(log, q["dead"], _build(kind, q)) - log.odom_speed
        return float(np.mean(residual * residual))

    # Grid start on the dead time: it shapes the cost most.
    grid = np.arange(0.0, max_dead + 1e-9, 0.01)
    p["dead"] = float(min(grid, key=lambda d: cost({**p, "dead": float(d)})))
    for name in names:
        lo, hi = bounds[name]
        if name == "dead":
            lo, hi = max(lo, p[name] - 0.03), min(hi, p[name] + 0.03)
        p[name] = _golden(partial(_with, cost, p, name), lo, hi, log_scale=name != "dead")

    # Dead time and time constants trade off along a narrow valley: finish with Nelder-Mead
    # (dead time linear, the rest in log space, all clipped to their bounds).
    def unpack(x: NDArray[np.float64]) -> dict[str, float]:
        q = dict(p)
        for j, name in enumerate(names):
            lo, hi = bounds[name]
            value = float(x[j]) if name == "dead" else math.exp(float(x[j]))
            q[name] = min(max(value, lo), hi)
        return q

    best = np.array([p[n] if n == "dead" else math.log(p[n]) for n in names])
    steps = np.array([0.01 if n == "dead" else 0.2 for n in names])
    for _ in range(3):  # restarts with a fresh simplex leave local stalls behind
        best = _nelder_mead(lambda x: cost(unpack(x)), best, steps)
    p = unpack(best)
    return p["dead"], _build(kind, p), math.sqrt(cost(p)), p["gain"]


def _with(cost: Callable[[dict[str, float]], float], p: dict[str, float], name: str, value: float) -> float:
    """cost of p with one parameter replaced."""
    return cost({**p, name: value})


def _nelder_mead(
    f: Callable[[NDArray[np.float64]], float], x0: NDArray[np.float64], step: NDArray[np.float64], iters: int = 400
) -> NDArray[np.float64]:
    """Minimise f from x0 with the Nelder-Mead simplex (standard coefficients)."""
    n = x0.size
    simplex = [x0] + [x0 + step * np.eye(n)[i] for i in range(n)]
    values = [f(x) for x in simplex]
    for _ in range(iters):
        order = np.argsort(values)
        simplex = [simplex[i] for i in order]
        values = [values[i] for i in order]
        if abs(values[-1] - values[0]) <= 1e-14 * max(1.0, abs(values[0])):
            break
        centroid = np.mean(simplex[:-1], axis=0)
        reflected = centroid + (centroid - simplex[-1])
        fr = f(reflected)
        if fr < values[0]:
            expanded = centroid + 2.0 * (centroid - simplex[-1])
            fe = f(expanded)
            simplex[-1], values[-1] = (expanded, fe) if fe < fr else (reflected, fr)
        elif fr < values[-2]:
            simplex[-1], values[-1] = reflected, fr
        else:
            contracted = centroid + 0.5 * (simplex[-1] - centroid)
            fc = f(contracted)
            if fc < values[-1]:
                simplex[-1], values[-1] = contracted, fc
            else:
                simplex = [simplex[0] + 0.5 * (x - simplex[0]) for x in simplex]
                values = [values[0]] + [f(x) for x in simplex[1:]]
    best: NDArray[np.float64] = simplex[int(np.argmin(values))]
    return best


def _golden(f: Callable[[float], float], lo: float, hi: float, *, log_scale: bool, steps: int = 30) -> float:
    """Minimise a unimodal f on [lo, hi] (in log space for scale parameters)."""
    a, b = (math.log(lo), math.log(hi)) if log_scale else (lo, hi)

    def g(x: float) -> float:
        return float(f(math.exp(x) if log_scale else x))

    c, d = b - _GOLDEN * (b - a), a + _GOLDEN * (b - a)
    fc, fd = g(c), g(d)
    for _ in range(steps):
        if fc < fd:
            b, d, fd = d, c, fc
            c = b - _GOLDEN * (b - a)
            fc = g(c)
        else:
            a, c, fc = c, d, fd
            d = a + _GOLDEN * (b - a)
            fd = g(d)
    x = 0.5 * (a + b)
    return math.exp(x) if log_scale else x
