"""Tests of mpmpc_predictor: moving average, BIC order, RLS, AR forecast, lag compensation, NaN handling."""
import math
import warnings

import numpy as np
import pytest
from statsmodels.tsa.ar_model import AutoReg, ar_select_order

from mpmpc_common.parameters import load_parameters
from mpmpc_predictor.ar_model import (SlidingWindowRls, ar_forecast, fit_ar, prediction_error_ratio,
                                      select_order_bic)
from mpmpc_predictor.motion_predictor import Forecast, MotionPredictor
from mpmpc_predictor.moving_average import MovingAverageFilter

T = 0.01                       # sample time [s]
NOISE = np.deg2rad(0.01)       # IMU noise bound [rad]


def narrow_band(n: int, rms_deg: float, seed: int) -> np.ndarray:
    """Ship-roll-like signal: 50 sinusoids in 0.5..1.5 rad/s, scaled to rms_deg [rad], shape (n,)."""
    rng = np.random.default_rng(seed)
    omega = rng.uniform(0.5, 1.5, 50)
    phase = rng.uniform(0.0, 2.0 * np.pi, 50)
    s = np.sin(np.outer(np.arange(n) * T, omega) + phase).sum(axis=1)
    return s * (np.deg2rad(rms_deg) / s.std())


def imu(signal: np.ndarray, seed: int) -> np.ndarray:
    """Signal plus uniform +-0.01 deg noise (paper II.B)."""
    return signal + NOISE * np.random.default_rng(seed).uniform(-1.0, 1.0, signal.shape)


def causal_mean(x: np.ndarray, window: int) -> np.ndarray:
    """Independent moving average: element j is mean(x[j .. j+window-1]) (output at sample j+window-1)."""
    return np.convolve(x, np.ones(window) / window, mode='valid')


@pytest.fixture(scope='module')
def filtered_noisy() -> np.ndarray:
    return causal_mean(imu(narrow_band(4000, 1.5, seed=1), seed=2), 5)


# ----------------------------------------------------------------------------- moving average

@pytest.mark.parametrize('window', [1, 3, 5, 9])
def test_moving_average_of_ramp_lags_exactly_l_samples(window):
    filt = MovingAverageFilter(window, channels=2)
    assert filt.lag_samples == (window - 1) / 2
    lag = (window - 1) // 2
    k = np.arange(60)
    ramp = np.column_stack((0.003 * k - 0.1, -0.002 * k + 0.05))
    for i, x in enumerate(ramp):
        out = filt.update(x)
        if i < window - 1:
            assert out is None
        else:
            np.testing.assert_allclose(out, ramp[i - lag], rtol=0, atol=1e-15)


def test_moving_average_equals_convolution():
    x = np.random.default_rng(3).normal(size=(200, 2))
    filt = MovingAverageFilter(7, channels=2)
    out = np.array([y for y in (filt.update(row) for row in x) if y is not None])
    expected = np.column_stack([causal_mean(x[:, c], 7) for c in range(2)])
    np.testing.assert_allclose(out, expected, rtol=0, atol=1e-14)


# ----------------------------------------------------------------------------- BIC order

def _statsmodels_order(x, max_order):
    sel = ar_select_order(x, maxlag=max_order, ic='bic', trend='n')
    return 0 if sel.ar_lags is None else len(sel.ar_lags)


@pytest.mark.parametrize('max_order', [4, 8])
def test_bic_order_equals_statsmodels_on_every_window(filtered_noisy, max_order):
    starts = range(0, filtered_noisy.size - 50, 23)
    ours = [select_order_bic(filtered_noisy[s:s + 50], max_order) for s in starts]
    theirs = [_statsmodels_order(filtered_noisy[s:s + 50], max_order) for s in starts]
    assert ours == theirs
    assert len(set(ours)) > 2   # the windows really exercise different orders


def test_bic_order_on_white_noise_matches_statsmodels_without_order_zero():
    # statsmodels also scores order 0 (a predictor needs p >= 1): compare with its best p >= 1.
    rng = np.random.default_rng(4)
    for _ in range(40):
        x = rng.normal(size=50)
        bic = ar_select_order(x, maxlag=8, ic='bic', trend='n').bic
        best = min((key for key in bic if key != 0), key=lambda key: bic[key])
        assert select_order_bic(x, 8) == len(best)


# ----------------------------------------------------------------------------- batch fit and RLS

