"""The kinematics of a sample, compiled: the plant's platform pose and the controller's stabilising legs.

:func:`stabilizing_legs` evaluates ``kinematics.stabilizing_leg_lengths`` for the controller's
N_d + N_p forecast attitudes with the stroke clip, one loop instead of a dozen numpy calls
(~35 -> ~2 us a sample). The rest of this docstring is about the forward kinematics.

The equations, tolerance and stopping rule are those of ``kinematics._solve_pose`` (see there);
this is its single-pose case written out in scalar loops and compiled with numba. A pose a sample
is a 6x6 Newton solve of a few iterations: numpy spent ~170 us of call overhead on its dozens of
tiny array operations, ``residual_motion`` through these loops takes ~5 us. numba because the
plant already depends on it (``mpmpc_plant.hydraulic_plant``); ``cache=True`` keeps the
compilation (~2.5 s) to the first process after a change (loading the cache then takes ~15 ms).
``kinematics`` imports this module on its first single pose, so a process that never solves one
does not import numba.

Status codes (the caller raises): ``OK``, ``SINGULAR`` (a zero pivot), ``NOT_CONVERGED`` (within
``max_iter`` steps), ``BELOW_BASE`` (the mirror assembly), ``BAD_LENGTHS`` (not finite and
positive).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

OK, SINGULAR, NOT_CONVERGED, BELOW_BASE, BAD_LENGTHS = range(5)


@njit(cache=True)
def solve_pose(base: np.ndarray, top: np.ndarray, top_radius: float, lengths: np.ndarray, q: np.ndarray,
               tol: float, max_iter: int) -> tuple[int, float]:
    """Newton-Raphson in place on the pose ``q`` (6,) whose legs to ``base`` (3, 6) have ``lengths`` (6,).

    ``base`` and ``top`` hold the joints as columns, the base ones in the frame of ``q``, the top
    ones in {p}. Returns (status, max |f_i|) with f_i = |v_i|^2 - L_i^2 [m^2] of the last
    evaluated pose.
    """
    target = np.empty(6)
    bound = math.inf
    target_max = 0.0
    for i in range(6):
        target[i] = lengths[i] * lengths[i]
        bound = min(bound, lengths[i])
        target_max = max(target_max, target[i])
    bound *= tol
    f = np.empty(6)
    dq = np.empty(6)
    jac = np.empty((6, 6))
    rb = np.empty((4, 3))               # R b_i and its derivatives by roll, pitch, yaw
    f_max = math.nan
    for step in range(max_iter + 1):
        cr, sr = math.cos(q[3]), math.sin(q[3])
        cp, sp = math.cos(q[4]), math.sin(q[4])
        cy, sy = math.cos(q[5]), math.sin(q[5])
        f_max = 0.0
        for i in range(6):
            bx, by, bz = top[0, i], top[1, i], top[2, i]
            # R = Rz(yaw) Ry(pitch) Rx(roll) applied to b_i, via w = Rx b_i and u = Ry w.
            wy = cr * by - sr * bz
            wz = sr * by + cr * bz
            ux = cp * bx + sp * wz
            uz = -sp * bx + cp * wz
            rb[0, 0] = cy * ux - sy * wy
            rb[0, 1] = sy * ux + cy * wy
            rb[0, 2] = uz
            # d/droll: w' = (0, -wz, wy), so u' = (sp wy, -wz, cp wy).
            dux = sp * wy
            rb[1, 0] = cy * dux + sy * wz
            rb[1, 1] = sy * dux - cy * wz
            rb[1, 2] = cp * wy
            # d/dpitch: u' = (uz, 0, -ux) with w fixed.
            rb[2, 0] = cy * uz
            rb[2, 1] = sy * uz
            rb[2, 2] = -ux
            # d/dyaw: (-y, x, 0) of R b_i.
            rb[3, 0] = -rb[0, 1]
            rb[3, 1] = rb[0, 0]
            rb[3, 2] = 0.0
            vx = rb[0, 0] + (q[0] - base[0, i])
            vy = rb[0, 1] + (q[1] - base[1, i])
            vz = rb[0, 2] + (q[2] - base[2, i])
            fi = vx * vx + vy * vy + vz * vz - target[i]
            f[i] = fi
            a = abs(fi)
            if a > f_max or a != a:     # NaN is kept: it never converges
                f_max = a
            jac[i, 0], jac[i, 1], jac[i, 2] = vx, vy, vz
            for k in range(1, 4):
                jac[i, 2 + k] = vx * rb[k, 0] + vy * rb[k, 1] + vz * rb[k, 2]
        if f_max <= bound:
            return OK, f_max
        if step == max_iter:
            break
        for i in range(6):
            dq[i] = 0.5 * f[i]
        if not _lu_solve(jac, dq):
            return SINGULAR, f_max
        for k in range(6):
            q[k] -= dq[k]
        # No confirming evaluation when a Taylor bound already certifies the next residual: with
        # s = sum |d angle| and |d(R b)/d angle|, |d2(R b)/d angle2| <= |b|, f_i(q + dq) =
        # 2 v_i . (dv_i - Dv_i dq) + |dv_i|^2 is at most |v_i| |b| s^2 + (|dp| + |b| s)^2.
        s = abs(dq[3]) + abs(dq[4]) + abs(dq[5])
        b_s = top_radius * s
        dp_norm = math.sqrt(dq[0] * dq[0] + dq[1] * dq[1] + dq[2] * dq[2])
        if math.sqrt(f_max + target_max) * b_s * s + (dp_norm + b_s) ** 2 <= bound:
            return OK, f_max
    return NOT_CONVERGED, f_max


@njit(cache=True)
def _lu_solve(a: np.ndarray, b: np.ndarray) -> bool:
    """Solves a x = b into ``b`` by Gaussian elimination with partial pivoting (as LAPACK's dgesv),
    overwriting ``a``; False if a pivot is exactly zero."""
    n = len(b)
    for c in range(n):
        p = c
        for r in range(c + 1, n):
            if abs(a[r, c]) > abs(a[p, c]):
                p = r
        if a[p, c] == 0.0:
            return False
        if p != c:
            for k in range(c, n):
                a[c, k], a[p, k] = a[p, k], a[c, k]
            b[c], b[p] = b[p], b[c]
        inv = 1.0 / a[c, c]
        for r in range(c + 1, n):
            m = a[r, c] * inv
            if m != 0.0:
                for k in range(c + 1, n):
                    a[r, k] -= m * a[c, k]
                b[r] -= m * b[c]
    for c in range(n - 1, -1, -1):
        acc = b[c]
        for k in range(c + 1, n):
            acc -= a[c, k] * b[k]
        b[c] = acc / a[c, c]
    return True


@njit(cache=True)
def residual_pose(base_e: np.ndarray, top: np.ndarray, top_radius: float, home_height: float, lengths: np.ndarray,
                  roll: float, pitch: float, depth: float, guess: np.ndarray, tol: float,
                  max_iter: int) -> tuple[int, float, np.ndarray]:
    """``kinematics.residual_motion`` of one pose: (status, max |f_i| [m^2], residual (6,)).

    ``base_e`` (3, 6) holds the base joints in {e}; the ship at (roll, pitch) [rad] turns about
    a centre ``depth`` [m] below the base; ``guess`` (6,) is the warm start (a residual).
    """
    for i in range(6):
        if not (lengths[i] > 0.0 and lengths[i] < math.inf):
            return BAD_LENGTHS, math.nan, np.full(6, math.nan)
    # g_R_e = Ry(pitch) Rx(roll), g_e = d (g_R_e e_z - e_z): base joints g_e + g_R_e a_i in {g}.
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    ez = np.array([sp * cr, -sr, cp * cr])
    g_e = np.array([depth * ez[0], depth * ez[1], depth * (ez[2] - 1.0)])
    base = np.empty((3, 6))
    for i in range(6):
        ax, ay, az = base_e[0, i], base_e[1, i], base_e[2, i]
        base[0, i] = cp * ax + sp * sr * ay + sp * cr * az + g_e[0]
        base[1, i] = cr * ay - sr * az + g_e[1]
        base[2, i] = -sp * ax + cp * sr * ay + cp * cr * az + g_e[2]
    q = guess.copy()
    q[2] += home_height
    status, f_max = solve_pose(base, top, top_radius, lengths, q, tol, max_iter)
    if status == OK:
        # Height of {p} above the tilted base plane, as forward_kinematics' z > 0.
        height = ez[0] * (q[0] - g_e[0]) + ez[1] * (q[1] - g_e[1]) + ez[2] * (q[2] - g_e[2])
        if not height > 0.0:
            status = BELOW_BASE
    q[2] -= home_height
    return status, f_max, q


@njit(cache=True)
def stabilizing_legs(attitudes: np.ndarray, form: np.ndarray, leg_min_m: float, leg_max_m: float,
                     legs: np.ndarray, cut: np.ndarray) -> None:
    """Stroke-limited stabilising leg lengths of m attitudes, as ``kinematics.stabilizing_leg_lengths``.

    ``attitudes`` (m, 2) roll, pitch [rad]; ``form`` (9, 6) the quadratic form of the squared lengths
    in the tilt features at the rotation centre's depth (``kinematics.stabilizing_form``). Writes
    ``legs`` (6, m) [m], clipped to [leg_min_m, leg_max_m], and ``cut`` (6, m), where the clip acted.
    """
    features = np.empty(9)
    for k in range(attitudes.shape[0]):
        cr, sr = math.cos(attitudes[k, 0]), math.sin(attitudes[k, 0])
        cp, sp = math.cos(attitudes[k, 1]), math.sin(attitudes[k, 1])
        features[0], features[1], features[2] = 1.0, cr, sr
        features[3], features[4], features[5] = cp, cp * cr, cp * sr
        features[6], features[7], features[8] = sp, sp * cr, sp * sr
        for i in range(6):
            acc = 0.0
            for j in range(9):
                acc += features[j] * form[j, i]
            length = math.sqrt(acc)
            limited = min(max(length, leg_min_m), leg_max_m)
            legs[i, k] = limited
            cut[i, k] = limited != length
