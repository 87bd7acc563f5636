"""``mpmpc-report``: metrics, figures and a summary table from MCAP recordings of the graph.

Writes to ``--out DIR``: ``metrics.json`` (the shape of ``mpmpc-sim --json``,
plus a ``recording`` section), the paper's figures as PNG (ship roll and pitch,
FIGURES 2-3; raw vs filtered IMU, 4; prediction error, 5; leg displacement
error, 18; residual surge/sway/heave/roll/pitch/yaw, 26-31) and ``report.md``
with a table like TABLE 6. Recordings of different controllers on the same sea
are reported side by side; other files each get a subdirectory. A truncated
recording is scored on what it holds, and the report says how much was lost.
"""
from __future__ import annotations

import json
import os
import sys
from typing import Mapping

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from mpmpc_analysis.metrics import format_table, summarize  # noqa: E402
from mpmpc_common import cli_args
from mpmpc_common.geometry import PlatformGeometry  # noqa: E402
from mpmpc_common.kinematics import residual_motion  # noqa: E402
from mpmpc_controller.saturation import saturation_flags  # noqa: E402
from mpmpc_predictor.moving_average import MovingAverageFilter  # noqa: E402
from mpmpc_recording.mcap_log import RecordingError  # noqa: E402
from mpmpc_recording.recording import RecordedRun, load_run, recorded_timing  # noqa: E402

COLOURS = {'mpc': '#c0392b', 'mpmpc': '#1f5fa8'}
LABELS = {'mpc': 'traditional MPC', 'mpmpc': 'MPMPC'}
RESIDUAL_FIGURES = (('surge_mm', 26, 'surge', 'mm'), ('sway_mm', 27, 'sway', 'mm'), ('heave_mm', 28, 'heave', 'mm'),
                    ('roll_deg', 29, 'roll', 'deg'), ('pitch_deg', 30, 'pitch', 'deg'),
                    ('yaw_deg', 31, 'yaw', 'deg'))
_RESIDUAL_SCALE = np.array([1e3, 1e3, 1e3, *np.degrees([1.0, 1.0, 1.0])])


def group_runs(runs: list[RecordedRun]) -> list[list[RecordedRun]]:
    """Runs of different controllers on one sea (same parameters but the mode) go together."""
    groups: list[list[RecordedRun]] = []
    for run in runs:
        key = {k: v for k, v in run.params.items() if k != 'controller.mode'}
        for group in groups:
            first = group[0]
            if ({k: v for k, v in first.params.items() if k != 'controller.mode'} == key
                    and run.mode not in {r.mode for r in group}):
                group.append(run)
                break
        else:
            groups.append([run])
    return groups


def score(group: list[RecordedRun]) -> tuple[dict, dict]:
    """The metrics document of a group, on the samples all its runs have; and the logs scored."""
    params = group[0].params
    dt = params['timing.sample_time_s']
    n = min(r.samples for r in group)
    if n * dt <= params['sim.settle_s'] + 1.0:
        short = min(group, key=lambda r: r.samples)
        raise RecordingError(f'{short.path}: {short.samples * dt:.2f} s of complete samples, too short to score '
                             f'(needs more than sim.settle_s + 1 = {params["sim.settle_s"] + 1:g} s); '
                             f'{short.loss_text()}')
    logs = {r.mode: _head(r.log, n) for r in sorted(group, key=lambda r: r.mode)}
    doc = summarize(params, logs, n * dt, group[0].seed, recorded_timing(group))
    doc['recording'] = {r.mode: r.loss() for r in group}
    return doc, logs


def _head(log, n: int):
    """The first ``n`` samples of a RunLog."""
    if log.t.size == n:
        return log
    fields = ('t', 'truth', 'measured', 'filtered', 'forecast', 'orders', 'legs', 'reference', 'valve',
              'used_forecast')
    return type(log)(log.mode, *(getattr(log, f)[:n] for f in fields), log.step_ns, log.wall_s)


