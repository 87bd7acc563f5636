"""Unit quaternions <-> ZYX Euler angles on plain floats and arrays (the convention of ``kinematics``).

The IMU reports its orientation as a quaternion, as ``sensor_msgs/Imu`` does;
the offline simulator and the nodes convert with these same functions, so both
see bit-identical roll and pitch.
"""
from __future__ import annotations

import math

import numpy as np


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


def attitude_through_quaternion(roll: float, pitch: float) -> tuple[float, float]:
    """(roll, pitch) [rad] as a node reads them from the quaternion another node sent (yaw 0).

    Equal to rounding; the offline simulator passes the ship's attitude through it where the graph
    sends a pose, so that both compute with the same numbers.
    """
    roll_out, pitch_out, _ = rpy_from_quaternion(*quaternion_from_rpy(roll, pitch))
    return roll_out, pitch_out


def quaternions_from_rpy(roll: np.ndarray, pitch: np.ndarray) -> np.ndarray:
    """Vectorised :func:`quaternion_from_rpy` at zero yaw: (n,) roll, pitch [rad] -> (n, 4) (x, y, z, w)."""
    half_roll, half_pitch = np.divide(roll, 2), np.divide(pitch, 2)
    cr, sr = np.cos(half_roll), np.sin(half_roll)
    cp, sp = np.cos(half_pitch), np.sin(half_pitch)
    # Written into one array: stack cost as much as the trigonometry for the predictor's 16 poses.
    q = np.empty(np.broadcast(cr, cp).shape + (4,))
    np.multiply(sr, cp, out=q[..., 0])
    np.multiply(cr, sp, out=q[..., 1])
    np.negative(np.multiply(sr, sp, out=q[..., 2]), out=q[..., 2])    # = -sr * sp: negation is exact
    np.multiply(cr, cp, out=q[..., 3])
    return q


def rpy_from_quaternions(q: np.ndarray) -> np.ndarray:
    """Vectorised :func:`rpy_from_quaternion`: (n, 4) (x, y, z, w) -> (n, 3) roll, pitch, yaw [rad]."""
    q = np.asarray(q, dtype=float)
    if q.shape[-1:] != (4,):
        raise ValueError(f'quaternions have shape (..., 4), got {q.shape}')
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    # Written into one array, clipped with minimum/maximum: a third of the time of stack and clip for
    # the controller's 16-pose forecast at every sample.
    rpy = np.empty(q.shape[:-1] + (3,))
    np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y), out=rpy[..., 0])
    np.arcsin(np.minimum(np.maximum(2 * (w * y - z * x), -1.0), 1.0), out=rpy[..., 1])
    np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z), out=rpy[..., 2])
    return rpy
