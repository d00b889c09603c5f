"""`f110nav ros nav`: the navigation node — odometry in, drive commands out, on a timer.

All behaviour lives in `Navigation`; this node only converts messages, owns the ROS handles and
validates parameters (a rejected value leaves the old one in force). Time comes from the node
clock and the odometry header stamps, so `use_sim_time` works.
"""

from __future__ import annotations

import difflib
import functools
import math
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from f110nav.core.learning import LearnedModel
from f110nav.core.limits import MAX_LATENCY_S, Latency, MotionLimits
from f110nav.core.navigation import DriveCommand, Navigation, learned_fields, validate_goal
from f110nav.core.speed_loop import SpeedLoop, speed_loop_from_dict
from f110nav.cpu import pin_process
from f110nav.errors import ConfigError, require_range
from f110nav.ros import configure_environment, odometry_qos, spin_until_signalled
from f110nav.ros.cdr import CdrError, decode_odometry, encode_ackermann_drive, encode_amrl_drive
from f110nav.ros.convert import Stamp, curvature_to_steering, seconds_to_stamp, yaw_of
from f110nav.ros.sources import SourceLock, gid_text
from f110nav.sim.car import CarModel, OdometryMsg
from f110nav.sim.presets import estimator_config_for

DRIVE_CONVENTIONS = ("amrl", "ackermann")

#: Every number parameter's range (the core's, under the parameter's own name): a value of the
#: wrong type or outside it is refused naming both. (low, high, unit, low open).
_RANGES: dict[str, tuple[float, float, str, bool]] = {
    "max_speed": (0.0, math.inf, "m/s", True),
    "max_accel": (0.0, math.inf, "m/s^2", True),
    "max_decel": (0.0, math.inf, "m/s^2", True),
    "max_curvature": (0.0, math.inf, "1/m", True),
    "control_rate": (0.0, 1000.0, "Hz", True),
    "sensor_latency": (0.0, MAX_LATENCY_S, "s", False),
    "actuation_latency": (0.0, MAX_LATENCY_S, "s", False),
    "speed_loop_accel": (0.0, math.inf, "m/s^2", True),
    "tau_up": (0.0, 10.0, "s", True),
    "tau_down": (0.0, 10.0, "s", True),
    "saturation": (0.0, math.inf, "m/s^2", True),
    "max_command": (0.0, math.inf, "m/s", True),
    "odometry_scale": (0.5, 2.0, "", False),
    "tolerance": (0.0, 1.0, "m", True),
    "odom_timeout": (0.0, 10.0, "s", True),
    "wheelbase": (0.0, 10.0, "m", True),
}
#: Parameters that shape the node itself (its topics and executor): set at start-up only.
STARTUP_ONLY = ("executor", "odom_topic", "amrl_topic", "ackermann_topic", "goal_topic", "status_topic")
#: Parameters that change what the drive under way measures or learns: they take effect once
#: the car has stopped on its goal (the controller is then rebuilt, and learning restarts).
AT_REST = ("estimator", "adapt", "odometry_scale")


