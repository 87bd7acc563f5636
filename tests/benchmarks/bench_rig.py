"""The scenario table of the realistic rig (issue 26): each rig effect alone, then all of them.

Rows: the ideal world (the defaults), each effect of ``config/examples/rig.yaml`` alone, the whole
rig (rig seeds 0-2), the rig with a 12 L/min pump (rig seeds 0-2) and the rig on sea seeds 1 and 2
(the ``seed`` column: the rig's seed, in ``rig_other_seas`` the sea's). Each row runs MPC and MPMPC
(the default predictor) offline for ``--duration`` seconds on sea seed 0 (but ``rig_other_seas``),
twice: with the controller as shipped (compensation off: eq. 10 for every leg, the predictor not told
the IMU's latency) and compensated the way a commissioning engineer would:
``mpmpc-identify --legs all`` on that world gives each leg's gains, delay and valve overlap
(deadband inverse), and the predictor is told the IMU's datasheet latency.

Columns: max leg error of MPC and MPMPC against the legs for the true attitude, their ratio, and
against the legs for the attitude the IMU reports without its white noise (truth + bias +
Gauss-Markov noise: what a perfect controller with this sensor would hold); MPMPC's residual roll
and pitch rms; the tilt the sensor's own error causes (rms of sensed - true attitude). Figures are
printed (and written with ``--json``), not asserted.

    python tests/benchmarks/bench_rig.py [--rows rig valve_overlap ...] [--duration 200] [--json out/rig.json]
    python tests/benchmarks/bench_rig.py --pump-demand     # the rig's pump flow (rough_sea's rms demand)
    python tests/benchmarks/bench_rig.py --supply-budget   # can the rig's supply feed perfect tracking?
"""
from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import yaml

from mpmpc_analysis import metrics
from mpmpc_analysis.offline_sim import run
from mpmpc_common.geometry import PlatformGeometry
from mpmpc_common.kinematics import residual_motion, stabilizing_leg_lengths
from mpmpc_common.parameters import load_parameters, nest, read_ros_yaml

REPO = Path(__file__).resolve().parents[2]
RIG = REPO / 'config' / 'examples' / 'rig.yaml'
ROUGH_SEA = REPO / 'config' / 'examples' / 'rough_sea.yaml'

# Each effect of the rig alone: the rig file's keys with these prefixes.
EFFECTS = {
    'valve_overlap': ('plant.valve.overlap',),
    'valve_hysteresis': ('plant.valve.hysteresis',),
    'valve_null_bias': ('plant.valve.null_bias',),
    'leg_spread': ('rig.flow_gain_spread', 'rig.friction_spread', 'rig.leakage_spread'),
    'late_leg': ('rig.late_legs',),
    'payload': ('plant.platform.payload_',),
    'supply': ('plant.supply.',),
    'imu': ('imu.',),
    'leg_sensor': ('plant.leg_sensor.',),
    'sea_tail': ('sea.',),
}
# The rig with a pump of 12 L/min instead of the issue's 9.6 (rough_sea's rms demand): that pump and the
# 1 L accumulator cannot feed even the legs of perfect tracking on sea seed 0 (docs/plant.md, "The rig");
# this row shows the controller on every other effect of the rig.
LARGER_PUMP_M3_S = 2.0e-4
ROWS = ('ideal', *EFFECTS, 'rig', 'rig_pump_12_lpm', 'rig_other_seas')
RIG_ROWS = ('rig', 'rig_pump_12_lpm')
RIG_SEEDS = (0, 1, 2)
# The rig (rig seed 0) on sea seeds 1 and 2, where its own supply can feed perfect tracking.
OTHER_SEA_SEEDS = (1, 2)


def rig_values() -> dict:
    """The flat parameters ``config/examples/rig.yaml`` sets."""
    return read_ros_yaml(RIG)


def world(row: str, rig_seed: int = 0) -> dict:
    """The overrides of one row's world; ``rig_seed`` is the sea's seed in ``rig_other_seas``."""
    rig = rig_values()
    if row == 'ideal':
        return {}
    if row == 'rig':
        return {**rig, 'rig.seed': rig_seed}
    if row == 'rig_other_seas':
        return {**rig, 'sea.seed': rig_seed}
    if row == 'rig_pump_12_lpm':
        return {**rig, 'rig.seed': rig_seed, 'plant.supply.pump_flow_m3_s': LARGER_PUMP_M3_S}
    return {name: value for name, value in rig.items() if name.startswith(EFFECTS[row])}


