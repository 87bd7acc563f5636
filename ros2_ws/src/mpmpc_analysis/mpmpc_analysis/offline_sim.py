"""Offline closed-loop simulation: ship -> IMU -> predictor -> controller -> HDUs.

The loop drives the same step-wise objects the ROS 2 nodes hold, once per
sample and in the same order, so a lockstep graph run and an offline run of
the same seed are the same computation. The ship, the IMU and the predictor do
not depend on the controller or the plant: they run a block of samples ahead,
and with ``pipeline`` in a second process, as their nodes do in the graph.
"""
from __future__ import annotations

import contextlib
import math
import multiprocessing
import signal
import time
import traceback
from dataclasses import dataclass, field
from typing import Callable, Iterator, Mapping

import numpy as np

from mpmpc_common.blas import single_threaded_blas
from mpmpc_common.kinematics import stabilizing_leg_lengths
from mpmpc_common.parameters import forecast_horizon
from mpmpc_common.quaternion import attitude_through_quaternion, rpy_from_quaternion
from mpmpc_common.quaternion_kernel import attitudes_through_quaternions
from mpmpc_controller.saturation import SaturationCounter, SaturationLimits
from mpmpc_controller.stabilizer import StabilizerController
from mpmpc_plant.plants import make_plant
from mpmpc_predictor.motion_predictor import MotionPredictor
from mpmpc_ship_sim.imu import ImuSensor
from mpmpc_ship_sim.ship_motion import ShipMotion, ship_rngs
from mpmpc_ship_sim.ship_samples import ShipSamples

STAGES = ('predictor', 'controller', 'plant')
# Samples per block handed to ``run``'s ``blocks`` (and scored at once: the vectorised scores need ~2.5 kB a sample).
BLOCK_SAMPLES = 8192
# Samples per block of the ship side (the first ones shorter): ~0.3 MB through the pipe, tens of ms of work.
SHIP_SIDE_BLOCK_SAMPLES = 512
_FIRST_SHIP_SIDE_BLOCK = 32
# How long a ship-side process that sent its last block is given to exit by itself [s].
_WORKER_EXIT_S = 5.0


@dataclass
class RunLog:
    """Per-sample record of one run; index k is sample k (t = k * dt).

    Attributes
    ----------
    t : (n,) times [s]
    truth : (n, 2) true roll, pitch [rad]
    measured : (n, 2) IMU roll, pitch [rad]
    filtered : (n, 2) moving-average output [rad] (NaN during warm-up)
    forecast : (n, H, 2) predicted attitude for k+1 ... k+H [rad] (NaN when none)
    orders : (n, 2) AR orders in use (0 when none)
    legs : (n, 6) measured leg lengths y(k) [m]
    reference : (n, 6) legs that hold the platform for the true attitude [m]
    valve : (n, 6) valve commands u(k)
    used_forecast : (n,) bool
    step_ns : dict stage -> (n,) int step times [ns]
    wall_s : float, wall time of the loop [s] (without the time ``run``'s ``blocks`` took)
    saturation : dict kind -> six per-leg counts the controller's steps saw (``saturation``), or None
    sensed : (n, 2) noise-free sensed roll, pitch: truth + IMU bias + Gauss-Markov noise, no white noise, rounding
        or latency (``ImuSensor.sensed``; the truth for a replayed sea) [rad], or None (then the truth)
    """

    mode: str
    t: np.ndarray
    truth: np.ndarray
    measured: np.ndarray
    filtered: np.ndarray
    forecast: np.ndarray
    orders: np.ndarray
    legs: np.ndarray
    reference: np.ndarray
    valve: np.ndarray
    used_forecast: np.ndarray
    step_ns: dict = field(default_factory=dict)
    wall_s: float = 0.0
    saturation: dict | None = None
    sensed: np.ndarray | None = None


