"""Which samples the controller steps, when, and in what order (no rclpy; stamps and times in ns).

Step k runs once the IMU sample k and its forecast (same stamp) are both in;
in lockstep it also waits for the leg state of sample k, in real time it uses
the latest. If its forecast for k is empty, or (real time) the predictor is
silent for longer than ``predictor.stale_timeout_s``, step k runs as
traditional MPC on the IMU sample; so do the samples still waiting for a
forecast when a later one steps. In real time a forecast not in by
``controller.forecast_wait_s`` after its IMU stamp is not waited for, so a
slow or stalled predictor costs prediction, never the command's deadline: the
sample steps on the newest usable forecast if that is at most
``controller.forecast_reuse_samples`` older, moved on to its stamp (the rows
it still covers, then the last two rows' slope), else as traditional MPC,
whose reference held at the present attitude is ~15 times further off the
ship's attitude (``tests/benchmarks/bench_forecast_reuse.py``). Likewise in real time an MPMPC step
whose forecast is usable does not wait for its IMU sample (which it needs only
to fall back on): a reliable stream holds every later sample back until a lost
one is repaired, ~100 ms here, and the command must not wait for that. Commands
still go out in sample order. In real time a sample whose deadline (the plant's
tick that applies its command, ``plant.tick_lead_s`` before the next sample)
has passed when it would be answered is skipped: after a stall only the present
samples are answered, never a burst of late ones. Over every sample period
without a step the plant held its last command, so the loops' model advances
over each with a zero input increment (or restarts from rest once the plant has
closed its valves) before the next step; then it takes the command the plant
says it applied over the sample before (its leg state's efforts), which may be
another than the one it sent (held, timed out, another controller's, guarded).
"""
from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass
from typing import Callable, Mapping

import numpy as np

from mpmpc_common.input_checks import held_periods, is_stale, valves_closed


@dataclass(frozen=True)
class DueSample:
    """A sample to answer now.

    ``attitude`` is its measured roll, pitch [rad] (2,), or the last valid one when its IMU sample is
    not in (real time) or invalid (lockstep); None before any valid one.
    """
    stamp_ns: int
    forecast: np.ndarray | None
    imu_in: bool
    attitude: np.ndarray | None


