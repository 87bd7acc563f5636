"""``mpmpc-record``: record every graph topic, ``/diagnostics`` and ``/clock`` to an MCAP file.

The recorder takes serialized messages (raw subscriptions, no decoding) and
writes them through :mod:`mpmpc_bringup.mcap_log`. Log time is the arrival time
on the wall clock, or with ``--sim-time`` the latest ``/clock`` value (what a
lockstep graph runs on); publish time is the message's header stamp. The file
is finished with its summary on Ctrl-C or SIGTERM; after a SIGKILL every chunk
already closed (at most 0.25 s old) can still be read. ``mpmpc-launch --record``
runs the same node inside the launcher.
"""
from __future__ import annotations

import argparse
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

from mpmpc_bringup.graph_monitor import TOPIC_TYPES, header_stamp_ns
from mpmpc_bringup.mcap_log import McapLogWriter, RecordingError, message_definition, qos_profiles_yaml
from mpmpc_common import ros_interface as ri
from mpmpc_common.node_runtime import run_node
from mpmpc_common.parameters import ParameterError, load_parameters

RECORDED_TOPICS = {**TOPIC_TYPES, ri.DIAGNOSTICS: DiagnosticArray, ri.CLOCK: Clock}
_QOS = {ri.DIAGNOSTICS: ri.DIAGNOSTICS_QOS, ri.CLOCK: ri.CLOCK_QOS}
# Metadata record names.
RUN = 'mpmpc.run'
PARAMS = 'mpmpc.params'
SOFTWARE = 'mpmpc.software'
END = 'mpmpc.recording_end'


def type_name(msg_type) -> str:
    """Message class -> 'pkg/msg/Name'."""
    return f'{msg_type.__module__.split(".")[0]}/msg/{msg_type.__name__}'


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
    run = {'seed': str(params['sea.seed']), 'clock': clock, 'sample_time_s': repr(dt), 'recorder': recorder,
           'start_time_unix_ns': str(time.time_ns())}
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
    return lambda context: [RecorderNode(path, meta, sim_time=lockstep, context=context)]


class RecorderNode(Node):
    """Writes ``topics`` (name -> message class) to ``path`` until :meth:`close` / ``destroy_node``.

    Parameters
    ----------
    path : str
        The MCAP file to write.
    metadata : mapping name -> {key: value}
        Metadata records written at the start.
    sim_time : bool
        Log times from ``/clock`` instead of the wall clock.
    """

    def __init__(self, path: str, metadata: Mapping[str, Mapping[str, str]] | None = None, sim_time: bool = False,
                 topics: Mapping[str, type] | None = None, **kwargs):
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
        self.types = dict(topics)
        self.channels: dict[str, int] = {}
        self.counts = {t: 0 for t in topics}
        self.first_wall_ns = self.last_wall_ns = 0
        for topic, msg_type in topics.items():
            self.create_subscription(msg_type, topic, partial(self.on_message, topic),
                                     _QOS.get(topic, ri.DATA_QOS), raw=True)
        self.create_timer(0.1, self.log.flush_if_old, clock=RosClock(clock_type=ClockType.STEADY_TIME))

    def channel(self, topic: str) -> int:
        """Register ``topic`` at its first message, with the QoS its publishers offer (as rosbag2 does)."""
        offered = [qos_dict(info.qos_profile) for info in self.get_publishers_info_by_topic(topic)]
        if not offered:
            offered = [qos_dict(_QOS.get(topic, ri.DATA_QOS))]
        cid = self.log.add_channel(topic, type_name(self.types[topic]), self._definitions[topic],
                                   qos_profiles_yaml(offered))
        self.channels[topic] = cid
        return cid

    def on_message(self, topic: str, data: bytes) -> None:
        if self.log.closed:
            return
        wall = time.time_ns()
        stamp = header_stamp_ns(data)       # rosgraph_msgs/Clock starts with a Time too: same layout
        if topic == ri.CLOCK:
            self.now_ns = stamp
        elif topic == ri.IMU:
            self.first_wall_ns = self.first_wall_ns or wall
            self.last_wall_ns = wall
        cid = self.channels.get(topic)
        if cid is None:
            cid = self.channel(topic)
        self.log.write(cid, self.now_ns if self.sim_time else wall, stamp, data)
        self.counts[topic] += 1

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


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv if argv is None else argv
    parser = argparse.ArgumentParser(prog='mpmpc-record', description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('file', help='the MCAP file to write (overwritten)')
    parser.add_argument('--sim-time', action='store_true', help='log times from /clock (a lockstep graph)')
    parser.add_argument('--params', help='the parameter YAML the graph runs with (kept in the metadata)')
    parser.add_argument('--seed', type=int, help='the sea seed the graph runs with (kept in the metadata)')
    parser.add_argument('--controller', choices=('mpc', 'mpmpc'),
                        help="controller mode of the run (default: what the controller reports on /diagnostics)")
    parser.add_argument('--duration', type=float, help='planned run length [s] (lets reports measure the loss)')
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
        state['node'] = RecorderNode(args.file, meta, args.sim_time, context=context)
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
