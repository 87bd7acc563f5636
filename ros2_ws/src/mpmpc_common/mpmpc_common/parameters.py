"""Parameter schema, ROS 2 YAML loading and validation.

One YAML file (``config/defaults.yaml``) holds the defaults; it is standard
ROS 2 parameter YAML so the same file feeds the nodes (``--params-file``) and
the offline simulator. Parameters are flat dotted names (``sea.hs_m``), the way
ROS 2 flattens nested YAML. Every name has a spec with its type and allowed
range; anything else in a file is refused with a message naming the parameter.
"""
from __future__ import annotations

import difflib
import math
import re
import reprlib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, Mapping

import yaml

from .geometry import PlatformGeometry

DEFAULTS_PATH = Path(str(resources.files('mpmpc_common') / 'config' / 'defaults.yaml'))


class ParameterError(ValueError):
    """A parameter is unknown, of the wrong type or out of its allowed range."""

    def __init__(self, name: str, message: str):
        super().__init__(f"parameter '{name}': {message}")
        self.name = name


class ParameterErrors(ParameterError):
    """Several invalid parameters, reported at once: one line each; ``name`` is the first one's."""

    def __init__(self, errors: list[ParameterError]):
        ValueError.__init__(self, '\n'.join([f'{len(errors)} invalid parameters:'] + [f'  {e}' for e in errors]))
        self.name = errors[0].name
        self.errors = errors


def _raise_all(errors: list[ParameterError]) -> None:
    if len(errors) == 1:
        raise errors[0]
    if errors:
        raise ParameterErrors(errors)


# A free string (a file path) is one line of printable text, at most this long.
MAX_TEXT_CHARS = 4096


@dataclass(frozen=True)
class ParamSpec:
    """Type and allowed range of one parameter.

    ``kind`` is 'float', 'int', 'str' (one of ``choices``), 'text' (any one-line
    string up to ``MAX_TEXT_CHARS``), 'bool', 'float_list' or 'int_list'. ``low``/``high``
    bound numbers (and list elements); ``open_low`` makes the lower bound strict.
    """

    name: str
    kind: str
    description: str
    low: float | None = None
    high: float | None = None
    open_low: bool = False
    choices: tuple[str, ...] = ()
    length: int | None = None
    auto: bool = False          # the value 'auto' is allowed too: derived from other parameters

    @property
    def unit(self) -> str:
        """The unit in the description's last brackets ('' when it names none)."""
        found = _UNIT.findall(self.description)
        return found[-1] if found else ''

    @property
    def meaning(self) -> str:
        """The description without its unit."""
        return _UNIT.sub('', self.description, count=0).replace('  ', ' ').strip() if self.unit else self.description

    def range_text(self) -> str:
        if self.choices:
            return 'one of ' + ', '.join(self.choices)
        if self.kind == 'bool':
            return 'true or false'
        if self.kind == 'text':
            return f'a string of at most {MAX_TEXT_CHARS} characters, no control characters'
        lo = '(' if self.open_low else '['
        number = (lambda v: f'{int(v)}') if self.kind == 'int' else (lambda v: f'{v:g}')
        text = f'{lo}{number(self.low)}, {number(self.high)}]'
        if self.kind == 'int':
            text = ('auto or ' if self.auto else '') + 'an integer in ' + text
        elif self.kind == 'float_list':
            n = f'{self.length} ' if self.length else ''
            text = f'a list of {n}numbers, each in {text}'
        elif self.kind == 'int_list':
            n = f'{self.length} ' if self.length else ''
            text = f'a list of {n}integers, each in [{int(self.low)}, {int(self.high)}]'
        else:
            text = 'a number in ' + text
        return text


_UNIT = re.compile(r'\s?\[([^\]]+)\]')


def _f(name, low, high, description, open_low=False):
    return ParamSpec(name, 'float', description, low, high, open_low)


def _i(name, low, high, description):
    return ParamSpec(name, 'int', description, low, high)


