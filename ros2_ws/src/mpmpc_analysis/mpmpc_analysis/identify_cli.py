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
from typing import Any, Mapping

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import yaml  # noqa: E402

from mpmpc_analysis.identification import (  # noqa: E402
    EQ10,
    LOOP_GAIN_MARGIN,
    CommonModel,
    HduModel,
    IdentificationError,
    IdentificationResult,
    LegIdentification,
    LoopCheck,
    all_legs_experiment,
    common_model,
    identify_leg,
    identify_plant,
    loop_check,
)
from mpmpc_common import cli_args  # noqa: E402
from mpmpc_common.parameters import ParameterError, load_parameters, nest, read_ros_yaml  # noqa: E402
from mpmpc_plant.plants import make_plant  # noqa: E402

PROG = 'mpmpc-identify'


def _significant(x: float) -> float:
    """Six significant digits: what the parameter file and the table carry."""
    return float(f'{x:.6g}')


def _model_section(model: HduModel, extension_gain_ratio: float) -> dict:
    return {'numerator': [_significant(model.numerator)], 'denominator': [_significant(a) for a in model.denominator],
            'delay_steps': model.delay_steps, 'extension_gain_ratio': round(extension_gain_ratio, 4)}


def _ros_yaml(section: Mapping) -> str:
    body = yaml.safe_dump(dict(section), default_flow_style=None, sort_keys=False)
    return '/**:\n  ros__parameters:\n' + ''.join(f'    {line}\n' for line in body.splitlines())


def parameter_yaml(model: HduModel, extension_gain_ratio: float) -> str:
    """A ROS 2 parameter file that makes ``model`` and the direction ratio the controller's HDU model."""
    return _ros_yaml({'controller': {'model': _model_section(model, extension_gain_ratio)}})


def legs_section(common: CommonModel, loop: LoopCheck | None = None) -> dict:
    """``controller.model`` and ``controller.legs`` of a common model of all six legs, nested; with ``loop``
    (the six-leg experiment's :func:`loop_check`) also ``controller.du_weight``."""
    section = {'controller': {'model': _model_section(common.model, common.extension_gain_ratio),
                              'legs': {'extension_gain_scale': list(common.extension_gain_scale),
                                       'retraction_gain_scale': list(common.retraction_gain_scale),
                                       'extra_delay_steps': list(common.extra_delay_steps),
                                       'overlap': list(common.overlap)}}}
    if loop is not None:
        section['controller']['du_weight'] = loop.du_weight
    return section


def _merge(base: dict, top: Mapping) -> dict:
    for key, value in top.items():
        if isinstance(value, Mapping) and isinstance(base.get(key), dict):
            _merge(base[key], value)
        else:
            base[key] = value
    return base


def merged_parameter_yaml(base: Mapping[str, Any], section: Mapping, header: str) -> str:
    """One ROS 2 parameter file: the flat overrides ``base`` (a --params file's), then ``section`` (nested) over them.

    mpmpc-sim and the other tools take one --params file, so the identified controller is written
    into a copy of the file the rig was identified with rather than beside it.
    """
    comment = ''.join(f'# {line}\n' for line in header.splitlines())
    return comment + _ros_yaml(_merge(nest(base), section))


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
    return '\n'.join(lines + _closing_lines(doc, e, 'controller model'))


def _closing_lines(doc: dict, experiment: dict, what: str) -> list[str]:
    """The table's last lines: the loop check (six legs at once), the time taken and the --params file."""
    lines = []
    if 'loop' in doc:
        lp = doc['loop']
        lines.append(f"six legs at once (seed {experiment['estimation_seed']}): MPC loop gain |T| rho(G) above "
                     f"{lp['from_hz']:.1f} Hz {lp['configured_loop_gain']:.3f} (peak {lp['peak_hz']:.1f} Hz) at the "
                     f"configured du_weight; du_weight {lp['du_weight']:g} gives {lp['loop_gain']:.3f} "
                     f"(at most {1.0 / lp['required_gain_margin']:g})")
    return lines + [f"identified in {doc['wall_s']:.2f} s", f'{what} as a --params file:',
                    doc['parameters_yaml'].rstrip('\n')]


COMMON_MODEL_CHOICE = ("the leg of median mean gain (the lower middle of six): a real leg's pole pair and slow pole, "
                       'not an average of poles no leg has, and not moved by one odd leg; its gain is the mean of '
                       'its two direction gains beyond the valve band, its ratio theirs; the delay is the smallest '
                       "leg's")


