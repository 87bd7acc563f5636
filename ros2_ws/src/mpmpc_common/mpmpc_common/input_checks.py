"""Which input messages a node may use: stamp window, frame, plausible values, one sample once.

ROS-free: every check takes the stamps, the receiver's clock ``now_ns`` and the
values as arguments and returns None (use it) or the reason it is dropped,
which the node counts as ``dropped_<topic>_<reason>`` on ``/diagnostics``.

Reasons, checked in this order (the first that applies is the one counted):

``future`` / ``past``
    The stamp lies more than ``safety.stamp_future_s`` ahead of, or
    ``safety.stamp_past_s`` behind, the receiver's clock (the sim clock in
    lockstep): a sample from a broken clock would hold or restart the chain.
``frame``
    Not the frame the topic carries (``ros_interface``).
``not_newer``
    Not newer than the last message of the topic used: a duplicate, a re-sent
    or a reordered sample is used once, never stepped again.
``out_of_sequence``
    Lockstep only: not the sample after the last one used (its stamp plus one
    sample); the first one must lie on the sample grid, not ahead of the clock.
    The chain waits for each sample in turn, so a message stamped off the grid
    or ahead of it (a foreign publisher) would otherwise take the place of the
    next sample and stall the chain.
``not_finite``, ``not_unit``, ``envelope``, ``jump``, ``names``, ``stroke``
    Values: non-finite, a quaternion whose norm is off 1 by more than
    ``safety.quaternion_tolerance``, roll or pitch beyond
    ``safety.attitude_limit_deg``, a forecast whose first pose is more than
    ``safety.attitude_jump_deg`` from the last IMU sample, leg states not of
    leg_1 ... leg_6, or lengths beyond the stroke by ``safety.leg_margin_m``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterable, Mapping, Sequence

from mpmpc_common.quaternion import rpy_from_quaternion

STAMP_REASONS = ('future', 'past', 'frame', 'not_newer', 'out_of_sequence')
ATTITUDE_REASONS = ('not_finite', 'not_unit', 'envelope')
REASONS = {
    'imu': STAMP_REASONS + ATTITUDE_REASONS,
    'ship_pose': STAMP_REASONS + ATTITUDE_REASONS,
    'forecast': STAMP_REASONS + ATTITUDE_REASONS + ('jump',),
    'leg_state': STAMP_REASONS + ('names', 'not_finite', 'stroke'),
    'applied': ('size', 'not_finite', 'range'),       # a leg state's applied commands (its legs still taken)
}


@dataclass(frozen=True)
class InputLimits:
    """The bounds of the checks.

    Attributes
    ----------
    future_ns, past_ns : int
        Stamp window around the receiver's clock [ns].
    quaternion_tolerance : float
        Largest | |q| - 1 | of an orientation [-].
    attitude_limit_rad : float
        Largest |roll| and |pitch| [rad].
    attitude_jump_rad : float
        Largest difference of a forecast's first roll or pitch from the last IMU sample [rad].
    base_step_rad : float
        Largest change of the plant's base roll or pitch a sample (:func:`limit_step`) [rad].
    leg_min_m, leg_max_m : float
        Accepted leg lengths [m]: the stroke widened by the margin.
    valve_limit : float
        Largest |valve command| a leg state may report as applied (``plant.guard.valve_limit``) [command units].
    """

    future_ns: int
    past_ns: int
    quaternion_tolerance: float
    attitude_limit_rad: float
    attitude_jump_rad: float
    base_step_rad: float
    leg_min_m: float
    leg_max_m: float
    valve_limit: float = math.inf

    @classmethod
    def from_params(cls, params: Mapping) -> 'InputLimits':
        margin = params['safety.leg_margin_m']
        return cls(int(round(params['safety.stamp_future_s'] * 1e9)), int(round(params['safety.stamp_past_s'] * 1e9)),
                   params['safety.quaternion_tolerance'], math.radians(params['safety.attitude_limit_deg']),
                   math.radians(params['safety.attitude_jump_deg']),
                   math.radians(params['safety.ship_rate_limit_deg_s']) * params['timing.sample_time_s'],
                   params['platform.leg_min_m'] - margin, params['platform.leg_max_m'] + margin,
                   params['plant.guard.valve_limit'])


def stamp_is_valid(ns: int) -> bool:
    """A sample stamp the chain can answer: from 0 up to (not including) 2^31 s, Time's int32 seconds."""
    return 0 <= ns < 2**31 * 1_000_000_000


