"""Stewart platform kinematics of the shipborne stabilised platform (paper III.A, eq. 4-6).

Frames (FIGURE 6, REP-103: x forward, y to port, z up): {g} inertial, {e} on the
lower platform centre (fixed to the ship), {p} on the upper platform centre.
Attitudes are R = Rz(yaw) Ry(pitch) Rx(roll); a pose is (x, y, z, roll, pitch,
yaw) [m, rad]. The ship rotates about a point fixed in {g} at depth d below the
base centre; at rest {e} coincides with the origin of {g}, so a ship attitude
R_s puts {e} at g_e = R_s (0, 0, d) - (0, 0, d). The stabilisation target holds
{p} at its home pose in {g}: g_p = (0, 0, h0), g_R_p = I.

Every rotation entry is a product of one factor from (1, cos, sin) of each
angle, so R, its angle derivatives and R applied to fixed joints are linear in
the 27 products of those factors (9 for roll and pitch alone). The per-step
kinematics is therefore one small matmul with constants precomputed per
geometry, which keeps a call to a handful of numpy operations. The forward
kinematics of a single pose (the plant's platform pose, every sample) is
compiled instead (:mod:`mpmpc_common.kinematics_kernel`).
"""
from __future__ import annotations

import functools
import math
import weakref
from dataclasses import dataclass

import numpy as np

from .geometry import PlatformGeometry


def _basis(one, cos, sin) -> np.ndarray:
    """Coefficients (3, 3, 3) of an elementary rotation in the basis (1, cos, sin)."""
    return np.stack([np.array(one, float), np.array(cos, float), np.array(sin, float)], axis=-1)


_RX = _basis(np.diag([1, 0, 0]), np.diag([0, 1, 1]), [[0, 0, 0], [0, 0, -1], [0, 1, 0]])
_RY = _basis(np.diag([0, 1, 0]), np.diag([1, 0, 1]), [[0, 0, 1], [0, 0, 0], [-1, 0, 0]])
_RZ = _basis(np.diag([0, 0, 1]), np.diag([1, 1, 0]), [[0, -1, 0], [1, 0, 0], [0, 0, 0]])
# R[i, j] = sum over (a, b, c) of _R_COEF[i, j, a, b, c] * u_yaw[a] * u_pitch[b] * u_roll[c].
_R_COEF = np.einsum('ika,klb,ljc->ijabc', _RZ, _RY, _RX)
# d/dangle of a (1, cos, sin) expansion: cos' = -sin, sin' = cos.
_D_BASIS = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
# R, dR/droll, dR/dpitch, dR/dyaw: (4, 3, 3, 3, 3, 3).
_R_BLOCKS = np.stack([_R_COEF,
                      np.einsum('dc,ijabc->ijabd', _D_BASIS, _R_COEF),
                      np.einsum('db,ijabc->ijadc', _D_BASIS, _R_COEF),
                      np.einsum('da,ijabc->ijdbc', _D_BASIS, _R_COEF)])
_ROT = _R_COEF.reshape(9, 27).T.copy()                                   # (27, 9): features -> R flat
_R_TILT = _R_COEF[:, :, 0] + _R_COEF[:, :, 1]                            # yaw = 0: u_yaw = (1, 1, 0)
_ROT_TILT = _R_TILT.reshape(9, 9).T.copy()                               # (9, 9): tilt features -> R flat
_EZ = np.array([0.0, 0.0, 1.0])
# residual_motion solves to forward_kinematics' default accuracy.
_RESIDUAL_TOL_M = 1e-12
_RESIDUAL_MAX_ITER = 30
_SINGULAR = 'forward kinematics hit a singular Jacobian; the leg lengths are not reachable from the initial pose'
_BELOW_BASE = ('forward kinematics converged to an assembly with the upper platform below the base; '
               'give an initial pose above the base')
_BAD_LENGTHS = 'lengths must be finite and positive'


