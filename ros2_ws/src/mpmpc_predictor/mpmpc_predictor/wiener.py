"""Direct multi-step FIR Wiener predictor, estimated by sliding-window least squares.

The minimum mean-square linear predictor of s(k + h) from the measurements y(k), y(k-1), ...
solves the Wiener-Hopf equations of the measured series (Wiener 1949; Kolmogorov 1941); with
sample covariances over a window that is the least-squares regression of y(t + h) on the past
of y(t) (Brockwell & Davis, *Introduction to Time Series and Forecasting*, 3rd ed., 2016,
sec. 2.5, "direct" multi-step prediction). Because the measurement noise of the targets is white
and independent of the regressors, the regression of the noisy y(t + h) has the same coefficients
as that of the true s(t + h): the fit needs no noise model and no de-noising filter, and each
horizon step is fitted for itself, so no prediction feeds on another (no filter lag to
compensate either).

Regressors: the means of ``blocks`` consecutive blocks of ``block_samples`` measurements
reaching back ``blocks * block_samples`` samples (the most recent block first), of both channels
when ``cross_channel`` (roll and pitch answer the same waves). Targets: the row's own measurement
(for the estimate of the present attitude) and the H after it. Row t is complete H samples later;
the window holds the last ``capacity`` complete rows.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.linalg import solve_triangular
from scipy.linalg.blas import dger


class SlidingWindowLeastSquares:
    """Exact ridge least squares ``Theta = argmin sum_t |y_t - Theta^T z_t|^2 + ridge |Theta|^2`` over the last
    ``capacity`` rows.

    Rows are added (and, once the window is full, the oldest removed) with the Woodbury identity
    on ``[P | Theta]``, ``P = (Z^T Z + ridge I)^-1``, as :class:`mpmpc_predictor.ar_model.SlidingWindowRls`
    does for one target. The normal equations ``[Z^T Z + ridge I | Z^T Y]`` are kept alongside by
    the same rank-one changes (their rounding adds up but is never amplified by an inverse), and
    :meth:`refit` recomputes ``[P | Theta]`` from them by Cholesky (a QR of the 3000 stored rows took
    ~14 ms on the loaded machine, longer than a sample). A rank update that would break a bound (``P`` not positive,
    trace above ``covariance_limit``, a non-finite value) is replaced by a refit and counted in
    :attr:`resets`. The ridge term is the usual RLS start ``P = I / ridge, Theta = 0``: it carries the
    first rows, when there are barely more of them than regressors, and fades as the window fills.

    Parameters
    ----------
    features, targets : int
        Lengths of z and y.
    capacity : int
        Rows in the full window, >= features + 1.
    covariance_limit : float
        Bound on trace(P) [1/unit^2 of z].
    ridge : float
        Diagonal loading of Z^T Z [unit^2 of z], > 0.
    """

    def __init__(self, features: int, targets: int, capacity: int, covariance_limit: float, ridge: float) -> None:
        if features < 1 or targets < 1 or capacity < features + 1:
            raise ValueError(f'need features, targets >= 1 and capacity > features, got {features}, {targets}, '
                             f'{capacity}')
        if not (covariance_limit > 0.0 and ridge > 0.0 and features / ridge <= covariance_limit):
            raise ValueError(f'need covariance_limit > 0, ridge > 0 and features / ridge <= covariance_limit, got '
                             f'{covariance_limit}, {ridge}')
        self._p = int(features)
        self._ridge = float(ridge)
        self._rows = np.empty((int(capacity), self._p + int(targets)))   # ring of [z | y]
        self._out = np.empty(self._p + int(targets))                     # the row leaving a full window
        self._u_t = np.empty((2, self._p))                               # the z of the rows in and out
        self._next = 0
        self._count = 0
        self._limit = float(covariance_limit)
        self._state = np.hstack((np.eye(self._p) / ridge, np.zeros((self._p, int(targets)))))  # [P | Theta]
        # [Z^T Z + ridge I | Z^T Y], Fortran-ordered: BLAS dger updates it in place.
        self._normal = np.asfortranarray(np.hstack((ridge * np.eye(self._p), np.zeros((self._p, int(targets))))))
        self._trace = self._p / ridge
        self.resets = 0

    @property
    def features(self) -> int:
        """Length of z."""
        return self._p

    @property
    def rows(self) -> int:
        """Rows in the window now."""
        return self._count

    @property
    def coeffs(self) -> np.ndarray:
        """Theta, shape (features, targets) (a view)."""
        return self._state[:, self._p:]

    def add(self, z: np.ndarray, y: np.ndarray) -> None:
        """Append the row (z, y); the oldest row leaves a full window."""
        ring = self._rows
        full = self._count == ring.shape[0]
        out = None
        if full:
            out = self._out
            out[:] = ring[self._next]
        row = ring[self._next]
        row[:self._p] = z
        row[self._p:] = y
        self._next = (self._next + 1) % ring.shape[0]
        if not full:
            self._count += 1
        self._normal = dger(1.0, row[:self._p], row, a=self._normal, overwrite_a=1)
        if out is not None:
            self._normal = dger(-1.0, out[:self._p], out, a=self._normal, overwrite_a=1)
        if not self._update(row, out):
            self.resets += 1
            self.refit()

    def _update(self, row: np.ndarray, out: np.ndarray | None) -> bool:
        """Woodbury add (and remove) on [P | Theta]; False, state untouched, if a bound is violated."""
        p = self._p
        state = self._state
        if out is None:                                     # Sherman-Morrison: one row in
            z = row[:p]
            proj = z @ state                                # [z^T P | z^T Theta]
            g = proj[:p]
            a = 1.0 + float(g @ z)
            if not (a > 0.0 and math.isfinite(a)):
                return False
            k = g / a
            proj[p:] -= row[p:]
            new_state = state - np.outer(k, proj)
            trace = self._trace - float(k @ g)
        else:                                               # one row in, one out: C = diag(1, -1)
            u_t = self._u_t
            u_t[0] = row[:p]
            u_t[1] = out[:p]
            proj = u_t @ state
            g = proj[:, :p]
            (s00, s01), (s10, s11) = (g @ u_t.T).tolist()
            a, d, b = 1.0 + s00, s11 - 1.0, 0.5 * (s01 + s10)
            det = a * d - b * b                             # -det / a: the downdate denominator
            if not (a > 0.0 and det < 0.0 and math.isfinite(det)):
                return False
            k_t = np.array(((d, -b), (-b, a))) @ g / det   # K^T = S^-1 U^T P
            proj[0, p:] -= row[p:]
            proj[1, p:] -= out[p:]
            new_state = state - k_t.T @ proj
            trace = self._trace - float(np.vdot(k_t, g))
        if not (0.0 < trace <= self._limit and math.isfinite(float(new_state[:, p:].sum()))):
            return False
        self._state, self._trace = new_state, trace
        return True

    def refit(self) -> None:
        """``[P | Theta]`` from the normal equations (Cholesky); from the stored rows by QR if they are not
        numerically positive definite."""
        p = self._p
        try:
            lower = np.linalg.cholesky(self._normal[:, :p])
            l_inv = solve_triangular(lower, np.eye(p), lower=True)
            inv_gram = l_inv.T @ l_inv
            coeffs = inv_gram @ self._normal[:, p:]
        except np.linalg.LinAlgError:
            data = np.vstack((self._rows[:self._count], np.zeros((p, self._rows.shape[1]))))
            data[self._count:, :p] = math.sqrt(self._ridge) * np.eye(p)
            r_factor = np.linalg.qr(data, mode='r')         # R of the stack: its block [:p, p:] is Q^T Y
            r_inv = solve_triangular(r_factor[:p, :p], np.eye(p))
            inv_gram = r_inv @ r_inv.T
            coeffs = r_inv @ r_factor[:p, p:]
        self._state = np.hstack((inv_gram, coeffs))
        self._trace = float(inv_gram.trace())


class WienerPredictor:
    """Roll and pitch forecast by the direct FIR Wiener predictor (see the module docstring).

    A sample that is missing (a NaN roll or pitch) is no measurement: the block means that span it
    average the samples there are, and no row with it among its targets is fitted; the forecast made
    at it comes from the samples before it.

    Parameters
    ----------
    horizon : int
        H = N_d + N_p [samples].
    blocks, block_samples : int
        Regressors per channel and the samples each averages.
    window_rows : int
        Least-squares window [rows = samples].
    cross_channel : bool
        Both channels' blocks predict each channel, once the window holds ``cross_channel_rows`` rows
        (twice the regressors need more rows for the same accuracy; until then each channel predicts
        itself).
    covariance_limit : float
        Bound on trace((Z^T Z + ridge I)^-1) [1/rad^2].
    ridge : float
        Diagonal loading of Z^T Z [rad^2].
    cross_channel_rows : int
        See ``cross_channel``.
    """

    def __init__(self, horizon: int, blocks: int, block_samples: int, window_rows: int, cross_channel: bool,
                 covariance_limit: float, ridge: float, cross_channel_rows: int = 1) -> None:
        if horizon < 1 or blocks < 1 or block_samples < 1:
            raise ValueError(f'horizon, blocks and block_samples must be >= 1, got {horizon}, {blocks}, '
                             f'{block_samples}')
        self._horizon = int(horizon)
        self._blocks = int(blocks)
        self._block = int(block_samples)
        self._span = max(self._blocks * self._block, self._horizon + 1)
        regressors = 2 * self._blocks if cross_channel else self._blocks
        if window_rows <= regressors:
            raise ValueError(f'window_rows {window_rows} must exceed the {regressors} regressors')
        steps = self._horizon + 1
        self._channel_models: list[SlidingWindowLeastSquares] | None = [
            SlidingWindowLeastSquares(self._blocks, steps, window_rows, covariance_limit, ridge) for _ in range(2)]
        self._cross_model = SlidingWindowLeastSquares(2 * self._blocks, 2 * steps, window_rows, covariance_limit,
                                                      ridge) if cross_channel else None
        self._cross_rows = max(int(cross_channel_rows), 2 * self._blocks)
        self._retired_resets = 0
        # The last span measurements, each written twice (at i and i + span), so that
        # [i + 1, i + 1 + span) is the window in order, oldest first, as one slice.
        self._samples = np.full((2 * self._span, 2), np.nan)
        self._features = np.full((self._horizon + 1, 2, self._blocks), np.nan)  # ring of past regressors
        self._count = 0
        self._last_missing = -1                 # the samples before the first count as missing (no rows)

    @property
    def first_forecast_sample(self) -> int:
        """Samples up to and including the first one with a forecast: the first fitted row, then as many
        rows as a channel has regressors."""
        return self._blocks * self._block + self._horizon + self._blocks - 1

    @property
    def regressors(self) -> int:
        """Regressors of each channel's forecast now."""
        return self._blocks if self._channel_models is not None else 2 * self._blocks

    @property
    def models(self) -> list[SlidingWindowLeastSquares]:
        """The least squares in use: one per channel, or the cross-channel one."""
        return self._channel_models if self._channel_models is not None else [self._cross_model]

    @property
    def resets(self) -> int:
        """Refits forced by a bound (see :class:`SlidingWindowLeastSquares`)."""
        models = (self._channel_models or []) + ([self._cross_model] if self._cross_model is not None else [])
        return self._retired_resets + sum(model.resets for model in models)

    def refit(self) -> None:
        """Recompute every coefficient from its window (rounding reset; forecasts change in the last digits)."""
        for model in (self._channel_models or []) + ([self._cross_model] if self._cross_model is not None else []):
            if model.rows:
                model.refit()

    def update(self, sample: np.ndarray) -> np.ndarray | None:
        """Take one [roll, pitch] measurement [rad] (NaN: missing).

        Returns
        -------
        np.ndarray, shape (H + 1, 2), or None
            Estimated attitude at k (row 0) and predicted at k+1 .. k+H [rad]; None until the
            window holds as many rows as there are regressors, and when a whole block is missing.
        """
        k = self._count
        self._count += 1
        span = self._span
        i = k % span
        self._samples[i] = self._samples[i + span] = sample
        if not (math.isfinite(sample[0]) and math.isfinite(sample[1])):
            self._last_missing = k
        ordered = self._samples[i + 1:i + 1 + span]                     # oldest first
        reach = self._blocks * self._block
        blocks = ordered[span - reach:].reshape(self._blocks, self._block, 2)
        whole = k - self._last_missing >= reach                         # no missing sample in the blocks
        if whole:
            means = np.add.reduce(blocks, axis=1) / self._block      # = blocks.mean(axis=1), bit for bit
        else:                                          # the mean of the samples there are; NaN if none
            seen = np.isfinite(blocks)
            with np.errstate(invalid='ignore', divide='ignore'):
                means = np.where(seen, blocks, 0.0).sum(axis=1) / seen.sum(axis=1)
        means = means[::-1].T                                           # (2, blocks), newest block first
        ring = self._features
        ring[k % (self._horizon + 1)] = means
        # Row t = k - H is complete: its regressors and y(t) .. y(t + H). It is fitted unless a target is
        # missing or a whole block of its regressors is (a block mean is that of the samples there are).
        z_row = ring[(k - self._horizon) % (self._horizon + 1)]
        since = k - self._last_missing
        if k >= reach + self._horizon - 1 and since > self._horizon and (since >= reach + self._horizon
                                                                         or np.isfinite(z_row).all()):
            targets = ordered[span - self._horizon - 1:]
            if self._cross_model is not None:
                self._cross_model.add(z_row.ravel(), targets.T.ravel())
                if self._channel_models is not None and self._cross_model.rows >= self._cross_rows:
                    self._retired_resets += sum(model.resets for model in self._channel_models)
                    self._channel_models = None
            if self._channel_models is not None:
                for c in (0, 1):
                    self._channel_models[c].add(z_row[c], targets[:, c])
        if k < reach - 1 or not (whole or np.isfinite(means).all()):
            return None
        return self._forecast(means, ring[k % (self._horizon + 1)])

    def _forecast(self, means: np.ndarray, stored: np.ndarray) -> np.ndarray | None:
        if self._channel_models is None:        # ``stored``: the means, contiguous (no copy to ravel)
            return (stored.ravel() @ self._cross_model.coeffs).reshape(2, self._horizon + 1).T
        if self._channel_models[0].rows < self._blocks:
            return None
        return np.column_stack([means[c] @ self._channel_models[c].coeffs for c in (0, 1)])
