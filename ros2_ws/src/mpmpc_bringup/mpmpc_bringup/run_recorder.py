"""The record of a graph run: every chain message filed under its sample, without ROS.

Messages come serialized and are filed by the header stamp read straight from
the CDR bytes (every graph message starts with std_msgs/Header); the scored
ones are decoded as they are filed into arrays of the run's samples, so what
the record holds is fixed by its length (:mod:`mpmpc_recording.run_decoder`;
a message that cannot be read is dropped and counted). Only the scored topics
are filed (the leg reference and platform pose are the recorder's: each message
observed costs the chain's process a callback per sample). In lockstep
sample k is stamped k dt and is complete when every scored topic of it is in,
with the leg state of k+1 standing for the plant's step. The clock's owner moves
the clock ``lead`` samples past the oldest open sample whenever that sample
reaches it, and the ship publishes every sample up to the clock: the ship and
the predictor work ahead while the controller and the plant, who need the
plant's step of k first, do k, and the clock is published once per ``lead``
samples (each message on ``/clock`` wakes every node).
In real time the IMU samples are numbered as they come (each with the ship's
true pose of its stamp), the chain's answers carry their stamps, and the newest
leg state stands for the latest sample.
"""
from __future__ import annotations

import time
from typing import Callable, Mapping

import numpy as np

from mpmpc_analysis.offline_sim import RunLog
from mpmpc_common.cdr_codec import header_stamp_ns
from mpmpc_common.quaternion_kernel import roll_pitch_from_quaternions
from mpmpc_common.ros_interface import (
    FORECAST,
    IMU,
    LEG_STATE,
    PREDICTOR_STATE,
    SHIP_TRUE_POSE,
    VALVE_COMMAND,
)
from mpmpc_recording.run_decoder import (
    SCORED_TOPICS,
    UnreadableMessage,
    empty_samples,
    run_log,
    sea_steps,
    store_message,
)

# Sample k is complete (and the lockstep clock moves on) when a bit for each of these is in:
# every scored topic of sample k, with the leg state of k+1 standing for the plant's step.
_PART = {topic: 1 << i for i, topic in enumerate(SCORED_TOPICS)}
_LEGS_NEXT = _PART[LEG_STATE]
_COMPLETE = sum(_PART.values())
# Real time: IMU samples and true poses kept waiting for their partner of the same stamp, at most.
_UNPAIRED_MAX = 200
# Real time: the run ends once the chain has answered the last IMU sample, or this long after it.
_ANSWERS = _PART[FORECAST] | _PART[PREDICTOR_STATE] | _PART[VALVE_COMMAND]
_DRAIN_S = 0.5
# Real time: IMU stamps kept to file the chain's answers under their sample (they come within a few).
_INDEX_KEPT = 1000