def _tilt_features(roll, pitch) -> np.ndarray:
    """Products u_pitch[b] * u_roll[c] of (1, cos, sin), (..., 9), broadcasting roll and pitch."""
    if isinstance(roll, float) and isinstance(pitch, float):
        # One attitude per control step: scalar math beats a dozen tiny numpy calls.
        cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
        return np.array([1.0, cr, sr, cp, cp * cr, cp * sr, sp, sp * cr, sp * sr])
    roll = np.asarray(roll, dtype=float)
    pitch = np.asarray(pitch, dtype=float)
    shape = roll.shape if roll.shape == pitch.shape else np.broadcast_shapes(roll.shape, pitch.shape)
    u = np.empty(shape + (2, 3))
    u[..., 0] = 1.0
    np.cos(roll, out=u[..., 0, 1])
    np.sin(roll, out=u[..., 0, 2])
    np.cos(pitch, out=u[..., 1, 1])
    np.sin(pitch, out=u[..., 1, 2])
    return (u[..., 1, :, None] * u[..., 0, None, :]).reshape(shape + (9,))


def _rpy_features(u: np.ndarray, rpy: np.ndarray) -> np.ndarray:
    """Products u_yaw[a] * u_pitch[b] * u_roll[c], (B, 27), using the work array u (B, 3, 3).

    ``u[:, :, 0]`` must already hold 1.
    """
    if len(rpy) == 1:
        # One pose per control step: scalar math beats the broadcasting below.
        r, p, y = rpy[0].tolist()
        ur = (1.0, math.cos(r), math.sin(r))
        pr = [b * c for b in (1.0, math.cos(p), math.sin(p)) for c in ur]
        return np.array([[a * x for a in (1.0, math.cos(y), math.sin(y)) for x in pr]])
    np.cos(rpy, out=u[:, :, 1])
    np.sin(rpy, out=u[:, :, 2])
    pr = u[:, 1, :, None] * u[:, 0, None, :]
    return (u[:, 2, :, None, None] * pr[:, None]).reshape(len(u), 27)


@dataclass(frozen=True)
class _Constants:
    """Per-geometry constants of the kinematics (see the module doc)."""

    base_t: np.ndarray         # (3, 6) a_i as columns
    top_t: np.ndarray          # (3, 6) b_i as columns
    rot_top: np.ndarray        # (27, 4*3*6): features -> R b_i and dR/d(roll, pitch, yaw) b_i
    stab: np.ndarray           # (3, 9, 6): l_i^2 = tilt features @ (stab[0] + d stab[1] + d^2 stab[2])
    home: np.ndarray           # (6,) home pose of {p} in {e}
    zero: np.ndarray           # (6,) zeros, the default residual
    home_height: float         # h0 [m]
    top_radius: float          # max |b_i| [m]


def _bilinear_tilt(top: np.ndarray, base: np.ndarray) -> np.ndarray:
    """(9, 6) form F with top_i . R_s base_i = tilt features @ F[:, i] (yaw = 0)."""
    return np.einsum('ni,ijbc,nj->bcn', top, _R_TILT, base).reshape(9, 6)


def _build_constants(geometry: PlatformGeometry) -> _Constants:
    a = geometry.base_joints
    b = geometry.top_joints
    rot_top = np.einsum('kjlabc,nl->abckjn', _R_BLOCKS, b).reshape(27, 72)
    # Stabilising legs: l_i = |R_s^T B_i - A_i| with B_i = b_i + (h0 + d) e_z, A_i = a_i + d e_z,
    # so l_i^2 = |B_i|^2 + |A_i|^2 - 2 B_i . R_s A_i, a quadratic in d with B0_i = b_i + h0 e_z.
    b0 = b + geometry.home_height_m * _EZ
    ez = np.broadcast_to(_EZ, (6, 3))
    one = np.zeros((9, 1))
    one[0] = 1.0                                        # feature (1, 1) is the constant 1
    stab = np.stack([
        one * (np.sum(b0 * b0, axis=1) + np.sum(a * a, axis=1)) - 2.0 * _bilinear_tilt(b0, a),
        one * (2.0 * b0[:, 2] + 2.0 * a[:, 2]) - 2.0 * (_bilinear_tilt(ez, a) + _bilinear_tilt(b0, ez)),
        one * 2.0 - 2.0 * _bilinear_tilt(ez, ez),
    ])
    home = np.array([0.0, 0.0, geometry.home_height_m, 0.0, 0.0, 0.0])
    return _Constants(a.T.copy(), b.T.copy(), rot_top, stab, home, np.zeros(6), float(geometry.home_height_m),
                      float(np.linalg.norm(b, axis=1).max()))


