"""Smoke test of the graph benchmark with its stand-in algorithms (``make bench`` itself is not run in CI)."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parent / 'benchmarks' / 'bench_graph.py'


@pytest.mark.parametrize('config, processes', [(1, 1), (3, 5)])
def test_lockstep_graph_with_constant_algorithms_runs(ros_domain, config, processes):
    """In one process (patched classes) and in five (the wrapper as each node's interpreter)."""
    out = subprocess.run([sys.executable, str(BENCH), '--only', str(config), '--lockstep', '2', '--null-algorithms'],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    clock, n, rate, misses, *_, speed = out.stdout.split()
    assert (clock, int(n), float(rate), int(misses)) == ('lockstep', processes, 100.0, 0), out.stdout
    assert float(speed) > 1.0, out.stdout