class SampleSchedule:
    """The controller's inputs by stamp, and the rules that turn them into steps.

    Parameters
    ----------
    lockstep : bool
        The graph runs on ``/clock`` and waits for every sample (``use_sim_time``).
    sample_ns, tick_lead_ns, forecast_wait_ns, stale_timeout_ns, command_timeout_ns : int
        Sample period, the plant's tick lead, how long a sample waits for its forecast
        (real time), the predictor's silence that counts as stale, and the plant's command
        timeout, after which its valves are closed [ns].
    uses : callable
        ``uses(forecast) -> bool``: whether the controller would step on this forecast.
    reuse_samples : int
        Real time: how many samples older than a late forecast's sample the newest usable
        forecast may be to stand in for it (0: never; at most H - 2).
    """

    def __init__(self, lockstep: bool, sample_ns: int, tick_lead_ns: int, forecast_wait_ns: int,
                 stale_timeout_ns: int, command_timeout_ns: int, uses: Callable[[np.ndarray | None], bool],
                 reuse_samples: int = 0):
        self.lockstep = lockstep
        self.reuse_samples = reuse_samples
        self.sample_ns, self.tick_lead_ns = sample_ns, tick_lead_ns
        self.forecast_wait_ns, self.stale_timeout_ns = forecast_wait_ns, stale_timeout_ns
        self.command_timeout_ns = command_timeout_ns
        self.uses = uses
        self.imu: dict[int, np.ndarray | None] = {}   # stamp -> measured roll, pitch (lockstep: None if invalid)
        self.forecasts: dict[int, np.ndarray | None] = {}   # stamp -> (H, 2) attitudes, None: none
        self.legs: dict[int, np.ndarray] = {}          # lockstep: stamp -> leg lengths [m]
        self.applied: dict[int, np.ndarray | None] = {}      # lockstep: stamp -> the commands applied before it
        self.latest_legs: np.ndarray | None = None
        self.latest_applied: tuple[int, np.ndarray | None] = (-1, None)     # real time: (stamp, applied)
        self.last_attitude: np.ndarray | None = None   # of the newest valid IMU sample forgotten
        self.last_imu_stamp = -1
        self.last_forecast_arrival: int | None = None  # [ns] on the node's clock
        self.done = -1                                 # stamp of the last sample answered or skipped
        self.last_stepped: int | None = None           # stamp of the last step run
        self.late_forecasts = 0                        # samples run without waiting longer for their forecast
        self.reused_forecasts = 0                      # late ones that stepped on an older forecast moved on
        self.newest_usable: tuple[int, np.ndarray] | None = None     # (stamp, attitudes) of the newest usable

    @classmethod
    def from_params(cls, params: Mapping, lockstep: bool,
                    uses: Callable[[np.ndarray | None], bool]) -> 'SampleSchedule':
        def ns(name: str) -> int:
            return int(round(params[name] * 1e9))
        # The timeouts truncated as the plant and the predictor do.
        return cls(lockstep, ns('timing.sample_time_s'), ns('plant.tick_lead_s'), ns('controller.forecast_wait_s'),
                   int(params['predictor.stale_timeout_s'] * 1e9), int(params['plant.command_timeout_s'] * 1e9), uses,
                   params['controller.forecast_reuse_samples'])

    # -- inputs ---------------------------------------------------------------
    @property
    def imu_newer_than(self) -> int:
        """An IMU sample is taken only if stamped after this: the last used and the last answered."""
        return max(self.last_imu_stamp, self.done)

    def predictor_silent(self, now_ns: int) -> bool:
        """Real time: no forecast for ``stale_timeout_ns``, or none yet. Never in lockstep, which waits
        for every forecast: there the chain drives the clock, so the predictor's silence stops it (the
        launcher reports the stall), and the clock's lead over the chain is no silence."""
        if self.lockstep:
            return False
        if self.last_forecast_arrival is None:
            return True
        return now_ns - self.last_forecast_arrival > self.stale_timeout_ns

    def add_imu(self, stamp: int, measured: np.ndarray | None, now_ns: int) -> bool:
        """IMU sample ``stamp`` (None: invalid, lockstep only). True if it is to run without a forecast
        because the predictor is silent."""
        self.last_imu_stamp = stamp
        self.imu[stamp] = measured
        if self.predictor_silent(now_ns) and stamp not in self.forecasts:
            self.forecasts[stamp] = None
            return True
        return False

    def forecast_heard(self, now_ns: int) -> None:
        """A forecast came (late ones too): the predictor is alive."""
        self.last_forecast_arrival = now_ns

    def add_forecast(self, stamp: int, attitudes: np.ndarray | None) -> None:
        """The forecast of sample ``stamp``; None: none, the sample runs as traditional MPC."""
        self.forecasts[stamp] = attitudes
        if (self.newest_usable is None or stamp > self.newest_usable[0]) and self.uses(attitudes):
            self.newest_usable = stamp, attitudes

    def moved_on_forecast(self, stamp: int) -> np.ndarray | None:
        """Real time: the newest usable forecast moved on to sample ``stamp``, if it is 1 to
        ``reuse_samples`` whole sample periods older; else None.

        Its rows from sample ``stamp``'s first on, then the slope of its last two rows carried on:
        (H, 2) [rad].
        """
        if self.newest_usable is None:
            return None
        newest, attitudes = self.newest_usable
        age = (stamp - newest) // self.sample_ns
        if not 1 <= age <= self.reuse_samples:
            return None
        slope = attitudes[-1] - attitudes[-2]
        carried = attitudes[-1] + np.arange(1, age + 1)[:, None] * slope
        return np.concatenate((attitudes[age:], carried))

    def attitude_for(self, stamp: int) -> np.ndarray | None:
        """The measured attitude of ``stamp`` if in and valid, else that of the newest valid sample before
        it (None before any): never a later sample's (in lockstep the ship runs ahead of the steps)."""
        newest, attitude = -1, self.last_attitude
        for s, measured in self.imu.items():
            if measured is not None and newest < s <= stamp:
                newest, attitude = s, measured
        return attitude

    def add_legs(self, stamp: int, legs: np.ndarray, applied: np.ndarray | None = None) -> bool:
        """A leg state, with the valve commands (6,) the plant applied over the sample before ``stamp`` if it
        told them; True if it is the first (the loops start from it)."""
        first = self.latest_legs is None
        self.latest_legs = legs
        if self.lockstep:                      # real time steps on the latest leg state
            self.legs[stamp] = legs
            self.applied[stamp] = applied
        else:
            self.latest_applied = stamp, applied
        return first

    def applied_for(self, stamp: int) -> np.ndarray | None:
        """The commands the plant applied over the sample before ``stamp``, if the leg state a step of
        ``stamp`` runs on is that of ``stamp`` and told them; else None (nothing to follow)."""
        if self.lockstep:
            return self.applied.get(stamp)
        legs_stamp, applied = self.latest_applied
        return applied if legs_stamp == stamp else None

    # -- steps ----------------------------------------------------------------
    def due(self, stamp: int) -> tuple[np.ndarray, list[DueSample]] | None:
        """What an input for ``stamp`` makes due: the leg state to step on and the samples to answer,
        oldest first (``stamp`` last), or None if ``stamp`` cannot be answered yet.

        Real time: older samples still waiting are answered first, as traditional MPC unless their
        forecast is in. One without its IMU sample can be answered only on a usable forecast (an
        empty forecast of a sample whose IMU sample never came answers nothing), and a usable
        forecast answers its sample before the IMU sample only if no older one needs its own.
        """
        if stamp <= self.done or stamp not in self.forecasts:
            return None
        waiting = {s for s in (*self.imu, *self.forecasts) if self.done < s < stamp}
        needs_imu = {s for s in waiting if s not in self.imu and not self.uses(self.forecasts[s])}
        if stamp not in self.imu and (self.lockstep or not self.uses(self.forecasts[stamp]) or needs_imu):
            return None
        if self.lockstep:
            if stamp not in self.legs:
                return None
            return self.legs[stamp], [self._due_sample(stamp)]
        if self.latest_legs is None:
            return None
        return self.latest_legs, [self._due_sample(s) for s in sorted(waiting - needs_imu) + [stamp]]

    def _due_sample(self, stamp: int) -> DueSample:
        return DueSample(stamp, self.forecasts.get(stamp), stamp in self.imu, self.attitude_for(stamp))

    def too_late(self, stamp: int, now_ns: int) -> bool:
        """Real time: the command of ``stamp`` would miss its deadline (the sample is skipped)."""
        return not self.lockstep and is_stale(stamp, now_ns, self.sample_ns, self.tick_lead_ns)

    def gap_before(self, stamp: int) -> tuple[int, bool]:
        """Real time: sample periods held since the last step, and whether the plant closed its valves
        over them (then the loops restart from rest instead of holding)."""
        if self.lockstep or self.last_stepped is None:
            return 0, False
        held = held_periods(stamp - self.last_stepped, self.sample_ns)
        return held, valves_closed(held, self.sample_ns, self.command_timeout_ns)

    def answered(self, stamp: int, stepped: bool) -> None:
        """Sample ``stamp`` is done: stepped, or skipped as too late."""
        self.done = stamp
        if stepped:
            self.last_stepped = stamp

    def forget_through(self, stamp: int) -> None:
        """Drop every input stamped ``stamp`` or older (called once its step has run)."""
        self.last_attitude = self.attitude_for(stamp)
        for inputs in (self.imu, self.forecasts, self.legs, self.applied):
            for old in [s for s in inputs if s <= stamp]:
                del inputs[old]

    # -- real time: the forecast deadline --------------------------------------
    def forecast_deadline_ns(self) -> int | None:
        """When the oldest sample still waiting stops waiting for its forecast; None if none waits
        (or lockstep, which always waits)."""
        waiting = [s for s in self.imu if s > self.done]
        if self.lockstep or not waiting:
            return None
        return min(waiting) + self.forecast_wait_ns

    def expire(self, now_ns: int) -> int | None:
        """The forecast deadline has come: the newest sample past it, to answer (the older ones on the
        way, :meth:`due`); each past it without a forecast steps on :meth:`moved_on_forecast`, or
        as traditional MPC; None if nothing is due.

        Each sample is judged by its own stamp, so a deadline computed for an older sample changes
        nothing. Nothing steps before the first leg state (which re-arms the deadline).
        """
        if self.latest_legs is None:
            return None
        expired = [s for s in self.imu if self.done < s <= now_ns - self.forecast_wait_ns]
        if not expired:
            return None
        for s in expired:
            if s not in self.forecasts:
                self.late_forecasts += 1
                self.forecasts[s] = self.moved_on_forecast(s)
                self.reused_forecasts += self.forecasts[s] is not None
        return max(expired)


