"""The live view of a running ROS 2 graph (`ros nav`, `ros sim`, a real car): a listening node.

It only subscribes — /odom, /sim/true_pose, /nav/status, /nav/goal and both drive conventions
— best effort, so the nav node never waits for it, samples the fast topics on arrival (what a
page can show, at a fraction of the decoding), and asks the nav node for its limits (for the
T* profile) when it appears and whenever its parameters change. Imports rclpy lazily.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from typing import Any

from f110nav.core.limits import MotionLimits
from f110nav.errors import ConfigError
from f110nav.view.sources import Sink
from f110nav.view.timeline import StatusView, Timeline

_LIMIT_PARAMETERS = ("max_speed", "max_accel", "max_decel", "max_curvature")
#: A stamp this close to the wall clock [s] is taken as wall time (else /clock drives the graph).
_WALL_CLOCK_S = 60.0


def run_ros_view(
    sink: Sink, *, nav_node: str = "f110nav_nav", wheelbase: float = 0.324, args: list[str], stop: threading.Event
) -> None:
    """Subscribe, feeding `sink`, until `stop` is set (by the caller's signal handlers)."""
    from f110nav.ros import configure_environment, new_executor

    configure_environment()
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    try:
        node = _make_node(sink, nav_node, wheelbase)
        executor = new_executor(events=True)  # under half the CPU per message (8-9 % of one, not 17-20 %)
        executor.add_node(node)
        try:
            while not stop.is_set():
                executor.spin_once(timeout_sec=0.05)
        finally:
            executor.remove_node(node)
            node.destroy_node()
    finally:
        rclpy.try_shutdown()


#: Arrival sampling of the fast topics [s] (what the page can show; see `_Latest`).
ODOM_INTERVAL_S = 0.01
POSE_INTERVAL_S = 0.02
STATUS_INTERVAL_S = 0.01


class _Latest:
    """Handle a message at once if `interval` [s] has passed since the last one handled; else
    keep it, newest only, and handle it `interval` after that one (`tick`), so the last state is
    always shown while a 1 kHz topic is decoded at most 1/interval times a second. A state
    that lasted less than `interval` can be skipped; counters (rejected odometry, jumps) are
    cumulative and still show."""

    def __init__(self, interval: float, handle: Callable[[bytes], None]) -> None:
        self._interval = interval
        self._handle = handle
        self._last = -math.inf
        self._kept: bytes | None = None

    def offer(self, data: bytes) -> None:
        now = time.monotonic()
        if now - self._last >= self._interval:
            self._last, self._kept = now, None
            self._handle(data)
        else:
            self._kept = data

    def tick(self) -> None:
        now = time.monotonic()
        if self._kept is not None and now - self._last >= self._interval:
            data, self._kept, self._last = self._kept, None, now
            self._handle(data)


def _any(value: object) -> Any:
    """A parameter's value as whatever it is (float() then refuses what is not a number)."""
    return value


def _wall_ms(stamp: float) -> float | None:
    return stamp * 1000.0 if abs(stamp - time.time()) < _WALL_CLOCK_S else None


def _make_node(sink: Sink, nav_node: str, wheelbase: float) -> Any:
    import ackermann_msgs.msg
    import amrl_msgs.msg
    import f110nav_msgs.msg
    import nav_msgs.msg
    from geometry_msgs.msg import PoseStamped
    from rcl_interfaces.msg import ParameterEvent
    from rclpy.node import Node
    from rclpy.parameter import parameter_value_to_python
    from rclpy.parameter_client import AsyncParameterClient
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rclpy.serialization import deserialize_message

    from f110nav.ros import odometry_qos
    from f110nav.ros.cdr import CdrError, decode_amrl_drive, decode_odometry
    from f110nav.ros.convert import steering_to_curvature, yaw_of

    listen = QoSProfile(depth=50, reliability=ReliabilityPolicy.BEST_EFFORT)  # never slows a publisher
    status_type = f110nav_msgs.msg.NavStatus

    class ViewNode(Node):  # type: ignore[misc]
        def __init__(self) -> None:
            super().__init__("f110nav_view")
            self.timeline = Timeline(wall_ms=_wall_ms)
            self.params = AsyncParameterClient(self, nav_node)
            self._asking: Any = None
            self._limits_known = False
            # Fast topics are sampled on arrival (`_Latest`): a 1 kHz stream costs a decode 100 times a second.
            self.samplers = [
                _Latest(ODOM_INTERVAL_S, self._on_odom),
                _Latest(POSE_INTERVAL_S, lambda data: self._on_pose(deserialize_message(data, PoseStamped))),
                _Latest(STATUS_INTERVAL_S, lambda data: self._on_status(deserialize_message(data, status_type))),
                _Latest(STATUS_INTERVAL_S, self._on_amrl),
            ]
            odom, pose, status, amrl = (sampler.offer for sampler in self.samplers)
            self.create_subscription(nav_msgs.msg.Odometry, "/odom", odom, odometry_qos(), raw=True)
            self.create_subscription(PoseStamped, "/sim/true_pose", pose, listen, raw=True)
            self.create_subscription(status_type, "/nav/status", status, listen, raw=True)
            self.create_subscription(f110nav_msgs.msg.DriveGoal, "/nav/goal", self._on_goal, listen)
            self.create_subscription(
                amrl_msgs.msg.AckermannCurvatureDriveMsg, "/ackermann_curvature_drive", amrl, listen, raw=True
            )
            self.create_subscription(ackermann_msgs.msg.AckermannDriveStamped, "/drive", self._on_ackermann, listen)
            self.create_subscription(ParameterEvent, "/parameter_events", self._on_parameters, 10)
            self.create_timer(1.0, self._ask_limits)
            self.create_timer(POSE_INTERVAL_S, self._catch_up)

        def _catch_up(self) -> None:
            for sampler in self.samplers:
                sampler.tick()

        def _on_odom(self, data: bytes) -> None:
            try:
                _, odom = decode_odometry(data)
            except CdrError:
                return
            sink.publish(
                self.timeline.odometry(odom.stamp, *odom.loc, odom.angle, odom.vel[0], received_ms=time.time() * 1000.0)
            )

        def _on_pose(self, msg: Any) -> None:
            stamp = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
            p = msg.pose.position
            sink.publish(self.timeline.true_pose(stamp, float(p.x), float(p.y), yaw_of(msg.pose.orientation)))

        def _on_status(self, msg: Any) -> None:
            stamp = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
            sink.publish(self.timeline.status(stamp, StatusView.of_message(msg)))

        def _on_goal(self, msg: Any) -> None:
            sink.publish(self.timeline.goal(float(msg.distance), float(msg.curvature), self.timeline.last_time))

        def _on_amrl(self, data: bytes) -> None:
            try:
                stamp, velocity, curvature = decode_amrl_drive(data)
            except CdrError:
                return
            sink.publish(self.timeline.command(stamp.seconds, velocity, curvature))

        def _on_ackermann(self, msg: Any) -> None:
            stamp = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
            curvature = steering_to_curvature(float(msg.drive.steering_angle), wheelbase)
            sink.publish(self.timeline.command(stamp, float(msg.drive.speed), curvature))

        def _on_parameters(self, event: Any) -> None:
            if event.node.lstrip("/") == nav_node.lstrip("/"):
                names = {p.name for p in (*event.new_parameters, *event.changed_parameters)}
                if names & set(_LIMIT_PARAMETERS):
                    self._limits_known = False
                    self._ask_limits()

        def _ask_limits(self) -> None:
            """Once a second until known: the nav node's limits (for the T* profile)."""
            if self._limits_known or self._asking is not None or not self.params.services_are_ready():
                return
            self._asking = self.params.get_parameters(list(_LIMIT_PARAMETERS))
            self._asking.add_done_callback(self._got_limits)

        def _got_limits(self, future: Any) -> None:
            self._asking = None
            try:
                values = [float(_any(parameter_value_to_python(v))) for v in future.result().values]
                limits = MotionLimits(*values)
            except (ConfigError, TypeError, ValueError, AttributeError):
                return
            self._limits_known = True
            sink.publish(self.timeline.set_limits(limits, self.timeline.last_time))

    return ViewNode()
