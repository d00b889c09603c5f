"""Navigation: the callback API around the control law (odometry in, drive command out).

No clock and no I/O: time enters only through odometry `stamp` and `run(now=...)`, so the same
object runs deterministically in the simulator, on ROS and on replayed logs.
"""

from __future__ import annotations

import itertools
import logging
import math
import statistics
from collections import deque
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, replace
from enum import StrEnum
from typing import Protocol

from f110nav.core.arc import ArcTracker
from f110nav.core.control_law import StepPlan
from f110nav.core.estimator import ArcEstimator, EstimatorConfig, Verdict, odometry_noise
from f110nav.core.learning import CarLearner, LearnedModel
from f110nav.core.limits import Latency, MotionLimits, validate_control_rate
from f110nav.core.prediction import CommandHistory, predict
from f110nav.core.speed_loop import RateLimited, Scaled, SpeedLoop
from f110nav.core.uneven_calls import window_factor
from f110nav.errors import ConfigError, require_number, require_range

log = logging.getLogger("f110nav.navigation")

#: Longest goal accepted [m]; longer ones are a unit mistake for a 1/10-scale car.
MAX_GOAL_DISTANCE_M = 10_000.0
#: Long enough for any speed loop to settle [s] (time constants are at most 10 s).
_FOREVER_S = 100.0
#: Sign changes of the command within one goal that mean a limit cycle: a time-optimal drive,
#: even one that overshoots and comes back, reverses once or twice (noisy odometry adds one).
LIMIT_CYCLE_REVERSALS = 4
#: Share of the dead time the latency model may be off by, under the limit-cycle guard.
LATENCY_DOUBT = 0.3
#: Longest open-loop correction [s of commands].
_LONGEST_MOVE_S = 60.0
_DEFAULT_ESTIMATOR = EstimatorConfig()
#: The noise raw-odometry Navigation assumes until it has measured the odometry at rest.
_RAW_NOISE = EstimatorConfig(position_noise=0.0005, speed_noise=0.005)
#: Messages refused as out of order, in order among themselves, that outvote the newest stamp.
_OUTVOTE = 3
#: While the car drives, a learned model replaces the told one only if the told one misses the
#: data by this much (mean squared normalized horizon error); at rest, whenever it is clearly
#: better. A drive on a model that is nearly right loses less to a switch than it gains.
_SWITCH_MOVING = 50.0
#: ... and mid-braking a model in use that misses the newest horizons by this much (squared,
#: in noise units) is replaced by one that explains them.
_SURPRISE_MISS = 16.0
#: Share of the tolerance within which a stop commanded now counts as arriving: the last
#: fraction of a millimetre is not worth a creep of two periods (a car that integrates its
#: speed differently from the model, the UT AUTOmata simulator's end-of-step, falls that short).
_SNAP = 0.25
#: Odometry samples at rest needed (at least) and kept (at most) to confirm the stop.
_REST_SAMPLES = 4
_REST_WINDOW = 40
#: Odometry messages and commands held for the learner at most (an adapter that never calls `learn()`).
_UNOBSERVED_MAX = 64


class Phase(StrEnum):
    """What the controller is doing this cycle."""

    IDLE = "idle"  # no goal
    NO_ODOMETRY = "no_odometry"  # nothing received yet: safe stop
    STALE = "stale"  # odometry older than the timeout: safe stop
    ACCELERATE = "accelerate"
    CRUISE = "cruise"
    BRAKE = "brake"
    SETTLE = "settle"  # at rest at the goal, waiting for odometry to confirm
    CORRECT = "correct"  # after a limit cycle: an open-loop move from rest onto the goal
    DONE = "done"


@dataclass(frozen=True)
class DriveCommand:
    """What to send to the car now: velocity [m/s] (signed) and curvature [1/m] (+ = left)."""

    velocity: float
    curvature: float


@dataclass(frozen=True)
class NavStatus:
    """The controller's view after the last `run` (for status topics, logs and plots)."""

    phase: Phase
    reason: str
    goal: float  # m along the arc
    curvature: float  # 1/m
    measured_position: float  # m along the arc at the newest odometry (estimated, or raw)
    predicted_position: float  # m, when the new command takes effect
    predicted_speed: float  # m/s, when the new command takes effect
    distance_to_go: float  # m, goal - predicted_position
    target_speed: float  # m/s, planned speed at the end of this period
    done: bool
    rejected_odometry: int  # messages refused so far
    odometry_position: float = 0.0  # m along the arc as raw odometry says (scale-corrected, never re-anchored)
    jumps: int = 0  # odometry jumps absorbed (re-anchorings) so far
    learned: LearnedModel | None = None  # what has been learned of the car (adapt=True)


@dataclass(frozen=True)
class _Odometry:
    x: float
    y: float
    theta: float
    speed: float  # m/s along the body x axis
    stamp: float  # s


def learned_fields(status: NavStatus) -> dict[str, object]:
    """The NavStatus message fields past the motion ones: raw odometry, re-anchorings and what
    was learned (one dict for the ROS node and the recorder alike)."""
    learned = status.learned
    return {
        "odometry_position": status.odometry_position,
        "jumps": status.jumps,
        "learned": "" if learned is None else learned.describe(),
        "learned_dead_time": math.nan if learned is None or not learned.samples else learned.dead_time,
        "learned_active": bool(learned is not None and learned.active),
    }


def validate_goal(distance: object, curvature: object, limits: MotionLimits) -> tuple[float, float]:
    """The goal as floats, or ConfigError naming `distance` or `curvature` and the range."""
    goal = require_range("distance", distance, low=-MAX_GOAL_DISTANCE_M, high=MAX_GOAL_DISTANCE_M, unit="m")
    k_max = limits.max_curvature
    kappa = require_range("curvature", curvature, low=-k_max, high=k_max, unit="1/m")
    return goal, kappa


