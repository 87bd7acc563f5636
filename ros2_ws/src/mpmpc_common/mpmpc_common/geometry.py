"""Joint layout of the 6-6 Stewart stabilised platform (paper III.A, FIGURE 7, TABLE 5).

Both platforms are semi-regular hexagons: three pairs of joints on a circle,
the two joints of a pair a short side apart (a chord), the pairs 120 deg apart.
Base pairs are centred at azimuth 0, 120 and 240 deg in {e}; top pairs at 60,
180 and 300 deg in {p}. Each leg joins a base joint to the nearest joint of the
neighbouring top pair (the usual crossing of a 6-6 Stewart platform).

Leg numbering (legs 1..6 are rows 0..5), counter-clockwise seen from above,
starting at the base joint just anticlockwise of azimuth 0; with
``da = asin(l_a / 2 / R_a)`` and ``db = asin(l_b / 2 / R_b)``:

====  ==================  ==================
leg   base joint azimuth  top joint azimuth
====  ==================  ==================
1     0 + da              60 - db
2     120 - da            60 + db
3     120 + da            180 - db
4     240 - da            180 + db
5     240 + da            300 - db
6     360 - da            300 + db
====  ==================  ==================

Frames are REP-103: x forward (bow), y to port, z up; joints lie in the z = 0
plane of their own frame.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping

import numpy as np

# Pair centre azimuths [rad] and, per leg, the pair it uses and on which side of the centre.
_BASE_CENTRES = np.radians([0.0, 120.0, 120.0, 240.0, 240.0, 360.0])
_BASE_SIDES = np.array([1.0, -1.0, 1.0, -1.0, 1.0, -1.0])
_TOP_CENTRES = np.radians([60.0, 60.0, 180.0, 180.0, 300.0, 300.0])
_TOP_SIDES = -_BASE_SIDES


def _ring(radius: float, azimuths: np.ndarray) -> np.ndarray:
    """Points on a circle in the z = 0 plane, (n, 3) [m]."""
    return np.stack([radius * np.cos(azimuths), radius * np.sin(azimuths), np.zeros_like(azimuths)], axis=1)


@dataclass(frozen=True, eq=False)
class PlatformGeometry:
    """Joint coordinates and stroke of the platform; SI units.

    Attributes
    ----------
    base_joints : ndarray, shape (6, 3)
        Base joints a_i in {e} [m], row i-1 for leg i (numbering in the module doc).
    top_joints : ndarray, shape (6, 3)
        Top joints b_i in {p} [m].
    home_height_m : float
        Height h0 of the {p} origin above the {e} origin at home, all legs equal [m].
    home_leg_length_m : float
        Leg length at home [m].
    leg_min_m, leg_max_m : float
        Stroke range of a leg [m].

    Instances compare by identity (they hold arrays); kinematics caches its
    per-geometry constants on that identity.
    """

    base_joints: np.ndarray
    top_joints: np.ndarray
    home_height_m: float
    home_leg_length_m: float
    leg_min_m: float
    leg_max_m: float

    def __post_init__(self):
        for name in ('base_joints', 'top_joints'):
            joints = np.array(getattr(self, name), dtype=float)
            if joints.shape != (6, 3) or not np.isfinite(joints).all():
                raise ValueError(f'{name} must be a finite (6, 3) array, got shape {joints.shape}')
            joints.setflags(write=False)
            object.__setattr__(self, name, joints)

    @classmethod
    def from_table(cls, base_radius_m: float, base_short_side_m: float, top_radius_m: float,
                   top_short_side_m: float, home_leg_length_m: float, leg_min_m: float,
                   leg_max_m: float) -> 'PlatformGeometry':
        """Build the semi-regular hexagons of TABLE 5 and the home height.

        Parameters
        ----------
        base_radius_m, top_radius_m : float
            Joint circle radii R_a, R_b [m].
        base_short_side_m, top_short_side_m : float
            Short sides l_a, l_b: chord between the two joints of a pair [m].
        home_leg_length_m : float
            Length of every leg at home [m].
        leg_min_m, leg_max_m : float
            Stroke range [m]; must contain the home length.

        Raises
        ------
        ValueError
            If a short side does not fit its circle, the home length cannot reach
            the top platform, or the home length is outside the stroke.
        """
        for radius, side, which in ((base_radius_m, base_short_side_m, 'base'),
                                    (top_radius_m, top_short_side_m, 'top')):
            if not 0.0 <= side < 2.0 * radius:
                raise ValueError(f'{which} short side {side} m must be in [0, 2 * radius = {2 * radius} m)')
        if not leg_min_m <= home_leg_length_m <= leg_max_m:
            raise ValueError(f'home leg length {home_leg_length_m} m is outside the stroke '
                             f'[{leg_min_m}, {leg_max_m}] m')
        da = math.asin(base_short_side_m / 2.0 / base_radius_m)
        db = math.asin(top_short_side_m / 2.0 / top_radius_m)
        base = _ring(base_radius_m, _BASE_CENTRES + _BASE_SIDES * da)
        top = _ring(top_radius_m, _TOP_CENTRES + _TOP_SIDES * db)
        # The layout has three-fold symmetry and a mirror per pair, so every leg has this span.
        horizontal = float(np.hypot(*(top[0, :2] - base[0, :2])))
        if horizontal >= home_leg_length_m:
            raise ValueError(f'home leg length {home_leg_length_m} m does not exceed the horizontal '
                             f'joint distance {horizontal:.6f} m')
        home_height = math.sqrt(home_leg_length_m ** 2 - horizontal ** 2)
        return cls(base, top, home_height, float(home_leg_length_m), float(leg_min_m), float(leg_max_m))

    @classmethod
    def from_params(cls, params: Mapping) -> 'PlatformGeometry':
        """Build from the flat ``platform.*`` parameters (see config/defaults.yaml)."""
        return cls.from_table(params['platform.base_radius_m'], params['platform.base_short_side_m'],
                              params['platform.top_radius_m'], params['platform.top_short_side_m'],
                              params['platform.home_leg_length_m'], params['platform.leg_min_m'],
                              params['platform.leg_max_m'])
