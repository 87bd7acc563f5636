"""The controller learns what was applied (issue 27 item 3): the plant's leg state carries the valve
commands it applied over the sample; the loops restart from them after a hold, a stall, a hand-over or a
guard's change, and ramp back within the leg-speed limit. Offline, on the sample grid (tests/event_runs.py)."""
from __future__ import annotations

import numpy as np
import pytest

from event_runs import leg_error_mm, run_with_events
from mpmpc_common.input_checks import InputLimits, check_applied
from mpmpc_common.linear_hdu import hdu_from_params
from mpmpc_controller.leg_models import DEADBAND_BAND, leg_commands, model_inputs
from mpmpc_controller.mpc import ramp_samples, velocity_gain_mm_s
from mpmpc_controller.sample_schedule import SampleSchedule
from mpmpc_controller.stabilizer import StabilizerController
from mpmpc_plant.plants import make_plant

MS = 1_000_000


def test_the_model_velocity_gain_and_ramp_are_eq_10s(params):
    model = hdu_from_params(params)
    # Eq. 10 without its leak: 79.216 / (0.98 s) at low frequencies: b_0 / a_1 mm/s per input unit.
    assert velocity_gain_mm_s(model) == pytest.approx(79.216 / 0.98, rel=1e-3)
    # Its poles 1.21e-4 s^2 + 9.1e-3 s + 0.98: w_d = 81.6 rad/s, a damped period of 77 ms.
    wn = np.sqrt(0.98 / 1.21e-4)
    zeta = 9.1e-3 / (2 * np.sqrt(1.21e-4 * 0.98))
    assert ramp_samples(model) == round(2 * np.pi / (wn * np.sqrt(1 - zeta ** 2)) / 0.01) == 8


