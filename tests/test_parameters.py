"""Parameter file: ROS 2 YAML, partial overrides, and refusal of invalid values."""
import subprocess
import sys
import textwrap

import pytest
import yaml

from mpmpc_common.parameters import (
    DEFAULTS_PATH,
    SCHEMA,
    ParameterError,
    ParameterErrors,
    ar_lag_spacing,
    flatten,
    forecast_horizon,
    load_parameters,
)


def write(tmp_path, body: str):
    path = tmp_path / 'params.yaml'
    path.write_text(textwrap.dedent(body))
    return path


def test_defaults_are_ros2_yaml_and_cover_the_schema():
    doc = yaml.safe_load(DEFAULTS_PATH.read_text())
    assert list(doc) == ['/**'] and 'ros__parameters' in doc['/**']
    params = load_parameters()
    assert set(params) == set(SCHEMA)
    # The paper's numbers.
    assert params['sea.hs_m'] == 2.1 and params['sea.mean_period_s'] == 5.4
    assert params['controller.prediction_horizon'] == 10 and params['controller.du_weight'] == 0.5
    assert params['controller.constraints'] == 'qp' and params['controller.leg_speed_limit_mps'] == 0.5
    assert params['controller.model.delay_steps'] == 6
    assert params['controller.model.denominator'] == [1.21e-4, 9.1e-3, 0.98, 0.01]


def test_partial_file_overrides_only_its_keys(tmp_path):
    path = write(tmp_path, """
        stabilizer_controller:
          ros__parameters:
            controller:
              control_horizon: 2
            sea: {hs_m: 3.0}
        """)
    params = load_parameters(path)
    assert params['controller.control_horizon'] == 2 and params['sea.hs_m'] == 3.0
    assert params['sea.mean_period_s'] == load_parameters()['sea.mean_period_s']