SCHEMA: dict[str, ParamSpec] = {s.name: s for s in (
    _f('timing.sample_time_s', 0.0, 0.1, 'loop and sampling period [s]', open_low=True),
    _i('timing.lockstep_lead_samples', 1, 8, 'lockstep: how far /clock moves past the oldest open sample once '
                                             'that sample reaches it [samples]'),
    _i('sea.seed', 0, 2**31 - 1, 'seed of the sea (harmonic phases) and of the IMU noise'),
    _f('sea.hs_m', 0.0, 20.0, 'significant wave height [m]', open_low=True),
    _f('sea.mean_period_s', 1.0, 30.0, 'ITTC mean wave period T1 [s]'),
    _f('sea.heading_deg', 0.0, 360.0, 'wave heading relative to the bow, 180 = head sea [deg]'),
    _i('sea.n_harmonics', 8, 20000, 'number of harmonics in the realisation'),
    _f('sea.omega_min_rad_s', 0.0, 10.0, 'lowest wave frequency [rad/s]', open_low=True),
    _f('sea.omega_max_rad_s', 0.0, 20.0, 'highest wave frequency [rad/s]', open_low=True),
    _f('ship.speed_mps', 0.0, 30.0, 'ship forward speed [m/s]'),
    _f('ship.rotation_centre_depth_m', 0.0, 100.0, 'depth of the ship rotation centre below the base [m]'),
    _f('ship.roll.natural_period_s', 0.5, 60.0, 'roll natural period [s]'),
    _f('ship.roll.damping_ratio', 0.0, 2.0, 'roll damping ratio [-]', open_low=True),
    _f('ship.roll.gain', 0.0, 100.0, 'roll response per unit wave slope [-]'),
    _f('ship.pitch.natural_period_s', 0.5, 60.0, 'pitch natural period [s]'),
    _f('ship.pitch.damping_ratio', 0.0, 2.0, 'pitch damping ratio [-]', open_low=True),
    _f('ship.pitch.gain', 0.0, 100.0, 'pitch response per unit wave slope [-]'),
    ParamSpec('ship.rao_file', 'text',
              'CSV table of roll and pitch RAOs (docs/sweep.md) replacing the parametric response; '
              'empty: the parametric response of ship.roll.* and ship.pitch.*'),
    _f('imu.noise_deg', 0.0, 5.0, 'half-width of the uniform IMU noise [deg]'),
    _f('imu.resolution_deg', 0.0, 1.0,
       'IMU output resolution: roll and pitch rounded to multiples of it (0: off) [deg]'),
    ParamSpec('imu.bias_deg', 'float_list', 'constant IMU bias on roll, pitch [deg]', -5.0, 5.0, length=2),
    _f('imu.drop_probability', 0.0, 0.5, 'chance that a sample is missing (seeded by sea.seed) [-]'),
    _f('imu.markov_sigma_deg', 0.0, 5.0,
       'stationary sigma of the first-order Gauss-Markov noise on roll and pitch (seeded by sea.seed; 0: off) [deg]'),
    _f('imu.markov_time_constant_s', 0.0, 1e4, 'correlation time tau of the Gauss-Markov noise [s]', open_low=True),
    _i('imu.latency_samples', 0, 100, 'IMU output latency: the sample published at k measures k - N [samples]'),
    ParamSpec('predictor.method', 'str', 'forecast method: ar (paper: moving average + AR), kalman '
              '(kinematic Kalman filter + AR), wiener (direct FIR Wiener predictor)',
              choices=('ar', 'kalman', 'wiener')),
    ParamSpec('predictor.filter_window', 'int', 'moving-average length (odd) [samples]', 1, 51),
    _i('predictor.data_window', 8, 2000, 'AR data window N [samples]'),
    _i('predictor.max_order', 1, 40, 'largest AR order BIC may choose'),
    ParamSpec('predictor.lag_spacing', 'int', 'AR lag spacing m (auto: (W-1)/2 + N_d + N_p) [samples]', 1, 100,
              auto=True),
    _i('predictor.reselect_period_steps', 1, 100000, 'BIC order re-selection period [samples]'),
    _f('predictor.covariance_limit', 1.0, 1e300, 'RLS covariance trace bound [-]'),
    _i('predictor.kalman.states', 2, 6, 'kalman: integrator chain length of the kinematic model [-]'),
    _f('predictor.kalman.process_density', 0.0, 1e6,
       'kalman: white-noise density on the last state [rad^2/s^(2 states - 1)]', open_low=True),
    _i('predictor.wiener.blocks', 1, 200, 'wiener: block means per channel regressed on [-]'),
    _i('predictor.wiener.block_samples', 1, 500, 'wiener: samples averaged by each block [samples]'),
    _i('predictor.wiener.window_samples', 2, 100000, 'wiener: least-squares window [samples]'),
    _f('predictor.wiener.ridge', 0.0, 1.0, 'wiener: diagonal loading of the regressors\' Gram matrix [rad^2]',
       open_low=True),
    ParamSpec('predictor.wiener.cross_channel', 'bool', "wiener: both channels' blocks predict each channel"),
    _i('predictor.wiener.cross_channel_rows', 1, 100000,
       'wiener: rows in the window from which the cross-channel forecast is used [samples]'),
    _i('predictor.wiener.recent_blocks', 0, 12,
       'wiener: short blocks of 1, 2, 4, .. samples before the blocks, for the newest samples (0: none) [-]'),
    _i('predictor.wiener.long_blocks', 0, 200, 'wiener: blocks of long_block_samples after the blocks (0: none) [-]'),
    _i('predictor.wiener.long_block_samples', 1, 1000, 'wiener: samples averaged by each long block [samples]'),
    _f('predictor.stale_timeout_s', 0.0, 10.0, 'IMU silence that marks the forecast stale [s]', open_low=True),
    _i('predictor.imu_latency_samples', 0, 100, 'IMU output latency the predictor is told (datasheet): it '
                                                'forecasts this much further ahead [samples]'),
    ParamSpec('controller.mode', 'str', 'reference handling', choices=('mpc', 'mpmpc')),
    _i('controller.prediction_horizon', 1, 100, 'MPC prediction horizon N_p [samples]'),
    _i('controller.control_horizon', 1, 100, 'MPC control horizon N_c [samples]'),
    _f('controller.du_weight', 0.0, 1e6, 'weight Q on the input increments [-]'),
    ParamSpec('controller.observer_poles', 'float_list', 'discrete observer poles (distinct)', 0.0, 0.999,
              length=4),
    _f('controller.forecast_wait_s', 0.0, 0.1,
       "real time: longest wait for a sample's forecast before it runs without it [s]", open_low=True),
    _i('controller.forecast_reuse_samples', 0, 98,
       'real time: a sample whose forecast is late steps on the newest usable one if at most this much older, '
       'moved on to its stamp (0: traditional MPC) [samples]'),
    _f('controller.valve_limit', 0.0, 1e3, 'valve command bound [eq. 10 input units]', open_low=True),
    ParamSpec('controller.constraints', 'str',
              'limits: none (raw move), clip (command clipped to the valve limit), qp (valve, stroke, leg speed)',
              choices=('none', 'clip', 'qp')),
    _f('controller.leg_speed_limit_mps', 0.0, 10.0,
       'qp: soft bound on the predicted leg speed; every mode: the ramp after a restart (stall, hand-over) [m/s]',
       open_low=True),
    ParamSpec('controller.model.numerator', 'float_list',
              "controller's HDU model: numerator, valve input -> displacement [mm], highest power first", -1e9, 1e9),
    ParamSpec('controller.model.denominator', 'float_list',
              "controller's HDU model: denominator, highest power first [s^k]", -1e9, 1e9),
    _i('controller.model.delay_steps', 0, 100, "controller's HDU model: transport delay = N_d [samples]"),
    _f('controller.model.extension_gain_ratio', 0.2, 5.0,
       "controller's HDU model: velocity gain of extension over retraction [-] (1: one model for both)"),
    ParamSpec('controller.legs.extension_gain_scale', 'float_list',
              "each leg's extending velocity gain relative to the controller's model; the command is divided by it "
              '[-]', 0.1, 10.0, open_low=True, length=6),
    ParamSpec('controller.legs.retraction_gain_scale', 'float_list',
              "each leg's retracting velocity gain relative to the controller's model; the command is divided by it "
              '[-]', 0.1, 10.0, open_low=True, length=6),
    ParamSpec('controller.legs.extra_delay_steps', 'int_list',
              "each leg's transport delay beyond controller.model.delay_steps [samples]", 0, 20, length=6),
    ParamSpec('controller.legs.overlap', 'float_list',
              "each leg's valve overlap (deadband) as a fraction of the full opening, compensated in the command [-]",
              0.0, 0.2, length=6),
    ParamSpec('controller.adaptation.enabled', 'bool',
              "online recursive least squares of each leg's extension and retraction gain scale"),
    _f('controller.adaptation.forgetting', 0.9, 1.0, 'adaptation: forgetting factor of the least squares [-]',
       open_low=True),
    ParamSpec('controller.adaptation.gain_bounds', 'float_list',
              'adaptation: lowest and highest estimate, relative to the controller.legs scales [-]', 0.1, 10.0,
              open_low=True, length=2),
    ParamSpec('plant.model', 'str', 'simulated plant: hydraulic physics or the linear eq. 10 reference',
              choices=('hydraulic', 'linear')),
    ParamSpec('plant.linear.numerator', 'float_list',
              'linear plant: numerator, valve input -> displacement [mm], highest power first', -1e9, 1e9),
    ParamSpec('plant.linear.denominator', 'float_list', 'linear plant: denominator, highest power first [s^k]',
              -1e9, 1e9),
    _i('plant.linear.delay_steps', 0, 100, 'linear plant: transport delay [samples]'),
    _f('plant.guard.valve_limit', 0.0, 1e3, "the plant's own bound on a valve command [valve input units]",
       open_low=True),
    _f('plant.guard.slew_limit', 0.0, 1e3, "the plant's bound on a command's change per sample [valve input units]",
       open_low=True),
    _f('plant.guard.taper_m', 0.0, 1.0, 'stroke-end band in which commands toward the end taper to zero [m]',
       open_low=True),
    _f('plant.command_timeout_s', 0.0, 10.0, 'command silence after which the HDUs hold (zero input) [s]',
       open_low=True),
    _f('plant.tick_lead_s', 0.0, 0.1, 'real time: how long before each sample the HDUs advance [s]',
       open_low=True),
    _f('plant.hydraulic.dead_time_s', 0.0, 1.0, 'hydraulic plant: transport delay of the valve command [s]'),
    _f('plant.hydraulic.tolerance', 0.0, 1e-3,
       "hydraulic plant: the integrator's local error a step, in units of the state's scales", open_low=True),
    _f('plant.hydraulic.supply_pressure_pa', 0.0, 1e8, 'hydraulic plant: supply pressure, absolute [Pa]',
       open_low=True),
    _f('plant.hydraulic.tank_pressure_pa', 0.0, 1e8, 'hydraulic plant: return-line pressure, absolute [Pa]',
       open_low=True),
    _f('plant.hydraulic.vapour_pressure_pa', 0.0, 1e8, 'hydraulic plant: cavitation pressure, absolute [Pa]',
       open_low=True),
    _f('plant.hydraulic.relief_pressure_pa', 0.0, 1e9, 'hydraulic plant: chamber relief cracking pressure [Pa]',
       open_low=True),
    _f('plant.hydraulic.relief_conductance_m3_s_pa', 0.0, 1e-3,
       'hydraulic plant: relief flow per pascal above cracking [m^3/(s Pa)]', open_low=True),
    _f('plant.hydraulic.bulk_modulus_pa', 0.0, 1e13, 'hydraulic plant: effective bulk modulus [Pa]', open_low=True),
    _f('plant.hydraulic.bore_diameter_m', 0.0, 1.0, 'hydraulic plant: piston (bore) diameter [m]', open_low=True),
    _f('plant.hydraulic.rod_diameter_m', 0.0, 1.0, 'hydraulic plant: rod diameter [m]', open_low=True),
    _f('plant.hydraulic.dead_volume_a_m3', 0.0, 1.0, 'hydraulic plant: bore-side volume at full retraction [m^3]',
       open_low=True),
    _f('plant.hydraulic.dead_volume_b_m3', 0.0, 1.0, 'hydraulic plant: rod-side volume at full extension [m^3]',
       open_low=True),
    _f('plant.hydraulic.valve_rated_flow_m3_s', 0.0, 1.0,
       'hydraulic plant: flow of one metering edge fully open at the rated drop [m^3/s]', open_low=True),
    _f('plant.hydraulic.valve_rated_drop_pa', 0.0, 1e8,
       'hydraulic plant: pressure drop per edge of the rated flow [Pa]', open_low=True),
    _f('plant.hydraulic.valve_laminar_pressure_pa', 0.0, 1e7,
       'hydraulic plant: laminar-turbulent transition drop of the orifice law [Pa]', open_low=True),
    _f('plant.hydraulic.spool_natural_freq_rad_s', 0.0, 1e5, 'hydraulic plant: spool natural frequency [rad/s]',
       open_low=True),
    _f('plant.hydraulic.spool_damping_ratio', 0.0, 10.0, 'hydraulic plant: spool damping ratio [-]', open_low=True),
    _f('plant.hydraulic.internal_leakage_m3_s_pa', 0.0, 1e-6,
       'hydraulic plant: leakage across the piston [m^3/(s Pa)]'),
    _f('plant.hydraulic.external_leakage_m3_s_pa', 0.0, 1e-6,
       'hydraulic plant: leakage from each chamber to the drain [m^3/(s Pa)]'),
    _f('plant.hydraulic.viscous_friction_n_s_m', 0.0, 1e7, 'hydraulic plant: cylinder viscous friction [N s/m]'),
    _f('plant.hydraulic.coulomb_friction_n', 0.0, 1e6, 'hydraulic plant: cylinder Coulomb friction [N]'),
    _f('plant.hydraulic.friction_smoothing_mps', 0.0, 1.0,
       'hydraulic plant: velocity of the tanh that smooths Coulomb friction [m/s]', open_low=True),
    _f('plant.hydraulic.end_stop_stiffness_n_m', 0.0, 1e12, 'hydraulic plant: stroke-end stop stiffness [N/m]',
       open_low=True),
    _f('plant.hydraulic.end_stop_damping_n_s_m', 0.0, 1e9, 'hydraulic plant: stroke-end stop damping [N s/m]'),
    _f('plant.platform.upper_mass_kg', 0.0, 1e5, 'hydraulic plant: upper platform mass [kg]', open_low=True),
    _f('plant.platform.upper_com_height_m', -10.0, 10.0,
       'hydraulic plant: upper platform centre of mass above the {p} origin [m]'),
    ParamSpec('plant.platform.upper_inertia_kgm2', 'float_list',
              'hydraulic plant: upper platform principal inertia about its centre of mass, {p} x, y, z [kg m^2]',
              0.0, 1e6, open_low=True, length=3),
    _f('plant.platform.hdu_moving_mass_kg', 0.0, 1e4,
       'hydraulic plant: part of an HDU moving with its upper joint (rod, piston, rod-end joint) [kg]'),
    _f('plant.platform.payload_mass_kg', 0.0, 1e5, 'hydraulic plant: payload mass on the upper platform [kg]'),
    ParamSpec('plant.platform.payload_com_m', 'float_list',
              'hydraulic plant: payload centre of mass in {p}, x, y, z [m]', -10.0, 10.0, length=3),
    ParamSpec('plant.platform.payload_inertia_kgm2', 'float_list',
              'hydraulic plant: payload principal inertia about its centre of mass, {p} x, y, z [kg m^2]',
              0.0, 1e6, length=3),
    _f('plant.platform.payload_from_s', 0.0, 1e6,
       'hydraulic plant: time the payload is set down, moving with the plate; 0: from the start [s]'),
    _f('plant.valve.overlap', 0.0, 0.5, 'hydraulic plant: overlap (deadband) of each metering edge, '
                                        'fraction of the rated spool opening [-]'),
    _f('plant.valve.hysteresis', 0.0, 0.5, 'hydraulic plant: loop width of the spool position against the '
                                           'command (play operator), fraction of the rated opening [-]'),
    _f('plant.valve.null_bias', -0.5, 0.5, 'hydraulic plant: spool position at zero command, fraction of the '
                                           'rated opening [-]'),
    _f('plant.valve.edge_gain_mismatch', -1.0, 1.0, 'hydraulic plant: flow gain of the extending edges (P-A, B-T) '
                                                    'x (1 + m/2), retracting edges x (1 - m/2) [-]'),
    ParamSpec('plant.supply.model', 'str', 'hydraulic plant: supply pressure constant, or a pump, relief and '
                                           'gas accumulator (a state)', choices=('constant', 'accumulator')),
    _f('plant.supply.pump_flow_m3_s', 0.0, 1.0, 'accumulator supply: fixed-displacement pump delivery [m^3/s]'),
    _f('plant.supply.relief_override_pa', 0.0, 1e8, 'accumulator supply: pressure rise above cracking '
                                                    '(plant.hydraulic.supply_pressure_pa) at full pump flow [Pa]',
       open_low=True),
    _f('plant.supply.accumulator_volume_m3', 0.0, 1.0, 'accumulator supply: gas volume at precharge [m^3]'),
    _f('plant.supply.precharge_ratio', 0.0, 1.0, 'accumulator supply: gas precharge pressure over the supply '
                                                 'pressure [-]', open_low=True),
    _f('plant.supply.polytropic_exponent', 1.0, 1.7, 'accumulator supply: polytropic exponent of the gas [-]'),
    _f('plant.supply.line_volume_m3', 0.0, 1.0, 'accumulator supply: oil volume of line and manifold [m^3]',
       open_low=True),
    _f('plant.leg_sensor.resolution_m', 0.0, 0.01, 'leg position sensor: output resolution; 0: none [m]'),
    _f('plant.leg_sensor.noise_m', 0.0, 0.01, 'leg position sensor: standard deviation of white noise [m]'),
    _i('rig.seed', 0, 2**31 - 1, 'seed of the per-leg spread and the leg sensor noise (not the sea)'),
    _f('rig.flow_gain_spread', 0.0, 0.9, 'per-leg valve flow gain factor 1 + s U(-1, 1): s [-]'),
    _f('rig.friction_spread', 0.0, 0.9, 'per-leg friction (viscous and Coulomb) factor 1 + s U(-1, 1): s [-]'),
    _f('rig.leakage_spread', 0.0, 0.9, 'per-leg leakage (internal and external) factor 1 + s U(-1, 1): s [-]'),
    _i('rig.late_legs', 0, 6, 'legs (drawn from rig.seed) whose dead time is one sample longer'),
    _f('platform.base_radius_m', 0.0, 10.0, 'lower platform joint circle radius [m]', open_low=True),
    _f('platform.base_short_side_m', 0.0, 10.0, 'lower platform short side [m]'),
    _f('platform.top_radius_m', 0.0, 10.0, 'upper platform joint circle radius [m]', open_low=True),
    _f('platform.top_short_side_m', 0.0, 10.0, 'upper platform short side [m]'),
    _f('platform.home_leg_length_m', 0.0, 20.0, 'leg length at home [m]', open_low=True),
    _f('platform.leg_min_m', 0.0, 20.0, 'shortest leg length of the stroke [m]', open_low=True),
    _f('platform.leg_max_m', 0.0, 20.0, 'longest leg length of the stroke [m]', open_low=True),
    _f('sim.settle_s', 0.0, 1e4, 'settling time excluded from the scores [s]'),
    _f('operability.leg_error_max_mm', 0.0, 1e3, 'operable: largest |leg error| of a run at most this [mm]',
       open_low=True),
    _f('operability.residual_roll_deg', 0.0, 90.0, 'operable: largest |residual roll| at most this [deg]',
       open_low=True),
    _f('operability.residual_pitch_deg', 0.0, 90.0, 'operable: largest |residual pitch| at most this [deg]',
       open_low=True),
    _f('operability.residual_heave_mm', 0.0, 1e4, 'operable: largest |residual heave| at most this [mm]',
       open_low=True),
    ParamSpec('safety.command_key_file', 'text',
              'a node run by hand: file holding the key that signs valve commands and chain messages '
              '(mpmpc-launch hands its run key over on a pipe and leaves this empty); '
              'empty and no launcher: not authenticated'),
    _f('safety.stamp_future_s', 0.0, 3600.0, "inputs stamped further ahead of the receiver's clock are dropped [s]"),
    _f('safety.stamp_past_s', 0.0, 3600.0, "inputs stamped further behind the receiver's clock are dropped [s]"),
    _f('safety.quaternion_tolerance', 0.0, 0.5, 'largest | |q| - 1 | of an input orientation [-]', open_low=True),
    _f('safety.attitude_limit_deg', 0.0, 90.0, 'largest |roll| and |pitch| of an input attitude [deg]',
       open_low=True),
    _f('safety.attitude_jump_deg', 0.0, 90.0,
       "largest difference of a forecast's first roll or pitch from the last IMU sample [deg]",
       open_low=True),
    _f('safety.ship_rate_limit_deg_s', 0.0, 1e3, "fastest roll or pitch rate the plant's base follows [deg/s]",
       open_low=True),
    _f('safety.leg_margin_m', 0.0, 1.0, 'leg states beyond the stroke by more than this are dropped [m]'),
    ParamSpec('safety.imu_source', 'str', "the ship's /imu: simulated (signed by the ship sim) or driver "
              '(a real sensor: unsigned, guarded by its cadence, a second source a latched fault) [-]',
              choices=('simulated', 'driver')),
    _f('safety.imu_period_tolerance', 0.0, 0.5, 'driver IMU: largest deviation of a stamp spacing from a whole '
       'number of sample periods, as a share of the period [-]', open_low=True),
)}


