"""The ROS 2 side of the graph in one place: topic names, QoS, frames, parameters, conversions.

This is the one ROS adapter module of ``mpmpc_common`` (the algorithm modules
never import rclpy). Nodes take their topic names and QoS from here so that
publishers and subscribers can never disagree.
"""
from __future__ import annotations

from typing import Any, Mapping

from builtin_interfaces.msg import Time
from geometry_msgs.msg import Quaternion
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from mpmpc_common.parameters import DEFAULTS_PATH, SCHEMA, read_ros_yaml, validate
from mpmpc_common.quaternion import quaternion_from_rpy, rpy_from_quaternion

# Topics: name -> (message type name, what it carries).
CLOCK = '/clock'
IMU = '/imu'                          # sensor_msgs/Imu: measured ship roll/pitch (noisy), stamp = sample time
SHIP_TRUE_POSE = '/ship/true_pose'    # geometry_msgs/PoseStamped: true base pose in the inertial frame
FORECAST = '/forecast'                # nav_msgs/Path: predicted ship attitude at k+1..k+H; empty = none
PREDICTOR_STATE = '/predictor/state'  # diagnostic_msgs/DiagnosticArray per sample: filtered attitude, AR orders
LEG_REFERENCE = '/stabilizer/leg_reference'  # trajectory_msgs/JointTrajectory: legs for k+1..k+H [m]
VALVE_COMMAND = '/stabilizer/valve_command'  # sensor_msgs/JointState: effort = valve commands u(k)
LEG_STATE = '/hdu/leg_state'          # sensor_msgs/JointState: leg lengths [m] and rates [m/s]
PLATFORM_POSE = '/platform/pose'      # geometry_msgs/PoseStamped: upper platform pose in the inertial frame
DIAGNOSTICS = '/diagnostics'          # diagnostic_msgs/DiagnosticArray

WORLD_FRAME = 'world'                 # inertial frame {g}, z up (REP-103)
SHIP_FRAME = 'base_link'              # lower platform frame {e}, fixed on the ship
PLATFORM_FRAME = 'platform'           # upper platform frame {p}
LEG_NAMES = tuple(f'leg_{i}' for i in range(1, 7))

# Subscribers each topic has in the graph (the monitor included), for the start-up handshake; the leg
# reference and the platform pose are for recorders and tools (the monitor scores without them).
SUBSCRIBERS = {IMU: 3, SHIP_TRUE_POSE: 2, FORECAST: 2, PREDICTOR_STATE: 1, LEG_REFERENCE: 0,
               VALVE_COMMAND: 2, LEG_STATE: 2, PLATFORM_POSE: 0}

# Every sample matters to the chain (and to lockstep determinism): reliable, a
# queue that rides out a scheduling hiccup, no replay of old samples on rejoin.
DATA_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=50, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)
DIAGNOSTICS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE)
CLOCK_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE)


def quaternion_msg_from_rpy(roll: float, pitch: float, yaw: float = 0.0) -> Quaternion:
    """ZYX (yaw-pitch-roll) Euler angles [rad] -> geometry_msgs/Quaternion."""
    x, y, z, w = quaternion_from_rpy(roll, pitch, yaw)
    return Quaternion(x=x, y=y, z=z, w=w)


def rpy_from_quaternion_msg(q: Quaternion) -> tuple[float, float, float]:
    """geometry_msgs/Quaternion -> ZYX Euler angles (roll, pitch, yaw) [rad]."""
    return rpy_from_quaternion(q.x, q.y, q.z, q.w)


def time_from_step(step: int, sample_time_s: float) -> Time:
    """Stamp of sample ``step``: t = step * dt, exact in integer nanoseconds."""
    ns = step * int(round(sample_time_s * 1e9))
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def step_from_time(stamp: Time, sample_time_s: float) -> int:
    """Inverse of :func:`time_from_step` (nearest sample)."""
    ns = stamp.sec * 1_000_000_000 + stamp.nanosec
    return int(round(ns / (sample_time_s * 1e9)))


def stamp_ns(stamp: Time) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def _descriptor(name: str) -> ParameterDescriptor:
    spec = SCHEMA[name]
    desc = ParameterDescriptor(name=name, description=f'{spec.description}; allowed: {spec.range_text()}')
    if spec.kind == 'float':
        desc.floating_point_range = [FloatingPointRange(from_value=float(spec.low), to_value=float(spec.high))]
    elif spec.kind == 'int':
        desc.integer_range = [IntegerRange(from_value=int(spec.low), to_value=int(spec.high))]
    return desc


def declare_parameters(node: Node, overrides: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Declare the whole schema on ``node`` (descriptors with ranges) and return the validated set.

    Values come from the defaults file, then the node's ``--params-file`` /
    ``-p`` overrides, then ``overrides``. Every node validates the complete set,
    so cross-parameter rules and unknown keys are refused by any node alone.

    Raises
    ------
    ParameterError
        Naming the first bad parameter and its allowed range.
    """
    values = read_ros_yaml(DEFAULTS_PATH)
    # The one read of rclpy's private ``_parameter_overrides`` (the ``--params-file`` / ``-p`` values and
    # the constructor's ``parameter_overrides``), here alone. rclpy 7 has no public getter: the public
    # ``declare_parameter`` applies an override only to a name it declares, so a misspelt key would be
    # ignored silently, and ``automatically_declare_parameters_from_overrides`` declares every override
    # without our descriptors, to be undeclared and declared again on every node. Validating the whole
    # set first (with its cross-parameter rules) needs the overrides as they were given.
    for name, param in node._parameter_overrides.items():
        if name == 'use_sim_time':
            continue
        values[name] = param.value
    if overrides:
        values.update(overrides)
    checked = validate(values)
    for name, value in checked.items():
        node.declare_parameter(name, value, _descriptor(name), ignore_override=True)
    return checked

