"""Ship motion and IMU models (mpmpc_ship_sim) against analytic and statistical facts."""
import math
import warnings

import numpy as np
import pytest
from scipy import integrate, optimize, signal

from mpmpc_common.parameters import measurement_variance
from mpmpc_ship_sim.imu import ImuSensor
from mpmpc_ship_sim.ship_motion import ShipMotion, ship_rngs
from mpmpc_ship_sim.ship_response import SecondOrderRao
from mpmpc_ship_sim.ship_samples import ShipSamples
from mpmpc_ship_sim.wave_spectrum import GRAVITY_MPS2, encounter_frequency, ittc_spectrum

HS, T1 = 2.1, 5.4
A_ITTC = 173.0 * HS ** 2 / T1 ** 4
B_ITTC = 691.0 / T1 ** 4
LONG_RECORD_S = 20000.0
LONG_RECORD_DT = 0.25          # Nyquist 12.6 rad/s, far above the 3.5 rad/s band edge


@pytest.fixture(scope='module')
def long_record(params):
    motion = ShipMotion.from_params(params, ship_rngs(3)[0])
    t = np.arange(0.0, LONG_RECORD_S, LONG_RECORD_DT)
    return motion, motion.attitude_series(t), motion.wave_elevation(t)


def spectrum(w):
    return float(ittc_spectrum(w, HS, T1))


def band_moments(density, params):
    """Integral over the realisation band of density and of density^2."""
    band = (params['sea.omega_min_rad_s'], params['sea.omega_max_rad_s'])
    m0 = integrate.quad(density, *band, limit=200, epsrel=1e-10)[0]
    m_sq = integrate.quad(lambda w: density(w) ** 2, *band, limit=200, epsrel=1e-10)[0]
    return m0, m_sq


def variance_tolerance(m0, m_sq, duration):
    """Three standard deviations of the relative error of a record's variance.

    For a Gaussian process the sample variance over a record of length T has
    variance (2 pi / T) integral S^2 d omega. A random-phase sum with fixed
    amplitudes whose bin spacing is resolved by T (2 pi / d_omega ~ 500 s here)
    fluctuates less, so this is a conservative bound; the frequency jitter's
    Riemann-sum error is orders of magnitude smaller.
    """
    return 3.0 * math.sqrt(2.0 * math.pi * m_sq / duration) / m0


# --- spectrum ---------------------------------------------------------------

def test_spectrum_area_matches_closed_form_and_hs_squared_over_16():
    peak = (0.8 * B_ITTC) ** 0.25
    m0 = integrate.quad(spectrum, 0.0, peak, epsrel=1e-12)[0] + \
        integrate.quad(spectrum, peak, np.inf, epsrel=1e-12)[0]
    assert m0 == pytest.approx(A_ITTC / (4.0 * B_ITTC), rel=1e-9)
    assert abs(m0 / (HS ** 2 / 16.0) - 1.0) < 0.005


def test_spectrum_peak_at_analytic_frequency():
    res = optimize.minimize_scalar(lambda w: -spectrum(w), bounds=(0.3, 3.0), method='bounded',
                                   options={'xatol': 1e-12})
    assert res.x == pytest.approx((4.0 * B_ITTC / 5.0) ** 0.25, rel=1e-6)


@pytest.mark.parametrize('period', [3.0, 5.4, 12.0])
def test_period_parameter_is_the_mean_period(period):
    # 2 pi m0 / m1 is the definition of the mean period T1.
    def s(w):
        return float(ittc_spectrum(w, HS, period))
    m0 = integrate.quad(s, 0.0, np.inf, limit=200)[0]
    m1 = integrate.quad(lambda w: w * s(w), 0.0, np.inf, limit=200)[0]
    assert 2.0 * math.pi * m0 / m1 == pytest.approx(period, rel=1e-3)


def test_spectrum_is_zero_without_warnings_at_and_below_zero_frequency():
    with warnings.catch_warnings():
        warnings.simplefilter('error')
        values = ittc_spectrum(np.array([-1.0, 0.0, 1e-300, 1e-3]), HS, T1)
    np.testing.assert_array_equal(values, 0.0)
    assert ittc_spectrum(np.ones((2, 3)), HS, T1).shape == (2, 3)


# --- encounter frequency and RAO ----------------------------------------------

