"""Mass properties of the moving platform and its static leg forces (the paper's SimMechanics part).

The moving body is the upper platform (TABLE 5: 75 kg), the payload (a rigid
body: mass, centre of mass and principal inertia) and the moving part of each
HDU. An HDU (TABLE 5: 25 kg) is split in two: the rod, piston and rod-end
joint translate with the upper joint b_i and are lumped there as a point mass;
the barrel, valve and manifold hang on the base joint and move with the ship,
so -- like the lower platform (65 kg), which is fixed to the ship -- they load
the ship, not the platform dynamics. The lumping is exact for the axial motion
of the rod (it moves with b_i along the leg) and overstates its small sideways
swing, which really pivots about the base joint (the rod's centre sits ~2/3 of
the leg up, so its sideways inertia is ~(2/3)^2 of the lumped one); the
barrel's swing inertia about the base joint is left out. Both act only through
the leg swing rate, a few per cent of the platform rates at the ship's
motions.

The rigid body's equations (Newton for the centre of mass in {g}, Euler about
it in {p}) are in :mod:`mpmpc_plant.hydraulic_plant`; this module holds what
they are built from.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

import numpy as np

from mpmpc_common.geometry import PlatformGeometry
from mpmpc_common.kinematics import base_pose_in_inertial

GRAVITY_MPS2 = 9.80665


@dataclass(frozen=True)
class MassProperties:
    """The moving body: upper platform, payload and the six rods.

    Attributes
    ----------
    mass_kg : float
        Total moving mass [kg].
    com_in_p : ndarray, shape (3,)
        Centre of mass in {p} [m].
    inertia_kgm2 : ndarray, shape (3, 3)
        Inertia tensor about the centre of mass, {p} axes [kg m^2].
    """

    mass_kg: float
    com_in_p: np.ndarray
    inertia_kgm2: np.ndarray

    @classmethod
    def from_params(cls, params: Mapping, geometry: PlatformGeometry, payload: bool = True) -> 'MassProperties':
        """Combine ``plant.platform.*``: the upper platform (a rigid body with principal axes along {p}),
        the payload (a rigid body at ``payload_com_m`` with principal axes along {p}; left out when
        ``payload`` is False) and a rod mass at each upper joint b_i."""
        upper_m = params['plant.platform.upper_mass_kg']
        upper_c = np.array([0.0, 0.0, params['plant.platform.upper_com_height_m']])
        payload_m = params['plant.platform.payload_mass_kg'] if payload else 0.0
        payload_c = np.array(params['plant.platform.payload_com_m'], dtype=float)
        rod_m = params['plant.platform.hdu_moving_mass_kg']
        points = np.vstack([upper_c, payload_c, geometry.top_joints])
        masses = np.concatenate([[upper_m, payload_m], np.full(6, rod_m)])
        mass = float(masses.sum())
        com = masses @ points / mass
        r = points - com
        # Point masses about the COM: sum m (|r|^2 I - r r^T); the platform and the payload add their own inertia.
        inertia = np.einsum('n,nij->ij', masses, np.einsum('ni,ni->n', r, r)[:, None, None] * np.eye(3)
                            - r[:, :, None] * r[:, None, :])
        inertia += np.diag(params['plant.platform.upper_inertia_kgm2'])
        if payload:
            inertia += np.diag(params['plant.platform.payload_inertia_kgm2'])
        return cls(mass, com, inertia)

def static_leg_forces(geometry: PlatformGeometry, mass: MassProperties, roll: float, pitch: float,
                      rotation_centre_depth_m: float) -> np.ndarray:
    """Axial leg forces [N] (positive pushing the platform up the leg) that hold the platform at rest
    at its home pose in {g} against gravity, the ship at (roll, pitch) [rad].

    Solves sum_i F_i (u_i; rho_i x u_i) = (m g e_z; 0), u_i the unit leg vectors from base to top
    joint and rho_i the top joints relative to the centre of mass, all in {g}.

    Returns
    -------
    ndarray, shape (6,)
    """
    g_e, g_r_e = base_pose_in_inertial(float(roll), float(pitch), rotation_centre_depth_m)
    top = geometry.top_joints + np.array([0.0, 0.0, geometry.home_height_m])
    legs = top - (g_e + geometry.base_joints @ g_r_e.T)
    u = legs / np.linalg.norm(legs, axis=1, keepdims=True)
    rho = top - (mass.com_in_p + np.array([0.0, 0.0, geometry.home_height_m]))
    wrench_per_force = np.vstack([u.T, np.cross(rho, u).T])
    return np.linalg.solve(wrench_per_force, np.array([0.0, 0.0, mass.mass_kg * GRAVITY_MPS2, 0.0, 0.0, 0.0]))
