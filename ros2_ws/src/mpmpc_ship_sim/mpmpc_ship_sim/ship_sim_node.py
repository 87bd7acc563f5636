"""``mpmpc-ship-sim``: simulated ship motion and IMU at 100 Hz.

Publishes the measured (noisy) roll and pitch as ``sensor_msgs/Imu`` and the
true pose of the lower platform in the inertial frame for evaluation.
Real time: a wall-clock timer firing on the whole periods of the system
clock, so samples fall on the same grid as the other nodes' timers; each tick
publishes the sample of its grid point (``RealTimeSampleClock``).
Lockstep (``use_sim_time``): every sample up to ``/clock``, in order, sample k
at t = k * dt (the clock moves ``timing.lockstep_lead_samples`` at a time).
"""
from __future__ import annotations

import sys

from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu

from mpmpc_common.cdr_codec import ImuWriter, PoseStampedWriter
from mpmpc_common.command_auth import MessageSigner, node_key, signed_frame
from mpmpc_common.kinematics import base_pose_in_inertial
from mpmpc_common.node_runtime import Diagnostics, create_phase_locked_timer, run_node
from mpmpc_common.parameters import ParameterError, measurement_variance
from mpmpc_common.quaternion import quaternion_from_rpy
from mpmpc_common.ros_interface import (
    CLOCK,
    CLOCK_QOS,
    DATA_QOS,
    IMU,
    SHIP_FRAME,
    SHIP_TRUE_POSE,
    WORLD_FRAME,
    declare_parameters,
    step_from_time,
)
from mpmpc_ship_sim.imu import ImuSensor
from mpmpc_ship_sim.rao_table import RaoTableError
from mpmpc_ship_sim.sample_clock import RealTimeSampleClock
from mpmpc_ship_sim.ship_motion import ShipMotion, ship_rngs
from mpmpc_ship_sim.ship_samples import ShipSamples


class ShipSimNode(Node):
    """Ship motion + IMU; sample k is the ship at t = k * dt, whatever the clock."""

    def __init__(self, command_key=None, **kwargs):
        super().__init__('ship_sim', **kwargs)
        params = declare_parameters(self)
        # With the run's key both streams are signed in their frame ids (mpmpc_common.command_auth).
        key = node_key(params, command_key)
        self.sign_imu = self.sign_pose = bytes
        # safety.imu_source driver: /imu stands for a real IMU driver's, which cannot sign (the true pose still is).
        driver_imu = params['safety.imu_source'] == 'driver'
        if key is not None:
            self.sign_pose = MessageSigner(key, SHIP_TRUE_POSE)
            self.sign_imu = bytes if driver_imu else MessageSigner(key, IMU)
        frame = signed_frame if key is not None else str
        self.dt = params['timing.sample_time_s']
        self.dt_ns = int(round(self.dt * 1e9))
        self.depth = params['ship.rotation_centre_depth_m']
        ship_rng, imu_rng = ship_rngs(params['sea.seed'])
        try:
            self.ship = ShipSamples(ShipMotion.from_params(params, ship_rng), self.dt)
        except RaoTableError as exc:
            raise ParameterError('ship.rao_file', str(exc)) from None
        self.imu = ImuSensor.from_params(params, imu_rng)
        variance = measurement_variance(params)
        # Serialized directly (see cdr_codec). Yaw is not measured: a huge variance says so
        # (REP-145 style); rates and accelerations are not provided (-1).
        not_provided = [-1.0] + [0.0] * 8
        imu_frame = SHIP_FRAME if driver_imu else frame(SHIP_FRAME)
        self.imu_writer = ImuWriter(imu_frame, [variance, 0.0, 0.0, 0.0, variance, 0.0, 0.0, 0.0, 1e6],
                                    not_provided, not_provided)
        self.pose_writer = PoseStampedWriter(frame(WORLD_FRAME))
        self.imu_pub = self.create_publisher(Imu, IMU, DATA_QOS)
        self.pose_pub = self.create_publisher(PoseStamped, SHIP_TRUE_POSE, DATA_QOS)
        self.diagnostics = Diagnostics(self, [self.imu_pub, self.pose_pub], self.diagnostic_values,
                                       params['timing.sample_time_s'])
        self.step = 0                      # the next sample in lockstep
        self.published = 0
        self.lockstep = self.get_parameter('use_sim_time').value
        # A late tick publishes the samples it missed while their receivers still take them (stamp_past_s),
        # a sample short of it for the tick's phase in its period and one for the delivery of the backlog.
        past_ns = int(round(params['safety.stamp_past_s'] * 1e9))
        self.sample_clock = RealTimeSampleClock(self.dt_ns, max(past_ns // self.dt_ns - 2, 0))
        if self.lockstep:
            self.create_subscription(Clock, CLOCK, self.on_clock, CLOCK_QOS)
        else:
            create_phase_locked_timer(self, self.dt_ns, 0, self.on_tick)

    def on_clock(self, msg: Clock) -> None:
        k = step_from_time(msg.clock, self.dt)
        while self.step <= k:              # each sample once, in order, up to the clock
            self.publish_sample(self.step, self.step * self.dt_ns)
            self.step += 1

    def on_tick(self) -> None:
        for k, stamp in self.sample_clock.tick(self.get_clock().now().nanoseconds):
            self.publish_sample(k, stamp)

    def publish_sample(self, k: int, stamp: int) -> None:
        roll, pitch = self.ship.attitude(k)
        measured = self.imu.output_orientation(roll, pitch, k, self.ship.attitude)   # imu.latency_samples late
        self.imu_pub.publish(self.sign_imu(self.imu_writer.encode(stamp, measured)))   # first: it starts the chain
        position, _ = base_pose_in_inertial(roll, pitch, self.depth)
        self.pose_pub.publish(self.sign_pose(self.pose_writer.encode(
            stamp, [*position.tolist(), *quaternion_from_rpy(roll, pitch)])))
        self.published += 1

    def diagnostic_values(self) -> dict:
        values = {'samples': self.published, 'lockstep': self.lockstep}
        if not self.lockstep and self.sample_clock.first_stamp_ns is not None:
            # The launcher places a run's samples in the sea by these (sample k at t = k * dt).
            values['first_sample_stamp_ns'] = self.sample_clock.first_stamp_ns
            values['late_samples'] = self.sample_clock.late
            values['skipped_samples'] = self.sample_clock.skipped
        return values

def main(argv=None) -> int:
    return run_node(ShipSimNode, argv)


if __name__ == '__main__':
    sys.exit(main())
