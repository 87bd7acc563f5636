"""Quaternions of many attitudes and back, compiled: the forecasts' 16 poses at every sample.

The same formulas and libm functions as :func:`mpmpc_common.quaternion.quaternions_from_rpy` and
:func:`mpmpc_common.quaternion.rpy_from_quaternions`, so the same numbers bit for bit
(``tests/test_input_checks.py``), in one loop instead of a dozen numpy calls (~35 -> ~1.5 us for a
forecast each way on this hardware). The predictor encodes its forecasts here and the offline
simulator converts them here, so that both compute with one implementation. numba because the
predictor, plant and controller already depend on it; a module of its own so that processes which
never convert a forecast (the ship) do not import it.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def quaternions_from_roll_pitch(attitudes: np.ndarray, orientations: np.ndarray) -> None:
    """(n, 2) roll, pitch [rad] -> ``orientations`` (n, 4) quaternions (x, y, z, w) at zero yaw."""
    for i in range(attitudes.shape[0]):
        half_roll, half_pitch = attitudes[i, 0] / 2, attitudes[i, 1] / 2
        cr, sr = math.cos(half_roll), math.sin(half_roll)
        cp, sp = math.cos(half_pitch), math.sin(half_pitch)
        orientations[i, 0] = sr * cp
        orientations[i, 1] = cr * sp
        orientations[i, 2] = -(sr * sp)
        orientations[i, 3] = cr * cp


@njit(cache=True)
def roll_pitch_from_quaternions(orientations: np.ndarray, attitudes: np.ndarray) -> None:
    """(n, 4) quaternions (x, y, z, w) -> ``attitudes`` (n, 2) roll, pitch [rad] (R = Rz Ry Rx)."""
    for i in range(orientations.shape[0]):
        x, y, z, w = orientations[i, 0], orientations[i, 1], orientations[i, 2], orientations[i, 3]
        attitudes[i, 0] = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
        attitudes[i, 1] = math.asin(min(max(2 * (w * y - z * x), -1.0), 1.0))


def quaternions_of(attitudes: np.ndarray) -> np.ndarray:
    """(n, 2) roll, pitch [rad] -> a new (n, 4) array of their quaternions (x, y, z, w), zero yaw."""
    out = np.empty((len(attitudes), 4))
    # A writable C copy: one kernel type, the one loaded first (a read-only view would compile another).
    quaternions_from_roll_pitch(np.array(attitudes, dtype=float, order='C'), out)
    return out


def attitudes_through_quaternions(attitudes: np.ndarray) -> np.ndarray:
    """(n, 2) roll, pitch [rad] as the controller reads them from the forecast the predictor sent.

    Equal to rounding: the predictor sends :func:`quaternions_of`, the controller converts back with
    :func:`roll_pitch_from_quaternions`; the offline simulator does the same, so that both compute with
    the same numbers. Returns a new (n, 2) array.
    """
    out = np.empty((len(attitudes), 2))
    roll_pitch_from_quaternions(quaternions_of(attitudes), out)
    return out
