"""What a late forecast's sample steps on, against the ship's true attitude: the fresh forecast, an older one
moved on (``SampleSchedule.moved_on_forecast``) and traditional MPC's reference held at the measured attitude.

Offline runs of the defaults (MPMPC); over the samples the MPC tracks (N_d + 1 .. N_d + N_p of the horizon),
the p99 and max over the run of each sample's largest error [deg]. Figures, not asserted.

    python tests/benchmarks/bench_forecast_reuse.py [--duration 200] [--seeds 0 1] [--ages 1 2 3 5 8]
"""
from __future__ import annotations

import argparse

import numpy as np

from mpmpc_analysis import offline_sim
from mpmpc_common.parameters import load_parameters
from mpmpc_controller.sample_schedule import SampleSchedule


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--duration', type=float, default=200.0, help='simulated seconds (default 200)')
    parser.add_argument('--seeds', type=int, nargs='+', default=[0, 1], help='sea seeds (default 0 1)')
    parser.add_argument('--ages', type=int, nargs='+', default=[1, 2, 3, 5, 8],
                        help='samples the reused forecast is older (default 1 2 3 5 8)')
    args = parser.parse_args()
    params = load_parameters()
    dt_ns = int(round(params['timing.sample_time_s'] * 1e9))
    delay = params['controller.model.delay_steps']
    settle = int(round(params['sim.settle_s'] / params['timing.sample_time_s']))
    print(f"{'seed':>4s}  {'reference':42s} {'p99 deg':>8s} {'max deg':>8s}")
    for seed in args.seeds:
        log = offline_sim.run(params, 'mpmpc', args.duration, seed)
        horizon = log.forecast.shape[1]
        first = max(int(np.flatnonzero(np.isfinite(log.forecast).all(axis=(1, 2)))[0]) + max(args.ages), settle)
        ks = np.arange(first, len(log.t) - horizon - 1)
        truth = np.stack([log.truth[ks + j + 1] for j in range(horizon)], axis=1)     # (m, H, 2)

        def row(name: str, reference: np.ndarray) -> None:
            error = np.degrees(np.abs(reference - truth)[:, delay:, :].max(axis=(1, 2)))
            print(f'{seed:4d}  {name:42s} {np.percentile(error, 99):8.4f} {error.max():8.4f}')
        row('fresh forecast', log.forecast[ks])
        for age in args.ages:
            schedule = SampleSchedule(False, dt_ns, 0, 0, 0, 0, lambda forecast: True, age)
            moved = np.empty((ks.size, horizon, 2))
            for i, k in enumerate(ks):                   # sample k's forecast late: k - age's is the newest
                schedule.add_forecast((k - age) * dt_ns, log.forecast[k - age])
                moved[i] = schedule.moved_on_forecast(k * dt_ns)
            row(f'forecast {age} samples old, moved on', moved)
        row('traditional MPC: the measured attitude held', np.repeat(log.measured[ks][:, None, :], horizon, axis=1))


if __name__ == '__main__':
    main()
