"""The input policy (mpmpc_common.input_checks): each reason and its boundaries, ROS-free."""
import math

import numpy as np
import pytest

from mpmpc_common.command_auth import CommandGate
from mpmpc_common.input_checks import (
    MAX_HELD_PERIODS,
    REASONS,
    DropCounts,
    InputLimits,
    check_leg_state,
    check_orientation,
    check_pose,
    check_stamp,
    held_periods,
    is_stale,
    limit_step,
    valves_closed,
)
from mpmpc_common.parameters import ParameterError, validate
from mpmpc_common.quaternion import quaternion_from_rpy, quaternions_from_rpy, rpy_from_quaternions
from mpmpc_common.quaternion_kernel import attitudes_through_quaternions, quaternions_of
from mpmpc_controller.forecast_check import check_forecast

LEGS = tuple(f'leg_{i}'.encode() for i in range(1, 7))


@pytest.fixture
def limits(params):
    return InputLimits.from_params(params)


@pytest.mark.parametrize('future_s', [0.05, 0.09])
def test_every_lockstep_lead_the_parameters_accept_keeps_the_chains_messages_in_time(params, future_s):
    # /clock moves by the lead each time (tests/test_run_record.py); a node's clock may still be at the
    # previous value (0 before the first) when the messages of the samples up to the new one reach it, the
    # leg state one sample more, and at the new value when the oldest open sample's still come. None of them
    # may be dropped as future or past: such a drop stalls the chain. The rule refuses every lead where one
    # would be (at 8 with a 5-sample window, three IMU samples were dropped and the graph stalled).
    dt_ns = round(params['timing.sample_time_s'] * 1e9)
    accepted = []
    for lead in range(1, 9):
        p = dict(params, **{'timing.lockstep_lead_samples': lead, 'safety.stamp_future_s': future_s})
        try:
            validate(p)
        except ParameterError:
            continue
        accepted.append(lead)
        limits = InputLimits.from_params(p)
        for previous in range(0, 40 * lead, lead):
            clock = previous + lead
            for now in (previous, clock):
                for sample in range(clock - lead, clock + 2):       # the oldest open one .. the leg state of k+1
                    assert check_stamp(limits, sample * dt_ns, now * dt_ns, b'f', b'f', None) is None, (lead, now)
    assert accepted == list(range(1, round(future_s / params['timing.sample_time_s'])))


def test_limits_come_from_the_parameters(params, limits):
    assert limits.future_ns == round(params['safety.stamp_future_s'] * 1e9)
    assert limits.past_ns == round(params['safety.stamp_past_s'] * 1e9)
    assert limits.attitude_limit_rad == pytest.approx(math.radians(params['safety.attitude_limit_deg']))
    assert limits.leg_max_m == pytest.approx(params['platform.leg_max_m'] + params['safety.leg_margin_m'])
    assert limits.leg_min_m == pytest.approx(params['platform.leg_min_m'] - params['safety.leg_margin_m'])


def test_stamp_window_frame_and_order(limits):
    now, f, p = 10**12, limits.future_ns, limits.past_ns
    ok = dict(frame=b'base_link', expected_frame=b'base_link', last_used_ns=None)
    assert check_stamp(limits, now + f, now, **ok) is None            # the bounds themselves are inside
    assert check_stamp(limits, now + f + 1, now, **ok) == 'future'
    assert check_stamp(limits, now - p, now, **ok) is None
    assert check_stamp(limits, now - p - 1, now, **ok) == 'past'
    assert check_stamp(limits, now + 3 * 10**9, now, **ok) == 'future'
    assert check_stamp(limits, now, now, b'world', b'base_link', None) == 'frame'
    assert check_stamp(limits, now, now, b'', b'base_link', None) == 'frame'
    assert check_stamp(limits, now, now, b'base_link', b'base_link', now) == 'not_newer'   # a duplicate
    assert check_stamp(limits, now - 1, now, b'base_link', b'base_link', now) == 'not_newer'
    assert check_stamp(limits, now + 1, now, b'base_link', b'base_link', now) is None
    # The stamp is judged first: a future message of a foreign frame counts as future.
    assert check_stamp(limits, now + f + 1, now, b'x', b'base_link', now) == 'future'


