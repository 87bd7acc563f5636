"""Roll and pitch of a ship in an irregular sea (paper section II.A).

The sea is a superposition of harmonics drawn from the ITTC spectrum over a
finite band; each harmonic moves the ship through the roll and pitch RAOs at
its encounter frequency. Roll and pitch share the harmonics' phases, so they
are two responses to one sea.
"""
from __future__ import annotations

import math
from typing import Mapping

import numpy as np
from scipy import integrate

from mpmpc_ship_sim.rao_table import RaoTable
from mpmpc_ship_sim.ship_response import SecondOrderRao
from mpmpc_ship_sim.wave_spectrum import encounter_frequency, ittc_spectrum

# Elements of the (samples x harmonics) phase matrix evaluated at once by the
# vectorised series; bounds memory for long records.
_SERIES_BLOCK_ELEMENTS = 1 << 18


def ship_rngs(seed: int) -> tuple[np.random.Generator, np.random.Generator]:
    """Independent generators for the sea and for the IMU noise.

    Parameters
    ----------
    seed : int
        Run seed; the same seed reproduces the run, another gives another sea.

    Returns
    -------
    (numpy.random.Generator, numpy.random.Generator)
        ``(phases_rng, imu_rng)`` spawned from ``SeedSequence(seed)``.
    """
    sea, imu = np.random.SeedSequence(seed).spawn(2)
    return np.random.default_rng(sea), np.random.default_rng(imu)


