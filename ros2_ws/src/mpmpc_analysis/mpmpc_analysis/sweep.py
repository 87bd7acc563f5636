"""Cases, keys and results of ``mpmpc-sweep`` (no Dask here: the engine is in ``sweep_cli``).

A case is one sea (Hs, period, heading, seed) and one controller; it is run by
``run_case`` through ``offline_sim.run`` and ``sim_cli.summarize``, the code of
``mpmpc-sim``, and becomes one row: every field of that JSON document,
flattened to dotted column names. A case's key hashes its full parameter set,
controller, duration and the software version, so a result is reused only for
the same computation.
"""
from __future__ import annotations

import functools
import hashlib
import itertools
import json
import math
import os
import tempfile
import time
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any, Iterable, Mapping

from mpmpc_analysis.metrics import summarize
from mpmpc_analysis.offline_sim import run

# Parameters that judge results but do not change a run: left out of the case key.
_NOT_IN_KEY = ('operability.',)
PACKAGES = ('mpmpc_common', 'mpmpc_ship_sim', 'mpmpc_predictor', 'mpmpc_plant', 'mpmpc_controller',
            'mpmpc_bringup')
# Columns that differ between two runs of one case (wall-clock timing) and bookkeeping.
TIMING_PREFIX = 'timing.'


# More values than this on one axis is a typo in a range (0:10:0.0001), not a sweep.
MAX_AXIS_VALUES = 1000


class SweepError(ValueError):
    """Bad sweep input; the message is one line naming the problem."""


def parse_axis(name: str, tokens: Iterable[str], positive: bool = True) -> list[float]:
    """Values of one sea axis from ``tokens``: numbers and ``START:STOP:STEP`` ranges (STOP included).

    Raises SweepError for an empty axis, a malformed token, a step <= 0, a
    range that runs backwards, a repeated value or (``positive``) a value <= 0.
    """
    values: list[float] = []
    tokens = list(tokens)
    if not tokens:
        raise SweepError(f'{name}: no values; give numbers or START:STOP:STEP')
    for token in tokens:
        parts = token.split(':')
        try:
            numbers = [float(p) for p in parts]
        except ValueError:
            raise SweepError(f'{name}: {token!r} is not a number or START:STOP:STEP') from None
        if len(numbers) not in (1, 3) or not all(math.isfinite(v) for v in numbers):
            raise SweepError(f'{name}: {token!r} is not a number or START:STOP:STEP')
        if len(numbers) == 1:
            values.append(numbers[0])
            continue
        start, stop, step = numbers
        if step <= 0.0 or stop < start:
            raise SweepError(f'{name}: {token!r} needs STEP > 0 and STOP >= START')
        count = int(math.floor((stop - start) / step + 1e-9)) + 1
        if count > MAX_AXIS_VALUES:
            raise SweepError(f'{name}: {token!r} has {count} values; allowed: at most {MAX_AXIS_VALUES}')
        values.extend(round(start + i * step, 10) for i in range(count))
    if positive and min(values) <= 0.0:
        raise SweepError(f'{name}: {min(values):g} must be > 0')
    if len(set(values)) != len(values):
        raise SweepError(f'{name}: a value is repeated')
    return values


@dataclass(frozen=True)
class Case:
    """One run of the sweep: a sea, a seed, a controller."""

    hs_m: float
    period_s: float
    heading_deg: float
    seed: int
    controller: str

    def overrides(self) -> dict[str, Any]:
        """The parameters this case sets over the sweep's base parameters."""
        return {'sea.hs_m': self.hs_m, 'sea.mean_period_s': self.period_s, 'sea.heading_deg': self.heading_deg,
                'sea.seed': self.seed}


def make_cases(hs: list[float], period: list[float], heading: list[float], seeds: list[int],
               controllers: tuple[str, ...]) -> list[Case]:
    """Every combination, heading outermost (a heading's figure fills first)."""
    return [Case(h, t, d, s, c) for d, h, t, s, c in itertools.product(heading, hs, period, seeds, controllers)]


@functools.lru_cache(maxsize=1)
def software_version() -> str:
    """Package version plus a hash of the sources of every mpmpc package (any code change is a new version)."""
    digest = hashlib.sha256()
    for name in PACKAGES:
        root = Path(__import__(name).__file__).parent
        for path in sorted(p for p in root.rglob('*') if p.suffix in ('.py', '.yaml') and p.is_file()):
            digest.update(f'{name}/{path.relative_to(root)}\0'.encode())
            digest.update(path.read_bytes())
    try:
        version = metadata.version('mpmpc_bringup')
    except metadata.PackageNotFoundError:
        version = 'unknown'
    return f'{version}+{digest.hexdigest()[:12]}'