# -- figures ----------------------------------------------------------------------
def _save(fig, path: str) -> str:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _axes(title: str, ylabel: str, rows: int = 1, height: float = 3.4):
    fig, axes = plt.subplots(rows, 1, figsize=(9, height * rows), squeeze=False)
    axes = axes[:, 0]
    if rows == 1:
        axes[0].set_title(title)
    else:
        fig.suptitle(title)
    for ax in axes:
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel('time [s]')
    return fig, axes


def write_figures(logs: Mapping, params: Mapping, out: str) -> list[str]:
    """The paper's figures for one group of runs (one log per controller on one sea)."""
    first = next(iter(logs.values()))
    t = first.t
    deg = np.degrees
    paths = []
    for c, (number, name) in enumerate(((2, 'roll'), (3, 'pitch'))):
        fig, (ax,) = _axes(f'FIGURE {number}. Ship {name} motion', f'{name} [deg]')
        ax.plot(t, deg(first.truth[:, c]), lw=0.8, color='#333333', label=f'true {name}')
        _legend_outside(ax)
        paths.append(_save(fig, os.path.join(out, f'fig{number:02d}_ship_{name}.png')))

    # FIGURE 4: raw vs filtered roll, the first 0.2 s (the paper's view) and a zoom later on.
    lag = (params['predictor.filter_window'] - 1) // 2
    fig, axes = _axes(f'FIGURE 4. Filtering effect on roll (moving average of {params["predictor.filter_window"]} '
                      f'samples, lag {lag} samples)', 'roll [deg]', rows=2, height=3.0)
    zoom_start = t[0] + min(params['sim.settle_s'], (t[-1] - t[0]) / 2)
    # The predictor reports its filter output only once it forecasts; the same filter run over
    # the recorded IMU shows it from the first full window (the two agree where both exist).
    smooth = np.full_like(first.measured, np.nan)
    average = MovingAverageFilter(params['predictor.filter_window'])
    for k in range(int(np.searchsorted(t, zoom_start + 0.5 + 1e-9))):
        value = average.update(first.measured[k])
        if value is not None:
            smooth[k] = value
    for ax, (a, b, what) in zip(axes, ((t[0], t[0] + 0.2, 'the first 0.2 s'),
                                       (zoom_start, zoom_start + 0.5, 'zoom, later in the run'))):
        s = (t >= a - 1e-9) & (t <= b + 1e-9)
        ax.plot(t[s], deg(first.measured[s, 0]), '.-', lw=0.6, ms=4, color='#999999', label='raw IMU')
        ax.plot(t[s], deg(smooth[s, 0]), '-', lw=1.6, color='#1f5fa8', label='moving average')
        if np.isfinite(first.filtered[s, 0]).any():
            ax.plot(t[s], deg(first.filtered[s, 0]), 'x', ms=4, color='#1f5fa8', label="predictor's filter output")
        ax.plot(t[s], deg(first.truth[s, 0]), '--', lw=1.0, color='#333333', label='true roll')
        ax.set_title(what, fontsize=9, loc='left')
        _legend_outside(ax)
    paths.append(_save(fig, os.path.join(out, 'fig04_imu_filter.png')))

    # FIGURE 5: the prediction error against the true attitude, one step and the full horizon ahead, each
    # on its own scale (the horizon's error is ten times the one-step one); the y range is that of the
    # scored samples, so the predictor's start-up does not set it.
    settle = t[0] + params['sim.settle_s']          # scoring starts this long into the run
    horizon = first.forecast.shape[1]
    fig, axes = _axes(f"FIGURE 5. Prediction error, predictor.method {params['predictor.method']} "
                      '(forecast minus true attitude)', 'error [deg]', rows=4, height=2.2)
    panels = [(c, name, j) for c, name in ((0, 'roll'), (1, 'pitch')) for j in (0, horizon - 1)]
    for ax, (c, name, j) in zip(axes, panels):
        ks = np.arange(t.size - j - 1)
        err = deg(first.forecast[ks, j, c] - first.truth[ks + 1 + j, c])
        ax.plot(t[ks + 1 + j], err, lw=0.6, color='#1f5fa8' if j == 0 else '#e67e22')
        _scored_ylim(ax, err, t[ks + 1 + j] >= settle)
        ax.set_title(f'{name}, {j + 1} step{"s" * (j > 0)} ahead ({(j + 1) * 10:g} ms)', fontsize=9, loc='left')
        ax.axvline(settle, color='#777777', lw=0.8, ls=':')
    paths.append(_save(fig, os.path.join(out, 'fig05_ar_prediction_error.png')))

    # FIGURE 18: leg displacement error, leg 1 and the worst leg at each sample; saturated samples shaded.
    flags = {mode: _saturated_samples(log, params) for mode, log in logs.items()}
    fig, axes = _axes('FIGURE 18. Leg displacement error (leg minus IK of the true ship motion)', 'error [mm]',
                      rows=2, height=3.0)
    for mode, log in logs.items():
        err = (log.legs - log.reference) * 1e3
        scored = log.t >= settle
        axes[0].plot(log.t, err[:, 0], lw=0.7, color=COLOURS.get(mode),
                     label=f'{LABELS.get(mode, mode)} (max {np.nanmax(np.abs(err[scored, 0])):.2f} mm)')
        worst = np.abs(err).max(axis=1)
        axes[1].plot(log.t, worst, lw=0.7, color=COLOURS.get(mode),
                     label=f'{LABELS.get(mode, mode)} (max {np.nanmax(worst[scored]):.2f} mm)')
    axes[0].set_title('leg 1', fontsize=9, loc='left')
    axes[1].set_title('largest |error| of the six legs', fontsize=9, loc='left')
    for ax in axes:
        ax.axvline(settle, color='#777777', lw=0.8, ls=':', label='scored from here (sim.settle_s)')
        _shade(ax, logs, flags)
        _legend_outside(ax)
    paths.append(_save(fig, os.path.join(out, 'fig18_leg_error.png')))

    # Leg length against its reference and the valve command, for the leg that strayed furthest.
    leg = int(np.nanargmax(np.nanmax([np.nanmax(np.abs(log.legs - log.reference), axis=0) for log in logs.values()],
                                     axis=0)))
    fig, axes = _axes(f'Leg {leg + 1} (the largest error): length, reference and valve command', '', rows=2,
                      height=3.0)
    axes[0].plot(t, first.reference[:, leg] * 1e3, lw=1.6, color='#333333', alpha=0.5,
                 label='reference (IK of the true ship motion)')
    for mode, log in logs.items():
        axes[0].plot(log.t, log.legs[:, leg] * 1e3, lw=0.7, color=COLOURS.get(mode), label=LABELS.get(mode, mode))
        axes[1].plot(log.t, log.valve[:, leg], lw=0.7, color=COLOURS.get(mode), label=LABELS.get(mode, mode))
    for bound in (params['platform.leg_min_m'], params['platform.leg_max_m']):
        axes[0].axhline(bound * 1e3, color='#777777', lw=0.8, ls='--')
    for bound in (-params['controller.valve_limit'], params['controller.valve_limit']):
        axes[1].axhline(bound, color='#777777', lw=0.8, ls='--')
    axes[0].set_ylabel('leg length [mm]')
    axes[0].set_title('dashed: the stroke', fontsize=9, loc='left')
    axes[1].set_ylabel('valve command')
    axes[1].set_title('dashed: controller.valve_limit', fontsize=9, loc='left')
    for ax in axes:
        _shade(ax, logs, flags)
        _legend_outside(ax)
    paths.append(_save(fig, os.path.join(out, 'fig_leg_tracking.png')))

    # The platform's attitude in the inertial frame next to the ship's.
    geometry = PlatformGeometry.from_params(params)
    depth = params['ship.rotation_centre_depth_m']
    residual = {mode: _residual(geometry, log, depth) * _RESIDUAL_SCALE for mode, log in logs.items()}
    fig, axes = _axes('Platform attitude (inertial frame) and ship attitude', '', rows=2, height=3.0)
    for ax, (c, name) in zip(axes, ((0, 'roll'), (1, 'pitch'))):
        ax.plot(t, deg(first.truth[:, c]), lw=0.8, color='#333333', label=f'ship {name}')
        for mode, log in logs.items():
            ax.plot(log.t, residual[mode][:, 3 + c], lw=0.8, color=COLOURS.get(mode),
                    label=f'platform, {LABELS.get(mode, mode)}')
        ax.set_ylabel(f'{name} [deg]')
        _legend_outside(ax)
    paths.append(_save(fig, os.path.join(out, 'fig_platform_vs_ship.png')))

    # FIGURES 26-31: remaining motion of the upper platform in the inertial frame.
    for c, (_key, number, name, unit) in enumerate(RESIDUAL_FIGURES):
        fig, (ax,) = _axes(f'FIGURE {number}. Remaining {name} motion of the stabilized platform', f'{name} [{unit}]')
        for mode, log in logs.items():
            scored = log.t >= settle
            ax.plot(log.t, residual[mode][:, c], lw=0.7, color=COLOURS.get(mode),
                    label=f'{LABELS.get(mode, mode)} (max |{name}| {np.nanmax(np.abs(residual[mode][scored, c])):.4g} '
                          f'{unit})')
        ax.axvline(settle, color='#777777', lw=0.8, ls=':', label='scored from here (sim.settle_s)')
        _shade(ax, logs, flags)
        _legend_outside(ax)
        paths.append(_save(fig, os.path.join(out, f'fig{number}_residual_{name}.png')))
    return paths


