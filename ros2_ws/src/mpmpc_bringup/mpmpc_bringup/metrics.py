"""Scores of a run, in the shape of ``mpmpc-sim --json`` (mm and degrees: this is an edge)."""
from __future__ import annotations

import math
from typing import Mapping

import numpy as np

from mpmpc_bringup.offline_sim import RunLog
from mpmpc_common.geometry import PlatformGeometry
from mpmpc_common.kinematics import residual_motion
from mpmpc_controller.saturation import run_saturation
from mpmpc_predictor.ar_model import prediction_error_ratio
from mpmpc_predictor.motion_predictor import filter_lag_samples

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


def summarize(params: Mapping, logs: Mapping[str, RunLog], duration_s: float, seed: int,
              timing: dict | None = None) -> dict:
    """The ``--json`` document of one or two runs on the same sea.

    ``timing`` replaces the section computed from the logs' step times (the
    graph measures its stages in the nodes).
    """
    first_log = next(iter(logs.values()))
    dt = params['timing.sample_time_s']
    first = int(math.ceil(params['sim.settle_s'] / dt))
    geometry = PlatformGeometry.from_params(params)
    depth = params['ship.rotation_centre_depth_m']
    lag = filter_lag_samples(params)
    doc = {
        'scenario': {'hs_m': params['sea.hs_m'], 'period_s': params['sea.mean_period_s'],
                     'heading_deg': params['sea.heading_deg'], 'duration_s': duration_s, 'seed': seed,
                     'settle_s': params['sim.settle_s']},
        'plant': {'model': params['plant.model']},
        'predictor': {'method': params['predictor.method']},
        'ship': ship_scores(first_log.truth),
        'prediction': prediction_scores(first_log.truth, first_log.filtered, first_log.forecast,
                                                first_log.orders, first, lag),
        'controllers': {mode: controller_scores(geometry, log.legs, log.reference, log.truth, depth, first,
                                                        log.valve, dt)
                        for mode, log in logs.items()},
    }
    for mode, log in logs.items():
        # MPMPC samples after the settling time that ran as MPC; every limit a run met (saturation)
        doc['controllers'][mode]['fallback_steps'] = int((~log.used_forecast[first:]).sum()) if mode == 'mpmpc' else 0
        doc['controllers'][mode]['saturation'] = run_saturation(params, log.measured, log.forecast,
                                                                log.used_forecast, log.legs, log.valve)
    if timing is None:
        steps = {s: np.concatenate([log.step_ns[s] for log in logs.values()]) for s in first_log.step_ns}
        timing = timing_scores(steps, duration_s * len(logs), sum(log.wall_s for log in logs.values()))
    doc['timing'] = timing
    return doc


def format_table(doc: dict) -> str:
    """A short plain-text table of the headline numbers."""
    ctrl = doc['controllers']
    modes = list(ctrl)
    rows = [('max leg error [mm]', 'error_max_mm'), ('rms leg error [mm]', 'error_rms_mm')]
    sc = doc['scenario']
    lines = [f"sea: Hs {sc['hs_m']:g} m, T1 {sc['period_s']:g} s, heading {sc['heading_deg']:g} deg; "
             f"{sc['duration_s']:g} s, seed {sc['seed']}, scored from {sc['settle_s']:g} s; "
             f"plant: {doc['plant']['model']}", f"{'':34s}" + ''.join(f'{m:>12s}' for m in modes)]
    lines += [f'{label:34s}' + ''.join(f'{ctrl[m][key]:12.3f}' for m in modes) for label, key in rows]
    for key in RESIDUAL_KEYS:
        lines.append(f'{"residual " + key:34s}' + ''.join(f"{ctrl[m]['residual_max'][key]:12.4f}" for m in modes))
    lines.append(f'{"max |valve command|":34s}' + ''.join(f"{ctrl[m]['valve_command_max']:12.3f}" for m in modes))
    lines.append(f'{"max leg speed [mm/s]":34s}' + ''.join(f"{ctrl[m]['leg_speed_max_mm_s']:12.1f}" for m in modes))
    for kind, label in SATURATION_LABELS.items():
        lines.append(f'{label + " [samples]":34s}' + ''.join(f"{sum(ctrl[m]['saturation'][kind]):12d}" for m in modes))
    lines.append(f'{"samples scored":34s}' + ''.join(f"{ctrl[m]['samples_scored']:12d}" for m in modes))
    if len(modes) == 2:
        lines.append(f"MPC / MPMPC max error ratio: {ctrl['mpc']['error_max_mm'] / ctrl['mpmpc']['error_max_mm']:.2f}")
    for m in modes:
        c = ctrl[m]
        if c['samples_scored'] < c['samples_after_settle']:
            lines.append(f"warning: {m}: {c['samples_after_settle'] - c['samples_scored']} of "
                         f"{c['samples_after_settle']} samples after settling missing, not scored")
        if c['fallback_steps']:
            lines.append(f"warning: {m}: {c['fallback_steps']} of {c['samples_after_settle']} samples ran as "
                         "traditional MPC (no forecast in time)")
    p, s, t = doc['prediction'], doc['ship'], doc['timing']
    lines.append(f"ship roll {s['roll_deg_rms']:.2f} deg rms ({s['roll_deg_max']:.2f} max), "
                 f"pitch {s['pitch_deg_rms']:.2f} deg rms ({s['pitch_deg_max']:.2f} max)")
    lines.append(f"predictor {doc['predictor']['method']}: order roll {p['ar_order']['roll']}, "
                 f"pitch {p['ar_order']['pitch']}; eq. 3 error vs true: roll {p['mu_percent_vs_true']['roll']:.3f} %, "
                 f"pitch {p['mu_percent_vs_true']['pitch']:.3f} % (per forecast {p['mu_percent_per_forecast']['roll']:.3f} "
                 f"/ {p['mu_percent_per_forecast']['pitch']:.3f} %)")
    for name in ('roll', 'pitch'):
        lines.append(f'eq. 3 per horizon step 1..{len(p["mu_percent_per_step"][name])}, {name} [%]: '
                     + ' '.join(f'{v:.3f}' for v in p['mu_percent_per_step'][name]))
    if t['realtime_factor'] is not None:
        lines.append(f"real-time factor {t['realtime_factor']:.0f}x; step p99 [us]: "
                     + ', '.join(f'{k} {v:.1f}' for k, v in t['step_us_p99'].items() if v is not None))
    return '\n'.join(lines)


SATURATION_LABELS = {'valve_clipped': 'valve command clipped', 'reference_limited': 'reference cut to stroke',
                     'end_stop': 'leg on an end stop'}
