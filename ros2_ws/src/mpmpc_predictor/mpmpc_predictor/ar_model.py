"""AR model of paper eq. 2: BIC order selection, least-squares fit, sliding-window RLS, forecast.

The model has no constant term and its lags are multiples of a spacing m >= 1 samples:
``X(t) = sum_{i=1..p} phi_i X(t - i m)``; m = 1 is the paper's eq. 2 literally. With m > 1 it is
eq. 2 for the series sampled every m T, fitted on all m interleaved sub-series of the full-rate
data at once: every full-rate sample is a regression row, so the model still slides one row per
sample. A fit of order p on a window ``x[0..n-1]`` uses the n - p m equations ``t = p m .. n-1``
(0-based; the paper's ``t = p+1 .. N`` for m = 1), which is what statsmodels
``AutoReg(x, lags=[m, 2m, .., pm], trend='n')`` solves.
"""
from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from scipy.linalg.lapack import dgeqrf, dtrcon, dtrtri

# R counts as singular when its reciprocal condition number is below this times the number of
# regression rows (the cut-off of np.linalg.lstsq with rcond=None).
_RCOND_MIN = np.finfo(float).eps


@lru_cache(maxsize=64)
def _lag_index(n: int, order: int, hold_back: int, spacing: int) -> np.ndarray:
    """Transposed index of the augmented regression ``[x(t-m) .. x(t-order m), x(t)]``.

    ``x[index].T`` has one row per t = hold_back .. n-1 and is Fortran-ordered, so LAPACK
    factorises it in place.
    """
    lags = np.r_[spacing * np.arange(1, order + 1), 0]
    index = np.arange(hold_back, n)[None, :] - lags[:, None]
    index.flags.writeable = False
    return index


@lru_cache(maxsize=None)
def _upper_mask(order: int) -> np.ndarray:
    mask = np.triu(np.ones((order, order)))
    mask.flags.writeable = False
    return mask


def _augmented_r(x: np.ndarray, order: int, hold_back: int, spacing: int) -> np.ndarray:
    """R of the QR factorisation of ``[X | y]`` (upper triangle of the result; below it is scratch).

    Column ``order`` holds ``Q^T y``: its entries 0..p-1 give the order-p fit and the squares of
    the entries p..order sum to the order-p residual sum of squares (nested models share Q).
    """
    aug = x[_lag_index(x.shape[0], order, hold_back, spacing)].T
    return dgeqrf(aug, overwrite_a=1)[0]


def _batch_fit(x: np.ndarray, order: int, spacing: int) -> tuple[np.ndarray, np.ndarray | None]:
    """Least-squares fit of eq. 2 and its inverse Gram matrix.

    Returns
    -------
    coeffs : np.ndarray, shape (order,)
        Least-squares solution; the minimum-norm one (as ``np.linalg.lstsq`` and statsmodels)
        when the regressors are numerically rank deficient.
    inv_gram : np.ndarray, shape (order, order), or None
        ``(X^T X)^-1 = R^-1 R^-T``; None when X is numerically rank deficient.
    """
    qr = _augmented_r(x, order, order * spacing, spacing)
    r = qr[:order, :order]
    rcond, _ = dtrcon(r)
    if not rcond > _RCOND_MIN * qr.shape[0]:
        design = x[_lag_index(x.shape[0], order, order * spacing, spacing)].T
        return np.linalg.lstsq(design[:, :order], design[:, order], rcond=None)[0], None
    r_inv = dtrtri(r)[0] * _upper_mask(order)  # dtrtri leaves the scratch below the diagonal
    return r_inv @ qr[:order, order], r_inv @ r_inv.T


@lru_cache(maxsize=64)
def _forecast_blocks(order: int, spacing: int, steps: int) -> tuple[tuple[int, int, np.ndarray], ...]:
    """Blocks of the forecast recursion over ``[last p m samples | steps predictions]``.

    Block ``(start, stop, rows)`` computes entries start..stop-1 as ``extended[rows] @ coeffs``;
    a block spans at most m samples, so its lags only reach entries before it.
    """
    span = order * spacing
    lags = spacing * np.arange(1, order + 1)
    blocks = []
    for start in range(span, span + steps, spacing):
        stop = min(start + spacing, span + steps)
        rows = np.arange(start, stop)[:, None] - lags[None, :]
        rows.flags.writeable = False
        blocks.append((start, stop, rows))
    return tuple(blocks)


