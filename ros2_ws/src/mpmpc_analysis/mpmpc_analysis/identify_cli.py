"""``mpmpc-identify``: identify one HDU of the plant of ``plant.model`` as the paper did (III.B).

Drives one leg with seeded white noise (ship still), estimates the delay and a
third-order transfer function like eq. 10 on one record, scores it on another
(NRMSE fit and eq. 11 error), prints the comparison with eq. 10 and a
``controller.model`` parameter file that the other tools take with --params.
"""
from __future__ import annotations

import argparse
import json
import sys
import time

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import yaml  # noqa: E402

from mpmpc_analysis.identification import EQ10, HduModel, IdentificationError, IdentificationResult, identify_plant  # noqa: E402
from mpmpc_common import cli_args
from mpmpc_common.parameters import ParameterError, load_parameters  # noqa: E402

PROG = 'mpmpc-identify'


def _significant(x: float) -> float:
    """Six significant digits: what the parameter file and the table carry."""
    return float(f'{x:.6g}')


def parameter_yaml(model: HduModel, extension_gain_ratio: float) -> str:
    """A ROS 2 parameter file that makes ``model`` and the direction ratio the controller's HDU model."""
    section = {'controller': {'model': {'numerator': [_significant(model.numerator)],
                                        'denominator': [_significant(a) for a in model.denominator],
                                        'delay_steps': model.delay_steps,
                                        'extension_gain_ratio': round(extension_gain_ratio, 4)}}}
    body = yaml.safe_dump(section, default_flow_style=None, sort_keys=False)
    return '/**:\n  ros__parameters:\n' + ''.join(f'    {line}\n' for line in body.splitlines())


def _model_doc(model: HduModel) -> dict:
    return {'numerator': [model.numerator], 'denominator': list(model.denominator),
            'delay_steps': model.delay_steps, 'characteristics': model.characteristics()}


def summarize(result: IdentificationResult, plant_model: str, wall_s: float) -> dict:
    """The ``--json`` document."""
    est, val = result.estimation, result.validation
    ident, ref = result.model.characteristics(), EQ10.characteristics()
    return {
        'plant_model': plant_model,
        'experiment': {'leg': est.leg + 1, 'sample_time_s': est.sample_time_s,
                       'estimation': {'seed': est.seed, 'duration_s': est.valve_input.size * est.sample_time_s},
                       'validation': {'seed': val.seed, 'duration_s': val.valve_input.size * val.sample_time_s},
                       'noise_amplitude': float(np.abs(est.excitation).max()),
                       'lead_in_s': est.onset * est.sample_time_s, 'holding_input': est.holding_input,
                       'leg_displacement_max_mm': float(np.abs(est.displacement_mm).max()),
                       'other_legs_max_mm': est.other_legs_max_mm},
        'normalisation': f'a1 = {EQ10.denominator[2]} (eq. 10)',
        'identified': _model_doc(result.model),
        'input_bias': result.input_bias,
        'arx_initial_guess': _model_doc(result.initial),
        'delay_estimation': {'arx_delay_steps': result.arx_delay_steps,
                             'arx_loss_by_delay': result.delay_losses.tolist()},
        'eq10': _model_doc(EQ10),
        'ratio_to_eq10': {k: ident[k] / ref[k] for k in ('velocity_gain_mm_s', 'natural_frequency_rad_s',
                                                         'damping_ratio', 'slow_pole_rad_s', 'delay_ms')},
        'fit': {'estimation_nrmse_percent': result.estimation_fit_percent,
                'validation_nrmse_percent': result.validation_fit_percent,
                'validation_eq11_error_percent': result.validation_eq11_percent},
        'extension_gain_ratio': result.extension_gain_ratio,
        'parameters_yaml': parameter_yaml(result.model, result.extension_gain_ratio),
        'wall_s': wall_s,
    }


