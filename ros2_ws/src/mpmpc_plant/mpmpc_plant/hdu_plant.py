"""Six delayed hydraulic drive units: the plant the stabiliser drives."""
from __future__ import annotations

from collections import deque

import numpy as np

from mpmpc_common.linear_hdu import DiscreteHdu


class HduBank:
    """``n`` identical HDUs, each eq. 10 behind a transport delay, advanced per sample.

    Lengths are metres at this boundary; the model inside runs in millimetres.
    The command given to :meth:`step` at sample k reaches the cylinders at
    k + delay_steps, so the legs first move at the sample after that.

    Parameters
    ----------
    model : DiscreteHdu
    home_length_m : float
        Leg length at zero displacement [m].
    initial_lengths_m : (n,) array_like
        Leg lengths at sample 0 [m]; the legs start at rest there, held by the
        holding input, which also fills the delay line.
    stroke_m : (float, float), optional
        End stops (shortest, longest leg) [m]: a leg that reaches one stops there, at rest.
    """

    def __init__(self, model: DiscreteHdu, home_length_m: float, initial_lengths_m: np.ndarray,
                 stroke_m: tuple[float, float] = (-np.inf, np.inf)):
        self.model = model
        self.home_length_m = float(home_length_m)
        y0 = (np.asarray(initial_lengths_m, dtype=float) - self.home_length_m) * model.MM_PER_M
        self._x = np.zeros((y0.size, 3))
        self._x[:, 0] = y0
        hold = model.holding_input(y0)
        self._pending = deque(hold.copy() for _ in range(model.delay_steps))
        self._stops_mm = ((stroke_m[0] - self.home_length_m) * model.MM_PER_M,
                          (stroke_m[1] - self.home_length_m) * model.MM_PER_M)
        self._At = model.A.T.copy()
        self._B = model.B
        self._C = model.C

    @property
    def lengths_m(self) -> np.ndarray:
        """Current leg lengths y(k) [m], shape (n,)."""
        return self.home_length_m + (self._x @ self._C) / self.model.MM_PER_M

    @property
    def state(self) -> np.ndarray:
        """Cylinder states (n, 3): displacement [mm], velocity [mm/s], acceleration [mm/s^2]."""
        return self._x.copy()

    def step(self, valve_input: np.ndarray) -> np.ndarray:
        """Apply the commands of sample k and advance to k+1.

        Parameters
        ----------
        valve_input : (n,) array_like
            Valve commands u(k) [eq. 10 input units].

        Returns
        -------
        (n,) ndarray
            Leg lengths y(k+1) [m].
        """
        u = np.asarray(valve_input, dtype=float)
        if u.shape != (self._x.shape[0],) or not np.all(np.isfinite(u)):
            raise ValueError(f'valve input must be {self._x.shape[0]} finite numbers, got {u!r}')
        if self._pending:
            self._pending.append(u.copy())
            u = self._pending.popleft()
        self._x = self._x @ self._At + np.outer(u, self._B)
        displacement = self._x[:, 0]
        stopped = (displacement < self._stops_mm[0]) | (displacement > self._stops_mm[1])
        if stopped.any():                # an end stop takes the leg's momentum
            self._x[stopped] = 0.0
            self._x[stopped, 0] = np.clip(displacement[stopped], *self._stops_mm)
        return self.lengths_m
