"""The hydraulic plant: six valve-controlled asymmetric cylinders under the rigid upper platform.

State (``STATE_SIZE`` = 40 floats, SI, {g} the inertial frame):

====================  =========================================================
``POS`` (3)           centre of mass of the moving body in {g} [m]
``VEL`` (3)           its velocity in {g} [m/s]
``QUAT`` (4)          attitude of {p} in {g}, unit quaternion (w, x, y, z)
``OMEGA`` (3)         angular velocity in {p} axes [rad/s]
``SPOOL`` (6)         relative spool positions x_v (+-1 = fully open)
``SPOOL_RATE`` (6)    their rates [1/s]
``PSI_A``/``PSI_B``   pseudo-pressures of bore and rod chambers [Pa] (see ``hydraulics``)
``WORK`` (1)          work done by the six leg forces on the moving body [J]
``SUPPLY`` (1)        supply pressure [Pa]: constant, or the accumulator's state
``DRAWN`` (1)         oil volume drawn from the supply through the P edges [m^3]
====================  =========================================================

Newton-Euler: m a = sum_i F_i u_i - m g e_z and I w' = tau - w x I w (in {p}
axes, about the centre of mass), q' = q (0, w) / 2; u_i is the unit leg vector
from the base joint A_i to the upper joint B_i, F_i the cylinder force (see
``hydraulics``) and the leg rate l_i' = u_i . (v_B_i - v_A_i).

The base moves with the ship about the rotation centre c = (0, 0, -d): A_i =
c + R_s (a_i + d e_z), v_A_i = w_s x (A_i - c), R_s = Ry(pitch) Rx(roll). The
plant knows the ship's attitude only at the samples, so over [t_k, t_k+1] it
extrapolates roll and pitch by the quadratic through the attitudes of samples
k-2, k-1 and k (the history starts filled with the initial attitude: zero
rates). For a smooth attitude its error is theta''' T^3 tau (tau + 1)(tau + 2) / 6
at tau = (t - t_k) / T, at most theta''' T^3 (~3e-8 rad for 1.5 deg of roll at
0.84 rad/s, T = 10 ms); the next sample restarts from the true attitude, so the
base jumps by that much at the samples.

The rig's imperfections (``hydraulics``, ``rig``) are all off by default: valve overlap and edge gain
mismatch act in the orifices, hysteresis and null bias on the command once a sample (the play
operator's state is the plant's), the per-leg spread in per-leg parameter rows, a late leg by reading
the dead-time line one sample further back; the payload may be set down at a sample (the body's
centre of mass moves, its rigid motion does not), and the leg sensors quantise and add noise to the
reported lengths. The work and the drawn volume are diagnostics, outside the error control, as is the
supply pressure when it is constant: the default run's steps are those of the ideal rig.

Integration: adaptive Dormand-Prince 5(4) with PI step control, in a numba kernel on preallocated
arrays, each sample from its start to its end (the command and the base extrapolation change there).
The tolerance bounds each step's local error in units of 1 mm, 1 MPa, ... (``error_scales``); the
longest step is 2.5 / rho(J) of the Jacobian at the initial state, inside the method's stability
boundary ~3.3, so that a state at rest stays at rest. The fastest modes: the oil columns near -880 +-
160j 1/s at mid-stroke (the longest step 2.8 ms at the defaults), an orifice fully open near zero
drop into a stroke-end chamber (a leg stalled on its stop) ~ -9100 1/s, met by shorter steps; the
error control also shortens the steps at the flow law's kink, each spool reversal through the
critical centre. An end-stop impact, where the stop's damper force jumps, is taken at the shortest
step (1e-4 of a sample) and counted in ``step_counts``.
"""
from __future__ import annotations

import math
from typing import Mapping

import numpy as np
from numba import njit

from mpmpc_common.geometry import PlatformGeometry
from mpmpc_common.kinematics import euler_from_matrix, stabilizing_leg_lengths
from mpmpc_plant.hydraulics import (
    U_FULL,
    HydraulicParameters,
    SupplyParameters,
    ValveImperfections,
    chamber_pressure,
    orifice_flow,
    pseudo_pressure,
    supply_capacitance,
)
from mpmpc_plant.platform_dynamics import GRAVITY_MPS2, MassProperties, static_leg_forces
from mpmpc_plant.rig import LegSensor, RigSpread

POS, VEL, QUAT, OMEGA, SPOOL, SPOOL_RATE, PSI_A, PSI_B, WORK, SUPPLY, DRAWN = 0, 3, 6, 10, 13, 19, 25, 31, 37, 38, 39
STATE_SIZE = 40
# Rows of the per-leg output of the right-hand side.
LEG_LENGTH, LEG_RATE, LEG_FORCE, PRESSURE_A, PRESSURE_B, SUPPLY_FLOW = range(6)
_LEG_OUTPUTS = 6
# Per-sample event flags: a leg beyond its stroke, a chamber cavitating, a chamber above relief cracking.
EVENT_END_STOP, EVENT_CAVITATION, EVENT_RELIEF = range(3)

# Indices into the packed scalar parameters of the kernel.
(_PT, _PV, _PREL, _CREL, _BETA, _A1, _A2, _VD1, _VD2, _PTR, _WV, _ZV, _VS, _KS, _CS, _LMIN, _LMAX, _MASS, _DEPTH,
 _GRAV, _OVERLAP, _HALF_PLAY, _BIAS, _ACCUMULATOR, _PUMP, _CRACK, _RELIEF_GAIN, _PRECHARGE, _GAS, _POLY,
 _LINE) = range(31)
_N_SCALARS = 31
# Rows of the packed per-leg parameters: flow coefficients of the extending (P->A, B->T) and retracting
# (P->B, A->T) edges, internal and external leakage, viscous and Coulomb friction.
_K_EXTEND, _K_RETRACT, _LEAK_IN, _LEAK_EX, _VISCOUS, _COULOMB = range(6)
_N_LEG_PARAMS = 6


