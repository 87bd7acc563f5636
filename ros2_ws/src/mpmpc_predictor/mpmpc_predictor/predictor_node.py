"""``mpmpc-predictor``: moving-average + AR forecast of the ship attitude.

Every IMU sample k is answered by one ``nav_msgs/Path`` stamped like it: the
predicted attitude at k+1 ... k+N_d+N_p, or no poses when there is no usable
forecast (warming up, a rejected sample, or a stale IMU). A sample whose values
fail the input checks never reaches the AR model (lockstep answers it, real time
drops it); a message that is not a new sample of the IMU is not answered at all;
in real time, samples that never came are NaN samples for the predictor
(:mod:`mpmpc_predictor.predictor_inputs`). A gap in the IMU stream longer than
``predictor.stale_timeout_s`` marks the forecast stale and restarts the
predictor (:mod:`mpmpc_predictor.imu_watch`). In real time the periodic AR
order re-selections (~0.6 ms, every 1.25 s) run half a sample after the sample
that makes them due, once its forecast is out: they delay no forecast unless
that timer is late, when the next sample runs them first. The first model, at
warm-up and after a restart, is fitted within its sample.
"""
from __future__ import annotations

import math
import sys
import time
from collections import deque

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import Path
from rclpy.clock import Clock as RosClock
from rclpy.clock import ClockType
from rclpy.node import Node
from sensor_msgs.msg import Imu

from mpmpc_common.cdr_codec import DiagnosticArrayWriter, PathWriter, read_imu_orientation
from mpmpc_common.command_auth import MessageGate, MessageSigner, node_key, signed_frame
from mpmpc_common.input_checks import ImuSourceGuard, InputLimits
from mpmpc_common.node_runtime import ERROR, OK, WARN, Diagnostics, OneShotTimer, run_node, step_time_values
from mpmpc_common.quaternion_kernel import quaternions_of
from mpmpc_common.ros_interface import (
    DATA_QOS,
    FORECAST,
    IMU,
    PREDICTOR_STATE,
    SHIP_FRAME,
    WORLD_FRAME,
    declare_parameters,
)
from mpmpc_predictor.imu_watch import ImuWatch
from mpmpc_predictor.motion_predictor import MotionPredictor
from mpmpc_predictor.predictor_inputs import PredictorInputs


