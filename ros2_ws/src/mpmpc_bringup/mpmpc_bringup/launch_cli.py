"""``mpmpc-launch``: run the ROS 2 graph (ship/IMU, predictor, controller, HDUs) and score it."""
from __future__ import annotations

import os
import signal
import sys
import threading

import numpy as np

from mpmpc_analysis.metrics import format_table, summarize
from mpmpc_analysis.offline_sim import STAGES
from mpmpc_analysis.run_status import (
    EXIT_REFUSED,
    deadline_reasons,
    drop_reasons,
    exit_code,
    imu_fault_reasons,
    operability_reasons,
    status_lines,
    status_word,
)
from mpmpc_analysis.sim_cli import progress_bar, run_parameters, saturation_warnings, write_json
from mpmpc_bringup.graph_runner import ForeignGraph, GraphError, GraphRun, NodeFailed, run_graph
from mpmpc_common import cli_args
from mpmpc_common.output_paths import output_problem
from mpmpc_common.realtime import apply_realtime, check_realtime_arguments, realtime_argv
from mpmpc_recording.recorder import record_paths, writable
from mpmpc_recording.recorder_node import launch_recorder

NODE_OF_STAGE = {'predictor': 'predictor', 'controller': 'stabilizer_controller', 'plant': 'hdu_plant'}


def graph_timing(runs, simulated_s: float) -> dict:
    """mpmpc-sim's timing section from the nodes' own step-time reports (their last 1000 steps)."""
    def stage_values(key):
        out = {}
        for stage in STAGES:
            values = [float(r.node_values.get(NODE_OF_STAGE[stage], {}).get(key, 'nan')) for r in runs]
            out[stage] = float(np.nanmax(values)) if np.isfinite(values).any() else None
        return out
    wall = sum(r.log.wall_s for r in runs)
    return {'realtime_factor': simulated_s / wall if wall > 0 else None,
            'step_us_p50': stage_values('step_us_p50'), 'step_us_p99': stage_values('step_us_p99')}


def pooled_graph(runs) -> dict:
    """One ``graph`` section for all runs: worst rate, summed misses, worst latency percentiles."""
    first = runs[0].graph
    lat = [r.graph['latency_ms'] for r in runs]

    def worst(key):
        values = [v[key] for v in lat if v[key] is not None]
        return max(values) if values else None
    return {'rate_hz': min(r.graph['rate_hz'] for r in runs),
            'deadline_misses': sum(r.graph['deadline_misses'] for r in runs),
            'latency_ms': {k: worst(k) for k in ('p50', 'p99', 'max')},
            'executor': first['executor'], 'processes': first['processes'], 'clock': first['clock'],
            'ros_domain_id': first['ros_domain_id'],
            'missing_commands': sum(r.graph['missing_commands'] for r in runs)}


def node_counters(node_values: dict) -> dict:
    """The nodes' own counters (integer values of their last ``/diagnostics`` report), by node.

    They count from each node's start, the start-up handshake included, up to a report sent after
    the run's end (``NodeReports.reported_after``): the numbers a recording's last reports hold.
    """
    return {node: {key: int(value) for key, value in values.items()
                   if not key.startswith('matched ') and value.lstrip('-').isdigit()}
            for node, values in sorted(node_values.items())}


# What the console says of each node's account (the JSON has every counter).
ACCOUNT = {'hdu_plant': ('deadline_misses', 'late_ticks', 'hold_steps', 'accepted_commands'),
           'stabilizer_controller': ('steps', 'warm_up_steps', 'fallback_steps', 'late_forecasts', 'reused_forecasts',
                                     'imu_late_steps',
                                     'stale_samples'),
           'predictor': ('forecasts', 'restarts'), 'ship_sim': ('samples', 'late_samples', 'skipped_samples')}


def format_account(mode: str, counters: dict) -> str:
    """One line per node of the headline counters and the messages it dropped or could not read."""
    lines = [f'{mode} run, as the nodes counted (their last reports):']
    for node, keys in ACCOUNT.items():
        values = counters.get(node)
        if values is None:
            lines.append(f'  {node:22s} no report')
            continue
        dropped = sum(v for k, v in values.items() if k.startswith('dropped_')) + values.get('bad_messages', 0)
        if 'warm_up_steps' in values:       # the node's fallback_steps include its warm-up: shown apart
            values = dict(values, fallback_steps=values['fallback_steps'] - values['warm_up_steps'])
        lines.append(f'  {node:22s} ' + ', '.join(f'{k} {values[k]}' for k in keys if k in values)
                     + f', dropped or unreadable messages {dropped}')
    return '\n'.join(lines)


def run_reasons(doc: dict, runs: list[GraphRun], params) -> dict[str, list[str]]:
    """What makes completed runs not ``ok``, by kind (``mpmpc_analysis.run_status``): one line each."""
    samples = int(round(doc['scenario']['duration_s'] / params['timing.sample_time_s']))
    return {'operability': operability_reasons(doc, params),
            'foreign_graph': [f'{r.log.mode}: on the domain at start, foreign nodes: ' + ', '.join(r.foreign_nodes)
                              for r in runs if r.foreign_nodes],
            'foreign_publishers': [f'{r.log.mode}: {line}' for r in runs for line in r.foreign_publishers],
            'dropped_messages': drop_reasons(doc['graph']['nodes'], samples),
            'deadline_misses': deadline_reasons(doc['graph']),
            'imu_fault': imu_fault_reasons(doc['graph']['nodes'])}


