"""Constrained MPC move: the eq. 15 cost under valve, stroke and leg-speed limits, per leg.

Per leg the decision variable is w = (dU, s_y, s_v): the N_c input increments
and one slack for each group of soft output constraints (l-infinity slacks,
which keep the problem at N_c + 2 variables). The QP, in halved cost units, is

    min  1/2 dU' H dU - e' Phi dU + rho (s_y + s_v) + 1/2 rho (s_y^2 + s_v^2)
    s.t. -U <= u(k-1) + L dU <= U                            (hard, L = lower-triangular ones)
         y_min - s_y <= Y_free + Phi dU <= y_max + s_y       (soft stroke)
         |DY_free + Phi_v dU| <= v_max dt + s_v              (soft speed, as mm per sample)
         s_y, s_v >= 0

with H = Phi' Phi + weight I and e = R - F x the tracking error of the free
response. The linear slack penalty is exact: while the constraints can be met
no multiplier reaches rho, so the slacks stay zero; the quadratic term keeps
the problem strictly convex. Only q, h change from sample to sample.

The solver is an exact primal active-set method (Nocedal & Wright, Alg. 16.3)
compiled with numba: at most N_c + 2 active rows, so every iteration is one
dense KKT solve of at most 2 (N_c + 2) unknowns. It is warm-started with the
previous sample's active set (one KKT solve when that set is still optimal)
and is deterministic: the same inputs give bit-identical outputs.
"""
from __future__ import annotations

import numba
import numpy as np

SLACK_PENALTY = 1e4
"""rho: cost per mm of slack; far above any multiplier of a reachable constraint (those are ~1e2)."""

MAX_ITERATIONS = 100
"""Active-set iterations per leg; a few are typical. The iterate is always feasible, so stopping is safe."""


def constraint_rows(Phi: np.ndarray, Phi_speed: np.ndarray) -> np.ndarray:
    """G of ``G w <= h`` for w = (dU, s_y, s_v).

    Parameters
    ----------
    Phi : (N_p, N_c) ndarray
        Output prediction matrix (eq. 14) [mm per input unit].
    Phi_speed : (N_p, N_c) ndarray
        Same for the output increments y(k+j) - y(k+j-1) [mm per input unit].

    Returns
    -------
    (2 N_c + 4 N_p + 2, N_c + 2) ndarray
        Rows: input upper, input lower, stroke upper, stroke lower, speed
        upper, speed lower, then -s_y <= 0 and -s_v <= 0.
    """
    n_p, n_c = Phi.shape
    cumulative = np.tril(np.ones((n_c, n_c)))
    zero_c, zero_p, one_p = np.zeros((n_c, 1)), np.zeros((n_p, 1)), np.ones((n_p, 1))
    return np.block([
        [cumulative, zero_c, zero_c],
        [-cumulative, zero_c, zero_c],
        [Phi, -one_p, zero_p],
        [-Phi, -one_p, zero_p],
        [Phi_speed, zero_p, -one_p],
        [-Phi_speed, zero_p, -one_p],
        [np.zeros((2, n_c)), -np.eye(2)],
    ])


@numba.njit(cache=True)
def _solve_eqp(P, q, G, h, working, n_working):
    """min 1/2 w'Pw + q'w s.t. G_W w = h_W: the point and the multipliers of W."""
    n = P.shape[0]
    size = n + n_working
    kkt = np.zeros((size, size))
    rhs = np.zeros(size)
    kkt[:n, :n] = P
    rhs[:n] = -q
    for j in range(n_working):
        row = working[j]
        kkt[n + j, :n] = G[row]
        kkt[:n, n + j] = G[row]
        rhs[n + j] = h[row]
    solution = np.linalg.solve(kkt, rhs)
    return solution[:n].copy(), solution[n:].copy()


@numba.njit(cache=True)
def _is_optimal(G, h, w, multipliers, tolerance):
    for value in multipliers:
        if value < 0.0:
            return False
    return np.all(G @ w - h <= tolerance)


