"""Identify a car from one excitation run: dead time, speed loop, odometry scale, rate and noise.

The course tuned latency by trial and error ("increase it until the car stops short"). Here a
standard manoeuvre of speed steps (`excitation`) is driven once; the log's commands and odometry
speeds are fitted by simulating each speed-loop model through the commands, delayed by a dead
time, and minimising the squared speed error (coordinate descent, golden-section per parameter,
from a grid start, then Nelder-Mead). The winning model, the dead time, the odometry's rate and
noise and, given the measured true distance, the odometry scale go into a car profile that
`drive`, `ros nav` and `navigation_for` load.

A log that cannot give a trustworthy profile is named, not fitted silently: `check_units`
(implausible stamp intervals, speeds, stamps or speeds in other units) before the fit, and the
quality gates after it (`Identification.problems`: residuals far above the odometry noise,
parameters at their bounds, parameters the manoeuvre did not excite). Non-finite values are
refused outright. Pure numpy: no I/O here (see `logs.io` for reading logs).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from functools import partial

import numpy as np
from numpy.typing import NDArray

from f110nav.core.limits import Latency
from f110nav.core.speed_loop import SpeedLoop, speed_loop_from_dict
from f110nav.errors import ConfigError
from f110nav.sim.car import CarModel

#: Speed levels [m/s] of the standard manoeuvre and how long each is held [s].
EXCITATION_LEVELS = (0.0, 0.5, 1.0, 0.2, 1.5, 0.6, 2.0, 1.0, 0.0)
EXCITATION_HOLD_S = 1.2
#: The longest dead time (sensor + actuation) the fit considers [s].
MAX_DEAD_TIME_S = 1.0
#: The speed-loop models fitted: each parameter's bounds, and the start values tried.
MODELS: dict[str, dict[str, tuple[float, float]]] = {
    "rate_limited": {"accel": (0.3, 40.0)},
    "first_order": {"tau_up": (0.005, 2.0), "tau_down": (0.005, 2.0), "saturation": (0.3, 40.0)},
}
_STARTS: dict[str, list[dict[str, float]]] = {
    "rate_limited": [{"accel": 9.0}],
    "first_order": [
        {"tau_up": tau, "tau_down": tau, "saturation": sat}
        for tau, sat in ((0.05, 3.0), (0.05, 12.0), (0.3, 3.0), (0.3, 12.0))
    ],
}
#: Odometry speed / model speed (the odometry's scale error as seen in speed).
GAIN_BOUNDS = (0.8, 1.25)
#: Plausible units: odometry intervals [s], speeds [m/s].
ODOMETRY_INTERVAL_S = (0.005, 0.2)
MAX_PLAUSIBLE_SPEED = 30.0
#: Quality gates: rms of residual / noise, share of samples beyond OUTLIER_Z noise, relative
#: standard error of a loop parameter (and absolute of the dead time [s]) that counts as unexcited.
RESIDUAL_Z_RMS = 3.0
OUTLIER_Z = 6.0
OUTLIER_SHARE = 0.02
UNEXCITED_RELATIVE = 0.3
UNEXCITED_DEAD_S = 0.02
#: Odometry speed noise below this [m/s] counts as this (noise-free logs, quantisation).
SPEED_NOISE_FLOOR = 0.002


class IdentificationError(ValueError):
    """The log cannot identify the car; the message says why (no excitation, too short...)."""


@dataclass(frozen=True)
class Problem:
    """A reason not to trust a log or a fit: the gate that failed and what it saw."""

    gate: str  # non_finite, units, residual, bound, excitation
    message: str

    def __str__(self) -> str:
        return f"{self.gate}: {self.message}"


@dataclass(frozen=True)
class SpeedLog:
    """What identification needs: the commands as sent and the odometry speed as measured."""

    command_time: NDArray[np.float64]  # s, when each command was sent
    command: NDArray[np.float64]  # m/s
    odom_time: NDArray[np.float64]  # s, odometry stamps
    odom_speed: NDArray[np.float64]  # m/s, as odometry reports it
    odom_xy: NDArray[np.float64] | None = None  # m, odometry positions (n x 2), when logged
    odom_theta: NDArray[np.float64] | None = None  # rad, odometry headings, when logged


@dataclass(frozen=True)
class OdometryEstimate:
    """The odometry as the log shows it, estimated without any model (robust third differences)."""

    rate: float  # Hz, 1 / median stamp interval
    position_noise: float  # m, std per axis
    heading_noise: float  # rad, std
    speed_noise: float  # relative std of the speed (as car profiles give it)
    stamp_jitter: float  # s, std of the stamp intervals' scatter / sqrt(2)


@dataclass(frozen=True)
class Identification:
    dead_time: float  # s, sensor + actuation
    speed_loop: SpeedLoop
    rms_error: float  # m/s, measured vs model speed
    alternatives: dict[str, float]  # model -> rms [m/s]
    odometry_scale: float  # odometry travel / true travel (1.0 when not measured)
    samples: int
    speed_gain: float = 1.0  # odometry speed / model speed: the scale error seen in speed
    odometry: OdometryEstimate | None = None
    uncertainty: dict[str, float] = field(default_factory=dict)  # dead time [s]; others relative
    residual_z_rms: float = 0.0  # rms of residual / expected odometry noise, per sample
    outlier_share: float = 0.0  # share of samples more than OUTLIER_Z noise off the model
    problems: tuple[Problem, ...] = ()  # the quality gates that failed

    def car(self, base: CarModel | None = None, *, name: str = "identified") -> CarModel:
        """A car profile with what was identified (the rest from `base`)."""
        base = CarModel() if base is None else base
        car = replace(
            base,
            name=name,
            speed_loop=self.speed_loop,
            latency=Latency(sensor=0.0, actuation=self.dead_time),
            odometry=replace(base.odometry, scale_error=self.odometry_scale - 1.0),
        )
        if self.odometry is None:
            return car
        odo = self.odometry
        period = 1.0 / odo.rate
        return replace(
            car,
            odom_rate=odo.rate,
            step=period / math.ceil(period / base.step - 1e-9),  # a whole number of steps per period
            odometry=replace(
                car.odometry,
                position_noise=min(odo.position_noise, 1.0),
                heading_noise=min(odo.heading_noise, 1.0),
                speed_noise=min(odo.speed_noise, 1.0),
            ),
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


def identify(
    log: SpeedLog, *, true_distance: float | None = None, max_dead_time: float = MAX_DEAD_TIME_S
) -> Identification:
    """Fit dead time and speed loop to `log`; refuse, with the reason, if it cannot.

    Refused (IdentificationError): non-finite values, too short, stamps not increasing, no
    excitation. Fitted but not to be trusted: `Identification.problems` (units and quality gates).
    """
    _check(log)
    units = check_units(log)
    fits = {kind: _fit(log, kind, max_dead_time) for kind in MODELS}
    rms = {kind: fit.rms for kind, fit in fits.items()}
    # The simpler model wins unless the richer one is clearly better, all through the log.
    richer = _clearly_better(log, fits["first_order"], than=fits["rate_limited"])
    best = fits["first_order"] if richer else fits["rate_limited"]
    values = [best.dead, best.gain, best.rms, *best.params.values()]
    if not all(math.isfinite(v) for v in values):
        raise IdentificationError(f"the fit did not converge to finite values ({best.params})")
    scale = 1.0
    if true_distance is not None:
        if not (math.isfinite(true_distance) and true_distance > 0.1):
            raise ConfigError("--true-distance", "a finite distance > 0.1 m", true_distance)
        scale = odometry_travel(log) / true_distance
    odometry = estimate_odometry(log)
    z_rms, outliers, first_outlier = _residual_stats(log, best, odometry)
    uncertainty = _uncertainty(log, best, max_dead_time)
    problems = [
        *units,
        *_residual_problems(z_rms, outliers, first_outlier, odometry, best),
        *_bound_problems(best, max_dead_time),
        *_excitation_problems(uncertainty),
    ]
    return Identification(
        best.dead,
        best.loop,
        best.rms,
        rms,
        scale,
        int(log.odom_time.size),
        speed_gain=best.gain,
        odometry=odometry,
        uncertainty=uncertainty,
        residual_z_rms=z_rms,
        outlier_share=outliers,
        problems=tuple(problems),
    )


def check_units(log: SpeedLog) -> list[Problem]:
    """Stamps in seconds and speeds in m/s, as far as the log can tell (see the constants)."""
    problems = []
    lo, hi = ODOMETRY_INTERVAL_S
    interval = float(np.median(np.diff(log.odom_time))) if log.odom_time.size > 1 else math.nan
    if not lo <= interval <= hi:
        hint = next(
            (f": stamps in {unit}? (need seconds)" for unit, f in _TIME_UNITS.items() if lo <= interval / f <= hi), ""
        )
        problems.append(
            Problem(
                "units",
                f"odometry stamps are {interval:.6g} s apart (median; plausible {lo * 1000:g}-{hi * 1000:g} ms){hint}",
            )
        )
    c0, c1 = float(log.command_time[0]), float(log.command_time[-1])
    o0, o1 = float(log.odom_time[0]), float(log.odom_time[-1])
    if min(c1, o1) - max(c0, o0) < 0.5 * min(c1 - c0, o1 - o0):
        problems.append(
            Problem(
                "units",
                f"command times ({c0:.6g} to {c1:.6g} s) and odometry stamps ({o0:.6g} to {o1:.6g} s) hardly "
                "overlap: stamps not in seconds, or from different clocks",
            )
        )
    for what, values in (("odometry speeds", log.odom_speed), ("commands", log.command)):
        peak = float(np.max(np.abs(values)))
        if peak > MAX_PLAUSIBLE_SPEED:
            problems.append(
                Problem("units", f"{what} reach {peak:.4g} m/s (plausible up to {MAX_PLAUSIBLE_SPEED:g}): not in m/s?")
            )
    ratio = _speed_over_position(log)
    g_lo, g_hi = GAIN_BOUNDS
    if ratio is not None and not g_lo <= ratio <= g_hi:
        hint = " (3.6: speeds in km/h?)" if abs(ratio / 3.6 - 1.0) < 0.1 else ""
        problems.append(
            Problem(
                "units",
                f"odometry speeds integrate to {ratio:.3g} x the distance its positions moved{hint}: "
                "speed and position in different units",
            )
        )
    return problems


_TIME_UNITS = {"milliseconds": 1e3, "microseconds": 1e6, "nanoseconds": 1e9}


def estimate_odometry(log: SpeedLog) -> OdometryEstimate:
    """Rate, noise and stamp jitter of the log's odometry, without any model.

    Noise from the median |third difference| over evenly spaced samples (for white noise of std
    s its std is sqrt(20) s; smooth motion hardly contributes, a few steps or glitches do not
    move a median); the speed's relative noise only where the car moves (|v| > 0.3 m/s).
    """
    dt = np.diff(log.odom_time)
    period = float(np.median(dt))
    spread = 1.4826 * float(np.median(np.abs(dt - period)))
    even = np.abs(dt - period) <= 0.1 * period
    window = even[:-2] & even[1:-1] & even[2:]  # third difference k uses samples k..k+3

    def noise(values: NDArray[np.float64], where: NDArray[np.bool_] | None = None) -> float:
        d3 = np.abs(np.diff(values, 3))
        mask = window if where is None else window & where
        return float(1.4826 * np.median(d3[mask]) / math.sqrt(20.0)) if mask.any() else 0.0

    position = heading = 0.0
    if log.odom_xy is not None and len(log.odom_xy) > 3:
        position = math.sqrt(0.5 * (noise(log.odom_xy[:, 0]) ** 2 + noise(log.odom_xy[:, 1]) ** 2))
    if log.odom_theta is not None and log.odom_theta.size > 3:
        heading = noise(np.unwrap(log.odom_theta))
    v = log.odom_speed
    relative = 0.0
    if v.size > 3:
        moving = np.minimum.reduce([np.abs(v[:-3]), np.abs(v[1:-2]), np.abs(v[2:-1]), np.abs(v[3:])]) > 0.3
        d3 = np.abs(np.diff(v, 3)) / np.maximum(np.abs(v[1:-2]), 1e-9)
        mask = window & moving
        relative = float(1.4826 * np.median(d3[mask]) / math.sqrt(20.0)) if mask.any() else 0.0
    return OdometryEstimate(
        rate=round(1.0 / period, 2),
        position_noise=_three_digits(position, 1e-6),
        heading_noise=_three_digits(heading, 1e-6),
        speed_noise=_three_digits(relative, 1e-5),
        stamp_jitter=_three_digits(spread / math.sqrt(2.0), 1e-7),
    )


def _three_digits(value: float, resolution: float) -> float:
    """Three significant digits; 0 below `resolution` (rounding noise of a noise-free log)."""
    return float(f"{value:.3g}") if value >= resolution else 0.0


def model_noise(log: SpeedLog, model: NDArray[np.float64], odometry: OdometryEstimate) -> NDArray[np.float64]:
    """Expected std [m/s] of each odometry speed about the model: relative noise, the floor, and
    stamp jitter times the model's acceleration."""
    accel = np.gradient(model, log.odom_time) if model.size > 1 else np.zeros_like(model)
    return np.sqrt((odometry.speed_noise * model) ** 2 + SPEED_NOISE_FLOOR**2 + (odometry.stamp_jitter * accel) ** 2)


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


