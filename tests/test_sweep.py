"""mpmpc-sweep: the same rows on an embedded LocalCluster, on a real Dask cluster and from mpmpc-sim case by
case; a killed worker and a Ctrl-C lose nothing and duplicate nothing; bad input is one line and exit 2."""
from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest
import yaml

from mpmpc_analysis import sim_cli, sweep_cli
from mpmpc_analysis.sweep import ResultStore, SweepError, case_key, comparable, flatten_doc, parse_axis

# 2 Hs x 1 period x 2 headings x 2 seeds x 2 controllers = 16 runs of 12 s: long enough to be stopped midway.
# MPMPC_SWEEP_ACCEPTANCE=1: the 2 x 2 x 2 x 2-seed grid of 30 s runs (32 rows), slower.
if os.environ.get('MPMPC_SWEEP_ACCEPTANCE') == '1':
    PERIODS, DURATION, RUNS = ['5.4', '7.0'], '30', 32
else:
    PERIODS, DURATION, RUNS = ['5.4'], '12', 16
GRID = ['--hs', '1.0', '2.1', '--period', *PERIODS, '--heading', '150', '180', '--seeds', '2', '--duration', DURATION,
        '--controller', 'both']


def _rows(directory: Path) -> list[dict]:
    return pq.read_table(directory / ResultStore.FILENAME).to_pylist()


def _by_key(rows: list[dict]) -> dict[str, dict]:
    return {r['case_key']: comparable(r) for r in rows}


def _sweep_command(out: Path, *extra: str) -> list[str]:
    return [sys.executable, '-m', 'mpmpc_analysis.sweep_cli', *GRID, '--out', str(out), *extra]


def _wait_for_rows(path: Path, at_least: int, timeout_s: float) -> int:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if path.exists():
            n = pq.read_table(path).num_rows       # never a partial file: a read always succeeds
            if n >= at_least:
                return n
        time.sleep(0.02)
    raise AssertionError(f'{path}: fewer than {at_least} rows after {timeout_s} s')


@pytest.fixture(scope='module')
def reference(tmp_path_factory) -> dict[str, dict]:
    """The grid swept on an embedded LocalCluster of two workers, uninterrupted."""
    out = tmp_path_factory.mktemp('local')
    assert sweep_cli.main([*GRID, '--out', str(out), '--workers', '2']) == 0
    rows = _rows(out)
    assert len(rows) == RUNS and len({r['case_key'] for r in rows}) == RUNS
    assert (out / 'summary.md').exists() and (out / 'gain_mpmpc_over_mpc.png').exists()
    return _by_key(rows)


@pytest.mark.slow
def test_sweep_rows_are_mpmpc_sim_runs(reference, tmp_path):
    """Each sea through mpmpc-sim --controller both gives the sweep's two rows, number for number."""
    rows = list(reference.values())
    seas = sorted({(r['scenario.hs_m'], r['scenario.period_s'], r['scenario.heading_deg'], r['scenario.seed'])
                   for r in rows})
    assert len(seas) == RUNS // 2
    matched = 0
    for hs, period, heading, seed in seas:
        params = tmp_path / 'sea.yaml'
        params.write_text(yaml.safe_dump({'/**': {'ros__parameters': {'sea': {
            'hs_m': hs, 'mean_period_s': period, 'heading_deg': heading}}}}))
        doc_path = tmp_path / 'sim.json'
        assert sim_cli.main(['--params', str(params), '--seed', str(seed), '--duration', DURATION,
                             '--controller', 'both', '--json', str(doc_path)]) in (0, 3)    # 3: not operable
        doc = json.loads(doc_path.read_text())
        for mode in ('mpc', 'mpmpc'):
            expected = comparable(flatten_doc(doc, mode))
            found = [r for r in rows if (r['controller'], r['scenario.seed'], r['scenario.hs_m'],
                                         r['scenario.period_s'], r['scenario.heading_deg'])
                     == (mode, seed, hs, period, heading)]
            assert found == [expected]
            matched += 1
    assert matched == RUNS


