"""Saturation: the samples in which a limit, not the controller, decided what a leg did.

Three kinds, counted per leg:

``valve_clipped``
    The valve command is at (or beyond) the controller's valve limit
    ``controller.valve_limit``, in the direction-scaled units the valve gets.
``reference_limited``
    The leg reference the MPC tracked was cut to the stroke: the inverse kinematics
    of the attitude it was given (the measured one for traditional MPC, the forecast
    samples N_d+1 ... N_d+N_p for MPMPC) asked for a leg outside
    [``platform.leg_min_m``, ``platform.leg_max_m``].
``end_stop``
    The measured leg is at or beyond an end of the stroke.

A run whose counts are not zero scored the limits as much as the controller. The
controller node counts its own steps (``/diagnostics``); :func:`run_saturation`
counts a recorded or simulated run from its per-sample log with the same tests, for the
``controllers.<mode>.saturation`` section of the JSON.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

import numpy as np
from numba import njit

from mpmpc_common.geometry import PlatformGeometry
from mpmpc_common.kinematics import stabilizing_leg_lengths
from mpmpc_controller.stabilizer import direction_scales

SATURATION_KINDS = ('valve_clipped', 'reference_limited', 'end_stop')

# A command the MPC clipped is the limit to roundoff (the QP's bound holds to its tolerance).
VALVE_TOLERANCE = 1e-6
# A leg on its stop: the linear plant clips to the stop exactly, the hydraulic one deflects past it.
END_STOP_TOLERANCE_M = 1e-9


@dataclass(frozen=True)
class SaturationLimits:
    """The bounds the three counts test against.

    Parameters
    ----------
    valve_limit : float
        Bound of the MPC's model input (``controller.valve_limit``) [valve input units].
    direction_scale : (float, float)
        Command scales for extension and retraction (``stabilizer.direction_scales``).
    leg_min_m, leg_max_m : float
        Stroke [m].
    """

    valve_limit: float
    direction_scale: tuple[float, float]
    leg_min_m: float
    leg_max_m: float

    @classmethod
    def from_params(cls, params: Mapping) -> 'SaturationLimits':
        return cls(params['controller.valve_limit'],
                   direction_scales(params['controller.model.extension_gain_ratio']),
                   params['platform.leg_min_m'], params['platform.leg_max_m'])

    def valve_clipped(self, valve: np.ndarray) -> np.ndarray:
        """(..., 6) valve commands -> (..., 6) bool: at the limit the controller clips to (NaN: False)."""
        valve = np.asarray(valve, dtype=float)
        ext, ret = self.direction_scale
        # The MPC bounds its model input by limit / max(scale); the valve gets it scaled by direction.
        model_input = np.abs(valve) / np.where(valve > 0.0, ext, ret)
        return model_input >= self.valve_limit / max(ext, ret) * (1.0 - VALVE_TOLERANCE)

    def outside_stroke(self, legs_m: np.ndarray) -> np.ndarray:
        """(..., m, 6) unlimited leg references [m] -> (..., 6) bool: any of the m outside the stroke."""
        legs_m = np.asarray(legs_m, dtype=float)
        return ((legs_m < self.leg_min_m) | (legs_m > self.leg_max_m)).any(axis=-2)

    def at_end_stop(self, legs_m: np.ndarray) -> np.ndarray:
        """(..., 6) measured legs [m] -> (..., 6) bool: on or beyond a stroke end (NaN: False)."""
        legs_m = np.asarray(legs_m, dtype=float)
        return ((legs_m <= self.leg_min_m + END_STOP_TOLERANCE_M)
                | (legs_m >= self.leg_max_m - END_STOP_TOLERANCE_M))


class SaturationCounter:
    """Per-leg counts of the three kinds, one :meth:`count` per control step."""

    def __init__(self, limits: SaturationLimits):
        self.limits = limits
        self._counts = np.zeros((len(SATURATION_KINDS), 6), dtype=np.int64)     # a row per kind
        self.counts = dict(zip(SATURATION_KINDS, self._counts))                 # views of the rows
        ext, ret = limits.direction_scale
        self._bounds = np.array([ext, ret, limits.valve_limit / max(ext, ret) * (1.0 - VALVE_TOLERANCE),
                                 limits.leg_min_m + END_STOP_TOLERANCE_M, limits.leg_max_m - END_STOP_TOLERANCE_M])
        self.count(np.zeros(6), np.zeros(6, dtype=bool), np.full(6, np.nan))   # the kernel loads now
        self._counts[:] = 0

    def count(self, valve: np.ndarray, reference_limited: np.ndarray, legs_m: np.ndarray) -> None:
        """One step: its valve commands (6,), which references were cut to the stroke (6,) bool, and
        the legs it measured (6,) [m]."""
        # Writable copies: one kernel type, the one loaded at construction.
        _count(np.array(valve, dtype=float), np.array(reference_limited, dtype=bool), np.array(legs_m, dtype=float),
               self._bounds, self._counts)

    def as_dict(self) -> dict[str, list[int]]:
        """Kind -> six per-leg sample counts (the shape of ``controllers.<mode>.saturation``)."""
        return {kind: [int(c) for c in counts] for kind, counts in self.counts.items()}

    def diagnostic_values(self) -> dict[str, str]:
        """``/diagnostics`` key values: per kind, the six counts separated by commas."""
        return {f'saturation_{kind}': ','.join(str(int(c)) for c in counts) for kind, counts in self.counts.items()}


@njit(cache=True)
def _count(valve: np.ndarray, reference_limited: np.ndarray, legs: np.ndarray, bounds: np.ndarray,
           counts: np.ndarray) -> None:
    """:meth:`SaturationCounter.count` into ``counts`` (3, 6): the tests of :class:`SaturationLimits`, leg by
    leg (their numpy form costs ~15 us a step in small-array calls, this ~1 us). ``bounds``: extension and
    retraction scales, the clipped model input, the end-stop lengths [m]."""
    ext, ret, clipped, low, high = bounds[0], bounds[1], bounds[2], bounds[3], bounds[4]
    for i in range(6):
        v = valve[i]
        counts[0, i] += abs(v) / (ext if v > 0.0 else ret) >= clipped      # NaN: False
        counts[1, i] += reference_limited[i]
        counts[2, i] += legs[i] <= low or legs[i] >= high


def saturation_flags(params: Mapping, measured: np.ndarray, forecast: np.ndarray, used_forecast: np.ndarray,
                     legs_m: np.ndarray, valve: np.ndarray) -> dict[str, np.ndarray]:
    """Per sample and leg, which kinds of saturation a run's step saw, from its per-sample log.

    Parameters
    ----------
    params : mapping
        Validated flat parameters of the run.
    measured : (n, 2) IMU roll, pitch [rad]
    forecast : (n, H, 2) forecast attitudes [rad] (NaN when none; H: ``parameters.forecast_horizon``)
    used_forecast : (n,) bool, whether MPMPC ran on the forecast of the sample
    legs_m : (n, 6) measured legs [m]
    valve : (n, 6) valve commands

    Returns
    -------
    dict
        Kind -> (n, 6) bool; samples a recording lost (NaN) are not saturated.
    """
    limits = SaturationLimits.from_params(params)
    geometry = PlatformGeometry.from_params(params)
    depth = params['ship.rotation_centre_depth_m']
    delays = params['controller.model.delay_steps'] + np.array(params['controller.legs.extra_delay_steps'])
    used = np.asarray(used_forecast, dtype=bool)
    # The reference each step tracked: r(k) of the measured attitude, or the forecast past each leg's delay.
    limited = limits.outside_stroke(
        stabilizing_leg_lengths(geometry, measured[:, 0], measured[:, 1], depth)[:, None, :])
    for delay in np.unique(delays):
        legs = delays == delay
        ahead = forecast[used, delay:delay + params['controller.prediction_horizon']]
        cut = limits.outside_stroke(stabilizing_leg_lengths(geometry, ahead[..., 0], ahead[..., 1], depth))
        limited[np.ix_(used, legs)] = cut[:, legs]
    return {'valve_clipped': limits.valve_clipped(valve), 'reference_limited': limited,
            'end_stop': limits.at_end_stop(legs_m)}


def run_saturation(params: Mapping, measured: np.ndarray, forecast: np.ndarray, used_forecast: np.ndarray,
                   legs_m: np.ndarray, valve: np.ndarray) -> dict[str, list[int]]:
    """Kind -> six per-leg sample counts of a whole run (the arguments of :func:`saturation_flags`)."""
    flags = saturation_flags(params, measured, forecast, used_forecast, legs_m, valve)
    return {kind: [int(c) for c in flags[kind].sum(axis=0)] for kind in SATURATION_KINDS}


def saturated(counts: Mapping[str, list[int]]) -> bool:
    """Whether any leg saturated in any way."""
    return any(any(c) for c in counts.values())