def _speed_over_position(log: SpeedLog) -> float | None:
    """Integrated |speed| over the path length of the positions (sampled every ~0.25 s so their
    noise hardly adds length); None without positions or with less than 0.5 m of travel."""
    if log.odom_xy is None or len(log.odom_xy) < 4:
        return None
    every = max(1, round(0.25 / float(np.median(np.diff(log.odom_time)))))
    path = float(np.sum(np.hypot(*np.diff(log.odom_xy[::every], axis=0).T)))
    speed = float(np.trapezoid(np.abs(log.odom_speed), log.odom_time))
    return speed / path if path > 0.5 else None


# -- quality gates ---------------------------------------------------------------------------
def _residual_stats(log: SpeedLog, fit: _Fit, odometry: OdometryEstimate) -> tuple[float, float, float]:
    """rms of residual / expected noise, share of samples beyond OUTLIER_Z, first such stamp."""
    model = fit.gain * model_speed(log, fit.dead, fit.loop)
    z = (log.odom_speed - model) / model_noise(log, model, odometry)
    far = np.flatnonzero(np.abs(z) > OUTLIER_Z)
    first = float(log.odom_time[far[0]]) if far.size else math.nan
    return float(np.sqrt(np.mean(z * z))), float(far.size / z.size), first


def _residual_problems(
    z_rms: float, outliers: float, first: float, odometry: OdometryEstimate, fit: _Fit
) -> list[Problem]:
    noise = f"odometry speed noise {odometry.speed_noise * 100:.2g} % + {SPEED_NOISE_FLOOR * 1000:g} mm/s"
    problems = []
    if outliers > OUTLIER_SHARE:
        problems.append(
            Problem(
                "residual",
                f"{outliers * 100:.1f} % of the odometry speeds are more than {OUTLIER_Z:g} x the noise off the "
                f"best model ({fit.kind}; first at {first:.3f} s): glitches, or a speed loop no model describes",
            )
        )
    if z_rms > RESIDUAL_Z_RMS:
        problems.append(
            Problem(
                "residual",
                f"the residual is {z_rms:.1f} x the expected noise per sample (rms {fit.rms * 1000:.1f} mm/s; "
                f"{noise}; plausible up to {RESIDUAL_Z_RMS:g} x)",
            )
        )
    return problems


