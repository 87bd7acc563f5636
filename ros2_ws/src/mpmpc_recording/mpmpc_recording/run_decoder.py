"""The graph's serialized messages, filed by sample, decoded into the offline simulator's ``RunLog``.

One decoder for both records of a graph run: what the launcher's monitor filed
during the run and what a recording holds (:mod:`mpmpc_recording.recording`). It
reads the CDR bytes with :mod:`mpmpc_common.cdr_codec` and needs no node.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable, Mapping, Sequence

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Path
from sensor_msgs.msg import Imu, JointState
from trajectory_msgs.msg import JointTrajectory

from mpmpc_analysis.offline_sim import RunLog
from mpmpc_common.cdr_codec import (
    read_diagnostic_values,
    read_imu_orientation,
    read_joint_state,
    read_leg_state,
    read_path_orientations,
    read_pose_stamped,
)
from mpmpc_common.geometry import PlatformGeometry
from mpmpc_common.kinematics import stabilizing_leg_lengths
from mpmpc_common.quaternion import rpy_from_quaternion
from mpmpc_common.quaternion_kernel import roll_pitch_from_quaternions
from mpmpc_common.ros_interface import (
    FORECAST,
    IMU,
    LEG_REFERENCE,
    LEG_STATE,
    PLATFORM_POSE,
    PREDICTOR_STATE,
    SHIP_TRUE_POSE,
    VALVE_COMMAND,
)
from mpmpc_ship_sim.imu import sensed_attitudes

TOPIC_TYPES = {IMU: Imu, SHIP_TRUE_POSE: PoseStamped, FORECAST: Path,
               PREDICTOR_STATE: DiagnosticArray, VALVE_COMMAND: JointState,
               LEG_REFERENCE: JointTrajectory, LEG_STATE: JointState, PLATFORM_POSE: PoseStamped}
# What a sample needs to be scored (the leg reference and platform pose are recorded, not scored).
SCORED_TOPICS = (IMU, SHIP_TRUE_POSE, FORECAST, PREDICTOR_STATE, VALVE_COMMAND, LEG_STATE)


class UnreadableMessage(ValueError):
    """A filed message is not what its topic carries."""


def _roll_pitch(xyzw) -> tuple[float, float]:
    return rpy_from_quaternion(*xyzw)[:2]


def imu_roll_pitch(data: bytes) -> tuple[float, float]:
    """sensor_msgs/Imu -> measured (roll, pitch) [rad]."""
    return _roll_pitch(read_imu_orientation(data)[2])


def pose_roll_pitch(data: bytes) -> tuple[float, float]:
    """geometry_msgs/PoseStamped -> (roll, pitch) [rad]."""
    return _roll_pitch(read_pose_stamped(data)[2][3:])


def path_roll_pitch(data: bytes) -> np.ndarray:
    """nav_msgs/Path -> (n, 2) roll, pitch [rad] of its n poses."""
    orientations = np.array(read_path_orientations(data)[2], dtype=float)      # writable: one kernel type
    attitudes = np.empty((len(orientations), 2))
    roll_pitch_from_quaternions(orientations, attitudes)
    return attitudes


def joint_positions(data: bytes) -> tuple:
    """sensor_msgs/JointState -> positions."""
    return read_joint_state(data)[1]


def joint_efforts(data: bytes) -> tuple:
    """sensor_msgs/JointState -> efforts."""
    return read_joint_state(data)[3]


def leg_state(data: bytes) -> tuple[tuple, tuple]:
    """The plant's sensor_msgs/JointState -> lengths [m], and the valve commands it applied over the sample
    that ended at its stamp (efforts; none in its first)."""
    return read_leg_state(data)[3:]


def predictor_state(data: bytes) -> tuple[tuple[float, float], tuple[int, int]]:
    """The predictor's per-sample diagnostic_msgs/DiagnosticArray -> filtered (roll, pitch) [rad], AR orders."""
    values = read_diagnostic_values(data)
    return ((float(values['filtered_roll']), float(values['filtered_pitch'])),
            (int(values['order_roll']), int(values['order_pitch'])))


_READERS = {IMU: imu_roll_pitch, SHIP_TRUE_POSE: pose_roll_pitch, FORECAST: path_roll_pitch,
            PREDICTOR_STATE: predictor_state, VALVE_COMMAND: joint_efforts, LEG_STATE: leg_state}


@dataclass
class SampleArrays:
    """The scored topics of samples 0 .. n-1, NaN (orders 0) where a sample has no message.

    ``received[i, k]``: sample k has a message of ``SCORED_TOPICS[i]`` (a forecast path of
    another length than H counts as received, with no forecast).
    """

    truth: np.ndarray        # (n, 2) [rad]
    measured: np.ndarray     # (n, 2) [rad]
    filtered: np.ndarray     # (n, 2) [rad]
    orders: np.ndarray       # (n, 2) int
    forecast: np.ndarray     # (n, H, 2) [rad]
    legs: np.ndarray         # (n, 6) [m]
    valve: np.ndarray        # (n, 6) the valve commands recorded
    received: np.ndarray     # (len(SCORED_TOPICS), n) bool
    applied: np.ndarray      # (n, 6) the commands the plant applied from sample k-1 to k (its leg state of k)