class ShipMotion:
    """Random-phase realisation of roll and pitch.

    Harmonic ``i`` has wave frequency ``omega_i``, drawn uniformly inside the
    ``i``-th of ``n_harmonics`` equal bins of ``[omega_min, omega_max]`` (a
    jittered grid, so the record does not repeat with period ``2 pi / d_omega``),
    amplitude ``a_i = sqrt(2 S(omega_i) d_omega)`` and a uniform random phase
    ``phi_i``. With ``R`` a complex RAO and ``omega_e`` the encounter frequency::

        angle(t) = sum_i |R(omega_i)| a_i cos(omega_e,i t + phi_i + arg R(omega_i))
        eta(t)   = sum_i a_i cos(omega_e,i t + phi_i)

    Parameters
    ----------
    hs_m : float
        Significant wave height [m].
    mean_period_s : float
        ITTC mean wave period T1 [s].
    heading_rad : float
        Wave heading relative to the bow [rad], pi = head sea.
    speed_mps : float
        Ship forward speed [m/s].
    roll_rao, pitch_rao : SecondOrderRao
        Roll and pitch responses; their heading factors are ``|sin chi|`` and
        ``|cos chi|``.
    n_harmonics : int
        Number of harmonics (>= 1).
    omega_min, omega_max : float
        Band of wave frequencies [rad/s], ``0 < omega_min < omega_max``.
    rng : numpy.random.Generator
        Source of the frequency jitter and the phases (e.g. ``ship_rngs(seed)[0]``).
    rao_table : RaoTable, optional
        Tabulated roll and pitch RAOs at the ship's speed, by wave frequency
        and heading; when given, they replace ``roll_rao`` and ``pitch_rao``.
        The harmonics still oscillate at their encounter frequencies.

    Attributes
    ----------
    omega : numpy.ndarray, shape (n_harmonics,)
        Wave frequencies [rad/s].
    omega_e : numpy.ndarray, shape (n_harmonics,)
        Encounter frequencies [rad/s].
    amplitude : numpy.ndarray, shape (n_harmonics,)
        Wave amplitudes [m].
    """

    def __init__(self, hs_m: float, mean_period_s: float, heading_rad: float, speed_mps: float,
                 roll_rao: SecondOrderRao, pitch_rao: SecondOrderRao, n_harmonics: int,
                 omega_min: float, omega_max: float, rng: np.random.Generator, rao_table: RaoTable | None = None):
        if n_harmonics < 1:
            raise ValueError(f'n_harmonics must be >= 1, got {n_harmonics}')
        if not 0.0 < omega_min < omega_max:
            raise ValueError(f'need 0 < omega_min < omega_max, got {omega_min}, {omega_max}')
        self._hs_m = float(hs_m)
        self._mean_period_s = float(mean_period_s)
        self._speed_mps = float(speed_mps)
        self._heading_rad = float(heading_rad)
        self._raos = ((roll_rao, abs(math.sin(heading_rad))), (pitch_rao, abs(math.cos(heading_rad))))
        if rao_table is not None:
            rao_table.check_band(omega_min, omega_max)
        self._table = rao_table
        self._band = (float(omega_min), float(omega_max))

        d_omega = (omega_max - omega_min) / n_harmonics
        self.omega = omega_min + d_omega * (np.arange(n_harmonics) + rng.random(n_harmonics))
        phase = 2.0 * math.pi * rng.random(n_harmonics)
        self.omega_e = encounter_frequency(self.omega, speed_mps, heading_rad)
        self.amplitude = np.sqrt(2.0 * ittc_spectrum(self.omega, hs_m, mean_period_s) * d_omega)
        self._eta_phase = phase

        # Roll and pitch as one cosine vector [roll harmonics, pitch harmonics]
        # times a block-diagonal (2n, 2) matrix of amplitudes: one cos and one
        # small matmul per sample.
        responses = self._responses(self.omega)
        self._freq = np.concatenate((self.omega_e, self.omega_e))
        self._phase = np.concatenate([phase + np.angle(r) for r in responses])
        self._coef = np.zeros((2 * n_harmonics, 2))
        self._coef[:n_harmonics, 0] = self.amplitude * np.abs(responses[0])
        self._coef[n_harmonics:, 1] = self.amplitude * np.abs(responses[1])

    @classmethod
    def from_params(cls, params: Mapping, rng: np.random.Generator) -> 'ShipMotion':
        """Build from the flat parameters ``sea.*`` and ``ship.*`` (see defaults.yaml); a non-empty
        ``ship.rao_file`` is read (RaoTableError if it cannot be used) and replaces the parametric RAOs."""
        table = RaoTable.from_csv(params['ship.rao_file']) if params['ship.rao_file'] else None
        return cls(hs_m=params['sea.hs_m'], mean_period_s=params['sea.mean_period_s'],
                   heading_rad=math.radians(params['sea.heading_deg']), speed_mps=params['ship.speed_mps'],
                   roll_rao=SecondOrderRao.from_params(params, 'roll'),
                   pitch_rao=SecondOrderRao.from_params(params, 'pitch'),
                   n_harmonics=int(params['sea.n_harmonics']), omega_min=params['sea.omega_min_rad_s'],
                   omega_max=params['sea.omega_max_rad_s'], rng=rng, rao_table=table)

    def _responses(self, omega: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """Complex roll and pitch RAOs [rad/m] at wave frequencies ``omega`` for this heading and speed."""
        if self._table is not None:
            return self._table.response(omega, self._heading_rad)
        omega_e = encounter_frequency(omega, self._speed_mps, self._heading_rad)
        roll, pitch = (rao.response(omega, omega_e, factor) for rao, factor in self._raos)
        return roll, pitch

    def attitude(self, t: float) -> tuple[float, float]:
        """Roll and pitch at one instant.

        Parameters
        ----------
        t : float
            Time [s].

        Returns
        -------
        (float, float)
            ``(roll, pitch)`` [rad].
        """
        roll, pitch = np.dot(np.cos(self._freq * t + self._phase), self._coef).tolist()
        return roll, pitch

    def harmonics(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The harmonics of roll and pitch: ``angle_c(t) = sum_i amplitudes[i, c] cos(omega_e[i] t + phases[i, c])``.

        Returns
        -------
        omega_e : numpy.ndarray, shape (n,)
            Encounter frequencies [rad/s].
        phases : numpy.ndarray, shape (n, 2)
            Phases of roll and pitch [rad].
        amplitudes : numpy.ndarray, shape (n, 2)
            Amplitudes of roll and pitch [rad].
        """
        n = self.omega_e.size
        phases = np.stack((self._phase[:n], self._phase[n:]), axis=1)
        amplitudes = np.stack((self._coef[:n, 0], self._coef[n:, 1]), axis=1)
        return self.omega_e.copy(), phases, amplitudes

    def attitude_series(self, t: np.ndarray) -> np.ndarray:
        """Roll and pitch at many instants; the same numbers as :meth:`attitude`.

        Parameters
        ----------
        t : numpy.ndarray, shape (N,)
            Times [s].

        Returns
        -------
        numpy.ndarray, shape (N, 2)
            Columns roll, pitch [rad].
        """
        return self._harmonic_sum(t, self._freq, self._phase, self._coef)

    def wave_elevation(self, t: np.ndarray) -> np.ndarray:
        """Wave elevation met by the ship, ``sum_i a_i cos(omega_e,i t + phi_i)``.

        Parameters
        ----------
        t : numpy.ndarray, shape (N,)
            Times [s].

        Returns
        -------
        numpy.ndarray, shape (N,)
            Elevation [m].
        """
        return self._harmonic_sum(t, self.omega_e, self._eta_phase, self.amplitude[:, None])[:, 0]

    @staticmethod
    def _harmonic_sum(t: np.ndarray, freq: np.ndarray, phase: np.ndarray, coef: np.ndarray) -> np.ndarray:
        """``cos(t freq + phase) @ coef`` row by row, in blocks of samples."""
        t = np.asarray(t, dtype=float).reshape(-1)
        out = np.empty((t.size, coef.shape[1]))
        block = max(1, _SERIES_BLOCK_ELEMENTS // freq.size)
        for start in range(0, t.size, block):
            tb = t[start:start + block]
            out[start:start + tb.size] = np.cos(np.multiply.outer(tb, freq) + phase) @ coef
        return out

    def analytic_rms(self) -> tuple[float, float]:
        """Expected rms of roll and pitch from the spectrum over the band.

        ``sqrt(integral over [omega_min, omega_max] of |R(omega)|^2 S(omega) d omega)``,
        which is also the expectation of the realisation's variance over the
        frequency jitter.

        Returns
        -------
        (float, float)
            ``(roll_rms, pitch_rms)`` [rad].
        """
        rms = []
        for dof in (0, 1):
            def density(w: float, dof=dof) -> float:
                return float(abs(self._responses(w)[dof]) ** 2 * ittc_spectrum(w, self._hs_m, self._mean_period_s))
            variance, _ = integrate.quad(density, *self._band, limit=200, epsabs=0.0, epsrel=1e-10)
            rms.append(math.sqrt(variance))
        return rms[0], rms[1]
