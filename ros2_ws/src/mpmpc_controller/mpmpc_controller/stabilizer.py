"""Stabiliser controller: inverse kinematics of the ship attitude plus six MPC loops.

Traditional MPC (paper IV.A, FIGURE 13): the reference over the whole horizon
is r(k), the legs that would hold the platform level for the attitude
measured now. MPMPC (paper IV.B, FIGURE 14, eq. 25-29): the AR forecast of the
next N_d + N_p attitudes is turned into leg trajectories R_p; the first N_d
samples cover the HDU delay and samples N_d+1 ... N_d+N_p are the reference.
Without a usable forecast, MPMPC falls back to the traditional reference.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

import numpy as np

from mpmpc_common.geometry import PlatformGeometry
from mpmpc_common.kinematics import stabilizing_form
from mpmpc_common.kinematics_kernel import stabilizing_legs
from mpmpc_common.linear_hdu import DiscreteHdu, hdu_from_params
from mpmpc_common.parameters import forecast_horizon
from mpmpc_controller.mpc import DelayAwareMpc

MODES = ('mpc', 'mpmpc')


@dataclass(frozen=True)
class ControlOutput:
    """One control step.

    Attributes
    ----------
    valve : (6,) ndarray
        Valve commands u(k).
    reference_m : (6, N_d + N_p) ndarray
        Leg-length trajectory for k+1 ... k+N_d+N_p [m] (r(k) repeated for
        traditional MPC), already limited to the stroke.
    used_forecast : bool
        False when MPMPC had no usable forecast and ran as traditional MPC.
    reference_limited : (6,) bool ndarray
        Legs whose reference (the N_p samples the MPC tracked) the stroke cut.
    """

    valve: np.ndarray
    reference_m: np.ndarray
    used_forecast: bool
    reference_limited: np.ndarray


class StabilizerController:
    """IK + ``DelayAwareMpc`` for the six legs, in traditional (``mpc``) or ``mpmpc`` mode.

    Parameters
    ----------
    geometry : PlatformGeometry
    model : DiscreteHdu
        HDU model; its delay is N_d.
    mode : {'mpc', 'mpmpc'}
    prediction_horizon, control_horizon : int
        N_p and N_c [samples].
    horizon : int
        Length of the forecast MPMPC takes and of the leg reference, N_d + N_p [samples]
        (:func:`mpmpc_common.parameters.forecast_horizon`).
    weight : float
    observer_poles : sequence of float
    valve_limit : float
    rotation_centre_depth_m : float
    constraints : {'none', 'clip', 'qp'}
        How the MPC meets its limits (see ``mpmpc_controller.mpc``); ``qp``
        bounds the predicted legs to the stroke and their speed to ``leg_speed_limit_mps``.
    leg_speed_limit_mps : float
        Leg-speed bound of ``qp`` [m/s].
    extension_gain_ratio : float
        Velocity gain of extension over retraction the controller assumes (1: eq. 10's one
        model for both directions); the commands are scaled by direction so that the model's
        mean gain holds both ways (:func:`valve_command`).
    """

    def __init__(self, geometry: PlatformGeometry, model: DiscreteHdu, mode: str, prediction_horizon: int,
                 control_horizon: int, horizon: int, weight: float, observer_poles, valve_limit: float,
                 rotation_centre_depth_m: float, constraints: str = 'clip', leg_speed_limit_mps: float = np.inf,
                 extension_gain_ratio: float = 1.0):
        if mode not in MODES:
            raise ValueError(f"controller.mode: {mode!r} is not one of {', '.join(MODES)}")
        self.geometry = geometry
        self.mode = mode
        self.delay_steps = model.delay_steps
        self.prediction_horizon = prediction_horizon
        self.horizon = horizon
        self.depth_m = rotation_centre_depth_m
        self._mm = model.MM_PER_M
        self._home = geometry.home_leg_length_m
        self._form = stabilizing_form(geometry, rotation_centre_depth_m)
        self._legs(np.zeros((1, 2)))     # loads (or compiles) the kernel now, not inside the first step
        stroke_mm = ((geometry.leg_min_m - self._home) * self._mm, (geometry.leg_max_m - self._home) * self._mm)
        self.direction_scale = direction_scales(extension_gain_ratio)
        # The MPC's input is the model's; its limit is the one whose scaled command stays in the valve's.
        self.mpc = DelayAwareMpc(model, prediction_horizon, control_horizon, weight, observer_poles,
                                 valve_limit / max(self.direction_scale), n_legs=6, constraints=constraints,
                                 stroke_mm=stroke_mm, speed_limit_mm_s=leg_speed_limit_mps * self._mm)

    @classmethod
    def from_params(cls, params: Mapping, mode: str | None = None) -> 'StabilizerController':
        """Controller of the parameter set; ``mode`` overrides ``controller.mode``."""
        return cls(PlatformGeometry.from_params(params), hdu_from_params(params),
                   mode or params['controller.mode'], params['controller.prediction_horizon'],
                   params['controller.control_horizon'], forecast_horizon(params), params['controller.du_weight'],
                   params['controller.observer_poles'], params['controller.valve_limit'],
                   params['ship.rotation_centre_depth_m'], params['controller.constraints'],
                   params['controller.leg_speed_limit_mps'], params['controller.model.extension_gain_ratio'])

    def reset(self, leg_lengths_m: np.ndarray) -> None:
        """Start with the legs at rest at ``leg_lengths_m`` (6,)."""
        self.mpc.reset((np.asarray(leg_lengths_m, dtype=float) - self._home) * self._mm)

    def hold(self, leg_lengths_m: np.ndarray) -> None:
        """A sample skipped (its command would be late): the loops advance with a zero increment.

        The plant held the last command over it; ``leg_lengths_m`` (6,) [m] is the latest measurement.
        """
        self.mpc.hold((np.asarray(leg_lengths_m, dtype=float) - self._home) * self._mm)

    def _legs(self, attitudes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(m, 2) roll/pitch [rad] -> (6, m) stroke-limited leg lengths [m] and (6, m) bool: where the
        stroke cut them."""
        legs = np.empty((6, len(attitudes)))
        cut = np.empty((6, len(attitudes)), dtype=np.bool_)
        stabilizing_legs(np.array(attitudes, dtype=float), self._form, self.geometry.leg_min_m,
                         self.geometry.leg_max_m, legs, cut)
        return legs, cut

    def uses(self, forecast: np.ndarray | None) -> bool:
        """Whether :meth:`step` would run on ``forecast``: MPMPC, and (N_d + N_p, 2) finite attitudes."""
        return (self.mode == 'mpmpc' and forecast is not None
                and forecast.shape == (self.horizon, 2) and bool(np.isfinite(forecast).all()))

    def step(self, leg_lengths_m: np.ndarray, measured_attitude: np.ndarray,
             forecast: np.ndarray | None) -> ControlOutput:
        """One 10 ms control step for all six legs.

        Parameters
        ----------
        leg_lengths_m : (6,) ndarray
            Measured leg lengths y(k) [m].
        measured_attitude : (2,) ndarray
            IMU roll and pitch at k [rad] (traditional MPC's r(k)).
        forecast : (N_d + N_p, 2) ndarray or None
            Predicted roll and pitch at k+1 ... k+N_d+N_p [rad]; None (or a
            non-finite one) makes MPMPC fall back to traditional MPC.

        Returns
        -------
        ControlOutput
        """
        use_forecast = self.uses(forecast)
        if use_forecast:
            trajectory, cut = self._legs(forecast)
            reference, cut = trajectory[:, self.delay_steps:], cut[:, self.delay_steps:]
        else:
            current, cut = self._legs(np.asarray(measured_attitude, dtype=float).reshape(1, 2))
            trajectory = np.repeat(current, self.horizon, axis=1)
            reference = trajectory[:, :self.prediction_horizon]
        y_mm = (np.asarray(leg_lengths_m, dtype=float) - self._home) * self._mm
        u = self.mpc.step(y_mm, (reference - self._home) * self._mm)
        return ControlOutput(valve_command(u, self.direction_scale), trajectory, use_forecast, cut.any(axis=1))


def direction_scales(extension_gain_ratio: float) -> tuple[float, float]:
    """Command scales (extension, retraction) that give a cylinder of ``extension_gain_ratio`` its mean gain.

    A valve-controlled differential cylinder extends faster than it retracts at the same
    opening (about sqrt(A1 / A2) under a light load); with gains K_ext = 2 r K / (1 + r) and
    K_ret = 2 K / (1 + r) about the mean K of a one-direction model such as eq. 10, scaling
    the command by (1 + r) / (2 r) when extending and (1 + r) / 2 when retracting makes both K.
    """
    r = float(extension_gain_ratio)
    return (1.0 + r) / (2.0 * r), (1.0 + r) / 2.0


def valve_command(model_input: np.ndarray, scales: tuple[float, float]) -> np.ndarray:
    """The valve command of the linear model's input (positive extends), scaled by direction."""
    return model_input * np.where(model_input > 0.0, scales[0], scales[1])
