"""Attitude sensor: truth plus uniform noise (paper section II.B), optionally bias, first-order Gauss-Markov
coloured noise, quantisation, dropped samples and an output latency."""
from __future__ import annotations

import math
from typing import Callable, Mapping

import numpy as np
from scipy.signal import lfilter

from mpmpc_common.quaternion import quaternion_from_rpy

# Noise is drawn this many samples at a time; indexing a Python list is far
# cheaper per sample than one generator call.
_NOISE_BLOCK_SAMPLES = 4096


class ImuSensor:
    """Roll/pitch sensor with independent uniform noise in ``[-a, a]`` on each axis.

    The measurement of sample k is ``M(k) = q round((truth(k) + bias + b(k) + noise(k)) / q)`` (q = 0: no
    rounding), or missing (NaN on both axes) with probability ``drop_probability``. ``b`` is first-order
    Gauss-Markov coloured noise on each axis, ``b(k+1) = phi b(k) + sigma sqrt(1 - phi^2) w(k)``,
    ``phi = exp(-T / tau)``, ``w`` standard normal, started stationary (``b(0) ~ N(0, sigma^2)``).
    The noise, the Gauss-Markov noise and the drops come from their own generators, so none depends on
    another being on. Each is drawn in blocks of samples, every block in turn (a skipped one too), so
    sample k's values depend on k alone, not on which samples were measured before it: a real-time ship
    that skips samples measures the others as the offline simulator does.
    With an output latency of N samples the sample published at k is ``M(max(k - N, 0))`` (:meth:`output`).

    Parameters
    ----------
    noise_rad : float
        Noise half-width a [rad], >= 0.
    rng : numpy.random.Generator
        Noise source (e.g. ``ship_rngs(seed)[1]``); the same generator state
        gives the same noise sequence.
    resolution_rad : float
        Output resolution q [rad], >= 0.
    bias_rad : (float, float)
        Constant roll, pitch offset [rad].
    drop_probability : float
        Chance in [0, 1) that a sample is missing.
    drop_rng : numpy.random.Generator or None
        Source of the drops; needed when drop_probability > 0.
    markov_sigma_rad : float
        Stationary standard deviation sigma of the Gauss-Markov noise [rad], >= 0 (0: off).
    markov_time_constant_s : float
        Its correlation time tau [s], > 0.
    sample_time_s : float
        Sample period T [s], > 0.
    markov_rng : numpy.random.Generator or None
        Source of the Gauss-Markov noise; needed when markov_sigma_rad > 0.
    latency_samples : int
        Output latency N [samples], 0 .. ``_NOISE_BLOCK_SAMPLES``.
    """

    def __init__(self, noise_rad: float, rng: np.random.Generator, resolution_rad: float = 0.0,
                 bias_rad: tuple[float, float] = (0.0, 0.0), drop_probability: float = 0.0,
                 drop_rng: np.random.Generator | None = None, markov_sigma_rad: float = 0.0,
                 markov_time_constant_s: float = 1.0, sample_time_s: float = 0.01,
                 markov_rng: np.random.Generator | None = None, latency_samples: int = 0):
        if not noise_rad >= 0.0 or not resolution_rad >= 0.0:
            raise ValueError(f'noise_rad and resolution_rad must be >= 0, got {noise_rad}, {resolution_rad}')
        if not 0.0 <= drop_probability < 1.0 or (drop_probability > 0.0 and drop_rng is None):
            raise ValueError(f'drop_probability must be in [0, 1) and come with drop_rng, got {drop_probability}')
        if not (markov_sigma_rad >= 0.0 and markov_time_constant_s > 0.0 and sample_time_s > 0.0) or (
                markov_sigma_rad > 0.0 and markov_rng is None):
            raise ValueError('need markov_sigma_rad >= 0 (with markov_rng when > 0), markov_time_constant_s > 0 and '
                             f'sample_time_s > 0, got {markov_sigma_rad}, {markov_time_constant_s}, {sample_time_s}')
        if not 0 <= latency_samples <= _NOISE_BLOCK_SAMPLES:
            raise ValueError(f'latency_samples must be in [0, {_NOISE_BLOCK_SAMPLES}], got {latency_samples}')
        self.noise_rad = float(noise_rad)
        self._rng = rng
        self._noise: list[float] = []
        self._block = -1                        # the block of samples the noise (and drops) are drawn for
        self._resolution = float(resolution_rad)
        self._bias = (float(bias_rad[0]), float(bias_rad[1]))
        self._drop_probability = float(drop_probability)
        self._drop_rng = drop_rng
        self._drops: list[bool] = []
        self.dropped = 0
        self._sigma = float(markov_sigma_rad)
        self._phi = math.exp(-sample_time_s / markov_time_constant_s)
        self._markov_rng = markov_rng
        # The last two blocks of Gauss-Markov values (a delayed measurement may lie one block behind
        # the sensed sample), (block, [roll0, pitch0, roll1, ...]); and the state at the end of the last.
        self._markov: list[tuple[int, list[float]]] = []
        self._markov_end = np.zeros(2)
        self.latency_samples = int(latency_samples)
        self._history: dict[int, tuple[float, float]] = {}    # output(): the truths of the last N + 1 samples

    @classmethod
    def from_params(cls, params: Mapping, rng: np.random.Generator) -> 'ImuSensor':
        """Build from ``imu.*``; the drops and the Gauss-Markov noise are seeded by ``sea.seed`` (children 2
        and 3 of its ``SeedSequence``; :func:`~mpmpc_ship_sim.ship_motion.ship_rngs` takes 0 and 1)."""
        children = np.random.SeedSequence(params['sea.seed']).spawn(4)
        drop_rng, markov_rng = np.random.default_rng(children[2]), np.random.default_rng(children[3])
        return cls(math.radians(params['imu.noise_deg']), rng, math.radians(params['imu.resolution_deg']),
                   tuple(math.radians(b) for b in params['imu.bias_deg']), params['imu.drop_probability'], drop_rng,
                   math.radians(params['imu.markov_sigma_deg']), params['imu.markov_time_constant_s'],
                   params['timing.sample_time_s'], markov_rng, params['imu.latency_samples'])

    def _markov_values(self, sample: int) -> list[float]:
        """The Gauss-Markov block holding ``sample`` (interleaved roll, pitch [rad]), drawing the blocks up to it."""
        block = sample // _NOISE_BLOCK_SAMPLES
        held = self._markov
        for b, values in held:
            if b == block:
                return values
        last = held[-1][0] if held else -1
        if block < last:
            raise ValueError(f'sample {sample} lies before the Gauss-Markov noise drawn already (block {last} '
                             f'of {_NOISE_BLOCK_SAMPLES} samples)')
        phi, sigma = self._phi, self._sigma
        gain = sigma * math.sqrt(1.0 - phi * phi)
        while last < block:                      # skipped blocks take their draws: b(k) depends on k alone
            last += 1
            w = self._markov_rng.standard_normal((_NOISE_BLOCK_SAMPLES, 2))
            drive = gain * w
            if last == 0:                        # the stationary start: b(0) = sigma w(0)
                drive[0] = sigma * w[0]
            values = lfilter([1.0], [1.0, -phi], drive, axis=0, zi=phi * self._markov_end[None, :])[0]
            self._markov_end = values[-1].copy()
            held.append((last, values.ravel().tolist()))
            del held[:-2]
        return held[-1][1]

    def markov_noise(self, sample: int) -> tuple[float, float]:
        """The Gauss-Markov noise ``b(k)`` of sample k [rad] (0, 0 when off); k not more than a block behind the
        latest sample asked for."""
        if self._sigma == 0.0:
            return 0.0, 0.0
        values = self._markov_values(sample)
        j = sample % _NOISE_BLOCK_SAMPLES
        return values[2 * j], values[2 * j + 1]

    def sensed(self, roll: float, pitch: float, sample: int) -> tuple[float, float]:
        """The noise-free sensed attitude of sample k, ``truth + bias + b(k)`` [rad]: what a perfect
        controller holding this sensor's output would hold (no white noise, no rounding, no latency).

        Parameters
        ----------
        roll, pitch : float
            True angles of sample k [rad].
        sample : int
            Its index k >= 0.
        """
        markov = self.markov_noise(sample)
        return roll + self._bias[0] + markov[0], pitch + self._bias[1] + markov[1]

    def measure(self, roll: float, pitch: float, sample: int) -> tuple[float, float]:
        """One noisy sample of the attitude.

        Parameters
        ----------
        roll, pitch : float
            True angles [rad].
        sample : int
            Its index k >= 0; not of a block of ``_NOISE_BLOCK_SAMPLES`` before the last one measured.

        Returns
        -------
        (float, float)
            Measured ``(roll, pitch)`` [rad]; NaN, NaN for a missing sample.
        """
        block, j = divmod(sample, _NOISE_BLOCK_SAMPLES)
        if sample < 0 or block < self._block:
            raise ValueError(f'sample {sample} lies before the noise drawn already (block {self._block} of '
                             f'{_NOISE_BLOCK_SAMPLES} samples)')
        while self._block < block:               # skipped blocks take their draws: the noise depends on k alone
            self._block += 1
            a = self.noise_rad
            self._noise = self._rng.uniform(-a, a, 2 * _NOISE_BLOCK_SAMPLES).tolist()
            if self._drop_probability > 0.0:
                self._drops = (self._drop_rng.random(_NOISE_BLOCK_SAMPLES) < self._drop_probability).tolist()
        if self._drops and self._drops[j]:
            self.dropped += 1
            return math.nan, math.nan
        noise = self._noise
        if self._sigma > 0.0:
            markov = self.markov_noise(sample)
            measured = (roll + self._bias[0] + markov[0] + noise[2 * j],
                        pitch + self._bias[1] + markov[1] + noise[2 * j + 1])
        else:
            measured = (roll + self._bias[0] + noise[2 * j], pitch + self._bias[1] + noise[2 * j + 1])
        q = self._resolution
        if q > 0.0:
            return q * round(measured[0] / q), q * round(measured[1] / q)
        return measured

    def measure_orientation(self, roll: float, pitch: float, sample: int) -> tuple[float, float, float, float]:
        """Sample k's measurement as the unit quaternion (x, y, z, w) an IMU message carries (yaw 0)."""
        return quaternion_from_rpy(*self.measure(roll, pitch, sample))

    def output(self, roll: float, pitch: float, sample: int,
               attitude: Callable[[int], tuple[float, float]]) -> tuple[float, float]:
        """The sample published at k: the measurement ``M(max(k - N, 0))`` (:meth:`measure`) of the attitude
        then, N = ``latency_samples``.

        Parameters
        ----------
        roll, pitch : float
            True angles of sample k [rad] (kept for the samples after it).
        sample : int
            Its index k >= 0; increasing from call to call.
        attitude : callable
            The true ``(roll, pitch)`` [rad] of a sample index: asked for ``k - N`` only when that sample was
            not passed here before (a real-time ship skipped it); it must give the same values as passed.

        Returns
        -------
        (float, float)
            Published ``(roll, pitch)`` [rad]; NaN, NaN for a missing sample.
        """
        latency = self.latency_samples
        if latency == 0:
            return self.measure(roll, pitch, sample)
        history = self._history
        history[sample] = (roll, pitch)
        for old in [s for s in history if s < sample - latency]:
            del history[old]
        source = max(sample - latency, 0)
        truth = history.get(source)
        if truth is None:
            truth = attitude(source)
        return self.measure(truth[0], truth[1], source)

    def output_orientation(self, roll: float, pitch: float, sample: int,
                           attitude: Callable[[int], tuple[float, float]]) -> tuple[float, float, float, float]:
        """:meth:`output` as the unit quaternion (x, y, z, w) an IMU message carries (yaw 0)."""
        return quaternion_from_rpy(*self.output(roll, pitch, sample, attitude))


def sensed_attitudes(params: Mapping, truth: np.ndarray, first: int = 0) -> np.ndarray:
    """The noise-free sensed attitude (:meth:`ImuSensor.sensed`) of the IMU of ``params`` for a record of the truth.

    Parameters
    ----------
    params : Mapping
        Flat parameters (``imu.*``, ``sea.seed``, ``timing.sample_time_s``).
    truth : np.ndarray, shape (n, 2)
        True roll, pitch [rad] of samples ``first`` .. ``first + n - 1`` (NaN: a gap, kept).
    first : int
        Sample index of row 0.

    Returns
    -------
    np.ndarray, shape (n, 2)
        Sensed roll, pitch [rad]; ``truth`` itself when the IMU has neither bias nor Gauss-Markov noise.
    """
    truth = np.asarray(truth, dtype=float)
    if params['imu.markov_sigma_deg'] == 0.0 and not any(params['imu.bias_deg']):
        return truth
    imu = ImuSensor.from_params(params, np.random.default_rng(0))     # the white noise is not used
    return np.array([imu.sensed(roll, pitch, first + i) for i, (roll, pitch) in enumerate(truth.tolist())],
                    dtype=float).reshape(truth.shape)