@pytest.mark.parametrize('order', [1, 3, 8])
def test_fit_ar_equals_autoreg(filtered_noisy, order):
    for start in (0, 700, 2100):
        x = filtered_noisy[start:start + 50]
        expected = AutoReg(x, lags=order, trend='n').fit().params
        np.testing.assert_allclose(fit_ar(x, order), expected, rtol=1e-8, atol=1e-10)


def _rss(x, coeffs):
    p = coeffs.size
    design = np.column_stack([x[p - i:x.size - i] for i in range(1, p + 1)])
    return float(np.sum((x[p:] - design @ coeffs) ** 2))


@pytest.mark.parametrize('order', [2, 5, 8])
def test_rls_equals_autoreg_after_hundreds_of_slides(filtered_noisy, order):
    n = 50
    rls = SlidingWindowRls(filtered_noisy[:n], order, covariance_limit=1e12)
    for k in range(n, n + 600):
        rls.update(filtered_noisy[k])
        if (k - n) % 40 == 39:
            window = filtered_noisy[k - n + 1:k + 1]
            expected = AutoReg(window, lags=order, trend='n').fit().params
            np.testing.assert_allclose(rls.coeffs, expected, rtol=0, atol=1e-5 * np.abs(expected).max())
            # The least-squares optimum is well conditioned even where the coefficients are not.
            assert _rss(window, rls.coeffs) <= _rss(window, expected) * (1.0 + 1e-9)
    assert rls.resets == 0


def test_rls_covariance_bound_resets_every_sample_and_stays_exact(filtered_noisy):
    # trace((X^T X)^-1) of this data is ~1e6..1e9, far above 1: the RLS can never run, every
    # slide is a batch refit, and the coefficients are still the exact least squares.
    rls = SlidingWindowRls(filtered_noisy[:50], 4, covariance_limit=1.0)
    for k in range(50, 150):
        rls.update(filtered_noisy[k])
        expected = AutoReg(filtered_noisy[k - 49:k + 1], lags=4, trend='n').fit().params
        np.testing.assert_allclose(rls.coeffs, expected, rtol=1e-8, atol=1e-10)
    assert rls.resets == 100


@pytest.mark.parametrize('order', [2, 8])
def test_rls_resets_on_frozen_sensor_and_recovers(filtered_noisy, order):
    # A sensor stuck for 1.2 s makes the window rank deficient: the covariance bound must trip
    # (instead of P blowing up), and once the stuck samples have left the window the recursion
    # must run again (no further resets) and match the batch fit.
    x = filtered_noisy[:1200].copy()
    x[400:520] = x[400]
    n = 50
    rls = SlidingWindowRls(x[:n], order, covariance_limit=1e12)
    resets = []
    for k in range(n, x.size):
        rls.update(x[k])
        resets.append(rls.resets)
        clean = k < 400 or k - n + 1 >= 520 + order + 20
        if clean and k % 25 == 0:
            expected = AutoReg(x[k - n + 1:k + 1], lags=order, trend='n').fit().params
            np.testing.assert_allclose(rls.coeffs, expected, rtol=0, atol=1e-5 * np.abs(expected).max())
    resets = np.array(resets)
    assert resets[400 - n] == 0
    assert resets[520 - n] > 50                       # tripped during the freeze
    assert resets[-1] == resets[520 + n + order - n]  # and stopped once the window is clean again


# ----------------------------------------------------------------------------- forecast

def test_ar2_forecast_of_sampled_sinusoid_is_exact():
    omega, amp, phase = 1.1, 0.02, 0.4
    k = np.arange(300)
    x = amp * np.sin(omega * T * k + phase)
    coeffs = np.array([2.0 * math.cos(omega * T), -1.0])      # x(t) = 2 cos(wT) x(t-1) - x(t-2)
    np.testing.assert_allclose(ar_forecast(x[:100], coeffs, 200), x[100:], rtol=0, atol=1e-12)
    np.testing.assert_allclose(fit_ar(x[:50], 2), coeffs, rtol=0, atol=1e-9)


def test_ar_forecast_matches_direct_recursion():
    rng = np.random.default_rng(5)
    history = rng.normal(size=20)
    coeffs = rng.normal(scale=0.3, size=6)
    seq = list(history)
    for _ in range(25):
        seq.append(sum(c * seq[-1 - i] for i, c in enumerate(coeffs)))
    np.testing.assert_allclose(ar_forecast(history, coeffs, 25), seq[20:], rtol=1e-12, atol=1e-14)


def test_prediction_error_ratio_is_eq3():
    actual = np.array([1.0, -2.0, 3.0, -4.0])
    assert prediction_error_ratio(actual * 1.1, actual) == pytest.approx(0.1)
    assert prediction_error_ratio(actual + 0.5, actual) == pytest.approx(2.0 / 10.0)
    with pytest.raises(ValueError):
        prediction_error_ratio(actual[:3], actual)


