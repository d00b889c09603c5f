"""State estimation along the arc: fuse odometry position, odometry speed and the commands.

The commands are known exactly and the speed-loop model says what they do, so between messages
the state is *predicted* through the commands in flight (the same prediction the controller uses
to reach actuation time). Each odometry message then corrects it with a 2-state Kalman update
over (position, speed). This is how the course's two speed estimates — commanded and measured —
are reconciled: each is weighted by how much it is trusted.

Robustness, all without I/O:
- missing messages: the prediction simply runs longer (the controller's timeout still applies);
- irregular rates and stamp jitter: the prediction uses each message's own time, and jitter is
  position noise of |v| * jitter, added to the measurement noise;
- outliers: one position innovation beyond the gate is rejected;
- model error: a disagreement that persists (the next message is beyond the gate too) is the
  model's fault, not the odometry's: the estimate is pulled to the measurements and the process
  noise grows with the recent normalized innovations, so the filter trusts odometry while the
  model is off (and Navigation's learner fixes the model);
- model bias: when the car comes to rest under zero commands, the position prior is forgotten
  and the estimate becomes the average of the measurements at rest;
- jumps and resets: only an offset that no plausible motion explains (beyond `jump_threshold`,
  about max speed x dead time), confirmed by the next message, means the odometry frame moved;
  the estimator reports a jump, and Navigation re-anchors its arc so that progress stays
  continuous (no lurch).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from enum import StrEnum

from f110nav.core.odometry_noise import OdometryNoise
from f110nav.core.prediction import CommandHistory, predict_perturbed
from f110nav.core.speed_loop import SpeedLoop
from f110nav.errors import ConfigError, validate_fields


@dataclass(frozen=True)
class EstimatorConfig:
    """Noise the estimator assumes (what a car profile's [odometry] section says).

    position_noise [m]: std of odometry position; speed_noise: relative std of odometry speed,
    plus speed_noise_floor [m/s]; stamp_jitter [s]: std of stamp error. These three are what
    the filter assumes until the odometry shows its own: the position noise and speed floor
    are measured whenever the car stands, the stamp jitter from the stamps themselves (see
    `StampClock`), so clean odometry is trusted as clean and noisy odometry as noisy; process_noise
    [m/s per sqrt(s)]: how fast the model's speed may drift from the truth (unmodelled
    dynamics); gate: innovations beyond this many standard deviations are outliers, and never
    below min_gate [m].
    """

    position_noise: float = 0.002
    speed_noise: float = 0.02
    speed_noise_floor: float = 0.005
    stamp_jitter: float = 0.003
    process_noise: float = 0.05
    gate: float = 6.0
    min_gate: float = 0.02
    regular_stamps: bool = True

    def __post_init__(self) -> None:
        ranges = {
            "position_noise": (1e-6, 1.0, "m"),
            "speed_noise": (0.0, 1.0, ""),
            "speed_noise_floor": (1e-6, 1.0, "m/s"),
            "stamp_jitter": (0.0, 0.1, "s"),
            "process_noise": (1e-6, 100.0, "m/s/sqrt(s)"),
            "gate": (2.0, 100.0, "sigma"),
            "min_gate": (0.0, 10.0, "m"),
        }
        validate_fields(self, "estimator", ranges)
        if not isinstance(self.regular_stamps, bool):
            raise ConfigError("estimator.regular_stamps", "true or false", self.regular_stamps)


def odometry_noise(config: EstimatorConfig) -> OdometryNoise:
    """The noise tracker with `config`'s values as its priors."""
    return OdometryNoise(config.position_noise, config.speed_noise, config.speed_noise_floor)


