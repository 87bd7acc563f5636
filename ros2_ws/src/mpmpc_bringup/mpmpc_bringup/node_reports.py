"""What the graph's nodes report on ``/diagnostics``, as the launcher reads it, without ROS.

The start-up handshake (every node's publishers matched), the plant's command
latencies (whether the chain runs steadily within its deadlines, and the
run's latency figures), the controller's MPMPC steps run as traditional MPC,
and whether each node's last report covers the run.
"""
from __future__ import annotations

import time
from typing import Callable

from mpmpc_common.ros_interface import (
    FORECAST,
    IMU,
    LEG_REFERENCE,
    LEG_STATE,
    PLATFORM_POSE,
    PREDICTOR_STATE,
    SHIP_TRUE_POSE,
    SUBSCRIBERS,
    VALVE_COMMAND,
)
from mpmpc_recording.run_decoder import fallback_stamps

NODE_PUBLISHES = {'ship_sim': (IMU, SHIP_TRUE_POSE), 'predictor': (FORECAST, PREDICTOR_STATE),
                  'stabilizer_controller': (VALVE_COMMAND, LEG_REFERENCE),
                  'hdu_plant': (LEG_STATE, PLATFORM_POSE)}
# Real time: after the handshake a run waits until the plant has had this long of commands in a row,
# each within its deadline (the first moments after discovery carried stalls of 100-150 ms here), but
# no longer than STEADY_WAIT_S: a graph that never gets there still runs and reports its misses.
_STEADY_S = 1.0
STEADY_WAIT_S = 5.0


class NodeReports:
    """The nodes' latest reports and the plant's command latencies.

    Parameters
    ----------
    sample_time_s : float
    deadline_ns : int
        Latency within which a command meets its plant tick.
    extra_subscribers : int
        Subscribers besides the graph's own on every topic (a recorder).
    command_latency : callable, optional
        Takes each (IMU stamp, latency [ns]) the plant reports for a command.
    fell_back : callable, optional
        Takes the stamp [ns] of each sample the controller reports it ran as traditional MPC in MPMPC.
    """

    def __init__(self, sample_time_s: float, deadline_ns: int, extra_subscribers: int = 0,
                 command_latency: Callable[[int, int], None] | None = None,
                 fell_back: Callable[[int], None] | None = None):
        self.dt = sample_time_s
        self.command_latency = command_latency
        self.fell_back = fell_back
        self.deadline_ns = deadline_ns
        self.extra = extra_subscribers
        self.matched: dict[str, dict[str, int]] = {}
        self.node_values: dict[str, dict[str, str]] = {}
        self.report_ns: dict[str, int] = {}        # node -> header stamp of its latest report
        self.reports_after_end: dict[str, int] = {}    # node -> reports that came after the run's end
        self.on_time_streak = 0                    # real time: commands in a row within their deadline,
        self.streak_from_ns: int | None = None     # counted from samples stamped after the handshake

    def add(self, node: str, values: dict[str, str], stamp_ns: int, after_end: bool) -> None:
        """One node's status of a ``/diagnostics`` message stamped ``stamp_ns``; ``after_end``: the run is over."""
        self.node_values[node] = values
        self.report_ns[node] = stamp_ns
        if after_end:
            self.reports_after_end[node] = self.reports_after_end.get(node, 0) + 1
        if node == 'hdu_plant':
            for pair in values.get('command_latencies_ns', '').split():
                stamp, latency = map(int, pair.split(':'))
                if self.command_latency is not None:
                    self.command_latency(stamp, latency)
                if self.streak_from_ns is not None and stamp >= self.streak_from_ns:
                    self.on_time_streak = self.on_time_streak + 1 if latency < self.deadline_ns else 0
        if node == 'stabilizer_controller' and self.fell_back is not None:
            for stamp in fallback_stamps(values):
                self.fell_back(stamp)
        self.matched[node] = {key[len('matched '):]: int(v) for key, v in values.items()
                              if key.startswith('matched ')}

    def publishers_matched(self) -> bool:
        """Every node reported all its publishers matched by every subscriber of the graph (and the extra ones)."""
        for node, topics in NODE_PUBLISHES.items():
            matched = self.matched.get(node)
            if matched is None or any(matched.get(t, 0) < SUBSCRIBERS[t] + self.extra for t in topics):
                return False
        return True

    @property
    def clock_subscribers(self) -> int:
        """Lockstep: the ``/clock`` subscribers of a graph that is up: each node's time source, the ship's
        own subscription and the extra subscribers."""
        return len(NODE_PUBLISHES) + 1 + self.extra

    def watch_steadiness(self) -> None:
        """Real time, after the handshake: count on-time commands from the next sample on."""
        self.streak_from_ns, self.on_time_streak = time.time_ns(), 0

    @property
    def steady(self) -> bool:
        """Real time: the plant has had ``_STEADY_S`` of commands in a row within their deadline."""
        return self.on_time_streak >= _STEADY_S / self.dt

    def reported_after(self, end_ns: int, lockstep: bool) -> bool:
        """Whether every node's latest report covers the whole run, so its counters are the run's account.

        Real time: a report stamped after ``end_ns`` (the system clock of every process), taken
        after everything up to its stamp. Lockstep, where the sim clock stands still at the end:
        the second report that came after the run's end, sent after the end (reports are a
        second apart).
        """
        if lockstep:
            return all(self.reports_after_end.get(node, 0) >= 2 for node in NODE_PUBLISHES)
        return all(self.report_ns.get(node, 0) > end_ns for node in NODE_PUBLISHES)


class GraphWatch:
    """Foreign nodes and publishers on the run's graph, from what the graph API lists (no rclpy here).

    Every chain topic has one publisher, the node of ``NODE_PUBLISHES`` (``/clock`` in lockstep: the
    launcher's monitor), and the graph holds only the run's nodes, each once. Anything else is foreign:
    :meth:`foreign_nodes` at start (another graph on the domain), :meth:`look` once a second during the
    run (the most publishers seen per topic, and who they were).

    Parameters
    ----------
    own_nodes : iterable of str
        Names of the run's nodes (the four, the monitor, a recorder or visualizer of the launcher).
    owners : mapping topic -> node name
        The publisher each chain topic has.
    """

    def __init__(self, own_nodes, owners: dict[str, str]):
        self.own = sorted(own_nodes)
        self.owners = dict(owners)
        self.extra: dict[str, set[str]] = {}       # topic -> foreign publishers seen (node names)
        self.max_publishers: dict[str, int] = {}

    def foreign_nodes(self, nodes: list[tuple[str, str]]) -> list[str]:
        """Nodes (name, namespace) of the graph beyond the run's own, each once (rclpy's hidden ``_`` ones aside)."""
        left = list(self.own)
        foreign = []
        for name, namespace in nodes:
            if name.startswith('_'):
                continue
            if name in left:
                left.remove(name)
            else:
                foreign.append(f'{namespace.rstrip("/")}/{name}')
        return sorted(foreign)

    def look(self, publishers: dict[str, list[str]]) -> None:
        """One look: topic -> the node names of its publishers now."""
        for topic, names in publishers.items():
            self.max_publishers[topic] = max(self.max_publishers.get(topic, 0), len(names))
            others = list(names)
            if self.owners[topic] in others:
                others.remove(self.owners[topic])
            if others:
                self.extra.setdefault(topic, set()).update(others)

    def lines(self) -> list[str]:
        """One line per chain topic that had a foreign publisher."""
        return [f'{topic}: {self.max_publishers[topic]} publishers at once, foreign: {", ".join(sorted(names))}'
                for topic, names in sorted(self.extra.items())]