def empty_samples(n: int, horizon: int) -> SampleArrays:
    """``SampleArrays`` of n samples with nothing received: NaN, orders 0."""
    return SampleArrays(np.full((n, 2), np.nan), np.full((n, 2), np.nan), np.full((n, 2), np.nan),
                        np.zeros((n, 2), dtype=int), np.full((n, horizon, 2), np.nan),
                        np.full((n, 6), np.nan), np.full((n, 6), np.nan),
                        np.zeros((len(SCORED_TOPICS), n), dtype=bool), np.full((n, 6), np.nan))


def store_message(out: SampleArrays, topic: str, k: int, data: bytes) -> None:
    """Decode one serialized message of a scored ``topic`` into sample k of ``out``.

    Raises UnreadableMessage naming the topic when it cannot be read (``out`` unchanged).
    """
    try:
        value = _READERS[topic](data)
    except (ValueError, KeyError, IndexError) as exc:
        raise UnreadableMessage(f'a {topic} message cannot be read: {exc}') from None
    out.received[SCORED_TOPICS.index(topic), k] = True
    if topic == IMU:
        out.measured[k] = value
    elif topic == SHIP_TRUE_POSE:
        out.truth[k] = value
    elif topic == FORECAST:
        if len(value) == out.forecast.shape[1]:      # an empty path: no forecast
            out.forecast[k] = value
    elif topic == PREDICTOR_STATE:
        out.filtered[k], out.orders[k] = value
    elif topic == VALVE_COMMAND:
        out.valve[k] = value
    else:
        out.legs[k] = value[0]
        if len(value[1]) == 6:
            out.applied[k] = value[1]


def decode_samples(messages: Mapping[str, Iterable[tuple[int, bytes]]], n: int, horizon: int) -> SampleArrays:
    """Decode ``messages[topic]``, (sample k, serialized message) pairs, of the scored topics.

    Pairs with k outside 0 .. n-1 are skipped. Raises UnreadableMessage naming the topic of the
    first message that cannot be read.
    """
    out = empty_samples(n, horizon)
    for topic in SCORED_TOPICS:
        for k, data in messages.get(topic, ()):
            if 0 <= k < n:
                store_message(out, topic, k, data)
    return out


def run_log(params: Mapping, mode: str, samples: SampleArrays, window: slice, wall_s: float) -> RunLog:
    """The samples of ``window`` as a ``RunLog`` (t = k dt of each), the reference computed from the truth, the
    sensed attitude from the truth and the IMU's parameters (its bias and Gauss-Markov noise depend on the seed
    alone)."""
    dt = params['timing.sample_time_s']
    truth, forecast = samples.truth[window], samples.forecast[window]
    # The valve command of sample k is the one the plant applied from k to k+1 (its leg state of k+1 says;
    # a rejected or replaced command on the topic is not it), the recorded one where that is not known.
    applied = np.full_like(samples.applied, np.nan)
    applied[:-1] = samples.applied[1:]
    valve = np.where(np.isfinite(applied).all(axis=1, keepdims=True), applied, samples.valve)[window]
    reference = stabilizing_leg_lengths(PlatformGeometry.from_params(params), truth[:, 0], truth[:, 1],
                                        params['ship.rotation_centre_depth_m'])
    first = window.start or 0
    return RunLog(mode, (first + np.arange(truth.shape[0])) * dt, truth, samples.measured[window],
                  samples.filtered[window], forecast, samples.orders[window], samples.legs[window], reference,
                  valve, (mode == 'mpmpc') & np.isfinite(forecast[:, 0, 0]), {}, wall_s,
                  sensed=sensed_attitudes(params, truth, first))


def fallback_stamps(controller_values: Mapping[str, str]) -> list[int]:
    """The stamps [ns] of the samples a controller's ``/diagnostics`` report says it ran as traditional MPC in
    MPMPC since its previous report (in real time a late forecast is recorded all the same, so the record
    alone cannot tell); what is not a stamp is left out."""
    return [int(stamp) for stamp in controller_values.get('fallback_stamps_ns', '').split() if stamp.isdigit()]


def sea_steps(imu_stamps: Sequence[int], first_sample_stamp_ns: int | None, sample_time_ns: int, n: int) -> np.ndarray:
    """Index k in the sea (the ship at t = k dt) of each of a real-time run's n samples.

    The ship stamps its sample k at its first sample's stamp plus k periods
    (``RealTimeSampleClock``); samples past the last IMU stamp continue one a
    period. Without the ship's first stamp, the samples count from 0.
    """
    steps = np.arange(n)
    if first_sample_stamp_ns is not None and len(imu_stamps):
        stamps = np.asarray(imu_stamps[:n], dtype=np.int64)
        steps[:stamps.size] = (stamps - first_sample_stamp_ns) // sample_time_ns
        steps[stamps.size:] = steps[stamps.size - 1] + np.arange(1, n - stamps.size + 1)
    return steps
