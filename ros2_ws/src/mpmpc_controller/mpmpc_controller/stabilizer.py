"""Stabiliser controller: inverse kinematics of the ship attitude plus six MPC loops.

Traditional MPC (paper IV.A, FIGURE 13): the reference over the whole horizon
is r(k), the legs that would hold the platform level for the attitude
measured now. MPMPC (paper IV.B, FIGURE 14, eq. 25-29): the AR forecast of the
next N_d + N_p attitudes is turned into leg trajectories R_p; the first N_d
samples cover the HDU delay and samples N_d+1 ... N_d+N_p are the reference.
Without a usable forecast, MPMPC falls back to the traditional reference.

Per leg (``mpmpc_controller.leg_models``): a leg i with its own delay N_d + e_i
(``controller.legs.extra_delay_steps``) tracks samples N_d+e_i+1 ... N_d+e_i+N_p
of a forecast of N_d + max(e) + N_p; the legs of one delay share one vectorised
MPC. Its command is divided by its gain scales, compensated for its valve's
overlap and, with ``controller.adaptation.enabled``, its gains are estimated online and a ring of the
loop above the model's band raises the MPC's input weight (``mpmpc_controller.ringing``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping

import numpy as np
from numba import njit

from mpmpc_common.geometry import PlatformGeometry
from mpmpc_common.kinematics import stabilizing_form
from mpmpc_common.kinematics_kernel import stabilizing_legs
from mpmpc_common.linear_hdu import DiscreteHdu, hdu_from_params
from mpmpc_common.parameters import forecast_horizon
from mpmpc_controller.leg_models import (
    DEADBAND_BAND,
    FULL_OPENING,
    GainAdaptation,
    is_neutral,
    leg_commands,
    model_input_limit,
    model_inputs,
)
from mpmpc_controller.mpc import DelayAwareMpc
from mpmpc_controller.ringing import WEIGHT_FACTORS, RingingMonitor

MODES = ('mpc', 'mpmpc')


@dataclass(frozen=True)
class ControlOutput:
    """One control step.

    Attributes
    ----------
    valve : (6,) ndarray
        Valve commands u(k).
    reference_m : (6, H) ndarray
        Leg-length trajectory for k+1 ... k+H, H = N_d + max(e) + N_p [m] (r(k) repeated for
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
        Length of the forecast MPMPC takes and of the leg reference, N_d + max(e) + N_p [samples]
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
    extension_gain_scale, retraction_gain_scale : (6,) sequence of float
        Each leg's velocity gain per direction relative to the model's; its command is divided by it.
    extra_delay_steps : (6,) sequence of int
        e_i: each leg's delay is N_d + e_i; the legs of one delay share one ``DelayAwareMpc``.
    overlap : (6,) sequence of float
        Each leg's valve overlap as a fraction of the full opening, compensated in the command
        (:func:`mpmpc_controller.leg_models.deadband_inverse`).
    adaptation : (forgetting, (low, high)) or None
        Online RLS of each leg's gain corrections (:class:`mpmpc_controller.leg_models.GainAdaptation`),
        frozen while the loop rings above the model's band, and the ringing guard
        (:class:`mpmpc_controller.ringing.RingingMonitor`: the weight times ``WEIGHT_FACTORS`` rung by rung);
        None: the gains and the weight are fixed.
    """

    def __init__(self, geometry: PlatformGeometry, model: DiscreteHdu, mode: str, prediction_horizon: int,
                 control_horizon: int, horizon: int, weight: float, observer_poles, valve_limit: float,
                 rotation_centre_depth_m: float, constraints: str = 'clip', leg_speed_limit_mps: float = np.inf,
                 extension_gain_ratio: float = 1.0, extension_gain_scale=(1.0,) * 6,
                 retraction_gain_scale=(1.0,) * 6, extra_delay_steps=(0,) * 6, overlap=(0.0,) * 6,
                 adaptation: tuple[float, tuple[float, float]] | None = None):
        if mode not in MODES:
            raise ValueError(f"controller.mode: {mode!r} is not one of {', '.join(MODES)}")
        extra = np.array(extra_delay_steps, dtype=np.int64)
        if extra.shape != (6,) or extra.min() < 0 or horizon < model.delay_steps + extra.max() + prediction_horizon:
            raise ValueError(f'extra_delay_steps {extra_delay_steps}: six whole samples >= 0 whose largest, '
                             f'with N_d + N_p, fits the horizon {horizon}')
        self.geometry = geometry
        self.mode = mode
        self.delay_steps = model.delay_steps
        self.prediction_horizon = prediction_horizon
        self.horizon = horizon
        self.depth_m = rotation_centre_depth_m
        self._mm = model.MM_PER_M
        self._home = geometry.home_leg_length_m
        self._form = stabilizing_form(geometry, rotation_centre_depth_m)
        self._stroke = (geometry.leg_min_m, geometry.leg_max_m)
        stroke_mm = ((geometry.leg_min_m - self._home) * self._mm, (geometry.leg_max_m - self._home) * self._mm)
        self.direction_scale = direction_scales(extension_gain_ratio)
        self.leg_delays = model.delay_steps + extra             # N_d + e_i: each leg's first tracked sample
        self.valve_limit = float(valve_limit)
        self._gain_e = np.array(extension_gain_scale, dtype=float)
        self._gain_r = np.array(retraction_gain_scale, dtype=float)
        self._overlap_units = np.array(overlap, dtype=float) * FULL_OPENING
        # Neutral legs and no adaptation: today's command path, bit for bit.
        self._per_leg = adaptation is not None or not is_neutral(self._gain_e, self._gain_r, self._overlap_units)
        # The MPC's input is the model's; its limit is the one whose scaled command stays in the valve's.
        self.groups: list[tuple[np.ndarray, DelayAwareMpc]] = []
        ladder = () if adaptation is None else tuple(weight * f for f in WEIGHT_FACTORS[1:])
        for delay in sorted(set(self.leg_delays.tolist())):
            legs = np.flatnonzero(self.leg_delays == delay)
            limit = model_input_limit(valve_limit, self.direction_scale, self._gain_e[legs], self._gain_r[legs],
                                      self._overlap_units[legs])
            self.groups.append((legs, DelayAwareMpc(model, prediction_horizon, control_horizon, weight,
                                                    observer_poles, limit, n_legs=legs.size,
                                                    model_delay_steps=int(delay), constraints=constraints,
                                                    stroke_mm=stroke_mm,
                                                    speed_limit_mm_s=leg_speed_limit_mps * self._mm,
                                                    weight_ladder=ladder)))
        self._all_legs = len(self.groups) == 1
        self.adaptation = None if adaptation is None else GainAdaptation(
            model, self.leg_delays, self._gain_e, self._gain_r, adaptation[0], adaptation[1])
        self.ringing = None if adaptation is None else RingingMonitor(model, 6, len(ladder) + 1)
        self._valve, self._delivered = np.empty(6), np.empty(6)
        self._sent: np.ndarray | None = None        # the valve commands the loops believe applied last (6,)
        self.followed_samples = 0                   # samples whose applied commands were not those believed
        self._no_forecast = np.empty((0, 2))
        # Loads (or compiles) the kernels now, not inside the first step.
        self._inputs(np.zeros((horizon, 2)), np.zeros(2), np.full(6, self._home))
        valve_command(np.zeros(6), self.direction_scale)
        if self._per_leg:
            self._leg_commands(np.zeros(6))

    @classmethod
    def from_params(cls, params: Mapping, mode: str | None = None) -> 'StabilizerController':
        """Controller of the parameter set; ``mode`` overrides ``controller.mode``."""
        adaptation = None
        if params['controller.adaptation.enabled']:
            adaptation = params['controller.adaptation.forgetting'], tuple(params['controller.adaptation.gain_bounds'])
        return cls(PlatformGeometry.from_params(params), hdu_from_params(params),
                   mode or params['controller.mode'], params['controller.prediction_horizon'],
                   params['controller.control_horizon'], forecast_horizon(params), params['controller.du_weight'],
                   params['controller.observer_poles'], params['controller.valve_limit'],
                   params['ship.rotation_centre_depth_m'], params['controller.constraints'],
                   params['controller.leg_speed_limit_mps'], params['controller.model.extension_gain_ratio'],
                   params['controller.legs.extension_gain_scale'], params['controller.legs.retraction_gain_scale'],
                   params['controller.legs.extra_delay_steps'], params['controller.legs.overlap'], adaptation)

    @property
    def mpc(self) -> DelayAwareMpc:
        """The one MPC of all six legs (they share a delay); with several delays, see :attr:`groups`."""
        if not self._all_legs:
            raise AttributeError('the legs have several delays: one MPC per delay, in groups')
        return self.groups[0][1]

    @property
    def gain_scales(self) -> tuple[np.ndarray, np.ndarray]:
        """Each leg's extension and retraction gain scale in use (6,), (6,) [-] (the adapted ones if adapting)."""
        if self.adaptation is not None:
            return self.adaptation.extension_gain, self.adaptation.retraction_gain
        return self._gain_e.copy(), self._gain_r.copy()

    def reset(self, leg_lengths_m: np.ndarray) -> None:
        """Start with the legs at rest at ``leg_lengths_m`` (6,)."""
        y_mm = (np.asarray(leg_lengths_m, dtype=float) - self._home) * self._mm
        if self._all_legs:
            self.groups[0][1].reset(y_mm)
        else:
            for legs, mpc in self.groups:
                mpc.reset(y_mm[legs])
        if self.adaptation is not None:
            self.adaptation.reset(y_mm)
            self.ringing.reset(y_mm)
        self._sent = None                           # the holding input: no command sent

    def follow(self, applied: np.ndarray | None) -> None:
        """The valve commands (6,) the plant applied over the last sample (its leg state's efforts; None:
        not told). Where one is not the command the loops believe applied (the last sent or held: the
        plant held or closed its valves, took another controller's command, or its guard changed it),
        that leg's model restarts from its model input (:meth:`DelayAwareMpc.follow`) and ramps.
        """
        if applied is None:
            return
        applied = np.asarray(applied, dtype=float)
        differs = np.ones(6, dtype=bool) if self._sent is None else applied != self._sent
        if not differs.any():
            return
        self.followed_samples += 1
        gain_e, gain_r = self.gain_scales
        overlap = self._overlap_units if self._per_leg else np.zeros(6)
        u, delivered = model_inputs(applied, self.direction_scale[0], self.direction_scale[1], gain_e, gain_r,
                                    overlap, DEADBAND_BAND)
        for legs, mpc in self.groups:
            if differs[legs].any():
                mpc.follow(u[legs], differs[legs])
        if self.adaptation is not None:
            self.adaptation.replace_last(delivered, differs)
        self._sent = applied.copy()

    def hold(self, leg_lengths_m: np.ndarray) -> None:
        """A sample skipped (its command would be late): the loops advance with a zero increment.

        The plant held the last command over it; ``leg_lengths_m`` (6,) [m] is the latest measurement.
        """
        y_mm = (np.asarray(leg_lengths_m, dtype=float) - self._home) * self._mm
        if self._all_legs:
            self.groups[0][1].hold(y_mm)
        else:
            for legs, mpc in self.groups:
                mpc.hold(y_mm[legs])
        if self.adaptation is not None:             # the valves held their command: the models see it again
            self.adaptation.update(y_mm, learn=False)
            self.adaptation.push(self.adaptation.last_input())

    def _leg_commands(self, u: np.ndarray) -> np.ndarray:
        """The valve commands of the model inputs ``u`` (6,) with each leg's gains and overlap."""
        gain_e, gain_r = self.gain_scales
        leg_commands(np.array(u, dtype=float), self.direction_scale[0], self.direction_scale[1], gain_e, gain_r,
                     self._overlap_units, DEADBAND_BAND, self.valve_limit, self._valve, self._delivered)
        return self._valve.copy()

    def _inputs(self, forecast: np.ndarray, measured_attitude: np.ndarray,
                leg_lengths_m: np.ndarray) -> tuple[bool, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The MPC's inputs of a step: (on the forecast, the leg trajectory (6, N_d + N_p) [m], its N_p
        reference samples (6, N_p) and the measured legs (6,) in the model's mm, which references the
        stroke cut (6,) bool)."""
        trajectory, reference_mm = np.empty((6, self.horizon)), np.empty((6, self.prediction_horizon))
        y_mm, limited = np.empty(6), np.empty(6, dtype=np.bool_)
        # Writable C copies: one kernel type, the one loaded at construction.
        on_forecast = _step_inputs(np.array(forecast, dtype=float, order='C'),
                                   np.array(measured_attitude, dtype=float, order='C'),
                                   np.array(leg_lengths_m, dtype=float, order='C'), self._form, *self._stroke,
                                   self._home, self._mm, self.leg_delays, trajectory, reference_mm, y_mm, limited)
        return on_forecast, trajectory, reference_mm, y_mm, limited

    def _takes(self, forecast: np.ndarray | None) -> bool:
        """MPMPC, and a forecast of (H, 2) attitudes (finite or not)."""
        return self.mode == 'mpmpc' and forecast is not None and np.shape(forecast) == (self.horizon, 2)

    def uses(self, forecast: np.ndarray | None) -> bool:
        """Whether :meth:`step` would run on ``forecast``: MPMPC, and (H, 2) finite attitudes."""
        return self._takes(forecast) and bool(np.isfinite(forecast).all())

    def step(self, leg_lengths_m: np.ndarray, measured_attitude: np.ndarray,
             forecast: np.ndarray | None) -> ControlOutput:
        """One 10 ms control step for all six legs.

        Parameters
        ----------
        leg_lengths_m : (6,) ndarray
            Measured leg lengths y(k) [m].
        measured_attitude : (2,) ndarray
            IMU roll and pitch at k [rad] (traditional MPC's r(k)).
        forecast : (H, 2) ndarray or None
            Predicted roll and pitch at k+1 ... k+H, H = N_d + max(e) + N_p [rad]; None (or a
            non-finite one) makes MPMPC fall back to traditional MPC.

        Returns
        -------
        ControlOutput
        """
        # The kernel tests finiteness itself: uses()'s numpy test would cost as much as the kernel.
        on_forecast, trajectory, reference_mm, y_mm, limited = self._inputs(
            forecast if self._takes(forecast) else self._no_forecast, measured_attitude, leg_lengths_m)
        if self.ringing is not None and self.ringing.update(y_mm):      # the next weight from this sample on
            for _, mpc in self.groups:
                mpc.set_weight_level(self.ringing.level)
        if self._all_legs:
            u = self.groups[0][1].step(y_mm, reference_mm)
        else:
            u = np.empty(6)
            for legs, mpc in self.groups:
                u[legs] = mpc.step(y_mm[legs], reference_mm[legs])
        if not self._per_leg:
            valve = valve_command(u, self.direction_scale)
            self._sent = valve.copy()
            return ControlOutput(valve, trajectory, on_forecast, limited)
        if self.adaptation is not None:             # the gains of sample k from the legs measured at k
            self.adaptation.update(y_mm, learn=not self.ringing.ringing)      # a ring is no gain to learn
        valve = self._leg_commands(u)
        if self.adaptation is not None:
            self.adaptation.push(self._delivered)
        self._sent = valve.copy()
        return ControlOutput(valve, trajectory, on_forecast, limited)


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
    out = np.empty(len(model_input))
    _scale_by_direction(np.array(model_input, dtype=float), scales[0], scales[1], out)
    return out


@njit(cache=True)
def _scale_by_direction(u: np.ndarray, extension: float, retraction: float, out: np.ndarray) -> None:
    for i in range(u.size):
        out[i] = u[i] * (extension if u[i] > 0.0 else retraction)


@njit(cache=True)
def _step_inputs(forecast: np.ndarray, measured: np.ndarray, legs_m: np.ndarray, form: np.ndarray, leg_min_m: float,
                 leg_max_m: float, home_m: float, mm_per_m: float, delays: np.ndarray, trajectory: np.ndarray,
                 reference_mm: np.ndarray, y_mm: np.ndarray, limited: np.ndarray) -> bool:
    """:meth:`StabilizerController._inputs` into the arrays given; True if on the forecast.

    A ``forecast`` (H, 2) all finite gives the trajectory, whose samples d_i+1 .. d_i+N_p are leg i's
    reference (``delays`` (6,) int: d_i = N_d + e_i); otherwise (none: (0, 2)) the legs of the ``measured``
    attitude (2,) are the whole trajectory. One kernel for what cost a dozen small numpy calls (~25 us a step).
    """
    on_forecast = forecast.shape[0] == trajectory.shape[1]
    for k in range(forecast.shape[0]):
        on_forecast &= math.isfinite(forecast[k, 0]) and math.isfinite(forecast[k, 1])
    horizon = trajectory.shape[1]
    cut = np.empty((6, horizon), dtype=np.bool_)
    if on_forecast:
        stabilizing_legs(forecast, form, leg_min_m, leg_max_m, trajectory, cut)
    else:
        stabilizing_legs(measured.reshape(1, 2), form, leg_min_m, leg_max_m, trajectory[:, :1], cut[:, :1])
        for j in range(1, horizon):
            trajectory[:, j] = trajectory[:, 0]
            cut[:, j] = cut[:, 0]
    for i in range(6):
        first = delays[i] if on_forecast else 0
        limited[i] = False
        for j in range(reference_mm.shape[1]):
            reference_mm[i, j] = (trajectory[i, first + j] - home_m) * mm_per_m
            limited[i] |= cut[i, first + j]
        y_mm[i] = (legs_m[i] - home_m) * mm_per_m
    return on_forecast
