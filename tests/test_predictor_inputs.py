"""PredictorInputs: which IMU messages the predictor answers, and on what."""
from __future__ import annotations

import math

import pytest

from mpmpc_common.input_checks import InputLimits
from mpmpc_common.quaternion import quaternion_from_rpy
from mpmpc_predictor.predictor_inputs import PredictorInputs

MS = 1_000_000
SAMPLE = 10 * MS
HORIZON = 16 * SAMPLE
T0 = 1_000_000 * MS
SHIP = b'ship'
TIME_END = 2**31 * 1_000_000_000          # builtin_interfaces/Time's int32 seconds end here


def inputs(params, lockstep: bool = False, last: int | None = None) -> PredictorInputs:
    """Checks of a fresh predictor, ``last`` the stamp of the last sample it took (None: none yet)."""
    checks = PredictorInputs(InputLimits.from_params(params), SHIP, HORIZON, SAMPLE, lockstep)
    checks.last_taken_ns = last
    return checks


def test_a_valid_sample_is_answered_on_its_attitude(params):
    i = inputs(params)
    verdict = i.check(T0, SHIP, quaternion_from_rpy(0.01, -0.02), T0)
    assert verdict.alive and verdict.attitude == pytest.approx((0.01, -0.02))
    assert verdict.missing == 0 and verdict.warning is None and i.last_taken_ns == T0
    assert i.values() == {'bad_stamps': 0, **{k: 0 for k in i.dropped.counts}}


def test_a_stamp_whose_forecast_would_not_fit_a_ros_time_is_a_bad_stamp(params):
    for stamp in (-1, TIME_END - HORIZON):               # the last forecast pose would be at the end
        i = inputs(params)
        verdict = i.check(stamp, SHIP, quaternion_from_rpy(0.0, 0.0), stamp)
        assert not verdict.alive and verdict.attitude is None and 'invalid stamp' in verdict.warning
        assert i.bad_stamps == 1 and i.dropped.total == 0 and i.last_taken_ns is None
    assert inputs(params).check(TIME_END - HORIZON - 1, SHIP, quaternion_from_rpy(0.0, 0.0),
                                TIME_END - HORIZON - 1).attitude is not None


def test_a_message_that_is_not_a_new_sample_of_the_imu_is_not_answered(params):
    level = quaternion_from_rpy(0.0, 0.0)
    future = int(params['safety.stamp_future_s'] * 1e9)
    dropped = (False, None, 0, None)
    i = inputs(params, last=T0)
    assert i.check(T0 + SAMPLE, b'world', level, T0 + SAMPLE) == dropped
    assert i.check(T0 + 2 * future, SHIP, level, T0) == dropped
    assert i.check(T0, SHIP, level, T0) == dropped                             # not newer than the last
    assert i.check(T0 + SAMPLE // 2 - 1, SHIP, level, T0 + SAMPLE) == dropped   # that sample again
    assert {k: n for k, n in i.dropped.counts.items() if n} == {
        'dropped_imu_frame': 1, 'dropped_imu_future': 1, 'dropped_imu_not_newer': 2}
    assert i.last_taken_ns == T0


def test_lockstep_answers_only_the_sample_after_the_last(params):
    i = inputs(params, lockstep=True, last=T0)
    level = quaternion_from_rpy(0.0, 0.0)
    assert i.check(T0 + 2 * SAMPLE, SHIP, level, T0 + 2 * SAMPLE) == (False, None, 0, None)
    assert i.check(T0 + SAMPLE, SHIP, level, T0 + SAMPLE).attitude is not None
    assert i.dropped.counts['dropped_imu_out_of_sequence'] == 1


def test_real_time_counts_the_samples_that_never_came_from_the_stamps(params):
    i = inputs(params, last=T0)
    level = quaternion_from_rpy(0.0, 0.0)
    assert i.check(T0 + SAMPLE + 4 * MS, SHIP, level, T0 + SAMPLE).missing == 0      # 4 ms late: the next
    assert i.check(T0 + 4 * SAMPLE + 4 * MS, SHIP, level, T0 + 4 * SAMPLE).missing == 2   # two never came
    assert i.dropped.total == 0 and i.last_taken_ns == T0 + 4 * SAMPLE + 4 * MS


@pytest.mark.parametrize('quaternion, reason', [((0.0, 0.0, 0.0, math.nan), 'not_finite'),
                                                ((0.0, 0.0, 0.0, 2.0), 'not_unit'),
                                                (quaternion_from_rpy(1.5, 0.0), 'envelope')])
@pytest.mark.parametrize('lockstep', [False, True])
def test_an_implausible_sample_of_the_imu_is_dropped_in_real_time_and_answered_on_nan_in_lockstep(
        params, quaternion, reason, lockstep):
    """Either way the IMU is alive; in real time the sample takes no place: the next one's stamp shows it
    missing, and it reaches the predictor as NaN all the same."""
    i = inputs(params, lockstep, last=T0)
    verdict = i.check(T0 + SAMPLE, SHIP, quaternion, T0 + SAMPLE)
    assert verdict.alive and verdict.missing == 0 and verdict.warning is None
    assert i.dropped.counts[f'dropped_imu_{reason}'] == 1
    if lockstep:
        assert all(math.isnan(a) for a in verdict.attitude) and i.last_taken_ns == T0 + SAMPLE
    else:
        assert verdict.attitude is None and i.last_taken_ns == T0
        assert i.check(T0 + 2 * SAMPLE, SHIP, quaternion_from_rpy(0.0, 0.0), T0 + 2 * SAMPLE).missing == 1