def _scored_ylim(ax, values: np.ndarray, scored: np.ndarray) -> None:
    """y range of the scored samples, 5 % margin (a start-up transient may leave the axes)."""
    kept = values[scored & np.isfinite(values)]
    if kept.size:
        low, high = float(kept.min()), float(kept.max())
        pad = 0.05 * (high - low) or 1e-6
        ax.set_ylim(low - pad, high + pad)


def _legend_outside(ax) -> None:
    """The legend to the right of the axes, where it covers no data."""
    ax.legend(loc='upper left', bbox_to_anchor=(1.01, 1.0), fontsize=8, borderaxespad=0.0)


def _saturated_samples(log, params: Mapping) -> np.ndarray:
    """(n,) bool: samples in which any leg of the run saturated in any way (``saturation``)."""
    flags = saturation_flags(params, log.measured, log.forecast, log.used_forecast, log.legs, log.valve)
    return np.any([f.any(axis=1) for f in flags.values()], axis=0)


def _shade(ax, logs: Mapping, flags: Mapping[str, np.ndarray]) -> None:
    """Shade the spans of saturated samples, in each controller's colour (labelled once per axes)."""
    for mode, log in logs.items():
        edges = np.flatnonzero(np.diff(np.concatenate([[0], flags[mode].astype(np.int8), [0]])))
        dt = log.t[1] - log.t[0] if log.t.size > 1 else 0.0
        for i, (a, b) in enumerate(zip(edges[::2], edges[1::2])):
            ax.axvspan(log.t[a], log.t[b - 1] + dt, color=COLOURS.get(mode), alpha=0.15, lw=0,
                       label=f'{LABELS.get(mode, mode)} saturated' if i == 0 else None)


