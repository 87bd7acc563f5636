"""Delay-aware augmented incremental MPC of the HDUs (paper IV.A, eq. 12-19).

The paper's prediction model (eq. 12-14) has no delay; read literally -- a
delay-free model fed measurements of a plant that answers 60 ms late -- the
loop is unstable for N_c >= 2 (``tests/test_mpc.py`` shows it). Here the
delay is part of the model: the state carries the last N_d input increments,
and the cost is taken over the N_p outputs that the present input can still
change, y(k+N_d+1) ... y(k+N_d+N_p). That is exactly the split of eq. 25-26:
the first N_d samples of a reference trajectory are already decided (they
"cover the delay"), the next N_p are tracked.

Everything runs in the model's millimetres (see ``mpmpc_common.linear_hdu``)
and is vectorised over the legs: one call advances all six loops.

Constraints (``CONSTRAINT_MODES``): ``none`` applies the unconstrained first
move, ``clip`` clips the command to the valve limit, ``qp`` solves eq. 15 under
the valve, stroke and leg-speed limits (``constrained_mpc``).
"""
from __future__ import annotations

from typing import Sequence

import control
import numba
import numpy as np

from mpmpc_common.linear_hdu import DiscreteHdu

CONSTRAINT_MODES = ('none', 'clip', 'qp')

RAMP_SPEED_FRACTION = 0.9
"""The ramp after a restart bounds the model's leg speed to this fraction of the limit: the plant's gain is the
model's only to some % (direction, load, per leg); at 1.0 a 1 s stall under a 0.15 m/s limit gave 0.1504 m/s."""


