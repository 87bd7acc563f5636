"""Attitude sensor: truth plus uniform noise (paper section II.B), optionally bias, quantisation and dropped samples."""
from __future__ import annotations

import math
from typing import Mapping

import numpy as np

from mpmpc_common.quaternion import quaternion_from_rpy

# Noise is drawn this many samples at a time; indexing a Python list is far
# cheaper per sample than one generator call.
_NOISE_BLOCK_SAMPLES = 4096


class ImuSensor:
    """Roll/pitch sensor with independent uniform noise in ``[-a, a]`` on each axis.

    A sample is ``q round((truth + bias + noise) / q)`` (q = 0: no rounding), or missing (NaN on
    both axes) with probability ``drop_probability``. The drops come from their own generator,
    so the noise sequence does not depend on them. The noise and the drop of sample k depend on
    k alone, not on which samples were measured before it: a real-time ship that skips samples
    measures the others as the offline simulator does.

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
    """

    def __init__(self, noise_rad: float, rng: np.random.Generator, resolution_rad: float = 0.0,
                 bias_rad: tuple[float, float] = (0.0, 0.0), drop_probability: float = 0.0,
                 drop_rng: np.random.Generator | None = None):
        if not noise_rad >= 0.0 or not resolution_rad >= 0.0:
            raise ValueError(f'noise_rad and resolution_rad must be >= 0, got {noise_rad}, {resolution_rad}')
        if not 0.0 <= drop_probability < 1.0 or (drop_probability > 0.0 and drop_rng is None):
            raise ValueError(f'drop_probability must be in [0, 1) and come with drop_rng, got {drop_probability}')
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

    @classmethod
    def from_params(cls, params: Mapping, rng: np.random.Generator) -> 'ImuSensor':
        """Build from ``imu.*``; the drops are seeded by ``sea.seed``."""
        drop_rng = np.random.default_rng(np.random.SeedSequence(params['sea.seed']).spawn(3)[2])
        return cls(math.radians(params['imu.noise_deg']), rng, math.radians(params['imu.resolution_deg']),
                   tuple(math.radians(b) for b in params['imu.bias_deg']), params['imu.drop_probability'], drop_rng)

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
        measured = (roll + self._bias[0] + noise[2 * j], pitch + self._bias[1] + noise[2 * j + 1])
        q = self._resolution
        if q > 0.0:
            return q * round(measured[0] / q), q * round(measured[1] / q)
        return measured

    def measure_orientation(self, roll: float, pitch: float, sample: int) -> tuple[float, float, float, float]:
        """Sample k's measurement as the unit quaternion (x, y, z, w) an IMU message carries (yaw 0)."""
        return quaternion_from_rpy(*self.measure(roll, pitch, sample))
