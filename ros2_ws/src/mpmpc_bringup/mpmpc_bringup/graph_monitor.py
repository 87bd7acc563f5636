"""The launcher's own node: start-up handshake, lockstep clock, and the run's record.

It subscribes to every graph topic and files each message under its sample
index, so a run of the graph yields the same ``RunLog`` the offline simulator
does (and the same metrics). In lockstep it owns ``/clock``: sample k+1 starts
only when every message of sample k has arrived here. With the run's command
key it files only valve commands whose MAC holds: what another publisher
sends on the topic is neither the run's record nor a sample's completion.
"""
from __future__ import annotations

import time
from functools import partial

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock

from mpmpc_bringup.offline_sim import RunLog
from mpmpc_bringup.run_decoder import TOPIC_TYPES, decode_run
from mpmpc_common import ros_interface as ri
from mpmpc_common.cdr_codec import header_stamp_ns, read_joint_command
from mpmpc_common.command_auth import load_command_key
from mpmpc_common.input_checks import command_deadline_ns

NODE_PUBLISHES = {'ship_sim': (ri.IMU, ri.SHIP_TRUE_POSE), 'predictor': (ri.FORECAST, ri.PREDICTOR_STATE),
                  'stabilizer_controller': (ri.VALVE_COMMAND, ri.LEG_REFERENCE),
                  'hdu_plant': (ri.LEG_STATE, ri.PLATFORM_POSE)}