def check_stamp(limits: InputLimits, stamp_ns: int, now_ns: int, frame: bytes, expected_frame: bytes,
                last_used_ns: int | None, sequence_ns: int | None = None) -> str | None:
    """The reason a message of this stamp [ns] and frame id is dropped, or None.

    ``last_used_ns`` is the stamp of the topic's last message used (None or negative: none yet);
    ``sequence_ns``, in lockstep, the sample period the next one must follow it by.
    """
    if stamp_ns > now_ns + limits.future_ns:
        return 'future'
    if stamp_ns < now_ns - limits.past_ns:
        return 'past'
    if frame != expected_frame:
        return 'frame'
    if last_used_ns is None or last_used_ns < 0:
        # Lockstep's first sample: on the grid and not ahead of the clock (a foreign message
        # stamped ahead would set the sequence and the chain's own samples would never follow it).
        if sequence_ns is not None and (stamp_ns % sequence_ns or stamp_ns > now_ns):
            return 'out_of_sequence'
        return None
    if stamp_ns <= last_used_ns:
        return 'not_newer'
    if sequence_ns is not None and stamp_ns != last_used_ns + sequence_ns:
        return 'out_of_sequence'
    return None


def check_orientation(limits: InputLimits, q: Sequence[float]) -> tuple[str | None, float, float]:
    """(reason or None, roll, pitch [rad]) of an orientation (x, y, z, w).

    Every component is checked: an inf in x, y or z can still give finite angles (atan2(inf, -inf)).
    """
    x, y, z, w = q
    norm = math.hypot(x, y, z, w)                   # no overflow: 1e200 components are not unit, not inf
    if not math.isfinite(norm):
        return 'not_finite', math.nan, math.nan
    if abs(norm - 1.0) > limits.quaternion_tolerance:
        return 'not_unit', math.nan, math.nan
    roll, pitch, _ = rpy_from_quaternion(x, y, z, w)
    if abs(roll) > limits.attitude_limit_rad or abs(pitch) > limits.attitude_limit_rad:
        return 'envelope', roll, pitch
    return None, roll, pitch


def check_pose(limits: InputLimits, pose: Sequence[float]) -> tuple[str | None, float, float]:
    """:func:`check_orientation` of a pose (x, y, z, qx, qy, qz, qw), whose position must be finite too."""
    if not all(map(math.isfinite, pose[:3])):
        return 'not_finite', math.nan, math.nan
    return check_orientation(limits, pose[3:])


def limit_step(previous: tuple[float, float], target: tuple[float, float],
               max_step: float) -> tuple[tuple[float, float], bool]:
    """``target`` (roll, pitch) [rad], moved from ``previous`` by at most ``max_step`` [rad] in each.

    A ship turns by a fraction of a degree a sample; a simulated base whipped faster drives the
    hydraulic plant's legs beyond their stroke with the valves shut (2 degrees a sample did) or breaks
    its integration (a 5 degree jump did), so the plant slews to a pose that jumps, whether it came
    after a pause or from a foreign publisher. Returns the attitude and whether it was limited.
    """
    # The target itself when it is within reach (p + (t - p) is not always t in floating point).
    out = tuple(t if abs(t - p) <= max_step else p + math.copysign(max_step, t - p) for p, t in zip(previous, target))
    return out, out != tuple(target)


