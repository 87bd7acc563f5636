"""Parameter schema, ROS 2 YAML loading and validation.

One YAML file (``config/defaults.yaml``) holds the defaults; it is standard
ROS 2 parameter YAML so the same file feeds the nodes (``--params-file``) and
the offline simulator. Parameters are flat dotted names (``sea.hs_m``), the way
ROS 2 flattens nested YAML. Every name has a spec with its type and allowed
range; anything else in a file is refused with a message naming the parameter.
"""
from __future__ import annotations

import math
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


# A free string (a file path) is one line of printable text, at most this long.
MAX_TEXT_CHARS = 4096


@dataclass(frozen=True)
class ParamSpec:
    """Type and allowed range of one parameter.

    ``kind`` is 'float', 'int', 'str' (one of ``choices``), 'text' (any one-line
    string up to ``MAX_TEXT_CHARS``), 'bool' or 'float_list'. ``low``/``high``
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

    def range_text(self) -> str:
        if self.choices:
            return 'one of ' + ', '.join(self.choices)
        if self.kind == 'bool':
            return 'true or false'
        if self.kind == 'text':
            return f'a string of at most {MAX_TEXT_CHARS} characters, no control characters'
        lo = '(' if self.open_low else '['
        text = f'{lo}{self.low:g}, {self.high:g}]'
        if self.kind == 'int':
            text = 'an integer in ' + text
        elif self.kind == 'float_list':
            n = f'{self.length} ' if self.length else ''
            text = f'a list of {n}numbers, each in {text}'
        else:
            text = 'a number in ' + text
        return text


def _f(name, low, high, description, open_low=False):
    return ParamSpec(name, 'float', description, low, high, open_low)


def _i(name, low, high, description):
    return ParamSpec(name, 'int', description, low, high)


SCHEMA: dict[str, ParamSpec] = {s.name: s for s in (
    _f('timing.sample_time_s', 0.0, 0.1, 'loop and sampling period [s]', open_low=True),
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
    ParamSpec('predictor.filter_window', 'int', 'moving-average length (odd) [samples]', 1, 51),
    _i('predictor.data_window', 8, 2000, 'AR data window N [samples]'),
    _i('predictor.max_order', 1, 40, 'largest AR order BIC may choose'),
    _i('predictor.lag_spacing', 1, 100, 'AR lag spacing m [samples]'),
    _i('predictor.reselect_period_steps', 1, 100000, 'BIC order re-selection period [samples]'),
    _f('predictor.covariance_limit', 1.0, 1e300, 'RLS covariance trace bound [-]'),
    _f('predictor.stale_timeout_s', 0.0, 10.0, 'IMU silence that marks the forecast stale [s]', open_low=True),
    ParamSpec('controller.mode', 'str', 'reference handling', choices=('mpc', 'mpmpc')),
    _i('controller.prediction_horizon', 1, 100, 'MPC prediction horizon N_p [samples]'),
    _i('controller.control_horizon', 1, 100, 'MPC control horizon N_c [samples]'),
    _f('controller.du_weight', 0.0, 1e6, 'weight Q on the input increments [-]'),
    ParamSpec('controller.observer_poles', 'float_list', 'discrete observer poles (distinct)', 0.0, 0.999,
              length=4),
    _f('controller.forecast_wait_s', 0.0, 0.1,
       "real time: longest wait for a sample's forecast before it runs as traditional MPC [s]", open_low=True),
    _f('controller.valve_limit', 0.0, 1e3, 'valve command bound [eq. 10 input units]', open_low=True),
    ParamSpec('controller.constraints', 'str',
              'limits: none (raw move), clip (command clipped to the valve limit), qp (valve, stroke, leg speed)',
              choices=('none', 'clip', 'qp')),
    _f('controller.leg_speed_limit_mps', 0.0, 10.0, 'qp: soft bound on the predicted leg speed [m/s]',
       open_low=True),
    ParamSpec('controller.model.numerator', 'float_list',
              "controller's HDU model: numerator, valve input -> displacement [mm], highest power first", -1e9, 1e9),
    ParamSpec('controller.model.denominator', 'float_list',
              "controller's HDU model: denominator, highest power first [s^k]", -1e9, 1e9),
    _i('controller.model.delay_steps', 0, 100, "controller's HDU model: transport delay = N_d [samples]"),
    _f('controller.model.extension_gain_ratio', 0.2, 5.0,
       "controller's HDU model: velocity gain of extension over retraction [-] (1: one model for both)"),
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
    _i('plant.hydraulic.substeps', 1, 10000, 'hydraulic plant: RK4 steps per sample'),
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
    _f('plant.hydraulic.valve_rated_drop_pa', 0.0, 1e8, 'hydraulic plant: pressure drop per edge of the rated flow [Pa]',
       open_low=True),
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
    _f('plant.platform.payload_com_height_m', -10.0, 10.0,
       'hydraulic plant: payload centre of mass above the {p} origin [m]'),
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
              'file holding the key that signs valve commands (mpmpc-launch writes one per run); '
              'empty: commands are not authenticated'),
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


# Parameter files are a few kB; a larger one is a mistake, and parsing one of 50 MB takes minutes and GBs.
MAX_PARAMS_FILE_BYTES = 1 << 20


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
        doc = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        reason = str(exc).replace('\n', ' ')
        raise ParameterError('--params', f'cannot read {path}: {reason}') from None
    if not isinstance(doc, Mapping):
        raise ParameterError('--params', f'{path} is not a ROS 2 parameter file')
    flat: dict[str, Any] = {}
    for node, section in doc.items():
        if not isinstance(section, Mapping) or 'ros__parameters' not in section:
            raise ParameterError(str(node), f"{path}: expected '<node>: ros__parameters:' sections")
        params = section['ros__parameters']
        if not isinstance(params, Mapping):
            raise ParameterError(str(node), f'{path}: ros__parameters must be a mapping')
        flat.update(flatten(params))
    return flat


def _check_number(spec: ParamSpec, value: Any, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterError(name, f'{value!r} is not a number; allowed: {spec.range_text()}')
    value = float(value)
    too_low = value <= spec.low if spec.open_low else value < spec.low
    if not math.isfinite(value) or too_low or value > spec.high:
        raise ParameterError(name, f'{value:g} is out of range; allowed: {spec.range_text()}')
    return value


def validate_value(spec: ParamSpec, value: Any) -> Any:
    """Return ``value`` converted to the spec's type, or raise ParameterError."""
    name = spec.name
    if spec.kind == 'str':
        if value not in spec.choices:
            raise ParameterError(name, f'{value!r} is not allowed; allowed: {spec.range_text()}')
        return value
    if spec.kind == 'text':
        if not isinstance(value, str) or len(value) > MAX_TEXT_CHARS or not value.isprintable():
            raise ParameterError(name, f'{value!r:.80} is not allowed; allowed: {spec.range_text()}')
        return value
    if spec.kind == 'bool':
        if not isinstance(value, bool):
            raise ParameterError(name, f'{value!r} is not allowed; allowed: {spec.range_text()}')
        return value
    if spec.kind == 'float_list':
        if not isinstance(value, (list, tuple)) or not value:
            raise ParameterError(name, f'{value!r} is not a list; allowed: {spec.range_text()}')
        if spec.length is not None and len(value) != spec.length:
            raise ParameterError(name, f'has {len(value)} elements; allowed: {spec.range_text()}')
        return [_check_number(spec, v, name) for v in value]
    number = _check_number(spec, value, name)
    if spec.kind == 'int':
        if number != int(number) or isinstance(value, float) and not value.is_integer():
            raise ParameterError(name, f'{value!r} is not an integer; allowed: {spec.range_text()}')
        return int(number)
    return number