def _leg_doc(leg: LegIdentification) -> dict:
    r, g, b = leg.result, leg.gains, leg.band
    return {'leg': leg.leg + 1, 'identified': _model_doc(r.model), 'input_bias': r.input_bias,
            'arx_delay_steps': r.arx_delay_steps,
            'fit': {'estimation_nrmse_percent': r.estimation_fit_percent,
                    'validation_nrmse_percent': r.validation_fit_percent,
                    'validation_eq11_error_percent': r.validation_eq11_percent},
            'other_legs_max_mm': r.estimation.other_legs_max_mm,
            'extension_gain_mm_s': g.extension_mm_s, 'retraction_gain_mm_s': g.retraction_mm_s,
            'extension_gain_ratio': g.ratio, 'gain_openings': list(g.openings),
            'steady_speeds_mm_s': list(g.speeds_mm_s),
            'overlap': b.overlap, 'null_offset': b.null_offset,
            'band_edges': {'falling_sweep': list(b.edges[0]), 'rising_sweep': list(b.edges[1])},
            'ramp_gains_mm_s': {'falling_sweep': list(b.gains_mm_s[0]), 'rising_sweep': list(b.gains_mm_s[1])},
            'sweep_offset': b.sweep_offset, 'creep_mm_s': b.creep_mm_s,
            'ramp_displacement_max_mm': float(np.abs(b.displacement_mm).max())}


def summarize_legs(legs: list[LegIdentification], common: CommonModel, plant_model: str, wall_s: float,
                   loop: LoopCheck | None = None) -> dict:
    """The ``--json`` document of ``--legs``: each leg, the common model and, for all six legs, controller.legs."""
    est = legs[0].result.estimation
    doc = {'plant_model': plant_model,
           'experiment': {'sample_time_s': est.sample_time_s, 'estimation_seed': est.seed,
                          'validation_seed': legs[0].result.validation.seed,
                          'duration_s': est.valve_input.size * est.sample_time_s,
                          'noise_amplitude': float(np.abs(est.excitation).max()),
                          'ramp_amplitude': float(np.abs(legs[0].band.command).max())},
           'normalisation': f'a1 = {EQ10.denominator[2]} (eq. 10)',
           'legs': [_leg_doc(leg) for leg in legs],
           'common': {'reference_leg': common.reference_leg + 1, 'choice': COMMON_MODEL_CHOICE,
                      'model': _model_doc(common.model), 'extension_gain_ratio': common.extension_gain_ratio},
           'corrections': {'legs': [leg.leg + 1 for leg in legs],
                           'extension_gain_scale': list(common.extension_gain_scale),
                           'retraction_gain_scale': list(common.retraction_gain_scale),
                           'extra_delay_steps': list(common.extra_delay_steps),
                           'overlap': list(common.overlap)},
           'wall_s': wall_s}
    if loop is not None:
        doc['loop'] = {'du_weight': loop.du_weight, 'loop_gain': loop.loop_gain,
                       'configured_loop_gain': loop.configured_loop_gain, 'peak_hz': loop.peak_hz,
                       'from_hz': loop.from_hz, 'required_gain_margin': LOOP_GAIN_MARGIN}
    if [leg.leg for leg in legs] == list(range(6)):
        doc['parameters_yaml'] = _ros_yaml(legs_section(common, loop))
    else:
        doc['parameters_yaml'] = parameter_yaml(common.model, common.extension_gain_ratio)
    return doc


def format_legs_table(doc: dict) -> str:
    """The readable per-leg table of ``--legs``."""
    e, c = doc['experiment'], doc['common']
    lines = [f"plant {doc['plant_model']}, legs {', '.join(str(leg['leg']) for leg in doc['legs'])}: white noise "
             f"+-{e['noise_amplitude']:.3g} input units, {e['duration_s']:g} s estimation "
             f"(seed {e['estimation_seed']}) "
             f"and validation (seed {e['validation_seed']}); ramp +-{e['ramp_amplitude']:g}; holds beyond the band",
             f"{'leg':>3s}{'delay':>6s}{'K fit':>9s}{'w_n':>8s}{'zeta':>7s}{'fit %':>7s}{'K ext':>9s}{'K ret':>9s}"
             f"{'ratio':>8s}{'overlap %':>10s}{'null %':>8s}{'creep':>7s}",
             f"{'':3s}{'[T]':>6s}{'[mm/s]':>9s}{'[rad/s]':>8s}{'':7s}{'':7s}{'[mm/s]':>9s}{'[mm/s]':>9s}{'':8s}"
             f"{'':10s}{'':8s}{'[mm/s]':>7s}"]
    for leg in doc['legs']:
        ch = leg['identified']['characteristics']
        lines.append(f"{leg['leg']:3d}{ch['delay_steps']:6d}{ch['velocity_gain_mm_s']:9.3f}"
                     f"{ch['natural_frequency_rad_s']:8.2f}{ch['damping_ratio']:7.3f}"
                     f"{leg['fit']['validation_nrmse_percent']:7.2f}{leg['extension_gain_mm_s']:9.3f}"
                     f"{leg['retraction_gain_mm_s']:9.3f}{leg['extension_gain_ratio']:8.4f}"
                     f"{100 * leg['overlap']:10.3f}{100 * leg['null_offset']:8.3f}{leg['creep_mm_s']:7.3f}")
    lines.append('(K fit: the white-noise model b0/a1; K ext, K ret: steady speed per input unit beyond the band; '
                 'overlap, null: half-width and centre of the band, % of the full opening 10)')
    ch = c['model']['characteristics']
    lines.append(f"common model: leg {c['reference_leg']}, {COMMON_MODEL_CHOICE}")
    lines.append(f"  K {ch['velocity_gain_mm_s']:.4f} mm/s per u, "
                 f"extension_gain_ratio {c['extension_gain_ratio']:.4f}, "
                 f"w_n {ch['natural_frequency_rad_s']:.3f} rad/s, zeta {ch['damping_ratio']:.4f}, "
                 f"delay {ch['delay_steps']} samples")
    k = doc['corrections']
    for name in ('extension_gain_scale', 'retraction_gain_scale', 'extra_delay_steps', 'overlap'):
        lines.append(f"  controller.legs.{name}: {k[name]}")
    return '\n'.join(lines + _closing_lines(doc, e, 'controller model and legs'))


