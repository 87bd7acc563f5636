"""StabilizerController: the reference it tracks, on a forecast or without one, and the stroke it keeps."""
from __future__ import annotations

import math

import numpy as np
import pytest

from mpmpc_common.geometry import PlatformGeometry
from mpmpc_common.kinematics import stabilizing_leg_lengths
from mpmpc_controller.stabilizer import StabilizerController


@pytest.fixture
def setup(params):
    geometry = PlatformGeometry.from_params(params)
    depth = params['ship.rotation_centre_depth_m']

    def ik(attitudes: np.ndarray) -> np.ndarray:
        """(m, 2) attitudes -> (6, m) stroke-limited stabilising legs, by the kinematics alone."""
        legs = stabilizing_leg_lengths(geometry, attitudes[:, 0], attitudes[:, 1], depth)
        return np.clip(legs, geometry.leg_min_m, geometry.leg_max_m).T
    controller = StabilizerController.from_params(params, 'mpmpc')
    legs = stabilizing_leg_lengths(geometry, 0.0, 0.0, depth)
    controller.reset(legs)
    return controller, legs, ik


def varying_forecast(horizon: int) -> np.ndarray:
    t = (1 + np.arange(horizon)) * 0.01
    return np.column_stack([0.02 * np.sin(t), 0.01 * np.cos(2 * t)]) + 0.005


def test_mpmpc_tracks_the_ik_of_the_forecast_and_falls_back_to_the_measured_attitude(setup):
    controller, legs, ik = setup
    measured = np.array([0.01, -0.004])
    forecast = varying_forecast(controller.horizon)
    out = controller.step(legs, measured, forecast)
    assert out.used_forecast and controller.uses(forecast)
    np.testing.assert_allclose(out.reference_m, ik(forecast), rtol=0, atol=1e-12)
    for unusable in (None, forecast[:-1], np.where(np.arange(controller.horizon)[:, None] == 3, np.nan, forecast)):
        assert not controller.uses(unusable)
        out = controller.step(legs, measured, unusable)            # traditional MPC: r(k) over the horizon
        assert not out.used_forecast
        np.testing.assert_allclose(out.reference_m, np.repeat(ik(measured[None]), controller.horizon, 1),
                                   rtol=0, atol=1e-12)


def test_an_extreme_forecast_or_attitude_keeps_reference_and_command_in_their_limits(setup, params):
    controller, legs, ik = setup
    geometry = PlatformGeometry.from_params(params)
    lo, hi, limit = geometry.leg_min_m, geometry.leg_max_m, params['controller.valve_limit']
    extreme = math.radians(20.0)          # inside safety.attitude_limit_deg, far beyond the stroke
    ramp = np.linspace(0.0, 1.0, controller.horizon)[:, None]
    raw = stabilizing_leg_lengths(geometry, extreme * ramp[:, 0], -extreme * ramp[:, 0],
                                  params['ship.rotation_centre_depth_m'])
    assert raw.max() > hi or raw.min() < lo                    # the bound is really exercised
    cases = [(np.hstack([extreme * ramp, -extreme * ramp]), (extreme, 0.0)),
             (np.hstack([-extreme * ramp, extreme * ramp]), (-extreme, extreme)),
             (None, (extreme, -extreme)), (None, (0.0, extreme))]
    for forecast, measured in cases * 3:
        out = controller.step(legs, np.array(measured), forecast)
        assert out.reference_m.min() >= lo and out.reference_m.max() <= hi
        assert np.isclose(out.reference_m, lo, rtol=0, atol=1e-12).any() or np.isclose(
            out.reference_m, hi, rtol=0, atol=1e-12).any()
        assert out.reference_limited.any()
        assert np.all(np.abs(out.valve) <= limit + 1e-12)


def test_reference_limited_names_the_legs_whose_tracked_samples_the_stroke_cut(setup, params):
    """Only samples N_d+1 .. N_d+N_p are tracked: a forecast beyond the stroke in its first N_d samples alone
    limits nothing; beyond it in one tracked sample limits the legs the stroke cut there."""
    controller, legs, ik = setup
    geometry = PlatformGeometry.from_params(params)
    extreme = np.array([math.radians(20.0), 0.0])
    nd = controller.delay_steps
    early = np.tile(extreme * 0.0, (controller.horizon, 1))
    early[:nd] = extreme
    out = controller.step(legs, np.zeros(2), early)
    assert out.used_forecast
    assert not out.reference_limited.any()
    late = early.copy()
    late[:nd] = 0.0
    late[-1] = extreme
    out = controller.step(legs, np.zeros(2), late)
    raw = stabilizing_leg_lengths(geometry, *extreme, params['ship.rotation_centre_depth_m'])
    expected = (raw < geometry.leg_min_m) | (raw > geometry.leg_max_m)
    assert expected.any() and not expected.all()
    assert out.reference_limited.tolist() == expected.tolist()
