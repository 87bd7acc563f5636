"""What one message costs in rclpy here: the floor under any lockstep protocol.

A ring of ``--hops`` nodes in one process, on the executor every mpmpc process
uses (``make_executor``): node i, on a serialized message, publishes it raw to
node i+1, as the graph's nodes do (raw subscriptions, CDR written by
``cdr_codec``). One hop is one publish plus one subscription callback, with no
algorithm, so a lockstep sample that costs P publishes and C callbacks cannot
run faster than about max(P, C) hops. The table prints the cost of a hop and
what it bounds for the present lockstep protocol and for a self-clocked chain,
next to the offline core's own time per sample (``offline_sim``).

Run with ``make bench``; figures are printed, not asserted.
"""
import argparse
import os
import time

import numpy as np
import rclpy
from rclpy.context import Context
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState

from mpmpc_analysis.offline_sim import run as run_offline
from mpmpc_common.blas import single_threaded_blas
from mpmpc_common.cdr_codec import JointStateWriter
from mpmpc_common.node_runtime import make_executor
from mpmpc_common.parameters import load_parameters
from mpmpc_common.ros_interface import DATA_QOS, LEG_NAMES

# Per lockstep sample today, in one process (graph_monitor.py, the four nodes): /clock to the five
# sim-time subscribers, once per timing.lockstep_lead_samples samples; the ship's IMU and pose; forecast and
# predictor state; valve command and leg reference; leg state and platform pose; the monitor's six
# subscriptions (the scored topics).
CLOCK_SHARE = 1 / load_parameters()['timing.lockstep_lead_samples']
TODAY = {'publishes': CLOCK_SHARE + 8, 'callbacks': 5 * CLOCK_SHARE + 1 + 3 + 2 + 6}
# A self-clocked chain (the ship starts sample k+1 on the plant's leg state of k+1, no /clock on the
# sample path) whose monitor takes the five topics its scores need.
SELF_CLOCKED = {'publishes': 8, 'callbacks': 1 + 3 + 2 + 1 + 5}


class Hop(Node):
    """Republishes every message it gets on the next topic of the ring."""

    def __init__(self, index: int, hops: int, context: Context):
        super().__init__(f'hop_{index}', context=context, start_parameter_services=False)
        self.pub = self.create_publisher(JointState, f'ring_{(index + 1) % hops}', DATA_QOS)
        self.create_subscription(JointState, f'ring_{index}', self.on_message, DATA_QOS, raw=True)
        self.received = 0
        self.limit = 0

    def on_message(self, data: bytes) -> None:
        self.received += 1
        if self.received < self.limit:
            self.pub.publish(data)


def hop_cost_us(hops: int, laps: int) -> np.ndarray:
    """Wall time per hop [us] of each of ``laps`` laps of the ring."""
    context = Context()
    rclpy.init(args=[], context=context, signal_handler_options=SignalHandlerOptions.NO)
    executor = make_executor(context)
    nodes = [Hop(i, hops, context) for i in range(hops)]
    for node in nodes:
        executor.add_node(node)
    while any(n.pub.get_subscription_count() < 1 for n in nodes):
        executor.spin_once(timeout_sec=0.05)
    message = JointStateWriter(LEG_NAMES, ('position',)).encode(0, [0.0] * 6)
    times = []
    try:
        for _ in range(laps):
            for node in nodes:
                node.received, node.limit = 0, 2
            nodes[0].received = 1     # the lap ends when hop 0 gets the message back
            start = time.perf_counter()
            nodes[0].pub.publish(message)
            while nodes[0].received < 2:
                executor.spin_once(timeout_sec=1.0)
            times.append((time.perf_counter() - start) / hops * 1e6)
    finally:
        executor.shutdown()
        for node in nodes:
            node.destroy_node()
        rclpy.shutdown(context=context)
    return np.array(times)


def offline_us_per_sample(duration_s: float) -> float:
    """The offline core's wall time per sample [us] on the defaults (MPMPC, seed 0)."""
    params = load_parameters()
    run_offline(params, 'mpmpc', 1.0, 0)        # compiles the plant's kernels first
    log = run_offline(params, 'mpmpc', duration_s, 0)
    return log.wall_s / len(log.t) * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--hops', type=int, default=8, help='nodes in the ring')
    parser.add_argument('--laps', type=int, default=2000, help='laps timed')
    parser.add_argument('--offline', type=float, default=60.0, help='simulated seconds of the offline core')
    args = parser.parse_args()
    with single_threaded_blas():
        hop = hop_cost_us(args.hops, args.laps)
        core = offline_us_per_sample(args.offline)
    per_hop = float(np.median(hop))
    print(f'# load average {os.getloadavg()[0]:.2f}, {args.hops} hops x {args.laps} laps in one process')
    print(f'hop (publish + raw callback): median {per_hop:.1f} us, p99 {np.percentile(hop, 99):.1f} us')
    print(f'offline core: {core:.0f} us per sample')
    print('| protocol | publishes | callbacks | messaging floor [us/sample] | + offline core | bound x real time |')
    print('|---|---|---|---|---|---|')
    for name, events in (('lockstep today', TODAY), ('self-clocked, monitor on 5 topics', SELF_CLOCKED)):
        floor = max(events['publishes'], events['callbacks']) * per_hop
        total = floor + core
        print(f"| {name} | {events['publishes']:g} | {events['callbacks']:g} | {floor:.0f} | {total:.0f} | "
              f'{1e4 / total:.1f}x |')


if __name__ == '__main__':
    main()