def check_leg_state(limits: InputLimits, names: Sequence[bytes], expected_names: Sequence[bytes],
                    positions: Sequence[float]) -> str | None:
    """The reason a leg state (joint names, lengths [m]) is dropped, or None."""
    if tuple(names) != tuple(expected_names) or len(positions) != len(expected_names):
        return 'names'
    if not all(map(math.isfinite, positions)):
        return 'not_finite'
    if min(positions) < limits.leg_min_m or max(positions) > limits.leg_max_m:
        return 'stroke'
    return None


def check_applied(limits: InputLimits, efforts: Sequence[float], n_legs: int) -> str | None:
    """The reason a leg state's applied valve commands (its efforts) are not taken, or None.

    None for none at all (the plant's first leg state, before any step) and for ``n_legs`` finite
    commands within the valve limit.
    """
    if len(efforts) == 0:
        return None
    if len(efforts) != n_legs:
        return 'size'
    if not all(map(math.isfinite, efforts)):
        return 'not_finite'
    if max(map(abs, efforts)) > limits.valve_limit:
        return 'range'
    return None


def command_deadline_ns(stamp_ns: int, sample_ns: int, tick_lead_ns: int) -> int:
    """Real time: when the command of the sample stamped ``stamp_ns`` [ns] is due at the plant.

    The plant's tick that applies it runs ``tick_lead_ns`` before the next sample; a command
    that comes later is stale there (:class:`mpmpc_common.command_auth.CommandGate`): a miss.
    """
    return stamp_ns + sample_ns - tick_lead_ns


def is_stale(stamp_ns: int, now_ns: int, sample_ns: int, tick_lead_ns: int) -> bool:
    """Real time: a sample whose command would be late, its deadline (:func:`command_deadline_ns`) past."""
    return now_ns >= command_deadline_ns(stamp_ns, sample_ns, tick_lead_ns)   # at it, the tick has run


MAX_HELD_PERIODS = 100      # 1 s of holds (~1 ms of work): a longer gap is the IMU gone, not a hiccup


def held_periods(gap_ns: int, sample_ns: int) -> int:
    """Real time: sample periods without a step between two steps ``gap_ns`` [ns] apart.

    Over each the plant held its last command. Stamps jitter by a fraction of a
    sample, so the gap is rounded to whole samples; at most ``MAX_HELD_PERIODS``.
    """
    return min(max(round(gap_ns / sample_ns) - 1, 0), MAX_HELD_PERIODS)


def valves_closed(held: int, sample_ns: int, command_timeout_ns: int) -> bool:
    """Real time: whether the plant closed its valves over ``held`` sample periods without a command.

    The plant applies the last command until it is ``command_timeout_ns`` old, then closes the valves
    and the legs stop: after such a gap the loops start again from rest, not from a held command.
    """
    return held * sample_ns > command_timeout_ns


class DropCounts:
    """Dropped messages by topic and reason, as ``/diagnostics`` values ``dropped_<topic>_<reason>``.

    Parameters
    ----------
    topics : iterable of str
        Keys of :data:`REASONS` the node subscribes to; all their counters are reported, zeros too.
    """

    def __init__(self, topics: Iterable[str]):
        self.counts = {f'dropped_{topic}_{reason}': 0 for topic in topics for reason in REASONS[topic]}

    def drop(self, topic: str, reason: str) -> None:
        self.counts[f'dropped_{topic}_{reason}'] += 1

    @property
    def total(self) -> int:
        return sum(self.counts.values())


# -- a real IMU driver: it cannot sign, so it is guarded by what a sensor is -------------------------
#
# One sensor sends one sample per sample period, its stamps strictly increasing on its own cadence, from
# one publisher. Anything else on /imu can only be a second source: two interleaved stamp sequences (a
# spacing off the grid, or backwards), the same stamp with other content, more samples than the period
# allows, or a second publisher on the graph. None of those can be told from the genuine samples, so each
# is a fault, latched for the run: once two sources were seen, no later sample can be attributed to the
# genuine one (the foreign one may go quiet, or fall in step with it), so a clean period proves nothing.

