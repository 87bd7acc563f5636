"""``mpmpc-replay``: play an MCAP recording back onto ROS 2, or rerun a controller on its sea.

Playback republishes the recorded messages (serialized, unchanged) with their
recorded timing - the log times, scaled by ``--rate`` - with the QoS their
publishers offered, and publishes ``/clock`` with the recording's time so that
``use_sim_time`` nodes follow it. The player owns ``/clock``: the recorded one
is not republished.

``--rerun mpc|mpmpc`` plays nothing: it feeds the recorded IMU stream through
the predictor, controller and plant again (the offline loop, deterministic),
scores them against the recorded true ship motion, and prints the metrics in
the shape of ``mpmpc-sim --json``; a controller can so be compared on exactly
the sea that was recorded.
"""
from __future__ import annotations

import importlib
import signal
import sys
import threading
import time

import numpy as np
import rclpy
import yaml
from builtin_interfaces.msg import Time
from rclpy.context import Context
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rosgraph_msgs.msg import Clock

from mpmpc_common import cli_args
from mpmpc_common.ros_interface import CLOCK, CLOCK_QOS, DATA_QOS
from mpmpc_recording.mcap_log import QOS_METADATA_KEY, RecordingError, TopicLog, read_recording

_CLOCK_STEP_NS = 1_000_000       # /clock at most once per recorded millisecond


def message_class(type_name: str):
    """'pkg/msg/Name' -> the generated Python class."""
    package, _, name = type_name.rpartition('/')
    try:
        return getattr(importlib.import_module(package.replace('/', '.')), name)
    except (ImportError, AttributeError, ValueError):
        raise RecordingError(f'message type {type_name!r} is not installed') from None


def offered_qos(log: TopicLog) -> QoSProfile:
    """The QoS the recorded publishers offered (the first of them); the graph's data QoS if unknown.

    rmw does not report a remote publisher's history, so a recorded 'unknown'
    history is played as keep-last with the graph's queue depth.
    """
    try:
        offered = yaml.safe_load(log.metadata.get(QOS_METADATA_KEY, '')) or []
        first = offered[0]
        return QoSProfile(history=HistoryPolicy.KEEP_LAST,
                          depth=int(first['depth']) if first['history'] == 'keep_last' and first['depth'] > 0
                          else DATA_QOS.depth,
                          reliability=ReliabilityPolicy[first['reliability'].upper()],
                          durability=DurabilityPolicy[first['durability'].upper()])
    except (yaml.YAMLError, LookupError, TypeError, ValueError, AttributeError):
        return DATA_QOS


def _time(ns: int) -> Time:
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


class Player:
    """Publishes a recording's messages on schedule; ``play`` once per pass."""

    def __init__(self, node: Node, logs: list[TopicLog], rate: float, clock: bool):
        self.rate = rate
        self.publishers = [node.create_publisher(message_class(log.type_name), log.topic, offered_qos(log))
                           for log in logs]
        self.clock = node.create_publisher(Clock, CLOCK, CLOCK_QOS) if clock else None
        # One schedule of all topics in log-time order (file order among equal times).
        times = np.concatenate([log.log_time for log in logs])
        which = np.concatenate([np.full(log.log_time.size, i) for i, log in enumerate(logs)])
        order = np.argsort(times, kind='stable')
        data = [d for log in logs for d in log.data]
        self.times, self.which = times[order].tolist(), which[order].tolist()
        self.data = [data[i] for i in order.tolist()]
        self.counts = [0] * len(logs)

    def play(self, stop: threading.Event) -> bool:
        """One pass; False if stopped."""
        start_wall = time.monotonic()
        first = self.times[0]
        last_clock = None
        for t, i, data in zip(self.times, self.which, self.data):
            due = start_wall + (t - first) / 1e9 / self.rate
            delay = due - time.monotonic()
            if delay > 0 and stop.wait(delay):
                return False
            if stop.is_set():
                return False
            if self.clock is not None and (last_clock is None or t - last_clock >= _CLOCK_STEP_NS):
                self.clock.publish(Clock(clock=_time(t)))
                last_clock = t
            self.publishers[i].publish(data)
            self.counts[i] += 1
        return True


def installed(type_name: str) -> bool:
    """Whether the message type 'pkg/msg/Name' can be published here."""
    try:
        message_class(type_name)
    except RecordingError:
        return False
    return True


def playable(rec, topics: list[str] | None) -> tuple[list[str], str]:
    """The topics of ``rec`` to play (``topics``, or all it holds, but ``/clock``) that hold messages of an
    installed type, and one line saying what is not played and why ('' if all is)."""
    from mpmpc_recording.recorder_node import RECORDED_TOPICS  # what mpmpc-record records
    asked = [t for t in (topics or rec.topics) if t != CLOCK]
    absent = [t for t in asked if t not in rec.topics or not rec.topics[t].data]
    present = [t for t in asked if t not in absent]
    kinds = [(t, rec.topics[t].type_name) for t in present]
    foreign = [(t, name) for t, name in kinds if not installed(name)]
    chosen = [t for t in present if t not in {t for t, _ in foreign}]
    if topics is None:          # all the graph's topics asked: those it did not record are missing too
        absent += sorted(t for t in RECORDED_TOPICS if t != CLOCK and t not in rec.topics)
    parts = []
    if absent:
        parts.append(f'nothing recorded on {", ".join(absent)}'
                     + (' (recorded without --visualize)' if any(t.startswith('/visualization/') for t in absent)
                        else ''))
    if foreign:
        parts.append('not installed here: ' + ', '.join(f'{t} ({name})' for t, name in foreign))
    return chosen, '; '.join(parts)


