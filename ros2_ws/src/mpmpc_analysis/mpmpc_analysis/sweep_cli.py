"""``mpmpc-sweep``: offline runs over sea state x heading x seed x controller on Dask, with workability output.

Each case is one ``mpmpc-sim`` run (same code, same numbers); its row is
written to ``DIR/results.parquet`` as soon as it finishes, and a rerun with the
same ``DIR`` runs only the cases not there yet.
"""
from __future__ import annotations

import argparse
import logging
import os
import signal
import sys
import threading
import time
from typing import TextIO

from mpmpc_analysis import workability
from mpmpc_analysis.sim_cli import run_parameters
from mpmpc_analysis.sweep import (
    Case,
    ResultStore,
    SweepError,
    case_key,
    make_cases,
    parse_axis,
    run_case,
    software_version,
)
from mpmpc_common.cli_args import sweep_parser
from mpmpc_common.parameters import ParameterError, validate

PROG = 'mpmpc-sweep'
# Connecting to a scheduler that is not there fails after this long (the acceptance bound is 10 s).
CONNECT_TIMEOUT_S = 3.0
# A sweep's plan is held in memory; beyond this it is a typo in a range (a 100 000-case sweep of 200 s runs
# is ~1 000 core-days already).
MAX_CASES = 100_000
# How often the result loop looks for finished cases and for Ctrl-C [s].
POLL_S = 0.05


class CaseFailure(RuntimeError):
    """A case raised, its workers were lost too often, or a worker runs other code (exit 1)."""


def plan(args: argparse.Namespace) -> tuple[dict, list[tuple[Case, dict, str]]]:
    """Base parameters and every case with its parameters and key; raises SweepError."""
    if args.seeds < 1:
        raise SweepError(f'--seeds: {args.seeds} must be >= 1')
    hs = parse_axis('--hs', args.hs)
    period = parse_axis('--period', args.period)
    heading = parse_axis('--heading', args.heading, positive=False)
    args.seed = None            # run_parameters reads mpmpc-sim's --seed; a sweep's seeds come from --seeds
    base = run_parameters(args, PROG)
    if base is None:
        raise SweepError('')
    seeds = [base['sea.seed'] + i for i in range(args.seeds)]
    controllers = ('mpc', 'mpmpc') if args.controller == 'both' else (args.controller,)
    count = len(hs) * len(period) * len(heading) * len(seeds) * len(controllers)
    if count > MAX_CASES:
        raise SweepError(f'{count} cases; allowed: at most {MAX_CASES} in one sweep')
    version = software_version()
    planned = []
    for case in make_cases(hs, period, heading, seeds, controllers):
        try:
            params = validate({**base, **case.overrides()})
        except ParameterError as exc:
            raise SweepError(str(exc)) from None
        planned.append((case, params, case_key(params, case.controller, args.duration, version)))
    return base, planned


class Progress:
    """Cases done / total with an ETA on one line of ``stream`` (redrawn on a terminal, every 10 % otherwise)."""

    def __init__(self, total: int, done: int, stream: TextIO = sys.stderr):
        self.total, self.done, self.stream = total, done, stream
        self._start_done, self._start = done, time.monotonic()
        self._tty = stream.isatty()
        self._last_decile = -1

    def advance(self) -> None:
        self.done += 1
        self.show()

    def show(self) -> None:
        fraction = self.done / self.total if self.total else 1.0
        elapsed = time.monotonic() - self._start
        ran = self.done - self._start_done
        eta = f'{_clock(elapsed / ran * (self.total - self.done))}' if ran else '?'
        filled = int(fraction * 30)
        text = (f"cases {self.done}/{self.total} [{'#' * filled}{'.' * (30 - filled)}] {100 * fraction:5.1f} % "
                f'elapsed {_clock(elapsed)} ETA {eta}')
        if self._tty:
            self.stream.write('\r' + text + ('\n' if self.done == self.total else ''))
        elif int(10 * fraction) != self._last_decile:
            self._last_decile = int(10 * fraction)
            self.stream.write(text + '\n')
        self.stream.flush()


def _clock(seconds: float) -> str:
    seconds = int(round(seconds))
    return f'{seconds // 3600}:{seconds // 60 % 60:02d}:{seconds % 60:02d}'


