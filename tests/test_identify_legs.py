"""mpmpc-identify --legs: each leg's model, delay, direction gains and valve band, and the common model."""
import json
import subprocess
import sys

import numpy as np
import pytest

from mpmpc_analysis.identification import (
    EQ10,
    FULL_OPENING_INPUT,
    common_model,
    estimate_overlap,
    identify_leg,
    ramp_command,
    simulate,
)
from mpmpc_analysis.identify_cli import legs_section, merged_parameter_yaml
from mpmpc_common.linear_hdu import discretize
from mpmpc_common.parameters import DEFAULTS_PATH, load_parameters, read_ros_yaml
from mpmpc_plant.hdu_plant import HduBank

LINEAR_REFERENCE = DEFAULTS_PATH.parent / 'linear_reference.yaml'
# Eq. 10 without its slow pole (a0 = 0): a pure integrator behind the pole pair, so a steady speed is
# exactly K u and the gains are known to the digit.
DENOMINATOR = (1.21e-4, 9.1e-3, 0.98, 0.0)
# Per leg: extension and retraction velocity gain [mm/s per input unit], delay [samples], deadband
# half-width and centre [input units].
LEGS = [(80.0, 80.0, 6, 0.0, 0.0), (90.0, 75.0, 7, 0.0, 0.0), (70.0, 70.0, 6, 0.0, 0.0),
        (85.0, 72.0, 8, 0.0, 0.0), (76.0, 76.0, 6, 0.2, 0.0), (80.0, 70.0, 6, 0.3, -0.05)]


class HandMadeLeg:
    """One eq. 10 leg (a0 = 0) with its own gain per direction, delay and a deadband in front."""

    def __init__(self, extension, retraction, delay, half_width, centre, dt):
        self.bank = HduBank(discretize([1.0], DENOMINATOR, dt, delay), 1.0, np.array([1.0]))
        self.gains = (extension * DENOMINATOR[2], retraction * DENOMINATOR[2])
        self.half_width, self.centre = half_width, centre

    def step(self, u):
        beyond = np.sign(u - self.centre) * max(abs(u - self.centre) - self.half_width, 0.0)
        return self.bank.step([beyond * self.gains[0 if beyond > 0 else 1]])[0]


class HandMadePlant:
    """Six :class:`HandMadeLeg` side by side: the Plant interface identify_leg drives."""

    def __init__(self, dt):
        self.legs = [HandMadeLeg(*leg, dt) for leg in LEGS]
        self._lengths = np.ones(6)

    @property
    def lengths_m(self):
        return self._lengths.copy()

    def step(self, valve_input, ship_attitude):
        self._lengths = np.array([leg.step(u) for leg, u in zip(self.legs, valve_input)])
        return self.lengths_m


@pytest.fixture(scope='module')
def params():
    return load_parameters(LINEAR_REFERENCE)


@pytest.fixture(scope='module')
def hand_made(params):
    dt = params['timing.sample_time_s']
    return [identify_leg(params, leg, duration_s=10.0, plant_factory=lambda: HandMadePlant(dt)) for leg in range(6)]


@pytest.mark.slow
def test_each_leg_gain_delay_and_band_of_a_hand_made_linear_rig(hand_made):
    for leg, (extension, retraction, delay, half_width, centre) in zip(hand_made, LEGS):
        assert leg.delay_steps == delay, leg.leg
        assert leg.gains.extension_mm_s == pytest.approx(extension, rel=0.02), leg.leg
        assert leg.gains.retraction_mm_s == pytest.approx(retraction, rel=0.02), leg.leg
        assert leg.band.overlap == pytest.approx(half_width / FULL_OPENING_INPUT, abs=2e-4), leg.leg
        assert leg.band.null_offset == pytest.approx(centre / FULL_OPENING_INPUT, abs=2e-4), leg.leg
        assert leg.band.creep_mm_s < 1e-3 * extension              # no leak: only the pole pair settling