@pytest.mark.parametrize('body, name, allowed', [
    ('sea: {hs_m: -1.0}', 'sea.hs_m', '(0, 20]'),
    ('controller: {control_horizon: 11}', 'controller.control_horizon', '[1, N_p]'),
    ('predictor: {data_window: 12, max_order: 8}', 'predictor.data_window', '>= 2 * max_order + 2'),
    ('sea: {wave_height: 2.0}', 'sea.wave_height', 'unknown'),
    ('sea: {hs_m: high}', 'sea.hs_m', 'not a number'),
    ('controller: {mode: pid}', 'controller.mode', 'mpc, mpmpc'),
    ('controller: {model: {delay_steps: 2.5}}', 'controller.model.delay_steps', 'integer'),
    ('predictor: {filter_window: 4}', 'predictor.filter_window', 'odd'),
    ('predictor: {lag_spacing: often}', 'predictor.lag_spacing', 'auto or an integer in [1, 100]'),
    ('controller: {forecast_wait_s: 0.009}', 'controller.forecast_wait_s',
     'below timing.sample_time_s - plant.tick_lead_s = 0.01 - 0.002 = 0.008'),
    ('plant: {tick_lead_s: 0.02}', 'plant.tick_lead_s', 'below timing.sample_time_s = 0.01'),
    ('controller: {forecast_reuse_samples: 15}', 'controller.forecast_reuse_samples',
     'at most controller.model.delay_steps + max(controller.legs.extra_delay_steps) '
     '+ controller.prediction_horizon - 2 = 14'),
    ('controller: {forecast_reuse_samples: -1}', 'controller.forecast_reuse_samples', '[0, 98]'),
    ('controller: {constraints: osqp}', 'controller.constraints', 'one of none, clip, qp'),
    ('safety: {stamp_future_s: 0.015}', 'safety.stamp_future_s', 'at least 2 * timing.sample_time_s = 0.02'),
    ('{timing: {lockstep_lead_samples: 8}, safety: {stamp_past_s: 0.05}}', 'timing.lockstep_lead_samples',
     '(lead + 1) * timing.sample_time_s <= safety.stamp_past_s'),
    ('timing: {lockstep_lead_samples: 0}', 'timing.lockstep_lead_samples', '[1, 8]'),
    ('timing: {lockstep_lead_samples: 5}', 'timing.lockstep_lead_samples',
     '(lead + 1) * timing.sample_time_s <= safety.stamp_future_s'),
    ('controller: {constraints: true}', 'controller.constraints', 'one of none, clip, qp'),
    ('controller: {leg_speed_limit_mps: 0.0}', 'controller.leg_speed_limit_mps', '(0, 10]'),
    ('controller: {leg_speed_limit_mps: fast}', 'controller.leg_speed_limit_mps', 'not a number'),
    ('plant: {hydraulic: {rod_diameter_m: 0.04}}', 'plant.hydraulic.rod_diameter_m', 'thinner than the bore'),
    ('plant: {hydraulic: {bore_diameter_m: 0.0}}', 'plant.hydraulic.bore_diameter_m', '(0, 1]'),
    ('plant: {hydraulic: {rod_diameter_m: -0.01}}', 'plant.hydraulic.rod_diameter_m', 'out of range'),
    ('plant: {hydraulic: {supply_pressure_pa: 2.0e+5}}', 'plant.hydraulic.supply_pressure_pa', 'supply > tank'),
    ('plant: {hydraulic: {vapour_pressure_pa: 3.0e+5}}', 'plant.hydraulic.vapour_pressure_pa', 'vapour < tank'),
    ('plant: {hydraulic: {relief_pressure_pa: 9.0e+6}}', 'plant.hydraulic.relief_pressure_pa', 'relief > supply'),
    ('plant: {hydraulic: {bulk_modulus_pa: 0.0}}', 'plant.hydraulic.bulk_modulus_pa', 'out of range'),
    ('plant: {hydraulic: {dead_time_s: 0.055}}', 'plant.hydraulic.dead_time_s', 'whole number'),
    ('plant: {platform: {payload_mass_kg: 20000.0}}', 'plant.platform.payload_mass_kg', 'p_supply A1 - p_tank A2'),
    ('plant: {platform: {upper_inertia_kgm2: [1.0, 1.0]}}', 'plant.platform.upper_inertia_kgm2', '3 numbers'),
])
def test_invalid_parameters_are_refused_by_name(tmp_path, body, name, allowed):
    path = write(tmp_path, '/**:\n  ros__parameters:\n    ' + body + '\n')
    with pytest.raises(ParameterError) as info:
        load_parameters(path)
    assert info.value.name == name
    assert allowed in str(info.value)
    # The value given is in the message, as the file spells it or as a number.
    value = flatten(yaml.safe_load(body))[name]
    shown = {repr(value), str(value)} | ({f'{value:g}'} if isinstance(value, (int, float)) else set())
    assert any(text in str(info.value) for text in shown), (shown, str(info.value))
    if allowed == 'unknown':
        assert str(path) in str(info.value) and 'mpmpc-params' in str(info.value)


def test_lag_spacing_auto_follows_the_filter_and_the_horizon():
    # The rule of the defaults: m = (W-1)/2 + N_d + N_p, so no forecast step feeds on a prediction.
    defaults = load_parameters()
    assert defaults['predictor.lag_spacing'] == 'auto' and ar_lag_spacing(defaults) == 4 + 6 + 10 == 20
    assert forecast_horizon(defaults) == 16
    changed = load_parameters(None, {'controller.prediction_horizon': 12, 'predictor.filter_window': 5,
                                     'controller.model.delay_steps': 3})
    assert forecast_horizon(changed) == 15 and ar_lag_spacing(changed) == 2 + 15
    assert ar_lag_spacing(load_parameters(None, {'predictor.lag_spacing': 7})) == 7
    with pytest.raises(ParameterError) as info:
        load_parameters(None, {'controller.prediction_horizon': 95, 'predictor.filter_window': 9})
    assert info.value.name == 'predictor.lag_spacing' and '= 105' in str(info.value)
    assert 'auto or an integer in [1, 100]' in str(info.value)


