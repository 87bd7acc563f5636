"""Which IMU messages the predictor answers, and on what (no rclpy; stamps and times in ns).

An IMU stamp whose forecast's stamps (up to the horizon) would not fit builtin_interfaces/Time is a
bad stamp: a broken upstream clock. A message that is not a new sample of this IMU (a foreign frame,
stamped outside the window around the node's clock, not newer than the last sample, within half a
sample of it or, in lockstep, not the sample after it) is dropped unanswered, and neither restarts
the predictor nor counts as the IMU alive. A sample of the IMU whose values fail
(``mpmpc_common.input_checks``: NaN/inf, not a unit quaternion, outside the attitude envelope) never
reaches the AR model. In lockstep it is answered on NaN (the chain waits for every sample); in real
time it is dropped like the controller drops it, so that one from a foreign publisher, stamped in
time, takes no sample's place. Every drop is counted by reason.

In real time the stamps also say which samples never came (the ship skips the samples of a late
tick, a sample dropped above is not answered): each counts as a missing sample, a gap in the time
series, so the predictor's lags stay whole samples of the sea.
"""
from __future__ import annotations

import math
from typing import Sequence

from mpmpc_common.input_checks import DropCounts, InputLimits, check_orientation, check_stamp, stamp_is_valid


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
        self.missing_samples = 0

    def check(self, stamp: int, frame: bytes, quaternion: Sequence[float], now_ns: int,
              last_stamp_ns: int | None) -> tuple[tuple[float, float] | None, int, str | None]:
        """The roll and pitch [rad] to answer sample ``stamp`` with (NaN if implausible; None: not
        answered), how many samples are missing before it, and a WARN to report. ``last_stamp_ns`` is
        the last sample taken (None: none)."""
        if not (stamp_is_valid(stamp) and stamp_is_valid(stamp + self.horizon_ns)):
            self.bad_stamps += 1
            return None, 0, 'IMU sample with an invalid stamp dropped'
        reason = check_stamp(self.limits, stamp, now_ns, frame, self.imu_frame, last_stamp_ns,
                             self.sample_ns if self.lockstep else None)
        periods = 1 if last_stamp_ns is None else round((stamp - last_stamp_ns) / self.sample_ns)
        if reason is None and periods < 1:           # within half a sample of the last: that sample again
            reason = 'not_newer'
        if reason is not None:
            self.dropped.drop('imu', reason)
            return None, 0, None
        reason, roll, pitch = check_orientation(self.limits, quaternion)
        if reason is not None:              # counted and dropped inside the predictor too
            self.dropped.drop('imu', reason)
            if not self.lockstep:
                return None, 0, None
            roll = pitch = math.nan
        self.missing_samples += periods - 1
        return (roll, pitch), periods - 1, None

    def values(self) -> dict:
        return {'bad_stamps': self.bad_stamps, 'missing_samples': self.missing_samples, **self.dropped.counts}