def format_table(doc: dict) -> str:
    """The readable comparison with eq. 10."""
    ident, ref = doc['identified'], doc['eq10']
    ci, cr = ident['characteristics'], ref['characteristics']
    e = doc['experiment']
    lines = [f"plant {doc['plant_model']}, leg {e['leg']}: white noise +-{e['noise_amplitude']:.3g} input units, "
             f"{e['estimation']['duration_s']:g} s estimation (seed {e['estimation']['seed']}) and "
             f"{e['validation']['duration_s']:g} s validation (seed {e['validation']['seed']}); "
             f"leg within +-{e['leg_displacement_max_mm']:.1f} mm, other legs +-{e['other_legs_max_mm']:.2g} mm",
             f"transfer function, normalised to {doc['normalisation']}:",
             f"{'':34s}{'identified':>14s}{'eq. 10':>14s}{'ratio':>9s}"]

    def row(label: str, a: float, b: float, fmt: str = '14.6g') -> None:
        ratio = f'{a / b:9.4f}' if b else f'{"-":>9s}'
        lines.append(f'{label:34s}{a:{fmt}}{b:{fmt}}{ratio}')
    row('numerator b0', ident['numerator'][0], ref['numerator'][0])
    for power, a, b in zip((3, 2, 1, 0), ident['denominator'], ref['denominator']):
        row(f'denominator a{power} [s^{power}]', a, b)
    row('velocity gain b0/a1 [mm/s per u]', ci['velocity_gain_mm_s'], cr['velocity_gain_mm_s'], '14.4f')
    row('pole pair w_n [rad/s]', ci['natural_frequency_rad_s'], cr['natural_frequency_rad_s'], '14.4f')
    row('pole pair damping zeta', ci['damping_ratio'], cr['damping_ratio'], '14.4f')
    row('slow pole [rad/s]', ci['slow_pole_rad_s'], cr['slow_pole_rad_s'], '14.5f')
    lines.append(f"{'delay [samples / ms]':34s}{ci['delay_steps']:>8d} / {ci['delay_ms']:<4.0f}"
                 f"{cr['delay_steps']:>8d} / {cr['delay_ms']:<4.0f}"
                 f"   (ARX delay estimate: {doc['delay_estimation']['arx_delay_steps']} samples)")
    f = doc['fit']
    lines.append(f"input bias while the noise runs: {doc['input_bias']:.4g} input units; "
                 f"holding input {e['holding_input']:.4g}")
    lines.append(f"fit (NRMSE as MATLAB compare, the model in the experiment's loop): "
                 f"validation {f['validation_nrmse_percent']:.2f} %, "
                 f"estimation {f['estimation_nrmse_percent']:.2f} %; "
                 f"eq. 11 error on validation {f['validation_eq11_error_percent']:.3f} %")
    lines.append(f"extension / retraction speed at the same valve opening: {doc['extension_gain_ratio']:.4f} "
                 '(eq. 10: one model for both directions, 1)')
    lines.append(f"identified in {doc['wall_s']:.2f} s")
    lines.append('controller model as a --params file:')
    lines.append(doc['parameters_yaml'].rstrip('\n'))
    return '\n'.join(lines)


def write_figure(result: IdentificationResult, path: str) -> None:
    """FIGURE 10 style: measured vs identified displacement on the validation record, input and error."""
    val = result.validation
    t = val.time_s
    measured, simulated = val.displacement_mm, result.validation_simulated_mm
    fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True, gridspec_kw={'height_ratios': [1, 2, 1]})
    fig.suptitle(f'FIGURE 10. Displacement of HDU {val.leg + 1}: plant vs identified model '
                 f'(validation record, seed {val.seed})')
    axes[0].plot(t, val.valve_input, lw=0.5, color='#7f8c8d', label='applied input (noise + position feedback)')
    axes[0].set_ylabel('valve input [-]')
    axes[1].plot(t, measured, lw=1.4, color='#333333', label='plant (experiment)')
    axes[1].plot(t, simulated, lw=0.9, ls='--', color='#c0392b',
                 label=f'identified model (fit {result.validation_fit_percent:.2f} %, '
                       f'eq. 11 error {result.validation_eq11_percent:.3f} %)')
    axes[1].set_ylabel('displacement [mm]')
    axes[1].set_title('leg displacement from its starting length', fontsize=9, loc='left')
    error = measured - simulated
    axes[2].plot(t, error, lw=0.7, color='#1f5fa8', label=f'plant minus model (max {np.abs(error).max():.3g} mm)')
    axes[2].set_ylabel('error [mm]')
    axes[2].set_xlabel('time [s]')
    for ax in axes:
        ax.grid(True, alpha=0.3)
        # Legends sit above their axes so no trace hides behind them.
        ax.legend(loc='lower right', bbox_to_anchor=(1.0, 1.0), fontsize=8, frameon=False,
                  ncol=2, borderaxespad=0.2)
    fig.tight_layout()
    try:
        fig.savefig(path, dpi=110)
    finally:
        plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = cli_args.identify_parser()
    args = parser.parse_args(argv)
    if not 1.0 <= args.duration <= 1e4:
        print(f'{PROG}: --duration {args.duration:g} must be in [1, 1e4] s', file=sys.stderr)
        return 2
    if not 0.0 < args.amplitude <= 1e3:
        print(f'{PROG}: --amplitude {args.amplitude:g} must be in (0, 1e3] input units', file=sys.stderr)
        return 2
    try:
        return _run(args)
    except KeyboardInterrupt:
        print(f'{PROG}: interrupted', file=sys.stderr)
        return 130


def _run(args: argparse.Namespace) -> int:
    try:
        params = load_parameters(args.params)
        started = time.perf_counter()
        result = identify_plant(params, args.leg - 1, args.duration, args.amplitude, args.seed)
    except (ParameterError, ValueError) as exc:     # make_plant refuses a plant.model it cannot build
        print(f'{PROG}: {exc}', file=sys.stderr)
        return 2
    except IdentificationError as exc:
        print(f'{PROG}: identification failed: {exc}', file=sys.stderr)
        return 1
    doc = summarize(result, params['plant.model'], time.perf_counter() - started)
    print(format_table(doc))
    try:
        if args.json:
            with open(args.json, 'w') as f:
                json.dump(doc, f, indent=2)
        if args.plot:
            write_figure(result, args.plot)
    except (OSError, ValueError) as exc:            # savefig refuses an unknown image format with ValueError
        print(f'{PROG}: cannot write the output: {exc}', file=sys.stderr)
        return 2
    return 0


if __name__ == '__main__':
    sys.exit(main())