def _residual(geometry: PlatformGeometry, log, depth_m: float) -> np.ndarray:
    """(n, 6) remaining motion of each sample (SI); NaN where a recording's gap has no legs or attitude."""
    out = np.full((log.t.size, 6), np.nan)
    ok = np.isfinite(log.legs).all(axis=1) & np.isfinite(log.truth).all(axis=1)
    out[ok] = residual_motion(geometry, log.legs[ok], log.truth[ok, 0], log.truth[ok, 1], depth_m)
    return out


# -- the summary ------------------------------------------------------------------
def markdown(doc: dict, runs: list[RecordedRun], figures: list[str]) -> str:
    """``report.md``: recordings, the TABLE 6 comparison, leg errors, ship and prediction, figures."""
    ctrl = doc['controllers']
    modes = list(ctrl)
    head = '| | ' + ' | '.join(LABELS.get(m, m) for m in modes) + (' | MPC / MPMPC |' if len(modes) == 2 else ' |')
    rule = '|---' * (len(modes) + 1 + (len(modes) == 2)) + '|'

    def row(label, values, ratio=True):
        cells = ' | '.join(values)
        if len(modes) == 2 and ratio:
            a, b = (float(v) for v in values)
            cells += f' | {a / b:.2f}' if b else ' | -'
        elif len(modes) == 2:
            cells += ' | '
        return f'| {label} | {cells} |'
    s = doc['scenario']
    lines = ['# mpmpc report', '', f"Plant: {doc['plant']['model']}.", '',
             f"Sea: Hs {s['hs_m']} m, mean period {s['period_s']} s, heading {s['heading_deg']} deg, seed {s['seed']}; "
             f"{s['duration_s']:.2f} s per run, scored from t = {s['settle_s']} s on.", '',
             '## Recordings', '', '| file | controller | clock | samples scored | messages | state |',
             '|---|---|---|---|---|---|']
    for r in runs:
        state = 'complete' if r.recording.complete else '**truncated**'
        expected = f' of {r.expected_samples or r.samples}'
        lines.append(f'| {os.path.basename(r.path)} | {r.mode} | {r.clock} | {r.scored_samples}{expected} | '
                     f'{sum(r.recording.counts.values())} | {state} |')
    lines.append('')
    for r in runs:
        lines.append(f'- `{os.path.basename(r.path)}`: {r.loss_text()}')
        lines.extend(f'  - {note}' for note in r.notes)
    lines += ['', '## Maximum amplitude of the remaining motion (cf. TABLE 6)', '', head, rule]
    for key, _, name, unit in RESIDUAL_FIGURES:
        lines.append(row(f'{name} [{unit}]', [f"{ctrl[m]['residual_max'][key]:.4f}" for m in modes]))
    lines += ['', '## Leg displacement error (cf. FIGURE 18)', '', head, rule,
              row('max [mm]', [f"{ctrl[m]['error_max_mm']:.3f}" for m in modes]),
              row('rms [mm]', [f"{ctrl[m]['error_rms_mm']:.3f}" for m in modes])]
    for i in range(6):
        lines.append(row(f'leg {i + 1} max [mm]', [f"{ctrl[m]['leg_error_max_mm'][i]:.3f}" for m in modes]))
    sh, p = doc['ship'], doc['prediction']
    lines += ['', '## Ship motion and prediction', '',
              f"- ship roll {sh['roll_deg_rms']:.3f} deg rms ({sh['roll_deg_max']:.3f} max), "
              f"pitch {sh['pitch_deg_rms']:.3f} deg rms ({sh['pitch_deg_max']:.3f} max)",
              f"- predictor `{doc['predictor']['method']}`, order (median) roll {p['ar_order']['roll']}, "
              f"pitch {p['ar_order']['pitch']}; "
              f"eq. 3 prediction error vs true motion: roll {p['mu_percent_vs_true']['roll']:.3f} %, "
              f"pitch {p['mu_percent_vs_true']['pitch']:.3f} % (mean per forecast "
              f"{p['mu_percent_per_forecast']['roll']:.3f} / {p['mu_percent_per_forecast']['pitch']:.3f} %)",
              '', '| horizon step | ' + ' | '.join(str(j + 1) for j in range(len(p['mu_percent_per_step']['roll'])))
              + ' |', '|---' * (len(p['mu_percent_per_step']['roll']) + 1) + '|']
    lines += [f'| eq. 3 {name} [%] | ' + ' | '.join(f'{v:.3f}' for v in p['mu_percent_per_step'][name]) + ' |'
              for name in ('roll', 'pitch')]
    t = doc['timing']
    if t['realtime_factor'] is not None:
        lines.append(f"- the recorded runs ran at {t['realtime_factor']:.1f}x real time")
    lines += ['', '## Figures', '']
    lines += [f'![{os.path.basename(f)}]({os.path.basename(f)})' for f in figures]
    return '\n'.join(lines) + '\n'


