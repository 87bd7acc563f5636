"""``mpmpc-controller``: inverse kinematics + six MPC loops at 100 Hz.

Plumbing around :class:`mpmpc_controller.sample_schedule.SampleSchedule`, which decides which
samples step and when (its docstring has the rules), and
:class:`mpmpc_controller.stabilizer.StabilizerController`, which computes the step. ``/diagnostics``
says when a step runs as traditional MPC (``fallback_steps``), a sample ran without waiting longer
for its forecast (``late_forecasts``), ahead of its IMU sample (``imu_late_steps``), was skipped as
too late (``stale_samples``) or the loops held over a gap (``held_samples``). With the run's key
(:func:`mpmpc_common.command_auth.node_key`) it takes only signed IMU samples, forecasts and leg states,
and every command is signed in its frame id with this controller's epoch
(random per start), a sequence number and a MAC (:mod:`mpmpc_common.command_auth`), which the plant
checks.

Every input is checked and taken by :class:`mpmpc_controller.controller_inputs.ControllerInputs`
(its docstring has the rules); an input that fails is dropped, counted by reason, and never makes a
step, so the loops step exactly once per valid sample stamp.
"""
from __future__ import annotations

import sys
import time

import numpy as np
from nav_msgs.msg import Path
from rclpy.node import Node
from sensor_msgs.msg import Imu, JointState
from trajectory_msgs.msg import JointTrajectory

from mpmpc_common.cdr_codec import (
    JointStateWriter,
    JointTrajectoryWriter,
    read_imu_orientation,
    read_leg_state,
    read_path_orientations,
)
from mpmpc_common.command_auth import TAG_BYTES, CommandSigner, MessageGate, node_key
from mpmpc_common.input_checks import ImuSourceGuard, InputLimits
from mpmpc_common.node_runtime import ERROR, OK, WARN, Diagnostics, OneShotTimer, run_node, step_time_values
from mpmpc_common.ros_interface import (
    DATA_QOS,
    FORECAST,
    IMU,
    LEG_NAMES,
    LEG_REFERENCE,
    LEG_STATE,
    SHIP_FRAME,
    VALVE_COMMAND,
    WORLD_FRAME,
    declare_parameters,
)
from mpmpc_controller.controller_inputs import ControllerInputs
from mpmpc_controller.sample_schedule import SampleSchedule, ScheduledSteps
from mpmpc_controller.saturation import SaturationCounter, SaturationLimits
from mpmpc_controller.stabilizer import ControlOutput, StabilizerController