def flatten(tree: Mapping[str, Any], prefix: str = '') -> dict[str, Any]:
    """Flatten nested mappings into dotted names, as ROS 2 does for YAML."""
    flat: dict[str, Any] = {}
    for key, value in tree.items():
        name = f'{prefix}{key}'
        if isinstance(value, Mapping):
            flat.update(flatten(value, name + '.'))
        else:
            flat[name] = value
    return flat


def nest(flat: Mapping[str, Any]) -> dict[str, Any]:
    """Dotted names into the nested mappings ROS 2 YAML uses: the inverse of :func:`flatten`."""
    tree: dict[str, Any] = {}
    for name, value in flat.items():
        *parents, leaf = name.split('.')
        branch = tree
        for part in parents:
            branch = branch.setdefault(part, {})
        branch[leaf] = value
    return tree


# Parameter files are a few kB; a larger one is a mistake, and parsing one of 50 MB takes minutes and GBs.
MAX_PARAMS_FILE_BYTES = 1 << 20


# An error message quotes at most this much of a value: a file may hold a value of a megabyte.
MAX_SHOWN_CHARS = 60
_REPR = reprlib.Repr()
_REPR.maxstring = _REPR.maxother = _REPR.maxlong = MAX_SHOWN_CHARS
_REPR.maxlist = _REPR.maxtuple = _REPR.maxdict = _REPR.maxset = 6
_REPR.maxlevel = 2