def _check_consistency(p: Mapping[str, Any]) -> None:
    """Rules that tie several parameters together."""
    if p['controller.control_horizon'] > p['controller.prediction_horizon']:
        raise ParameterError('controller.control_horizon',
                             f"{p['controller.control_horizon']} exceeds controller.prediction_horizon = "
                             f"{p['controller.prediction_horizon']}; allowed: [1, N_p]")
    if p['predictor.filter_window'] % 2 == 0:
        raise ParameterError('predictor.filter_window',
                             f"{p['predictor.filter_window']} is even; allowed: an odd integer in [1, 51]")
    # Every BIC candidate needs more equations than unknowns on the common sample: the window of
    # N m samples minus the max_order m held back leaves (N - max_order) m >= max_order + 2 rows.
    max_order, spacing = p['predictor.max_order'], p['predictor.lag_spacing']
    if p['predictor.data_window'] < 2 * max_order + 2:
        raise ParameterError('predictor.data_window',
                             f"{p['predictor.data_window']} is too short for predictor.max_order = {max_order} "
                             f'at predictor.lag_spacing = {spacing} (it counts samples {spacing} apart); '
                             f'allowed: an integer >= 2 * max_order + 2 = {2 * max_order + 2}')
    if p['sea.omega_min_rad_s'] >= p['sea.omega_max_rad_s']:
        raise ParameterError('sea.omega_min_rad_s', 'must be below sea.omega_max_rad_s')
    for model in ('controller.model', 'plant.linear'):
        den, num = p[f'{model}.denominator'], p[f'{model}.numerator']
        if len(num) != 1 or len(den) < 2 or den[0] == 0.0 or num[0] == 0.0:
            raise ParameterError(f'{model}.denominator',
                                 f'{model}.numerator = {num} over {den}: allowed a non-zero constant numerator '
                                 'over a denominator of order >= 1 with a non-zero leading coefficient')
    if not p['platform.leg_min_m'] < p['platform.home_leg_length_m'] < p['platform.leg_max_m']:
        raise ParameterError('platform.home_leg_length_m',
                             'must lie inside (platform.leg_min_m, platform.leg_max_m)')
    if p['plant.tick_lead_s'] >= p['timing.sample_time_s']:
        raise ParameterError('plant.tick_lead_s',
                             f"{p['plant.tick_lead_s']:g} s is a whole sample or more; allowed: below "
                             f"timing.sample_time_s = {p['timing.sample_time_s']:g} s")
    # A sample whose forecast is not waited for any longer must still reach the plant's tick.
    tick_s = p['timing.sample_time_s'] - p['plant.tick_lead_s']
    if p['controller.forecast_wait_s'] >= tick_s:
        raise ParameterError('controller.forecast_wait_s',
                             f"{p['controller.forecast_wait_s']:g} s would miss the plant's tick; allowed: below "
                             f"timing.sample_time_s - plant.tick_lead_s = {tick_s:g} s")
    _check_hydraulic_plant(p)
    # Lockstep: the plant's leg state of sample k+1 reaches the controller before /clock says k+1.
    if p['safety.stamp_future_s'] < 2 * p['timing.sample_time_s']:
        raise ParameterError('safety.stamp_future_s',
                             f"{p['safety.stamp_future_s']:g} s would drop the next sample's leg state in lockstep; "
                             f"allowed: at least 2 * timing.sample_time_s = {2 * p['timing.sample_time_s']:g} s")
    poles = p['controller.observer_poles']
    if len(set(poles)) != len(poles):
        raise ParameterError('controller.observer_poles', f'{poles} repeats a pole; allowed: distinct poles')