class Navigation:
    """Drive a commanded distance along a constant-curvature arc in minimum time, and stop there.

    limits: motion limits; latency: sensor and actuation dead times; control_rate [Hz]: how
    often `run` is called (nominally: the actual hold of a command is measured from the calls).
    speed_loop: how the car's speed follows a command (default: the UT AUTOmata simulator,
    rate-limited at 9 m/s^2). tolerance [m]: stop error below which the controller is done.
    odom_timeout [s]: odometry older than this (by stamp, or by arrival) makes it command 0.
    rest_speed [m/s]: speeds below this count as standing still. rearm_distance [m]: once done,
    a displacement beyond this (the car was pushed) re-engages the controller.

    adapt: learn the car's dead time and speed loop while driving (`learned`), and use them
    once they explain the car clearly better than what it was told; the learning persists
    across goals. model_known: the speed loop given is certain (identified, or the simulator's
    own): command with its full lead from the first period. Otherwise, until the loop is
    learned, commands assume the car may be faster than told, so a wrong model cannot push it
    past its limits. command_timeout [s]: the car's (a command older than this counts as 0);
    when given, a control period that long is refused, and call gaps that long are warned
    about. max_stamp_lead [s]: odometry stamped further ahead of the controller's clock than
    this is refused.
    """

    def __init__(
        self,
        limits: MotionLimits,
        latency: Latency | None = None,
        control_rate: float = 20.0,
        *,
        speed_loop: SpeedLoop | None = None,
        estimator: EstimatorConfig | None = _DEFAULT_ESTIMATOR,
        odometry_scale: float = 1.0,
        tolerance: float = 0.001,
        odom_timeout: float = 0.25,
        rest_speed: float = 0.01,
        rearm_distance: float = 0.02,
        adapt: bool = True,
        model_known: bool = False,
        command_timeout: float | None = None,
        max_stamp_lead: float = 0.1,
    ) -> None:
        if not isinstance(limits, MotionLimits):
            raise ConfigError("limits", "a MotionLimits", limits)
        latency = Latency() if latency is None else latency
        if not isinstance(latency, Latency):
            raise ConfigError("latency", "a Latency", latency)
        loop = RateLimited(9.0) if speed_loop is None else speed_loop
        if not isinstance(loop, SpeedLoop):
            raise ConfigError("speed_loop", "a SpeedLoop (Ideal, RateLimited or FirstOrder)", loop)
        if estimator is not None and not isinstance(estimator, EstimatorConfig):
            raise ConfigError("estimator", "an EstimatorConfig or None (raw odometry)", estimator)
        for name, flag in (("adapt", adapt), ("model_known", model_known)):
            if not isinstance(flag, bool):
                raise ConfigError(name, "true or false", flag)
        self.limits = limits
        self.latency = latency
        self.control_rate = validate_control_rate(control_rate)
        self.speed_loop = loop
        self.odometry_scale = require_range("odometry_scale", odometry_scale, low=0.5, high=2.0)
        self.tolerance = require_range("tolerance", tolerance, low=0.0, high=1.0, low_open=True, unit="m")
        self.odom_timeout = require_range("odom_timeout", odom_timeout, low=0.0, high=10.0, low_open=True, unit="s")
        self.rest_speed = require_range("rest_speed", rest_speed, low=0.0, high=1.0, unit="m/s")
        self.rearm_distance = require_range(
            "rearm_distance", rearm_distance, low=self.tolerance, high=math.inf, unit="m"
        )
        self.max_stamp_lead = require_range("max_stamp_lead", max_stamp_lead, low=0.0, high=10.0, unit="s")
        self.period = 1.0 / self.control_rate
        self.command_timeout = None
        if command_timeout is not None:
            self.command_timeout = require_range(
                "command_timeout", command_timeout, low=0.0, high=10.0, low_open=True, unit="s"
            )
            if self.period >= self.command_timeout:
                allowed = (
                    f"above {1.0 / self.command_timeout:g} Hz: a period of {self.period:g} s outlasts the car's "
                    f"command timeout of {self.command_timeout:g} s"
                )
                raise ConfigError("control_rate", allowed, control_rate)
        self.adapt = adapt
        self.model_known = model_known
        self._loop = loop  # the model predicted and planned with: told, or learned
        self._plan = StepPlan.build(limits, loop, self.period)
        # Raw odometry is taken at face value; its noise still weighs the learner's evidence.
        self._noise = odometry_noise(estimator if estimator is not None else _RAW_NOISE)
        self._learner = self._new_learner(loop, latency) if adapt else None
        # What the learner is to see, in order: odometry (time [s], position [m], speed [m/s])
        # and commands (effect time [s], velocity [m/s], nan), handed over in `learn()`, off
        # the command's path.
        self._unobserved: list[tuple[float, float, float]] = []
        self._last_effect: float | None = None  # when the last command sent takes effect [s] (told frame)
        self._offset = 0.0  # s: learned dead time beyond the told one, in use
        horizon, self._jump_threshold = self._history_and_jump(limits, latency)
        self._history = CommandHistory(horizon=horizon)
        self._estimator_config = estimator
        self._estimator = self._new_estimator()
        self._odom: _Odometry | None = None  # newest message used (accepted)
        self._last_stamp = -math.inf  # newest stamp accepted, for duplicate / order checks
        self._refused: list[float] = []  # stamps refused as out of order since the last accepted one
        self._future_warned = False
        self._clock = -math.inf  # s, the newest `run` time
        self._calls: deque[float] = deque(maxlen=9)  # recent `run` times, for the hold time
        # calls, newest, period, hold, the two alternating holds (None: the calls do not alternate)
        self._hold_cache: tuple[int, float, float, float, tuple[float, float] | None] | None = None
        self._call_plan: tuple[StepPlan, tuple[float, float], StepPlan] | None = None  # plan, holds, derated
        self._last_call = -math.inf  # s, the newest `run` (never cleared)
        self._since = math.inf  # s since the `run` before this one
        self._target_hold = math.inf  # s, the hold the last target speed was planned for
        self._fresh_at = -math.inf  # s, controller time the newest accepted odometry arrived
        self._arrived = False  # accepted odometry since the last `run`
        self._gap_warned = False
        self._tracker: ArcTracker | None = None
        self._raw_tracker: ArcTracker | None = None  # never re-anchored: what odometry says
        self._measured = 0.0  # m along the arc at the newest accepted odometry
        self._raw = 0.0  # m, the same on the un-re-anchored arc, scale-corrected
        self._rest = _RestWindow()
        self._goal: float | None = None  # m along the arc, in the tracker's coordinate
        self._distance = 0.0  # m, the goal as the user gave it
        self._curvature = 0.0
        self._done = False
        self._rejected = 0
        self._jumps = 0
        self._note = ""  # last notable event (outlier, jump), reported in the status
        self._reversals = 0  # sign changes of the command since the goal was set
        self._last_sign = 0
        self._cycle_guard = False  # a limit cycle was seen: correct without feedback from rest
        self._playback = _Playback()  # commands of the open-loop move under way
        self._status = NavStatus(Phase.IDLE, "no goal", 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, False, 0)

    def _history_and_jump(self, limits: MotionLimits, latency: Latency) -> tuple[float, float]:
        """(how much command history to keep [s], the odometry jump threshold [m]) for these
        limits and this told latency, at the current period and odometry timeout.

        A jump is an offset no plausible motion explains: the car at full speed for the dead
        time it may have beyond the model, plus two periods."""
        doubt = LATENCY_DOUBT * latency.total + 2.0 * self.period
        return 1.0 + latency.total + doubt + self.odom_timeout, limits.max_speed * (doubt + self.period) + 0.05

    def _new_estimator(self, *, keep_clock: bool = False) -> ArcEstimator | None:
        """A fresh estimator for the model in use; `keep_clock`: with the stamp clock fitted so
        far (a new model of the car changes nothing of the sensor's clock: restarted, the
        clock's first messages passed ±10 ms of stamp jitter through unsmoothed)."""
        config = self._estimator_config
        if config is None:
            return None
        clock = self._estimator.clock if keep_clock and self._estimator is not None else None
        return ArcEstimator(config, self._loop, jump_threshold=self._jump_threshold, noise=self._noise, clock=clock)

    # -- inputs ---------------------------------------------------------------------------
    def set_goal(self, distance: float, curvature: float = 0.0) -> None:
        """Drive `distance` [m] (signed; < 0 backwards) along an arc of `curvature` [1/m].

        Travel is measured from the newest odometry pose (or the first one, if none arrived
        yet) — with the estimator, from its estimate of where the car was then. Calling it
        while driving replaces the goal (a carrot). What was learned of the car is kept.
        """
        goal, kappa = validate_goal(distance, curvature, self.limits)
        self._distance = goal
        self._curvature = kappa
        self._done = False
        self._goal = goal
        self._reversals, self._last_sign, self._cycle_guard = 0, 0, False
        self._playback.clear()
        self._rest.clear()
        self._noise.moving()  # the position coordinate restarts: no difference may span it
        odom = self._odom
        if odom is None:
            self._tracker = self._raw_tracker = None
            return
        # New arc through the newest pose; the estimate moves along with the coordinate.
        offset = -self._measured
        self._tracker = ArcTracker(odom.x, odom.y, odom.theta, kappa)
        self._raw_tracker = ArcTracker(odom.x, odom.y, odom.theta, kappa)
        self._measured = self._raw = 0.0
        if self._learner is not None:
            self._hand_over()
            self._learner.shift(offset)
        if self._estimator is not None and self._estimator.initialised:
            self._estimator.shift(offset)
            self._goal = goal + self._estimator.estimate().position

    def reconfigure(
        self,
        *,
        limits: MotionLimits | None = None,
        latency: Latency | None = None,
        control_rate: float | None = None,
        speed_loop: SpeedLoop | None = None,
        tolerance: float | None = None,
        odom_timeout: float | None = None,
    ) -> None:
        """Change settings mid-drive (a ROS parameter set while the car moves), in place.

        The goal, the progress along it, the odometry and the commands sent carry over, so
        the stop lands where it would have; a lowered speed limit is reached at max_decel.
        What was learned of the car is kept unless the told car (latency, speed loop) changed:
        it was learned relative to that. Values are checked as the constructor checks them
        (ConfigError naming the field); on an error nothing changes.
        """
        limits = self.limits if limits is None else limits
        latency = self.latency if latency is None else latency
        loop = self.speed_loop if speed_loop is None else speed_loop
        rate = self.control_rate if control_rate is None else control_rate
        tol = self.tolerance if tolerance is None else tolerance
        timeout = self.odom_timeout if odom_timeout is None else odom_timeout
        Navigation(  # validates every value, and their combination, as a new controller would
            limits, latency, rate, speed_loop=loop, estimator=None, tolerance=tol, odom_timeout=timeout,
            rearm_distance=max(self.rearm_distance, tol), adapt=False, command_timeout=self.command_timeout,
        )  # fmt: skip
        if self._goal is not None and abs(self._curvature) > limits.max_curvature:
            allowed = f"at least {abs(self._curvature):g} 1/m while the goal in progress turns that tight"
            raise ConfigError("max_curvature", allowed, limits.max_curvature)
        told_changed = latency != self.latency or loop != self.speed_loop
        if not told_changed and (limits, float(rate), float(tol), float(timeout)) == (
            self.limits, self.control_rate, self.tolerance, self.odom_timeout,
        ):  # fmt: skip
            return  # the values in force: nothing to do
        shift = latency.actuation - self.latency.actuation
        self.limits, self.control_rate, self.period = limits, float(rate), 1.0 / float(rate)
        self.tolerance, self.odom_timeout = float(tol), float(timeout)
        self.rearm_distance = max(self.rearm_distance, self.tolerance)
        self._calls.clear()  # the hold time is measured afresh from the new call pattern
        horizon, threshold = self._history_and_jump(limits, latency)
        renew = told_changed or threshold != self._jump_threshold
        self._jump_threshold = threshold
        # The commands in flight act `shift` later (0 unless the actuation latency was re-told);
        # the history kept follows the new dead time, period and timeout.
        self._history.retime(shift, horizon=horizon)
        if told_changed:
            self.latency, self.speed_loop, self._loop, self._offset = latency, loop, loop, 0.0
            if self._learner is not None:
                self._learner = self._new_learner(loop, latency)
                self._unobserved.clear()  # measured under the old dead time
            self._rest.clear()  # its times were measurement times under the old dead time
        if self._estimator is not None and renew:
            self._estimator = self._new_estimator()  # from the next message, with the new model
        if self._learner is not None:
            self._learner.rate_cap = max(limits.max_accel, limits.max_decel)
        self._plan = StepPlan.build(limits, self._loop, self.period)

    def update_odometry(
        self,
        loc: Sequence[float],
        angle: float,
        vel: Sequence[float],
        ang_vel: float,
        stamp: float,
        *,
        received: float | None = None,
    ) -> bool:
        """Take one odometry message; return False (and log why) if it was rejected.

        loc [m] and angle [rad]: pose in the odometry frame; vel [m/s]: body-frame velocity;
        ang_vel [rad/s]; stamp [s]: the message's time stamp; received [s]: when it arrived, on
        the clock `run` is called with (default: taken as the next `run` time). Rejected:
        non-finite, duplicated, out-of-order or future-stamped messages, and (with the
        estimator) outliers. An odometry jump is absorbed by re-anchoring the arc, and reported.
        """
        try:
            x, y = (float(c) for c in loc)
            vx, vy = float(vel[0]), float(vel[1])
            theta, t = float(angle), float(stamp)
            values = (x, y, theta, vx, vy, float(ang_vel), t)
        except (TypeError, ValueError, IndexError):
            return self._reject("malformed odometry (loc and vel need two numbers)")
        # A finite sum has no inf or nan in it (a huge one may overflow: then ask each).
        if not math.isfinite(sum(values)) and not all(math.isfinite(v) for v in values):
            return self._reject(f"non-finite odometry at stamp {stamp!r}")
        if received is not None:
            received = require_number("received", received, unit="s")
        clock = received if received is not None else self._clock + self._hold_time()
        if math.isfinite(clock) and t > clock + self.max_stamp_lead:
            return self._refuse_future(t, clock)
        if t == self._last_stamp or (t < self._last_stamp and not self._outvoted(t)):
            kind = "duplicated" if t == self._last_stamp else "out-of-order"
            return self._reject(f"{kind} odometry stamp {t:.6f} s (last {self._last_stamp:.6f} s)")
        self._refused.clear()
        odom = _Odometry(x, y, theta, vx, t)
        if self._tracker is None or self._raw_tracker is None:
            self._tracker = ArcTracker(x, y, odom.theta, self._curvature)
            self._raw_tracker = ArcTracker(x, y, odom.theta, self._curvature)
        scale = self.odometry_scale
        progress = self._tracker.progress(x, y, commit=False) / scale
        time = self._estimator.smooth_time(t, progress, vx / scale) if self._estimator is not None else t
        told_time = time - self.latency.sensor
        if self._estimator is not None:
            verdict = self._estimator.update(told_time - self._offset, progress, vx / scale, self._history)
            if verdict is Verdict.OUTLIER:
                self._last_stamp = t
                self._note = f"odometry outlier at {t:.3f} s rejected"
                return self._reject(f"outlier odometry at stamp {t:.6f} s (far from the prediction)")
            if verdict is Verdict.JUMP:
                progress = self._estimator.jump_position
                self._tracker = ArcTracker.through(x, y, odom.theta, self._curvature, progress * scale)
                self._jumps += 1
                self._note = f"odometry jumped by {self._estimator.jump_size:+.3f} m at {t:.3f} s; re-anchored"
                log.warning("%s", self._note)
                self._rest.clear()
                self._noise.moving()
                if self._learner is not None:
                    self._hand_over()
                    self._learner.forget_recent()
        self._last_stamp = t
        self._tracker.commit()
        self._raw = self._raw_tracker.progress(x, y) / scale
        self._odom = odom
        self._measured = progress
        if received is None:
            self._arrived = True  # arrival time: the next `run`
        else:
            self._fresh_at = max(self._fresh_at, received)
        if self._learner is not None:
            self._unobserved.append((told_time, progress, vx / scale))
            if len(self._unobserved) >= _UNOBSERVED_MAX:  # an adapter that never calls learn()
                self._hand_over()
        self._watch_rest(told_time - self._offset, progress, vx / scale)
        return True

    # -- outputs --------------------------------------------------------------------------
    @property
    def done(self) -> bool:
        """True once odometry puts the car at rest within `tolerance` of the goal."""
        return self._done

    @property
    def status(self) -> NavStatus:
        return self._status

    @property
    def jumps(self) -> int:
        """Odometry jumps absorbed so far."""
        return self._jumps

    @property
    def learned(self) -> LearnedModel | None:
        """What has been learned of the car so far (None with adapt=False)."""
        return None if self._learner is None else self._learner.model()

    def run(self, now: float, *, learn: bool = True) -> DriveCommand:
        """The command to send at time `now` [s]; call it once per control period.

        learn: then do a slice of the learning (`learn()`) before returning. An adapter that
        wants the command out first passes False and calls `learn()` after sending it.
        """
        command = self._run(now)
        if learn:
            self.learn()
        return command

    def learn(self) -> None:
        """One slice of fitting the car's model (a few milliseconds at most; nothing without
        adapt=True or new data). The whole search runs while the car stands, a quick one while
        it drives."""
        if self._learner is not None:
            self._hand_over()
            resting = self._status.phase in (Phase.DONE, Phase.IDLE, Phase.SETTLE, Phase.NO_ODOMETRY, Phase.STALE)
            self._learner.step(full=resting, interval=self._hold_time())
            self._learner.model()  # built here, not in the next command's status

    def _hand_over(self) -> None:
        """Give the learner the odometry and commands since the last hand-over, in order."""
        if self._learner is not None:
            for time, value, speed in self._unobserved:
                if math.isnan(speed):
                    self._learner.command(time, value)
                else:
                    self._learner.observe(time, value, speed)
        self._unobserved.clear()

    def _run(self, now: float) -> DriveCommand:
        now = require_number("now", now, unit="s")
        if self._calls and now - self._calls[-1] > (self.command_timeout or math.inf) and not self._gap_warned:
            self._gap_warned = True
            log.warning(
                "run() calls %.3f s apart: longer than the car's command timeout (%g s), it stops between them",
                now - self._calls[-1],
                self.command_timeout,
            )
        self._since, self._last_call = now - self._last_call, max(self._last_call, now)
        if not self._calls or now > self._calls[-1]:
            self._calls.append(now)
        self._clock = max(self._clock, now)
        if self._arrived:
            self._arrived = False
            self._fresh_at = max(self._fresh_at, now)
        odom = self._odom
        if odom is None:
            return self._hold(now, Phase.NO_ODOMETRY, "no odometry received yet")
        age = max(now - odom.stamp, now - self._fresh_at)
        if age > self.odom_timeout:
            why = "old" if now - odom.stamp >= now - self._fresh_at else "old by arrival (its stamps are no guide)"
            return self._hold(now, Phase.STALE, f"odometry is {age:.3f} s {why} (timeout {self.odom_timeout:g} s)")
        if self._goal is None:
            return self._hold(now, Phase.IDLE, "no goal")
        goal = self._goal
        hold, alternation = self._call_pattern()
        replanned = self._sync_model()
        measured_at, measured, measured_speed, uncertainty = self._measurement()
        position, speed = predict(
            position=measured,
            speed=measured_speed,
            measured_at=measured_at,
            until=now + self.latency.actuation,
            history=self._history,
            loop=self._loop,
        )
        to_go = goal - position
        if self._done and abs(goal - self._measured) > self.rearm_distance:
            self._done = False
        if not self._done:
            self._done = self._rest.confirms(goal, self.tolerance) and self._settled(speed)
        if self._done:
            self._playback.clear()
            return self._hold(now, Phase.DONE, "at rest at the goal", position, speed)
        at_rest = abs(measured_speed) <= self.rest_speed and self._history.all_zero_since(measured_at)
        sure = uncertainty <= 0.5 * self.tolerance
        if self._cycle_guard:
            # Rest must hold whatever the latency model: commands zero for LATENCY_DOUBT of the
            # dead time longer; and judge where a slow loop will roll to, not where it is.
            at_rest = at_rest and self._history.all_zero_since(measured_at - LATENCY_DOUBT * self.latency.total)
            # ... and only once the odometry has had its say (the rest window is full enough).
            # ... and only once the odometry has had its say: the rest window's mean known to
            # tolerance / 2. The correction is what the odometry says is left.
            # A lagging loop must have rolled out (under zero commands it creeps on).
            decided = self._rest.decided(self.tolerance) and self._settled(speed)
            to_rest = goal - self._rest.mean if decided else goal - position
            return self._correct_from_rest(now, to_rest, at_rest and decided, position, speed)
        # Where zero commands leave the car: a lagging loop still rolls on from a small speed.
        roll = self._loop.propagate(speed, 0.0, _FOREVER_S)[1] if speed else 0.0
        stopped = abs(speed) <= self.rest_speed and self._history.all_zero_since(measured_at)
        if abs(to_go - roll) <= self.tolerance and (stopped or self._quiet(speed)):
            return self._hold(now, Phase.SETTLE, "stopped at the goal, waiting for odometry", position, speed)
        if stopped and not sure and abs(to_go) <= self.tolerance + 3.0 * uncertainty:
            return self._hold(now, Phase.SETTLE, "at rest: averaging odometry before a correction", position, speed)
        previous = self._status.target_speed if self._status.phase in _DRIVING and not replanned else None
        # The previous target was the speed at the end of its hold, this one at the end of this
        # hold: that much time apart. (Calls alternating 30 / 20 ms: 30 ms after a 20 ms gap;
        # limited to the gap alone, a 30 ms hold could only brake as much as a 20 ms one.)
        since = self._since + hold - self._target_hold if previous is not None else None
        if since is not None and not math.isfinite(since):
            since = None
        target = self._plan_for_calls(alternation).target_speed(
            to_go, speed, snap=_SNAP * self.tolerance, hold=hold, previous=previous, since=since
        )
        self._target_hold = hold
        # Speeding up, the command assumes the car may be faster than the model (it only gets
        # there later if not); slowing down it assumes the model, since less lead would overshoot.
        speeding_up = abs(target) > abs(speed) and target * speed >= 0.0
        loop = self._lead_loop() if speeding_up else self._loop
        velocity = loop.command_for(speed, target, hold)
        if not math.isfinite(velocity):  # defensive: never let a non-finite value reach the car
            return self._hold(now, Phase.STALE, "internal error: non-finite command", position, speed)
        self._watch_for_limit_cycle(velocity)
        phase = _phase(speed, target)
        return self._send(now, velocity, phase, self._note, position, speed, target)

    def override_sent(self, velocity: float) -> None:
        """The car was sent `velocity` [m/s] instead of the last `run` result (a safety layer,
        a joystick, or a replayed log): predict through what the car really got, and learn the
        car from it (fitted to the commands it never got, an open-loop manoeuvre taught the
        learner a loop 12x slower than the car's)."""
        velocity = require_number("velocity", velocity, unit="m/s")
        self._history.replace_last(velocity)
        if self._learner is not None and self._last_effect is not None:
            # The same instant again: the learner takes the later command as the one sent.
            self._unobserved.append((self._last_effect, velocity, math.nan))

    # -- internals ------------------------------------------------------------------------
    def _hold_time(self) -> float:
        """How long the next command will hold [s]: the time to the next `run` call, predicted
        from the recent call times (a steady clock, or one that alternates, as a gym stepping
        10 ms physics under a 40 Hz loop does: 30, 20, 30 ms); the nominal period until known."""
        return self._call_pattern()[0]

    def _call_pattern(self) -> tuple[float, tuple[float, float] | None]:
        """The next hold [s] (`_hold_time`), and the two holds that alternate, if they do."""
        calls = self._calls
        if len(calls) < 5:
            return self.period, None
        key = self._hold_cache
        if key is not None and key[:3] == (len(calls), calls[-1], self.period):
            return key[3], key[4]  # asked again before the next call (every odometry message asks)
        hold, alternation = self._predict_hold(calls)
        self._hold_cache = (len(calls), calls[-1], self.period, hold, alternation)
        return hold, alternation

    def _predict_hold(self, calls: deque[float]) -> tuple[float, tuple[float, float] | None]:
        """The next hold [s], and the two holds that alternate (this one first), if they do."""
        gaps = [b - a for a, b in itertools.pairwise(calls)]
        steady = max(gaps) - min(gaps) <= 1e-3 * self.period
        if steady:
            return gaps[-1], None
        alternating = all(abs(gaps[i] - gaps[i - 2]) <= 1e-3 * self.period for i in range(2, len(gaps)))
        if alternating:
            return gaps[-2], (gaps[-2], gaps[-1])
        return statistics.median(gaps), None

    def _plan_for_calls(self, alternation: tuple[float, float] | None) -> StepPlan:
        """The plan, its accel and decel derated when the calls alternate (`alternation`: the
        two holds [s]): a short interval between calls can take the front of a long hold, where
        a lagging loop moves the speed faster than the hold's average (see uneven_calls)."""
        if alternation is None:
            return self._plan
        cached = self._call_plan
        if cached is not None and cached[0] is self._plan and cached[1] == alternation:
            return cached[2]
        limits, delay = self.limits, self.latency.actuation
        up = window_factor(self._loop, limits.max_accel, alternation, rising=True, delay=delay)
        down = window_factor(self._loop, limits.max_decel, alternation, rising=False, delay=delay)
        plan = self._plan
        if up > 1.0 or down > 1.0:
            derated = replace(limits, max_accel=limits.max_accel / up, max_decel=limits.max_decel / down)
            plan = StepPlan.build(derated, self._loop, self.period)
        self._call_plan = (self._plan, alternation, plan)
        return plan

    def _sync_model(self) -> bool:
        """Adopt what the learner holds now (its loop and dead time), if it changed enough and
        the moment allows: not while braking or playing a correction, where a model that moves
        under the plan would ask for more than the limits. True if the model changed.

        On a change the estimator starts afresh from the next odometry message (its state was
        built with the old model); until then the raw odometry stands in.
        """
        learner = self._learner
        if learner is None:
            return False
        offset = learner.offset
        loop = learner.loop()
        if self._in_use(loop, offset):
            return False
        if self._status.phase == Phase.CORRECT:
            return False
        if self._status.phase in _DRIVING and learner.model().score_told < _SWITCH_MOVING:
            return False  # a told model this close is not worth changing under a drive: at rest
        if self._status.phase == Phase.BRAKE:
            # Mid-braking only a model that needs more room to stop than the one in use (the
            # plan it replaces was braking too late), or one that explains this braking where
            # the one in use misses it by far (a loop that brakes far slower than it thinks).
            speed = self._status.predicted_speed
            room = StepPlan.build(self.limits, loop, self.period).braking_displacement(speed)
            if abs(room) <= 1.02 * abs(self._plan.braking_displacement(speed)):
                self._hand_over()  # judge on the newest odometry too
                miss = learner.misses(self._loop)
                if miss <= _SURPRISE_MISS or learner.misses(loop) > 0.25 * miss:
                    return False
        self._offset = offset
        if loop is not self._loop:
            self._loop = loop
            self._plan = StepPlan.build(self.limits, loop, self.period)
        if self._estimator is not None:
            self._estimator = self._new_estimator(keep_clock=True)
        return True

    def _new_learner(self, loop: SpeedLoop, latency: Latency) -> CarLearner:
        """A learner of the told car; its rate cap is the larger limit (a loop's saturation
        above it never binds, so fits that differ only there agree)."""
        rate_cap = max(self.limits.max_accel, self.limits.max_decel)
        return CarLearner(loop, latency, self.period, noise=self._noise, rate_cap=rate_cap)

    def _unsure_model(self) -> bool:
        """Is the model in use a learned one, not yet confirmed by the data?"""
        learner = self._learner
        return learner is not None and learner.active and not self.model_known and not learner.confirmed

    def _lead_loop(self) -> SpeedLoop:
        """The loop that leads a speeding-up command: the model in use, fully once the learner
        confirms it (see `CarLearner.lead_loop`)."""
        learner = self._learner
        if learner is None:
            return self._loop
        current = self._in_use(learner.loop(), learner.offset)
        return learner.lead_loop(self._loop, known=self.model_known, current=current)

    def _in_use(self, loop: SpeedLoop, offset: float) -> bool:
        """Is (loop, dead-time offset [s]) the model in use, to within what is not worth a
        switch (the same model within 0.5 %, dead times within 0.1 ms)?"""
        if loop is self._loop and offset == self._offset:
            return True
        return abs(offset - self._offset) <= 1e-4 and _close_loops(loop, self._loop)

    def _settled(self, speed: float) -> bool:
        """Nothing left to move the car: the model rolls it no further than 1 % of tolerance."""
        return abs(self._loop.propagate(speed, 0.0, _FOREVER_S)[1]) <= 0.01 * self.tolerance or abs(speed) == 0.0

    def _watch_rest(self, measured_at: float, progress: float, speed: float) -> None:
        """Feed the rest window with odometry taken while nothing drives the car."""
        resting = abs(speed) <= self.rest_speed and self._history.all_zero_since(measured_at)
        if resting:
            self._rest.add(measured_at, progress)
            self._noise.at_rest(progress, speed)
        else:
            self._rest.clear()
            self._noise.moving()

    def _refuse_future(self, stamp: float, clock: float) -> bool:
        why = (
            f"odometry stamped {stamp - clock:+.3f} s ahead of the controller's clock (bound {self.max_stamp_lead:g} s)"
        )
        self._rejected += 1
        self._note = "future-stamped odometry refused"
        if not self._future_warned:
            self._future_warned = True
            log.warning("rejected %s; further ones are refused silently", why)
        return False

    def _outvoted(self, stamp: float) -> bool:
        """Is the newest accepted stamp the wrong one? Messages refused as out of order that are
        in order among themselves outvote it after _OUTVOTE of them: accept from here on."""
        refused = self._refused
        if refused and stamp <= refused[-1]:
            refused.clear()
        refused.append(stamp)
        if len(refused) < _OUTVOTE:
            return False
        log.warning(
            "odometry stamp %.6f s was wrong: %d later messages are in order before it; accepting them",
            self._last_stamp,
            len(refused),
        )
        self._last_stamp = -math.inf
        self._estimator = self._new_estimator()
        self._rest.clear()
        return True

    def _watch_for_limit_cycle(self, velocity: float) -> None:
        """Latch the guard once the command has reversed LIMIT_CYCLE_REVERSALS times.

        Why: with a wrong latency (or speed-loop) model the deadbeat feedback overcorrects near
        the goal and never settles. A move played open loop from rest covers its distance
        whatever the dead time is (it is only shifted), so from then on the controller lets the
        car come to rest, measures, and corrects without feedback.
        """
        sign = (velocity > 0.0) - (velocity < 0.0)
        if sign and self._last_sign and sign != self._last_sign:
            self._reversals += 1
            if self._reversals >= LIMIT_CYCLE_REVERSALS and not self._cycle_guard:
                self._cycle_guard = True
                self._note = "limit cycle near the goal: correcting open loop from rest"
                log.warning("%s (the latency or speed-loop model is off)", self._note)
        if sign:
            self._last_sign = sign

    def _correct_from_rest(
        self, now: float, to_go: float, settled: bool, position: float, speed: float
    ) -> DriveCommand:
        """Under the limit-cycle guard: play the move under way, else wait for rest and plan one
        from the predicted state (position [m], speed [m/s]) when its first command takes effect."""
        if not self._playback:
            if not settled:
                return self._hold(now, Phase.SETTLE, "limit cycle: coming to rest before a correction", position, speed)
            if abs(to_go) <= self.tolerance:
                return self._hold(now, Phase.SETTLE, "at rest within tolerance, confirming", position, speed)
            self._playback.start(self._open_loop_move(to_go, speed))
            if not self._playback:
                return self._hold(now, Phase.SETTLE, "at rest, correction below resolution", position, speed)
        velocity = self._playback.pop()
        return self._send(now, velocity, Phase.CORRECT, "open-loop correction from rest", position, speed, 0.0)

    def _open_loop_move(self, distance: float, speed: float) -> Iterator[float]:
        """The guard's correction, timed as the calls come (see `_hold_time`)."""
        first = self._hold_time()
        gaps = [b - a for a, b in itertools.pairwise(self._calls)]
        holds = [first, gaps[-1]] if len(gaps) >= 4 and first == gaps[-2] else [first]
        return open_loop_steps(self._plan, self.tolerance, distance, speed, holds)

    def _measurement(self) -> tuple[float, float, float, float]:
        """(time [s], position [m], speed [m/s], position std [m]) of the newest state known,
        in the commands' time frame (the learned dead time applied).

        From the estimator, or the raw odometry (taken at face value: std 0).
        """
        if self._estimator is not None and self._estimator.initialised:
            est = self._estimator.estimate()
            return est.time, est.position, est.speed, est.position_std
        assert self._odom is not None
        odom = self._odom
        measured_at = odom.stamp - self.latency.sensor - self._offset
        return measured_at, self._measured, odom.speed / self.odometry_scale, 0.0

    def _quiet(self, speed: float) -> bool:
        return _quiet(self._loop, self.period, self.tolerance, speed, self._plan.down)

    def _reject(self, why: str) -> bool:
        self._rejected += 1
        log.warning("rejected %s", why)
        return False

    def _hold(
        self, now: float, phase: Phase, reason: str, position: float | None = None, speed: float = 0.0
    ) -> DriveCommand:
        predicted = self._measured if position is None else position
        return self._send(now, 0.0, phase, reason, predicted, speed, 0.0)

    def _send(
        self, now: float, velocity: float, phase: Phase, reason: str, position: float, speed: float, target: float
    ) -> DriveCommand:
        ceiling = max(self.limits.max_speed, abs(target))
        if self._unsure_model() and abs(velocity) > ceiling:
            # A learned model not yet confirmed may be of the wrong kind: a command it leads
            # past the speed limit with (a slow start from rest it thinks it sees) drives a car
            # of another kind past the limit. Told models, and confirmed ones, lead fully. Above
            # a limit lowered mid-drive the law's target ramps down to it at max_decel: the
            # ceiling is that target, not the new limit (a step to it braked at 15-18 m/s^2).
            velocity = math.copysign(ceiling, velocity)
        self._history.record(now + self.latency.actuation, velocity)
        self._last_effect = now + self.latency.actuation
        if self._learner is not None:
            self._unobserved.append((self._last_effect, velocity, math.nan))
        goal = self._distance if self._goal is None else self._goal
        offset = goal - self._distance  # positions are reported from where the goal was set
        believed = self._measurement()[1] if self._odom is not None else 0.0
        self._status = NavStatus(
            phase=phase,
            reason=reason,
            goal=self._distance,
            curvature=self._curvature,
            measured_position=believed - offset,
            predicted_position=position - offset,
            predicted_speed=speed,
            distance_to_go=goal - position,
            target_speed=target,
            done=self._done,
            rejected_odometry=self._rejected,
            odometry_position=self._raw,
            jumps=self._jumps,
            learned=None if self._learner is None else self._learner.model(),
        )
        return DriveCommand(velocity=velocity, curvature=self._curvature)