def _iterate(coeffs: np.ndarray, recent: list[float] | np.ndarray, spacing: int, steps: int) -> np.ndarray:
    """Run the recursion of eq. 2 on from the newest samples.

    ``coeffs[i] = phi_{i+1}``; ``recent`` holds at least the last p m samples, oldest first.
    Returns X(t) .. X(t+steps-1), t being the sample after the newest one; each value uses the
    predicted ones in place of samples that are not there yet (none when steps <= m).
    """
    span = coeffs.shape[0] * spacing
    extended = np.empty(span + steps)
    extended[:span] = recent[len(recent) - span:]
    for start, stop, rows in _forecast_blocks(coeffs.shape[0], spacing, steps):
        extended[start:stop] = extended[rows] @ coeffs
    return extended[span:]


def select_order_bic(x: np.ndarray, max_order: int, spacing: int = 1) -> int:
    """AR order in 1..max_order with the smallest BIC, as statsmodels.

    Every order is fitted on the same nobs = n - max_order m equations (t = max_order m .. n-1)
    and scored with ``BIC = -2 llf + ln(nobs) (p + 1)``, ``llf = -nobs/2 (ln(2 pi RSS/nobs) + 1)``;
    ties go to the lower order. That is the argmin over p of statsmodels
    ``AutoReg(x, lags=[m, .., pm], trend='n', hold_back=max_order m).fit().bic``, and for m = 1
    ``ar_select_order(x, maxlag=max_order, ic='bic', trend='n')``, except that statsmodels also
    scores order 0, which a predictor cannot use. One QR of ``[X_max | y]`` gives every nested RSS
    (see :func:`_augmented_r`).

    Parameters
    ----------
    x : np.ndarray, shape (n,)
        Data window, n >= max_order (m + 1) + 1.
    max_order : int
        Largest order considered, >= 1.
    spacing : int
        Lag spacing m [samples], >= 1.

    Returns
    -------
    int
        Selected order p.
    """
    x = np.asarray(x, dtype=float)
    if max_order < 1 or spacing < 1:
        raise ValueError(f'max_order and spacing must be >= 1, got {max_order}, {spacing}')
    hold_back = max_order * spacing
    nobs = x.shape[0] - hold_back
    if x.ndim != 1 or nobs < max_order + 1:
        raise ValueError(f'need a 1-D window of >= {hold_back + max_order + 1} samples, got shape {x.shape}')
    column = _augmented_r(x, max_order, hold_back, spacing)[:max_order + 1, max_order].tolist()
    log_nobs = math.log(nobs)
    rss = 0.0
    best_order, best_bic = 0, math.inf
    for order in range(max_order, 0, -1):
        rss += column[order] * column[order]
        llf = -0.5 * nobs * (math.log(2.0 * math.pi * rss / nobs) + 1.0) if rss > 0.0 else math.inf
        bic = -2.0 * llf + log_nobs * (order + 1)
        if bic <= best_bic:  # scanning downwards, so ties go to the lower order
            best_order, best_bic = order, bic
    return best_order


def _check_window(window: np.ndarray, order: int, spacing: int) -> None:
    """At least as many regression rows as coefficients."""
    if order < 1 or spacing < 1 or window.ndim != 1 or window.shape[0] < order * (spacing + 1):
        raise ValueError(f'need order, spacing >= 1 and a 1-D window of >= order (spacing + 1) samples, '
                         f'got order {order}, spacing {spacing}, shape {window.shape}')


def fit_ar(x: np.ndarray, order: int, spacing: int = 1) -> np.ndarray:
    """Batch least-squares coefficients of eq. 2 on the window x.

    Parameters
    ----------
    x : np.ndarray, shape (n,)
        Data window, n >= order (spacing + 1).
    order : int
        AR order p >= 1.
    spacing : int
        Lag spacing m [samples], >= 1.

    Returns
    -------
    np.ndarray, shape (order,)
        phi_1 .. phi_p (equal to statsmodels
        ``AutoReg(x, lags=[m, .., pm], trend='n').fit().params``).
    """
    x = np.asarray(x, dtype=float)
    _check_window(x, order, spacing)
    return _batch_fit(x, order, spacing)[0]