def _bound_problems(fit: _Fit, max_dead: float) -> list[Problem]:
    """Fitted values within 1 % of a bound (the dead time only at its upper bound: 0 is real)."""
    pinned = []
    for name, value in {**fit.params, "gain": fit.gain}.items():
        lo, hi = GAIN_BOUNDS if name == "gain" else MODELS[fit.kind][name]
        if value <= lo * 1.01 or value >= hi / 1.01:
            pinned.append(f"{name} {value:.4g} (bounds {lo:g}-{hi:g})")
    if fit.dead >= max_dead - 0.01:
        pinned.append(f"dead time {fit.dead:.3f} s (bound {max_dead:g} s)")
    if not pinned:
        return []
    gain = any(item.startswith("gain") for item in pinned)
    why = "odometry speed and commands in different units?" if gain else "the log does not pin it down"
    return [Problem("bound", f"the fit ended at a bound: {', '.join(pinned)} ({why})")]


def _excitation_problems(uncertainty: dict[str, float]) -> list[Problem]:
    loose = [
        f"{name} +-{error * 1000:.0f} ms" if name == "dead" else f"{name} +-{error * 100:.0f} %"
        for name, error in uncertainty.items()
        if error > (UNEXCITED_DEAD_S if name == "dead" else UNEXCITED_RELATIVE)
    ]
    if not loose:
        return []
    return [
        Problem(
            "excitation",
            f"the manoeuvre did not excite {', '.join(loose)} (standard error): drive the whole "
            "`f110nav excite` manoeuvre, with steps large enough to reach it",
        )
    ]