def table6(doc: dict) -> list[str]:
    """The TABLE 6 rows (maximum remaining motion) and the max leg error of one report, as markdown."""
    ctrl = doc['controllers']
    columns = ' | '.join(f'{name} [{unit}]' for _, _, name, unit in RESIDUAL_FIGURES)
    lines = ['| | ' + columns + ' | max leg error [mm] |',
             '|---' * (len(RESIDUAL_FIGURES) + 2) + '|']
    for mode, scores in ctrl.items():
        lines.append(f'| {LABELS.get(mode, mode)} | '
                     + ' | '.join(f"{scores['residual_max'][key]:.4f}" for key, *_ in RESIDUAL_FIGURES)
                     + f" | {scores['error_max_mm']:.3f} |")
    return lines


def index(docs: Mapping[str, dict]) -> str:
    """The top ``report.md`` of several groups (other plants or seas): TABLE 6 of each, with its link."""
    lines = ['# mpmpc reports', '']
    for sub, doc in docs.items():
        s = doc['scenario']
        lines += [f"## [{sub}]({sub}/report.md): {doc['plant']['model']} plant, Hs {s['hs_m']} m, "
                  f"T1 {s['period_s']} s, heading {s['heading_deg']} deg, seed {s['seed']}", '', *table6(doc), '']
    return '\n'.join(lines)


