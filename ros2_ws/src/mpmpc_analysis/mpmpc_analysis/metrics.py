"""Scores of a run, in the shape of ``mpmpc-sim --json`` (mm and degrees: this is an edge).

Every score is accumulated block by block (:class:`RunScorer`), so a run need not be held whole:
the offline simulator hands its record over in blocks as it goes. Sums over blocks add in another
order than one sum over the run (differences ~1e-16 relative); maxima and counts are exact.
"""
from __future__ import annotations

import math
from typing import Mapping

import numpy as np

from mpmpc_analysis.offline_sim import BLOCK_SAMPLES, RunLog, log_block
from mpmpc_common.geometry import PlatformGeometry
from mpmpc_common.kinematics import residual_motion, stabilizing_leg_lengths
from mpmpc_common.parameters import forecast_horizon
from mpmpc_controller.saturation import SATURATION_KINDS, saturation_flags
from mpmpc_predictor.motion_predictor import MotionPredictor, filter_lag_samples

RESIDUAL_KEYS = ('surge_mm', 'sway_mm', 'heave_mm', 'roll_deg', 'pitch_deg', 'yaw_deg')
_RESIDUAL_SCALE = np.array([1e3, 1e3, 1e3, *np.degrees([1.0, 1.0, 1.0])])


def _deg(x: float) -> float:
    return float(np.degrees(x))


def _ratio(error_sum: float, scale: float) -> float:
    """Eq. 3, ``sum |predicted - actual| / sum |actual|``, from its two sums."""
    if not scale > 0.0:
        raise ValueError('actual is identically zero: eq. 3 is undefined')
    return error_sum / scale


def _finite_max(values: np.ndarray, axis=None):
    """Max of ``values`` ignoring NaN (-inf where there is none), without nanmax's warning."""
    return np.where(np.isnan(values), -np.inf, values).max(axis=axis, initial=-np.inf)


