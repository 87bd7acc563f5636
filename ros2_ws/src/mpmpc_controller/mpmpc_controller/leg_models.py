"""Per-leg corrections of the common HDU model: gain scales, deadband (overlap) compensation, adaptation.

The six MPC loops share one model (eq. 10, split by direction by
``controller.model.extension_gain_ratio``). A real rig's legs differ: each has
its own extending and retracting velocity gain g_e, g_r relative to that model
(``controller.legs.*_gain_scale``), and an overlapped spool passes no flow
until the command leaves its deadband o U (``controller.legs.overlap``,
U = the full opening, 10 command units). The MPC's model input u becomes the
valve command

    v = u s_dir / g_dir                           (s_dir: ``stabilizer.direction_scales``)
    u_v = v + sign(v) o U                         |v| >= w
    u_v = v (1 + o U / w)                         |v| <  w

the inverse of the deadband D(u_v) = sign(u_v) max(|u_v| - o U, 0) outside a
linear band of width w (``DEADBAND_BAND``) about zero, where a pure inverse
would jump by 2 o U on every sign change of a command that dithers about zero.

:class:`GainAdaptation` estimates each leg's g_e, g_r online by recursive least
squares (docs/modelling.md, "per-leg models, deadband compensation, adaptation").
No rclpy, no plant.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np
import scipy.linalg
from numba import njit

from mpmpc_common.linear_hdu import DiscreteHdu

FULL_OPENING = 10.0
"""Command of the full spool opening [command units]: ``controller.valve_limit``'s default, eq. 7's u = K_v x_v."""

DEADBAND_BAND = 0.005
"""w: half-width of the linear band of the deadband inverse [command units] (0.05 % of the full opening).