@pytest.fixture(scope='module')
def dask_cluster(tmp_path_factory):
    """``dask scheduler`` and two ``dask worker`` processes on localhost; yields (address, worker processes)."""
    directory = tmp_path_factory.mktemp('cluster')
    scheduler_file = directory / 'scheduler.json'
    dask = [sys.executable, '-m', 'distributed.cli.dask_scheduler']
    procs = [subprocess.Popen([*dask, '--host', '127.0.0.1', '--port', '0', '--dashboard-address', ':0',
                               '--scheduler-file', str(scheduler_file)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        end = time.monotonic() + 60
        while not scheduler_file.exists() and time.monotonic() < end:
            time.sleep(0.1)
        address = json.loads(scheduler_file.read_text())['address']
        workers = [subprocess.Popen([sys.executable, '-m', 'distributed.cli.dask_worker', address, '--nthreads', '1',
                                     '--no-nanny', '--no-dashboard'],
                                    stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL) for _ in range(2)]
        procs += workers
        from distributed import Client
        with Client(address, timeout=30) as client:
            client.wait_for_workers(2, timeout=60)
        yield address, workers
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()


@pytest.mark.slow
def test_real_cluster_gives_the_same_rows(reference, dask_cluster, tmp_path):
    address, _ = dask_cluster
    result = subprocess.run(_sweep_command(tmp_path, '--scheduler', address), capture_output=True, text=True,
                            timeout=300)
    assert result.returncode == 0, result.stderr
    assert _by_key(_rows(tmp_path)) == reference


@pytest.mark.slow
def test_killed_worker_still_gives_every_row_once(reference, dask_cluster, tmp_path):
    address, workers = dask_cluster
    sweep = subprocess.Popen(_sweep_command(tmp_path, '--scheduler', address), stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
    done_before_kill = _wait_for_rows(tmp_path / ResultStore.FILENAME, 1, 120)
    workers[0].send_signal(signal.SIGKILL)
    _, stderr = sweep.communicate(timeout=300)
    assert sweep.returncode == 0, stderr
    assert workers[0].wait(timeout=10) == -signal.SIGKILL
    assert done_before_kill < RUNS, 'the worker was killed after the sweep had finished'
    rows = _rows(tmp_path)
    assert len(rows) == RUNS and len({r['case_key'] for r in rows}) == RUNS
    assert _by_key(rows) == reference


@pytest.mark.slow
def test_ctrl_c_then_rerun_runs_only_the_missing_cases(reference, tmp_path):
    sweep = subprocess.Popen(_sweep_command(tmp_path, '--workers', '2'), stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True, start_new_session=True)
    _wait_for_rows(tmp_path / ResultStore.FILENAME, 1, 120)
    os.killpg(sweep.pid, signal.SIGINT)                 # as a terminal's Ctrl-C: the whole process group
    _, stderr = sweep.communicate(timeout=60)
    assert sweep.returncode == 130, stderr
    assert 'Traceback' not in stderr
    assert 'interrupted' in stderr.strip().splitlines()[-1]
    first = {r['case_key']: r for r in _rows(tmp_path)}
    assert 0 < len(first) < RUNS

    rerun = subprocess.run(_sweep_command(tmp_path, '--workers', '2'), capture_output=True, text=True, timeout=300)
    assert rerun.returncode == 0, rerun.stderr
    assert f'{len(first)} already in' in rerun.stderr and f'running {RUNS - len(first)}' in rerun.stderr
    final = {r['case_key']: r for r in _rows(tmp_path)}
    assert {k: comparable(r) for k, r in final.items()} == reference
    # the cases of the first run were not run again: their wall-clock timing is the first run's
    assert all(final[k]['timing.realtime_factor'] == r['timing.realtime_factor'] for k, r in first.items())


def test_axes_accept_values_and_inclusive_ranges():
    assert parse_axis('--hs', ['1.0', '2:3:0.5']) == [1.0, 2.0, 2.5, 3.0]
    assert parse_axis('--heading', ['0:180:90'], positive=False) == [0.0, 90.0, 180.0]
    assert parse_axis('--period', ['4.5:5.4:0.3']) == [4.5, 4.8, 5.1, 5.4]
    for tokens, fragment in (([], 'no values'), (['1:2'], 'START:STOP:STEP'), (['x'], 'not a number'),
                             (['3:1:1'], 'STEP > 0'), (['1:3:0'], 'STEP > 0'), (['0'], 'must be > 0'),
                             (['1', '1'], 'repeated'), (['nan'], 'not a number'),
                             (['0.1:20:0.001'], 'allowed: at most 1000')):
        with pytest.raises(SweepError, match=fragment):
            parse_axis('--period', tokens)


def test_case_key_follows_every_parameter_but_not_the_limits(params):
    key = case_key(params, 'mpc', 30.0, 'v1')
    assert case_key(dict(params), 'mpc', 30.0, 'v1') == key
    assert case_key({**params, 'plant.hydraulic.bulk_modulus_pa': 1.1e9}, 'mpc', 30.0, 'v1') != key
    assert case_key(params, 'mpmpc', 30.0, 'v1') != key
    assert case_key(params, 'mpc', 31.0, 'v1') != key
    assert case_key(params, 'mpc', 30.0, 'v2') != key
    assert case_key({**params, 'operability.leg_error_max_mm': 9.0}, 'mpc', 30.0, 'v1') == key


def _one_line_exit_2(argv: list[str], capsys, fragment: str) -> None:
    assert sweep_cli.main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith('mpmpc-sweep: ') and fragment in err[0], err


@pytest.mark.parametrize('argv, fragment', [
    (['--hs'], '--hs: no values'),
    (['--period', '5:x:1'], "--period: '5:x:1'"),
    (['--period', '0'], '--period: 0 must be > 0'),
    (['--period', '-5.4'], '--period: -5.4 must be > 0'),
    (['--period', '40'], 'sea.mean_period_s'),
    (['--seeds', '0'], '--seeds'),
    (['--duration', '3'], '--duration'),
    (['--hs', 'abc'], "--hs: 'abc'"),
])
def test_bad_axes_are_one_line_and_exit_2(argv, fragment, capsys, tmp_path):
    _one_line_exit_2([*argv, '--out', str(tmp_path)], capsys, fragment)


def test_scatter_not_summing_to_one_is_refused(capsys, tmp_path):
    scatter = tmp_path / 'scatter.csv'
    scatter.write_text('hs_m,period_s,probability\n1.0,5.4,0.5\n2.1,5.4,0.3\n')
    _one_line_exit_2(['--out', str(tmp_path), '--scatter', str(scatter)], capsys, 'sum to 0.8, not 1')
    scatter.write_text('hs,period_s,probability\n1.0,5.4,1.0\n')
    _one_line_exit_2(['--out', str(tmp_path), '--scatter', str(scatter)], capsys, 'columns hs,period_s,probability')


def test_damaged_results_file_is_refused(capsys, tmp_path):
    (tmp_path / ResultStore.FILENAME).write_bytes(b'PAR1 not really')
    _one_line_exit_2(['--out', str(tmp_path)], capsys, 'cannot read')


@pytest.mark.slow
def test_unreachable_scheduler_fails_with_one_line(tmp_path):
    """No hang (the subprocess timeout) and one line; the time it takes (~1 s idle, the goal < 10 s) is a
    printed figure, not asserted: a loaded machine stretches it."""
    with socket.socket() as s:          # a port nothing listens on
        s.bind(('127.0.0.1', 0))
        port = s.getsockname()[1]
    start = time.monotonic()
    result = subprocess.run([sys.executable, '-m', 'mpmpc_analysis.sweep_cli', '--duration', '8', '--out',
                             str(tmp_path), '--scheduler', f'tcp://127.0.0.1:{port}'],
                            capture_output=True, text=True, timeout=60)
    elapsed = time.monotonic() - start
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert lines[-1].startswith(f'mpmpc-sweep: --scheduler tcp://127.0.0.1:{port}: cannot connect'), lines
    assert len([line for line in lines if line.startswith('mpmpc-sweep: --scheduler')]) == 1
    print(f'unreachable scheduler refused after {elapsed:.1f} s')


def test_operability_is_the_worst_seed_and_weighted_by_occurrence(params, tmp_path):
    """A hand-made grid: one seed of one cell breaks the leg-error limit; a scatter table counted by hand."""
    from mpmpc_analysis.workability import Grid, read_scatter, weighted_operability
    rows = []
    for heading in (150.0, 180.0):
        for hs in (1.0, 2.0):
            for period in (5.0, 7.0):
                for seed in (0, 1):
                    bad = (heading, hs, period, seed) == (150.0, 2.0, 7.0, 1)
                    rows.append({'controller': 'mpc', 'scenario.heading_deg': heading, 'scenario.hs_m': hs,
                                 'scenario.period_s': period, 'metrics.error_max_mm': 5.0 if bad else 1.0,
                                 'metrics.residual_max.roll_deg': 0.1, 'metrics.residual_max.pitch_deg': 0.1,
                                 'metrics.residual_max.heave_mm': 0.01})
    grid = Grid.from_rows(rows)
    operable = grid.operable('mpc', params)
    assert operable.sum() == 7 and not operable[0, 1, 1]
    assert grid.values['mpc']['metrics.error_max_mm'][0, 1, 1] == 5.0
    scatter = tmp_path / 'scatter.csv'
    # (1.5, 5) -> Hs 2 cell, operable; (0.5, 7) -> Hs 1, operable; (2, 7) -> operable at 180 deg only: half;
    # (3, 5) is above the grid: not covered.
    scatter.write_text('# hand-made\nhs_m,period_s,probability\n1.5,5,0.5\n0.5,7,0.3\n2,7,0.1\n3,5,0.1\n')
    entries, source = read_scatter(str(scatter))
    assert source == 'hand-made'
    share, uncovered = weighted_operability(grid, operable, entries)
    assert share == pytest.approx(0.5 + 0.3 + 0.05) and uncovered == pytest.approx(0.1)