def delay_augmented(model: DiscreteHdu, delay_steps: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Plant plus an input delay line: z = (x_p, u(k-d), ..., u(k-1)).

    Returns
    -------
    A : (3+d, 3+d) ndarray
    B : (3+d, 1) ndarray
    C : (1, 3+d) ndarray
    """
    n, d = model.A.shape[0], delay_steps
    A = np.zeros((n + d, n + d))
    B = np.zeros((n + d, 1))
    C = np.zeros((1, n + d))
    A[:n, :n] = model.A
    C[0, :n] = model.C
    if d == 0:
        B[:n, 0] = model.B
    else:
        A[:n, n] = model.B
        A[n:n + d - 1, n + 1:] = np.eye(d - 1)
        B[-1, 0] = 1.0
    return A, B, C


def incremental_augmented(A: np.ndarray, B: np.ndarray,
                          C: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Eq. 13: x = (dz(k), y(k)) driven by du(k), which gives the loop integral action."""
    n = A.shape[0]
    Aa = np.zeros((n + 1, n + 1))
    Aa[:n, :n] = A
    Aa[n, :n] = (C @ A)[0]
    Aa[n, n] = 1.0
    Ba = np.vstack([B, C @ B])
    Ca = np.zeros((1, n + 1))
    Ca[0, n] = 1.0
    return Aa, Ba, Ca


def prediction_matrices(A: np.ndarray, B: np.ndarray, C: np.ndarray, first: int,
                        prediction_horizon: int, control_horizon: int) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 14 for the outputs y(k+first+1) ... y(k+first+N_p).

    Returns
    -------
    F : (N_p, n) ndarray
    Phi : (N_p, N_c) ndarray
    """
    n = A.shape[0]
    last = first + prediction_horizon
    powers = [np.eye(n)]
    for _ in range(last):
        powers.append(A @ powers[-1])
    markov = [(C @ powers[i] @ B)[0, 0] for i in range(last)]  # C A^i B
    F = np.vstack([C @ powers[j] for j in range(first + 1, last + 1)])
    Phi = np.zeros((prediction_horizon, control_horizon))
    for row, j in enumerate(range(first + 1, last + 1)):
        for col in range(min(control_horizon, j)):
            Phi[row, col] = markov[j - 1 - col]
    return F, Phi


def sequence_gain(Phi: np.ndarray, weight: float) -> np.ndarray:
    """Eq. 16: the unconstrained optimum dU = K (R - F x), K = (Phi' Phi + weight I)^-1 Phi'.

    Returns
    -------
    K : (N_c, N_p) ndarray
    """
    H = Phi.T @ Phi + weight * np.eye(Phi.shape[1])
    return np.linalg.solve(H, Phi.T)


def first_move_gain(F: np.ndarray, Phi: np.ndarray, weight: float) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 16-19: du(k) = K_y R - K_mpc x(k), the first row of the unconstrained optimum.

    Returns
    -------
    K_y : (N_p,) ndarray
        Gain on the reference trajectory R.
    K_mpc : (n,) ndarray
        State-feedback gain.
    """
    K_y = sequence_gain(Phi, weight)[0]
    return K_y, K_y @ F


def velocity_gain_mm_s(model: DiscreteHdu) -> float:
    """The model's steady leg speed per unit input without its leak [mm/s per input unit] (eq. 10: b_0 / a_1).

    The leak-free model (``leg_models.leak_free``) driven by a unit step until its displacement
    increments settle (its poles are well damped within 10 s).
    """
    from mpmpc_controller.leg_models import leak_free  # leg_models needs nothing of this module
    a_0, b_0 = leak_free(model)
    x, y = np.zeros(a_0.shape[0]), 0.0
    increment = 0.0
    for _ in range(int(round(10.0 / model.sample_time_s))):
        x = a_0 @ x + b_0
        increment, y = float(model.C @ x) - y, float(model.C @ x)
    return increment / model.sample_time_s


def ramp_samples(model: DiscreteHdu) -> int:
    """Samples of the ramp of a restart: the damped period of the model's oscillatory poles, at least 1.

    A command ramped over exactly one damped period excites no residual oscillation of the leg speed
    (the ramp's spectrum is zero there), so the speed approaches its bound without overshoot.
    """
    angle = float(np.max(np.abs(np.angle(np.linalg.eigvals(model.A)))))
    return max(1, int(round(2.0 * np.pi / angle))) if angle > 1e-9 else 1


def observer_gain(A: np.ndarray, C: np.ndarray, poles: Sequence[float]) -> np.ndarray:
    """Eq. 17's K_ob by pole placement (MATLAB's ``place``): eig(A - K_ob C) = poles."""
    return np.asarray(control.place(A.T, C.T, list(poles))).T[:, 0]


@numba.njit(cache=True)
def _map_free_move(reference: np.ndarray, xhat: np.ndarray, du_line: np.ndarray, u_prev: np.ndarray,
                   z_map_t: np.ndarray, limits: np.ndarray, n_moves: int, state: np.ndarray,
                   mapped: np.ndarray) -> bool:
    """The incremental state x(k) = (dx_p, du(k-d) ... du(k-1), y) of each leg into ``state``, and
    z Z with z = (R, x, u(k-1)) into ``mapped`` (n_legs, n_moves + m); whether every row beyond the
    moves is within ``limits`` (m,). One pass: as numpy it is a dozen calls on arrays of ~20 numbers."""
    n_legs, n_p = reference.shape
    d = du_line.shape[1]
    free = True
    for leg in range(n_legs):
        for j in range(3):
            state[leg, j] = xhat[leg, j]
        for j in range(d):
            state[leg, 3 + j] = du_line[leg, j]
        state[leg, 3 + d] = xhat[leg, 3]
        for col in range(mapped.shape[1]):
            acc = 0.0
            for j in range(n_p):
                acc += reference[leg, j] * z_map_t[j, col]
            for j in range(state.shape[1]):
                acc += state[leg, j] * z_map_t[n_p + j, col]
            acc += u_prev[leg] * z_map_t[n_p + state.shape[1], col]
            mapped[leg, col] = acc
            if col >= n_moves and acc > limits[col - n_moves]:
                free = False
    return free


@numba.njit(cache=True)
def _close_step(displacement: np.ndarray, du_proposed: np.ndarray, u: np.ndarray, valve_limit: float,
                clip: bool, snap: float, xhat: np.ndarray, du_line: np.ndarray, a_transposed: np.ndarray,
                b: np.ndarray, k_ob: np.ndarray) -> None:
    """u(k) = u(k-1) + du (if ``clip``: clipped to the valve limit, and set on it from within ``snap``),
    then eq. 17's observer and the delay line from k to k+1, all in place (``u`` holds u(k-1) on entry
    and u(k) on return)."""
    n_legs, d = du_line.shape
    row = np.empty(4)
    for leg in range(n_legs):
        new_u = u[leg] + du_proposed[leg]
        if clip:
            new_u = min(max(new_u, -valve_limit), valve_limit)
            if abs(new_u) >= valve_limit - snap:
                new_u = valve_limit if new_u > 0.0 else -valve_limit
        du = new_u - u[leg]
        u[leg] = new_u
        du_in = du_line[leg, 0] if d else du
        innovation = displacement[leg] - xhat[leg, 3]
        for j in range(4):
            acc = 0.0
            for i in range(4):
                acc += xhat[leg, i] * a_transposed[i, j]
            row[j] = acc + du_in * b[j] + innovation * k_ob[j]
        for j in range(4):
            xhat[leg, j] = row[j]
        for j in range(d - 1):
            du_line[leg, j] = du_line[leg, j + 1]
        if d:
            du_line[leg, d - 1] = du


class DelayAwareMpc:
    """Six (``n_legs``) MPC loops with a Luenberger observer, vectorised over the legs.

    The observer (eq. 17, pole placement) estimates the cylinder part of the
    incremental state, (dx_p, y), from the measured displacement and the
    delayed input increment; the delayed increments themselves are the
    controller's own past moves and enter the state exactly.

    Parameters
    ----------
    model : DiscreteHdu
    prediction_horizon, control_horizon : int
        N_p and N_c.
    weight : float
        Q = weight * I on the input increments (y in mm).
    observer_poles : sequence of 4 floats
        Discrete poles of the observer.
    valve_limit : float
        Bound on |u| (hard): the command is clipped to it (``clip``) or the
        planned inputs respect it (``qp``); ``none`` ignores it.
    n_legs : int
    model_delay_steps : int, optional
        Delay the controller assumes; defaults to the model's. Zero gives the
        literal (delay-free) reading of the paper, kept for comparison.
    constraints : {'none', 'clip', 'qp'}
    stroke_mm : (float, float)
        ``qp``: soft bounds on the predicted displacement [mm, relative to home].
    speed_limit_mm_s : float
        ``qp``: soft bound on the predicted leg speed [mm/s], taken per sample as
        |y(k+j) - y(k+j-1)| / dt (the incremental state carries displacement
        increments, not the absolute velocity). In every mode, after a restart
        (:meth:`reset`, or :meth:`follow` of a command the plant applied instead of
        u(k-1)) the command is ramped: |u| <= ``RAMP_SPEED_FRACTION`` speed limit / the
        model's velocity gain (:func:`velocity_gain_mm_s`), changed by at most that over :func:`ramp_samples`
        a sample, until the first move that keeps within both unlimited.
    weight_ladder : sequence of float, optional
        Further weights whose gains (and ``qp`` moves) are precomputed: :meth:`set_weight_level` switches to
        one at no cost in the step (the online ringing guard, ``mpmpc_controller.ringing``). Empty: none.
    """

    def __init__(self, model: DiscreteHdu, prediction_horizon: int, control_horizon: int, weight: float,
                 observer_poles: Sequence[float], valve_limit: float, n_legs: int = 6,
                 model_delay_steps: int | None = None, constraints: str = 'clip',
                 stroke_mm: tuple[float, float] = (-np.inf, np.inf), speed_limit_mm_s: float = np.inf,
                 weight_ladder: Sequence[float] = ()):
        if constraints not in CONSTRAINT_MODES:
            raise ValueError(f"controller.constraints: {constraints!r} is not one of {', '.join(CONSTRAINT_MODES)}")
        d = model.delay_steps if model_delay_steps is None else int(model_delay_steps)
        self.model = model
        self.delay_steps = d
        self.prediction_horizon = prediction_horizon
        self.valve_limit = float(valve_limit)
        self.constraints = constraints
        A, B, C = incremental_augmented(*delay_augmented(model, d))
        self.A, self.B, self.C = A, B, C
        F, Phi = prediction_matrices(A, B, C, d, prediction_horizon, control_horizon)
        self.F, self.Phi = F, Phi
        F_inc = Phi_inc = None
        if constraints == 'qp':
            # The incremental state's first element is the displacement increment of the last sample.
            increment = np.zeros((1, A.shape[0]))
            increment[0, 0] = 1.0
            F_inc, Phi_inc = prediction_matrices(A, B, increment, d, prediction_horizon, control_horizon)
        # One set of gains per weight: the configured one, then each of ``weight_ladder`` (set_weight_level).
        self.weights = (float(weight),) + tuple(float(w) for w in weight_ladder)
        self._variants = [self._gains(w, F_inc, Phi_inc, valve_limit, stroke_mm,
                                      speed_limit_mm_s * model.sample_time_s, n_legs) for w in self.weights]
        self.weight_level = 0
        self.K_y, self.K_mpc, self.move, self._z_map_t, self._limits = self._variants[0]
        self._mapped = np.empty((n_legs, self._z_map_t.shape[1]))
        self._state = np.empty((n_legs, A.shape[0]))
        # Observer on the cylinder's incremental model (dx_p, y); its input is du(k - d).
        A4, B4, C4 = incremental_augmented(model.A, model.B[:, None], model.C[None, :])
        self.K_ob = observer_gain(A4, C4, observer_poles)
        # The six legs' states are rows, so the observer's state matrix acts from the right, transposed.
        self._observer_a_transposed = A4.T.copy()
        self._observer_b = B4[:, 0].copy()
        self.n_legs = n_legs
        # The ramp after a restart: the leg speed bound as a model input, reached over one damped period.
        self.recovery_limit = RAMP_SPEED_FRACTION * float(speed_limit_mm_s) / velocity_gain_mm_s(model)
        self.recovery_step = self.recovery_limit / ramp_samples(model)
        self.recovering = False
        self.ramped_steps = 0                   # steps whose move the ramp limited
        # Load (or compile) the kernels now, not inside the first step (in real time, a late command).
        self.reset(np.zeros(n_legs))
        self.step(np.zeros(n_legs), np.zeros((n_legs, prediction_horizon)))
        self.reset(np.zeros(n_legs))

    def _gains(self, weight: float, F_inc: np.ndarray | None, Phi_inc: np.ndarray | None, valve_limit: float,
               stroke_mm: tuple[float, float], step_limit_mm: float, n_legs: int) -> tuple:
        """(K_y, K_mpc, the constrained move or None, the free move's map Z', its limits) at ``weight``."""
        K_y, K_mpc = first_move_gain(self.F, self.Phi, weight)
        if self.constraints != 'qp':      # du = K_y R - K_mpc x: one column of the map, no limits
            return (K_y, K_mpc, None, np.ascontiguousarray(np.concatenate([K_y, -K_mpc, [0.0]])[:, None]),
                    np.zeros(0))
        # Imported here: the QP kernel's compilation is paid by ``qp`` alone.
        from mpmpc_controller.constrained_mpc import ConstrainedMove
        move = ConstrainedMove(self.F, self.Phi, F_inc, Phi_inc, weight, valve_limit, stroke_mm, step_limit_mm,
                               n_legs)
        return (K_y, K_mpc, move) + move.free_move_map

    @property
    def weight(self) -> float:
        """The weight on the input increments in use [-]."""
        return self.weights[self.weight_level]

    def set_weight_level(self, level: int) -> None:
        """Use ``weights[level]`` from the next step on: gains precomputed at construction, so a switch costs
        nothing in the step. The loop's state (estimate, delay line, u(k-1)) is kept; the QP starts cold."""
        if not 0 <= level < len(self.weights):
            raise ValueError(f'weight level {level}: not in 0 .. {len(self.weights) - 1}')
        if level != self.weight_level:
            self.weight_level = int(level)
            self.K_y, self.K_mpc, self.move, self._z_map_t, self._limits = self._variants[level]
            if self.move is not None:
                self.move.took_free_move()

    def reset(self, displacement_mm: np.ndarray) -> None:
        """Start at rest at ``displacement_mm`` (n_legs,), held by the holding input."""
        y0 = np.asarray(displacement_mm, dtype=float)
        self._xhat = np.zeros((self.n_legs, 4))
        self._xhat[:, 3] = y0
        self._du_line = np.zeros((self.n_legs, self.delay_steps))
        self._u = np.array(self.model.holding_input(y0), dtype=float)       # updated in place
        self.recovering = True          # the next moves ramp, if they would leave the ramp's bounds

    @property
    def last_input(self) -> np.ndarray:
        """The commands of the last step (n_legs,)."""
        return self._u.copy()

    def step(self, displacement_mm: np.ndarray, reference_mm: np.ndarray) -> np.ndarray:
        """One sample of all loops.

        Parameters
        ----------
        displacement_mm : (n_legs,) ndarray
            Measured y(k) [mm].
        reference_mm : (n_legs, N_p) ndarray
            Reference for y(k+N_d+1) ... y(k+N_d+N_p) [mm]; traditional MPC
            repeats r(k) along the horizon.

        Returns
        -------
        (n_legs,) ndarray
            Valve commands u(k).
        """
        reference_mm = np.array(reference_mm, dtype=float)      # writable C: the kernel loaded at construction
        if _map_free_move(reference_mm, self._xhat, self._du_line, self._u, self._z_map_t, self._limits,
                          self._z_map_t.shape[1] - self._limits.size, self._state, self._mapped):
            if self.move is not None:
                self.move.took_free_move()
            du = self._mapped[:, 0]
        else:
            du = self.move.step_mapped(self._mapped, reference_mm, self._state, self._u)[:, 0]
        if self.recovering:
            du = self._ramp(du)
        self._advance(displacement_mm, du, clip=self.constraints != 'none')
        return self._u.copy()

    def _ramp(self, du: np.ndarray) -> np.ndarray:
        """The move ``du`` (n_legs,) within the ramp's bounds; the ramp ends at the first move inside them
        (returned as it is: a run without a restart is not changed by a bit)."""
        proposed = self._u + du
        limit, step = self.recovery_limit, self.recovery_step
        if np.abs(proposed).max() <= limit and np.abs(du).max() <= step:
            self.recovering = False
            return du
        self.ramped_steps += 1
        return np.clip(np.clip(proposed, -limit, limit), self._u - step, self._u + step) - self._u

    def follow(self, applied_input: np.ndarray, legs: np.ndarray) -> None:
        """The plant applied ``applied_input`` (n_legs,) over the last sample on the legs of the mask ``legs``
        (n_legs,) bool, not u(k-1): the model restarts from it, and the next moves ramp.

        Its increment over u(k-2) replaces the one in the delay line (delay 0: the observer, which took it
        already, is corrected by the difference), and u(k-1) becomes it; a leg sent the same is not touched.
        """
        applied_input = np.asarray(applied_input, dtype=float)
        legs = np.asarray(legs, dtype=bool)
        error = applied_input[legs] - self._u[legs]
        if self.delay_steps:
            self._du_line[legs, -1] += error
        else:
            self._xhat[legs] += error[:, None] * self._observer_b[None, :]
        self._u[legs] = applied_input[legs]
        self.recovering = True

    def hold(self, displacement_mm: np.ndarray) -> None:
        """A sample without a step: the plant held the last command, so the model advances with du = 0.

        Parameters
        ----------
        displacement_mm : (n_legs,) ndarray
            The latest measured displacement [mm], for the observer.
        """
        self._advance(displacement_mm, np.zeros(self.n_legs), clip=False)

    def feedback_state_space(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The loop's feedback u = T(z) y of one leg, unconstrained and off the ramp, as (a, b, c).

        The exact linear map of :meth:`step` with the reference at zero: the state s = (observer estimate
        (4), du(k-d) .. du(k-1), u(k-1)) advances s(k+1) = a s(k) + b y(k), and u(k) = c s(k) (u(k) does not
        depend on y(k) itself: the estimate it uses is the one made from y(k-1)). T alone may be unstable;
        only the loop with the plant is designed to be stable.

        Returns
        -------
        a : (5+d, 5+d) ndarray
        b, c : (5+d,) ndarray
            [-], [input units per mm].
        """
        d = self.delay_steps
        n = 4 + d + 1
        k = self.K_mpc                                  # on (dx_p (3), delay line (d), y)
        gain = np.zeros(n)
        gain[:3], gain[4:4 + d], gain[3] = k[:3], k[3:3 + d], k[3 + d]
        a = np.zeros((n, n))
        b = np.zeros(n)
        a[:4, :4] = self._observer_a_transposed.T
        a[:4, 3] -= self.K_ob
        b[:4] = self.K_ob
        if d:
            a[:4, 4] += self._observer_b                # du(k - d) reaches the cylinder now
            a[4 + np.arange(d - 1), 5 + np.arange(d - 1)] = 1.0
            a[4 + d - 1] = -gain
        else:
            a[:4] -= np.outer(self._observer_b, gain)
        a[n - 1] = -gain
        a[n - 1, n - 1] += 1.0
        c = -gain
        c[n - 1] += 1.0
        return a, b, c

    def feedback_response(self, frequencies_hz: np.ndarray) -> np.ndarray:
        """T(e^{j 2 pi f T_s}) of :meth:`feedback_state_space` at ``frequencies_hz`` (F,) > 0 [Hz] (T has the
        integrator's pole at 0 Hz): (F,) complex [input units per mm]; the loop with a plant G (u -> y)
        returns -T G."""
        a, b, c = self.feedback_state_space()
        z = np.exp(2j * np.pi * np.asarray(frequencies_hz, dtype=float) * self.model.sample_time_s)
        return np.array([c @ np.linalg.solve(zk * np.eye(a.shape[0]) - a, b) for zk in z])

    def _advance(self, displacement_mm: np.ndarray, du: np.ndarray, clip: bool) -> None:
        """u(k) = u(k-1) + ``du`` (clipped if ``clip``), observer and delay line from k to k+1.

        Eq. 17: the estimate for k+1 from y(k) and the increment reaching the cylinder now. ``qp``:
        the clip is a no-op but for the solver's roundoff, which must not reach the valve; a command
        within the solver's tolerance of the limit is on it (the constraint is active).
        """
        snap = self.move.TOLERANCE if self.move is not None else 0.0
        _close_step(np.array(displacement_mm, dtype=float), np.array(du, dtype=float),
                    self._u, self.valve_limit, clip, snap, self._xhat, self._du_line,
                    self._observer_a_transposed, self._observer_b, self.K_ob)