def report(runs: list[RecordedRun], out: str, animate: str | None = None) -> dict:
    """Write one group's metrics.json, figures and report.md to ``out`` (and the animation to ``animate``);
    returns the metrics."""
    os.makedirs(out, exist_ok=True)
    doc, logs = score(runs)
    figures = write_figures(logs, runs[0].params, out)
    if animate:
        from mpmpc_recording.animation import write_animation
        written = write_animation(logs, runs[0].params, animate)
        print(f'mpmpc-report: wrote {written}', file=sys.stderr)
    with open(os.path.join(out, 'metrics.json'), 'w') as f:
        json.dump(doc, f, indent=2)
    with open(os.path.join(out, 'report.md'), 'w') as f:
        f.write(markdown(doc, sorted(runs, key=lambda r: r.mode), figures))
    return doc


def main(argv: list[str] | None = None) -> int:
    parser = cli_args.report_parser()
    args = parser.parse_args(argv)
    from mpmpc_common.output_paths import output_problem
    problem = output_problem([('--animate', args.animate)], [('--out', args.out)])
    if problem:                     # before the recordings are read and scored
        print(f'mpmpc-report: {problem}', file=sys.stderr)
        return 2
    partial = []
    try:
        runs = [load_run(path) for path in args.files]
        groups = group_runs(runs)
        docs = {}
        for group in groups:
            sub = os.path.splitext(os.path.basename(group[0].path))[0]
            out = args.out if len(groups) == 1 else os.path.join(args.out, sub)
            # The animation shows the first group (one sea, its controllers side by side).
            doc = docs[sub] = report(group, out, args.animate if group is groups[0] else None)
            print(format_table(doc))
            for r in group:
                planned = r.expected_samples or r.samples
                print(f'{os.path.basename(r.path)}: scored {r.scored_samples} of {planned} samples'
                      + ('' if r.whole else f' -- {r.loss_text()}'))
                if not r.whole or not r.recording.complete:
                    partial.append(r.path)
            print(f'mpmpc-report: wrote {os.path.join(out, "report.md")}, {os.path.join(out, "metrics.json")} '
                  f'and figures in {out}/', file=sys.stderr)
        if len(groups) > 1:
            with open(os.path.join(args.out, 'report.md'), 'w') as f:
                f.write(index(docs))
            print(f"mpmpc-report: wrote {os.path.join(args.out, 'report.md')} (TABLE 6 of every group)",
                  file=sys.stderr)
    except RecordingError as exc:
        print(f'mpmpc-report: {exc}', file=sys.stderr)
        return 2
    except OSError as exc:
        print(f'mpmpc-report: cannot write the report: {exc}', file=sys.stderr)
        return 2
    if partial and not args.allow_partial:
        print(f'mpmpc-report: {len(partial)} recording(s) not scored whole: {", ".join(partial)} '
              '(--allow-partial to accept)', file=sys.stderr)
        return 1
    return 0


if __name__ == '__main__':
    sys.exit(main())
