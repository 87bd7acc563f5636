"""``mpmpc-sim``: the offline MPC-vs-MPMPC comparison on one simulated sea."""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from typing import Mapping

import numpy as np

from mpmpc_bringup import cli_args
from mpmpc_bringup import metrics
from mpmpc_bringup.offline_sim import BLOCK_SAMPLES, STAGES, RunLog, log_block, run
from mpmpc_common.parameters import ParameterError, load_parameters
from mpmpc_controller.saturation import saturated
from mpmpc_predictor.motion_predictor import filter_lag_samples
from mpmpc_ship_sim.rao_table import RaoTable, RaoTableError


def summarize(params: Mapping, logs: Mapping[str, RunLog], duration_s: float, seed: int,
              timing: dict | None = None) -> dict:
    """The ``--json`` document of one or two runs on the same sea.

    ``timing`` replaces the section computed from the logs' step times (the
    graph measures its stages in the nodes).
    """
    lag = filter_lag_samples(params)
    scorers = {}
    for mode, log in logs.items():
        scorers[mode] = metrics.RunScorer(params, mode, lag, prediction=not scorers)
        for start in range(0, len(log.t), BLOCK_SAMPLES):
            scorers[mode].add(log_block(log, start, start + BLOCK_SAMPLES))
    return document(params, scorers, duration_s, seed, logs_timing(logs, duration_s) if timing is None else timing)


def logs_timing(logs: Mapping[str, RunLog], duration_s: float) -> dict:
    """The ``timing`` section of runs of ``duration_s`` each, from their step times."""
    first_log = next(iter(logs.values()))
    steps = {s: np.concatenate([log.step_ns[s] for log in logs.values()]) for s in first_log.step_ns}
    return metrics.timing_scores(steps, duration_s * len(logs), sum(log.wall_s for log in logs.values()))


def document(params: Mapping, scorers: Mapping[str, metrics.RunScorer], duration_s: float, seed: int,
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
    for key in metrics.RESIDUAL_KEYS:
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


def saturation_warnings(doc: dict) -> list[str]:
    """One warning line per controller whose run saturated (``controllers.<mode>.saturation``)."""
    lines = []
    for mode, scores in doc['controllers'].items():
        counts = scores['saturation']
        if not saturated(counts):
            continue
        parts = [f"{SATURATION_LABELS[kind]} in {sum(c)} samples (legs {' '.join(str(v) for v in c)})"
                 for kind, c in counts.items() if any(c)]
        lines.append(f"warning: {mode} saturated: {'; '.join(parts)}; its errors show the limits, "
                     'not the controller')
    return lines


def progress_bar(label: str):
    if not sys.stderr.isatty():
        return None

    def show(fraction: float) -> None:
        filled = int(fraction * 30)
        sys.stderr.write(f"\r{label:6s} [{'#' * filled}{'.' * (30 - filled)}] {fraction * 100:5.1f} %")
        if fraction >= 1.0:
            sys.stderr.write('\n')
        sys.stderr.flush()
    return show


def write_json(path: str, doc: dict) -> None:
    """Write ``doc`` to ``path`` whole or not at all (a temporary file renamed over it)."""
    directory = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(prefix='.' + os.path.basename(path) + '.', dir=directory)
    try:
        with os.fdopen(fd, 'w') as f:
            json.dump(doc, f, indent=2)
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise


# The per-sample record of a run (RunLog) is held in memory until it is scored (mpmpc-sim keeps
# only its step times).
RUN_MEMORY_BUDGET_BYTES = 2 << 30


def max_duration_s(params: Mapping, whole_record: bool = True) -> float:
    """Longest run whose record (``whole_record``; else its step times alone) fits
    ``RUN_MEMORY_BUDGET_BYTES`` with both controllers [s]."""
    horizon = params['controller.model.delay_steps'] + params['controller.prediction_horizon']
    samples = 1 + 2 + 2 + 2 + 2 * horizon + 2 + 6 + 6 + 6 if whole_record else 0
    per_sample = 8 * (samples + len(STAGES)) + whole_record
    return RUN_MEMORY_BUDGET_BYTES / (2 * per_sample) * params['timing.sample_time_s']


def run_parameters(args: argparse.Namespace, prog: str, whole_record: bool = True) -> dict | None:
    """The validated parameters of a run, or None after printing why not (the caller exits 2);
    ``whole_record``: see :func:`max_duration_s`."""
    try:
        overrides = {}
        if args.seed is not None:
            overrides['sea.seed'] = args.seed
        if args.plant is not None:
            overrides['plant.model'] = args.plant
        params = load_parameters(args.params, overrides)
        if params['ship.rao_file']:
            RaoTable.from_csv(params['ship.rao_file']).check_band(params['sea.omega_min_rad_s'],
                                                                  params['sea.omega_max_rad_s'])
    except (ParameterError, RaoTableError) as exc:
        print(f'{prog}: {exc}', file=sys.stderr)
        return None
    longest_s = max_duration_s(params, whole_record)
    if not params['sim.settle_s'] + 1.0 < args.duration <= longest_s:
        print(f"{prog}: --duration {args.duration:g} must exceed sim.settle_s + 1 = "
              f"{params['sim.settle_s'] + 1:g} s and be at most {longest_s:.0f} s (the run's "
              f"{'record is' if whole_record else 'step times are'} held in memory: {RUN_MEMORY_BUDGET_BYTES >> 20} MiB)",
              file=sys.stderr)
        return None
    return params


def main(argv: list[str] | None = None) -> int:
    parser = cli_args.sim_parser()
    args = parser.parse_args(argv)
    params = run_parameters(args, 'mpmpc-sim', whole_record=False)
    if params is None:
        return 2
    modes = ('mpc', 'mpmpc') if args.controller == 'both' else (args.controller,)
    seed = params['sea.seed']
    lag = filter_lag_samples(params)
    scorers, logs = {}, {}
    try:
        for m in modes:         # scored as it runs: only the step times are kept
            scorers[m] = metrics.RunScorer(params, m, lag, prediction=not scorers)
            logs[m] = run(params, m, args.duration, seed, progress_bar(m), blocks=scorers[m].add)
    except KeyboardInterrupt:
        print('\nmpmpc-sim: interrupted', file=sys.stderr)
        return 130
    doc = document(params, scorers, args.duration, seed, logs_timing(logs, args.duration))
    print(format_table(doc))
    for line in saturation_warnings(doc):
        print(f'mpmpc-sim: {line}', file=sys.stderr)
    if args.json:
        try:
            write_json(args.json, doc)
        except OSError as exc:
            print(f'mpmpc-sim: cannot write {args.json}: {exc}', file=sys.stderr)
            return 2
    return 0


if __name__ == '__main__':
    sys.exit(main())
