"""Workability of a sweep: which seas keep the platform within the operability limits, and for what share of time.

A cell is one (controller, heading, Hs, period); its value of a metric is the
largest over the cell's seeds (a sea is operable only if every realisation
is). A cell is operable when all metrics of ``LIMITS`` are within their
``operability.*`` parameters.
"""
from __future__ import annotations

import csv
import math
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from mpmpc_analysis.sweep import SweepError

# metric column, its parameter, label with unit
LIMITS = (('metrics.error_max_mm', 'operability.leg_error_max_mm', 'max leg error [mm]'),
          ('metrics.residual_max.roll_deg', 'operability.residual_roll_deg', 'max residual roll [deg]'),
          ('metrics.residual_max.pitch_deg', 'operability.residual_pitch_deg', 'max residual pitch [deg]'),
          ('metrics.residual_max.heave_mm', 'operability.residual_heave_mm', 'max residual heave [mm]'))
SCATTER_COLUMNS = ('hs_m', 'period_s', 'probability')
# Probabilities of a scatter table must sum to 1 within this (tables are printed to 3-4 digits).
SCATTER_SUM_TOLERANCE = 1e-3
# Scatter tables are a few hundred rows; this bounds what is read.
MAX_SCATTER_ROWS = 100_000


@dataclass
class Grid:
    """The sweep's cells: metric arrays indexed [heading, hs, period] per controller (max over seeds)."""

    controllers: list[str]
    headings: list[float]
    hs: list[float]
    periods: list[float]
    values: dict[str, dict[str, np.ndarray]]      # controller -> metric column -> (nd, nh, nt)
    seeds: int

    @classmethod
    def from_rows(cls, rows: Sequence[Mapping[str, Any]]) -> 'Grid':
        controllers = sorted({r['controller'] for r in rows}, key=('mpc', 'mpmpc').index)
        headings = sorted({r['scenario.heading_deg'] for r in rows})
        hs = sorted({r['scenario.hs_m'] for r in rows})
        periods = sorted({r['scenario.period_s'] for r in rows})
        shape = (len(headings), len(hs), len(periods))
        values = {c: {m: np.full(shape, -np.inf) for m, _, _ in LIMITS} for c in controllers}
        seeds = defaultdict(int)
        for r in rows:
            cell = (headings.index(r['scenario.heading_deg']), hs.index(r['scenario.hs_m']),
                    periods.index(r['scenario.period_s']))
            seeds[(r['controller'], cell)] += 1
            for metric, _, _ in LIMITS:
                target = values[r['controller']][metric]
                value = math.nan if r[metric] is None else float(r[metric])
                # NaN (a metric without a value) makes the cell not operable.
                target[cell] = math.nan if math.isnan(value) or math.isnan(target[cell]) else max(target[cell], value)
        return cls(controllers, headings, hs, periods, values, max(seeds.values()))

    def operable(self, controller: str, params: Mapping[str, Any], metrics: Sequence[str] | None = None) -> np.ndarray:
        """Cells within the limits of ``metrics`` (default: all), bool (nd, nh, nt)."""
        ok = np.ones((len(self.headings), len(self.hs), len(self.periods)), dtype=bool)
        for metric, limit, _ in LIMITS:
            if metrics is None or metric in metrics:
                ok &= self.values[controller][metric] <= params[limit]
        return ok


@dataclass(frozen=True)
class ScatterEntry:
    hs_m: float
    period_s: float
    probability: float
    heading_deg: float | None


def read_scatter(path: str) -> tuple[list[ScatterEntry], str]:
    """A scatter table and its '#' comment lines (its source): CSV with header hs_m, period_s, probability
    [, heading_deg].

    Raises SweepError (one line) for a missing file, wrong columns, a value that
    is not a finite number, a negative probability or probabilities that do
    not sum to 1.
    """
    try:
        with open(path, newline='') as f:
            text = f.read(1 << 24).splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise SweepError(f'--scatter {path}: cannot read: {exc}') from None
    lines = [line for line in text if line.strip() and not line.lstrip().startswith('#')]
    comments = ' '.join(line.lstrip()[1:].strip() for line in text if line.lstrip().startswith('#'))
    reader = csv.reader(lines)
    header = [h.strip() for h in next(reader, [])]
    if header not in (list(SCATTER_COLUMNS), [*SCATTER_COLUMNS, 'heading_deg']):
        raise SweepError(f'--scatter {path}: columns {",".join(header)[:80] or "(none)"}; expected '
                         f'{",".join(SCATTER_COLUMNS)}[,heading_deg]')
    entries = []
    for number, cells in enumerate(reader, start=2):
        if len(entries) >= MAX_SCATTER_ROWS:
            raise SweepError(f'--scatter {path}: more than {MAX_SCATTER_ROWS} rows')
        try:
            values = [float(c) for c in cells]
        except ValueError:
            values = []
        if len(values) != len(header) or not all(math.isfinite(v) for v in values):
            raise SweepError(f'--scatter {path}: data row {number - 1} is not {len(header)} finite numbers')
        if values[2] < 0.0:
            raise SweepError(f'--scatter {path}: data row {number - 1} has a negative probability')
        entries.append(ScatterEntry(values[0], values[1], values[2], values[3] if len(values) > 3 else None))
    total = sum(e.probability for e in entries)
    if not entries or abs(total - 1.0) > SCATTER_SUM_TOLERANCE:
        raise SweepError(f'--scatter {path}: probabilities sum to {total:.4g}, not 1')
    return entries, comments


