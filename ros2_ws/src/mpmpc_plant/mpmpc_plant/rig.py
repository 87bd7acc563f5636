"""What makes one real rig's six legs differ, and its leg position sensors, seeded by ``rig.seed``.

``SeedSequence(rig.seed)`` spawns two generators: the first draws the per-leg spread
(:class:`RigSpread`), the second the leg sensors' noise (:class:`LegSensor`). The sea has its own
seed, so a rig keeps its legs whatever sea it meets.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

import numpy as np

N_LEGS = 6


def rig_rngs(seed: int) -> tuple[np.random.Generator, np.random.Generator]:
    """``(spread_rng, sensor_rng)`` spawned from ``SeedSequence(seed)``."""
    spread, sensor = np.random.SeedSequence(seed).spawn(2)
    return np.random.default_rng(spread), np.random.default_rng(sensor)


@dataclass(frozen=True)
class RigSpread:
    """Per-leg factors on the nominal HDU and the legs whose dead time is one sample longer.

    Attributes
    ----------
    flow_gain : ndarray, shape (6,)
        Factor on the valve flow coefficient of all four edges [-].
    friction : ndarray, shape (6,)
        Factor on the viscous and the Coulomb friction [-].
    leakage : ndarray, shape (6,)
        Factor on the internal and the external leakage [-].
    late : ndarray of bool, shape (6,)
        Legs whose valve command arrives one sample later.
    """

    flow_gain: np.ndarray
    friction: np.ndarray
    leakage: np.ndarray
    late: np.ndarray

    @classmethod
    def ideal(cls) -> 'RigSpread':
        """Six identical legs."""
        ones = np.ones(N_LEGS)
        return cls(ones, ones.copy(), ones.copy(), np.zeros(N_LEGS, dtype=bool))

    @classmethod
    def draw(cls, seed: int, flow_gain: float, friction: float, leakage: float, late_legs: int) -> 'RigSpread':
        """Each factor 1 + s U(-1, 1), independent per leg and quantity; ``late_legs`` legs drawn without repeats.

        The draws do not depend on the spreads s [-], so one seed gives the same legs whichever are set.
        """
        rng = rig_rngs(seed)[0]
        u = rng.uniform(-1.0, 1.0, (3, N_LEGS))
        late = np.zeros(N_LEGS, dtype=bool)
        late[rng.permutation(N_LEGS)[:late_legs]] = True
        return cls(1.0 + flow_gain * u[0], 1.0 + friction * u[1], 1.0 + leakage * u[2], late)

    @classmethod
    def from_params(cls, params: Mapping) -> 'RigSpread':
        """From ``rig.*``."""
        return cls.draw(params['rig.seed'], params['rig.flow_gain_spread'], params['rig.friction_spread'],
                        params['rig.leakage_spread'], params['rig.late_legs'])


class LegSensor:
    """The leg position sensors: Gaussian noise, then the output resolution.

    Parameters
    ----------
    resolution_m : float
        Quantum of the reported length [m]; 0: none.
    noise_m : float
        Standard deviation of the white noise on each reading [m]; 0: none.
    rng : numpy.random.Generator
        Draws the noise (one reading per leg and sample).
    """

    def __init__(self, resolution_m: float, noise_m: float, rng: np.random.Generator):
        self.resolution_m = float(resolution_m)
        self.noise_m = float(noise_m)
        self.rng = rng

    @classmethod
    def from_params(cls, params: Mapping) -> 'LegSensor':
        """From ``plant.leg_sensor.*``, its noise from ``rig.seed``."""
        return cls(params['plant.leg_sensor.resolution_m'], params['plant.leg_sensor.noise_m'],
                   rig_rngs(params['rig.seed'])[1])

    def measure(self, lengths_m: np.ndarray) -> np.ndarray:
        """The reading of the true lengths (6,) [m]: a new array, equal to them when the sensor is ideal."""
        reading = np.array(lengths_m, dtype=float)
        if self.noise_m > 0.0:
            reading += self.rng.normal(0.0, self.noise_m, reading.shape)
        if self.resolution_m > 0.0:
            reading = np.round(reading / self.resolution_m) * self.resolution_m
        return reading