class PredictorNode(Node):

    def __init__(self, command_key=None, **kwargs):
        super().__init__('predictor', **kwargs)
        params = declare_parameters(self)
        self.params = params
        # With the run's key: only the ship's signed IMU samples, and the forecasts signed (command_auth).
        # A real IMU driver (safety.imu_source: driver) cannot sign: its stream is guarded by its cadence
        # instead (ImuSourceGuard), and a second source is a latched fault: no forecast from then on.
        key = node_key(params, command_key)
        self.driver_imu = params['safety.imu_source'] == 'driver'
        self.gate = MessageGate(key, {} if self.driver_imu else {IMU: 'imu'},
                                int(params['plant.command_timeout_s'] * 1e9))
        self.sign = bytes if key is None else MessageSigner(key, FORECAST)
        header_frame = None if key is None else signed_frame(WORLD_FRAME)
        self.dt = params['timing.sample_time_s']
        self.dt_ns = int(round(self.dt * 1e9))
        stale_ns = int(params['predictor.stale_timeout_s'] * 1e9)
        self.watch = ImuWatch(stale_ns)
        self.guard = ImuSourceGuard(self.dt_ns, params['safety.imu_period_tolerance'], stale_ns) \
            if self.driver_imu else None
        self.clock = self.get_clock()
        self.predictor = MotionPredictor.from_params(params)
        self.pub = self.create_publisher(Path, FORECAST, DATA_QOS)
        # Serialized directly: building and publishing the 16-pose Path through rclpy costs ~10x more.
        self.path_writer = PathWriter(self.predictor.horizon, WORLD_FRAME, header_frame)
        self.empty_path_writer = PathWriter(0, WORLD_FRAME, header_frame)
        quaternions_of(np.zeros((1, 2)))          # the kernel loads now, not in the first forecast
        self.horizon_ns = np.arange(1, self.predictor.horizon + 1) * self.dt_ns
        self.state_writer = DiagnosticArrayWriter(
            'predictor', '', ('filtered_roll', 'filtered_pitch', 'order_roll', 'order_pitch'))
        self.state_pub = self.create_publisher(DiagnosticArray, PREDICTOR_STATE, DATA_QOS)
        self.diagnostics = Diagnostics(self, [self.pub, self.state_pub], self.diagnostic_values,
                                       params['timing.sample_time_s'])
        self.create_subscription(Imu, IMU, self.on_imu, DATA_QOS, raw=True)
        self.restarts = 0
        self.retired_rejected = self.retired_resets = 0     # counts of the predictors replaced by restarts
        self.forecasts = 0
        self.missing_samples = 0           # real time: samples that never came, fed as NaN
        self.step_ns: deque[int] = deque(maxlen=1000)
        lockstep = self.get_parameter('use_sim_time').value
        # Real time: a watchdog, reset by every sample, fires only after stale_timeout_s of silence. (A
        # 100 Hz polling timer cost ~120 us of this process's CPU per sample with the EventsExecutor.)
        # The callback re-checks the elapsed time: a firing queued just before a reset still runs.
        # Lockstep has none: the chain drives /clock there, so the IMU's silence stops the clock, and
        # the clock's lead over the chain (timing.lockstep_lead_samples) is no silence.
        self.watchdog = None if lockstep else self.create_timer(params['predictor.stale_timeout_s'], self.check_stale)
        # Lockstep leaves the re-selections to the next update: there no sample waits for another.
        self.inputs = PredictorInputs(InputLimits.from_params(params), SHIP_FRAME.encode(), int(self.horizon_ns[-1]),
                                      self.dt_ns, lockstep)
        self.maintenance = None if lockstep else OneShotTimer(self, self.maintain_predictor)
        if self.guard is not None:     # once a second, on the steady clock: one publisher on /imu
            self.create_timer(1.0, self.watch_imu_publishers, clock=RosClock(clock_type=ClockType.STEADY_TIME))

    def on_imu(self, data: bytes) -> None:
        """A serialized ``sensor_msgs/Imu``; one that cannot be read is dropped and counted."""
        decoded = self.diagnostics.read(read_imu_orientation, data, 'IMU message')
        if decoded is None:
            return
        stamp, frame, quaternion = decoded
        now = self.clock.now().nanoseconds              # the sample's arrival, read once for all checks
        if self.guard is not None:                      # a driver's IMU: one sensor's cadence, or a fault
            if self.guard.sample(stamp, tuple(quaternion), now) == 'duplicate':
                return
            self.alarm_imu_fault()
        else:
            frame, reason = self.gate.frame(IMU, data, frame, time.monotonic_ns())
            if frame is None:
                self.diagnostics.set(WARN, self.gate.warning(IMU, reason))
                return
        verdict = self.inputs.check(stamp, frame, quaternion, now)
        if verdict.warning is not None:
            self.diagnostics.set(WARN, verdict.warning)
        if not verdict.alive:
            return
        restart, back = self.watch.sample(stamp, now)
        if self.watchdog is not None:
            self.watchdog.reset()
        if restart:
            self.retired_rejected += self.predictor.rejected_samples
            self.retired_resets += self.predictor.rls_resets
            self.predictor = MotionPredictor.from_params(self.params)
            self.restarts += 1
        if back:
            self.diagnostics.set(OK, 'IMU back; predictor restarted')
        if verdict.attitude is None:              # real time: implausible values take no sample's place
            return
        if self.guard is not None and self.guard.fault is not None:
            # Two sources: no sample is the sensor's for sure, so none is forecast from (the controller
            # answers an empty forecast as it does a stale predictor's); lockstep still gets its answer.
            self.pub.publish(self.sign(self.empty_path_writer.encode(stamp, [], [])))
            self.publish_state(stamp, None)
            return
        if not restart:
            for _ in range(verdict.missing):      # samples that never came: NaN, as a dropped one
                self.predictor.update(math.nan, math.nan)
            self.missing_samples += verdict.missing
        roll, pitch = verdict.attitude
        start = time.perf_counter_ns()
        forecast = self.predictor.update(roll, pitch)
        self.step_ns.append(time.perf_counter_ns() - start)
        if forecast is None:
            path = self.empty_path_writer.encode(stamp, [], [])
        else:
            self.forecasts += 1
            path = self.path_writer.encode(stamp, stamp + self.horizon_ns, quaternions_of(forecast.horizon))
        self.pub.publish(self.sign(path))
        self.publish_state(stamp, forecast)
        if self.maintenance is not None and self.predictor.maintenance_due:
            self.maintenance.at(stamp + self.dt_ns // 2)

    def alarm_imu_fault(self) -> None:
        """An ERROR on /diagnostics at once, the first time the IMU guard latches a fault."""
        if self.guard.fault is not None and self.diagnostics.level < ERROR:
            self.diagnostics.set(ERROR, f'IMU fault ({self.guard.fault}): a second source on {IMU}; '
                                 'no forecast for the rest of the run')

    def watch_imu_publishers(self) -> None:
        """A driver's IMU has one publisher; a second one on the graph is the fault too."""
        if len(self.get_publishers_info_by_topic(IMU)) > 1:
            self.guard.raise_fault('publishers', None, self.clock.now().nanoseconds)
            self.alarm_imu_fault()

    def maintain_predictor(self) -> None:
        """The re-selections due after the last sample (nothing if its successor already ran them)."""
        self.predictor.maintain()

    def publish_state(self, stamp: int, forecast) -> None:
        """Filter output and AR orders of this sample, for logs and reports (repr keeps floats exact).

        Sent for every sample, NaN and order 0 while there is no forecast.
        """
        if forecast is None:
            (roll, pitch), (roll_order, pitch_order) = (math.nan, math.nan), (0, 0)
        else:
            (roll, pitch), (roll_order, pitch_order) = forecast.filtered.tolist(), forecast.orders
        values = (repr(roll), repr(pitch), str(roll_order), str(pitch_order))
        self.state_pub.publish(self.state_writer.encode(stamp, OK, '', values))

    def check_stale(self) -> None:
        now = self.clock.now().nanoseconds
        if self.watch.went_silent(now):
            self.diagnostics.set(WARN, 'IMU silent: forecast stale')
            # An empty forecast says "none" to the controller.
            self.pub.publish(self.sign(self.empty_path_writer.encode(now, [], [])))

    def diagnostic_values(self) -> dict:
        return {'forecasts': self.forecasts, 'missing_samples': self.missing_samples, **self.inputs.values(),
                **self.gate.counts,
                'rejected_samples': self.retired_rejected + self.predictor.rejected_samples,
                'rls_resets': self.retired_resets + self.predictor.rls_resets, 'restarts': self.restarts,
                'stale': self.watch.stale, **({} if self.guard is None else self.guard.values()),
                **step_time_values(self.step_ns)}


def main(argv=None) -> int:
    return run_node(PredictorNode, argv)


if __name__ == '__main__':
    sys.exit(main())
