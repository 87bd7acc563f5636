"""The plant's step rules on made-up stamps: lockstep pairing and the real-time tick."""
from __future__ import annotations

import numpy as np

from mpmpc_plant.tick_policy import LockstepPairing, TickPolicy

MS = 1_000_000
SAMPLE, LEAD, TIMEOUT = 10 * MS, 2 * MS, 50 * MS
T0 = 1_000_000 * MS


def valve(k: int) -> np.ndarray:
    return np.full(6, 0.01 * (k + 1))


# --- lockstep -----------------------------------------------------------------------------------

def test_command_and_ship_pose_of_k_step_to_k_plus_1_whichever_comes_first():
    for command_first in (True, False):
        pairing = LockstepPairing(SAMPLE, 0)
        inputs = [lambda: pairing.add_command(valve(0)), lambda: pairing.add_ship_attitude(0, (0.1, 0.2))]
        for add in inputs if command_first else inputs[::-1]:
            assert pairing.next_step() is None          # one of the two is not in yet
            add()
        u, attitude, to = pairing.next_step()
        np.testing.assert_array_equal(u, valve(0))
        assert attitude == (0.1, 0.2) and to == SAMPLE and pairing.stamp_ns == SAMPLE
        assert pairing.next_step() is None                  # taken once


def test_a_ship_pose_of_another_sample_does_not_make_the_step():
    pairing = LockstepPairing(SAMPLE, 0)
    pairing.add_command(valve(0))
    pairing.add_ship_attitude(SAMPLE, (0.3, 0.0))        # of sample 1, before the step 0 -> 1
    assert pairing.next_step() is None
    pairing.add_ship_attitude(0, (0.1, 0.0))
    assert pairing.next_step()[1] == (0.1, 0.0)
    pairing.add_command(valve(1))
    assert pairing.next_step()[1:] == ((0.3, 0.0), 2 * SAMPLE)     # kept for the step from 1


def test_the_platform_pose_of_a_stamp_waits_for_its_leg_state_and_its_ship_pose_in_either_order():
    pairing = LockstepPairing(SAMPLE, 0)
    lengths = np.full(6, 0.9)
    pairing.add_leg_lengths(0, lengths)
    assert pairing.platform_due(0) is None
    pairing.add_ship_attitude(0, (0.1, 0.0))
    got_lengths, attitude = pairing.platform_due(0)
    assert got_lengths is lengths and attitude == (0.1, 0.0)
    assert pairing.platform_due(0) is None                  # published once
    pairing.add_command(valve(0))
    assert pairing.next_step() is not None                  # its ship pose was kept for the step
    pairing.add_ship_attitude(SAMPLE, (0.2, 0.0))           # the ship pose first this time
    assert pairing.platform_due(SAMPLE) is None
    pairing.add_leg_lengths(SAMPLE, lengths)
    assert pairing.platform_due(SAMPLE)[1] == (0.2, 0.0)


def test_a_chain_of_samples_in_every_arrival_order_steps_once_per_sample_in_order():
    """Each sample k brings command k and ship pose k (in random order); the plant steps to k+1 exactly
    once each, on the command and pose of k."""
    rng = np.random.default_rng(0)
    pairing = LockstepPairing(SAMPLE, 0)
    steps = []
    for k in range(50):
        arrivals = [('command', k), ('pose', k)]
        rng.shuffle(arrivals)
        for kind, j in arrivals:
            if kind == 'command':
                pairing.add_command(valve(j))
            else:
                pairing.add_ship_attitude(j * SAMPLE, (0.001 * j, 0.0))
            due = pairing.next_step()
            if due is not None:
                steps.append(due)
    assert [to for _, _, to in steps] == [(k + 1) * SAMPLE for k in range(50)]
    for k, (u, attitude, _) in enumerate(steps):
        np.testing.assert_array_equal(u, valve(k))
        assert attitude == (0.001 * k, 0.0)
    assert len(pairing.ship_attitude) == 0                  # nothing piles up


# --- real time ----------------------------------------------------------------------------------

def tick_at(k: int) -> int:
    """The tick before sample k + 1, due to apply command k."""
    return T0 + (k + 1) * SAMPLE - LEAD


def test_a_tick_applies_the_newest_command_and_holds_once_commands_are_silent_past_the_timeout():
    ticks = TickPolicy(SAMPLE, LEAD, TIMEOUT)
    u, held = ticks.tick(tick_at(0))
    assert held and not ticks.commanded and np.all(u == 0)        # nothing yet: zero
    ticks.take(valve(0), T0, T0 + MS)
    u, held = ticks.tick(tick_at(0))
    assert not held and ticks.commanded
    np.testing.assert_array_equal(u, valve(0))
    # Silence: applied up to the timeout after its arrival, zero after it.
    assert not ticks.tick(T0 + MS + TIMEOUT)[1]
    u, held = ticks.tick(T0 + MS + TIMEOUT + 1)
    assert held and np.all(u == 0) and ticks.holds == 2


def test_a_tick_that_applies_a_command_a_sample_old_or_more_is_late():
    ticks = TickPolicy(SAMPLE, LEAD, TIMEOUT)
    ticks.take(valve(0), T0, T0 + MS)
    ticks.tick(tick_at(0))                                  # its own tick: on time
    assert ticks.late_ticks == 0
    ticks.tick(T0 + SAMPLE - 1)
    assert ticks.late_ticks == 0
    ticks.tick(tick_at(1))                                  # the tick of sample 1 with command 0
    assert ticks.late_ticks == 1


