"""``mpmpc-record``: record every graph topic, ``/diagnostics`` and ``/clock`` to an MCAP file.

The recorder takes serialized messages (raw subscriptions, no decoding) and
writes them through :mod:`mpmpc_bringup.mcap_log`. Log time is the arrival time
on the wall clock, or with ``--sim-time`` the latest ``/clock`` value (what a
lockstep graph runs on) shifted to the run's start on the wall clock, so a viewer
shows real dates, not 1970 (``mpmpc.run`` metadata: ``log_time_offset_ns``); publish
time is the message's header stamp. The visualizer's markers are recorded, and the
recorder writes ``/tf`` (about 30 Hz, from the ship's and the platform's poses) and
``/tf_static`` itself, as tf2_msgs/TFMessage with its full schema text (tf2_msgs has
no Python wheel to subscribe with; :mod:`mpmpc_bringup.scene` names the frames). The file
is finished with its summary on Ctrl-C or SIGTERM; after a SIGKILL every chunk
already closed (at most 0.25 s old) can still be read. ``mpmpc-launch --record``
runs the same node inside the launcher.
"""
from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import time
from functools import partial
from importlib import metadata as importlib_metadata
from typing import Callable, Mapping

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import Clock as RosClock
from rclpy.clock import ClockType
from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile
from rclpy.utilities import remove_ros_args
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from visualization_msgs.msg import MarkerArray

from mpmpc_bringup import cli_args
from mpmpc_bringup.mcap_log import (END, PARAMS, RUN, SOFTWARE, McapLogWriter, RecordingError, message_definition,
                                    qos_profiles_yaml, type_name)
from mpmpc_bringup.run_decoder import TOPIC_TYPES
from mpmpc_bringup.scene import PLATFORM, SHIP, PoseFrames, Transform, static_transforms
from mpmpc_common.ros_interface import (CLOCK, CLOCK_QOS, DATA_QOS, DIAGNOSTICS, DIAGNOSTICS_QOS, IMU, PLATFORM_POSE,
                                        SHIP_TRUE_POSE)
from mpmpc_common.cdr_codec import encode_tf_message, header_stamp_ns, read_pose_stamped
from mpmpc_common.node_runtime import run_node
from mpmpc_common.parameters import ParameterError, load_parameters

MARKERS = '/visualization/markers'      # visualization_msgs/MarkerArray of mpmpc-visualizer
LEG_ERROR = '/visualization/leg_error'  # sensor_msgs/JointState of mpmpc-visualizer: tracking errors [m]
TF, TF_STATIC = '/tf', '/tf_static'
TF_TYPE = 'tf2_msgs/msg/TFMessage'
TF_MSG_TEXT = 'geometry_msgs/TransformStamped[] transforms\n'      # tf2_msgs/msg/TFMessage.msg
RECORDED_TOPICS = {**TOPIC_TYPES, DIAGNOSTICS: DiagnosticArray, CLOCK: Clock, MARKERS: MarkerArray,
                   LEG_ERROR: JointState}
_QOS = {DIAGNOSTICS: DIAGNOSTICS_QOS, CLOCK: CLOCK_QOS}
TF_QOS = {'history': 'keep_last', 'depth': 100, 'reliability': 'reliable', 'durability': 'volatile',
           'liveliness': 'automatic'}
TF_STATIC_QOS = dict(TF_QOS, depth=1, durability='transient_local')


