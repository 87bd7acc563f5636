"""Benchmark of mpmpc-sweep: cases per minute with 1 and 2 workers, and the per-case overhead over bare runs.

Run with ``make bench`` (or ``python tests/benchmarks/bench_sweep.py --cases 16 --duration 30``). Figures
are printed, not asserted. Goals: 2 workers >= 1.8x one (on 2 free cores), overhead <= 5 % of a case.

* bare: the same cases one after another in this process, as ``mpmpc-sim`` runs them (``offline_sim.run``
  and ``sim_cli.summarize``), without the interpreter start-up a separate ``mpmpc-sim`` would add per case.
* sweep: ``mpmpc-sweep`` on an embedded LocalCluster, from the call to the end of its result loop (cluster
  start and the workers' imports included: a fixed cost per sweep, reported apart).
"""
from __future__ import annotations

import argparse
import os
import tempfile
import time

from mpmpc_bringup import sweep_cli
from mpmpc_bringup.sweep import ResultStore, run_case


def bare_seconds(planned, duration_s: float) -> float:
    start = time.perf_counter()
    for case, params, key in planned:
        run_case(params, case.controller, duration_s, key)
    return time.perf_counter() - start


def sweep_seconds(argv: list[str], workers: int) -> tuple[float, float]:
    """Wall time of a whole sweep and of its cluster start-up [s]."""
    with tempfile.TemporaryDirectory() as out:
        args = sweep_cli.build_parser().parse_args([*argv, '--out', out, '--workers', str(workers)])
        _, planned = sweep_cli.plan(args)
        start = time.perf_counter()
        client = sweep_cli.connect(args)
        client.wait_for_workers(workers)
        client.run(lambda: __import__('mpmpc_bringup.sweep'))     # the workers' imports: start-up, not work
        startup = time.perf_counter() - start
        cluster = client.cluster
        client.close()
        cluster.close()
        start = time.perf_counter()
        sweep_cli.run_sweep(args, planned, ResultStore(out))
        return time.perf_counter() - start, startup


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--cases', type=int, default=16, help='cases (seas x controllers), a multiple of 4')
    parser.add_argument('--duration', type=float, default=30.0, help='simulated seconds per case')
    args = parser.parse_args()
    seeds = max(1, args.cases // 4)
    argv = ['--hs', '1.0', '2.1', '--period', '5.4', '--heading', '165', '--seeds', str(seeds),
            '--duration', str(args.duration), '--controller', 'both']
    _, planned = sweep_cli.plan(sweep_cli.build_parser().parse_args([*argv, '--out', '.']))
    n = len(planned)
    print(f'mpmpc-sweep benchmark: {n} cases of {args.duration:g} s, {os.cpu_count()} cores '
          f'(load average {os.getloadavg()[0]:.1f}: other work on this machine slows every figure)')
    case, params, key = planned[0]
    run_case(params, case.controller, 8.0, key)            # imports and JIT cache: not a case's cost
    bare = bare_seconds(planned, args.duration)
    print(f'bare runs, one process:   {bare:7.1f} s = {bare / n:.2f} s a case, {60 * n / bare:6.1f} cases/min')
    results = {}
    for workers in (1, 2):
        wall, startup = sweep_seconds(argv, workers)
        results[workers] = wall
        print(f'sweep, {workers} worker(s):      {wall:7.1f} s = {60 * n / wall:6.1f} cases/min '
              f'(of which cluster start and imports ~{startup:.1f} s, a fixed cost per sweep)')
    overhead = (results[1] - bare) / bare
    print(f'2 workers / 1 worker: {results[1] / results[2]:.2f}x (goal >= 1.8x)')
    print(f'per-case overhead of the 1-worker sweep over the bare runs: {100 * overhead:.1f} % '
          f'({(results[1] - bare) / n * 1e3:.0f} ms a case, start-up included; goal <= 5 %)')


if __name__ == '__main__':
    main()