class _RestWindow:
    """Odometry positions taken while the car stands (nothing commanded), to say from the
    odometry itself — not the model — whether it is at the goal, and not creeping.

    Running sums since the car came to rest (O(1) a message; `BatchNavigation` keeps the same
    sums as arrays): count, and sums of t, t^2, s, s^2 and t s, with t from the first sample.
    """

    def __init__(self) -> None:
        self.clear()

    def clear(self) -> None:
        self._t0: float | None = None
        self._sums = [0.0] * 6  # n, St, Stt, Ss, Sss, Sts

    def add(self, time: float, position: float) -> None:
        if self._t0 is None:
            self._t0 = time
        t = time - self._t0
        sums = self._sums
        sums[0] += 1.0
        sums[1] += t
        sums[2] += t * t
        sums[3] += position
        sums[4] += position * position
        sums[5] += t * position

    @property
    def samples(self) -> int:
        return round(self._sums[0])

    @property
    def mean(self) -> float:
        """Mean position [m] of the window (nan while empty)."""
        n, ss = self._sums[0], self._sums[3]
        return ss / n if n else math.nan

    def decided(self, tolerance: float) -> bool:
        """Enough samples, their mean known to `tolerance` / 2: a stop or a correction can be judged."""
        return rest_mean_error(*self._sums) <= 0.5 * tolerance

    def confirms(self, goal: float, tolerance: float) -> bool:
        """At rest within `tolerance` [m] of `goal` [m]? See `rest_confirms`."""
        return rest_confirms(*self._sums, goal=goal, tolerance=tolerance)