@functools.lru_cache(maxsize=8)
def _file_digest(path: str, mtime_ns: int, size: int) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def case_key(params: Mapping[str, Any], controller: str, duration_s: float, version: str) -> str:
    """Hash of everything that determines a case's result [hex, 20 characters]; an RAO file counts by its
    content, not only its name."""
    relevant = {k: v for k, v in params.items() if not k.startswith(_NOT_IN_KEY)}
    if params.get('ship.rao_file'):
        stat = os.stat(params['ship.rao_file'])
        relevant['ship.rao_file.sha256'] = _file_digest(params['ship.rao_file'], stat.st_mtime_ns, stat.st_size)
    text = json.dumps({'params': relevant, 'controller': controller, 'duration_s': duration_s, 'version': version},
                      sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:20]


def flatten_doc(doc: Mapping[str, Any], controller: str) -> dict[str, Any]:
    """One controller's row of an ``mpmpc-sim --json`` document: dotted names, lists numbered from 1."""
    row: dict[str, Any] = {'controller': controller}
    # The status is the whole run's (every controller), not one row's: the row has its metrics.
    sections = {k: v for k, v in doc.items() if k not in ('controllers', 'status', 'status_reasons')}
    sections['metrics'] = doc['controllers'][controller]

    def walk(prefix: str, value: Any) -> None:
        if isinstance(value, Mapping):
            for k, v in value.items():
                walk(f'{prefix}.{k}' if prefix else k, v)
        elif isinstance(value, (list, tuple)):
            for i, v in enumerate(value, start=1):
                walk(f'{prefix}.{i}', v)
        else:
            row[prefix] = value
    walk('', sections)
    return row


def run_case(params: Mapping[str, Any], controller: str, duration_s: float, key: str) -> dict[str, Any]:
    """Run one case as ``mpmpc-sim --controller CONTROLLER`` does and return its row (runs on a Dask worker)."""
    start = time.perf_counter()
    seed = params['sea.seed']
    log = run(params, controller, duration_s, seed)
    row = {'case_key': key, 'software_version': software_version()}
    row.update(flatten_doc(summarize(params, {controller: log}, duration_s, seed), controller))
    row[TIMING_PREFIX + 'case_wall_s'] = time.perf_counter() - start      # what the case cost its worker
    return row


def comparable(row: Mapping[str, Any]) -> dict[str, Any]:
    """A row without its wall-clock timing and bookkeeping: what two runs of one case share."""
    return {k: v for k, v in row.items()
            if not k.startswith(TIMING_PREFIX) and k not in ('case_key', 'software_version')}


class ResultStore:
    """``results.parquet`` of a sweep directory: rows by case key, rewritten whole on every add.

    Each write goes to a temporary file in the same directory, is flushed to
    disk and renamed over the old file, so the file is always a complete
    earlier or later state, never a partial one.
    """

    FILENAME = 'results.parquet'

    def __init__(self, directory: str | os.PathLike):
        self.path = Path(directory) / self.FILENAME
        self.rows: dict[str, dict[str, Any]] = {}
        if self.path.exists():
            try:
                import pyarrow.parquet as pq
                table = pq.read_table(self.path)
            except Exception as exc:      # pyarrow raises several types for a damaged file
                reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
                raise SweepError(f'cannot read {self.path}: {reason} (move it away to start afresh)') from None
            for row in table.to_pylist():
                self.rows[row['case_key']] = row

    def __contains__(self, key: str) -> bool:
        return key in self.rows

    def add(self, rows: Iterable[dict[str, Any]]) -> None:
        """Keep ``rows`` (a case seen again replaces its row) and rewrite the file once."""
        for row in rows:
            self.rows[row['case_key']] = row
        self._write()

    def _write(self) -> None:
        import pyarrow as pa
        import pyarrow.parquet as pq
        table = pa.Table.from_pylist(list(self.rows.values()))
        fd, tmp = tempfile.mkstemp(prefix='.' + self.FILENAME + '.', dir=self.path.parent)
        try:
            with os.fdopen(fd, 'wb') as f:
                pq.write_table(table, f)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, self.path)
        except BaseException:
            os.unlink(tmp)
            raise