@pytest.mark.slow
def test_common_model_is_the_median_leg_and_the_scales_are_the_gain_ratios(hand_made):
    common = common_model(hand_made)
    means = [0.5 * (e + r) for e, r, *_ in LEGS]                   # 80, 82.5, 70, 78.5, 76, 75
    assert common.reference_leg == int(np.argsort(means, kind='stable')[2]) == 4     # 70, 75, 76: the lower middle
    gain = common.model.numerator / common.model.denominator[2]
    r = common.extension_gain_ratio
    assert gain == pytest.approx(76.0, rel=0.02) and r == pytest.approx(1.0, abs=0.01)
    assert common.model.delay_steps == 6
    assert common.extra_delay_steps == (0, 1, 0, 2, 0, 0)
    for i, (extension, retraction, *_rest) in enumerate(LEGS):
        assert common.extension_gain_scale[i] == pytest.approx(extension / (2 * r * gain / (1 + r)), rel=0.02)
        assert common.retraction_gain_scale[i] == pytest.approx(retraction / (2 * gain / (1 + r)), rel=0.02)
    assert common.extension_gain_scale[4] == common.retraction_gain_scale[4] == 1.0
    assert common.overlap == pytest.approx((0.0, 0.0, 0.0, 0.0, 0.02, 0.03), abs=2e-4)
    # The pole pair is the reference leg's white-noise fit: eq. 10's, seen through that leg's 2 % dead zone
    # (which the fit reads as a 2 % faster pair).
    assert common.model.characteristics()['natural_frequency_rad_s'] == pytest.approx(
        EQ10.characteristics()['natural_frequency_rad_s'], rel=0.03)


def test_the_linear_reference_plant_has_no_band_and_one_gain(params):
    leg = identify_leg(params, 2, duration_s=10.0)
    # Eq. 10's slow pole (a0 = 0.01) slows the leg by 0.01 y: at ~40 mm of ramp travel 0.03 % of the opening.
    assert leg.delay_steps == 6 and leg.band.overlap < 1e-4 and abs(leg.band.null_offset) < 5e-4
    k = EQ10.numerator / EQ10.denominator[2]
    assert leg.gains.extension_mm_s == pytest.approx(k, rel=0.02) and leg.gains.ratio == pytest.approx(1.0, abs=1e-3)


def test_band_edges_of_a_dead_zone_by_hand():
    # A 0.25-unit dead zone centred at +0.05 in front of eq. 10 without the slow pole: the speed beyond it is
    # K (u - 0.3) and K (u + 0.2); each sweep's lag shifts both edges alike, the widths and the centre stay.
    model = EQ10.__class__(EQ10.numerator, DENOMINATOR, 6, 0.01)
    command = ramp_command(1.0, 2.0, 0.01)
    dead = np.sign(command - 0.05) * np.maximum(np.abs(command - 0.05) - 0.25, 0.0)
    band = estimate_overlap(command, simulate(model, dead), 0.01, 6)
    assert band.overlap == pytest.approx(0.025, abs=1e-4)
    assert band.null_offset == pytest.approx(0.005, abs=1e-4)
    for lower, upper in band.edges:
        assert upper - lower == pytest.approx(0.5, abs=2e-3)
    k = EQ10.numerator / EQ10.denominator[2]
    assert np.ravel(band.gains_mm_s) == pytest.approx([k] * 4, rel=5e-3)


