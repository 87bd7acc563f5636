"""Benchmark of the ROS 2 graph: real-time rate, deadlines and latency; lockstep speed.

Run with ``make bench``. Real time: each configuration runs ``--realtime``
seconds of wall clock at 100 Hz; the IMU -> valve-command latency is measured
where the plant receives the command (stamp of the IMU sample to arrival), and
a missed deadline is a command that comes after the plant's tick due to apply it
(``input_checks.command_deadline_ns``). Two more tables run five processes in
real time beside two busy processes, without and with ``--rt-priority``. Lockstep: the
speed-up over real time of ``--lockstep`` simulated seconds. Each real-time run is
set beside the offline run of its seed (which lockstep equals) on the same samples
of the sea: its max leg error there (``offl mm``), how far apart the two runs' legs
are (``legs Δ mm``), and the samples the ship's timer published late and skipped. Each configuration
runs in a fresh launcher process, so no run inherits another's heap or threads.
Figures are printed, not asserted.

Beside each real-time run, a probe process measures the machine itself: how
late a bare 100 Hz sleep loop wakes (no ROS, no work) and the share of CPU
time the hypervisor stole (``/proc/stat``). A probe waking more than a period
late means the machine, not the graph, stalled for that long.

A second table runs the same configurations with the algorithms replaced by
constants (``null_algorithms.py``): the nodes, messages, clocks and
bookkeeping alone, the bound on what faster algorithm code could reach.
"""
import argparse
import contextlib
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np

PERIOD_S = 0.01

CONFIGS = [(in_process, lockstep) for in_process in (True, False) for lockstep in (False, True)]


def cpu_jiffies() -> tuple[int, int] | None:
    """(stolen, total) CPU time of the machine so far [jiffies], or None without /proc/stat."""
    try:
        with open('/proc/stat') as f:
            fields = [int(v) for v in f.readline().split()[1:9]]
    except (OSError, ValueError):
        return None
    return fields[7], sum(fields)


def probe() -> None:
    """Until SIGTERM: wake every 10 ms on an absolute schedule; then print lateness and steal as JSON."""
    stop = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(True))
    start_jiffies, late = cpu_jiffies(), []
    deadline = time.monotonic()
    while not stop:
        deadline += PERIOD_S
        time.sleep(max(0.0, deadline - time.monotonic()))
        now = time.monotonic()
        late.append(now - deadline)
        if now - deadline > PERIOD_S:          # a stall: start again from now, as a timer would
            deadline = now
    end_jiffies = cpu_jiffies()
    late.sort()
    steal = (None if start_jiffies is None or end_jiffies is None
             else 100.0 * (end_jiffies[0] - start_jiffies[0]) / max(1, end_jiffies[1] - start_jiffies[1]))
    print(json.dumps({'steal_percent': steal, 'late_p99_ms': 1e3 * late[int(0.99 * (len(late) - 1))],
                      'late_max_ms': 1e3 * late[-1], 'stalls': sum(v > PERIOD_S for v in late)}), flush=True)


def fmt(value: float | None, width: int = 8, digits: int = 3) -> str:
    return f'{value:{width}.{digits}f}' if value is not None else '-'.rjust(width)


def offline_on_the_same_samples(params: dict, log) -> tuple[float, float]:
    """The offline run of the seed (lockstep equals it) over the samples a real-time run's log holds.

    Returns its max leg error over the same scored samples and the largest difference of the two
    runs' legs [mm]. A real-time run that met every deadline and skipped no sample is the same run.
    """
    from mpmpc_analysis.offline_sim import run
    dt = params['timing.sample_time_s']
    steps = np.round(log.t / dt).astype(int)
    first = int(np.ceil(params['sim.settle_s'] / dt))
    offline = run(params, log.mode, (steps[-1] + 1) * dt, params['sea.seed'])
    take = steps[first:]
    error_mm = np.abs(offline.legs[take] - offline.reference[take]) * 1e3
    return float(error_mm.max()), float(np.nanmax(np.abs(log.legs[first:] - offline.legs[take])) * 1e3)


