"""Benchmark of the offline simulator: per-stage step times and the real-time factor.

Run with ``make bench``. Figures are printed, not asserted: timing on a shared
2-core machine is noisy, so compare ratios within one run.
"""
import argparse
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from mpmpc_analysis.offline_sim import STAGES, run
from mpmpc_common.blas import single_threaded_blas
from mpmpc_common.parameters import DEFAULTS_PATH, load_parameters
from mpmpc_plant.hydraulic_plant import HydraulicPlant

GOALS_US = {'predictor': 100.0, 'controller': 200.0}
QP_GOAL_US = 300.0
HYDRAULIC_GOAL_P99_US = 1000.0
OFFLINE_GOAL = {'hydraulic': 30.0, 'linear': 100.0}           # real-time factors
SIM_GOAL = 100.0                                                # mpmpc-sim on the defaults (issue 13)
REPO = Path(__file__).resolve().parents[2]
# Where the constraints bind: a rougher sea, and limits the QP has to meet (README: constrained MPC).
BINDING = REPO / 'config' / 'examples' / 'rough_sea_tight_limits.yaml'
LINEAR_REFERENCE = DEFAULTS_PATH.parent / 'linear_reference.yaml'


def bench_hydraulic_plant(params, steps: int = 5000) -> None:
    """Step time of the hydraulic plant (six HDUs and the platform, one sample) on a rolling ship."""
    start = time.perf_counter()
    plant = HydraulicPlant.from_params(params, (0.0, 0.0))
    plant.step(np.zeros(6), (0.0, 0.0))
    first_s = time.perf_counter() - start
    rng = np.random.default_rng(0)
    commands = rng.normal(0.0, 1.0, (steps, 6))
    ns = np.empty(steps)
    clock = time.perf_counter_ns
    for k in range(steps):
        attitude = (0.03 * np.sin(0.8 * k * 0.01), 0.02 * np.sin(0.6 * k * 0.01))
        t0 = clock()
        plant.step(commands[k], attitude)
        ns[k] = clock() - t0
    us = ns / 1e3
    accepted, rejected, _ = plant.step_counts / (steps + 1)
    print(f"hydraulic plant step (tolerance {params['plant.hydraulic.tolerance']:g}: {accepted:.1f} steps and "
          f'{rejected:.2f} rejected a sample): p50 {np.percentile(us, 50):.1f} us, '
          f'p99 {np.percentile(us, 99):.1f} us (goal p99 <= {HYDRAULIC_GOAL_P99_US:.0f}); first build and step '
          f'{first_s:.2f} s (JIT compile, or the numba cache)')


def bench_sim_cli(duration_s: float) -> None:
    """``mpmpc-sim`` on the defaults as a user runs it, with and without OPENBLAS_NUM_THREADS in its environment,
    and without its pipeline (the ship side in a second process, on by default with 2+ CPUs)."""
    print(f'mpmpc-sim --duration {duration_s:g} (both controllers, hydraulic plant), own process '
          f'(goal >= {SIM_GOAL:.0f}x)')
    for label, blas_threads, options in (('OPENBLAS_NUM_THREADS=1', '1', []), ('OPENBLAS_NUM_THREADS unset', None, []),
                                         ('--no-pipeline', None, ['--no-pipeline'])):
        env = {k: v for k, v in os.environ.items() if k != 'OPENBLAS_NUM_THREADS'}
        if blas_threads is not None:
            env['OPENBLAS_NUM_THREADS'] = blas_threads
        out = subprocess.run([sys.executable, '-m', 'mpmpc_analysis.sim_cli', '--duration', f'{duration_s:g}',
                              *options], env=env, capture_output=True, text=True, check=True).stdout
        line = next(line for line in out.splitlines() if line.startswith('real-time factor'))
        factor = re.match(r'real-time factor (\d+)x', line).group(1)
        print(f'  {label:28s} {factor:>5s}x   ({line})')


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--duration', type=float, default=200.0)
    parser.add_argument('--seed', type=int, default=0)
    args = parser.parse_args()
    load = os.getloadavg()
    print(f'load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} on {os.cpu_count()} cores (timing is '
          'indicative when it exceeds ~1)')
    params = load_parameters()
    bench_sim_cli(args.duration)
    with single_threaded_blas():
        bench_hydraulic_plant(params)
    print(f'offline simulator, {args.duration:g} s simulated per controller, seed {args.seed}')
    print(f"{'plant':10s} {'controller':10s} {'stage':11s} {'p50 us':>8s} {'p99 us':>8s} {'max us':>9s} "
          f"{'goal p99':>9s}")
    for plant, p in (('hydraulic', params), ('linear', load_parameters(LINEAR_REFERENCE))):
        for mode in ('mpc', 'mpmpc'):
            log = run(p, mode, args.duration, args.seed)
            for stage in STAGES:
                us = log.step_ns[stage] / 1e3
                goal = GOALS_US.get(stage)
                print(f'{plant:10s} {mode:10s} {stage:11s} {np.percentile(us, 50):8.1f} {np.percentile(us, 99):8.1f} '
                      f"{us.max():9.1f} {'<= %.0f' % goal if goal else '':>9s}")
            print(f'{plant:10s} {mode:10s} real-time factor {args.duration / log.wall_s:.0f}x '
                  f'(goal >= {OFFLINE_GOAL[plant]:.0f}x), loop {log.wall_s:.2f} s wall')
    print('controller step (IK of the poses + six MPC loops) per controller.constraints')
    print(f"{'sea':8s} {'controller':10s} {'constraints':11s} {'p50 us':>8s} {'p99 us':>8s} {'max us':>9s} "
          f"{'goal p99':>9s}")
    for sea, path in (('default', None), ('binding', BINDING)):
        for mode in ('mpc', 'mpmpc'):
            for constraints in ('none', 'clip', 'qp'):
                p = load_parameters(path, {'controller.constraints': constraints})
                us = run(p, mode, args.duration, args.seed).step_ns['controller'] / 1e3
                goal = f'<= {QP_GOAL_US:.0f}' if constraints == 'qp' else ''
                print(f'{sea:8s} {mode:10s} {constraints:11s} {np.percentile(us, 50):8.1f} '
                      f'{np.percentile(us, 99):8.1f} {us.max():9.1f} {goal:>9s}')


if __name__ == '__main__':
    main()
