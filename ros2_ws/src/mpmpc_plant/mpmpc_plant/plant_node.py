"""``mpmpc-plant``: six HDUs and the upper platform they carry (``plant.model``).

Plumbing around :class:`mpmpc_plant.plant_core.PlantCore`, which checks the ship poses and valve
commands, steps the plant and computes the platform pose (its docstring and
:mod:`mpmpc_plant.tick_policy` have the rules). In lockstep command k and ship pose k step to k+1; in
real time a wall-clock tick ``plant.tick_lead_s`` before each sample steps, holding once commands
are silent for ``plant.command_timeout_s``; the ship samples on the whole periods of the system
clock, so the tick's forward kinematics stays out of the chain's way. Each ``/diagnostics`` report
lists the stamp and latency of every command since the previous one, which is how the launcher
measures a run. Every command passes the plant's own guard (``plant.guard.*``: bound, slew limit,
stroke taper).

One command source (:class:`mpmpc_common.command_auth.CommandGate`): a command is used only with the
joint names leg_1..leg_6 and, with the run's key (handed over by ``mpmpc-launch``, or a key file
``safety.command_key_file`` for a node run by hand), a valid MAC of the accepted controller's epoch
and a new sequence number; a restarted controller takes over after ``plant.command_timeout_s`` of
silence of the old one. A command for a sample the plant has passed is stale and dropped. Every
dropped command is counted by reason
(``dropped_commands_<reason>``). With the key the ship poses it takes and the leg states and platform
poses it sends are signed too (:class:`mpmpc_common.command_auth.MessageGate`,
``dropped_ship_pose_<reason>``).
Without a key (a node run by hand) commands are not
authenticated, which the plant says at start. Once a second, off the chain, it warns if the command
topic has another publisher than the controller.
"""
from __future__ import annotations

import sys
import time

import numpy as np
from geometry_msgs.msg import PoseStamped
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import JointState

from mpmpc_common.cdr_codec import JointStateWriter, PoseStampedWriter, read_joint_command, read_pose_stamped
from mpmpc_common.command_auth import MessageGate, MessageSigner, node_key, signed_frame
from mpmpc_common.node_runtime import OK, WARN, Diagnostics, create_phase_locked_timer, run_node, step_time_values
from mpmpc_common.ros_interface import (
    DATA_QOS,
    LEG_NAMES,
    LEG_STATE,
    PLATFORM_POSE,
    SHIP_TRUE_POSE,
    VALVE_COMMAND,
    WORLD_FRAME,
    declare_parameters,
)
from mpmpc_plant.plant_core import PlantCore