@njit(cache=True)
def rhs(t: float, y: np.ndarray, valve: np.ndarray, base_coef: np.ndarray, sample_time_s: float,
        prm: np.ndarray, legp: np.ndarray, base_joints: np.ndarray, top_joints: np.ndarray, inertia: np.ndarray,
        inertia_inv: np.ndarray, dy: np.ndarray, legs: np.ndarray) -> None:
    """Time derivative of the plant state.

    Parameters
    ----------
    t : float
        Time since the start of the sample [s].
    y : (40,) ndarray
        State (module doc).
    valve : (6,) ndarray
        Valve commands reaching the spools over this sample [eq. 10 input units].
    base_coef : (2, 3) ndarray
        Roll and pitch over the sample: c0 + c1 tau + c2 tau^2, tau = t / T [rad].
    sample_time_s : float
        T [s].
    prm : (31,) ndarray
        Packed scalar parameters (``HydraulicPlant._pack``).
    legp : (6, 6) ndarray
        Packed per-leg parameters, one column a leg (``HydraulicPlant._pack_legs``).
    base_joints : (6, 3) ndarray
        a_i in {e} [m].
    top_joints : (6, 3) ndarray
        b_i relative to the centre of mass, {p} axes [m].
    inertia, inertia_inv : (3, 3) ndarray
        Inertia about the centre of mass in {p} axes and its inverse [kg m^2].
    dy : (40,) ndarray
        Output: the derivative.
    legs : (6, 6) ndarray
        Output per leg: length [m], rate [m/s], force [N], bore and rod chamber pressures [Pa], flow
        drawn from the supply [m^3/s].
    """
    tau = t / sample_time_s
    roll = base_coef[0, 0] + tau * (base_coef[0, 1] + tau * base_coef[0, 2])
    pitch = base_coef[1, 0] + tau * (base_coef[1, 1] + tau * base_coef[1, 2])
    roll_rate = (base_coef[0, 1] + 2.0 * tau * base_coef[0, 2]) / sample_time_s
    pitch_rate = (base_coef[1, 1] + 2.0 * tau * base_coef[1, 2]) / sample_time_s
    cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
    # R_s = Ry(pitch) Rx(roll); w_s = pitch' e_y + roll' Ry(pitch) e_x.
    s00, s01, s02 = cp, sp * sr, sp * cr
    s11, s12 = cr, -sr
    s20, s21, s22 = -sp, cp * sr, cp * cr
    wsx, wsy, wsz = roll_rate * cp, pitch_rate, -roll_rate * sp
    depth = prm[_DEPTH]

    qn = 1.0 / math.sqrt(y[QUAT] ** 2 + y[QUAT + 1] ** 2 + y[QUAT + 2] ** 2 + y[QUAT + 3] ** 2)
    qw, qx, qy, qz = y[QUAT] * qn, y[QUAT + 1] * qn, y[QUAT + 2] * qn, y[QUAT + 3] * qn
    r00 = 1.0 - 2.0 * (qy * qy + qz * qz)
    r01 = 2.0 * (qx * qy - qw * qz)
    r02 = 2.0 * (qx * qz + qw * qy)
    r10 = 2.0 * (qx * qy + qw * qz)
    r11 = 1.0 - 2.0 * (qx * qx + qz * qz)
    r12 = 2.0 * (qy * qz - qw * qx)
    r20 = 2.0 * (qx * qz - qw * qy)
    r21 = 2.0 * (qy * qz + qw * qx)
    r22 = 1.0 - 2.0 * (qx * qx + qy * qy)
    wbx, wby, wbz = y[OMEGA], y[OMEGA + 1], y[OMEGA + 2]
    wx = r00 * wbx + r01 * wby + r02 * wbz
    wy = r10 * wbx + r11 * wby + r12 * wbz
    wz = r20 * wbx + r21 * wby + r22 * wbz

    ps, pt, pv, prel, crel = y[SUPPLY], prm[_PT], prm[_PV], prm[_PREL], prm[_CREL]
    beta, a1, a2, ptr = prm[_BETA], prm[_A1], prm[_A2], prm[_PTR]
    lmin, lmax, overlap = prm[_LMIN], prm[_LMAX], prm[_OVERLAP]
    fx = fy = fz = 0.0
    tx = ty = tz = 0.0
    power = 0.0
    drawn = 0.0
    for i in range(6):
        # Base joint relative to the rotation centre, and its velocity.
        ax, ay, az = base_joints[i, 0], base_joints[i, 1], base_joints[i, 2] + depth
        bx = s00 * ax + s01 * ay + s02 * az
        by = s11 * ay + s12 * az
        bz = s20 * ax + s21 * ay + s22 * az
        vax = wsy * bz - wsz * by
        vay = wsz * bx - wsx * bz
        vaz = wsx * by - wsy * bx
        # Upper joint relative to the centre of mass, and its velocity.
        jx, jy, jz = top_joints[i, 0], top_joints[i, 1], top_joints[i, 2]
        rx = r00 * jx + r01 * jy + r02 * jz
        ry = r10 * jx + r11 * jy + r12 * jz
        rz = r20 * jx + r21 * jy + r22 * jz
        vtx = y[VEL] + wy * rz - wz * ry
        vty = y[VEL + 1] + wz * rx - wx * rz
        vtz = y[VEL + 2] + wx * ry - wy * rx
        lx = y[POS] + rx - bx
        ly = y[POS + 1] + ry - by
        lz = y[POS + 2] + rz - (bz - depth)
        length = math.sqrt(lx * lx + ly * ly + lz * lz)
        ux, uy, uz = lx / length, ly / length, lz / length
        rate = ux * (vtx - vax) + uy * (vty - vay) + uz * (vtz - vaz)

        p1 = chamber_pressure(y[PSI_A + i], pv)
        p2 = chamber_pressure(y[PSI_B + i], pv)
        xv = min(max(y[SPOOL + i], -1.0), 1.0)
        # An edge opens beyond its overlap only, by |x_v| - overlap.
        if xv >= 0.0:
            coefficient = legp[_K_EXTEND, i] * max(xv - overlap, 0.0)
            q1 = orifice_flow(coefficient, ps - p1, ptr)
            q2 = -orifice_flow(coefficient, p2 - pt, ptr)
            supplied = q1
        else:
            coefficient = legp[_K_RETRACT, i] * max(-xv - overlap, 0.0)
            q1 = -orifice_flow(coefficient, p1 - pt, ptr)
            q2 = orifice_flow(coefficient, ps - p2, ptr)
            supplied = q2
        drawn += supplied
        q_int = legp[_LEAK_IN, i] * (p1 - p2)
        q1 -= q_int + legp[_LEAK_EX, i] * (p1 - pt) + crel * max(p1 - prel, 0.0) + a1 * rate
        q2 += q_int - legp[_LEAK_EX, i] * (p2 - pt) - crel * max(p2 - prel, 0.0) + a2 * rate
        dy[PSI_A + i] = beta * q1 / (prm[_VD1] + a1 * (length - lmin))
        dy[PSI_B + i] = beta * q2 / (prm[_VD2] + a2 * (lmax - length))

        force = p1 * a1 - p2 * a2 - legp[_VISCOUS, i] * rate - legp[_COULOMB, i] * math.tanh(rate / prm[_VS])
        if length < lmin:
            force += max(prm[_KS] * (lmin - length) - prm[_CS] * rate, 0.0)
        elif length > lmax:
            force -= max(prm[_KS] * (length - lmax) + prm[_CS] * rate, 0.0)
        fix, fiy, fiz = force * ux, force * uy, force * uz
        fx += fix
        fy += fiy
        fz += fiz
        tx += ry * fiz - rz * fiy
        ty += rz * fix - rx * fiz
        tz += rx * fiy - ry * fix
        power += fix * vtx + fiy * vty + fiz * vtz

        command = min(max(valve[i], -U_FULL), U_FULL) / U_FULL
        dy[SPOOL + i] = y[SPOOL_RATE + i]
        dy[SPOOL_RATE + i] = prm[_WV] * (prm[_WV] * (command - y[SPOOL + i]) - 2.0 * prm[_ZV] * y[SPOOL_RATE + i])
        legs[LEG_LENGTH, i] = length
        legs[LEG_RATE, i] = rate
        legs[LEG_FORCE, i] = force
        legs[PRESSURE_A, i] = p1
        legs[PRESSURE_B, i] = p2
        legs[SUPPLY_FLOW, i] = supplied

    mass = prm[_MASS]
    for k in range(3):
        dy[POS + k] = y[VEL + k]
    dy[VEL] = fx / mass
    dy[VEL + 1] = fy / mass
    dy[VEL + 2] = fz / mass - prm[_GRAV]
    # Euler's equations in {p} axes: the torque about the centre of mass rotated into {p}.
    tbx = r00 * tx + r10 * ty + r20 * tz
    tby = r01 * tx + r11 * ty + r21 * tz
    tbz = r02 * tx + r12 * ty + r22 * tz
    hx = inertia[0, 0] * wbx + inertia[0, 1] * wby + inertia[0, 2] * wbz
    hy = inertia[1, 0] * wbx + inertia[1, 1] * wby + inertia[1, 2] * wbz
    hz = inertia[2, 0] * wbx + inertia[2, 1] * wby + inertia[2, 2] * wbz
    ex = tbx - (wby * hz - wbz * hy)
    ey = tby - (wbz * hx - wbx * hz)
    ez = tbz - (wbx * hy - wby * hx)
    for k in range(3):
        dy[OMEGA + k] = inertia_inv[k, 0] * ex + inertia_inv[k, 1] * ey + inertia_inv[k, 2] * ez
    qw, qx, qy, qz = y[QUAT], y[QUAT + 1], y[QUAT + 2], y[QUAT + 3]
    dy[QUAT] = -0.5 * (qx * wbx + qy * wby + qz * wbz)
    dy[QUAT + 1] = 0.5 * (qw * wbx + qy * wbz - qz * wby)
    dy[QUAT + 2] = 0.5 * (qw * wby + qz * wbx - qx * wbz)
    dy[QUAT + 3] = 0.5 * (qw * wbz + qx * wby - qy * wbx)
    dy[WORK] = power
    dy[DRAWN] = drawn
    if prm[_ACCUMULATOR] > 0.0:
        # Pump less relief less the six valves' draw, into the accumulator and the line.
        net = prm[_PUMP] - prm[_RELIEF_GAIN] * max(ps - prm[_CRACK], 0.0) - drawn
        dy[SUPPLY] = net / supply_capacitance(ps, prm[_PRECHARGE], prm[_GAS], prm[_POLY], prm[_LINE])
    else:
        dy[SUPPLY] = 0.0


