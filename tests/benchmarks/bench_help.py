"""Wall time of `--help` of every console script, as a fresh process (goal: < 0.5 s each).

Runs `python -c 'from mpmpc_bringup.cli import run; run(PROG, ["--help"])'`, which is what the
installed console script does, a few times, and prints the median and the worst per program; also
checks that each help text mentions a default for every option.
usage: python tests/benchmarks/bench_help.py [--repeat N]
"""
import argparse
import statistics
import subprocess
import sys
import time

from mpmpc_common.cli_args import PARSERS


def options_without_default(prog: str) -> list[str]:
    """Options whose help says no default (flags and required ones say what happens without them)."""
    missing = []
    for action in PARSERS[prog]()._actions:
        if action.option_strings and action.dest != 'help' and 'default' not in (action.help or '') \
                and 'required' not in (action.help or ''):
            missing.append(action.option_strings[-1])
    return missing


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--repeat', type=int, default=5, help='runs per program (default 5)')
    args = parser.parse_args()
    worst_all = 0.0
    print(f"{'program':18s} {'median [s]':>10s} {'worst [s]':>10s}  options without a default")
    for prog in PARSERS:
        times = []
        for _ in range(args.repeat):
            start = time.perf_counter()
            code = f'from mpmpc_bringup.cli import run; run({prog!r}, ["--help"])'
            done = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True)
            times.append(time.perf_counter() - start)
            if done.returncode != 0 or 'usage:' not in done.stdout or '``' in done.stdout:
                print(f'{prog}: bad help (exit {done.returncode}): {done.stderr[-300:]}')
                return 1
        worst_all = max(worst_all, max(times))
        print(f'{prog:18s} {statistics.median(times):10.3f} {max(times):10.3f}  '
              f"{' '.join(options_without_default(prog)) or '-'}")
    print(f'worst {worst_all:.3f} s (goal < 0.5 s)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
