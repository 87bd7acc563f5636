"""Attitude sensor: truth plus uniform noise (paper section II.B)."""
from __future__ import annotations

import math
from typing import Mapping

import numpy as np

from mpmpc_common.quaternion import quaternion_from_rpy

# Noise is drawn this many samples at a time; indexing a Python list is far
# cheaper per sample than one generator call.
_NOISE_BLOCK_SAMPLES = 4096


class Imu:
    """Roll/pitch sensor with independent uniform noise in ``[-a, a]`` on each axis.

    Parameters
    ----------
    noise_rad : float
        Noise half-width a [rad], >= 0.
    rng : numpy.random.Generator
        Noise source (e.g. ``ship_rngs(seed)[1]``); the same generator state
        gives the same noise sequence.
    """

    def __init__(self, noise_rad: float, rng: np.random.Generator):
        if not noise_rad >= 0.0:
            raise ValueError(f'noise_rad must be >= 0, got {noise_rad}')
        self.noise_rad = float(noise_rad)
        self._rng = rng
        self._noise: list[float] = []
        self._next = 0

    @classmethod
    def from_params(cls, params: Mapping, rng: np.random.Generator) -> 'Imu':
        """Build from ``imu.noise_deg``."""
        return cls(math.radians(params['imu.noise_deg']), rng)

    def measure(self, roll: float, pitch: float) -> tuple[float, float]:
        """One noisy sample of the attitude.

        Parameters
        ----------
        roll, pitch : float
            True angles [rad].

        Returns
        -------
        (float, float)
            Measured ``(roll, pitch)`` [rad].
        """
        i = self._next
        if i == len(self._noise):
            a = self.noise_rad
            self._noise = self._rng.uniform(-a, a, 2 * _NOISE_BLOCK_SAMPLES).tolist()
            i = 0
        self._next = i + 2
        noise = self._noise
        return roll + noise[i], pitch + noise[i + 1]

    def measure_orientation(self, roll: float, pitch: float) -> tuple[float, float, float, float]:
        """One noisy sample as the unit quaternion (x, y, z, w) an IMU message carries (yaw 0)."""
        return quaternion_from_rpy(*self.measure(roll, pitch))
