"""The ship's real-time sample clock: which sample each tick publishes."""
import pytest

from mpmpc_recording.run_decoder import sea_steps
from mpmpc_ship_sim.sample_clock import RealTimeSampleClock

DT = 10_000_000       # 10 ms [ns]
T0 = 1_765_000_000_000_000_000 + 3 * DT     # a system-clock time on the grid


def test_ticks_on_time_number_the_samples_from_the_first():
    clock = RealTimeSampleClock(DT, 49)
    ticks = [clock.tick(T0 + k * DT + 40_000) for k in range(5)]     # 40 us timer wake-up latency
    assert ticks == [[(k, T0 + k * DT)] for k in range(5)]
    assert clock.first_stamp_ns == T0 and clock.late == clock.skipped == 0


def test_a_late_tick_keeps_its_samples_stamp_and_catches_up_on_the_ones_it_missed():
    clock = RealTimeSampleClock(DT, 2)
    clock.tick(T0)
    assert clock.tick(T0 + DT + DT - 1) == [(1, T0 + DT)]          # 1 ns short of the next grid point
    # No tick in sample 2's period: it comes first, with its own stamp.
    assert clock.tick(T0 + 3 * DT + 5) == [(2, T0 + 2 * DT), (3, T0 + 3 * DT)]
    assert (clock.late, clock.skipped) == (1, 0)
    # Three missed, two caught up: the oldest is skipped.
    assert clock.tick(T0 + 7 * DT) == [(5, T0 + 5 * DT), (6, T0 + 6 * DT), (7, T0 + 7 * DT)]
    assert (clock.late, clock.skipped) == (3, 1)
    no_catch_up = RealTimeSampleClock(DT, 0)
    no_catch_up.tick(T0)
    assert no_catch_up.tick(T0 + 4 * DT) == [(4, T0 + 4 * DT)] and no_catch_up.skipped == 3


def test_stamps_increase_even_when_a_tick_comes_early():
    clock = RealTimeSampleClock(DT, 49)
    clock.tick(T0 + 2)
    assert clock.tick(T0 + DT - 3) == [(1, T0 + DT)]       # early by 3 ns: the next sample, not a repeat
    assert clock.tick(T0 + 2 * DT + 1) == [(2, T0 + 2 * DT)]
    assert clock.late == clock.skipped == 0


def test_a_sample_period_must_be_positive_and_the_catch_up_not_negative():
    with pytest.raises(ValueError, match='sample_time_ns'):
        RealTimeSampleClock(0, 49)
    with pytest.raises(ValueError, match='catch_up_samples'):
        RealTimeSampleClock(DT, -1)


def test_the_launcher_places_the_ships_samples_back_at_their_index():
    clock = RealTimeSampleClock(DT, 1)
    lateness = [40_000, 2_000_000, DT + 1_000, 50_000, 3 * DT, 0, 9_000_000]       # two ticks miss samples
    ticks = [sample for i, late in enumerate(lateness) for sample in clock.tick(T0 + i * DT + late)]
    assert clock.late == 2 and clock.skipped == 1        # samples 2 and 6 late, 5 skipped
    recorded = ticks[2:]                    # the launcher starts recording at the third sample
    steps = sea_steps([stamp for _, stamp in recorded], clock.first_stamp_ns, DT, len(recorded) + 2)
    assert steps.tolist()[:len(recorded)] == [k for k, _ in recorded]
    assert steps.tolist()[len(recorded):] == [recorded[-1][0] + 1, recorded[-1][0] + 2]   # not received
    assert sea_steps([], None, DT, 3).tolist() == [0, 1, 2]
