"""The hydraulic plant: six valve-controlled asymmetric cylinders under the rigid upper platform.

State (``STATE_SIZE`` = 38 floats, SI, {g} the inertial frame):

====================  =========================================================
``POS`` (3)           centre of mass of the moving body in {g} [m]
``VEL`` (3)           its velocity in {g} [m/s]
``QUAT`` (4)          attitude of {p} in {g}, unit quaternion (w, x, y, z)
``OMEGA`` (3)         angular velocity in {p} axes [rad/s]
``SPOOL`` (6)         relative spool positions x_v (+-1 = fully open)
``SPOOL_RATE`` (6)    their rates [1/s]
``PSI_A``/``PSI_B``   pseudo-pressures of bore and rod chambers [Pa] (see ``hydraulics``)
``WORK`` (1)          work done by the six leg forces on the moving body [J]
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

Integration: classical RK4, ``substeps`` fixed steps per sample, in a numba
kernel on preallocated arrays. The fastest modes are real: an orifice fully
open near zero drop into a stroke-end chamber (a leg stalled on its stop),
lambda = beta / V_dead K / sqrt(p_tr) ~ -9100 1/s at the defaults; the oil
columns sit near -875 +- 160j 1/s at mid-stroke. The default 40 steps of
0.25 ms give |lambda h| <= 2.3, inside RK4's real-axis limit 2.79.
"""
from __future__ import annotations

import math
from typing import Mapping

import numpy as np
from numba import njit

from mpmpc_common.geometry import PlatformGeometry
from mpmpc_common.kinematics import euler_from_matrix, stabilizing_leg_lengths
from mpmpc_plant.hydraulics import U_FULL, HydraulicParameters, chamber_pressure, orifice_flow, pseudo_pressure
from mpmpc_plant.platform_dynamics import GRAVITY_MPS2, MassProperties, static_leg_forces

POS, VEL, QUAT, OMEGA, SPOOL, SPOOL_RATE, PSI_A, PSI_B, WORK = 0, 3, 6, 10, 13, 19, 25, 31, 37
STATE_SIZE = 38
# Rows of the per-leg output of the right-hand side.
LEG_LENGTH, LEG_RATE, LEG_FORCE, PRESSURE_A, PRESSURE_B = range(5)
# Per-sample event flags: a leg beyond its stroke, a chamber cavitating, a chamber above relief cracking.
EVENT_END_STOP, EVENT_CAVITATION, EVENT_RELIEF = range(3)

# Indices into the packed scalar parameters of the kernel.
(_PS, _PT, _PV, _PREL, _CREL, _BETA, _A1, _A2, _VD1, _VD2, _KV, _PTR, _WV, _ZV, _CI, _CE, _BV, _FC, _VS, _KS,
 _CS, _LMIN, _LMAX, _MASS, _DEPTH, _GRAV) = range(26)
_N_SCALARS = 26