def _parse_legs(values: list[str]) -> list[int]:
    """--legs: ``all`` or distinct numbers 1..6, as leg indices 0..5 (ValueError otherwise)."""
    if values == ['all']:
        return list(range(6))
    try:
        legs = [int(v) for v in values]
    except ValueError:
        raise ValueError(f"--legs takes 'all' or numbers 1..6, got {' '.join(values)}") from None
    if not all(1 <= leg <= 6 for leg in legs) or len(set(legs)) != len(legs):
        raise ValueError(f'--legs takes distinct numbers 1..6, got {" ".join(values)}')
    return [leg - 1 for leg in legs]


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
    from mpmpc_common.output_paths import output_problem
    problem = output_problem([('--json', args.json), ('--plot', args.plot), ('--write-params', args.write_params)])
    if problem:                     # before the experiment, not after it
        print(f'{PROG}: {problem}', file=sys.stderr)
        return 2
    try:
        return _run(args)
    except KeyboardInterrupt:
        print(f'{PROG}: interrupted', file=sys.stderr)
        return 130


def _run(args: argparse.Namespace) -> int:
    try:
        legs = _parse_legs(args.legs) if args.legs else None
        if legs is not None and args.write_params and legs != list(range(6)):
            raise ValueError('--write-params with --legs needs all six legs (--legs all): '
                             'controller.legs has one value per leg')
        params = load_parameters(args.params)
        base = read_ros_yaml(args.params) if args.params else {}
        started = time.perf_counter()
        if legs is None:
            result = identify_plant(params, args.leg - 1, args.duration, args.amplitude, args.seed)
        else:
            identified = [identify_leg(params, leg, args.duration, args.amplitude, args.seed) for leg in legs]
            common = common_model(identified)
            result = identified[0].result
            loop = None
            if legs == list(range(6)):         # the six legs at once: the margin on the coupled platform
                record = all_legs_experiment(make_plant(params, (0.0, 0.0)), params['timing.sample_time_s'],
                                             amplitude=args.amplitude, seed=args.seed)
                loop = loop_check(params, common.model, record)
    except (ParameterError, ValueError) as exc:     # make_plant refuses a plant.model it cannot build
        print(f'{PROG}: {exc}', file=sys.stderr)
        return 2
    except IdentificationError as exc:
        print(f'{PROG}: identification failed: {exc}', file=sys.stderr)
        return 1
    wall_s = time.perf_counter() - started
    if legs is None:
        doc = summarize(result, params['plant.model'], wall_s)
        print(format_table(doc))
        section = {'controller': {'model': _model_section(result.model, result.extension_gain_ratio)}}
    else:
        doc = summarize_legs(identified, common, params['plant.model'], wall_s, loop)
        print(format_legs_table(doc))
        section = legs_section(common, loop)
    try:
        if args.json:
            with open(args.json, 'w') as f:
                json.dump(doc, f, indent=2)
        if args.plot:
            write_figure(result, args.plot)
        if args.write_params:
            what = 'controller.model and controller.legs' if legs is not None else 'controller.model'
            header = (f'{PROG} {"--legs all" if legs is not None else f"--leg {args.leg}"}: {what} identified on '
                      f'plant {params["plant.model"]}\nof {args.params or "the defaults"}, '
                      'whose other parameters follow unchanged')
            with open(args.write_params, 'w') as f:
                f.write(merged_parameter_yaml(base, section, header))
            load_parameters(args.write_params)      # what the other tools will do with it
    except (OSError, ValueError) as exc:            # savefig refuses an unknown image format with ValueError
        print(f'{PROG}: cannot write the output: {exc}', file=sys.stderr)
        return 2
    return 0


if __name__ == '__main__':
    sys.exit(main())