def run_one(in_process: bool, lockstep: bool, duration: float, stand_ins: bool, hogs: int = 0,
            rt_priority: int = 0) -> None:
    import null_algorithms
    from mpmpc_analysis.metrics import summarize
    from mpmpc_bringup.graph_runner import run_graph
    from mpmpc_common.parameters import load_parameters
    from mpmpc_common.realtime import apply_realtime, realtime_argv
    node_command = [sys.executable, null_algorithms.__file__] if stand_ins else [sys.executable]
    # The probe and the busy processes at normal priority: started before this process turns real-time
    # (a child inherits SCHED_FIFO; two busy loops at FIFO 50 would take both cores).
    machine = None if lockstep else subprocess.Popen([sys.executable, __file__, '--probe'], stdout=subprocess.PIPE,
                                                     text=True)
    busy = [subprocess.Popen([sys.executable, '-c', 'while True: pass']) for _ in range(hogs)]
    for warning in apply_realtime(rt_priority):
        print(f'warning: {warning}', file=sys.stderr)
    params = load_parameters()
    try:
        with null_algorithms.replaced_algorithms() if stand_ins else contextlib.nullcontext():
            run = run_graph(params, 'mpmpc', duration, lockstep, in_process, node_command=node_command,
                            node_args=realtime_argv(rt_priority, None))
    finally:
        for hog in busy:
            hog.kill()
        if machine is not None:
            machine.terminate()
            report = json.loads(machine.communicate()[0] or 'null')
    g, lat = run.graph, run.graph['latency_ms']
    scores = summarize(params, {'mpmpc': run.log}, duration, params['sea.seed'], timing={})['controllers']['mpmpc']
    line = (f"{g['clock']:9s} {g['processes']:9d} {g['rate_hz']:9.3f} {g['deadline_misses']:7d} "
            f"{fmt(lat['p50'])} {fmt(lat['p99'])} {fmt(lat['max'])} {duration / run.log.wall_s:11.1f} "
            f"{scores['fallback_steps']:8d} {fmt(scores['error_max_mm'], 7)}")
    if not lockstep:
        offline_mm, legs_apart_mm = offline_on_the_same_samples(params, run.log)
        ship = run.node_values['ship_sim']
        late_skipped = f"{int(ship.get('late_samples', 0))}/{int(ship.get('skipped_samples', 0))}"
        line += f" {fmt(offline_mm, 7)} {fmt(legs_apart_mm, 9, 4)} {late_skipped:>12s}"
    if machine is not None and report:
        line += (f" {fmt(report['steal_percent'], 7, 1)} {fmt(report['late_p99_ms'])} "
                 f"{fmt(report['late_max_ms'])} {report['stalls']:7d}")
    print(line, flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--realtime', type=float, default=60.0, help='wall seconds per real-time run')
    parser.add_argument('--lockstep', type=float, default=20.0, help='simulated seconds per lockstep run')
    parser.add_argument('--only', type=int, choices=range(len(CONFIGS)), help=argparse.SUPPRESS)
    parser.add_argument('--null-algorithms', action='store_true', help=argparse.SUPPRESS)
    parser.add_argument('--probe', action='store_true', help=argparse.SUPPRESS)
    parser.add_argument('--hogs', type=int, default=0, help=argparse.SUPPRESS)
    parser.add_argument('--rt-priority', type=int, default=0, help=argparse.SUPPRESS)
    parser.add_argument('--rt-table-only', action='store_true',
                        help='only the table of five processes beside a CPU hog, without and with --rt-priority')
    args = parser.parse_args()
    if args.probe:
        probe()
        return
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    if args.only is not None:
        in_process, lockstep = CONFIGS[args.only]
        run_one(in_process, lockstep, args.lockstep if lockstep else args.realtime, args.null_algorithms,
                args.hogs, args.rt_priority)
        return
    header = (f"{'clock':9s} {'processes':>9s} {'rate Hz':>9s} {'misses':>7s} {'lat p50':>8s} {'lat p99':>8s} "
              f"{'lat max':>8s} {'x real time':>11s} {'fallback':>8s} {'err mm':>7s} {'offl mm':>7s} {'legs Δ mm':>9s} "
              f"{'late/skipped':>12s} {'steal %':>7s} "
              f"{'bare p99':>8s} {'bare max':>8s} {'stalls':>7s}")
    five_realtime = CONFIGS.index((False, False))
    tables = [('the graph', [], range(len(CONFIGS))),
              ('the same graph, algorithms replaced by constants', ['--null-algorithms'], range(len(CONFIGS))),
              ('five processes beside two busy processes (CPU hogs at normal priority)', ['--hogs', '2'],
               [five_realtime]),
              ('the same with --rt-priority 50 (SCHED_FIFO, mlockall)', ['--hogs', '2', '--rt-priority', '50'],
               [five_realtime])]
    for title, flags, configs in tables[2:] if args.rt_table_only else tables:
        print(title, header, sep='\n', flush=True)
        for i in configs:
            subprocess.run([sys.executable, __file__, '--only', str(i), '--realtime', str(args.realtime),
                            '--lockstep', str(args.lockstep), *flags], check=True)
    print('latencies in ms; goals: rate within 0.5 % of 100 Hz, 0 misses, p99 <= 2 ms, lockstep >= 20x;')
    print('fallback: MPMPC samples after sim.settle_s run as MPC (goal 0); err mm: MPMPC max leg error')
    print('machine during each real-time run: CPU time stolen by the hypervisor, and how late a bare 100 Hz')
    print('sleep loop woke (p99, max in ms; stalls = wake-ups more than a period late)')


if __name__ == '__main__':
    main()
