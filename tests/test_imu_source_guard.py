"""A real IMU driver's stream guarded by what a sensor is (mpmpc_common.input_checks.ImuSourceGuard), without
ROS: synthetic stamp streams, arrival times on a simulated clock [ns]."""
from __future__ import annotations

import numpy as np

from mpmpc_common.input_checks import ARRIVAL_BURST, ImuSourceGuard
from mpmpc_common.parameters import load_parameters

P = 10_000_000            # 100 Hz [ns]
RESTART = 200_000_000     # predictor.stale_timeout_s's kind of silence [ns]


def guard() -> ImuSourceGuard:
    return ImuSourceGuard(P, 0.2, RESTART)


def q(k: int) -> tuple:
    return (0.001 * k, 0.0, 0.0, 1.0)


def test_a_clean_100_hz_stream_with_jitter_and_lost_samples_passes():
    """0.5 ms rms stamp jitter (clipped at 0.95 ms: spacings within 1.9 ms, inside 20 % of 10 ms), arrivals
    0-3 ms after the stamp,
    every 50th sample lost and an exact re-delivery: 2000 samples, no fault."""
    rng = np.random.default_rng(0)
    g = guard()
    for k in range(2000):
        if k % 50 == 49:
            continue
        stamp = k * P + int(np.clip(rng.normal(0, 0.5e6), -0.95e6, 0.95e6))
        now = stamp + int(rng.uniform(0, 3e6))
        assert g.sample(stamp, q(k), now) is None, k
        if k == 700:
            assert g.sample(stamp, q(k), now + 1) == 'duplicate'
    assert g.fault is None and g.duplicates == 1 and g.values()['imu_source_fault'] == 0


def test_a_second_interleaved_stream_faults_at_its_first_sample_and_latches():
    """The genuine stream, then from 2 s a second one 5 ms after each genuine sample (3 deg off): the first
    foreign sample faults (off the cadence), well within 0.1 s, and every later message, genuine ones too,
    returns the fault."""
    g = guard()
    first_foreign = None
    for k in range(400):
        assert g.sample(k * P, q(k), k * P + 1_000_000) in (None, g.fault)
        if k >= 200:
            stamp = k * P + 5_000_000
            first_foreign = first_foreign or stamp
            g.sample(stamp, (0.026, 0.0, 0.0, 0.9997), stamp + 1_000_000)
    assert g.fault == 'off_cadence' and g.fault_stamp_ns == first_foreign
    assert g.fault_arrival_ns - first_foreign <= 100_000_000
    assert g.sample(400 * P, q(400), 400 * P) == 'off_cadence'       # latched: a clean sample too
    assert g.values()['imu_source_fault'] == 1 and g.values()['imu_fault_at_ns'] == g.fault_arrival_ns


def test_a_second_stream_behind_the_first_is_not_monotonic():
    g = guard()
    for k in range(10):
        g.sample(k * P, q(k), k * P)
    assert g.sample(5 * P, q(5), 10 * P) == 'not_monotonic'


def test_the_same_stamp_with_other_content_is_a_second_source():
    """A copy of a sample is a re-delivery (dropped, no fault); the same stamp with other values is not."""
    g = guard()
    g.sample(0, q(0), 0)
    g.sample(P, q(1), P)
    assert g.sample(P, q(1), P + 100) == 'duplicate' and g.fault is None
    assert g.sample(P, (0.026, 0.0, 0.0, 0.9997), P + 200) == 'duplicate_content' and g.fault == 'duplicate_content'


def test_a_rate_beyond_the_period_faults_within_the_burst():
    """Samples on the grid but arriving twice a period (a second source replaying the stamps ahead, or a
    driver gone wrong): the arrival budget (ARRIVAL_BURST, one more a period) runs out within a few
    periods. A backlog of ARRIVAL_BURST at once after a pause passes."""
    g = guard()
    for k in range(ARRIVAL_BURST):                      # a backlog delivered at once
        assert g.sample(k * P, q(k), 10 * P) is None
    g = guard()
    faulted_at = None
    for k in range(100):
        now = k * P // 2                               # 200 Hz arrivals of 100 Hz stamps
        if g.sample(k * P, q(k), now) is not None:
            faulted_at = now
            break
    assert g.fault == 'rate' and faulted_at <= 100_000_000


def test_a_spacing_of_whole_periods_within_the_tolerance_passes_and_off_it_faults():
    """Hand numbers: 20 % of 10 ms is 2 ms. 30 ms +- 2 ms is three periods (two samples lost); 32.5 ms is not;
    a silence longer than the restart time starts the cadence anew (the predictor restarts)."""
    g = guard()
    g.sample(0, q(0), 0)
    assert g.sample(32_000_000, q(1), 32_000_000) is None
    assert g.sample(32_000_000 + RESTART + 3_300_000, q(2), 32_000_000 + RESTART + 3_300_000) is None
    assert g.sample(32_000_000 + RESTART + 3_300_000 + 12_500_000, q(3), 10**9) == 'off_cadence'


def test_a_second_publisher_on_the_graph_is_the_fault_too():
    g = guard()
    g.sample(0, q(0), 0)
    g.raise_fault('publishers', None, 5 * P)
    g.raise_fault('off_cadence', 1, 6 * P)            # the first fault is the one kept
    assert g.fault == 'publishers' and g.fault_arrival_ns == 5 * P and g.sample(P, q(1), P) == 'publishers'


def test_the_defaults_keep_the_signed_simulated_imu():
    p = load_parameters(None)
    assert p['safety.imu_source'] == 'simulated' and p['safety.imu_period_tolerance'] == 0.2
