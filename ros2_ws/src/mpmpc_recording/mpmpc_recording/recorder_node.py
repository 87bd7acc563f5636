"""``mpmpc-record``: record every graph topic, ``/diagnostics`` and ``/clock`` to an MCAP file.

The recorder takes serialized messages (raw subscriptions, no decoding) and hands them to
:class:`mpmpc_recording.recorder.GraphRecording`, which writes them (its docstring says with which
log times, and how ``/tf`` and ``/tf_static`` are made). The visualizer's markers are recorded. The
file is finished with its summary on Ctrl-C or SIGTERM; after a SIGKILL every chunk already closed
(at most 0.25 s old) can still be read. ``mpmpc-launch --record`` runs the same node inside the
launcher.
"""
from __future__ import annotations

import os
import sys
import time
from functools import partial
from typing import Callable, Mapping

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import Clock as RosClock
from rclpy.clock import ClockType
from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.utilities import remove_ros_args
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from visualization_msgs.msg import MarkerArray

from mpmpc_common import cli_args
from mpmpc_common.node_runtime import run_node
from mpmpc_common.parameters import ParameterError, load_parameters
from mpmpc_common.ros_interface import CLOCK, CLOCK_QOS, DATA_QOS, DIAGNOSTICS, DIAGNOSTICS_QOS
from mpmpc_recording.mcap_log import RecordingError, message_definition, type_name
from mpmpc_recording.recorder import (
    LEG_ERROR,
    MARKERS,
    GraphRecording,
    RunFiles,
    qos_dict,
    run_metadata,
    writable,
)
from mpmpc_recording.run_decoder import TOPIC_TYPES

RECORDED_TOPICS = {**TOPIC_TYPES, DIAGNOSTICS: DiagnosticArray, CLOCK: Clock, MARKERS: MarkerArray,
                   LEG_ERROR: JointState}
_QOS = {DIAGNOSTICS: DIAGNOSTICS_QOS, CLOCK: CLOCK_QOS}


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
    split_runs : bool
        One file per run of the graph (:class:`mpmpc_recording.recorder.RunFiles`: ``mpmpc-record``
        beside ``mpmpc-launch --controller both``); the launcher's own recorder sees one run.
    """

    def __init__(self, path: str, metadata: Mapping[str, Mapping[str, str]] | None = None, sim_time: bool = False,
                 topics: Mapping[str, type] | None = None, params: Mapping | None = None, split_runs: bool = False,
                 **kwargs):
        # The node's own clock stays on wall time: with sim time it would add a second /clock subscription.
        super().__init__('mcap_recorder', parameter_overrides=[Parameter('use_sim_time', value=False)], **kwargs)
        topics = RECORDED_TOPICS if topics is None else topics
        self.path = path
        kind = RunFiles if split_runs else GraphRecording
        self.recording = kind(
            path, {t: (type_name(m), message_definition(type_name(m))) for t, m in topics.items()},
            self.offered_qos, metadata, sim_time, params)
        for topic, msg_type in topics.items():
            self.create_subscription(msg_type, topic, partial(self.on_message, topic),
                                     _QOS.get(topic, DATA_QOS), raw=True)
        self.create_timer(0.1, self.recording.flush_if_old, clock=RosClock(clock_type=ClockType.STEADY_TIME))

    @property
    def counts(self) -> dict[str, int]:
        """Messages written, by topic."""
        return self.recording.counts

    def offered_qos(self, topic: str) -> list[dict]:
        """The QoS the publishers of ``topic`` offer (ours if none is left)."""
        offered = [qos_dict(info.qos_profile) for info in self.get_publishers_info_by_topic(topic)]
        return offered or [qos_dict(_QOS.get(topic, DATA_QOS))]

    def on_message(self, topic: str, data: bytes) -> None:
        self.recording.write(topic, data, time.time_ns())

    def close(self) -> None:
        """Finish the file: last chunk, message counts, summary."""
        self.recording.close()

    def destroy_node(self) -> None:
        self.close()
        super().destroy_node()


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
        state['node'] = RecorderNode(args.file, meta, args.sim_time, params=params, split_runs=True, context=context)
        print(f'mpmpc-record: recording {len(RECORDED_TOPICS)} topics to {args.file} (Ctrl-C to finish)',
              file=sys.stderr)
        return state['node']
    try:
        code = run_node(mpmpc_record, argv, stop_grace_s=None)     # it finishes its file, however long
    except RecordingError as exc:
        print(f'mpmpc-record: {exc}', file=sys.stderr)
        return 2
    node = state.get('node')
    if node is not None:
        files = node.recording
        for path, run in zip(files.paths, files.runs):
            print(f'mpmpc-record: wrote {path} ({sum(run.counts.values())} messages, '
                  f'{os.path.getsize(path) / 1e6:.2f} MB)', file=sys.stderr)
        for problem in files.problems:
            print(f'mpmpc-record: {problem}', file=sys.stderr)
    return code


if __name__ == '__main__':
    sys.exit(main())
