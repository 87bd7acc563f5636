"""``mpmpc-controller``: inverse kinematics + six MPC loops at 100 Hz.

Step k runs once the IMU sample k and its forecast (same stamp) are both in;
in lockstep it also waits for the leg state of sample k, in real time it uses
the latest. If the predictor is silent for longer than
``predictor.stale_timeout_s``, or its forecast for k is empty, step k runs as
traditional MPC on the IMU sample and ``/diagnostics`` says so; so do the
samples still waiting for a forecast when a later one steps. In real time a
forecast not in by ``controller.forecast_wait_s`` after its IMU stamp is not
waited for: the sample runs as traditional MPC, so a slow or stalled predictor
costs prediction, never the command's deadline. Likewise in real time an
MPMPC step whose forecast is usable does not wait for its IMU sample (which it
needs only to fall back on): a reliable stream holds every later sample back
until a lost one is repaired, ~100 ms here, and the command must not wait for
that (``imu_late_steps``). Commands still go out in sample order. With a
key file (``safety.command_key_file``) every command is signed in its frame
id with this controller's epoch (random per start), a sequence number and a
MAC (:mod:`mpmpc_common.command_auth`), which the plant checks.

Every input passes ``mpmpc_common.input_checks`` first (stamp window around the
node's clock, frame, finite and plausible values, newer than the last used);
the others are dropped, counted by reason, and never make a step, so the loops
step exactly once per valid sample stamp. In lockstep only the sample after
the last one is taken, and an IMU sample whose stamp passes but whose values
do not is answered all the same (the chain waits for its command), on the
forecast or else on the last valid attitude. A forecast whose stamp and frame
pass but whose poses do not is no forecast: its sample runs as traditional MPC.
In real time a sample whose deadline (the plant's tick that applies its
command, ``plant.tick_lead_s`` before the next sample) has passed when it
would be answered is skipped (``stale_samples``): after a stall only the
present samples are answered, never a burst of late ones. Over every sample
period without a step (skipped, dropped or lost) the plant held its last
command, so the loops' model advances over each with a zero input increment
before the next step.
"""
from __future__ import annotations

import sys
import time
from collections import deque

import numpy as np
from nav_msgs.msg import Path
from rclpy.node import Node
from sensor_msgs.msg import Imu, JointState
from trajectory_msgs.msg import JointTrajectory

from mpmpc_common import ros_interface as ri
from mpmpc_common.cdr_codec import (JointStateWriter, JointTrajectoryWriter, read_imu_orientation,
                                    read_joint_positions, read_path_orientations)
from mpmpc_common.command_auth import TAG_BYTES, CommandSigner, load_command_key
from mpmpc_common.input_checks import (DropCounts, InputLimits, check_forecast, check_leg_state, check_orientation,
                                       check_stamp, held_periods, is_stale, valves_closed)
from mpmpc_common.node_runtime import OK, WARN, Diagnostics, OneShotTimer, run_node, step_time_values
from mpmpc_controller.saturation import SaturationCounter, SaturationLimits
from mpmpc_controller.stabilizer import StabilizerController