class RunRecorder:
    """Files ``n_steps`` samples of a graph run; in lockstep, says when the next sample may start.

    Parameters
    ----------
    n_steps : int
        Samples to record.
    sample_time_ns : int
    horizon : int
        Forecast horizon H [samples].
    lockstep : bool
    clock_to : callable or None
        Lockstep: called with k when the clock moves to sample k (samples up to k may start).
    lead : int
        Lockstep: how far the clock moves past the oldest open sample when that one reaches it
        (>= 1; samples started ahead of it: 0 .. ``lead``).
    """

    def __init__(self, n_steps: int, sample_time_ns: int, horizon: int, lockstep: bool,
                 clock_to: Callable[[int], None] | None = None, lead: int = 1):
        if lead < 1:
            raise ValueError(f'lead must be >= 1, got {lead}')
        self.n = n_steps
        self.dt_ns = sample_time_ns
        self.lockstep = lockstep
        self.clock_to = clock_to
        self.lead = lead
        self.clock_step = -1                        # lockstep: the sample the clock is at
        self.received = np.zeros(n_steps + 1, dtype=np.int64)    # per sample: the _PART bits filed
        self.samples = empty_samples(n_steps, horizon)
        roll_pitch_from_quaternions(np.array([[0.0, 0.0, 0.0, 1.0]]), np.empty((1, 2)))   # the kernel loads now
        self.unreadable = 0                         # chain messages dropped: they could not be read
        self._imu_stamps = np.zeros(n_steps, dtype=np.int64)
        self.imu_count = 0
        self.latency_ns = np.full(n_steps, -1, dtype=np.int64)   # real time: IMU stamp -> command at the plant
        self.fell_back_at = np.zeros(n_steps, dtype=bool)   # the controller ran the sample as traditional MPC
        self.index: dict[int, int] = {}            # real time: recent IMU stamps -> sample index
        self.before_imu: dict[int, list] = {}      # real time: stamp -> (topic, data) in before its IMU sample
        self.newest: dict[str, bytes] = {}         # real time: the latest leg state
        self.newest_legs_ns = -1                    # real time: its stamp
        self.unpaired: dict[str, dict[int, bytes]] = {IMU: {}, SHIP_TRUE_POSE: {}}   # real time, by stamp
        self.step = 0                               # lockstep: the sample in progress
        self.closed = False                         # real time: the IMU sample after the last one came
        self.started = False
        self.start_wall = self.end_wall = 0.0

    def start(self) -> None:
        """Sample 0 starts: IMU samples count from now on."""
        self.started = True
        self.start_wall = time.perf_counter()
        if self.lockstep:
            self._move_clock()

    @property
    def imu_stamps(self) -> np.ndarray:
        """Stamps of the samples numbered so far [ns]."""
        return self._imu_stamps[:self.imu_count]

    @property
    def samples_done(self) -> int:
        """Lockstep: complete samples; real time: IMU samples numbered."""
        return self.step if self.lockstep else self.imu_count

    @property
    def done(self) -> bool:
        if self.lockstep:
            return self.step >= self.n
        if self.imu_count < self.n:
            return False
        return self.received[self.n - 1] & _ANSWERS == _ANSWERS or time.perf_counter() - self.end_wall > _DRAIN_S

    def add(self, topic: str, data: bytes) -> None:
        """One serialized message of ``topic`` (one that is not scored is not filed)."""
        if topic not in _PART:
            return
        ns = header_stamp_ns(data)
        if self.lockstep or topic not in self.unpaired or not self.started:
            self.file(topic, data, ns)
            return
        # Real time: a run sample is an IMU sample with the ship's true pose of its stamp, as the ship
        # sends them; a foreign /imu message (or pose) has no partner and is not numbered as a sample.
        other = SHIP_TRUE_POSE if topic == IMU else IMU
        partner = self.unpaired[other].pop(ns, None)
        if partner is None:
            waiting = self.unpaired[topic]
            waiting.setdefault(ns, data)                 # the first to come: the ship's, not a later copy
            if len(waiting) > _UNPAIRED_MAX:             # a flood of foreign messages: keep the last to come
                del waiting[next(iter(waiting))]
            return
        imu, pose = (data, partner) if topic == IMU else (partner, data)
        self.file(IMU, imu, ns)
        self.file(SHIP_TRUE_POSE, pose, ns)

    def file(self, topic: str, data: bytes, ns: int) -> None:
        """File one message of ``topic`` stamped ``ns`` under its sample."""
        part = _PART[topic]
        if self.lockstep:
            k = min(ns // self.dt_ns, self.n)
            # The bit a message sets: the leg state of k closes sample k - 1.
            filed = ((self.received[k - 1] & _LEGS_NEXT if k > 0 else 0) if topic == LEG_STATE
                     else self.received[k] & part)
            if ns % self.dt_ns or filed:
                return     # off the chain's grid, or a copy of a sample's message: not the chain's (foreign)
        if topic == IMU:
            if not self.started:
                return
            if not self.lockstep and self.imu_count >= self.n:
                self.closed = True
                return
            if not self.lockstep:
                self.index[ns] = self.imu_count
                if len(self.index) > _INDEX_KEPT:
                    del self.index[next(iter(self.index))]
                self.end_wall = time.perf_counter()
            self._imu_stamps[self.imu_count] = ns
            self.imu_count += 1
            if not self.lockstep:
                # The newest leg state stands for this sample until a newer one comes.
                for held_topic, held in self.newest.items():
                    self._store(held_topic, self.imu_count - 1, held)
                if self.before_imu:      # anything of this stamp may be in already (the chain runs in other processes)
                    for waiting_topic, waiting_data in self.before_imu.pop(ns, ()):
                        self.file(waiting_topic, waiting_data, header_stamp_ns(waiting_data))
                    self.before_imu = {s: v for s, v in self.before_imu.items() if s > ns}
        if self.lockstep:
            k = ns // self.dt_ns
            if topic == LEG_STATE:          # leg state k+1 closes sample k
                if k < self.n and not self._store(topic, k, data):
                    return
                k, part = k - 1, _LEGS_NEXT
        elif topic == LEG_STATE:
            if ns >= self.newest_legs_ns:        # one that waited for its sample's IMU message is older
                self.newest[topic], self.newest_legs_ns = data, ns
            if self.closed:
                return
            # Real time: the plant's tick before sample k's grid point brings it to sample k (offline's
            # legs(k)); before that sample's IMU message is in, it waits, filed with it (a late sample, one
            # the ship caught up on after a stall, would otherwise get the newest leg state).
            grid = -(-ns // self.dt_ns) * self.dt_ns
            k = self.index.get(grid, -1)
            if k < 0:
                if self.started and self.imu_count < self.n and (not self.imu_count or
                                                                 grid > self._imu_stamps[self.imu_count - 1]):
                    self.before_imu.setdefault(grid, []).append((topic, data))
                    if len(self.before_imu) > _UNPAIRED_MAX:         # a silent ship: keep the latest
                        del self.before_imu[next(iter(self.before_imu))]
                return
        else:
            k = self.index.get(ns, -1)
            if k < 0 and self.started and self.imu_count < self.n:
                self.before_imu.setdefault(ns, []).append((topic, data))
                return
        if not 0 <= k < self.n:
            return
        if (topic != LEG_STATE or not self.lockstep) and not self._store(topic, k, data):
            return
        self.received[k] |= part
        if self.lockstep and k == self.step:
            while self.step < self.n and self.received[self.step] == _COMPLETE:
                self.step += 1
                if self.step >= self.n:
                    self.end_wall = time.perf_counter()
                elif self.clock_step <= self.step:
                    self._move_clock()

    def waiting_for(self) -> list[str]:
        """Lockstep: the messages the oldest open sample k still lacks (the plant's step: the leg state of k+1)."""
        if self.step >= self.n:
            return []
        bits = self.received[self.step]
        return [f'{topic} of sample {self.step + 1 if topic == LEG_STATE else self.step}'
                for topic, part in _PART.items() if not bits & part]

    def _move_clock(self) -> None:
        """Lockstep: the oldest open sample is at the clock: the clock moves ``lead`` past it."""
        target = min(self.step + self.lead, self.n - 1)
        if target > self.clock_step:
            self.clock_step = target
            if self.clock_to is not None:
                self.clock_to(target)

    def _store(self, topic: str, k: int, data: bytes) -> bool:
        """Decode a scored topic's message into sample k; False (counted) when it cannot be read."""
        if topic in SCORED_TOPICS:
            try:
                store_message(self.samples, topic, k, data)
            except UnreadableMessage:
                self.unreadable += 1
                return False
        return True

    def command_latency(self, stamp_ns: int, latency_ns: int) -> None:
        """Real time: the plant's latency of the command for the IMU sample stamped ``stamp_ns``."""
        k = self.index.get(stamp_ns)
        if k is not None:
            self.latency_ns[k] = latency_ns

    def fell_back(self, stamp_ns: int) -> None:
        """The controller reports it ran the sample stamped ``stamp_ns`` as traditional MPC (in MPMPC)."""
        k = stamp_ns // self.dt_ns if self.lockstep else self.index.get(stamp_ns, -1)
        if 0 <= k < self.n:
            self.fell_back_at[k] = True

    def run_log(self, params: Mapping, mode: str, first_sample_stamp_ns: int | None = None) -> RunLog:
        """The record as the offline simulator's ``RunLog`` (samples not received stay NaN); a sample the
        controller ran as traditional MPC did not use its forecast, even one recorded.

        Real time: ``first_sample_stamp_ns``, the ship's sample 0, places the samples in the sea.
        """
        log = run_log(params, mode, self.samples, slice(0, self.n), self.end_wall - self.start_wall)
        log.used_forecast &= ~self.fell_back_at
        if not self.lockstep:
            steps = sea_steps(self.imu_stamps, first_sample_stamp_ns, self.dt_ns, self.n)
            log.t = steps * params['timing.sample_time_s']
        return log