@pytest.mark.parametrize('overlap', [0.0, 0.02])
def test_model_inputs_invert_the_command_map(overlap):
    rng = np.random.default_rng(3)
    gain_e, gain_r = rng.uniform(0.9, 1.1, 6), rng.uniform(0.9, 1.1, 6)
    overlap_units = np.full(6, overlap * 10.0)
    for u in (rng.uniform(-3, 3, 6), rng.uniform(-0.004, 0.004, 6), np.zeros(6)):
        valve, delivered = np.empty(6), np.empty(6)
        leg_commands(u, 0.93, 1.07, gain_e, gain_r, overlap_units, DEADBAND_BAND, 10.0, valve, delivered)
        back, passed = model_inputs(valve, 0.93, 1.07, gain_e, gain_r, overlap_units, DEADBAND_BAND)
        np.testing.assert_allclose(back, u, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(passed, delivered, rtol=1e-12, atol=1e-15)


def test_applied_commands_are_checked_like_the_rest(params):
    limits = InputLimits.from_params(params)
    assert check_applied(limits, (), 6) is None                     # the first leg state: none applied yet
    assert check_applied(limits, [0.5] * 6, 6) is None
    assert check_applied(limits, [0.5] * 5, 6) == 'size'
    assert check_applied(limits, [0.5] * 5 + [np.nan], 6) == 'not_finite'
    assert check_applied(limits, [0.5] * 5 + [params['plant.guard.valve_limit'] + 1e-9], 6) == 'range'


def test_a_step_follows_only_the_applied_command_of_the_sample_before_its_own_leg_state(params):
    s = SampleSchedule.from_params(params, False, lambda f: False)
    s.add_legs(10 * MS, np.ones(6), np.full(6, 0.2))
    assert s.applied_for(10 * MS).tolist() == [0.2] * 6
    assert s.applied_for(20 * MS) is None               # a step on an older leg state: nothing to follow
    lockstep = SampleSchedule.from_params(params, True, lambda f: False)
    lockstep.add_legs(10 * MS, np.ones(6), None)
    lockstep.add_legs(20 * MS, np.ones(6), np.zeros(6))
    assert lockstep.applied_for(10 * MS) is None and lockstep.applied_for(20 * MS).tolist() == [0.0] * 6
    lockstep.forget_through(20 * MS)
    assert lockstep.applied_for(20 * MS) is None


def _loop(params, held: range, follow: bool):
    """Linear plant, traditional MPC on a rolling ship; over ``held`` the plant applies zero whatever it is
    sent (the controller steps on). Returns the commands (n, 6), the MPCs' u(k-1) after each follow (n, 6)
    and the commands the valves got (n, 6)."""
    p = dict(params, **{'plant.model': 'linear'})
    controller = StabilizerController.from_params(p, 'mpc')
    plant = make_plant(p, (0.0, 0.0))
    controller.reset(plant.lengths_m)
    n = 300
    commands, believed, got = np.zeros((n, 6)), np.zeros((n, 6)), np.zeros((n, 6))
    legs, applied = plant.lengths_m, None
    for k in range(n):
        attitude = (0.03 * np.sin(2 * np.pi * k / 500), 0.02 * np.sin(2 * np.pi * k / 400))
        if follow:
            controller.follow(applied)
        believed[k] = controller.mpc.last_input
        commands[k] = controller.step(legs, np.array(attitude), None).valve
        legs = plant.step(np.zeros(6) if k in held else commands[k], attitude)
        applied = got[k] = plant.applied
    return commands, believed, got


def test_the_observer_follows_a_command_held_to_zero_and_the_commands_after_it_are_smooth(params):
    held = range(100, 120)                               # 20 samples the valves got zero, not the command
    commands, believed, got = _loop(params, held, follow=True)
    np.testing.assert_array_equal(got[100:120], 0.0)
    # After each held sample the loops believe what the valves got: zero.
    np.testing.assert_array_equal(believed[101:121], 0.0)
    controller = StabilizerController.from_params(dict(params, **{'plant.model': 'linear'}), 'mpc')
    ramp = controller.mpc.recovery_step * max(controller.direction_scale)
    # Smooth: the valves' command leaves the hold and goes on within the ramp's step a sample, and the
    # commands stay within the ramp's bound.
    slew = np.abs(np.diff(got, axis=0))
    assert slew[119:].max() <= ramp
    assert np.abs(commands[120:]).max() <= controller.mpc.recovery_limit * max(controller.direction_scale)


def test_without_events_following_changes_no_bit(params):
    """A nominal run: the plant applies what it is sent, so the loops follow nothing and never ramp."""
    commands, _, _ = _loop(params, range(0), follow=True)
    plain, _, _ = _loop(params, range(0), follow=False)
    np.testing.assert_array_equal(commands, plain)


@pytest.fixture(scope='module')
def undisturbed(params):
    return run_with_events(params, 8.0, 0)


def _recovered(params, run, undisturbed, end: int) -> tuple[float, float]:
    """Max leg speed [m/s] of the run, and how far its legs are from the undisturbed run's 0.5 s after
    the event's ``end`` sample and on [mm]."""
    after = slice(end + int(round(0.5 / params['timing.sample_time_s'])), None)
    return np.abs(run.rates).max(), np.abs(run.legs - undisturbed.legs)[after].max() * 1e3


def test_a_one_second_controller_stall_ramps_back_within_the_leg_speed_limit(params, undisturbed):
    run = run_with_events(params, 8.0, 0, stall=(300, 400))
    speed, apart = _recovered(params, run, undisturbed, 400)
    assert leg_error_mm(run)[300:400].max() > 5.0            # the legs were held while the ship moved on
    assert speed <= params['controller.leg_speed_limit_mps']
    assert apart <= 0.5
    assert leg_error_mm(run)[450:].max() <= leg_error_mm(undisturbed)[450:].max() + 0.5


def test_the_ramp_holds_a_tighter_leg_speed_limit_after_a_stall(params):
    p = dict(params, **{'controller.leg_speed_limit_mps': 0.15})
    base = run_with_events(p, 8.0, 0)
    run = run_with_events(p, 8.0, 0, stall=(300, 400))
    before = run_with_events(p, 8.0, 0, stall=(300, 400), follow=False)
    assert np.abs(before.rates).max() > 0.15                 # without the ramp the legs burst past it
    speed, apart = _recovered(p, run, base, 400)
    assert speed <= 0.15 and apart <= 0.5


def test_a_hand_over_and_back_leaves_the_first_controllers_model_true(params, undisturbed):
    """A pauses 60 ms, B (same parameters) takes over for 2 s and leaves; A, whose commands were refused
    meanwhile, takes back on the model of what the valves got."""
    run = run_with_events(params, 8.0, 0, second=(300, 500))
    speed, apart = _recovered(params, run, undisturbed, 500)
    assert speed <= params['controller.leg_speed_limit_mps']
    assert apart <= 0.5
    stale = run_with_events(params, 8.0, 0, second=(300, 500), follow=False)
    assert np.abs(stale.legs - undisturbed.legs)[500:].max() * 1e3 > 5.0      # before: A's model was stale
