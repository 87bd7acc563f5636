"""A tall payload arriving after commissioning (issue 26's acceptance): MPMPC with and without adaptation.

The controller is the default one (commissioned empty: du_weight 0.5), on the hydraulic plant, sea seed 0.
Rows: the ideal rig; ``config/examples/rig.yaml``'s payload (300 kg, centre of mass 0.35 m up, 0.05 m
off-centre) from the start; the same payload from ``--step`` seconds on. Columns: MPMPC's max leg error
over the whole run after 5 s and over the last ``--last`` seconds, and its rms there [mm], with
``controller.adaptation.enabled`` false and true (the gain RLS and the ringing guard,
``mpmpc_controller.ringing``). Figures are printed, not asserted.

    python tests/benchmarks/bench_payload_step.py [--duration 200] [--step 100] [--last 50]
"""
from __future__ import annotations

import argparse

import numpy as np

from mpmpc_analysis.offline_sim import run
from mpmpc_common.parameters import load_parameters

PAYLOAD = {'plant.platform.payload_mass_kg': 300.0, 'plant.platform.payload_com_m': [0.05, 0.0, 0.35],
           'plant.platform.payload_inertia_kgm2': [18.0, 18.0, 18.0]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--duration', type=float, default=200.0, help='simulated seconds (default 200)')
    parser.add_argument('--step', type=float, default=100.0, help='when the payload arrives [s] (default 100)')
    parser.add_argument('--last', type=float, default=50.0, help='scored over the last seconds (default 50)')
    args = parser.parse_args()
    rows = (('ideal', {}), ('payload from 0 s', {**PAYLOAD, 'plant.platform.payload_from_s': 0.0}),
            (f'payload at {args.step:g} s', {**PAYLOAD, 'plant.platform.payload_from_s': args.step}))
    print(f'MPMPC max leg error [mm] after 5 s | over the last {args.last:g} s (rms); {args.duration:g} s, seed 0')
    for name, overrides in rows:
        cells = []
        for adapt in (False, True):
            params = load_parameters(overrides={**overrides, 'controller.adaptation.enabled': adapt})
            log = run(params, 'mpmpc', args.duration, 0)
            error = np.abs(log.legs - log.reference) * 1e3
            dt = params['timing.sample_time_s']
            last = error[int(round((args.duration - args.last) / dt)):]
            whole = error[int(round(5.0 / dt)):].max()
            cells.append(f'{whole:6.3f} | {last.max():6.3f} ({np.sqrt((last ** 2).mean()):.3f})')
        print(f'{name:20s} adaptation off {cells[0]}   on {cells[1]}')


if __name__ == '__main__':
    main()