def test_unknown_key_gets_a_suggestion(tmp_path):
    path = write(tmp_path, '/**:\n  ros__parameters:\n    sea: {hs_mm: 3.0}\n    controller: {valve_limt: 2.0}\n')
    with pytest.raises(ParameterErrors) as info:
        load_parameters(path)
    text = str(info.value)
    assert "'sea.hs_mm': unknown parameter (value 3.0) in " + str(path) + "; did you mean 'sea.hs_m'?" in text
    assert "did you mean 'controller.valve_limit'?" in text


def test_all_invalid_parameters_are_reported_at_once(tmp_path):
    path = write(tmp_path, """
        /**:
          ros__parameters:
            sea: {hs_m: -1.0, mean_period_s: 50.0, wave_height: 2.0}
            controller: {mode: pid}
        """)
    with pytest.raises(ParameterErrors) as info:
        load_parameters(path)
    assert [e.name for e in info.value.errors] == ['sea.wave_height', 'sea.hs_m', 'sea.mean_period_s',
                                                    'controller.mode']
    lines = str(info.value).splitlines()
    assert lines[0] == '4 invalid parameters:' and len(lines) == 5
    assert "'sea.hs_m': -1 is out of range" in lines[2] and "'sea.mean_period_s': 50 is out of range" in lines[3]
    assert "'pid' is not allowed" in lines[4]


@pytest.mark.parametrize('body, names', [
    ('controller: {control_horizon: 11, prediction_horizon: 10}\n    predictor: {data_window: 12, max_order: 8}',
     ["'controller.control_horizon': 11", 'controller.prediction_horizon = 10', "'predictor.data_window': 12",
      'predictor.max_order = 8', 'predictor.lag_spacing = 20']),
    ('sea: {omega_min_rad_s: 4.0}', ['4 rad/s', 'sea.omega_max_rad_s = 3.5']),
    ('platform: {home_leg_length_m: 1.2}', ['1.2 m', 'platform.leg_min_m = 0.805', 'platform.leg_max_m = 1.005']),
    ('controller: {forecast_wait_s: 0.009}', ['0.009 s', 'timing.sample_time_s - plant.tick_lead_s = 0.01 - 0.002']),
    ('plant: {platform: {payload_mass_kg: 20000.0}}',
     ['20000 kg', 'upper_mass_kg = ', 'hdu_moving_mass_kg = ', 'supply_pressure_pa = ', 'tank_pressure_pa = ',
      'bore_diameter_m = ', 'rod_diameter_m = ']),
])
def test_cross_parameter_errors_name_every_parameter_and_value(tmp_path, body, names):
    path = write(tmp_path, '/**:\n  ros__parameters:\n    ' + body + '\n')
    with pytest.raises(ParameterError) as info:
        load_parameters(path)
    for text in names:
        assert text in str(info.value), (text, str(info.value))