Without a band, every sign change of the command moves the spool by 2 o U: the dither of a command about
zero (a leg at rest or reversing; the leg sensor's 0.01 mm quantum adds ~0.0005 units a sample to the
command's mean change on the linear plant, tests/test_leg_models.py) would become a relay's chatter of 0.4
units at o = 2 %. With the band the dither moves the spool by at most w (1 + o U / w) and the inverse is
continuous. The price is a residual deadband o U w / (w + o U) inside it (0.0049 units, 0.4 mm/s at
o = 2 %), which grows with w: on eq. 10 with a 2 % overlap, the exact sea forecast and that quantum, the
largest leg error is 0.02 mm at w = 0.005, 0.07 at 0.01, 0.4 at 0.05 (0.02 with no overlap at all). A
band cannot make up for a wrong overlap: over-compensating by 0.5 % of the opening makes a relay limit
cycle (0.8 mm), under-compensating leaves that much deadband (0.6 mm), whatever w."""

MIN_REGRESSOR_MM = 0.02
"""Adaptation freezes while the filtered regressors' norm is below this [mm a sample] (2 mm/s): a leg at rest
excites nothing and its update would fit the sensor's quantisation alone. The sea moves the legs 20-60 mm/s."""

FILTER_CUTOFF_HZ = 5.0
"""Corner of the low-pass (two first-order stages) applied alike to the regressors and the measured leg
increments [Hz]: it removes most of the 0.01 mm quantisation noise of the increments (white, up to 50 Hz)
and keeps the sea's band (< 0.6 Hz) and the loop's corrections; the same linear filter on both sides leaves
the regression's coefficients unchanged."""

INITIAL_COVARIANCE = 0.1
"""P(0) per gain [-^2 / mm^2 a sample]: a prior of about +-0.3 on a unit correction at 1 mm a sample."""

MAX_COVARIANCE = 10.0
"""Bound on trace P: a direction left unexcited grows as 1 / forgetting a sample; this stops the wind-up."""


def is_neutral(extension_gain_scale: Sequence[float], retraction_gain_scale: Sequence[float],
               overlap: Sequence[float]) -> bool:
    """Whether every leg is the common model: unit gains, no overlap."""
    return (all(g == 1.0 for g in extension_gain_scale) and all(g == 1.0 for g in retraction_gain_scale)
            and all(o == 0.0 for o in overlap))


def model_input_limit(valve_limit: float, direction_scale: tuple[float, float], extension_gain_scale: np.ndarray,
                      retraction_gain_scale: np.ndarray, overlap_units: np.ndarray) -> float:
    """The bound on the MPC's model input that keeps every leg's command within ``valve_limit``.

    ``(valve_limit - o U) / max(s_e / g_e, s_r / g_r)``, the smallest over the legs given; with neutral
    legs ``valve_limit / max(s_e, s_r)`` exactly (today's bound).
    """
    ext, ret = direction_scale
    return float(min((valve_limit - o) / max(ext / ge, ret / gr)
                     for ge, gr, o in zip(extension_gain_scale, retraction_gain_scale, overlap_units)))


@njit(cache=True)
def deadband_inverse(v: float, overlap_units: float, band: float) -> float:
    """u_v of the module docstring for one command ``v`` [command units]: v + sign(v) o U outside the band,
    v (1 + o U / w) inside it; continuous, odd, and ``v`` itself for o = 0."""
    if overlap_units == 0.0:
        return v
    if abs(v) >= band:
        return v + overlap_units if v > 0.0 else v - overlap_units
    return v * (1.0 + overlap_units / band)


@njit(cache=True)
def deadband(u_v: float, overlap_units: float) -> float:
    """The ideal deadband the compensation assumes: sign(u_v) max(|u_v| - o U, 0) [command units]."""
    if u_v > overlap_units:
        return u_v - overlap_units
    if u_v < -overlap_units:
        return u_v + overlap_units
    return 0.0


@njit(cache=True)
def leg_commands(u: np.ndarray, extension: float, retraction: float, gain_e: np.ndarray, gain_r: np.ndarray,
                 overlap_units: np.ndarray, band: float, valve_limit: float, out: np.ndarray,
                 delivered: np.ndarray) -> None:
    """The valve commands ``out`` (6,) of the model inputs ``u`` (6,): scaled by direction and by each leg's
    gain (``gain_e``, ``gain_r``), deadband-compensated, clipped to ``valve_limit``; ``delivered`` (6,): the
    model input the valve passes by the controller's beliefs, D(u_v) / s_dir (the adaptation's input)."""
    for i in range(u.size):
        if u[i] > 0.0:
            v = u[i] * extension / gain_e[i]
        else:
            v = u[i] * retraction / gain_r[i]
        c = deadband_inverse(v, overlap_units[i], band)
        c = min(max(c, -valve_limit), valve_limit)
        out[i] = c
        passed = deadband(c, overlap_units[i])
        delivered[i] = passed / extension if passed > 0.0 else passed / retraction


def model_inputs(valve: np.ndarray, extension: float, retraction: float, gain_e: np.ndarray, gain_r: np.ndarray,
                 overlap_units: np.ndarray, band: float) -> tuple[np.ndarray, np.ndarray]:
    """The model inputs whose :func:`leg_commands` are the valve commands ``valve`` (6,), and the model inputs
    the valves pass by the controller's beliefs (``delivered``); (6,), (6,).

    The inverse of the deadband compensation (v = c -+ o U outside the band, c / (1 + o U / w) inside) and
    of the scaling by direction and gain; a command the valve limit clipped comes back as the clipped one.
    """
    c = np.asarray(valve, dtype=float)
    outside = np.abs(c) >= band + overlap_units
    v = np.where(overlap_units == 0.0, c, np.where(outside, c - np.sign(c) * overlap_units,
                                                   c / (1.0 + overlap_units / band)))
    u = np.where(v > 0.0, v * gain_e / extension, v * gain_r / retraction)
    passed = np.sign(c) * np.maximum(np.abs(c) - overlap_units, 0.0)
    return u, np.where(passed > 0.0, passed / extension, passed / retraction)


def leak_free(model: DiscreteHdu) -> tuple[np.ndarray, np.ndarray]:
    """(A_0, B_0): ``model`` (ZOH of eq. 10) without its a_0 y term, at the same sample time.

    Eq. 10 is the leak-free cylinder (a_3 s^3 + a_2 s^2 + a_1 s) fed u - (a_0 / b_0) y: the leak is
    a feedback of the displacement. Its continuous matrices come back from the discrete ones by the
    matrix logarithm (eq. 10's poles are well inside the principal strip at 10 ms).
    """
    dt, n = model.sample_time_s, model.A.shape[0]
    a_c = np.real(scipy.linalg.logm(model.A)) / dt
    b_c = np.linalg.solve(model.A - np.eye(n), a_c @ model.B)        # B = A_c^-1 (A - I) B_c
    a_0 = a_c + model.holding_gain * np.outer(b_c, model.C)         # the feedback taken out
    block = np.zeros((n + 1, n + 1))
    block[:n, :n], block[:n, n] = a_0 * dt, b_c * dt
    zoh = scipy.linalg.expm(block)
    return zoh[:n, :n], zoh[:n, n].copy()


@njit(cache=True)
def _advance(x: np.ndarray, a_t: np.ndarray, b: np.ndarray, u: float) -> float:
    """x <- A x + B u in place (``a_t`` = A'); returns the increment of the displacement x[0]."""
    new = np.empty(3)
    for j in range(3):
        acc = b[j] * u
        for k in range(3):
            acc += x[k] * a_t[k, j]
        new[j] = acc
    increment = new[0] - x[0]
    x[:] = new
    return increment


@njit(cache=True)
def _adapt(y: np.ndarray, learn: bool, a_t: np.ndarray, b: np.ndarray, leak_gain: float, delays: np.ndarray,
           inputs: np.ndarray, head: int, x: np.ndarray, y_prev: np.ndarray, filt: np.ndarray, pole: float,
           theta: np.ndarray, cov: np.ndarray, forgetting: float, low: float, high: float, min_norm2: float,
           max_trace: float, scale_e: np.ndarray, scale_r: np.ndarray) -> None:
    """One sample of :class:`GainAdaptation` in place (its attributes' meaning there)."""
    n_legs = y.size
    length = inputs.shape[1]
    for i in range(n_legs):
        m = inputs[i, (head - delays[i]) % length]       # u(k - 1 - d_i) by the model's convention
        # The leak-free model driven by each direction's part, and by the leak's feedback -(a_0 / b_0) y(k-1).
        phi_e = _advance(x[i, 0], a_t, b, max(m, 0.0) * scale_e[i])
        phi_r = _advance(x[i, 1], a_t, b, min(m, 0.0) * scale_r[i])
        leak = _advance(x[i, 2], a_t, b, -leak_gain * y_prev[i])
        raw = (phi_e, phi_r, y[i] - y_prev[i] - leak)
        y_prev[i] = y[i]
        z = np.empty(3)
        for s in range(3):                                # two first-order stages, unit gain at 0 Hz
            filt[i, s, 0] = pole * filt[i, s, 0] + (1.0 - pole) * raw[s]
            filt[i, s, 1] = pole * filt[i, s, 1] + (1.0 - pole) * filt[i, s, 0]
            z[s] = filt[i, s, 1]
        if not learn or z[0] * z[0] + z[1] * z[1] < min_norm2:
            continue
        # RLS with forgetting on z[2] = theta_e z[0] + theta_r z[1].
        p00, p01, p11 = cov[i, 0, 0], cov[i, 0, 1], cov[i, 1, 1]
        pz0 = p00 * z[0] + p01 * z[1]
        pz1 = p01 * z[0] + p11 * z[1]
        denominator = forgetting + z[0] * pz0 + z[1] * pz1
        k0, k1 = pz0 / denominator, pz1 / denominator
        error = z[2] - theta[i, 0] * z[0] - theta[i, 1] * z[1]
        theta[i, 0] = min(max(theta[i, 0] + k0 * error, low), high)
        theta[i, 1] = min(max(theta[i, 1] + k1 * error, low), high)
        p00 = (p00 - k0 * pz0) / forgetting
        p01 = (p01 - k0 * pz1) / forgetting
        p11 = (p11 - k1 * pz1) / forgetting
        trace = p00 + p11
        if trace > max_trace:
            p00, p01, p11 = p00 * max_trace / trace, p01 * max_trace / trace, p11 * max_trace / trace
        cov[i, 0, 0], cov[i, 0, 1], cov[i, 1, 0], cov[i, 1, 1] = p00, p01, p01, p11


class GainAdaptation:
    """Recursive least squares of each leg's extension and retraction gain correction theta_e, theta_r.

    Per leg i, the common model without its leak (:func:`leak_free`; the delay is that leg's d_i) is run
    twice on the model input the valve passed, m(k) = D(u_v) / s_dir: once on its positive part times the
    identified extension scale, once on its negative part times the retraction scale. Their displacement
    increments over the sample are the regressors phi_e, phi_r [mm]; the measured leg increment
    y(k) - y(k-1) [mm] less that of the leak's feedback (the leak-free model fed -(a_0 / b_0) y, undelayed)
    is the target, so that it equals theta_e phi_e + theta_r phi_r for a leg whose gains are theta times the
    identified ones. (With the leak inside them, each direction's model would integrate its part for eq. 10's
    98 s time constant, and a change of the gains would spoil the regression for as long.) Regressors and
    target pass the same low-pass
    (``FILTER_CUTOFF_HZ``); an update waits while the regressors are small (``MIN_REGRESSOR_MM``); the
    estimates are clipped to ``bounds``. The gains the commands use are the identified ones times theta.

    Parameters
    ----------
    model : DiscreteHdu
        The controller's common model (its ``delay_steps`` is N_d).
    delays : (6,) int sequence
        Each leg's delay [samples].
    extension_gain_scale, retraction_gain_scale : (6,) sequence of float
        The identified scales [-].
    forgetting : float
        lambda of the RLS [-], in (0, 1].
    bounds : (float, float)
        Lowest and highest theta [-].
    """

    def __init__(self, model: DiscreteHdu, delays: Sequence[int], extension_gain_scale: Sequence[float],
                 retraction_gain_scale: Sequence[float], forgetting: float, bounds: Sequence[float]):
        self.n_legs = len(delays)
        self.delays = np.array(delays, dtype=np.int64)
        self.scale_e = np.array(extension_gain_scale, dtype=float)
        self.scale_r = np.array(retraction_gain_scale, dtype=float)
        self.forgetting = float(forgetting)
        self.low, self.high = (float(b) for b in bounds)
        a_0, b_0 = leak_free(model)
        self._a_t, self._b = np.ascontiguousarray(a_0.T), np.ascontiguousarray(b_0)
        self._leak_gain = float(model.holding_gain)
        self._pole = float(np.exp(-2.0 * np.pi * FILTER_CUTOFF_HZ * model.sample_time_s))
        self.theta = np.ones((self.n_legs, 2))
        self.cov = np.zeros((self.n_legs, 2, 2))
        self.cov[:, 0, 0] = self.cov[:, 1, 1] = INITIAL_COVARIANCE
        self.reset(np.zeros(self.n_legs))
        self.update(np.zeros(self.n_legs))           # the kernel loads now, not in the first step
        self.reset(np.zeros(self.n_legs))

    @property
    def extension_gain(self) -> np.ndarray:
        """Each leg's extension gain scale in use: identified times theta_e (6,) [-]."""
        return self.scale_e * self.theta[:, 0]

    @property
    def retraction_gain(self) -> np.ndarray:
        """Each leg's retraction gain scale in use (6,) [-]."""
        return self.scale_r * self.theta[:, 1]

    def reset(self, displacement_mm: np.ndarray) -> None:
        """The legs at rest at ``displacement_mm`` (6,): the regressors' models and filters restart; the
        estimates and their covariance are kept (what was learned of the legs stays true)."""
        self._inputs = np.zeros((self.n_legs, int(self.delays.max()) + 1))
        self._head = 0
        self._x = np.zeros((self.n_legs, 3, 3))         # per leg: extension, retraction and leak models
        self._y_prev = np.array(displacement_mm, dtype=float)
        self._filt = np.zeros((self.n_legs, 3, 2))

    def update(self, displacement_mm: np.ndarray, learn: bool = True) -> None:
        """Sample k: the regressors advance over k-1 .. k, the estimates update from the measured legs
        ``displacement_mm`` (6,) [mm] (unless ``learn`` is False: a held sample, whose measurement may be stale)."""
        _adapt(np.array(displacement_mm, dtype=float), learn, self._a_t, self._b, self._leak_gain, self.delays,
               self._inputs, self._head, self._x, self._y_prev, self._filt, self._pole, self.theta, self.cov,
               self.forgetting, self.low, self.high, MIN_REGRESSOR_MM ** 2, MAX_COVARIANCE, self.scale_e,
               self.scale_r)

    def push(self, delivered: np.ndarray) -> None:
        """The model input m(k) (6,) the valves got at sample k (:func:`leg_commands`' ``delivered``)."""
        self._head = (self._head + 1) % self._inputs.shape[1]
        self._inputs[:, self._head] = delivered

    def replace_last(self, delivered: np.ndarray, legs: np.ndarray) -> None:
        """m of the latest sample was ``delivered`` (6,) on the legs of the mask ``legs`` (the plant applied
        another command than the one pushed)."""
        legs = np.asarray(legs, dtype=bool)
        self._inputs[legs, self._head] = np.asarray(delivered, dtype=float)[legs]

    def last_input(self) -> np.ndarray:
        """m of the latest sample (6,): what a held sample repeats."""
        return self._inputs[:, self._head].copy()
