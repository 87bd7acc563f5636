"""mpmpc-identify: the HDU identification of paper III.B on the plants behind make_plant."""
import json
import math
import subprocess
import sys
import time

import numpy as np
import pytest

from mpmpc_analysis.identification import (
    EQ10,
    HduModel,
    arx_fit,
    d2c_zoh,
    estimate_delay,
    identify_plant,
    run_experiment,
    simulate,
)
from mpmpc_analysis.identify_cli import parameter_yaml
from mpmpc_common.geometry import PlatformGeometry
from mpmpc_common.parameters import DEFAULTS_PATH, load_parameters
from mpmpc_plant.plants import make_plant
from mpmpc_plant.platform_dynamics import MassProperties, static_leg_forces

CHARACTERISTICS = ('velocity_gain_mm_s', 'natural_frequency_rad_s', 'damping_ratio', 'slow_pole_rad_s')


LINEAR_REFERENCE = DEFAULTS_PATH.parent / 'linear_reference.yaml'


@pytest.fixture(scope='module')
def params():
    """The linear reference plant: eq. 10 itself, so its identification is known exactly."""
    return load_parameters(LINEAR_REFERENCE)


@pytest.fixture(scope='module')
def linear_result(params):
    started = time.perf_counter()
    result = identify_plant(params)
    return result, time.perf_counter() - started


def test_linear_plant_returns_eq10(linear_result):
    result, wall_s = linear_result
    model = result.model
    assert model.delay_steps == 6 and result.arx_delay_steps == 6
    assert model.numerator == pytest.approx(EQ10.numerator, rel=0.01)
    assert model.denominator == pytest.approx(EQ10.denominator, rel=0.01)
    ident, ref = model.characteristics(), EQ10.characteristics()
    for key in CHARACTERISTICS:
        assert ident[key] == pytest.approx(ref[key], rel=0.01), key
    assert ident['delay_ms'] == pytest.approx(60.0)
    assert result.validation_fit_percent >= 99.0
    assert result.validation_eq11_percent <= 1.0
    print(f'identification of the linear reference: {wall_s:.2f} s')     # a figure, not asserted (load)


def test_experiment_holds_the_leg_near_mid_stroke_and_the_others_still(params):
    record = run_experiment(make_plant(params, (0.0, 0.0)), params['timing.sample_time_s'], leg=2, seed=3)
    assert np.abs(record.displacement_mm).max() < 50.0            # the stroke is +-100 mm
    assert np.abs(record.displacement_mm).std() > 1.0             # but the leg does move
    assert record.other_legs_max_mm < 1e-9
    assert np.all(record.excitation[:record.onset] == 0.0) and np.abs(record.excitation).max() <= 2.0
    again = run_experiment(make_plant(params, (0.0, 0.0)), params['timing.sample_time_s'], leg=2, seed=3)
    np.testing.assert_array_equal(record.displacement_mm, again.displacement_mm)


def test_delay_estimate_has_its_minimum_at_the_plant_delay(linear_result):
    result, _ = linear_result
    rec = result.estimation
    delay, losses = estimate_delay(rec.valve_input, rec.displacement_mm, rec.onset)
    assert delay == 6 and losses.shape == (16,)
    assert losses[6] < 1e-6 * np.delete(losses, 6).min()


def test_d2c_inverts_the_zoh_discretisation():
    model = HduModel(50.0, (2e-4, 1.5e-2, 1.0, 0.05), 0, 0.01)
    u = np.random.default_rng(5).uniform(-1, 1, 400)
    y = simulate(model, u)
    num_d, den_d, loss = arx_fit(u, y, 0)
    assert loss < 1e-20
    num_c, den_c = d2c_zoh(num_d, den_d, 0.01)
    np.testing.assert_allclose(den_c * model.denominator[0], model.denominator, rtol=1e-6)
    assert num_c[-1] * model.denominator[0] == pytest.approx(model.numerator, rel=1e-6)
    assert np.abs(num_c[:-1]).max() < 1e-6 * abs(num_c[-1])


def test_a_known_third_order_system_with_another_delay_is_recovered(params):
    # w_n 60 rad/s, zeta 0.6, slow pole -0.05 rad/s, 40 mm/s per unit, 4 samples of delay
    w, zeta, slow, gain = 60.0, 0.6, 0.05, 40.0
    den = np.polymul([1.0, slow], [1.0 / w**2, 2 * zeta / w, 1.0])
    synthetic = dict(params, **{'plant.linear.numerator': [gain * den[2]],
                                'plant.linear.denominator': den.tolist(), 'plant.linear.delay_steps': 4})
    result = identify_plant(synthetic, leg=4, seed=11)
    c = result.model.characteristics()
    assert c['delay_steps'] == 4
    assert c['velocity_gain_mm_s'] == pytest.approx(gain, rel=0.01)
    assert c['natural_frequency_rad_s'] == pytest.approx(w, rel=0.01)
    assert c['damping_ratio'] == pytest.approx(zeta, rel=0.01)
    assert c['slow_pole_rad_s'] == pytest.approx(-slow, rel=0.01)
    assert result.validation_fit_percent >= 99.0


