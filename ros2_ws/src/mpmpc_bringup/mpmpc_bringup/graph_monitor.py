"""The launcher's own node: start-up handshake, lockstep clock, and the run's record.

It subscribes to every graph topic and hands each message to a
:class:`~mpmpc_bringup.run_recorder.RunRecorder`, so a run of the graph yields
the same ``RunLog`` the offline simulator does (and the same metrics), and
reads the nodes' ``/diagnostics`` into
:class:`~mpmpc_bringup.node_reports.NodeReports` (the handshake and the nodes'
account of the run). In lockstep it owns ``/clock`` (the ship publishes every
sample up to it): once every message of the oldest open sample k has arrived
here and k is at the clock, the clock moves to k + ``timing.lockstep_lead_samples``. With the run's key it
files only valve commands and chain messages whose MAC holds: what another publisher sends on a
topic is neither the run's record nor a sample's completion (``rejected_messages`` counts them).
"""
from __future__ import annotations

from functools import partial
from typing import Mapping

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import Clock as RosClock
from rclpy.clock import ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock

from mpmpc_analysis.offline_sim import RunLog
from mpmpc_bringup.node_reports import NODE_PUBLISHES, GraphWatch, NodeReports
from mpmpc_bringup.run_recorder import RunRecorder
from mpmpc_common.cdr_codec import read_joint_command
from mpmpc_common.command_auth import CommandKey, verify_message
from mpmpc_common.input_checks import command_deadline_ns
from mpmpc_common.parameters import forecast_horizon
from mpmpc_common.ros_interface import (
    CLOCK,
    CLOCK_QOS,
    DATA_QOS,
    DIAGNOSTICS,
    DIAGNOSTICS_QOS,
    FORECAST,
    IMU,
    LEG_STATE,
    SHIP_TRUE_POSE,
    VALVE_COMMAND,
    stamp_ns,
    time_from_step,
)
from mpmpc_recording.run_decoder import SCORED_TOPICS, TOPIC_TYPES