def _write_params(values: dict, path: Path) -> None:
    path.write_text(yaml.safe_dump({'/**': {'ros__parameters': nest(values)}}, sort_keys=False))


def compensation(world_values: dict, workdir: Path) -> dict:
    """What commissioning gives the controller on this world: the identified per-leg models and
    overlaps (``mpmpc-identify --legs all``), and the IMU's datasheet latency for the predictor."""
    world_file, identified = workdir / 'world.yaml', workdir / 'identified.yaml'
    _write_params(world_values, world_file)
    subprocess.run([str(Path(sys.executable).parent / 'mpmpc-identify'), '--legs', 'all',
                    '--params', str(world_file), '--write-params', str(identified)],
                   check=True, stdout=subprocess.DEVNULL)
    values = read_ros_yaml(identified)
    latency = world_values.get('imu.latency_samples', 0)
    if latency:
        values['predictor.imu_latency_samples'] = latency
    if world_values.get('imu.markov_sigma_deg', 0.0) > 0.0:    # the datasheet names a coloured (Gauss-Markov)
        values['predictor.wiener.recent_blocks'] = 4             # error: read it from the newest samples too
    return values


def score(params: dict, mode: str, duration_s: float) -> dict:
    """Max leg error against the truth and the sensed attitude, residual roll/pitch rms, sensor tilt."""
    log = run(params, mode, duration_s, params['sea.seed'])
    dt = params['timing.sample_time_s']
    first = int(math.ceil(params['sim.settle_s'] / dt))
    geometry = PlatformGeometry.from_params(params)
    depth = params['ship.rotation_centre_depth_m']
    truth = metrics.controller_scores(geometry, log.legs, log.reference, log.truth, depth, first, log.valve, dt)
    sensed_legs = stabilizing_leg_lengths(geometry, log.sensed[:, 0], log.sensed[:, 1], depth)
    sensed = metrics.controller_scores(geometry, log.legs, sensed_legs, log.sensed, depth, first, log.valve, dt)
    residual = residual_motion(geometry, log.legs[first:], log.truth[first:, 0], log.truth[first:, 1], depth)
    roll_rms, pitch_rms = np.degrees(np.sqrt(np.mean(residual[:, 3:5] ** 2, axis=0)))
    tilt = np.degrees(log.sensed[first:] - log.truth[first:])
    return {'max_mm': truth['error_max_mm'], 'max_vs_sensed_mm': sensed['error_max_mm'],
            'roll_rms_deg': float(roll_rms), 'pitch_rms_deg': float(pitch_rms),
            'sensor_tilt_rms_deg': float(np.sqrt(np.mean(tilt ** 2)))}


def case(row: str, rig_seed: int, compensated: bool, duration_s: float) -> dict:
    values = world(row, rig_seed)
    with tempfile.TemporaryDirectory() as tmp:
        controller = compensation(values, Path(tmp)) if compensated else {}
    params = load_parameters(overrides={**values, **controller})
    return {'row': row, 'rig_seed': rig_seed, 'compensated': compensated,
            **{mode: score(params, mode, duration_s) for mode in ('mpc', 'mpmpc')}}


def pump_demand(duration_s: float) -> None:
    """The six legs' supply flow demand (P-edge flows of the legs' motion) on rough_sea, ideal plant."""
    params = load_parameters(ROUGH_SEA)
    dt = params['timing.sample_time_s']
    bore, rod = params['plant.hydraulic.bore_diameter_m'], params['plant.hydraulic.rod_diameter_m']
    a1 = math.pi / 4 * bore ** 2
    a2 = a1 - math.pi / 4 * rod ** 2
    first = int(math.ceil(params['sim.settle_s'] / dt))
    for mode in ('mpc', 'mpmpc'):
        rate = np.diff(run(params, mode, duration_s, 0).legs, axis=0)[first:] / dt
        demand = np.where(rate > 0.0, a1 * rate, -a2 * rate).sum(axis=1)
        print(f'{mode:6s} supply demand on rough_sea, {duration_s:g} s: rms {np.sqrt(np.mean(demand ** 2)):.3e} m^3/s '
              f'({np.sqrt(np.mean(demand ** 2)) * 6e4:.2f} L/min), mean {demand.mean() * 6e4:.2f} L/min, '
              f'peak {demand.max() * 6e4:.2f} L/min')


