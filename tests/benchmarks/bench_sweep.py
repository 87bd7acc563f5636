"""Benchmark of mpmpc-sweep: cases per minute with 1 and 2 workers, and the per-case overhead over bare runs.

Run with ``make bench`` (or ``python tests/benchmarks/bench_sweep.py --cases 16 --duration 30``). Figures
are printed, not asserted. Goals: 2 workers >= 1.8x one (on 2 free cores), overhead <= 5 % of a case.

* bare: the cases one after another in this process, as ``mpmpc-sim`` runs them (``offline_sim.run`` and
  ``metrics.summarize``), without the interpreter start-up a separate ``mpmpc-sim`` process adds per case.
* sweep: ``sweep_cli.run_sweep`` on an embedded LocalCluster: submitting, running, collecting and writing
  every row. The cluster's start (processes, imports, the JIT cache) is a fixed cost per sweep, timed apart.
"""
from __future__ import annotations

import argparse
import os
import tempfile
import time

from mpmpc_analysis import sweep_cli
from mpmpc_analysis.sweep import ResultStore, run_case
from mpmpc_common.cli_args import sweep_parser

WARM_UP_S = 8.0


def bare_seconds(planned, duration_s: float) -> float:
    start = time.perf_counter()
    for case, params, key in planned:
        run_case(params, case.controller, duration_s, key)
    return time.perf_counter() - start


def sweep_seconds(argv: list[str], workers: int) -> tuple[float, float, float]:
    """Wall time of a sweep's result loop, of its cluster's start-up and the sum of the cases' own wall
    times on their workers [s]."""
    with tempfile.TemporaryDirectory() as out:
        args = sweep_parser().parse_args([*argv, '--out', out, '--workers', str(workers)])
        _, planned = sweep_cli.plan(args)
        case, params, key = planned[0]
        start = time.perf_counter()
        client = sweep_cli.connect(args)
        client.wait_for_workers(workers)
        client.run(run_case, params, case.controller, WARM_UP_S, key)     # imports and JIT cache on every worker
        startup = time.perf_counter() - start
        try:
            start = time.perf_counter()
            store = ResultStore(out)
            sweep_cli.run_sweep(args, planned, store, client)
            wall = time.perf_counter() - start
            return wall, startup, sum(r['timing.case_wall_s'] for r in store.rows.values())
        finally:
            cluster = client.cluster
            client.close()
            cluster.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--cases', type=int, default=16, help='cases (seas x controllers), a multiple of 4')
    parser.add_argument('--duration', type=float, default=30.0, help='simulated seconds per case')
    args = parser.parse_args()
    argv = ['--hs', '1.0', '2.1', '--period', '5.4', '--heading', '165', '--seeds', str(max(1, args.cases // 4)),
            '--duration', str(args.duration), '--controller', 'both']
    _, planned = sweep_cli.plan(sweep_parser().parse_args([*argv, '--out', '.']))
    n = len(planned)
    print(f'mpmpc-sweep benchmark: {n} cases of {args.duration:g} s, {os.cpu_count()} cores, load average '
          f'{os.getloadavg()[0]:.1f} at the start (other work on this machine slows every figure)')
    case, params, key = planned[0]
    run_case(params, case.controller, WARM_UP_S, key)             # imports and JIT cache: not a case's cost
    bare = bare_seconds(planned, args.duration)
    print(f'bare runs, one process: {bare:6.1f} s = {bare / n:.2f} s a case = {60 * n / bare:6.1f} cases/min')
    walls = {}
    for workers in (1, 2):
        walls[workers], startup, in_cases = sweep_seconds(argv, workers)
        print(f'sweep, {workers} worker(s):    {walls[workers]:6.1f} s = {60 * n / walls[workers]:6.1f} cases/min '
              f'(cluster start-up before it: {startup:.1f} s, once per sweep)')
        # Measured within the same sweep, so under the same load: the cases' own time vs the sweep's.
        overhead = walls[workers] * workers - in_cases
        print(f'   cases on their workers: {in_cases:6.1f} s; sweep overhead {1e3 * overhead / n:+.0f} ms a case = '
              f'{100 * overhead / in_cases:+.1f} % (goal <= 5 %); workers busy '
              f'{100 * in_cases / (workers * walls[workers]):.0f} % of the loop')
    print(f'2 workers / 1 worker: {walls[1] / walls[2]:.2f}x (goal >= 1.8x)')
    print(f'1-worker sweep vs bare runs in this process: {100 * (walls[1] - bare) / bare:+.1f} % '
          '(bare and sweep run at different moments: compare only on a quiet machine)')
    print(f'load average at the end: {os.getloadavg()[0]:.1f}')


if __name__ == '__main__':
    main()
