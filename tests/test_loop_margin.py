"""The MPC's gain margin on the coupled platform (issue 26): the loop's feedback response, the six-leg
experiment's choice of du_weight, and adaptation across a payload step on the hydraulic plant."""
import numpy as np
import pytest

from mpmpc_analysis.identification import (
    LOOP_GAIN_MARGIN,
    HduModel,
    all_legs_experiment,
    frequency_response_matrix,
    loop_check,
)
from mpmpc_analysis.offline_sim import run
from mpmpc_common.linear_hdu import hdu_from_params
from mpmpc_common.parameters import load_parameters
from mpmpc_controller.mpc import DelayAwareMpc
from mpmpc_plant.plants import make_plant

PAYLOAD = {'plant.platform.payload_mass_kg': 300.0, 'plant.platform.payload_com_m': [0.05, 0.0, 0.35],
           'plant.platform.payload_inertia_kgm2': [18.0, 18.0, 18.0]}       # config/examples/rig.yaml's


def _model(params) -> HduModel:
    return HduModel(params['controller.model.numerator'][0], tuple(params['controller.model.denominator']),
                    params['controller.model.delay_steps'], params['timing.sample_time_s'])


@pytest.mark.parametrize('delay', [0, 6])
def test_feedback_state_space_is_what_step_does(delay):
    # An impulse of y into step() (reference 0, no limits): u(k) = c a^(k-1) b, u(0) = 0.
    params = load_parameters()
    mpc = DelayAwareMpc(hdu_from_params(params), 10, 3, 0.5, params['controller.observer_poles'], np.inf,
                        n_legs=1, model_delay_steps=delay, constraints='none')
    a, b, c = mpc.feedback_state_space()
    u = [mpc.step(np.array([1.0 if k == 0 else 0.0]), np.zeros((1, 10)))[0] for k in range(40)]
    s, expected = b.copy(), [0.0]
    for _ in range(39):
        expected.append(float(c @ s))
        s = a @ s
    assert np.allclose(u, expected, rtol=1e-9, atol=1e-12)
    f = np.array([3.0])
    z = np.exp(2j * np.pi * 3.0 * 0.01)
    assert mpc.feedback_response(f)[0] == pytest.approx(c @ np.linalg.solve(z * np.eye(a.shape[0]) - a, b))


def test_frequency_response_of_the_linear_plant_is_eq10_on_the_diagonal():
    # The linear plant is eq. 10 per leg, uncoupled: G is diagonal and its diagonal is eq. 10's ZOH
    # with the delay, y(k) measured before u(k) (one more sample).
    params = load_parameters(overrides={'plant.model': 'linear'})
    record = all_legs_experiment(make_plant(params, (0.0, 0.0)), 0.01)
    f, g = frequency_response_matrix(record)
    m = hdu_from_params(params)
    z = np.exp(2j * np.pi * f * 0.01)
    expected = np.array([m.C @ np.linalg.solve(zk * np.eye(3) - m.A, m.B) * zk ** -(m.delay_steps) for zk in z])
    # A Welch estimate of an integrating plant (5 s segments, 40 s): within 15 % in 4-20 Hz, coupling small.
    band = (f > 4.0) & (f < 20.0)
    assert np.abs(g[band][:, 0, 0] / expected[band] - 1.0).max() < 0.15
    assert np.abs(np.angle(g[band][:, 0, 0] / expected[band])).max() < 0.15
    assert (np.abs(g[band][:, 0, 1:]).max(axis=1) < 0.2 * np.abs(expected[band])).all()


def test_loop_check_keeps_the_weight_on_the_bare_rig_and_raises_it_under_the_tall_payload():
    bare = load_parameters()
    check = loop_check(bare, _model(bare), all_legs_experiment(make_plant(bare, (0.0, 0.0)), 0.01))
    assert check.du_weight == bare['controller.du_weight']
    assert check.loop_gain == check.configured_loop_gain <= 1.0 / LOOP_GAIN_MARGIN
    loaded = load_parameters(overrides=PAYLOAD)
    check = loop_check(loaded, _model(loaded), all_legs_experiment(make_plant(loaded, (0.0, 0.0)), 0.01))
    assert check.configured_loop_gain > 1.0 / LOOP_GAIN_MARGIN      # the rocking mode near 20 Hz
    assert check.du_weight > loaded['controller.du_weight']
    assert check.loop_gain <= 1.0 / LOOP_GAIN_MARGIN


def test_adaptation_across_a_payload_step_matches_the_payload_from_the_start():
    # Issue 26: the payload steps in at 10 s; with adaptation on, MPMPC's max leg error over the last
    # 10 s is within 20 % of a run that had it from the start. The controller keeps the margin the
    # six-leg check asks for under this payload (du_weight 2, test above); at the default 0.5 the
    # payload's rocking mode rings near 20 Hz and the gain estimates drift on it.
    errors = []
    for start_s in (0.0, 10.0):
        params = load_parameters(overrides={**PAYLOAD, 'plant.platform.payload_from_s': start_s,
                                            'controller.adaptation.enabled': True, 'controller.du_weight': 2.0})
        log = run(params, 'mpmpc', 30.0, 0)
        errors.append(float(np.abs(log.legs - log.reference)[2000:].max()))
    assert errors[0] < 0.5e-3
    assert abs(errors[1] - errors[0]) <= 0.2 * errors[0]