def rest_mean_error(n: float, st: float, stt: float, ss: float, sss: float, sts: float) -> float:
    """Standard error [m] of the rest window's mean: the samples' spread, inflated for few of
    them (inf below _REST_SAMPLES)."""
    if n < _REST_SAMPLES:
        return math.inf
    mean = ss / n
    spread = math.sqrt(max(sss - n * mean * mean, 0.0) / (n - 1.0)) * (1.0 + 2.0 / math.sqrt(n))
    return spread / math.sqrt(n)


def rest_confirms(
    n: float, st: float, stt: float, ss: float, sss: float, sts: float, *, goal: float, tolerance: float
) -> bool:
    """From the running sums of positions s at times t taken at rest: at least _REST_SAMPLES of
    them, their mean within `tolerance` of `goal` and known to tolerance / 2 (the spread of the
    samples, inflated for few of them), and no creep: the fitted slope moves the car less than
    tolerance / 4 across the window, plus two standard errors of that creep (the slope's, from
    the samples' spread about the fitted line, across the window; with the mean's standard
    error instead, 2 mm odometry noise failed a car standing 1.1 mm from the goal for 7 s, a
    2.4-sigma slope of noise)."""
    error = rest_mean_error(n, st, stt, ss, sss, sts)
    mean = ss / n if n else math.nan
    if error > 0.5 * tolerance or abs(goal - mean) > tolerance:
        return False
    sxx = stt - st * st / n
    if sxx <= 0.0:
        return True
    slope = (sts - st * ss / n) / sxx
    span = 2.0 * math.sqrt(3.0 * sxx / n)  # the window's length, from the spread of its times
    return abs(slope) * span <= 0.25 * tolerance + 2.0 * creep_error(n, sxx, ss, sss, slope, span)


