"""``mpmpc-sim``: the offline MPC-vs-MPMPC comparison on one simulated sea."""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from typing import Mapping

from mpmpc_analysis import metrics
from mpmpc_analysis.metrics import SATURATION_LABELS, document, format_table, logs_timing
from mpmpc_analysis.offline_sim import STAGES, run
from mpmpc_analysis.run_status import EXIT_REFUSED, exit_code, operability_reasons, status_lines, status_word
from mpmpc_common import cli_args
from mpmpc_common.output_paths import output_problem
from mpmpc_common.parameters import ParameterError, forecast_horizon, load_parameters
from mpmpc_controller.saturation import saturated
from mpmpc_predictor.motion_predictor import filter_lag_samples
from mpmpc_ship_sim.rao_table import RaoTable, RaoTableError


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
    samples = 1 + 2 + 2 + 2 + 2 * forecast_horizon(params) + 2 + 6 + 6 + 6 if whole_record else 0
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
              f"{'record is' if whole_record else 'step times are'} held in memory: "
              f"{RUN_MEMORY_BUDGET_BYTES >> 20} MiB)",
              file=sys.stderr)
        return None
    return params


def main(argv: list[str] | None = None) -> int:
    parser = cli_args.sim_parser()
    args = parser.parse_args(argv)
    params = run_parameters(args, 'mpmpc-sim', whole_record=False)
    if params is None:
        return 2
    problem = output_problem([('--json', args.json)])
    if problem:
        print(f'mpmpc-sim: {problem}', file=sys.stderr)
        return EXIT_REFUSED
    modes = ('mpc', 'mpmpc') if args.controller == 'both' else (args.controller,)
    pipeline = len(os.sched_getaffinity(0)) >= 2 if args.pipeline is None else args.pipeline
    seed = params['sea.seed']
    lag = filter_lag_samples(params)
    scorers, logs = {}, {}
    try:
        for m in modes:         # scored as it runs: only the step times are kept
            scorers[m] = metrics.RunScorer(params, m, lag, prediction=not scorers)
            logs[m] = run(params, m, args.duration, seed, progress_bar(m), blocks=scorers[m].add,
                          pipeline=pipeline)
    except KeyboardInterrupt:
        print('\nmpmpc-sim: interrupted', file=sys.stderr)
        return 130
    doc = document(params, scorers, args.duration, seed, logs_timing(logs, args.duration))
    print(format_table(doc))
    reasons = {'operability': operability_reasons(doc, params)}
    doc['status'] = status_word(None, reasons)
    doc['status_reasons'] = reasons['operability']
    print('\n'.join(status_lines(doc['status'], doc['status_reasons'])))
    for line in saturation_warnings(doc):
        print(f'mpmpc-sim: {line}', file=sys.stderr)
    if args.json:
        try:
            write_json(args.json, doc)
        except OSError as exc:
            print(f'mpmpc-sim: cannot write {args.json}: {exc}', file=sys.stderr)
            return 2
    return exit_code(doc['status'])


if __name__ == '__main__':
    sys.exit(main())