# Dormand-Prince 5(4) (Dormand & Prince 1980; Hairer, Norsett & Wanner, Solving ODEs I, 2nd ed., table
# II.5.2): nodes, stages, the 5th-order weights and the weights of the error estimate (5th - 4th order).
_C2, _C3, _C4, _C5 = 1.0 / 5.0, 3.0 / 10.0, 4.0 / 5.0, 8.0 / 9.0
_A21 = 1.0 / 5.0
_A31, _A32 = 3.0 / 40.0, 9.0 / 40.0
_A41, _A42, _A43 = 44.0 / 45.0, -56.0 / 15.0, 32.0 / 9.0
_A51, _A52, _A53, _A54 = 19372.0 / 6561.0, -25360.0 / 2187.0, 64448.0 / 6561.0, -212.0 / 729.0
_A61, _A62, _A63, _A64, _A65 = 9017.0 / 3168.0, -355.0 / 33.0, 46732.0 / 5247.0, 49.0 / 176.0, -5103.0 / 18656.0
_B1, _B3, _B4, _B5, _B6 = 35.0 / 384.0, 500.0 / 1113.0, 125.0 / 192.0, -2187.0 / 6784.0, 11.0 / 84.0
_E1, _E3, _E4, _E5, _E6, _E7 = (71.0 / 57600.0, -71.0 / 16695.0, 71.0 / 1920.0, -17253.0 / 339200.0, 22.0 / 525.0,
                                -1.0 / 40.0)