IMU_FAULTS = ('off_cadence', 'not_monotonic', 'duplicate_content', 'rate', 'publishers')
ARRIVAL_BURST = 4         # samples that may arrive at once (a delivery backlog) before the rate is exceeded


class ImuSourceGuard:
    """Whether the ``/imu`` stream is one sensor's, on stamps and arrival times [ns] (no rclpy).

    Parameters
    ----------
    sample_ns : int
        The sensor's sample period [ns].
    tolerance : float
        Largest deviation of a stamp spacing from a whole number of periods, as a share of the period [-].
    restart_ns : int
        A spacing longer than this is a silence (the predictor restarts, ``ImuWatch``): the cadence
        starts anew from the next sample [ns].
    """

    def __init__(self, sample_ns: int, tolerance: float, restart_ns: int):
        self.sample_ns, self.restart_ns = sample_ns, restart_ns
        self.tolerance_ns = tolerance * sample_ns
        self.last_stamp_ns: int | None = None
        self.last_content: tuple | None = None
        self.tokens = float(ARRIVAL_BURST)       # arrivals allowed now (one more each period, at most the burst)
        self.last_arrival_ns: int | None = None
        self.fault: str | None = None            # the first fault's reason (latched)
        self.fault_stamp_ns: int | None = None   # the stamp of the message that raised it
        self.fault_arrival_ns: int | None = None
        self.duplicates = 0                      # exact copies of the last sample (a re-delivery): not taken

    def sample(self, stamp_ns: int, content: tuple, now_ns: int) -> str | None:
        """Checks one message of ``/imu`` (its stamp, its values as a tuple, its arrival on the node's clock).

        Returns None (a sample of the sensor, to be taken), ``'duplicate'`` (an exact copy of the last
        one, dropped) or the fault, which latches: every later message returns it too.
        """
        if self.fault is not None:
            return self.fault
        reason = self._arrival(now_ns) or self._stamp(stamp_ns, content)
        if reason is None:
            self.last_stamp_ns, self.last_content = stamp_ns, content
        elif reason != 'duplicate':
            self.raise_fault(reason, stamp_ns, now_ns)
        return reason

    def _arrival(self, now_ns: int) -> str | None:
        if self.last_arrival_ns is not None:
            self.tokens = min(float(ARRIVAL_BURST), self.tokens + (now_ns - self.last_arrival_ns) / self.sample_ns)
        self.last_arrival_ns = now_ns
        if self.tokens < 1.0 - 1e-9:
            return 'rate'
        self.tokens -= 1.0
        return None

    def _stamp(self, stamp_ns: int, content: tuple) -> str | None:
        last = self.last_stamp_ns
        if last is None:
            return None
        gap = stamp_ns - last
        if gap == 0:
            if content == self.last_content:
                self.duplicates += 1
                return 'duplicate'
            return 'duplicate_content'
        if gap < 0:
            return 'not_monotonic'
        if gap > self.restart_ns:
            return None
        periods = max(round(gap / self.sample_ns), 1)
        return 'off_cadence' if abs(gap - periods * self.sample_ns) > self.tolerance_ns else None

    def raise_fault(self, reason: str, stamp_ns: int | None, now_ns: int) -> None:
        """Latch fault ``reason`` (one of ``IMU_FAULTS``), e.g. a second publisher seen on the graph."""
        if self.fault is None:
            self.fault, self.fault_stamp_ns, self.fault_arrival_ns = reason, stamp_ns, now_ns

    def values(self) -> dict:
        """``/diagnostics`` values: ``imu_source_fault`` 1 once a fault latched, and which."""
        return {'imu_source_fault': int(self.fault is not None), 'imu_fault_reason': self.fault or '',
                'imu_fault_stamp_ns': -1 if self.fault_stamp_ns is None else self.fault_stamp_ns,
                'imu_fault_at_ns': -1 if self.fault_arrival_ns is None else self.fault_arrival_ns,
                'imu_duplicates': self.duplicates}