def connect(args: argparse.Namespace):
    """A Dask client on ``--scheduler`` or on an embedded LocalCluster; raises SweepError."""
    from distributed import Client, LocalCluster
    if args.scheduler:
        try:
            return Client(args.scheduler, timeout=CONNECT_TIMEOUT_S)
        except (OSError, ValueError, TypeError) as exc:
            reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise SweepError(f'--scheduler {args.scheduler}: cannot connect: {reason}') from None
    if args.workers < 1:
        raise SweepError(f'--workers: {args.workers} must be >= 1')
    # The workers are started with SIGINT ignored (kept across exec): a terminal's Ctrl-C reaches the whole
    # process group, and it is this process that stops the sweep and closes them.
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        # One single-threaded process per core: a case is a serial numpy loop that holds the GIL.
        cluster = LocalCluster(n_workers=args.workers, threads_per_worker=1, processes=True, dashboard_address=':0',
                               scheduler_port=0, silence_logs=logging.ERROR)
    except (OSError, RuntimeError) as exc:
        raise SweepError(f'cannot start a LocalCluster of {args.workers} workers: {exc}') from None
    finally:
        signal.signal(signal.SIGINT, previous)
    return Client(cluster)


def run_sweep(args: argparse.Namespace, planned: list[tuple[Case, dict, str]], store: ResultStore,
              client=None) -> None:
    """Run the cases not in ``store`` on Dask, adding each row as it arrives.

    ``client`` (a ``distributed.Client``) is used and left open; without one, ``connect`` makes one (and it is
    closed at the end).
    """
    from distributed import as_completed
    todo = [(case, params, key) for case, params, key in planned if key not in store]
    own_client = client is None and bool(todo)
    if own_client:
        client = connect(args)
    print(f'{PROG}: {len(planned)} cases, {len(planned) - len(todo)} already in {store.path}, running {len(todo)}',
          file=sys.stderr)
    if not todo:
        return
    progress = Progress(len(planned), len(planned) - len(todo))
    # Ctrl-C is noted and acted on between results: raised inside Dask's client code it can be swallowed.
    interrupted = threading.Event()
    previous = signal.signal(signal.SIGINT, lambda *_: interrupted.set())
    try:
        version = software_version()
        futures = [client.submit(run_case, params, case.controller, args.duration, key, key=f'mpmpc-case-{key}',
                                 pure=False)
                   for case, params, key in todo]
        progress.show()
        pending = as_completed(futures)
        while not pending.is_empty():
            if interrupted.is_set():
                raise KeyboardInterrupt
            batch = pending.next_batch(block=False)
            if not batch:
                time.sleep(POLL_S)
                continue
            # One rewrite for all the cases finished meanwhile: with many workers, slow rewrites of a
            # large file make the batches larger instead of the loop slower.
            store.add([_row(future, version) for future in batch])
            for future in batch:
                future.release()
                progress.advance()
    finally:
        signal.signal(signal.SIGINT, previous)
        if own_client:
            cluster = client.cluster
            client.close()
            if cluster is not None:
                cluster.close()


def _row(future, version: str) -> dict:
    try:
        row = future.result()
    except Exception as exc:        # the case raised, or the workers running it were lost too often
        reason = str(exc).splitlines()[0] if str(exc) else ''
        raise CaseFailure(f'a case failed: {type(exc).__name__}: {reason}') from None
    if row['software_version'] != version:
        raise CaseFailure(f"a worker runs software version {row['software_version']}, this client "
                         f'{version}: install the same code on every worker')
    return row


def main(argv: list[str] | None = None) -> int:
    args = sweep_parser().parse_args(argv)
    try:
        return _main(args)
    except KeyboardInterrupt:           # before or after the result loop (which says how far it got)
        print(f'\n{PROG}: interrupted', file=sys.stderr)
        return 130


def _main(args: argparse.Namespace) -> int:
    try:
        base, planned = plan(args)
        scatter = workability.read_scatter(args.scatter) if args.scatter else None
        os.makedirs(args.out, exist_ok=True)
        store = ResultStore(args.out)
    except SweepError as exc:
        if str(exc):                # run_parameters has printed its own line
            print(f'{PROG}: {exc}', file=sys.stderr)
        return 2
    except OSError as exc:
        print(f'{PROG}: cannot use --out {args.out}: {exc.strerror}', file=sys.stderr)
        return 2
    try:
        run_sweep(args, planned, store)
        rows = [store.rows[key] for _, _, key in planned]
        report = workability.write_report(args.out, rows, base, scatter, args.scatter or '')
    except SweepError as exc:
        print(f'{PROG}: {exc}', file=sys.stderr)
        return 2
    except CaseFailure as exc:
        print(f'{PROG}: {exc}; the finished cases are kept in {store.path}', file=sys.stderr)
        return 1
    except OSError as exc:
        print(f'{PROG}: cannot write to {args.out}: {exc}', file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f'\n{PROG}: interrupted: {sum(key in store for _, _, key in planned)} of {len(planned)} cases in '
              f'{store.path}; rerun the same command to resume', file=sys.stderr)
        return 130
    print(report.table)
    print(f'{PROG}: {store.path}, {report.summary_path} and {len(report.figures)} figures', file=sys.stderr)
    return 0


if __name__ == '__main__':
    sys.exit(main())
