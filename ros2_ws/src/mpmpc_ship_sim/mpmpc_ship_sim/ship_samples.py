"""The ship's attitude at its samples t = k dt, one sample after another, compiled.

:meth:`ShipMotion.attitude` takes the cosines of all 2 x 256 harmonics at every
sample (~16 us here, the largest cost of a simulated sample outside the three
algorithms). Sample after sample each harmonic's phasor ``exp(i omega_e t)``
only turns by ``exp(i omega_e dt)``: one complex product per harmonic. From an
anchor taken afresh every ``ANCHOR_SAMPLES`` samples (``k`` a multiple of it) the
rounding of those products cannot build up, and sample k's value is the same bit
for bit however it is reached (from k - 1, or by a jump to k), so the ship node,
whose real-time timer may skip samples, and the offline simulator agree. numba
because the predictor, plant and controller already depend on it.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from mpmpc_ship_sim.ship_motion import ShipMotion

# Samples from one exact anchor to the next: ~1e-15 rad from the cosines of ShipMotion.attitude at the
# default sea (tests/test_ship_motion.py), for one anchor's sines and cosines per 1.28 s.
ANCHOR_SAMPLES = 128


@njit(cache=True)
def _attitude_of_sample(k: int, dt: float, omega_e: np.ndarray, turn: np.ndarray, roll: np.ndarray,
                        pitch: np.ndarray, phasor: np.ndarray, at: np.ndarray) -> tuple[float, float]:
    """Roll and pitch [rad] of sample ``k``; ``phasor`` (2, n) holds sample ``at[0]``'s and is moved to k.

    ``turn`` (2, n): real and imaginary parts of exp(i omega_e dt); ``roll``, ``pitch`` (2, n): the
    complex amplitudes a_i |R_i| exp(i phase_i), so that angle = Re sum_i amplitude_i phasor_i.
    """
    n = omega_e.size
    if k != at[0] + 1 or k % ANCHOR_SAMPLES == 0:
        anchor = k - k % ANCHOR_SAMPLES
        t = anchor * dt
        for i in range(n):
            phase = omega_e[i] * t
            phasor[0, i] = math.cos(phase)
            phasor[1, i] = math.sin(phase)
        steps = k - anchor
    else:
        steps = 1
    for _ in range(steps):
        for i in range(n):
            re, im = phasor[0, i], phasor[1, i]
            phasor[0, i] = re * turn[0, i] - im * turn[1, i]
            phasor[1, i] = re * turn[1, i] + im * turn[0, i]
    at[0] = k
    roll_sum = 0.0
    pitch_sum = 0.0
    for i in range(n):
        roll_sum += roll[0, i] * phasor[0, i] - roll[1, i] * phasor[1, i]
        pitch_sum += pitch[0, i] * phasor[0, i] - pitch[1, i] * phasor[1, i]
    return roll_sum, pitch_sum


class ShipSamples:
    """Roll and pitch of sample k, the ship of ``motion`` at t = k * ``sample_time_s``.

    The same sea as ``motion.attitude(k * sample_time_s)`` to ~1e-15 rad (a harmonic's cosine there
    is rounded at the size of omega t, a few 1e-13 rad after an hour; the phasors share that).

    Parameters
    ----------
    motion : ShipMotion
    sample_time_s : float
        Sample period dt [s], > 0.
    """

    def __init__(self, motion: ShipMotion, sample_time_s: float):
        if not sample_time_s > 0.0:
            raise ValueError(f'sample_time_s must be > 0, got {sample_time_s}')
        self.sample_time_s = float(sample_time_s)
        omega_e, phases, amplitudes = motion.harmonics()
        self._omega_e = np.array(omega_e, dtype=float)
        turn = self._omega_e * self.sample_time_s
        self._turn = np.array([np.cos(turn), np.sin(turn)])
        roll, pitch = (amplitudes[:, c] * np.exp(1j * phases[:, c]) for c in (0, 1))
        self._roll = np.array([roll.real, roll.imag])
        self._pitch = np.array([pitch.real, pitch.imag])
        self._phasor = np.empty_like(self._turn)
        self._at = np.array([-2], dtype=np.int64)          # the sample the phasors hold: none yet
        self.attitude(0)                                     # the kernel loads now, not in the first sample

    def attitude(self, k: int) -> tuple[float, float]:
        """``(roll, pitch)`` [rad] of sample ``k`` >= 0."""
        if k < 0:
            raise ValueError(f'sample index must be >= 0, got {k}')
        return _attitude_of_sample(int(k), self.sample_time_s, self._omega_e, self._turn, self._roll, self._pitch,
                                   self._phasor, self._at)
