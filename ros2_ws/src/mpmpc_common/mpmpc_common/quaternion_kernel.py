"""Roll and pitch of many quaternions, compiled: the forecasts' 16 poses at every sample.

The same formulas and libm functions as :func:`mpmpc_common.quaternion.rpy_from_quaternions`, so the
same numbers bit for bit (``tests/test_input_checks.py``), in one loop instead of a dozen numpy
calls (~35 -> ~1.5 us for a forecast on this hardware). numba because the plant and controller
already depend on it; a module of its own so that processes which never convert a forecast (the
ship, the predictor) do not import it.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from mpmpc_common.quaternion import quaternions_from_rpy


@njit(cache=True)
def roll_pitch_from_quaternions(orientations: np.ndarray, attitudes: np.ndarray) -> None:
    """(n, 4) quaternions (x, y, z, w) -> ``attitudes`` (n, 2) roll, pitch [rad] (R = Rz Ry Rx)."""
    for i in range(orientations.shape[0]):
        x, y, z, w = orientations[i, 0], orientations[i, 1], orientations[i, 2], orientations[i, 3]
        attitudes[i, 0] = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
        attitudes[i, 1] = math.asin(min(max(2 * (w * y - z * x), -1.0), 1.0))


def attitudes_through_quaternions(attitudes: np.ndarray) -> np.ndarray:
    """(n, 2) roll, pitch [rad] as the controller reads them from the forecast the predictor sent.

    Equal to rounding: the predictor sends :func:`mpmpc_common.quaternion.quaternions_from_rpy`, the
    controller converts back with :func:`roll_pitch_from_quaternions`; the offline simulator does the
    same, so that both compute with the same numbers. Returns a new (n, 2) array.
    """
    out = np.empty((len(attitudes), 2))
    roll_pitch_from_quaternions(quaternions_from_rpy(attitudes[:, 0], attitudes[:, 1]), out)
    return out
