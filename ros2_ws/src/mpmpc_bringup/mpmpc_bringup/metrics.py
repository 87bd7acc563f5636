"""Scores of a run, in the shape of ``mpmpc-sim --json`` (mm and degrees: this is an edge)."""
from __future__ import annotations

from typing import Mapping

import numpy as np

from mpmpc_common.geometry import PlatformGeometry
from mpmpc_common.kinematics import residual_motion
from mpmpc_predictor.ar_model import prediction_error_ratio

RESIDUAL_KEYS = ('surge_mm', 'sway_mm', 'heave_mm', 'roll_deg', 'pitch_deg', 'yaw_deg')
_RESIDUAL_SCALE = np.array([1e3, 1e3, 1e3, *np.degrees([1.0, 1.0, 1.0])])


def _deg(x: float) -> float:
    return float(np.degrees(x))


def ship_scores(truth: np.ndarray) -> dict:
    """rms and max of the true roll and pitch, (n, 2) [rad] -> degrees; samples without one (NaN) left out."""
    truth = truth[np.isfinite(truth).all(axis=1)]
    return {'roll_deg_rms': _deg(np.sqrt(np.mean(truth[:, 0] ** 2))),
            'roll_deg_max': _deg(np.abs(truth[:, 0]).max()),
            'pitch_deg_rms': _deg(np.sqrt(np.mean(truth[:, 1] ** 2))),
            'pitch_deg_max': _deg(np.abs(truth[:, 1]).max())}


def prediction_scores(truth: np.ndarray, filtered: np.ndarray, forecast: np.ndarray, orders: np.ndarray,
                      first: int, lag_samples: int) -> dict:
    """Eq. 3 pooled over every forecast made from sample ``first`` on and every horizon step.

    ``forecast[k, j]`` predicts the true attitude at k+1+j; as a forecast of the
    filtered signal it is compared with ``filtered[k+1+j+lag]`` (the moving
    average lags the truth by ``lag_samples``). Against the truth also per horizon
    step j = 1 .. H (``mu_percent_per_step``: eq. 3 over every forecast's step j;
    ``error_deg_mean_per_step``: mean |error|) and per forecast
    (``mu_percent_per_forecast``: the mean over forecasts of each one's eq. 3 over its H steps).
    """
    n, horizon, _ = forecast.shape
    last = n - horizon - lag_samples
    ks = np.arange(first, last)
    ks = ks[np.isfinite(forecast[ks, 0, 0])]
    steps = ks[:, None] + 1 + np.arange(horizon)[None, :]
    # A recording's gaps have no true attitude to score a forecast against.
    scorable = np.isfinite(truth[steps]).all(axis=(1, 2))
    ks, steps = ks[scorable], steps[scorable]
    pred = forecast[ks]                                   # (m, H, 2)
    target = filtered[steps + lag_samples]
    # A predictor restarted in a live run (IMU gap) has no filter output for a while (none at all: NaN).
    live = np.isfinite(target).all(axis=(1, 2))
    scores = {'ar_order': {}, 'mu_percent_vs_true': {}, 'mu_percent_vs_filtered': {}, 'mu_percent_per_step': {},
              'error_deg_mean_per_step': {}, 'mu_percent_per_forecast': {}}
    for c, name in enumerate(('roll', 'pitch')):
        actual = truth[steps, c]
        error = np.abs(pred[..., c] - actual)
        scores['ar_order'][name] = int(np.median(orders[ks, c]))
        scores['mu_percent_vs_true'][name] = 100 * prediction_error_ratio(pred[..., c], actual)
        scores['mu_percent_vs_filtered'][name] = (100 * prediction_error_ratio(pred[live, :, c], target[live, :, c])
                                                  if live.any() else float('nan'))
        scores['mu_percent_per_step'][name] = (100 * error.sum(axis=0) / np.abs(actual).sum(axis=0)).tolist()
        scores['error_deg_mean_per_step'][name] = np.degrees(error.mean(axis=0)).tolist()
        scores['mu_percent_per_forecast'][name] = float(100 * np.mean(error.sum(axis=1) / np.abs(actual).sum(axis=1)))
    return scores


def controller_scores(geometry: PlatformGeometry, legs: np.ndarray, reference: np.ndarray, truth: np.ndarray,
                      depth_m: float, first: int, valve: np.ndarray, sample_time_s: float) -> dict:
    """Leg errors (legs minus the IK of the true motion), the platform's residual motion, and how hard
    the legs were driven: the largest valve command and leg speed.

    Samples from ``first`` on; a sample whose legs or true attitude are missing (NaN: a gap of a
    recording) is left out (and a speed needs both its samples).
    """
    speed_mm_s = np.abs(np.diff(legs[first:], axis=0)) * 1e3 / sample_time_s
    drive = {'valve_command_max': float(np.nanmax(np.abs(valve[first:]))),
             'leg_speed_max_mm_s': float(np.nanmax(speed_mm_s)) if np.isfinite(speed_mm_s).any() else float('nan')}
    scored = np.isfinite(legs[first:]).all(axis=1) & np.isfinite(truth[first:]).all(axis=1)
    legs, reference, truth = legs[first:][scored], reference[first:][scored], truth[first:][scored]
    error_mm = (legs - reference) * 1e3
    residual = residual_motion(geometry, legs, truth[:, 0], truth[:, 1], depth_m)
    residual_max = np.abs(residual).max(axis=0) * _RESIDUAL_SCALE
    return {'samples_scored': int(scored.sum()), 'samples_after_settle': int(scored.size),
            'leg_error_max_mm': [float(v) for v in np.abs(error_mm).max(axis=0)],
            'error_max_mm': float(np.abs(error_mm).max()),
            'error_rms_mm': float(np.sqrt(np.mean(error_mm ** 2))),
            'residual_max': {k: float(v) for k, v in zip(RESIDUAL_KEYS, residual_max)}, **drive}


def timing_scores(step_ns: Mapping[str, np.ndarray], simulated_s: float, wall_s: float) -> dict:
    """Per-stage step-time percentiles [us] and the real-time factor."""
    return {'realtime_factor': simulated_s / wall_s,
            'step_us_p50': {s: float(np.percentile(v, 50) / 1e3) for s, v in step_ns.items()},
            'step_us_p99': {s: float(np.percentile(v, 99) / 1e3) for s, v in step_ns.items()}}