# Step-size control (Hairer, Norsett & Wanner I, II.4 and DOPRI5): PI control with beta = 0.04 (smooth steps
# where stability, not accuracy, limits them, as the oil columns do), safety 0.9, growth within [0.2, 5],
# no growth right after a rejection.
_SAFETY, _PI_BETA, _GROW_MIN, _GROW_MAX = 0.9, 0.04, 0.2, 5.0
_EXPONENT = 0.2 - 0.75 * _PI_BETA
# Shortest step, as a share of the sample: a step still failing the tolerance there is taken anyway and
# counted (bounds the work of a sample at ~6e4 evaluations).
_MIN_STEP_SHARE = 1.0e-4
# Longest step, times the spectral radius of the Jacobian at the initial state: inside DP5's stability
# region (its boundary is at |lambda h| ~ 3.3 along the rays of the oil columns' eigenvalues), so that a
# state at rest stays at rest instead of being held at the tolerance by rejected steps.
_STABLE_STEP = 2.5
# The first step tried, as a share of the sample; the control finds its own within a sample or two.
_FIRST_STEP_SHARE = 0.1
# Counters of ``step_counts``: accepted, rejected and forced (taken at the shortest step) steps.
STEPS_ACCEPTED, STEPS_REJECTED, STEPS_FORCED = range(3)


def error_scales(spool_natural_freq_rad_s: float, supply_state: bool) -> np.ndarray:
    """The unit each state's local error is measured in, for the tolerance of :func:`advance`, shape (40,).

    1 mm and 0.1 m/s of the centre of mass, 1e-3 of the quaternion and 0.1 rad/s (about the platform's
    motion at sea), the full spool travel and its rate at the valve's bandwidth, 1 MPa of pressure (a
    tenth of the supply), the supply pressure's too where it is a state (``supply_state``); the work
    and the drawn volume are diagnostics, integrated along but not controlled, and a zero scale keeps a
    state out of the error norm entirely (a constant supply does not change the ideal rig's steps).
    """
    scales = np.zeros(STATE_SIZE)
    scales[POS:POS + 3] = 1.0e-3
    scales[VEL:VEL + 3] = 0.1
    scales[QUAT:QUAT + 4] = 1.0e-3
    scales[OMEGA:OMEGA + 3] = 0.1
    scales[SPOOL:SPOOL + 6] = 1.0
    scales[SPOOL_RATE:SPOOL_RATE + 6] = spool_natural_freq_rad_s
    scales[PSI_A:WORK] = 1.0e6
    if supply_state:
        scales[SUPPLY] = 1.0e6
    return scales


@njit(cache=True)
def _flag_events(y: np.ndarray, legs: np.ndarray, prm: np.ndarray, events: np.ndarray) -> None:
    for i in range(6):
        if legs[LEG_LENGTH, i] < prm[_LMIN] or legs[LEG_LENGTH, i] > prm[_LMAX]:
            events[EVENT_END_STOP, i] = 1
        if y[PSI_A + i] < prm[_PV] or y[PSI_B + i] < prm[_PV]:
            events[EVENT_CAVITATION, i] = 1
        if legs[PRESSURE_A, i] > prm[_PREL] or legs[PRESSURE_B, i] > prm[_PREL]:
            events[EVENT_RELIEF, i] = 1


@njit(cache=True)
def advance(y: np.ndarray, valve: np.ndarray, base_coef: np.ndarray, sample_time_s: float, step_s: np.ndarray,
            max_step_s: float, tolerance: float, scales: np.ndarray, prm: np.ndarray, legp: np.ndarray,
            base_joints: np.ndarray, top_joints: np.ndarray, inertia: np.ndarray, inertia_inv: np.ndarray,
            work: np.ndarray, legs: np.ndarray, events: np.ndarray, step_counts: np.ndarray) -> None:
    """Integrate one sample in place with adaptive Dormand-Prince 5(4) steps.

    A step is accepted when the RMS over the states with a scale above zero of its local error estimate,
    each in units of ``scales`` (40,), is at most ``tolerance``; the steps are within [1e-4 of the sample,
    ``max_step_s``] [s], except the last, which ends on the sample (up to 1.1 ``max_step_s``). A step
    failing at the shortest length is taken and counted as forced; a non-finite one ends the sample
    (the state then is not finite either). ``step_s`` (1,) carries the proposed step [s] from
    sample to sample. ``work`` is scratch (9, 40). On return ``legs`` (6, 6) holds the per-leg outputs
    at the end of the sample, ``events`` (3, 6) flags per leg an end-stop contact, a cavitating
    chamber or a chamber above relief cracking at the start or the end of any step of the sample, and
    ``step_counts`` (3,) has grown by the steps taken (see ``rhs`` for the other arguments).
    """
    k1, k2, k3, k4, k5, k6, k7 = work[0], work[1], work[2], work[3], work[4], work[5], work[6]
    stage, trial = work[7], work[8]
    n = y.size
    min_step = _MIN_STEP_SHARE * sample_time_s
    events[:] = 0
    rhs(0.0, y, valve, base_coef, sample_time_s, prm, legp, base_joints, top_joints, inertia, inertia_inv, k1, legs)
    _flag_events(y, legs, prm, events)
    t = 0.0
    h = min(max(step_s[0], min_step), max_step_s)
    previous_error = 1.0e-4
    rejected = False
    done = False
    # ``while True`` with a ``break`` lost the step size between iterations under numba 0.68.1: a flag ends it.
    while not done:
        # The last step ends on the sample; one within 10 % of the rest takes the rest.
        hs = h
        last = False
        if t + 1.1 * h >= sample_time_s:
            hs = sample_time_s - t
            last = True
        for j in range(n):
            stage[j] = y[j] + hs * _A21 * k1[j]
        rhs(t + _C2 * hs, stage, valve, base_coef, sample_time_s, prm, legp, base_joints, top_joints, inertia,
            inertia_inv, k2, legs)
        for j in range(n):
            stage[j] = y[j] + hs * (_A31 * k1[j] + _A32 * k2[j])
        rhs(t + _C3 * hs, stage, valve, base_coef, sample_time_s, prm, legp, base_joints, top_joints, inertia,
            inertia_inv, k3, legs)
        for j in range(n):
            stage[j] = y[j] + hs * (_A41 * k1[j] + _A42 * k2[j] + _A43 * k3[j])
        rhs(t + _C4 * hs, stage, valve, base_coef, sample_time_s, prm, legp, base_joints, top_joints, inertia,
            inertia_inv, k4, legs)
        for j in range(n):
            stage[j] = y[j] + hs * (_A51 * k1[j] + _A52 * k2[j] + _A53 * k3[j] + _A54 * k4[j])
        rhs(t + _C5 * hs, stage, valve, base_coef, sample_time_s, prm, legp, base_joints, top_joints, inertia,
            inertia_inv, k5, legs)
        for j in range(n):
            stage[j] = y[j] + hs * (_A61 * k1[j] + _A62 * k2[j] + _A63 * k3[j] + _A64 * k4[j] + _A65 * k5[j])
        rhs(t + hs, stage, valve, base_coef, sample_time_s, prm, legp, base_joints, top_joints, inertia, inertia_inv,
            k6, legs)
        for j in range(n):
            trial[j] = y[j] + hs * (_B1 * k1[j] + _B3 * k3[j] + _B4 * k4[j] + _B5 * k5[j] + _B6 * k6[j])
        rhs(t + hs, trial, valve, base_coef, sample_time_s, prm, legp, base_joints, top_joints, inertia, inertia_inv,
            k7, legs)
        total, controlled = 0.0, 0
        for j in range(n):
            if scales[j] > 0.0:
                e = hs * (_E1 * k1[j] + _E3 * k3[j] + _E4 * k4[j] + _E5 * k5[j] + _E6 * k6[j] + _E7 * k7[j])
                e /= scales[j]
                total += e * e
                controlled += 1
        error = math.sqrt(total / controlled) / tolerance
        diverged = not math.isfinite(error)         # shortened down to the shortest step, then taken
        if diverged:
            error = math.inf
        # h, not hs: the rest of a sample cut to end on it may lie just above the shortest step.
        if error <= 1.0 or h <= min_step:
            if error > 1.0:
                step_counts[STEPS_FORCED] += 1
            step_counts[STEPS_ACCEPTED] += 1
            for j in range(n):
                y[j] = trial[j]
                k1[j] = k7[j]                       # first same as last: legs holds the outputs at y
            _flag_events(y, legs, prm, events)
            grow = _SAFETY * max(error, 1.0e-10) ** -_EXPONENT * previous_error ** _PI_BETA
            grow = min(_GROW_MAX if not rejected else 1.0, max(_GROW_MIN, grow))
            previous_error = min(max(error, 1.0e-4), 1.0)
            rejected = False
            proposed = hs * grow
            if last and hs < h:             # a step cut short to end the sample says nothing against h
                proposed = max(h, proposed)
            t += hs
            h = min(max(proposed, min_step), max_step_s)
            done = last or diverged                 # a non-finite state: no shorter step mends it
        else:
            step_counts[STEPS_REJECTED] += 1
            h = max(min_step, hs * max(_GROW_MIN, _SAFETY * error ** -0.2))
            rejected = True
    qn = 1.0 / math.sqrt(y[QUAT] ** 2 + y[QUAT + 1] ** 2 + y[QUAT + 2] ** 2 + y[QUAT + 3] ** 2)
    for j in range(QUAT, QUAT + 4):
        y[j] *= qn
    step_s[0] = h