class ControllerNode(Node):

    def __init__(self, command_key=None, **kwargs):
        super().__init__('stabilizer_controller', **kwargs)
        params = declare_parameters(self)
        self.lockstep = self.get_parameter('use_sim_time').value
        self.sample_ns = int(round(params['timing.sample_time_s'] * 1e9))
        self.controller = StabilizerController.from_params(params)
        self.schedule = SampleSchedule.from_params(params, self.lockstep, self.controller.uses)
        self.steps = ScheduledSteps(self.controller, self.schedule)
        self.saturation = SaturationCounter(SaturationLimits.from_params(params))
        self.command_pub = self.create_publisher(JointState, VALVE_COMMAND, DATA_QOS)
        self.reference_pub = self.create_publisher(JointTrajectory, LEG_REFERENCE, DATA_QOS)
        self.diagnostics = Diagnostics(self, [self.command_pub, self.reference_pub], self.diagnostic_values,
                                       params['timing.sample_time_s'])
        # Every message as bytes, without rclpy's message objects (3-10x faster, see cdr_codec).
        self.trajectory_writer = JointTrajectoryWriter(
            LEG_NAMES, [j * self.sample_ns for j in range(1, self.controller.horizon + 1)])
        key = node_key(params, command_key)
        # With the run's key only the chain's own signed inputs pass (command_auth.MessageGate).
        # A real IMU driver (safety.imu_source: driver) cannot sign: its cadence is guarded instead, and
        # after a second source its samples only pace the loops (ImuSourceGuard, ControllerInputs.imu).
        driver_imu = params['safety.imu_source'] == 'driver'
        self.gate = MessageGate(key, {**({} if driver_imu else {IMU: 'imu'}), FORECAST: 'forecast',
                                      LEG_STATE: 'leg_state'}, int(params['plant.command_timeout_s'] * 1e9))
        self.guard = ImuSourceGuard(self.sample_ns, params['safety.imu_period_tolerance'],
                                    int(params['predictor.stale_timeout_s'] * 1e9)) if driver_imu else None
        self.signer = None if key is None else CommandSigner(key)
        self.command_writer = JointStateWriter(LEG_NAMES, ('effort',), 0 if key is None else TAG_BYTES)
        self.create_subscription(Imu, IMU, self.on_imu, DATA_QOS, raw=True)
        self.create_subscription(Path, FORECAST, self.on_forecast, DATA_QOS, raw=True)
        self.create_subscription(JointState, LEG_STATE, self.on_legs, DATA_QOS, raw=True)
        self.inputs = ControllerInputs(InputLimits.from_params(params), self.schedule, self.sample_ns,
                                       SHIP_FRAME.encode(), WORLD_FRAME.encode(), [name.encode() for name in LEG_NAMES])
        # Real time: one timer, armed for the forecast deadline of the oldest waiting sample.
        self.forecast_deadline = None if self.lockstep else OneShotTimer(self, self.on_forecast_deadline)

    def now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    # -- inputs: decoded here, checked and taken by ControllerInputs -----------
    def on_imu(self, data: bytes) -> None:
        """A serialized ``sensor_msgs/Imu``."""
        decoded = self.diagnostics.read(read_imu_orientation, data)
        if decoded is None:
            return
        stamp, frame, quaternion = decoded
        now = self.now_ns()
        if self.guard is not None:
            if self.guard.sample(stamp, tuple(quaternion), now) == 'duplicate':
                return
            if self.guard.fault is not None and self.diagnostics.level < ERROR:
                self.diagnostics.set(ERROR, f'IMU fault ({self.guard.fault}): a second source on {IMU}; '
                                     'IMU values unused for the rest of the run')
        else:
            frame = self.authentic(IMU, data, frame)
            if frame is None:
                return
        stamp, warning = self.inputs.imu(stamp, frame, quaternion, now,
                                         trusted=self.guard is None or self.guard.fault is None)
        if warning is not None:
            self.diagnostics.set(WARN, warning)
        if stamp is not None:
            self.try_step(stamp)
            if stamp > self.schedule.done:
                self.arm_forecast_deadline()

    def on_forecast(self, data: bytes) -> None:
        """A serialized ``nav_msgs/Path``; no poses means no forecast for its stamp."""
        try:
            decoded = read_path_orientations(data)
        except ValueError as exc:
            self.diagnostics.set(WARN, self.inputs.forecast_malformed(exc))
            return
        stamp, frame, orientations = decoded
        frame = self.authentic(FORECAST, data, frame)
        if frame is None:
            return
        stamp = self.inputs.forecast(stamp, frame, orientations, self.now_ns())
        if stamp is not None:
            self.try_step(stamp)

    def on_legs(self, data: bytes) -> None:
        """A serialized ``sensor_msgs/JointState``: the six leg lengths [m] and the commands applied."""
        decoded = self.diagnostics.read(read_leg_state, data)
        if decoded is None:
            return
        stamp, frame, names, position, effort = decoded
        frame = self.authentic(LEG_STATE, data, frame)
        if frame is None:
            return
        stamp, first_legs = self.inputs.legs(stamp, frame, names, position, self.now_ns(), effort)
        if stamp is None:
            return
        if first_legs is not None:
            self.controller.reset(first_legs)
        self.try_step(stamp)
        if first_legs is not None:
            self.arm_forecast_deadline()     # samples that came before the legs wait no longer

    def authentic(self, topic: str, data: bytes, frame: bytes) -> bytes | None:
        """The frame id without its tag of a message the gate passes; None (dropped, warned) otherwise."""
        frame, reason = self.gate.frame(topic, data, frame, time.monotonic_ns())
        if frame is None:
            self.diagnostics.set(WARN, self.gate.warning(topic, reason))
        return frame

    # -- the steps ------------------------------------------------------------
    def arm_forecast_deadline(self) -> None:
        """Real time: arm the timer for the oldest sample still waiting, or cancel it if none waits."""
        if self.forecast_deadline is None:
            return
        due_ns = self.schedule.forecast_deadline_ns()
        if due_ns is None:
            self.forecast_deadline.cancel()
        else:
            self.forecast_deadline.at(due_ns)

    def on_forecast_deadline(self) -> None:
        """Samples whose forecast is not in by their stamp + forecast_wait_s run now, as traditional MPC."""
        stamp = self.schedule.expire(self.now_ns())
        if stamp is not None:
            self.try_step(stamp)
        self.arm_forecast_deadline()

    def try_step(self, stamp: int) -> None:
        if self.steps.run(stamp, self.now_ns, self.publish):
            self.arm_forecast_deadline()

    def publish(self, stamp: int, out: ControlOutput, legs: np.ndarray) -> None:
        self.command_pub.publish(self.command_writer.encode(stamp, out.valve, self.signer))
        self.reference_pub.publish(self.trajectory_writer.encode(stamp, out.reference_m.T))
        self.saturation.count(out.valve, out.reference_limited, legs)
        if self.steps.falls_back(out):
            self.diagnostics.set(WARN, 'no usable forecast: traditional MPC')
        elif self.controller.mode == 'mpmpc':
            self.diagnostics.set(OK, 'MPMPC on the forecast')

    def diagnostic_values(self) -> dict:
        return {'mode': self.controller.mode, **self.steps.values(), **self.steps.fallback_values(),
                **self.inputs.values(), **self.gate.counts, **({} if self.guard is None else self.guard.values()),
                **self.saturation.diagnostic_values(), **step_time_values(self.steps.step_ns)}


def main(argv=None) -> int:
    return run_node(ControllerNode, argv)


if __name__ == '__main__':
    sys.exit(main())