# ----------------------------------------------------------------------------- motion predictor

def _run(predictor, roll, pitch):
    return [predictor.update(r, p) for r, p in zip(roll, pitch)]


def test_warm_up_and_forecast_shape():
    params = load_parameters()
    predictor = MotionPredictor.from_params(params)
    horizon = params['hdu.delay_steps'] + params['controller.prediction_horizon']
    warm_up = params['predictor.filter_window'] - 1 + params['predictor.data_window'] * params['predictor.lag_spacing']
    roll = imu(narrow_band(warm_up + 30, 1.5, seed=6), seed=7)
    out = _run(predictor, roll, -0.5 * roll)
    assert all(f is None for f in out[:warm_up - 1])
    first = out[warm_up - 1]
    assert isinstance(first, Forecast) and first.step == warm_up - 1
    assert predictor.horizon == horizon == 16
    assert first.horizon.shape == (horizon, 2) and first.current.shape == (2,)
    assert all(1 <= p <= params['predictor.max_order'] for p in first.orders)
    assert [f.step for f in out[warm_up - 1:]] == list(range(warm_up - 1, len(roll)))


def test_current_estimate_of_ramp_is_not_lagged():
    predictor = MotionPredictor(filter_window=5, data_window=50, max_order=8, horizon=16,
                                reselect_period_steps=100, covariance_limit=1e12)
    lag = predictor.lag_samples
    slope = np.deg2rad(0.05)                    # per sample
    k = np.arange(300)
    roll, pitch = slope * k - 0.1, -0.5 * slope * k + 0.02
    out = _run(predictor, roll, pitch)
    errors_comp, errors_uncomp, errors_h_comp, errors_h_uncomp = [], [], [], []
    j = 16 - lag                                 # a horizon step both variants can express
    for i, f in enumerate(out):
        if f is None:
            continue
        truth = np.array((roll[i], pitch[i]))
        errors_comp.append(np.abs(f.current - truth).max())
        errors_uncomp.append(np.abs(f.filtered - truth).max())
        truth_j = np.array((roll[i] + slope * j, pitch[i] - 0.5 * slope * j))
        errors_h_comp.append(np.abs(f.horizon[j - 1] - truth_j).max())
        errors_h_uncomp.append(np.abs(f.horizon[j - 1 - lag] - truth_j).max())
    assert np.min(errors_uncomp) == pytest.approx(slope * lag, rel=1e-9)   # f(k) = s(k - L)
    assert max(errors_comp) < 1e-6 * slope * lag
    assert max(errors_h_comp) < 1e-6 * slope * lag
    assert np.min(errors_h_uncomp) == pytest.approx(slope * lag, rel=1e-6)


def test_current_estimate_of_sine_is_not_lagged():
    predictor = MotionPredictor(filter_window=5, data_window=50, max_order=8, horizon=16,
                                reselect_period_steps=100, covariance_limit=1e12)
    k = np.arange(800)
    roll = np.deg2rad(2.0) * np.sin(1.2 * T * k)
    pitch = np.deg2rad(1.0) * np.sin(0.7 * T * k + 1.0)
    out = _run(predictor, roll, pitch)
    comp = [np.abs(f.current - (roll[i], pitch[i])) for i, f in enumerate(out) if f is not None]
    uncomp = [np.abs(f.filtered - (roll[i], pitch[i])) for i, f in enumerate(out) if f is not None]
    # What is left is the filter's amplitude loss 1 - sin(W wT/2) / (W sin(wT/2)) ~ 1e-4, not its lag.
    assert np.all(np.mean(comp, axis=0) < 0.02 * np.mean(uncomp, axis=0))