@numba.njit(cache=True)
def active_set_qp(P, q, G, h, w_start, working_guess, tolerance, max_iterations):
    """Strictly convex QP min 1/2 w'Pw + q'w s.t. Gw <= h by a primal active-set method.

    Parameters
    ----------
    P : (n, n) ndarray, positive definite
    q : (n,) ndarray
    G : (m, n) ndarray
    h : (m,) ndarray
    w_start : (n,) ndarray
        A feasible point, where a cold start begins (with an empty working set).
    working_guess : (n,) int ndarray
        Rows tried first as the optimal active set (a warm start), -1 padded.
    tolerance : float
        Feasibility and zero-step tolerance, in the units of h.
    max_iterations : int

    Returns
    -------
    w : (n,) ndarray
    working : (n,) int ndarray
        The final active set, -1 padded.
    iterations : int
        KKT solves used.
    """
    n = P.shape[0]
    m = G.shape[0]
    working = np.full(n, -1, dtype=np.int64)
    n_working = 0
    for row in working_guess:
        if row >= 0:
            working[n_working] = row
            n_working += 1
    if n_working:
        w, multipliers = _solve_eqp(P, q, G, h, working, n_working)
        if _is_optimal(G, h, w, multipliers, tolerance):
            return w, working, 1
    working[:] = -1
    n_working = 0
    w = w_start.copy()
    in_working = np.zeros(m, dtype=np.bool_)
    for iteration in range(1, max_iterations + 1):
        target, multipliers = _solve_eqp(P, q, G, h, working, n_working)
        step = target - w
        if np.max(np.abs(step)) <= tolerance:
            w = target
            most_negative = 0.0
            drop = -1
            for j in range(n_working):
                if multipliers[j] < most_negative:
                    most_negative = multipliers[j]
                    drop = j
            if drop < 0:
                return w, working, iteration
            in_working[working[drop]] = False
            working[drop:n_working - 1] = working[drop + 1:n_working].copy()
            n_working -= 1
            working[n_working] = -1
            continue
        # Longest feasible step towards the EQP's optimum; the first row it hits joins W.
        alpha = 1.0
        blocking = -1
        slopes = G @ step
        slack = h - G @ w
        for row in range(m):
            if not in_working[row] and slopes[row] > 0.0:
                ratio = max(slack[row], 0.0) / slopes[row]
                if ratio < alpha:
                    alpha = ratio
                    blocking = row
        w = w + alpha * step
        if blocking >= 0 and n_working < n:
            working[n_working] = blocking
            in_working[blocking] = True
            n_working += 1
    return w, working, max_iterations


@numba.njit(cache=True)
def _feasible_start(G_moves, h, du_free, u_prev, valve_limit, n_c, n_p):
    """A feasible w: the unconstrained input path clipped to the valve box, slacks covering the rest."""
    w = np.zeros(n_c + 2)
    path = u_prev
    previous = u_prev
    for i in range(n_c):
        path += du_free[i]
        clipped = min(max(path, -valve_limit), valve_limit)
        w[i] = clipped - previous
        previous = clipped
    excess = G_moves @ w[:n_c] - h[:G_moves.shape[0]]
    w[n_c] = max(excess[2 * n_c:2 * n_c + 2 * n_p].max(), 0.0)
    w[n_c + 1] = max(excess[2 * n_c + 2 * n_p:].max(), 0.0)
    return w


@numba.njit(cache=True)
def _solve_legs(P, Phi, G, h, error, du, u_prev, legs, working, valve_limit, tolerance, max_iterations):
    """Solve the QP of each leg in ``legs`` in place: du[leg], working[leg]; returns the KKT solves per leg."""
    n_p, n_c = Phi.shape
    G_moves = G[:-2, :n_c].copy()
    q = np.zeros(n_c + 2)
    q[n_c:] = SLACK_PENALTY
    iterations = np.zeros(legs.size, dtype=np.int64)
    for j in range(legs.size):
        leg = legs[j]
        q[:n_c] = -(Phi.T @ error[leg])
        start = _feasible_start(G_moves, h[leg], du[leg], u_prev[leg], valve_limit, n_c, n_p)
        w, final_working, iterations[j] = active_set_qp(P, q, G, h[leg], start, working[leg], tolerance,
                                                         max_iterations)
        working[leg] = final_working
        du[leg] = w[:n_c]
    return iterations


