"""Benchmark of the MCAP recorder: is anything lost at 100 Hz over a long real-time run?

Runs the graph in real time in one process for ``--duration`` seconds (default
600 s, ten minutes) with the recorder in the launcher's process, as
``mpmpc-launch --record`` does, and counts every message the graph's publishers
send (``rclpy`` ``Publisher.publish`` wrapped in this process). Per topic it
compares the messages published between the first and the last recorded stamp
with the messages in the file: equal counts mean nothing was lost while the
recorder ran. It also samples the RSS of this process (launcher, recorder and,
in one process, the nodes) and of any node processes every second, and prints
how much each grew after the first minute. Run with ``make bench-record`` or
``make soak``; figures are printed, not asserted.
"""
import argparse
import os
import tempfile
import time
from collections import defaultdict

import numpy as np
from rclpy.publisher import Publisher

from mpmpc_bringup.graph_runner import run_graph
from mpmpc_common.cdr_codec import header_stamp_ns
from mpmpc_common.parameters import load_parameters
from mpmpc_common.ros_interface import stamp_ns
from mpmpc_recording.mcap_log import read_recording
from mpmpc_recording.recorder_node import RECORDED_TOPICS, launch_recorder
from rss import RssSampler

published: dict[str, list[int]] = defaultdict(list)
_publish = Publisher.publish


def counting_publish(self, msg) -> None:
    """Publisher.publish that notes the header stamp of what it sends on a recorded topic."""
    if self.topic_name in RECORDED_TOPICS:
        stamp = header_stamp_ns(msg) if isinstance(msg, bytes) else stamp_ns(
            msg.clock if self.topic_name == '/clock' else msg.header.stamp)
        published[self.topic_name].append(stamp)
    _publish(self, msg)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--duration', type=float, default=600.0, help='seconds of real time (default 600)')
    parser.add_argument('--mode', choices=('mpc', 'mpmpc'), default='mpmpc')
    parser.add_argument('--keep', help='keep the recording at this path')
    args = parser.parse_args()
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    Publisher.publish = counting_publish
    params = load_parameters()
    with tempfile.TemporaryDirectory() as tmp:
        path = args.keep or os.path.join(tmp, 'bench.mcap')
        start = time.perf_counter()
        with RssSampler() as sampler:
            run = run_graph(params, args.mode, args.duration, lockstep=False, in_process=True,
                            extra_nodes=launch_recorder(path, params, args.mode, args.duration, False, True),
                            extra_subscribers=1)
        wall = time.perf_counter() - start
        read_start = time.perf_counter()
        rec = read_recording(path)
        read_s = time.perf_counter() - read_start
        g = run.graph
        print(f"real time, in-process, {args.duration:g} s ({wall:.0f} s wall): rate {g['rate_hz']:.3f} Hz, "
              f"deadline misses {g['deadline_misses']}, latency ms {g['latency_ms']}")
        print(f"{'topic':28s} {'published':>10s} {'recorded':>10s} {'lost':>6s} {'before':>7s} {'after':>6s}")
        lost_total = 0
        for topic in RECORDED_TOPICS:
            sent = np.array(published.get(topic, []), dtype=np.int64)
            log = rec.topics.get(topic)
            if log is None or not log.data:
                print(f'{topic:28s} {sent.size:10d} {0:10d}')
                continue
            got = np.array([header_stamp_ns(d) for d in log.data], dtype=np.int64)
            lo, hi = got.min(), got.max()
            inside = int(((sent >= lo) & (sent <= hi)).sum())
            lost = inside - got.size
            lost_total += max(lost, 0)
            print(f'{topic:28s} {inside:10d} {got.size:10d} {lost:6d} {int((sent < lo).sum()):7d} '
                  f'{int((sent > hi).sum()):6d}')
        size = rec.file_bytes
        raw = sum(len(d) for log in rec.topics.values() for d in log.data)
        print(f'file {size / 1e6:.1f} MB ({raw / size:.1f}x smaller than the CDR payloads, '
              f'{size / 1e6 / (args.duration / 60):.1f} MB per minute), {rec.chunks} chunks, '
              f'read back in {read_s:.1f} s; messages lost while recording: {lost_total}')
        print("'before': sent before the recorder's subscription matched; 'after': sent after it closed")
        print(f'resident memory (load average {os.getloadavg()[0]:.2f}):')
        print(sampler.table(after_s=60.0))


if __name__ == '__main__':
    main()
