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
when ``cross_channel`` (roll and pitch answer the same waves). Optionally (:func:`block_layout`, off by
default) ``recent_blocks`` short blocks of 1, 2, 4, ... samples come before them, for the newest
samples, and ``long_blocks`` blocks of ``long_block_samples`` after them, for an older past: a
multi-scale layout for a measurement whose error is coloured (an AHRS's Gauss-Markov error is part of
what the sensor reports, so it is part of what must be forecast, and its last value is best read from
the newest samples, not from a 10-sample mean centred 5 samples back). Targets: the row's own measurement
(for the estimate of the present attitude) and the H after it. Row t is complete H samples later;
the window holds the last ``capacity`` complete rows.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit
from scipy.linalg import solve_triangular


# contract: each multiply-add of the normal equations rounds once, as in OpenBLAS's dger (fused on an FMA
# CPU), so they are the BLAS ones bit for bit; a second rounding would reach the forecasts through the
# refit's Cholesky, amplified by the Gram matrix's condition (1e-9 relative on the defaults).
@njit(cache=True, fastmath={'contract'})
def _add_row(rows: np.ndarray, slot: int, full: bool, z: np.ndarray, y: np.ndarray, normal: np.ndarray,
             state: np.ndarray, out: np.ndarray, proj: np.ndarray, gain: np.ndarray, trace: float,
             limit: float) -> float:
    """One row into the sliding least squares, in place: its ring, normal equations and Woodbury update.

    Parameters
    ----------
    rows : np.ndarray, shape (capacity, p + q)
        Ring of [z | y]; ``rows[slot]`` takes the new row (and held the leaving one if ``full``).
    slot : int
        Ring index of the new row.
    full : bool
        The window is full: the row at ``slot`` leaves it (rank-2 update, C = diag(1, -1)).
    z : np.ndarray, shape (p,)
        Regressors of the new row [unit of z].
    y : np.ndarray, shape (q,)
        Targets of the new row [unit of y].
    normal : np.ndarray, shape (p, p + q)
        ``[Z^T Z + ridge I | Z^T Y]``.
    state : np.ndarray, shape (p, p + q)
        ``[P | Theta]``.
    out : np.ndarray, shape (p + q,)
        Scratch: the leaving row.
    proj : np.ndarray, shape (2, p + q)
        Scratch: ``[U^T P | U^T Theta - Y_U]``.
    gain : np.ndarray, shape (2, p)
        Scratch: ``K^T = S^-1 U^T P``.
    trace : float
        trace(P) before the row [1/unit^2 of z].
    limit : float
        Bound on trace(P) [1/unit^2 of z].

    Returns
    -------
    float
        trace(P) after the row; NaN if the update would break a bound (P not positive, trace above
        ``limit`` or not finite, a non-finite coefficient): ``state`` is then not the least squares
        and the caller refits it from ``normal``.
    """
    p = z.shape[0]
    width = rows.shape[1]
    if full:
        for j in range(width):
            out[j] = rows[slot, j]
    row = rows[slot]
    for j in range(p):
        row[j] = z[j]
    for j in range(width - p):
        row[p + j] = y[j]
    proj[:] = 0.0
    if full:
        for i in range(p):
            for j in range(width):
                added = normal[i, j] + row[i] * row[j]
                normal[i, j] = added - out[i] * out[j]
                proj[0, j] += row[i] * state[i, j]
                proj[1, j] += out[i] * state[i, j]
    else:
        for i in range(p):
            for j in range(width):
                normal[i, j] += row[i] * row[j]
                proj[0, j] += row[i] * state[i, j]
    s00 = 0.0
    for i in range(p):
        s00 += proj[0, i] * row[i]
    if not full:                                    # Sherman-Morrison: one row in
        a = 1.0 + s00
        if not (a > 0.0 and math.isfinite(a)):
            return math.nan
        step = 0.0
        for i in range(p):
            gain[0, i] = proj[0, i] / a
            step += gain[0, i] * proj[0, i]
        for j in range(p, width):
            proj[0, j] -= row[j]
        new_trace = trace - step
        if not (0.0 < new_trace <= limit):
            return math.nan
        for i in range(p):
            for j in range(width):
                state[i, j] -= gain[0, i] * proj[0, j]
    else:                                           # one row in, one out
        s01 = 0.0
        s10 = 0.0
        s11 = 0.0
        for i in range(p):
            s01 += proj[0, i] * out[i]
            s10 += proj[1, i] * row[i]
            s11 += proj[1, i] * out[i]
        a, d, b = 1.0 + s00, s11 - 1.0, 0.5 * (s01 + s10)
        det = a * d - b * b                         # -det / a: the downdate denominator
        if not (a > 0.0 and det < 0.0 and math.isfinite(det)):
            return math.nan
        step = 0.0
        for i in range(p):
            gain[0, i] = (d * proj[0, i] - b * proj[1, i]) / det
            gain[1, i] = (a * proj[1, i] - b * proj[0, i]) / det
            step += gain[0, i] * proj[0, i] + gain[1, i] * proj[1, i]
        for j in range(p, width):
            proj[0, j] -= row[j]
            proj[1, j] -= out[j]
        new_trace = trace - step
        if not (0.0 < new_trace <= limit):
            return math.nan
        for i in range(p):
            for j in range(width):
                state[i, j] -= gain[0, i] * proj[0, j] + gain[1, i] * proj[1, j]
    total = 0.0
    for i in range(p):
        for j in range(p, width):
            total += state[i, j]
    return new_trace if math.isfinite(total) else math.nan