def replay(path: str, rate: float, topics: list[str] | None, loop: bool, clock: bool, wait_s: float) -> int:
    rec = read_recording(path, topics)
    chosen, missing = playable(rec, topics)
    if not chosen:
        raise RecordingError(f'{path}: nothing to play: {missing or "no topic chosen"}; '
                             f'recorded: {", ".join(sorted(t for t, n in rec.counts.items() if n)) or "nothing"}')
    if missing:
        print(f'mpmpc-replay: not played: {missing}', file=sys.stderr)
    if not rec.complete:
        print(f'mpmpc-replay: {path} is truncated ({rec.stop_reason}); playing its {rec.chunks} complete chunks',
              file=sys.stderr)
    logs = [rec.topics[t] for t in chosen]
    context = Context()
    rclpy.init(args=[], context=context, signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
    node = Node('mcap_player', context=context)
    try:
        player = Player(node, logs, rate, clock)
        span = (player.times[-1] - player.times[0]) / 1e9
        print(f'mpmpc-replay: {len(player.times)} messages on {len(logs)} topics, {span:.2f} s recorded, '
              f'rate {rate:g}' + (', looping' if loop else ''), file=sys.stderr)
        stop.wait(wait_s)                   # let subscribers discover the publishers
        passes = 0
        while not stop.is_set() and player.play(stop):
            passes += 1
            if not loop:
                break
        counts = ', '.join(f'{log.topic} {n}' for log, n in zip(logs, player.counts))
        print(f'mpmpc-replay: published {sum(player.counts)} messages ({counts}) in {passes} pass(es)',
              file=sys.stderr)
    finally:
        node.destroy_node()
        rclpy.shutdown(context=context)
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return 0


def rerun(path: str, mode: str, json_path: str | None, plant: str | None = None, record: str | None = None) -> int:
    # Imported here: the offline loop pulls in scipy and python-control, which playback does not need.
    from mpmpc_analysis.metrics import format_table, summarize
    from mpmpc_analysis.offline_sim import run
    from mpmpc_analysis.sim_cli import write_json
    from mpmpc_recording.recording import recorded_sea
    params, recorded_mode, truth, measured = recorded_sea(path)
    dt = params['timing.sample_time_s']
    n = truth.shape[0]
    if n * dt <= params['sim.settle_s'] + 1.0:
        raise RecordingError(f'{path}: {n * dt:.2f} s of sea recorded, too short to score '
                             f'(needs more than sim.settle_s + 1 = {params["sim.settle_s"] + 1:g} s)')
    params = dict(params, **{'controller.mode': mode})
    if plant is not None:
        params['plant.model'] = plant
    log = run(params, mode, n * dt, params['sea.seed'], sea=(truth, measured))
    doc = summarize(params, {mode: log}, n * dt, params['sea.seed'])
    doc['rerun'] = {'source': path, 'recorded_mode': recorded_mode, 'samples': n}
    print(f"mpmpc-replay: {mode} rerun on the {params['plant.model']} plant and the sea of {path} "
          f'(recorded with {recorded_mode}, {n} samples)',
          file=sys.stderr)
    print(format_table(doc))
    if json_path:
        write_json(json_path, doc)
    if record:
        from mpmpc_recording.recorder import run_metadata
        from mpmpc_recording.run_mcap import write_run_mcap
        count = write_run_mcap(record, params, log, run_metadata(params, mode, 'lockstep', 'mpmpc-replay --rerun',
                                                                 n * dt))
        print(f'mpmpc-replay: wrote {record} ({count} messages)', file=sys.stderr)
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = cli_args.replay_parser()
    args = parser.parse_args(argv)
    if not 0 < args.rate <= 1e4 or args.wait < 0:
        print('mpmpc-replay: --rate must be in (0, 1e4] and --wait >= 0', file=sys.stderr)
        return 2
    from mpmpc_common.output_paths import output_problem
    problem = output_problem([('--json', args.json), ('--record', args.record)])
    if problem:                     # before the rerun, not after it
        print(f'mpmpc-replay: {problem}', file=sys.stderr)
        return 2
    try:
        if args.rerun:
            return rerun(args.file, args.rerun, args.json, args.plant, args.record)
        return replay(args.file, args.rate, args.topics, args.loop, not args.no_clock, args.wait)
    except (RecordingError, OSError) as exc:
        print(f'mpmpc-replay: {exc}', file=sys.stderr)
        return 2


if __name__ == '__main__':
    sys.exit(main())