@dataclass
class ShipSideBlock:
    """Samples ``start`` .. ``start`` + b - 1 as the ship, the IMU and the predictor give them.

    Attributes
    ----------
    start : int
    truth, measured : (b, 2) true and IMU roll, pitch [rad]
    sensed : (b, 2) noise-free sensed roll, pitch [rad] (``RunLog.sensed``)
    base : b (roll, pitch) tuples, the ship's attitude the plant reads from its pose [rad]
    held : b (roll, pitch) tuples, the controller's fallback reference: the last IMU sample [rad]
    received : (b, H, 2) the forecasts as the controller reads them from the predictor's poses [rad]
    has_forecast : (b,) bool, False where the predictor gave none (``received`` NaN)
    forecast, filtered, orders : (b, H, 2), (b, 2), (b, 2) as in ``RunLog``
    predictor_ns : (b,) the predictor's step times [ns]
    """

    start: int
    truth: np.ndarray
    measured: np.ndarray
    sensed: np.ndarray
    base: list
    held: list
    received: np.ndarray
    has_forecast: np.ndarray
    forecast: np.ndarray
    filtered: np.ndarray
    orders: np.ndarray
    predictor_ns: np.ndarray


# The fields of a ShipSideBlock the record keeps as they are.
_SHIP_SIDE_FIELDS = ('truth', 'measured', 'sensed', 'forecast', 'filtered', 'orders')
_SAMPLE_FIELDS = ('t', 'truth', 'measured', 'filtered', 'forecast', 'orders', 'legs', 'reference', 'valve',
                  'used_forecast', 'sensed')


def run(params: Mapping, mode: str, duration_s: float, seed: int,
        progress: Callable[[float], None] | None = None,
        sea: tuple[np.ndarray, np.ndarray] | None = None,
        blocks: Callable[[RunLog], None] | None = None, pipeline: bool = False) -> RunLog:
    """Simulate ``duration_s`` seconds of one controller on the sea of ``seed``.

    The platform starts stabilised and at rest on the ship's attitude at t = 0.
    ``progress`` (if given) is called with the fraction done, about 100 times.
    ``sea`` replaces the simulated ship and IMU by recorded samples: ``(truth,
    measured)``, each (m, 2) roll and pitch [rad] of samples k = 0 .. m-1; the
    run then lasts at most m samples and ``seed`` is not used.
    ``blocks`` (if given) takes the record as it comes, in consecutive blocks of up to
    ``BLOCK_SAMPLES`` samples (each a ``RunLog`` without step times), and the record is not kept:
    memory stays flat however long the run. The returned ``RunLog`` then holds the step times,
    the wall time and the saturation counts, and no samples.
    ``pipeline`` runs the ship, the IMU and the predictor a block ahead in a forked process (two
    cores then share the sample); the record is the same bit for bit. Not in a process that runs
    threads of its own (rclpy's): a fork copies none of them, only their locks.
    """
    with single_threaded_blas():        # small matrices, step by step: BLAS threads only cost
        return _run(params, mode, duration_s, seed, progress, sea, blocks, pipeline)


def _empty_log(mode: str, n: int, horizon: int) -> RunLog:
    return RunLog(mode, np.empty(n), np.empty((n, 2)), np.empty((n, 2)), np.full((n, 2), np.nan),
                  np.full((n, horizon, 2), np.nan), np.zeros((n, 2), dtype=int), np.empty((n, 6)),
                  np.empty((n, 6)), np.empty((n, 6)), np.zeros(n, dtype=bool), sensed=np.empty((n, 2)))


def _samples_of(log: RunLog, start: int, stop: int) -> dict:
    """The per-sample fields of ``log``, rows ``start`` .. ``stop - 1`` (views; ``sensed`` None stays None)."""
    return {name: None if getattr(log, name) is None else getattr(log, name)[start:stop] for name in _SAMPLE_FIELDS}


def log_block(log: RunLog, start: int, stop: int) -> RunLog:
    """Samples ``start`` .. ``stop - 1`` of ``log`` (views; no step times)."""
    return RunLog(log.mode, **_samples_of(log, start, stop))


