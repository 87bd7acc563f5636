"""Constrained MPC (controller.constraints = qp): the QP's solution, and the closed loop under limits."""
import numpy as np
import pytest
import scipy.optimize

from mpmpc_analysis.offline_sim import run
from mpmpc_common.linear_hdu import hdu_from_params
from mpmpc_common.parameters import load_parameters
from mpmpc_controller.constrained_mpc import SLACK_PENALTY
from mpmpc_controller.mpc import DelayAwareMpc, delay_augmented, incremental_augmented, prediction_matrices
from mpmpc_plant.hdu_plant import HduBank

N_P, N_C, WEIGHT = 10, 3, 0.5
STROKE_MM = (-100.0, 100.0)


@pytest.fixture(scope='module')
def model(params):
    return hdu_from_params(params)


def make_mpc(model, params, constraints, valve_limit=10.0, speed_mm_s=500.0, n_legs=1):
    return DelayAwareMpc(model, N_P, N_C, WEIGHT, params['controller.observer_poles'], valve_limit, n_legs=n_legs,
                         constraints=constraints, stroke_mm=STROKE_MM, speed_limit_mm_s=speed_mm_s)


def closed_loop(mpc, model, reference, n):
    """Commands and leg displacements [mm] of one leg on the model itself, reference(k) repeated."""
    plant = HduBank(model, 0.0, np.zeros(1))
    u_all, y_all = [], []
    for k in range(n):
        y = plant.lengths_m * 1e3
        u = mpc.step(y, np.full((1, N_P), reference(k)))
        plant.step(u)
        u_all.append(u[0])
        y_all.append(y[0])
    return np.array(u_all), np.array(y_all)


def test_qp_is_the_unconstrained_move_when_no_limit_binds(params, model):
    sine = lambda k: 20.0 * np.sin(2 * np.pi * 0.2 * k * 0.01)  # noqa: E731  (20 mm, 0.2 Hz: 25 mm/s, |u| < 1)
    u_none, y_none = closed_loop(make_mpc(model, params, 'none'), model, sine, 800)
    qp = make_mpc(model, params, 'qp')
    u_qp, y_qp = closed_loop(qp, model, sine, 800)
    assert np.abs(u_none).max() > 0.2                      # the loop does move
    np.testing.assert_allclose(u_qp, u_none, rtol=0, atol=1e-12)
    np.testing.assert_allclose(y_qp, y_none, rtol=0, atol=1e-10)


def test_qp_meets_the_speed_limit_that_clip_breaks_on_a_step(params, model):
    # A 60 mm step: unconstrained, the command reaches ~40 and the legs ~2.4 m/s.
    step = lambda k: 60.0 if k >= 10 else 0.0  # noqa: E731
    u_none, _ = closed_loop(make_mpc(model, params, 'none'), model, step, 400)
    _, y_clip = closed_loop(make_mpc(model, params, 'clip', valve_limit=3.0), model, step, 400)
    u_qp, y_qp = closed_loop(make_mpc(model, params, 'qp', valve_limit=3.0, speed_mm_s=100.0), model, step, 400)
    speed = lambda y: np.abs(np.diff(y)) / 0.01  # noqa: E731
    assert np.abs(u_none).max() > 3.0 and speed(y_clip).max() > 150.0       # the limits bind
    assert np.abs(u_qp).max() <= 3.0 + 1e-12
    assert speed(y_qp).max() <= 100.0 + 1e-6                 # the plant is the model: as predicted
    # 60 mm at 100 mm/s takes 0.6 s after the 60 ms delay; it gets there no sooner, and not much later.
    arrival = np.argmax(np.abs(y_qp - 60.0) < 0.5)
    assert 10 + 6 + 59 <= arrival <= 10 + 6 + 70
    assert abs(y_qp[-1] - 60.0) < 1e-6


