"""HDU model and delay-aware MPC: delay, stability, tracking (paper III.B and IV)."""
import copy

import numpy as np
import pytest
import scipy.signal

from mpmpc_common.linear_hdu import hdu_from_params
from mpmpc_controller.mpc import DelayAwareMpc, incremental_augmented
from mpmpc_plant.hdu_plant import HduBank

HOME = 0.905


@pytest.fixture(scope='module')
def model(params):
    return hdu_from_params(params)


def step_response(model, n=40, amplitude=1.0):
    plant = HduBank(model, HOME, np.full(1, HOME))
    y = [plant.lengths_m[0]]
    for _ in range(n):
        y.append(plant.step(np.array([amplitude]))[0])
    return (np.array(y) - HOME) * 1e3


def test_hdu_starts_to_respond_exactly_six_samples_after_a_step(model):
    # FIGURE 11: a step at k = 0 moves the cylinder from t = 6 samples on, so
    # samples 0..6 are still at rest and sample 7 is the first that differs.
    y = step_response(model)
    assert model.delay_steps == 6
    assert np.all(y[:7] == 0.0)
    assert y[7] > 0.0


def test_discrete_hdu_matches_continuous_transfer_function(params, model):
    # Independent implementation: scipy's continuous step response of eq. 10, shifted by 60 ms.
    y = step_response(model, n=200)
    t = np.arange(y.size) * 0.01
    tf = scipy.signal.lti(params['controller.model.numerator'], params['controller.model.denominator'])
    _, y_cont = scipy.signal.step(tf, T=t)
    y_ref = np.concatenate([np.zeros(6), y_cont[:-6]])   # 60 ms = 6 samples later
    np.testing.assert_allclose(y, y_ref, rtol=1e-6, atol=1e-9)
    # Nearly an integrator: velocity 79.216 / 0.98 mm/s per input unit, fading with the slow
    # pole at -0.01 / 0.98 rad/s.
    speed = 79.216 / 0.98 * np.exp(-0.01 / 0.98 * (t[-1] - 0.06))
    assert (y[-1] - y[-2]) / 0.01 == pytest.approx(speed, rel=0.005)


def test_holding_input_keeps_a_displaced_leg_at_rest(model):
    plant = HduBank(model, HOME, np.full(6, HOME + 0.03))
    hold = model.holding_input(np.full(6, 30.0))
    for _ in range(500):
        legs = plant.step(hold)
    np.testing.assert_allclose(legs, HOME + 0.03, atol=1e-12)


def probe_closed_loop(model, mpc):
    """Closed-loop matrix of plant + delay + observer + MPC at zero reference, by probing step()."""
    d = model.delay_steps
    plant = HduBank(model, 0.0, np.zeros(1))
    dm = mpc.delay_steps
    n = 3 + d + 4 + dm + 1

    def load(v):
        plant._x = v[:3].reshape(1, 3).copy()
        plant._pending.clear()
        plant._pending.extend(np.array([x]) for x in v[3:3 + d])
        mpc._xhat = v[3 + d:7 + d].reshape(1, 4).copy()
        mpc._du_line = v[7 + d:7 + d + dm].reshape(1, dm).copy()
        mpc._u = v[-1:].copy()

    def save():
        return np.concatenate([plant._x[0], np.concatenate(list(plant._pending)), mpc._xhat[0],
                               mpc._du_line[0], mpc._u])

    M = np.zeros((n, n))
    for i in range(n):
        v = np.zeros(n)
        v[i] = 1.0
        load(v)
        u = mpc.step(plant.lengths_m * 1e3, np.zeros((1, mpc.prediction_horizon)))
        plant.step(u)
        M[:, i] = save()
    return M


@pytest.mark.parametrize('control_horizon', [1, 2, 3, 5, 10])
def test_delay_aware_mpc_is_stable(params, model, control_horizon):
    mpc = DelayAwareMpc(model, 10, control_horizon, 0.5, params['controller.observer_poles'], 1e9, n_legs=1)
    eig = np.linalg.eigvals(probe_closed_loop(model, mpc))
    assert np.abs(eig).max() < 0.95
    # Eq. 24, separation: the loop's eigenvalues include the observer poles and those of A - B K_mpc.
    controller_eig = np.linalg.eigvals(mpc.A - mpc.B @ mpc.K_mpc[None, :])
    # (The controller's many eigenvalues at 0, from the delay line, are numerically smeared: skip them.)
    for pole in [*params['controller.observer_poles'], *controller_eig[np.abs(controller_eig) > 0.2]]:
        assert np.abs(eig - pole).min() < 1e-6