_CACHE: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _constants(geometry: PlatformGeometry) -> _Constants:
    const = _CACHE.get(geometry)
    if const is None:
        const = _CACHE[geometry] = _build_constants(geometry)
    return const


def rotation_matrix(roll, pitch, yaw) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll).

    Parameters
    ----------
    roll, pitch, yaw : array_like
        Angles [rad], broadcast together to shape (...).

    Returns
    -------
    ndarray, shape (..., 3, 3)
    """
    rpy = np.stack(np.broadcast_arrays(np.asarray(roll, float), np.asarray(pitch, float),
                                       np.asarray(yaw, float)), axis=-1)
    shape = rpy.shape[:-1]
    flat = rpy.reshape(-1, 3)
    u = np.empty((len(flat), 3, 3))
    u[:, :, 0] = 1.0
    return (_rpy_features(u, flat) @ _ROT).reshape(shape + (3, 3))


def euler_from_matrix(R: np.ndarray) -> np.ndarray:
    """Roll, pitch, yaw of R = Rz(yaw) Ry(pitch) Rx(roll).

    Parameters
    ----------
    R : ndarray, shape (..., 3, 3)
        Rotation matrices.

    Returns
    -------
    ndarray, shape (..., 3)
        (roll, pitch, yaw) [rad]; pitch in [-pi/2, pi/2], roll and yaw in (-pi, pi].
    """
    R = np.asarray(R, dtype=float)
    r21 = R[..., 2, 1]
    r22 = R[..., 2, 2]
    return np.stack([np.arctan2(r21, r22), np.arctan2(-R[..., 2, 0], np.hypot(r21, r22)),
                     np.arctan2(R[..., 1, 0], R[..., 0, 0])], axis=-1)


def leg_lengths(geometry: PlatformGeometry, position: np.ndarray, rpy: np.ndarray) -> np.ndarray:
    """Inverse kinematics, eq. 6: l_i = |R b_i + p - a_i|.

    Parameters
    ----------
    geometry : PlatformGeometry
    position : ndarray, shape (..., 3)
        Origin of {p} in {e} [m].
    rpy : ndarray, shape (..., 3)
        Attitude of {p} in {e} (roll, pitch, yaw) [rad]; broadcast with ``position``.

    Returns
    -------
    ndarray, shape (..., 6)
        Leg lengths [m], legs 1..6.
    """
    const = _constants(geometry)
    position = np.asarray(position, dtype=float)
    rpy = np.asarray(rpy, dtype=float)
    R = rotation_matrix(rpy[..., 0], rpy[..., 1], rpy[..., 2])
    v = R @ const.top_t + (position[..., :, None] - const.base_t)
    return np.sqrt(np.vecdot(v, v, axis=-2))


def base_pose_in_inertial(roll, pitch, rotation_centre_depth_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Pose of {e} in {g} for a ship attitude (yaw 0) about a centre at depth d below the base.

    g_R_e = Ry(pitch) Rx(roll) and g_e = g_R_e (0, 0, d) - (0, 0, d), so for a small roll
    the base sways by -d roll (to starboard for positive roll, port side up) and for a
    small pitch it surges by +d pitch (bow down).

    Parameters
    ----------
    roll, pitch : array_like
        Ship attitude [rad], broadcast to shape (...).
    rotation_centre_depth_m : float
        Depth d of the rotation centre below the base centre [m].

    Returns
    -------
    g_e : ndarray, shape (..., 3)
        Origin of {e} in {g} [m].
    g_R_e : ndarray, shape (..., 3, 3)
        Attitude of {e} in {g}.
    """
    feats = _tilt_features(roll, pitch)
    R = (feats @ _ROT_TILT).reshape(feats.shape[:-1] + (3, 3))
    d = float(rotation_centre_depth_m)
    return d * (R[..., :, 2] - _EZ), R