class GraphMonitor(Node):
    """Records ``n_steps`` samples of a graph run; drives ``/clock`` in lockstep.

    Parameters
    ----------
    params : mapping
        The validated parameter set the graph runs with.
    mode : str
        Controller mode of this run (for the record).
    n_steps : int
        Samples to record.
    lockstep : bool
    extra_subscribers : int
        Subscribers besides the graph's own on every topic (a recorder).
    command_key : CommandKey, optional
        The run's key; None: every message is filed.
    """

    SIGNED = (IMU, SHIP_TRUE_POSE, FORECAST, LEG_STATE)       # besides the valve commands

    def __init__(self, params: Mapping, mode: str, n_steps: int, lockstep: bool, extra_subscribers: int = 0,
                 command_key: CommandKey | None = None, **kwargs):
        # The clock's owner keeps wall time: with sim time its own /clock subscription would cost a
        # callback per step and count towards the handshake's /clock subscribers.
        super().__init__('graph_monitor', parameter_overrides=[Parameter('use_sim_time', value=False)], **kwargs)
        self.params = params
        self.mode = mode
        self.lockstep = lockstep
        self.dt = params['timing.sample_time_s']
        self.dt_ns = int(round(self.dt * 1e9))
        self.command_key = command_key
        # A real IMU driver cannot sign (safety.imu_source: driver): /imu is filed unsigned, the grid still
        # keeps off-grid messages out of a lockstep record.
        self.signed = tuple(t for t in self.SIGNED if t != IMU or params['safety.imu_source'] != 'driver')
        self.rejected_messages = 0
        # A command is due at the plant's tick that applies it (input_checks.command_deadline_ns).
        deadline_ns = command_deadline_ns(0, self.dt_ns, int(round(params['plant.tick_lead_s'] * 1e9)))
        self.clock_pub = self.create_publisher(Clock, CLOCK, CLOCK_QOS) if lockstep else None
        self.recorder = RunRecorder(n_steps, self.dt_ns, forecast_horizon(params), lockstep,
                                    self.publish_clock if lockstep else None, params['timing.lockstep_lead_samples'])
        self.reports = NodeReports(self.dt, deadline_ns, extra_subscribers, self.recorder.command_latency,
                                   self.recorder.fell_back)
        for topic in SCORED_TOPICS:
            self.create_subscription(TOPIC_TYPES[topic], topic, partial(self.on_message, topic), DATA_QOS, raw=True)
        self.create_subscription(DiagnosticArray, DIAGNOSTICS, self.on_diagnostics, DIAGNOSTICS_QOS)
        self.died: dict[str, str] = {}             # node -> its last report's 'died: ...' message
        self.watch: GraphWatch | None = None        # set by watch_graph
        self.owners = {topic: node for node, topics in NODE_PUBLISHES.items() for topic in topics}
        if lockstep:
            self.owners[CLOCK] = self.get_name()

    def watch_graph(self, own_nodes) -> None:
        """From now on, once a second (steady clock): who publishes on the chain's topics."""
        self.watch = GraphWatch(own_nodes, self.owners)
        self.create_timer(1.0, self.look_at_graph, clock=RosClock(clock_type=ClockType.STEADY_TIME))

    def look_at_graph(self) -> None:
        self.watch.look({topic: [info.node_name for info in self.get_publishers_info_by_topic(topic)]
                         for topic in self.owners})

    def foreign_nodes(self) -> list[str]:
        """The graph's nodes that are not the run's and publish on a chain topic (another graph on the
        domain); a node that only listens (``mpmpc-record``, a viewer) steers nothing and is left out."""
        return self.watch.foreign_nodes([(name, namespace) for name, namespace in self.get_node_names_and_namespaces()
                                         if self._publishes_on_the_chain(name, namespace)])

    def _publishes_on_the_chain(self, name: str, namespace: str) -> bool:
        try:
            topics = self.get_publisher_names_and_types_by_node(name, namespace)
        except Exception:           # rclpy's NodeNameNonExistentError: gone since it was listed
            return False
        return any(topic in self.owners for topic, _ in topics)

    def ready(self) -> bool:
        """True once every node reported all its publishers matched (and /clock is matched)."""
        return self.reports.publishers_matched() and (
            self.clock_pub is None or self.clock_pub.get_subscription_count() >= self.reports.clock_subscribers)

    def publish_clock(self, k: int) -> None:
        """Lockstep: the clock moves to sample ``k`` (the ship publishes every sample up to it)."""
        self.clock_pub.publish(Clock(clock=time_from_step(k, self.dt)))

    def on_message(self, topic: str, data: bytes) -> None:
        """A serialized graph message; a valve command without the run's MAC is not the chain's."""
        if self.command_key is not None and not self.authentic(topic, data):
            self.rejected_messages += 1
            return
        self.recorder.add(topic, data)

    def authentic(self, topic: str, data: bytes) -> bool:
        """Whether a serialized message of a signed topic carries a MAC of the run's key (others: True)."""
        if topic in self.signed:
            return verify_message(self.command_key, topic, data) is not None
        if topic != VALVE_COMMAND:
            return True
        try:
            stamp, tag, _, effort = read_joint_command(data)
        except ValueError:
            return False
        return self.command_key.verify(tag, stamp, effort) is not None

    def on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.message.startswith('died: '):
                self.died[status.name.rsplit('/', 1)[-1]] = status.message
            self.reports.add(status.name.rsplit('/', 1)[-1], {kv.key: kv.value for kv in status.values},
                             stamp_ns(msg.header.stamp), bool(self.recorder.end_wall))

    def run_log(self) -> RunLog:
        """The record as the offline simulator's ``RunLog`` (samples not received stay NaN)."""
        first = self.reports.node_values.get('ship_sim', {}).get('first_sample_stamp_ns')
        return self.recorder.run_log(self.params, self.mode, None if first is None else int(first))

    def graph_scores(self, log: RunLog, executor: str, processes: int) -> dict:
        """The ``graph`` section of the launcher's JSON; ``log`` is :meth:`run_log`'s."""
        stamps = self.recorder.imu_stamps
        span = (stamps[-1] - stamps[0]) / 1e9 if stamps.size > 1 else 0.0
        rate = (stamps.size - 1) / span if span > 0 else 0.0
        missing = int(np.sum(~np.isfinite(log.valve[:, 0])))
        # Latency and deadline are the plant's: IMU stamp -> the command's arrival there; a
        # sample's command that never reached the plant is a missed deadline too.
        latency_ns = self.recorder.latency_ns[:stamps.size]
        lat = latency_ns[latency_ns >= 0] / 1e6
        unanswered = stamps.size - lat.size
        deadline_ms = self.reports.deadline_ns / 1e6
        return {'rate_hz': rate if not self.lockstep else 1.0 / self.dt,
                'deadline_misses': int(np.sum(lat >= deadline_ms)) + unanswered if not self.lockstep else 0,
                'latency_ms': {'p50': float(np.percentile(lat, 50)) if lat.size else None,
                               'p99': float(np.percentile(lat, 99)) if lat.size else None,
                               'max': float(lat.max()) if lat.size else None},
                'missing_commands': missing, 'unreadable_messages': self.recorder.unreadable,
                'executor': executor, 'processes': processes,
                'first_sample_step': int(round(log.t[0] / self.dt)),
                'clock': 'lockstep' if self.lockstep else 'realtime'}