def test_encounter_frequency_is_wave_frequency_at_zero_speed():
    w = np.linspace(0.1, 4.0, 50)
    np.testing.assert_array_equal(encounter_frequency(w, 0.0, math.radians(165.0)), w)


def test_encounter_frequency_doppler_shift():
    w = np.linspace(0.1, 4.0, 50)
    k = w ** 2 / GRAVITY_MPS2          # deep-water wave number
    # Head sea: the ship runs into the waves at U relative to the wave frame.
    np.testing.assert_allclose(encounter_frequency(w, 5.0, math.pi), w + 5.0 * k, rtol=1e-14)
    np.testing.assert_allclose(encounter_frequency(w, 5.0, 0.5 * math.pi), w, rtol=1e-14)


def test_rao_low_frequency_follows_wave_slope():
    rao = SecondOrderRao(natural_period_s=8.0, damping_ratio=0.1, gain=0.7)
    w = np.array([0.05, 0.1])
    r = rao.response(w, 1e-6 * w, 0.5)
    np.testing.assert_allclose(np.abs(r), 0.7 * 0.5 * w ** 2 / GRAVITY_MPS2, rtol=1e-9)
    np.testing.assert_allclose(np.angle(r), 0.0, atol=1e-6)


def test_rao_resonance_amplification_and_phase():
    rao = SecondOrderRao(natural_period_s=8.0, damping_ratio=0.1, gain=1.0)
    wn = 2.0 * math.pi / 8.0
    h = rao.response(wn, wn, 1.0) / (wn ** 2 / GRAVITY_MPS2)
    assert abs(h) == pytest.approx(1.0 / (2.0 * 0.1), rel=1e-12)
    assert np.angle(h) == pytest.approx(-0.5 * math.pi, abs=1e-12)
    far = rao.response(50.0 * wn, 50.0 * wn, 1.0)
    assert np.angle(far) == pytest.approx(-math.pi, abs=0.01)
    # A real system: negative encounter frequency gives the conjugate response.
    assert rao.response(1.0, -0.4, 1.0) == pytest.approx(np.conj(rao.response(1.0, 0.4, 1.0)), rel=1e-15)


@pytest.mark.parametrize('args', [(0.0, 0.1, 1.0), (8.0, 0.0, 1.0), (8.0, 0.1, -1.0)])
def test_rao_rejects_invalid_parameters(args):
    with pytest.raises(ValueError):
        SecondOrderRao(*args)


# --- realisation ---------------------------------------------------------------

def independent_rao_power(w, period, zeta, gain, factor):
    """|RAO|^2 written out from the model definition, at zero speed."""
    r = w / (2.0 * math.pi / period)
    return (gain * factor * w ** 2 / 9.80665) ** 2 / ((1.0 - r ** 2) ** 2 + (2.0 * zeta * r) ** 2)


def test_default_gains_give_target_rms(params):
    motion = ShipMotion.from_params(params, ship_rngs(0)[0])
    chi = math.radians(params['sea.heading_deg'])
    w = np.linspace(params['sea.omega_min_rad_s'], params['sea.omega_max_rad_s'], 400001)
    s = ittc_spectrum(w, HS, T1)
    expected = []
    for dof, factor in (('roll', abs(math.sin(chi))), ('pitch', abs(math.cos(chi)))):
        power = independent_rao_power(w, params[f'ship.{dof}.natural_period_s'],
                                      params[f'ship.{dof}.damping_ratio'], params[f'ship.{dof}.gain'], factor)
        expected.append(math.sqrt(integrate.trapezoid(power * s, w)))
    roll, pitch = motion.analytic_rms()
    assert roll == pytest.approx(expected[0], rel=1e-6)
    assert pitch == pytest.approx(expected[1], rel=1e-6)
    # The gains are rounded to 4 significant digits.
    assert math.degrees(roll) == pytest.approx(1.5, rel=1e-3)
    assert math.degrees(pitch) == pytest.approx(1.0, rel=1e-3)


def test_analytic_rms_scales_with_heading_factor(params):
    rms = {}
    for heading in (150.0, 165.0):
        p = dict(params, **{'sea.heading_deg': heading})
        rms[heading] = ShipMotion.from_params(p, ship_rngs(0)[0]).analytic_rms()
    chi150, chi165 = math.radians(150.0), math.radians(165.0)
    assert rms[150.0][0] / rms[165.0][0] == pytest.approx(math.sin(chi150) / math.sin(chi165), rel=1e-8)
    assert rms[150.0][1] / rms[165.0][1] == pytest.approx(math.cos(chi150) / math.cos(chi165), rel=1e-8)


