"""SampleSchedule: which samples the controller steps, when and in what order, on made-up stamps."""
from __future__ import annotations

import numpy as np
import pytest

from mpmpc_common.geometry import PlatformGeometry
from mpmpc_common.kinematics import stabilizing_leg_lengths
from mpmpc_controller.sample_schedule import SampleSchedule, ScheduledSteps
from mpmpc_controller.stabilizer import StabilizerController

MS = 1_000_000
SAMPLE, LEAD, WAIT, STALE, TIMEOUT = 10 * MS, 2 * MS, 5 * MS, 300 * MS, 50 * MS
HORIZON = 16
T0 = 1_000_000 * MS                     # sample k is stamped T0 + k * SAMPLE
LEGS = np.full(6, 0.9)


def uses(forecast) -> bool:
    """As StabilizerController.uses in MPMPC: (H, 2) finite attitudes."""
    return forecast is not None and forecast.shape == (HORIZON, 2) and bool(np.isfinite(forecast).all())


def stamp(k: int) -> int:
    return T0 + k * SAMPLE


def forecast(k: int) -> np.ndarray:
    return np.full((HORIZON, 2), 0.001 * k)


def attitude(k: int) -> np.ndarray:
    return np.array([0.01, -0.001 * k])


def schedule(lockstep: bool = False) -> SampleSchedule:
    return SampleSchedule(lockstep, SAMPLE, LEAD, WAIT, STALE, TIMEOUT, uses)