def test_orientation_finite_unit_and_in_the_envelope(limits):
    lim = limits.attitude_limit_rad
    q = quaternion_from_rpy(0.1, -0.05, 0.3)
    reason, roll, pitch = check_orientation(limits, q)
    assert reason is None and roll == pytest.approx(0.1) and pitch == pytest.approx(-0.05)
    for bad, why in [((math.nan, 0, 0, 1), 'not_finite'), ((0, math.inf, 0, 1), 'not_finite'),
                     ((0, 0, 0, 0), 'not_unit'), ((1e9, 1e9, 1e9, 1e9), 'not_unit'),
                     ((1e200, 0, 0, 1e200), 'not_unit'),
                     (tuple(1.01 * c for c in q), 'not_unit'),
                     (quaternion_from_rpy(math.radians(30), 0), 'envelope'),
                     (quaternion_from_rpy(0, -math.radians(30)), 'envelope')]:
        assert check_orientation(limits, bad)[0] == why, bad
    tol = limits.quaternion_tolerance
    assert check_orientation(limits, tuple((1 + 0.9 * tol) * c for c in q))[0] is None
    assert check_orientation(limits, tuple((1 + 1.1 * tol) * c for c in q))[0] == 'not_unit'
    assert check_orientation(limits, quaternion_from_rpy(lim - 1e-9, -(lim - 1e-9)))[0] is None
    assert check_orientation(limits, quaternion_from_rpy(lim + 1e-9, 0))[0] == 'envelope'
    assert check_pose(limits, (0, 0, 0.3, *q))[0] is None
    assert check_pose(limits, (0, math.nan, 0.3, *q))[0] == 'not_finite'



def test_forecast_values_and_its_start(limits):
    lim, jump = limits.attitude_limit_rad, limits.attitude_jump_rad
    attitudes = np.column_stack([np.linspace(0.01, 0.02, 16), np.linspace(-0.01, 0.0, 16)])
    q = quaternions_from_rpy(attitudes[:, 0], attitudes[:, 1])
    reason, back = check_forecast(limits, q, np.array([0.01, -0.01]))
    assert reason is None and np.allclose(back, attitudes)
    assert check_forecast(limits, q, None)[0] is None                       # no IMU sample yet
    assert check_forecast(limits, np.empty((0, 4)), np.zeros(2)) == (None, None)    # the predictor's "none"
    assert check_forecast(limits, np.full((16, 4), 1e9), None)[0] == 'not_unit'
    bad = q.copy()
    bad[7, 2] = math.nan
    assert check_forecast(limits, bad, None)[0] == 'not_finite'
    bad = q.copy()
    bad[15] = quaternion_from_rpy(lim + 1e-6, 0.0)                          # any pose, not only the first
    assert check_forecast(limits, bad, None)[0] == 'envelope'
    start = attitudes[0]
    assert check_forecast(limits, q, start + [jump - 1e-9, 0.0])[0] is None
    assert check_forecast(limits, q, start + [0.0, -(jump + 1e-9)])[0] == 'jump'


# numpy's transcendental ufuncs run SIMD code where the CPU has it (AVX-512: SVML's, within 4 ulp), the
# kernels libm's: the two agree bit for bit only where numpy takes libm's path too, else to an ulp or two.
ULPS_4 = 4 * np.finfo(float).eps


def test_forecast_attitudes_are_the_numpy_conversions(limits):
    """The compiled check's roll and pitch against rpy_from_quaternions (to 4 ulp), on random unit
    quaternions (yaw anywhere, roll and pitch inside the envelope) and on non-contiguous input."""
    rng = np.random.default_rng(7)
    lim = limits.attitude_limit_rad
    for _ in range(50):
        rpy = np.column_stack([rng.uniform(-lim, lim, 16) * 0.99, rng.uniform(-lim, lim, 16) * 0.99,
                               rng.uniform(-math.pi, math.pi, 16)])
        q = np.array([quaternion_from_rpy(*angles) for angles in rpy])
        q *= rng.choice([-1.0, 1.0], (16, 1))                   # q and -q are one attitude
        reason, attitudes = check_forecast(limits, np.asfortranarray(q), None)
        assert reason is None
        np.testing.assert_allclose(attitudes, rpy_from_quaternions(q)[:, :2], rtol=0, atol=ULPS_4)
    bad = q.copy()
    bad[3] = [math.inf, 0.0, 0.0, 1.0]          # finiteness comes before the norm
    assert check_forecast(limits, bad, None)[0] == 'not_finite'


def test_forecast_quaternions_are_the_numpy_conversions():
    """The compiled encoding the predictor sends against quaternions_from_rpy, and its round trip (to 4 ulp)."""
    rng = np.random.default_rng(8)
    attitudes = np.asfortranarray(rng.normal(0.0, 0.3, (2000, 2)))
    q = quaternions_of(attitudes)
    np.testing.assert_allclose(q, quaternions_from_rpy(attitudes[:, 0], attitudes[:, 1]), rtol=0, atol=ULPS_4)
    np.testing.assert_allclose(attitudes_through_quaternions(attitudes), rpy_from_quaternions(q)[:, :2],
                               rtol=0, atol=ULPS_4)
    assert np.abs(attitudes_through_quaternions(attitudes) - attitudes).max() < 1e-15