class _ShipSide:
    """Ship -> IMU -> predictor for samples 0 .. n - 1: what the ship and predictor nodes send the controller.

    None of it depends on the controller or the plant, so :meth:`blocks` may run ahead of them, in
    this process or in another (:func:`_blocks_from_worker`).
    """

    def __init__(self, params: Mapping, duration_s: float, seed: int, sea: tuple[np.ndarray, np.ndarray] | None):
        dt = params['timing.sample_time_s']
        self.n = int(round(duration_s / dt))
        if sea is None:
            ship_rng, imu_rng = ship_rngs(seed)
            ship = ShipSamples(ShipMotion.from_params(params, ship_rng), dt)
            imu = ImuSensor.from_params(params, imu_rng)
            self.attitude0 = attitude_through_quaternion(*ship.attitude(0))

            # The truth, the IMU's output (as the ship node publishes it), the base attitude the plant reads
            # from the ship's pose and the noise-free sensed attitude.
            def sample(k: int):
                roll, pitch = ship.attitude(k)
                return (roll, pitch, rpy_from_quaternion(*imu.output_orientation(roll, pitch, k, ship.attitude))[:2],
                        attitude_through_quaternion(roll, pitch), imu.sensed(roll, pitch, k))
        else:
            truth_in, measured_in = (np.asarray(a, dtype=float).tolist() for a in sea)
            self.n = min(self.n, len(truth_in))
            self.attitude0 = tuple(truth_in[0])

            def sample(k: int):          # a recorded truth is what the plant read from the poses already
                roll, pitch = truth_in[k]
                return roll, pitch, tuple(measured_in[k]), (roll, pitch), (roll, pitch)
        self._sample = sample
        self._predictor = MotionPredictor.from_params(params)
        self.horizon = forecast_horizon(params)

    def blocks(self) -> Iterator[ShipSideBlock]:
        """Samples 0 .. n - 1 in consecutive blocks of up to ``SHIP_SIDE_BLOCK_SAMPLES``."""
        predictor, sample, clock = self._predictor, self._sample, time.perf_counter_ns
        held = None                         # the controller's fallback reference: its last IMU sample
        start = 0
        while start < self.n:
            # Short blocks first, so that the loop waits little for the first.
            size = min(SHIP_SIDE_BLOCK_SAMPLES, max(start, _FIRST_SHIP_SIDE_BLOCK), self.n - start)
            block = ShipSideBlock(start, np.empty((size, 2)), np.empty((size, 2)), np.empty((size, 2)), [], [],
                                  np.full((size, self.horizon, 2), np.nan), np.zeros(size, dtype=bool),
                                  np.full((size, self.horizon, 2), np.nan), np.full((size, 2), np.nan),
                                  np.zeros((size, 2), dtype=int), np.empty(size, dtype=np.int64))
            for j in range(size):
                roll, pitch, measured, base, sensed = sample(start + j)
                if math.isfinite(measured[0] + measured[1]) or held is None:
                    held = measured
                t0 = clock()
                forecast = predictor.update(*measured)
                block.predictor_ns[j] = clock() - t0
                # As the node does in real time: the re-selections due run after the sample's chain, untimed.
                if predictor.maintenance_due:
                    predictor.maintain()
                block.truth[j] = roll, pitch
                block.measured[j] = measured
                block.sensed[j] = sensed
                block.base.append(base)
                block.held.append(held)
                if forecast is not None:
                    # The forecast as the controller reads it from the predictor's poses (equal to rounding):
                    # the graph's transport, not the controller's step.
                    block.received[j] = attitudes_through_quaternions(forecast.horizon)
                    block.has_forecast[j] = True
                    block.forecast[j] = forecast.horizon
                    block.filtered[j] = forecast.filtered
                    block.orders[j] = forecast.orders
            yield block
            start += size


