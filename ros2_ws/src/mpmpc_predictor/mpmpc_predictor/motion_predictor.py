"""Roll/pitch prediction: the paper's chain (II.B) and two alternatives, chosen by ``predictor.method``.

- ``ar``: moving-average de-noising, then a BIC/RLS AR forecast per channel (paper II.B).
- ``kalman``: the same AR forecast on the output of a kinematic Kalman filter instead of the moving
  average (:mod:`mpmpc_predictor.kalman_filter`: no lag to compensate).
- ``wiener``: the direct FIR Wiener predictor of every horizon step (:mod:`mpmpc_predictor.wiener`).
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from mpmpc_common.parameters import ar_lag_spacing, forecast_horizon, measurement_variance, min_data_window
from mpmpc_predictor.ar_model import SlidingWindowRls, select_order_bic
from mpmpc_predictor.kalman_filter import KinematicKalmanFilter
from mpmpc_predictor.moving_average import MovingAverageFilter
from mpmpc_predictor.wiener import WienerPredictor, block_layout

METHODS = ('ar', 'kalman', 'wiener')


@dataclass(frozen=True)
class Forecast:
    """One prediction of the true attitude.

    Attributes
    ----------
    step : int
        Sample index k the forecast was made at (accepted + rejected samples so far, minus 1).
    current : np.ndarray, shape (2,)
        [roll, pitch] estimate of the true attitude at k [rad] (filter lag removed).
    horizon : np.ndarray, shape (H, 2)
        Predicted true [roll, pitch] at k+1 .. k+H [rad].
    filtered : np.ndarray, shape (2,)
        De-noised measurement at k [rad]: the moving average of the accepted samples (lags the
        attitude by (W-1)/2 samples; ``wiener`` reports it for reference, NaN at a missing sample) or
        the Kalman filter's estimate (``kalman``, no lag); see :meth:`MotionPredictor.lag_samples`.
    orders : tuple[int, int]
        AR orders in use (roll, pitch); ``wiener``: its regressors per channel.
    """

    step: int
    current: np.ndarray
    horizon: np.ndarray
    filtered: np.ndarray
    orders: tuple[int, int]


class MotionPredictor:
    """Moving-average filter + BIC/RLS AR model per channel, compensating the filter lag.

    The causal filter output f(k) approximates the attitude s(k - L), L = (W-1)/2, so the AR
    model forecasts f up to k + L + H and ``s_hat(k + j) = f_hat(k + L + j)`` for j = 0 .. H.
    The AR lags are spaced m samples apart (``f(k) = sum phi_i f(k - i m)``, see
    :mod:`mpmpc_predictor.ar_model`): N counts samples of that m T-spaced series, so the data
    window holds the last N m filtered samples (N T for the paper's m = 1) and each of its full-rate
    samples is a regression row. The forecast runs at the full rate; with m >= L + H every step
    is a one-step prediction of its m-spaced sub-series, from measured data only.
    Until the window is full it grows: the first model is fitted as soon as the window allows
    BIC to score every order, i.e. holds ``max_order (m + 1) + 1`` samples, and the first
    forecast comes with the (W - 1 + that)-th accepted sample; the least squares then keep
    covering all the samples so far until there are N m of them.
    A sample with a non-finite roll or pitch is dropped (both channels, so they stay aligned) and
    counted in :attr:`rejected_samples`; it reaches neither the filter nor the AR models, whose
    re-selection schedule counts accepted samples only. :meth:`update` returns None for it and
    during warm-up.
    Each channel's order is re-selected by BIC every ``reselect_period_steps`` accepted samples,
    which also refits its RLS in batch; pitch runs half a period after roll so the two (rare,
    slower) re-selections do not fall on the same sample. A re-selection is fitted on the window
    up to the sample that makes it due and applies from the next sample on: that sample's
    forecast still comes from the RLS model, and :meth:`maintain` does the slow part after it
    (a node calls it between samples, off the control path; otherwise the next :meth:`update`
    does, first), so the forecasts do not depend on when it runs.

    Parameters
    ----------
    filter_window : int
        Moving-average length W [samples], odd.
    data_window : int
        AR data window N [samples of the m T-spaced series], >= :func:`~mpmpc_common.parameters.min_data_window`.
    max_order : int
        Largest AR order BIC may choose.
    horizon : int
        Prediction horizon H = N_d + N_p [samples].
    reselect_period_steps : int
        BIC re-selection period [samples].
    covariance_limit : float
        RLS covariance trace bound [1/rad^2].
    lag_spacing : int
        AR lag spacing m [samples], >= 1 (1: the paper's eq. 2).
    denoiser : KinematicKalmanFilter or None
        ``kalman``: replaces the moving average in front of the AR models (no lag).
    wiener : WienerPredictor or None
        ``wiener``: makes every forecast (the AR models are not used; the moving average only
        gives :attr:`Forecast.filtered`). A missing sample (NaN) is then counted in
        :attr:`rejected_samples` but kept as a gap in the time series: the forecast at it comes
        from the samples before it, on time, instead of none. Its fit is refreshed by a batch
        refit every ``reselect_period_steps`` samples, on the same schedule as the re-selections.
        Built with the horizon ``latency_samples + horizon``.
    latency_samples : int
        The IMU's output latency N_lat the predictor is told [samples], >= 0: the sample taken at k
        measures the attitude of k - N_lat, so the forecast reaches N_lat further (the AR chain's lag
        becomes (W-1)/2 + N_lat; ``wiener`` regresses N_lat more steps) and its rows still stand for
        the true attitude at k+1 .. k+H.
    """

    def __init__(self, filter_window: int, data_window: int, max_order: int, horizon: int,
                 reselect_period_steps: int, covariance_limit: float, lag_spacing: int = 1,
                 denoiser: KinematicKalmanFilter | None = None, wiener: WienerPredictor | None = None,
                 latency_samples: int = 0) -> None:
        if filter_window < 1 or filter_window % 2 == 0:
            raise ValueError(f'filter_window must be odd and >= 1, got {filter_window}')
        if max_order < 1 or data_window < min_data_window(max_order):
            raise ValueError(f'need max_order >= 1 and data_window >= {min_data_window(max_order)}, got '
                             f'max_order {max_order}, data_window {data_window}')
        if horizon < 1 or reselect_period_steps < 1:
            raise ValueError(f'horizon and reselect_period_steps must be >= 1, got {horizon}, '
                             f'{reselect_period_steps}')
        if not covariance_limit > 0.0:
            raise ValueError(f'covariance_limit must be > 0, got {covariance_limit}')
        if lag_spacing < 1:
            raise ValueError(f'lag_spacing must be >= 1, got {lag_spacing}')
        if latency_samples < 0:
            raise ValueError(f'latency_samples must be >= 0, got {latency_samples}')
        self._filter = MovingAverageFilter(filter_window, channels=2) if denoiser is None else denoiser
        self._lag = (self._filter.window - 1) // 2
        self._latency = int(latency_samples)
        self._wiener = wiener
        self._spacing = int(lag_spacing)
        self._window_samples = int(data_window) * self._spacing
        self._max_order = int(max_order)
        self._first_window = self._max_order * (self._spacing + 1) + 1
        self._horizon = int(horizon)
        self._period = int(reselect_period_steps)
        self._limit = float(covariance_limit)
        self._windows: tuple[list[float], list[float]] = ([], [])  # filtered roll, pitch; oldest first
        self._models: list[SlidingWindowRls] = []
        self._orders = (0, 0)
        self._since_selection = [0, self._period - self._period // 2]
        self._due: list[int] = []          # channels whose re-selection is due (see maintain)
        self._samples = 0
        self._retired_resets = 0
        self.rejected_samples = 0

    @classmethod
    def from_params(cls, params: Mapping) -> MotionPredictor:
        """Build ``predictor.method`` from the flat parameter dict of ``mpmpc_common.parameters.load_parameters``."""
        method = params['predictor.method']
        horizon = forecast_horizon(params)
        latency = params['predictor.imu_latency_samples']
        denoiser = wiener = None
        if method == 'kalman':
            denoiser = KinematicKalmanFilter(params['predictor.kalman.states'],
                                             params['predictor.kalman.process_density'],
                                             measurement_variance(params), params['timing.sample_time_s'])
        elif method == 'wiener':
            layout = block_layout(params['predictor.wiener.blocks'], params['predictor.wiener.block_samples'],
                                  params['predictor.wiener.recent_blocks'], params['predictor.wiener.long_blocks'],
                                  params['predictor.wiener.long_block_samples'])
            wiener = WienerPredictor(latency + horizon, params['predictor.wiener.blocks'],
                                     params['predictor.wiener.block_samples'],
                                     params['predictor.wiener.window_samples'],
                                     params['predictor.wiener.cross_channel'], params['predictor.covariance_limit'],
                                     params['predictor.wiener.ridge'], params['predictor.wiener.cross_channel_rows'],
                                     layout)
        return cls(filter_window=params['predictor.filter_window'],
                   data_window=params['predictor.data_window'],
                   max_order=params['predictor.max_order'],
                   horizon=horizon,
                   reselect_period_steps=params['predictor.reselect_period_steps'],
                   covariance_limit=params['predictor.covariance_limit'],
                   lag_spacing=ar_lag_spacing(params),
                   denoiser=denoiser, wiener=wiener, latency_samples=latency)

    @property
    def horizon(self) -> int:
        """Prediction horizon H [samples]."""
        return self._horizon

    @property
    def latency_samples(self) -> int:
        """The IMU latency N_lat the forecast makes up for [samples]."""
        return self._latency

    @property
    def lag_spacing(self) -> int:
        """AR lag spacing m [samples]."""
        return self._spacing

    @property
    def window_samples(self) -> int:
        """Filtered samples in each AR data window, N m."""
        return self._window_samples

    @property
    def first_forecast_sample(self) -> int:
        """Accepted samples up to and including the one that brings the first forecast, W - 1 + max_order (m + 1) + 1
        (``kalman``: W = 1; ``wiener``: see :attr:`WienerPredictor.first_forecast_sample`)."""
        if self._wiener is not None:
            return self._wiener.first_forecast_sample
        return self._filter.window - 1 + self._first_window

    @property
    def lag_samples(self) -> int:
        """Lag of :attr:`Forecast.filtered` behind the attitude [samples]: (W-1)/2 of the moving average, which
        the AR forecast compensates; 0 for the Kalman filter."""
        return self._lag

    @property
    def rls_resets(self) -> int:
        """RLS batch re-initialisations (covariance bound, downdate failure, non-finite value, rank-deficient
        window); the periodic BIC re-selections are not counted."""
        resets = self._retired_resets + sum(model.resets for model in self._models)
        return resets if self._wiener is None else resets + self._wiener.resets

    def _select(self, channel: int) -> None:
        window = np.array(self._windows[channel])
        order = select_order_bic(window, self._max_order, self._spacing)
        model = SlidingWindowRls(window, order, self._limit, self._spacing, self._window_samples)
        if len(self._models) > channel:
            self._retired_resets += self._models[channel].resets
            self._models[channel] = model
        else:
            self._models.append(model)
        orders = list(self._orders)
        orders[channel] = order
        self._orders = (orders[0], orders[1])

    @property
    def maintenance_due(self) -> bool:
        """True when a re-selection waits for :meth:`maintain`."""
        return bool(self._due)

    def maintain(self) -> None:
        """Run the BIC re-selections due after the last sample, on the window up to it.

        Idempotent; :meth:`update` calls it before taking a new sample.
        """
        for channel in self._due:
            if self._wiener is None:
                self._select(channel)
            else:
                self._wiener.refit()
        self._due.clear()

    def update(self, roll: float, pitch: float) -> Forecast | None:
        """Process one IMU sample.

        Parameters
        ----------
        roll, pitch : float
            Measured attitude [rad].

        Returns
        -------
        Forecast or None
            None while warming up and for a rejected (non-finite) sample.
        """
        if self._due:
            self.maintain()
        self._samples += 1
        if self._wiener is not None:
            return self._update_wiener(roll, pitch)
        if not (math.isfinite(roll) and math.isfinite(pitch)):
            self.rejected_samples += 1
            return None
        filtered = self._filter.update(np.array((roll, pitch), dtype=float))
        if filtered is None:
            return None
        values = filtered.tolist()
        n = self._window_samples
        for window, value in zip(self._windows, values):
            window.append(value)
            if len(window) > n:
                del window[0]
        models = self._models
        if not models:
            if len(self._windows[0]) < self._first_window:
                return None
            self._select(0)
            self._select(1)
        else:
            since = self._since_selection
            for channel in (0, 1):
                models[channel].update(values[channel])
                since[channel] += 1
                if since[channel] >= self._period:
                    since[channel] = 0
                    self._due.append(channel)
        lag = self._lag + self._latency
        steps = lag + self._horizon
        # Row 0 is f(k); row i is f_hat(k + i); the true attitude at k + j is row lag + j (the filter's lag
        # and the IMU's latency).
        trajectory = np.empty((steps + 1, 2))
        trajectory[0] = filtered
        trajectory[1:, 0] = models[0].forecast(steps)
        trajectory[1:, 1] = models[1].forecast(steps)
        return Forecast(step=self._samples - 1, current=trajectory[lag], horizon=trajectory[lag + 1:],
                        filtered=filtered, orders=self._orders)

    def _update_wiener(self, roll: float, pitch: float) -> Forecast | None:
        if math.isfinite(roll) and math.isfinite(pitch):
            sample = np.array((roll, pitch), dtype=float)
            filtered = self._filter.update(sample)    # the AR chain's filter output, for reference
        else:
            self.rejected_samples += 1
            sample = np.full(2, math.nan)        # both channels, as for the AR chain
            filtered = None
        out = self._wiener.update(sample)
        if out is None:
            return None
        since = self._since_selection
        since[0] += 1
        if since[0] >= self._period:
            since[0] = 0
            self._due.append(0)
        self._orders = (self._wiener.regressors, self._wiener.regressors)
        n = self._latency                   # row n + j: the measurement at k + n + j, the true attitude at k + j
        return Forecast(step=self._samples - 1, current=out[n], horizon=out[n + 1:],
                        filtered=np.full(2, math.nan) if filtered is None else filtered, orders=self._orders)


def filter_lag_samples(params: Mapping) -> int:
    """Lag of the ``filtered`` attitude behind the truth for ``predictor.method`` [samples]: the filter's and the
    IMU's output latency (``imu.latency_samples``)."""
    lag = 0 if params['predictor.method'] == 'kalman' else (params['predictor.filter_window'] - 1) // 2
    return lag + params['imu.latency_samples']
