"""Valve-controlled asymmetric cylinder: parameters and the flow laws (SI units, absolute pressures).

Each HDU is a critical-centre 4/3 proportional valve feeding a differential
cylinder (bore side A, area A1; rod side B, area A2 = A1 - rod area):

* spool: x_v'' = w_v^2 (u / U_FULL - x_v) - 2 z_v w_v x_v', with the command
  clipped to +-U_FULL and the opening used by the flow laws clipped to
  |x_v| <= 1 (the spool travel, i.e. the flow area, saturates);
* orifices, one per metering edge (x_v > 0 opens P->A and B->T, x_v < 0 opens
  P->B and A->T): q = K |x_v| dp / (dp^2 + p_tr^2)^(1/4), the square-root law
  K |x_v| sqrt(dp) for |dp| >> p_tr with a laminar (linear) transition through
  zero drop, the form SimHydraulics uses, so the right-hand side stays smooth;
* chambers: V_1 = V_d1 + A1 x_p, V_2 = V_d2 + A2 (stroke - x_p) and
  beta / V dp/dt = net inflow - dV/dt;
* leakage: internal across the piston C_i (p1 - p2), external to the drain
  C_e (p_j - p_tank); chamber relief valves C_r max(0, p_j - p_relief) to tank;
* cavitation: each chamber integrates a pseudo-pressure psi with the constant
  bulk modulus and the pressure is p = p_vap + softplus(psi - p_vap). Above a
  few kPa of the vapour pressure p = psi exactly; below it psi - p_vap is
  -beta V_void / V, the vapour volume the outflow has left behind, which must
  refill before the pressure rises again. p never falls below p_vap, and no
  pressure-dependent bulk modulus adds stiffness near it;
* cylinder force F = p1 A1 - p2 A2 - b x_p' - F_c tanh(x_p' / v_s) + end stop,
  the stops being spring-dampers k delta + c delta' (never pulling) at both
  stroke ends.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Mapping

import numpy as np
from numba import njit

# Valve input that opens the spool fully: the eq. 10 input unit (u = K_v x_v, eq. 7).
U_FULL = 10.0
# Width of the softplus that keeps chamber pressures above the vapour pressure [Pa]: small
# against any working pressure, so p equals the integrated pressure wherever the oil is liquid.
CAVITATION_WIDTH_PA = 2.0e3
# Above this many widths softplus(z) = z + log1p(exp(-z)) equals z to within 1e-17 relative.
_SOFTPLUS_EXACT = 40.0


@dataclass(frozen=True)
class HydraulicParameters:
    """Physical parameters of one HDU (all six are alike); see config/defaults.yaml for the values' sources.

    Attributes
    ----------
    dead_time_s : float
        Transport delay of the valve command [s].
    tolerance : float
        Local error allowed a step of the plant's integrator, in units of its state's scales [-].
    supply_pressure_pa, tank_pressure_pa, vapour_pressure_pa : float
        Absolute pressures of supply, return line and cavitation [Pa].
    relief_pressure_pa : float
        Cracking pressure of the chamber relief valves [Pa].
    relief_conductance_m3_s_pa : float
        Relief flow per pascal above cracking [m^3/(s Pa)].
    bulk_modulus_pa : float
        Effective bulk modulus of oil, hoses and entrained air [Pa].
    bore_diameter_m, rod_diameter_m : float
        Piston and rod diameters [m].
    dead_volume_a_m3, dead_volume_b_m3 : float
        Chamber volumes at the respective stroke end (lines, manifold, cushions) [m^3].
    valve_rated_flow_m3_s, valve_rated_drop_pa : float
        Flow of one metering edge at full opening and the pressure drop it is rated at [m^3/s, Pa].
    valve_laminar_pressure_pa : float
        Pressure drop of the laminar-turbulent transition of the orifice law [Pa].
    spool_natural_freq_rad_s, spool_damping_ratio : float
        Spool dynamics (second order) [rad/s, -].
    internal_leakage_m3_s_pa, external_leakage_m3_s_pa : float
        Leakage conductances across the piston and from each chamber to the drain [m^3/(s Pa)].
    viscous_friction_n_s_m, coulomb_friction_n, friction_smoothing_mps : float
        Cylinder friction: viscous coefficient, Coulomb level and the velocity of its tanh [N s/m, N, m/s].
    end_stop_stiffness_n_m, end_stop_damping_n_s_m : float
        Contact stiffness and damping of the stroke-end stops [N/m, N s/m].
    """

    dead_time_s: float
    tolerance: float
    supply_pressure_pa: float
    tank_pressure_pa: float
    vapour_pressure_pa: float
    relief_pressure_pa: float
    relief_conductance_m3_s_pa: float
    bulk_modulus_pa: float
    bore_diameter_m: float
    rod_diameter_m: float
    dead_volume_a_m3: float
    dead_volume_b_m3: float
    valve_rated_flow_m3_s: float
    valve_rated_drop_pa: float
    valve_laminar_pressure_pa: float
    spool_natural_freq_rad_s: float
    spool_damping_ratio: float
    internal_leakage_m3_s_pa: float
    external_leakage_m3_s_pa: float
    viscous_friction_n_s_m: float
    coulomb_friction_n: float
    friction_smoothing_mps: float
    end_stop_stiffness_n_m: float
    end_stop_damping_n_s_m: float

    @classmethod
    def from_params(cls, params: Mapping) -> 'HydraulicParameters':
        """From the flat ``plant.hydraulic.*`` parameters."""
        return cls(**{f.name: params[f'plant.hydraulic.{f.name}'] for f in fields(cls)})

    @property
    def bore_area_m2(self) -> float:
        """A1 [m^2]."""
        return math.pi / 4.0 * self.bore_diameter_m ** 2

    @property
    def annulus_area_m2(self) -> float:
        """A2 = A1 - rod area [m^2]."""
        return self.bore_area_m2 - math.pi / 4.0 * self.rod_diameter_m ** 2

    @property
    def flow_coefficient(self) -> float:
        """K of q = K x_v sqrt(dp) at full opening [m^3/(s Pa^0.5)]."""
        return self.valve_rated_flow_m3_s / math.sqrt(self.valve_rated_drop_pa)


@njit(cache=True)
def orifice_flow(coefficient: float, pressure_drop_pa: float, laminar_pressure_pa: float) -> float:
    """Regularised square-root law q = K dp / (dp^2 + p_tr^2)^(1/4) [m^3/s].

    Parameters
    ----------
    coefficient : float
        K times the relative opening [m^3/(s Pa^0.5)].
    pressure_drop_pa : float
        Upstream minus downstream pressure [Pa].
    laminar_pressure_pa : float
        Transition pressure p_tr [Pa].
    """
    return coefficient * pressure_drop_pa / math.sqrt(math.sqrt(pressure_drop_pa * pressure_drop_pa
                                                                + laminar_pressure_pa * laminar_pressure_pa))


@njit(cache=True)
def chamber_pressure(pseudo_pressure_pa: float, vapour_pressure_pa: float) -> float:
    """Pressure p = p_vap + softplus(psi - p_vap) of the integrated pseudo-pressure psi [Pa]."""
    z = (pseudo_pressure_pa - vapour_pressure_pa) / CAVITATION_WIDTH_PA
    if z > _SOFTPLUS_EXACT:
        return pseudo_pressure_pa
    return vapour_pressure_pa + CAVITATION_WIDTH_PA * (max(z, 0.0) + math.log1p(math.exp(-abs(z))))


def pseudo_pressure(pressure_pa: np.ndarray, vapour_pressure_pa: float) -> np.ndarray:
    """Inverse of :func:`chamber_pressure` for pressures above the vapour pressure [Pa]."""
    z = (np.asarray(pressure_pa, dtype=float) - vapour_pressure_pa) / CAVITATION_WIDTH_PA
    if np.any(z <= 0.0):
        raise ValueError('pressures must exceed the vapour pressure')
    return vapour_pressure_pa + CAVITATION_WIDTH_PA * (z + np.log(-np.expm1(-z)))