def test_a_command_is_a_deadline_miss_from_its_tick_on_and_every_latency_is_reported_once():
    ticks = TickPolicy(SAMPLE, LEAD, TIMEOUT)
    deadline = T0 + SAMPLE - LEAD
    ticks.command_came(T0, deadline - 1, stale=False)
    assert ticks.deadline_misses == 0
    ticks.command_came(T0, deadline, stale=False)           # at the tick the tick has run
    ticks.command_came(T0 + SAMPLE, T0 + SAMPLE, stale=True)     # the gate found its tick passed
    assert ticks.deadline_misses == 2
    values = ticks.latency_values()
    pairs = [tuple(map(int, p.split(':'))) for p in values['command_latencies_ns'].split()]
    assert pairs == [(T0, deadline - 1 - T0), (T0, deadline - T0), (T0 + SAMPLE, 0)]
    assert values['latency_ms_p50'] == (deadline - 1 - T0) / MS
    assert ticks.latency_values()['command_latencies_ns'] == ''   # since the last report only


def test_the_platform_pose_uses_each_ship_pose_once():
    ticks = TickPolicy(SAMPLE, LEAD, TIMEOUT)
    assert ticks.take_new_ship_attitude() is None
    for k in range(3):
        ticks.add_ship_attitude((0.01 * k, 0.0), T0 + k * SAMPLE)
    assert ticks.take_new_ship_attitude() == (0.02, 0.0)
    assert ticks.take_new_ship_attitude() is None           # no new ship pose since: no platform pose
    assert ticks.ship_attitude == (0.02, 0.0)               # the next tick still steps on the latest


def test_a_late_tick_steps_on_its_own_samples_command_and_ship_pose():
    """The tick due before sample 1 applies command 0 and ship pose 0 even when its callback runs after
    sample 1's command and pose came (as physics would have had them); a command that came after the
    tick's due time is not its command."""
    ticks = TickPolicy(SAMPLE, LEAD, TIMEOUT)
    ticks.add_ship_attitude((0.1, 0.0), T0)
    ticks.take(valve(0), T0, T0 + MS)
    ticks.add_ship_attitude((0.2, 0.0), T0 + SAMPLE)
    ticks.take(valve(1), T0 + SAMPLE, T0 + SAMPLE + MS)
    assert ticks.scheduled_ns(T0 + SAMPLE + 2 * MS) == tick_at(0)        # its callback, 2 ms into sample 1
    u, held = ticks.tick(T0 + SAMPLE + 2 * MS)
    np.testing.assert_array_equal(u, valve(0))
    assert ticks.tick_attitude == (0.1, 0.0) and not held and ticks.late_ticks == 0
    # Command 2 comes 1 ms after the tick due to apply it: that tick applies command 1, late.
    ticks.add_ship_attitude((0.3, 0.0), T0 + 2 * SAMPLE)
    ticks.take(valve(2), T0 + 2 * SAMPLE, tick_at(2) + MS)
    u, _ = ticks.tick(tick_at(2) + 2 * MS)
    np.testing.assert_array_equal(u, valve(1))
    assert ticks.tick_attitude == (0.3, 0.0) and ticks.late_ticks == 1


def test_the_base_moves_on_with_the_ship_while_commands_or_poses_are_silent():
    """A tick steps the plant on the ship attitude of its own sample even when it holds (the controller
    silent), and carries a silent ship's attitude on by the quadratic through its last three samples, which
    a quadratic motion follows exactly, for EXTRAPOLATED_MAX samples, then held there."""
    from mpmpc_plant.tick_policy import EXTRAPOLATED_MAX

    def motion(k):
        return (0.02 + 0.003 * k - 0.0004 * k * k, -0.01 + 0.001 * k)
    ticks = TickPolicy(SAMPLE, LEAD, TIMEOUT)
    ticks.take(valve(0), T0, T0 + MS)
    for k in range(3):
        ticks.add_ship_attitude(motion(k), T0 + k * SAMPLE)
    for k in range(3, 3 + EXTRAPOLATED_MAX):           # no pose and, past the timeout, no command either
        u, held = ticks.tick(tick_at(k))
        np.testing.assert_allclose(ticks.tick_attitude, motion(k), rtol=0, atol=1e-13)   # rounding grows as k^2
        assert held == (tick_at(k) - (T0 + MS) > TIMEOUT)
    reached = ticks.tick_attitude
    for k in (3 + EXTRAPOLATED_MAX, 10 + EXTRAPOLATED_MAX):     # beyond: held where it got to, no jump back
        ticks.tick(tick_at(k))
        assert ticks.tick_attitude == reached
    # The controller silent, the ship not: a holding tick steps on its own sample's pose.
    ticks.add_ship_attitude((0.5, 0.5), T0 + (4 + EXTRAPOLATED_MAX) * SAMPLE)
    _, held = ticks.tick(tick_at(4 + EXTRAPOLATED_MAX))
    assert held and ticks.tick_attitude == (0.5, 0.5)
    # Two poses apart are no history to carry on: the newest is held.
    gappy = TickPolicy(SAMPLE, LEAD, TIMEOUT)
    for k in (0, 1, 3):
        gappy.add_ship_attitude(motion(k), T0 + k * SAMPLE)
    gappy.tick(tick_at(5))
    assert gappy.tick_attitude == motion(3)
