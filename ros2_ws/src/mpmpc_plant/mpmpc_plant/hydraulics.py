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

Rig imperfections (:class:`ValveImperfections`, :class:`SupplyParameters`; all
off by default):

* overlap o of each metering edge: an edge opens only for |x_v| > o, with the
  opening |x_v| - o; edge gain mismatch m: the extending edges (P->A, B->T)
  pass K (1 + m/2), the retracting ones (P->B, A->T) K (1 - m/2);
* hysteresis h: the spool is commanded by a play operator of loop width h on
  the command (once a sample); null bias b: the spool sits at b at zero command;
* supply: constant, or one pump of fixed displacement Q_p with a relief
  cracking at p_c (conductance Q_p / override) and a gas accumulator, V_g =
  V_0 (p_0 / p)^(1/n) above its precharge p_0, charged with oil through the
  supply line: C(p) dp/dt = Q_p - Q_relief - sum of the P-edge flows, C(p) =
  V_g / (n p) + V_line / beta (only the line below precharge).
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


@dataclass(frozen=True)
class ValveImperfections:
    """What a real valve adds to the ideal critical-centre one, each a fraction of the rated opening [-].

    Attributes
    ----------
    overlap : float
        Overlap of each metering edge (deadband): an edge opens only where |x_v| exceeds it.
    hysteresis : float
        Loop width of the spool position against the command (play operator).
    null_bias : float
        Spool position at zero command.
    edge_gain_mismatch : float
        m: extending edges pass K (1 + m/2), retracting ones K (1 - m/2).
    """

    overlap: float = 0.0
    hysteresis: float = 0.0
    null_bias: float = 0.0
    edge_gain_mismatch: float = 0.0

    @classmethod
    def from_params(cls, params: Mapping) -> 'ValveImperfections':
        """From the flat ``plant.valve.*`` parameters."""
        return cls(**{f.name: params[f'plant.valve.{f.name}'] for f in fields(cls)})


SUPPLY_MODELS = ('constant', 'accumulator')


@dataclass(frozen=True)
class SupplyParameters:
    """The supply of the six valves: a constant pressure, or a pump, relief and gas accumulator.

    Attributes
    ----------
    model : str
        'constant' (the supply pressure is fixed) or 'accumulator' (it is a state).
    pump_flow_m3_s : float
        Delivery of the fixed-displacement pump [m^3/s].
    relief_override_pa : float
        Pressure rise above cracking (``supply_pressure_pa``) at which the relief passes the pump's
        whole flow [Pa].
    accumulator_volume_m3 : float
        Gas volume at precharge, V_0 [m^3].
    precharge_ratio : float
        Precharge p_0 as a fraction of the supply (cracking) pressure [-].
    polytropic_exponent : float
        n of p V_g^n = const (1 isothermal, 1.4 adiabatic nitrogen) [-].
    line_volume_m3 : float
        Oil volume of the supply line and manifold, compressed at the bulk modulus [m^3].
    """

    model: str = 'constant'
    pump_flow_m3_s: float = 0.0
    relief_override_pa: float = 1.0
    accumulator_volume_m3: float = 0.0
    precharge_ratio: float = 1.0
    polytropic_exponent: float = 1.0
    line_volume_m3: float = 0.0

    @classmethod
    def from_params(cls, params: Mapping) -> 'SupplyParameters':
        """From the flat ``plant.supply.*`` parameters."""
        return cls(**{f.name: params[f'plant.supply.{f.name}'] for f in fields(cls)})

    @property
    def accumulator(self) -> bool:
        """The supply pressure is a state."""
        return self.model == 'accumulator'


@njit(cache=True)
def supply_capacitance(pressure_pa: float, precharge_pa: float, gas_volume_m3: float, exponent: float,
                       line_capacitance_m3_pa: float) -> float:
    """dV_oil/dp of accumulator and line [m^3/Pa]: V_g / (n p) + V_line / beta above precharge, the line below.

    Parameters
    ----------
    pressure_pa : float
        Supply pressure p [Pa].
    precharge_pa : float
        Gas precharge p_0 [Pa].
    gas_volume_m3 : float
        Gas volume at precharge V_0 [m^3]; above it V_g = V_0 (p_0 / p)^(1/n).
    exponent : float
        Polytropic exponent n [-].
    line_capacitance_m3_pa : float
        V_line / beta [m^3/Pa].
    """
    if pressure_pa <= precharge_pa:
        return line_capacitance_m3_pa
    gas = gas_volume_m3 * (precharge_pa / pressure_pa) ** (1.0 / exponent)
    return gas / (exponent * pressure_pa) + line_capacitance_m3_pa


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
