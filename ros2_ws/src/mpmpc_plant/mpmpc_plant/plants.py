"""The simulated plants behind one interface, chosen by ``plant.model``.

A plant holds six HDUs and the upper platform they carry, on a base that the
ship moves. Each 10 ms sample, :meth:`Plant.step` takes the valve commands of
sample k (held over the sample) and the ship's true attitude at k, and
advances to k+1. The controller never sees any of this: it knows only its own
model (``controller.model.*``) and the leg lengths the plant reports.
"""
from __future__ import annotations

from typing import Mapping, Protocol

import numpy as np

from mpmpc_common.geometry import PlatformGeometry
from mpmpc_common.kinematics import stabilizing_leg_lengths
from mpmpc_common.linear_hdu import hdu_from_params
from mpmpc_plant.command_guard import CommandGuard
from mpmpc_plant.hdu_plant import HduBank
from mpmpc_plant.hydraulic_plant import HydraulicPlant
from mpmpc_plant.rig import LegSensor

PLANT_MODELS = ('hydraulic', 'linear')


class Plant(Protocol):
    """What the offline simulator, the plant node and the identification need of a plant.

    The platform's residual motion is not asked of a plant: six rigid legs between the base and
    the upper platform fix its pose, so it is the forward kinematics of the leg lengths on the
    ship's true base pose (``mpmpc_common.kinematics.residual_motion``), the same for every plant.
    """

    @property
    def lengths_m(self) -> np.ndarray:
        """Leg lengths y(k) as the leg sensors report them [m], shape (6,)."""

    @property
    def true_lengths_m(self) -> np.ndarray:
        """Leg lengths y(k) [m], shape (6,)."""

    @property
    def leg_velocities_mps(self) -> np.ndarray:
        """Leg extension rates at k [m/s], shape (6,)."""

    def step(self, valve_input: np.ndarray, ship_attitude: tuple[float, float]) -> np.ndarray:
        """Apply the valve commands u(k) (6,) with the ship at (roll, pitch) [rad] at k; returns y(k+1) as
        the sensors report it [m]."""


class LinearPlant:
    """The linear reference plant: eq. 10 behind its delay per leg.

    Eq. 10 positions a leg relative to the base, so the ship's motion does not enter it.

    Parameters
    ----------
    bank : HduBank
        The six linear HDUs.
    sensor : LegSensor, optional
        The leg position sensors behind ``lengths_m`` (default: the true lengths).
    """

    def __init__(self, bank: HduBank, sensor: LegSensor | None = None):
        self.bank = bank
        self.sensor = sensor if sensor is not None else LegSensor(0.0, 0.0, np.random.default_rng(0))
        self._reading = self.sensor.measure(bank.lengths_m)

    @property
    def lengths_m(self) -> np.ndarray:
        return self._reading.copy()

    @property
    def true_lengths_m(self) -> np.ndarray:
        return self.bank.lengths_m

    @property
    def leg_velocities_mps(self) -> np.ndarray:
        return self.bank.state[:, 1] / self.bank.model.MM_PER_M

    def step(self, valve_input: np.ndarray, ship_attitude: tuple[float, float]) -> np.ndarray:
        self._reading = self.sensor.measure(self.bank.step(valve_input))
        return self._reading.copy()


class GuardedPlant:
    """A plant behind its :class:`CommandGuard`: every command is bounded before the valves get it."""

    def __init__(self, plant: Plant, guard: CommandGuard):
        self.plant = plant
        self.guard = guard
        guard.reset(np.zeros(6))
        # The command the valves got over the last step, after the guard (6,); None before the first step.
        self.applied: np.ndarray | None = None

    @property
    def lengths_m(self) -> np.ndarray:
        return self.plant.lengths_m

    @property
    def true_lengths_m(self) -> np.ndarray:
        return self.plant.true_lengths_m

    @property
    def leg_velocities_mps(self) -> np.ndarray:
        return self.plant.leg_velocities_mps

    def step(self, valve_input: np.ndarray, ship_attitude: tuple[float, float]) -> np.ndarray:
        """The guarded ``valve_input`` (6,) over one sample (kept as :attr:`applied`); returns y(k+1) [m]."""
        self.applied = self.guard.apply(valve_input, self.plant.lengths_m)
        return self.plant.step(self.applied, ship_attitude)


def make_plant(params: Mapping, initial_attitude: tuple[float, float]) -> GuardedPlant:
    """The plant of ``plant.model`` behind its command guard, at rest with the platform stabilised for
    ``initial_attitude``.

    Parameters
    ----------
    params : mapping
        Validated flat parameters.
    initial_attitude : (roll, pitch)
        True ship attitude at sample 0 [rad].
    """
    model = params['plant.model']
    guard = CommandGuard.from_params(params)
    if model == 'hydraulic':
        return GuardedPlant(HydraulicPlant.from_params(params, initial_attitude), guard)
    if model == 'linear':
        geometry = PlatformGeometry.from_params(params)
        legs0 = stabilizing_leg_lengths(geometry, *initial_attitude, params['ship.rotation_centre_depth_m'])
        bank = HduBank(hdu_from_params(params, 'plant.linear'), geometry.home_leg_length_m, legs0,
                       (geometry.leg_min_m, geometry.leg_max_m))
        return GuardedPlant(LinearPlant(bank, LegSensor.from_params(params)), guard)
    raise ValueError(f'plant.model: {model!r} is not one of {", ".join(PLANT_MODELS)}')