class StampClock:
    """Recover a steady sampling clock from jittered stamps.

    Many drivers sample at a fixed rate but stamp on receipt, so stamps jitter by milliseconds
    while the samples do not; at 1 m/s, 10 ms of jitter is 10 mm of position noise. The clock
    numbers the samples (a dropped message skips a number) and fits t = a + b * n by least
    squares over the last `window` samples (running sums: O(1) per message); the fitted time
    replaces the stamp. A stamp that does not move the sample number on (a repeat, a step back)
    restarts it; an irregular stream passes unchanged (see `regular`).

    Stamps alone cannot tell jitter on a steady clock from exact stamps on a clock that is
    irregular within bounds (simulator.cc publishes on the first 5 ms tick more than 1/40 s after
    the last: 25 or 30 ms apart, a bounded phase like jitter's). The odometry's own motion can:
    given positions and speeds, the clock kept is the one under which the position's change
    matches the speeds' (trapezoid) between messages, once the car has moved enough to tell.
    """

    def __init__(self, *, window: int = 400, warmup: int = 8) -> None:
        self._window = window
        self._warmup = warmup
        self._residual_sq = 0.0  # running mean of squared fit residuals [s^2]
        self._interval_sq = 0.0  # running mean of squared interval deviations from the period [s^2]
        self._last: tuple[int, float] | None = None
        # The motion test: the last message (stamp, smoothed time, position [m], speed [m/s]),
        # running means of the squared position mismatch [m^2] under each clock, their samples.
        self._moved: tuple[float, float, float, float] | None = None
        self._mismatch_raw = 0.0
        self._mismatch_smooth = 0.0
        self._motion_samples = 0
        self._reset(None)

    @property
    def regular(self) -> bool:
        """Do the stamps look like jitter on a steady clock (so smoothing helps)?

        Jitter on a steady clock leaves fit residuals of about half the variance of the
        interval deviations; exact stamps on an irregular clock (a 5 ms loop publishing every
        5th or 6th tick) wander from any steady fit like a random walk, and smoothing them
        would invent errors of milliseconds.
        """
        return self._interval_sq > 0.0 and self._residual_sq <= 0.75 * self._interval_sq

    @property
    def smoothing(self) -> bool:
        """Are smoothed times used: the stamps look jittered, and the motion (once seen) agrees?"""
        if not self.regular:
            return False
        return self._motion_samples < _MOTION_SAMPLES or self._mismatch_smooth < self._mismatch_raw

    def _reset(self, stamp: float | None) -> None:
        self._origin = 0.0 if stamp is None else stamp  # s, stamps are kept relative to it
        self._points: deque[tuple[int, float]] = deque()
        self._sums = [0.0, 0.0, 0.0, 0.0]  # sum n, sum t, sum n^2, sum n t
        self._fit: tuple[float, float] | None = None  # (a [s from origin], b = period [s])
        if stamp is not None:
            self._add(0, 0.0)

    @property
    def jitter(self) -> float | None:
        """Std [s] of the stamps' error as measured (None until the fit has warmed up): the
        fit residuals when the clock is steady, ~0 when the stamps are exact but irregular."""
        if self._fit is None or self._interval_sq <= 0.0:
            return None
        return math.sqrt(self._residual_sq) if self.smoothing else 0.0

    @property
    def residual_factor(self) -> float:
        """How much of the stamps' jitter is left in the smoothed times (1: all of it)."""
        if self._fit is None or not self.smoothing:
            return 1.0
        return min(1.0, 2.0 / math.sqrt(len(self._points)))

    def correct(self, stamp: float, position: float | None = None, speed: float | None = None) -> float:
        """The sample time [s] to use for a message stamped `stamp` [s]: smoothed, or the stamp.

        position [m] and speed [m/s]: what the message measured (along the path), for the motion
        test; without them the stamps alone decide.
        """
        smoothed = self._smoothed(stamp)
        if position is not None and speed is not None:
            self._test_motion(stamp, smoothed, position, speed)
        return smoothed if self.smoothing else stamp

    def _test_motion(self, stamp: float, smoothed: float, position: float, speed: float) -> None:
        last, self._moved = self._moved, (stamp, smoothed, position, speed)
        if last is None or max(abs(speed), abs(last[3])) < _MOTION_SPEED or stamp <= last[0]:
            return
        mean_speed = 0.5 * (speed + last[3])
        moved = position - last[2]
        raw = moved - mean_speed * (stamp - last[0])
        smooth = moved - mean_speed * (smoothed - last[1])
        if min(abs(raw), abs(smooth)) > _MOTION_JUMP:
            return  # a jump or a reset of the odometry, not its timing: it would decide for 400 messages
        self._motion_samples += 1
        weight = 1.0 / min(self._motion_samples, 32)
        self._mismatch_raw += (raw * raw - self._mismatch_raw) * weight
        self._mismatch_smooth += (smooth * smooth - self._mismatch_smooth) * weight

    def _smoothed(self, stamp: float) -> float:
        """The fitted sample time [s] for `stamp` [s] (the stamp itself while there is no fit)."""
        if not self._points:
            self._reset(stamp)
            return stamp
        t = stamp - self._origin
        last_n = self._points[-1][0]
        if self._fit is None:
            index = last_n + 1
        else:
            a, period = self._fit
            index = round((t - a) / period)  # the nearest sample number: never more than half a period off
            if index <= last_n:
                self._reset(stamp)  # a repeat or a step back: not a steady stream (now)
                return stamp
        self._add(index, t)
        if len(self._points) > self._window:
            n_old, t_old = self._points.popleft()
            self._accumulate(n_old, t_old, -1.0)
        if len(self._points) < self._warmup:
            return stamp
        count = len(self._points)
        sn, st, snn, snt = self._sums
        sxx = snn - sn * sn / count
        if sxx <= 0.0:
            return stamp
        b = (snt - sn * st / count) / sxx
        if b <= 0.0:
            self._reset(stamp)
            return stamp
        self._fit = ((st - b * sn) / count, b)
        smoothed = self._origin + self._fit[0] + b * index
        previous, self._last = self._last, (index, t)
        if previous is not None and index > previous[0]:
            deviation = (t - previous[1]) / (index - previous[0]) - b
            self._interval_sq += (deviation * deviation - self._interval_sq) / 32.0
            residual = stamp - smoothed
            self._residual_sq += (residual * residual - self._residual_sq) / 32.0
        return smoothed

    def _add(self, index: int, t: float) -> None:
        self._points.append((index, t))
        self._accumulate(index, t, 1.0)

    def _accumulate(self, n: int, t: float, sign: float) -> None:
        sums = self._sums
        sums[0] += sign * n
        sums[1] += sign * t
        sums[2] += sign * n * n
        sums[3] += sign * n * t


