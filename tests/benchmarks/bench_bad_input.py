"""Wall time and peak RSS of every program refusing a bad file (goal: < 2 s, < 200 MB each): a
billion-laughs and a random-byte parameter file (--params, or --ros-args --params-file for the nodes),
and a recording of random bytes for mpmpc-replay / mpmpc-report. tests/test_bad_input.py checks the
exit code, the one line and the memory; the time is this figure.
usage: python tests/benchmarks/bench_bad_input.py [--repeat N]
"""
import argparse
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from test_bad_input import NODES, PROGRAMS, bad_files, command  # noqa: E402


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--repeat', type=int, default=3, help='runs per case (default 3)')
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        files = bad_files(Path(tmp))
        cases = [(prog, ['--params', files[f], *({'mpmpc-sweep': ['--out', tmp],
                                                   'mpmpc-record': [f'{tmp}/x.mcap']}.get(prog, []))], f)
                 for prog in PROGRAMS for f in ('laughs.yaml', 'random.yaml')]
        cases += [(prog, ['--ros-args', '--params-file', files[f]], f) for prog in NODES
                  for f in ('laughs.yaml', 'random.yaml')]
        cases += [('mpmpc-replay', [files['random.mcap']], 'random.mcap'),
                  ('mpmpc-report', [files['random.mcap'], '--out', tmp], 'random.mcap')]
        worst = 0.0
        for prog, argv, name in cases:
            times, codes = [], set()
            for _ in range(args.repeat):
                start = time.perf_counter()
                codes.add(subprocess.run([*command(prog), *argv], capture_output=True).returncode)
                times.append(time.perf_counter() - start)
            worst = max(worst, max(times))
            print(f'{prog:18s} {name:12s} exit {",".join(map(str, sorted(codes)))}  '
                  f'median {statistics.median(times):.2f} s  worst {max(times):.2f} s')
        peak_mb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
        print(f'worst {worst:.2f} s (goal < 2 s); largest child {peak_mb:.0f} MB (goal < 200 MB)')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