def _cell_index(value: float, axis: Sequence[float], round_up: bool) -> int | None:
    """Grid index that stands for ``value``: the next value at or above (``round_up``), else the nearest inside
    the axis' range; None when the grid does not cover it."""
    tol = 1e-9
    if round_up:
        above = [i for i, a in enumerate(axis) if a >= value - tol]
        return above[0] if above else None
    if not axis[0] - tol <= value <= axis[-1] + tol:
        return None
    return int(np.argmin([abs(a - value) for a in axis]))


def weighted_operability(grid: Grid, operable: np.ndarray, scatter: Sequence[ScatterEntry]) -> tuple[float, float]:
    """Share of time operable and share the grid does not cover, by occurrence [-].

    An entry's Hs stands for the next swept Hs at or above it (conservative);
    its period for the nearest swept period within the swept range; its heading
    for the swept heading equal to it, or without a heading column all swept
    headings equally often. An entry outside the grid counts as not operable.
    """
    share, uncovered = 0.0, 0.0
    for e in scatter:
        i_hs, i_t = _cell_index(e.hs_m, grid.hs, True), _cell_index(e.period_s, grid.periods, False)
        if e.heading_deg is None:
            headings = list(range(len(grid.headings)))
        else:
            headings = [i for i, d in enumerate(grid.headings) if abs(d - e.heading_deg) < 1e-9]
        if i_hs is None or i_t is None or not headings:
            uncovered += e.probability
            continue
        share += e.probability * float(np.mean([operable[d, i_hs, i_t] for d in headings]))
    return share, uncovered


@dataclass
class Report:
    summary_path: Path
    figures: list[Path] = field(default_factory=list)
    table: str = ''


def write_report(out: str | Path, rows: Sequence[Mapping[str, Any]], params: Mapping[str, Any],
                 scatter: tuple[Sequence[ScatterEntry], str] | None, scatter_name: str = '') -> Report:
    """``summary.md``, heatmaps per heading and the MPMPC gain figure in ``out``; the end-of-run table."""
    from mpmpc_analysis import workability_plots
    out = Path(out)
    grid = Grid.from_rows(rows)
    report = Report(out / 'summary.md')
    for d, heading in enumerate(grid.headings):
        path = out / f'heatmap_heading_{heading:g}.png'
        report.figures.append(workability_plots.heading_figure(grid, d, params, path))
    if grid.controllers == ['mpc', 'mpmpc']:
        report.figures.append(workability_plots.gain_figure(grid, out / 'gain_mpmpc_over_mpc.png'))
    report.table = end_table(grid, params)
    first = rows[0]
    lines = ['# Workability sweep', '',
             f'{len(rows)} runs: Hs {_list(grid.hs)} m x T1 {_list(grid.periods)} s x heading '
             f"{_list(grid.headings)} deg x {grid.seeds} seed(s) x {', '.join(grid.controllers)}; duration "
             f"{first['scenario.duration_s']:g} s, plant {first['plant.model']}. A cell's value is the largest "
             'over its seeds.', '', '## Operability limits', '', '| metric | limit |', '|---|---|']
    lines += [f'| {label} | {params[limit]:g} (`{limit}`) |' for _, limit, label in LIMITS]
    lines += ['', 'Sources of the defaults: docs/sweep.md.', '', '## Operable cells', '',
              '```', report.table, '```', '']
    for d, heading in enumerate(grid.headings):
        lines += [f'### Heading {heading:g} deg', '']
        for c in grid.controllers:
            lines += [f'{c.upper()} (x = operable):', ''] + _cell_table(grid, grid.operable(c, params)[d]) + ['']
    if scatter is not None:
        entries, source = scatter
        lines += ['## Operability weighted by occurrence', '', f'Scatter table: `{scatter_name}`. {source}', '',
                  '| controller | operable [% of time] | not covered by the grid [% of time] |', '|---|---|---|']
        for c in grid.controllers:
            share, uncovered = weighted_operability(grid, grid.operable(c, params), entries)
            lines.append(f'| {c.upper()} | {100 * share:.1f} | {100 * uncovered:.1f} |')
            report.table += (f'\n{c.upper()}: operable {100 * share:.1f} % of the time '
                             f'({100 * uncovered:.1f} % not covered)')
        lines.append('')
    lines += ['## Figures', ''] + [f'![{p.stem}]({p.name})' for p in report.figures] + ['']
    report.summary_path.write_text('\n'.join(lines))
    return report


def _cell_table(grid: Grid, operable: np.ndarray) -> list[str]:
    """Markdown table of one heading's cells, Hs down, T1 across: x operable, . not."""
    lines = ['| Hs [m] \\ T1 [s] | ' + ' | '.join(f'{t:g}' for t in grid.periods) + ' |',
             '|---' * (len(grid.periods) + 1) + '|']
    return lines + [f'| {h:g} | ' + ' | '.join('x' if ok else '.' for ok in operable[i]) + ' |'
                    for i, h in enumerate(grid.hs)]


def end_table(grid: Grid, params: Mapping[str, Any]) -> str:
    """Operable cells and the worst max leg error per heading and controller."""
    lines = [f"{'heading [deg]':>14s}{'controller':>12s}{'operable':>12s}{'worst leg error [mm]':>22s}"]
    cells = len(grid.hs) * len(grid.periods)
    for d, heading in enumerate(grid.headings):
        for c in grid.controllers:
            ok = int(grid.operable(c, params)[d].sum())
            worst = float(np.nanmax(grid.values[c]['metrics.error_max_mm'][d]))
            lines.append(f'{heading:14g}{c:>12s}{f"{ok}/{cells}":>12s}{worst:22.2f}')
    return '\n'.join(lines)


def _list(values: Sequence[float]) -> str:
    return ', '.join(f'{v:g}' for v in values)
