"""`f110nav ros nav`: the navigation node — odometry in, drive commands out, on a timer.

All behaviour lives in `Navigation`; this node only converts messages, owns the ROS handles and
validates parameters (a rejected value leaves the old one in force). Time comes from the node
clock and the odometry header stamps, so `use_sim_time` works.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from f110nav.core.learning import LearnedModel
from f110nav.core.limits import Latency, MotionLimits
from f110nav.core.navigation import DriveCommand, Navigation, learned_fields, validate_goal
from f110nav.core.speed_loop import speed_loop_from_dict
from f110nav.errors import ConfigError, require_range
from f110nav.ros import configure_environment, odometry_qos, spin_until_signalled
from f110nav.ros.cdr import CdrError, decode_odometry, encode_ackermann_drive, encode_amrl_drive
from f110nav.ros.convert import Stamp, curvature_to_steering, seconds_to_stamp, yaw_of
from f110nav.sim.car import CarModel, OdometryMsg
from f110nav.sim.presets import estimator_config_for

DRIVE_CONVENTIONS = ("amrl", "ackermann")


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

    def build(self, car: CarModel | None = None) -> Navigation:
        """A Navigation for these settings, or ConfigError naming the bad field."""
        if self.drive not in DRIVE_CONVENTIONS:
            raise ConfigError("drive", "one of " + ", ".join(DRIVE_CONVENTIONS), self.drive)
        if self.trigger not in ("timer", "odometry"):
            raise ConfigError("trigger", "timer or odometry", self.trigger)
        if self.executor not in ("single", "events"):
            raise ConfigError("executor", "single or events", self.executor)
        require_range("wheelbase", self.wheelbase, low=0.0, high=10.0, low_open=True, unit="m")
        for topic in ("odom_topic", "amrl_topic", "ackermann_topic", "goal_topic", "status_topic"):
            if not getattr(self, topic):
                raise ConfigError(topic, "a non-empty topic name", getattr(self, topic))
        params: dict[str, object] = {"model": self.speed_loop, "max_command": self.max_command}
        if self.speed_loop == "rate_limited":
            params["accel"] = self.speed_loop_accel
        elif self.speed_loop == "first_order":
            params.update(tau_up=self.tau_up, tau_down=self.tau_down, saturation=self.saturation)
        loop = speed_loop_from_dict(params)
        estimator = estimator_config_for(car) if (car is not None and self.estimator) else None
        if self.estimator and estimator is None:
            from f110nav.core.estimator import EstimatorConfig

            estimator = EstimatorConfig()
        return Navigation(
            limits=MotionLimits(self.max_speed, self.max_accel, self.max_decel, self.max_curvature),
            latency=Latency(self.sensor_latency, self.actuation_latency),
            control_rate=self.control_rate,
            speed_loop=loop,
            estimator=estimator,
            odometry_scale=self.odometry_scale,
            tolerance=self.tolerance,
            odom_timeout=self.odom_timeout,
            adapt=self.adapt,
        )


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
        _pin_process(cpu)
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
    node = _make_node(settings, goal, car, recorder, maneuver)
    try:
        spin_until_signalled(node, events=settings.executor == "events")
    finally:
        node.publish_zero()
        rclpy.spin_once(node, timeout_sec=0.05)  # let DDS send it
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
    from rcl_interfaces.msg import SetParametersResult
    from rclpy.clock import ROSClock
    from rclpy.node import Node
    from rclpy.serialization import deserialize_message

    class NavNode(Node):  # type: ignore[misc]
        def __init__(self) -> None:
            super().__init__("f110nav_nav")
            self.settings = settings
            for name, value in vars(settings).items():
                self.declare_parameter(name, value)
            self.settings = self._read_parameters(settings)
            self.nav = self.settings.build(car)
            self._goal = goal
            self._warned_stale = -math.inf
            s = self.settings
            self.amrl_pub = self.create_publisher(amrl_msgs.msg.AckermannCurvatureDriveMsg, s.amrl_topic, 10)
            self.ackermann_pub = self.create_publisher(ackermann_msgs.msg.AckermannDriveStamped, s.ackermann_topic, 10)
            self.status_pub = self.create_publisher(f110nav_msgs.msg.NavStatus, s.status_topic, 10)
            self.create_subscription(nav_msgs.msg.Odometry, s.odom_topic, self._on_odom, odometry_qos(), raw=True)
            self.create_subscription(f110nav_msgs.msg.DriveGoal, s.goal_topic, self._on_goal, 10)
            self.add_on_set_parameters_callback(self._on_parameters)
            self.timer = self.create_timer(1.0 / s.control_rate, self._on_timer)
            self._odometry_arrived = -math.inf  # node time [s] of the newest odometry message
            self._pending_goal = goal is not None
            self._maneuver_start: float | None = None
            self._unlogged: list[OdometryMsg | tuple[float, float]] = []  # odometry and goals, in order

        def _log_inputs(self) -> None:
            """Record the odometry and goals the controller got since the last record, in order."""
            for item in self._unlogged:
                if isinstance(item, OdometryMsg):
                    recorder.odometry(item)
                else:
                    recorder.goal(*item)
            self._unlogged.clear()

        def _read_parameters(self, base: NavSettings) -> NavSettings:
            values = {name: self.get_parameter(name).value for name in vars(base)}
            return replace(base, **values)

        def _on_parameters(self, params: list[Any]) -> Any:
            changes = {p.name: p.value for p in params if p.name in vars(self.settings)}
            try:
                candidate = replace(self.settings, **changes)
                nav = candidate.build(car)
            except (ConfigError, TypeError) as error:
                reason = str(error)
                self.get_logger().warning(f"parameter rejected: {reason}")
                return SetParametersResult(successful=False, reason=reason)
            if candidate.control_rate != self.settings.control_rate:
                self.timer.cancel()
                self.timer = self.create_timer(1.0 / candidate.control_rate, self._on_timer)
            self.settings = candidate
            status = self.nav.status
            self.nav = nav
            if status.phase.value not in ("idle", "done"):
                self._goal = (status.distance_to_go, status.curvature)
                self._pending_goal = True
            return SetParametersResult(successful=True)

        def _on_odom(self, data: bytes) -> None:
            """Odometry as serialized bytes: decoded with `cdr`, the slow rclpy path only as fallback."""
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

        def _on_goal(self, msg: Any) -> None:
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
            cmd = self.nav.run(now=now, learn=False)
            if maneuver is not None:
                cmd = DriveCommand(self._maneuver_speed(now), 0.0)
                self.nav.override_sent(cmd.velocity)
            self.publish(cmd.velocity, cmd.curvature, Stamp.of_seconds(now) if answering is None else answering)
            status = self.nav.status
            if status.phase.value == "stale" and now - self._warned_stale > 1.0:
                self._warned_stale = now
                self.get_logger().warning(f"commanding 0: {status.reason}")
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

        def publish_zero(self) -> None:
            self.publish(0.0, self.nav.status.curvature, Stamp.of_seconds(self._now()))

    return NavNode()


def _report_learned(model: LearnedModel | None, car: CarModel | None, path: str | None) -> None:
    """Print what was learned of the car; with `path`, write it there as a car profile."""
    if model is None:
        return
    print(model.describe(), flush=True)
    if path is not None and model.samples:
        from f110nav.sim.presets import car_to_toml, learned_car

        profile = learned_car(car if car is not None else CarModel(), model)
        Path(path).write_text(car_to_toml(profile, description=model.describe()), encoding="utf-8")
        print(f"learned car profile written to {path}", flush=True)


def _pin_process(cpu: int) -> None:
    """Every thread of this process (numpy's included) and all it starts later onto `cpu`."""
    tasks = Path("/proc/self/task")
    for task in tasks.iterdir() if tasks.is_dir() else [Path("0")]:
        os.sched_setaffinity(int(task.name), {cpu})


def _odometry_of_message(msg: Any) -> tuple[Stamp, OdometryMsg]:
    """A deserialized nav_msgs/Odometry -> (stamp, OdometryMsg): for encodings `cdr` does not read."""
    p, t = msg.pose.pose, msg.twist.twist
    stamp = Stamp(int(msg.header.stamp.sec), int(msg.header.stamp.nanosec))
    odom = OdometryMsg(
        (p.position.x, p.position.y), yaw_of(p.orientation), (t.linear.x, t.linear.y), t.angular.z, stamp.seconds
    )
    return stamp, odom