def test_qp_keeps_the_predicted_legs_in_the_stroke_where_clip_overshoots(params, model):
    near_end = lambda k: 99.8 if k >= 10 else 0.0  # noqa: E731  (0.2 mm short of the stroke end)
    _, y_clip = closed_loop(make_mpc(model, params, 'clip', valve_limit=3.0), model, near_end, 400)
    _, y_qp = closed_loop(make_mpc(model, params, 'qp', valve_limit=3.0, speed_mm_s=1e4), model, near_end, 400)
    assert y_clip.max() > STROKE_MM[1] + 0.2
    assert y_qp.max() <= STROKE_MM[1] + 1e-6
    assert abs(y_qp[-1] - 99.8) < 1e-6


def increment_matrices(model, d):
    """F, Phi of the increments y(k+j) - y(k+j-1), j = d+1 .. d+N_p, as differences of the output rows."""
    A, B, C = incremental_augmented(*delay_augmented(model, d))
    F, Phi = prediction_matrices(A, B, C, d - 1, N_P + 1, N_C)
    return np.diff(F, axis=0), np.diff(Phi, axis=0)


def reference_solution(Phi, Phi_inc, error, u_prev, y_free, dy_free, valve_limit, step_limit):
    """The QP written out directly and solved by OSQP (ADMM, polished): (dU, s_y, s_v)."""
    n = N_C + 2

    def inequalities(w):          # >= 0, affine in w = (dU, s_y, s_v)
        du, s_y, s_v = w[:N_C], w[N_C], w[N_C + 1]
        u = u_prev + np.cumsum(du)
        y = y_free + Phi @ du
        dy = dy_free + Phi_inc @ du
        return np.concatenate([valve_limit - u, valve_limit + u, STROKE_MM[1] + s_y - y, y - STROKE_MM[0] + s_y,
                               step_limit + s_v - dy, step_limit + s_v + dy, [s_y, s_v]])

    offset = inequalities(np.zeros(n))
    rows = np.column_stack([inequalities(e) - offset for e in np.eye(n)])     # rows @ w + offset >= 0
    P = np.zeros((n, n))
    P[:N_C, :N_C] = Phi.T @ Phi + WEIGHT * np.eye(N_C)
    P[N_C:, N_C:] = SLACK_PENALTY * np.eye(2)
    q = np.concatenate([-Phi.T @ error, [SLACK_PENALTY, SLACK_PENALTY]])
    result = scipy.optimize.minimize(
        lambda w: (0.5 * w @ P @ w + q @ w, P @ w + q), np.zeros(n), jac=True, hess=lambda w: P,
        method='trust-constr', constraints=[scipy.optimize.LinearConstraint(rows, -offset, np.inf)],
        options={'gtol': 1e-12, 'xtol': 1e-14, 'maxiter': 5000})
    assert result.status in (1, 2), result.message
    return result.x


@pytest.mark.slow
def test_qp_solution_meets_the_limits_and_matches_an_independent_solve(params, model):
    rng = np.random.default_rng(7)
    valve_limit, speed = 2.0, 150.0
    step_limit = speed * 0.01
    n_legs = 40
    mpc = make_mpc(model, params, 'qp', valve_limit=valve_limit, speed_mm_s=speed, n_legs=n_legs)
    move = mpc.move
    F_inc, Phi_inc = increment_matrices(model, mpc.delay_steps)
    # The increment prediction is what the controller uses (its own construction is different).
    np.testing.assert_allclose(move.G[4 * N_P + 2 * N_C - 2 * N_P:4 * N_P + 2 * N_C - N_P, :N_C], Phi_inc,
                               rtol=0, atol=1e-12)
    # States near the stroke ends, moving fast, references beyond what the limits allow.
    u_prev = rng.uniform(-valve_limit, valve_limit, n_legs)
    y0 = rng.uniform(-110.0, 110.0, n_legs)
    v0 = rng.uniform(-3.0, 3.0, n_legs)           # mm per sample: up to 300 mm/s
    y_free = y0[:, None] + v0[:, None] * np.arange(1, N_P + 1)
    dy_free = np.repeat(v0[:, None], N_P, axis=1)
    error = rng.uniform(-60.0, 60.0, (n_legs, 1)) + rng.normal(0.0, 5.0, (n_legs, N_P))
    du_free = error @ np.linalg.solve(mpc.Phi.T @ mpc.Phi + WEIGHT * np.eye(N_C), mpc.Phi.T).T
    du = move.solve(du_free, error, u_prev, y_free, dy_free)
    assert (move.last_iterations > 0).mean() > 0.9          # nearly all violate a limit unconstrained
    slack_used = 0
    for leg in range(n_legs):
        w_ref = reference_solution(mpc.Phi, Phi_inc, error[leg], u_prev[leg], y_free[leg],
                                                 dy_free[leg], valve_limit, step_limit)
        np.testing.assert_allclose(du[leg], w_ref[:N_C], rtol=0, atol=1e-6, err_msg=f'leg {leg}')
        u = u_prev[leg] + np.cumsum(du[leg])
        assert np.abs(u).max() <= valve_limit + 1e-9                      # hard
        # Soft: the outputs exceed their bounds by no more than the independent solve's slack.
        y = y_free[leg] + mpc.Phi @ du[leg]
        dy = dy_free[leg] + Phi_inc @ du[leg]
        excess_y = max(0.0, np.max(y - STROKE_MM[1]), np.max(STROKE_MM[0] - y))
        excess_v = max(0.0, np.max(np.abs(dy) - step_limit))
        assert excess_y <= w_ref[N_C] + 1e-6 and excess_v <= w_ref[N_C + 1] + 1e-6
        slack_used += (w_ref[N_C] > 1e-3) + (w_ref[N_C + 1] > 1e-3)
    assert slack_used > 0                                  # some cases are infeasible without slack