def _produce(ship_side: _ShipSide, sender, receiver) -> None:
    """The worker process: every block of ``ship_side`` down ``sender``, then None (or the failure's text)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)        # the parent's Ctrl-C ends the run; it ends this process
    receiver.close()            # the parent's end: with it closed here, a parent gone breaks the pipe
    try:
        for block in ship_side.blocks():
            sender.send(block)
        sender.send(None)
    except Exception:               # the parent raises it: a worker's traceback alone would go unseen
        sender.send(traceback.format_exc())
    finally:
        sender.close()


def _blocks_from_worker(ship_side: _ShipSide) -> Iterator[ShipSideBlock]:
    """``ship_side.blocks()`` computed ahead in a forked process (a pipe of a block or two in flight)."""
    context = multiprocessing.get_context('fork')
    receiver, sender = context.Pipe(duplex=False)
    worker = context.Process(target=_produce, args=(ship_side, sender, receiver), name='mpmpc-ship-side',
                             daemon=True)
    worker.start()
    sender.close()
    finished = False
    try:
        while True:
            try:
                item = receiver.recv()
            except EOFError:
                worker.join(_WORKER_EXIT_S)
                raise RuntimeError(f'the ship-side process ended early (exit code {worker.exitcode})') from None
            if item is None:
                finished = True
                return
            if isinstance(item, str):
                raise RuntimeError(f'the ship-side process failed:\n{item}')
            yield item
    finally:
        receiver.close()
        worker.join(_WORKER_EXIT_S if finished else 0.0)     # done: it exits by itself; else it is stopped
        if worker.is_alive():
            worker.terminate()
            worker.join()


def _run(params: Mapping, mode: str, duration_s: float, seed: int, progress: Callable[[float], None] | None,
         sea: tuple[np.ndarray, np.ndarray] | None, blocks: Callable[[RunLog], None] | None,
         pipeline: bool) -> RunLog:
    dt = params['timing.sample_time_s']
    ship_side = _ShipSide(params, duration_s, seed, sea)
    n = ship_side.n
    controller = StabilizerController.from_params(params, mode)
    geometry = controller.geometry
    depth = params['ship.rotation_centre_depth_m']

    plant = make_plant(params, ship_side.attitude0)
    controller.reset(plant.lengths_m)
    saturation = SaturationCounter(SaturationLimits.from_params(params))

    size = n if blocks is None else min(n, BLOCK_SAMPLES)
    log = _empty_log(mode, size, ship_side.horizon)
    log.step_ns = {s: np.empty(n, dtype=np.int64) for s in STAGES}
    ns_pred, ns_ctrl, ns_plant = (log.step_ns[s] for s in STAGES)

    def hand_over(stop: int) -> None:           # samples stop - used .. stop - 1 are in log[:used]
        used = (stop - 1) % size + 1
        block = log_block(log, 0, used)
        block.t[:] = np.arange(stop - used, stop) * dt
        block.reference[:] = stabilizing_leg_lengths(geometry, block.truth[:, 0], block.truth[:, 1], depth)
        blocks(block)
    clock = time.perf_counter_ns
    report_every = max(1, n // 100)
    legs = plant.lengths_m
    applied = None                      # the valve commands the plant applied over the last sample (its leg state's)
    scoring_ns = 0                      # the time ``blocks`` took: not the loop's
    start = clock()
    source = _blocks_from_worker(ship_side) if pipeline else ship_side.blocks()
    with contextlib.closing(source):            # a run that fails stops the ship-side process at once
        for side in source:
            ns_pred[side.start:side.start + len(side.base)] = side.predictor_ns
            for j, (base, held, on_forecast) in enumerate(zip(side.base, side.held, side.has_forecast.tolist())):
                k = side.start + j
                i = k % size
                if j == 0 or i == 0:        # the side block's rows up to its end or the record's wrap
                    rows = min(len(side.base) - j, size - i)
                    for name in _SHIP_SIDE_FIELDS:
                        getattr(log, name)[i:i + rows] = getattr(side, name)[j:j + rows]
                t1 = clock()
                controller.follow(applied)          # as the controller node does with the leg state's efforts
                out = controller.step(legs, held, side.received[j] if on_forecast else None)
                t2 = clock()
                saturation.count(out.valve, out.reference_limited, legs)
                log.legs[i] = legs
                legs = plant.step(out.valve, base)
                applied = plant.applied
                t3 = clock()
                ns_ctrl[k], ns_plant[k] = t2 - t1, t3 - t2
                log.valve[i] = out.valve
                log.used_forecast[i] = out.used_forecast
                if blocks is not None and (i == size - 1 or k == n - 1):
                    t4 = clock()
                    hand_over(k + 1)
                    scoring_ns += clock() - t4
                if progress is not None and k % report_every == 0:
                    progress(k / n)
    log.wall_s = (clock() - start - scoring_ns) * 1e-9
    log.saturation = saturation.as_dict()
    if blocks is None:
        log.t = np.arange(n) * dt
        log.reference = stabilizing_leg_lengths(geometry, log.truth[:, 0], log.truth[:, 1], depth)
    else:
        log = RunLog(mode, **_samples_of(log, 0, 0), step_ns=log.step_ns, wall_s=log.wall_s,
                     saturation=log.saturation)
    if progress is not None:
        progress(1.0)
    return log
