"""The forecast methods side by side (``predictor.method``): eq. 3 error, MPMPC max leg error, step time.

Each method drives MPMPC through the offline simulator on the same seas: seeds 0-4 of the default
sea and two other sea states (``config/examples/``), on the linear reference and the hydraulic plant.
MPC, which uses no forecast, is run once per sea and plant for the ratio. ``--noise`` instead
sweeps the IMU noise on one sea (the bound of docs/predictor.md); ``--step-times`` times each
method alone on one sea's IMU samples. Figures are printed (and written
with ``--json``), not asserted: step times on a shared 2-core machine are noisy.
"""
import argparse
import json
import math
import time
from pathlib import Path

import numpy as np

from mpmpc_analysis import metrics
from mpmpc_analysis.offline_sim import run
from mpmpc_common.blas import single_threaded_blas
from mpmpc_common.geometry import PlatformGeometry
from mpmpc_common.parameters import DEFAULTS_PATH, load_parameters, read_ros_yaml
from mpmpc_predictor.motion_predictor import METHODS, MotionPredictor, filter_lag_samples
from mpmpc_ship_sim.imu import ImuSensor
from mpmpc_ship_sim.ship_motion import ShipMotion, ship_rngs

REPO = Path(__file__).resolve().parents[2]
SEAS = {'default': None, 'calm_sea': REPO / 'config' / 'examples' / 'calm_sea.yaml',
        'quartering_sea': REPO / 'config' / 'examples' / 'quartering_sea.yaml'}
PLANTS = {'linear': read_ros_yaml(DEFAULTS_PATH.parent / 'linear_reference.yaml'), 'hydraulic': {}}
GOAL_P99_US = 100.0
# Each method at its own settings: the Kalman filter has no lag, so its AR lags span the horizon alone.
METHOD_OVERRIDES = {'ar': {}, 'kalman': {'predictor.lag_spacing': 16}, 'wiener': {}}


def scores(params: dict, mode: str, duration_s: float) -> dict:
    """One offline run of ``mode``: eq. 3 (pooled) and the max leg error after the settling time."""
    log = run(params, mode, duration_s, params['sea.seed'])
    dt = params['timing.sample_time_s']
    first = int(math.ceil(params['sim.settle_s'] / dt))
    geometry = PlatformGeometry.from_params(params)
    ctrl = metrics.controller_scores(geometry, log.legs, log.reference, log.truth,
                                     params['ship.rotation_centre_depth_m'], first, log.valve, dt)
    doc = {'error_max_mm': ctrl['error_max_mm'], 'error_rms_mm': ctrl['error_rms_mm']}
    if mode == 'mpmpc':
        pred = metrics.prediction_scores(log.truth, log.filtered, log.forecast, log.orders, first,
                                         filter_lag_samples(params))
        step_us = log.step_ns['predictor'] / 1e3
        doc.update(mu_roll=pred['mu_percent_vs_true']['roll'], mu_pitch=pred['mu_percent_vs_true']['pitch'],
                   step_p50_us=float(np.percentile(step_us, 50)), step_p99_us=float(np.percentile(step_us, 99)))
    return doc


def compare(seeds: list[int], seas: list[str], methods: list[str], duration_s: float) -> list[dict]:
    rows = []
    print(f"{'sea':15s} {'seed':>4s} {'plant':9s} {'method':7s} {'mu roll %':>9s} {'mu pitch %':>10s} "
          f"{'MPMPC max mm':>12s} {'MPC max mm':>10s} {'ratio':>6s} {'p50 us':>7s} {'p99 us':>7s}", flush=True)
    for sea in seas:
        for seed in (seeds if sea == 'default' else seeds[:1]):
            for plant, plant_params in PLANTS.items():
                overrides = {**plant_params, **({} if SEAS[sea] is None else read_ros_yaml(SEAS[sea])),
                             'sea.seed': seed}
                mpc = scores(load_parameters(None, overrides), 'mpc', duration_s)['error_max_mm']
                for method in methods:
                    method_overrides = {**overrides, **METHOD_OVERRIDES[method], 'predictor.method': method}
                    doc = scores(load_parameters(None, method_overrides), 'mpmpc', duration_s)
                    rows.append({'sea': sea, 'seed': seed, 'plant': plant, 'method': method,
                                 'mpc_error_max_mm': mpc, **doc})
                    print(f"{sea:15s} {seed:4d} {plant:9s} {method:7s} {doc['mu_roll']:9.3f} {doc['mu_pitch']:10.3f} "
                          f"{doc['error_max_mm']:12.3f} {mpc:10.3f} {mpc / doc['error_max_mm']:6.1f} "
                          f"{doc['step_p50_us']:7.1f} {doc['step_p99_us']:7.1f}", flush=True)
    return rows


