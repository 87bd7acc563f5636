"""ship.rao_file: a table of the parametric model's own RAOs gives the same ship motion back; bad tables are
refused with one line and exit 2."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
import yaml

from mpmpc_analysis import sim_cli
from mpmpc_ship_sim.rao_table import COLUMNS, RaoTable, RaoTableError, parametric_table
from mpmpc_ship_sim.ship_motion import ShipMotion, ship_rngs
from mpmpc_ship_sim.ship_response import SecondOrderRao

HEADINGS = np.arange(0.0, 181.0, 15.0)
OMEGA = np.round(np.arange(0.2, 3.61, 0.01), 10)


@pytest.fixture
def table_file(params, tmp_path):
    table = parametric_table(SecondOrderRao.from_params(params, 'roll'), SecondOrderRao.from_params(params, 'pitch'),
                             OMEGA, HEADINGS)
    path = tmp_path / 'rao.csv'
    table.write_csv(path, comment='the parametric RAOs of defaults.yaml')
    return path


@pytest.mark.parametrize('heading_deg, tolerance', [(165.0, 2e-3), (100.0, 1e-2), (195.0, 2e-3)])
@pytest.mark.filterwarnings('ignore::scipy.integrate.IntegrationWarning')  # quad over a piecewise-linear table
def test_table_of_the_parametric_raos_gives_the_same_motion(params, table_file, heading_deg, tolerance):
    """On the table's headings only the frequency interpolation differs (0.01 rad/s steps); between headings
    (100 deg) the linear interpolation of |sin| and |cos| adds a little more. 195 deg is 165 deg mirrored."""
    sea = {**params, 'sea.heading_deg': heading_deg}
    parametric = ShipMotion.from_params(sea, ship_rngs(3)[0])
    tabulated = ShipMotion.from_params({**sea, 'ship.rao_file': str(table_file)}, ship_rngs(3)[0])
    t = np.arange(0.0, 200.0, 0.01)
    expected, found = parametric.attitude_series(t), tabulated.attitude_series(t)
    scale = np.abs(expected).max(axis=0)
    # the parametric model keeps the roll's sign at mirrored headings, a table mirrors a symmetric hull
    sign = np.array([-1.0, 1.0]) if heading_deg > 180 else np.ones(2)
    assert np.all(np.abs(found * sign - expected).max(axis=0) <= tolerance * scale)
    np.testing.assert_allclose(tabulated.analytic_rms(), parametric.analytic_rms(), rtol=tolerance)


def test_mpmpc_sim_on_the_table_scores_the_same_ship(params, table_file, tmp_path):
    runs = {}
    for name, extra in (('parametric', {}), ('table', {'ship': {'rao_file': str(table_file)}})):
        path = tmp_path / f'{name}.yaml'
        path.write_text(yaml.safe_dump({'/**': {'ros__parameters': extra or {'sim': {'settle_s': 5.0}}}}))
        out = tmp_path / f'{name}.json'
        assert sim_cli.main(['--params', str(path), '--controller', 'mpc', '--duration', '8',
                             '--json', str(out)]) in (0, 3)          # 3: outside the operability limits
        runs[name] = json.loads(out.read_text())['ship']
    for key, value in runs['parametric'].items():
        assert runs['table'][key] == pytest.approx(value, rel=2e-3), key


def _write(path, header, rows):
    path.write_text(','.join(header) + '\n' + '\n'.join(','.join(str(v) for v in r) for r in rows) + '\n')
    return path


def _good_rows():
    return [[w, h, 1.0, 0.0, 0.5, 90.0] for h in (0.0, 90.0, 180.0) for w in (0.1, 1.0, 4.0)]


@pytest.mark.parametrize('change, fragment', [
    (lambda rows: [r for r in rows if r[1] != 180.0], 'headings 0, 90 deg; the table must run from 0 to 180'),
    (lambda rows: [r if i != 4 else [1.0, 90.0, float('nan'), 0.0, 0.5, 90.0] for i, r in enumerate(rows)],
     'data row 5 is not 6 finite numbers'),
    (lambda rows: [r if i != 5 else [0.5, 90.0, 1.0, 0.0, 0.5, 90.0] for i, r in enumerate(rows)],
     'frequencies at heading 90 deg are not increasing (0.5 after 1 rad/s)'),
    (lambda rows: [r for i, r in enumerate(rows) if i != 3], 'heading 90 deg has other frequencies'),
    (lambda rows: [[2.0 if i % 3 == 2 else r[0], *r[1:]] for i, r in enumerate(rows)],
     'do not cover the sea band'),
])
def test_bad_tables_are_one_line_and_exit_2(change, fragment, tmp_path, capsys):
    path = _write(tmp_path / 'rao.csv', COLUMNS, change(_good_rows()))
    _sim_refuses(path, tmp_path, capsys, fragment)


def test_wrong_columns_are_refused(tmp_path, capsys):
    path = _write(tmp_path / 'rao.csv', ['omega_rad_s', 'heading_deg', 'roll', 'pitch'], [[1.0, 0.0, 1.0, 1.0]])
    _sim_refuses(path, tmp_path, capsys, 'columns omega_rad_s,heading_deg,roll,pitch; expected omega_rad_s,')


def _sim_refuses(path, tmp_path, capsys, fragment):
    params = tmp_path / 'p.yaml'
    params.write_text(yaml.safe_dump({'/**': {'ros__parameters': {'ship': {'rao_file': str(path)}}}}))
    assert sim_cli.main(['--params', str(params), '--duration', '8']) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith('mpmpc-sim: ship.rao_file') and fragment in err[0], err


def test_good_table_reads_back_exactly(tmp_path):
    path = _write(tmp_path / 'rao.csv', COLUMNS, _good_rows())
    table = RaoTable.from_csv(path)
    roll, pitch = table.response(np.array([1.0]), math.radians(90.0))
    assert roll[0] == pytest.approx(math.radians(1.0)) and pitch[0] == pytest.approx(1j * math.radians(0.5))
    with pytest.raises(RaoTableError):
        RaoTable.from_csv(tmp_path / 'missing.csv')
