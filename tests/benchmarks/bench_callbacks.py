"""Where a lockstep sample's time goes: every callback of the graph, timed, in one process.

Runs the lockstep graph in one process (``run_graph``, on a ROS domain of its own) with every
subscription and timer callback of every node wrapped by a timer, and prints per callback its
calls per sample and its median and mean time per call, then the run loop's time per sample and
what the callbacks leave of it (the executor: taking messages, dispatching, the spin loop). With
``--cpu`` the callbacks are timed in thread CPU time (less sensitive to other load), else in wall
time. The callbacks include what they publish (rclpy's publish delivers to the process's own
subscribers). Run with ``make bench``; figures are printed, not asserted.
"""
import argparse
import os
import time
from collections import defaultdict

import numpy as np
import rclpy.node

from mpmpc_bringup.graph_runner import run_graph
from mpmpc_common.parameters import load_parameters

_SKIP = 100                 # the first calls of each callback: caches, compilation, the handshake


def timed(name: str, callback, clock, times: dict):
    calls = times[name]

    def run(*args, **kwargs):
        start = clock()
        try:
            return callback(*args, **kwargs)
        finally:
            calls.append(clock() - start)
    return run


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--duration', type=float, default=30.0, help='simulated seconds (default 30)')
    parser.add_argument('--mode', choices=('mpc', 'mpmpc'), default='mpmpc')
    parser.add_argument('--cpu', action='store_true', help='thread CPU time instead of wall time')
    args = parser.parse_args()
    clock = time.thread_time_ns if args.cpu else time.perf_counter_ns
    times: dict[str, list[int]] = defaultdict(list)
    create_subscription, create_timer = rclpy.node.Node.create_subscription, rclpy.node.Node.create_timer

    def label(node, what: str, callback) -> str:
        function = getattr(callback, 'func', callback)              # the monitor's are partials
        return f'{node.get_name()} {what} ({getattr(function, "__name__", "?")})'

    def subscription(self, msg_type, topic, callback, *a, **k):
        return create_subscription(self, msg_type, topic, timed(label(self, topic, callback), callback, clock, times),
                                   *a, **k)

    def timer(self, period, callback, *a, **k):
        return create_timer(self, period, timed(label(self, f'timer {period:g} s', callback), callback, clock, times),
                            *a, **k)
    rclpy.node.Node.create_subscription, rclpy.node.Node.create_timer = subscription, timer
    params = load_parameters()
    run = run_graph(params, args.mode, args.duration, lockstep=True, in_process=True)
    samples = int(round(args.duration / params['timing.sample_time_s']))
    loop_us = run.log.wall_s * 1e6 / samples
    print(f"lockstep, one process, {args.mode}, {args.duration:g} s ({samples} samples), ROS domain "
          f"{run.graph['ros_domain_id']}, {'thread CPU' if args.cpu else 'wall'} time, load average "
          f"{os.getloadavg()[0]:.2f}")
    print(f"{'callback':58s} {'calls/sample':>12s} {'p50 us':>8s} {'mean us':>8s} {'us/sample':>9s}")
    total = 0.0
    rows = []
    for name, calls in times.items():
        kept = np.array(calls[_SKIP:], dtype=float) / 1e3
        if not kept.size:
            continue
        per_sample = kept.sum() / max(samples - _SKIP, 1)
        total += per_sample
        rows.append((per_sample, name, kept.size / max(samples - _SKIP, 1), np.median(kept), kept.mean()))
    for per_sample, name, rate, p50, mean in sorted(rows, reverse=True):
        print(f'{name:58s} {rate:12.2f} {p50:8.1f} {mean:8.1f} {per_sample:9.1f}')
    print(f"run loop {loop_us:.0f} us a sample ({1e4 / loop_us:.1f}x real time): callbacks {total:.0f} us, "
          f"the rest (executor, spin loop) {loop_us - total:.0f} us")


if __name__ == '__main__':
    main()