def test_sixteen_step_prediction_error_on_noisy_narrow_band_signal():
    predictor = MotionPredictor.from_params(load_parameters())
    n, horizon, lag = 6000, predictor.horizon, predictor.lag_samples
    true = np.column_stack((narrow_band(n, 1.5, seed=8), narrow_band(n, 1.0, seed=9)))
    meas = np.column_stack((imu(true[:, 0], seed=10), imu(true[:, 1], seed=11)))
    filtered_at = np.full_like(meas, np.nan)               # causal filter output at each sample
    filtered_at[4:] = np.column_stack([causal_mean(meas[:, c], 5) for c in range(2)])
    out = _run(predictor, meas[:, 0], meas[:, 1])
    ks = np.array([i for i, f in enumerate(out) if f is not None and i + horizon + lag < n])
    pred = np.array([out[i].horizon for i in ks])                   # (K, H, 2)
    idx = ks[:, None] + np.arange(1, horizon + 1)
    for c in range(2):
        mu_true = prediction_error_ratio(pred[:, :, c], true[idx, c])
        mu_last = prediction_error_ratio(pred[:, -1, c], true[ks + horizon, c])
        mu_filtered = prediction_error_ratio(pred[:, :, c], filtered_at[idx + lag, c])
        mu_hold = prediction_error_ratio(np.repeat(meas[ks, c:c + 1], horizon, axis=1), true[idx, c])
        assert mu_true < 0.025 and mu_filtered < 0.025 and mu_last < 0.05
        assert mu_true < 0.3 * mu_hold     # much better than holding the current measurement (MPC)
        # Steps L+1..H without lag compensation would read f_hat(k+j) as s(k+j).
        j = np.arange(lag + 1, horizon + 1)
        later = ks[:, None] + j
        mu_comp = prediction_error_ratio(pred[:, j - 1, c], true[later, c])
        mu_uncomp = prediction_error_ratio(pred[:, j - 1 - lag, c], true[later, c])
        assert mu_comp < 0.8 * mu_uncomp
    assert predictor.rls_resets == 0


def test_non_finite_samples_never_reach_the_model():
    # Run A gets NaN/inf samples (also in warm-up, also in one channel only); run B never sees them.
    # A short re-selection period makes the schedule matter: if rejected samples advanced it,
    # the RLS would be refitted at other samples and the forecasts would no longer be identical.
    def make():
        return MotionPredictor(filter_window=5, data_window=30, max_order=6, horizon=16,
                               reselect_period_steps=7, covariance_limit=1e12)
    n = 900
    roll = imu(narrow_band(n, 1.5, seed=12), seed=13)
    pitch = imu(narrow_band(n, 1.0, seed=14), seed=15)
    rng = np.random.default_rng(16)
    bad = np.zeros(n, dtype=bool)
    bad[rng.choice(n, 60, replace=False)] = True
    bad[[2, 20, 34, 35, 36]] = True
    roll_a, pitch_a = roll.copy(), pitch.copy()
    codes = rng.integers(0, 4, n)
    roll_a[bad & (codes == 0)] = np.nan
    pitch_a[bad & (codes == 1)] = np.inf
    roll_a[bad & (codes == 2)] = -np.inf
    roll_a[bad & (codes == 3)] = np.nan
    pitch_a[bad & (codes == 3)] = np.nan
    a, b = make(), make()
    out_a = _run(a, roll_a, pitch_a)
    out_b = _run(b, roll[~bad], pitch[~bad])
    assert a.rejected_samples == bad.sum() and b.rejected_samples == 0
    assert all(out_a[i] is None for i in np.flatnonzero(bad))
    accepted = [out_a[i] for i in np.flatnonzero(~bad)]
    assert sum(f is not None for f in accepted) == sum(f is not None for f in out_b) > 700
    for i, fa, fb in zip(np.flatnonzero(~bad), accepted, out_b):
        assert (fa is None) == (fb is None)
        if fa is not None:
            assert fa.step == i
            assert fa.orders == fb.orders
            np.testing.assert_array_equal(fa.filtered, fb.filtered)
            np.testing.assert_array_equal(fa.current, fb.current)
            np.testing.assert_array_equal(fa.horizon, fb.horizon)
    assert a.rls_resets == b.rls_resets


def test_constant_attitude_is_predicted_despite_rank_deficient_windows():
    predictor = MotionPredictor(filter_window=3, data_window=20, max_order=4, horizon=16,
                                reselect_period_steps=100, covariance_limit=1e12)
    with warnings.catch_warnings():
        warnings.simplefilter('error')              # no overflow / invalid-value warnings
        out = _run(predictor, np.full(80, 0.03), np.full(80, -0.01))
    last = out[-1]
    np.testing.assert_allclose(last.horizon, np.tile((0.03, -0.01), (16, 1)), rtol=1e-9)
    assert predictor.rls_resets > 0    # every slide of a constant window is a batch refit


def test_invalid_configuration_is_refused():
    with pytest.raises(ValueError):
        MotionPredictor(4, 50, 8, 16, 100, 1e12)    # even filter window
    with pytest.raises(ValueError):
        MotionPredictor(5, 16, 8, 16, 100, 1e12)    # window too short for max_order
    with pytest.raises(ValueError):
        SlidingWindowRls(np.array([0.0, 1.0, np.nan, 2.0, 3.0, 4.0]), 2, 1e12)
