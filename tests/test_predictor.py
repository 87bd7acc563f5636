"""Tests of mpmpc_predictor: moving average, BIC order, RLS, spaced-lag AR forecast, lag compensation,
warm-up, NaN handling; the methods (ar, kalman, wiener) on known signals, missing samples, the per-step scores."""
import math
import warnings

import numpy as np
import pytest
from statsmodels.tsa.ar_model import AutoReg, ar_select_order

from mpmpc_analysis.metrics import prediction_scores
from mpmpc_common.parameters import ParameterError, ar_lag_spacing, load_parameters
from mpmpc_predictor.ar_model import SlidingWindowRls, ar_forecast, fit_ar, prediction_error_ratio, select_order_bic
from mpmpc_predictor.kalman_filter import KinematicKalmanFilter, kinematic_model
from mpmpc_predictor.motion_predictor import Forecast, MotionPredictor
from mpmpc_predictor.moving_average import MovingAverageFilter
from mpmpc_predictor.wiener import SlidingWindowLeastSquares, WienerPredictor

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


def _spaced_lags(order, spacing):
    return [spacing * i for i in range(1, order + 1)]


def _autoreg_bic_order(x, max_order, spacing):
    """argmin over p = 1..max_order of statsmodels' BIC on the common sample (ties: lowest p)."""
    bic = [AutoReg(x, lags=_spaced_lags(p, spacing), trend='n', hold_back=max_order * spacing).fit().bic
           for p in range(1, max_order + 1)]
    return 1 + int(np.argmin(bic))


@pytest.mark.parametrize('max_order', [4, 8])
def test_bic_order_equals_statsmodels_on_every_window(filtered_noisy, max_order):
    starts = range(0, filtered_noisy.size - 50, 23)
    ours = [select_order_bic(filtered_noisy[s:s + 50], max_order) for s in starts]
    theirs = [_statsmodels_order(filtered_noisy[s:s + 50], max_order) for s in starts]
    assert ours == theirs
    assert len(set(ours)) > 2   # the windows really exercise different orders


@pytest.mark.parametrize('max_order, spacing, n', [(8, 1, 50), (4, 3, 60), (6, 10, 200), (12, 20, 400)])
def test_spaced_bic_order_equals_statsmodels_autoreg(filtered_noisy, max_order, spacing, n):
    starts = range(0, filtered_noisy.size - n, 97)
    ours = [select_order_bic(filtered_noisy[s:s + n], max_order, spacing) for s in starts]
    assert ours == [_autoreg_bic_order(filtered_noisy[s:s + n], max_order, spacing) for s in starts]
    assert len(set(ours)) > 1


def test_bic_order_on_white_noise_matches_statsmodels_without_order_zero():
    # statsmodels also scores order 0 (a predictor needs p >= 1): compare with its best p >= 1.
    rng = np.random.default_rng(4)
    for _ in range(40):
        x = rng.normal(size=50)
        bic = ar_select_order(x, maxlag=8, ic='bic', trend='n').bic
        best = min((key for key in bic if key != 0), key=lambda key: bic[key])
        assert select_order_bic(x, 8) == len(best)


# ----------------------------------------------------------------------------- batch fit and RLS

@pytest.mark.parametrize('order, spacing', [(1, 1), (3, 1), (8, 1), (2, 5), (8, 20)])
def test_fit_ar_equals_autoreg(filtered_noisy, order, spacing):
    for start in (0, 700, 2100):
        x = filtered_noisy[start:start + 50 * spacing]
        expected = AutoReg(x, lags=_spaced_lags(order, spacing), trend='n').fit().params
        np.testing.assert_allclose(fit_ar(x, order, spacing), expected, rtol=1e-8, atol=1e-10)


def _rss(x, coeffs, spacing):
    span = coeffs.size * spacing
    design = np.column_stack([x[span - lag:x.size - lag] for lag in _spaced_lags(coeffs.size, spacing)])
    return float(np.sum((x[span:] - design @ coeffs) ** 2))


