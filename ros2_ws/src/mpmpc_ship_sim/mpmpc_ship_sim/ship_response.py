"""Parametric roll/pitch response amplitude operators (RAOs).

The paper's RAOs come from ANSYS AQWA for a hull that is not given, so each
angular degree of freedom is modelled as a damped second-order oscillator
driven by the wave slope: the slope amplitude of a deep-water wave of unit
amplitude is ``k = omega^2 / g``, a heading factor projects it onto the
rotation axis (``|sin chi|`` for roll, ``|cos chi|`` for pitch), and the hull
responds with ``H(omega_e) = 1 / (1 - r^2 + 2 j zeta r)``, ``r = omega_e / omega_n``.
``gain`` is then the angle per unit wave slope well below resonance.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping

import numpy as np

from mpmpc_ship_sim.wave_spectrum import GRAVITY_MPS2


@dataclass(frozen=True)
class SecondOrderRao:
    """Second-order RAO of one angular degree of freedom.

    Attributes
    ----------
    natural_period_s : float
        Undamped natural period ``2 pi / omega_n`` [s], > 0.
    damping_ratio : float
        Damping ratio zeta [-], > 0.
    gain : float
        Angle per unit wave slope at low frequency [rad/rad], >= 0.
    """

    natural_period_s: float
    damping_ratio: float
    gain: float

    def __post_init__(self) -> None:
        if not self.natural_period_s > 0.0:
            raise ValueError(f'natural_period_s must be > 0, got {self.natural_period_s}')
        if not self.damping_ratio > 0.0:
            raise ValueError(f'damping_ratio must be > 0, got {self.damping_ratio}')
        if not self.gain >= 0.0:
            raise ValueError(f'gain must be >= 0, got {self.gain}')

    @classmethod
    def from_params(cls, params: Mapping, dof: str) -> 'SecondOrderRao':
        """Build from the flat parameters ``ship.<dof>.*``; ``dof`` is 'roll' or 'pitch'."""
        prefix = f'ship.{dof}.'
        return cls(float(params[prefix + 'natural_period_s']), float(params[prefix + 'damping_ratio']),
                   float(params[prefix + 'gain']))

    @property
    def natural_frequency(self) -> float:
        """Undamped natural frequency omega_n [rad/s]."""
        return 2.0 * math.pi / self.natural_period_s

    def response(self, omega: np.ndarray | float, omega_e: np.ndarray | float,
                 heading_factor: float) -> np.ndarray:
        """Complex RAO: angle per metre of wave amplitude.

        Parameters
        ----------
        omega : float or array
            Wave frequency [rad/s]; sets the wave slope ``omega^2 / g``.
        omega_e : float or array, broadcastable with ``omega``
            Encounter frequency [rad/s]; drives the oscillator. A negative
            value gives the complex conjugate, as for any real system.
        heading_factor : float
            Projection of the wave slope on the rotation axis [-].

        Returns
        -------
        numpy.ndarray
            Complex response [rad/m]; ``abs`` is the amplitude, ``angle`` the
            phase lead of the motion over the wave elevation.
        """
        w = np.asarray(omega, dtype=float)
        r = np.asarray(omega_e, dtype=float) / self.natural_frequency
        slope = w ** 2 / GRAVITY_MPS2
        return self.gain * heading_factor * slope / (1.0 - r ** 2 + 2j * self.damping_ratio * r)