# Sample k is complete (and the lockstep clock moves on) when a bit for each of these is in:
# every topic of sample k, with the leg state of k+1 standing for the plant's step.
_PART = {topic: 1 << i for i, topic in enumerate(TOPIC_TYPES)}
_LEGS_NEXT = _PART[ri.LEG_STATE]
_COMPLETE = sum(_PART.values())
# Real time: IMU samples and true poses kept waiting for their partner of the same stamp, at most.
_UNPAIRED_MAX = 200
# Real time: the run ends once the chain has answered the last IMU sample, or this long after it.
_ANSWERS = _PART[ri.FORECAST] | _PART[ri.PREDICTOR_STATE] | _PART[ri.VALVE_COMMAND] | _PART[ri.LEG_REFERENCE]
_DRAIN_S = 0.5
# Real time: after the handshake a run waits until the plant has had this long of commands in a row,
# each within its deadline (the first moments after discovery carried stalls of 100-150 ms here), but
# no longer than STEADY_WAIT_S: a graph that never gets there still runs and reports its misses.
_STEADY_S = 1.0
STEADY_WAIT_S = 5.0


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
    """

    def __init__(self, params, mode: str, n_steps: int, lockstep: bool, extra_subscribers: int = 0, **kwargs):
        # The clock's owner keeps wall time: with sim time its own /clock subscription would cost a
        # callback per step and count towards the handshake's /clock subscribers.
        super().__init__('graph_monitor', parameter_overrides=[Parameter('use_sim_time', value=False)], **kwargs)
        self.dt = params['timing.sample_time_s']
        self.dt_ns = int(round(self.dt * 1e9))
        # A command is due at the plant's tick that applies it (input_checks.command_deadline_ns).
        self.deadline_ns = command_deadline_ns(0, self.dt_ns, int(round(params['plant.tick_lead_s'] * 1e9)))
        self.n = n_steps
        self.lockstep = lockstep
        self.mode = mode
        self.params = params
        self.extra = extra_subscribers
        self.command_key = load_command_key(params)
        self.have = np.zeros(n_steps + 1, dtype=np.int64)
        self.imu_stamps: list[int] = []
        self.index: dict[int, int] = {}            # real time: IMU stamp -> sample index
        self.early: dict[int, list] = {}           # real time: stamp -> (topic, data) in before its IMU sample
        self.newest: dict[str, bytes] = {}         # real time: the latest leg state and platform pose
        self.unpaired: dict[str, dict[int, bytes]] = {ri.IMU: {}, ri.SHIP_TRUE_POSE: {}}   # real time, by stamp
        self.matched: dict[str, dict[str, int]] = {}
        self.node_values: dict[str, dict[str, str]] = {}
        self.plant_latency: dict[int, int] = {}    # real time: command stamp -> latency at the plant [ns]
        self.report_ns: dict[str, int] = {}        # node -> header stamp of its latest report
        self.reports_after_end: dict[str, int] = {}    # node -> reports that came after the run's end
        self.on_time_streak = 0                    # real time: commands in a row within their deadline,
        self.streak_from_ns: int | None = None     # counted from samples stamped after the handshake
        self.step = 0                               # lockstep: the sample in progress
        self.closed = False                         # real time: the IMU sample after the last one came
        self.started = False
        self.start_wall = self.end_wall = 0.0
        self.clock_pub = self.create_publisher(Clock, ri.CLOCK, ri.CLOCK_QOS) if lockstep else None
        self.raw: dict[str, list[tuple[int, bytes]]] = {topic: [] for topic in TOPIC_TYPES}
        for topic, msg_type in TOPIC_TYPES.items():
            self.create_subscription(msg_type, topic, partial(self.on_raw, topic), ri.DATA_QOS, raw=True)
        self.create_subscription(DiagnosticArray, ri.DIAGNOSTICS, self.on_diagnostics, ri.DIAGNOSTICS_QOS)

    # -- start-up -------------------------------------------------------------
    def ready(self) -> bool:
        """True once every node reported all its publishers matched (and /clock is matched)."""
        for node, topics in NODE_PUBLISHES.items():
            matched = self.matched.get(node)
            if matched is None or any(matched.get(t, 0) < ri.SUBSCRIBERS[t] + self.extra for t in topics):
                return False
        # Each sim-time node's time source plus the ship's own /clock subscription.
        return self.clock_pub is None or self.clock_pub.get_subscription_count() >= len(NODE_PUBLISHES) + 1 + self.extra

    def watch_steadiness(self) -> None:
        """Real time, after the handshake: count on-time commands from the next sample on."""
        self.streak_from_ns, self.on_time_streak = time.time_ns(), 0

    @property
    def steady(self) -> bool:
        """Real time: the plant has had ``_STEADY_S`` of commands in a row within their deadline."""
        return self.on_time_streak >= _STEADY_S / self.dt

    def start(self) -> None:
        self.started = True
        self.start_wall = time.perf_counter()
        if self.lockstep:
            self.publish_clock(0)

    @property
    def done(self) -> bool:
        if self.lockstep:
            return self.step >= self.n
        if len(self.imu_stamps) < self.n:
            return False
        return self.have[self.n - 1] & _ANSWERS == _ANSWERS or time.perf_counter() - self.end_wall > _DRAIN_S

    def publish_clock(self, k: int) -> None:
        self.clock_pub.publish(Clock(clock=ri.time_from_step(k, self.dt)))

    # -- filing messages ------------------------------------------------------
    # The monitor only watches the chain, so it takes serialized messages and files
    # them by the header stamp read straight from the CDR bytes (every graph message
    # starts with std_msgs/Header); decoding waits until the run is over.
    def on_raw(self, topic: str, data: bytes) -> None:
        if topic == ri.VALVE_COMMAND and self.command_key is not None and not self.authentic(data):
            return
        ns = header_stamp_ns(data)
        if self.lockstep or topic not in self.unpaired or not self.started:
            self.file(topic, data, ns)
            return
        # Real time: a run sample is an IMU sample with the ship's true pose of its stamp, as the ship
        # sends them; a foreign /imu message (or pose) has no partner and is not numbered as a sample.
        other = ri.SHIP_TRUE_POSE if topic == ri.IMU else ri.IMU
        partner = self.unpaired[other].pop(ns, None)
        if partner is None:
            waiting = self.unpaired[topic]
            waiting.setdefault(ns, data)                 # the first to come: the ship's, not a later copy
            if len(waiting) > _UNPAIRED_MAX:             # a flood of foreign messages: keep the last to come
                del waiting[next(iter(waiting))]
            return
        imu, pose = (data, partner) if topic == ri.IMU else (partner, data)
        self.file(ri.IMU, imu, ns)
        self.file(ri.SHIP_TRUE_POSE, pose, ns)

    def file(self, topic: str, data: bytes, ns: int) -> None:
        """File one message of ``topic`` stamped ``ns`` under its sample."""
        part = _PART[topic]
        if self.lockstep:
            k = min(ns // self.dt_ns, self.n)
            # The bit a message sets: the leg state of k closes sample k - 1.
            filed = (self.have[k - 1] & _LEGS_NEXT if k > 0 else 0) if topic == ri.LEG_STATE else self.have[k] & part
            if ns % self.dt_ns or filed:
                return     # off the chain's grid, or a copy of a sample's message: not the chain's (foreign)
        if topic == ri.IMU:
            if not self.started:
                return
            if not self.lockstep and len(self.imu_stamps) >= self.n:
                self.closed = True
                return
            if not self.lockstep:
                self.index[ns] = len(self.imu_stamps)
                self.end_wall = time.perf_counter()
            self.imu_stamps.append(ns)
            if not self.lockstep:
                # The newest leg state and platform pose stand for this sample until newer ones come.
                for held_topic, held in self.newest.items():
                    self.raw[held_topic].append((len(self.imu_stamps) - 1, held))
                if self.early:      # anything of this stamp may be in already (the chain runs in other processes)
                    for early_topic, early_data in self.early.pop(ns, ()):
                        self.file(early_topic, early_data, ns)
                    self.early = {s: v for s, v in self.early.items() if s > ns}
        if self.lockstep:
            k = ns // self.dt_ns
            if topic == ri.LEG_STATE:          # leg state k+1 closes sample k
                if k < self.n:
                    self.raw[topic].append((k, data))
                k, part = k - 1, _LEGS_NEXT
        elif topic in (ri.LEG_STATE, ri.PLATFORM_POSE):
            self.newest[topic] = data
            if self.closed:
                return
            k = len(self.imu_stamps) - 1       # real time: the newest stands for the latest IMU sample
        else:
            k = self.index.get(ns, -1)
            if k < 0 and self.started and len(self.imu_stamps) < self.n:
                self.early.setdefault(ns, []).append((topic, data))
                return
        if not 0 <= k < self.n:
            return
        if topic != ri.LEG_STATE or not self.lockstep:
            self.raw[topic].append((k, data))
        self.have[k] |= part
        if self.lockstep and k == self.step:
            while self.step < self.n and self.have[self.step] == _COMPLETE:
                self.step += 1
                if self.step >= self.n:
                    self.end_wall = time.perf_counter()
                else:
                    self.publish_clock(self.step)

    def authentic(self, data: bytes) -> bool:
        """Whether a serialized valve command carries a MAC of the run's key."""
        try:
            stamp, tag, _, effort = read_joint_command(data)
        except ValueError:
            return False
        return self.command_key.verify(tag, stamp, effort) is not None

    def on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            node = status.name.rsplit('/', 1)[-1]
            values = {kv.key: kv.value for kv in status.values}
            self.node_values[node] = values
            self.report_ns[node] = ri.stamp_ns(msg.header.stamp)
            if self.end_wall:
                self.reports_after_end[node] = self.reports_after_end.get(node, 0) + 1
            if node == 'hdu_plant':
                for pair in values.get('command_latencies_ns', '').split():
                    stamp, latency = map(int, pair.split(':'))
                    self.plant_latency[stamp] = latency
                    if self.streak_from_ns is not None and stamp >= self.streak_from_ns:
                        self.on_time_streak = self.on_time_streak + 1 if latency < self.deadline_ns else 0
            self.matched[node] = {key[len('matched '):]: int(v) for key, v in values.items()
                                  if key.startswith('matched ')}

    def reported_after(self, end_ns: int) -> bool:
        """Whether every node's latest report covers the whole run, so its counters are the run's account.

        Real time: a report stamped after ``end_ns`` (the system clock of every process), taken
        after everything up to its stamp. Lockstep, where the sim clock stands still at the end:
        the second report that came after the run's end, sent after the end (reports are a
        second apart).
        """
        if self.lockstep:
            return all(self.reports_after_end.get(node, 0) >= 2 for node in NODE_PUBLISHES)
        return all(self.report_ns.get(node, 0) > end_ns for node in NODE_PUBLISHES)

    # -- results --------------------------------------------------------------
    def run_log(self) -> RunLog:
        """The record as the offline simulator's ``RunLog`` (samples not received stay NaN)."""
        return decode_run(self.params, self.mode, self.raw, self.n, self.end_wall - self.start_wall)

    def graph_scores(self, log: RunLog, executor: str, processes: int) -> dict:
        """The ``graph`` section of the launcher's JSON; ``log`` is :meth:`run_log`'s."""
        stamps = np.array(self.imu_stamps, dtype=np.int64)
        span = (stamps[-1] - stamps[0]) / 1e9 if stamps.size > 1 else 0.0
        rate = (stamps.size - 1) / span if span > 0 else 0.0
        missing = int(np.sum(~np.isfinite(log.valve[:, 0])))
        # Latency and deadline are the plant's: IMU stamp -> the command's arrival there; a
        # sample's command that never reached the plant is a missed deadline too.
        arrived = [self.plant_latency[s] for s in self.imu_stamps[:self.n] if s in self.plant_latency]
        lat = np.array(arrived, dtype=float) / 1e6
        unanswered = min(self.n, len(self.imu_stamps)) - len(arrived)
        return {'rate_hz': rate if not self.lockstep else 1.0 / self.dt,
                'deadline_misses': int(np.sum(lat >= self.deadline_ns / 1e6)) + unanswered if not self.lockstep else 0,
                'latency_ms': {'p50': float(np.percentile(lat, 50)) if lat.size else None,
                               'p99': float(np.percentile(lat, 99)) if lat.size else None,
                               'max': float(lat.max()) if lat.size else None},
                'missing_commands': missing, 'executor': executor, 'processes': processes,
                'clock': 'lockstep' if self.lockstep else 'realtime'}
