"""Navigation: the callback API around the control law (odometry in, drive command out).

No clock and no I/O: time enters only through odometry `stamp` and `run(now=...)`, so the same
object runs deterministically in the simulator, on ROS and on replayed logs.
"""

from __future__ import annotations

import logging
import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from enum import StrEnum
from typing import Protocol

from f110nav.core.arc import ArcTracker
from f110nav.core.control_law import StepPlan
from f110nav.core.estimator import ArcEstimator, EstimatorConfig, Verdict
from f110nav.core.limits import Latency, MotionLimits, validate_control_rate
from f110nav.core.prediction import CommandHistory, predict
from f110nav.core.speed_loop import RateLimited, SpeedLoop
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


@dataclass(frozen=True)
class _Odometry:
    x: float
    y: float
    theta: float
    speed: float  # m/s along the body x axis
    stamp: float  # s


def validate_goal(distance: object, curvature: object, limits: MotionLimits) -> tuple[float, float]:
    """The goal as floats, or ConfigError naming `distance` or `curvature` and the range."""
    goal = require_range("distance", distance, low=-MAX_GOAL_DISTANCE_M, high=MAX_GOAL_DISTANCE_M, unit="m")
    k_max = limits.max_curvature
    kappa = require_range("curvature", curvature, low=-k_max, high=k_max, unit="1/m")
    return goal, kappa