#: The motion test of `StampClock`: messages moving at least this fast [m/s] count, and this
#: many of them decide which clock the odometry follows.
_MOTION_SPEED = 0.05
_MOTION_SAMPLES = 8
#: ... and a message whose position is off what the speeds say by more than this [m] under
#: either clock is left out of it.
_MOTION_JUMP = 0.05
#: Below this predicted speed [m/s], under zero commands, the car is at rest.
_RESTING_SPEED = 1e-3
#: Consecutive messages beyond the jump threshold, with one offset, that make a jump.
_JUMP_MESSAGES = 2
#: The process noise grows up to this factor while the model disagrees with odometry.
_MAX_NOISE_BOOST = 1e4
#: Floor of the measured stamp jitter [s].
_MIN_JITTER = 2e-4
#: Process noise [m/s per sqrt(s)] while the car follows commands we did not send.
_UNKNOWN_INPUT_NOISE = 3.0
#: Position std [m] assumed when the car comes to rest (the prior is forgotten).
_FORGET_STD = 0.02


class Verdict(StrEnum):
    """What became of one odometry message."""

    ACCEPTED = "accepted"
    OUTLIER = "outlier"  # rejected: too far from the prediction
    JUMP = "jump"  # the odometry frame jumped; re-anchor at `jump_position`


@dataclass(frozen=True)
class Estimate:
    time: float  # s, the measurement time the estimate refers to
    position: float  # m along the arc
    speed: float  # m/s
    position_std: float  # m
    speed_std: float  # m/s


