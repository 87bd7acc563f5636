"""Online guard against a loop that rings above the model's band (issue 26, docs/modelling.md).

A mode the third-order model does not carry -- a tall, heavy payload rocking on the legs' oil columns near
20 Hz -- can leave the MPC too little gain margin at the weight it was commissioned with (empty): the loop
rings there. :class:`RingingMonitor` watches each measured leg through a high-pass at the model's pole pair
(nothing the controller designs lives above it; the sea is below 1.6 Hz) and keeps the exponential mean of
its square. While that mean is above ``RINGING_RMS_MM`` squared the loop counts as ringing (the gain
adaptation must not learn from it); when it has been above for ``CONFIRM_S`` without a break, the monitor
asks for the next rung of ``WEIGHT_FACTORS`` (the input weight times 2, 4, ...; the MPC's gains for each are
precomputed, :meth:`mpmpc_controller.mpc.DelayAwareMpc.set_weight_level`). The rung is a ratchet: it goes
up, never down, for the run. Everything is a deterministic function of the measured legs (lockstep =
offline). No rclpy, no plant.
"""
from __future__ import annotations

import numpy as np
import scipy.signal
from numba import njit

from mpmpc_common.linear_hdu import DiscreteHdu

WEIGHT_FACTORS = (1.0, 2.0, 4.0, 8.0, 16.0, 32.0)
"""The input weights the guard may use, times the configured one: ``mpmpc_analysis.identification``'s
``WEIGHT_LADDER`` (commissioned with the tall payload, its 6 dB rule picks 4 x 0.5)."""

RINGING_RMS_MM = 0.04
"""Threshold on the rms of a leg above the model's band [mm].

Below it: the leg sensor's quantum q = 0.01 mm (the rig's) is q / sqrt(12) sqrt(1 - 14.3 / 50) = 0.0024 mm
rms of white noise there; the ideal hydraulic loop's own content (direction switches, tracking) is
0.010-0.017 mm at ``TIME_CONSTANT_S`` on the default sea after its first 5 s. Above it: the payload's
rocking mode at du_weight 0.5 reaches 0.6 mm. At 0.04 mm a ring costs about 0.06 mm of leg error."""

TIME_CONSTANT_S = 0.25
"""Time constant of the exponential mean of the high-passed leg's square [s] (25 periods at 20 Hz)."""

CONFIRM_S = 1.0
"""How long the mean must stay above the threshold for the next rung [s]. The ideal loop's start (the
fallback reference handing over to the forecast near 2 s) stays above 0.04 mm for at most 0.5 s; the
payload's ring stays above from 0.03 s after it starts."""

HOLD_S = 2.0
"""After a rise, no further rise for this long [s]: the mean of a ring that the new weight stops decays from
0.7 mm rms below the threshold in 0.25 s ln((0.7 / 0.04)^2) = 1.4 s."""

HIGH_PASS_ORDER = 4
"""Butterworth order of the high-pass at the model's natural frequency (eq. 10: 90 rad/s, 14.3 Hz)."""


def natural_frequency_hz(model: DiscreteHdu) -> float:
    """The model's oscillatory pole pair's natural frequency |s| / 2 pi [Hz] (the largest |s| if none is)."""
    s = np.log(np.linalg.eigvals(model.A).astype(complex)) / model.sample_time_s
    oscillatory = s[np.abs(s.imag) > 1e-9]
    return float(np.abs(oscillatory if oscillatory.size else s).max() / (2.0 * np.pi))


