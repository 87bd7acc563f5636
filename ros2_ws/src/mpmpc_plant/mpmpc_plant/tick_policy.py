"""When the plant steps and on what (no rclpy; stamps and times in ns).

Lockstep (:class:`LockstepPairing`): the command of sample k advances the plant to k+1 once the
ship pose of k is in too, whichever comes first; the platform pose of a stamp is published once
both its leg state and its ship pose are known (they come from different processes, in either
order). Real time (:class:`TickPolicy`): a wall-clock tick ``plant.tick_lead_s`` before each
sample applies the latest command, or zero (the legs hold) once commands have been silent for
``plant.command_timeout_s``. The tick before sample k+1 is due to apply command k; one that applies
a command stamped a sample or more before it counts in ``late_ticks``. A command is due at the tick
that applies it (:func:`mpmpc_common.input_checks.command_deadline_ns`); one that comes later is a
missed deadline.
"""
from __future__ import annotations

from collections import deque

import numpy as np

from mpmpc_common.input_checks import is_stale
from mpmpc_plant.hydraulic_plant import quadratic_extrapolation

Attitude = tuple[float, float]          # roll, pitch [rad]


class LockstepPairing:
    """Lockstep: pairs commands, ship poses and leg states by stamp.

    Parameters
    ----------
    sample_ns : int
        Sample period [ns].
    first_stamp_ns : int
        Stamp of the first leg state (the plant starts at rest on the first ship pose).
    """

    def __init__(self, sample_ns: int, first_stamp_ns: int):
        self.sample_ns = sample_ns
        self.stamp_ns = first_stamp_ns                          # of the present leg state
        self.ship_attitude: dict[int, Attitude] = {}            # stamp -> base roll, pitch
        self.leg_lengths: dict[int, np.ndarray] = {}            # stamp -> lengths [m]
        self.pending_command: np.ndarray | None = None          # the command of stamp_ns

    def add_ship_attitude(self, stamp_ns: int, attitude: Attitude) -> None:
        self.ship_attitude[stamp_ns] = attitude

    def add_command(self, valve: np.ndarray) -> None:
        """The command of the present leg state's sample (the gate has checked its stamp)."""
        self.pending_command = valve

    def next_step(self) -> tuple[np.ndarray, Attitude, int] | None:
        """Command k and the ship pose of k, and the stamp k+1 they step to; None until both are in.

        Taken once: the plant is at k+1 from here on."""
        attitude = self.ship_attitude.get(self.stamp_ns)
        if self.pending_command is None or attitude is None:
            return None
        valve, self.pending_command = self.pending_command, None
        done = self.stamp_ns
        for old in [s for s in self.ship_attitude if s <= done]:
            del self.ship_attitude[old]
        self.stamp_ns = done + self.sample_ns
        return valve, attitude, self.stamp_ns

    def add_leg_lengths(self, stamp_ns: int, lengths: np.ndarray) -> None:
        self.leg_lengths[stamp_ns] = lengths

    def platform_due(self, stamp_ns: int) -> tuple[np.ndarray, Attitude] | None:
        """Leg lengths and ship attitude of ``stamp_ns`` once both are in (taken once), else None.

        The ship pose of the stamp is kept for the step from it (:meth:`next_step` drops it).
        """
        if stamp_ns not in self.leg_lengths or stamp_ns not in self.ship_attitude:
            return None
        due = self.leg_lengths[stamp_ns], self.ship_attitude[stamp_ns]
        for old in [s for s in self.leg_lengths if s <= stamp_ns]:
            del self.leg_lengths[old]
        for old in [s for s in self.ship_attitude if s < stamp_ns]:
            del self.ship_attitude[old]
        return due


# Real time: the commands and ship attitudes a tick chooses from (they come within a sample or two).
_KEPT = 8
# Real time: the most samples a tick extrapolates the ship's attitude over when its poses are silent, then
# holds (the quadratic through the last three is ~3e-4 rad off after 0.5 s of a 1.5 deg, 0.84 rad/s roll).
EXTRAPOLATED_MAX = 50