@pytest.mark.slow
def test_long_record_elevation_variance_matches_band_area(params, long_record):
    _, _, eta = long_record
    m0, m_sq = band_moments(spectrum, params)
    assert np.var(eta) == pytest.approx(m0, rel=variance_tolerance(m0, m_sq, LONG_RECORD_S))


@pytest.mark.slow
def test_long_record_attitude_rms_matches_spectrum(params, long_record):
    motion, att, _ = long_record
    chi = math.radians(params['sea.heading_deg'])
    targets = (math.radians(1.5), math.radians(1.0))
    for k, (dof, factor) in enumerate((('roll', abs(math.sin(chi))), ('pitch', abs(math.cos(chi))))):
        def density(w, dof=dof, factor=factor):
            return independent_rao_power(w, params[f'ship.{dof}.natural_period_s'],
                                         params[f'ship.{dof}.damping_ratio'], params[f'ship.{dof}.gain'],
                                         factor) * spectrum(w)
        m0, m_sq = band_moments(density, params)
        # The relative rms error is half the relative variance error.
        tol = 0.5 * variance_tolerance(m0, m_sq, LONG_RECORD_S)
        rms = math.sqrt(np.mean(att[:, k] ** 2))
        assert rms == pytest.approx(motion.analytic_rms()[k], rel=tol)
        assert rms == pytest.approx(targets[k], rel=tol + 1e-3)


@pytest.mark.parametrize('speed', [0.0, 5.0])
def test_elevation_zero_crossing_rate_follows_rice_formula(params, speed):
    # Rice: up-crossing rate = sqrt(m2 / m0) / (2 pi), m2 taken over the encounter frequency.
    p = dict(params, **{'ship.speed_mps': speed})
    motion = ShipMotion.from_params(p, ship_rngs(5)[0])
    duration = 10000.0
    eta = motion.wave_elevation(np.arange(0.0, duration, 0.1))
    crossings = np.count_nonzero((eta[:-1] < 0.0) & (eta[1:] >= 0.0))
    chi = math.radians(p['sea.heading_deg'])

    def encounter_power(w):
        return (w - w ** 2 * speed * math.cos(chi) / 9.80665) ** 2 * spectrum(w)
    m0 = band_moments(spectrum, p)[0]
    m2 = band_moments(encounter_power, p)[0]
    expected = duration * math.sqrt(m2 / m0) / (2.0 * math.pi)
    # Three Poisson standard deviations; wave crossings are more regular than Poisson.
    assert crossings == pytest.approx(expected, abs=3.0 * math.sqrt(expected))


def test_jittered_frequencies_avoid_a_periodic_record(params):
    # On a regular grid the analytic signal repeats after 2 pi / d_omega up to a
    # constant phase (coherence 1); jittered frequencies decorrelate it.
    motion = ShipMotion.from_params(params, ship_rngs(1)[0])
    d_omega = (params['sea.omega_max_rad_s'] - params['sea.omega_min_rad_s']) / params['sea.n_harmonics']
    t = np.arange(0.0, 2000.0, 0.25)
    z1 = signal.hilbert(motion.wave_elevation(t))
    z2 = signal.hilbert(motion.wave_elevation(t + 2.0 * math.pi / d_omega))
    coherence = abs(np.vdot(z1, z2)) / (np.linalg.norm(z1) * np.linalg.norm(z2))
    assert coherence < 0.3


def test_same_seed_same_sea_other_seed_other_sea(params):
    t = np.arange(0.0, 200.0, 0.01)
    first = ShipMotion.from_params(params, ship_rngs(11)[0]).attitude_series(t)
    again = ShipMotion.from_params(params, ship_rngs(11)[0]).attitude_series(t)
    other = ShipMotion.from_params(params, ship_rngs(12)[0]).attitude_series(t)
    np.testing.assert_array_equal(first, again)
    assert np.sqrt(np.mean((first - other) ** 2)) > 0.5 * np.sqrt(np.mean(first ** 2))


