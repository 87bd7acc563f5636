"""The plant between its inputs and its outputs (no rclpy; stamps and times in ns).

The legs start at rest, stabilising the ship's first valid pose. Each step takes the valve command
and the ship's true attitude of one sample (the base moves the hydraulic plant); when it steps and
on what is :mod:`mpmpc_plant.tick_policy`. A command is used only if it has six finite efforts and
:class:`mpmpc_common.command_auth.CommandGate` admits it; a dropped one other than a stale one
raises a WARN, at most once a second (a flood must not flood ``/diagnostics``).

A ship pose is used only if it passes ``mpmpc_common.input_checks``; the others are dropped and
counted by reason (in lockstep, where the chain waits for every sample, one whose stamp is the next
sample's but whose values fail holds the base instead, level before the first valid pose). The base
turns at most ``safety.ship_rate_limit_deg_s`` (``slewed_ship_poses``): a ship turns slower, and a
base jumped or whipped faster drives the legs out of their stroke or breaks the hydraulic plant's
integration. The platform pose is that of the legs on this slew-limited base.
"""
from __future__ import annotations

import time
from collections import deque
from typing import Callable, Mapping, Sequence

import numpy as np

from mpmpc_common.command_auth import ACCEPTED, DROP_REASONS, CommandGate, CommandKey
from mpmpc_common.geometry import PlatformGeometry
from mpmpc_common.input_checks import DropCounts, InputLimits, check_pose, check_stamp, limit_step
from mpmpc_common.kinematics import residual_motion, stabilizing_leg_lengths
from mpmpc_common.quaternion import quaternion_from_rpy
from mpmpc_plant.command_guard import GuardCounts
from mpmpc_plant.plants import GuardedPlant, make_plant
from mpmpc_plant.tick_policy import LockstepPairing, TickPolicy

SILENT = 'valve commands silent: legs held (zero input)'
FLOWING = 'commands flowing'