@pytest.mark.parametrize('control_horizon', [2, 3, 5, 10])
def test_literal_delay_free_design_is_unstable(params, model, control_horizon):
    # The paper's eq. 12-14 read literally: a delay-free prediction model on the delayed plant.
    mpc = DelayAwareMpc(model, 10, control_horizon, 0.5, params['controller.observer_poles'], 1e9,
                        n_legs=1, model_delay_steps=0)
    assert np.abs(np.linalg.eigvals(probe_closed_loop(model, mpc))).max() > 1.0


def test_observer_poles_are_placed(params, model):
    mpc = DelayAwareMpc(model, 10, 3, 0.5, params['controller.observer_poles'], 1e9, n_legs=1)
    A4, _, C4 = incremental_augmented(model.A, model.B[:, None], model.C[None, :])
    eig = np.sort(np.linalg.eigvals(A4 - np.outer(mpc.K_ob, C4[0])).real)
    np.testing.assert_allclose(eig, np.sort(params['controller.observer_poles']), atol=1e-8)


def track(model, params, reference, preview, n=1500, valve_limit=1e9, n_legs=1):
    """Closed loop on reference(t) [mm]; preview=True feeds y(k+7..k+16), else r(k) repeated."""
    mpc = DelayAwareMpc(model, 10, params['controller.control_horizon'], 0.5,
                        params['controller.observer_poles'], valve_limit, n_legs=n_legs)
    plant = HduBank(model, 0.0, np.zeros(n_legs))
    err, u_all = [], []
    for k in range(n):
        y = plant.lengths_m * 1e3
        if preview:
            ref = np.array([reference(k + 7 + j) for j in range(10)])
        else:
            ref = np.full(10, reference(k))
        u = mpc.step(y, np.tile(ref, (n_legs, 1)))
        plant.step(u)
        err.append(y - reference(k))
        u_all.append(u)
    return np.array(err), np.array(u_all)


def test_mpc_tracks_a_ramp(params, model):
    ramp = lambda k: 0.2 * max(k - 50, 0)      # 20 mm/s from k = 50  # noqa: E731
    err, _ = track(model, params, ramp, preview=True)
    # With the future reference: exact but for eq. 10's slow leak, whose growing input the
    # increment weight resists by a few 1e-5 mm.
    assert np.abs(err[-300:]).max() < 1e-4
    err_trad, _ = track(model, params, ramp, preview=False)
    lag = err_trad[-300:, 0]
    # Traditional MPC on r(k) only: a constant lag, at least the 60 ms delay times the slope.
    assert np.ptp(lag) < 1e-6
    assert -lag.mean() > 20.0 * 0.06


def test_commands_are_clipped_to_the_valve_limit(params, model):
    step = lambda k: 50.0 if k > 10 else 0.0  # noqa: E731
    err, u = track(model, params, step, preview=False, n=600, valve_limit=0.3)
    assert np.abs(u).max() <= 0.3 + 1e-12
    assert abs(err[-1, 0]) < 1e-3              # still gets there, just slower


@pytest.mark.parametrize('constraints', ['clip', 'qp'])
def test_holding_a_skipped_sample_equals_a_step_with_a_zero_increment(params, model, constraints):
    """A skipped sample (the plant held its command) advances the loops as a step whose move is du = 0:
    one whose command is already at the valve limit and whose reference pushes it further, so the
    clip makes du exactly 0."""
    limit = 0.3
    mpc = DelayAwareMpc(model, 10, 3, 0.5, params['controller.observer_poles'], limit, n_legs=2,
                        constraints=constraints)
    y, far = np.array([0.5, -0.2]), np.full((2, 10), 80.0)
    for _ in range(5):
        u = mpc.step(y, far)
    assert np.all(u == limit)                          # saturated: a step on ``far`` moves by du = 0
    held, stepped = mpc, copy.deepcopy(mpc)
    held.hold(y + 0.1)
    assert np.all(stepped.step(y + 0.1, far) == limit)
    for name in ('_xhat', '_du_line', '_u'):
        np.testing.assert_array_equal(getattr(held, name), getattr(stepped, name))
    ref = np.zeros((2, 10))
    np.testing.assert_array_equal(held.step(y, ref), stepped.step(y, ref))
