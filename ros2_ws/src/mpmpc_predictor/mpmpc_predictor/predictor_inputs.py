"""Which IMU messages the predictor answers, and on what (no rclpy; stamps and times in ns).

An IMU stamp whose forecast's stamps (up to the horizon) would not fit builtin_interfaces/Time is a
bad stamp: a broken upstream clock. A message that is not a new sample of this IMU (a foreign frame,
stamped outside the window around the node's clock, not newer than the last sample taken, within half
a sample of it or, in lockstep, not the sample after it) is dropped unanswered, and neither restarts
the predictor nor counts as the IMU alive. A sample of the IMU whose values fail
(``mpmpc_common.input_checks``: NaN/inf, not a unit quaternion, outside the attitude envelope) counts
as the IMU alive (it sends: a dropped sample, ``imu.drop_probability``) but never reaches the AR
model. In lockstep it is answered on NaN (the chain waits for every sample); in real time it is
dropped unanswered, as the controller drops it, so that one from a foreign publisher, stamped in
time, takes no sample's place. Every drop is counted by reason.

In real time the stamps also say which samples never came before one taken (a sample dropped above,
a skipped ship tick): each reaches the predictor as a NaN sample, as a dropped sample does in lockstep
and offline (counted in ``missing_samples`` by the node and, as every NaN sample, in
``rejected_samples``). A foreign sample stamped in time but off the grid takes the place of the
IMU's next one (within half a sample of it): no check tells plausible foreign messages apart.
"""
from __future__ import annotations

import math
from typing import NamedTuple, Sequence

from mpmpc_common.input_checks import DropCounts, InputLimits, check_orientation, check_stamp, stamp_is_valid


class ImuVerdict(NamedTuple):
    """What the predictor does with one IMU message."""

    alive: bool                                 # a sample of this IMU: the IMU is not silent
    attitude: tuple[float, float] | None        # roll, pitch [rad] to answer on (NaN: none); None: no answer
    missing: int                                # samples that never came before this one (real time)
    warning: str | None                         # a WARN to report


_DROPPED = ImuVerdict(False, None, 0, None)


class PredictorInputs:
    """Checks each decoded IMU message for the predictor.

    Parameters
    ----------
    limits : InputLimits
        What a valid input is.
    imu_frame : bytes
        The IMU's frame id.
    horizon_ns : int
        How far ahead of its sample the last forecast pose is stamped [ns].
    sample_ns : int
        Sample period [ns].
    lockstep : bool
        Each sample must follow the last by one period, and every sample is answered.
    """

    def __init__(self, limits: InputLimits, imu_frame: bytes, horizon_ns: int, sample_ns: int, lockstep: bool):
        self.limits, self.imu_frame = limits, imu_frame
        self.horizon_ns, self.sample_ns, self.lockstep = horizon_ns, sample_ns, lockstep
        self.dropped = DropCounts(['imu'])
        self.bad_stamps = 0
        self.last_taken_ns: int | None = None      # the stamp of the last sample answered

    def check(self, stamp: int, frame: bytes, quaternion: Sequence[float], now_ns: int) -> ImuVerdict:
        """The verdict on IMU sample ``stamp`` [ns] (frame id, orientation x, y, z, w) arriving at ``now_ns``."""
        if not (stamp_is_valid(stamp) and stamp_is_valid(stamp + self.horizon_ns)):
            self.bad_stamps += 1
            return ImuVerdict(False, None, 0, 'IMU sample with an invalid stamp dropped')
        last = self.last_taken_ns
        reason = check_stamp(self.limits, stamp, now_ns, frame, self.imu_frame, last,
                             self.sample_ns if self.lockstep else None)
        periods = 1 if last is None else round((stamp - last) / self.sample_ns)
        if reason is None and periods < 1:           # within half a sample of the last: that sample again
            reason = 'not_newer'
        if reason is not None:
            self.dropped.drop('imu', reason)
            return _DROPPED
        reason, roll, pitch = check_orientation(self.limits, quaternion)
        if reason is not None:              # counted and dropped inside the predictor too
            self.dropped.drop('imu', reason)
            if not self.lockstep:
                return ImuVerdict(True, None, 0, None)
            roll = pitch = math.nan
        self.last_taken_ns = stamp
        return ImuVerdict(True, (roll, pitch), periods - 1, None)

    def values(self) -> dict:
        return {'bad_stamps': self.bad_stamps, **self.dropped.counts}