@dataclass(frozen=True)
class NavSettings:
    """Everything the node is configured with (each field is a ROS parameter)."""

    max_speed: float = 1.0
    max_accel: float = 4.0
    max_decel: float = 4.0
    max_curvature: float = 1.0 / 0.98  # goals beyond the car's turning limit are refused
    control_rate: float = 20.0
    sensor_latency: float = 0.0
    actuation_latency: float = 0.0
    speed_loop: str = "rate_limited"
    speed_loop_accel: float = 9.0
    tau_up: float = 0.1
    tau_down: float = 0.1
    saturation: float = 10.0
    max_command: float = 8.0
    odometry_scale: float = 1.0
    tolerance: float = 0.001
    odom_timeout: float = 0.25
    estimator: bool = True
    adapt: bool = True  # learn the car's dead time and speed loop while driving
    drive: str = "amrl"
    trigger: str = "timer"  # "timer": run at control_rate; "odometry": run on every odometry message
    executor: str = "single"  # "single": SingleThreadedExecutor; "events": EventsExecutor (lower latency)
    wheelbase: float = 0.324
    odom_topic: str = "/odom"
    amrl_topic: str = "/ackermann_curvature_drive"
    ackermann_topic: str = "/drive"
    goal_topic: str = "/nav/goal"
    status_topic: str = "/nav/status"

    @classmethod
    def from_car(cls, car: CarModel, **changes: Any) -> NavSettings:
        """What a car profile tells the node (latency, speed loop, odometry scale)."""
        loop = car.speed_loop.to_dict()
        base = cls(
            sensor_latency=car.latency.sensor,
            actuation_latency=car.latency.actuation,
            speed_loop=str(loop["model"]),
            speed_loop_accel=float(loop.get("accel", 9.0)),
            tau_up=float(loop.get("tau_up", 0.1)),
            tau_down=float(loop.get("tau_down", 0.1)),
            saturation=float(loop.get("saturation", 10.0)),
            max_command=car.max_speed,
            max_curvature=car.max_curvature,
            odometry_scale=1.0 + car.odometry.scale_error,
        )
        return replace(base, **changes)

    def changed(self, values: dict[str, Any]) -> NavSettings:
        """These settings with `values` (parameter name -> value) checked and applied: a number
        of the wrong type or out of range, a flag that is not true/false, a name that is not a
        string, each a ConfigError naming the parameter and what it allows."""
        out: dict[str, Any] = {}
        for name, value in values.items():
            current = getattr(self, name)
            if name in _RANGES:
                low, high, unit, low_open = _RANGES[name]
                out[name] = require_range(name, value, low=low, high=high, low_open=low_open, unit=unit)
            elif isinstance(current, bool):
                if not isinstance(value, bool):
                    raise ConfigError(name, "true or false", value)
                out[name] = value
            elif not isinstance(value, str):
                raise ConfigError(name, "a string", value)
            else:
                out[name] = value
        return replace(self, **out)

    def limits(self) -> MotionLimits:
        return MotionLimits(self.max_speed, self.max_accel, self.max_decel, self.max_curvature)

    def latency(self) -> Latency:
        return Latency(self.sensor_latency, self.actuation_latency)

    def speed_loop_model(self) -> SpeedLoop:
        """The speed loop these settings describe (ConfigError naming the bad field)."""
        params: dict[str, object] = {"model": self.speed_loop, "max_command": self.max_command}
        if self.speed_loop == "rate_limited":
            params["accel"] = self.speed_loop_accel
        elif self.speed_loop == "first_order":
            params.update(tau_up=self.tau_up, tau_down=self.tau_down, saturation=self.saturation)
        return speed_loop_from_dict(params)

    def build(self, car: CarModel | None = None) -> Navigation:
        """A Navigation for these settings, or ConfigError naming the bad field."""
        self.changed({name: getattr(self, name) for name in vars(self)})  # every type and range
        if self.drive not in DRIVE_CONVENTIONS:
            raise ConfigError("drive", "one of " + ", ".join(DRIVE_CONVENTIONS), self.drive)
        if self.trigger not in ("timer", "odometry"):
            raise ConfigError("trigger", "timer or odometry", self.trigger)
        if self.executor not in ("single", "events"):
            raise ConfigError("executor", "single or events", self.executor)
        for topic in STARTUP_ONLY[1:]:
            if not getattr(self, topic).startswith("/") or len(getattr(self, topic)) < 2:
                raise ConfigError(topic, "an absolute topic name (/name)", getattr(self, topic))
        estimator = estimator_config_for(car) if (car is not None and self.estimator) else None
        if self.estimator and estimator is None:
            from f110nav.core.estimator import EstimatorConfig

            estimator = EstimatorConfig()
        return Navigation(
            limits=self.limits(),
            latency=self.latency(),
            control_rate=self.control_rate,
            speed_loop=self.speed_loop_model(),
            estimator=estimator,
            odometry_scale=self.odometry_scale,
            tolerance=self.tolerance,
            odom_timeout=self.odom_timeout,
            adapt=self.adapt,
        )

    def reconfigure(self, nav: Navigation) -> None:
        """Carry these settings' live part (limits, latency, rate, speed loop, tolerance,
        timeout) into `nav` mid-drive, keeping its goal and progress (see Navigation.reconfigure)."""
        nav.reconfigure(
            limits=self.limits(), latency=self.latency(), control_rate=self.control_rate,
            speed_loop=self.speed_loop_model(), tolerance=self.tolerance, odom_timeout=self.odom_timeout,
        )  # fmt: skip