class Navigation:
    """Drive a commanded distance along a constant-curvature arc in minimum time, and stop there.

    limits: motion limits; latency: sensor and actuation dead times; control_rate [Hz]: how
    often `run` is called. speed_loop: how the car's speed follows a command (default: the UT
    AUTOmata simulator, rate-limited at 9 m/s^2). tolerance [m]: stop error below which the
    controller is done. odom_timeout [s]: odometry older than this makes it command 0.
    rest_speed [m/s]: speeds below this count as standing still. rearm_distance [m]: once done,
    a displacement beyond this (the car was pushed) re-engages the controller.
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
        self.period = 1.0 / self.control_rate
        self._plan = StepPlan.build(limits, loop, self.period)
        self._history = CommandHistory(horizon=0.5 + latency.total + self.odom_timeout)
        self._estimator = None if estimator is None else ArcEstimator(estimator, loop)
        self._odom: _Odometry | None = None  # newest message used (accepted)
        self._last_stamp = -math.inf  # newest stamp received, for duplicate / order checks
        self._tracker: ArcTracker | None = None
        self._measured = 0.0  # m along the arc at the newest accepted odometry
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
        self._playback: deque[float] = deque()  # commands of the open-loop move under way
        self._status = NavStatus(Phase.IDLE, "no goal", 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, False, 0)

    # -- inputs ---------------------------------------------------------------------------
    def set_goal(self, distance: float, curvature: float = 0.0) -> None:
        """Drive `distance` [m] (signed; < 0 backwards) along an arc of `curvature` [1/m].

        Travel is measured from the newest odometry pose (or the first one, if none arrived
        yet) — with the estimator, from its estimate of where the car was then. Calling it
        while driving replaces the goal (a carrot).
        """
        goal, kappa = validate_goal(distance, curvature, self.limits)
        self._distance = goal
        self._curvature = kappa
        self._done = False
        self._goal = goal
        self._reversals, self._last_sign, self._cycle_guard = 0, 0, False
        self._playback.clear()
        odom = self._odom
        if odom is None:
            self._tracker = None
            return
        # New arc through the newest pose; the estimate moves along with the coordinate.
        offset = -self._measured
        self._tracker = ArcTracker(odom.x, odom.y, odom.theta, kappa)
        self._measured = 0.0
        if self._estimator is not None and self._estimator.initialised:
            self._estimator.shift(offset)
            self._goal = goal + self._estimator.estimate().position

    def update_odometry(
        self,
        loc: Sequence[float],
        angle: float,
        vel: Sequence[float],
        ang_vel: float,
        stamp: float,
    ) -> bool:
        """Take one odometry message; return False (and log why) if it was rejected.

        loc [m] and angle [rad]: pose in the odometry frame; vel [m/s]: body-frame velocity;
        ang_vel [rad/s]; stamp [s]: the message's time stamp. Rejected: non-finite, duplicated
        or out-of-order messages, and (with the estimator) outliers. An odometry jump is
        absorbed by re-anchoring the arc, and reported.
        """
        try:
            x, y = (float(c) for c in loc)
            vx = float(vel[0])
            values = (x, y, float(angle), vx, float(vel[1]), float(ang_vel), float(stamp))
        except (TypeError, ValueError, IndexError):
            return self._reject("malformed odometry (loc and vel need two numbers)")
        if not all(math.isfinite(v) for v in values):
            return self._reject(f"non-finite odometry at stamp {stamp!r}")
        t = values[-1]
        if t <= self._last_stamp:
            kind = "duplicated" if t == self._last_stamp else "out-of-order"
            return self._reject(f"{kind} odometry stamp {t:.6f} s (last {self._last_stamp:.6f} s)")
        self._last_stamp = t
        odom = _Odometry(x, y, values[2], vx, t)
        if self._tracker is None:
            self._tracker = ArcTracker(x, y, odom.theta, self._curvature)
        scale = self.odometry_scale
        progress = self._tracker.progress(x, y, commit=False) / scale
        if self._estimator is not None:
            measured_at = self._estimator.smooth_time(t) - self.latency.sensor
            verdict = self._estimator.update(measured_at, progress, vx / scale, self._history)
            if verdict is Verdict.OUTLIER:
                self._note = f"odometry outlier at {t:.3f} s rejected"
                return self._reject(f"outlier odometry at stamp {t:.6f} s (far from the prediction)")
            if verdict is Verdict.JUMP:
                progress = self._estimator.jump_position
                self._tracker = ArcTracker.through(x, y, odom.theta, self._curvature, progress * scale)
                self._jumps += 1
                self._note = f"odometry jumped by {self._estimator.jump_size:+.3f} m at {t:.3f} s; re-anchored"
                log.warning("%s", self._note)
        self._tracker.commit()
        self._odom = odom
        self._measured = progress
        return True

    # -- outputs --------------------------------------------------------------------------
    @property
    def done(self) -> bool:
        """True once the car is at rest within `tolerance` of the goal."""
        return self._done

    @property
    def status(self) -> NavStatus:
        return self._status

    @property
    def jumps(self) -> int:
        """Odometry jumps absorbed so far."""
        return self._jumps

    def run(self, now: float) -> DriveCommand:
        """The command to send at time `now` [s]; call it once per control period."""
        now = require_number("now", now, unit="s")
        odom = self._odom
        if odom is None:
            return self._hold(now, Phase.NO_ODOMETRY, "no odometry received yet")
        age = now - odom.stamp
        if age > self.odom_timeout:
            return self._hold(now, Phase.STALE, f"odometry is {age:.3f} s old (timeout {self.odom_timeout:g} s)")
        if self._goal is None:
            return self._hold(now, Phase.IDLE, "no goal")
        goal = self._goal
        measured_at, measured, measured_speed, uncertainty = self._measurement()
        position, speed = predict(
            position=measured,
            speed=measured_speed,
            measured_at=measured_at,
            until=now + self.latency.actuation,
            history=self._history,
            loop=self.speed_loop,
        )
        to_go = goal - position
        measured_error = goal - measured
        if self._done and abs(measured_error) > self.rearm_distance:
            self._done = False
        at_rest = abs(measured_speed) <= self.rest_speed and self._history.all_zero_since(measured_at)
        if self._cycle_guard:
            # Rest must hold whatever the latency model: commands zero for LATENCY_DOUBT of the
            # dead time longer; and judge where a slow loop will roll to, not where it is.
            at_rest = at_rest and self._history.all_zero_since(measured_at - LATENCY_DOUBT * self.latency.total)
            measured_error -= self.speed_loop.propagate(measured_speed, 0.0, _FOREVER_S)[1]
        sure = uncertainty <= 0.5 * self.tolerance
        if not self._done:
            self._done = at_rest and sure and abs(measured_error) <= self.tolerance
        if self._done:
            self._playback.clear()
            return self._hold(now, Phase.DONE, "at rest at the goal", position, speed)
        if self._cycle_guard:
            return self._correct_from_rest(now, goal - position, at_rest and sure, position, speed)
        stopped = abs(speed) <= self.rest_speed and self._history.all_zero_since(measured_at)
        if abs(to_go) <= self.tolerance and (stopped or self._quiet(speed)):
            return self._hold(now, Phase.SETTLE, "stopped at the goal, waiting for odometry", position, speed)
        if stopped and not sure and abs(to_go) <= self.tolerance + 3.0 * uncertainty:
            return self._hold(now, Phase.SETTLE, "at rest: averaging odometry before a correction", position, speed)
        target = self._plan.target_speed(to_go, speed, snap=0.1 * self.tolerance)
        velocity = self.speed_loop.command_for(speed, target, self.period)
        if not math.isfinite(velocity):  # defensive: never let a non-finite value reach the car
            return self._hold(now, Phase.STALE, "internal error: non-finite command", position, speed)
        self._watch_for_limit_cycle(velocity)
        phase = _phase(speed, target)
        return self._send(now, velocity, phase, self._note, position, speed, target)

    def override_sent(self, velocity: float) -> None:
        """The car was sent `velocity` [m/s] instead of the last `run` result (a safety layer,
        a joystick, or a replayed log): predict through what the car really got."""
        self._history.replace_last(require_number("velocity", velocity, unit="m/s"))

    # -- internals ------------------------------------------------------------------------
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
            self._playback.extend(self._open_loop_move(to_go, speed))
            if not self._playback:
                return self._hold(now, Phase.SETTLE, "at rest, correction below resolution", position, speed)
        velocity = self._playback.popleft()
        return self._send(now, velocity, Phase.CORRECT, "open-loop correction from rest", position, speed, 0.0)

    def _open_loop_move(self, distance: float, speed: float) -> list[float]:
        return open_loop_move(self._plan, self.tolerance, distance, speed)

    def _measurement(self) -> tuple[float, float, float, float]:
        """(time [s], position [m], speed [m/s], position std [m]) of the newest state known.

        From the estimator, or the raw odometry (taken at face value: std 0).
        """
        if self._estimator is not None and self._estimator.initialised:
            est = self._estimator.estimate()
            return est.time, est.position, est.speed, est.position_std
        assert self._odom is not None
        odom = self._odom
        return odom.stamp - self.latency.sensor, self._measured, odom.speed / self.odometry_scale, 0.0

    def _quiet(self, speed: float) -> bool:
        return _quiet(self.speed_loop, self.period, self.tolerance, speed)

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
        self._history.record(now + self.latency.actuation, velocity)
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
        )
        return DriveCommand(velocity=velocity, curvature=self._curvature)


def open_loop_move(plan: StepPlan, tolerance: float, distance: float, speed: float) -> list[float]:
    """Commands that take the plan's speed-loop model from `speed` [m/s] over `distance` [m] to
    rest, in minimum time within the limits: the control law run on the model instead of odometry
    (the limit-cycle guard's correction; `BatchNavigation` uses it too)."""
    loop, moved, commands = plan.loop, 0.0, []
    for _ in range(round(_LONGEST_MOVE_S / plan.period)):
        target = plan.target_speed(distance - moved, speed, snap=0.1 * tolerance)
        command = loop.command_for(speed, target, plan.period)
        if command == 0.0 and speed == 0.0 and target == 0.0:
            break
        commands.append(command)
        speed, step = loop.propagate(speed, command, plan.period)
        moved += step
        if target == 0.0 and _quiet(loop, plan.period, tolerance, speed):
            commands.append(0.0)
            break
    return commands


def _quiet(loop: SpeedLoop, period: float, tolerance: float, speed: float) -> bool:
    """Is `speed` so slow that commanding 0 now moves the car less than 1 % of tolerance?

    Both what one more period would cover and what a lagging loop rolls on must be tiny;
    otherwise the control law finishes the stop (exactly, and within the limits).
    """
    negligible = 0.01 * tolerance
    if abs(speed) * period > negligible:
        return False
    return abs(loop.propagate(speed, 0.0, _FOREVER_S)[1]) <= negligible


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