def _uncertainty(log: SpeedLog, fit: _Fit, max_dead: float) -> dict[str, float]:
    """Standard error of each parameter from the cost's curvature: 2 s^2 / H, H the second
    difference of the sum of squares (dead time: +-5 ms; others: +-10 % in log space); the
    residual variance s^2 at least SPEED_NOISE_FLOOR^2. inf where the cost is flat."""
    n = log.odom_time.size
    s2 = max(fit.rms**2, SPEED_NOISE_FLOOR**2)
    out = {}
    base = fit.cost(fit.point)
    for name in ("dead", *fit.params):
        h = 0.005 if name == "dead" else 0.1
        values = []
        for sign in (1.0, -1.0):
            point = dict(fit.point)
            if name == "dead":
                point[name] = min(max(point[name] + sign * h, 0.0), max_dead)
            else:
                point[name] *= math.exp(sign * h)
            values.append(fit.cost(point))
        curvature = n * (values[0] + values[1] - 2.0 * base) / (h * h)
        out[name] = math.sqrt(2.0 * s2 / curvature) if curvature > 0.0 else math.inf
    return out


# -- fitting ---------------------------------------------------------------------------------
_GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0


@dataclass(frozen=True)
class _Fit:
    """One model's best fit: the parameter point and the cost function it minimises."""

    kind: str
    point: dict[str, float]  # dead, gain and the model's parameters
    rms: float
    cost: Callable[[dict[str, float]], float]

    @property
    def dead(self) -> float:
        return self.point["dead"]

    @property
    def gain(self) -> float:
        return self.point["gain"]

    @property
    def params(self) -> dict[str, float]:
        return {name: self.point[name] for name in MODELS[self.kind]}

    @property
    def loop(self) -> SpeedLoop:
        return _build(self.kind, self.point)


