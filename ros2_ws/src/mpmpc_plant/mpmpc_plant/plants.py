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
from mpmpc_common.kinematics import residual_motion, stabilizing_leg_lengths
from mpmpc_common.linear_hdu import hdu_from_params
from mpmpc_plant.hdu_plant import HduBank
from mpmpc_plant.hydraulic_plant import HydraulicPlant

PLANT_MODELS = ('hydraulic', 'linear')


class Plant(Protocol):
    """What the offline simulator, the plant node and the identification need of a plant."""

    @property
    def lengths_m(self) -> np.ndarray:
        """Leg lengths y(k) [m], shape (6,)."""

    @property
    def leg_velocities_mps(self) -> np.ndarray:
        """Leg extension rates at k [m/s], shape (6,)."""

    def residual_motion(self) -> np.ndarray:
        """Pose of {p} in {g} at k minus its home pose: (surge, sway, heave [m], roll, pitch, yaw [rad])."""

    def step(self, valve_input: np.ndarray, ship_attitude: tuple[float, float]) -> np.ndarray:
        """Apply the valve commands u(k) (6,) with the ship at (roll, pitch) [rad] at k; returns y(k+1) [m]."""


class LinearPlant:
    """The linear reference plant: eq. 10 behind its delay per leg, the platform by pure kinematics.

    Parameters
    ----------
    bank : HduBank
        The six linear HDUs.
    geometry : PlatformGeometry
    rotation_centre_depth_m : float
        Depth of the ship's rotation centre below the base centre [m].
    initial_attitude : (roll, pitch)
        Ship attitude at sample 0 [rad].
    """

    def __init__(self, bank: HduBank, geometry: PlatformGeometry, rotation_centre_depth_m: float,
                 initial_attitude: tuple[float, float]):
        self.bank = bank
        self.geometry = geometry
        self.depth_m = float(rotation_centre_depth_m)
        self._attitude = tuple(float(a) for a in initial_attitude)
        self._residual = np.zeros(6)

    @property
    def lengths_m(self) -> np.ndarray:
        return self.bank.lengths_m

    @property
    def leg_velocities_mps(self) -> np.ndarray:
        return self.bank.state[:, 1] / self.bank.model.MM_PER_M

    def residual_motion(self) -> np.ndarray:
        """Forward kinematics of the legs on the base at the last attitude given (warm-started)."""
        self._residual = residual_motion(self.geometry, self.bank.lengths_m, *self._attitude, self.depth_m,
                                         initial_pose=self._residual)
        return self._residual.copy()

    def step(self, valve_input: np.ndarray, ship_attitude: tuple[float, float]) -> np.ndarray:
        # Legs are positioned relative to the base, so the base motion does not enter eq. 10; the
        # attitude is kept for the platform pose, which is then that of y(k+1) on the base at k.
        self._attitude = (float(ship_attitude[0]), float(ship_attitude[1]))
        return self.bank.step(valve_input)


def make_plant(params: Mapping, initial_attitude: tuple[float, float]) -> Plant:
    """The plant of ``plant.model``, at rest with the platform stabilised for ``initial_attitude``.

    Parameters
    ----------
    params : mapping
        Validated flat parameters.
    initial_attitude : (roll, pitch)
        True ship attitude at sample 0 [rad].
    """
    geometry = PlatformGeometry.from_params(params)
    depth = params['ship.rotation_centre_depth_m']
    model = params['plant.model']
    if model == 'hydraulic':
        return HydraulicPlant.from_params(params, initial_attitude)
    if model == 'linear':
        legs0 = stabilizing_leg_lengths(geometry, *initial_attitude, depth)
        bank = HduBank(hdu_from_params(params, 'plant.linear'), geometry.home_leg_length_m, legs0)
        return LinearPlant(bank, geometry, depth, initial_attitude)
    raise ValueError(f'plant.model: {model!r} is not one of {", ".join(PLANT_MODELS)}')