class PlantNode(Node):

    def __init__(self, command_key=None, **kwargs):
        super().__init__('hdu_plant', **kwargs)
        params = declare_parameters(self)
        self.lockstep = self.get_parameter('use_sim_time').value
        key = node_key(params, command_key)
        # With the run's key: only the ship's signed poses; leg states and platform poses signed (command_auth).
        self.gate = MessageGate(key, {SHIP_TRUE_POSE: 'ship_pose'}, int(params['plant.command_timeout_s'] * 1e9))
        self.sign_legs = self.sign_pose = bytes
        if key is not None:
            self.sign_legs, self.sign_pose = MessageSigner(key, LEG_STATE), MessageSigner(key, PLATFORM_POSE)
        legs_frame, pose_frame = ('', WORLD_FRAME) if key is None else (signed_frame(''), signed_frame(WORLD_FRAME))
        self.extra_publishers = 0
        self.legs_pub = self.create_publisher(JointState, LEG_STATE, DATA_QOS)
        self.pose_pub = self.create_publisher(PoseStamped, PLATFORM_POSE, DATA_QOS)
        self.diagnostics = Diagnostics(self, [self.legs_pub, self.pose_pub], self.diagnostic_values,
                                       params['timing.sample_time_s'])
        # Every message as bytes, without rclpy's message objects (3-5x faster, see cdr_codec).
        # The leg state carries the valve command applied over its sample as efforts; the first, before any
        # step, none (the controller's observer follows what the valves got: mpmpc_controller.stabilizer).
        self.legs_writer = JointStateWriter(LEG_NAMES, ('position', 'velocity', 'effort'), frame_id=legs_frame)
        self.first_legs_writer = JointStateWriter(LEG_NAMES, ('position', 'velocity'), frame_id=legs_frame)
        self.pose_writer = PoseStampedWriter(pose_frame)
        self.core = PlantCore(params, self.lockstep, key, [name.encode() for name in LEG_NAMES], WORLD_FRAME.encode(),
                              self.publish_legs, self.publish_pose)
        self.create_subscription(JointState, VALVE_COMMAND, self.on_command, DATA_QOS, raw=True)
        self.create_subscription(PoseStamped, SHIP_TRUE_POSE, self.on_ship_pose, DATA_QOS, raw=True)
        sample_ns = self.core.sample_ns
        if not self.lockstep:
            create_phase_locked_timer(self, sample_ns, sample_ns - self.core.tick_lead_ns, self.on_tick)
        # The graph watch: half a second away from the diagnostics report, half a sample after a sample.
        create_phase_locked_timer(self, 1_000_000_000, 500_000_000 + sample_ns // 2, self.watch_command_publishers,
                                  Clock(clock_type=ClockType.STEADY_TIME if self.lockstep else ClockType.SYSTEM_TIME))
        if key is None:
            message = ('valve commands and chain messages not authenticated: no run key '
                       '(not started by mpmpc-launch, safety.command_key_file empty)')
            self.get_logger().warning(message)
            self.diagnostics.set(WARN, message)

    def now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    def on_ship_pose(self, data: bytes) -> None:
        """A serialized ``geometry_msgs/PoseStamped``: the ship's true pose."""
        decoded = self.diagnostics.read(read_pose_stamped, data)
        if decoded is None:
            return
        stamp, frame, pose = decoded
        frame, reason = self.gate.frame(SHIP_TRUE_POSE, data, frame, time.monotonic_ns())
        if frame is None:
            self.diagnostics.set(WARN, self.gate.warning(SHIP_TRUE_POSE, reason))
            return
        self.core.ship_pose(stamp, frame, pose, self.now_ns())

    def on_command(self, data: bytes) -> None:
        """A serialized ``sensor_msgs/JointState``: valve commands u(k) as efforts, signed in the frame id."""
        if self.core.plant is None:
            return
        decoded = self.diagnostics.read(read_joint_command, data)
        if decoded is None:
            return
        # Lockstep pairs a command by its stamp alone: only real time reads the clock (~10 us a read).
        warning = self.core.command(*decoded, None if self.lockstep else self.now_ns(), time.monotonic_ns())
        if warning is not None:
            self.diagnostics.set(WARN, warning)

    def on_tick(self) -> None:
        status = self.core.tick(self.now_ns(), self.diagnostics.level == OK)
        if status is not None:
            ok, message = status
            self.diagnostics.set(OK if ok else WARN, message)

    def watch_command_publishers(self) -> None:
        """Once a second: the command topic should have one publisher, the controller."""
        publishers = self.get_publishers_info_by_topic(VALVE_COMMAND)
        self.extra_publishers = max(len(publishers) - 1, 0)
        if self.extra_publishers:
            nodes = ', '.join(sorted(f'{publisher.node_namespace.rstrip("/")}/{publisher.node_name}'
                              for publisher in publishers))
            self.diagnostics.set(WARN, f'{len(publishers)} publishers on {VALVE_COMMAND}: {nodes}')

    def publish_legs(self, stamp_ns: int, leg_state: np.ndarray) -> None:
        writer = self.legs_writer if leg_state.size == self.legs_writer.size else self.first_legs_writer
        self.legs_pub.publish(self.sign_legs(writer.encode(stamp_ns, leg_state)))

    def publish_pose(self, stamp_ns: int, pose: tuple) -> None:
        self.pose_pub.publish(self.sign_pose(self.pose_writer.encode(stamp_ns, pose)))

    def diagnostic_values(self) -> dict:
        return {**self.core.values(), **self.gate.counts, 'extra_command_publishers': self.extra_publishers,
                **step_time_values(self.core.step_ns)}


def main(argv=None) -> int:
    return run_node(PlantNode, argv)


if __name__ == '__main__':
    sys.exit(main())
