"""``mpmpc-plant``: six HDUs and the upper platform they carry (``plant.model``).

The legs start at rest, stabilising the ship's first true pose. Each step takes
the valve command and the ship's true attitude of one sample (the base moves
the hydraulic plant). Lockstep (``use_sim_time``): the command of sample k
advances the plant to k+1 once the ship pose of k is in too. Real
time: a 100 Hz wall-clock timer advances it with the latest command and ship pose,
``plant.tick_lead_s`` before each sample (the ship samples on the whole periods
of the system clock): the command of sample k, in by then, moves the legs to
k+1 as in lockstep, the leg state is ready for sample k+1, and the tick's
forward kinematics stays out of the chain's way. After
``plant.command_timeout_s`` without a command the valves go to zero and the legs
hold.
A command is due at the tick that applies it (``input_checks.command_deadline_ns``,
the rule the controller skips late samples by); one that comes later is a missed
deadline, stale and dropped (applied a sample late it would only make a late tick). A tick that applies a command stamped a
sample or more before it (its sample's command came after the tick, or the
tick itself was late) counts in ``late_ticks``. Each ``/diagnostics`` report lists the stamp and latency of every
command since the previous one, which is how the launcher measures a run.
Every command passes the plant's own guard (``plant.guard.*``: bound, slew limit, stroke taper).

One command source (:class:`mpmpc_common.command_auth.CommandGate`): a command
is used only with the joint names leg_1..leg_6 and, with a key file
(``safety.command_key_file``, set by ``mpmpc-launch``), a valid MAC of the
accepted controller's epoch and a new sequence number; a restarted controller
takes over after ``plant.command_timeout_s`` of silence of the old one. A
command for a sample the plant has passed is stale: lockstep, a stamp other
than the present leg state's; real time, one stamped before the newest
command used, or that comes after the tick due to apply it. Every dropped
command is counted by reason (``dropped_commands_<reason>``); all but stale
ones raise a WARN, at most once a second. Latencies and deadline misses are
measured on the authentic commands, stale ones included. Without a key file
(a node run by hand) commands are not authenticated, which the plant says at
start. Once a second, off the chain, it counts the publishers of the command
topic and warns if another than the controller's is there.

A ship pose is used only if it passes ``mpmpc_common.input_checks`` (stamp window, ``world``
frame, finite, a unit quaternion in the attitude envelope, newer than the last); the others are
dropped and counted by reason (in lockstep, where the chain waits for every sample, one whose
stamp is the next sample's but whose values fail holds the base instead). The base turns at most at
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

from mpmpc_common import ros_interface as ri
from mpmpc_common.cdr_codec import JointStateWriter, PoseStampedWriter, read_joint_command, read_pose_stamped
from mpmpc_common.command_auth import ACCEPTED, DROP_REASONS, CommandGate, load_command_key
from mpmpc_common.geometry import PlatformGeometry
from mpmpc_common.input_checks import DropCounts, InputLimits, check_pose, check_stamp, is_stale, limit_step
from mpmpc_common.kinematics import residual_motion
from mpmpc_common.quaternion import quaternion_from_rpy as quaternion_xyzw
from mpmpc_common.node_runtime import OK, WARN, Diagnostics, create_phase_locked_timer, run_node, step_time_values
from mpmpc_plant.command_guard import GuardCounts
from mpmpc_plant.plants import GuardedPlant, make_plant


class PlantNode(Node):

    def __init__(self, **kwargs):
        super().__init__('hdu_plant', **kwargs)
        p = ri.declare_parameters(self)
        self.params = p
        self.geometry = PlatformGeometry.from_params(p)
        self.depth = p['ship.rotation_centre_depth_m']
        self.dt_ns = int(round(p['timing.sample_time_s'] * 1e9))
        self.timeout_ns = int(p['plant.command_timeout_s'] * 1e9)
        self.lockstep = self.get_parameter('use_sim_time').value
        self.sequence_ns = self.dt_ns if self.lockstep else None     # lockstep takes each sample in turn
        self.lead_ns = lead_ns = int(round(p['plant.tick_lead_s'] * 1e9))
        key = load_command_key(p)
        self.gate = CommandGate(key, [name.encode() for name in ri.LEG_NAMES], self.timeout_ns, self.dt_ns,
                                lead_ns, self.lockstep)
        self.drop_warned_ns: int | None = None           # monotonic time of the last drop said on /diagnostics
        self.extra_publishers = 0
        self.legs_pub = self.create_publisher(JointState, ri.LEG_STATE, ri.DATA_QOS)
        self.pose_pub = self.create_publisher(PoseStamped, ri.PLATFORM_POSE, ri.DATA_QOS)
        self.diagnostics = Diagnostics(self, [self.legs_pub, self.pose_pub], self.diagnostic_values,
                                       p['timing.sample_time_s'])
        # Every message as bytes, without rclpy's message objects (3-5x faster, see cdr_codec).
        self.create_subscription(JointState, ri.VALVE_COMMAND, self.on_command, ri.DATA_QOS, raw=True)
        self.create_subscription(PoseStamped, ri.SHIP_TRUE_POSE, self.on_ship_pose, ri.DATA_QOS, raw=True)
        self.legs_writer = JointStateWriter(ri.LEG_NAMES, ('position', 'velocity'))
        self.pose_writer = PoseStampedWriter(ri.WORLD_FRAME)
        self.plant: GuardedPlant | None = None
        self.limits = InputLimits.from_params(p)
        self.pose_frame = ri.WORLD_FRAME.encode()
        self.last_pose_stamp_ns: int | None = None
        self.dropped = DropCounts(['ship_pose'])
        self.base_attitude = (0.0, 0.0)                             # of the last ship pose, slew-limited
        self.slewed_poses = 0
        self.stamp_ns = 0                       # stamp of the present leg state
        self.ship_attitude: dict[int, tuple[float, float]] = {}     # lockstep: stamp -> roll, pitch
        self.leg_lengths: dict[int, np.ndarray] = {}                # lockstep: stamp -> lengths [m]
        self.pending_command: np.ndarray | None = None              # lockstep: command of stamp_ns
        self.new_ship_attitude: tuple[float, float] | None = None   # real time: since the last tick
        self.ship_attitude_now = (0.0, 0.0)                         # real time: the latest
        self.residual = np.zeros(6)
        self.command = np.zeros(6)
        self.command_arrival_ns: int | None = None
        self.command_stamp_ns = 0
        self.steps = self.deadline_misses = self.holds = self.late_ticks = 0
        self.latency_ns: deque[int] = deque(maxlen=1000)
        self.arrivals: list[tuple[int, int]] = []  # (stamp, latency) [ns] of the commands since the last report
        self.step_ns: deque[int] = deque(maxlen=1000)
        if not self.lockstep:
            create_phase_locked_timer(self, self.dt_ns, self.dt_ns - lead_ns, self.on_tick)
        # The graph watch: half a second away from the diagnostics report, half a sample after a sample.
        create_phase_locked_timer(self, 1_000_000_000, 500_000_000 + self.dt_ns // 2, self.watch_command_publishers,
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
            self.stamp_ns = stamp
            self.publish_legs()
        base, limited = limit_step(self.base_attitude, (roll, pitch), self.limits.base_step_rad)
        self.base_attitude = base
        self.slewed_poses += limited
        if self.lockstep:
            self.ship_attitude[stamp] = base
            self.publish_platform(stamp)
            self.step_lockstep()
        else:             # the next tick steps with the latest ship pose
            self.new_ship_attitude = self.ship_attitude_now = base

    def on_command(self, data: bytes) -> None:
        """A serialized ``sensor_msgs/JointState``: valve commands u(k) as efforts, signed in the frame id."""
        if self.plant is None:
            return
        decoded = self.diagnostics.read(read_joint_command, data)
        if decoded is None:
            return
        stamp, tag, names, effort = decoded
        u = np.frombuffer(effort, dtype='<f8')
        if u.shape != (6,) or not np.isfinite(u).all():
            self.diagnostics.set(WARN, 'malformed valve command ignored')
            return
        verdict = self.gate.admit(names, tag, stamp, effort, time.monotonic_ns())
        now = self.get_clock().now().nanoseconds
        if not self.lockstep and verdict in (ACCEPTED, 'stale'):       # the chain's own commands
            self.latency_ns.append(now - stamp)
            self.arrivals.append((stamp, now - stamp))
            # Late for its tick (stale there) or past the deadline the controller keeps: one rule.
            self.deadline_misses += verdict == 'stale' or is_stale(stamp, now, self.dt_ns, self.lead_ns)
        if verdict != ACCEPTED:
            if verdict != 'stale':
                self.warn_drop(f'valve command dropped: {verdict.replace("_", " ")}')
            return
        if not self.lockstep:
            self.command, self.command_arrival_ns, self.command_stamp_ns = u, now, stamp
        else:                                    # lockstep: command k moves the legs to k+1
            self.pending_command = u
            self.step_lockstep()

    def warn_drop(self, message: str) -> None:
        """A WARN for a dropped command, at most once a second (a flood must not flood /diagnostics)."""
        now = time.monotonic_ns()
        if self.drop_warned_ns is None or now - self.drop_warned_ns >= 1_000_000_000:
            self.drop_warned_ns = now
            self.diagnostics.set(WARN, message)

    def watch_command_publishers(self) -> None:
        """Once a second: the command topic should have one publisher, the controller."""
        publishers = self.get_publishers_info_by_topic(ri.VALVE_COMMAND)
        self.extra_publishers = max(len(publishers) - 1, 0)
        if self.extra_publishers:
            nodes = ', '.join(sorted(f'{p.node_namespace.rstrip("/")}/{p.node_name}' for p in publishers))
            self.diagnostics.set(WARN, f'{len(publishers)} publishers on {ri.VALVE_COMMAND}: {nodes}')

    def step_lockstep(self) -> None:
        """Command k and the ship pose of k make the step to k+1, whichever comes first."""
        attitude = self.ship_attitude.get(self.stamp_ns)
        if self.pending_command is None or attitude is None:
            return
        u, self.pending_command = self.pending_command, None
        done = self.stamp_ns
        self.advance(u, attitude, done + self.dt_ns)
        for old in [s for s in self.ship_attitude if s <= done]:
            del self.ship_attitude[old]

    def on_tick(self) -> None:
        if self.plant is None:
            return
        now = self.get_clock().now().nanoseconds
        self.gate.ticked(now)                    # commands due at this tick or before are stale from now
        if self.command_arrival_ns is None or now - self.command_arrival_ns > self.timeout_ns:
            if self.command_arrival_ns is not None and self.diagnostics.level == OK:
                self.diagnostics.set(WARN, 'valve commands silent: legs held (zero input)')
            self.holds += 1
            u = np.zeros(6)
        else:
            if self.diagnostics.level != OK:
                self.diagnostics.set(OK, 'commands flowing')
            u = self.command
            # The tick before sample k+1 is due to apply command k, stamped less than a sample ago.
            self.late_ticks += int(now - self.command_stamp_ns >= self.dt_ns)
        self.advance(u, self.ship_attitude_now, now)

    def advance(self, u: np.ndarray, ship_attitude: tuple[float, float], stamp_ns: int) -> None:
        start = time.perf_counter_ns()
        self.plant.step(u, ship_attitude)
        self.step_ns.append(time.perf_counter_ns() - start)
        self.steps += 1
        self.stamp_ns = stamp_ns
        self.publish_legs()
        self.publish_platform(stamp_ns)

    def publish_legs(self) -> None:
        lengths = self.plant.lengths_m
        rates = self.plant.leg_velocities_mps
        self.legs_pub.publish(self.legs_writer.encode(self.stamp_ns, np.concatenate((lengths, rates))))
        if self.lockstep:
            self.leg_lengths[self.stamp_ns] = lengths
            self.gate.stepped_to(self.stamp_ns)

    def publish_platform(self, stamp_ns: int) -> None:
        """Pose of the upper platform in {g} at ``stamp_ns``, once its legs and ship pose are known.

        Lockstep: the ship pose of a sample can come before or after the plant
        has stepped to it (they come from different processes), so both wait
        here by stamp. Real time: the latest leg state with the ship pose that
        came since the last tick; a silent ship gives no platform pose.
        """
        if self.lockstep:
            if stamp_ns not in self.leg_lengths or stamp_ns not in self.ship_attitude:
                return
            lengths, attitude = self.leg_lengths[stamp_ns], self.ship_attitude[stamp_ns]
            for old in [s for s in self.leg_lengths if s <= stamp_ns]:    # this stamp and older are done
                del self.leg_lengths[old]
            # The ship pose of this stamp is kept for the step from it (step_lockstep prunes it).
            for old in [s for s in self.ship_attitude if s < stamp_ns]:
                del self.ship_attitude[old]
        elif self.new_ship_attitude is None:      # no new ship pose since the last tick: no new pose
            return
        else:
            lengths, attitude = self.plant.lengths_m, self.new_ship_attitude
            self.new_ship_attitude = None
        self.residual = residual_motion(self.geometry, lengths, *attitude, self.depth, initial_pose=self.residual)
        x, y, z, roll, pitch, yaw = self.residual.tolist()
        pose = (x, y, z + self.geometry.home_height_m, *quaternion_xyzw(roll, pitch, yaw))
        self.pose_pub.publish(self.pose_writer.encode(stamp_ns, pose))

    def diagnostic_values(self) -> dict:
        lat = np.fromiter(self.latency_ns, dtype=float, count=len(self.latency_ns)) if self.latency_ns else [0.0]
        p50, p99 = np.percentile(lat, (50, 99)) / 1e6
        arrivals, self.arrivals = self.arrivals, []
        guard_counts = (self.plant.guard.counts if self.plant else GuardCounts()).as_dict()
        return {'steps': self.steps, 'deadline_misses': self.deadline_misses,
                'command_latencies_ns': ' '.join(f'{stamp}:{latency}' for stamp, latency in arrivals),
                'hold_steps': self.holds, 'late_ticks': self.late_ticks,
                'command_auth': 'off' if self.gate.key is None else 'on',
                'accepted_commands': self.gate.counts[ACCEPTED],
                **{f'dropped_commands_{reason}': self.gate.counts[reason] for reason in DROP_REASONS},
                'command_handovers': self.gate.handovers, 'extra_command_publishers': self.extra_publishers,
                **{f'{reason}_commands': n for reason, n in guard_counts.items()},
                'latency_ms_p50': float(p50), 'latency_ms_p99': float(p99), 'slewed_ship_poses': self.slewed_poses,
                **self.dropped.counts,
                **step_time_values(self.step_ns)}


def main(argv=None) -> int:
    return run_node(PlantNode, argv)


if __name__ == '__main__':
    sys.exit(main())
