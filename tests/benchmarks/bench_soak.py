"""Soak of ``mpmpc-sim``: peak and late RSS of long runs (the goal: 3600 s in <= 400 MB).

Runs ``python -m mpmpc_analysis.sim_cli --duration D`` (both controllers, the defaults) for each
``--durations`` in its own process and samples its RSS from /proc every second. A run scored as
it goes holds no per-sample record, so the RSS after the first minute should stay flat. Run with
``make soak`` (which also runs the real-time graph's soak, bench_record.py); figures are
printed, not asserted.
"""
import argparse
import os
import subprocess
import sys
import time

from rss import RssSampler

GOAL_PEAK_MB = 400.0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--durations', type=float, nargs='+', default=[3600.0], help='simulated seconds')
    parser.add_argument('--plant', choices=('hydraulic', 'linear'), default=None)
    args = parser.parse_args()
    print(f'load average {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f} {os.getloadavg()[2]:.2f} (2 cores shared: '
          'timing is indicative)')
    print(f"{'duration s':>10s} {'wall s':>7s} {'peak MB':>8s} {'RSS @60s':>9s} {'end MB':>7s} {'growth MB':>10s}  "
          f'(goal peak <= {GOAL_PEAK_MB:.0f} MB)')
    for duration in args.durations:
        command = [sys.executable, '-m', 'mpmpc_analysis.sim_cli', '--duration', f'{duration:g}']
        if args.plant:
            command += ['--plant', args.plant]
        start = time.perf_counter()
        process = subprocess.Popen(command, stdout=subprocess.PIPE, text=True)
        with RssSampler(process.pid) as sampler:
            out = process.stdout.read()
            _, status, usage = os.wait4(process.pid, 0)       # its rusage: the exact peak (ru_maxrss, kB)
            process.returncode = os.waitstatus_to_exitcode(status)
        wall = time.perf_counter() - start
        if process.returncode:
            print(f'{duration:10g} failed with exit code {process.returncode}')
            continue
        series = next(iter(sampler.samples.values()))
        peak = usage.ru_maxrss * 1024 / 1e6
        late = [r for t, r in series if t >= 60.0] or [series[-1][1]]
        print(f'{duration:10g} {wall:7.0f} {peak:8.1f} {late[0] / 1e6:9.1f} {late[-1] / 1e6:7.1f} '
              f'{(late[-1] - late[0]) / 1e6:10.1f}')
        for name, worker in list(sampler.samples.items())[1:]:     # the pipeline's ship side, one per run
            print(f'  {name}: peak {max(r for _, r in worker) / 1e6:.1f} MB RSS (pages shared with its parent '
                  'count in both)')
        print('  ' + next(line for line in out.splitlines() if line.startswith('real-time factor')))


if __name__ == '__main__':
    main()
