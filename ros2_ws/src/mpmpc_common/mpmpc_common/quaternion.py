"""Unit quaternions <-> ZYX Euler angles on plain floats (the convention of ``kinematics``).

The IMU reports its orientation as a quaternion, as ``sensor_msgs/Imu`` does;
the offline simulator and the nodes convert with these same functions, so both
see bit-identical roll and pitch.
"""
from __future__ import annotations

import math


def quaternion_from_rpy(roll: float, pitch: float, yaw: float = 0.0) -> tuple[float, float, float, float]:
    """R = Rz(yaw) Ry(pitch) Rx(roll) [rad] -> unit quaternion (x, y, z, w)."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy,
            cr * cp * cy + sr * sp * sy)


def rpy_from_quaternion(x: float, y: float, z: float, w: float) -> tuple[float, float, float]:
    """Unit quaternion (x, y, z, w) -> (roll, pitch, yaw) [rad], inverse of :func:`quaternion_from_rpy`."""
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw
