"""The multi-scale block layout of the ``wiener`` predictor (``predictor.wiener.recent_blocks``, ``long_blocks``)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from mpmpc_common.parameters import ParameterError, load_parameters
from mpmpc_predictor.motion_predictor import MotionPredictor
from mpmpc_predictor.wiener import WienerPredictor, block_layout


def test_block_layout_is_recent_doubling_then_main_then_long_blocks():
    assert block_layout(16, 10).tolist() == [10] * 16
    assert block_layout(2, 10, recent_blocks=3, long_blocks=2, long_block_samples=40).tolist() == [1, 2, 4, 10, 10,
                                                                                                 40, 40]
    with pytest.raises(ValueError):
        block_layout(2, 10, recent_blocks=-1)


def _run(meas: np.ndarray, layout: np.ndarray | None, horizon: int = 8) -> list[np.ndarray | None]:
    wiener = WienerPredictor(horizon, 6, 5, 400, True, 1e12, 1e-9, 100, layout)
    return [wiener.update(sample) for sample in meas]


def test_explicit_uniform_layout_is_the_default_bit_for_bit():
    rng = np.random.default_rng(5)
    meas = 0.01 * rng.normal(size=(700, 2)) + 0.03 * np.sin(0.04 * np.arange(700))[:, None]
    meas[350] = np.nan
    default, explicit = _run(meas, None), _run(meas, block_layout(6, 5))
    assert [f is None for f in default] == [f is None for f in explicit]
    for f, e in zip(default, explicit):
        if f is not None:
            assert np.array_equal(f, e)


def test_recent_blocks_are_means_of_the_newest_samples():
    # One channel at a time, no noise: with a first fitted row the forecast is z^T Theta; here only the
    # features matter, so read them back from the predictor's ring after a ramp: the block of 1 sample is
    # the newest sample, the block of 2 the mean of the two before it, and so on.
    wiener = WienerPredictor(2, 2, 4, 50, False, 1e12, 1e-9, 1, block_layout(2, 4, recent_blocks=2))
    ramp = np.arange(30, dtype=float)
    for value in ramp:
        wiener.update(np.array([value, -value]))
    k = len(ramp) - 1
    means = wiener._features[k % 3]
    expected = [ramp[k], ramp[k - 2:k].mean(), ramp[k - 6:k - 2].mean(), ramp[k - 10:k - 6].mean()]
    np.testing.assert_allclose(means[0], expected, rtol=0, atol=1e-12)
    np.testing.assert_allclose(means[1], -np.array(expected), rtol=0, atol=1e-12)
    assert wiener.first_forecast_sample == 11 + 2 + 4 - 1


def _sea_like(n: int, seed: int, markov_sigma: float, white: float) -> tuple[np.ndarray, np.ndarray]:
    """Two narrow-band channels (sums of sines, random phases), plus a first-order Gauss-Markov error (tau 0.5 s
    at T = 0.01 s) and uniform white noise: (measured, sensed = sines + Gauss-Markov), each (n, 2) [rad]."""
    rng = np.random.default_rng(seed)
    t = 0.01 * np.arange(n)
    omegas = rng.uniform(0.6, 1.6, size=(2, 6))
    phases = rng.uniform(0, 2 * np.pi, size=(2, 6))
    sines = np.stack([np.sin(np.outer(t, omegas[c]) + phases[c]).sum(axis=1) for c in (0, 1)], axis=1) * 0.01
    phi = math.exp(-0.01 / 0.5)
    b = np.zeros((n, 2))
    b[0] = markov_sigma * rng.normal(size=2)
    drive = markov_sigma * math.sqrt(1 - phi * phi) * rng.normal(size=(n, 2))
    for k in range(1, n):
        b[k] = phi * b[k - 1] + drive[k]
    sensed = sines + b
    return sensed + rng.uniform(-white, white, size=(n, 2)), sensed


def _error(meas: np.ndarray, sensed: np.ndarray, layout: np.ndarray, horizon: int = 16, first: int = 3000) -> float:
    """rms error [rad] of steps 7 .. 16 against ``sensed`` over samples >= first (16 blocks of 10, as the defaults)."""
    wiener = WienerPredictor(horizon, 16, 10, 3000, True, 1e12, 1e-7, 1000, layout)
    errors = []
    for k, sample in enumerate(meas):
        out = wiener.update(sample)
        if k >= first and k + horizon < len(meas):
            errors.append(out[7:] - sensed[k + 7:k + horizon + 1])
    return float(np.sqrt(np.mean(np.square(errors))))


def test_noise_free_forecast_stays_exact_with_recent_blocks():
    meas, _ = _sea_like(4000, 1, 0.0, 0.0)
    old, new = _error(meas, meas, block_layout(16, 10)), _error(meas, meas, block_layout(16, 10, recent_blocks=4))
    scale = np.sqrt(np.mean(meas ** 2))
    assert old < 1e-3 * scale and new < 1e-3 * scale and new <= old


def test_recent_blocks_lower_the_error_of_a_gauss_markov_sensor():
    # sigma 0.1 x the signal's rms scale, tau 0.5 s: the newest samples carry its present value.
    meas, sensed = _sea_like(6000, 2, math.radians(0.01), math.radians(0.01))
    old = _error(meas, sensed, block_layout(16, 10))
    new = _error(meas, sensed, block_layout(16, 10, recent_blocks=4))
    assert new < 0.95 * old


def test_parameters_count_the_extra_blocks_and_build_the_layout():
    params = load_parameters(overrides={'predictor.wiener.recent_blocks': 4, 'predictor.wiener.long_blocks': 2})
    predictor = MotionPredictor.from_params(params)
    assert predictor._wiener._lengths.tolist() == [1, 2, 4, 8] + [10] * 16 + [40] * 2
    load_parameters(overrides={'predictor.wiener.window_samples': 40})     # 32 regressors fit 40 rows
    with pytest.raises(ParameterError, match='window_samples'):                # 40 regressors do not
        load_parameters(overrides={'predictor.wiener.recent_blocks': 4, 'predictor.wiener.window_samples': 40})
    assert load_parameters()['predictor.wiener.recent_blocks'] == 0
