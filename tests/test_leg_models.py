"""Per-leg models of the controller: gain scales, extra delays, deadband compensation, online adaptation.

The plant here is eq. 10 itself (``mpmpc_common.linear_hdu``) per leg, with the leg's own delay, direction
gains relative to the controller's model and an ideal valve deadband: the world the per-leg corrections
claim to invert, so that the invariants (a corrected leg *is* a nominal loop) hold to roundoff.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from mpmpc_common.geometry import PlatformGeometry
from mpmpc_common.kinematics import stabilizing_leg_lengths
from mpmpc_common.linear_hdu import hdu_from_params
from mpmpc_common.parameters import ParameterError, forecast_horizon, load_parameters
from mpmpc_controller.leg_models import (
    DEADBAND_BAND,
    FULL_OPENING,
    deadband,
    deadband_inverse,
)
from mpmpc_controller.mpc import DelayAwareMpc
from mpmpc_controller.stabilizer import StabilizerController, direction_scales, valve_command

DT = 0.01


class LinearLegs:
    """Six eq. 10 legs: leg i gets D_i(u_v) / s_dir * g_dir,i after d_i samples (the controller's model when
    g = 1, o = 0 and d_i = N_d). Lengths [m], optionally rounded to ``resolution_m``."""

    def __init__(self, params, delays, gain_e=(1.0,) * 6, gain_r=(1.0,) * 6, overlap=(0.0,) * 6,
                 resolution_m=0.0):
        self.model = hdu_from_params(params)
        self.home = params['platform.home_leg_length_m']
        self.scales = direction_scales(params['controller.model.extension_gain_ratio'])
        self.delays = list(delays)
        self.gain_e, self.gain_r = np.array(gain_e, dtype=float), np.array(gain_r, dtype=float)
        self.overlap_units = np.array(overlap) * FULL_OPENING
        self.resolution_m = resolution_m
        self.x = np.zeros((6, 3))
        self.pending = [[0.0] * d for d in self.delays]

    @property
    def lengths_m(self) -> np.ndarray:
        legs = self.home + self.x[:, 0] / 1000.0
        if self.resolution_m:
            legs = np.round(legs / self.resolution_m) * self.resolution_m
        return legs

    def step(self, valve: np.ndarray) -> np.ndarray:
        for i in range(6):
            v = deadband(float(valve[i]), float(self.overlap_units[i]))
            m = v / self.scales[0] * self.gain_e[i] if v > 0.0 else v / self.scales[1] * self.gain_r[i]
            if self.delays[i]:
                self.pending[i].append(m)
                m = self.pending[i].pop(0)
            self.x[i] = self.model.A @ self.x[i] + self.model.B * m
        return self.lengths_m


def sea_attitude(n: int, seed: int, extra: int = 40) -> np.ndarray:
    """(n + extra, 2) roll, pitch [rad]: 12 harmonics each, 0.5-1.6 rad/s, seeded phases, ~1.5 / 1.0 deg rms."""
    rng = np.random.default_rng(seed)
    t = np.arange(n + extra) * DT
    out = np.empty((t.size, 2))
    for c, rms_deg in enumerate((1.5, 1.0)):
        omega = np.linspace(0.5, 1.6, 12)
        phase = rng.uniform(0.0, 2.0 * math.pi, omega.size)
        out[:, c] = math.radians(rms_deg) * math.sqrt(2.0 / omega.size) * np.sin(np.outer(t, omega) + phase).sum(1)
    return out


def closed_loop(params, plant: LinearLegs, n: int, seed: int = 0, on_step=None):
    """MPMPC on the exact future attitudes; returns the leg errors (n, 6) [mm], the valve commands
    (n, 6), the measured legs (n, 6) [m] and the controller."""
    controller = StabilizerController.from_params(params, 'mpmpc')
    geometry = PlatformGeometry.from_params(params)
    depth = params['ship.rotation_centre_depth_m']
    attitude = sea_attitude(n, seed, forecast_horizon(params) + 1)
    reference = stabilizing_leg_lengths(geometry, attitude[:, 0], attitude[:, 1], depth)
    plant.x[:, 0] = (reference[0] - plant.home) * 1000.0
    legs = plant.lengths_m
    controller.reset(legs)
    errors, valves, measured = np.empty((n, 6)), np.empty((n, 6)), np.empty((n, 6))
    horizon = controller.horizon
    for k in range(n):
        out = controller.step(legs, attitude[k], attitude[k + 1:k + 1 + horizon])
        errors[k] = (legs - reference[k]) * 1000.0
        valves[k], measured[k] = out.valve, legs
        legs = plant.step(out.valve)
        if on_step is not None:
            on_step(k, controller, plant)
    return errors, valves, measured, controller


def with_(**overrides):
    return load_parameters(overrides={name.replace('__', '.'): value for name, value in overrides.items()})


NOMINAL_DELAY = 6


# --- parameters -----------------------------------------------------------------------------------------

def test_the_per_leg_parameters_are_checked(params):
    assert params['controller.legs.extra_delay_steps'] == [0] * 6
    assert forecast_horizon(with_(controller__legs__extra_delay_steps=[0, 0, 2, 0, 1, 0])) == 6 + 2 + 10
    for name, value, message in (
            ('controller.legs.extra_delay_steps', [0, 0, 0, 0, 0, 1.5], 'not an integer'),
            ('controller.legs.extra_delay_steps', [0, 0, 0, 0, 0, 21], 'out of range'),
            ('controller.legs.extra_delay_steps', [0] * 5, 'has 5 elements'),
            ('controller.legs.extension_gain_scale', [1.0] * 5 + [0.0], 'out of range'),
            ('controller.legs.overlap', [0.0] * 5 + [-0.01], 'out of range'),
            ('controller.adaptation.gain_bounds', [1.1, 2.0], 'does not contain 1'),
            ('controller.adaptation.forgetting', 1.01, 'out of range')):
        with pytest.raises(ParameterError, match=message) as raised:
            load_parameters(overrides={name: value})
        assert name in str(raised.value)
    # The forecast must leave two rows to the reuse of a late one: the extra delay counts.
    assert forecast_horizon(with_(controller__legs__extra_delay_steps=[0, 0, 0, 0, 0, 3],
                                  controller__forecast_reuse_samples=17)) == 19


# --- neutral values: today's controller ------------------------------------------------------------------

def todays_commands(params, legs_m, forecasts):
    """The controller before per-leg models, assembled by hand: IK of forecast rows N_d+1 .. N_d+N_p, one
    DelayAwareMpc of six legs bounded by valve_limit / max(s), commands scaled by direction."""
    model = hdu_from_params(params)
    geometry = PlatformGeometry.from_params(params)
    depth, n_p = params['ship.rotation_centre_depth_m'], params['controller.prediction_horizon']
    scales = direction_scales(params['controller.model.extension_gain_ratio'])
    home, lo, hi = geometry.home_leg_length_m, geometry.leg_min_m, geometry.leg_max_m
    mpc = DelayAwareMpc(model, n_p, params['controller.control_horizon'], params['controller.du_weight'],
                        params['controller.observer_poles'], params['controller.valve_limit'] / max(scales),
                        constraints=params['controller.constraints'], stroke_mm=((lo - home) * 1e3, (hi - home) * 1e3),
                        speed_limit_mm_s=params['controller.leg_speed_limit_mps'] * 1e3)
    mpc.reset((legs_m[0] - home) * 1e3)
    out = []
    for k in range(len(legs_m)):
        ahead = forecasts[k][model.delay_steps:model.delay_steps + n_p]
        ref = np.clip(stabilizing_leg_lengths(geometry, ahead[:, 0], ahead[:, 1], depth), lo, hi).T
        out.append(valve_command(mpc.step((legs_m[k] - home) * 1e3, (ref - home) * 1e3), scales))
    return np.array(out)


def test_neutral_legs_command_as_today_and_the_per_leg_path_is_neutral_too(params):
    n = 400
    _, valves, measured, controller = closed_loop(params, LinearLegs(params, [NOMINAL_DELAY] * 6), n, seed=3)
    assert len(controller.groups) == 1 and controller.horizon == 16
    attitude = sea_attitude(n, 3, controller.horizon + 1)
    forecasts = [attitude[k + 1:k + 1 + controller.horizon] for k in range(n)]
    # To the IK's roundoff (numpy here, the controller's kernel there: 1e-12 m).
    np.testing.assert_allclose(todays_commands(params, measured, forecasts), valves, rtol=0, atol=1e-7)
    # Adaptation held at 1 (bounds [1, 1]) runs the per-leg command path with neutral values: the same bits.
    held = with_(controller__adaptation__enabled=True, controller__adaptation__gain_bounds=[1.0, 1.0])
    _, valves_held, _, controller = closed_loop(held, LinearLegs(params, [NOMINAL_DELAY] * 6), n, seed=3)
    assert controller.adaptation is not None
    np.testing.assert_array_equal(valves_held, valves)


# --- per-leg delays and gains --------------------------------------------------------------------------

def test_a_leg_with_its_own_delay_is_the_loop_of_a_controller_with_that_delay(params):
    """Leg 3 one sample late (extra 1): the legs of N_d keep the commands of the all-N_d controller, leg 3
    gets those of a controller whose common delay is N_d + 1 (both on its rows N_d+2 .. N_d+1+N_p), and
    it tracks as well as the others (told nothing, it tracks worse)."""
    n = 2000
    late = [NOMINAL_DELAY] * 3 + [NOMINAL_DELAY + 1] + [NOMINAL_DELAY] * 2
    told = with_(controller__legs__extra_delay_steps=[0, 0, 0, 1, 0, 0])
    errors, valves, _, controller = closed_loop(told, LinearLegs(told, late), n)
    assert controller.horizon == 17 and [g[0].tolist() for g in controller.groups] == [[0, 1, 2, 4, 5], [3]]
    _, nominal_valves, _, _ = closed_loop(params, LinearLegs(params, [NOMINAL_DELAY] * 6), n)
    common = [0, 1, 2, 4, 5]
    np.testing.assert_allclose(valves[:, common], nominal_valves[:, common], rtol=0, atol=1e-9)
    all_late = with_(controller__model__delay_steps=NOMINAL_DELAY + 1)
    _, late_valves, _, _ = closed_loop(all_late, LinearLegs(all_late, [NOMINAL_DELAY + 1] * 6), n)
    np.testing.assert_allclose(valves[:, 3], late_valves[:, 3], rtol=0, atol=1e-9)
    worst = np.abs(errors[500:]).max(axis=0)
    assert worst[3] <= 1.1 * worst[common].max()
    untold, _, _, _ = closed_loop(params, LinearLegs(params, late), n)
    assert np.abs(untold[500:, 3]).max() > 1.3 * worst[3]


def test_hold_and_reset_reach_every_group(params):
    told = with_(controller__legs__extra_delay_steps=[0, 2, 0, 1, 0, 0])
    controller = StabilizerController.from_params(told, 'mpmpc')
    assert len(controller.groups) == 3
    legs = np.full(6, told['platform.home_leg_length_m'] + 0.01)
    controller.reset(legs)
    for _, mpc in controller.groups:
        np.testing.assert_allclose(mpc._xhat[:, 3], 10.0)
    before = [mpc._du_line.copy() for _, mpc in controller.groups]
    controller.step(legs, np.array([0.02, 0.0]), None)
    controller.hold(legs)
    for (_, mpc), line in zip(controller.groups, before):
        assert mpc._du_line.shape == line.shape and mpc._du_line[:, -1].tolist() == [0.0] * mpc.n_legs
    with pytest.raises(AttributeError):
        _ = controller.mpc


def test_a_weaker_leg_told_its_gain_is_a_nominal_loop(params):
    """Plant gain 0.8 (extension) and 0.6 (retraction) on leg 2, told: leg 2's motion is the nominal one (the
    command divided by the gain undoes it); told nothing, it tracks an order of magnitude worse."""
    n = 2000
    gain_e, gain_r = [1.0, 1.0, 0.8, 1.0, 1.0, 1.0], [1.0, 1.0, 0.6, 1.0, 1.0, 1.0]
    told = with_(controller__legs__extension_gain_scale=gain_e, controller__legs__retraction_gain_scale=gain_r)
    errors, valves, _, _ = closed_loop(told, LinearLegs(told, [NOMINAL_DELAY] * 6, gain_e, gain_r), n)
    nominal, nominal_valves, _, _ = closed_loop(params, LinearLegs(params, [NOMINAL_DELAY] * 6), n)
    np.testing.assert_allclose(errors, nominal, rtol=0, atol=1e-9)
    ext = nominal_valves[:, 2] > 0
    np.testing.assert_allclose(valves[ext, 2], nominal_valves[ext, 2] / 0.8, rtol=1e-9)
    np.testing.assert_allclose(valves[~ext, 2], nominal_valves[~ext, 2] / 0.6, rtol=1e-9)
    untold, _, _, _ = closed_loop(params, LinearLegs(params, [NOMINAL_DELAY] * 6, gain_e, gain_r), n)
    assert np.abs(untold[500:, 2]).max() > 10.0 * np.abs(nominal[500:, 2]).max()


# --- deadband compensation ------------------------------------------------------------------------------

def test_the_deadband_inverse_gives_back_the_command_outside_its_band_and_is_continuous():
    o = 0.02 * FULL_OPENING
    w = DEADBAND_BAND
    for u in (w, -w, 0.3, -0.3, 1.7, -9.0, 2 * w):
        assert deadband(deadband_inverse(u, o, w), o) == pytest.approx(u, rel=0, abs=1e-15)
    inside = np.linspace(-w, w, 201)
    out = np.array([deadband_inverse(u, o, w) for u in inside])
    np.testing.assert_allclose(out, inside * (1.0 + o / w), rtol=1e-15)
    assert np.all(np.diff(out) > 0) and deadband_inverse(0.0, o, w) == 0.0
    # Continuous at the band's edge, odd, and the identity without overlap.
    assert deadband_inverse(w * (1 - 1e-12), o, w) == pytest.approx(deadband_inverse(w, o, w), abs=1e-9)
    assert deadband_inverse(-0.7, o, w) == -deadband_inverse(0.7, o, w)
    assert all(deadband_inverse(u, 0.0, w) == u for u in (-0.3, -1e-4, 0.0, 2e-3, 5.0))
    # Inside the band a residual deadband o U w / (w + o U) remains.
    residual = o * w / (w + o)
    assert deadband(deadband_inverse(0.999 * residual, o, w), o) == 0.0
    assert deadband(deadband_inverse(1.001 * residual, o, w), o) > 0.0


def test_overlap_compensation_recovers_the_zero_lap_tracking(params):
    """2 % overlap on every valve of the linear plant: uncompensated the legs lag by ~2 mm; compensated
    within a few hundredths of a millimetre of the zero-lap loop."""
    n = 2000
    overlap = [0.02] * 6
    nominal, _, _, _ = closed_loop(params, LinearLegs(params, [NOMINAL_DELAY] * 6), n)
    plain, _, _, _ = closed_loop(params, LinearLegs(params, [NOMINAL_DELAY] * 6, overlap=overlap), n)
    told = with_(controller__legs__overlap=overlap)
    compensated, valves, _, _ = closed_loop(told, LinearLegs(told, [NOMINAL_DELAY] * 6, overlap=overlap), n)
    worst = [np.abs(e[500:]).max() for e in (nominal, plain, compensated)]
    assert worst[1] > 1.0 and worst[2] < 0.05 and worst[2] < worst[1] / 20
    assert np.abs(valves).max() <= told['controller.valve_limit']


# --- online adaptation ----------------------------------------------------------------------------------

def test_rls_finds_the_direction_gains_in_closed_loop_and_follows_a_step(params):
    """Every leg 0.7 x the model's gain extending, 1.2 x retracting, legs read to 0.01 mm: after 60 s of sea the
    estimates are within 2 %, inside their bounds, and the legs track better than with the fixed gains; the
    gains then step to 1.1 / 0.9 and 40 s later (8 forgetting memories) the estimates have followed."""
    adapting = with_(controller__adaptation__enabled=True)
    n_first, n = 6000, 10000
    plant = LinearLegs(adapting, [NOMINAL_DELAY] * 6, [0.7] * 6, [1.2] * 6, resolution_m=1e-5)
    history = np.empty((n, 6, 2))

    def watch(k, controller, plant):
        history[k] = controller.adaptation.theta
        if k == n_first - 1:
            plant.gain_e[:], plant.gain_r[:] = 1.1, 0.9
    errors, _, _, controller = closed_loop(adapting, plant, n, on_step=watch)
    low, high = adapting['controller.adaptation.gain_bounds']
    assert history.min() >= low and history.max() <= high
    np.testing.assert_allclose(history[n_first - 1, :, 0], 0.7, rtol=0.02)
    np.testing.assert_allclose(history[n_first - 1, :, 1], 1.2, rtol=0.02)
    np.testing.assert_allclose(history[-1, :, 0], 1.1, rtol=0.03)
    np.testing.assert_allclose(history[-1, :, 1], 0.9, rtol=0.03)
    extension, retraction = controller.gain_scales
    np.testing.assert_array_equal(extension, history[-1, :, 0])
    fixed_plant = LinearLegs(params, [NOMINAL_DELAY] * 6, [0.7] * 6, [1.2] * 6, resolution_m=1e-5)
    fixed, _, _, _ = closed_loop(params, fixed_plant, n_first)
    assert np.abs(errors[3000:n_first]).max() < 0.5 * np.abs(fixed[3000:]).max()


def test_rls_freezes_while_the_legs_rest(params):
    """No sea: the regressors stay below the excitation floor and the estimates stay at 1."""
    adapting = with_(controller__adaptation__enabled=True)
    controller = StabilizerController.from_params(adapting, 'mpmpc')
    plant = LinearLegs(adapting, [NOMINAL_DELAY] * 6, [0.7] * 6, [1.2] * 6, resolution_m=1e-5)
    legs = plant.lengths_m
    controller.reset(legs)
    level = np.zeros((controller.horizon, 2))
    for _ in range(500):
        legs = plant.step(controller.step(legs, np.zeros(2), level).valve)
    np.testing.assert_array_equal(controller.adaptation.theta, 1.0)