@njit(cache=True)
def _predict(z: np.ndarray, state: np.ndarray, out: np.ndarray, first_column: int) -> None:
    """``z^T Theta`` of ``state = [P | Theta]`` (p, p + g s) into ``out[:, first_column:first_column + g]``
    (s, >= first_column + g), target group by group (Theta's columns c s .. c s + s - 1 to column
    first_column + c)."""
    p = z.shape[0]
    steps = out.shape[0]
    for c in range((state.shape[1] - p) // steps):
        for j in range(steps):
            col = p + c * steps + j
            acc = 0.0
            for i in range(p):
                acc += z[i] * state[i, col]
            out[j, first_column + c] = acc


def block_layout(blocks: int, block_samples: int, recent_blocks: int = 0, long_blocks: int = 0,
                 long_block_samples: int = 1) -> np.ndarray:
    """The samples of each block mean, newest block first.

    Parameters
    ----------
    blocks, block_samples : int
        The main blocks: ``blocks`` of ``block_samples`` samples each.
    recent_blocks : int
        Short blocks before them (newest): of 1, 2, 4, ..., 2^(recent_blocks - 1) samples.
    long_blocks, long_block_samples : int
        Blocks after them (oldest): ``long_blocks`` of ``long_block_samples`` samples each.

    Returns
    -------
    np.ndarray, shape (recent_blocks + blocks + long_blocks,), int64
        Samples per block [samples], newest first.
    """
    if min(blocks, block_samples, long_block_samples) < 1 or min(recent_blocks, long_blocks) < 0:
        raise ValueError(f'need blocks, block_samples, long_block_samples >= 1 and recent_blocks, long_blocks >= 0, '
                         f'got {blocks}, {block_samples}, {long_block_samples}, {recent_blocks}, {long_blocks}')
    return np.array([2 ** i for i in range(recent_blocks)] + [block_samples] * blocks
                    + [long_block_samples] * long_blocks, dtype=np.int64)


@njit(cache=True)
def _take_sample(samples: np.ndarray, slot: int, roll: float, pitch: float, lengths: np.ndarray,
                 offsets: np.ndarray, whole: bool, means: np.ndarray, targets: np.ndarray) -> bool:
    """Store a sample and compute the block means and the targets of the row it completes.

    Parameters
    ----------
    samples : np.ndarray, shape (2 span, 2)
        The last span [roll, pitch] measurements [rad], each at ``i`` and ``i + span``; ``slot`` takes the new one.
    slot : int
        Its index i, 0 .. span - 1.
    roll, pitch : float
        The measurement [rad] (NaN: missing).
    lengths : np.ndarray, shape (blocks,), int64
        Samples of each block mean, newest block first.
    offsets : np.ndarray, shape (blocks,), int64
        Each block's first sample after the oldest sample of all blocks (the sum of the older blocks' lengths).
    whole : bool
        No sample of the blocks is missing (the means are plain: sum / length).
    means : np.ndarray, shape (2, blocks)
        Output: each channel's block means [rad], newest block first; a block's mean is that of its
        samples there are (NaN if none).
    targets : np.ndarray, shape (2, H + 1)
        Output: each channel's last H + 1 samples, oldest first [rad].

    Returns
    -------
    bool
        Every mean is finite.
    """
    span = samples.shape[0] // 2
    samples[slot, 0] = samples[slot + span, 0] = roll
    samples[slot, 1] = samples[slot + span, 1] = pitch
    blocks = means.shape[1]
    first = slot + 1 + span - (offsets[0] + lengths[0])   # the oldest sample of the blocks
    finite = True
    for c in range(2):
        for b in range(blocks):
            start = first + offsets[b]
            total = 0.0
            seen = 0
            for j in range(start, start + lengths[b]):
                value = samples[j, c]
                if whole or math.isfinite(value):
                    total += value
                    seen += 1
            mean = total / seen if seen else math.nan
            means[c, b] = mean
            finite = finite and math.isfinite(mean)
        for j in range(targets.shape[1]):
            targets[c, j] = samples[slot + 1 + span - targets.shape[1] + j, c]
    return finite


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
    :attr:`resets`. A row costs one call of the compiled :func:`_add_row` (loaded at construction); the
    refit stays in LAPACK (it is rare). The ridge term is the usual RLS start ``P = I / ridge, Theta = 0``:
    it carries the first rows, when there are barely more of them than regressors, and fades as the window
    fills.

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
        p, width = int(features), int(features) + int(targets)
        self._p = p
        self._ridge = float(ridge)
        self._rows = np.empty((int(capacity), width))                   # ring of [z | y]
        self._out = np.empty(width)                                      # scratch of _add_row
        self._proj = np.empty((2, width))
        self._gain = np.empty((2, p))
        self._limit = float(covariance_limit)
        self._state = np.empty((p, width))                               # [P | Theta], updated in place
        self._normal = np.empty((p, width))                              # [Z^T Z + ridge I | Z^T Y]
        # Load (or compile) the kernels now, with the types of a run, not inside its first sample.
        self._reset()
        self.add(np.zeros(p), np.zeros(int(targets)))
        self.predict(np.zeros(p), np.empty((int(targets), 1)), 0)
        self._reset()

    def _reset(self) -> None:
        """The empty window: ``P = I / ridge, Theta = 0``."""
        p = self._p
        self._state[:] = 0.0
        self._state[:, :p] = np.eye(p) / self._ridge
        self._normal[:] = 0.0
        self._normal[:, :p] = self._ridge * np.eye(p)
        self._trace = p / self._ridge
        self._next = 0
        self._count = 0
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
        """Append the row (z, y); the oldest row leaves a full window.

        Parameters
        ----------
        z : np.ndarray, shape (features,)
            Regressors, float64, C-contiguous (the kernel's types).
        y : np.ndarray, shape (targets,)
            Targets, float64, C-contiguous.
        """
        capacity = self._rows.shape[0]
        full = self._count == capacity
        trace = _add_row(self._rows, self._next, full, z, y, self._normal, self._state, self._out, self._proj,
                         self._gain, self._trace, self._limit)
        self._next = (self._next + 1) % capacity
        if not full:
            self._count += 1
        if math.isnan(trace):
            self.resets += 1
            self.refit()
        else:
            self._trace = trace

    def predict(self, z: np.ndarray, out: np.ndarray, first_column: int) -> None:
        """The forecast ``z^T Theta`` into columns of ``out``, one per group of ``out.shape[0]`` targets.

        Parameters
        ----------
        z : np.ndarray, shape (features,)
            Regressors, float64, C-contiguous.
        out : np.ndarray, shape (s, >= first_column + targets / s)
            Output, float64, C-contiguous: ``out[j, first_column + c] = (z^T Theta)[c s + j]``.
        first_column : int
            Column of ``out`` that takes the first group.
        """
        _predict(z, self._state, out, first_column)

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
        self._state[:, :p] = inv_gram
        self._state[:, p:] = coeffs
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
    layout : np.ndarray or None, shape (n,)
        Samples of each block mean, newest first (:func:`block_layout`), in place of ``blocks`` equal blocks
        of ``block_samples``; None: those.
    """

    def __init__(self, horizon: int, blocks: int, block_samples: int, window_rows: int, cross_channel: bool,
                 covariance_limit: float, ridge: float, cross_channel_rows: int = 1,
                 layout: np.ndarray | None = None) -> None:
        if horizon < 1 or blocks < 1 or block_samples < 1:
            raise ValueError(f'horizon, blocks and block_samples must be >= 1, got {horizon}, {blocks}, '
                             f'{block_samples}')
        lengths = block_layout(blocks, block_samples) if layout is None else np.asarray(layout, dtype=np.int64)
        if lengths.ndim != 1 or lengths.size < 1 or lengths.min() < 1:
            raise ValueError(f'layout must be a non-empty list of block lengths >= 1, got {layout}')
        self._horizon = int(horizon)
        self._lengths = np.ascontiguousarray(lengths)
        # offsets[b]: samples from the oldest sample of all blocks to block b's first (the older blocks' lengths)
        self._offsets = np.ascontiguousarray(np.cumsum(lengths[::-1])[::-1] - lengths)
        self._blocks = int(lengths.size)
        self._reach = int(lengths.sum())
        self._span = max(self._reach, self._horizon + 1)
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
        self._finite = [False] * (self._horizon + 1)    # the ring's slot holds no NaN mean
        self._targets = np.empty((2, steps))            # the complete row's y(t) .. y(t + H), per channel
        self._count = 0
        self._last_missing = -1                 # the samples before the first count as missing (no rows)
        # Load (or compile) the sample's kernel now, with the types of a run (the models load theirs).
        _take_sample(self._samples.copy(), 0, 0.0, 0.0, self._lengths, self._offsets, True,
                     self._features[0].copy(), self._targets.copy())

    @property
    def first_forecast_sample(self) -> int:
        """Samples up to and including the first one with a forecast: the first fitted row, then as many
        rows as a channel has regressors."""
        return self._reach + self._horizon + self._blocks - 1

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
        roll, pitch = float(sample[0]), float(sample[1])
        if not (math.isfinite(roll) and math.isfinite(pitch)):
            self._last_missing = k
        reach = self._reach
        whole = k - self._last_missing >= reach                         # no missing sample in the blocks
        steps = self._horizon + 1
        means = self._features[k % steps]                               # (2, blocks), newest block first
        finite = _take_sample(self._samples, k % self._span, roll, pitch, self._lengths, self._offsets, whole, means,
                              self._targets)
        self._finite[k % steps] = finite
        # Row t = k - H is complete: its regressors and y(t) .. y(t + H). It is fitted unless a target is
        # missing or a whole block of its regressors is (a block mean is that of the samples there are).
        z_row = self._features[(k - self._horizon) % steps]
        since = k - self._last_missing
        if k >= reach + self._horizon - 1 and since > self._horizon and (since >= reach + self._horizon
                                                                         or self._finite[(k - self._horizon) % steps]):
            if self._cross_model is not None:
                self._cross_model.add(z_row.ravel(), self._targets.ravel())
                if self._channel_models is not None and self._cross_model.rows >= self._cross_rows:
                    self._retired_resets += sum(model.resets for model in self._channel_models)
                    self._channel_models = None
            if self._channel_models is not None:
                for c in (0, 1):
                    self._channel_models[c].add(z_row[c], self._targets[c])
        if k < reach - 1 or not (whole or finite):
            return None
        return self._forecast(means)

    def _forecast(self, means: np.ndarray) -> np.ndarray | None:
        """The (H + 1, 2) forecast from the block means (2, blocks); None before a channel model has its rows."""
        out = np.empty((self._horizon + 1, 2))
        if self._channel_models is None:
            self._cross_model.predict(means.ravel(), out, 0)    # ravel: a view (the ring's slot is contiguous)
        elif self._channel_models[0].rows < self._blocks:
            return None
        else:
            for c in (0, 1):
                self._channel_models[c].predict(means[c], out, c)
        return out
