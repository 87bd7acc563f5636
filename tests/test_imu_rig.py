"""The rig-grade IMU (issue 26): first-order Gauss-Markov coloured noise, output latency, the noise-free sensed
attitude and its score, and the predictor told the latency."""
import math

import numpy as np
import pytest

from mpmpc_analysis import metrics
from mpmpc_analysis.offline_sim import run
from mpmpc_common.geometry import PlatformGeometry
from mpmpc_common.kinematics import stabilizing_leg_lengths
from mpmpc_common.parameters import ParameterError, load_parameters
from mpmpc_predictor.motion_predictor import MotionPredictor
from mpmpc_ship_sim.imu import _NOISE_BLOCK_SAMPLES, ImuSensor
from mpmpc_ship_sim.ship_motion import ShipMotion, ship_rngs
from mpmpc_ship_sim.ship_samples import ShipSamples

SIGMA_DEG, TAU_S = 0.01, 0.5


def rig_params(params, **extra):
    return dict(params, **{'imu.markov_sigma_deg': SIGMA_DEG, 'imu.markov_time_constant_s': TAU_S, **extra})


def sensor(p, seed):
    return ImuSensor.from_params(dict(p, **{'sea.seed': seed}), ship_rngs(seed)[1])


def sine_truth(n):
    k = np.arange(n)
    return np.column_stack((0.03 * np.sin(0.011 * k), -0.02 * np.cos(0.0073 * k + 0.4)))


# --- Gauss-Markov noise --------------------------------------------------------------------

def test_gauss_markov_is_the_recursion_from_its_own_stream_with_a_stationary_start(params):
    # Hand recomputation of the first block: b(0) = sigma w(0), b(k) = phi b(k-1) + sigma sqrt(1 - phi^2) w(k),
    # w standard normal (roll, pitch interleaved) from child 3 of SeedSequence(sea.seed).
    seed, n = 21, 3000
    imu = sensor(rig_params(params), seed)
    got = np.array([imu.markov_noise(k) for k in range(n)])
    sigma, phi = math.radians(SIGMA_DEG), math.exp(-params['timing.sample_time_s'] / TAU_S)
    w = np.random.default_rng(np.random.SeedSequence(seed).spawn(4)[3]).standard_normal((_NOISE_BLOCK_SAMPLES, 2))
    expected = np.empty((n, 2))
    expected[0] = sigma * w[0]
    for k in range(1, n):
        expected[k] = phi * expected[k - 1] + sigma * math.sqrt(1.0 - phi * phi) * w[k]
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12 * sigma)


def test_gauss_markov_variance_and_correlation_time(params):
    # A stationary AR(1) of coefficient phi = exp(-T / tau): variance sigma^2, autocorrelation phi^h. Tolerances:
    # four standard deviations of the estimators for an AR(1) of n samples (Bartlett's formula):
    # var(s^2) / sigma^4 = (2 / n) (1 + phi^2) / (1 - phi^2); var(r_h) = ((1 + phi^2)(1 - phi^2h) / (1 - phi^2)
    # - 2 h phi^2h) / n; var(mean) = sigma^2 (1 + phi) / ((1 - phi) n).
    dt, n = params['timing.sample_time_s'], 400_000             # 4000 s = 8000 tau
    imu = sensor(rig_params(params, **{'imu.noise_deg': 0.0}), 5)
    b = np.array([imu.markov_noise(k) for k in range(n)])
    sigma, phi = math.radians(SIGMA_DEG), math.exp(-dt / TAU_S)
    assert np.all(np.abs(b.mean(axis=0)) < 4.0 * sigma * math.sqrt((1 + phi) / ((1 - phi) * n)))
    np.testing.assert_allclose(b.var(axis=0) / sigma ** 2, 1.0,
                               atol=4.0 * math.sqrt(2.0 / n * (1 + phi ** 2) / (1 - phi ** 2)))
    centred = b - b.mean(axis=0)
    for h in (1, int(round(TAU_S / dt))):                    # one sample, and one correlation time (e^-1)
        r = (centred[h:] * centred[:-h]).sum(axis=0) / (centred ** 2).sum(axis=0)
        p2h = phi ** (2 * h)
        std = math.sqrt(((1 + phi ** 2) * (1 - p2h) / (1 - phi ** 2) - 2 * h * p2h) / n)
        np.testing.assert_allclose(r, phi ** h, atol=4.0 * std)
    # The axes are independent: their correlation's std is sqrt((1 + phi^2) / ((1 - phi^2) n)).
    assert abs(np.corrcoef(b.T)[0, 1]) < 4.0 * math.sqrt((1 + phi ** 2) / ((1 - phi ** 2) * n))


def test_gauss_markov_starts_stationary_across_seeds(params):
    # b(0) ~ N(0, sigma^2) over 2000 seeds: the sample variance within 4 sqrt(2 / m) of sigma^2.
    m = 2000
    start = np.array([sensor(rig_params(params), seed).markov_noise(0) for seed in range(m)])
    sigma = math.radians(SIGMA_DEG)
    np.testing.assert_allclose((start ** 2).mean(axis=0) / sigma ** 2, 1.0, atol=4.0 * math.sqrt(2.0 / m))