def _check_hydraulic_plant(p: Mapping[str, Any]) -> None:
    """The hydraulic plant's parameters: physically ordered and able to carry the platform."""
    hyd = 'plant.hydraulic.'
    bore, rod = p[hyd + 'bore_diameter_m'], p[hyd + 'rod_diameter_m']
    if rod >= bore:
        raise ParameterError(hyd + 'rod_diameter_m', f'{rod:g} m is not below {hyd}bore_diameter_m = {bore:g} m; '
                                                     'allowed: a rod thinner than the bore')
    supply, tank, vapour = p[hyd + 'supply_pressure_pa'], p[hyd + 'tank_pressure_pa'], p[hyd + 'vapour_pressure_pa']
    if supply <= tank:
        raise ParameterError(hyd + 'supply_pressure_pa', f'{supply:g} Pa is not above {hyd}tank_pressure_pa = '
                                                         f'{tank:g} Pa; allowed: supply > tank')
    if vapour >= tank:
        raise ParameterError(hyd + 'vapour_pressure_pa', f'{vapour:g} Pa is not below {hyd}tank_pressure_pa = '
                                                         f'{tank:g} Pa; allowed: vapour < tank')
    if p[hyd + 'relief_pressure_pa'] <= supply:
        raise ParameterError(hyd + 'relief_pressure_pa', f"{p[hyd + 'relief_pressure_pa']:g} Pa is not above "
                                                         f'{hyd}supply_pressure_pa = {supply:g} Pa; allowed: relief '
                                                         '> supply')
    samples = p[hyd + 'dead_time_s'] / p['timing.sample_time_s']
    if abs(samples - round(samples)) > 1e-9:
        raise ParameterError(hyd + 'dead_time_s', f"{p[hyd + 'dead_time_s']:g} s is not a whole number of "
                                                  f"timing.sample_time_s = {p['timing.sample_time_s']:g} s")
    moving = p['plant.platform.hdu_moving_mass_kg']
    # At home on a level base the weight acts along the symmetry axis, so every leg carries
    # m g / (6 cos), cos = h0 / l0, whatever the height of the centre of mass.
    try:
        geometry = PlatformGeometry.from_params(p)
    except ValueError as exc:
        raise ParameterError('platform.home_leg_length_m', str(exc)) from None
    mass = p['plant.platform.upper_mass_kg'] + p['plant.platform.payload_mass_kg'] + 6 * moving
    leg_force = mass * 9.80665 * geometry.home_leg_length_m / (6.0 * geometry.home_height_m)
    bore_area = math.pi / 4.0 * bore ** 2
    annulus_area = bore_area - math.pi / 4.0 * rod ** 2
    capacity = supply * bore_area - tank * annulus_area
    if leg_force > capacity:
        raise ParameterError('plant.platform.payload_mass_kg',
                             f"{p['plant.platform.payload_mass_kg']:g} kg needs {leg_force:.0f} N a leg at home, "
                             f'more than the cylinders give at supply pressure (p_supply A1 - p_tank A2 = '
                             f'{capacity:.0f} N); allowed: a lighter payload, a larger bore or a higher supply')


def validate(values: Mapping[str, Any]) -> dict[str, Any]:
    """Validate a complete flat parameter set; returns the converted copy."""
    unknown = sorted(set(values) - set(SCHEMA))
    if unknown:
        raise ParameterError(unknown[0], 'unknown parameter; known ones are listed in '
                                         f'{DEFAULTS_PATH.name}')
    missing = sorted(set(SCHEMA) - set(values))
    if missing:
        raise ParameterError(missing[0], 'missing')
    checked = {name: validate_value(SCHEMA[name], values[name]) for name in SCHEMA}
    _check_consistency(checked)
    return checked


def load_parameters(path: str | Path | None = None,
                    overrides: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Defaults, then the keys of ``path`` (a partial file is fine), then ``overrides``.

    Returns the validated flat parameter dictionary; raises ParameterError.
    """
    values = read_ros_yaml(DEFAULTS_PATH)
    if path is not None:
        values.update(read_ros_yaml(path))
    if overrides:
        values.update(overrides)
    return validate(values)
