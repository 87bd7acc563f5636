"""The forecast check of ``mpmpc_common.input_checks``'s value rules, in one compiled pass.

The controller checks each sample's N_d + N_p forecast orientations before it uses them: finite, unit
to ``safety.quaternion_tolerance``, roll and pitch inside ``safety.attitude_limit_deg`` and the first
pose within ``safety.attitude_jump_deg`` of the last IMU sample. Written as numpy over a (16, 4)
array that is a dozen calls of ~5 us each on this hardware, the largest cost of a controller step
after the algorithm; numba (already the controller's, for its QP) does it in one pass of ~1.5 us, the
attitudes by :func:`mpmpc_common.quaternion_kernel.roll_pitch_from_quaternions`.
"""
from __future__ import annotations

import math

import numba
import numpy as np

from mpmpc_common.input_checks import InputLimits
from mpmpc_common.quaternion_kernel import roll_pitch_from_quaternions

_REASONS = (None, 'not_finite', 'not_unit', 'envelope', 'jump')


@numba.njit(cache=True)
def _check(orientations: np.ndarray, tolerance: float, limit_rad: float, jump_rad: float, last_roll: float,
           last_pitch: float, check_jump: bool, attitudes: np.ndarray) -> int:
    """Index into ``_REASONS``; fills ``attitudes`` (n, 2) with roll, pitch [rad] when 0."""
    n = orientations.shape[0]
    for i in range(n):
        for j in range(4):
            if not math.isfinite(orientations[i, j]):
                return 1
    for i in range(n):
        x, y, z, w = orientations[i, 0], orientations[i, 1], orientations[i, 2], orientations[i, 3]
        if not abs(math.sqrt(x * x + y * y + z * z + w * w) - 1.0) <= tolerance:    # an overflow is inf
            return 2
    roll_pitch_from_quaternions(orientations, attitudes)
    for i in range(n):
        if abs(attitudes[i, 0]) > limit_rad or abs(attitudes[i, 1]) > limit_rad:
            return 3
    if check_jump and max(abs(attitudes[0, 0] - last_roll), abs(attitudes[0, 1] - last_pitch)) > jump_rad:
        return 4
    return 0


def check_forecast(limits: InputLimits, orientations: np.ndarray,
                   last_attitude: np.ndarray | None) -> tuple[str | None, np.ndarray | None]:
    """(reason or None, (n, 2) roll/pitch [rad]) of a forecast's (n, 4) orientations (x, y, z, w).

    An empty forecast (the predictor's "none") passes with None attitudes. ``last_attitude``
    is the last IMU sample used, (roll, pitch) [rad]; None skips the jump check. The reasons
    are those of ``mpmpc_common.input_checks``, checked in its order.
    """
    if not len(orientations):
        return None, None
    # A fresh, writable copy: a decoder's read-only view would make numba compile another kernel at the
    # first forecast, mid-run.
    attitudes = np.empty((len(orientations), 2))
    last_roll, last_pitch = (0.0, 0.0) if last_attitude is None else (float(last_attitude[0]),
                                                                      float(last_attitude[1]))
    reason = _check(np.array(orientations, dtype=np.float64), limits.quaternion_tolerance,
                    limits.attitude_limit_rad, limits.attitude_jump_rad, last_roll, last_pitch,
                    last_attitude is not None, attitudes)
    return (None, attitudes) if reason == 0 else (_REASONS[reason], None)