def test_white_noise_and_drops_unchanged_when_gauss_markov_is_on(params):
    seed, n = 7, 9000
    base = dict(params, **{'imu.drop_probability': 0.02, 'imu.bias_deg': [0.06, -0.04]})
    plain, coloured = sensor(base, seed), sensor(rig_params(base), seed)
    truth = sine_truth(n)
    a = np.array([plain.measure(*x, k) for k, x in enumerate(truth)])
    b, markov = np.array([(coloured.measure(*x, k), coloured.markov_noise(k))
                          for k, x in enumerate(truth)]).swapaxes(0, 1)
    np.testing.assert_array_equal(np.isnan(a), np.isnan(b))
    kept = ~np.isnan(a[:, 0])
    assert np.abs(markov).max() > 1e-5                            # it is on
    np.testing.assert_allclose(b[kept] - markov[kept], a[kept], rtol=0, atol=1e-17)


def test_a_samples_gauss_markov_noise_does_not_depend_on_the_samples_skipped(params):
    p = rig_params(params, **{'imu.drop_probability': 0.05})
    truth = sine_truth(20000)
    every = sensor(p, 13)
    sequential, sensed = np.array([(every.measure(*x, k), every.sensed(*x, k))
                                   for k, x in enumerate(truth)]).swapaxes(0, 1)
    skipping = sensor(p, 13)
    taken = np.sort(np.random.default_rng(0).choice(len(truth), 300, replace=False))
    taken = np.unique(np.concatenate([taken, [4095, 4096, 12287, 16384]]))    # block edges, two blocks skipped whole
    np.testing.assert_array_equal(np.array([skipping.measure(*truth[k], k) for k in taken]), sequential[taken])
    other = sensor(p, 13)
    np.testing.assert_array_equal(np.array([other.sensed(*truth[k], k) for k in taken]), sensed[taken])
    with pytest.raises(ValueError, match='before the Gauss-Markov noise'):
        other.markov_noise(100)


def test_sensed_is_truth_plus_bias_plus_gauss_markov_and_the_truth_without_them(params):
    truth = sine_truth(500)
    plain = sensor(params, 3)
    assert [plain.sensed(*x, k) for k, x in enumerate(truth)] == [tuple(x) for x in truth.tolist()]
    p = rig_params(params, **{'imu.bias_deg': [0.06, -0.04], 'imu.resolution_deg': 0.01, 'imu.latency_samples': 2})
    imu = sensor(p, 3)
    sensed, markov = np.array([(imu.sensed(*x, k), imu.markov_noise(k)) for k, x in enumerate(truth)]).swapaxes(0, 1)
    np.testing.assert_allclose(sensed, truth + np.radians([0.06, -0.04]) + markov, rtol=0, atol=1e-17)


# --- latency -------------------------------------------------------------------------------

@pytest.fixture(scope='module')
def ship(params):
    return ShipSamples(ShipMotion.from_params(params, ship_rngs(4)[0]), params['timing.sample_time_s'])


@pytest.mark.parametrize('latency', [1, 3])
def test_latency_is_exactly_n_samples_also_when_samples_are_skipped(params, ship, latency):
    # Published at k: the measurement (noise, Gauss-Markov, drops, rounding of the measurement index) of the
    # attitude at max(k - N, 0). A real-time ship that skips samples publishes the same for those it publishes,
    # the skipped attitudes taken from the ship.
    p = rig_params(params, **{'imu.resolution_deg': 0.01, 'imu.drop_probability': 0.02, 'imu.bias_deg': [0.06, 0.0]})
    n = 9000
    truth = [ship.attitude(k) for k in range(n)]
    undelayed = sensor(p, 2)
    reference = np.array([undelayed.measure(*truth[max(k - latency, 0)], max(k - latency, 0)) for k in range(n)])
    delayed = sensor(dict(p, **{'imu.latency_samples': latency}), 2)
    published = np.array([delayed.output(*truth[k], k, ship.attitude) for k in range(n)])
    np.testing.assert_array_equal(published, reference)
    np.testing.assert_array_equal(published[:latency + 1], np.repeat(reference[:1], latency + 1, axis=0))
    asked = []
    skipping = sensor(dict(p, **{'imu.latency_samples': latency}), 2)
    taken = np.unique(np.concatenate([np.sort(np.random.default_rng(1).choice(n, 400, replace=False)), [4096, 4097]]))

    def attitude(k):
        asked.append(k)
        return ship.attitude(k)
    got = np.array([skipping.output(*truth[k], k, attitude) for k in taken])
    np.testing.assert_array_equal(got, reference[taken])
    assert asked                                         # some delayed sample was skipped and asked for


def test_latency_parameters_are_range_checked():
    for name in ('imu.latency_samples', 'predictor.imu_latency_samples'):
        with pytest.raises(ParameterError, match=name):
            load_parameters(overrides={name: -1})
    with pytest.raises(ParameterError, match='imu.markov_time_constant_s'):
        load_parameters(overrides={'imu.markov_time_constant_s': 0.0})


