"""``mpmpc-plant``: six HDUs and the upper platform they carry (``plant.model``).

The legs start at rest, stabilising the ship's first true pose. Each step takes the valve command
and the ship's true attitude of one sample (the base moves the hydraulic plant). When it steps and
on what (lockstep: command k and ship pose k step to k+1; real time: a wall-clock tick
``plant.tick_lead_s`` before each sample, holding once commands are silent for
``plant.command_timeout_s``) is :mod:`mpmpc_plant.tick_policy`; the ship samples on the whole periods
of the system clock, so the tick's forward kinematics stays out of the chain's way. Each
``/diagnostics`` report lists the stamp and latency of every command since the previous one, which is
how the launcher measures a run. Every command passes the plant's own guard (``plant.guard.*``:
bound, slew limit, stroke taper).

One command source (:class:`mpmpc_common.command_auth.CommandGate`): a command is used only with the
joint names leg_1..leg_6 and, with a key file (``safety.command_key_file``, set by ``mpmpc-launch``),
a valid MAC of the accepted controller's epoch and a new sequence number; a restarted controller
takes over after ``plant.command_timeout_s`` of silence of the old one. A command for a sample the
plant has passed is stale and dropped. Every dropped command is counted by reason
(``dropped_commands_<reason>``); all but stale ones raise a WARN, at most once a second. Without a key
file (a node run by hand) commands are not authenticated, which the plant says at start. Once a
second, off the chain, it warns if the command topic has another publisher than the controller.

A ship pose is used only if it passes ``mpmpc_common.input_checks``; the others are dropped and
counted by reason (in lockstep, where the chain waits for every sample, one whose stamp is the next
sample's but whose values fail holds the base instead). The base turns at most at
``safety.ship_rate_limit_deg_s`` (``slewed_ship_poses``): a ship turns slower, and a base jumped or
whipped faster drives the legs out of their stroke or breaks the hydraulic plant's integration. The
platform pose is published on this slew-limited base, the one the legs stand on.
"""
from __future__ import annotations

import sys
import time
from collections import deque

import numpy as np
from geometry_msgs.msg import PoseStamped
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import JointState

from mpmpc_common.cdr_codec import JointStateWriter, PoseStampedWriter, read_joint_command, read_pose_stamped
from mpmpc_common.command_auth import ACCEPTED, DROP_REASONS, CommandGate, load_command_key
from mpmpc_common.geometry import PlatformGeometry
from mpmpc_common.input_checks import DropCounts, InputLimits, check_pose, check_stamp, limit_step
from mpmpc_common.kinematics import residual_motion
from mpmpc_common.quaternion import quaternion_from_rpy
from mpmpc_common.ros_interface import (DATA_QOS, LEG_NAMES, LEG_STATE, PLATFORM_POSE, SHIP_TRUE_POSE, VALVE_COMMAND,
                                        WORLD_FRAME, declare_parameters)
from mpmpc_common.node_runtime import OK, WARN, Diagnostics, create_phase_locked_timer, run_node, step_time_values
from mpmpc_plant.command_guard import GuardCounts
from mpmpc_plant.tick_policy import LockstepPairing, TickPolicy
from mpmpc_plant.plants import GuardedPlant, make_plant