def stabilizing_leg_lengths(geometry: PlatformGeometry, roll, pitch, rotation_centre_depth_m: float) -> np.ndarray:
    """Leg lengths that hold {p} at its home pose in {g} for a ship attitude (eq. 4-6).

    e_R_p = g_R_e^T and e_p = g_R_e^T (g_p - g_e) with g_p = (0, 0, h0), g_R_p = I.

    Parameters
    ----------
    geometry : PlatformGeometry
    roll, pitch : array_like
        Ship attitude [rad], broadcast to shape (...).
    rotation_centre_depth_m : float
        Depth d of the ship's rotation centre below the base centre [m].

    Returns
    -------
    ndarray, shape (..., 6)
        Leg lengths [m].
    """
    return np.sqrt(_tilt_features(roll, pitch) @ stabilizing_form(geometry, rotation_centre_depth_m))


def stabilizing_form(geometry: PlatformGeometry, rotation_centre_depth_m: float) -> np.ndarray:
    """The (9, 6) form F with stabilising l_i^2 = tilt features @ F[:, i] (:func:`stabilizing_leg_lengths`).

    The features are u_pitch[b] u_roll[c] of (1, cos, sin): 1, cr, sr, cp, cp cr, cp sr, sp, sp cr, sp sr.
    """
    stab = _constants(geometry).stab
    d = float(rotation_centre_depth_m)
    return stab[0] + d * (stab[1] + d * stab[2])


def _solve_pose(const: _Constants, base_t: np.ndarray, lengths: np.ndarray, pose: np.ndarray,
                tol: float, max_iter: int) -> np.ndarray:
    """Newton-Raphson for the poses (B, 6) whose legs to the base joints have ``lengths`` (B, 6).

    ``base_t`` holds the base joints as columns, (3, 6) or (B, 3, 6), in the frame the pose is
    expressed in. Solves f_i = |v_i|^2 - L_i^2 = 0 (no square roots; same roots, quadratic
    convergence), with v_i = R b_i + p - a_i and df_i/dq = 2 (v_i, v_i . dR/dangle b_i).
    Converged when |l_i - L_i| <= tol for every leg, guaranteed by |f_i| <= tol min(L)
    because |l - L| = |f| / (l + L). One pose goes to the compiled kernel, which adds a
    Taylor bound that saves the confirming evaluation (``kinematics_kernel``).
    """
    n = len(lengths)
    q = pose.copy()
    if n == 1:
        status, f_max = _kernel().solve_pose(base_t.reshape(3, 6), const.top_t, const.top_radius, lengths[0], q[0],
                                             tol, max_iter)
        if status:
            _raise_on(status, f_max, lengths, max_iter)
        return q
    target = lengths * lengths
    bound = tol * lengths.min()
    u = np.empty((n, 3, 3))
    u[:, :, 0] = 1.0
    for step in range(max_iter + 1):
        blocks = (_rpy_features(u, q[:, 3:]) @ const.rot_top).reshape(n, 4, 3, 6)
        v = blocks[:, 0] + (q[:, :3, None] - base_t)
        f = np.vecdot(v, v, axis=1) - target
        if np.abs(f).max() <= bound:
            return q
        if step == max_iter:
            break
        half_jac_t = np.concatenate((v, np.vecdot(blocks[:, 1:], v[:, None], axis=2)), axis=1)
        try:
            q -= np.linalg.solve(half_jac_t.transpose(0, 2, 1), 0.5 * f[:, :, None])[:, :, 0]
        except np.linalg.LinAlgError:
            raise ValueError(_SINGULAR) from None
    bad = ~(np.abs(f) <= bound).all(axis=1)
    raise ValueError(_not_converged(max_iter, np.abs(f[bad]).max(), lengths, int(bad.sum()), int(np.argmax(bad))))


