"""Linear hydraulic drive unit (HDU) model, paper eq. 10 plus its transport delay.

The identified transfer function maps the valve input ``u`` to the piston
displacement in **millimetres**:

    X_p(s) / U(s) = 79.216 / (1.21e-4 s^3 + 9.1e-3 s^2 + 0.98 s + 0.01)

The millimetre is kept inside this model (and inside the MPC built on it) so
that the paper's input weight of 0.5 means what the paper meant; callers
convert to metres at its boundary (``DiscreteHdu.MM_PER_M``).

The companion form that ``tf2ss`` returns has C ~ 6.5e5; the state here is
physical instead -- displacement [mm], velocity [mm/s], acceleration [mm/s^2]
-- which keeps the observer and MPC matrices well scaled.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Sequence

import control
import numpy as np


@dataclass(frozen=True)
class DiscreteHdu:
    """Zero-order-hold discretisation of the HDU with an input delay.

    ``x(k+1) = A x(k) + B u(k - delay_steps)``, ``y(k) = C x(k)``, with
    x = (displacement [mm], velocity [mm/s], acceleration [mm/s^2]).

    Attributes
    ----------
    A : (3, 3) ndarray
    B : (3,) ndarray
    C : (3,) ndarray
    sample_time_s : float
    delay_steps : int
        Whole samples of transport delay (FIGURE 11: 6 at 10 ms).
    holding_gain : float
        Input that holds one millimetre at rest, a_0 / b_0 (eq. 10 leaks slowly).
    """

    MM_PER_M = 1000.0

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    sample_time_s: float
    delay_steps: int
    holding_gain: float

    def holding_input(self, displacement_mm: np.ndarray) -> np.ndarray:
        """Valve input that keeps a leg at rest at ``displacement_mm``."""
        return self.holding_gain * np.asarray(displacement_mm, dtype=float)


def continuous_state_space(numerator: Sequence[float],
                           denominator: Sequence[float]) -> control.StateSpace:
    """Eq. 10 as a state-space system in displacement / velocity / acceleration.

    Parameters
    ----------
    numerator : sequence of one float
        Constant numerator b0 [mm per input unit * s^-0].
    denominator : sequence of float
        a_n ... a_0, highest power first.
    """
    if len(numerator) != 1:
        raise ValueError('the physical-state form needs a constant numerator')
    den = np.asarray(denominator, dtype=float)
    n = len(den) - 1
    a = den / den[0]
    A = np.zeros((n, n))
    A[:-1, 1:] = np.eye(n - 1)
    A[-1, :] = -a[:0:-1]
    B = np.zeros((n, 1))
    B[-1, 0] = numerator[0] / den[0]
    C = np.zeros((1, n))
    C[0, 0] = 1.0
    return control.ss(A, B, C, 0.0)


def discretize(numerator: Sequence[float], denominator: Sequence[float],
               sample_time_s: float, delay_steps: int) -> DiscreteHdu:
    """ZOH discretisation; exact for the piecewise-constant valve input."""
    sysc = continuous_state_space(numerator, denominator)
    sysd = control.c2d(sysc, sample_time_s, method='zoh')
    holding_gain = float(denominator[-1]) / float(numerator[0])
    return DiscreteHdu(np.asarray(sysd.A), np.asarray(sysd.B)[:, 0], np.asarray(sysd.C)[0],
                       sample_time_s, int(delay_steps), holding_gain)


def hdu_from_params(params: Mapping, prefix: str = 'controller.model') -> DiscreteHdu:
    """The linear HDU model ``prefix.*`` of the parameter set at ``timing.sample_time_s``.

    ``controller.model`` is what the controller believes; ``plant.linear`` is the linear reference plant.
    """
    return discretize(params[f'{prefix}.numerator'], params[f'{prefix}.denominator'],
                      params['timing.sample_time_s'], params[f'{prefix}.delay_steps'])