def launch_visualizer(params):
    """``run_graph``'s ``extra_nodes`` hook: the visualizer in the launcher's process."""
    from mpmpc_bringup.visualizer_node import VisualizerNode
    return lambda context: [VisualizerNode(params, context=context)]


def main(argv: list[str] | None = None) -> int:
    parser = cli_args.launch_parser()
    args = parser.parse_args(argv)
    params = run_parameters(args, 'mpmpc-launch')
    if params is None:
        return 2
    refused = check_realtime_arguments(args)
    if refused:
        print(f'mpmpc-launch: {refused}', file=sys.stderr)
        return 2
    for warning in apply_realtime(args.rt_priority, args.cpus):    # the monitor, recorder (and --in-process nodes)
        print(f'mpmpc-launch: warning: {warning}', file=sys.stderr)
    modes = ('mpc', 'mpmpc') if args.controller == 'both' else (args.controller,)
    lockstep = args.clock == 'lockstep'
    records = record_paths(args.record, modes) if args.record else {}
    if args.record and not writable(args.record):
        print(f'mpmpc-launch: cannot write {args.record}: not in a writable directory', file=sys.stderr)
        return 2
    problem = output_problem([('--json', args.json), *(('--record', path) for path in records.values())])
    if problem:
        print(f'mpmpc-launch: {problem}', file=sys.stderr)
        return EXIT_REFUSED
    # Ctrl-C and SIGTERM end a run between callbacks (nodes destroyed, a recording finished).
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    runs = []
    failure, error = None, None
    try:
        for mode in modes:
            print(f'mpmpc-launch: {mode}, {args.clock}, {"one process" if args.in_process else "5 processes"}, '
                  f'{args.duration:g} s', file=sys.stderr)
            extra = []
            if mode in records:
                extra.append(launch_recorder(records[mode], params, mode, args.duration, lockstep, args.in_process))
            if args.visualize:
                extra.append(launch_visualizer(params))
            extra_nodes = None if not extra else (
                lambda context, hooks=tuple(extra): [n for h in hooks for n in h(context)])
            runs.append(run_graph(params, mode, args.duration, lockstep, args.in_process, stop=stop,
                                  report_progress=progress_bar(mode), extra_nodes=extra_nodes,
                                  extra_subscribers=int(mode in records),
                                  node_args=realtime_argv(args.rt_priority, args.cpus),
                                  foreign_graph=args.foreign_graph))
            if mode in records:
                print(f'mpmpc-launch: recorded {records[mode]} ({os.path.getsize(records[mode]) / 1e6:.2f} MB)',
                      file=sys.stderr)
    except GraphError as exc:
        failure = ('node_failed' if isinstance(exc, NodeFailed) else
                   'foreign_graph' if isinstance(exc, ForeignGraph) else 'graph_failed')
        error = str(exc)
        print(f'mpmpc-launch: {exc}', file=sys.stderr)
    except KeyboardInterrupt:
        failure, error = 'interrupted', 'interrupted'
        print('mpmpc-launch: interrupted', file=sys.stderr)
    # The JSON holds what was measured (the runs that completed) and how the launch ended.
    doc = {}
    reasons: dict[str, list[str]] = {}
    if runs:
        logs = {r.log.mode: r.log for r in runs}
        doc = summarize(params, logs, args.duration, params['sea.seed'],
                        graph_timing(runs, args.duration * len(runs)))
        doc['graph'] = pooled_graph(runs)
        doc['graph']['nodes'] = {r.log.mode: node_counters(r.node_values) for r in runs}
        reasons = run_reasons(doc, runs, params)
        if failure != 'interrupted':        # what completed, beside the status that says how it ended
            print(format_table(doc))
            for mode, counters in doc['graph']['nodes'].items():
                print(format_account(mode, counters))
            g = doc['graph']
            line = (f"graph: {g['clock']}, {g['processes']} process(es), {g['executor']}, "
                    f"ROS domain {g['ros_domain_id']}")
            if g['clock'] == 'realtime':        # lockstep has no deadlines: the chain waits for each sample
                lat = ' '.join(f'{k} {v:.2f}' for k, v in g['latency_ms'].items() if v is not None) or 'none'
                line += (f", rate {g['rate_hz']:.2f} Hz, deadline misses {g['deadline_misses']} of the scored "
                         f"samples, command latency ms {lat}")
            print(line)
        for line in saturation_warnings(doc):
            print(f'mpmpc-launch: {line}', file=sys.stderr)
    status = status_word(failure, reasons)
    lines = [error] if failure else [line for kind in reasons.values() for line in kind]
    print('\n'.join(status_lines(status, lines)))
    doc['status'] = status
    doc['status_reasons'] = lines
    doc['runs_completed'] = [r.log.mode for r in runs]
    if error:
        doc['error'] = error
    if args.json:
        try:
            write_json(args.json, doc)
        except OSError as exc:
            print(f'mpmpc-launch: cannot write {args.json}: {exc}', file=sys.stderr)
            return 2
    return exit_code(status)


if __name__ == '__main__':
    sys.exit(main())