def run_nav_node(
    settings: NavSettings,
    *,
    goal: tuple[float, float] | None = None,
    car: CarModel | None = None,
    args: list[str] | None = None,
    record: str | None = None,
    maneuver: tuple[Any, Any] | None = None,
    cpu: int | None = None,
    learned: str | None = None,
) -> None:
    """Run the node until SIGINT/SIGTERM; publish a zero command before exiting.

    `record`: also write an MCAP log of odometry, commands and status. `maneuver`: (times [s],
    speeds [m/s]) sent open loop from the first odometry on, instead of the controller (the
    identification manoeuvre); 0 after its end. `cpu`: pin the process to this CPU before DDS
    starts, so its threads too share one cache (benchmarks/ros_latency.py: p99 about half).
    On exit the node prints what it learned of the car; `learned`: also write it there as a car
    profile (.toml).
    """
    configure_environment()
    if cpu is not None:
        pin_process(cpu)
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    recorder = None
    if record:
        from f110nav.logs.recorder import DriveRecorder
        from f110nav.logs.settings import DriveSettings

        told = CarModel() if car is None else car
        drive_settings = DriveSettings(
            source="ros nav",
            controller="manoeuvre" if maneuver is not None else ("f110nav" if settings.estimator else "f110nav-raw"),
            car=told,
            control_rate=settings.control_rate,
            limits=MotionLimits(settings.max_speed, settings.max_accel, settings.max_decel, settings.max_curvature),
            latency=Latency(settings.sensor_latency, settings.actuation_latency),
            goal=goal,
            adapt=settings.adapt,
        )
        recorder = DriveRecorder(record, epoch=0.0, metadata=drive_settings.to_metadata())
    try:
        node = _make_node(settings, goal, car, recorder, maneuver)
    except BaseException:
        rclpy.try_shutdown()
        if recorder is not None:
            recorder.close()
        raise
    try:
        spin_until_signalled(node, events=settings.executor == "events")
    finally:
        node.stop()  # the timer first, then a zero command: the last word, whatever was running
        model = node.nav.learned
        node.destroy_node()
        rclpy.try_shutdown()
        if recorder is not None:
            recorder.close()
        _report_learned(model, car, learned)