def creep_error(n: float, sxx: float, ss: float, sss: float, slope: float, span: float) -> float:
    """Standard error [m] of the creep a rest window's fitted slope shows across `span` [s]:
    from the spread about the line (a creep itself is no noise), inflated for few samples."""
    about_line = max(sss - ss * ss / n - slope * slope * sxx, 0.0) / max(n - 2.0, 1.0)
    return math.sqrt(about_line / sxx) * span * (1.0 + 2.0 / math.sqrt(n))


def _close_loops(a: SpeedLoop, b: SpeedLoop) -> bool:
    """Are two loops the same model within 0.5 % in every constant?"""
    if type(a) is not type(b):
        return False
    if isinstance(a, Scaled) and isinstance(b, Scaled):
        return abs(a.gain - b.gain) <= 0.001 and _close_loops(a.inner, b.inner)
    da, db = a.to_dict(), b.to_dict()
    if da.keys() != db.keys():
        return False
    for key, value in da.items():
        other = db[key]
        if isinstance(value, str) or isinstance(other, str):
            if value != other:
                return False
        elif abs(value - other) > 0.005 * max(abs(value), abs(other)):
            return False
    return True


def open_loop_move(
    plan: StepPlan, tolerance: float, distance: float, speed: float, holds: Sequence[float] = ()
) -> list[float]:
    """Commands that take the plan's speed-loop model from `speed` [m/s] over `distance` [m] to
    rest, in minimum time within the limits: the control law run on the model instead of odometry
    (the limit-cycle guard's correction; `BatchNavigation` uses it too). `holds` [s]: how long
    each command will hold, repeating (calls that alternate 30 / 20 ms); default one period."""
    return list(open_loop_steps(plan, tolerance, distance, speed, holds))