class ConstrainedMove:
    """Eq. 15's input sequence under valve, stroke and leg-speed limits, for ``n_legs`` legs.

    Legs whose unconstrained optimum already meets every limit keep it (it is
    then the QP's solution exactly); only the others are solved. That test is
    one matrix product: the unconstrained moves and every constraint row are
    affine in (R, x, u(k-1)).

    Parameters
    ----------
    F, Phi : (N_p, n), (N_p, N_c) ndarray
        Output prediction over y(k+N_d+1) ... y(k+N_d+N_p) (eq. 14) [mm].
    F_increment, Phi_increment : (N_p, n), (N_p, N_c) ndarray
        Same for the increments y(k+j) - y(k+j-1) over the same outputs.
    weight : float
        Q = weight * I on the input increments.
    valve_limit : float
        Hard bound on |u(k+i)|, i < N_c.
    stroke_mm : (float, float)
        Soft bounds on the predicted displacement [mm, relative to home].
    step_limit_mm : float
        Soft bound on the predicted |y(k+j) - y(k+j-1)|: the leg-speed limit times dt [mm].
    n_legs : int
    """

    TOLERANCE = 1e-9
    """Feasibility and zero-step tolerance of the active-set method [mm, input units]."""

    def __init__(self, F: np.ndarray, Phi: np.ndarray, F_increment: np.ndarray, Phi_increment: np.ndarray,
                 weight: float, valve_limit: float, stroke_mm: tuple[float, float], step_limit_mm: float,
                 n_legs: int):
        n_p, n_c = Phi.shape
        self.n_c, self.n_p = n_c, n_p
        self.valve_limit = float(valve_limit)
        self.Phi = np.ascontiguousarray(Phi)
        self.P = np.zeros((n_c + 2, n_c + 2))
        self.P[:n_c, :n_c] = Phi.T @ Phi + weight * np.eye(n_c)
        self.P[n_c:, n_c:] = SLACK_PENALTY * np.eye(2)
        self.K = np.linalg.solve(self.P[:n_c, :n_c], Phi.T)           # eq. 16: dU = K (R - F x)
        self.G = constraint_rows(Phi, Phi_increment)
        G_moves = self.G[:-2, :n_c]
        self._G_moves_t = G_moves.T.copy()
        # h without u(k-1) and the free response, which are subtracted at every sample.
        self._h_fixed = np.concatenate([np.full(2 * n_c, self.valve_limit), np.full(n_p, stroke_mm[1]),
                                        np.full(n_p, -stroke_mm[0]), np.full(2 * n_p, step_limit_mm),
                                        np.zeros(2)])
        # z = (R, x, u(k-1)) -> (dU_free, G_moves dU_free + the part of h that depends on z).
        n = F.shape[1]
        free_rows = np.zeros((2 * n_c + 4 * n_p, n + 1))
        free_rows[:n_c, n] = 1.0
        free_rows[n_c:2 * n_c, n] = -1.0
        for i, block in enumerate((F, -F, F_increment, -F_increment)):
            free_rows[2 * n_c + i * n_p:2 * n_c + (i + 1) * n_p, :n] = block
        du_of_z = np.hstack([self.K, -self.K @ F, np.zeros((n_c, 1))])
        free_of_z = np.hstack([np.zeros((free_rows.shape[0], n_p)), free_rows])
        self._z_map_t = np.vstack([du_of_z, G_moves @ du_of_z + free_of_z]).T.copy()
        self._F_t = F.T.copy()
        self._F_increment_t = F_increment.T.copy()
        self._working = np.full((n_legs, n_c + 2), -1, dtype=np.int64)
        self.last_iterations = np.zeros(n_legs, dtype=np.int64)
        # Load (or compile) the kernel now, not inside the first sample that needs it.
        idle = np.zeros((n_legs, n_p))
        self.solve(np.full((n_legs, n_c), 2.0 * self.valve_limit), idle, np.zeros(n_legs), idle, idle)
        self._working[:] = -1
        self.last_iterations[:] = 0
        self._solved_last = False

    def bounds(self, u_prev: np.ndarray, y_free: np.ndarray, dy_free: np.ndarray) -> np.ndarray:
        """h of ``G w <= h``, (n_legs, m), from u(k-1) (n_legs,) and the free responses (n_legs, N_p) [mm]."""
        u_rows = np.repeat(u_prev[:, None], self.n_c, axis=1)
        zeros = np.zeros((u_prev.size, 2))
        return self._h_fixed - np.concatenate([u_rows, -u_rows, y_free, -y_free, dy_free, -dy_free, zeros], axis=1)

    def step(self, reference_mm: np.ndarray, state: np.ndarray, u_prev: np.ndarray) -> np.ndarray:
        """The constrained increments dU of every leg from the reference, the state and u(k-1).

        Parameters
        ----------
        reference_mm : (n_legs, N_p) ndarray
            R [mm].
        state : (n_legs, n) ndarray
            Incremental state x(k) of the prediction model.
        u_prev : (n_legs,) ndarray
            u(k-1), inside the valve limit.

        Returns
        -------
        (n_legs, N_c) ndarray
        """
        mapped = np.concatenate([reference_mm, state, u_prev[:, None]], axis=1) @ self._z_map_t
        return self.step_mapped(mapped, reference_mm, state, u_prev)

    @property
    def free_move_map(self) -> tuple[np.ndarray, np.ndarray]:
        """(Z, h): z = (R, x, u(k-1)) gives the unconstrained moves and constraint rows z Z, (n_legs, N_c + m);
        the free move meets every limit where rows - h <= 0, h (m,)."""
        return self._z_map_t, self._h_fixed[:-2]

    def step_mapped(self, mapped: np.ndarray, reference_mm: np.ndarray, state: np.ndarray,
                    u_prev: np.ndarray) -> np.ndarray:
        """:meth:`step` from ``mapped`` = z Z of :attr:`free_move_map` (n_legs, N_c + m)."""
        du_free = mapped[:, :self.n_c]
        excess = mapped[:, self.n_c:] - self._h_fixed[:-2]
        if excess.max() <= 0.0:          # the common case, kept to a single reduction
            self.took_free_move()
            return du_free
        violated = excess.max(axis=1) > 0.0
        self.last_iterations[:] = 0
        self._working[~violated] = -1
        self._solved_last = True
        legs = np.flatnonzero(violated)
        y_free = state[legs] @ self._F_t
        dy_free = state[legs] @ self._F_increment_t
        du = du_free.copy()
        du[legs] = self._solve(legs, du_free[legs], reference_mm[legs] - y_free, u_prev[legs], y_free, dy_free)
        return du

    def took_free_move(self) -> None:
        """Every leg's unconstrained move met the limits: the next solve starts cold."""
        if self._solved_last:
            self._working[:] = -1
            self.last_iterations[:] = 0
            self._solved_last = False

    def solve(self, du_free: np.ndarray, error: np.ndarray, u_prev: np.ndarray, y_free: np.ndarray,
              dy_free: np.ndarray) -> np.ndarray:
        """The constrained increments dU of every leg, from the free responses.

        Parameters
        ----------
        du_free : (n_legs, N_c) ndarray
            Unconstrained optimum (eq. 16).
        error : (n_legs, N_p) ndarray
            R - F x, the reference minus the free response [mm].
        u_prev : (n_legs,) ndarray
            u(k-1), inside the valve limit.
        y_free, dy_free : (n_legs, N_p) ndarray
            Free response of the outputs and of their increments [mm].

        Returns
        -------
        (n_legs, N_c) ndarray
        """
        h = self.bounds(u_prev, y_free, dy_free)
        violated = np.any(du_free @ self._G_moves_t > h[:, :-2], axis=1)
        self.last_iterations[:] = 0
        self._working[~violated] = -1
        du = du_free.copy()
        legs = np.flatnonzero(violated)
        if legs.size:
            du[legs] = self._solve(legs, du_free[legs], error[legs], u_prev[legs], y_free[legs], dy_free[legs])
        return du

    def _solve(self, legs: np.ndarray, du_free: np.ndarray, error: np.ndarray, u_prev: np.ndarray,
               y_free: np.ndarray, dy_free: np.ndarray) -> np.ndarray:
        """The QP of the legs ``legs``; the other arguments are theirs alone."""
        du = du_free.copy()
        working = self._working[legs]
        self.last_iterations[legs] = _solve_legs(self.P, self.Phi, self.G, self.bounds(u_prev, y_free, dy_free),
                                                 np.ascontiguousarray(error), du, u_prev,
                                                 np.arange(legs.size), working, self.valve_limit,
                                                 self.TOLERANCE, MAX_ITERATIONS)
        self._working[legs] = working
        return du