def test_leg_state_names_values_and_stroke(limits):
    mid = [0.905] * 6
    assert check_leg_state(limits, LEGS, LEGS, mid) is None
    assert check_leg_state(limits, LEGS[::-1], LEGS, mid) == 'names'
    assert check_leg_state(limits, LEGS[:5], LEGS, mid[:5]) == 'names'
    assert check_leg_state(limits, LEGS, LEGS, mid[:5]) == 'names'
    assert check_leg_state(limits, LEGS, LEGS, [*mid[:5], math.nan]) == 'not_finite'
    assert check_leg_state(limits, LEGS, LEGS, [*mid[:5], limits.leg_max_m]) is None
    assert check_leg_state(limits, LEGS, LEGS, [*mid[:5], limits.leg_max_m + 1e-9]) == 'stroke'
    assert check_leg_state(limits, LEGS, LEGS, [limits.leg_min_m - 1e-9, *mid[1:]]) == 'stroke'


def test_the_base_slews_to_a_pose_that_jumps():
    assert limit_step((0.0, 0.1), (0.01, 0.095), 0.02) == ((0.01, 0.095), False)
    (roll, pitch), limited = limit_step((0.0, 0.1), (0.3, -0.2), 0.02)
    assert limited and roll == pytest.approx(0.02) and pitch == pytest.approx(0.08)
    # A pose within reach is taken as it is, bit for bit (the offline simulator, which has no slew limit,
    # must see the same attitude), also as the ship rolls through zero, where p + (t - p) loses t's digits.
    rng = np.random.default_rng(0)
    for target in rng.uniform(-1e-4, 1e-4, (500, 2)):
        previous = tuple((target + rng.uniform(-0.02, 0.02, 2)).tolist())
        assert limit_step(previous, tuple(target.tolist()), 0.02) == (tuple(target.tolist()), False)


def test_a_sample_is_stale_once_its_deadline_has_passed():
    assert not is_stale(100, 107, 10, 2)
    assert is_stale(100, 108, 10, 2)


def test_the_controllers_deadline_is_the_plants_tick():
    """A sample the controller still answers is one whose command the plant's gate can still use
    once the tick before it ran, and the other way round: one deadline in both nodes."""
    dt, lead = 10_000_000, 2_000_000
    for k in range(3, 6):
        stamp = k * dt
        for now in range(stamp, stamp + 2 * dt, 250_000):
            gate = CommandGate(None, [b'leg'], 10**9, dt, lead, lockstep=False)
            last_tick = (now + lead) // dt * dt - lead      # the plant's most recent tick at ``now``
            gate.ticked(last_tick)
            assert gate.stale(stamp) == is_stale(stamp, now, dt, lead), (k, now - stamp)


def test_lockstep_takes_only_the_next_sample(limits):
    dt, now = 10_000_000, 10**12
    ok = dict(frame=b'w', expected_frame=b'w')
    assert check_stamp(limits, now, now, last_used_ns=None, sequence_ns=dt, **ok) is None
    for first in (now + dt, now + 3):              # the first sample: on the grid, not ahead of the clock
        assert check_stamp(limits, first, now, last_used_ns=None, sequence_ns=dt, **ok) == 'out_of_sequence'
    assert check_stamp(limits, now + dt, now, last_used_ns=now, sequence_ns=dt, **ok) is None
    for ahead in (1, dt // 2, dt + 1, 2 * dt):      # off the grid, or skipping the next sample
        assert check_stamp(limits, now + ahead, now, last_used_ns=now, sequence_ns=dt, **ok) == (
            None if ahead == dt else 'out_of_sequence')
    assert check_stamp(limits, now + 2 * dt, now, last_used_ns=now, **ok) is None     # real time: any newer one


def test_held_periods_count_the_samples_between_two_steps():
    dt = 10_000_000
    gaps = (dt, dt - 4_000_000, dt + 4_000_000, 2 * dt, 3 * dt + 3_000_000)
    assert [held_periods(g, dt) for g in gaps] == [0, 0, 0, 1, 2]
    assert held_periods(60 * 10**9, dt) == MAX_HELD_PERIODS


def test_drop_counts_list_every_reason_of_the_topics():
    counts = DropCounts(['imu', 'forecast'])
    assert set(counts.counts) == {f'dropped_{t}_{r}' for t in ('imu', 'forecast') for r in REASONS[t]}
    counts.drop('imu', 'future')
    counts.drop('imu', 'future')
    counts.drop('forecast', 'jump')
    assert counts.counts['dropped_imu_future'] == 2 and counts.total == 3
    with pytest.raises(KeyError):
        counts.drop('leg_state', 'names')


def test_the_valves_are_closed_after_a_gap_longer_than_the_command_timeout():
    dt, timeout = 10_000_000, 50_000_000
    assert [valves_closed(held, dt, timeout) for held in (0, 4, 5, 6, 100)] == [False, False, False, True, True]