@njit(cache=True)
def _monitor(y: np.ndarray, sos: np.ndarray, state: np.ndarray, mean_square: np.ndarray, alpha: float) -> float:
    """The high-pass (second-order sections, direct form II transposed) of each leg ``y`` (n,) in place,
    its exponential mean square; returns the largest mean square."""
    worst = 0.0
    for i in range(y.size):
        x = y[i]
        for s in range(sos.shape[0]):
            out = sos[s, 0] * x + state[s, i, 0]
            state[s, i, 0] = sos[s, 1] * x - sos[s, 4] * out + state[s, i, 1]
            state[s, i, 1] = sos[s, 2] * x - sos[s, 5] * out
            x = out
        mean_square[i] = alpha * mean_square[i] + (1.0 - alpha) * x * x
        worst = max(worst, mean_square[i])
    return worst


class RingingMonitor:
    """Per-leg energy above the model's band, and the rung of the input weight it asks for.

    Parameters
    ----------
    model : DiscreteHdu
        The controller's common model: the high-pass's corner is its natural frequency.
    n_legs : int
    n_levels : int
        Rungs of the weight ladder (the configured weight is rung 0).
    threshold_mm, time_constant_s, confirm_s, hold_s : float
        ``RINGING_RMS_MM`` [mm], ``TIME_CONSTANT_S`` [s], ``CONFIRM_S`` [s], ``HOLD_S`` [s].
    """

    def __init__(self, model: DiscreteHdu, n_legs: int = 6, n_levels: int = len(WEIGHT_FACTORS),
                 threshold_mm: float = RINGING_RMS_MM, time_constant_s: float = TIME_CONSTANT_S,
                 confirm_s: float = CONFIRM_S, hold_s: float = HOLD_S):
        dt = model.sample_time_s
        self.corner_hz = natural_frequency_hz(model)
        self._sos = np.ascontiguousarray(scipy.signal.butter(HIGH_PASS_ORDER, self.corner_hz, 'highpass',
                                                             fs=1.0 / dt, output='sos'))
        self._alpha = float(np.exp(-dt / time_constant_s))
        self._threshold2 = float(threshold_mm) ** 2
        self._confirm = max(1, int(round(confirm_s / dt)))
        self._hold = int(round(hold_s / dt))
        self.n_legs, self.n_levels = int(n_legs), int(n_levels)
        self.level = 0
        self.raised_at: list[int] = []           # the samples at which the rung went up
        self._samples = 0
        self.reset(np.zeros(n_legs))
        self.update(np.zeros(n_legs))            # the kernel loads now, not in the first step
        self.reset(np.zeros(n_legs))
        self._samples = 0

    def reset(self, displacement_mm: np.ndarray) -> None:
        """The legs at rest at ``displacement_mm`` (n_legs,) [mm]: the filter restarts about them (a constant
        leg passes nothing); the rung stays (what was learned of the platform stays true)."""
        self._origin = np.array(displacement_mm, dtype=float)
        self._state = np.zeros((self._sos.shape[0], self.n_legs, 2))
        self.mean_square = np.zeros(self.n_legs)
        self._above = 0
        self._held = 0                          # samples left of the hold after a rise
        self.ringing = False

    @property
    def rms_mm(self) -> np.ndarray:
        """Each leg's rms above the model's band, as the exponential mean has it (n_legs,) [mm]."""
        return np.sqrt(self.mean_square)

    def update(self, displacement_mm: np.ndarray) -> bool:
        """Sample k's measured legs ``displacement_mm`` (n_legs,) [mm]; True if the rung went up now.

        :attr:`ringing` is whether any leg's mean square is above the threshold. After a rise, the next one
        needs ``hold_s`` and then the ring to persist a whole ``confirm_s`` at the new weight.
        """
        self._samples += 1
        worst = _monitor(np.asarray(displacement_mm, dtype=float) - self._origin, self._sos, self._state,
                         self.mean_square, self._alpha)
        self.ringing = worst > self._threshold2
        if self._held:
            self._held -= 1
            return False
        self._above = self._above + 1 if self.ringing else 0
        if self._above < self._confirm or self.level + 1 >= self.n_levels:
            return False
        self.level += 1
        self.raised_at.append(self._samples - 1)
        self._above, self._held = 0, self._hold
        return True
