"""Benchmark of the ROS 2 graph: real-time rate, deadlines and latency; lockstep speed.

Run with ``make bench``. Real time: each configuration runs ``--realtime``
seconds of wall clock at 100 Hz; the IMU -> valve-command latency is measured
where the command arrives (stamp of the IMU sample to arrival). Lockstep: the
speed-up over real time of ``--lockstep`` simulated seconds. Each configuration
runs in a fresh launcher process, so no run inherits another's heap or threads.
Figures are printed, not asserted.
"""
import argparse
import os
import subprocess
import sys

CONFIGS = [(in_process, lockstep) for in_process in (True, False) for lockstep in (False, True)]


def run_one(in_process: bool, lockstep: bool, duration: float) -> None:
    from mpmpc_bringup.graph_runner import run_graph
    from mpmpc_common.parameters import load_parameters
    run = run_graph(load_parameters(), 'mpmpc', duration, lockstep, in_process)
    g, lat = run.graph, run.graph['latency_ms']
    fmt = (lambda v: f'{v:8.3f}' if v is not None else f"{'-':>8s}")
    print(f"{g['clock']:9s} {g['processes']:9d} {g['rate_hz']:9.3f} {g['deadline_misses']:7d} "
          f"{fmt(lat['p50'])} {fmt(lat['p99'])} {fmt(lat['max'])} {duration / run.log.wall_s:11.1f}", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--realtime', type=float, default=60.0, help='wall seconds per real-time run')
    parser.add_argument('--lockstep', type=float, default=20.0, help='simulated seconds per lockstep run')
    parser.add_argument('--only', type=int, choices=range(len(CONFIGS)), help=argparse.SUPPRESS)
    args = parser.parse_args()
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    if args.only is not None:
        in_process, lockstep = CONFIGS[args.only]
        run_one(in_process, lockstep, args.lockstep if lockstep else args.realtime)
        return
    print(f"{'clock':9s} {'processes':>9s} {'rate Hz':>9s} {'misses':>7s} {'lat p50':>8s} {'lat p99':>8s} "
          f"{'lat max':>8s} {'x real time':>11s}", flush=True)
    for i in range(len(CONFIGS)):
        subprocess.run([sys.executable, __file__, '--only', str(i), '--realtime', str(args.realtime),
                        '--lockstep', str(args.lockstep)], check=True)
    print('latencies in ms; goals: rate within 0.5 % of 100 Hz, 0 misses, p99 <= 2 ms, lockstep >= 20x')


if __name__ == '__main__':
    main()
