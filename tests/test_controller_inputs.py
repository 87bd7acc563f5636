"""ControllerInputs: which decoded inputs the controller takes, and what it says about the others."""
from __future__ import annotations

import numpy as np
import pytest

from mpmpc_common.input_checks import InputLimits
from mpmpc_common.quaternion import quaternion_from_rpy, quaternions_from_rpy
from mpmpc_controller.controller_inputs import ControllerInputs
from mpmpc_controller.sample_schedule import SampleSchedule

MS = 1_000_000
SAMPLE = 10 * MS
T0 = 1_000_000 * MS                     # on the sample grid; the node's clock reads T0 + k * SAMPLE at sample k
HORIZON = 16
SHIP, WORLD = b'ship', b'world'
NAMES = [f'leg_{i}'.encode() for i in range(1, 7)]
LEVEL = quaternion_from_rpy(0.01, -0.02)


def stamp(k: int) -> int:
    return T0 + k * SAMPLE


def inputs(params, lockstep: bool) -> ControllerInputs:
    schedule = SampleSchedule.from_params(params, lockstep, lambda f: f is not None)
    return ControllerInputs(InputLimits.from_params(params), schedule, SAMPLE, SHIP, WORLD, NAMES)


def forecast_of(roll: float, pitch: float) -> np.ndarray:
    return quaternions_from_rpy(np.full(HORIZON, roll), np.full(HORIZON, pitch))


def dropped(i: ControllerInputs) -> dict[str, int]:
    return {key: n for key, n in i.dropped.counts.items() if n}


@pytest.mark.parametrize('lockstep', [True, False])
def test_a_valid_imu_sample_is_taken_with_its_attitude(params, lockstep):
    i = inputs(params, lockstep)
    taken, _ = i.imu(stamp(0), SHIP, LEVEL, stamp(0))
    assert taken == stamp(0)
    np.testing.assert_allclose(i.schedule.imu[stamp(0)], (0.01, -0.02), atol=1e-12)
    assert dropped(i) == {}


@pytest.mark.parametrize('lockstep, taken', [(True, True), (False, False)])
def test_an_imu_sample_with_bad_values_is_answered_in_lockstep_only(params, lockstep, taken):
    # Lockstep: the chain waits for its command, so the sample is taken without an attitude.
    i = inputs(params, lockstep)
    stamp_in, _ = i.imu(stamp(0), SHIP, (0.0, 0.0, 0.0, 2.0), stamp(0))
    assert (stamp_in == stamp(0)) is taken
    assert (stamp(0) in i.schedule.imu) is taken
    if taken:
        assert i.schedule.imu[stamp(0)] is None
    assert dropped(i) == {'dropped_imu_not_unit': 1}


def test_an_imu_stamp_no_command_can_carry_is_a_bad_stamp(params):
    i = inputs(params, lockstep=False)
    for bad in (-SAMPLE, 2**31 * 1_000_000_000):
        taken, warning = i.imu(bad, SHIP, LEVEL, bad)
        assert taken is None and 'invalid stamp' in warning
    assert i.bad_stamps == 2 and i.schedule.imu == {} and dropped(i) == {}


def test_imu_frame_and_stamp_window_are_checked(params):
    i = inputs(params, lockstep=False)
    assert i.imu(stamp(0), WORLD, LEVEL, stamp(0))[0] is None
    assert i.imu(stamp(0), SHIP, LEVEL, stamp(0) + 2 * params['safety.stamp_past_s'] * 1e9)[0] is None
    assert i.imu(stamp(0), SHIP, LEVEL, stamp(0))[0] == stamp(0)
    assert i.imu(stamp(0), SHIP, LEVEL, stamp(1))[0] is None            # used once
    assert dropped(i) == {'dropped_imu_frame': 1, 'dropped_imu_past': 1, 'dropped_imu_not_newer': 1}


def test_lockstep_takes_only_the_sample_after_the_last(params):
    i = inputs(params, lockstep=True)
    assert i.imu(stamp(0) + 1, SHIP, LEVEL, stamp(1))[0] is None        # the first must be on the grid
    assert i.imu(stamp(0), SHIP, LEVEL, stamp(0))[0] == stamp(0)
    assert i.imu(stamp(2), SHIP, LEVEL, stamp(2))[0] is None            # sample 1 skipped
    assert i.imu(stamp(1), SHIP, LEVEL, stamp(1))[0] == stamp(1)
    assert dropped(i) == {'dropped_imu_out_of_sequence': 2}