@njit(cache=True)
def quadratic_extrapolation(history: np.ndarray, coef: np.ndarray) -> None:
    """Coefficients (c0, c1, c2) of the quadratic through samples -2, -1, 0 of each row, in tau = t / T.

    Parameters
    ----------
    history : (n, 3) ndarray
        Values at samples k-2, k-1, k, per row.
    coef : (n, 3) ndarray
        Output: theta(tau) = c0 + c1 tau + c2 tau^2 with theta(0) the value at k.
    """
    for i in range(history.shape[0]):
        older, old, now = history[i, 0], history[i, 1], history[i, 2]
        coef[i, 0] = now
        coef[i, 1] = (3.0 * now - 4.0 * old + older) / 2.0
        coef[i, 2] = (now - 2.0 * old + older) / 2.0


@njit(cache=True)
def sample_step(y: np.ndarray, command: np.ndarray, roll: float, pitch: float, history: np.ndarray,
                base_coef: np.ndarray, line: np.ndarray, head: int, delays: np.ndarray, play: np.ndarray,
                sample_time_s: float, step_s: np.ndarray, max_step_s: float, tolerance: float, scales: np.ndarray,
                prm: np.ndarray, legp: np.ndarray, base_joints: np.ndarray, top_joints: np.ndarray,
                inertia: np.ndarray, inertia_inv: np.ndarray, work: np.ndarray, legs: np.ndarray, events: np.ndarray,
                event_samples: np.ndarray, step_counts: np.ndarray) -> int:
    """One plant sample: the attitude (roll, pitch) [rad] of sample k enters the history (2, 3), the
    command u(k) (6,) the dead-time line; then :func:`advance`.

    ``line`` (L, 6) holds the last L commands, the oldest at row ``head``; leg i is driven over this
    sample by the one ``delays[i]`` (6,) samples old (0: the command acts at once), which passes the
    valve's play operator (state ``play`` (6,) [input units], half width ``prm[_HALF_PLAY]``) and takes
    its null bias; then ``command`` takes the oldest row's place. Returns the new head;
    ``event_samples`` (3, 6) counts the samples with each event. A command (-1) or an attitude (-2)
    that is not finite changes nothing and returns that code.
    """
    for i in range(6):
        if not math.isfinite(command[i]):
            return -1
    if not (math.isfinite(roll) and math.isfinite(pitch)):
        return -2
    for i in range(2):
        history[i, 0] = history[i, 1]
        history[i, 1] = history[i, 2]
    history[0, 2] = roll
    history[1, 2] = pitch
    quadratic_extrapolation(history, base_coef)
    rows = line.shape[0]
    valve = np.empty(6)
    half, bias = prm[_HALF_PLAY], prm[_BIAS]
    for i in range(6):
        delay = delays[i]
        held = command[i] if delay == 0 else line[(head + rows - delay) % rows, i]
        play[i] = max(held - half, min(held + half, play[i]))
        valve[i] = play[i] + bias
    if rows:
        line[head] = command
        head = (head + 1) % rows
    advance(y, valve, base_coef, sample_time_s, step_s, max_step_s, tolerance, scales, prm, legp, base_joints,
            top_joints, inertia, inertia_inv, work, legs, events, step_counts)
    event_samples += events
    return head