@functools.cache
def _kernel():
    """The compiled single-pose kernel, imported on the first single pose (numba is a heavy import)."""
    from . import kinematics_kernel
    return kinematics_kernel


def _not_converged(max_iter: int, f_max: float, lengths: np.ndarray, bad: int, first: int) -> str:
    return (f'forward kinematics did not converge in {max_iter} iterations for {bad} of {len(lengths)} poses '
            f'(first: {first}, leg-length residual ~{f_max / (2.0 * lengths.min()):.2e} m); '
            'the leg lengths are not reachable or the initial pose is too far')


def _raise_on(status: int, f_max: float, lengths: np.ndarray, max_iter: int) -> None:
    """The ValueError of a kernel's failure status, for one pose (``lengths`` (1, 6))."""
    from .kinematics_kernel import BAD_LENGTHS, BELOW_BASE, NOT_CONVERGED, SINGULAR
    if status == SINGULAR:
        raise ValueError(_SINGULAR)
    if status == NOT_CONVERGED:
        raise ValueError(_not_converged(max_iter, f_max, lengths, 1, 0))
    if status == BELOW_BASE:
        raise ValueError(_BELOW_BASE)
    if status == BAD_LENGTHS:
        raise ValueError(_BAD_LENGTHS)
    raise AssertionError(f'unknown kernel status {status}')


def _check_lengths(lengths) -> np.ndarray:
    lengths = np.asarray(lengths, dtype=float)
    if lengths.ndim == 0 or lengths.shape[-1] != 6:
        raise ValueError(f'lengths must have shape (..., 6), got {lengths.shape}')
    # min > 0 also fails on NaN; max finite catches +inf.
    if lengths.size and not (lengths.min() > 0.0 and math.isfinite(lengths.max())):
        raise ValueError(_BAD_LENGTHS)
    return lengths


def _flat(x, shape: tuple, tail: tuple) -> np.ndarray:
    """x broadcast to shape + tail and flattened to (-1,) + tail (no copy when it already fits)."""
    x = np.asarray(x, dtype=float)
    if x.shape != shape + tail:
        x = np.broadcast_to(x, shape + tail)
    return x.reshape((-1,) + tail)


def _check_tolerances(tol: float, max_iter: int) -> None:
    if not tol > 0.0 or max_iter < 0:
        raise ValueError(f'need tol > 0 and max_iter >= 0, got tol={tol}, max_iter={max_iter}')


def forward_kinematics(geometry: PlatformGeometry, lengths: np.ndarray, initial_pose: np.ndarray | None = None,
                       tol: float = 1e-12, max_iter: int = 30) -> np.ndarray:
    """Pose of {p} in {e} from the six leg lengths (Newton-Raphson, analytic Jacobian, vectorised).

    Parameters
    ----------
    geometry : PlatformGeometry
    lengths : ndarray, shape (..., 6)
        Leg lengths [m].
    initial_pose : ndarray, shape (..., 6) or (6,), optional
        Starting guess (x, y, z, roll, pitch, yaw) of {p} in {e} [m, rad]; default the home pose.
    tol : float
        Bound on every leg-length residual |l_i(pose) - L_i| [m].
    max_iter : int
        Newton steps allowed.

    Returns
    -------
    ndarray, shape (..., 6)
        (x, y, z, roll, pitch, yaw) of {p} in {e} [m, rad].

    Raises
    ------
    ValueError
        Lengths not finite and positive, no convergence within ``max_iter``, a singular
        Jacobian, or a solution with the upper platform not above the base (the mirror
        assembly, z <= 0).
    """
    lengths = _check_lengths(lengths)
    _check_tolerances(tol, max_iter)
    const = _constants(geometry)
    shape = lengths.shape[:-1]
    if not lengths.size:
        return np.empty(shape + (6,))
    pose = _flat(const.home if initial_pose is None else initial_pose, shape, (6,))
    q = _solve_pose(const, const.base_t, lengths.reshape(-1, 6), pose, tol, max_iter)
    if not q[:, 2].min() > 0.0:
        raise ValueError(_BELOW_BASE)
    return q.reshape(shape + (6,))


