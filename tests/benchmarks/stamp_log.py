"""The header stamps a process publishes on the recorded topics, in arrays sized up front (bench_record.py).

:func:`install` wraps ``rclpy`` ``Publisher.publish`` in this process so that each message sent on a
recorded topic has its header stamp noted in a :class:`StampLog`. The log's memory is bounded and
allocated before the run's first minute: each topic gets one int64 array of ``capacity`` stamps, filled
(so its pages are resident) when the topic's first message is sent; past the capacity a topic's
messages are counted, not kept, and :attr:`StampLog.overflowed` says the comparison is off. A
benchmark that measures the RSS of its own process must not grow with the run itself.

For node processes this file is the interpreter command (``python stamp_log.py -m <module>
--ros-args ...``, as ``null_algorithms.py``): it installs the log, runs the node module as
``__main__`` and, when the node ends (SIGTERM from the launcher), saves the stamps to
``$MPMPC_STAMP_DIR/<module>.npz``.
"""
from __future__ import annotations

import os
import runpy
import sys

import numpy as np

STAMP_DIR = 'MPMPC_STAMP_DIR'          # where node processes save their stamps
CAPACITY = 'MPMPC_STAMP_CAPACITY'      # stamps kept per topic and process
TOPICS = 'MPMPC_STAMP_TOPICS'          # the topics noted, separated by spaces


def capacity_for(duration_s: float, rate_hz: float = 100.0, margin: float = 1.25, startup_s: float = 120.0) -> int:
    """Stamps per topic for a run of ``duration_s`` at ``rate_hz`` at most, with start-up and a margin."""
    return int((duration_s + startup_s) * rate_hz * margin)


class StampLog:
    """Per topic the number of messages sent and their stamps, at most ``capacity`` per topic."""

    def __init__(self, topics, capacity: int):
        self.topics = frozenset(topics)
        self.capacity = int(capacity)
        self.stamps: dict[str, np.ndarray] = {}
        self.counts: dict[str, int] = {}

    def note(self, topic: str, stamp: int) -> None:
        """One message on ``topic`` stamped ``stamp`` [ns]."""
        count = self.counts.get(topic)
        if count is None:
            self.stamps[topic] = np.full(self.capacity, -1, dtype=np.int64)     # written: resident now
            count = 0
        if count < self.capacity:
            self.stamps[topic][count] = stamp
        self.counts[topic] = count + 1

    @property
    def overflowed(self) -> list[str]:
        """Topics that sent more messages than the log could keep."""
        return sorted(t for t, n in self.counts.items() if n > self.stamps[t].size)

    def sent(self, topic: str) -> np.ndarray:
        """The stamps kept of ``topic``, in the order sent."""
        if topic not in self.stamps:
            return np.zeros(0, dtype=np.int64)
        kept = self.stamps[topic]
        return kept[:min(self.counts[topic], kept.size)]

    def merge(self, other: StampLog) -> None:
        """Add ``other``'s stamps (another process's) to this log's."""
        for topic in other.counts:
            joined = np.concatenate([self.sent(topic), other.sent(topic)])
            self.counts[topic] = self.counts.get(topic, 0) + other.counts[topic]
            self.stamps[topic] = joined

    def save(self, path: str) -> None:
        np.savez(path, **{f'stamps {t}': self.sent(t) for t in self.counts},
                 **{f'count {t}': np.int64(n) for t, n in self.counts.items()}, capacity=np.int64(self.capacity))

    @classmethod
    def load(cls, path: str) -> StampLog:
        with np.load(path) as f:
            log = cls((), int(f['capacity']))
            for key in f.files:
                if key.startswith('count '):
                    topic = key[len('count '):]
                    log.counts[topic] = int(f[key])
                    log.stamps[topic] = f['stamps ' + topic]
        return log


def install(log: StampLog) -> None:
    """Wrap ``Publisher.publish`` in this process: every message on one of ``log.topics`` is noted."""
    from rclpy.publisher import Publisher

    from mpmpc_common.cdr_codec import header_stamp_ns
    from mpmpc_common.ros_interface import CLOCK, stamp_ns

    publish = Publisher.publish

    def noting_publish(self, msg) -> None:
        topic = self.topic_name
        if topic in log.topics:
            log.note(topic, header_stamp_ns(msg) if isinstance(msg, bytes) else stamp_ns(
                msg.clock if topic == CLOCK else msg.header.stamp))
        publish(self, msg)

    Publisher.publish = noting_publish


if __name__ == '__main__':
    if len(sys.argv) < 3 or sys.argv[1] != '-m':
        sys.exit(f'usage: {sys.argv[0]} -m <node module> [node arguments]')
    module = sys.argv[2]
    sys.argv = [module, *sys.argv[3:]]
    node_log = StampLog(os.environ[TOPICS].split(), int(os.environ[CAPACITY]))
    install(node_log)
    try:
        runpy.run_module(module, run_name='__main__', alter_sys=True)
    finally:
        node_log.save(os.path.join(os.environ[STAMP_DIR], module + '.npz'))