def _make_node(
    settings: NavSettings,
    goal: tuple[float, float] | None,
    car: CarModel | None,
    recorder: Any = None,
    maneuver: tuple[Any, Any] | None = None,
) -> Any:
    import ackermann_msgs.msg
    import amrl_msgs.msg
    import f110nav_msgs.msg
    import nav_msgs.msg
    from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
    from rclpy.clock import ROSClock
    from rclpy.duration import Duration
    from rclpy.node import Node
    from rclpy.serialization import deserialize_message
    from rclpy.subscription import Subscription

    # Which publisher sent a message: rclpy >= Iron hands it to two-argument callbacks.
    with_info = hasattr(Subscription, "CallbackType")

    class NavNode(Node):  # type: ignore[misc]
        def __init__(self) -> None:
            super().__init__("f110nav_nav")
            # Typed by the node, not by rclpy: a wrong type is refused naming the parameter and
            # its range (rclpy's own refusal names neither), and 2 is as good as 2.0.
            anything = ParameterDescriptor(dynamic_typing=True)
            known = set(vars(settings)) | {"use_sim_time", "start_type_description_service"}
            unknown = sorted(set(getattr(self, "_parameter_overrides", {})) - known)
            if unknown:  # a typo in -p name:=value would otherwise be ignored
                suggestion = difflib.get_close_matches(unknown[0], sorted(known), n=1)
                hint = f" (did you mean {suggestion[0]}?)" if suggestion else ""
                value = self._parameter_overrides[unknown[0]].value
                raise ConfigError(unknown[0], f"one the node declares{hint}", value)
            for name, value in vars(settings).items():
                self.declare_parameter(name, value, anything)
            values = {name: self.get_parameter(name).value for name in vars(settings)}
            self.settings = settings.changed(values)
            self.nav = self.settings.build(car)
            self._goal = goal
            self._stopping = False
            self._rebuild_at_rest = False
            self._stale_warned = False
            s = self.settings
            self.amrl_pub = self.create_publisher(amrl_msgs.msg.AckermannCurvatureDriveMsg, s.amrl_topic, 10)
            self.ackermann_pub = self.create_publisher(ackermann_msgs.msg.AckermannDriveStamped, s.ackermann_topic, 10)
            self.status_pub = self.create_publisher(f110nav_msgs.msg.NavStatus, s.status_topic, 10)
            self.odom_lock = SourceLock(s.odom_topic, lambda gid: self._publisher_name(s.odom_topic, gid))
            self.goal_lock = SourceLock(s.goal_topic, lambda gid: self._publisher_name(s.goal_topic, gid))
            if with_info:
                self.create_subscription(nav_msgs.msg.Odometry, s.odom_topic, self._on_odom, odometry_qos(), raw=True)
                self.create_subscription(f110nav_msgs.msg.DriveGoal, s.goal_topic, self._on_goal, 10)
            else:
                self.create_subscription(
                    nav_msgs.msg.Odometry, s.odom_topic, lambda data: self._on_odom(data, None), odometry_qos(),
                    raw=True,
                )  # fmt: skip
                self.create_subscription(
                    f110nav_msgs.msg.DriveGoal, s.goal_topic, lambda msg: self._on_goal(msg, None), 10
                )
            self.add_on_set_parameters_callback(self._on_parameters)
            self.timer = self.create_timer(1.0 / s.control_rate, self._on_timer)
            self.create_timer(1.0, self._check_sources)
            self._odometry_arrived = -math.inf  # node time [s] of the newest odometry message
            self._pending_goal = goal is not None
            self._maneuver_start: float | None = None
            self._unlogged: list[OdometryMsg | tuple[float, float]] = []  # odometry and goals, in order

        # -- parameters ---------------------------------------------------------------------
        def _on_parameters(self, params: list[Any]) -> Any:
            """Check a change whole, then apply it without losing the drive under way."""
            changes = {p.name: p.value for p in params if p.name in vars(self.settings)}
            try:
                candidate = self.settings.changed(changes)
                if candidate == self.settings:
                    return SetParametersResult(successful=True)  # the values in force: nothing to do
                for name in STARTUP_ONLY:
                    if getattr(candidate, name) != getattr(self.settings, name):
                        allowed = f"set at start-up only (restart the node with --ros-args -p {name}:=...)"
                        raise ConfigError(name, allowed, getattr(candidate, name))
                candidate.build(car)  # the whole combination, as a new controller would check it
                candidate.reconfigure(self.nav)
            except ConfigError as error:
                reason = str(error)
                self.get_logger().warning(f"parameter rejected: {reason}")
                return SetParametersResult(successful=False, reason=reason)
            if candidate.control_rate != self.settings.control_rate:
                self.timer.cancel()
                self.timer = self.create_timer(1.0 / candidate.control_rate, self._on_timer)
            if any(getattr(candidate, name) != getattr(self.settings, name) for name in AT_REST):
                self._rebuild_at_rest = True
                if self._driving():
                    self.get_logger().info("estimator / adapt / odometry_scale take effect once the car stops")
            self.settings = candidate
            self._rebuild_if_resting()
            return SetParametersResult(successful=True)

        def _driving(self) -> bool:
            return self.nav.status.phase.value not in ("idle", "done")

        def _rebuild_if_resting(self) -> None:
            """Apply an estimator / adapt / odometry_scale change once no drive is under way."""
            if self._rebuild_at_rest and not self._driving():
                self.nav = self.settings.build(car)
                self._rebuild_at_rest = False

        # -- inputs -------------------------------------------------------------------------
        def _on_odom(self, data: bytes, info: Any) -> None:
            """Odometry as serialized bytes: decoded with `cdr`, the slow rclpy path only as fallback."""
            if not self.odom_lock.accept(_gid(info)) or self._stopping:
                return
            try:
                stamp, odom = decode_odometry(data)
            except CdrError:
                try:
                    stamp, odom = _odometry_of_message(deserialize_message(data, nav_msgs.msg.Odometry))
                except Exception as error:
                    self.get_logger().warning(f"odometry message dropped: {error}", throttle_duration_sec=1.0)
                    return
            self._odometry_arrived = self._now()
            self.nav.update_odometry(
                odom.loc, odom.angle, odom.vel, odom.ang_vel, odom.stamp, received=self._odometry_arrived
            )
            if recorder is not None:
                self._unlogged.append(odom)
            if maneuver is not None and self._maneuver_start is None:
                self._maneuver_start = self._odometry_arrived
            if self._pending_goal and self._goal is not None:
                self._set_goal(self._goal)
            if self.settings.trigger == "odometry":
                # The command answers this message: its header carries the odometry stamp.
                self._control(self._odometry_arrived, answering=stamp)
            if recorder is not None:
                self._log_inputs()

        def _on_goal(self, msg: Any, info: Any) -> None:
            gid = _gid(info)
            if gid is not None and self.goal_lock.source not in (None, gid):
                # The first goal publisher may have left since (a `f110nav ros goal` that ended).
                self.goal_lock.release_if_gone(self._publisher_gids(self.settings.goal_topic), busy=False)
            if not self.goal_lock.accept(gid):
                self._name_ignored()
                return
            if self._stopping:
                return
            try:
                validate_goal(msg.distance, msg.curvature, self.nav.limits)
            except ConfigError as error:
                self.get_logger().warning(f"goal rejected: {error}")
                return
            self._set_goal((float(msg.distance), float(msg.curvature)))
            if recorder is not None:
                self._log_inputs()

        def _set_goal(self, goal: tuple[float, float]) -> None:
            self._goal = goal
            self.nav.set_goal(*goal)
            self._pending_goal = False
            if recorder is not None:
                self._unlogged.append(goal)

        def _check_sources(self) -> None:
            """Once a second: a source that left the graph is let go of when no goal is under way."""
            present = self._publisher_gids(self.settings.odom_topic)
            message = self.odom_lock.release_if_gone(present, busy=self._driving())
            if message:
                self.get_logger().warning(message)
            self._name_ignored()
            self._rebuild_if_resting()

        def _name_ignored(self) -> None:
            """Warn once about each publisher ignored, as soon as discovery has its node's name."""
            for lock in (self.odom_lock, self.goal_lock):
                for line in lock.warnings(known=functools.partial(self._named, lock.topic)):
                    self.get_logger().warning(line)

        def _named(self, topic: str, gid: bytes) -> bool:
            """Does discovery know the node of publisher `gid` yet?"""
            return self._publisher_name(topic, gid).startswith("node ")

        def _publisher_gids(self, topic: str) -> set[bytes]:
            return {bytes(info.endpoint_gid[:16]) for info in self.get_publishers_info_by_topic(topic)}

        def _publisher_name(self, topic: str, gid: bytes) -> str:
            for info in self.get_publishers_info_by_topic(topic):
                if bytes(info.endpoint_gid[:16]) == gid and not info.node_name.startswith("_NODE_NAME_UNKNOWN"):
                    return f"node {info.node_namespace.rstrip('/')}/{info.node_name}, gid {gid_text(gid)}"
            return f"gid {gid_text(gid)}"

        def _log_inputs(self) -> None:
            """Record the odometry and goals the controller got since the last record, in order."""
            for item in self._unlogged:
                if isinstance(item, OdometryMsg):
                    recorder.odometry(item)
                else:
                    recorder.goal(*item)
            self._unlogged.clear()

        # -- control ------------------------------------------------------------------------
        def _on_timer(self) -> None:
            """The control step (trigger=timer); with trigger=odometry the watchdog: once odometry
            has stopped for longer than odom_timeout, Navigation commands the safe stop."""
            now = self._now()
            if self.settings.trigger == "odometry" and now - self._odometry_arrived <= self.settings.odom_timeout:
                return
            self._control(now, answering=None)

        def _now(self) -> float:
            """Node time [s]: the system clock (what ROS time is) unless /clock drives it."""
            clock = self.get_clock()
            if isinstance(clock, ROSClock) and clock.ros_time_is_active:
                return float(clock.now().nanoseconds) * 1e-9
            return time.time()

        def _control(self, now: float, answering: Stamp | None) -> None:
            """One control step at node time `now` [s]; `answering`: the odometry stamp it answers
            (trigger=odometry). The command goes out first: status, warnings and the log after it.
            """
            if self._stopping:
                return
            cmd = self.nav.run(now=now, learn=False)
            if maneuver is not None:
                cmd = DriveCommand(self._maneuver_speed(now), 0.0)
                self.nav.override_sent(cmd.velocity)
            self.publish(cmd.velocity, cmd.curvature, Stamp.of_seconds(now) if answering is None else answering)
            status = self.nav.status
            stale = status.phase.value in ("stale", "no_odometry") and self._goal is not None
            if stale and not self._stale_warned:
                self.get_logger().warning(f"commanding 0: {status.reason}")  # once, until odometry is back
            elif not stale and self._stale_warned:
                self.get_logger().info("odometry is fresh again")
            self._stale_warned = stale
            if recorder is not None:
                self._log_inputs()  # what the controller got before this command, then the command
                recorder.command(now, cmd)
                recorder.status(now, status, cmd)
            out = f110nav_msgs.msg.NavStatus()
            seconds_to_stamp(now, out.header.stamp)
            out.phase, out.reason = status.phase.value, status.reason
            out.goal, out.curvature = status.goal, status.curvature
            out.measured_position, out.predicted_position = status.measured_position, status.predicted_position
            out.predicted_speed, out.distance_to_go = status.predicted_speed, status.distance_to_go
            out.command_velocity, out.done = cmd.velocity, status.done
            out.rejected_odometry = status.rejected_odometry
            for name, value in learned_fields(status).items():
                setattr(out, name, value)
            self.status_pub.publish(out)
            self.nav.learn()  # after the command is out: a slice of fitting the car's model

        def _maneuver_speed(self, now: float) -> float:
            assert maneuver is not None
            if self._maneuver_start is None:
                return 0.0
            times, speeds = maneuver
            i = int(np.searchsorted(times, now - self._maneuver_start, side="right")) - 1
            return 0.0 if i < 0 or i >= len(speeds) - 1 else float(speeds[i])

        def publish(self, velocity: float, curvature: float, stamp: Stamp) -> None:
            """One drive command in the configured convention, as CDR bytes (see `cdr`)."""
            if self.settings.drive == "amrl":
                self.amrl_pub.publish(encode_amrl_drive(stamp, "base_link", velocity, curvature))
            else:
                steering = curvature_to_steering(curvature, self.settings.wheelbase)
                self.ackermann_pub.publish(encode_ackermann_drive(stamp, "base_link", velocity, steering))

        def stop(self) -> None:
            """The shutdown: no control step runs after this (timer cancelled, callbacks refused),
            then a zero command is published and waited for until the car's reader has it."""
            self._stopping = True
            self.timer.cancel()
            self.publish(0.0, self.nav.status.curvature, Stamp.of_seconds(self._now()))
            publisher = self.amrl_pub if self.settings.drive == "amrl" else self.ackermann_pub
            publisher.wait_for_all_acked(Duration(seconds=0.5))  # reliable: delivered, or 0.5 s

    return NavNode()


