"""Heatmaps of a sweep over Hs x period: one figure per heading (metrics x controllers) and MPMPC's gain."""
from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.colors import LogNorm, Normalize  # noqa: E402
from matplotlib.patches import Rectangle  # noqa: E402

from mpmpc_analysis.workability import LIMITS, Grid  # noqa: E402


def _norm(values: np.ndarray, limit: float | None):
    """Log scale when the values span more than a decade (errors do, between MPC and MPMPC)."""
    finite = values[np.isfinite(values) & (values > 0)]
    span = [*finite.tolist(), *([limit] if limit else [])]
    low, high = (min(span), max(span)) if span else (1e-3, 1.0)
    if high > 10 * low:
        return LogNorm(low, high)
    return Normalize(0.0, high * 1.05 if high > 0 else 1.0)


def _panel(ax, grid: Grid, values: np.ndarray, within: np.ndarray | None, norm, cmap: str, fmt: str):
    """One heatmap: periods along x, Hs along y, the value in each cell, cells within the limit outlined."""
    image = ax.imshow(values, origin='lower', aspect='auto', cmap=cmap, norm=norm)
    ax.set_xticks(range(len(grid.periods)), [f'{t:g}' for t in grid.periods])
    ax.set_yticks(range(len(grid.hs)), [f'{h:g}' for h in grid.hs])
    ax.set_xlabel('mean wave period T1 [s]')
    ax.set_ylabel('significant wave height Hs [m]')
    for i in range(len(grid.hs)):
        for j in range(len(grid.periods)):
            v = values[i, j]
            shade = norm(v) if np.isfinite(v) else 0.0
            ax.text(j, i, fmt.format(v) if np.isfinite(v) else 'n/a', ha='center', va='center', fontsize=8,
                    color='black' if shade > 0.6 else 'white')
            if within is not None and within[i, j]:
                # dark under bright: visible on every colour of the map
                for colour, width in (('black', 4.5), ('#00e676', 2.0)):
                    ax.add_patch(Rectangle((j - 0.44, i - 0.44), 0.88, 0.88, fill=False, edgecolor=colour, lw=width))
    return image


def heading_figure(grid: Grid, heading_index: int, params: Mapping[str, Any], path: Path) -> Path:
    """Rows: the metrics of ``LIMITS``; columns: the controllers side by side on one colour scale per row."""
    n_rows, n_cols = len(LIMITS), len(grid.controllers)
    fig, axes = plt.subplots(n_rows, n_cols, figsize=(4.6 * n_cols + 1.4, 3.3 * n_rows), squeeze=False,
                             constrained_layout=True)
    heading = grid.headings[heading_index]
    for r, (metric, limit_name, label) in enumerate(LIMITS):
        limit = params[limit_name]
        row_values = np.stack([grid.values[c][metric][heading_index] for c in grid.controllers])
        norm = _norm(row_values, limit)
        within = [grid.operable(c, params, [metric])[heading_index] for c in grid.controllers]
        for col, c in enumerate(grid.controllers):
            ax = axes[r, col]
            image = _panel(ax, grid, row_values[col], within[col], norm, 'viridis', '{:.3g}')
            ax.set_title(f'{c.upper()}: {label}', fontsize=10)
        bar = fig.colorbar(image, ax=list(axes[r]), shrink=0.9)
        bar.set_label(label)
        if norm.vmin <= limit <= norm.vmax:
            bar.ax.axhline(limit, color='black', lw=4.5)
            bar.ax.axhline(limit, color='#00e676', lw=2)
        bar.ax.text(1.0, 1.02, f'limit {limit:g}', transform=bar.ax.transAxes, ha='center', va='bottom',
                    fontsize=8, color='#008c45')
    fig.suptitle(f'Heading {heading:g} deg (180 = head sea): largest over {grid.seeds} seed(s); green outline = '
                 'within the operability limit (green line on the colour bar)', fontsize=11)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def gain_figure(grid: Grid, path: Path) -> Path:
    """MPC's max leg error over MPMPC's, one panel per heading, one colour scale."""
    n = len(grid.headings)
    n_cols = min(n, 2)
    n_rows = -(-n // n_cols)
    ratio = grid.values['mpc']['metrics.error_max_mm'] / grid.values['mpmpc']['metrics.error_max_mm']
    fig, axes = plt.subplots(n_rows, n_cols, figsize=(4.6 * n_cols + 1.6, 3.4 * n_rows + 0.6), squeeze=False,
                             constrained_layout=True)
    finite = ratio[np.isfinite(ratio)]
    norm = Normalize(0.0, max(1.0, float(finite.max())) if finite.size else 1.0)
    for d, heading in enumerate(grid.headings):
        ax = axes.flat[d]
        image = _panel(ax, grid, ratio[d], None, norm, 'magma', '{:.2f}')
        ax.set_title(f'heading {heading:g} deg', fontsize=10)
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    bar = fig.colorbar(image, ax=list(axes.flat), shrink=0.9)
    bar.set_label('MPC / MPMPC max leg error [-]')
    bar.ax.axhline(1.0, color='white', lw=2)
    fig.suptitle(f'Gain of MPMPC over MPC: MPC / MPMPC max leg error (largest over {grid.seeds} seed(s))\n'
                 '> 1: MPMPC better (white line = 1); about 1 where both run the legs into the stroke ends',
                 fontsize=11)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