def supply_budget(duration_s: float, seeds: tuple[int, ...] = RIG_SEEDS) -> None:
    """Whether the rig's pump and accumulator can feed the legs of perfect tracking (the IK of the true
    attitude, no controller) on the rig's sea: the accumulator's oil volume integrated over the run with
    the pump, its relief and the polytropic law (``mpmpc_plant.hydraulics``), and its lowest value; below
    zero the accumulator is empty (supply at precharge) and no controller can keep up."""
    rig = rig_values()
    for pump in (rig['plant.supply.pump_flow_m3_s'], LARGER_PUMP_M3_S):
        for seed in seeds:
            params = load_parameters(overrides={**world('sea_tail'), 'sea.seed': seed})
            dt = params['timing.sample_time_s']
            a1 = math.pi / 4 * params['plant.hydraulic.bore_diameter_m'] ** 2
            a2 = a1 - math.pi / 4 * params['plant.hydraulic.rod_diameter_m'] ** 2
            rate = np.diff(run(params, 'mpc', duration_s, seed).reference, axis=0) / dt
            demand = np.where(rate > 0.0, a1 * rate, -a2 * rate).sum(axis=1)
            crack = params['plant.hydraulic.supply_pressure_pa']
            override = params['plant.supply.relief_override_pa']
            v0 = rig['plant.supply.accumulator_volume_m3']
            p0 = rig['plant.supply.precharge_ratio'] * crack
            n = params['plant.supply.polytropic_exponent']
            oil_of = lambda p: v0 * (1.0 - (p0 / p) ** (1.0 / n))  # noqa: E731  oil held at pressure p
            oil = full = oil_of(crack + override)
            lowest, when = oil, 0
            for k, q in enumerate(demand):
                pressure = p0 * (v0 / (v0 - oil)) ** n if oil > 0.0 else p0
                relief = pump * min(max((pressure - crack) / override, 0.0), 1.0)
                oil = min(oil + (pump - relief - q) * dt, full)
                if oil < lowest:
                    lowest, when = oil, k
            print(f'pump {pump * 6e4:5.2f} L/min, sea seed {seed}: perfect tracking draws rms '
                  f'{np.sqrt(np.mean(demand ** 2)) * 6e4:.2f} L/min (peak {demand.max() * 6e4:.2f}); the accumulator '
                  f'holds {full * 1e3:.3f} L at the relief, its lowest {lowest * 1e3:+.3f} L at t = {when * dt:.1f} s'
                  + ('  (empty: starved)' if lowest < 0.0 else ''))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--rows', nargs='+', choices=ROWS, default=list(ROWS))
    parser.add_argument('--duration', type=float, default=200.0)
    parser.add_argument('--workers', type=int, default=min(2, os.cpu_count() or 1))
    parser.add_argument('--json')
    parser.add_argument('--pump-demand', action='store_true')
    parser.add_argument('--supply-budget', action='store_true')
    args = parser.parse_args()
    if args.pump_demand:
        pump_demand(args.duration)
        return
    if args.supply_budget:
        supply_budget(args.duration)
        return
    seeds = {row: RIG_SEEDS for row in RIG_ROWS} | {'rig_other_seas': OTHER_SEA_SEEDS}
    cases = [(row, seed, comp) for row in args.rows for seed in seeds.get(row, (0,))
             for comp in (False, True) if not (comp and row == 'ideal')]
    with ProcessPoolExecutor(args.workers) as pool:
        results = list(pool.map(case, *zip(*cases), [args.duration] * len(cases)))
    print(f"{'row':17s} {'seed':>4s} {'comp':>4s} {'MPC max':>8s} {'MPMPC max':>9s} {'ratio':>6s} "
          f"{'MPMPC vs sensed':>15s} {'ratio':>6s} {'roll rms':>9s} {'pitch rms':>9s} {'tilt rms':>8s}")
    for r in results:
        mpc, mpmpc = r['mpc'], r['mpmpc']
        print(f"{r['row']:17s} {r['rig_seed']:4d} {'on' if r['compensated'] else 'off':>4s} {mpc['max_mm']:8.3f} "
              f"{mpmpc['max_mm']:9.3f} {mpc['max_mm'] / mpmpc['max_mm']:6.1f} {mpmpc['max_vs_sensed_mm']:15.3f} "
              f"{mpc['max_vs_sensed_mm'] / mpmpc['max_vs_sensed_mm']:6.1f} {mpmpc['roll_rms_deg']:9.4f} "
              f"{mpmpc['pitch_rms_deg']:9.4f} {mpmpc['sensor_tilt_rms_deg']:8.4f}")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(results, indent=2))


if __name__ == '__main__':
    main()
