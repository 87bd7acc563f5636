"""Steady-state Kalman filter of a kinematic model: a zero-lag de-noiser for the AR forecast.

The attitude is modelled per channel as a chain of ``states`` integrators driven by white noise
of spectral density q on its last derivative (the "nearly constant velocity / acceleration / jerk"
models of tracking: Bar-Shalom, Li & Kirubarajan, *Estimation with Applications to Tracking and
Navigation*, 2001, sec. 6.2), measured with the IMU's white noise of variance R. The filter runs
at its steady-state gain (the discrete Riccati equation solved once), so a sample costs two small
matrix products, and its estimate of the attitude has no lag to compensate, unlike the moving
average's (W - 1) / 2 samples. A missing measurement (NaN) is a prediction step only.
"""
from __future__ import annotations

import numpy as np
from scipy.linalg import expm, solve_discrete_are


def kinematic_model(states: int, process_density: float, sample_time_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Discrete transition F and process covariance Q of the integrator chain (Van Loan's method).

    Parameters
    ----------
    states : int
        Chain length n >= 2 (angle, rate, ...).
    process_density : float
        Spectral density q of the white noise on the n-th state [rad^2 / s^(2n - 1)].
    sample_time_s : float
        T [s].

    Returns
    -------
    (np.ndarray, np.ndarray), shapes (n, n)
        F = exp(A T), Q = int_0^T exp(A t) b q b^T exp(A^T t) dt.
    """
    a = np.diag(np.ones(states - 1), 1)
    bqb = np.zeros((states, states))
    bqb[-1, -1] = process_density
    block = np.zeros((2 * states, 2 * states))
    block[:states, :states] = -a
    block[:states, states:] = bqb
    block[states:, states:] = a.T
    e = expm(block * sample_time_s)
    f = e[states:, states:].T
    return f, f @ e[:states, states:]


class KinematicKalmanFilter:
    """Per-channel steady-state Kalman filter; :meth:`update` returns the attitude estimates.

    Parameters
    ----------
    states : int
        Integrator chain length n (2: constant rate, 3: constant acceleration, 4: constant jerk).
    process_density : float
        q [rad^2 / s^(2n - 1)].
    measurement_variance : float
        R [rad^2] (uniform noise of half-width a: a^2 / 3), > 0.
    sample_time_s : float
        T [s].
    channels : int
        Channels filtered in parallel.
    """

    lag_samples = 0
    window = 1     # the first sample already has an estimate (the interface of MovingAverageFilter)

    def __init__(self, states: int, process_density: float, measurement_variance: float, sample_time_s: float,
                 channels: int = 2) -> None:
        if states < 2 or not process_density > 0.0 or not measurement_variance > 0.0 or not sample_time_s > 0.0:
            raise ValueError(f'need states >= 2 and positive densities and sample time, got {states}, '
                             f'{process_density}, {measurement_variance}, {sample_time_s}')
        f, q = kinematic_model(states, process_density, sample_time_s)
        h = np.zeros((1, states))
        h[0, 0] = 1.0
        prior = solve_discrete_are(f.T, h.T, q, np.array([[measurement_variance]]))
        self.gain = prior[:, 0] / (prior[0, 0] + measurement_variance)
        self._f_t = f.T
        self._x: np.ndarray | None = None          # (channels, n)
        self._channels = int(channels)

    def update(self, x: np.ndarray) -> np.ndarray:
        """Filter one sample (shape (channels,), NaN: missing); returns the attitude estimates."""
        x = np.asarray(x, dtype=float)
        if self._x is None:
            if not np.isfinite(x).all():
                return np.full(self._channels, np.nan)
            self._x = np.zeros((self._channels, self._f_t.shape[0]))
            self._x[:, 0] = x
            return x.copy()
        state = self._x @ self._f_t
        innovation = x - state[:, 0]
        seen = np.isfinite(innovation)
        state[seen] += innovation[seen, None] * self.gain
        self._x = state
        return state[:, 0].copy()
