"""Offline closed-loop simulation: ship -> IMU -> predictor -> controller -> HDUs.

The loop drives the same step-wise objects the ROS 2 nodes hold, once per
sample and in the same order, so a lockstep graph run and an offline run of
the same seed are the same computation.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable, Mapping

import numpy as np

from mpmpc_common.blas import single_threaded_blas
from mpmpc_common.kinematics import stabilizing_leg_lengths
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


_SAMPLE_FIELDS = ('t', 'truth', 'measured', 'filtered', 'forecast', 'orders', 'legs', 'reference', 'valve',
                  'used_forecast')


def run(params: Mapping, mode: str, duration_s: float, seed: int,
        progress: Callable[[float], None] | None = None,
        sea: tuple[np.ndarray, np.ndarray] | None = None,
        blocks: Callable[[RunLog], None] | None = None) -> RunLog:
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
    """
    with single_threaded_blas():        # small matrices, step by step: BLAS threads only cost
        return _run(params, mode, duration_s, seed, progress, sea, blocks)


def _empty_log(mode: str, n: int, horizon: int) -> RunLog:
    return RunLog(mode, np.empty(n), np.empty((n, 2)), np.empty((n, 2)), np.full((n, 2), np.nan),
                  np.full((n, horizon, 2), np.nan), np.zeros((n, 2), dtype=int), np.empty((n, 6)),
                  np.empty((n, 6)), np.empty((n, 6)), np.zeros(n, dtype=bool))


def log_block(log: RunLog, start: int, stop: int) -> RunLog:
    """Samples ``start`` .. ``stop - 1`` of ``log`` (views; no step times)."""
    return RunLog(log.mode, *(getattr(log, name)[start:stop] for name in _SAMPLE_FIELDS))


def _run(params: Mapping, mode: str, duration_s: float, seed: int, progress: Callable[[float], None] | None,
         sea: tuple[np.ndarray, np.ndarray] | None, blocks: Callable[[RunLog], None] | None) -> RunLog:
    dt = params['timing.sample_time_s']
    n = int(round(duration_s / dt))
    if sea is None:
        ship_rng, imu_rng = ship_rngs(seed)
        ship = ShipSamples(ShipMotion.from_params(params, ship_rng), dt)
        imu = ImuSensor.from_params(params, imu_rng)
        attitude0 = attitude_through_quaternion(*ship.attitude(0))

        # The truth, the IMU's measurement and the base attitude the plant reads from the ship's pose.
        def sample(k: int):
            roll, pitch = ship.attitude(k)
            return (roll, pitch, rpy_from_quaternion(*imu.measure_orientation(roll, pitch))[:2],
                    attitude_through_quaternion(roll, pitch))
    else:
        truth_in, measured_in = (np.asarray(a, dtype=float).tolist() for a in sea)
        n = min(n, len(truth_in))
        attitude0 = truth_in[0]

        def sample(k: int):          # a recorded truth is what the plant read from the poses already
            roll, pitch = truth_in[k]
            return roll, pitch, tuple(measured_in[k]), (roll, pitch)
    predictor = MotionPredictor.from_params(params)
    controller = StabilizerController.from_params(params, mode)
    geometry = controller.geometry
    depth = params['ship.rotation_centre_depth_m']
    horizon = controller.horizon

    plant = make_plant(params, attitude0)
    controller.reset(plant.lengths_m)
    saturation = SaturationCounter(SaturationLimits.from_params(params))

    size = n if blocks is None else min(n, BLOCK_SAMPLES)
    log = _empty_log(mode, size, horizon)
    log.step_ns = {s: np.empty(n, dtype=np.int64) for s in STAGES}
    ns_pred, ns_ctrl, ns_plant = (log.step_ns[s] for s in STAGES)

    def hand_over(stop: int) -> None:           # samples stop - used .. stop - 1 are in log[:used]
        used = (stop - 1) % size + 1
        block = log_block(log, 0, used)
        block.t[:] = np.arange(stop - used, stop) * dt
        block.reference[:] = stabilizing_leg_lengths(geometry, block.truth[:, 0], block.truth[:, 1], depth)
        blocks(block)
        log.filtered[:] = np.nan
        log.forecast[:] = np.nan
        log.orders[:] = 0
    clock = time.perf_counter_ns
    report_every = max(1, n // 100)
    legs = plant.lengths_m
    held = None                         # the controller's fallback reference: its last IMU sample
    scoring_ns = 0                      # the time ``blocks`` took: not the loop's
    start = clock()
    for k in range(n):
        i = k % size
        roll, pitch, measured, base = sample(k)
        if math.isfinite(measured[0] + measured[1]) or held is None:
            held = measured
        t0 = clock()
        forecast = predictor.update(*measured)
        t1 = clock()
        # The forecast as the controller reads it from the predictor's poses (equal to rounding): the
        # graph's transport, not the controller's step.
        received = None if forecast is None else attitudes_through_quaternions(forecast.horizon)
        t1_received = clock()
        out = controller.step(legs, held, received)
        t2 = clock()
        saturation.count(out.valve, out.reference_limited, legs)
        log.legs[i] = legs
        legs = plant.step(out.valve, base)
        t3 = clock()
        # As the node does in real time: the re-selections due run after the sample's chain, untimed.
        if predictor.maintenance_due:
            predictor.maintain()
        ns_pred[k], ns_ctrl[k], ns_plant[k] = t1 - t0, t2 - t1_received, t3 - t2
        log.truth[i] = roll, pitch
        log.measured[i] = measured
        log.valve[i] = out.valve
        log.used_forecast[i] = out.used_forecast
        if forecast is not None:
            log.forecast[i] = forecast.horizon
            log.filtered[i] = forecast.filtered
            log.orders[i] = forecast.orders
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
        log = RunLog(mode, *(getattr(log, name)[:0] for name in _SAMPLE_FIELDS), log.step_ns, log.wall_s,
                     log.saturation)
    if progress is not None:
        progress(1.0)
    return log