# --- the predictor told the latency ----------------------------------------------------------

def sea_like(n, dt):
    """Noise-free roll and pitch: 12 sinusoids each in 0.5 .. 1.5 rad/s, ~1 deg rms, (n, 2) [rad]."""
    rng = np.random.default_rng(9)
    t = np.arange(n) * dt
    out = np.empty((n, 2))
    for c in (0, 1):
        omega, phase = rng.uniform(0.5, 1.5, 12), rng.uniform(0, 2 * np.pi, 12)
        out[:, c] = np.radians(0.4) * np.sin(np.outer(t, omega) + phase).sum(axis=1)
    return out


@pytest.mark.parametrize('method', [pytest.param('ar', marks=pytest.mark.slow),
                                    pytest.param('kalman', marks=pytest.mark.slow), 'wiener'])
def test_predictor_told_the_latency_forecasts_the_true_attitude(params, method):
    # A pure delay of N samples: the measurement at k is the truth at k - N. Told N, each forecast row j still
    # predicts the truth at k + j; untold, it is about N samples late (an error ~ N T times the rate).
    latency, n = 2, 7000
    dt = params['timing.sample_time_s']
    truth = sea_like(n + latency, dt)
    measured = np.vstack((np.repeat(truth[:1], latency, axis=0), truth[:n - latency]))     # y(k) = s(k - N)
    errors = {}
    for told in (0, latency):
        p = load_parameters(overrides={'predictor.method': method, 'predictor.imu_latency_samples': told})
        predictor = MotionPredictor.from_params(p)
        assert predictor.latency_samples == told
        squares, count = 0.0, 0
        for k in range(n - predictor.horizon):
            f = predictor.update(*measured[k])
            if f is not None and k >= n - 2000:
                assert f.horizon.shape == (predictor.horizon, 2)
                squares += float(((f.horizon - truth[k + 1:k + 1 + predictor.horizon]) ** 2).sum())
                count += f.horizon.size
        errors[told] = math.sqrt(squares / count)
    untold_floor = np.sqrt(np.mean((truth[latency:] - truth[:-latency]) ** 2))      # a pure N-sample lag's error
    assert errors[0] > 0.5 * untold_floor
    assert errors[latency] < 0.2 * errors[0]


# --- offline run and scores -----------------------------------------------------------------------

def test_offline_run_records_the_sensed_attitude_and_scores_against_it(params):
    p = rig_params(params, **{'imu.bias_deg': [0.06, -0.04], 'imu.latency_samples': 1,
                              'predictor.imu_latency_samples': 1, 'sim.settle_s': 1.0})
    duration = 4.0
    log = run(p, 'mpmpc', duration, seed=0)
    # The record is what the IMU gives, sample by sample: the published measurement of k - 1 and the sensed k.
    ship = ShipSamples(ShipMotion.from_params(p, ship_rngs(0)[0]), p['timing.sample_time_s'])
    imu = sensor(p, 0)
    n = len(log.t)
    expected = np.array([imu.sensed(*ship.attitude(k), k) for k in range(n)])
    np.testing.assert_array_equal(log.sensed, expected)
    assert np.abs(log.sensed - log.truth - np.radians([0.06, -0.04])).max() > 1e-5
    np.testing.assert_array_equal(run(p, 'mpmpc', duration, seed=0, pipeline=True).sensed, log.sensed)
    doc = metrics.summarize(p, {'mpmpc': log}, duration, 0)
    tilt, scores = doc['sensor_tilt'], doc['controllers']['mpmpc']
    first = int(math.ceil(p['sim.settle_s'] / p['timing.sample_time_s']))
    error = np.degrees(log.sensed - log.truth)[first:]
    assert tilt['sensed_differs']
    np.testing.assert_allclose([tilt['roll_deg_max'], tilt['pitch_deg_max']], np.abs(error).max(axis=0), rtol=1e-12)
    np.testing.assert_allclose([tilt['roll_deg_rms'], tilt['pitch_deg_rms']], np.sqrt((error ** 2).mean(axis=0)),
                               rtol=1e-12)
    reference = stabilizing_leg_lengths(PlatformGeometry.from_params(p), log.sensed[:, 0], log.sensed[:, 1],
                                        p['ship.rotation_centre_depth_m'])
    leg_error = np.abs(log.legs - reference)[first:] * 1e3
    np.testing.assert_allclose(scores['vs_sensed']['error_max_mm'], leg_error.max(), rtol=1e-12)
    assert 'vs sensed' in metrics.format_table(doc)
    # A replayed sea is sensed as it was recorded: the truth; the score against it is today's.
    replay = run(p, 'mpmpc', duration, seed=0, sea=(log.truth, log.measured))
    np.testing.assert_array_equal(replay.sensed, replay.truth)
    doc = metrics.summarize(p, {'mpmpc': replay}, duration, 0)
    assert not doc['sensor_tilt']['sensed_differs'] and 'vs sensed' not in metrics.format_table(doc)
    assert doc['controllers']['mpmpc']['vs_sensed']['error_max_mm'] == doc['controllers']['mpmpc']['error_max_mm']