class TickPolicy:
    """Real time: the command each tick applies, and the timing of the commands that come.

    Parameters
    ----------
    sample_ns, tick_lead_ns, command_timeout_ns : int
        Sample period, how long before each sample the plant ticks, and the silence after which
        the valves close [ns].
    """

    def __init__(self, sample_ns: int, tick_lead_ns: int, command_timeout_ns: int):
        self.sample_ns, self.tick_lead_ns, self.command_timeout_ns = sample_ns, tick_lead_ns, command_timeout_ns
        self.command = np.zeros(6)
        self.command_arrival_ns: int | None = None
        self.command_stamp_ns = 0
        self.commands: deque[tuple[int, int, np.ndarray]] = deque(maxlen=_KEPT)   # (stamp, arrival, valve)
        self.ship_attitude: Attitude = (0.0, 0.0)                # the latest
        self.ship_attitudes: deque[tuple[int, Attitude]] = deque(maxlen=_KEPT)    # (stamp, attitude)
        self.tick_attitude: Attitude = (0.0, 0.0)                # the one the last tick stepped on
        self.new_ship_attitude: Attitude | None = None           # came since the last tick
        self.holds = self.late_ticks = self.deadline_misses = 0
        self.latency_ns: deque[int] = deque(maxlen=1000)
        self.arrivals: list[tuple[int, int]] = []     # (stamp, latency) [ns] since the last report

    @property
    def commanded(self) -> bool:
        """Whether any command has been taken."""
        return self.command_arrival_ns is not None

    def command_came(self, stamp_ns: int, now_ns: int, stale: bool) -> None:
        """An authentic command came (``stale``: the gate found it after its tick): its latency, and
        whether it missed its deadline."""
        self.latency_ns.append(now_ns - stamp_ns)
        self.arrivals.append((stamp_ns, now_ns - stamp_ns))
        self.deadline_misses += stale or is_stale(stamp_ns, now_ns, self.sample_ns, self.tick_lead_ns)

    def take(self, valve: np.ndarray, stamp_ns: int, now_ns: int) -> None:
        """An accepted command of sample ``stamp_ns``, come at ``now_ns``."""
        self.command, self.command_arrival_ns, self.command_stamp_ns = valve, now_ns, stamp_ns
        self.commands.append((stamp_ns, now_ns, valve))

    def add_ship_attitude(self, attitude: Attitude, stamp_ns: int) -> None:
        """The (slew-limited) ship attitude of sample ``stamp_ns``."""
        self.ship_attitude = self.new_ship_attitude = attitude
        self.ship_attitudes.append((stamp_ns, attitude))

    def scheduled_ns(self, now_ns: int) -> int:
        """The time a tick running at ``now_ns`` was due: the last ``tick_lead_ns`` before a sample."""
        return now_ns - (now_ns + self.tick_lead_ns) % self.sample_ns

    def take_new_ship_attitude(self) -> Attitude | None:
        """The ship attitude that came since the last call, if one did (the platform pose needs one)."""
        attitude, self.new_ship_attitude = self.new_ship_attitude, None
        return attitude

    def tick(self, now_ns: int) -> tuple[np.ndarray, bool]:
        """The valve command the tick running at ``now_ns`` applies, and whether it holds (commands silent).

        The tick due at t (``scheduled_ns``) steps the plant from sample k to k+1 on command k and
        ship pose k, as the offline simulator does, however late its callback runs: the newest
        command of sample k or before that was in by t (an older one makes the tick late), and the
        ship attitude of sample k (``tick_attitude``, :meth:`attitude_at`), also on a tick that holds.
        """
        due = self.scheduled_ns(now_ns)
        sample = due + self.tick_lead_ns - self.sample_ns
        self.tick_attitude = self.attitude_at(sample)       # the ship moves on while the commands are silent
        if self.command_arrival_ns is None or now_ns - self.command_arrival_ns > self.command_timeout_ns:
            self.holds += 1
            return np.zeros(6), True
        valve, stamp = self.command, self.command_stamp_ns
        for stamp_ns, arrival_ns, command in reversed(self.commands):
            if stamp_ns <= sample and arrival_ns <= due:
                valve, stamp = command, stamp_ns
                break
        # The tick before sample k+1 is due to apply command k, stamped less than a sample before it.
        self.late_ticks += int(due - stamp >= self.sample_ns)
        return valve, False

    def attitude_at(self, sample_ns: int) -> Attitude:
        """The ship's attitude at sample ``sample_ns``: its pose's, else the newest one before it carried on
        by the quadratic through the last three consecutive samples (as the plant carries the base on
        within a sample) and held where it is ``EXTRAPOLATED_MAX`` samples on, else the newest one held."""
        known = [(s, a) for s, a in self.ship_attitudes if s <= sample_ns]
        if not known:
            return self.ship_attitude
        newest, now = known[-1]
        ahead = min((sample_ns - newest) // self.sample_ns, EXTRAPOLATED_MAX)
        if ahead == 0 or len(known) < 3 or \
                known[-3][0] != newest - 2 * self.sample_ns or known[-2][0] != newest - self.sample_ns:
            return now
        coef = np.empty((2, 3))
        quadratic_extrapolation(np.array([known[-3][1], known[-2][1], now]).T.copy(), coef)
        roll, pitch = coef @ (1.0, ahead, ahead * ahead)
        return float(roll), float(pitch)

    def latency_values(self) -> dict:
        """Latency percentiles [ms] and the (stamp:latency [ns]) of the commands since the last call."""
        latency = np.fromiter(self.latency_ns, dtype=float, count=len(self.latency_ns)) if self.latency_ns else [0.0]
        p50, p99 = np.percentile(latency, (50, 99)) / 1e6
        arrivals, self.arrivals = self.arrivals, []
        return {'command_latencies_ns': ' '.join(f'{stamp}:{latency}' for stamp, latency in arrivals),
                'latency_ms_p50': float(p50), 'latency_ms_p99': float(p99)}
