"""A real-time five-process run whose ship or predictor stalls once, beside the offline run on the same samples.

The ship (``--node predictor_node``: the predictor; ``controller_node``: the controller) is stopped (SIGSTOP)
``--stall-for`` seconds long,
``--stall-at`` seconds after its process appears (2.5 s: during the launcher's start-up, before the
recorded run; 30 s: inside it), then continued. Printed: the chain's account (misses, fallbacks, the
ship's late and skipped samples, the controller's late and reused forecasts and stale samples, the
plant's own misses, holds and late ticks), the MPMPC max leg error of the run and of the offline run on
the same samples of the sea, and per 10 s of the run how far its legs and forecasts are from the offline
run's. Figures, not asserted.

    python tests/benchmarks/bench_stall.py [--realtime 60] [--stall-at 2.5] [--stall-for 0.3]
        [--node predictor_node] [--params FILE.yaml]
"""
from __future__ import annotations

import argparse
import os
import signal
import threading
import time

import numpy as np

from mpmpc_analysis import offline_sim
from mpmpc_analysis.metrics import summarize
from mpmpc_bringup.graph_runner import run_graph
from mpmpc_common.parameters import load_parameters
from rss import descendants, process_name


def stall_the_node(node: str, at_s: float, for_s: float, stop: threading.Event) -> None:
    """SIGSTOP the node process ``node`` (its module's name) ``at_s`` after it appears, for ``for_s``."""
    while not stop.is_set():
        pids = [pid for pid in descendants(os.getpid()) if process_name(pid) == node]
        if pids:
            break
        time.sleep(0.05)
    else:
        return
    if stop.wait(at_s):
        return
    os.kill(pids[0], signal.SIGSTOP)
    time.sleep(for_s)
    os.kill(pids[0], signal.SIGCONT)
    print(f'{node} (pid {pids[0]}) stopped for {for_s:g} s, {at_s:g} s after it started', flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--realtime', type=float, default=60.0, help='seconds of the recorded run (default 60)')
    parser.add_argument('--stall-at', type=float, default=2.5, help='seconds after the node started (default 2.5)')
    parser.add_argument('--stall-for', type=float, default=0.3, help='seconds the node is stopped (default 0.3)')
    parser.add_argument('--node', choices=('ship_sim_node', 'predictor_node', 'controller_node'),
                        default='ship_sim_node',
                        help='the node process stopped (default ship_sim_node)')
    parser.add_argument('--params', metavar='FILE.yaml', help='ROS 2 parameter YAML over the defaults (default none)')
    args = parser.parse_args()
    params = load_parameters(args.params)
    dt = params['timing.sample_time_s']
    stop = threading.Event()
    staller = threading.Thread(target=stall_the_node, args=(args.node, args.stall_at, args.stall_for, stop),
                               daemon=True)
    staller.start()
    print(f'load average {os.getloadavg()[0]:.2f}; five processes, real time, MPMPC, {args.realtime:g} s, seed '
          f"{params['sea.seed']}", flush=True)
    try:
        run = run_graph(params, 'mpmpc', args.realtime, lockstep=False, in_process=False)
    finally:
        stop.set()
        staller.join()
    log = run.log
    steps = np.round(log.t / dt).astype(int)
    offline = offline_sim.run(params, 'mpmpc', (steps[-1] + 2) * dt, params['sea.seed'])
    ship, controller, plant = (run.node_values[n] for n in ('ship_sim', 'stabilizer_controller', 'hdu_plant'))
    scores = summarize(params, {'mpmpc': log}, args.realtime, params['sea.seed'], timing={})['controllers']['mpmpc']
    settle = int(round(params['sim.settle_s'] / dt))
    offline_error = np.abs(offline.legs[steps] - offline.reference[steps]).max(axis=1)[settle:].max() * 1e3
    print(f"misses {run.graph['deadline_misses']}, fallbacks {scores['fallback_steps']}, ship late "
          f"{ship.get('late_samples', 0)} skipped {ship.get('skipped_samples', 0)}, controller late forecasts "
          f"{controller.get('late_forecasts', 0)} (reused {controller.get('reused_forecasts', 0)}), stale samples "
          f"{controller.get('stale_samples', 0)}; "
          f"commands not recorded {run.graph['missing_commands']}; plant deadline misses "
          f"{plant.get('deadline_misses', 0)}, hold steps {plant.get('hold_steps', 0)}, late ticks "
          f"{plant.get('late_ticks', 0)}")
    print(f"MPMPC max leg error {scores['error_max_mm']:.4f} mm; offline on the same samples {offline_error:.4f} mm")
    slew = np.abs(np.diff(log.valve, axis=0))
    print(f"max leg speed {scores['leg_speed_max_mm_s']:.1f} mm/s (limit "
          f"{params['controller.leg_speed_limit_mps'] * 1e3:.0f}); max |valve command| "
          f"{np.nanmax(np.abs(log.valve)):.2f}, max change a sample {np.nanmax(slew):.2f}")
    legs_apart = np.abs(log.legs - offline.legs[steps]).max(axis=1) * 1e3
    forecasts_apart = np.abs(log.forecast - offline.forecast[steps]).max(axis=(1, 2))
    block = int(round(10.0 / dt))
    print(f"{'run s':>8s} {'legs apart mm':>14s} {'forecasts apart rad':>20s}")
    for start in range(0, len(steps), block):
        part = slice(start, start + block)
        print(f'{start * dt:4.0f}-{min(start + block, len(steps)) * dt:<3.0f} {np.nanmax(legs_apart[part]):14.2e} '
              f'{np.nanmax(forecasts_apart[part]) if np.isfinite(forecasts_apart[part]).any() else np.nan:20.2e}')


if __name__ == '__main__':
    main()
