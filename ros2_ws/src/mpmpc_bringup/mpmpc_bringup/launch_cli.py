"""``mpmpc-launch``: run the ROS 2 graph (ship/IMU, predictor, controller, HDUs) and score it."""
from __future__ import annotations

import os
import signal
import sys
import threading

import numpy as np

from mpmpc_bringup import cli_args
from mpmpc_bringup.graph_runner import GraphError, NodeFailed, run_graph
from mpmpc_bringup.offline_sim import STAGES
from mpmpc_bringup.recorder_node import launch_recorder, record_paths, writable
from mpmpc_bringup.sim_cli import format_table, run_parameters, saturation_warnings, summarize, write_json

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
            'missing_commands': sum(r.graph['missing_commands'] for r in runs)}


def graph_line(g: dict) -> str:
    """The graph's summary line; latency and deadlines only in real time (lockstep waits for every node)."""
    line = f"graph: {g['clock']}, {g['processes']} process(es), {g['executor']}, rate {g['rate_hz']:.2f} Hz"
    if g['clock'] == 'lockstep':
        return line
    lat = g['latency_ms']
    text = ', '.join(f'{k} {v:.2f}' for k, v in lat.items() if v is not None) or 'none measured'
    return f"{line}, deadline misses {g['deadline_misses']}, command latency [ms]: {text}"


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
    modes = ('mpc', 'mpmpc') if args.controller == 'both' else (args.controller,)
    lockstep = args.clock == 'lockstep'
    records = record_paths(args.record, modes) if args.record else {}
    if args.record and not writable(args.record):
        print(f'mpmpc-launch: cannot write {args.record}: not in a writable directory', file=sys.stderr)
        return 2
    # Ctrl-C and SIGTERM end a run between callbacks (nodes destroyed, a recording finished).
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    runs = []
    status, error = 'ok', None
    try:
        for mode in modes:
            print(f'mpmpc-launch: {mode}, {args.clock}, {"one process" if args.in_process else "5 processes"}, '
                  f'{args.duration:g} s', file=sys.stderr)
            extra = []
            if mode in records:
                extra.append(launch_recorder(records[mode], params, mode, args.duration, lockstep, args.in_process))
            if args.visualize:
                extra.append(launch_visualizer(params))
            runs.append(run_graph(params, mode, args.duration, lockstep, args.in_process, stop=stop,
                                  extra_nodes=(lambda context, hooks=tuple(extra): [n for h in hooks for n in h(context)])
                                  if extra else None, extra_subscribers=int(mode in records)))
            if mode in records:
                print(f'mpmpc-launch: recorded {records[mode]} ({os.path.getsize(records[mode]) / 1e6:.2f} MB)',
                      file=sys.stderr)
    except GraphError as exc:
        status, error = ('node_failed' if isinstance(exc, NodeFailed) else 'graph_failed'), str(exc)
        print(f'mpmpc-launch: {exc}', file=sys.stderr)
    except KeyboardInterrupt:
        status, error = 'interrupted', 'interrupted'
        print('mpmpc-launch: interrupted', file=sys.stderr)
    # The JSON holds what was measured (the runs that completed) and how the launch ended.
    doc = {}
    if runs:
        logs = {r.log.mode: r.log for r in runs}
        doc = summarize(params, logs, args.duration, params['sea.seed'],
                        graph_timing(runs, args.duration * len(runs)))
        doc['graph'] = pooled_graph(runs)
        if status == 'ok':
            print(format_table(doc))
            print(graph_line(doc['graph']))
        for line in saturation_warnings(doc):
            print(f'mpmpc-launch: {line}', file=sys.stderr)
    doc['status'] = status
    doc['runs_completed'] = [r.log.mode for r in runs]
    if error:
        doc['error'] = error
    if args.json:
        try:
            write_json(args.json, doc)
        except OSError as exc:
            print(f'mpmpc-launch: cannot write {args.json}: {exc}', file=sys.stderr)
            return 2
    return {'ok': 0, 'interrupted': 130}.get(status, 1)


if __name__ == '__main__':
    sys.exit(main())
