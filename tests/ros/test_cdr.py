"""The control path's CDR codec agrees with rclpy's own serializer, field by field."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

pytest.importorskip("rclpy", reason="ROS 2 not installed: scripts/test.sh installs it (CI always has it)")
pytest.importorskip("amrl_msgs.msg", reason="interfaces not built: scripts/test.sh runs `f110nav ros build-interfaces`")

import ackermann_msgs.msg
import amrl_msgs.msg
from nav_msgs.msg import Odometry
from rclpy.serialization import deserialize_message, serialize_message

from f110nav.ros.cdr import (
    CdrError,
    decode_amrl_drive,
    decode_odometry,
    encode_ackermann_drive,
    encode_amrl_drive,
    encode_odometry,
)
from f110nav.ros.convert import Stamp
from f110nav.sim.car import OdometryMsg

values = st.floats(-1e6, 1e6, allow_nan=False)
f32 = st.floats(-100.0, 100.0, allow_nan=False, width=32)
frames = st.text(st.characters(min_codepoint=97, max_codepoint=122), max_size=19)  # every alignment
stamps = st.builds(Stamp, st.integers(-(2**31), 2**31 - 1), st.integers(0, 999_999_999))
angles = st.floats(-3.1, 3.1)


@given(stamps, frames, frames, values, values, angles, values, values, values, st.lists(values, min_size=2, max_size=2))
def test_decoding_reads_what_rclpy_wrote(
    stamp: Stamp,
    frame: str,
    child: str,
    x: float,
    y: float,
    yaw: float,
    vx: float,
    vy: float,
    wz: float,
    covariance: list[float],
) -> None:
    msg = Odometry()
    msg.header.stamp.sec, msg.header.stamp.nanosec = stamp
    msg.header.frame_id, msg.child_frame_id = frame, child
    msg.pose.pose.position.x, msg.pose.pose.position.y, msg.pose.pose.position.z = x, y, 7.0
    msg.pose.pose.orientation.z, msg.pose.pose.orientation.w = math.sin(yaw / 2), math.cos(yaw / 2)
    msg.twist.twist.linear.x, msg.twist.twist.linear.y, msg.twist.twist.linear.z = vx, vy, 5.0
    msg.twist.twist.angular.x, msg.twist.twist.angular.z = 3.0, wz
    msg.pose.covariance[0], msg.twist.covariance[35] = covariance
    got_stamp, got = decode_odometry(serialize_message(msg))
    assert got_stamp == stamp
    assert got.stamp == pytest.approx(stamp.sec + 1e-9 * stamp.nanosec, abs=1e-6)
    assert got.loc == (x, y) and got.vel == (vx, vy) and got.ang_vel == wz
    assert got.angle == pytest.approx(yaw, abs=1e-12)


@given(stamps, frames, values, values, angles, values, values, values)
def test_the_nodes_fallback_for_other_encodings_reads_the_same_fields(
    stamp: Stamp, frame: str, x: float, y: float, yaw: float, vx: float, vy: float, wz: float
) -> None:
    """The nav node hands bytes `cdr` refuses to rclpy, then reads the typed message: same result."""
    from f110nav.ros.nav_node import _odometry_of_message

    data = encode_odometry(stamp, frame, "base_footprint", OdometryMsg((x, y), yaw, (vx, vy), wz, 0.0))
    fast_stamp, fast = decode_odometry(data)
    slow_stamp, slow = _odometry_of_message(deserialize_message(data, Odometry))
    assert fast_stamp == slow_stamp == stamp
    assert (slow.loc, slow.vel, slow.ang_vel, slow.stamp) == (fast.loc, fast.vel, fast.ang_vel, fast.stamp)
    assert slow.angle == pytest.approx(fast.angle, abs=1e-12)


@given(stamps, frames, frames, values, values, angles, values, values, values)
def test_rclpy_reads_the_odometry_we_write(
    stamp: Stamp, frame: str, child: str, x: float, y: float, yaw: float, vx: float, vy: float, wz: float
) -> None:
    data = encode_odometry(stamp, frame, child, OdometryMsg((x, y), yaw, (vx, vy), wz, 0.0))
    msg = deserialize_message(data, Odometry)
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == stamp
    assert (msg.header.frame_id, msg.child_frame_id) == (frame, child)
    assert (msg.pose.pose.position.x, msg.pose.pose.position.y, msg.pose.pose.position.z) == (x, y, 0.0)
    assert 2 * math.atan2(msg.pose.pose.orientation.z, msg.pose.pose.orientation.w) == pytest.approx(yaw, abs=1e-12)
    assert (msg.twist.twist.linear.x, msg.twist.twist.linear.y, msg.twist.twist.angular.z) == (vx, vy, wz)
    assert decode_odometry(data)[1].loc == (x, y)


@given(stamps, frames, f32, f32)
def test_rclpy_reads_the_commands_we_write(stamp: Stamp, frame: str, speed: float, curvature: float) -> None:
    amrl_type = amrl_msgs.msg.AckermannCurvatureDriveMsg
    amrl = deserialize_message(encode_amrl_drive(stamp, frame, speed, curvature), amrl_type)
    assert (amrl.header.stamp.sec, amrl.header.stamp.nanosec, amrl.header.frame_id) == (*stamp, frame)
    assert (amrl.velocity, amrl.curvature) == (speed, curvature)
    assert decode_amrl_drive(serialize_message(amrl)) == (stamp, speed, curvature)
    stamped = deserialize_message(
        encode_ackermann_drive(stamp, frame, speed, curvature), ackermann_msgs.msg.AckermannDriveStamped
    )
    assert (stamped.header.stamp.sec, stamped.header.stamp.nanosec, stamped.header.frame_id) == (*stamp, frame)
    assert (stamped.drive.speed, stamped.drive.steering_angle) == (speed, curvature)
    assert stamped.drive.steering_angle_velocity == stamped.drive.acceleration == stamped.drive.jerk == 0.0
    # As long as what rclpy writes (its padding bytes are not zeroed, so not byte for byte).
    typed = amrl_msgs.msg.AckermannCurvatureDriveMsg(velocity=speed, curvature=curvature)
    typed.header.stamp.sec, typed.header.stamp.nanosec = stamp
    typed.header.frame_id = frame
    assert len(encode_amrl_drive(stamp, frame, speed, curvature)) == len(serialize_message(typed))


def test_bytes_that_are_not_little_endian_odometry_are_refused_with_a_reason() -> None:
    data = serialize_message(Odometry())
    with pytest.raises(CdrError, match="encapsulation 0x0000 is not little-endian CDR"):
        decode_odometry(b"\x00\x00" + data[2:])
    with pytest.raises(CdrError, match="truncated"):
        decode_odometry(data[:60])
    with pytest.raises(CdrError, match="runs past the end"):
        decode_odometry(data[:12] + b"\xff\xff\x00\x00" + data[16:])
    with pytest.raises(CdrError, match="not little-endian"):
        decode_odometry(b"")
    drive = encode_amrl_drive(Stamp(1, 2), "base_link", 1.0, 0.5)
    with pytest.raises(CdrError, match="drive: truncated"):
        decode_amrl_drive(drive[:-2])


def test_stamps_round_to_the_nearest_nanosecond() -> None:
    assert Stamp.of_seconds(12.0000000016) == Stamp(12, 2)
    assert Stamp.of_seconds(-0.5) == Stamp(-1, 500_000_000)
    assert Stamp(3, 250_000_000).seconds == 3.25
