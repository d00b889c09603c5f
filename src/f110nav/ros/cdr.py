"""CDR bytes for the messages on the control path: odometry in, drive commands out.

Why not rclpy's message classes: on a core that idles between odometry messages (25 ms at
40 Hz) converting a `nav_msgs/Odometry` into Python objects and a command back costs 0.1-0.3 ms
each, most of the node's odometry-to-command latency (benchmarks/ros_latency.py). Reading the
few fields we use straight from the serialized bytes and packing commands with `struct` takes
microseconds. Layouts are the standard ROS 2 ones; tests compare every function with rclpy's own
serializer. Pure Python, no ROS import.

Only little-endian CDR (XCDR1, what ROS 2 RMWs send on x86 and ARM) is read here; anything else
raises `CdrError`, and the node then falls back to rclpy's deserializer.
"""

from __future__ import annotations

import math
import struct

from f110nav.ros.convert import Stamp, quaternion_yaw  # Stamp: the exact header time both sides use
from f110nav.sim.car import OdometryMsg

_ENCAPSULATION = b"\x00\x01\x00\x00"  # CDR, little endian, no options
_ODOMETRY_DOUBLES = 3 + 4 + 36 + 3 + 3 + 36  # pose, pose covariance, twist, twist covariance
_POSE = struct.Struct("<7d")  # position, orientation
_TWIST = struct.Struct("<6d")  # linear, angular
_TWIST_OFFSET = 8 * (3 + 4 + 36)


class CdrError(ValueError):
    """Bytes that are not a message of the expected type."""


def decode_odometry(data: bytes) -> tuple[Stamp, OdometryMsg]:
    """`nav_msgs/Odometry` bytes -> its header stamp and the fields the controller uses."""
    if data[:2] != _ENCAPSULATION[:2]:
        raise CdrError(f"odometry: encapsulation 0x{data[:2].hex()} is not little-endian CDR (0x0001)")
    body = memoryview(data)[4:]
    try:
        sec, nanosec = struct.unpack_from("<iI", body, 0)
        end = _skip_string(body, 8)  # header.frame_id
        end = _skip_string(body, _align(end, 4))  # child_frame_id
        start = _align(end, 8)
        if len(body) < start + 8 * _ODOMETRY_DOUBLES:
            raise CdrError(f"odometry: truncated ({len(data)} bytes)")
        x, y, _z, qx, qy, qz, qw = _POSE.unpack_from(body, start)
        vx, vy, _vz, _wx, _wy, wz = _TWIST.unpack_from(body, start + _TWIST_OFFSET)
    except struct.error as error:
        raise CdrError(f"odometry: truncated ({len(data)} bytes): {error}") from None
    stamp = Stamp(sec, nanosec)
    return stamp, OdometryMsg((x, y), quaternion_yaw(qx, qy, qz, qw), (vx, vy), wz, stamp.seconds)


def encode_odometry(stamp: Stamp, frame_id: str, child_frame_id: str, odometry: OdometryMsg) -> bytes:
    """`nav_msgs/Odometry` bytes (covariances zero) for `odometry`; its own stamp is not used."""
    head = _header(stamp, frame_id)
    head += _string(child_frame_id, len(head))
    head += bytes(_align(len(head), 8) - len(head))
    values = [0.0] * _ODOMETRY_DOUBLES
    values[0], values[1] = odometry.loc
    values[5], values[6] = math.sin(0.5 * odometry.angle), math.cos(0.5 * odometry.angle)
    values[43], values[44] = odometry.vel
    values[48] = odometry.ang_vel
    return _ENCAPSULATION + head + struct.pack(f"<{_ODOMETRY_DOUBLES}d", *values)


def encode_amrl_drive(stamp: Stamp, frame_id: str, velocity: float, curvature: float) -> bytes:
    """`amrl_msgs/AckermannCurvatureDriveMsg` bytes."""
    head = _header(stamp, frame_id)
    return _ENCAPSULATION + head + bytes(_align(len(head), 4) - len(head)) + struct.pack("<ff", velocity, curvature)


def decode_amrl_drive(data: bytes) -> tuple[Stamp, float, float]:
    """`amrl_msgs/AckermannCurvatureDriveMsg` bytes -> (stamp, velocity [m/s], curvature [1/m])."""
    if data[:2] != _ENCAPSULATION[:2]:
        raise CdrError(f"drive: encapsulation 0x{data[:2].hex()} is not little-endian CDR (0x0001)")
    body = memoryview(data)[4:]
    try:
        sec, nanosec = struct.unpack_from("<iI", body, 0)
        velocity, curvature = struct.unpack_from("<ff", body, _align(_skip_string(body, 8), 4))
    except struct.error as error:
        raise CdrError(f"drive: truncated ({len(data)} bytes): {error}") from None
    return Stamp(sec, nanosec), velocity, curvature


def encode_ackermann_drive(stamp: Stamp, frame_id: str, speed: float, steering_angle: float) -> bytes:
    """`ackermann_msgs/AckermannDriveStamped` bytes (steering rate, acceleration and jerk 0)."""
    head = _header(stamp, frame_id)
    pad = bytes(_align(len(head), 4) - len(head))
    return _ENCAPSULATION + head + pad + struct.pack("<5f", steering_angle, 0.0, speed, 0.0, 0.0)


def _header(stamp: Stamp, frame_id: str) -> bytes:
    return struct.pack("<iI", stamp.sec, stamp.nanosec) + _string(frame_id, 8)


def _string(text: str, offset: int) -> bytes:
    """A CDR string starting at `offset` in the body: padding, length with terminator, bytes."""
    raw = text.encode() + b"\x00"
    return bytes(_align(offset, 4) - offset) + struct.pack("<I", len(raw)) + raw


def _skip_string(body: memoryview, offset: int) -> int:
    length = int(struct.unpack_from("<I", body, offset)[0])
    end = offset + 4 + length
    if end > len(body):
        raise CdrError(f"a string of {length} bytes runs past the end of the message")
    return end


def _align(offset: int, size: int) -> int:
    return (offset + size - 1) // size * size