def residual_motion(geometry: PlatformGeometry, lengths: np.ndarray, roll, pitch, rotation_centre_depth_m: float,
                    initial_pose: np.ndarray | None = None) -> np.ndarray:
    """Remaining motion of the upper platform in {g} relative to its home pose.

    The legs ``lengths`` act between the base, carried by the ship at attitude (roll, pitch),
    and the upper platform; forward kinematics is solved directly in {g} (base joints
    g_e + g_R_e a_i), so the result needs no frame conversion.

    Parameters
    ----------
    geometry : PlatformGeometry
    lengths : ndarray, shape (..., 6)
        Leg lengths [m].
    roll, pitch : array_like
        Ship attitude [rad], broadcast with ``lengths[..., 0]``.
    rotation_centre_depth_m : float
        Depth d of the ship's rotation centre below the base centre [m].
    initial_pose : ndarray, shape (..., 6) or (6,), optional
        Guess of the result, i.e. of the residual motion itself (pass the previous step's
        result to warm-start); default zero (the stabilised pose).

    Returns
    -------
    ndarray, shape (..., 6)
        (surge, sway, heave, roll, pitch, yaw) of {p} in {g} minus its home pose
        (0, 0, h0, 0, 0, 0) [m, rad].

    Raises
    ------
    ValueError
        As ``forward_kinematics`` (the mirror check is on the height above the tilted base).
    """
    const = _constants(geometry)
    if isinstance(roll, float) and isinstance(pitch, float):
        # One pose per control step: all of it in the compiled kernel (its module doc).
        one = np.asarray(lengths, dtype=float)
        guess = const.zero if initial_pose is None else np.asarray(initial_pose, dtype=float)
        if one.shape == (6,) and guess.shape == (6,):
            status, f_max, q = _kernel().residual_pose(const.base_t, const.top_t, const.top_radius, const.home_height,
                                                       one, roll, pitch, float(rotation_centre_depth_m), guess,
                                                       _RESIDUAL_TOL_M, _RESIDUAL_MAX_ITER)
            if status:
                _raise_on(status, f_max, one[None], _RESIDUAL_MAX_ITER)
            return q
    lengths = _check_lengths(lengths)
    g_e, g_r_e = base_pose_in_inertial(roll, pitch, rotation_centre_depth_m)
    shape = lengths.shape[:-1]
    if g_e.shape[:-1] != shape:
        shape = np.broadcast_shapes(shape, g_e.shape[:-1])
    if not math.prod(shape):
        return np.empty(shape + (6,))
    g_e = _flat(g_e, shape, (3,))
    g_r_e = _flat(g_r_e, shape, (3, 3))
    base_t = g_r_e @ const.base_t + g_e[:, :, None]
    pose = const.home if initial_pose is None else const.home + np.asarray(initial_pose, dtype=float)
    q = _solve_pose(const, base_t, _flat(lengths, shape, (6,)), _flat(pose, shape, (6,)),
                    _RESIDUAL_TOL_M, _RESIDUAL_MAX_ITER)
    # Height of {p} above the tilted base plane, as forward_kinematics' z > 0.
    if not np.vecdot(g_r_e[:, :, 2], q[:, :3] - g_e).min() > 0.0:
        raise ValueError(_BELOW_BASE)
    q -= const.home
    return q.reshape(shape + (6,))