def run(s: SampleSchedule, k: int) -> list[int] | None:
    """As the node: the samples an input for sample k makes due (k of them), answered and forgotten."""
    due = s.due(stamp(k))
    if due is None:
        return None
    _, samples = due
    for sample in samples:
        s.answered(sample.stamp_ns, stepped=True)
    s.forget_through(stamp(k))
    return [(sample.stamp_ns - T0) // SAMPLE for sample in samples]


def started(lockstep: bool = False, through: int = 2) -> SampleSchedule:
    """Samples 0..through answered on their forecasts, the predictor heard at each."""
    s = schedule(lockstep)
    s.add_legs(stamp(0), LEGS)
    for k in range(through + 1):
        s.forecast_heard(stamp(k))
        s.add_forecast(stamp(k), forecast(k))
        s.add_imu(stamp(k), attitude(k), stamp(k))
        if lockstep:
            s.add_legs(stamp(k), LEGS)
        assert run(s, k) == [k]
    return s


def test_a_sample_steps_once_both_its_imu_sample_and_forecast_are_in_in_either_order():
    s = started()
    s.add_imu(stamp(3), attitude(3), stamp(3))
    assert s.due(stamp(3)) is None                          # the forecast is awaited
    s.add_forecast(stamp(3), forecast(3))
    legs, [sample] = s.due(stamp(3))
    assert sample.stamp_ns == stamp(3) and sample.imu_in and legs is LEGS
    np.testing.assert_array_equal(sample.forecast, forecast(3))
    np.testing.assert_array_equal(sample.attitude, attitude(3))
    assert run(s, 3) == [3] and run(s, 3) is None           # once only


def test_before_the_first_leg_state_nothing_steps():
    s = schedule()
    s.forecast_heard(stamp(0))
    s.add_forecast(stamp(0), forecast(0))
    s.add_imu(stamp(0), attitude(0), stamp(0))
    assert s.due(stamp(0)) is None and s.expire(stamp(0) + WAIT) is None
    assert s.add_legs(stamp(0), LEGS) and not s.add_legs(stamp(0), LEGS)   # the first one says so
    assert run(s, 0) == [0]


def test_a_silent_predictor_makes_the_sample_traditional_mpc_at_once():
    s = schedule()
    s.add_legs(stamp(0), LEGS)
    assert s.predictor_silent(stamp(0))                     # real time: silent before the first forecast
    assert not schedule(lockstep=True).predictor_silent(stamp(0))    # lockstep waits for it
    assert s.add_imu(stamp(0), attitude(0), stamp(0))
    [sample] = s.due(stamp(0))[1]
    assert sample.forecast is None
    s = started()
    # Silent for exactly the timeout: still alive; one nanosecond more: silent.
    assert not s.predictor_silent(stamp(2) + STALE) and s.predictor_silent(stamp(2) + STALE + 1)
    assert s.add_imu(stamp(3), attitude(3), stamp(2) + STALE + 1)
    assert s.due(stamp(3))[1][0].forecast is None
    s.add_forecast(stamp(3), None)                          # an empty forecast: the same
    s.add_imu(stamp(4), attitude(4), stamp(4))
    assert run(s, 3) == [3]


def test_a_late_forecast_is_waited_for_until_the_deadline_of_the_oldest_waiting_sample():
    s = started()
    for k in (3, 4, 5):                                     # a predictor stall: no forecasts
        s.add_imu(stamp(k), attitude(k), stamp(k))
        assert s.due(stamp(k)) is None
    assert s.forecast_deadline_ns() == stamp(3) + WAIT
    assert s.expire(stamp(3) + WAIT - 1) is None            # not before the deadline
    # At the deadline of 4: 3 and 4 run without forecast, 5 still waits.
    assert s.expire(stamp(4) + WAIT) == stamp(4)
    legs, samples = s.due(stamp(4))
    assert [x.stamp_ns for x in samples] == [stamp(3), stamp(4)]
    assert all(x.forecast is None for x in samples)
    assert run(s, 4) == [3, 4]
    assert s.late_forecasts == 2
    assert s.forecast_deadline_ns() == stamp(5) + WAIT
    s.add_forecast(stamp(4), forecast(4))                   # a late forecast changes nothing
    assert s.due(stamp(4)) is None
    s.add_forecast(stamp(5), forecast(5))                   # one in time: on the forecast
    assert run(s, 5) == [5] and s.forecast_deadline_ns() is None


def test_lockstep_always_waits_for_the_forecast_and_the_leg_state_of_the_sample():
    s = started(lockstep=True)
    s.add_imu(stamp(3), attitude(3), stamp(3))
    assert s.forecast_deadline_ns() is None
    s.add_forecast(stamp(3), forecast(3))
    assert s.due(stamp(3)) is None                           # the leg state of 3 is not in
    legs3 = LEGS + 0.01
    s.add_legs(stamp(3), legs3)
    legs, [sample] = s.due(stamp(3))
    assert legs is legs3
    assert not s.too_late(stamp(3), stamp(100))             # lockstep never skips
    assert s.gap_before(stamp(9)) == (0, False)


def test_lockstep_answers_an_invalid_imu_sample_on_the_last_valid_attitude():
    s = started(lockstep=True)
    s.add_imu(stamp(3), None, stamp(3))
    s.add_forecast(stamp(3), None)
    s.add_legs(stamp(3), LEGS)
    [sample] = s.due(stamp(3))[1]
    assert sample.imu_in
    np.testing.assert_array_equal(sample.attitude, attitude(2))


def test_lockstep_falls_back_on_an_earlier_attitude_never_on_a_later_sample_already_in():
    """The ship runs ahead of the steps (timing.lockstep_lead_samples): samples 4 and 5 are in before 3
    steps; an invalid sample 3 falls back on sample 2's attitude, as the offline loop does, and after
    sample 3 is forgotten an invalid sample 4 on sample 2's still; sample 5 on its own."""
    s = started(lockstep=True)
    s.add_imu(stamp(3), None, stamp(5))
    s.add_imu(stamp(4), None, stamp(5))
    s.add_imu(stamp(5), attitude(5), stamp(5))
    for k in (3, 4, 5):
        s.add_forecast(stamp(k), None)
    s.add_legs(stamp(3), LEGS)
    [sample] = s.due(stamp(3))[1]
    np.testing.assert_array_equal(sample.attitude, attitude(2))
    assert run(s, 3) == [3]
    s.add_legs(stamp(4), LEGS)
    np.testing.assert_array_equal(s.due(stamp(4))[1][0].attitude, attitude(2))
    assert run(s, 4) == [4]
    s.add_legs(stamp(5), LEGS)
    np.testing.assert_array_equal(s.due(stamp(5))[1][0].attitude, attitude(5))


def test_real_time_a_usable_forecast_answers_its_sample_before_the_imu_sample():
    s = started()
    s.add_forecast(stamp(3), forecast(3))
    [sample] = s.due(stamp(3))[1]
    assert not sample.imu_in
    np.testing.assert_array_equal(sample.attitude, attitude(2))      # the last valid one, to fall back on
    assert run(s, 3) == [3]
    assert s.imu_newer_than == stamp(3)                     # the late IMU sample is no new sample
    s.add_forecast(stamp(4), None)                          # an empty forecast needs its IMU sample
    assert s.due(stamp(4)) is None
    lockstep = started(lockstep=True)
    lockstep.add_forecast(stamp(3), forecast(3))
    lockstep.add_legs(stamp(3), LEGS)
    assert lockstep.due(stamp(3)) is None


def test_a_sample_is_not_answered_before_an_older_one_that_needs_its_imu_sample():
    s = started()
    s.add_forecast(stamp(3), None)
    s.add_forecast(stamp(4), forecast(4))
    s.add_forecast(stamp(5), forecast(5))
    assert s.due(stamp(4)) is None and s.due(stamp(5)) is None
    s.add_imu(stamp(3), attitude(3), stamp(3))
    assert run(s, 3) == [3]
    assert run(s, 5) == [4, 5]                              # 4 on its forecast, on the way to 5
    assert s.due(stamp(4)) is None


def test_the_deadline_rule_skips_a_sample_whose_command_would_come_after_the_plant_tick():
    s = started()
    deadline = stamp(3) + SAMPLE - LEAD                     # the tick before sample 4 applies command 3
    assert not s.too_late(stamp(3), deadline - 1)
    assert s.too_late(stamp(3), deadline)


def test_the_loops_hold_over_the_periods_without_a_step_and_restart_after_the_plant_closed_its_valves():
    s = schedule()
    assert s.gap_before(stamp(0)) == (0, False)             # nothing to hold before the first step
    s.answered(stamp(0), stepped=True)
    assert s.gap_before(stamp(1)) == (0, False)
    assert s.gap_before(stamp(4)) == (3, False)
    s.answered(stamp(4), stepped=False)                     # a skipped sample is no step
    assert s.gap_before(stamp(5)) == (4, False)
    held = TIMEOUT // SAMPLE                                # held * SAMPLE == TIMEOUT: still open
    assert s.gap_before(stamp(held + 1)) == (held, False)
    assert s.gap_before(stamp(held + 2)) == (held + 1, True)


@pytest.mark.parametrize('seed', range(20))
def test_any_order_of_inputs_answers_each_sample_at_most_once_in_increasing_order(seed):
    """Real time, random arrivals, losses and deadlines: the answered stamps strictly increase, and
    every sample with its IMU sample and a usable forecast in is answered by the end."""
    rng = np.random.default_rng(seed)
    s = schedule()
    s.add_legs(stamp(0), LEGS)
    events = []
    n = 40
    for k in range(n):
        if rng.random() < 0.9:
            events.append((stamp(k) + int(rng.integers(0, 3 * SAMPLE)), 'imu', k))
        if rng.random() < 0.8:
            events.append((stamp(k) + int(rng.integers(0, 3 * SAMPLE)), 'forecast', k))
    events.sort()
    answered = []
    for now, kind, k in events:
        s.forecast_heard(now)
        if kind == 'imu' and stamp(k) > s.imu_newer_than:
            s.add_imu(stamp(k), attitude(k), now)
        elif kind == 'forecast' and stamp(k) > s.done:
            s.add_forecast(stamp(k), forecast(k) if rng.random() < 0.9 else None)
        for trigger in (stamp(k), s.expire(now)):
            if trigger is not None and (due := s.due(trigger)) is not None:
                for sample in due[1]:
                    answered.append(sample.stamp_ns)
                    s.answered(sample.stamp_ns, stepped=True)
                s.forget_through(trigger)
    assert answered == sorted(set(answered))
    assert s.expire(stamp(n) + WAIT) in (None, *[stamp(k) for k in range(n)])


# --- ScheduledSteps: the due samples run on a real StabilizerController --------------------------

def stepper(params):
    controller = StabilizerController.from_params(dict(params, **{'controller.mode': 'mpmpc'}))
    s = SampleSchedule.from_params(params, False, controller.uses)
    legs = stabilizing_leg_lengths(PlatformGeometry.from_params(params), 0.0, 0.0,
                                   params['ship.rotation_centre_depth_m'])
    controller.reset(legs)
    s.add_legs(0, legs)
    mirror = StabilizerController.from_params(dict(params, **{'controller.mode': 'mpmpc'}))
    mirror.reset(legs)
    return ScheduledSteps(controller, s), mirror, legs


def sample_at(steps: ScheduledSteps, k: int, with_forecast: bool, dt_ns: int) -> None:
    steps.schedule.forecast_heard(T0 + k * dt_ns)
    steps.schedule.add_forecast(T0 + k * dt_ns, np.full((steps.controller.horizon, 2), 0.01) if with_forecast else None)
    steps.schedule.add_imu(T0 + k * dt_ns, attitude(k), T0 + k * dt_ns)


def test_scheduled_steps_hold_over_gaps_restart_after_closed_valves_and_skip_late_samples(params):
    steps, mirror, legs = stepper(params)
    dt_ns = int(round(params['timing.sample_time_s'] * 1e9))
    timeout_periods = int(params['plant.command_timeout_s'] * 1e9) // dt_ns
    emitted = []

    def run(k: int, now_ns: int) -> bool:
        return steps.run(T0 + k * dt_ns, lambda: now_ns, lambda stamp, out, _: emitted.append((stamp, out)))

    def expect(k: int, forecast: bool):
        out = mirror.step(legs, attitude(k), np.full((mirror.horizon, 2), 0.01) if forecast else None)
        assert emitted[-1][0] == T0 + k * dt_ns
        np.testing.assert_array_equal(emitted[-1][1].valve, out.valve)
    sample_at(steps, 0, True, dt_ns)
    assert run(0, T0) and len(emitted) == 1
    expect(0, True)
    sample_at(steps, 3, False, dt_ns)                   # samples 1 and 2 lost: the loops hold over both
    assert run(3, T0 + 3 * dt_ns)
    mirror.hold(legs)
    mirror.hold(legs)
    expect(3, False)
    assert (steps.held_samples, steps.fallback_steps, steps.steps) == (2, 1, 2)
    assert steps.fallback_values() == {'fallback_stamps_ns': str(T0 + 3 * dt_ns)}     # the samples it fell back on,
    assert steps.fallback_values() == {'fallback_stamps_ns': ''}                       # once each
    late = 4 + timeout_periods + 1                      # past the plant's timeout: the loops restart
    sample_at(steps, late, True, dt_ns)
    assert run(late, T0 + late * dt_ns)
    mirror.reset(legs)
    expect(late, True)
    sample_at(steps, late + 1, True, dt_ns)             # its command would come after its tick: skipped
    assert run(late + 1, T0 + (late + 2) * dt_ns)
    assert steps.stale_samples == 1 and len(emitted) == 3 and steps.schedule.done == T0 + (late + 1) * dt_ns


def test_a_late_forecasts_sample_steps_on_the_newest_forecast_moved_on_while_it_is_recent():
    """reuse_samples = 2: a ramp's forecast moved on one and two samples is the ramp's forecast of those
    samples (its later rows, then the slope of its last two carried on); three samples on it is too old."""
    def ramp(k: int) -> np.ndarray:                  # the attitudes of samples k+1 .. k+H, a straight line
        return np.outer(k + 1 + np.arange(HORIZON), [1e-3, -2e-3]) + [0.01, 0.02]
    s = SampleSchedule(False, SAMPLE, LEAD, WAIT, STALE, TIMEOUT, uses, reuse_samples=2)
    s.add_legs(stamp(0), LEGS)
    for k in range(3):
        s.forecast_heard(stamp(k))
        s.add_forecast(stamp(k), ramp(k))
        s.add_imu(stamp(k), attitude(k), stamp(k))
        assert run(s, k) == [k]
    assert s.moved_on_forecast(stamp(2)) is None                       # not older
    assert s.moved_on_forecast(stamp(3) - 1) is None                   # less than a sample period older
    for k in (3, 4, 5):
        s.add_imu(stamp(k), attitude(k), stamp(k))
    assert s.expire(stamp(5) + WAIT) == stamp(5)
    _, samples = s.due(stamp(5))
    assert [x.stamp_ns for x in samples] == [stamp(3), stamp(4), stamp(5)]
    for x, k in zip(samples[:2], (3, 4)):
        np.testing.assert_allclose(x.forecast, ramp(k), rtol=0, atol=1e-15)
    assert samples[2].forecast is None                                  # 3 samples old: traditional MPC
    assert (s.late_forecasts, s.reused_forecasts) == (3, 2)
    s.add_forecast(stamp(1), ramp(1))                                   # an older one stands for nothing newer
    s.add_forecast(stamp(6), np.full((HORIZON, 2), np.nan))             # nor does an unusable one
    np.testing.assert_array_equal(s.newest_usable[1], ramp(2))


def test_without_reuse_a_late_forecasts_sample_runs_as_traditional_mpc():
    s = started()                                                        # reuse_samples = 0
    s.add_imu(stamp(3), attitude(3), stamp(3))
    assert s.moved_on_forecast(stamp(3)) is None
    assert s.expire(stamp(3) + WAIT) == stamp(3)
    assert s.due(stamp(3))[1][0].forecast is None and s.reused_forecasts == 0
