"""`f110nav ros sim`: the embedded car simulator as a ROS 2 node.

Publishes /odom (nav_msgs/Odometry, frame odom -> base_footprint) at the car's odometry rate,
the true pose (geometry_msgs/PoseStamped on /sim/true_pose, world frame) and TF; takes drive
commands in both conventions (amrl /ackermann_curvature_drive, ackermann /drive). Real time by
default; with `sim_time` it publishes /clock itself (nodes then run with use_sim_time).
"""

from __future__ import annotations

from typing import Any

from f110nav.core.navigation import DriveCommand
from f110nav.ros import configure_environment, spin_until_signalled
from f110nav.ros.cdr import encode_odometry
from f110nav.ros.convert import Stamp, seconds_to_stamp, set_yaw, steering_to_curvature
from f110nav.sim.car import CarModel, CarSimulator, OdometryMsg


def run_sim_node(
    car: CarModel, *, seed: int = 0, wheelbase: float = 0.324, sim_time: bool = False, args: list[str] | None = None
) -> None:
    """Run the simulator node until SIGINT/SIGTERM."""
    configure_environment()
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node = _make_node(car, seed, wheelbase, sim_time)
    try:
        spin_until_signalled(node, period=0.01)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def _make_node(car: CarModel, seed: int, wheelbase: float, sim_time: bool) -> Any:
    import ackermann_msgs.msg
    import amrl_msgs.msg
    import geometry_msgs.msg
    import nav_msgs.msg
    import rosgraph_msgs.msg
    import tf2_msgs.msg
    from rclpy.clock import Clock
    from rclpy.clock_type import ClockType
    from rclpy.node import Node
    from rclpy.qos import qos_profile_sensor_data

    class SimNode(Node):  # type: ignore[misc]
        def __init__(self) -> None:
            super().__init__("f110nav_sim")
            self.declare_parameter("wheelbase", wheelbase)
            self.wall = Clock(clock_type=ClockType.STEADY_TIME)
            # ROS time at simulator time 0: now for real time, 0 when we drive /clock.
            self.origin = 0.0 if sim_time else self.get_clock().now().nanoseconds * 1e-9
            self.sim_clock = 0.0
            self.sim = CarSimulator(car, seed=seed, start_time=0.0)
            self.odom_pub = self.create_publisher(nav_msgs.msg.Odometry, "/odom", qos_profile_sensor_data)
            self.pose_pub = self.create_publisher(geometry_msgs.msg.PoseStamped, "/sim/true_pose", 10)
            self.tf_pub = self.create_publisher(tf2_msgs.msg.TFMessage, "/tf", 10)
            self.clock_pub = self.create_publisher(rosgraph_msgs.msg.Clock, "/clock", 10) if sim_time else None
            self.create_subscription(
                amrl_msgs.msg.AckermannCurvatureDriveMsg, "/ackermann_curvature_drive", self._on_amrl, 10
            )
            self.create_subscription(ackermann_msgs.msg.AckermannDriveStamped, "/drive", self._on_ackermann, 10)
            self.create_timer(car.step, self._on_step, clock=self.wall)

        def now(self) -> float:
            """Simulator time [s]."""
            if sim_time:
                return self.sim_clock
            return self.get_clock().now().nanoseconds * 1e-9 - self.origin

        def _on_amrl(self, msg: Any) -> None:
            self.sim.send(DriveCommand(float(msg.velocity), float(msg.curvature)), self.now())

        def _on_ackermann(self, msg: Any) -> None:
            base = float(self.get_parameter("wheelbase").value)
            kappa = steering_to_curvature(float(msg.drive.steering_angle), base)
            self.sim.send(DriveCommand(float(msg.drive.speed), kappa), self.now())

        def _on_step(self) -> None:
            if sim_time:
                self.sim_clock += car.step
                clock = rosgraph_msgs.msg.Clock()
                seconds_to_stamp(self.sim_clock, clock.clock)
                assert self.clock_pub is not None
                self.clock_pub.publish(clock)
            now = self.now()
            self.sim.advance_to(now)
            for msg in self.sim.take_odometry(now):
                self._publish_odometry(msg)
            x, y, theta = self.sim.pose
            pose = geometry_msgs.msg.PoseStamped()
            seconds_to_stamp(now + self.origin, pose.header.stamp)
            pose.header.frame_id = "world"
            pose.pose.position.x, pose.pose.position.y = x, y
            set_yaw(pose.pose.orientation, theta)
            self.pose_pub.publish(pose)

        def _publish_odometry(self, msg: OdometryMsg) -> None:
            stamp = Stamp.of_seconds(msg.stamp + self.origin)
            self.odom_pub.publish(encode_odometry(stamp, "odom", "base_footprint", msg))  # CDR bytes: see `cdr`
            tf = geometry_msgs.msg.TransformStamped()
            tf.header.stamp.sec, tf.header.stamp.nanosec = stamp
            tf.header.frame_id, tf.child_frame_id = "odom", "base_footprint"
            tf.transform.translation.x, tf.transform.translation.y = msg.loc
            set_yaw(tf.transform.rotation, msg.angle)
            self.tf_pub.publish(tf2_msgs.msg.TFMessage(transforms=[tf]))

    return SimNode()
