"""System identification of one HDU, as the paper's section III.B did it.

The experiment drives one leg of a plant (any :class:`mpmpc_plant.plants.Plant`,
ship still) with a seeded white-noise valve input and records the applied
input and the leg displacement (FIGURE 9). From an estimation record the
transport delay is found by comparing ARX fits over candidate delays (like
MATLAB ``delayest``; FIGURE 11), then a third-order continuous model like
eq. 10,

    X_p(s) / U(s) = b0 / (a3 s^3 + a2 s^2 + a1 s + a0) * exp(-s d T),

is fitted: an ARX model converted to continuous time (ZOH ``d2c``) is the
initial guess, refined by output-error least squares on the ZOH simulation
(like ``tfest`` / ``oe``). A separate validation record scores it (FIGURE 10):
the NRMSE fit of MATLAB ``compare`` and the paper's eq. 11 error.

Units: valve input in eq. 10's input units, displacement in mm, time in s.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Callable, Mapping

import numpy as np
import scipy.linalg
import scipy.optimize
import scipy.signal

from mpmpc_plant.plants import Plant, make_plant

MM_PER_M = 1000.0


class IdentificationError(RuntimeError):
    """The data do not support a model (no excitation, no continuous equivalent, fit failed)."""


@dataclass(frozen=True)
class HduModel:
    """A third-order HDU model ``b0 / (a3 s^3 + a2 s^2 + a1 s + a0)`` behind an input delay.

    Attributes
    ----------
    numerator : float
        b0 [mm per input unit, times the denominator's units].
    denominator : (4,) tuple of float
        a3 [s^3], a2 [s^2], a1 [s], a0 [-], highest power first.
    delay_steps : int
        Input delay d in whole samples: u(k) first moves the output at k + d + 1.
    sample_time_s : float
        Sample time T the delay is counted in [s].
    """

    numerator: float
    denominator: tuple[float, float, float, float]
    delay_steps: int
    sample_time_s: float

    @property
    def delay_s(self) -> float:
        """The input delay d T [s]."""
        return self.delay_steps * self.sample_time_s

    def normalized(self, a1: float) -> HduModel:
        """The same model with numerator and denominator scaled so the s^1 coefficient is ``a1``."""
        scale = a1 / self.denominator[2]
        return replace(self, numerator=self.numerator * scale,
                       denominator=tuple(float(a * scale) for a in self.denominator))

    def poles(self) -> np.ndarray:
        """Poles [rad/s], shape (3,)."""
        return np.roots(self.denominator)

    def characteristics(self) -> dict[str, float]:
        """What eq. 10 is compared by: gain, the dominant pole pair, the slow pole, the delay.

        Returns
        -------
        dict
            ``velocity_gain_mm_s`` b0 / a1 [mm/s per input unit] (the rate the leg moves at per
            unit of steady input), ``natural_frequency_rad_s`` and ``damping_ratio`` of the fast
            pole pair (two real poles give zeta >= 1), ``slow_pole_rad_s`` (the near-integrator,
            negative when stable), ``delay_steps`` and ``delay_ms``.
        """
        poles = self.poles()
        order = np.argsort(np.abs(poles))
        slow, pair = poles[order[0]], poles[order[1:]]
        natural_frequency = math.sqrt(abs(np.prod(pair)))
        return {
            'velocity_gain_mm_s': self.numerator / self.denominator[2],
            'natural_frequency_rad_s': natural_frequency,
            'damping_ratio': float(-np.sum(pair).real / (2.0 * natural_frequency)),
            'slow_pole_rad_s': float(slow.real),
            'delay_steps': self.delay_steps,
            'delay_ms': self.delay_s * 1e3,
        }


#: Paper eq. 10 with FIGURE 11's delay of 6 samples at 10 ms.
EQ10 = HduModel(79.216, (1.21e-4, 9.1e-3, 0.98, 0.01), 6, 0.01)


@dataclass(frozen=True)
class ExperimentRecord:
    """One identification experiment on one leg, sampled at T, from rest at sample 0.

    Attributes
    ----------
    valve_input : (N,) ndarray
        Input applied to the identified leg over sample k, minus its holding input
        [input units]: the white noise plus the weak position feedback.
    excitation : (N,) ndarray
        The white-noise part of ``valve_input`` [input units].
    displacement_mm : (N,) ndarray
        Leg displacement y(k) from its length at sample 0 [mm].
    onset : int
        First sample of the noise (before it the leg rests).
    holding_input : float
        The input that held the leg at rest before the record [input units].
    other_legs_max_mm : float
        Largest displacement of the other legs during the record [mm].
    sample_time_s : float
    leg : int
        Index of the identified leg, 0..5.
    seed : int
        Seed of the white noise.
    position_gain_per_mm : float
        The weak position feedback K_p of the experiment [input units per mm].
    """

    valve_input: np.ndarray
    excitation: np.ndarray
    displacement_mm: np.ndarray
    onset: int
    holding_input: float
    other_legs_max_mm: float
    sample_time_s: float
    leg: int
    seed: int
    position_gain_per_mm: float

    @property
    def time_s(self) -> np.ndarray:
        """Sample times kT [s], shape (N,)."""
        return np.arange(self.valve_input.size) * self.sample_time_s


def white_noise(n_samples: int, amplitude: float, seed: int, lead_in_samples: int = 0) -> np.ndarray:
    """Uniform white noise in [-amplitude, amplitude], one value held per sample, after a rest.

    Parameters
    ----------
    n_samples : int
        Length N of the sequence, the lead-in included.
    amplitude : float
        Bound of the noise [input units].
    seed : int
    lead_in_samples : int
        Leading zeros (the paper starts its noise 0.3 s into the record, FIGURE 9).

    Returns
    -------
    (N,) ndarray
    """
    noise = np.random.default_rng(seed).uniform(-amplitude, amplitude, n_samples)
    noise[:lead_in_samples] = 0.0
    return noise


def run_experiment(plant: Plant, sample_time_s: float, leg: int = 0, duration_s: float = 20.0,
                   amplitude: float = 2.0, seed: int = 0, position_gain_per_mm: float = 0.02,
                   lead_in_s: float = 0.3, settle_s: float = 2.0) -> ExperimentRecord:
    """Drive one leg of ``plant`` (ship still) with white noise and record input and displacement.

    The HDU integrates, so noise alone would walk the leg off its stroke: every leg gets a
    weak proportional feedback towards its starting length, u = -K_p (y - y_start), which
    holds the other legs and keeps the identified one near where it started. At the default
    K_p = 0.02 per mm and eq. 10's 81 mm/s per unit the position loop crosses over near
    1.6 rad/s, two decades below the 90 rad/s pole pair. The feedback correlates the input
    with the output, but the simulation is noise-free, so an output-error fit from the
    *applied* input stays consistent. The feedback alone runs for ``settle_s`` first, so a
    loaded leg that needs a valve offset to stay put has found it (the holding input) when
    the record starts.

    Parameters
    ----------
    plant : mpmpc_plant.plants.Plant
        A fresh plant (``make_plant``).
    sample_time_s : float
        Its sample time T [s].
    leg : int
        Leg to identify, 0..5.
    duration_s : float
        Length of the record [s].
    amplitude : float
        White-noise bound [input units].
    seed : int
        Seed of the white noise.
    position_gain_per_mm : float
        K_p [input units per mm].
    lead_in_s : float
        Rest at the start of the record, before the noise [s].
    settle_s : float
        Feedback-only time before the record [s].

    Returns
    -------
    ExperimentRecord

    Raises
    ------
    IdentificationError
        When the plant reports lengths that are not finite numbers.
    """
    n_settle = int(round(settle_s / sample_time_s))
    n = int(round(duration_s / sample_time_s))
    onset = int(round(lead_in_s / sample_time_s))
    excitation = np.r_[np.zeros(n_settle), white_noise(n, amplitude, seed, onset)]
    still = (0.0, 0.0)
    start = np.array(plant.lengths_m, dtype=float)
    lengths = start.copy()
    applied = np.empty(n_settle + n)
    displacement = np.empty((n_settle + n, start.size))
    for k in range(n_settle + n):
        if not np.all(np.isfinite(lengths)):
            raise IdentificationError(f'the plant reported leg lengths {lengths} at sample {k}')
        displacement[k] = (lengths - start) * MM_PER_M
        u = -position_gain_per_mm * displacement[k]
        u[leg] += excitation[k]
        applied[k] = u[leg]
        lengths = plant.step(u, still)
    holding = float(0.0 - position_gain_per_mm * displacement[n_settle, leg])     # 0.0 - : no -0
    record = displacement[n_settle:]
    others = np.delete(record - record[0], leg, axis=1)
    return ExperimentRecord(applied[n_settle:] - holding, excitation[n_settle:], record[:, leg] - record[0, leg],
                            onset, holding, float(np.abs(others).max(initial=0.0)), float(sample_time_s), leg, seed,
                            float(position_gain_per_mm))


def extension_gain_ratio(plant: Plant, sample_time_s: float, leg: int = 0, valve_input: float = 0.5,
                         hold_s: float = 0.6, position_gain_per_mm: float = 0.02, settle_s: float = 2.0) -> float:
    """Steady extension speed over steady retraction speed of one leg at the same valve opening.

    The leg (the others held by the weak position feedback, ship still) gets +``valve_input``
    for ``hold_s``, then -``valve_input`` as long; each speed is the slope of its last half,
    when the valve and the oil have settled. A linear model such as eq. 10 has one gain for
    both directions (ratio 1); a valve-controlled differential cylinder does not.

    Returns
    -------
    float
        v_extend / |v_retract| [-].
    """
    n_settle, n_hold = int(round(settle_s / sample_time_s)), int(round(hold_s / sample_time_s))
    start = np.array(plant.lengths_m, dtype=float)
    lengths = start.copy()
    speeds = []
    for _phase, u_leg in enumerate((None, valve_input, -valve_input)):
        trace = []
        for _ in range(n_settle if u_leg is None else n_hold):
            u = -position_gain_per_mm * (lengths - start) * MM_PER_M
            if u_leg is not None:
                u[leg] = u_leg
            lengths = plant.step(u, (0.0, 0.0))
            trace.append(lengths[leg])
        if u_leg is not None:
            half = np.asarray(trace[n_hold // 2:])
            speeds.append(np.polyfit(np.arange(half.size) * sample_time_s, half, 1)[0])
    if not speeds[0] > 0.0 > speeds[1]:
        raise IdentificationError(f'the leg did not extend and retract under +-{valve_input} (speeds {speeds} m/s)')
    return float(speeds[0] / -speeds[1])


def _drive_one_leg(plant: Plant, leg: int, command: np.ndarray, position_gain_per_mm: float,
                   settle_s: float, sample_time_s: float) -> np.ndarray:
    """Displacement y(k) [mm] (N,) of ``leg`` under ``command`` (N,), the other legs held.

    As :func:`run_experiment`: the ship still, every leg held by the weak position feedback for
    ``settle_s`` first; then ``leg`` gets ``command`` alone (no feedback, so the command is what the
    valve is given) and the others keep the feedback. y(k) is measured before u(k) is applied,
    from the length at the end of the settling.
    """
    n_settle = int(round(settle_s / sample_time_s))
    start = np.array(plant.lengths_m, dtype=float)
    lengths = start.copy()
    trace = np.empty(command.size)
    for k in range(n_settle + command.size):
        if not np.all(np.isfinite(lengths)):
            raise IdentificationError(f'the plant reported leg lengths {lengths} at sample {k}')
        u = -position_gain_per_mm * (lengths - start) * MM_PER_M
        if k >= n_settle:
            trace[k - n_settle] = lengths[leg]
            u[leg] = command[k - n_settle]
        lengths = plant.step(u, (0.0, 0.0))
    return (trace - trace[0]) * MM_PER_M


@dataclass(frozen=True)
class DirectionGains:
    """Steady velocity gains of one leg per direction, beyond any valve overlap.

    Attributes
    ----------
    extension_mm_s, retraction_mm_s : float
        d(speed) / d(input) while extending and while retracting [mm/s per input unit], both > 0.
    openings : (2,) tuple of float
        The two inputs each direction was held at [input units].
    speeds_mm_s : (4,) tuple of float
        Steady speeds at +o1, +o2, -o1, -o2 [mm/s].
    """

    extension_mm_s: float
    retraction_mm_s: float
    openings: tuple[float, float]
    speeds_mm_s: tuple[float, float, float, float]

    @property
    def ratio(self) -> float:
        """Extension over retraction gain [-] (``controller.model.extension_gain_ratio``)."""
        return self.extension_mm_s / self.retraction_mm_s

    @property
    def mean_mm_s(self) -> float:
        """Mean of the two gains [mm/s per input unit]: the K that the ratio splits into 2rK/(1+r), 2K/(1+r)."""
        return 0.5 * (self.extension_mm_s + self.retraction_mm_s)


def direction_gains(plant: Plant, sample_time_s: float, leg: int = 0, openings: tuple[float, float] = (0.3, 0.6),
                    hold_s: float = 0.5, position_gain_per_mm: float = 0.02, settle_s: float = 2.0) -> DirectionGains:
    """Each direction's velocity gain from steady speeds at two openings (:func:`extension_gain_ratio` twice).

    The leg is held at +o1, +o2, -o1, -o2 for ``hold_s`` each (the others held, ship still); each
    speed is the slope of its hold's last half. The gain is the speed difference over the opening
    difference, so a valve overlap, a null bias or a hysteresis (the same offset at both openings
    of one direction, both reached from the same side) drops out.

    Parameters
    ----------
    openings : (o1, o2)
        0 < o1 < o2 [input units]; o1 must lie beyond the overlap.

    Returns
    -------
    DirectionGains

    Raises
    ------
    IdentificationError
        When the leg does not move faster at the larger opening in either direction.
    """
    o1, o2 = openings
    if not 0.0 < o1 < o2:
        raise ValueError(f'openings must be 0 < o1 < o2, got {openings}')
    n_hold = int(round(hold_s / sample_time_s))
    command = np.repeat([o1, o2, -o1, -o2], n_hold)
    y = _drive_one_leg(plant, leg, np.r_[command, 0.0], position_gain_per_mm, settle_s, sample_time_s)
    t = np.arange(n_hold - n_hold // 2) * sample_time_s
    speeds = [float(np.polyfit(t, y[(i + 1) * n_hold - t.size + 1:(i + 1) * n_hold + 1], 1)[0]) for i in range(4)]
    extension, retraction = (speeds[1] - speeds[0]) / (o2 - o1), (speeds[2] - speeds[3]) / (o2 - o1)
    if not (extension > 0.0 and retraction > 0.0):
        raise IdentificationError(f'leg {leg + 1} did not move faster at +-{o2} than at +-{o1} '
                                  f'(speeds {np.round(speeds, 3).tolist()} mm/s)')
    return DirectionGains(float(extension), float(retraction), (float(o1), float(o2)),
                          tuple(speeds))


#: Valve input at the full spool opening [input units]: the unit of ``controller.legs.overlap``.
FULL_OPENING_INPUT = 10.0


@dataclass(frozen=True)
class OverlapEstimate:
    """The command band in which one leg does not move, from a slow triangular ramp.

    Attributes
    ----------
    overlap : float
        Half-width of the band as a fraction of the full opening [-] (``controller.legs.overlap``).
    null_offset : float
        Centre of the band as a fraction of the full opening [-]: the command at which the spool
        sits centred (minus the valve's null bias).
    edges : (2, 2) tuple
        (lower, upper) band edge on the falling and on the rising sweep [input units], the
        command delayed by the leg's dead time.
    gains_mm_s : (2, 2) tuple
        (retraction, extension) slope of speed over command beyond the band, per sweep
        [mm/s per input unit].
    creep_mm_s : float
        Median |speed| in the middle half of the band [mm/s] (leakage under the load); 0 without a band.
    command : (N,) ndarray
        The ramp [input units].
    displacement_mm : (N,) ndarray
        The leg's displacement y(k) [mm].
    """

    overlap: float
    null_offset: float
    edges: tuple[tuple[float, float], tuple[float, float]]
    gains_mm_s: tuple[tuple[float, float], tuple[float, float]]
    creep_mm_s: float
    command: np.ndarray
    displacement_mm: np.ndarray

    @property
    def sweep_offset(self) -> float:
        """Half the shift of the band between the rising and the falling sweep [input units]:
        the hysteresis half-width plus the lag the delay shift does not cover."""
        return 0.25 * (sum(self.edges[1]) - sum(self.edges[0]))


def ramp_command(amplitude: float, rate_per_s: float, sample_time_s: float, rest_s: float = 0.3) -> np.ndarray:
    """The triangle 0 -> +A -> -A -> +A -> 0 at ``rate_per_s``, then ``rest_s`` at 0 [input units], (N,)."""
    n = int(round(amplitude / rate_per_s / sample_time_s))
    quarter = np.linspace(0.0, amplitude, n + 1)
    down = quarter[::-1][1:]
    return np.r_[quarter[1:], down, -quarter[1:], -down, quarter[1:], down,
                 np.zeros(int(round(rest_s / sample_time_s)))]


_SLOPE_WINDOW = 7      # half-length of the Savitzky-Golay speed estimate [samples]


def estimate_overlap(command: np.ndarray, displacement_mm: np.ndarray, sample_time_s: float, delay_steps: int,
                     turn_s: float = 0.15, moving_fraction: float = 0.2) -> OverlapEstimate:
    """The band of :class:`OverlapEstimate` from a ramp record (:func:`ramp_command`).

    The speed (a 15-sample Savitzky-Golay slope of y) is compared with the command ``delay_steps + 1``
    samples earlier, the one that moves the leg at k. On each sweep (+A -> -A, then -A -> +A), each side
    of the band where the leg moves at least ``moving_fraction`` of that side's largest speed, and
    ``turn_s`` after the sweep's turn, is fitted with a line speed = g (u - e): its zero e is the
    band's edge. The lag a sweep leaves shifts both edges alike, so each sweep's width is the band's;
    the centre is the mean of both sweeps. A linear leg gives a band of width 0.

    Parameters
    ----------
    command, displacement_mm : (N,) ndarray
        [input units], [mm].
    sample_time_s : float
    delay_steps : int
        The leg's identified delay [samples].
    turn_s : float
        Left out after each turn of the ramp [s].
    moving_fraction : float
        Speeds below this fraction of the side's largest are not fitted (the band's knee) [-].

    Returns
    -------
    OverlapEstimate

    Raises
    ------
    IdentificationError
        When a side has too few moving samples (the band is as wide as the ramp).
    """
    speed = scipy.signal.savgol_filter(displacement_mm, 2 * _SLOPE_WINDOW + 1, 2, deriv=1, delta=sample_time_s)
    shift = delay_steps + 1
    u = np.r_[np.full(shift, command[0]), command[:-shift]]          # u(k - d - 1)
    n_turn = int(round(turn_s / sample_time_s))
    top = int(np.argmax(command))
    bottom = top + int(np.argmin(command[top:]))
    top2 = bottom + int(np.argmax(command[bottom:]))
    peak = float(command[top])
    edges, gains, inside = [], [], np.zeros(u.size, dtype=bool)
    for first, last in ((top, bottom), (bottom, top2)):              # the falling sweep, then the rising one
        sweep = np.zeros(u.size, dtype=bool)
        sweep[first + shift + n_turn:last + shift - _SLOPE_WINDOW] = True      # the slope window must not span a turn
        sweep_edges, sweep_gains = {}, {}
        for side in (-1.0, 1.0):
            moving = sweep & (np.sign(speed) == side)
            if moving.any():
                moving &= np.abs(speed) >= moving_fraction * np.abs(speed[moving]).max()
            if moving.sum() < 5:
                raise IdentificationError(f'the leg moved on only {int(moving.sum())} samples of one side of the '
                                          f'ramp to +-{peak:g}: the band is as wide as the ramp')
            gain, intercept = np.polyfit(u[moving], speed[moving], 1)
            sweep_edges[side], sweep_gains[side] = -intercept / gain, gain
        edges.append((float(sweep_edges[-1.0]), float(sweep_edges[1.0])))
        gains.append((float(sweep_gains[-1.0]), float(sweep_gains[1.0])))
        quarter = 0.25 * (sweep_edges[1.0] - sweep_edges[-1.0])     # the middle half: clear of the knees
        inside |= sweep & (u > sweep_edges[-1.0] + quarter) & (u < sweep_edges[1.0] - quarter)
    half_width = max(0.25 * sum(hi - lo for lo, hi in edges), 0.0)
    centre = 0.25 * sum(lo + hi for lo, hi in edges)
    creep = float(np.median(np.abs(speed[inside]))) if inside.any() else 0.0
    return OverlapEstimate(half_width / FULL_OPENING_INPUT, centre / FULL_OPENING_INPUT, tuple(edges), tuple(gains),
                           creep, np.asarray(command, dtype=float), np.asarray(displacement_mm, dtype=float))


def overlap_experiment(plant: Plant, sample_time_s: float, leg: int, delay_steps: int, amplitude: float = 1.0,
                       rate_per_s: float = 2.0, position_gain_per_mm: float = 0.02,
                       settle_s: float = 2.0) -> OverlapEstimate:
    """Drive ``leg`` with :func:`ramp_command` (the others held, ship still) and find its band.

    Deterministic (nothing seeded). At the defaults the ramp spans +-1 input unit (10 % of the full
    opening: overlaps up to about 5 %) at 2 units/s, 5 s and about 50 mm of travel at eq. 10's gain.

    Parameters
    ----------
    plant : Plant
        A fresh plant.
    delay_steps : int
        The leg's delay [samples] (:func:`identify`).
    amplitude, rate_per_s : float
        Ramp peak [input units] and slope [input units/s].
    """
    command = ramp_command(amplitude, rate_per_s, sample_time_s)
    y = _drive_one_leg(plant, leg, command, position_gain_per_mm, settle_s, sample_time_s)
    return estimate_overlap(command, y, sample_time_s, delay_steps)


# -- ARX and the delay ------------------------------------------------------------
def arx_fit(u: np.ndarray, y: np.ndarray, delay_steps: int, bias_from: int | None = None, na: int = 3,
            nb: int = 3) -> tuple[np.ndarray, np.ndarray, float]:
    """Least-squares ARX fit y(k) + a_1 y(k-1) + .. + a_na y(k-na) = b_1 u(k-d-1) + .. + b_nb u(k-d-nb).

    Parameters
    ----------
    u, y : (N,) ndarray
        Input [input units] and output [mm].
    delay_steps : int
        Input delay d [samples].
    bias_from : int, optional
        Also fit a constant input bias from this sample on (see :func:`fit_output_error`); it
        enters the regression as one step, delayed like the input.
    na, nb : int
        Orders.

    Returns
    -------
    num : (nb + 1,) ndarray
        0, b_1 .. b_nb (powers of z^-1, the delay not included).
    den : (na + 1,) ndarray
        1, a_1 .. a_na (powers of z^-1).
    loss : float
        Residual sum of squares over the output's, on the rows every delay can use.
    """
    start = max(na, 15 + nb)        # the same rows for every candidate delay of estimate_delay
    rows = np.arange(start, y.size)
    columns = [-y[rows - i] for i in range(1, na + 1)] + [u[rows - delay_steps - j] for j in range(1, nb + 1)]
    if bias_from is not None:
        columns.append((rows - delay_steps - 1 >= bias_from).astype(float))
    regressors = np.column_stack(columns)
    theta, *_ = np.linalg.lstsq(regressors, y[rows], rcond=None)
    residual = y[rows] - regressors @ theta
    loss = float(residual @ residual / (y[rows] @ y[rows]))
    return np.r_[0.0, theta[na:na + nb]], np.r_[1.0, theta[:na]], loss


def estimate_delay(u: np.ndarray, y: np.ndarray, bias_from: int | None = None,
                   max_delay_steps: int = 15) -> tuple[int, np.ndarray]:
    """The input delay whose third-order ARX fit leaves the least residual (MATLAB ``delayest``).

    Parameters
    ----------
    u, y : (N,) ndarray
        Input [input units] and output [mm].
    bias_from : int, optional
        As :func:`arx_fit`.
    max_delay_steps : int
        Candidates are 0 .. max_delay_steps samples (at most 15).

    Returns
    -------
    delay_steps : int
    losses : (max_delay_steps + 1,) ndarray
        Normalised ARX loss of each candidate.
    """
    if not 0 <= max_delay_steps <= 15:
        raise ValueError(f'max_delay_steps must be in 0..15, got {max_delay_steps}')
    losses = np.array([arx_fit(u, y, d, bias_from)[2] for d in range(max_delay_steps + 1)])
    return int(np.argmin(losses)), losses


def d2c_zoh(num: np.ndarray, den: np.ndarray, sample_time_s: float) -> tuple[np.ndarray, np.ndarray]:
    """The continuous system whose zero-order-hold discretisation is ``num / den`` (MATLAB ``d2c``).

    Inverts ``expm([[A, B], [0, 0]] T) = [[A_d, B_d], [0, I]]`` with the matrix logarithm.

    Parameters
    ----------
    num, den : ndarray
        Discrete transfer function in powers of z^-1 (equal lengths), den[0] = 1.
    sample_time_s : float

    Returns
    -------
    num, den : ndarray
        Continuous numerator and monic denominator, highest power of s first.

    Raises
    ------
    IdentificationError
        When a discrete pole on the negative real axis leaves no real continuous equivalent.
    """
    a_d, b_d, c_d, d_d = scipy.signal.tf2ss(np.trim_zeros(num, 'f'), den)
    n, m = a_d.shape[0], b_d.shape[1]
    augmented = np.block([[a_d, b_d], [np.zeros((m, n)), np.eye(m)]])
    log = scipy.linalg.logm(augmented) / sample_time_s
    if np.iscomplexobj(log):
        if np.abs(log.imag).max() > 1e-6 * max(np.abs(log.real).max(), 1.0):
            raise IdentificationError('the ARX model has a pole on the negative real axis: '
                                      'no continuous equivalent')
        log = log.real
    num_c, den_c = scipy.signal.ss2tf(log[:n, :n], log[:n, n:], c_d, d_d)
    return num_c[0], den_c


def model_from_arx(num: np.ndarray, den: np.ndarray, delay_steps: int, sample_time_s: float) -> HduModel:
    """The third-order continuous model of a discrete ARX fit: ``d2c``, then the constant numerator.

    The ZOH of b0 / den(s) has a discrete numerator of degree two whose ``d2c`` is b0 exactly;
    an ARX fit to other data leaves small s and s^2 terms, and the constant term keeps the
    low-frequency (velocity) gain.
    """
    num_c, den_c = d2c_zoh(num, den, sample_time_s)
    return HduModel(float(num_c[-1]), tuple(float(a) for a in den_c), int(delay_steps), float(sample_time_s))


def stabilized(model: HduModel) -> HduModel:
    """``model`` with its unstable poles mirrored into the left half-plane, velocity gain kept.

    An ARX fit to a nonlinear plant can put the near-integrator pole slightly right of the
    origin; simulating that over a whole record grows without bound, and the output-error
    fit cannot start from it.
    """
    poles = model.poles()
    if np.all(poles.real < 0.0):
        return model
    mirrored = np.where(poles.real < 0.0, poles, -poles.conj())
    den = np.real(np.poly(mirrored)) * model.denominator[0]
    gain = model.numerator / model.denominator[2]
    return replace(model, numerator=float(gain * den[2]), denominator=tuple(float(a) for a in den))


# -- output error ------------------------------------------------------------------
def simulate(model: HduModel, u: np.ndarray) -> np.ndarray:
    """Output of ``model`` from rest for the input ``u`` held over each sample (ZOH).

    Parameters
    ----------
    model : HduModel
    u : (N,) ndarray
        Input [input units].

    Returns
    -------
    (N,) ndarray
        y(k) [mm]; y(0) = 0.
    """
    return _simulate_discrete(model, _zoh(model), u)


def _zoh(model: HduModel) -> tuple[np.ndarray, np.ndarray]:
    # The ZOH discretisation (numerator, denominator) of the model's rational part.
    num_d, den_d, _ = scipy.signal.cont2discrete(([model.numerator], list(model.denominator)),
                                                 model.sample_time_s, method='zoh')
    return num_d, den_d


def _simulate_discrete(model: HduModel, discrete: tuple[np.ndarray, np.ndarray], u: np.ndarray) -> np.ndarray:
    num_d, den_d = discrete
    delayed = np.r_[np.zeros(model.delay_steps), u[:u.size - model.delay_steps]]
    return scipy.signal.lfilter(np.ravel(num_d), den_d, delayed)


def _from_parameters(theta: np.ndarray, delay_steps: int, sample_time_s: float) -> HduModel:
    # theta = (b0, ln w_n, ln zeta, p) of b0 / ((s + p)(s^2 / w_n^2 + 2 zeta s / w_n + 1)): the pole
    # pair stays in the left half-plane whatever step the optimiser takes, and every parameter
    # moves the output on a scale of its own (the raw coefficients span eight decades).
    gain, natural_frequency, damping, slow = theta[0], math.exp(theta[1]), math.exp(theta[2]), theta[3]
    w2 = natural_frequency * natural_frequency
    denominator = (1.0 / w2, 2.0 * damping / natural_frequency + slow / w2,
                   1.0 + 2.0 * damping * slow / natural_frequency, slow)
    return HduModel(float(gain), tuple(float(a) for a in denominator), delay_steps, sample_time_s)


def simulate_with_bias(model: HduModel, u: np.ndarray, bias_from: int | None,
                       y: np.ndarray | None = None, bias: float | None = None) -> tuple[np.ndarray, float]:
    """Output of ``model`` for ``u`` plus a constant input bias from sample ``bias_from`` on.

    An asymmetric cylinder moves faster one way than the other, so zero-mean noise alone
    drives it on average, as a constant input would while the noise runs; the bias is that
    input. It enters linearly, so for a given model its best value is a projection.

    Parameters
    ----------
    model : HduModel
    u : (N,) ndarray
        Input [input units].
    bias_from : int or None
        First sample of the bias; None: no bias.
    y : (N,) ndarray, optional
        Measured output [mm] to fit the bias to, when ``bias`` is not given.
    bias : float, optional
        The bias [input units].

    Returns
    -------
    simulated : (N,) ndarray
        [mm]
    bias : float
        [input units]; 0 without ``bias_from``.
    """
    discrete = _zoh(model)              # once for both responses: the discretisation is most of the cost
    simulated = _simulate_discrete(model, discrete, u)
    if bias_from is None:
        return simulated, 0.0
    step_response = _simulate_discrete(model, discrete, (np.arange(u.size) >= bias_from).astype(float))
    if bias is None:
        energy = step_response @ step_response
        bias = float((y - simulated) @ step_response / energy) if energy > 0.0 else 0.0
    return simulated + bias * step_response, bias


def fit_output_error(u: np.ndarray, y: np.ndarray, initial: HduModel,
                     bias_from: int | None = None) -> tuple[HduModel, float, float]:
    """Refine ``initial`` by least squares on the simulated output (MATLAB ``oe`` / ``tfest``).

    Parameters
    ----------
    u, y : (N,) ndarray
        Input [input units] and measured output from rest [mm].
    initial : HduModel
        A stable starting point; its delay is kept.
    bias_from : int, optional
        Fit a constant input bias from this sample on (:func:`simulate_with_bias`).

    Returns
    -------
    model : HduModel
        The fit, with the pole pair's factor normalised to 1 at s = 0 (a3 = 1 / w_n^2).
    bias : float
        The input bias [input units]; 0 without ``bias_from``.
    cost : float
        Residual sum of squares over the output's.
    """
    c = initial.characteristics()
    w_n = c['natural_frequency_rad_s']
    theta0 = np.array([initial.numerator / (initial.denominator[0] * w_n * w_n), math.log(w_n),
                       math.log(c['damping_ratio']), -c['slow_pole_rad_s']])
    nyquist = math.pi / initial.sample_time_s
    bounds = ([-np.inf, math.log(1e-3 * nyquist), math.log(1e-3), -nyquist],
              [np.inf, math.log(10.0 * nyquist), math.log(1e3), nyquist])

    def model_of(theta: np.ndarray) -> HduModel:
        return _from_parameters(theta, initial.delay_steps, initial.sample_time_s)

    def residual(theta: np.ndarray) -> np.ndarray:
        return simulate_with_bias(model_of(theta), u, bias_from, y)[0] - y

    solution = scipy.optimize.least_squares(residual, np.clip(theta0, *bounds), bounds=bounds, x_scale='jac',
                                            ftol=1e-14, xtol=1e-14, gtol=1e-14, max_nfev=400)
    if not np.all(np.isfinite(solution.fun)):
        raise IdentificationError('the output-error fit diverged')
    model = model_of(solution.x)
    bias = simulate_with_bias(model, u, bias_from, y)[1]
    return model, bias, float(solution.fun @ solution.fun / (y @ y))


def simulate_in_loop(model: HduModel, record: ExperimentRecord, bias: float) -> np.ndarray:
    """The model in the experiment's own loop: u = noise - K_p y + bias, driven by the record's noise.

    A record of an integrating plant is compared in the loop that made it: open loop, a
    model's small velocity error (and an asymmetric cylinder's mean drift, which the bias
    only approximates) integrates over the whole record, while the experiment's feedback
    held the leg; in the loop both are held alike, and what remains is the dynamics.

    Returns
    -------
    (N,) ndarray
        y(k) of the model [mm] (from rest at the record's start).
    """
    num_d, den_d, _ = scipy.signal.cont2discrete(([model.numerator], list(model.denominator)),
                                                 model.sample_time_s, method='zoh')
    b = np.ravel(num_d) / den_d[0]
    a = np.asarray(den_d, dtype=float) / den_d[0]
    n, d, gain = record.excitation.size, model.delay_steps, record.position_gain_per_mm
    u = np.zeros(n + d)                       # u[k + d]: the input made at k; the d before the record are rest
    y = np.zeros(n)
    for k in range(n):
        # Difference equation a(q) y = b(q) u(k - d), the input fed back as the loop makes it.
        acc = sum(b[i] * u[k - i] for i in range(len(b)) if k - i >= 0)
        acc -= sum(a[i] * y[k - i] for i in range(1, len(a)) if k - i >= 0)
        y[k] = acc
        u[k + d] = record.excitation[k] - gain * y[k] + (bias if k >= record.onset else 0.0)
    return y


# -- scores ------------------------------------------------------------------------
def nrmse_fit_percent(measured: np.ndarray, simulated: np.ndarray) -> float:
    """MATLAB ``compare`` fit: 100 (1 - ||y - y_hat|| / ||y - mean(y)||) [%]."""
    return float(100.0 * (1.0 - np.linalg.norm(measured - simulated)
                          / np.linalg.norm(measured - measured.mean())))


def eq11_error_percent(measured: np.ndarray, simulated: np.ndarray) -> float:
    """Paper eq. 11: sum |y_hat - y| / sum |y| over the record [%] (the sample time cancels)."""
    return float(100.0 * np.abs(simulated - measured).sum() / np.abs(measured).sum())


@dataclass(frozen=True)
class IdentificationResult:
    """A model identified on one record and scored on another.

    Attributes
    ----------
    model : HduModel
        The output-error fit, normalised to eq. 10's a1 = 0.98.
    initial : HduModel
        The ARX initial guess after ``d2c`` (same normalisation).
    input_bias : float
        Constant input bias while the noise runs [input units] (:func:`simulate_with_bias`);
        0 for a linear plant.
    arx_delay_steps : int
        The delay ``estimate_delay`` chose [samples]; the model's may differ by one where
        the output-error fit is better there.
    delay_losses : (16,) ndarray
        ARX loss of each candidate delay 0..15.
    estimation_fit_percent, validation_fit_percent : float
        NRMSE fit of the model on the estimation and the validation record.
    validation_eq11_percent : float
        Eq. 11 error on the validation record.
    validation_simulated_mm : (N,) ndarray
        The model's output on the validation input, with the estimated bias [mm].
    estimation, validation : ExperimentRecord
    extension_gain_ratio : float
        Steady extension over retraction speed at one valve opening (:func:`extension_gain_ratio`).
    """

    model: HduModel
    initial: HduModel
    input_bias: float
    arx_delay_steps: int
    delay_losses: np.ndarray
    estimation_fit_percent: float
    validation_fit_percent: float
    validation_eq11_percent: float
    validation_simulated_mm: np.ndarray
    estimation: ExperimentRecord
    validation: ExperimentRecord
    extension_gain_ratio: float = 1.0


def identify(estimation: ExperimentRecord, validation: ExperimentRecord) -> IdentificationResult:
    """Delay, ARX initial guess, output-error model, and its validation.

    The ARX delay is the starting point; the output-error fit is also tried one sample on
    either side of it (the ZOH of a dead time that is not a whole number of samples, or a fast
    valve lag, can look like either) and the lowest output error is kept. The validation
    record is simulated with the model and the bias of the estimation record, in the experiment's own
    loop (:func:`simulate_in_loop`), and so is the estimation record for its fit.

    Parameters
    ----------
    estimation, validation : ExperimentRecord
        Records of the same leg and sample time, from different noise seeds.

    Returns
    -------
    IdentificationResult
    """
    u, y, onset, dt = estimation.valve_input, estimation.displacement_mm, estimation.onset, estimation.sample_time_s
    if not np.any(y) or not np.any(validation.displacement_mm):
        raise IdentificationError('the leg did not move: nothing to identify')
    arx_delay, losses = estimate_delay(u, y, onset)
    initial = stabilized(model_from_arx(*arx_fit(u, y, arx_delay, onset)[:2], arx_delay, dt))
    fits = [fit_output_error(u, y, replace(initial, delay_steps=d), onset)
            for d in range(max(arx_delay - 1, 0), arx_delay + 2)]
    model, bias, _ = min(fits, key=lambda fit: fit[2])
    a1 = EQ10.denominator[2]
    model = model.normalized(a1)
    estimated = simulate_in_loop(model, estimation, bias)
    simulated = simulate_in_loop(model, validation, bias)
    return IdentificationResult(
        model=model, initial=initial.normalized(a1), input_bias=bias, arx_delay_steps=arx_delay,
        delay_losses=losses, estimation_fit_percent=nrmse_fit_percent(y, estimated),
        validation_fit_percent=nrmse_fit_percent(validation.displacement_mm, simulated),
        validation_eq11_percent=eq11_error_percent(validation.displacement_mm, simulated),
        validation_simulated_mm=simulated, estimation=estimation, validation=validation)


def identify_plant(params: Mapping, leg: int = 0, duration_s: float = 20.0, amplitude: float = 2.0,
                   seed: int = 0, position_gain_per_mm: float = 0.02,
                   plant_factory: Callable[[], Plant] | None = None) -> IdentificationResult:
    """Identify leg ``leg`` of the plant of ``params`` (``plant.model``), as :func:`identify` does.

    The estimation record uses ``seed``, the validation record ``seed + 1``, each on a fresh
    plant from ``make_plant`` with the ship still and the platform at home.

    Parameters
    ----------
    params : mapping
        Validated flat parameters.
    leg : int
        Leg 0..5.
    duration_s, amplitude, position_gain_per_mm
        As :func:`run_experiment` [s, input units, input units per mm].
    seed : int
    plant_factory : callable, optional
        Makes each fresh plant (default: ``make_plant(params, (0, 0))``).
    """
    dt = params['timing.sample_time_s']
    fresh = plant_factory or (lambda: make_plant(params, (0.0, 0.0)))
    records = [run_experiment(fresh(), dt, leg, duration_s, amplitude, s, position_gain_per_mm)
               for s in (seed, seed + 1)]
    ratio = extension_gain_ratio(fresh(), dt, leg, position_gain_per_mm=position_gain_per_mm)
    return replace(identify(*records), extension_gain_ratio=ratio)


# -- every leg ---------------------------------------------------------------------
@dataclass(frozen=True)
class LegIdentification:
    """One leg's experiment: its model and delay, its direction gains and its valve band.

    Attributes
    ----------
    result : IdentificationResult
        The white-noise identification of the leg (:func:`identify_plant`).
    gains : DirectionGains
        Extension and retraction gain beyond the band (:func:`direction_gains`).
    band : OverlapEstimate
        Overlap and null offset (:func:`overlap_experiment`).
    """

    result: IdentificationResult
    gains: DirectionGains
    band: OverlapEstimate

    @property
    def leg(self) -> int:
        """Leg index 0..5."""
        return self.result.estimation.leg

    @property
    def delay_steps(self) -> int:
        """The identified delay [samples]."""
        return self.result.model.delay_steps


def identify_leg(params: Mapping, leg: int, duration_s: float = 20.0, amplitude: float = 2.0, seed: int = 0,
                 position_gain_per_mm: float = 0.02,
                 plant_factory: Callable[[], Plant] | None = None) -> LegIdentification:
    """Every number the controller takes per leg, each experiment on a fresh plant of ``params``.

    The white-noise records (:func:`identify_plant`, the same as a single-leg run) give the model and
    the delay; the delayed ramp (:func:`overlap_experiment`) the band; holds 0.3 and 0.6 input units
    beyond the band (:func:`direction_gains`) the two gains.
    Deterministic for a given ``seed``; ``plant_factory`` as :func:`identify_plant`.
    """
    dt = params['timing.sample_time_s']
    fresh = plant_factory or (lambda: make_plant(params, (0.0, 0.0)))
    result = identify_plant(params, leg, duration_s, amplitude, seed, position_gain_per_mm, fresh)
    band = overlap_experiment(fresh(), dt, leg, result.model.delay_steps,
                              position_gain_per_mm=position_gain_per_mm)
    beyond = FULL_OPENING_INPUT * (band.overlap + abs(band.null_offset))
    gains = direction_gains(fresh(), dt, leg, (beyond + 0.3, beyond + 0.6),
                            position_gain_per_mm=position_gain_per_mm)
    return LegIdentification(result, gains, band)


@dataclass(frozen=True)
class CommonModel:
    """The model every leg shares and each leg's corrections of it (``controller.model``, ``controller.legs``).

    Attributes
    ----------
    model : HduModel
        The reference leg's pole pair and slow pole, its mean direction gain K = b0 / a1 and the
        smallest delay of all legs.
    extension_gain_ratio : float
        The reference leg's r = extension / retraction gain.
    reference_leg : int
        Index 0..5 of the leg the model is taken from.
    extension_gain_scale, retraction_gain_scale : (n,) tuple of float
        Each leg's gain over the model's 2 r K / (1 + r) and 2 K / (1 + r) [-].
    extra_delay_steps : (n,) tuple of int
        Each leg's delay minus the model's [samples], >= 0.
    overlap : (n,) tuple of float
        Each leg's overlap, fraction of the full opening [-].
    """

    model: HduModel
    extension_gain_ratio: float
    reference_leg: int
    extension_gain_scale: tuple[float, ...]
    retraction_gain_scale: tuple[float, ...]
    extra_delay_steps: tuple[int, ...]
    overlap: tuple[float, ...]


def _significant(x: float, digits: int = 6) -> float:
    return float(f'{x:.{digits}g}')


def common_model(legs: list[LegIdentification]) -> CommonModel:
    """The common model of ``legs`` (in the order the controller numbers them) and each leg's corrections.

    The reference is the leg of median mean gain (the lower of the middle two of six): a leg that
    exists, so its pole pair and slow pole are one valve's and one cylinder's, not an average of
    poles no leg has, and one odd leg (a slow valve, a worn seal) does not move it. Its gain is the
    mean of its two direction gains beyond the band (what the command moves once the overlap is
    compensated; the white-noise fit of a leg with overlap sees the band as a lower gain), its ratio
    theirs, so its scales are 1. The delay is the smallest, so every extra delay is >= 0. The
    numbers are rounded as the parameter file carries them (six significant digits, the ratio to
    four decimals) and the scales are taken against the rounded model.
    """
    if not legs:
        raise ValueError('no legs to make a common model of')
    by_gain = sorted(legs, key=lambda leg: (leg.gains.mean_mm_s, leg.leg))
    reference = by_gain[(len(by_gain) - 1) // 2]
    fitted = reference.result.model
    a1 = fitted.denominator[2]
    model = HduModel(_significant(reference.gains.mean_mm_s * a1), tuple(_significant(a) for a in fitted.denominator),
                     min(leg.delay_steps for leg in legs), fitted.sample_time_s)
    ratio = round(reference.gains.ratio, 4)
    gain = model.numerator / model.denominator[2]
    extend, retract = 2.0 * ratio * gain / (1.0 + ratio), 2.0 * gain / (1.0 + ratio)
    return CommonModel(model, ratio, reference.leg,
                       tuple(round(leg.gains.extension_mm_s / extend, 4) for leg in legs),
                       tuple(round(leg.gains.retraction_mm_s / retract, 4) for leg in legs),
                       tuple(leg.delay_steps - model.delay_steps for leg in legs),
                       tuple(round(min(max(leg.band.overlap, 0.0), 0.2), 5) for leg in legs))


# -- the six legs at once: the loop's margin on the coupled platform ----------------
#: Gain margin the MPC must keep on every mode of the platform beyond the model's pole pair: the loop gain
#: |T| rho(G) there at most 1 / LOOP_GAIN_MARGIN (6 dB). A mode the third-order model does not carry (a tall,
#: heavy payload rocking on the legs' oil columns) is lightly and amplitude-dependently damped, so its
#: white-noise peak understates it; the classical 6 dB leaves room for that.
LOOP_GAIN_MARGIN = 2.0

#: du_weight candidates: the configured weight times these, the first that keeps the margin.
WEIGHT_LADDER = (1.0, 2.0, 4.0, 8.0, 16.0, 32.0)

_FRF_SEGMENT = 512      # Welch segment of the six-leg frequency response [samples] (0.2 Hz at 10 ms)


@dataclass(frozen=True)
class AllLegsRecord:
    """Six legs driven at once by independent seeded white noise (:func:`all_legs_experiment`).

    Attributes
    ----------
    excitation, applied : (N, 6) ndarray
        The noise and the commands the valves got (noise plus the weak position feedback) [input units].
    displacement_mm : (N, 6) ndarray
        y(k), measured before u(k) is applied [mm].
    sample_time_s : float
    seed : int
    """

    excitation: np.ndarray
    applied: np.ndarray
    displacement_mm: np.ndarray
    sample_time_s: float
    seed: int


def all_legs_experiment(plant: Plant, sample_time_s: float, duration_s: float = 40.0, amplitude: float = 2.0,
                        seed: int = 0, position_gain_per_mm: float = 0.02, settle_s: float = 2.0) -> AllLegsRecord:
    """Every leg of ``plant`` (ship still) gets its own white noise, the six at once, under the weak
    position feedback of :func:`run_experiment`: the platform moves in all its modes together, as it
    does under the controller, so the record carries the legs' coupling through the upper plate and
    its load (which a one-leg experiment, the other legs soft, sees only on its diagonal).

    The noise of leg i is column i of ``default_rng(seed).uniform(-amplitude, amplitude, (N, 6))``.
    """
    n_settle, n = int(round(settle_s / sample_time_s)), int(round(duration_s / sample_time_s))
    excitation = np.random.default_rng(seed).uniform(-amplitude, amplitude, (n, 6))
    start = np.array(plant.lengths_m, dtype=float)
    lengths = start.copy()
    applied, displacement = np.empty((n, 6)), np.empty((n, 6))
    for k in range(n_settle + n):
        if not np.all(np.isfinite(lengths)):
            raise IdentificationError(f'the plant reported leg lengths {lengths} at sample {k}')
        y = (lengths - start) * MM_PER_M
        u = -position_gain_per_mm * y
        if k >= n_settle:
            u = u + excitation[k - n_settle]
            applied[k - n_settle], displacement[k - n_settle] = u, y
        lengths = plant.step(u, (0.0, 0.0))
    return AllLegsRecord(excitation, applied, displacement - displacement[0], float(sample_time_s), int(seed))


def frequency_response_matrix(record: AllLegsRecord,
                              segment: int = _FRF_SEGMENT) -> tuple[np.ndarray, np.ndarray]:
    """The 6 x 6 frequency response G from the commands to the legs, y = G u (u(k) -> y(k)).

    Welch averages (Hann window, half overlap) of the cross spectra with the excitation r, which the
    position feedback does not correlate with anything: G = S_yr S_ur^-1 (the indirect closed-loop
    estimate; the feedback's own correlation of u with y drops out).

    Returns
    -------
    frequencies_hz : (F,) ndarray
        0 < f <= Nyquist [Hz].
    G : (F, 6, 6) complex ndarray
        [mm per input unit].
    """
    window = np.hanning(segment)[:, None]
    s_yr = s_ur = 0.0
    for first in range(0, record.excitation.shape[0] - segment + 1, segment // 2):
        part = slice(first, first + segment)
        r = np.fft.rfft(window * record.excitation[part], axis=0).conj()
        s_yr = s_yr + np.einsum('fi,fj->fij', np.fft.rfft(window * record.displacement_mm[part], axis=0), r)
        s_ur = s_ur + np.einsum('fi,fj->fij', np.fft.rfft(window * record.applied[part], axis=0), r)
    frequencies = np.fft.rfftfreq(segment, record.sample_time_s)
    return frequencies[1:], (s_yr @ np.linalg.inv(s_ur))[1:]


@dataclass(frozen=True)
class LoopCheck:
    """The MPC's gain margin on the measured platform, and the du_weight that keeps it.

    Attributes
    ----------
    du_weight : float
        The first of ``WEIGHT_LADDER`` times the configured weight whose loop gain is within the margin
        (the last one tried if none is).
    loop_gain : float
        max |T| rho(G) beyond ``from_hz`` at that weight [-].
    configured_loop_gain : float
        The same at the configured weight [-].
    peak_hz : float
        Where the configured weight's loop gain peaks [Hz].
    from_hz : float
        The band's lower edge: the model's pole pair w_n / 2 pi [Hz].
    """

    du_weight: float
    loop_gain: float
    configured_loop_gain: float
    peak_hz: float
    from_hz: float


def loop_check(params: Mapping, model: HduModel, record: AllLegsRecord) -> LoopCheck:
    """Choose ``controller.du_weight`` for ``model`` (the common model) from the six-leg record.

    The measured G (:func:`frequency_response_matrix`) closed by the MPC's feedback T on every leg
    (:meth:`mpmpc_controller.mpc.DelayAwareMpc.feedback_response`; the direction scaling's mean gain is
    1) returns -T G, whose eigenvalues are T times G's: the loop gain of the platform's worst mode is
    |T| rho(G). Beyond the model's pole pair nothing is designed in, so there it must keep
    ``LOOP_GAIN_MARGIN``; the weight on the input increments is raised until it does (it lowers T's
    gain at high frequency, and barely moves the tracking band).
    """
    from mpmpc_common.linear_hdu import discretize
    from mpmpc_controller.mpc import DelayAwareMpc
    frequencies, g = frequency_response_matrix(record)
    rho = np.abs(np.linalg.eigvals(g)).max(axis=1)
    from_hz = model.characteristics()['natural_frequency_rad_s'] / (2.0 * math.pi)
    band = frequencies >= from_hz
    discrete = discretize([model.numerator], list(model.denominator), model.sample_time_s, model.delay_steps)
    configured = float(params['controller.du_weight'])
    gains = []
    for factor in WEIGHT_LADDER:
        mpc = DelayAwareMpc(discrete, params['controller.prediction_horizon'], params['controller.control_horizon'],
                            configured * factor, params['controller.observer_poles'], np.inf, n_legs=1)
        loop = np.abs(mpc.feedback_response(frequencies[band])) * rho[band]
        gains.append((configured * factor, float(loop.max()), float(frequencies[band][np.argmax(loop)])))
        if loop.max() <= 1.0 / LOOP_GAIN_MARGIN:
            break
    weight, gain, _ = gains[-1]
    return LoopCheck(_significant(weight), gain, gains[0][1], gains[0][2], float(from_hz))