class HydraulicPlant:
    """Six nonlinear HDUs and the rigid upper platform on the ship-moved base (the ``Plant`` interface).

    Parameters
    ----------
    hydraulics : HydraulicParameters
    mass : MassProperties
        The moving body at sample 0.
    geometry : PlatformGeometry
    rotation_centre_depth_m : float
        Depth of the ship's rotation centre below the base centre [m].
    sample_time_s : float
        Sample period T [s]; the dead time must be a whole number of samples.
    initial_attitude : (roll, pitch)
        Ship attitude at sample 0 [rad]. The plant starts at rest with the platform at its
        stabilised home pose in {g}, spools closed, each cylinder's chambers at the one pressure
        p = F / (A1 - A2) that balances its static leg force F with no flow across the piston
        (so only the external leakage moves it), the dead-time line full of zero commands, the
        valves' play at zero and an accumulator supply at its no-draw pressure, cracking plus override.
    valve : ValveImperfections, optional
        Overlap, hysteresis, null bias and edge gain mismatch (default: none).
    supply : SupplyParameters, optional
        Default: the constant ``supply_pressure_pa``.
    spread : RigSpread, optional
        Per-leg factors and late legs (default: six identical legs).
    sensor : LegSensor, optional
        The leg position sensors behind ``lengths_m`` (default: the true lengths).
    payload : (int, MassProperties), optional
        At the start of this sample the payload is set down: the body becomes this one, moving as the
        plate does (default: ``mass`` throughout).
    """

    def __init__(self, hydraulics: HydraulicParameters, mass: MassProperties, geometry: PlatformGeometry,
                 rotation_centre_depth_m: float, sample_time_s: float, initial_attitude: tuple[float, float],
                 valve: ValveImperfections | None = None, supply: SupplyParameters | None = None,
                 spread: RigSpread | None = None, sensor: LegSensor | None = None,
                 payload: tuple[int, MassProperties] | None = None):
        self.hydraulics = hydraulics
        self.mass = mass
        self.geometry = geometry
        self.valve = valve if valve is not None else ValveImperfections()
        self.supply = supply if supply is not None else SupplyParameters()
        self.spread = spread if spread is not None else RigSpread.ideal()
        self.sensor = sensor if sensor is not None else LegSensor(0.0, 0.0, np.random.default_rng(0))
        self._payload = payload
        self.samples = 0
        self.sample_time_s = float(sample_time_s)
        self.depth_m = float(rotation_centre_depth_m)
        delay = hydraulics.dead_time_s / self.sample_time_s
        self.delay_steps = int(round(delay))
        if abs(delay - self.delay_steps) > 1e-9:
            raise ValueError(f'dead time {hydraulics.dead_time_s} s is not a whole number of samples of '
                             f'{self.sample_time_s} s')
        self._prm = self._pack(hydraulics, mass, geometry, self.depth_m, self.valve, self.supply)
        self._legp = self._pack_legs(hydraulics, self.valve, self.spread)
        self._base_joints = np.ascontiguousarray(geometry.base_joints)
        self._top_joints = np.ascontiguousarray(geometry.top_joints - mass.com_in_p)
        self._inertia = np.ascontiguousarray(mass.inertia_kgm2)
        self._inertia_inv = np.ascontiguousarray(np.linalg.inv(mass.inertia_kgm2))
        self._work = np.zeros((9, STATE_SIZE))
        self._scales = error_scales(hydraulics.spool_natural_freq_rad_s, self.supply.accumulator)
        self._step_s = np.array([_FIRST_STEP_SHARE * self.sample_time_s])
        self.step_counts = np.zeros(3, dtype=np.int64)     # STEPS_ACCEPTED, STEPS_REJECTED, STEPS_FORCED so far
        self._legs = np.zeros((_LEG_OUTPUTS, 6))
        self._events = np.zeros((3, 6), dtype=np.int64)
        self._delays = (self.delay_steps + self.spread.late).astype(np.int64)
        self._line = np.zeros((int(self._delays.max()), 6))
        self._line_head = 0
        self._play = np.zeros(6)
        attitude = np.array([float(initial_attitude[0]), float(initial_attitude[1])])
        self._history = np.repeat(attitude[:, None], 3, axis=1)
        self._coef = np.empty((2, 3))
        quadratic_extrapolation(self._history, self._coef)
        self.event_samples = np.zeros((3, 6), dtype=np.int64)

        self._y = np.zeros(STATE_SIZE)
        self._y[POS:POS + 3] = mass.com_in_p + np.array([0.0, 0.0, geometry.home_height_m])
        self._y[QUAT] = 1.0
        forces = static_leg_forces(geometry, mass, attitude[0], attitude[1], self.depth_m)
        a1, a2 = hydraulics.bore_area_m2, hydraulics.annulus_area_m2
        pressure = np.maximum(forces / (a1 - a2), hydraulics.tank_pressure_pa)
        self._y[PSI_A:PSI_A + 6] = pseudo_pressure((forces + pressure * a2) / a1, hydraulics.vapour_pressure_pa)
        self._y[PSI_B:PSI_B + 6] = pseudo_pressure(pressure, hydraulics.vapour_pressure_pa)
        self._y[SUPPLY] = hydraulics.supply_pressure_pa
        if self.supply.accumulator:
            self._y[SUPPLY] += self.supply.relief_override_pa
        self._evaluate(0.0)
        expected = stabilizing_leg_lengths(geometry, attitude[0], attitude[1], self.depth_m)
        if not np.allclose(self._legs[LEG_LENGTH], expected, atol=1e-12):
            raise AssertionError('initial leg lengths differ from the stabilising ones')
        self._reading = self.sensor.measure(self._legs[LEG_LENGTH])
        self.max_step_s = min(self.sample_time_s, _STABLE_STEP / self.spectral_radius())
        # Load (or compile) the sample's kernel now, not inside the first sample (in real time, a late tick).
        sample_step(self._y.copy(), np.zeros(6), 0.0, 0.0, self._history.copy(), self._coef.copy(), self._line.copy(),
                    0, self._delays, self._play.copy(), self.sample_time_s, self._step_s.copy(), self.max_step_s,
                    hydraulics.tolerance, self._scales, self._prm, self._legp, self._base_joints, self._top_joints,
                    self._inertia, self._inertia_inv, self._work.copy(), self._legs.copy(), self._events.copy(),
                    self.event_samples.copy(), self.step_counts.copy())

    def spectral_radius(self) -> float:
        """Largest |eigenvalue| of the right-hand side's Jacobian at the present state, closed valves [1/s].

        By central differences of a millionth of each state's error scale; the states outside the error
        norm are left out (the diagnostics and a constant supply: nothing changes them or depends on them).
        """
        controlled = np.flatnonzero(self._scales)
        jacobian = np.empty((controlled.size, controlled.size))
        for column, j in enumerate(controlled):
            delta = np.zeros(STATE_SIZE)
            delta[j] = 1.0e-6 * self._scales[j]
            ahead, behind = (self.derivative(0.0, self._y + sign * delta, np.zeros(6), self._coef)
                             for sign in (1.0, -1.0))
            jacobian[:, column] = (ahead - behind)[controlled] / (2.0 * delta[j])
        return float(np.abs(np.linalg.eigvals(jacobian)).max())

    @classmethod
    def from_params(cls, params: Mapping, initial_attitude: tuple[float, float]) -> 'HydraulicPlant':
        """Build from validated flat parameters (``plant.hydraulic.*``, ``plant.platform.*``, ``plant.valve.*``,
        ``plant.supply.*``, ``plant.leg_sensor.*``, ``rig.*``, geometry).

        A payload set down at ``plant.platform.payload_from_s`` > 0 comes at the first sample starting then
        or later; before it the body is the platform without it.
        """
        geometry = PlatformGeometry.from_params(params)
        loaded = MassProperties.from_params(params, geometry)
        sample_time_s = params['timing.sample_time_s']
        set_down = math.ceil(params['plant.platform.payload_from_s'] / sample_time_s - 1e-9)
        mass, payload = loaded, None
        if set_down > 0:
            mass, payload = MassProperties.from_params(params, geometry, payload=False), (set_down, loaded)
        return cls(HydraulicParameters.from_params(params), mass, geometry, params['ship.rotation_centre_depth_m'],
                   sample_time_s, initial_attitude, ValveImperfections.from_params(params),
                   SupplyParameters.from_params(params), RigSpread.from_params(params), LegSensor.from_params(params),
                   payload)

    @staticmethod
    def _pack(h: HydraulicParameters, mass: MassProperties, geometry: PlatformGeometry, depth: float,
              valve: ValveImperfections, supply: SupplyParameters) -> np.ndarray:
        prm = np.empty(_N_SCALARS)
        prm[[_PT, _PV, _PREL, _CREL, _BETA]] = (h.tank_pressure_pa, h.vapour_pressure_pa, h.relief_pressure_pa,
                                                h.relief_conductance_m3_s_pa, h.bulk_modulus_pa)
        prm[[_A1, _A2, _VD1, _VD2, _PTR]] = (h.bore_area_m2, h.annulus_area_m2, h.dead_volume_a_m3,
                                             h.dead_volume_b_m3, h.valve_laminar_pressure_pa)
        prm[[_WV, _ZV, _VS, _KS, _CS]] = (h.spool_natural_freq_rad_s, h.spool_damping_ratio,
                                          h.friction_smoothing_mps, h.end_stop_stiffness_n_m, h.end_stop_damping_n_s_m)
        prm[[_LMIN, _LMAX, _MASS, _DEPTH, _GRAV]] = (geometry.leg_min_m, geometry.leg_max_m, mass.mass_kg, depth,
                                                     GRAVITY_MPS2)
        prm[[_OVERLAP, _HALF_PLAY, _BIAS]] = (valve.overlap, valve.hysteresis * U_FULL / 2.0,
                                              valve.null_bias * U_FULL)
        prm[[_ACCUMULATOR, _PUMP, _CRACK, _RELIEF_GAIN]] = (float(supply.accumulator), supply.pump_flow_m3_s,
                                                            h.supply_pressure_pa,
                                                            supply.pump_flow_m3_s / supply.relief_override_pa)
        prm[[_PRECHARGE, _GAS, _POLY, _LINE]] = (supply.precharge_ratio * h.supply_pressure_pa,
                                                 supply.accumulator_volume_m3, supply.polytropic_exponent,
                                                 supply.line_volume_m3 / h.bulk_modulus_pa)
        return prm

    @staticmethod
    def _pack_legs(h: HydraulicParameters, valve: ValveImperfections, spread: RigSpread) -> np.ndarray:
        legp = np.empty((_N_LEG_PARAMS, 6))
        gain = h.flow_coefficient * spread.flow_gain
        legp[_K_EXTEND] = gain * (1.0 + valve.edge_gain_mismatch / 2.0)
        legp[_K_RETRACT] = gain * (1.0 - valve.edge_gain_mismatch / 2.0)
        legp[_LEAK_IN] = h.internal_leakage_m3_s_pa * spread.leakage
        legp[_LEAK_EX] = h.external_leakage_m3_s_pa * spread.leakage
        legp[_VISCOUS] = h.viscous_friction_n_s_m * spread.friction
        legp[_COULOMB] = h.coulomb_friction_n * spread.friction
        return legp

    def _carry(self, mass: MassProperties) -> None:
        """The body becomes ``mass``, moving as before: its centre of mass state moves to the new centre."""
        rot = _rotation(self._y[QUAT:QUAT + 4])
        shift = rot @ (mass.com_in_p - self.mass.com_in_p)
        self._y[POS:POS + 3] += shift
        self._y[VEL:VEL + 3] += np.cross(rot @ self._y[OMEGA:OMEGA + 3], shift)
        self.mass = mass
        self._prm[_MASS] = mass.mass_kg
        self._top_joints = np.ascontiguousarray(self.geometry.top_joints - mass.com_in_p)
        self._inertia = np.ascontiguousarray(mass.inertia_kgm2)
        self._inertia_inv = np.ascontiguousarray(np.linalg.inv(mass.inertia_kgm2))

    def _evaluate(self, t: float) -> np.ndarray:
        dy = np.empty(STATE_SIZE)
        rhs(t, self._y, np.zeros(6), self._coef, self.sample_time_s, self._prm, self._legp, self._base_joints,
            self._top_joints, self._inertia, self._inertia_inv, dy, self._legs)
        return dy

    @property
    def lengths_m(self) -> np.ndarray:
        """Leg lengths y(k) as the leg sensors report them [m], shape (6,)."""
        return self._reading.copy()

    @property
    def true_lengths_m(self) -> np.ndarray:
        """Leg lengths y(k) [m], shape (6,)."""
        return self._legs[LEG_LENGTH].copy()

    @property
    def leg_velocities_mps(self) -> np.ndarray:
        """Leg extension rates at k [m/s], shape (6,)."""
        return self._legs[LEG_RATE].copy()

    @property
    def leg_forces_n(self) -> np.ndarray:
        """Cylinder forces along the legs at k, pushing the platform away from the base [N], shape (6,)."""
        return self._legs[LEG_FORCE].copy()

    @property
    def pressures_pa(self) -> np.ndarray:
        """Bore- and rod-chamber pressures at k [Pa, absolute], shape (6, 2)."""
        return self._legs[PRESSURE_A:PRESSURE_B + 1].T.copy()

    @property
    def supply_pressure_pa(self) -> float:
        """Supply pressure at k [Pa, absolute]."""
        return float(self._y[SUPPLY])

    @property
    def supply_flows_m3_s(self) -> np.ndarray:
        """Flow each leg's valve draws from the supply through its open P edge at k [m^3/s], shape (6,)."""
        return self._legs[SUPPLY_FLOW].copy()

    @property
    def drawn_volume_m3(self) -> float:
        """Oil drawn from the supply by the six valves since sample 0 [m^3]."""
        return float(self._y[DRAWN])

    @property
    def spool_positions(self) -> np.ndarray:
        """Relative spool positions x_v at k (+-1 = fully open; beyond that the opening saturates), shape (6,)."""
        return self._y[SPOOL:SPOOL + 6].copy()

    @property
    def end_stop_samples(self) -> np.ndarray:
        """Samples so far in which each leg touched an end stop, shape (6,)."""
        return self.event_samples[EVENT_END_STOP].copy()

    @property
    def cavitation_samples(self) -> np.ndarray:
        """Samples so far in which a chamber of each leg cavitated, shape (6,)."""
        return self.event_samples[EVENT_CAVITATION].copy()

    @property
    def relief_samples(self) -> np.ndarray:
        """Samples so far in which a chamber of each leg was above relief cracking, shape (6,)."""
        return self.event_samples[EVENT_RELIEF].copy()

    @property
    def state(self) -> np.ndarray:
        """A copy of the state vector (module doc), shape (40,)."""
        return self._y.copy()

    @property
    def base_coefficients(self) -> np.ndarray:
        """Roll and pitch of the last sample's base extrapolation, c0 + c1 tau + c2 tau^2 [rad], shape (2, 3)."""
        return self._coef.copy()

    @property
    def base_attitude(self) -> tuple[float, float]:
        """The extrapolated ship attitude (roll, pitch) the base has at k [rad]."""
        roll, pitch = self._coef.sum(axis=1)
        return float(roll), float(pitch)

    def derivative(self, t: float, y: np.ndarray, valve: np.ndarray, base_coef: np.ndarray) -> np.ndarray:
        """The right-hand side at time t [s] into a sample with spool commands ``valve`` (6,) (after the play
        operator and null bias) and the base extrapolation ``base_coef`` (2, 3): for checks of the
        integrator, shape (40,)."""
        dy = np.empty(STATE_SIZE)
        legs = np.empty((_LEG_OUTPUTS, 6))
        rhs(float(t), np.ascontiguousarray(y, dtype=float), np.ascontiguousarray(valve, dtype=float),
            np.ascontiguousarray(base_coef, dtype=float), self.sample_time_s, self._prm, self._legp,
            self._base_joints, self._top_joints, self._inertia, self._inertia_inv, dy, legs)
        return dy

    def residual_motion(self) -> np.ndarray:
        """Pose of {p} in {g} at k minus its home pose: (surge, sway, heave [m], roll, pitch, yaw [rad])."""
        q = self._y[QUAT:QUAT + 4]
        rot = _rotation(q)
        origin = self._y[POS:POS + 3] - rot @ self.mass.com_in_p
        pose = np.concatenate([origin, euler_from_matrix(rot)])
        pose[2] -= self.geometry.home_height_m
        return pose

    def step(self, valve_input: np.ndarray, ship_attitude: tuple[float, float]) -> np.ndarray:
        """Apply the commands u(k) (6,) [eq. 10 input units] with the ship at (roll, pitch) [rad] at k.

        The command enters the dead-time line; the one given ``delay_steps`` samples ago (one more on a
        late leg) drives the spools over [t_k, t_k+1]. Returns the leg lengths y(k+1) the sensors
        report [m].
        """
        u = np.array(valve_input, dtype=float)           # writable: the kernel's type loaded at construction
        if u.shape != (6,):
            raise ValueError(f'valve input must be 6 finite numbers, got {u!r}')
        if self._payload is not None and self.samples >= self._payload[0]:
            self._carry(self._payload[1])
            self._payload = None
        # The kernel tests finiteness before it changes anything: a numpy test would cost more than it does.
        head = sample_step(self._y, u, float(ship_attitude[0]), float(ship_attitude[1]), self._history, self._coef,
                           self._line, self._line_head, self._delays, self._play, self.sample_time_s, self._step_s,
                           self.max_step_s, self.hydraulics.tolerance, self._scales, self._prm, self._legp,
                           self._base_joints, self._top_joints, self._inertia, self._inertia_inv, self._work,
                           self._legs, self._events, self.event_samples, self.step_counts)
        if head == -1:
            raise ValueError(f'valve input must be 6 finite numbers, got {u!r}')
        if head == -2:
            raise ValueError(f'ship attitude must be finite, got {ship_attitude!r}')
        self._line_head = head
        self.samples += 1
        self._reading = self.sensor.measure(self._legs[LEG_LENGTH])
        return self._reading.copy()


def _rotation(q: np.ndarray) -> np.ndarray:
    """Rotation matrix of the quaternion (w, x, y, z), normalised first."""
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