def ar_forecast(history: np.ndarray, coeffs: np.ndarray, steps: int, spacing: int = 1) -> np.ndarray:
    """Iterate eq. 2 beyond the end of history, at the full sample rate.

    Parameters
    ----------
    history : np.ndarray, shape (M,)
        Past samples, oldest first, M >= p m.
    coeffs : np.ndarray, shape (p,)
        phi_1 .. phi_p.
    steps : int
        Number of future samples.
    spacing : int
        Lag spacing m [samples], >= 1.

    Returns
    -------
    np.ndarray, shape (steps,)
        Predicted samples 1 .. steps after the last one of history (same unit as history).
    """
    history = np.asarray(history, dtype=float)
    coeffs = np.asarray(coeffs, dtype=float)
    span = coeffs.shape[0] * spacing
    if coeffs.shape[0] < 1 or spacing < 1:
        raise ValueError(f'need at least one coefficient and spacing >= 1, got {coeffs.shape}, {spacing}')
    if history.shape[0] < span:
        raise ValueError(f'history has {history.shape[0]} samples, order x spacing = {span} needed')
    return _iterate(coeffs, history, spacing, steps)


def prediction_error_ratio(predicted: np.ndarray, actual: np.ndarray) -> float:
    """Prediction error mu of paper eq. 3 on uniformly sampled data.

    ``mu = sum |predicted - actual| / sum |actual|`` (the integrals of eq. 3 with a constant step).

    Parameters
    ----------
    predicted, actual : np.ndarray, same shape
        Predicted and actual values, same unit.

    Returns
    -------
    float
        mu [-] (multiply by 100 for the paper's percentage).
    """
    predicted = np.asarray(predicted, dtype=float)
    actual = np.asarray(actual, dtype=float)
    if predicted.shape != actual.shape:
        raise ValueError(f'shape mismatch: predicted {predicted.shape}, actual {actual.shape}')
    scale = float(np.abs(actual).sum())
    if not scale > 0.0:
        raise ValueError('actual is identically zero: eq. 3 is undefined')
    return float(np.abs(predicted - actual).sum()) / scale