def shown(value: Any, limit: int = MAX_SHOWN_CHARS) -> str:
    """A bounded one-line quote of ``value`` for an error message: its repr, cut (with '...') to about
    ``limit`` characters without building the whole repr of a large value."""
    text = _REPR.repr(value) if not isinstance(value, str) or len(value) > limit else repr(value)
    text = text.replace('\n', ' ')
    return text if len(text) <= limit + 10 else text[:limit] + '...'


class _ParameterLoader(yaml.SafeLoader):
    """Safe YAML without aliases: a parameter file needs none, and an alias of aliases (a "billion
    laughs") expands a file of a kilobyte into gigabytes."""

    def compose_node(self, parent, index):
        if self.check_event(yaml.AliasEvent):
            raise yaml.composer.ComposerError(None, None, 'aliases (*name) are not allowed in a parameter file',
                                              self.peek_event().start_mark)
        return super().compose_node(parent, index)


def check_params_file(path: str | Path) -> None:
    """Refuse a parameter file that is missing, over ``MAX_PARAMS_FILE_BYTES`` or not ROS 2 parameter YAML.

    Raises ParameterError with a one-line reason (the value checks come later, per key).
    """
    read_ros_yaml(path)


def read_ros_yaml(path: str | Path) -> dict[str, Any]:
    """Read the ``ros__parameters`` of a ROS 2 parameter file as flat names.

    Parameters of every node section (``/**`` or a node name) are merged, later
    sections winning, which is how one shared file feeds all nodes.
    """
    path = Path(path)
    try:
        size = path.stat().st_size
        if size > MAX_PARAMS_FILE_BYTES:
            raise ParameterError('--params', f'{path} has {size} bytes; allowed: at most {MAX_PARAMS_FILE_BYTES}')
        text = path.read_bytes().decode('utf-8')
        doc = yaml.load(text, Loader=_ParameterLoader)
    except UnicodeDecodeError as exc:
        raise ParameterError('--params', f'{path} is not UTF-8 text (byte {exc.start} is not)') from None
    except (OSError, yaml.YAMLError) as exc:
        reason = ' '.join(str(exc).split())
        reason = reason if len(reason) <= 4 * MAX_SHOWN_CHARS else reason[:4 * MAX_SHOWN_CHARS] + '...'
        raise ParameterError('--params', f'cannot read {path}: {reason}') from None
    if not isinstance(doc, Mapping):
        raise ParameterError('--params', f'{path} is not a ROS 2 parameter file')
    flat: dict[str, Any] = {}
    for node, section in doc.items():
        if not isinstance(section, Mapping) or 'ros__parameters' not in section:
            raise ParameterError(shown(node), f"{path}: expected '<node>: ros__parameters:' sections")
        params = section['ros__parameters']
        if not isinstance(params, Mapping):
            raise ParameterError(shown(node), f'{path}: ros__parameters must be a mapping')
        flat.update(flatten(params))
    return flat


