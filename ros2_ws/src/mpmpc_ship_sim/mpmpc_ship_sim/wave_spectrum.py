"""ITTC two-parameter wave spectrum and the encounter frequency (paper section II.A)."""
from __future__ import annotations

import numpy as np

GRAVITY_MPS2 = 9.80665
"""Standard gravity [m/s^2], used for the deep-water dispersion relation."""

# exp(-x) is exactly 0.0 in float64 for x > ~745; below the frequency where
# B / omega^4 exceeds this the spectrum is set to zero without evaluating it,
# which avoids overflow of 1 / omega^5 at tiny omega.
_EXP_ZERO_ARGUMENT = 800.0


def ittc_spectrum(omega: np.ndarray | float, hs_m: float, mean_period_s: float) -> np.ndarray:
    """ITTC two-parameter wave spectrum, paper eq. 1.

    ``S(omega) = A / omega^5 * exp(-B / omega^4)`` with ``A = 173 Hs^2 / T1^4``
    and ``B = 691 / T1^4``. These constants belong to the form in which ``T1``
    is the MEAN wave period ``2 pi m0 / m1`` (the paper calls it T_z); the zero
    up-crossing period of the same spectrum is about ``0.92 T1``. Closed forms:
    area ``m0 = A / (4 B) = 173 / 2764 Hs^2 ~ Hs^2 / 16`` and peak at
    ``omega_p = (4 B / 5)^(1/4)``.

    Parameters
    ----------
    omega : float or array of any shape
        Wave angular frequency [rad/s]; values <= 0 give 0.
    hs_m : float
        Significant wave height Hs [m].
    mean_period_s : float
        Mean wave period T1 [s].

    Returns
    -------
    numpy.ndarray or float
        One-sided spectral density [m^2 s/rad], same shape as ``omega``.
    """
    w = np.asarray(omega, dtype=float)
    a = 173.0 * hs_m ** 2 / mean_period_s ** 4
    b = 691.0 / mean_period_s ** 4
    density = np.zeros_like(w)
    live = w > (b / _EXP_ZERO_ARGUMENT) ** 0.25
    wl = w[live]
    density[live] = a / wl ** 5 * np.exp(-b / wl ** 4)
    return density[()]


def encounter_frequency(omega: np.ndarray | float, speed_mps: float, heading_rad: float) -> np.ndarray:
    """Frequency at which a ship under way meets waves of frequency ``omega``.

    ``omega_e = omega - omega^2 U cos(chi) / g`` (deep water). ``chi`` is the
    wave heading relative to the bow, ``pi`` = head sea, where encounter is
    faster than the wave frequency. In following seas ``omega_e`` may be
    negative; it is returned signed.

    Parameters
    ----------
    omega : float or array of any shape
        Wave angular frequency [rad/s].
    speed_mps : float
        Ship forward speed U [m/s].
    heading_rad : float
        Wave heading chi [rad].

    Returns
    -------
    numpy.ndarray or float
        Encounter frequency [rad/s], same shape as ``omega``.
    """
    w = np.asarray(omega, dtype=float)
    return (w - w ** 2 * (speed_mps * np.cos(heading_rad) / GRAVITY_MPS2))[()]