def qos_dict(qos: QoSProfile) -> dict:
    """An rclpy QoS profile in the terms of :func:`mcap_log.qos_profiles_yaml`."""
    def duration(d):
        ns = d.nanoseconds
        return {'sec': ns // 1_000_000_000, 'nsec': ns % 1_000_000_000}
    return {'history': qos.history.name.lower(), 'depth': qos.depth, 'reliability': qos.reliability.name.lower(),
            'durability': qos.durability.name.lower(), 'deadline': duration(qos.deadline),
            'lifespan': duration(qos.lifespan), 'liveliness': qos.liveliness.name.lower(),
            'liveliness_lease_duration': duration(qos.liveliness_lease_duration),
            'avoid_ros_namespace_conventions': qos.avoid_ros_namespace_conventions}


def _version(distribution: str) -> str:
    try:
        return importlib_metadata.version(distribution)
    except importlib_metadata.PackageNotFoundError:
        return 'unknown'


def software_versions() -> dict[str, str]:
    """Versions of what produced a recording (git commit when run from a checkout)."""
    try:
        commit = subprocess.run(['git', 'rev-parse', 'HEAD'], cwd=os.path.dirname(__file__), capture_output=True,
                                text=True, timeout=5).stdout.strip() or 'unknown'
    except (OSError, subprocess.SubprocessError):
        commit = 'unknown'
    return {'mpmpc_bringup': _version('mpmpc_bringup'), 'git_commit': commit, 'rclpy': _version('rclpy'),
            'mcap': _version('mcap'), 'python': platform.python_version(), 'ros_distro': 'jazzy',
            'rmw_implementation': os.environ.get('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')}


def run_metadata(params: Mapping, mode: str | None, clock: str, recorder: str, duration_s: float | None = None,
                 processes: str | None = None) -> dict[str, dict[str, str]]:
    """Metadata records of a recorded run: run settings, the full parameter set, software.

    Parameter values are JSON, so floats read back exactly. Without ``mode``
    a reader takes the mode the controller reports on ``/diagnostics``.
    """
    dt = params['timing.sample_time_s']
    start_ns = time.time_ns()
    run = {'seed': str(params['sea.seed']), 'clock': clock, 'sample_time_s': repr(dt), 'recorder': recorder,
           'start_time_unix_ns': str(start_ns)}
    if clock == 'lockstep':
        # Log times are /clock (from 0) plus the run's start, in whole seconds.
        run['log_time_offset_ns'] = str(start_ns // 1_000_000_000 * 1_000_000_000)
    if mode is not None:
        run['controller_mode'] = mode
        params = dict(params, **{'controller.mode': mode})
    if duration_s is not None:
        run['duration_s'] = repr(float(duration_s))
        run['n_steps'] = str(int(round(duration_s / dt)))
    if processes is not None:
        run['processes'] = processes
    return {RUN: run, PARAMS: {k: json.dumps(v) for k, v in params.items()}, SOFTWARE: software_versions()}


def record_paths(path: str, modes: tuple[str, ...]) -> dict[str, str]:
    """One file per run: ``path`` itself for one mode, else its stem + ``_<mode>`` + extension."""
    if len(modes) == 1:
        return {modes[0]: path}
    stem, ext = os.path.splitext(path)
    return {mode: f'{stem}_{mode}{ext or ".mcap"}' for mode in modes}


def writable(path: str) -> bool:
    directory = os.path.dirname(os.path.abspath(path))
    return os.path.isdir(directory) and os.access(directory, os.W_OK)


def launch_recorder(path: str, params: Mapping, mode: str, duration_s: float, lockstep: bool,
                    in_process: bool) -> Callable[[Context], list[Node]]:
    """``run_graph``'s ``extra_nodes`` hook: a recorder of the run in the launcher's process."""
    meta = run_metadata(params, mode, 'lockstep' if lockstep else 'realtime', 'mpmpc-launch', duration_s,
                        'in-process' if in_process else 'multi-process')
    return lambda context: [RecorderNode(path, meta, sim_time=lockstep, params=params, context=context)]


class RecorderNode(Node):
    """Writes ``topics`` (name -> message class) to ``path`` until :meth:`close` / ``destroy_node``.

    Parameters
    ----------
    path : str
        The MCAP file to write.
    metadata : mapping name -> {key: value}
        Metadata records written at the start.
    sim_time : bool
        Log times from ``/clock`` (plus ``log_time_offset_ns`` of the metadata) instead of the wall clock.
    params : mapping, optional
        The run's parameters; with them the recorder writes ``/tf`` and ``/tf_static``.
    """

    def __init__(self, path: str, metadata: Mapping[str, Mapping[str, str]] | None = None, sim_time: bool = False,
                 topics: Mapping[str, type] | None = None, params: Mapping | None = None, **kwargs):
        # The node's own clock stays on wall time: with sim time it would add a second /clock subscription.
        super().__init__('mcap_recorder', parameter_overrides=[Parameter('use_sim_time', value=False)], **kwargs)
        topics = RECORDED_TOPICS if topics is None else topics
        self._definitions = {t: message_definition(type_name(m)) for t, m in topics.items()}
        self.path = path
        self.log = McapLogWriter(path, f'mpmpc-record {_version("mpmpc_bringup")}')
        for name, data in (metadata or {}).items():
            self.log.add_metadata(name, data)
        self.sim_time = sim_time
        self.now_ns = 0                         # sim time: the latest /clock
        self.offset_ns = int((metadata or {}).get(RUN, {}).get('log_time_offset_ns', 0)) if sim_time else 0
        self.types = dict(topics)
        self.channels: dict[str, int] = {}
        self.counts = {t: 0 for t in topics}
        self.first_wall_ns = self.last_wall_ns = 0
        self.frames = None
        if params is not None:
            depth = params['ship.rotation_centre_depth_m']
            self.frames = PoseFrames(depth, params['timing.sample_time_s'])
            tf_definition = message_definition(TF_TYPE, text=TF_MSG_TEXT)
            self.tf_channel = self.log.add_channel(TF, TF_TYPE, tf_definition, qos_profiles_yaml([TF_QOS]))
            self.tf_static = (self.log.add_channel(TF_STATIC, TF_TYPE, tf_definition,
                                                   qos_profiles_yaml([TF_STATIC_QOS])), static_transforms(depth))
            self.counts.update({TF: 0, TF_STATIC: 0})
        for topic, msg_type in topics.items():
            self.create_subscription(msg_type, topic, partial(self.on_message, topic),
                                     _QOS.get(topic, DATA_QOS), raw=True)
        self.create_timer(0.1, self.log.flush_if_old, clock=RosClock(clock_type=ClockType.STEADY_TIME))

    def channel(self, topic: str) -> int:
        """Register ``topic`` at its first message, with the QoS its publishers offer (as rosbag2 does)."""
        offered = [qos_dict(info.qos_profile) for info in self.get_publishers_info_by_topic(topic)]
        if not offered:
            offered = [qos_dict(_QOS.get(topic, DATA_QOS))]
        cid = self.log.add_channel(topic, type_name(self.types[topic]), self._definitions[topic],
                                   qos_profiles_yaml(offered))
        self.channels[topic] = cid
        return cid

    def on_message(self, topic: str, data: bytes) -> None:
        if self.log.closed:
            return
        wall = time.time_ns()
        # rosgraph_msgs/Clock starts with a Time too: same layout; a MarkerArray starts with its count.
        stamp = header_stamp_ns(data) if topic != MARKERS else None
        if topic == CLOCK:
            self.now_ns = stamp
        elif topic == IMU:
            self.first_wall_ns = self.first_wall_ns or wall
            self.last_wall_ns = wall
        cid = self.channels.get(topic)
        if cid is None:
            cid = self.channel(topic)
        log_ns = self.offset_ns + self.now_ns if self.sim_time else wall
        self.log.write(cid, log_ns, log_ns if stamp is None else stamp, data)
        self.counts[topic] += 1
        if self.frames is not None and topic in (SHIP_TRUE_POSE, PLATFORM_POSE):
            self.write_frames(SHIP if topic == SHIP_TRUE_POSE else PLATFORM, stamp, data, log_ns)

    def write_frames(self, which: str, stamp: int, data: bytes, log_ns: int) -> None:
        """``/tf`` of a sample once both its poses are in; ``/tf_static`` before the first."""
        try:
            pose = read_pose_stamped(data)[2]
        except ValueError:
            return                              # the report counts a malformed message; no frame of it
        transforms = self.frames.add(which, stamp, pose)
        if transforms is None:
            return
        if self.tf_static is not None:
            channel, static = self.tf_static
            self.log.write(channel, log_ns, stamp, encode_tf_message(stamp, _tf_tuples(static)))
            self.counts[TF_STATIC] += 1
            self.tf_static = None
        self.log.write(self.tf_channel, log_ns, stamp, encode_tf_message(stamp, _tf_tuples(transforms)))
        self.counts[TF] += 1

    def close(self) -> None:
        """Finish the file: last chunk, message counts, summary."""
        if self.log.closed:
            return
        self.log.close({END: {'messages': json.dumps(self.counts),
                              'first_imu_wall_ns': str(self.first_wall_ns),
                              'last_imu_wall_ns': str(self.last_wall_ns)}})

    def destroy_node(self) -> None:
        self.close()
        super().destroy_node()


def _tf_tuples(transforms: list[Transform]) -> list[tuple]:
    return [(t.parent, t.child, t.translation, t.rotation) for t in transforms]


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv if argv is None else argv
    parser = cli_args.record_parser()
    args = parser.parse_args(remove_ros_args(argv)[1:])
    try:
        params = load_parameters(args.params, None if args.seed is None else {'sea.seed': args.seed})
    except ParameterError as exc:
        print(f'mpmpc-record: {exc}', file=sys.stderr)
        return 2
    if not writable(args.file):
        print(f'mpmpc-record: cannot write {args.file}: not in a writable directory', file=sys.stderr)
        return 2
    meta = run_metadata(params, args.controller, 'lockstep' if args.sim_time else 'realtime', 'mpmpc-record',
                        args.duration)
    state = {}

    def mpmpc_record(context):
        state['node'] = RecorderNode(args.file, meta, args.sim_time, params=params, context=context)
        print(f'mpmpc-record: recording {len(RECORDED_TOPICS)} topics to {args.file} (Ctrl-C to finish)',
              file=sys.stderr)
        return state['node']
    try:
        code = run_node(mpmpc_record, argv)
    except RecordingError as exc:
        print(f'mpmpc-record: {exc}', file=sys.stderr)
        return 2
    node = state.get('node')
    if node is not None:
        print(f'mpmpc-record: wrote {args.file} ({sum(node.counts.values())} messages, '
              f'{os.path.getsize(args.file) / 1e6:.2f} MB)', file=sys.stderr)
    return code


if __name__ == '__main__':
    sys.exit(main())