def test_warm_start_gives_the_cold_solution(params, model):
    rng = np.random.default_rng(3)
    mpc = make_mpc(model, params, 'qp', valve_limit=1.0, speed_mm_s=100.0, n_legs=6)
    error = rng.uniform(-40.0, 40.0, (6, N_P))
    args = (error @ np.linalg.solve(mpc.Phi.T @ mpc.Phi + WEIGHT * np.eye(N_C), mpc.Phi.T).T, error,
            rng.uniform(-1.0, 1.0, 6), rng.uniform(-90.0, 90.0, (6, N_P)), rng.uniform(-1.5, 1.5, (6, N_P)))
    cold = mpc.move.solve(*args)
    assert (mpc.move.last_iterations > 1).any()
    warm = mpc.move.solve(*args)
    assert (mpc.move.last_iterations[mpc.move.last_iterations > 0] == 1).all()    # the old active set at once
    np.testing.assert_allclose(warm, cold, rtol=0, atol=1e-12)


# Limits that bind on a rough sea, on the linear reference plant (the controller's own model): the QP's
# predictions are then the legs' motion, so its limits hold on the legs themselves.
TIGHT = {'sea.hs_m': 4.0, 'sea.mean_period_s': 7.0, 'controller.valve_limit': 1.0,
         'controller.leg_speed_limit_mps': 0.08, 'plant.model': 'linear', 'controller.model.extension_gain_ratio': 1.0}


@pytest.mark.parametrize('mode', ['mpc', 'mpmpc'])
def test_closed_loop_qp_keeps_command_reference_and_speed_within_limits(mode):
    p_qp = load_parameters(None, dict(TIGHT, **{'controller.constraints': 'qp'}))
    p_none = load_parameters(None, dict(TIGHT, **{'controller.constraints': 'none'}))
    qp, free = run(p_qp, mode, 30.0, 0), run(p_none, mode, 30.0, 0)
    limit_mm_s = 80.0
    speed = lambda log: np.abs(np.diff(log.legs, axis=0)) * 1e3 / 0.01  # noqa: E731
    assert np.abs(free.valve).max() > 1.0 and speed(free).max() > 1.1 * limit_mm_s        # the limits bind
    assert np.abs(qp.valve).max() <= 1.0
    lo, hi = p_qp['platform.leg_min_m'], p_qp['platform.leg_max_m']
    assert lo - 1e-9 <= qp.legs.min() and qp.legs.max() <= hi + 1e-9
    assert speed(qp).max() <= limit_mm_s * 1.01
    again = run(p_qp, mode, 30.0, 0)
    np.testing.assert_array_equal(again.valve, qp.valve)                               # deterministic