def open_loop_steps(
    plan: StepPlan, tolerance: float, distance: float, speed: float, holds: Sequence[float] = ()
) -> Iterator[float]:
    """`open_loop_move`, one command at a time: a controller called at 1 kHz plays a move of
    1200 commands, which took 30 ms to plan in one call."""
    loop, moved = plan.loop, 0.0
    for k in range(round(_LONGEST_MOVE_S / plan.period)):
        hold = holds[k % len(holds)] if holds else plan.period
        target = plan.target_speed(distance - moved, speed, snap=_SNAP * tolerance, hold=hold)
        command = loop.command_for(speed, target, hold)
        if command == 0.0 and speed == 0.0 and target == 0.0:
            return
        yield command
        speed, step = loop.propagate(speed, command, hold)
        moved += step
        if target == 0.0 and _quiet(loop, plan.period, tolerance, speed, plan.down):
            yield 0.0
            return


class _Playback:
    """The commands of the open-loop move under way, planned one ahead of the one played."""

    def __init__(self) -> None:
        self._steps: Iterator[float] = iter(())
        self._next: float | None = None

    def start(self, steps: Iterator[float]) -> None:
        self._steps = steps
        self._next = next(steps, None)

    def __bool__(self) -> bool:
        return self._next is not None

    def pop(self) -> float:
        value = self._next
        assert value is not None, "pop() on a finished move"
        self._next = next(self._steps, None)
        return value

    def clear(self) -> None:
        self.start(iter(()))