def test_ship_rngs_streams_are_reproducible_and_distinct():
    a_sea, a_imu = ship_rngs(4)
    b_sea, b_imu = ship_rngs(4)
    draws = [g.random(8) for g in (a_sea, a_imu, b_sea, b_imu)]
    np.testing.assert_array_equal(draws[0], draws[2])
    np.testing.assert_array_equal(draws[1], draws[3])
    assert not np.array_equal(draws[0], draws[1])
    assert not np.array_equal(ship_rngs(5)[0].random(8), draws[0])


def test_attitude_matches_attitude_series(params):
    motion = ShipMotion.from_params(params, ship_rngs(2)[0])
    t = np.concatenate((np.arange(0.0, 5.0, 0.01), np.random.default_rng(0).uniform(0.0, 1e5, 500)))
    series = motion.attitude_series(t)
    single = np.array([motion.attitude(float(tk)) for tk in t])
    assert series.shape == (t.size, 2)
    assert np.max(np.abs(series - single)) <= 1e-15


def test_ship_samples_are_the_attitude_at_their_time(params):
    """The turned phasors against the cosines of ``attitude`` (an independent evaluation): sample after
    sample and by jumps, to the rounding of omega t an hour in."""
    motion = ShipMotion.from_params(params, ship_rngs(4)[0])
    dt = params['timing.sample_time_s']
    samples = ShipSamples(motion, dt)
    steps = np.concatenate((np.arange(0, 700), np.random.default_rng(2).integers(0, 360_000, 300)))
    found = np.array([samples.attitude(int(k)) for k in steps])
    expected = motion.attitude_series(steps * dt)
    assert np.abs(expected).max() > 0.01                       # a sea that moves the ship
    assert np.max(np.abs(found[:700] - expected[:700])) <= 2e-15
    assert np.max(np.abs(found - expected)) <= 1e-13


def test_a_ship_sample_is_the_same_however_it_is_reached(params):
    """Sample k bit for bit, reached from k - 1 or by a jump (a real-time tick skips samples)."""
    motion = ShipMotion.from_params(params, ship_rngs(6)[0])
    in_order = ShipSamples(motion, 0.01)
    expected = [in_order.attitude(k) for k in range(600)]
    jumping = ShipSamples(motion, 0.01)
    for k in [*np.random.default_rng(3).permutation(600)[:200], 599, 0, 0, 257, 256, 255]:
        assert jumping.attitude(int(k)) == expected[k]
    with pytest.raises(ValueError):
        jumping.attitude(-1)
    with pytest.raises(ValueError):
        ShipSamples(motion, 0.0)


def test_realisation_rejects_an_empty_band(params):
    rao = SecondOrderRao(8.0, 0.1, 1.0)
    with pytest.raises(ValueError):
        ShipMotion(HS, T1, math.pi, 0.0, rao, rao, 16, 2.0, 1.0, np.random.default_rng(0))


# --- IMU -------------------------------------------------------------------------

def imu_noise(params, seed, n):
    imu = ImuSensor.from_params(params, ship_rngs(seed)[1])
    return np.array([imu.measure(0.3, -0.2, k) for k in range(n)]) - (0.3, -0.2)


def test_imu_noise_is_uniform_within_bounds(params):
    a = math.radians(params['imu.noise_deg'])
    n = 100000
    noise = imu_noise(params, 8, n)
    # Subtracting the truth loses up to 1 ulp of 0.3.
    assert np.all(np.abs(noise) <= a + 1e-16)
    assert np.all(np.abs(noise.mean(axis=0)) < 5.0 * a / math.sqrt(3.0 * n))
    # Var(u^2) = a^4 / 5 - a^4 / 9 for u uniform in [-a, a].
    np.testing.assert_allclose(noise.var(axis=0), a ** 2 / 3.0, atol=5.0 * a ** 2 * math.sqrt(4.0 / 45.0 / n))
    assert abs(np.corrcoef(noise.T)[0, 1]) < 5.0 / math.sqrt(n)
    assert np.max(np.abs(noise)) > 0.99 * a


def test_imu_noise_reproducible_by_seed(params):
    np.testing.assert_array_equal(imu_noise(params, 9, 10000), imu_noise(params, 9, 10000))
    assert not np.array_equal(imu_noise(params, 9, 100), imu_noise(params, 10, 100))