#: The richer model must cut the rms error by this factor...
RICHER_GAIN = 1.05
#: ...over the whole log and without the one of this many equal stretches of it where it gains most.
RICHER_BLOCKS = 8


def _clearly_better(log: SpeedLog, rich: _Fit, *, than: _Fit) -> bool:
    """Does `rich` describe the log clearly better than the simpler `than`, all through it?

    A loop's lag shows at every change of speed, so a richer model that is right wins in most
    stretches of the log; one command delivered late by a loaded machine (its ramp starts 10-40 ms
    after the log says) is one corner that a first-order lag of 15 ms smooths, and that won on
    the total error alone (CI, a rate-limited car recorded over DDS). So the gain must hold also
    without the stretch where the richer model gains most."""
    t = log.odom_time
    edges = np.linspace(float(t[0]), float(t[-1]), RICHER_BLOCKS + 1)
    block = np.clip(np.searchsorted(edges, t, side="right") - 1, 0, RICHER_BLOCKS - 1)

    def squared_errors(fit: _Fit) -> NDArray[np.float64]:
        residual = fit.gain * model_speed(log, fit.dead, fit.loop) - log.odom_speed
        return np.bincount(block, weights=residual**2, minlength=RICHER_BLOCKS).astype(float)

    simple, richer = squared_errors(than), squared_errors(rich)
    best = int(np.argmax(simple - richer))
    factor = RICHER_GAIN**2
    return bool(
        simple.sum() > factor * richer.sum() and simple.sum() - simple[best] > factor * (richer.sum() - richer[best])
    )


