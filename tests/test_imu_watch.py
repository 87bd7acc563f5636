"""ImuWatch: when the IMU counts as silent and when a sample restarts the predictor, on made-up times."""
from mpmpc_predictor.imu_watch import ImuWatch

MS = 1_000_000
TIMEOUT = 300 * MS
T0 = 5_000 * MS


def test_the_imu_is_silent_from_the_timeout_after_the_last_arrival_on_once():
    watch = ImuWatch(TIMEOUT)
    assert not watch.went_silent(T0 + 10 * TIMEOUT)         # never heard: nothing to be silent about
    watch.sample(T0, T0 + MS)
    assert not watch.went_silent(T0 + MS + TIMEOUT - 1)
    assert watch.went_silent(T0 + MS + TIMEOUT) and watch.stale
    assert not watch.went_silent(T0 + MS + 2 * TIMEOUT)     # said once


def test_a_sample_stamped_more_than_the_timeout_after_the_last_restarts_the_predictor():
    watch = ImuWatch(TIMEOUT)
    assert watch.sample(T0, T0) == (False, False)           # the first sample restarts nothing
    assert watch.sample(T0 + TIMEOUT, T0 + TIMEOUT) == (False, False)     # a gap of the timeout: no
    assert watch.sample(T0 + 2 * TIMEOUT + 1, T0 + TIMEOUT) == (True, False)   # by the stamps, not arrival


def test_a_sample_after_a_stale_spell_ends_it_and_restarts():
    watch = ImuWatch(TIMEOUT)
    watch.sample(T0, T0)
    assert watch.went_silent(T0 + TIMEOUT)
    assert watch.sample(T0 + 2 * TIMEOUT, T0 + 2 * TIMEOUT) == (True, True)
    assert not watch.stale
    assert not watch.went_silent(T0 + 3 * TIMEOUT - 1) and watch.went_silent(T0 + 3 * TIMEOUT)