class ScheduledSteps:
    """Runs the steps a :class:`SampleSchedule` makes due on a controller, and counts them.

    A sample too late for its deadline is skipped (``stale_samples``); before a step the loops hold
    over the sample periods without one (``held_samples``), or restart from rest once the plant has
    closed its valves. ``controller`` is a :class:`mpmpc_controller.stabilizer.StabilizerController`
    or anything with its ``reset``, ``hold``, ``step`` and ``mode``.
    """

    def __init__(self, controller, schedule: SampleSchedule):
        self.controller, self.schedule = controller, schedule
        self.steps = self.fallback_steps = self.stale_samples = self.held_samples = self.imu_late_steps = 0
        # MPMPC steps run as traditional MPC before the first step on a forecast: the predictor's warm-up
        # (counted in fallback_steps too, which counts every such step).
        self.warm_up_steps = 0
        self._forecast_used = False
        self.step_ns: deque[int] = deque(maxlen=1000)     # how long the recent controller steps took
        # Stamps of the MPMPC steps run as traditional MPC since the last report: the record of a real-time
        # run cannot tell them (a late forecast is recorded all the same).
        self.fallback_stamps: deque[int] = deque(maxlen=1000)

    def run(self, stamp: int, now_ns: Callable[[], int], emit: Callable[[int, object, np.ndarray], None]) -> bool:
        """Answer what an input for ``stamp`` makes due, oldest first: ``emit(stamp, output, legs)`` for each
        step, straight after it; ``now_ns()`` is read before each. True if anything was due."""
        due = self.schedule.due(stamp)
        if due is None:
            return False
        legs, samples = due
        for sample in samples:
            if self.schedule.too_late(sample.stamp_ns, now_ns()):
                self.stale_samples += 1        # its command could only be late: the plant holds the last
                self.schedule.answered(sample.stamp_ns, stepped=False)
                continue
            held, valves_closed = self.schedule.gap_before(sample.stamp_ns)
            if valves_closed:
                self.controller.reset(legs)
            else:
                for _ in range(held):
                    self.controller.hold(legs)
            # What the valves got over the sample before this one, if the leg state says (a hand-over, a
            # held or timed-out command, the guard): the loops go on from it, not from what they sent.
            self.controller.follow(self.schedule.applied_for(sample.stamp_ns))
            self.held_samples += held
            self.imu_late_steps += not sample.imu_in
            attitude = sample.attitude if sample.attitude is not None else np.zeros(2)
            start = time.perf_counter_ns()
            out = self.controller.step(legs, attitude, sample.forecast)
            self.step_ns.append(time.perf_counter_ns() - start)
            self.schedule.answered(sample.stamp_ns, stepped=True)
            self.steps += 1
            if self.falls_back(out):
                self.fallback_steps += 1
                self.warm_up_steps += not self._forecast_used
                self.fallback_stamps.append(sample.stamp_ns)
            elif self.controller.mode == 'mpmpc':
                self._forecast_used = True
            emit(sample.stamp_ns, out, legs)
        self.schedule.forget_through(stamp)
        return True

    def falls_back(self, out) -> bool:
        """Whether a step of MPMPC ran as traditional MPC, without a usable forecast."""
        return self.controller.mode == 'mpmpc' and not out.used_forecast

    def values(self) -> dict:
        return {'steps': self.steps, 'fallback_steps': self.fallback_steps, 'warm_up_steps': self.warm_up_steps,
                'late_forecasts': self.schedule.late_forecasts, 'reused_forecasts': self.schedule.reused_forecasts,
                'imu_late_steps': self.imu_late_steps,
                'stale_samples': self.stale_samples, 'held_samples': self.held_samples}

    def fallback_values(self) -> dict:
        """The stamps [ns] of the MPMPC steps run as traditional MPC since the last call (``fallback_stamps_ns``)."""
        stamps = ' '.join(map(str, self.fallback_stamps))
        self.fallback_stamps.clear()
        return {'fallback_stamps_ns': stamps}