def test_imu_options_quantise_bias_and_drop_without_changing_the_noise(params):
    # Resolution q: every output a multiple of q, within q/2 of truth + bias + the same noise as without the
    # options; the drops (their own seeded stream) leave the noise of the other samples as it was.
    seed, n = 11, 20000
    p = dict(params, **{'sea.seed': seed, 'imu.resolution_deg': 0.01, 'imu.bias_deg': [0.05, -0.1],
                        'imu.drop_probability': 0.02})
    plain = ImuSensor.from_params(dict(params, **{'sea.seed': seed}), ship_rngs(seed)[1])
    sensor = ImuSensor.from_params(p, ship_rngs(seed)[1])
    truth = np.column_stack((0.3 * np.sin(0.01 * np.arange(n)), -0.2 * np.cos(0.013 * np.arange(n))))
    reference = np.array([plain.measure(*x, k) for k, x in enumerate(truth)])
    out = np.array([sensor.measure(*x, k) for k, x in enumerate(truth)])
    missing = np.isnan(out).any(axis=1)
    assert np.array_equal(np.isnan(out[:, 0]), np.isnan(out[:, 1])) and sensor.dropped == missing.sum()
    assert abs(missing.mean() - 0.02) < 5 * math.sqrt(0.02 * 0.98 / n)
    q = math.radians(0.01)
    kept = out[~missing]
    np.testing.assert_allclose(kept / q, np.round(kept / q), rtol=0, atol=1e-9)
    expected = reference[~missing] + np.radians([0.05, -0.1])
    assert np.all(np.abs(kept - expected) <= q / 2 + 1e-15)
    # The same seed drops the same samples; another seed other ones.
    again = ImuSensor.from_params(p, ship_rngs(seed)[1])
    np.testing.assert_array_equal(np.isnan([again.measure(*x, k)[0] for k, x in enumerate(truth)]), missing)
    other = ImuSensor.from_params(dict(p, **{'sea.seed': seed + 1}), ship_rngs(seed + 1)[1])
    assert not np.array_equal(np.isnan([other.measure(*x, k)[0] for k, x in enumerate(truth)]), missing)


def test_a_samples_noise_and_drop_do_not_depend_on_the_samples_skipped(params):
    # A real-time ship skips samples when its timer is late: the samples it measures still get the noise
    # and the drops the offline simulator gives them, also across the blocks the noise is drawn in.
    p = dict(params, **{'sea.seed': 13, 'imu.drop_probability': 0.05})
    truth = np.column_stack((0.3 * np.sin(0.01 * np.arange(20000)), -0.2 * np.cos(0.013 * np.arange(20000))))
    every = ImuSensor.from_params(p, ship_rngs(13)[1])
    sequential = np.array([every.measure(*x, k) for k, x in enumerate(truth)])
    skipping = ImuSensor.from_params(p, ship_rngs(13)[1])
    rng = np.random.default_rng(0)
    taken = np.sort(rng.choice(len(truth), 300, replace=False))
    taken = np.concatenate([taken, [4095, 4096, 12287, 16384]])      # block edges, and two blocks skipped whole
    taken = np.unique(taken[taken < len(truth)])
    measured = np.array([skipping.measure(*truth[k], k) for k in taken])
    np.testing.assert_array_equal(measured, sequential[taken])
    assert np.isnan(measured).any() and skipping.dropped == np.isnan(measured[:, 0]).sum()
    with pytest.raises(ValueError, match='before the noise drawn already'):
        skipping.measure(0.0, 0.0, 100)
    with pytest.raises(ValueError, match='sample -1 lies before'):
        ImuSensor.from_params(p, ship_rngs(13)[1]).measure(0.0, 0.0, -1)


@pytest.mark.parametrize('resolution_deg', [0.0, 0.02])
def test_measurement_variance_is_the_variance_of_the_imu_error(params, resolution_deg):
    # The IMU's reported covariance (and the Kalman filter's R): the error's variance, noise plus rounding.
    p = dict(params, **{'imu.resolution_deg': resolution_deg})
    n = 100000
    sensor = ImuSensor.from_params(p, ship_rngs(12)[1])
    truth = 0.3 * np.sin(0.0123 * np.arange(n))
    error = np.array([sensor.measure(x, 0.0, k)[0] for k, x in enumerate(truth)]) - truth
    np.testing.assert_allclose(error.var(), measurement_variance(p), rtol=0.02)
