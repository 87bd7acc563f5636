"""Roll and pitch RAOs of a box-shaped hull from capytaine (BEM), written as a ``ship.rao_file`` table,
then the default scenario run on it.

    python config/examples/capytaine_rao_table.py --out out/capytaine

The hull is a 40 m x 10 m box of 3 m draught, its centre of mass on the
waterline: a small workboat's size, for which the parametric defaults'
natural periods (roll 7.5 s, pitch 5.5 s) are plausible; the paper's AQWA
hull is not given. Potential flow has no viscous roll damping, so a linear
roll damping of ``--roll-damping`` of critical is added (the usual correction;
bilge keels and viscous roll damping give 5-15 %). The panels resolve waves
down to about 2 rad/s, so the table and the run's band end there
(``sea.omega_max_rad_s = 2.0``: the ITTC spectrum at T1 = 5.4 s has under 2 %
of its energy above it).
"""
from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np
import yaml

OMEGA_MAX_RAD_S = 2.0


def hull_raos(length_m: float, beam_m: float, draught_m: float, omega: np.ndarray, headings_deg: np.ndarray,
              roll_damping_ratio: float):
    """Complex roll and pitch RAOs [rad/m], (headings, omega), convention ``Re(R e^{+i omega t})``."""
    import capytaine as cpt
    mesh = cpt.mesh_parallelepiped(size=(length_m, beam_m, 2 * draught_m), center=(0.0, 0.0, 0.0),
                                   resolution=(24, 8, 6))
    body = cpt.FloatingBody(mesh=mesh, dofs=cpt.rigid_body_dofs(rotation_center=(0.0, 0.0, 0.0)),
                            center_of_mass=(0.0, 0.0, 0.0)).immersed_part()
    body.inertia_matrix = body.compute_rigid_body_inertia()
    body.hydrostatic_stiffness = body.compute_hydrostatic_stiffness()
    import xarray as xr
    problems = xr.Dataset(coords={'omega': omega, 'wave_direction': np.radians(headings_deg),
                                  'radiating_dof': list(body.dofs), 'water_depth': [np.inf]})
    data = cpt.BEMSolver().fill_dataset(problems, body, hydrostatics=True)
    dofs = list(body.dofs)
    i_roll = dofs.index('Roll')
    # Viscous roll damping: a fraction of critical at the roll natural frequency (radiation damping only is far
    # too little for roll).
    c44 = float(body.hydrostatic_stiffness.sel(influenced_dof='Roll', radiating_dof='Roll'))
    i44 = float(body.inertia_matrix.sel(influenced_dof='Roll', radiating_dof='Roll'))
    a44 = float(data.added_mass.sel(radiating_dof='Roll', influenced_dof='Roll').interp(
        omega=math.sqrt(c44 / i44)).squeeze())
    dissipation = np.zeros((len(dofs), len(dofs)))
    dissipation[i_roll, i_roll] = 2.0 * roll_damping_ratio * math.sqrt(c44 * (i44 + a44))
    dissipation = xr.DataArray(dissipation, coords={'influenced_dof': dofs, 'radiating_dof': dofs},
                               dims=('influenced_dof', 'radiating_dof'))
    rao = cpt.post_pro.rao(data, dissipation=dissipation)
    natural = {'roll_s': 2 * math.pi * math.sqrt((i44 + a44) / c44)}
    # capytaine's complex amplitudes are Re(X e^{-i omega t}); ShipMotion's are Re(X e^{+i omega t})
    roll = np.conj(rao.sel(radiating_dof='Roll').transpose('wave_direction', 'omega').values.squeeze())
    pitch = np.conj(rao.sel(radiating_dof='Pitch').transpose('wave_direction', 'omega').values.squeeze())
    return roll, pitch, natural


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--out', default='out/capytaine', help='directory of the table, parameters and results')
    parser.add_argument('--length', type=float, default=40.0, help='hull length [m]')
    parser.add_argument('--beam', type=float, default=10.0, help='hull beam [m]')
    parser.add_argument('--draught', type=float, default=3.0, help='hull draught [m]')
    parser.add_argument('--roll-damping', type=float, default=0.10, help='added roll damping [fraction of critical]')
    parser.add_argument('--duration', type=float, default=200.0, help='simulated seconds of the run')
    args = parser.parse_args(argv)
    try:
        import capytaine  # noqa: F401
    except ImportError:
        print('capytaine_rao_table: capytaine is not installed (pip install capytaine)', file=sys.stderr)
        return 2
    from mpmpc_analysis import sim_cli
    from mpmpc_ship_sim.rao_table import RaoTable

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    omega = np.round(np.arange(0.2, OMEGA_MAX_RAD_S + 1e-9, 0.05), 6)
    headings = np.arange(0.0, 181.0, 15.0)
    roll, pitch, natural = hull_raos(args.length, args.beam, args.draught, omega, headings, args.roll_damping)
    table_path = out / 'rao_box_hull.csv'
    RaoTable(omega, headings, roll, pitch).write_csv(
        table_path, comment=f'capytaine {capytaine.__version__}: box hull {args.length:g} x {args.beam:g} m, '
                            f'draught {args.draught:g} m, centre of mass on the waterline, deep water, zero speed; '
                            f'roll damping {args.roll_damping:g} of critical added; roll natural period '
                            f"{natural['roll_s']:.2f} s")
    params_path = out / 'capytaine.yaml'
    params_path.write_text(yaml.safe_dump({'/**': {'ros__parameters': {
        'ship': {'rao_file': str(table_path.resolve())}, 'sea': {'omega_max_rad_s': OMEGA_MAX_RAD_S}}}}))
    print(f'table: {table_path} (roll natural period {natural["roll_s"]:.2f} s)')
    return sim_cli.main(['--params', str(params_path), '--duration', str(args.duration),
                         '--json', str(out / 'capytaine_sim.json')])


if __name__ == '__main__':
    sys.exit(main())