class PlantCore:
    """The plant, its command gate, the slew-limited base and the step rules.

    Outputs go out through ``emit_legs(stamp_ns, leg_state)`` (lengths [m], rates [m/s], then the valve
    command the plant applied over the sample that ended at ``stamp_ns``, after its guard (of a zero input
    where it held): 18 values; 12 for the first leg state, before any step) and
    ``emit_pose(stamp_ns, pose)`` (x, y, z [m], quaternion x, y, z, w of the upper platform in {g}), in the
    order they happen.

    Parameters
    ----------
    params : mapping
        Validated flat parameters.
    lockstep : bool
        The graph runs on ``/clock`` and waits for every sample.
    key : CommandKey or None
        The command key; None: commands are not authenticated.
    joint_names : sequence of bytes
        The joint names a command must carry, in order.
    world_frame : bytes
        The frame id of a ship pose.
    """

    def __init__(self, params: Mapping, lockstep: bool, key: CommandKey | None, joint_names: Sequence[bytes],
                 world_frame: bytes, emit_legs: Callable[[int, np.ndarray], None],
                 emit_pose: Callable[[int, tuple], None]):
        self.params, self.lockstep = params, lockstep
        self.emit_legs, self.emit_pose = emit_legs, emit_pose
        self.geometry = PlatformGeometry.from_params(params)
        self.depth = params['ship.rotation_centre_depth_m']
        self.sample_ns = int(round(params['timing.sample_time_s'] * 1e9))
        timeout_ns = int(params['plant.command_timeout_s'] * 1e9)
        self.sequence_ns = self.sample_ns if lockstep else None     # lockstep takes each sample in turn
        self.tick_lead_ns = int(round(params['plant.tick_lead_s'] * 1e9))
        self.gate = CommandGate(key, list(joint_names), timeout_ns, self.sample_ns, self.tick_lead_ns, lockstep)
        self.drop_warned_ns: int | None = None           # monotonic time of the last drop warned of
        self.plant: GuardedPlant | None = None
        self.limits = InputLimits.from_params(params)
        self.pose_frame = world_frame
        self.last_pose_stamp_ns: int | None = None
        self.dropped = DropCounts(['ship_pose'])
        self.base_attitude = (0.0, 0.0)                             # of the last ship pose, slew-limited
        self.slewed_poses = 0
        self.pairing: LockstepPairing | None = None                 # lockstep, from the first ship pose
        self.ticks = TickPolicy(self.sample_ns, self.tick_lead_ns, timeout_ns)     # real time
        self.residual = np.zeros(6)
        # The platform pose's kernel loads (or compiles) now, not at the first tick: in real time that
        # tick came late and the legs took other commands than the offline run's from then on.
        residual_motion(self.geometry, stabilizing_leg_lengths(self.geometry, 0.0, 0.0, self.depth), 0.0, 0.0,
                        self.depth, initial_pose=self.residual)
        self.steps = 0
        self.malformed_commands = 0           # not six finite efforts
        self.step_ns: deque[int] = deque(maxlen=1000)

    def ship_pose(self, stamp: int, frame: bytes, pose: Sequence[float], now_ns: int) -> None:
        """The ship's true pose (x, y, z, quaternion x, y, z, w) of ``stamp``."""
        reason = check_stamp(self.limits, stamp, now_ns, frame, self.pose_frame, self.last_pose_stamp_ns,
                             self.sequence_ns)
        if reason is not None:
            self.dropped.drop('ship_pose', reason)
            return
        reason, roll, pitch = check_pose(self.limits, pose)
        if reason is not None:           # the base never moves by a pose that is not the ship's
            self.dropped.drop('ship_pose', reason)
            if not self.lockstep:
                return
            roll, pitch = self.base_attitude      # lockstep: the chain waits for this sample; the base holds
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
        else:             # the tick before the next sample steps with it
            self.ticks.add_ship_attitude(base, stamp)

    def command(self, stamp: int, tag: bytes, names: Sequence[bytes], effort: bytes, now_ns: int | None,
                monotonic_ns: int) -> str | None:
        """Valve commands u(k) as little-endian float64 efforts, signed in ``tag``; a WARN if dropped.

        ``now_ns`` is the graph's clock (real time only: lockstep steps on the stamps, so it may be
        None there), ``monotonic_ns`` the host's (the gate's hand-over time).
        """
        if self.plant is None:
            return None
        valve = np.frombuffer(effort, dtype='<f8')
        if valve.shape != (6,) or not np.isfinite(valve).all():
            self.malformed_commands += 1
            return self.drop_warning('malformed valve command ignored', monotonic_ns)
        verdict = self.gate.admit(names, tag, stamp, effort, monotonic_ns)
        if not self.lockstep and verdict in (ACCEPTED, 'stale'):       # the chain's own commands
            self.ticks.command_came(stamp, now_ns, stale=verdict == 'stale')
        if verdict != ACCEPTED:
            if verdict != 'stale':
                return self.drop_warning(f'valve command dropped: {verdict.replace("_", " ")}', monotonic_ns)
            return None
        if self.pairing is not None:             # lockstep: command k moves the legs to k+1
            self.pairing.add_command(valve)
            self.step_lockstep()
        else:
            self.ticks.take(valve, stamp, now_ns)
        return None

    def drop_warning(self, message: str, monotonic_ns: int) -> str | None:
        """``message`` at most once a second."""
        if self.drop_warned_ns is None or monotonic_ns - self.drop_warned_ns >= 1_000_000_000:
            self.drop_warned_ns = monotonic_ns
            return message
        return None

    def step_lockstep(self) -> None:
        due = self.pairing.next_step()
        if due is not None:
            self.advance(*due)

    def tick(self, now_ns: int, reported_ok: bool) -> tuple[bool, str] | None:
        """Real time: the tick at ``now_ns`` steps the plant on the command due. Returns the status to
        report, (ok, message), if it changes: commands gone silent (after the first) or flowing again."""
        if self.plant is None:
            return None
        self.gate.ticked(now_ns)                 # commands due at this tick or before are stale from now
        valve, held = self.ticks.tick(now_ns)
        status = None
        if held and self.ticks.commanded and reported_ok:
            status = False, SILENT
        elif not held and not reported_ok:
            status = True, FLOWING
        self.advance(valve, self.ticks.tick_attitude, self.ticks.scheduled_ns(now_ns))
        return status

    def advance(self, valve: np.ndarray, ship_attitude: tuple[float, float], stamp_ns: int) -> None:
        start = time.perf_counter_ns()
        self.plant.step(valve, ship_attitude)
        self.step_ns.append(time.perf_counter_ns() - start)
        self.steps += 1
        self.publish_legs(stamp_ns)
        self.publish_platform(stamp_ns)

    def publish_legs(self, stamp_ns: int) -> None:
        lengths, applied = self.plant.lengths_m, self.plant.applied
        self.emit_legs(stamp_ns, np.concatenate((lengths, self.plant.leg_velocities_mps) +
                                                (() if applied is None else (applied,))))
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
        self.emit_pose(stamp_ns, (x, y, z + self.geometry.home_height_m, *quaternion_from_rpy(roll, pitch, yaw)))

    def values(self) -> dict:
        """The ``/diagnostics`` values of the plant, its gate, guard and ticks."""
        guard_counts = (self.plant.guard.counts if self.plant else GuardCounts()).as_dict()
        return {'steps': self.steps, 'deadline_misses': self.ticks.deadline_misses,
                'hold_steps': self.ticks.holds, 'late_ticks': self.ticks.late_ticks,
                'command_auth': 'off' if self.gate.key is None else 'on',
                'accepted_commands': self.gate.counts[ACCEPTED],
                **{f'dropped_commands_{reason}': self.gate.counts[reason] for reason in DROP_REASONS},
                'dropped_commands_malformed': self.malformed_commands,
                'command_handovers': self.gate.handovers,
                **{f'{reason}_commands': n for reason, n in guard_counts.items()},
                **self.ticks.latency_values(), 'slewed_ship_poses': self.slewed_poses, **self.dropped.counts}