def test_parameter_yaml_loads_as_the_controller_model(tmp_path, linear_result):
    result, _ = linear_result
    path = tmp_path / 'model.yaml'
    path.write_text(parameter_yaml(result.model, result.extension_gain_ratio))
    loaded = load_parameters(path)
    assert loaded['controller.model.delay_steps'] == 6
    assert loaded['controller.model.numerator'] == pytest.approx([79.216], rel=1e-5)
    assert loaded['controller.model.denominator'] == pytest.approx(list(EQ10.denominator), rel=1e-5)


def test_hydraulic_plant_is_identified_near_eq10():
    hydraulic = load_parameters(overrides={'plant.model': 'hydraulic'})
    result = identify_plant(hydraulic)
    ident, ref = result.model.characteristics(), EQ10.characteristics()
    assert ident['delay_ms'] == pytest.approx(60.0, abs=10.0)
    assert result.validation_fit_percent >= 90.0
    for key in ('velocity_gain_mm_s', 'natural_frequency_rad_s', 'damping_ratio'):
        assert ident[key] == pytest.approx(ref[key], rel=0.2), key
    # The two directions: steady speeds at one opening of a critical-centre valve on a differential
    # cylinder under its static load F, q = K x sqrt(dp) on both edges and p1 A1 - p2 A2 = F.
    geometry = PlatformGeometry.from_params(hydraulic)
    load = static_leg_forces(geometry, MassProperties.from_params(hydraulic, geometry), 0.0, 0.0,
                             hydraulic['ship.rotation_centre_depth_m'])[0]
    a1 = math.pi / 4 * hydraulic['plant.hydraulic.bore_diameter_m'] ** 2
    a2 = a1 - math.pi / 4 * hydraulic['plant.hydraulic.rod_diameter_m'] ** 2
    ps, pt = hydraulic['plant.hydraulic.supply_pressure_pa'], hydraulic['plant.hydraulic.tank_pressure_pa']
    expected = math.sqrt((ps * a1 - pt * a2 - load) / (ps * a2 - pt * a1 + load))
    assert result.extension_gain_ratio == pytest.approx(expected, rel=0.02)     # friction shifts it a little


def test_the_linear_plant_extends_and_retracts_alike(linear_result):
    assert linear_result[0].extension_gain_ratio == pytest.approx(1.0, abs=0.01)


def _cli(*args):
    return subprocess.run([sys.executable, '-m', 'mpmpc_analysis.identify_cli', *args],
                          capture_output=True, text=True, timeout=120)


@pytest.mark.slow
def test_cli_prints_writes_json_and_the_figure(tmp_path):
    out_json, out_png = tmp_path / 'id.json', tmp_path / 'fig10.png'
    proc = _cli('--params', str(LINEAR_REFERENCE), '--json', str(out_json), '--plot', str(out_png),
                '--duration', '10')
    assert proc.returncode == 0, proc.stderr
    assert 'delay_steps: 6' in proc.stdout and 'numerator: [79.216]' in proc.stdout
    doc = json.loads(out_json.read_text())
    assert doc['identified']['delay_steps'] == 6
    assert doc['fit']['validation_nrmse_percent'] >= 99.0
    assert doc['ratio_to_eq10']['natural_frequency_rad_s'] == pytest.approx(1.0, abs=0.01)
    assert out_png.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'


@pytest.mark.parametrize('args', [('--params', '/nonexistent/params.yaml'),
                                  ('--duration', '2', '--json', '/nonexistent/dir/id.json'),
                                  ('--duration', '2', '--plot', '/nonexistent/dir/fig.png')])
@pytest.mark.slow
def test_cli_bad_input_is_one_line_and_exit_2(args):
    proc = _cli(*args)
    assert proc.returncode == 2
    assert len(proc.stderr.strip().splitlines()) == 1 and 'Traceback' not in proc.stderr


@pytest.mark.slow
def test_cli_bad_params_content_exit_2(tmp_path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('/**:\n  ros__parameters:\n    plant:\n      model: magic\n')
    proc = _cli('--params', str(bad))
    assert proc.returncode == 2 and 'plant.model' in proc.stderr