@pytest.mark.parametrize('body, name', [
    ('sea: {hs_m: -1.0}', 'sea.hs_m'),
    ('controller: {control_horizon: 12}', 'controller.control_horizon'),
    ('predictor: {data_window: 10}', 'predictor.data_window'),
    ('foo: 1', 'foo'),
    ('imu: {noise_deg: "abc"}', 'imu.noise_deg'),
])
@pytest.mark.slow
def test_simulator_exits_2_naming_the_parameter(tmp_path, body, name):
    path = write(tmp_path, '/**:\n  ros__parameters:\n    ' + body + '\n')
    proc = subprocess.run([sys.executable, '-m', 'mpmpc_analysis.sim_cli', '--params', str(path),
                           '--duration', '10'], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert f"'{name}'" in proc.stderr
    assert 'allowed' in proc.stderr or 'unknown parameter' in proc.stderr
    assert 'Traceback' not in proc.stderr


def test_unreadable_file_is_a_clear_error(tmp_path):
    path = write(tmp_path, 'just text, no mapping')
    with pytest.raises(ParameterError, match='not a ROS 2 parameter file'):
        load_parameters(path)


@pytest.mark.parametrize('text, reason', [
    ('/**:\n  ros__parameters:\n\tsea: {hs_m: 2.0}\n', 'cannot read'),                    # a tab
    ('- a\n- b\n', 'not a ROS 2 parameter file'),                                        # not a mapping
    ('/**:\n  ros__parameters:\n    controller: {observer_poles: [0.6, "a", 0.62, 0.64]}\n',
     'Sequence should be of same type'),                                                  # rcl refuses it
    ('#' * (2 << 20), 'allowed: at most 1048576'),                                        # 2 MiB
])
@pytest.mark.graph
def test_a_node_refuses_a_bad_parameter_file_in_one_line(tmp_path, text, reason):
    """What rcl cannot parse, or what is too large to be a parameter file, ends a node with exit 2, no traceback."""
    path = write(tmp_path, text)
    proc = subprocess.run([sys.executable, '-m', 'mpmpc_plant.plant_node', '--ros-args', '--params-file', str(path)],
                          capture_output=True, text=True, timeout=30)
    ours = [line for line in proc.stderr.splitlines() if line.startswith('PlantNode: ')]
    assert proc.returncode == 2 and len(ours) == 1 and reason in ours[0], proc.stderr
    assert 'Traceback' not in proc.stderr


@pytest.mark.slow
def test_a_duration_beyond_the_memory_budget_is_refused_up_front():
    # mpmpc-sim keeps only its step times (24 B a sample and controller): 2 GiB hold ~447 000 s.
    proc = subprocess.run([sys.executable, '-m', 'mpmpc_analysis.sim_cli', '--duration', '1e6'],
                          capture_output=True, text=True, timeout=30)
    assert proc.returncode == 2 and 'at most' in proc.stderr and 'Traceback' not in proc.stderr


def test_an_alias_bomb_is_refused_before_it_expands(tmp_path):
    # Nine levels of nine aliases: 9^9 = 387 million list elements if expanded (a "billion laughs").
    lines = ['/**:', '  ros__parameters:', '    l0: &l0 [1, 1, 1, 1, 1, 1, 1, 1, 1]']
    lines += [f'    l{i}: &l{i} [' + ', '.join([f'*l{i - 1}'] * 9) + ']' for i in range(1, 9)]
    path = tmp_path / 'laughs.yaml'
    path.write_text('\n'.join(lines) + '\n')
    with pytest.raises(ParameterError, match='aliases') as err:
        load_parameters(path)
    assert '\n' not in str(err.value) and len(str(err.value)) < 500


def test_a_file_that_is_not_utf8_is_refused_in_one_line(tmp_path):
    path = tmp_path / 'bytes.yaml'
    path.write_bytes(b'/**:\n  ros__parameters:\n    sea:\n      hs_m: \xff\xfe\x00\x81\n')
    with pytest.raises(ParameterError, match='not UTF-8') as err:
        load_parameters(path)
    assert '\n' not in str(err.value)


@pytest.mark.parametrize('value', [pytest.param('x' * 500_000, marks=pytest.mark.slow),
                                   pytest.param(list(range(60_000)), marks=pytest.mark.slow),   # 35 s: yaml's dump
                                   {'deep': [[[[['x' * 10_000]]]]]}])
def test_an_error_quotes_a_bounded_prefix_of_a_huge_value(tmp_path, value):
    for name in ('controller.mode', 'sea.hs_m', 'imu.bias_deg', 'no_such.parameter'):
        path = tmp_path / 'huge.yaml'
        path.write_text(yaml.safe_dump({'/**': {'ros__parameters': {name: value}}}))
        with pytest.raises(ParameterError) as err:
            load_parameters(path)
        text = str(err.value)
        assert name in text and '\n' not in text and len(text) < 600, (name, len(text))