class ArcEstimator:
    """Kalman filter over (position along the arc, speed), predicting through the commands."""

    def __init__(
        self,
        config: EstimatorConfig,
        loop: SpeedLoop,
        *,
        jump_threshold: float = 0.5,
        noise: OdometryNoise | None = None,
        clock: StampClock | None = None,
    ) -> None:
        self.config = config
        self._loop = loop
        self.noise = noise if noise is not None else odometry_noise(config)
        self.jump_threshold = jump_threshold  # m: innovations no plausible motion explains
        self._boost = 1.0  # process noise factor, from the recent normalized innovations
        self._bias = 0.0  # running mean of the normalized position innovations
        self._disagree = 0  # consecutive messages beyond the gate (but below a jump)
        self._t: float | None = None
        self._s = 0.0
        self._v = 0.0
        # covariance [[pss, psv], [psv, pvv]]
        self._pss = self._psv = self._pvv = 0.0
        self._pending: list[float] = []  # innovations [m] of the consecutive outliers so far
        if clock is None and config.regular_stamps:
            clock = StampClock()
        self._clock = clock if config.regular_stamps else None
        self._resting = False
        self.jump_position = 0.0  # m: where the car is (estimated) when a jump is reported
        self.jump_size = 0.0  # m: measured minus predicted position at the jump

    @property
    def initialised(self) -> bool:
        return self._t is not None

    def estimate(self) -> Estimate:
        return Estimate(
            time=self._t if self._t is not None else math.nan,
            position=self._s,
            speed=self._v,
            position_std=math.sqrt(max(self._pss, 0.0)),
            speed_std=math.sqrt(max(self._pvv, 0.0)),
        )

    def shift(self, offset: float) -> None:
        """Move the position coordinate by `offset` [m] (a new arc reference)."""
        self._s += offset

    def retime(self, shift: float, loop: SpeedLoop) -> None:
        """The model changed (a learned dead time moved measurements `shift` [s] later against
        the commands, or a learned loop): carry the estimate over to it."""
        self._loop = loop
        if self._t is not None:
            self._t += shift

    @property
    def clock(self) -> StampClock | None:
        """The stamp clock (what the stamps showed of the sensor's clock; no model in it)."""
        return self._clock

    def smooth_time(self, time: float, position: float | None = None, speed: float | None = None) -> float:
        """The measurement time [s] to use for a message whose stamp gives `time` [s], which
        measured `position` [m] along the path and `speed` [m/s] (see `StampClock.correct`)."""
        return time if self._clock is None else self._clock.correct(time, position, speed)

    def update(self, time: float, position: float, speed: float, history: CommandHistory) -> Verdict:
        """Take one measurement of position [m] and speed [m/s] made at `time` [s]."""
        cfg = self.config
        r_ss, r_vv = self._measurement_noise(speed)
        if self._t is None:
            self._t, self._s, self._v = time, position, speed
            self._pss, self._psv, self._pvv = r_ss, 0.0, r_vv
            return Verdict.ACCEPTED
        previous = self._t
        s_pred, v_pred = self._predict_to(time, history)
        resting = abs(v_pred) <= _RESTING_SPEED and history.all_zero_since(previous)
        if resting and not self._resting:
            # The car has come to rest under zero commands: whatever bias the model left in the
            # position is forgotten, and from here on the estimate averages measurements.
            self._pss, self._psv = max(self._pss, _FORGET_STD**2), 0.0
        self._resting = resting
        innovation = position - s_pred
        spread = math.sqrt(self._pss + r_ss)
        gate = max(cfg.gate * spread, cfg.min_gate)
        if abs(innovation) > max(self.jump_threshold, gate):
            pending = self._pending
            if pending and abs(innovation - sum(pending) / len(pending)) > gate:
                pending = []  # not the same offset: a new outlier
            self._pending = [*pending, innovation]
            if len(self._pending) >= _JUMP_MESSAGES:
                # Messages beyond any plausible motion agree with each other: the frame moved,
                # not the car. Their mean offset is the jump (averaging one message's noise out).
                self.jump_size = sum(self._pending) / len(self._pending)
                self.jump_position = position - self.jump_size
                self._pending = []
                self._disagree = 0
                return Verdict.JUMP
            return Verdict.OUTLIER
        self._pending = []
        if abs(innovation) > gate:
            self._disagree += 1
            if self._disagree < 2:
                return Verdict.OUTLIER  # one message off: an outlier until the next one agrees
            # The disagreement persists: the model is off, not the odometry. Forget the prior
            # position (and most of the speed) so the estimate follows the measurements.
            self._pss = max(self._pss, innovation * innovation)
            self._pvv = max(self._pvv, (speed - v_pred) ** 2, (innovation / max(time - previous, 1e-3)) ** 2)
            self._psv = 0.0
        else:
            self._disagree = 0
        # A model that is off shows as innovations of one sign: while their running mean stays
        # beyond one standard deviation, the process noise doubles each message (the filter
        # leans on odometry); once they average out, it relaxes.
        self._bias += (innovation / math.sqrt(self._pss + r_ss) - self._bias) / 4.0
        factor = 2.0 if abs(self._bias) > 1.0 else 0.7
        self._boost = min(max(self._boost * factor, 1.0), _MAX_NOISE_BOOST)
        self._correct(position - s_pred, speed - v_pred, r_ss, r_vv)
        return Verdict.ACCEPTED

    # -- internals ------------------------------------------------------------------------
    def _measurement_noise(self, speed: float) -> tuple[float, float]:
        jitter = self.config.stamp_jitter
        if self._clock is not None:
            measured = self._clock.jitter
            if measured is not None:
                jitter = max(measured, _MIN_JITTER)
            jitter *= self._clock.residual_factor  # what is left of it after smoothing
        self.noise.time_std = jitter  # the learner weighs its horizons by it too
        r_ss = self.noise.position_var + (abs(speed) * jitter) ** 2
        return r_ss, self.noise.speed_var(speed)

    def _predict_to(self, time: float, history: CommandHistory) -> tuple[float, float]:
        """Propagate mean and covariance from the last estimate to `time` (in place)."""
        assert self._t is not None
        dt = max(time - self._t, 0.0)
        s0, v0 = self._s, self._v
        # Linearise the model in the speed (finite difference): F = [[1, g], [0, phi]].
        eps = 1e-4
        (s1, v1), (s_eps, v_eps) = predict_perturbed(
            position=s0, speed=v0, perturbed_speed=v0 + eps, measured_at=self._t, until=time,
            history=history, loop=self._loop,
        )  # fmt: skip
        g = (s_eps - s1) / eps
        phi = (v_eps - v1) / eps
        pss, psv, pvv = self._pss, self._psv, self._pvv
        # Unmodelled dynamics show while the speed changes; at rest under zero commands the
        # model is exact, so averaging many measurements there is right.
        change = abs(v1 - v0) / max(dt, 1e-3)  # m/s^2 over the interval
        activity = min(1.0, 0.02 + change / 4.0 + abs(v1) / 4.0)
        q = self.config.process_noise**2 * activity * self._boost
        if not history.known_at(self._t):
            # Someone else is driving (no command of ours in effect): the model only guesses
            # that the speed holds, so the measurements must lead.
            q = max(q, _UNKNOWN_INPUT_NOISE**2)
        self._pss = pss + 2 * g * psv + g * g * pvv + q * dt**3 / 3.0
        self._psv = phi * (psv + g * pvv) + q * dt**2 / 2.0
        self._pvv = phi * phi * pvv + q * dt
        self._t, self._s, self._v = time, s1, v1
        return s1, v1

    def _correct(self, y_s: float, y_v: float, r_ss: float, r_vv: float) -> None:
        pss, psv, pvv = self._pss, self._psv, self._pvv
        a, b, d = pss + r_ss, psv, pvv + r_vv  # S = P + R (symmetric)
        det = a * d - b * b
        # K = P S^-1
        k11 = (pss * d - psv * b) / det
        k12 = (psv * a - pss * b) / det
        k21 = (psv * d - pvv * b) / det
        k22 = (pvv * a - psv * b) / det
        self._s += k11 * y_s + k12 * y_v
        self._v += k21 * y_s + k22 * y_v
        # P = (I - K) P
        self._pss = (1 - k11) * pss - k12 * psv
        self._psv = (1 - k11) * psv - k12 * pvv
        self._pvv = -k21 * psv + (1 - k22) * pvv