def _check(log: SpeedLog) -> None:
    arrays = {
        "command time": log.command_time,
        "command": log.command,
        "odometry stamp": log.odom_time,
        "odometry speed": log.odom_speed,
    }
    for what, values in arrays.items():
        bad = np.flatnonzero(~np.isfinite(values))
        if bad.size:
            times = log.command_time if what.startswith("command") else log.odom_time
            at = times[bad[0]]
            where = f"at {at:.3f} s" if math.isfinite(at) else f"sample {int(bad[0])}"
            raise IdentificationError(f"{bad.size} non-finite {what} value(s) (first {where}): the log is damaged")
    if log.odom_time.size < 40 or log.command_time.size < 10:
        raise IdentificationError(
            f"too short: {log.odom_time.size} odometry and {log.command_time.size} command messages "
            "(need at least 40 and 10; drive the whole `f110nav excite` manoeuvre)"
        )
    for what, times, strict in (("odometry", log.odom_time, True), ("command", log.command_time, False)):
        step = np.diff(times)
        bad = np.flatnonzero(step <= 0 if strict else step < 0)
        if bad.size:
            raise IdentificationError(
                f"{what} stamps are not increasing ({bad.size} times, first at {times[bad[0] + 1]:.6g} s after "
                f"{times[bad[0]]:.6g} s): the log is out of order or has duplicates"
            )
    levels = np.unique(np.round(log.command, 3))
    if levels.size < 3 or np.ptp(log.command) < 0.2:
        raise IdentificationError(
            f"no excitation: the commands take {levels.size} distinct value(s) spanning "
            f"{np.ptp(log.command):.3f} m/s (need speed steps: use `f110nav excite`)"
        )
    if np.ptp(log.odom_speed) < 0.1:
        raise IdentificationError("the car did not move: odometry speed never changed by 0.1 m/s")


def _build(kind: str, p: dict[str, float]) -> SpeedLoop:
    return speed_loop_from_dict({"model": kind, **{name: p[name] for name in MODELS[kind]}})


def _fit(log: SpeedLog, kind: str, max_dead: float) -> _Fit:
    """Best of a few starts (e.g. short and long time constants, weak and strong saturation)."""
    fits = [_fit_from(log, kind, max_dead, start) for start in _STARTS[kind]]
    return min(fits, key=lambda fit: fit.rms)


def _fit_from(log: SpeedLog, kind: str, max_dead: float, start: dict[str, float]) -> _Fit:
    bounds = {"dead": (0.0, max_dead), "gain": GAIN_BOUNDS, **MODELS[kind]}
    names = ["dead", *MODELS[kind], "gain"]
    p = {"dead": 0.1, "gain": 1.0, **start}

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
    return _Fit(kind, p, math.sqrt(cost(p)), cost)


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