def _quiet(loop: SpeedLoop, period: float, tolerance: float, speed: float, down: float) -> bool:
    """Is `speed` so slow that commanding 0 now moves the car less than 1 % of tolerance, and
    within the deceleration limit (`down` [m/s]: the most a period may take off the speed)?

    Both what one more period would cover and what a lagging loop rolls on must be tiny;
    otherwise the control law finishes the stop (exactly, and within the limits: at a high
    control rate a stop in one period could brake harder than allowed).
    """
    negligible = 0.01 * tolerance
    if abs(speed) * period > negligible or abs(speed) > down:
        return False
    return abs(loop.propagate(speed, 0.0, _FOREVER_S)[1]) <= negligible


#: Phases whose target speed is a plan the next period continues.
_DRIVING = frozenset({Phase.ACCELERATE, Phase.CRUISE, Phase.BRAKE})


def _phase(speed: float, target: float) -> Phase:
    eps = 1e-9
    if target * speed < 0.0 or abs(target) < abs(speed) - eps:
        return Phase.BRAKE
    if abs(target) > abs(speed) + eps:
        return Phase.ACCELERATE
    return Phase.CRUISE


class Controller(Protocol):
    """What the simulator, the ROS node and the benchmarks drive: Navigation and the baselines."""

    def set_goal(self, distance: float, curvature: float = 0.0) -> None: ...

    def update_odometry(
        self, loc: Sequence[float], angle: float, vel: Sequence[float], ang_vel: float, stamp: float
    ) -> bool: ...

    def run(self, now: float) -> DriveCommand: ...

    @property
    def done(self) -> bool: ...

    @property
    def status(self) -> NavStatus: ...