class ControllerNode(Node):

    def __init__(self, **kwargs):
        super().__init__('stabilizer_controller', **kwargs)
        p = ri.declare_parameters(self)
        self.dt_ns = int(round(p['timing.sample_time_s'] * 1e9))
        self.command_timeout_ns = int(p['plant.command_timeout_s'] * 1e9)      # then the plant closes its valves
        self.stale_ns = int(p['predictor.stale_timeout_s'] * 1e9)
        self.controller = StabilizerController.from_params(p)
        self.saturation = SaturationCounter(SaturationLimits.from_params(p))
        self.lockstep = self.get_parameter('use_sim_time').value
        self.sequence_ns = self.dt_ns if self.lockstep else None     # lockstep takes each sample in turn
        self.tick_lead_ns = int(round(p['plant.tick_lead_s'] * 1e9))   # the plant's tick: the deadline
        self.command_pub = self.create_publisher(JointState, ri.VALVE_COMMAND, ri.DATA_QOS)
        self.reference_pub = self.create_publisher(JointTrajectory, ri.LEG_REFERENCE, ri.DATA_QOS)
        self.diagnostics = Diagnostics(self, [self.command_pub, self.reference_pub], self.diagnostic_values,
                                       p['timing.sample_time_s'])
        # Every message as bytes, without rclpy's message objects (3-10x faster, see cdr_codec).
        self.trajectory_writer = JointTrajectoryWriter(
            ri.LEG_NAMES, [j * self.dt_ns for j in range(1, self.controller.horizon + 1)])
        key = load_command_key(p)
        self.signer = None if key is None else CommandSigner(key)
        self.command_writer = JointStateWriter(ri.LEG_NAMES, ('effort',), 0 if key is None else TAG_BYTES)
        self.create_subscription(Imu, ri.IMU, self.on_imu, ri.DATA_QOS, raw=True)
        self.create_subscription(Path, ri.FORECAST, self.on_forecast, ri.DATA_QOS, raw=True)
        self.create_subscription(JointState, ri.LEG_STATE, self.on_legs, ri.DATA_QOS, raw=True)
        self.imu: dict[int, np.ndarray | None] = {}   # stamp -> measured roll, pitch (lockstep: None if invalid)
        self.forecasts: dict[int, np.ndarray | None] = {}
        self.legs: dict[int, np.ndarray] = {}
        self.latest_legs: np.ndarray | None = None
        self.last_attitude: np.ndarray | None = None  # of the last IMU sample used
        self.last_forecast_arrival: int | None = None
        self.limits = InputLimits.from_params(p)
        self.dropped = DropCounts(['imu', 'forecast', 'leg_state'])
        self.imu_frame, self.forecast_frame = ri.SHIP_FRAME.encode(), ri.WORLD_FRAME.encode()
        self.leg_names = tuple(name.encode() for name in ri.LEG_NAMES)
        self.last_imu_stamp = self.last_forecast_stamp = self.last_legs_stamp = -1    # of the last used
        self.done = -1                                 # stamp of the last sample answered or skipped
        self.last_stepped: int | None = None           # stamp of the last step run
        self.steps = self.fallback_steps = self.bad_forecasts = self.bad_stamps = 0
        self.stale_samples = self.held_samples = 0
        self.step_ns: deque[int] = deque(maxlen=1000)
        self.late_forecasts = self.imu_late_steps = 0
        # Real time: a sample's command is due before the next sample, so its forecast is waited for
        # until forecast_wait_s after its stamp (the stamps are wall-clock time). One timer, armed for
        # the oldest waiting sample; lockstep always waits.
        self.wait_ns = int(round(p['controller.forecast_wait_s'] * 1e9))
        self.forecast_deadline = None if self.lockstep else OneShotTimer(self, self.on_forecast_deadline)

    # -- inputs ---------------------------------------------------------------
    def on_imu(self, data: bytes) -> None:
        """A serialized ``sensor_msgs/Imu``."""
        decoded = self.diagnostics.read(read_imu_orientation, data)
        if decoded is None:
            return
        stamp, frame, q = decoded
        if not ri.stamp_is_valid(stamp):        # its command could not be stamped
            self.bad_stamps += 1
            self.diagnostics.set(WARN, 'IMU sample with an invalid stamp dropped')
            return
        now = self.get_clock().now().nanoseconds
        # Newer than the last sample used and than the last answered (on its forecast alone).
        reason = check_stamp(self.limits, stamp, now, frame, self.imu_frame, max(self.last_imu_stamp, self.done),
                             self.sequence_ns)
        if reason is not None:
            self.dropped.drop('imu', reason)
            return
        reason, roll, pitch = check_orientation(self.limits, q)
        if reason is None:
            measured = self.last_attitude = np.array([roll, pitch])
        else:
            self.dropped.drop('imu', reason)
            if not self.lockstep:              # real time: the plant holds the last command over it
                return
            # Lockstep: the chain waits for this sample's command, so it is answered without its
            # measurement, on the forecast or else on the last valid attitude.
            measured = None
        self.last_imu_stamp = stamp
        self.imu[stamp] = measured
        now = self.get_clock().now().nanoseconds
        predictor_silent = (self.last_forecast_arrival is None and not self.lockstep) or (
            self.last_forecast_arrival is not None and now - self.last_forecast_arrival > self.stale_ns)
        if predictor_silent and stamp not in self.forecasts:
            self.forecasts[stamp] = None
            self.diagnostics.set(WARN, 'forecast missing: traditional MPC')
        self.try_step(stamp)
        if stamp > self.done:
            self.schedule_forecast_deadline()

    def schedule_forecast_deadline(self) -> None:
        """Real time: arm the timer for the oldest sample still waiting, or cancel it if none waits."""
        if self.forecast_deadline is None:
            return
        waiting = [s for s in self.imu if s > self.done]
        if not waiting:
            self.forecast_deadline.cancel()
            return
        self.forecast_deadline.at(min(waiting) + self.wait_ns)

    def on_forecast_deadline(self) -> None:
        """Samples whose forecast is not in by their stamp + forecast_wait_s run now, as traditional MPC.

        Each sample is judged by its own stamp, so a firing queued before the timer was re-armed
        for a newer sample changes nothing.
        """
        if self.latest_legs is None:          # nothing can step before the first leg state, which re-arms
            return
        now = self.get_clock().now().nanoseconds
        due = [s for s in self.imu if self.done < s <= now - self.wait_ns]
        if due:
            self.late_forecasts += sum(s not in self.forecasts for s in due)
            self.forecasts.setdefault(max(due), None)
            self.try_step(max(due))            # the earlier ones are answered on the way, in order
        self.schedule_forecast_deadline()

    def on_forecast(self, data: bytes) -> None:
        """A serialized ``nav_msgs/Path``; no poses means no forecast for its stamp.

        A malformed one is dropped and counted; a stream of them reads as a silent predictor.
        """
        try:
            stamp, frame, orientations = read_path_orientations(data)
        except ValueError as exc:
            self.bad_forecasts += 1
            self.diagnostics.set(WARN, f'malformed forecast ignored: {exc}')
            return
        now = self.get_clock().now().nanoseconds
        reason = check_stamp(self.limits, stamp, now, frame, self.forecast_frame,
                             max(self.last_forecast_stamp, self.done), self.sequence_ns)
        if reason is not None:
            self.dropped.drop('forecast', reason)
            if reason == 'not_newer':          # a late forecast: the predictor is alive all the same
                self.last_forecast_arrival = now
            return
        self.last_forecast_arrival = now
        self.last_forecast_stamp = stamp
        measured = self.imu.get(stamp)
        reason, attitudes = check_forecast(self.limits, orientations,
                                           self.last_attitude if measured is None else measured)
        if reason is not None:                 # no forecast for this sample: traditional MPC at once
            self.dropped.drop('forecast', reason)
        self.forecasts[stamp] = attitudes
        self.try_step(stamp)

    def on_legs(self, data: bytes) -> None:
        """A serialized ``sensor_msgs/JointState``: the six leg lengths [m]; anything else is dropped."""
        decoded = self.diagnostics.read(read_joint_positions, data)
        if decoded is None:
            return
        stamp, frame, names, position = decoded
        reason = check_stamp(self.limits, stamp, self.get_clock().now().nanoseconds, frame, b'', self.last_legs_stamp,
                             self.sequence_ns)
        if reason is None:
            reason = check_leg_state(self.limits, names, self.leg_names, position)
        if reason is not None:
            self.dropped.drop('leg_state', reason)
            return
        self.last_legs_stamp = stamp
        legs = np.array(position)
        first = self.latest_legs is None
        if first:
            self.controller.reset(legs)
        self.latest_legs = legs
        if self.lockstep:                      # real time steps on the latest leg state
            self.legs[stamp] = legs
        self.try_step(stamp)
        if first:
            self.schedule_forecast_deadline()     # samples that came before the legs wait no longer

    # -- the step -------------------------------------------------------------
    def try_step(self, stamp: int) -> None:
        if stamp <= self.done or stamp not in self.forecasts:
            return
        # Real time: older samples still waiting are answered first, in order. One without its IMU
        # sample can be answered only on a usable forecast (an empty Path of a sample whose IMU
        # sample never came, the predictor's stale mark, answers nothing).
        waiting = {s for s in (*self.imu, *self.forecasts) if self.done < s < stamp}
        needs_imu = {s for s in waiting if s not in self.imu and not self.controller.uses(self.forecasts[s])}
        if stamp not in self.imu:
            # A usable forecast answers its sample without the late IMU sample, unless an older one
            # needs its own.
            if self.lockstep or not self.controller.uses(self.forecasts[stamp]) or needs_imu:
                return
        if self.lockstep:
            if stamp not in self.legs:
                return
            legs = self.legs[stamp]
        elif self.latest_legs is None:
            return
        else:
            legs = self.latest_legs
            # Those waiting for a forecast that will not come in time (a stalled or silent
            # predictor) run as traditional MPC: the loops step once per sample, and no sample
            # goes without its command.
            for older in sorted(waiting - needs_imu):
                self.step(older, legs, self.forecasts.get(older))
        self.step(stamp, legs, self.forecasts[stamp])
        for book in (self.imu, self.forecasts, self.legs):     # forget what is older than this step
            for old in [s for s in book if s <= stamp]:
                del book[old]
        self.schedule_forecast_deadline()

    def step(self, stamp: int, legs: np.ndarray, forecast: np.ndarray | None) -> None:
        if not self.lockstep:
            if is_stale(stamp, self.get_clock().now().nanoseconds, self.dt_ns, self.tick_lead_ns):
                self.stale_samples += 1        # its command could only be late: the plant holds the last
                self.done = stamp
                return
            self.hold_over_gap(stamp, legs)
        self.imu_late_steps += stamp not in self.imu
        start = time.perf_counter_ns()
        measured = self.imu.get(stamp)
        if measured is None:          # not in yet (real time) or invalid (lockstep): the last valid one
            measured = self.last_attitude if self.last_attitude is not None else np.zeros(2)
        out = self.controller.step(legs, measured, forecast)
        self.step_ns.append(time.perf_counter_ns() - start)
        self.publish(stamp, out)
        self.saturation.count(out.valve, out.reference_limited, legs)
        self.done = self.last_stepped = stamp
        self.steps += 1
        if self.controller.mode == 'mpmpc':
            if out.used_forecast:
                self.diagnostics.set(OK, 'MPMPC on the forecast')
            else:
                self.fallback_steps += 1
                self.diagnostics.set(WARN, 'no usable forecast: traditional MPC')

    def hold_over_gap(self, stamp: int, legs: np.ndarray) -> None:
        """Real time: advance the loops with du = 0 over the sample periods since the last step, or
        restart them from rest if the gap was long enough for the plant to close its valves."""
        if self.last_stepped is None:
            return
        held = held_periods(stamp - self.last_stepped, self.dt_ns)
        if valves_closed(held, self.dt_ns, self.command_timeout_ns):
            self.controller.reset(legs)
        else:
            for _ in range(held):
                self.controller.hold(legs)
        self.held_samples += held

    def publish(self, stamp: int, out) -> None:
        self.command_pub.publish(self.command_writer.encode(stamp, out.valve, self.signer))
        self.reference_pub.publish(self.trajectory_writer.encode(stamp, out.reference_m.T))

    def diagnostic_values(self) -> dict:
        return {'mode': self.controller.mode, 'steps': self.steps,
                'fallback_steps': self.fallback_steps,
                'bad_forecasts': self.bad_forecasts, 'bad_stamps': self.bad_stamps,
                'late_forecasts': self.late_forecasts, 'imu_late_steps': self.imu_late_steps,
                'stale_samples': self.stale_samples, 'held_samples': self.held_samples, **self.dropped.counts,
                **self.saturation.diagnostic_values(),
                **step_time_values(self.step_ns)}


def main(argv=None) -> int:
    return run_node(ControllerNode, argv)


if __name__ == '__main__':
    sys.exit(main())