@njit(cache=True)
def rhs(t: float, y: np.ndarray, valve: np.ndarray, base_coef: np.ndarray, sample_time_s: float,
        prm: np.ndarray, base_joints: np.ndarray, top_joints: np.ndarray, inertia: np.ndarray,
        inertia_inv: np.ndarray, dy: np.ndarray, legs: np.ndarray) -> None:
    """Time derivative of the plant state.

    Parameters
    ----------
    t : float
        Time since the start of the sample [s].
    y : (38,) ndarray
        State (module doc).
    valve : (6,) ndarray
        Valve commands reaching the spools over this sample [eq. 10 input units].
    base_coef : (2, 3) ndarray
        Roll and pitch over the sample: c0 + c1 tau + c2 tau^2, tau = t / T [rad].
    sample_time_s : float
        T [s].
    prm : (26,) ndarray
        Packed scalar parameters (``HydraulicPlant._pack``).
    base_joints : (6, 3) ndarray
        a_i in {e} [m].
    top_joints : (6, 3) ndarray
        b_i relative to the centre of mass, {p} axes [m].
    inertia, inertia_inv : (3, 3) ndarray
        Inertia about the centre of mass in {p} axes and its inverse [kg m^2].
    dy : (38,) ndarray
        Output: the derivative.
    legs : (5, 6) ndarray
        Output per leg: length [m], rate [m/s], force [N], bore and rod chamber pressures [Pa].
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

    ps, pt, pv, prel, crel = prm[_PS], prm[_PT], prm[_PV], prm[_PREL], prm[_CREL]
    beta, a1, a2, kv, ptr = prm[_BETA], prm[_A1], prm[_A2], prm[_KV], prm[_PTR]
    lmin, lmax = prm[_LMIN], prm[_LMAX]
    fx = fy = fz = 0.0
    tx = ty = tz = 0.0
    power = 0.0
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
        if xv >= 0.0:
            q1 = orifice_flow(kv * xv, ps - p1, ptr)
            q2 = -orifice_flow(kv * xv, p2 - pt, ptr)
        else:
            q1 = -orifice_flow(-kv * xv, p1 - pt, ptr)
            q2 = orifice_flow(-kv * xv, ps - p2, ptr)
        q_int = prm[_CI] * (p1 - p2)
        q1 -= q_int + prm[_CE] * (p1 - pt) + crel * max(p1 - prel, 0.0) + a1 * rate
        q2 += q_int - prm[_CE] * (p2 - pt) - crel * max(p2 - prel, 0.0) + a2 * rate
        dy[PSI_A + i] = beta * q1 / (prm[_VD1] + a1 * (length - lmin))
        dy[PSI_B + i] = beta * q2 / (prm[_VD2] + a2 * (lmax - length))

        force = p1 * a1 - p2 * a2 - prm[_BV] * rate - prm[_FC] * math.tanh(rate / prm[_VS])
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


@njit(cache=True)
def advance(y: np.ndarray, valve: np.ndarray, base_coef: np.ndarray, sample_time_s: float, substeps: int,
            prm: np.ndarray, base_joints: np.ndarray, top_joints: np.ndarray, inertia: np.ndarray,
            inertia_inv: np.ndarray, work: np.ndarray, legs: np.ndarray, events: np.ndarray) -> None:
    """Integrate one sample in place with ``substeps`` RK4 steps.

    ``work`` is scratch (5, 38); on return ``legs`` (5, 6) holds the per-leg outputs at the end of
    the sample and ``events`` (3, 6) flags, per leg, an end-stop contact, a cavitating chamber or a
    chamber above relief cracking at any step of the sample (see ``rhs`` for the other arguments).
    """
    h = sample_time_s / substeps
    k1, k2, k3, k4, tmp = work[0], work[1], work[2], work[3], work[4]
    events[:] = 0
    n = y.size
    for step in range(substeps):
        t = step * h
        rhs(t, y, valve, base_coef, sample_time_s, prm, base_joints, top_joints, inertia, inertia_inv, k1, legs)
        for i in range(6):
            if legs[LEG_LENGTH, i] < prm[_LMIN] or legs[LEG_LENGTH, i] > prm[_LMAX]:
                events[EVENT_END_STOP, i] = 1
            if y[PSI_A + i] < prm[_PV] or y[PSI_B + i] < prm[_PV]:
                events[EVENT_CAVITATION, i] = 1
            if legs[PRESSURE_A, i] > prm[_PREL] or legs[PRESSURE_B, i] > prm[_PREL]:
                events[EVENT_RELIEF, i] = 1
        for j in range(n):
            tmp[j] = y[j] + 0.5 * h * k1[j]
        rhs(t + 0.5 * h, tmp, valve, base_coef, sample_time_s, prm, base_joints, top_joints, inertia,
            inertia_inv, k2, legs)
        for j in range(n):
            tmp[j] = y[j] + 0.5 * h * k2[j]
        rhs(t + 0.5 * h, tmp, valve, base_coef, sample_time_s, prm, base_joints, top_joints, inertia,
            inertia_inv, k3, legs)
        for j in range(n):
            tmp[j] = y[j] + h * k3[j]
        rhs(t + h, tmp, valve, base_coef, sample_time_s, prm, base_joints, top_joints, inertia, inertia_inv,
            k4, legs)
        for j in range(n):
            y[j] += h / 6.0 * (k1[j] + 2.0 * (k2[j] + k3[j]) + k4[j])
        qn = 1.0 / math.sqrt(y[QUAT] ** 2 + y[QUAT + 1] ** 2 + y[QUAT + 2] ** 2 + y[QUAT + 3] ** 2)
        for j in range(QUAT, QUAT + 4):
            y[j] *= qn
    rhs(sample_time_s, y, valve, base_coef, sample_time_s, prm, base_joints, top_joints, inertia, inertia_inv,
        k1, legs)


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
                base_coef: np.ndarray, line: np.ndarray, head: int, sample_time_s: float, substeps: int,
                prm: np.ndarray, base_joints: np.ndarray, top_joints: np.ndarray, inertia: np.ndarray,
                inertia_inv: np.ndarray, work: np.ndarray, legs: np.ndarray, events: np.ndarray,
                event_samples: np.ndarray) -> int:
    """One plant sample: the attitude (roll, pitch) [rad] of sample k enters the history (2, 3), the
    command u(k) (6,) the dead-time line; then :func:`advance`.

    ``line`` (N, 6) holds the last N commands, the oldest at row ``head``: it drives the spools
    over this sample and ``command`` takes its place (N = 0: the command acts at once). Returns
    the new head; ``event_samples`` (3, 6) counts the samples with each event.
    """
    for i in range(2):
        history[i, 0] = history[i, 1]
        history[i, 1] = history[i, 2]
    history[0, 2] = roll
    history[1, 2] = pitch
    quadratic_extrapolation(history, base_coef)
    if line.shape[0]:
        valve = line[head].copy()
        line[head] = command
        head = (head + 1) % line.shape[0]
    else:
        valve = command
    advance(y, valve, base_coef, sample_time_s, substeps, prm, base_joints, top_joints, inertia, inertia_inv,
            work, legs, events)
    event_samples += events
    return head


class HydraulicPlant:
    """Six nonlinear HDUs and the rigid upper platform on the ship-moved base (the ``Plant`` interface).

    Parameters
    ----------
    hydraulics : HydraulicParameters
    mass : MassProperties
    geometry : PlatformGeometry
    rotation_centre_depth_m : float
        Depth of the ship's rotation centre below the base centre [m].
    sample_time_s : float
        Sample period T [s]; the dead time must be a whole number of samples.
    initial_attitude : (roll, pitch)
        Ship attitude at sample 0 [rad]. The plant starts at rest with the platform at its
        stabilised home pose in {g}, spools closed, each cylinder's chambers at the one pressure
        p = F / (A1 - A2) that balances its static leg force F with no flow across the piston
        (so only the external leakage moves it), and the dead-time line full of zero commands.
    """

    def __init__(self, hydraulics: HydraulicParameters, mass: MassProperties, geometry: PlatformGeometry,
                 rotation_centre_depth_m: float, sample_time_s: float, initial_attitude: tuple[float, float]):
        self.hydraulics = hydraulics
        self.mass = mass
        self.geometry = geometry
        self.sample_time_s = float(sample_time_s)
        self.depth_m = float(rotation_centre_depth_m)
        delay = hydraulics.dead_time_s / self.sample_time_s
        self.delay_steps = int(round(delay))
        if abs(delay - self.delay_steps) > 1e-9:
            raise ValueError(f'dead time {hydraulics.dead_time_s} s is not a whole number of samples of '
                             f'{self.sample_time_s} s')
        self._prm = self._pack(hydraulics, mass, geometry, self.depth_m)
        self._base_joints = np.ascontiguousarray(geometry.base_joints)
        self._top_joints = np.ascontiguousarray(geometry.top_joints - mass.com_in_p)
        self._inertia = np.ascontiguousarray(mass.inertia_kgm2)
        self._inertia_inv = np.ascontiguousarray(np.linalg.inv(mass.inertia_kgm2))
        self._work = np.zeros((5, STATE_SIZE))
        self._legs = np.zeros((5, 6))
        self._events = np.zeros((3, 6), dtype=np.int64)
        self._line = np.zeros((self.delay_steps, 6))
        self._line_head = 0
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
        self._evaluate(0.0)
        expected = stabilizing_leg_lengths(geometry, attitude[0], attitude[1], self.depth_m)
        if not np.allclose(self._legs[LEG_LENGTH], expected, atol=1e-12):
            raise AssertionError('initial leg lengths differ from the stabilising ones')

    @classmethod
    def from_params(cls, params: Mapping, initial_attitude: tuple[float, float]) -> 'HydraulicPlant':
        """Build from validated flat parameters (``plant.hydraulic.*``, ``plant.platform.*``, geometry)."""
        geometry = PlatformGeometry.from_params(params)
        return cls(HydraulicParameters.from_params(params), MassProperties.from_params(params, geometry), geometry,
                   params['ship.rotation_centre_depth_m'], params['timing.sample_time_s'], initial_attitude)

    @staticmethod
    def _pack(h: HydraulicParameters, mass: MassProperties, geometry: PlatformGeometry, depth: float) -> np.ndarray:
        prm = np.empty(_N_SCALARS)
        prm[[_PS, _PT, _PV, _PREL, _CREL, _BETA]] = (h.supply_pressure_pa, h.tank_pressure_pa, h.vapour_pressure_pa,
                                                     h.relief_pressure_pa, h.relief_conductance_m3_s_pa,
                                                     h.bulk_modulus_pa)
        prm[[_A1, _A2, _VD1, _VD2, _KV, _PTR]] = (h.bore_area_m2, h.annulus_area_m2, h.dead_volume_a_m3,
                                                  h.dead_volume_b_m3, h.flow_coefficient, h.valve_laminar_pressure_pa)
        prm[[_WV, _ZV, _CI, _CE]] = (h.spool_natural_freq_rad_s, h.spool_damping_ratio, h.internal_leakage_m3_s_pa,
                                     h.external_leakage_m3_s_pa)
        prm[[_BV, _FC, _VS, _KS, _CS]] = (h.viscous_friction_n_s_m, h.coulomb_friction_n, h.friction_smoothing_mps,
                                          h.end_stop_stiffness_n_m, h.end_stop_damping_n_s_m)
        prm[[_LMIN, _LMAX, _MASS, _DEPTH, _GRAV]] = (geometry.leg_min_m, geometry.leg_max_m, mass.mass_kg, depth,
                                                     GRAVITY_MPS2)
        return prm

    def _evaluate(self, t: float) -> np.ndarray:
        dy = np.empty(STATE_SIZE)
        rhs(t, self._y, np.zeros(6), self._coef, self.sample_time_s, self._prm, self._base_joints,
            self._top_joints, self._inertia, self._inertia_inv, dy, self._legs)
        return dy

    @property
    def lengths_m(self) -> np.ndarray:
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
        """A copy of the state vector (module doc), shape (38,)."""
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
        """The right-hand side at time t [s] into a sample with spool commands ``valve`` (6,) and the base
        extrapolation ``base_coef`` (2, 3): for checks of the integrator, shape (38,)."""
        dy = np.empty(STATE_SIZE)
        legs = np.empty((5, 6))
        rhs(float(t), np.ascontiguousarray(y, dtype=float), np.ascontiguousarray(valve, dtype=float),
            np.ascontiguousarray(base_coef, dtype=float), self.sample_time_s, self._prm, self._base_joints,
            self._top_joints, self._inertia, self._inertia_inv, dy, legs)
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

        The command enters the dead-time line; the one given ``delay_steps`` samples ago drives
        the spools over [t_k, t_k+1]. Returns the leg lengths y(k+1) [m].
        """
        u = np.asarray(valve_input, dtype=float)
        if u.shape != (6,) or not math.isfinite(u.sum()):
            raise ValueError(f'valve input must be 6 finite numbers, got {u!r}')
        self._line_head = sample_step(self._y, u, float(ship_attitude[0]), float(ship_attitude[1]), self._history,
                                      self._coef, self._line, self._line_head, self.sample_time_s,
                                      self.hydraulics.substeps, self._prm, self._base_joints, self._top_joints,
                                      self._inertia, self._inertia_inv, self._work, self._legs, self._events,
                                      self.event_samples)
        return self._legs[LEG_LENGTH].copy()


def _rotation(q: np.ndarray) -> np.ndarray:
    """Rotation matrix of the quaternion (w, x, y, z), normalised first."""
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
