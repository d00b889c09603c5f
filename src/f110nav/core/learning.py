"""Learning the car while it drives: its dead time and its speed loop, from its own commands and odometry.

No user's car matches what they type in. The controller knows exactly what it sent, so the
odometry tests any model of the car: from a measured speed, push the speed through the
commands in flight for one control horizon (the dead time and a period: exactly what the
controller predicts over) and compare with what odometry measured then. A wrong dead time
shows as a response that comes early or late; a wrong loop as one that is too fast or too slow.

What is learned is the model family `identify` fits: the dead-time offset against what the
controller was told, a first-order loop with separate up / down time constants, saturation and
a gain from rest (a rate-limited loop is its limit of a negligible time constant), and the
odometry's gain against the commanded speed (a scale error of either).

The fit is a search over candidate models scored on every horizon of the recent data at once
(numpy over candidates x horizons): first a grid of dead times x loop speeds x loop kinds,
then coordinate refinement of every parameter. The score includes a prior that pulls each
parameter toward what was told, so what the data cannot show stays as told. The search runs in
slices of at most `BATCH` candidates and `UNITS_PER_SECOND` x period of work, one slice per
`step()` call, so a control period carries a share of it that does not grow with the control
rate (at 1 kHz a horizon spanned 250 commands: a whole batch took 25-50 ms there).

Guard: learning must never make the car worse than the model it was told. A fitted model is
used only if it explains the data clearly better than the told one (with the prior's cost
included), its parameters stay within bounds, and it is adopted only at moments the controller
chooses (not mid-braking). Pure: no I/O, no clock.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Generator, Iterator
from dataclasses import dataclass
from typing import TypeVar

import numpy as np
from numpy.typing import NDArray

from f110nav.core.limits import Latency
from f110nav.core.odometry_noise import OdometryNoise
from f110nav.core.prediction import TIME_EPS, CommandHistory, predict
from f110nav.core.speed_loop import FirstOrder, Ideal, RateLimited, Scaled, SpeedLoop

Array = NDArray[np.float64]
_T = TypeVar("_T")

#: Parameters: dead-time offset [s], ln tau_up, ln (tau_down / tau_up), ln saturation, ln rest_gain,
#: ln odometry gain. The braking constant is carried as a ratio to the one speeding up: what an
#: acceleration shows of the loop's speed holds for its braking too, until braking says otherwise
#: (with a told first-order loop, the told braking constant until then: see `_braking_pin`).
_N = 6
#: Below this time constant [s] a learned loop is a rate limit (its lag is below a 5 ms tick).
RATE_LIMITED_TAU_S = 0.004
#: Where a rate-limited or ideal loop sits in the family: a lag far below any control period.
_RL_TAU_S = 0.001
_TAU = (math.log(0.0008), math.log(3.0))
_RATIO = (math.log(0.05), math.log(20.0))
_SAT = (math.log(0.5), math.log(80.0))
_REST = (math.log(0.05), 0.0)
_GAIN = (math.log(0.8), math.log(1.25))
#: Candidates scored per `step()` call.
BATCH = 64
#: Work of one step() per second of control period, for control periods shorter than
#: SLICED_BELOW_S (slower rates: one batch a step). A unit is one candidate-horizon pushed
#: through one command segment (about 0.16 us here): a step gets about a quarter of its period.
UNITS_PER_SECOND = 1.5e6
SLICED_BELOW_S = 0.025
#: What a vectorised pass costs whatever its size, in units (numpy's per-call overhead: about
#: 130 us for the ~60 array operations of one segment), and one scalar prediction segment.
_PASS_UNITS = 800
_SCALAR_UNITS = 20
#: Informative horizons kept (oldest dropped first), fitted on (the newest), and needed for a fit.
_WINDOW = 240
_FIT_HORIZONS = 80
_QUICK_HORIZONS = 32
_MIN_HORIZONS = 6
#: Cruise horizons kept for the full fit (what shows the odometry's gain).
_CRUISE = 40
#: The learner's own record of the car at fast control rates: commands taking effect within this
#: [s] of the last one recorded are merged into it (their mean: what a lagging loop integrates;
#: the UT car's simulator acts on 5 ms ticks anyway), and horizons end at least this far
#: apart. At 40 Hz neither changes anything; at 1 kHz a horizon spanned 250 commands and a
#: refit was due every 20 ms, so the fit never ended.
_RECORD_STEP_S = 0.005
#: A horizon's distance this far [m] beyond what its two speeds allow is a jump of the odometry.
_JUMP_M = 0.05
#: New informative horizons that start a quick refit while driving (a full one starts whenever
#: the car stands with new data).
_REFIT_AFTER = 20
#: A horizon the model in use misses by more than this (squared, normalized) triggers a refit.
_SURPRISE = 16.0
#: The smallest share of the configured odometry noise the surprise tests assume (`_noise_share`).
_NOISE_SHARE_MIN = 0.05
#: A fitted model is used once its score is below this fraction of the told model's.
_BETTER = 0.6
#: ... and the told model misses the data by more than the noise (its mean squared
#: normalized error above this).
_TOLD_OFF = 2.0
#: ... and by more than a fit of every parameter gains on noise alone (chi-squared of _N
#: degrees of freedom, 95 %: on 7 horizons of an exactly told car with 10 ms of stamp jitter,
#: the fit explained them 3x better than the truth).
_EVIDENCE = 12.6
#: A fit that explains the data to this (mean squared normalized error) confirms its model:
#: commands then lead with it fully.
_CONFIRMED = 4.0
#: A learned gain from rest below this is part of the model; above it, the plain loop. Likewise
#: an odometry gain further than this from 1.
_REST_EVIDENT = 0.7
_GAIN_EVIDENT = 0.003
#: Prior std of the parameters: dead time (fraction of the told one, at least a period), lag
#: constants told lagging / told without lag, saturation, rest gain, odometry gain (log units).
_PRIOR_DEAD = 0.3
_PRIOR_TAU = 0.5
_PRIOR_TAU_NONE = 3.0
_PRIOR_SAT = 0.4
_PRIOR_RATIO = 0.7
_PRIOR_REST = 1.0
_PRIOR_GAIN = 0.03


@dataclass(frozen=True)
class LearnedModel:
    """What Navigation has learned of the car.

    dead_time [s]: total (sensor + actuation) dead time as the odometry shows it; speed_loop:
    the learned loop (RateLimited when its lag is negligible); odometry_gain: odometry speed
    over the loop's speed (1: none; else a scale error of the odometry or of the speed loop);
    confidence (0..1): how well the fit explains the data (1 = to the noise); samples:
    control horizons it was fitted on; active: used for prediction and control now. score_told
    / score_learned: mean squared normalized horizon errors (1 = the noise level).
    """

    dead_time: float
    speed_loop: SpeedLoop
    odometry_gain: float
    confidence: float
    samples: int
    active: bool
    score_told: float
    score_learned: float

    def as_dict(self) -> dict[str, object]:
        """The JSON form (for `--json` and the status topic)."""
        return {
            "dead_time_s": self.dead_time,
            "speed_loop": self.speed_loop.to_dict(),
            "odometry_gain": self.odometry_gain,
            "confidence": self.confidence,
            "horizons": self.samples,
            "active": self.active,
            "score_told": self.score_told,
            "score_learned": self.score_learned,
        }

    def describe(self) -> str:
        """One line for a person."""
        loop = self.speed_loop.to_dict()
        params = ", ".join(f"{k} {v:.4g}" for k, v in loop.items() if k not in ("model", "max_command"))
        state = "in use" if self.active else "not in use"
        gain = ""
        if abs(self.odometry_gain - 1.0) > _GAIN_EVIDENT:
            gain = f", odometry reads {100 * (self.odometry_gain - 1):+.1f} % of the loop's speed"
        return (
            f"learned: dead time {self.dead_time * 1000:.1f} ms, {loop['model']} loop ({params}){gain}, "
            f"fit to {self.score_learned:.2g} x noise (told model: {self.score_told:.2g}), "
            f"{self.samples} horizons, {state}"
        )


class CarLearner:
    """Online fit of the dead-time offset and speed loop (see the module docstring).

    loop, latency: what the controller was told; period [s]: the control period; noise: the
    odometry's noise (shared with the estimator: measured at rest); rate_cap [m/s^2]: the
    fastest speed change the controller asks of the car (its larger limit; the controller
    keeps it current): a saturation above it never binds, so fits that differ only there agree.
    """

    def __init__(
        self, loop: SpeedLoop, latency: Latency, period: float, *, noise: OdometryNoise, rate_cap: float = math.inf
    ) -> None:
        self.told_loop = loop
        self.rate_cap = rate_cap
        self.told_latency = latency
        self.period = period
        self.noise = noise
        self._max_command = loop.max_command
        span = max(0.6 * latency.total, 2.0 * period)
        self._lower = np.array([max(-latency.total - 0.005, -span), _TAU[0], _RATIO[0], _SAT[0], _REST[0], _GAIN[0]])
        self._upper = np.array([span, _TAU[1], _RATIO[1], _SAT[1], _REST[1], _GAIN[1]])
        self._told, self._prior_sd = _prior(loop, latency, period)
        self._told = np.clip(self._told, self._lower, self._upper)
        self._horizon = max(latency.total + period, 2.0 * period, 0.05)
        # (time [s], position [m], speed [m/s], variance of the time [s^2]: noise.time_std then)
        self._recent: deque[tuple[float, float, float, float]] = deque()
        self._commands: deque[tuple[float, float]] = deque()  # (effect time [s], velocity [m/s])
        self._merged = 1  # commands averaged into the newest entry of _commands
        self._last_command = (-math.inf, 0.0)  # the newest command as sent (effect time [s], velocity)
        self._history = CommandHistory(horizon=2.0 * self._horizon + 2.0 * span + 1.0)  # the same, for `predict`
        # (t0, v0, t1, dv, ds, v1, var_dv, var_ds): a horizon (see _Problem), and the variance
        # its ends' time errors add to its speed change [m^2/s^2] and its distance [m^2].
        self._data: deque[tuple[float, float, float, float, float, float, float, float]] = deque(maxlen=_WINDOW)
        self._new = 0  # informative horizons since the last fit started
        self._cruise: deque[tuple[float, float, float, float, float, float, float, float]] = deque(maxlen=_CRUISE)
        self._fit: Iterator[None] | None = None
        self._fit_cadence = period  # [s] how often step() was called when the fit in progress began
        self._best = self._told.copy()  # parameters of the last completed fit
        self._score_told = math.inf
        self._score_learned = math.inf
        self._fitted_on = 0
        self._active = False
        self._settled = False  # did the last fit agree with the one before it (`_agree`)?
        self._lead_cache: tuple[SpeedLoop, SpeedLoop] | None = None  # (loop, its lead loop)
        self._loop_cache: tuple[tuple[float, ...], SpeedLoop] | None = None
        self._model: LearnedModel | None = None

    # -- what the controller uses ---------------------------------------------------------------
    @property
    def active(self) -> bool:
        """Is the learned model the one to use (clearly better than the told one)?"""
        return self._active

    @property
    def confirmed(self) -> bool:
        """Does the model in use explain the car to near its noise, on enough data, and (a
        learned one) did the last two fits agree on it? A dead time and a loop's lag trade
        against each other: on 12 horizons an ESC car whose dead time was told 30 % long was
        fitted a loop 40 % slower than it is, explaining the data to 1.2x the noise; led fully
        through it, the car accelerated 5 % past the limit. The next fit moved it by 25 %."""
        if not self._active:
            return self._explains(self._score_told, told=True)
        return self._explains(self._score_learned) and self._settled

    def _explains(self, score: float, *, told: bool = False) -> bool:
        """Does a model of this fit score explain the car to near its noise, on enough data? The
        told model has nothing fitted to the data, so one fit's horizons test it; a fitted one
        needs twice as many (on the ESC car told the truth, waiting for 12 horizons at 40 Hz
        cost the first goal 3 periods of a third of the lead)."""
        return score <= _CONFIRMED and self._fitted_on >= (_MIN_HORIZONS if told else 2 * _MIN_HORIZONS)

    @property
    def offset(self) -> float:
        """Dead-time offset [s] to use: the learned one while active, else 0 (the told one)."""
        return float(self._best[0]) if self._active else 0.0

    def loop(self) -> SpeedLoop:
        """The speed loop to predict and plan with: learned while active, else the told one."""
        if not self._active:
            return self.told_loop
        key = tuple(float(x) for x in self._best)
        if self._loop_cache is None or self._loop_cache[0] != key:
            self._loop_cache = (key, self._as_loop(self._best))
        return self._loop_cache[1]

    def lead_loop(self, in_use: SpeedLoop, *, known: bool, current: bool) -> SpeedLoop:
        """The loop to turn a target speed into a command with, while speeding up, for a
        controller planning with `in_use` (the model it adopted: the commands lead through it,
        not through a newer fit it has not adopted, which asked a car whose odometry reads 3 %
        short for 3 % past the speed limit while the plan was still the told one's).

        A command that leads the speed (asks for more than the target, so a lagging loop gets
        there in one period) pushes a car faster than the model past the limits. Until a fit
        explains the car to near its noise, the command leads as little as for a loop a third
        as slow as the model; then fully. `known`: the told model is certain (identified);
        `current`: `in_use` is the model this learner holds now (to within what a controller
        does not switch for). The told model, in use while a fit is not adopted, is confirmed
        by its own score; an older fit, by nothing.
        """
        told_confirmed = in_use is self.told_loop and self._explains(self._score_told, told=True)
        if known or (self.confirmed if current else told_confirmed):
            return in_use
        cached = self._lead_cache
        if cached is not None and cached[0] is in_use:
            return cached[1]
        lead = self._slower_lead(in_use)
        self._lead_cache = (in_use, lead)
        return lead

    def _slower_lead(self, base: SpeedLoop) -> SpeedLoop:
        """`base` as a loop a third as slow (its lead is a third): see `lead_loop`."""
        gain, inner = 1.0, base
        if isinstance(base, Scaled):
            inner, gain = base.inner, base.gain
        if not isinstance(inner, FirstOrder):
            return base
        fast: SpeedLoop
        tau_up, tau_down = inner.tau_up / 3.0, inner.tau_down / 3.0
        if tau_up < RATE_LIMITED_TAU_S and tau_down < RATE_LIMITED_TAU_S:
            fast = Ideal(max_command=self._max_command)
        else:
            fast = _first_order(tau_up, tau_down, 3.0 * inner.saturation, inner.rest_gain, self._max_command)
        return fast if gain == 1.0 else Scaled(fast, gain)

    def model(self) -> LearnedModel:
        """The learned model for the status, the summary and a car profile."""
        if self._model is None:
            loop = self._as_loop(self._best)
            fit = self._score_learned if math.isfinite(self._score_learned) else math.nan
            self._model = LearnedModel(
                dead_time=self.told_latency.total + float(self._best[0]),
                speed_loop=loop.inner if isinstance(loop, Scaled) else loop,
                odometry_gain=loop.gain if isinstance(loop, Scaled) else 1.0,
                confidence=0.0 if not math.isfinite(fit) else float(min(1.0, 1.0 / max(fit, 1e-9))),
                samples=self._fitted_on,
                active=self._active,
                score_told=self._score_told if math.isfinite(self._score_told) else math.nan,
                score_learned=fit,
            )
        return self._model

    # -- data -------------------------------------------------------------------------------------
    def command(self, effect_time: float, velocity: float) -> None:
        """A command was sent that takes effect at `effect_time` [s] (the told frame)."""
        commands = self._commands
        if commands and effect_time - commands[-1][0] < _RECORD_STEP_S - TIME_EPS:
            start, mean = commands[-1]
            last_time, last = self._last_command
            if effect_time - last_time <= TIME_EPS:  # the same instant: the later command is the one
                mean += (velocity - last) / self._merged
            else:  # fast commands: one entry per _RECORD_STEP_S, their mean
                self._merged += 1
                mean += (velocity - mean) / self._merged
            commands[-1] = (start, mean)
            self._history.replace_last(mean)
            self._last_command = (effect_time, velocity)
            return
        self._last_command = (effect_time, velocity)
        if commands and abs(commands[-1][1] - velocity) <= 1e-9 * (1.0 + abs(velocity)):
            return  # the same command again (to the last bits) changes nothing
        self._merged = 1
        commands.append((effect_time, velocity))
        self._history.record(effect_time, velocity)

    def observe(self, time: float, position: float, speed: float) -> None:
        """One odometry measurement at `time` [s] (the told frame: stamp minus the told sensor
        latency) of position [m] and speed [m/s]."""
        recent = self._recent
        if recent and time <= recent[-1][0]:
            return
        recent.append((time, position, speed, self.noise.time_std**2))
        start = None
        while len(recent) > 1 and recent[1][0] <= time - self._horizon:
            recent.popleft()
        if recent[0][0] <= time - self._horizon:
            start = recent[0]
        horizon_back = float(self._upper[0])
        while len(self._commands) > 2 and self._commands[1][0] <= (self._data[0][0] if self._data else time) - 2.0:
            self._commands.popleft()
        if start is None or not self._commands or self._commands[0][0] > start[0] - horizon_back:
            return  # no horizon yet, or commands we did not send were in effect
        if self._data and time - self._data[-1][2] < _RECORD_STEP_S - TIME_EPS:
            return  # fast odometry: horizons this far apart carry what the others would
        t0, s0, v0, q0 = start
        span = time - t0
        if abs(position - s0 - 0.5 * (v0 + speed) * span) > _JUMP_M + 0.5 * abs(speed - v0) * span:
            # The distance disagrees with the speeds by more than any motion between them could:
            # the odometry jumped (raw odometry has no estimator to re-anchor it). Fitted, a 1 m
            # jump made a loop of 1.5 ms "explain" 2e4 x the noise, and the drive never ended.
            self._recent = deque([recent[-1]])
            return
        informative = self._informative(t0 - horizon_back, time - float(self._lower[0]), v0)
        if not informative:
            # A steady cruise says nothing of the loop's lag, but its distance shows the
            # odometry's gain (3 % of 3 m/s over a horizon: millimetres): one horizon in
            # each, for the full fit only (a quick fit cannot move the gain, and explained
            # the cruise of a car whose odometry reads 3 % short by a loop of 0.44 s).
            cruise = abs(v0) >= 0.2 and abs(speed - v0) <= 0.02 * abs(speed) + 0.005
            if not cruise or (self._cruise and t0 < self._cruise[-1][2]):
                return
        # Each end is read off by the motion during its time error (the odometry's own accelerations).
        q1 = recent[-1][3]
        var_dv = q0 * _accel(recent[0], recent[1]) ** 2 + q1 * _accel(recent[-2], recent[-1]) ** 2
        var_ds = q0 * v0**2 + q1 * speed**2
        row = (t0, v0, time, speed - v0, position - s0, speed, var_dv, var_ds)
        if not informative:
            self._cruise.append(row)
            return
        self._data.append(row)
        self._new += 1
        # A horizon the model in use misses by far (braking far weaker than it thinks, say)
        # calls for a refit now, not after the usual count.
        _, v_pred = predict(
            position=0.0, speed=v0, measured_at=t0 - self.offset, until=time - self.offset,
            history=self._history, loop=self.loop(),
        )  # fmt: skip
        miss = (v_pred - speed) ** 2 / self._miss_var(speed, speed - v0, var_dv)
        if miss > _SURPRISE * self._noise_share() and self._fit is None:
            self._new = max(self._new, _REFIT_AFTER)

    def misses(self, loop: SpeedLoop, horizons: int = 4) -> float:
        """How badly `loop` (at the learned dead time) predicted the speed over the newest
        `horizons` horizons: their mean squared miss in noise units (> _SURPRISE: badly), the
        noise as the data show it (`_noise_share`)."""
        rows = list(self._data)[-horizons:]
        if not rows:
            return 0.0
        total = 0.0
        for t0, v0, t1, dv, _, _, var_dv, _ in rows:
            _, v_pred = predict(
                position=0.0, speed=v0, measured_at=t0 - self.offset, until=t1 - self.offset,
                history=self._history, loop=loop,
            )  # fmt: skip
            speed = v0 + dv
            total += (v_pred - speed) ** 2 / self._miss_var(speed, dv, var_dv)
        return total / len(rows) / self._noise_share()

    def _miss_var(self, speed: float, dv: float, var_dv: float) -> float:
        """The variance [m^2/s^2] of a horizon's speed miss: the noise of its two speed readings,
        a model exact to 3 % of the change `dv`, and its ends' time errors (`var_dv`)."""
        return 2.0 * self.noise.speed_var(speed) + (0.03 * dv) ** 2 + var_dv

    def _noise_share(self) -> float:
        """How much of the configured noise the data show: the model in use explains them to
        this (its fit's mean squared normalized error, within [_NOISE_SHARE_MIN, 1]). The
        relative speed noise cannot be measured at rest; configured at 2 % on exact odometry,
        a loop braking three times slower than its model missed by 'only' 6 units of it and
        was adopted 25 periods into the braking, 0.6 m past the goal."""
        score = self._score_learned if self._active else self._score_told
        if not math.isfinite(score) or self._fitted_on < 2 * _MIN_HORIZONS:
            return 1.0
        return min(max(score, _NOISE_SHARE_MIN), 1.0)

    def shift(self, offset: float) -> None:
        """Move the position coordinate by `offset` [m] (a new goal's arc)."""
        self._recent = deque((t, s + offset, v, q) for t, s, v, q in self._recent)

    def forget_recent(self) -> None:
        """The odometry jumped or was reset: no horizon may span it."""
        self._recent.clear()

    def step(self, *, full: bool, interval: float | None = None) -> bool:
        """Do one slice of fitting (at most BATCH candidates); True when a fit just finished.

        full: the car stands, so there is time for the whole search (a grid of dead times x loop
        speeds x kinds, then refinement of every parameter); otherwise a quick one (the dead
        time and the loop's speed, two slices) that can still help the drive under way.
        interval [s]: how often step() is called, if measured (default: every period).
        """
        cadence = interval if interval is not None and 0.0 < interval < 0.5 * self.period else self.period
        if self._fit is not None and cadence < 0.5 * self._fit_cadence:
            # The calls came much faster since this fit started (a node switched to 1 kHz
            # odometry): its slices would be too long now. Start over, sliced for this cadence.
            self._fit, self._new = None, max(self._new, _REFIT_AFTER)
        if self._fit is None:
            enough = len(self._data) >= _MIN_HORIZONS
            # Early on, every few new horizons matter; later a quick refit waits for more.
            due = self._new >= min(max(self._fitted_on // 2, _MIN_HORIZONS), _REFIT_AFTER)
            if not (enough and (due or (full and self._new > 0))):
                return False
            self._new = 0
            # The slices follow how often step() is really called: a controller run on every
            # odometry message (ROS trigger:=odometry at 1 kHz) is called far faster than its period.
            self._fit, self._fit_cadence = self._search(full=full, cadence=cadence), cadence
        try:
            next(self._fit)
        except StopIteration:
            self._fit = None
            return True
        return False

    # -- the fit ----------------------------------------------------------------------------------
    def _search(self, *, full: bool, cadence: float) -> Iterator[None]:
        data = np.array(self._data)[-(_FIT_HORIZONS if full else _QUICK_HORIZONS) :]
        if full and self._cruise:  # the cruises of the same stretch of driving
            cruise = np.array(self._cruise)
            data = np.concatenate([data, cruise[cruise[:, 0] >= data[0, 0]]])
        commands = np.array(self._commands)
        noise_v = 2.0 * self.noise.speed_var(0.0) + 2.0 * (self.noise.speed_noise * data[:, 5]) ** 2
        noise_s = np.full(len(data), 2.0 * self.noise.position_var)
        # How well a horizon can be predicted at all: a model exact to a few percent of the change.
        change = np.abs(data[:, 3])
        noise_v = noise_v + (0.03 * change) ** 2
        noise_s = noise_s + (0.03 * change * (data[:, 2] - data[:, 0])) ** 2 + (0.001 * np.abs(data[:, 4])) ** 2
        # A horizon's two ends are timed to the odometry's time error: its speeds and positions
        # are off by the motion in that time (without it the exact told model of a car with
        # 10 ms of stamp jitter scored 25x the noise on its first 7 horizons, most of it one
        # horizon at the start of motion, and a fit to the jitter was used instead).
        noise_v = noise_v + data[:, 6]
        noise_s = noise_s + data[:, 7]
        margin = float(max(abs(self._lower[0]), abs(self._upper[0]))) + 0.1
        pin = self._braking_pin()
        problem = _Problem(data, commands, noise_v, noise_s, self._told, self._prior_sd, self._max_command, margin)
        units, batch = math.inf, BATCH  # one batch of candidates a step
        if cadence < SLICED_BELOW_S:  # fast rates: the batch in slices of `units` (sliced_cost)
            units = UNITS_PER_SECOND * cadence
            batch = int(np.clip(units // (4 * len(data)), 8, BATCH))
        # The told model is scored as told (not through the family, which only approximates a
        # rate limit or an ideal loop): a family member must beat the model itself.
        told_cost = yield from problem.sliced_exact_cost(self.told_loop, units)
        centre = self._best if self._fitted_on else self._told
        in_use = centre
        # The odometry's gain shows only where the speed holds still (at cruise): an
        # acceleration is explained as well by a slower loop read a little high.
        steady = (np.abs(data[:, 3]) <= 0.02 * np.abs(data[:, 5]) + 0.005) & (np.abs(data[:, 5]) >= 0.2)
        gain = _cruise_gain(data[steady], commands, float(centre[0])) if full else None
        if gain is not None:  # the grid searches around the gain the cruise reads (a fit's steps reach 2.7 %)
            centre = centre.copy()
            centre[5] = math.log(gain)
        offsets = np.linspace(self._lower[0], self._upper[0], 21 if full else 11)
        grid = []
        for offset in offsets:
            for scale in (0.5, 0.7, 1.0, 1.4, 2.0) if full else (1.0,):
                grid.append(_moved(centre, offset, scale=scale))
            for kind in _kinds(centre):
                kind[0] = offset
                grid.append(kind)
            for ratio in (0.25, 0.5, 2.0, 4.0, 8.0) if pin is None else ():  # braking faster or slower
                grid.append(_moved(centre, offset, ratio=ratio))
        grid.append(in_use.copy())  # what is in use competes too: a fit never makes it worse
        candidates = self._bound(np.array(grid), pin)
        costs = np.empty(len(candidates))
        for i in range(0, len(candidates), batch):
            costs[i : i + batch] = yield from problem.sliced_cost(candidates[i : i + batch], units)
        best = candidates[int(np.argmin(costs))].copy()
        best_cost = float(costs.min())
        # Refinement: each parameter up and down by its step, a half and a quarter of it, the
        # steps quartering each round (the quick fit refines the dead time and the loop's
        # speed only: both constants and the rate together).
        moves = [k for k in (range(_N) if full else (0, 1, 2, 3)) if k != 2 or pin is None]
        if int(np.count_nonzero(steady)) < _MIN_HORIZONS and 5 in moves:
            moves.remove(5)

        def refine(best: Array, best_cost: float) -> Generator[None, None, tuple[Array, float]]:
            steps = np.array([float(offsets[1] - offsets[0]), 0.3, 0.5, 0.3, 0.7, 0.02])
            for _ in range(4 if full else 3):
                trial = []
                for k in moves:
                    for size in (1.0, 0.5, 0.25, -0.25, -0.5, -1.0):
                        p = best.copy()
                        p[k] += size * steps[k]
                        if k == 1 and not full:
                            p[3] -= size * steps[k]
                        trial.append(p)
                # The dead time trades against the loop's speed (a later, quicker response looks
                # alike): moves along that valley, which one parameter at a time cannot follow.
                for k in (1, 3):
                    for sign in (1.0, -1.0):
                        for size in (1.0, 0.5, 0.25, -0.25, -0.5, -1.0):
                            p = best.copy()
                            p[0] += size * steps[0]
                            p[k] += sign * size * steps[k]
                            trial.append(p)
                trials = self._bound(np.array(trial), pin)
                if math.isfinite(units):  # fast rates: the trials in slices
                    trial_costs = np.empty(len(trials))
                    for j in range(0, len(trials), batch):
                        trial_costs[j : j + batch] = yield from problem.sliced_cost(trials[j : j + batch], units)
                else:  # slow rates: every trial and the round in one step, as before slicing
                    trial_costs = problem.cost(trials)
                i = int(np.argmin(trial_costs))
                if trial_costs[i] < best_cost:
                    best, best_cost = trials[i].copy(), float(trial_costs[i])
                steps *= 0.25
                yield
            return best, best_cost

        best, best_cost = yield from refine(best, best_cost)
        if full and pin is None and best_cost > _CONFIRMED * len(data):
            # Not explained: the loop's speed and its braking may both be off (see _paired).
            paired = self._bound(np.array(_paired(centre, offsets)), pin)
            costs = np.empty(len(paired))
            for i in range(0, len(paired), batch):
                costs[i : i + batch] = yield from problem.sliced_cost(paired[i : i + batch], units)
            if float(costs.min()) < best_cost:
                other, other_cost = yield from refine(paired[int(np.argmin(costs))].copy(), float(costs.min()))
                if other_cost < best_cost:
                    best, best_cost = other, other_cost
        n = len(data)
        current_cost = told_cost
        if self._active and math.isfinite(units):
            current_cost = float((yield from problem.sliced_cost(self._best[None, :], units))[0])
        elif self._active:
            current_cost = float(problem.cost(self._best[None, :])[0])
        self._model = None
        self._fitted_on = n
        if told_cost / n > _TOLD_OFF and best_cost < _BETTER * told_cost and told_cost - best_cost > _EVIDENCE:
            self._active = True  # the data show the told model is off, and the fit explains them
        elif self._active and told_cost < _BETTER * current_cost:
            self._active = False  # the told model explains these data clearly better: back to it
        elif self._active and best_cost >= current_cost:
            self._settled = True  # the new data found nothing better than what is in use
            return  # data that tell the models apart no better than before: keep what is in use
        self._settled = _agree(self._best, best, self.rate_cap)
        self._best = best
        self._score_told = told_cost / n
        self._score_learned = best_cost / n

    def _braking_pin(self) -> float | None:
        """The braking constant a fit must hold [ln s], or None to fit it.

        Until the data window shows the car brake (not only this fit's share of it: a quick fit
        on a drive's first horizons sees none, yet the last goal's braking is still in the
        window), a fit's braking constant is the prior's guess: the told ratio to how it speeds
        up, which the fit moved. An ESC car whose dead time was told 30 % short was fitted a
        slower loop, its braking led by the slower constant: 42 % past the deceleration limit.
        A told first-order loop states how the car brakes: until braking is seen, every
        candidate brakes with the told constant, so command and prediction share one model
        that braking has not contradicted. A told rate limit says nothing of braking lag: the
        guess stands.
        """
        told = self.told_loop.inner if isinstance(self.told_loop, Scaled) else self.told_loop
        if not isinstance(told, FirstOrder) or not self._data:
            return None
        window = np.array(self._data)
        falls = window[:, 3] * np.sign(window[:, 1])  # the speed's change toward rest is negative
        seen = int(np.count_nonzero(falls < -(0.05 + 0.1 * np.abs(window[:, 1]))))
        return None if seen >= _MIN_HORIZONS // 2 else math.log(told.tau_down)

    def _bound(self, candidates: Array, braking_pin: float | None) -> Array:
        """Candidates (rows of parameters) into the bounds, braking with `braking_pin` if given."""
        if braking_pin is not None:  # ln tau_down = ln tau_up + ln ratio
            candidates = candidates.copy()
            candidates[:, 2] = braking_pin - candidates[:, 1]
        return np.clip(candidates, self._lower, self._upper)

    def _informative(self, start: float, end: float, v0: float) -> bool:
        """Does any model predict a change over (start, end] that the odometry can see? (Not at
        rest, nor at a steady speed that a lagging loop approaches by less than its noise.)"""
        visible = 3.0 * math.sqrt(self.noise.speed_var(v0)) + 0.01 * abs(v0)
        levels = []  # the command in effect at `start` (if known), then those up to `end`
        for t, u in reversed(self._commands):  # newest first: the window is at the end
            if t <= end:
                levels.append(u)
                if t <= start:
                    break
        if not levels:
            return False
        return max(abs(u - v0) for u in levels) > visible or max(levels) - min(levels) > visible

    def _as_loop(self, p: Array) -> SpeedLoop:
        """The model of parameters `p`, clean: a rate limit when the lag is negligible, a rest
        gain or an odometry gain only once evident."""
        tau_up, ratio, sat, rest, gain = (math.exp(float(x)) for x in p[1:])
        tau_down = min(max(tau_up * ratio, 0.0008), 3.0)
        rest = rest if rest < _REST_EVIDENT else 1.0
        gain = gain if abs(gain - 1.0) > _GAIN_EVIDENT else 1.0
        loop: SpeedLoop
        if tau_up < RATE_LIMITED_TAU_S and tau_down < RATE_LIMITED_TAU_S and rest == 1.0:
            loop = RateLimited(sat, max_command=self._max_command)
        else:
            loop = FirstOrder(tau_up, tau_down, sat, max_command=self._max_command, rest_gain=rest)
        return loop if gain == 1.0 else Scaled(loop, gain)


def _cruise_gain(steady: Array, commands: Array, offset: float) -> float | None:
    """The odometry's gain that steady horizons (rows as in `_Problem`) read: their distance
    over what the command in effect would cover (the median), within the gain's bounds; None
    with fewer than _MIN_HORIZONS of them under a command of 0.2 m/s or more."""
    if len(steady) < _MIN_HORIZONS or not len(commands):
        return None
    index = np.searchsorted(commands[:, 0], steady[:, 0] - offset, side="right") - 1
    u = np.where(index >= 0, commands[np.clip(index, 0, len(commands) - 1), 1], 0.0)
    ok = np.abs(u) >= 0.2
    if int(np.count_nonzero(ok)) < _MIN_HORIZONS:
        return None
    ratio = steady[ok, 4] / (u[ok] * (steady[ok, 2] - steady[ok, 0]))
    return float(np.clip(np.median(ratio), math.exp(_GAIN[0]), math.exp(_GAIN[1])))


def _agree(a: Array, b: Array, rate_cap: float = math.inf) -> bool:
    """Do two fits' parameters give the same car (dead times within 5 ms, the loop's constants,
    saturation and rest gain within 10 %, the odometry gains within 1 %)? Saturations compare
    only up to `rate_cap` [m/s^2], the fastest change the controller asks for: above it they
    never bind. (An ESC car accelerating at a third of the lead shows little of its saturation:
    the fits put it at 9.95, then 6.7 m/s^2, both above a 4 m/s^2 limit; unconfirmed for that,
    the drive went back to the slow lead for 0.5 s: 3 of its 14 periods late.)"""
    d = np.abs(a - b)
    cap = math.log(rate_cap)  # the limits are positive
    d[3] = abs(min(a[3], cap) - min(b[3], cap))
    return bool(d[0] <= 0.005 and np.all(d[1:5] <= 0.1) and d[5] <= 0.01)


def _accel(a: tuple[float, float, float, float], b: tuple[float, float, float, float]) -> float:
    """The acceleration [m/s^2] between two odometry messages (time [s], position, speed [m/s])."""
    return (b[2] - a[2]) / (b[0] - a[0])


def _prior(loop: SpeedLoop, latency: Latency, period: float) -> tuple[Array, Array]:
    """The told model as parameters, and how far each may plausibly be off (1 sigma)."""
    gain = 1.0
    if isinstance(loop, Scaled):
        gain = loop.gain
        loop = loop.inner
    if isinstance(loop, FirstOrder):
        tau_up, tau_down, sat, rest, tau_sd = loop.tau_up, loop.tau_down, loop.saturation, loop.rest_gain, _PRIOR_TAU
    else:
        sat = loop.accel if isinstance(loop, RateLimited) else 60.0
        tau_up = tau_down = _RL_TAU_S
        rest, tau_sd = 1.0, _PRIOR_TAU_NONE
    mean = np.array(
        [0.0, math.log(tau_up), math.log(tau_down / tau_up), math.log(min(sat, 60.0)), math.log(rest), math.log(gain)]
    )
    dead = max(_PRIOR_DEAD * latency.total, period)
    sd = np.array([dead, tau_sd, _PRIOR_RATIO, _PRIOR_SAT, _PRIOR_REST, _PRIOR_GAIN])
    return mean, sd


def _paired(centre: Array, offsets: Array) -> list[Array]:
    """Grid points where the loop's speed and its braking ratio are both off, for a full fit
    the first grid and its refinement left unexplained: with one off at a time, a first-order
    car told rate-limited (tau 0.205 s up, 0.047 s down) was fitted 0.15 / 0.077 s at 12x the
    noise, and a car of 0.30 / 0.05 s told 0.15 / 0.09 s was fitted 0.22 / 0.067 s at 6.6x
    (the refinement's steps do not reach a braking ratio 3.6x off from the nearest grid point).
    Searched only then: searched always, the full fit took 19 calls instead of 10, and in the
    robustness matrix second goals beyond 1 % limit excess went 31 -> 36."""
    bases = [_moved(centre, centre[0], scale=scale) for scale in (0.5, 0.7, 1.4, 2.0)]
    bases += [kind for kind in _kinds(centre) if kind[1] > math.log(_RL_TAU_S)]
    ratios = (0.25, 0.5, 2.0, 4.0)
    return [_moved(base, offset, ratio=ratio) for offset in offsets for base in bases for ratio in ratios]


def _moved(centre: Array, offset: float, *, scale: float = 1.0, ratio: float = 1.0) -> Array:
    """`centre` at this dead-time offset [s], its loop `scale` x as slow (the saturation / scale)
    and its braking `ratio` x the constant speeding up, relative to `centre`'s."""
    p = centre.copy()
    p[0] = offset
    if scale != 1.0:
        p[1] += math.log(scale)
        p[3] -= math.log(scale)
    if ratio != 1.0:
        p[2] += math.log(ratio)
    return p


def _kinds(centre: Array) -> list[Array]:
    """The other kinds of loop a car may have, near the told one: a rate limit at the told
    saturation, and lags of 50, 150 and 300 ms speeding up (braking in the told proportion)."""
    out = []
    for tau in (_RL_TAU_S, 0.05, 0.15, 0.3):
        p = centre.copy()
        p[1] = math.log(tau)
        if tau == _RL_TAU_S:
            p[2] = 0.0
        out.append(p)
    return out


def _first_order(tau_up: float, tau_down: float, saturation: float, rest_gain: float, max_command: float) -> FirstOrder:
    """A FirstOrder without validation (the learner's values are bounded already)."""
    loop = object.__new__(FirstOrder)
    for name, value in (
        ("tau_up", tau_up),
        ("tau_down", tau_down),
        ("saturation", saturation),
        ("max_command", max_command),
        ("rest_gain", rest_gain),
        ("rest_speed", 0.05),
    ):
        object.__setattr__(loop, name, value)
    return loop


class _Problem:
    """The data of one fit, and the score of candidate models on all of it at once.

    data rows: (t0, v0, t1, dv, ds, v1): each horizon's start time [s] and speed [m/s], end
    time, measured speed change and distance. commands rows: (effect time [s], velocity).
    """

    def __init__(
        self,
        data: Array,
        commands: Array,
        noise_v: Array,
        noise_s: Array,
        told: Array,
        prior_sd: Array,
        max_command: float,
        margin: float,
    ) -> None:
        self.t0, self.v0, self.t1, self.dv, self.ds = data[:, 0], data[:, 1], data[:, 2], data[:, 3], data[:, 4]
        self.effect, self.velocity = commands[:, 0], commands[:, 1]
        self.w_v, self.w_s = 1.0 / noise_v, 1.0 / noise_s
        self.told, self.prior_w = told, 1.0 / prior_sd**2
        self.max_command = max_command
        spans = np.searchsorted(self.effect, self.t1 + margin, side="left") - np.searchsorted(
            self.effect, self.t0 - margin, side="right"
        )
        self.segments = int(np.max(spans, initial=0)) + 2

    def sliced_exact_cost(self, loop: SpeedLoop, units: float) -> Generator[None, None, float]:
        """The data cost of `loop` itself at the told dead time (the prior adds nothing there),
        yielding after each `units` of work (horizons x segments, scalar)."""
        history = CommandHistory(horizon=math.inf)  # every command of the fit, never pruned
        for t, u in zip(self.effect, self.velocity, strict=True):
            history.record(float(t), float(u))
        per_slice = max(1, int(units // (_SCALAR_UNITS * self.segments))) if math.isfinite(units) else 0
        total = 0.0
        rows = zip(self.t0, self.v0, self.t1, self.dv, self.ds, self.w_v, self.w_s, strict=True)
        for k, (t0, v0, t1, dv, ds, w_v, w_s) in enumerate(rows, start=1):
            s, v = predict(
                position=0.0, speed=float(v0), measured_at=float(t0), until=float(t1), history=history, loop=loop
            )
            total += (v - v0 - dv) ** 2 * w_v + (s - ds) ** 2 * w_s
            if per_slice and k % per_slice == 0 and k < len(self.t0):
                yield
        return float(total)

    def cost(self, candidates: Array) -> Array:
        """Sum of squared normalized horizon errors plus the prior's cost, per candidate."""
        result: Array = _run_whole(self.sliced_cost(candidates, math.inf))
        return result

    def sliced_cost(self, candidates: Array, units: float) -> Generator[None, None, Array]:
        """`cost`, yielding after each `units` of work (candidates x horizons x segments, plus a
        pass's own cost; at least one segment): the slices of `step()`."""
        per_pass = len(candidates) * len(self.t0) + _PASS_UNITS
        per_slice = max(1, int(units // per_pass)) if math.isfinite(units) else self.segments
        c = candidates[:, :, None]  # (C, N, 1): broadcast over horizons
        offset = c[:, 0]
        tau_up, ratio, sat, rest, gain = (np.exp(c[:, k]) for k in range(1, _N))
        tau_down = np.clip(tau_up * ratio, 0.0008, 3.0)
        start = self.t0[None, :] - offset
        end = self.t1[None, :] - offset
        v = self.v0[None, :] / gain
        dist = np.zeros_like(v)
        effect, velocity = self.effect, self.velocity
        m = len(effect)
        index = np.searchsorted(effect, start + TIME_EPS, side="right") - 1
        t = start
        for k in range(self.segments):
            i = index + k
            u = np.where(i >= 0, velocity[np.clip(i, 0, m - 1)], v)
            nxt = np.where(i + 1 < m, effect[np.clip(i + 1, 0, m - 1)], np.inf)
            stop = np.minimum(nxt, end)
            if k > 0:
                t = np.maximum(t, effect[np.clip(i, 0, m - 1)])
            dt = np.maximum(stop - t, 0.0)
            if not np.any(dt > 0.0):
                break
            v, ds = _first_order_vec(
                v, np.clip(u, -self.max_command, self.max_command), dt, tau_up, tau_down, sat, rest
            )
            dist = dist + ds
            t = np.maximum(t, stop)
            if (k + 1) % per_slice == 0 and k + 1 < self.segments:
                yield
        error_v = (gain * v - self.v0[None, :] - self.dv[None, :]) ** 2 * self.w_v[None, :]
        error_s = (gain * dist - self.ds[None, :]) ** 2 * self.w_s[None, :]
        data_cost = np.sum(error_v + error_s, axis=1)
        prior_cost = np.sum((candidates - self.told[None, :]) ** 2 * self.prior_w[None, :], axis=1)
        total: Array = data_cost + prior_cost
        yield  # a slice ends with each batch of candidates
        return total


def _run_whole(steps: Generator[None, None, _T]) -> _T:
    """What a sliced computation returns, run to its end in one call."""
    while True:
        try:
            next(steps)
        except StopIteration as finished:
            result: _T = finished.value
            return result


def _first_order_vec(
    v: Array, u: Array, dt: Array, tau_up: Array, tau_down: Array, sat: Array, rest: Array
) -> tuple[Array, Array]:
    """`FirstOrder.propagate` over arrays (speeds, commands, durations and parameters
    broadcast): the same segments (saturated slew, exponential, zero crossing, the slow regime
    below 5 cm/s), as a fixed number of masked passes. Each pass works on the elements still
    moving only (most finish in the first), so the cost follows the work, not the array."""
    shape = np.broadcast_shapes(v.shape, u.shape, dt.shape, tau_up.shape, tau_down.shape, sat.shape, rest.shape)
    out_v = np.array(np.broadcast_to(v, shape), dtype=float)
    out_d = np.zeros(shape)
    left_full = np.broadcast_to(dt, shape)
    moving = left_full > 0.0
    idx = np.flatnonzero(moving)
    flat_v, flat_d = out_v.reshape(-1), out_d.reshape(-1)
    v = flat_v[idx]
    u, left, tau_up, tau_down, sat, rest = (
        np.broadcast_to(a, shape)[moving] for a in (u, left_full, tau_up, tau_down, sat, rest)
    )
    left = left.astype(float)
    dist = np.zeros_like(v)
    edge = 0.05
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        for _ in range(6):
            if idx.size == 0:
                break
            gap = u - v
            flat = gap == 0.0
            probe = np.where(v != 0.0, v, gap)
            speeding_up = (gap > 0.0) == (probe > 0.0)
            tau = np.where(speeding_up, tau_up, tau_down)
            bound = np.where(u * v < 0.0, 0.0, np.nan)
            slowed = rest < 1.0
            if slowed.any():  # a gain from rest: slower near rest, and +-edge ends a segment
                slow = (np.abs(v) < edge) | ((np.abs(v) == edge) & ~speeding_up) | (u * v < 0.0)
                tau = np.where(slow & slowed, tau / rest, tau)
                for b in (edge, -edge):
                    between = ((v < b) & (b < u)) | ((u < b) & (b < v))
                    closer = np.isnan(bound) | (np.abs(b - v) < np.abs(bound - v))
                    bound = np.where(slowed & between & closer, b, bound)
            saturated = np.abs(gap) > sat * tau * (1.0 + 1e-12)
            knee = u - np.copysign(sat * tau, gap)
            end_s = np.where(np.isnan(bound) | (np.abs(knee - v) <= np.abs(bound - v)), knee, bound)
            need_s = np.abs(end_s - v) / sat
            seg_s = np.minimum(left, need_s)
            v_s = np.where((seg_s >= need_s) & (end_s == bound), end_s, v + np.copysign(sat * seg_s, gap))
            t_bound = tau * np.log((v - u) / (bound - u))
            hit = ~np.isnan(bound) & (t_bound <= left)
            seg_e = np.where(hit, t_bound, left)
            decay = np.exp(-seg_e / tau)
            v_e = np.where(hit, bound, u + (v - u) * decay)
            d_e = u * seg_e + (v - u) * tau * (1.0 - decay)
            seg = np.where(saturated, seg_s, seg_e)
            v_new = np.where(saturated, v_s, v_e)
            d_new = np.where(saturated, 0.5 * (v + v_s) * seg_s, d_e)
            v = np.where(flat, v, v_new)
            dist = np.where(flat, dist + v * left, dist + d_new)
            left = np.where(flat, 0.0, left - seg)
            done = ~(left > 0.0)
            if done.any():
                flat_v[idx[done]] = v[done]
                flat_d[idx[done]] = dist[done]
                keep = ~done
                idx, v, u, left, dist = idx[keep], v[keep], u[keep], left[keep], dist[keep]
                tau_up, tau_down, sat, rest = tau_up[keep], tau_down[keep], sat[keep], rest[keep]
        if idx.size:  # only through floating-point corner cases: finish on the lag
            decay = np.exp(-left / tau_up)
            flat_d[idx] = dist + u * left + (v - u) * tau_up * (1.0 - decay)
            flat_v[idx] = u + (v - u) * decay
    return out_v, out_d