def _median_of_counts(counts: np.ndarray) -> int:
    """``int(np.median(x))`` of the non-negative integers x whose histogram is ``counts``."""
    total = int(counts.sum())
    if total == 0:
        raise ValueError('no forecast to score')
    cumulative = np.cumsum(counts)
    low, high = np.searchsorted(cumulative, [(total - 1) // 2 + 1, total // 2 + 1])
    return int((low + high) / 2)


class ShipScorer:
    """rms and max of the true roll and pitch [rad] -> degrees; samples without one (NaN) left out."""

    def __init__(self) -> None:
        self._square_sum = np.zeros(2)
        self._max = np.zeros(2)
        self._count = 0

    def add(self, truth: np.ndarray) -> None:
        """A block of (m, 2) true roll, pitch [rad]."""
        truth = truth[np.isfinite(truth).all(axis=1)]
        self._square_sum += (truth ** 2).sum(axis=0)
        self._max = np.maximum(self._max, np.abs(truth).max(axis=0, initial=0.0))
        self._count += len(truth)

    def scores(self) -> dict:
        rms = np.sqrt(self._square_sum / self._count)
        return {'roll_deg_rms': _deg(rms[0]), 'roll_deg_max': _deg(self._max[0]),
                'pitch_deg_rms': _deg(rms[1]), 'pitch_deg_max': _deg(self._max[1])}


class PredictionScorer:
    """Eq. 3 pooled over every forecast made from sample ``first`` on and every horizon step.

    ``forecast[k, j]`` predicts the true attitude at k+1+j; as a forecast of the
    filtered signal it is compared with ``filtered[k+1+j+lag]`` (the moving
    average lags the truth by ``lag_samples``). Against the truth also per horizon
    step j = 1 .. H (``mu_percent_per_step``: eq. 3 over every forecast's step j;
    ``error_deg_mean_per_step``: mean |error|) and per forecast
    (``mu_percent_per_forecast``: the mean over forecasts of each one's eq. 3 over its H steps).
    A forecast is scored once the blocks hold its last target; those of the last H + lag samples
    of a run never are.
    """

    def __init__(self, first: int, lag_samples: int, horizon: int) -> None:
        self._first = int(first)
        self._lag = int(lag_samples)
        self._horizon = int(horizon)
        self._carry: tuple[np.ndarray, ...] | None = None   # the samples whose forecasts wait for targets
        self._start = 0                                       # sample index of the carry's first row
        h = self._horizon
        self._sums = {key: np.zeros(2) for key in ('error', 'scale', 'error_live', 'scale_live', 'per_forecast')}
        self._step_error, self._step_scale = np.zeros((h, 2)), np.zeros((h, 2))
        self._forecasts = 0
        self._live = 0
        self._orders = [np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)]

    def add(self, truth: np.ndarray, filtered: np.ndarray, forecast: np.ndarray, orders: np.ndarray) -> None:
        """The next block of samples: (m, 2) truth and filtered [rad], (m, H, 2) forecasts, (m, 2) orders."""
        block = (truth, filtered, forecast, orders)
        if self._carry is not None:
            block = tuple(np.concatenate((c, b)) for c, b in zip(self._carry, block))
        truth, filtered, forecast, orders = block
        reach = self._horizon + self._lag             # a forecast's last target is this many samples on
        scorable_until = len(truth) - reach
        start = self._start
        self._score(truth, filtered, forecast, orders, max(self._first - start, 0), scorable_until)
        keep = max(scorable_until, 0)
        self._carry = tuple(a[keep:].copy() for a in block)     # a block may be a view of a reused buffer
        self._start = start + keep

    def _score(self, truth, filtered, forecast, orders, begin: int, end: int) -> None:
        horizon = self._horizon
        ks = np.arange(begin, end)
        ks = ks[np.isfinite(forecast[ks, 0, 0])]
        steps = ks[:, None] + 1 + np.arange(horizon)[None, :]
        # A recording's gaps have no true attitude to score a forecast against.
        scorable = np.isfinite(truth[steps]).all(axis=(1, 2))
        ks, steps = ks[scorable], steps[scorable]
        pred = forecast[ks]                                   # (m, H, 2)
        target = filtered[steps + self._lag]
        # A predictor restarted in a live run (IMU gap) has no filter output for a while (none at all: NaN).
        live = np.isfinite(target).all(axis=(1, 2))
        actual = truth[steps]
        error = np.abs(pred - actual)
        scale = np.abs(actual)
        sums = self._sums
        sums['error'] += error.sum(axis=(0, 1))
        sums['scale'] += scale.sum(axis=(0, 1))
        sums['error_live'] += np.abs(pred[live] - target[live]).sum(axis=(0, 1))
        sums['scale_live'] += np.abs(target[live]).sum(axis=(0, 1))
        sums['per_forecast'] += (error.sum(axis=1) / scale.sum(axis=1)).sum(axis=0)
        self._step_error += error.sum(axis=0)
        self._step_scale += scale.sum(axis=0)
        self._forecasts += len(ks)
        self._live += int(live.sum())
        for c in (0, 1):
            counts = np.bincount(orders[ks, c].astype(np.int64))
            if counts.size > self._orders[c].size:
                counts[:self._orders[c].size] += self._orders[c]
                self._orders[c] = counts
            else:
                self._orders[c][:counts.size] += counts

    def scores(self) -> dict:
        s = self._sums
        scores = {'forecasts_scored': int(self._forecasts), 'ar_order': {}, 'mu_percent_vs_true': {},
                  'mu_percent_vs_filtered': {}, 'mu_percent_per_step': {}, 'error_deg_mean_per_step': {},
                  'mu_percent_per_forecast': {}}
        if not self._forecasts:         # a run with no forecast after the settling time: nothing to score
            nan, steps = float('nan'), self._step_error.shape[0]
            for name in ('roll', 'pitch'):
                scores['ar_order'][name] = 0
                for key in ('mu_percent_vs_true', 'mu_percent_vs_filtered', 'mu_percent_per_forecast'):
                    scores[key][name] = nan
                scores['mu_percent_per_step'][name] = scores['error_deg_mean_per_step'][name] = [nan] * steps
            return scores
        for c, name in enumerate(('roll', 'pitch')):
            scores['ar_order'][name] = _median_of_counts(self._orders[c])
            scores['mu_percent_vs_true'][name] = 100 * _ratio(float(s['error'][c]), float(s['scale'][c]))
            scores['mu_percent_vs_filtered'][name] = (100 * _ratio(float(s['error_live'][c]), float(s['scale_live'][c]))
                                                      if self._live else float('nan'))
            scores['mu_percent_per_step'][name] = (100 * self._step_error[:, c] / self._step_scale[:, c]).tolist()
            scores['error_deg_mean_per_step'][name] = np.degrees(self._step_error[:, c] / self._forecasts).tolist()
            scores['mu_percent_per_forecast'][name] = float(100 * s['per_forecast'][c] / self._forecasts)
        return scores


class ControllerScorer:
    """Leg errors (legs minus the IK of the true motion), the platform's residual motion, and how hard
    the legs were driven: the largest valve command and leg speed.

    Samples from ``first`` on; a sample whose legs or true attitude are missing (NaN: a gap of a
    recording) is left out (and a speed needs both its samples).
    """

    def __init__(self, geometry: PlatformGeometry, depth_m: float, first: int, sample_time_s: float) -> None:
        self._geometry = geometry
        self._depth = float(depth_m)
        self._first = int(first)
        self._dt = float(sample_time_s)
        self._start = 0                          # sample index of the next block
        self._last_legs: np.ndarray | None = None
        self._valve_max = self._speed_max = -np.inf
        self._error_max = np.full(6, -np.inf)
        self._residual_max = np.full(6, -np.inf)
        self._square_sum = 0.0
        self._scored = self._after_settle = 0

    def add(self, legs: np.ndarray, reference: np.ndarray, truth: np.ndarray, valve: np.ndarray) -> None:
        """The next block: (m, 6) legs and their reference [m], (m, 2) truth [rad], (m, 6) valve commands."""
        skip = max(self._first - self._start, 0)
        self._start += len(legs)
        legs, reference, truth, valve = legs[skip:], reference[skip:], truth[skip:], valve[skip:]
        if not len(legs):
            return
        chained = legs if self._last_legs is None else np.concatenate((self._last_legs, legs))
        self._last_legs = legs[-1:].copy()
        self._speed_max = max(self._speed_max, _finite_max(np.abs(np.diff(chained, axis=0)) * 1e3 / self._dt))
        self._valve_max = max(self._valve_max, _finite_max(np.abs(valve)))
        scored = np.isfinite(legs).all(axis=1) & np.isfinite(truth).all(axis=1)
        self._after_settle += scored.size
        legs, reference, truth = legs[scored], reference[scored], truth[scored]
        if not len(legs):
            return
        self._scored += len(legs)
        error_mm = (legs - reference) * 1e3
        self._error_max = np.maximum(self._error_max, np.abs(error_mm).max(axis=0))
        self._square_sum += float((error_mm ** 2).sum())
        residual = residual_motion(self._geometry, legs, truth[:, 0], truth[:, 1], self._depth)
        self._residual_max = np.maximum(self._residual_max, np.abs(residual).max(axis=0))

    def scores(self) -> dict:
        if not self._scored:
            raise ValueError('no sample after the settling time to score')
        nan = float('nan')
        residual_max = self._residual_max * _RESIDUAL_SCALE
        return {'samples_scored': self._scored, 'samples_after_settle': self._after_settle,
                'leg_error_max_mm': [float(v) for v in self._error_max],
                'error_max_mm': float(self._error_max.max()),
                'error_rms_mm': float(np.sqrt(self._square_sum / (6 * self._scored))),
                'residual_max': {k: float(v) for k, v in zip(RESIDUAL_KEYS, residual_max)},
                'valve_command_max': float(self._valve_max) if self._valve_max > -np.inf else nan,
                'leg_speed_max_mm_s': float(self._speed_max) if self._speed_max > -np.inf else nan}


class LegErrorScorer:
    """Max (per leg) and rms of legs minus a reference, from sample ``first`` on; rows with a NaN left out."""

    def __init__(self, first: int) -> None:
        self._first = int(first)
        self._start = 0
        self._error_max = np.full(6, -np.inf)
        self._square_sum = 0.0
        self._scored = 0

    def add(self, legs: np.ndarray, reference: np.ndarray) -> None:
        """The next block: (m, 6) legs and their reference [m]."""
        skip = max(self._first - self._start, 0)
        self._start += len(legs)
        legs, reference = legs[skip:], reference[skip:]
        scored = np.isfinite(legs).all(axis=1) & np.isfinite(reference).all(axis=1)
        error_mm = (legs[scored] - reference[scored]) * 1e3
        if not len(error_mm):
            return
        self._scored += len(error_mm)
        self._error_max = np.maximum(self._error_max, np.abs(error_mm).max(axis=0))
        self._square_sum += float((error_mm ** 2).sum())

    def scores(self) -> dict:
        nan = float('nan')
        if not self._scored:
            return {'leg_error_max_mm': [nan] * 6, 'error_max_mm': nan, 'error_rms_mm': nan, 'samples_scored': 0}
        return {'leg_error_max_mm': [float(v) for v in self._error_max], 'error_max_mm': float(self._error_max.max()),
                'error_rms_mm': float(np.sqrt(self._square_sum / (6 * self._scored))), 'samples_scored': self._scored}


class SensorTiltScorer:
    """The attitude error the IMU's bias and coloured noise cause, ``sensed - truth`` (rms and max |.|, roll and
    pitch [rad] -> degrees), from sample ``first`` on; and whether it was ever non-zero."""

    def __init__(self, first: int) -> None:
        self._first = int(first)
        self._start = 0
        self._square_sum = np.zeros(2)
        self._max = np.zeros(2)
        self._count = 0
        self.differs = False

    def add(self, truth: np.ndarray, sensed: np.ndarray) -> None:
        """The next block: (m, 2) true and sensed roll, pitch [rad]."""
        self.differs = self.differs or not np.array_equal(truth, sensed, equal_nan=True)
        skip = max(self._first - self._start, 0)
        self._start += len(truth)
        tilt = (sensed - truth)[skip:]
        tilt = tilt[np.isfinite(tilt).all(axis=1)]
        self._square_sum += (tilt ** 2).sum(axis=0)
        self._max = np.maximum(self._max, np.abs(tilt).max(axis=0, initial=0.0))
        self._count += len(tilt)

    def scores(self) -> dict:
        rms = np.sqrt(self._square_sum / self._count) if self._count else np.full(2, np.nan)
        return {'sensed_differs': bool(self.differs), 'roll_deg_rms': _deg(rms[0]), 'roll_deg_max': _deg(self._max[0]),
                'pitch_deg_rms': _deg(rms[1]), 'pitch_deg_max': _deg(self._max[1])}


class RunScorer:
    """Every score of one controller's run, from its record block by block (:meth:`add`).

    ``prediction``: also the ship's and the forecasts' scores (those of the first run on a sea).
    """

    def __init__(self, params: Mapping, mode: str, lag_samples: int, prediction: bool) -> None:
        dt = params['timing.sample_time_s']
        self.first = int(math.ceil(params['sim.settle_s'] / dt))
        self.mode = mode
        self._params = params
        self._geometry = PlatformGeometry.from_params(params)
        self._depth = params['ship.rotation_centre_depth_m']
        horizon = forecast_horizon(params)
        self.ship = ShipScorer() if prediction else None
        self.prediction = PredictionScorer(self.first, lag_samples, horizon) if prediction else None
        self.controller = ControllerScorer(self._geometry, self._depth, self.first, dt)
        self.vs_sensed = LegErrorScorer(self.first)       # legs against the legs for the sensed attitude
        self.tilt = SensorTiltScorer(self.first)
        self._fallback = 0
        self._warm_up = 0
        # The predictor's warm-up: the samples before its first forecast can be (MotionPredictor), while
        # none ran on a forecast; what runs as MPC after that is a fallback.
        self._warm_limit = max(MotionPredictor.from_params(params).first_forecast_sample - 1, 0)
        self._warming = mode == 'mpmpc'
        self._start = 0
        self._saturation = {kind: np.zeros(6, dtype=np.int64) for kind in SATURATION_KINDS}

    def add(self, log) -> None:
        """The next block of a run's record: a ``RunLog`` of consecutive samples (``reference`` filled)."""
        if self.ship is not None:
            self.ship.add(log.truth)
            self.prediction.add(log.truth, log.filtered, log.forecast, log.orders)
        self.controller.add(log.legs, log.reference, log.truth, log.valve)
        sensed = log.truth if log.sensed is None else log.sensed
        self.tilt.add(log.truth, sensed)
        if np.array_equal(sensed, log.truth, equal_nan=True):
            self.vs_sensed.add(log.legs, log.reference)
        else:
            self.vs_sensed.add(log.legs, stabilizing_leg_lengths(self._geometry, sensed[:, 0], sensed[:, 1],
                                                                 self._depth))
        skip = max(self.first - self._start, 0)
        if self.mode == 'mpmpc':
            # The samples before the first on a forecast are the predictor's warm-up, apart from the fallbacks.
            used = log.used_forecast
            warm = 0
            if self._warming:
                limit = min(max(self._warm_limit - self._start, 0), len(used))
                warm = int(np.argmax(used[:limit])) if used[:limit].any() else limit
                self._warming = warm == len(used)
                self._warm_up += warm
            self._fallback += int((~used[max(skip, warm):]).sum())
        self._start += len(log.t)
        flags = saturation_flags(self._params, log.measured, log.forecast, log.used_forecast, log.legs, log.valve)
        for kind in SATURATION_KINDS:
            self._saturation[kind] += flags[kind].sum(axis=0)

    def controller_scores(self) -> dict:
        """``controllers.<mode>``: :class:`ControllerScorer`'s, the MPMPC samples after the settling time that
        ran as MPC (``fallback_steps``), every limit the run met (``saturation``) and the leg errors against the
        legs for the sensed attitude (``vs_sensed``: truth + IMU bias + coloured noise, what a perfect controller
        with this sensor would hold; the same as against the truth when the sensor has neither)."""
        return {**self.controller.scores(), 'fallback_steps': self._fallback, 'warm_up_samples': self._warm_up,
                'saturation': {kind: [int(c) for c in counts] for kind, counts in self._saturation.items()},
                'vs_sensed': self.vs_sensed.scores()}


def _blocks(n: int):
    return ((start, min(start + BLOCK_SAMPLES, n)) for start in range(0, n, BLOCK_SAMPLES))


def ship_scores(truth: np.ndarray) -> dict:
    """rms and max of the true roll and pitch, (n, 2) [rad] -> degrees; samples without one (NaN) left out."""
    scorer = ShipScorer()
    for a, b in _blocks(len(truth)):
        scorer.add(truth[a:b])
    return scorer.scores()


def prediction_scores(truth: np.ndarray, filtered: np.ndarray, forecast: np.ndarray, orders: np.ndarray,
                      first: int, lag_samples: int) -> dict:
    """:class:`PredictionScorer`'s scores of a whole run: (n, 2) truth and filtered [rad], (n, H, 2)
    forecasts, (n, 2) orders."""
    scorer = PredictionScorer(first, lag_samples, forecast.shape[1])
    for a, b in _blocks(len(truth)):
        scorer.add(truth[a:b], filtered[a:b], forecast[a:b], orders[a:b])
    return scorer.scores()


def controller_scores(geometry: PlatformGeometry, legs: np.ndarray, reference: np.ndarray, truth: np.ndarray,
                      depth_m: float, first: int, valve: np.ndarray, sample_time_s: float) -> dict:
    """:class:`ControllerScorer`'s scores of a whole run: (n, 6) legs and reference [m], (n, 2) truth
    [rad], (n, 6) valve commands."""
    scorer = ControllerScorer(geometry, depth_m, first, sample_time_s)
    for a, b in _blocks(len(legs)):
        scorer.add(legs[a:b], reference[a:b], truth[a:b], valve[a:b])
    return scorer.scores()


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
    lag = filter_lag_samples(params)
    scorers = {}
    for mode, log in logs.items():
        scorers[mode] = RunScorer(params, mode, lag, prediction=not scorers)
        for start in range(0, len(log.t), BLOCK_SAMPLES):
            scorers[mode].add(log_block(log, start, start + BLOCK_SAMPLES))
    return document(params, scorers, duration_s, seed, logs_timing(logs, duration_s) if timing is None else timing)


def logs_timing(logs: Mapping[str, RunLog], duration_s: float) -> dict:
    """The ``timing`` section of runs of ``duration_s`` each, from their step times."""
    first_log = next(iter(logs.values()))
    steps = {s: np.concatenate([log.step_ns[s] for log in logs.values()]) for s in first_log.step_ns}
    return timing_scores(steps, duration_s * len(logs), sum(log.wall_s for log in logs.values()))


def document(params: Mapping, scorers: Mapping[str, RunScorer], duration_s: float, seed: int,
             timing: dict) -> dict:
    """The ``--json`` document from the scorers of one or two runs (the first scored the prediction)."""
    first = next(iter(scorers.values()))
    return {
        'scenario': {'hs_m': params['sea.hs_m'], 'period_s': params['sea.mean_period_s'],
                     'heading_deg': params['sea.heading_deg'], 'duration_s': duration_s, 'seed': seed,
                     'settle_s': params['sim.settle_s']},
        'plant': {'model': params['plant.model']},
        'predictor': {'method': params['predictor.method']},
        'ship': first.ship.scores(),
        'sensor_tilt': first.tilt.scores(),
        'prediction': first.prediction.scores(),
        'controllers': {mode: scorer.controller_scores() for mode, scorer in scorers.items()},
        'timing': timing,
    }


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
    tilt = doc.get('sensor_tilt')
    if tilt is not None and tilt['sensed_differs']:       # the IMU's bias or coloured noise: also against it
        for label, key in (('max leg error vs sensed [mm]', 'error_max_mm'),
                           ('rms leg error vs sensed [mm]', 'error_rms_mm')):
            lines.append(f'{label:34s}' + ''.join(f"{ctrl[m]['vs_sensed'][key]:12.3f}" for m in modes))
    if len(modes) == 2:
        lines.append(f"MPC / MPMPC max error ratio: {ctrl['mpc']['error_max_mm'] / ctrl['mpmpc']['error_max_mm']:.2f}")
        if tilt is not None and tilt['sensed_differs']:
            lines.append('MPC / MPMPC max error ratio vs sensed: '
                         f"{ctrl['mpc']['vs_sensed']['error_max_mm'] / ctrl['mpmpc']['vs_sensed']['error_max_mm']:.2f}")
    for m in modes:
        c = ctrl[m]
        if c['samples_scored'] < c['samples_after_settle']:
            lines.append(f"warning: {m}: {c['samples_after_settle'] - c['samples_scored']} of "
                         f"{c['samples_after_settle']} samples after settling missing, not scored")
        if c['fallback_steps']:
            lines.append(f"warning: {m}: {c['fallback_steps']} of {c['samples_after_settle']} samples ran as "
                         "traditional MPC (no forecast in time)")
        if c.get('warm_up_samples'):
            lines.append(f"{m}: predictor warm-up: the first {c['warm_up_samples']} samples ran as traditional MPC "
                         "(no forecast yet; not counted as fallbacks)")
    p, s, t = doc['prediction'], doc['ship'], doc['timing']
    if not p['forecasts_scored']:
        lines.append('warning: no forecast after the settling time: the prediction is not scored')
    lines.append(f"ship roll {s['roll_deg_rms']:.2f} deg rms ({s['roll_deg_max']:.2f} max), "
                 f"pitch {s['pitch_deg_rms']:.2f} deg rms ({s['pitch_deg_max']:.2f} max)")
    if tilt is not None and tilt['sensed_differs']:
        lines.append(f"IMU bias + coloured noise (sensed - true): roll {tilt['roll_deg_rms']:.4f} deg rms "
                     f"({tilt['roll_deg_max']:.4f} max), pitch {tilt['pitch_deg_rms']:.4f} deg rms "
                     f"({tilt['pitch_deg_max']:.4f} max)")
    lines.append(f"predictor {doc['predictor']['method']}: order roll {p['ar_order']['roll']}, "
                 f"pitch {p['ar_order']['pitch']}; eq. 3 error vs true: roll {p['mu_percent_vs_true']['roll']:.3f} %, "
                 f"pitch {p['mu_percent_vs_true']['pitch']:.3f} % "
                 f"(per forecast {p['mu_percent_per_forecast']['roll']:.3f} "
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