class PlantNode(Node):

    def __init__(self, **kwargs):
        super().__init__('hdu_plant', **kwargs)
        params = declare_parameters(self)
        self.params = params
        self.geometry = PlatformGeometry.from_params(params)
        self.depth = params['ship.rotation_centre_depth_m']
        self.sample_ns = int(round(params['timing.sample_time_s'] * 1e9))
        timeout_ns = int(params['plant.command_timeout_s'] * 1e9)
        self.lockstep = self.get_parameter('use_sim_time').value
        self.sequence_ns = self.sample_ns if self.lockstep else None     # lockstep takes each sample in turn
        lead_ns = int(round(params['plant.tick_lead_s'] * 1e9))
        key = load_command_key(params)
        self.gate = CommandGate(key, [name.encode() for name in LEG_NAMES], timeout_ns, self.sample_ns, lead_ns,
                                self.lockstep)
        self.drop_warned_ns: int | None = None           # monotonic time of the last drop said on /diagnostics
        self.extra_publishers = 0
        self.legs_pub = self.create_publisher(JointState, LEG_STATE, DATA_QOS)
        self.pose_pub = self.create_publisher(PoseStamped, PLATFORM_POSE, DATA_QOS)
        self.diagnostics = Diagnostics(self, [self.legs_pub, self.pose_pub], self.diagnostic_values,
                                       params['timing.sample_time_s'])
        # Every message as bytes, without rclpy's message objects (3-5x faster, see cdr_codec).
        self.create_subscription(JointState, VALVE_COMMAND, self.on_command, DATA_QOS, raw=True)
        self.create_subscription(PoseStamped, SHIP_TRUE_POSE, self.on_ship_pose, DATA_QOS, raw=True)
        self.legs_writer = JointStateWriter(LEG_NAMES, ('position', 'velocity'))
        self.pose_writer = PoseStampedWriter(WORLD_FRAME)
        self.plant: GuardedPlant | None = None
        self.limits = InputLimits.from_params(params)
        self.pose_frame = WORLD_FRAME.encode()
        self.last_pose_stamp_ns: int | None = None
        self.dropped = DropCounts(['ship_pose'])
        self.base_attitude = (0.0, 0.0)                             # of the last ship pose, slew-limited
        self.slewed_poses = 0
        self.pairing: LockstepPairing | None = None                 # lockstep, from the first ship pose
        self.ticks = TickPolicy(self.sample_ns, lead_ns, timeout_ns)     # real time
        self.residual = np.zeros(6)
        self.steps = 0
        self.step_ns: deque[int] = deque(maxlen=1000)
        if not self.lockstep:
            create_phase_locked_timer(self, self.sample_ns, self.sample_ns - lead_ns, self.on_tick)
        # The graph watch: half a second away from the diagnostics report, half a sample after a sample.
        create_phase_locked_timer(self, 1_000_000_000, 500_000_000 + self.sample_ns // 2,
                                  self.watch_command_publishers,
                                  Clock(clock_type=ClockType.STEADY_TIME if self.lockstep else ClockType.SYSTEM_TIME))
        if key is None:
            message = 'valve commands not authenticated: safety.command_key_file is empty'
            self.get_logger().warning(message)
            self.diagnostics.set(WARN, message)

    def on_ship_pose(self, data: bytes) -> None:
        """A serialized ``geometry_msgs/PoseStamped``: the ship's true pose."""
        decoded = self.diagnostics.read(read_pose_stamped, data)
        if decoded is None:
            return
        stamp, frame, pose = decoded
        reason = check_stamp(self.limits, stamp, self.get_clock().now().nanoseconds, frame, self.pose_frame,
                             self.last_pose_stamp_ns, self.sequence_ns)
        if reason is not None:
            self.dropped.drop('ship_pose', reason)
            return
        reason, roll, pitch = check_pose(self.limits, pose)
        if reason is not None:           # the base never moves by a pose that is not the ship's
            self.dropped.drop('ship_pose', reason)
            if not self.lockstep:
                return
            roll, pitch = self.base_attitude      # lockstep: the chain waits for this sample; the base holds
                                                  # (level before the first valid pose)
        self.last_pose_stamp_ns = stamp
        if self.plant is None:
            self.plant = make_plant(self.params, (roll, pitch))
            self.base_attitude = (roll, pitch)
            if self.lockstep:
                self.pairing = LockstepPairing(self.sample_ns, stamp)
            self.publish_legs(stamp)
        base, limited = limit_step(self.base_attitude, (roll, pitch), self.limits.base_step_rad)
        self.base_attitude = base
        self.slewed_poses += limited
        if self.pairing is not None:
            self.pairing.add_ship_attitude(stamp, base)
            self.publish_platform(stamp)
            self.step_lockstep()
        else:             # the next tick steps with the latest ship pose
            self.ticks.add_ship_attitude(base)

    def on_command(self, data: bytes) -> None:
        """A serialized ``sensor_msgs/JointState``: valve commands u(k) as efforts, signed in the frame id."""
        if self.plant is None:
            return
        decoded = self.diagnostics.read(read_joint_command, data)
        if decoded is None:
            return
        stamp, tag, names, effort = decoded
        valve = np.frombuffer(effort, dtype='<f8')
        if valve.shape != (6,) or not np.isfinite(valve).all():
            self.diagnostics.set(WARN, 'malformed valve command ignored')
            return
        verdict = self.gate.admit(names, tag, stamp, effort, time.monotonic_ns())
        now = self.get_clock().now().nanoseconds
        if not self.lockstep and verdict in (ACCEPTED, 'stale'):       # the chain's own commands
            self.ticks.command_came(stamp, now, stale=verdict == 'stale')
        if verdict != ACCEPTED:
            if verdict != 'stale':
                self.warn_drop(f'valve command dropped: {verdict.replace("_", " ")}')
            return
        if self.pairing is not None:             # lockstep: command k moves the legs to k+1
            self.pairing.add_command(valve)
            self.step_lockstep()
        else:
            self.ticks.take(valve, stamp, now)

    def warn_drop(self, message: str) -> None:
        """A WARN for a dropped command, at most once a second (a flood must not flood /diagnostics)."""
        now = time.monotonic_ns()
        if self.drop_warned_ns is None or now - self.drop_warned_ns >= 1_000_000_000:
            self.drop_warned_ns = now
            self.diagnostics.set(WARN, message)

    def watch_command_publishers(self) -> None:
        """Once a second: the command topic should have one publisher, the controller."""
        publishers = self.get_publishers_info_by_topic(VALVE_COMMAND)
        self.extra_publishers = max(len(publishers) - 1, 0)
        if self.extra_publishers:
            nodes = ', '.join(sorted(f'{publisher.node_namespace.rstrip("/")}/{publisher.node_name}'
                              for publisher in publishers))
            self.diagnostics.set(WARN, f'{len(publishers)} publishers on {VALVE_COMMAND}: {nodes}')

    def step_lockstep(self) -> None:
        due = self.pairing.next_step()
        if due is not None:
            self.advance(*due)

    def on_tick(self) -> None:
        if self.plant is None:
            return
        now = self.get_clock().now().nanoseconds
        self.gate.ticked(now)                    # commands due at this tick or before are stale from now
        valve, held = self.ticks.tick(now)
        if held and self.ticks.commanded and self.diagnostics.level == OK:
            self.diagnostics.set(WARN, 'valve commands silent: legs held (zero input)')
        elif not held and self.diagnostics.level != OK:
            self.diagnostics.set(OK, 'commands flowing')
        self.advance(valve, self.ticks.ship_attitude, now)

    def advance(self, valve: np.ndarray, ship_attitude: tuple[float, float], stamp_ns: int) -> None:
        start = time.perf_counter_ns()
        self.plant.step(valve, ship_attitude)
        self.step_ns.append(time.perf_counter_ns() - start)
        self.steps += 1
        self.publish_legs(stamp_ns)
        self.publish_platform(stamp_ns)

    def publish_legs(self, stamp_ns: int) -> None:
        lengths = self.plant.lengths_m
        rates = self.plant.leg_velocities_mps
        self.legs_pub.publish(self.legs_writer.encode(stamp_ns, np.concatenate((lengths, rates))))
        if self.pairing is not None:
            self.pairing.add_leg_lengths(stamp_ns, lengths)
            self.gate.stepped_to(stamp_ns)

    def publish_platform(self, stamp_ns: int) -> None:
        """Pose of the upper platform in {g} at ``stamp_ns``, once its legs and ship pose are known.

        Real time: the latest leg state with the ship pose that came since the last tick; a silent
        ship gives no platform pose.
        """
        if self.pairing is not None:
            due = self.pairing.platform_due(stamp_ns)
        else:
            attitude = self.ticks.take_new_ship_attitude()
            due = None if attitude is None else (self.plant.lengths_m, attitude)
        if due is None:
            return
        lengths, attitude = due
        self.residual = residual_motion(self.geometry, lengths, *attitude, self.depth, initial_pose=self.residual)
        x, y, z, roll, pitch, yaw = self.residual.tolist()
        pose = (x, y, z + self.geometry.home_height_m, *quaternion_from_rpy(roll, pitch, yaw))
        self.pose_pub.publish(self.pose_writer.encode(stamp_ns, pose))

    def diagnostic_values(self) -> dict:
        guard_counts = (self.plant.guard.counts if self.plant else GuardCounts()).as_dict()
        return {'steps': self.steps, 'deadline_misses': self.ticks.deadline_misses,
                'hold_steps': self.ticks.holds, 'late_ticks': self.ticks.late_ticks,
                'command_auth': 'off' if self.gate.key is None else 'on',
                'accepted_commands': self.gate.counts[ACCEPTED],
                **{f'dropped_commands_{reason}': self.gate.counts[reason] for reason in DROP_REASONS},
                'command_handovers': self.gate.handovers, 'extra_command_publishers': self.extra_publishers,
                **{f'{reason}_commands': n for reason, n in guard_counts.items()},
                **self.ticks.latency_values(), 'slewed_ship_poses': self.slewed_poses,
                **self.dropped.counts, **step_time_values(self.step_ns)}


def main(argv=None) -> int:
    return run_node(PlantNode, argv)


if __name__ == '__main__':
    sys.exit(main())