def _check_number(spec: ParamSpec, value: Any, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterError(name, f'{shown(value)} is not a number; allowed: {spec.range_text()}')
    value = float(value)
    too_low = value <= spec.low if spec.open_low else value < spec.low
    if not math.isfinite(value) or too_low or value > spec.high:
        raise ParameterError(name, f'{value:g} is out of range; allowed: {spec.range_text()}')
    return value


def validate_value(spec: ParamSpec, value: Any) -> Any:
    """Return ``value`` converted to the spec's type, or raise ParameterError."""
    name = spec.name
    if spec.auto and value == AUTO:
        return value
    if spec.kind == 'str':
        if value not in spec.choices:
            raise ParameterError(name, f'{shown(value)} is not allowed; allowed: {spec.range_text()}')
        return value
    if spec.kind == 'text':
        if not isinstance(value, str) or len(value) > MAX_TEXT_CHARS or not value.isprintable():
            raise ParameterError(name, f'{shown(value)} is not allowed; allowed: {spec.range_text()}')
        return value
    if spec.kind == 'bool':
        if not isinstance(value, bool):
            raise ParameterError(name, f'{shown(value)} is not allowed; allowed: {spec.range_text()}')
        return value
    if spec.kind == 'float_list':
        if not isinstance(value, (list, tuple)) or not value:
            raise ParameterError(name, f'{shown(value)} is not a list; allowed: {spec.range_text()}')
        if spec.length is not None and len(value) != spec.length:
            raise ParameterError(name, f'{shown(value)} has {len(value)} elements; allowed: {spec.range_text()}')
        return [_check_number(spec, v, name) for v in value]
    if spec.kind == 'int_list':
        if not isinstance(value, (list, tuple)) or not value:
            raise ParameterError(name, f'{shown(value)} is not a list; allowed: {spec.range_text()}')
        if spec.length is not None and len(value) != spec.length:
            raise ParameterError(name, f'{shown(value)} has {len(value)} elements; allowed: {spec.range_text()}')
        numbers = [_check_number(spec, v, name) for v in value]
        for v, number in zip(value, numbers):
            if number != int(number):      # as 'int': an integral float (6.0) is that integer
                raise ParameterError(name, f'{shown(v)} is not an integer; allowed: {spec.range_text()}')
        return [int(number) for number in numbers]
    number = _check_number(spec, value, name)
    if spec.kind == 'int':
        if number != int(number) or isinstance(value, float) and not value.is_integer():
            raise ParameterError(name, f'{shown(value)} is not an integer; allowed: {spec.range_text()}')
        return int(number)
    return number


AUTO = 'auto'


def forecast_horizon(params: Mapping[str, Any]) -> int:
    """H = N_d + max(extra) + N_p [samples]: the forecast covers the latest leg's HDU delay
    (``controller.legs.extra_delay_steps``), then the MPC's prediction horizon."""
    return (params['controller.model.delay_steps'] + max(params['controller.legs.extra_delay_steps'])
            + params['controller.prediction_horizon'])


def ar_lag_spacing(params: Mapping[str, Any]) -> int:
    """``predictor.lag_spacing`` m [samples]; ``auto``: (W-1)/2 + N_lat + H (N_lat: ``predictor.imu_latency_samples``).

    The AR model forecasts the moving average (W-1)/2 + N_lat + H samples ahead; with lags that far
    apart every forecast step is a one-step prediction of its m-spaced sub-series, from
    measured data only (no step feeds on a prediction).
    """
    spacing = params['predictor.lag_spacing']
    if spacing != AUTO:
        return spacing
    return ((params['predictor.filter_window'] - 1) // 2 + params['predictor.imu_latency_samples']
            + forecast_horizon(params))


def measurement_variance(params: Mapping[str, Any]) -> float:
    """Variance of an IMU angle [rad^2]: uniform noise on [-a, a] (a^2 / 3) plus quantisation to q (q^2 / 12).

    What the IMU reports as its covariance and the Kalman filter assumes (kept > 0 for it)."""
    noise = math.radians(params['imu.noise_deg']) ** 2 / 3.0
    step = math.radians(params['imu.resolution_deg'])
    return max(noise + step * step / 12.0, 1e-14)


def min_data_window(max_order: int) -> int:
    """Shortest ``predictor.data_window`` N for ``predictor.max_order``, whatever the lag spacing m.

    Every BIC candidate needs more equations than unknowns (its coefficients and the noise
    variance) on the common sample: the window of N m samples minus the max_order m held back
    leaves (N - max_order) m >= max_order + 2 rows, which holds for every m >= 1 when
    N >= 2 max_order + 2.
    """
    return 2 * max_order + 2


def _check_consistency(p: Mapping[str, Any]) -> list[ParameterError]:
    """Rules that tie several parameters together; each error names every parameter of its rule
    with its value."""
    errors = []
    fail = lambda name, message: errors.append(ParameterError(name, message))  # noqa: E731
    if p['controller.control_horizon'] > p['controller.prediction_horizon']:
        fail('controller.control_horizon',
             f"{p['controller.control_horizon']} exceeds controller.prediction_horizon = "
             f"{p['controller.prediction_horizon']}; allowed: [1, N_p]")
    if p['predictor.filter_window'] % 2 == 0:
        fail('predictor.filter_window', f"{p['predictor.filter_window']} is even; allowed: an odd integer in [1, 51]")
    spacing, spacing_spec = ar_lag_spacing(p), SCHEMA['predictor.lag_spacing']
    if p['predictor.lag_spacing'] == AUTO and not spacing_spec.low <= spacing <= spacing_spec.high:
        fail('predictor.lag_spacing', 'auto gives (predictor.filter_window - 1) / 2 + predictor.imu_latency_samples '
                                      '+ controller.model.delay_steps + max(controller.legs.extra_delay_steps) '
                                      f'+ controller.prediction_horizon = {spacing}; '
                                      f'allowed: {spacing_spec.range_text()}')
    max_order = p['predictor.max_order']
    if p['predictor.data_window'] < min_data_window(max_order):
        fail('predictor.data_window',
             f"{p['predictor.data_window']} is too short for predictor.max_order = {max_order} "
             f'at predictor.lag_spacing = {spacing} (it counts samples {spacing} apart); '
             f'allowed: an integer >= 2 * max_order + 2 = {min_data_window(max_order)}')
    blocks, cross = p['predictor.wiener.blocks'], p['predictor.wiener.cross_channel']
    blocks += p['predictor.wiener.recent_blocks'] + p['predictor.wiener.long_blocks']
    regressors = blocks * (2 if cross else 1)
    if p['predictor.wiener.window_samples'] <= regressors:
        fail('predictor.wiener.window_samples',
             f"{p['predictor.wiener.window_samples']} rows cannot fit {regressors} regressors "
             f'({blocks} blocks: predictor.wiener.blocks + recent_blocks + long_blocks, '
             f'predictor.wiener.cross_channel = {cross}); '
             f'allowed: an integer > {regressors}')
    if regressors / p['predictor.wiener.ridge'] > p['predictor.covariance_limit']:
        fail('predictor.wiener.ridge',
             f"{p['predictor.wiener.ridge']:g} starts the least squares of {regressors} regressors above "
             f"predictor.covariance_limit = {p['predictor.covariance_limit']:g}; "
             f"allowed: at least {regressors} / covariance_limit = {regressors / p['predictor.covariance_limit']:g}")
    if p['sea.omega_min_rad_s'] >= p['sea.omega_max_rad_s']:
        fail('sea.omega_min_rad_s', f"{p['sea.omega_min_rad_s']:g} rad/s is not below sea.omega_max_rad_s = "
                                    f"{p['sea.omega_max_rad_s']:g} rad/s; allowed: min < max")
    for model in ('controller.model', 'plant.linear'):
        den, num = p[f'{model}.denominator'], p[f'{model}.numerator']
        if len(num) != 1 or len(den) < 2 or den[0] == 0.0 or num[0] == 0.0:
            fail(f'{model}.denominator', f'{model}.numerator = {num} over {den}: allowed a non-zero constant numerator '
                                         'over a denominator of order >= 1 with a non-zero leading coefficient')
    lmin, home, lmax = p['platform.leg_min_m'], p['platform.home_leg_length_m'], p['platform.leg_max_m']
    if not lmin < home < lmax:
        fail('platform.home_leg_length_m', f'{home:g} m is not inside (platform.leg_min_m = {lmin:g} m, '
                                           f'platform.leg_max_m = {lmax:g} m)')
    dt, lead = p['timing.sample_time_s'], p['plant.tick_lead_s']
    if lead >= dt:
        fail('plant.tick_lead_s',
             f'{lead:g} s is a whole sample or more; allowed: below timing.sample_time_s = {dt:g} s')
    # A sample whose forecast is not waited for any longer must still reach the plant's tick.
    elif p['controller.forecast_wait_s'] >= dt - lead:
        fail('controller.forecast_wait_s',
             f"{p['controller.forecast_wait_s']:g} s would miss the plant's tick; allowed: below "
             f'timing.sample_time_s - plant.tick_lead_s = {dt:g} - {lead:g} = {dt - lead:g} s')
    # The moved-on forecast carries on the slope of the last two rows it still has.
    horizon = forecast_horizon(p)
    if p['controller.forecast_reuse_samples'] > horizon - 2:
        fail('controller.forecast_reuse_samples',
             f"{p['controller.forecast_reuse_samples']} leaves fewer than two rows of the forecast; allowed: "
             'at most controller.model.delay_steps + max(controller.legs.extra_delay_steps) '
             f'+ controller.prediction_horizon - 2 = {horizon - 2}')
    errors += _check_hydraulic_plant(p)
    # Lockstep: the plant's leg state of sample k+1 reaches the controller before /clock says k+1.
    future = p['safety.stamp_future_s']
    if future < 2 * dt:
        fail('safety.stamp_future_s', f"{future:g} s would drop the next sample's leg state in "
                                      f'lockstep; allowed: at least 2 * timing.sample_time_s = {2 * dt:g} s')
    # Lockstep: /clock runs that far ahead of the chain's oldest open sample, whose messages must stay in time;
    # and a node's clock may still be at the previous /clock when the messages of samples up to the new one
    # (the leg state one more) reach it.
    lead, past = p['timing.lockstep_lead_samples'], p['safety.stamp_past_s']
    if (lead + 1) * dt > past:
        fail('timing.lockstep_lead_samples',
             f'{lead} samples would drop the chain\'s own messages as past in lockstep (safety.stamp_past_s = '
             f'{past:g} s); allowed: (lead + 1) * timing.sample_time_s <= safety.stamp_past_s')
    elif future >= 2 * dt and (lead + 1) * dt > future:
        fail('timing.lockstep_lead_samples',
             f'{lead} samples would drop the chain\'s own messages as future in lockstep (safety.stamp_future_s = '
             f'{future:g} s); allowed: (lead + 1) * timing.sample_time_s <= safety.stamp_future_s')
    poles = p['controller.observer_poles']
    if len(set(poles)) != len(poles):
        fail('controller.observer_poles', f'{poles} repeats a pole; allowed: distinct poles')
    # The adaptation starts from the identified gains: a correction of 1.
    low, high = p['controller.adaptation.gain_bounds']
    if not low <= 1.0 <= high:
        fail('controller.adaptation.gain_bounds', f'[{low:g}, {high:g}] does not contain 1 (the identified gains, '
                                                  'where the estimates start); allowed: low <= 1 <= high')
    return errors


def _check_hydraulic_plant(p: Mapping[str, Any]) -> list[ParameterError]:
    """The hydraulic plant's parameters: physically ordered and able to carry the platform."""
    errors = []
    fail = lambda name, message: errors.append(ParameterError(name, message))  # noqa: E731
    hyd = 'plant.hydraulic.'
    bore, rod = p[hyd + 'bore_diameter_m'], p[hyd + 'rod_diameter_m']
    if rod >= bore:
        fail(hyd + 'rod_diameter_m', f'{rod:g} m is not below {hyd}bore_diameter_m = {bore:g} m; '
                                     'allowed: a rod thinner than the bore')
    supply, tank, vapour = p[hyd + 'supply_pressure_pa'], p[hyd + 'tank_pressure_pa'], p[hyd + 'vapour_pressure_pa']
    if supply <= tank:
        fail(hyd + 'supply_pressure_pa', f'{supply:g} Pa is not above {hyd}tank_pressure_pa = {tank:g} Pa; '
                                         'allowed: supply > tank')
    if vapour >= tank:
        fail(hyd + 'vapour_pressure_pa', f'{vapour:g} Pa is not below {hyd}tank_pressure_pa = {tank:g} Pa; '
                                         'allowed: vapour < tank')
    if p[hyd + 'relief_pressure_pa'] <= supply:
        fail(hyd + 'relief_pressure_pa', f"{p[hyd + 'relief_pressure_pa']:g} Pa is not above {hyd}supply_pressure_pa "
                                         f'= {supply:g} Pa; allowed: relief > supply')
    samples = p[hyd + 'dead_time_s'] / p['timing.sample_time_s']
    if abs(samples - round(samples)) > 1e-9:
        fail(hyd + 'dead_time_s', f"{p[hyd + 'dead_time_s']:g} s is not a whole number of "
                                  f"timing.sample_time_s = {p['timing.sample_time_s']:g} s")
    # At home on a level base the weight acts along the symmetry axis, so every leg carries
    # m g / (6 cos), cos = h0 / l0, whatever the height of the centre of mass.
    try:
        geometry = PlatformGeometry.from_params(p)
    except ValueError as exc:
        fail('platform.home_leg_length_m', str(exc))
        return errors
    plat = 'plant.platform.'
    upper, payload, moving = p[plat + 'upper_mass_kg'], p[plat + 'payload_mass_kg'], p[plat + 'hdu_moving_mass_kg']
    leg_force = (upper + payload + 6 * moving) * 9.80665 * geometry.home_leg_length_m / (6.0 * geometry.home_height_m)
    bore_area = math.pi / 4.0 * bore ** 2
    annulus_area = bore_area - math.pi / 4.0 * rod ** 2
    capacity = supply * bore_area - tank * annulus_area
    if leg_force > capacity:
        fail(plat + 'payload_mass_kg',
             f'{payload:g} kg (with {plat}upper_mass_kg = {upper:g} kg and 6 x {plat}hdu_moving_mass_kg = '
             f'{moving:g} kg) needs {leg_force:.0f} N a leg at home, more than the cylinders give at supply pressure '
             f'(p_supply A1 - p_tank A2 = {capacity:.0f} N with {hyd}supply_pressure_pa = {supply:g}, '
             f'tank_pressure_pa = {tank:g}, bore_diameter_m = {bore:g}, rod_diameter_m = {rod:g}); '
             'allowed: a lighter payload, a larger bore or a higher supply')
    # A rigid body's principal moments obey the triangle inequalities (I_x + I_y >= I_z, ...).
    inertia = p[plat + 'payload_inertia_kgm2']
    if any(2.0 * moment > sum(inertia) for moment in inertia):
        fail(plat + 'payload_inertia_kgm2', f'{inertia} is no rigid body\'s principal inertia; allowed: each '
                                            'moment at most the sum of the other two')
    return errors


def suggestions(name: str) -> list[str]:
    """Known parameter names close to ``name`` (a misspelt key, or the right leaf in another section)."""
    close = difflib.get_close_matches(name, SCHEMA, n=3, cutoff=0.75)
    leaf = name.rsplit('.', 1)[-1]
    words = leaf.replace('_', ' ')
    close += [known for known, spec in SCHEMA.items() if known not in close
              and (known.rsplit('.', 1)[-1] == leaf or words in spec.description)]
    return close[:3]


def _unknown(name: str, value: Any, source: str | None) -> ParameterError:
    where = f' in {source}' if source else ''
    hint = suggestions(name)
    hint = f"did you mean {' or '.join(repr(h) for h in hint)}? " if hint else ''
    return ParameterError(name, f'unknown parameter (value {shown(value)}){where}; {hint}'
                                f'mpmpc-params lists every parameter ({DEFAULTS_PATH})')


def validate(values: Mapping[str, Any], sources: Mapping[str, str] | None = None) -> dict[str, Any]:
    """Validate a complete flat parameter set; returns the converted copy.

    Raises ParameterError for one invalid parameter, ParameterErrors for several (every unknown,
    missing or invalid one at once, then the rules between parameters). ``sources`` maps a name
    to the file it came from, for the message about an unknown one.
    """
    sources = sources or {}
    errors = [_unknown(name, values[name], sources.get(name)) for name in sorted(set(values) - set(SCHEMA))]
    errors += [ParameterError(name, 'missing') for name in sorted(set(SCHEMA) - set(values))]
    checked = {}
    for name in SCHEMA:
        if name in values:
            try:
                checked[name] = validate_value(SCHEMA[name], values[name])
            except ParameterError as exc:
                errors.append(exc)
    _raise_all(errors)
    _raise_all(_check_consistency(checked))
    return checked


def load_parameters(path: str | Path | None = None,
                    overrides: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Defaults, then the keys of ``path`` (a partial file is fine), then ``overrides``.

    Returns the validated flat parameter dictionary; raises ParameterError.
    """
    values = read_ros_yaml(DEFAULTS_PATH)
    sources = {}
    if path is not None:
        from_file = read_ros_yaml(path)
        values.update(from_file)
        sources = dict.fromkeys(from_file, str(path))
    if overrides:
        values.update(overrides)
    return validate(values, sources)
