"""The controller's inputs, checked and added to its schedule (no rclpy; stamps and times in ns).

Every decoded input passes ``mpmpc_common.input_checks`` first (stamp window around the node's
clock, frame, finite and plausible values, newer than the last used); the others are dropped,
counted by reason, and never make a step. In lockstep only the sample after the last one is taken,
and an IMU sample whose stamp passes but whose values do not is taken all the same (the chain
waits for its command; it is answered on the forecast or else on the last valid attitude); in real
time it is dropped (the plant holds the last command over it). An IMU stamp outside what a command
can carry is dropped as a bad stamp. A forecast whose stamp passes or is merely not newer tells
that the predictor is alive; one whose stamp and frame pass but whose poses do not is no forecast:
its sample runs as traditional MPC.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from mpmpc_common.input_checks import (
    DropCounts,
    InputLimits,
    check_applied,
    check_leg_state,
    check_orientation,
    check_stamp,
    stamp_is_valid,
)
from mpmpc_controller.forecast_check import check_forecast
from mpmpc_controller.sample_schedule import SampleSchedule


class ControllerInputs:
    """Checks each decoded input and adds the valid ones to ``schedule``.

    Each method returns the stamp to try a step for (None: the input was dropped) and, where the
    node should say something on ``/diagnostics``, a WARN message.

    Parameters
    ----------
    limits : InputLimits
        What a valid input is.
    schedule : SampleSchedule
        Where the inputs go (its ``lockstep`` says whether each sample must follow the last).
    sample_ns : int
        Sample period [ns].
    imu_frame, forecast_frame : bytes
        Frame ids of the IMU samples and of the forecasts.
    leg_names : sequence of bytes
        The joint names a leg state must carry, in order.
    """

    def __init__(self, limits: InputLimits, schedule: SampleSchedule, sample_ns: int, imu_frame: bytes,
                 forecast_frame: bytes, leg_names: Sequence[bytes]):
        self.limits, self.schedule = limits, schedule
        check_forecast(limits, np.array([[0.0, 0.0, 0.0, 1.0]]), None)     # the kernel loads now, not mid-run
        self.sequence_ns = sample_ns if schedule.lockstep else None     # lockstep takes each sample in turn
        self.imu_frame, self.forecast_frame, self.leg_names = imu_frame, forecast_frame, tuple(leg_names)
        self.dropped = DropCounts(['imu', 'forecast', 'leg_state', 'applied'])
        self.last_forecast_stamp = self.last_legs_stamp = -1    # of the last used
        self.bad_forecasts = self.bad_stamps = 0
        self.untrusted_samples = 0      # a driver's IMU after a source fault: its values never used

    def imu(self, stamp: int, frame: bytes, quaternion: Sequence[float], now_ns: int,
            trusted: bool = True) -> tuple[int | None, str | None]:
        """An IMU sample: its stamp if taken, and a WARN if it is to run without a forecast.

        ``trusted`` False (a driver's IMU after a second source was seen, ``ImuSourceGuard``): its values
        are not used, as invalid ones are not: lockstep answers it on the last valid attitude (the
        reference held), real time drops it (the plant holds the last command, then closes the valves).
        """
        if not stamp_is_valid(stamp):        # its command could not be stamped
            self.bad_stamps += 1
            return None, 'IMU sample with an invalid stamp dropped'
        reason = check_stamp(self.limits, stamp, now_ns, frame, self.imu_frame, self.schedule.imu_newer_than,
                             self.sequence_ns)
        if reason is not None:
            self.dropped.drop('imu', reason)
            return None, None
        if not trusted:
            self.untrusted_samples += 1
            if not self.schedule.lockstep:
                return None, None
            self.schedule.add_imu(stamp, None, now_ns)
            return stamp, None
        reason, roll, pitch = check_orientation(self.limits, quaternion)
        measured = np.array([roll, pitch]) if reason is None else None
        if reason is not None:
            self.dropped.drop('imu', reason)
            if not self.schedule.lockstep:
                return None, None
        if self.schedule.add_imu(stamp, measured, now_ns):
            return stamp, 'forecast missing: traditional MPC'
        return stamp, None

    def forecast_malformed(self, error: Exception) -> str:
        """A forecast that could not be decoded: counted (a stream of them reads as a silent predictor)."""
        self.bad_forecasts += 1
        return f'malformed forecast ignored: {error}'

    def forecast(self, stamp: int, frame: bytes, orientations: np.ndarray, now_ns: int) -> int | None:
        """A forecast (no poses: none for its stamp): its stamp if taken."""
        reason = check_stamp(self.limits, stamp, now_ns, frame, self.forecast_frame,
                             max(self.last_forecast_stamp, self.schedule.done), self.sequence_ns)
        if reason in (None, 'not_newer'):      # a late forecast: the predictor is alive all the same
            self.schedule.forecast_heard(now_ns)
        if reason is not None:
            self.dropped.drop('forecast', reason)
            return None
        self.last_forecast_stamp = stamp
        reason, attitudes = check_forecast(self.limits, orientations, self.schedule.attitude_for(stamp))
        if reason is not None:                 # no forecast for this sample: traditional MPC at once
            self.dropped.drop('forecast', reason)
        self.schedule.add_forecast(stamp, attitudes)
        return stamp

    def legs(self, stamp: int, frame: bytes, names: Sequence[bytes], position: Sequence[float],
             now_ns: int, effort: Sequence[float] = ()) -> tuple[int | None, np.ndarray | None]:
        """A leg state [m]: its stamp if taken, and its lengths if it is the first (the loops start from it).

        Its efforts, if any, are the valve commands the plant applied over the sample before ``stamp``;
        ones that fail their check are not taken (``dropped_applied_<reason>``), its lengths still are.
        """
        reason = check_stamp(self.limits, stamp, now_ns, frame, b'', self.last_legs_stamp, self.sequence_ns)
        if reason is None:
            reason = check_leg_state(self.limits, names, self.leg_names, position)
        if reason is not None:
            self.dropped.drop('leg_state', reason)
            return None, None
        self.last_legs_stamp = stamp
        legs = np.array(position)
        applied = None
        if len(effort):
            reason = check_applied(self.limits, effort, len(self.leg_names))
            if reason is None:
                applied = np.array(effort)
            else:
                self.dropped.drop('applied', reason)
        return stamp, legs if self.schedule.add_legs(stamp, legs, applied) else None

    def values(self) -> dict:
        return {'bad_forecasts': self.bad_forecasts, 'bad_stamps': self.bad_stamps,
                'untrusted_imu_samples': self.untrusted_samples, **self.dropped.counts}