class SlidingWindowRls:
    """Exact least squares of eq. 2 on a sliding window of up to ``capacity`` samples, maintained recursively.

    Each :meth:`update` appends a sample, i.e. adds the regression row of the new sample; once the
    window holds ``capacity`` samples it also drops the oldest one, i.e. removes the row whose
    target leaves the window. Both rank-one changes are applied together with the Woodbury
    identity (``U = [phi_in, phi_out]``, ``C = diag(1, -1)``; while the window grows, U = phi_in
    alone), so the coefficients stay equal to the batch fit of the current window (no forgetting
    factor). The state is re-initialised from the batch fit, and :attr:`resets` counted, when the
    covariance trace exceeds ``covariance_limit``, the downdate denominator
    ``1 - phi_out^T P' phi_out`` (P' = P after the update) is <= 0, or a value is not finite;
    a rank-deficient window has no finite covariance and is refitted in batch at every sample.

    Parameters
    ----------
    window : np.ndarray, shape (n,)
        Initial data window, oldest first, finite, n >= order (spacing + 1).
    order : int
        AR order p >= 1.
    covariance_limit : float
        Bound on trace(P), P = (X^T X)^-1 [1/unit^2 of the data].
    spacing : int
        Lag spacing m [samples], >= 1.
    capacity : int or None
        Length the window grows to before it slides [samples], >= n; None: n.
    """

    def __init__(self, window: np.ndarray, order: int, covariance_limit: float, spacing: int = 1,
                 capacity: int | None = None) -> None:
        window = np.asarray(window, dtype=float)
        _check_window(window, order, spacing)
        self._capacity = window.shape[0] if capacity is None else int(capacity)
        if self._capacity < window.shape[0]:
            raise ValueError(f'capacity {capacity} is below the window length {window.shape[0]}')
        self._window = window.tolist()
        if not math.isfinite(sum(self._window)):
            raise ValueError('window contains non-finite samples')
        if not covariance_limit > 0.0:
            raise ValueError(f'covariance_limit must be > 0, got {covariance_limit}')
        self._order = int(order)
        self._spacing = int(spacing)
        self._limit = float(covariance_limit)
        self.resets = 0
        self._refit(window)

    @property
    def order(self) -> int:
        """AR order p."""
        return self._order

    @property
    def spacing(self) -> int:
        """Lag spacing m [samples]."""
        return self._spacing

    @property
    def window_length(self) -> int:
        """Samples in the window now [samples]."""
        return len(self._window)

    @property
    def coeffs(self) -> np.ndarray:
        """Current phi_1 .. phi_p, shape (p,)."""
        return np.array(self._coeffs)

    def _refit(self, window: np.ndarray | None = None) -> None:
        """Batch fit of the current window (``window``: the same samples as an array, if at hand)."""
        if window is None:
            window = np.array(self._window)
        coeffs, inv_gram = _batch_fit(window, self._order, self._spacing)
        self._coeffs = coeffs.tolist()
        self._state = None
        if inv_gram is not None:
            trace = float(inv_gram.trace())
            if trace <= self._limit:
                # [P | theta] in one array: a single product with the regressors gives both.
                state = np.empty((self._order, self._order + 1))
                state[:, :-1] = inv_gram
                state[:, -1] = coeffs
                self._state = state
                self._trace = trace

    def update(self, x_new: float) -> None:
        """Append one sample (and drop the oldest one if the window is full).

        Parameters
        ----------
        x_new : float
            New (finite) sample, same unit as the window.
        """
        x_new = float(x_new)
        if not math.isfinite(x_new):
            raise ValueError(f'non-finite sample {x_new}')
        w = self._window
        m = self._spacing
        span = self._order * m
        w.append(x_new)            # now w[n] is the new sample
        phi_in = w[-1 - m:-2 - span:-m]   # x(n-m) .. x(n-pm): regressors of the new row
        if len(w) > self._capacity:
            phi_out = w[span - m::-m]     # x(pm-m) .. x(0): regressors of the leaving row t = pm
            y_out = w[span]
            del w[0]
            if self._state is not None and self._slide(phi_in, x_new, phi_out, y_out):
                return
        elif self._state is not None and self._add(phi_in, x_new):
            return
        self.resets += 1
        self._refit()

    def _add(self, phi_in: list[float], y_in: float) -> bool:
        """Sherman-Morrison addition of one row; False (state untouched) if a bound is violated."""
        p = self._order
        phi = np.array(phi_in)
        proj = phi @ self._state                   # [phi^T P | phi^T theta], (p + 1,)
        g = proj[:p]
        a = 1.0 + float(g @ phi)                   # 1 + phi^T P phi
        if not (a > 0.0 and math.isfinite(a)):
            return False
        k = g / a                                  # gain P phi / a = (P' phi)
        proj[p] -= y_in                            # -innovation in the theta column
        return self._accept(self._state - np.outer(k, proj), self._trace - float(k @ g))

    def _slide(self, phi_in: list[float], y_in: float, phi_out: list[float], y_out: float) -> bool:
        """Woodbury add/remove of two rows; False (state untouched) if a bound is violated."""
        p = self._order
        u_t = np.array((phi_in, phi_out))          # (2, p)
        proj = u_t @ self._state                   # [U^T P | U^T theta], (2, p + 1)
        g = proj[:, :p]
        (s00, s01), (s10, s11) = (g @ u_t.T).tolist()
        a = 1.0 + s00                              # S = C^-1 + U^T P U
        d = s11 - 1.0
        b = 0.5 * (s01 + s10)
        det = a * d - b * b
        # a > 0 for P > 0; -det / a is the downdate denominator 1 - phi_out^T P' phi_out.
        if not (a > 0.0 and det < 0.0 and math.isfinite(det)):
            return False
        inv_det = 1.0 / det
        k_t = np.array(((d * inv_det, -b * inv_det), (-b * inv_det, a * inv_det))) @ g  # K^T = S^-1 U^T P
        proj[:, p] -= (y_in, y_out)               # -innovations in the theta column
        # P - K U^T P | theta + K e
        return self._accept(self._state - k_t.T @ proj, self._trace - float(np.vdot(k_t, g)))

    def _accept(self, new_state: np.ndarray, trace: float) -> bool:
        """Take the updated [P | theta] unless its trace or coefficients are out of bounds."""
        coeffs = new_state[:, self._order].tolist()
        if not (0.0 < trace <= self._limit and math.isfinite(sum(coeffs))):
            return False
        self._state = new_state
        self._trace = trace
        self._coeffs = coeffs
        return True

    def forecast(self, steps: int) -> np.ndarray:
        """Continue the current window with the current coefficients.

        Returns
        -------
        np.ndarray, shape (steps,)
            Predicted samples 1 .. steps after the newest window sample.
        """
        return _iterate(np.array(self._coeffs), self._window, self._spacing, steps)