@pytest.mark.parametrize('order, spacing', [(2, 1), (5, 1), (8, 1), (3, 7), (12, 20)])
def test_rls_equals_autoreg_while_growing_then_sliding(filtered_noisy, order, spacing):
    # The window grows from 2 p (m + 1) to 50 m samples, then slides for 600 more samples; at
    # every check the recursion must be the batch least squares of exactly the samples it holds.
    capacity = 50 * spacing
    start = 2 * order * (spacing + 1)
    rls = SlidingWindowRls(filtered_noisy[:start], order, 1e12, spacing, capacity)
    checks = 0
    for k in range(start, start + capacity + 600):
        rls.update(filtered_noisy[k])
        if (k - start) % (capacity // 8 + 7) == 0:
            window = filtered_noisy[max(0, k + 1 - capacity):k + 1]
            assert rls.window_length == window.size
            expected = AutoReg(window, lags=_spaced_lags(order, spacing), trend='n').fit().params
            np.testing.assert_allclose(rls.coeffs, expected, rtol=0, atol=1e-5 * np.abs(expected).max())
            # The least-squares optimum is well conditioned even where the coefficients are not.
            assert _rss(window, rls.coeffs, spacing) <= _rss(window, expected, spacing) * (1.0 + 1e-9)
            checks += 1
    assert checks > 12 and rls.window_length == capacity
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

@pytest.mark.parametrize('spacing', [1, 7])
def test_spaced_ar2_forecast_of_sampled_sinusoid_is_exact(spacing):
    # x(t) = 2 cos(w m T) x(t-m) - x(t-2m) holds for any sampled sinusoid; 200 steps > m also
    # exercise the recursion on predicted values.
    omega, amp, phase = 1.1, 0.02, 0.4
    k = np.arange(700)
    x = amp * np.sin(omega * T * k + phase)
    coeffs = np.array([2.0 * math.cos(omega * T * spacing), -1.0])
    np.testing.assert_allclose(ar_forecast(x[:300], coeffs, 200, spacing), x[300:500], rtol=0, atol=1e-12)
    np.testing.assert_allclose(fit_ar(x[:50 * spacing], 2, spacing), coeffs, rtol=0, atol=1e-9)


@pytest.mark.parametrize('spacing', [1, 4])
def test_ar_forecast_matches_direct_recursion(spacing):
    rng = np.random.default_rng(5)
    history = rng.normal(size=40)
    coeffs = rng.normal(scale=0.3, size=6)
    seq = list(history)
    for _ in range(25):
        seq.append(sum(c * seq[-(i + 1) * spacing] for i, c in enumerate(coeffs)))
    np.testing.assert_allclose(ar_forecast(history, coeffs, 25, spacing), seq[40:], rtol=1e-12, atol=1e-14)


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
    params = load_parameters(None, {'predictor.method': 'ar'})
    predictor = MotionPredictor.from_params(params)
    horizon = params['controller.model.delay_steps'] + params['controller.prediction_horizon']
    m, max_order = ar_lag_spacing(params), params['predictor.max_order']
    # The first model comes once BIC can score every order on >= max_order + 1 rows.
    warm_up = params['predictor.filter_window'] - 1 + max_order * m + max_order + 1
    assert predictor.first_forecast_sample == warm_up
    assert predictor.window_samples == params['predictor.data_window'] * m
    roll = imu(narrow_band(warm_up + 30, 1.5, seed=6), seed=7)
    out = _run(predictor, roll, -0.5 * roll)
    assert all(f is None for f in out[:warm_up - 1])
    first = out[warm_up - 1]
    assert isinstance(first, Forecast) and first.step == warm_up - 1
    assert predictor.horizon == horizon == 16
    assert first.horizon.shape == (horizon, 2) and first.current.shape == (2,)
    assert all(1 <= p <= max_order for p in first.orders)
    assert [f.step for f in out[warm_up - 1:]] == list(range(warm_up - 1, len(roll)))


@pytest.mark.parametrize('spacing, horizon', [(1, 16), (4, 16), (20, 16)])
def test_forecast_is_the_least_squares_ar_of_the_growing_then_sliding_window(spacing, horizon):
    # Rebuild every forecast independently: moving average by convolution, window = the last
    # min(all, N m) filtered samples, batch fit of the reported order, eq. 2 iterated L + H steps.
    w, n_window, max_order, period = 5, 12, 3, 37
    predictor = MotionPredictor(filter_window=w, data_window=n_window, max_order=max_order, horizon=horizon,
                                reselect_period_steps=period, covariance_limit=1e12, lag_spacing=spacing)
    lag = (w - 1) // 2
    n = predictor.first_forecast_sample + n_window * spacing + 150
    meas = np.column_stack((imu(narrow_band(n, 1.5, seed=17), seed=18), imu(narrow_band(n, 1.0, seed=19), seed=20)))
    filtered = np.column_stack([causal_mean(meas[:, c], w) for c in range(2)])   # row j: output at sample j + w - 1
    out = _run(predictor, meas[:, 0], meas[:, 1])
    first = predictor.first_forecast_sample - 1
    assert out[first - 1] is None and out[first] is not None
    orders_seen = set()
    for k in range(first, n, 9):
        f = out[k]
        length = min(k - (w - 1) + 1, n_window * spacing)
        assert length >= max_order * (spacing + 1) + 1
        for c in range(2):
            window = filtered[k - (w - 1) - length + 1:k - (w - 1) + 1, c]
            np.testing.assert_allclose(f.filtered[c], filtered[k - (w - 1), c], rtol=0, atol=1e-15)
            coeffs = fit_ar(window, f.orders[c], spacing)
            expected = ar_forecast(window, coeffs, lag + horizon, spacing)
            scale = np.abs(window).max()
            np.testing.assert_allclose(f.current[c], expected[lag - 1], rtol=0, atol=1e-7 * scale)
            np.testing.assert_allclose(f.horizon[:, c], expected[lag:], rtol=0, atol=1e-7 * scale)
            orders_seen.add(f.orders[c])
    # The order at the first forecast is BIC's on the window of that sample.
    window0 = filtered[:first - (w - 1) + 1, 0]
    assert out[first].orders[0] == select_order_bic(window0, max_order, spacing)
    assert predictor.rls_resets == 0


def test_re_selections_are_due_on_schedule_and_maintaining_between_samples_changes_no_forecast():
    # The node runs maintain() between samples, the offline simulator leaves it to the next update().
    def make():
        return MotionPredictor(filter_window=5, data_window=30, max_order=6, horizon=16,
                               reselect_period_steps=10, covariance_limit=1e12, lag_spacing=3)
    eager, lazy = make(), make()
    n = 600
    roll, pitch = imu(narrow_band(n, 1.5, seed=21), seed=22), imu(narrow_band(n, 1.0, seed=23), seed=24)
    due, orders = [], []
    for k in range(n):
        fe, fl = eager.update(roll[k], pitch[k]), lazy.update(roll[k], pitch[k])
        assert (fe is None) == (fl is None)
        if fe is not None:
            assert fe.orders == fl.orders
            np.testing.assert_array_equal(fe.horizon, fl.horizon)
            orders.append(fe.orders)
        if eager.maintenance_due:
            due.append(k)
            eager.maintain()
            assert not eager.maintenance_due
    # Roll every 10 accepted samples from the first model on, pitch half a period later.
    first = eager.first_forecast_sample - 1
    assert due == sorted(list(range(first + 10, n, 10)) + list(range(first + 5, n, 10)))
    assert len(set(orders)) > 1                   # the re-selections do change the model


@pytest.mark.parametrize('spacing', [1, 7])
def test_current_estimate_of_ramp_is_not_lagged(spacing):
    predictor = MotionPredictor(filter_window=5, data_window=50, max_order=8, horizon=16,
                                reselect_period_steps=100, covariance_limit=1e12, lag_spacing=spacing)
    lag = predictor.lag_samples
    slope = np.deg2rad(0.05)                    # per sample
    k = np.arange(predictor.first_forecast_sample + 200)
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


def _forecast_errors(predictor, true, meas):
    """Errors [rad] of every forecast made after 20 s against the true motion, shape (K, H, 2)."""
    out = _run(predictor, meas[:, 0], meas[:, 1])
    horizon = predictor.horizon
    ks = np.arange(2000, true.shape[0] - horizon)
    pred = np.array([out[i].horizon for i in ks])
    return pred, ks[:, None] + np.arange(1, horizon + 1)


@pytest.mark.slow
def test_noisy_narrow_band_signal_is_predicted_and_spaced_lags_beat_the_literal_model():
    params = load_parameters(None, {'predictor.method': 'ar'})
    n = 8000
    true = np.column_stack((narrow_band(n, 1.5, seed=8), narrow_band(n, 1.0, seed=9)))
    meas = np.column_stack((imu(true[:, 0], seed=10), imu(true[:, 1], seed=11)))
    predictor = MotionPredictor.from_params(params)
    pred, idx = _forecast_errors(predictor, true, meas)
    # The paper's literal model: 10 ms lags on N = 50 samples of a W = 5 moving average.
    literal = MotionPredictor(5, 50, 8, predictor.horizon, 100, 1e12, lag_spacing=1)
    pred_literal, _ = _forecast_errors(literal, true, meas)
    hold = np.repeat(meas[idx[:, 0] - 1][:, None, :], predictor.horizon, axis=1)  # MPC: hold the measurement
    for c in range(2):
        mu = prediction_error_ratio(pred[..., c], true[idx, c])
        mu_last = prediction_error_ratio(pred[:, -1, c], true[idx[:, -1], c])
        mu_hold = prediction_error_ratio(hold[..., c], true[idx, c])
        assert mu < 0.01 and mu_last < 0.015
        assert mu < 0.1 * mu_hold
        worst = np.abs(pred[..., c] - true[idx, c]).max()
        worst_literal = np.abs(pred_literal[..., c] - true[idx, c]).max()
        assert worst < 0.5 * worst_literal
        assert worst < 5.0 * NOISE        # a fraction of a tenth of a degree on a 1..1.5 deg rms motion
    assert predictor.rls_resets == 0


@pytest.mark.parametrize('spacing', [1, 3])
def test_non_finite_samples_never_reach_the_model(spacing):
    # Run A gets NaN/inf samples (also in warm-up, also in one channel only); run B never sees them.
    # A short re-selection period makes the schedule matter: if rejected samples advanced it,
    # the RLS would be refitted at other samples and the forecasts would no longer be identical.
    def make():
        return MotionPredictor(filter_window=5, data_window=30, max_order=6, horizon=16,
                               reselect_period_steps=7, covariance_limit=1e12, lag_spacing=spacing)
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
        MotionPredictor(5, 50, 8, 16, 100, 1e12, lag_spacing=0)
    with pytest.raises(ValueError):
        SlidingWindowRls(np.array([0.0, 1.0, np.nan, 2.0, 3.0, 4.0]), 2, 1e12)
    with pytest.raises(ValueError):
        SlidingWindowRls(np.arange(17.0), 3, 1e12, spacing=5)        # needs 3 (5 + 1) = 18 samples
    with pytest.raises(ValueError):
        SlidingWindowRls(np.arange(40.0), 3, 1e12, spacing=5, capacity=30)
    with pytest.raises(ValueError):
        select_order_bic(np.arange(40.0), 4, spacing=9)               # 4 x 9 held back leaves 4 rows


# ----------------------------------------------------------------------------- methods (predictor.method)

def sum_of_sines(n: int) -> np.ndarray:
    """Roll and pitch as sums of 4 and 3 sinusoids in the ship band [rad], shape (n, 2)."""
    t = np.arange(n) * T
    roll = sum(a * np.sin(w * t + p) for a, w, p in zip((1.2, 0.8, 0.4, 0.2), (0.55, 0.8, 1.1, 1.6), (0.3, 1, 2, 4)))
    pitch = sum(a * np.sin(w * t + p) for a, w, p in zip((0.7, 0.5, 0.3), (0.7, 1.0, 1.45), (1.5, 0.2, 3.0)))
    return np.deg2rad(np.column_stack((roll, pitch)))


METHOD_PARAMS = {'ar': {}, 'kalman': {'predictor.lag_spacing': 16}, 'wiener': {}}


def method_predictor(method: str, noise_deg: float) -> MotionPredictor:
    return MotionPredictor.from_params(load_parameters(None, {'predictor.method': method, 'imu.noise_deg': noise_deg,
                                                              **METHOD_PARAMS[method]}))


@pytest.fixture(scope='module')
def sines_run():
    """Per method and noise half-width a [deg]: rms forecast error per horizon step (H, 2) and the predictor."""
    n = 6000
    truth = sum_of_sines(n)
    ks = np.arange(3000, n - 16)
    runs = {}
    for method in METHOD_PARAMS:
        for a_deg in (0.0, 0.01, 0.04):
            a = np.deg2rad(a_deg)
            meas = truth + np.random.default_rng(1).uniform(-a, a, truth.shape)
            predictor = method_predictor(method, max(a_deg, 1e-4))
            out = _run(predictor, meas[:, 0], meas[:, 1])
            error = np.array([out[k].horizon for k in ks]) - truth[ks[:, None] + 1 + np.arange(16)]
            runs[method, a_deg] = np.sqrt(np.mean(error ** 2, axis=0)), predictor
    return runs


@pytest.mark.parametrize('method', list(METHOD_PARAMS))
@pytest.mark.slow
def test_each_method_recovers_a_sum_of_sinusoids_to_the_noise_level(sines_run, method):
    # A sum of sinusoids obeys a linear recursion: without noise every method predicts it to 0.2 % of its rms;
    # with uniform noise of half-width a (sigma = a / sqrt 3) each of the 16 steps is predicted to within
    # sigma, i.e. at least as well as a raw measurement of that future sample, and the error grows with
    # the noise (a 4x noise gives a 2x-4x error: noise-limited, not a model floor).
    assert sines_run[method, 0.0][0].max() < 2e-3 * sum_of_sines(6000).std()    # wiener: its ridge's bias
    errors = {}
    for a_deg in (0.01, 0.04):
        sigma = np.deg2rad(a_deg) / math.sqrt(3)
        errors[a_deg] = sines_run[method, a_deg][0]
        assert errors[a_deg].max() < 1.1 * sigma
    ratio = errors[0.04].max() / errors[0.01].max()
    assert 2.0 < ratio < 4.0


@pytest.mark.slow
def test_wiener_error_is_its_own_noise_gain(sines_run):
    # The forecast of step h is z^T theta_h over block means of b samples, each with noise variance
    # sigma^2 / b, independent: its noise has rms sigma |theta_h| / sqrt(b). The error is that, plus
    # the estimation error of theta (from the same noise), within 50 %.
    params = load_parameters()
    b = params['predictor.wiener.block_samples']
    for a_deg in (0.01, 0.04):
        rms, predictor = sines_run['wiener', a_deg]
        theta = predictor._wiener.models[0].coeffs          # (2 blocks, 2 (H + 1)): cross-channel
        sigma = np.deg2rad(a_deg) / math.sqrt(3)
        gain = np.sqrt((theta ** 2).sum(axis=0) / b).reshape(2, 17)[:, 1:].T * sigma   # (H, 2)
        assert np.all(rms < 1.5 * gain)
        assert np.all(rms > 0.5 * gain)


@pytest.mark.slow
def test_ar_error_is_its_own_noise_gain(sines_run):
    # Each step is a one-step prediction of its m-spaced sub-series from moving averages of W samples,
    # m >= W apart, so independent: noise rms sigma |phi| / sqrt(W); the error is that within 50 %.
    w = load_parameters()['predictor.filter_window']
    for a_deg in (0.01, 0.04):
        rms, predictor = sines_run['ar', a_deg]
        sigma = np.deg2rad(a_deg) / math.sqrt(3)
        gain = np.array([np.linalg.norm(model.coeffs) for model in predictor._models]) * sigma / math.sqrt(w)
        assert np.all(rms < 1.5 * gain) and np.all(rms > 0.5 * gain)


def _ridge_lstsq(z: np.ndarray, y: np.ndarray, ridge: float) -> np.ndarray:
    """argmin |y - z theta|^2 + ridge |theta|^2 by an orthogonal solve of the stacked rows."""
    stacked_z = np.vstack((z, math.sqrt(ridge) * np.eye(z.shape[1])))
    return np.linalg.lstsq(stacked_z, np.vstack((y, np.zeros((z.shape[1], y.shape[1])))), rcond=None)[0]


def test_sliding_window_least_squares_equals_batch_ridge_while_growing_then_sliding():
    rng = np.random.default_rng(30)
    features, targets, capacity, ridge = 5, 3, 40, 1e-3
    ls = SlidingWindowLeastSquares(features, targets, capacity, 1e12, ridge)
    z = rng.normal(size=(150, features))
    y = z @ rng.normal(size=(features, targets)) + 0.1 * rng.normal(size=(150, targets))
    for k in range(150):
        ls.add(z[k], y[k])
        rows = slice(max(0, k + 1 - capacity), k + 1)
        expected = _ridge_lstsq(z[rows], y[rows], ridge)
        np.testing.assert_allclose(ls.coeffs, expected, rtol=0, atol=1e-10)
        if k % 37 == 0:
            ls.refit()
            np.testing.assert_allclose(ls.coeffs, expected, rtol=0, atol=1e-12)
    assert ls.rows == capacity and ls.resets == 0


def test_sliding_window_least_squares_at_the_predictors_size_after_many_rows_in_and_out():
    # The cross-channel model's shape (32 regressors, 2 x 17 targets): 2000 rows through a window of 100,
    # so 1900 rank-2 Woodbury steps without a refit; the coefficients stay the orthogonal solve of the
    # stored rows (the rounding of the first rows, ~eps / ridge in P, is carried along, never amplified).
    rng = np.random.default_rng(31)
    features, targets, capacity, ridge = 32, 34, 100, 1e-3
    ls = SlidingWindowLeastSquares(features, targets, capacity, 1e12, ridge)
    z = rng.normal(size=(2000, features))
    y = z @ rng.normal(size=(features, targets)) + 0.1 * rng.normal(size=(2000, targets))
    for k in range(2000):
        ls.add(z[k], y[k])
        if k % 97 == 0 or k == 1999:
            rows = slice(max(0, k + 1 - capacity), k + 1)
            expected = _ridge_lstsq(z[rows], y[rows], ridge)
            np.testing.assert_allclose(ls.coeffs, expected, rtol=0, atol=1e-10 * np.abs(expected).max())
    assert ls.rows == capacity and ls.resets == 0


def _wiener_reference(meas: np.ndarray, horizon: int, blocks: int, block: int, window: int, cross_rows: int,
                      ridge: float) -> list[np.ndarray | None]:
    """WienerPredictor's forecasts from its documented rules, in plain numpy: block means of the samples
    there are, row t fitted once y(t) .. y(t + H) and its block means are finite, the last ``window``
    fitted rows solved by lstsq at every sample (per channel until ``cross_rows`` rows, then both)."""
    n, reach = meas.shape[0], blocks * block
    means = np.full((n, 2, blocks), np.nan)                    # newest block first
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', RuntimeWarning)         # the mean of a block with no sample: NaN
        for k in range(reach - 1, n):
            means[k] = np.nanmean(meas[k + 1 - reach:k + 1].reshape(blocks, block, 2)[::-1], axis=1).T
    fitted: list[int] = []
    cross = False
    out: list[np.ndarray | None] = []
    for k in range(n):
        t = k - horizon
        if t >= reach - 1 and np.isfinite(meas[t:k + 1]).all() and np.isfinite(means[t]).all():
            fitted.append(t)
        rows = np.array(fitted[-window:], dtype=int)
        cross = cross or rows.size >= cross_rows
        if k < reach - 1 or not np.isfinite(means[k]).all() or (not cross and rows.size < blocks):
            out.append(None)
            continue
        targets = meas[rows[:, None] + np.arange(horizon + 1)]    # (rows, H + 1, 2)
        if cross:
            theta = _ridge_lstsq(means[rows].reshape(rows.size, -1),
                                 targets.transpose(0, 2, 1).reshape(rows.size, -1), ridge)
            out.append((means[k].ravel() @ theta).reshape(2, horizon + 1).T)
        else:
            out.append(np.column_stack([means[k, c] @ _ridge_lstsq(means[rows, c], targets[:, :, c], ridge)
                                        for c in (0, 1)]))
    return out


def test_wiener_predictor_equals_least_squares_of_its_rows_with_missing_samples():
    # The compiled update (block means, rows in and out of the window, the switch to the cross-channel
    # model, the forecast) against _wiener_reference on a window of 40 rows over 900 samples: one missing
    # sample (its blocks average the other samples) and a gap longer than a block (no forecast while a
    # block has no sample).
    horizon, blocks, block, window, cross_rows, ridge = 3, 3, 4, 40, 25, 1e-6
    rng = np.random.default_rng(32)
    meas = 0.01 * rng.normal(size=(900, 2)) + 0.02 * np.sin(0.05 * np.arange(900))[:, None]
    meas[300] = np.nan
    meas[500:507] = np.nan
    wiener = WienerPredictor(horizon, blocks, block, window, True, 1e12, ridge, cross_rows)
    ours = [wiener.update(sample) for sample in meas]
    expected = _wiener_reference(meas, horizon, blocks, block, window, cross_rows, ridge)
    assert [f is None for f in ours] == [f is None for f in expected]
    assert sum(f is None for f in ours[blocks * block:]) > 0
    for k, (f, e) in enumerate(zip(ours, expected)):
        if e is not None:
            np.testing.assert_allclose(f, e, rtol=0, atol=1e-10 * np.abs(e).max(), err_msg=f'sample {k}')
    assert wiener.regressors == 2 * blocks and wiener.models[0].rows == window and wiener.resets == 0


def test_kinematic_model_is_the_closed_form_and_the_steady_state_gain_is_the_converged_filter():
    # Two states (angle, rate), white rate noise of density q: Q = q [[T^3/3, T^2/2], [T^2/2, T]].
    f, q = kinematic_model(2, 0.7, 0.01)
    np.testing.assert_allclose(f, [[1.0, 0.01], [0.0, 1.0]], rtol=0, atol=1e-15)
    np.testing.assert_allclose(q, 0.7 * np.array([[1e-6 / 3, 5e-5], [5e-5, 0.01]]), rtol=1e-12, atol=0)
    r = 1e-8
    kf = KinematicKalmanFilter(4, 0.01, r, 0.01)
    f, q = kinematic_model(4, 0.01, 0.01)
    p = np.eye(4)
    for _ in range(20000):          # the time-varying filter, run until it no longer changes
        prior = f @ p @ f.T + q
        gain = prior[:, 0] / (prior[0, 0] + r)
        p = prior - np.outer(gain, prior[0])
    np.testing.assert_allclose(kf.gain, gain, rtol=1e-6, atol=0)


def test_kalman_filter_follows_a_cubic_exactly_and_skips_missing_samples():
    # A constant-jerk model tracks a cubic without error once it has converged; a missing sample is a
    # prediction step, after which the estimate is still the cubic's.
    kf = KinematicKalmanFilter(4, 0.01, 1e-8, 0.01, channels=1)
    t = np.arange(3000) * 0.01
    cubic = 0.01 + 0.02 * t - 0.003 * t ** 2 + 1e-4 * t ** 3
    out = [kf.update(np.array([np.nan if k == 2500 else x]))[0] for k, x in enumerate(cubic)]
    np.testing.assert_allclose(out[2000:], cubic[2000:], rtol=0, atol=1e-9)


def test_wiener_reports_a_missing_sample_and_fits_no_row_that_holds_it():
    # The missing sample is counted, forecasts stay on time (the one made at it comes from the samples
    # before it), and no least-squares row has it among its targets: the window gets H + 1 rows fewer
    # (the block means that span it are those of the other samples).
    params = load_parameters(None, {'predictor.method': 'wiener'})
    n, gap = 3000, 2500              # the least-squares window (3000 rows) is not full yet
    truth = sum_of_sines(n)
    meas = truth + np.random.default_rng(3).uniform(-NOISE, NOISE, truth.shape)
    holed = meas.copy()
    holed[gap] = np.nan, 0.01            # one channel non-finite: the whole sample is missing
    full, missing = MotionPredictor.from_params(params), MotionPredictor.from_params(params)
    out_full = _run(full, meas[:, 0], meas[:, 1])
    out_missing = _run(missing, holed[:, 0], holed[:, 1])
    assert missing.rejected_samples == 1 and full.rejected_samples == 0
    reach = params['predictor.wiener.blocks'] * params['predictor.wiener.block_samples']
    horizon = missing.horizon
    assert full._wiener.models[0].rows - missing._wiener.models[0].rows == horizon + 1
    for k in (gap, gap + 1, gap + reach + horizon + 5, n - 1):
        assert out_missing[k].step == k
        np.testing.assert_array_equal(out_missing[k].horizon.shape, (horizon, 2))
    # The forecast at the missing sample predicts the truth of the samples after it, as well as the rest do.
    sigma = NOISE / math.sqrt(3)
    error = out_missing[gap].horizon - truth[gap + 1:gap + 1 + horizon]
    assert np.abs(error).max() < 3 * sigma
    # Before the gap nothing differs.
    np.testing.assert_array_equal(out_missing[gap - 1].horizon, out_full[gap - 1].horizon)


def test_every_method_starts_when_it_says_and_counts_a_missing_sample():
    n = 2500
    meas = sum_of_sines(n) + np.random.default_rng(4).uniform(-NOISE, NOISE, (n, 2))
    meas[2000] = np.nan
    for method in METHOD_PARAMS:
        predictor = method_predictor(method, 0.01)
        out = _run(predictor, meas[:, 0], meas[:, 1])
        first = predictor.first_forecast_sample
        assert out[first - 2] is None and out[first - 1] is not None, method
        assert predictor.rejected_samples == 1, method
        assert out[-1] is not None and out[-1].step == n - 1


def test_forecast_per_step_scores_are_eq3_per_step():
    # A forecast 10 % too large at step 1 and 20 % at every other step: 10 % and 20 % per step,
    # and pooled the mean weighted by |truth| (here equal weights per step).
    n, horizon = 400, 4
    truth = sum_of_sines(n)
    forecast = np.full((n, horizon, 2), np.nan)
    for k in range(n - horizon):
        forecast[k] = truth[k + 1:k + 1 + horizon] * np.array([1.1, 1.2, 1.2, 1.2])[:, None]
    scores = prediction_scores(truth, truth, forecast, np.ones((n, 2), dtype=int), 50, 0)
    np.testing.assert_allclose(scores['mu_percent_per_step']['roll'], [10, 20, 20, 20], rtol=1e-12)
    np.testing.assert_allclose(scores['mu_percent_per_forecast']['pitch'], 100 * np.mean(
        [np.abs(0.1 * truth[k + 1:k + 5, 1] * [1, 2, 2, 2]).sum() / np.abs(truth[k + 1:k + 5, 1]).sum()
         for k in range(50, n - horizon)]), rtol=1e-12)
    assert min(scores['mu_percent_per_step']['roll']) < scores['mu_percent_vs_true']['roll'] < 20


def test_invalid_method_parameters_are_refused():
    with pytest.raises(ParameterError, match='predictor.method'):
        load_parameters(None, {'predictor.method': 'lstm'})
    with pytest.raises(ParameterError, match='predictor.wiener.window_samples'):
        load_parameters(None, {'predictor.wiener.window_samples': 32})
    with pytest.raises(ValueError):
        SlidingWindowLeastSquares(4, 2, 4, 1e12, 1e-3)          # capacity must exceed the features