def noise_sweep(noises: list[float], methods: list[str], duration_s: float) -> list[dict]:
    rows = []
    print(f"{'noise deg':>9s} {'method':7s} {'mu roll %':>9s} {'mu pitch %':>10s} {'MPMPC max mm':>12s}  "
          '(default sea, seed 0, linear plant)', flush=True)
    for noise in noises:
        for method in methods:
            params = load_parameters(None, {**PLANTS['linear'], **METHOD_OVERRIDES[method], 'imu.noise_deg': noise,
                                            'predictor.method': method})
            doc = scores(params, 'mpmpc', duration_s)
            rows.append({'noise_deg': noise, 'method': method, **doc})
            print(f"{noise:9.4f} {method:7s} {doc['mu_roll']:9.3f} {doc['mu_pitch']:10.3f} {doc['error_max_mm']:12.3f}",
                  flush=True)
    return rows


def step_times(methods: list[str], duration_s: float) -> None:
    """Each method alone on the IMU samples of the default sea (seed 0): update p50 / p99 and the
    re-selection or refit (maintain, off the chain in the node) per call."""
    params = load_parameters()
    ship_rng, imu_rng = ship_rngs(0)
    ship, imu = ShipMotion.from_params(params, ship_rng), ImuSensor.from_params(params, imu_rng)
    dt = params['timing.sample_time_s']
    samples = [imu.measure(*ship.attitude(k * dt), k) for k in range(int(round(duration_s / dt)))]
    clock = time.perf_counter_ns
    print(f"{'method':7s} {'update p50 us':>13s} {'p99 us':>8s} {'max us':>8s} {'maintain calls':>14s} "
          f"{'p50 us':>8s} {'max us':>8s}  (predictor alone, default sea, seed 0)")
    with single_threaded_blas():
        for method in methods:
            predictor = MotionPredictor.from_params(load_parameters(None, {**METHOD_OVERRIDES[method],
                                                                         'predictor.method': method}))
            update_ns, maintain_ns = [], []
            for roll, pitch in samples:
                t0 = clock()
                predictor.update(roll, pitch)
                t1 = clock()
                update_ns.append(t1 - t0)
                if predictor.maintenance_due:
                    predictor.maintain()
                    maintain_ns.append(clock() - t1)
            u, m = np.array(update_ns) / 1e3, np.array(maintain_ns) / 1e3
            print(f'{method:7s} {np.percentile(u, 50):13.1f} {np.percentile(u, 99):8.1f} {u.max():8.1f} {m.size:14d} '
                  f'{np.percentile(m, 50):8.1f} {m.max():8.1f}', flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--duration', type=float, default=200.0)
    parser.add_argument('--seeds', type=int, nargs='+', default=[0, 1, 2, 3, 4])
    parser.add_argument('--seas', nargs='+', choices=list(SEAS), default=list(SEAS))
    parser.add_argument('--methods', nargs='+', choices=METHODS, default=list(METHODS))
    parser.add_argument('--noise', type=float, nargs='+', help='IMU noise half-widths [deg] to sweep instead')
    parser.add_argument('--json', help='write the rows here')
    parser.add_argument('--step-times', action='store_true', help='time each method alone instead')
    args = parser.parse_args()
    if args.step_times:
        step_times(args.methods, args.duration)
        return
    if args.noise:
        rows = noise_sweep(args.noise, args.methods, args.duration)
    else:
        rows = compare(args.seeds, args.seas, args.methods, args.duration)
        worst = {m: max(r['step_p99_us'] for r in rows if r['method'] == m) for m in args.methods}
        print('worst predictor step p99 [us] (goal <= %.0f): ' % GOAL_P99_US
              + ', '.join(f'{m} {v:.1f}' for m, v in worst.items()))
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))


if __name__ == '__main__':
    main()
