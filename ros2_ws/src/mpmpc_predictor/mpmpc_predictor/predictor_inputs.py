"""Which IMU messages the predictor answers, and on what (no rclpy; stamps and times in ns).

An IMU stamp whose forecast's stamps (up to the horizon) would not fit builtin_interfaces/Time is a
bad stamp: a broken upstream clock. A message that is not a new sample of this IMU (a foreign frame,
stamped outside the window around the node's clock, not newer than the last sample or, in lockstep,
not the sample after it) is dropped unanswered, and neither restarts the predictor nor counts as
the IMU alive. A sample of the IMU whose values fail (``mpmpc_common.input_checks``: NaN/inf, not a
unit quaternion, outside the attitude envelope) is answered, with NaN roll and pitch that never
reach the AR model. Every drop is counted by reason.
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
    sequence_ns : int or None
        Lockstep: the sample period each sample must follow the last by; None in real time.
    """

    def __init__(self, limits: InputLimits, imu_frame: bytes, horizon_ns: int, sequence_ns: int | None):
        self.limits, self.imu_frame = limits, imu_frame
        self.horizon_ns, self.sequence_ns = horizon_ns, sequence_ns
        self.dropped = DropCounts(['imu'])
        self.bad_stamps = 0

    def check(self, stamp: int, frame: bytes, quaternion: Sequence[float], now_ns: int,
              last_stamp_ns: int | None) -> tuple[tuple[float, float] | None, str | None]:
        """The roll and pitch [rad] to answer sample ``stamp`` with (NaN if implausible; None: not
        answered), and a WARN to report. ``last_stamp_ns`` is the last sample taken (None: none)."""
        if not (stamp_is_valid(stamp) and stamp_is_valid(stamp + self.horizon_ns)):
            self.bad_stamps += 1
            return None, 'IMU sample with an invalid stamp dropped'
        reason = check_stamp(self.limits, stamp, now_ns, frame, self.imu_frame, last_stamp_ns, self.sequence_ns)
        if reason is not None:
            self.dropped.drop('imu', reason)
            return None, None
        reason, roll, pitch = check_orientation(self.limits, quaternion)
        if reason is not None:              # counted and dropped inside the predictor too
            self.dropped.drop('imu', reason)
            return (math.nan, math.nan), None
        return (roll, pitch), None

    def values(self) -> dict:
        return {'bad_stamps': self.bad_stamps, **self.dropped.counts}