def test_real_time_imu_before_any_forecast_runs_without_one_and_says_so(params):
    i = inputs(params, lockstep=False)
    taken, warning = i.imu(stamp(0), SHIP, LEVEL, stamp(0))
    assert taken == stamp(0) and 'traditional MPC' in warning
    assert stamp(0) in i.schedule.forecasts and i.schedule.forecasts[stamp(0)] is None
    # Lockstep waits for the predictor's first forecast instead.
    i = inputs(params, lockstep=True)
    assert i.imu(stamp(0), SHIP, LEVEL, stamp(0)) == (stamp(0), None)
    assert stamp(0) not in i.schedule.forecasts


def test_a_valid_forecast_is_taken_as_attitudes(params):
    i = inputs(params, lockstep=False)
    assert i.forecast(stamp(0), WORLD, forecast_of(0.01, -0.02), stamp(0)) == stamp(0)
    np.testing.assert_allclose(i.schedule.forecasts[stamp(0)], np.tile((0.01, -0.02), (HORIZON, 1)), atol=1e-12)
    assert not i.schedule.predictor_silent(stamp(0))


@pytest.mark.parametrize('orientations, reason', [
    (np.full((HORIZON, 4), np.nan), 'not_finite'), (2 * forecast_of(0.0, 0.0), 'not_unit'),
    (forecast_of(1.5, 0.0), 'envelope')])
def test_a_forecast_with_bad_poses_is_no_forecast(params, orientations, reason):
    # Its sample runs as traditional MPC at once rather than waiting for another.
    i = inputs(params, lockstep=False)
    assert i.forecast(stamp(0), WORLD, orientations, stamp(0)) == stamp(0)
    assert stamp(0) in i.schedule.forecasts and i.schedule.forecasts[stamp(0)] is None
    assert dropped(i) == {f'dropped_forecast_{reason}': 1}


def test_a_forecast_far_from_the_imu_attitude_is_a_jump(params):
    i = inputs(params, lockstep=False)
    i.imu(stamp(0), SHIP, LEVEL, stamp(0))
    jump = np.radians(2 * params['safety.attitude_jump_deg'])
    assert i.forecast(stamp(0), WORLD, forecast_of(0.01 + jump, -0.02), stamp(0)) == stamp(0)
    assert i.schedule.forecasts[stamp(0)] is None and dropped(i) == {'dropped_forecast_jump': 1}


def test_a_late_forecast_is_dropped_but_shows_the_predictor_alive(params):
    i = inputs(params, lockstep=False)
    stale_ns = int(params['predictor.stale_timeout_s'] * 1e9)
    i.forecast(stamp(1), WORLD, forecast_of(0.0, 0.0), stamp(1))
    later = stamp(1) + stale_ns // 2
    assert i.forecast(stamp(0), WORLD, forecast_of(0.0, 0.0), later) is None
    assert dropped(i) == {'dropped_forecast_not_newer': 1}
    assert not i.schedule.predictor_silent(stamp(1) + stale_ns + 1)       # heard at ``later``
    # A forecast in the wrong frame is not the predictor's.
    assert i.forecast(stamp(2), SHIP, forecast_of(0.0, 0.0), later + stale_ns) is None
    assert i.schedule.predictor_silent(later + stale_ns + 1)


def test_a_malformed_forecast_is_counted(params):
    i = inputs(params, lockstep=False)
    assert 'truncated' in i.forecast_malformed(ValueError('truncated'))
    assert i.values()['bad_forecasts'] == 1


def test_legs_the_first_starts_the_loops_and_bad_ones_are_dropped(params):
    i = inputs(params, lockstep=True)
    home = [0.9] * 6
    assert i.legs(stamp(0), b'', NAMES[::-1], home, stamp(0)) == (None, None)
    assert i.legs(stamp(0), b'', NAMES, [0.9] * 5 + [params['platform.leg_max_m'] + 0.1], stamp(0)) == (None, None)
    taken, first = i.legs(stamp(0), b'', NAMES, home, stamp(0))
    assert taken == stamp(0)
    np.testing.assert_array_equal(first, home)
    assert i.legs(stamp(1), b'', NAMES, home, stamp(1)) == (stamp(1), None)     # only the first starts them
    assert i.legs(stamp(1), b'', NAMES, home, stamp(1)) == (None, None)
    assert dropped(i) == {'dropped_leg_state_names': 1, 'dropped_leg_state_stroke': 1,
                          'dropped_leg_state_not_newer': 1}
