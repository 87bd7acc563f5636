"""The hydraulic plant's integrator: cost and accuracy against its tolerance, on a run's own commands.

The valve commands and ship attitudes of the default MPMPC run (``offline_sim``) are replayed open loop
through fresh plants at each tolerance; each is scored against the same replay at a tolerance 1e5 times
tighter than the default (its own error there is below what is printed).

    python tests/benchmarks/bench_plant_integrator.py [--duration 30] [--tolerances 1e-5 1e-6 1e-7]
"""
from __future__ import annotations

import argparse
import os
import time

import numpy as np

from mpmpc_analysis.offline_sim import run
from mpmpc_common.blas import single_threaded_blas
from mpmpc_common.parameters import load_parameters
from mpmpc_plant import hydraulic_plant as hp
from mpmpc_plant.hydraulic_plant import HydraulicPlant


def replay(params: dict, valve: np.ndarray, attitude: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                                          np.ndarray]:
    """Legs (n, 6) [m], pressures (n, 12) [Pa], step times (n,) [us] and step counts (3,) of one replay."""
    plant = HydraulicPlant.from_params(params, tuple(attitude[0]))
    n = len(valve)
    legs, pressures, us = np.empty((n, 6)), np.empty((n, 12)), np.empty(n)
    clock = time.perf_counter_ns
    for k in range(n):
        t0 = clock()
        legs[k] = plant.step(valve[k], tuple(attitude[k]))
        us[k] = (clock() - t0) / 1e3
        pressures[k] = plant.pressures_pa.ravel()
    return legs, pressures, us, plant.step_counts


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--duration', type=float, default=30.0, help='simulated seconds (default 30)')
    parser.add_argument('--tolerances', type=float, nargs='+', default=[1e-5, 1e-6, 1e-7])
    args = parser.parse_args()
    params = load_parameters()
    default = params['plant.hydraulic.tolerance']
    with single_threaded_blas():
        log = run(params, 'mpmpc', args.duration, params['sea.seed'])
        reference = replay({**params, 'plant.hydraulic.tolerance': default * 1e-5}, log.valve, log.truth)
        print(f'load average {os.getloadavg()[0]:.2f}; {len(log.valve)} samples of the default MPMPC run, '
              f'replayed open loop; errors against tolerance {default * 1e-5:g}')
        print(f"{'tolerance':>10} {'steps':>6} {'rejected':>8} {'forced':>6} {'p50 us':>7} {'p99 us':>7} "
              f"{'legs max um':>11} {'pressure max Pa':>15}")
        for tolerance in args.tolerances:
            legs, pressures, us, counts = replay({**params, 'plant.hydraulic.tolerance': tolerance}, log.valve,
                                                 log.truth)
            n = len(us)
            print(f'{tolerance:>10g} {counts[hp.STEPS_ACCEPTED] / n:>6.2f} {counts[hp.STEPS_REJECTED] / n:>8.3f} '
                  f'{counts[hp.STEPS_FORCED]:>6d} {np.percentile(us, 50):>7.1f} {np.percentile(us, 99):>7.1f} '
                  f'{np.abs(legs - reference[0]).max() * 1e6:>11.4f} {np.abs(pressures - reference[1]).max():>15.1f}'
                  + ('  (default)' if tolerance == default else ''))


if __name__ == '__main__':
    main()