def _gid(info: Any) -> bytes | None:
    """The publisher id of a received message (its first 16 bytes, as the graph lists it)."""
    if not info:
        return None
    gid = info.get("publisher_gid")
    return None if not gid else bytes(gid["data"])[:16]


def _report_learned(model: LearnedModel | None, car: CarModel | None, path: str | None) -> None:
    """Print what was learned of the car; with `path`, write it there as a car profile."""
    if model is None or not model.samples:
        return  # nothing was learned: nothing to say
    print(model.describe(), flush=True)
    if path is not None and model.samples:
        from f110nav.sim.presets import car_to_toml, learned_car

        profile = learned_car(car if car is not None else CarModel(), model)
        Path(path).write_text(car_to_toml(profile, description=model.describe()), encoding="utf-8")
        print(f"learned car profile written to {path}", flush=True)


def _odometry_of_message(msg: Any) -> tuple[Stamp, OdometryMsg]:
    """A deserialized nav_msgs/Odometry -> (stamp, OdometryMsg): for encodings `cdr` does not read."""
    p, t = msg.pose.pose, msg.twist.twist
    stamp = Stamp(int(msg.header.stamp.sec), int(msg.header.stamp.nanosec))
    odom = OdometryMsg(
        (p.position.x, p.position.y), yaw_of(p.orientation), (t.linear.x, t.linear.y), t.angular.z, stamp.seconds
    )
    return stamp, odom
