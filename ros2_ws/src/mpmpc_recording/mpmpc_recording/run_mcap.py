"""A simulated run (the offline loop's RunLog) written as a lockstep recording of the graph, so that
``mpmpc-report`` reads a rerun the way it reads a graph run: the graph's topics, types and stamps
(sample k stamped k dt), the run's metadata, ``/tf`` and ``/tf_static``."""
from __future__ import annotations

import json
from typing import Mapping

import numpy as np

from mpmpc_analysis.offline_sim import RunLog
from mpmpc_common.cdr_codec import (
    DiagnosticArrayWriter,
    ImuWriter,
    JointStateWriter,
    PathWriter,
    PoseStampedWriter,
    encode_tf_message,
)
from mpmpc_common.geometry import PlatformGeometry
from mpmpc_common.kinematics import base_pose_in_inertial, residual_motion, rotation_matrix
from mpmpc_common.quaternion import quaternion_from_rpy
from mpmpc_common.quaternion_kernel import quaternions_of
from mpmpc_common.ros_interface import (
    DATA_QOS,
    FORECAST,
    IMU,
    LEG_NAMES,
    LEG_REFERENCE,
    LEG_STATE,
    PLATFORM_POSE,
    PREDICTOR_STATE,
    SHIP_FRAME,
    SHIP_TRUE_POSE,
    VALVE_COMMAND,
    WORLD_FRAME,
)
from mpmpc_recording.mcap_log import (
    END,
    PARAMS,
    RUN,
    SOFTWARE,
    McapLogWriter,
    message_definition,
    qos_profiles_yaml,
    type_name,
)
from mpmpc_recording.recorder import TF, TF_MSG_TEXT, TF_QOS, TF_STATIC, TF_STATIC_QOS, TF_TYPE, qos_dict, tf_tuples
from mpmpc_recording.run_decoder import TOPIC_TYPES
from mpmpc_recording.scene import frame_transforms, on_display_grid, quaternion_from_matrix, static_transforms

_NOT_PROVIDED = [-1.0] + [0.0] * 8


def write_run_mcap(path: str, params: Mapping, log: RunLog, metadata: Mapping[str, Mapping[str, str]]) -> int:
    """Write ``log`` to ``path``; returns the number of messages.

    ``metadata`` holds the ``mpmpc.run`` / ``mpmpc.params`` / ``mpmpc.software`` records
    (``recorder.run_metadata`` with clock 'lockstep').
    """
    dt_ns = int(round(params['timing.sample_time_s'] * 1e9))
    offset = int(metadata[RUN].get('log_time_offset_ns', 0))
    geometry = PlatformGeometry.from_params(params)
    depth = params['ship.rotation_centre_depth_m']
    writer = McapLogWriter(path, 'mpmpc-replay --rerun')
    for name in (RUN, PARAMS, SOFTWARE):
        writer.add_metadata(name, metadata[name])
    qos = qos_profiles_yaml([qos_dict(DATA_QOS)])
    channels = {topic: writer.add_channel(topic, type_name(cls), message_definition(type_name(cls)), qos)
                for topic, cls in TOPIC_TYPES.items() if topic != LEG_REFERENCE}
    tf_text = message_definition(TF_TYPE, text=TF_MSG_TEXT)
    tf_channel = writer.add_channel(TF, TF_TYPE, tf_text, qos_profiles_yaml([TF_QOS]))
    static_channel = writer.add_channel(TF_STATIC, TF_TYPE, tf_text, qos_profiles_yaml([TF_STATIC_QOS]))
    imu = ImuWriter(SHIP_FRAME, _NOT_PROVIDED, _NOT_PROVIDED, _NOT_PROVIDED)
    pose = PoseStampedWriter(WORLD_FRAME)
    horizon = log.forecast.shape[1]
    path_writer, empty_path = PathWriter(horizon, WORLD_FRAME), PathWriter(0, WORLD_FRAME)
    state = DiagnosticArrayWriter('predictor', '', ('filtered_roll', 'filtered_pitch', 'order_roll', 'order_pitch'))
    legs_writer = JointStateWriter(LEG_NAMES, ('position',))
    valve_writer = JointStateWriter(LEG_NAMES, ('effort',))
    counts: dict[int, int] = {}

    def put(channel: int, stamp: int, data: bytes) -> None:
        writer.write(channel, offset + stamp, stamp, data)
        counts[channel] = counts.get(channel, 0) + 1
    g_e, g_r_e = base_pose_in_inertial(log.truth[:, 0], log.truth[:, 1], depth)
    residual = np.zeros(6)
    put(static_channel, 0, encode_tf_message(0, tf_tuples(static_transforms(depth))))
    for k in range(log.t.size):
        stamp = k * dt_ns
        roll, pitch = log.truth[k]
        put(channels[IMU], stamp, imu.encode(stamp, quaternion_from_rpy(*log.measured[k])))
        put(channels[SHIP_TRUE_POSE], stamp, pose.encode(stamp, (*g_e[k], *quaternion_from_rpy(roll, pitch))))
        if np.isfinite(log.forecast[k]).all():
            ahead = stamp + dt_ns * np.arange(1, horizon + 1)
            put(channels[FORECAST], stamp, path_writer.encode(stamp, ahead, quaternions_of(log.forecast[k])))
        else:
            put(channels[FORECAST], stamp, empty_path.encode(stamp, np.empty(0, dtype=np.int64), np.empty((0, 4))))
        filtered = [repr(float(v)) for v in log.filtered[k]]
        put(channels[PREDICTOR_STATE], stamp,
            state.encode(stamp, b'\x00', 'ok', [*filtered, *(str(int(o)) for o in log.orders[k])]))
        put(channels[VALVE_COMMAND], stamp, valve_writer.encode(stamp, log.valve[k]))
        put(channels[LEG_STATE], stamp, legs_writer.encode(stamp, log.legs[k]))
        residual = residual_motion(geometry, log.legs[k], roll, pitch, depth, residual)
        g_p = residual[:3] + (0.0, 0.0, geometry.home_height_m)
        r_p = rotation_matrix(*residual[3:])
        put(channels[PLATFORM_POSE], stamp, pose.encode(stamp, (*g_p, *quaternion_from_matrix(r_p))))
        if on_display_grid(stamp, params['timing.sample_time_s']):
            transforms = frame_transforms(g_e[k], g_r_e[k], g_p, r_p, depth)
            put(tf_channel, stamp, encode_tf_message(stamp, tf_tuples(transforms)))
    topics = {cid: topic for topic, cid in channels.items()} | {tf_channel: TF, static_channel: TF_STATIC}
    writer.close({END: {'messages': json.dumps({topics[c]: n for c, n in counts.items()})}})
    return sum(counts.values())