def test_hydraulic_overlap_is_found_through_the_spool_and_its_hysteresis():
    rig = load_parameters(overrides={'plant.valve.overlap': 0.02, 'plant.valve.hysteresis': 0.005,
                                     'plant.valve.null_bias': 0.003})
    leg = identify_leg(rig, 0, duration_s=10.0)
    assert leg.band.overlap == pytest.approx(0.02, rel=0.2)
    assert leg.band.null_offset == pytest.approx(-0.003, abs=5e-4)         # the band sits where the spool is centred
    # The play shifts the band up on the rising sweep and down on the falling one, by half its width.
    assert leg.band.sweep_offset == pytest.approx(0.005 * FULL_OPENING_INPUT / 2, abs=0.01)
    assert leg.delay_steps == 6
    ideal = identify_leg(load_parameters(), 0, duration_s=10.0)
    assert ideal.band.overlap < 1e-3
    # Beyond the band the gains are the zero-lap valve's.
    assert leg.gains.extension_mm_s == pytest.approx(ideal.gains.extension_mm_s, rel=0.02)
    assert leg.gains.retraction_mm_s == pytest.approx(ideal.gains.retraction_mm_s, rel=0.02)


@pytest.mark.slow
def test_written_parameters_load_and_round_trip(tmp_path, hand_made):
    common = common_model(hand_made)
    base = {'plant.model': 'linear', 'sea.hs_m': 3.0, 'controller.du_weight': 0.7}
    path = tmp_path / 'rig_identified.yaml'
    path.write_text(merged_parameter_yaml(base, legs_section(common), 'a header\nof two lines'))
    loaded = load_parameters(path)
    assert loaded['plant.model'] == 'linear' and loaded['sea.hs_m'] == 3.0 and loaded['controller.du_weight'] == 0.7
    assert loaded['controller.model.numerator'] == [common.model.numerator]
    assert loaded['controller.model.denominator'] == list(common.model.denominator)
    assert loaded['controller.model.delay_steps'] == common.model.delay_steps
    assert loaded['controller.model.extension_gain_ratio'] == common.extension_gain_ratio
    for name in ('extension_gain_scale', 'retraction_gain_scale', 'extra_delay_steps', 'overlap'):
        assert loaded[f'controller.legs.{name}'] == list(getattr(common, name)), name
    again = tmp_path / 'again.yaml'
    again.write_text(merged_parameter_yaml(read_ros_yaml(path), {}, 'copy'))
    assert read_ros_yaml(again) == read_ros_yaml(path)


def _cli(*args):
    return subprocess.run([sys.executable, '-m', 'mpmpc_analysis.identify_cli', *args],
                          capture_output=True, text=True, timeout=300)


@pytest.mark.slow
def test_cli_legs_all_writes_json_and_parameters(tmp_path):
    out_json, out_yaml = tmp_path / 'legs.json', tmp_path / 'rig_identified.yaml'
    proc = _cli('--params', str(LINEAR_REFERENCE), '--legs', 'all', '--duration', '5', '--json', str(out_json),
                '--write-params', str(out_yaml))
    assert proc.returncode == 0, proc.stderr
    assert 'controller.legs.extra_delay_steps: [0, 0, 0, 0, 0, 0]' in proc.stdout
    doc = json.loads(out_json.read_text())
    assert [leg['leg'] for leg in doc['legs']] == [1, 2, 3, 4, 5, 6]
    assert all(leg['identified']['delay_steps'] == 6 for leg in doc['legs'])
    loaded = load_parameters(out_yaml)
    assert loaded['plant.model'] == 'linear'                         # the --params file's own keys came along
    assert loaded['controller.legs.extension_gain_scale'] == pytest.approx([1.0] * 6, abs=1e-3)
    assert loaded['controller.legs.overlap'] == pytest.approx([0.0] * 6, abs=1e-4)


@pytest.mark.parametrize('legs', [('0',), ('7',), ('1', '1'), ('one',)])
@pytest.mark.slow
def test_cli_bad_legs_exit_2(legs):
    proc = _cli('--legs', *legs)
    assert proc.returncode == 2 and 'Traceback' not in proc.stderr and '--legs' in proc.stderr


@pytest.mark.slow
def test_cli_write_params_needs_all_legs(tmp_path):
    proc = _cli('--legs', '1', '3', '--write-params', str(tmp_path / 'x.yaml'))
    assert proc.returncode == 2 and 'all six' in proc.stderr
