"""Roll and pitch RAOs from a table (``ship.rao_file``), e.g. from a BEM solver such as capytaine or AQWA.

The file is CSV with the header ``COLUMNS``, one row per (heading, wave
frequency): the amplitude of roll and pitch per metre of wave amplitude
[deg/m] and their phase [deg], the lead of the motion over the wave elevation
at the ship's origin (``angle(t) = amp a cos(omega_e t + phi + phase)``, the
convention of ``ShipMotion``). Every heading has the same frequencies, in
increasing order; the headings run from 0 (following sea) to 180 (head sea)
and a heading beyond 180 is the mirror image (``360 - heading``: a hull
symmetric port to starboard rolls the other way, pitches the same). ``#``
lines are comments. Between the table's points amplitude and phase are
interpolated linearly, first in frequency, then in heading.
"""
from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

COLUMNS = ('omega_rad_s', 'heading_deg', 'roll_deg_per_m', 'roll_phase_deg', 'pitch_deg_per_m', 'pitch_phase_deg')
# A table of 36 headings x 200 frequencies has 7200 rows; far more is not an RAO table.
MAX_ROWS = 1_000_000


class RaoTableError(ValueError):
    """An RAO file that cannot be used; the message is one line naming the file and the problem."""


def _wrap(phase: np.ndarray) -> np.ndarray:
    return (phase + np.pi) % (2.0 * np.pi) - np.pi


class RaoTable:
    """Complex roll and pitch RAOs on a grid of headings x wave frequencies.

    Parameters
    ----------
    omega : (nw,) wave frequencies [rad/s], increasing
    headings_deg : (nh,) headings [deg], increasing from 0 to 180
    roll, pitch : (nh, nw) complex RAOs [rad/m]
    """

    def __init__(self, omega: np.ndarray, headings_deg: np.ndarray, roll: np.ndarray, pitch: np.ndarray,
                 source: str = 'table'):
        self.omega = np.asarray(omega, dtype=float)
        self.headings_deg = np.asarray(headings_deg, dtype=float)
        self.roll = np.asarray(roll, dtype=complex)
        self.pitch = np.asarray(pitch, dtype=complex)
        self.source = source
        # Amplitude and phase unwrapped along frequency: what is interpolated.
        self._polar = [(np.abs(r), np.unwrap(np.angle(r), axis=1)) for r in (self.roll, self.pitch)]

    @classmethod
    def from_csv(cls, path: str | Path) -> 'RaoTable':
        """Read and check a table; raises RaoTableError (missing or wrong columns, a value that is not a
        finite number, frequencies not increasing, headings missing or not the same frequencies at each)."""
        name = f'ship.rao_file {path}'
        try:
            with open(path, newline='') as f:
                lines = [line for line in f if line.strip() and not line.lstrip().startswith('#')]
        except (OSError, UnicodeDecodeError) as exc:
            raise RaoTableError(f'{name}: cannot read: {exc}') from None
        if len(lines) > MAX_ROWS:
            raise RaoTableError(f'{name}: {len(lines)} rows; allowed: at most {MAX_ROWS}')
        reader = csv.reader(lines)
        header = [h.strip() for h in next(reader, [])]
        if header != list(COLUMNS):
            raise RaoTableError(f'{name}: columns {",".join(header)[:80] or "(none)"}; expected {",".join(COLUMNS)}')
        by_heading: dict[float, list[list[float]]] = {}
        for number, cells in enumerate(reader, start=1):
            try:
                values = [float(c) for c in cells]
            except ValueError:
                values = []
            if len(values) != len(COLUMNS) or not all(math.isfinite(v) for v in values):
                raise RaoTableError(f'{name}: data row {number} is not {len(COLUMNS)} finite numbers: '
                                    f'{",".join(cells)[:80]}')
            if values[0] <= 0.0 or values[2] < 0.0 or values[4] < 0.0:
                raise RaoTableError(f'{name}: data row {number}: frequency must be > 0 and amplitudes >= 0')
            rows = by_heading.setdefault(values[1], [])
            if rows and values[0] <= rows[-1][0]:
                raise RaoTableError(f'{name}: data row {number}: frequencies at heading {values[1]:g} deg are not '
                                    f'increasing ({values[0]:g} after {rows[-1][0]:g} rad/s)')
            rows.append(values)
        headings = sorted(by_heading)
        if not headings or headings[0] != 0.0 or headings[-1] != 180.0:
            listed = ', '.join(f'{h:g}' for h in headings) or 'none'
            raise RaoTableError(f'{name}: headings {listed} deg; the table must run from 0 to 180 deg')
        omega = np.array([r[0] for r in by_heading[headings[0]]])
        for h in headings:
            other = np.array([r[0] for r in by_heading[h]])
            if other.shape != omega.shape or not np.array_equal(other, omega):
                raise RaoTableError(f'{name}: heading {h:g} deg has other frequencies than heading 0 deg; every '
                                    'heading needs the same ones')
        if omega.size < 2:
            raise RaoTableError(f'{name}: needs at least two frequencies')
        data = np.array([by_heading[h] for h in headings])       # (nh, nw, 6)
        roll = np.radians(data[..., 2]) * np.exp(1j * np.radians(data[..., 3]))
        pitch = np.radians(data[..., 4]) * np.exp(1j * np.radians(data[..., 5]))
        return cls(omega, np.array(headings), roll, pitch, source=str(path))

    def write_csv(self, path: str | Path, comment: str = '') -> None:
        """Write the table in the format ``from_csv`` reads."""
        with open(path, 'w', newline='') as f:
            for line in comment.splitlines():
                f.write(f'# {line}\n')
            writer = csv.writer(f)
            writer.writerow(COLUMNS)
            for i, h in enumerate(self.headings_deg):
                for j, w in enumerate(self.omega):
                    r, p = self.roll[i, j], self.pitch[i, j]
                    writer.writerow([repr(float(w)), repr(float(h)), repr(math.degrees(abs(r))),
                                     repr(math.degrees(np.angle(r))), repr(math.degrees(abs(p))),
                                     repr(math.degrees(np.angle(p)))])

    def check_band(self, omega_min: float, omega_max: float) -> None:
        """Refuse a sea band the table does not cover (no extrapolation); raises RaoTableError."""
        if omega_min < self.omega[0] or omega_max > self.omega[-1]:
            raise RaoTableError(f'ship.rao_file {self.source}: frequencies {self.omega[0]:g} to {self.omega[-1]:g} '
                                f'rad/s do not cover the sea band sea.omega_min_rad_s = {omega_min:g} to '
                                f'sea.omega_max_rad_s = {omega_max:g} rad/s')

    def response(self, omega: np.ndarray | float, heading_rad: float) -> tuple[np.ndarray, np.ndarray]:
        """Complex roll and pitch RAOs [rad/m] at wave frequencies ``omega`` [rad/s] and one heading [rad]."""
        w = np.asarray(omega, dtype=float)
        heading = math.degrees(heading_rad) % 360.0
        mirrored = heading > 180.0
        if mirrored:
            heading = 360.0 - heading
        k = int(np.clip(np.searchsorted(self.headings_deg, heading, side='right') - 1, 0,
                        self.headings_deg.size - 2))
        h0, h1 = self.headings_deg[k], self.headings_deg[k + 1]
        s = (heading - h0) / (h1 - h0)
        out = []
        for amp, phase in self._polar:
            a0, a1 = (np.interp(w, self.omega, amp[i]) for i in (k, k + 1))
            p0, p1 = (np.interp(w, self.omega, phase[i]) for i in (k, k + 1))
            out.append(((1 - s) * a0 + s * a1) * np.exp(1j * (p0 + s * _wrap(p1 - p0))))
        roll, pitch = out
        return (-roll if mirrored else roll), pitch


def parametric_table(roll_rao, pitch_rao, omega: np.ndarray, headings_deg: np.ndarray) -> RaoTable:
    """Tabulate second-order RAOs (``ship_response.SecondOrderRao``) at zero speed, with the heading factors of
    ``ShipMotion`` (``|sin|`` for roll, ``|cos|`` for pitch)."""
    chi = np.radians(np.asarray(headings_deg, dtype=float))[:, None]
    w = np.asarray(omega, dtype=float)[None, :]
    return RaoTable(omega, headings_deg, roll_rao.response(w, w, np.abs(np.sin(chi))),
                    pitch_rao.response(w, w, np.abs(np.cos(chi))), source='parametric')
