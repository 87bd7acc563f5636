"""The real rig's plant effects (issue 26) against hand calculations: valve, spread, payload, supply, sensor."""
import math

import numpy as np
import pytest

from mpmpc_common.geometry import PlatformGeometry
from mpmpc_common.kinematics import base_pose_in_inertial, euler_from_matrix, leg_lengths, rotation_matrix
from mpmpc_common.parameters import ParameterError, load_parameters
from mpmpc_plant import hydraulic_plant as hp
from mpmpc_plant.hydraulic_plant import HydraulicPlant
from mpmpc_plant.hydraulics import orifice_flow, supply_capacitance
from mpmpc_plant.plants import make_plant
from mpmpc_plant.platform_dynamics import MassProperties
from mpmpc_plant.rig import RigSpread

G = 9.80665
TILT = (0.03, -0.02)
# Every new parameter at the value that turns its effect off.
OFF = {'plant.valve.overlap': 0.0, 'plant.valve.hysteresis': 0.0, 'plant.valve.null_bias': 0.0,
       'plant.valve.edge_gain_mismatch': 0.0, 'rig.seed': 7, 'rig.flow_gain_spread': 0.0,
       'rig.friction_spread': 0.0, 'rig.leakage_spread': 0.0, 'rig.late_legs': 0, 'plant.supply.model': 'constant',
       'plant.platform.payload_inertia_kgm2': [0.0, 0.0, 0.0], 'plant.platform.payload_from_s': 0.0,
       'plant.leg_sensor.resolution_m': 0.0, 'plant.leg_sensor.noise_m': 0.0}
IDEAL = {'plant.hydraulic.viscous_friction_n_s_m': 0.0, 'plant.hydraulic.coulomb_friction_n': 0.0,
         'plant.hydraulic.internal_leakage_m3_s_pa': 0.0, 'plant.hydraulic.external_leakage_m3_s_pa': 0.0,
         'plant.hydraulic.dead_time_s': 0.0}


def params(**overrides):
    return load_parameters(overrides={'plant.model': 'hydraulic', **overrides})


def areas(p):
    a1 = math.pi / 4 * p['plant.hydraulic.bore_diameter_m'] ** 2
    return a1, a1 - math.pi / 4 * p['plant.hydraulic.rod_diameter_m'] ** 2


def flow_coefficient(p):
    return p['plant.hydraulic.valve_rated_flow_m3_s'] / math.sqrt(p['plant.hydraulic.valve_rated_drop_pa'])


def drive(plant, command, samples, attitude=(0.0, 0.0)):
    for _ in range(samples):
        plant.step(np.broadcast_to(command, (6,)), attitude)


def test_the_default_hydraulic_plant_is_the_ideal_rig_with_every_effect_off():
    default, off = (HydraulicPlant.from_params(params(**o), TILT) for o in ({}, OFF))
    for plant in (default, off):
        assert plant.delay_steps == 6 and (plant._delays == 6).all()
    np.testing.assert_array_equal(default._legp, off._legp)
    # Each edge's gain is the nominal K, each leg's friction and leakage the nominal ones.
    p = params()
    np.testing.assert_array_equal(default._legp[0:2], flow_coefficient(p))
    np.testing.assert_array_equal(default._legp[4], p['plant.hydraulic.viscous_friction_n_s_m'])
    for k in range(50):
        command = 3.0 * np.sin(2 * np.pi * 2.0 * k * 0.01 + np.arange(6))
        attitude = (TILT[0] + 0.02 * math.sin(0.7 * k * 0.01), TILT[1])
        np.testing.assert_array_equal(default.step(command, attitude), off.step(command, attitude))
        np.testing.assert_array_equal(default.state, off.state)
    assert default.supply_pressure_pa == p['plant.hydraulic.supply_pressure_pa']
    np.testing.assert_array_equal(default.lengths_m, default.true_lengths_m)


def steady_speed(p, command, samples=30):
    plant = HydraulicPlant.from_params(p, (0.0, 0.0))
    drive(plant, command, samples)
    return plant


def test_no_flow_inside_the_overlap_and_the_opening_beyond_it_is_x_minus_overlap():
    overlap = 0.05
    tight = {'plant.hydraulic.internal_leakage_m3_s_pa': 0.0, 'plant.hydraulic.external_leakage_m3_s_pa': 0.0,
             'plant.hydraulic.dead_time_s': 0.0, 'plant.valve.overlap': overlap}
    # Spool held at 0.04, inside the overlap, no leakage: nothing flows, the chambers keep their pressures, no
    # leg moves (the seals' friction damps the oil columns, as in test_hydraulic_plant's creep test).
    plant = HydraulicPlant.from_params(params(**tight), (0.0, 0.0))
    p0, legs0 = plant.pressures_pa, plant.true_lengths_m
    drive(plant, 0.4, 60)
    np.testing.assert_allclose(plant.spool_positions, 0.04, atol=1e-9)
    assert np.abs(plant.leg_velocities_mps).max() < 1e-11 and np.abs(plant.true_lengths_m - legs0).max() < 1e-11
    np.testing.assert_allclose(plant.pressures_pa, p0, rtol=1e-9)
    assert plant.drawn_volume_m3 == 0.0
    p = params(**IDEAL, **{'plant.valve.overlap': overlap})
    # Without the overlap the same spool moves the legs.
    assert np.abs(steady_speed(params(**IDEAL), 0.4).leg_velocities_mps).min() > 1e-3
    # Spool at 0.25: the opening is 0.25 - 0.05, the steady heave of an overlap-free spool at 0.2, and that of
    # the orifice law's closed form (test_hydraulic_plant's: q = K x sqrt(dp) per edge, p1 A1 - p2 A2 = load).
    geometry = PlatformGeometry.from_params(p)
    a1, a2 = areas(p)
    ps, pt = p['plant.hydraulic.supply_pressure_pa'], p['plant.hydraulic.tank_pressure_pa']
    mass = p['plant.platform.upper_mass_kg'] + 6 * p['plant.platform.hdu_moving_mass_kg']
    horizontal = math.sqrt(geometry.home_leg_length_m ** 2 - geometry.home_height_m ** 2)
    for direction in (1.0, -1.0):
        plant = steady_speed(p, direction * 2.5)
        v, legs = plant.leg_velocities_mps, plant.true_lengths_m
        # (to the transients, which leave the legs at slightly different lengths and loads)
        np.testing.assert_allclose(v, steady_speed(params(**IDEAL), direction * 2.0).leg_velocities_mps, rtol=1e-5)
        load = mass * G * legs[0] / (6 * math.sqrt(legs[0] ** 2 - horizontal ** 2))
        drop = ps * a1 - pt * a2 - load if direction > 0 else ps * a2 - pt * a1 + load
        expected = direction * flow_coefficient(p) * (0.25 - overlap) * math.sqrt(drop / (a1 ** 3 + a2 ** 3))
        assert v == pytest.approx(np.full(6, expected), rel=2e-3)


def test_edge_gain_mismatch_scales_the_extending_and_retracting_edges():
    m = 0.2
    speeds = {}
    for x in (0.0, m):
        for sign in (1.0, -1.0):
            speeds[x, sign] = steady_speed(params(**IDEAL, **{'plant.valve.edge_gain_mismatch': x}),
                                           0.5 * sign).leg_velocities_mps[0]
    # At a steady speed both edges of a direction pass q = K x sqrt(dp): the speed is linear in K.
    assert speeds[m, 1.0] / speeds[0.0, 1.0] == pytest.approx(1 + m / 2, rel=1e-3)
    assert speeds[m, -1.0] / speeds[0.0, -1.0] == pytest.approx(1 - m / 2, rel=1e-3)


def test_hysteresis_loop_width_and_null_bias_of_the_spool():
    width, bias = 0.01, 0.003
    p = params(**IDEAL, **{'plant.valve.hysteresis': width, 'plant.valve.null_bias': bias})
    plant = HydraulicPlant.from_params(p, (0.0, 0.0))
    at_zero = {}
    for approach in (1.0, -1.0):
        drive(plant, approach, 30)        # from above (+1) or below (-1) ...
        drive(plant, 0.0, 60)             # ... back to zero command, where the spool settles
        at_zero[approach] = plant.spool_positions
    # The play operator holds its output h/2 on the side it came from; the bias shifts the loop.
    np.testing.assert_allclose(at_zero[1.0] - at_zero[-1.0], width, rtol=1e-6)
    np.testing.assert_allclose((at_zero[1.0] + at_zero[-1.0]) / 2, bias, atol=1e-9)
    # Reversed by less than the loop width (0.1 input units), the spool does not follow the command.
    drive(plant, -0.08, 60)
    np.testing.assert_allclose(plant.spool_positions, at_zero[-1.0], atol=1e-9)


def gas_oil_volume(pressure, p0, v0, n, line):
    """Oil in accumulator and line at ``pressure`` [m^3], by the polytropic law and the line's compliance."""
    gas = v0 * (p0 / pressure) ** (1 / n) if pressure > p0 else v0
    return v0 - gas + line * pressure


def test_accumulator_pressure_follows_the_polytropic_law_of_the_volume_drawn():
    p = params(**IDEAL, **{'plant.supply.model': 'accumulator', 'plant.supply.pump_flow_m3_s': 0.0})
    plant = HydraulicPlant.from_params(p, (0.0, 0.0))
    supply = p['plant.hydraulic.supply_pressure_pa']
    p_start = plant.supply_pressure_pa
    assert p_start == supply + p['plant.supply.relief_override_pa']
    law = dict(p0=p['plant.supply.precharge_ratio'] * supply, v0=p['plant.supply.accumulator_volume_m3'],
               n=p['plant.supply.polytropic_exponent'],
               line=p['plant.supply.line_volume_m3'] / p['plant.hydraulic.bulk_modulus_pa'])
    drawn = []
    for _ in range(4):
        drive(plant, 1.0, 5)
        pressure = plant.supply_pressure_pa
        assert law['p0'] < pressure < p_start
        drawn.append(plant.drawn_volume_m3)
        assert drawn[-1] == pytest.approx(gas_oil_volume(p_start, **law) - gas_oil_volume(pressure, **law), rel=1e-6)
    assert drawn[-1] > 5e-5
    # The integrated draw is the six P edges' flow (the right-hand side's own sum of it, here at k).
    dy = plant.derivative(0.0, plant.state, np.full(6, 1.0), plant.base_coefficients)
    assert dy[hp.DRAWN] == pytest.approx(plant.supply_flows_m3_s.sum(), rel=1e-12)


def test_pump_relief_sets_the_supply_pressure_and_the_draw_lowers_it():
    p = params(**IDEAL, **{'plant.supply.model': 'accumulator'})
    plant = HydraulicPlant.from_params(p, (0.0, 0.0))
    crack, override = p['plant.hydraulic.supply_pressure_pa'], p['plant.supply.relief_override_pa']
    pump = p['plant.supply.pump_flow_m3_s']
    # The legs draw: the pressure sags; closed again, the pump refills and the relief holds crack + override
    # (no draw: all of the pump's flow over the relief, Q_p (p - p_c) / override = Q_p).
    drive(plant, 3.0, 20)
    assert plant.supply_pressure_pa < crack + override - 1e5
    drive(plant, 0.0, 300)
    assert plant.supply_pressure_pa == pytest.approx(crack + override, abs=1.0)
    # With a draw q: dp/dt = (Q_p - Q_p (p - p_c) / override - q) / C(p), q by the orifice law per P edge.
    y = plant.state
    y[hp.SPOOL:hp.SPOOL + 6] = 0.3
    y[hp.SUPPLY] = crack + 0.5 * override
    dy = plant.derivative(0.0, y, np.zeros(6), plant.base_coefficients)
    chamber_a = plant.pressures_pa[:, 0]
    draw = sum(orifice_flow(flow_coefficient(p) * 0.3, y[hp.SUPPLY] - pa,
                            p['plant.hydraulic.valve_laminar_pressure_pa']) for pa in chamber_a)
    capacity = supply_capacitance(y[hp.SUPPLY], p['plant.supply.precharge_ratio'] * crack,
                                  p['plant.supply.accumulator_volume_m3'], p['plant.supply.polytropic_exponent'],
                                  p['plant.supply.line_volume_m3'] / p['plant.hydraulic.bulk_modulus_pa'])
    assert dy[hp.SUPPLY] == pytest.approx((pump - 0.5 * pump - draw) / capacity, rel=1e-9)
    assert draw > 0.5 * pump                 # a draw above what the pump then delivers: the pressure falls
    assert dy[hp.SUPPLY] < 0


def payload_params(**extra):
    return params(**{'plant.platform.payload_mass_kg': 300.0, 'plant.platform.payload_com_m': [0.05, -0.03, 0.3],
                     'plant.platform.payload_inertia_kgm2': [8.0, 9.0, 12.0], **extra})


def test_off_centre_payload_statics_through_the_jacobian():
    p = payload_params()
    plant = HydraulicPlant.from_params(p, TILT)
    geometry = PlatformGeometry.from_params(p)
    depth = p['ship.rotation_centre_depth_m']
    g_e, g_r_e = base_pose_in_inertial(*TILT, depth)
    masses = np.array([p['plant.platform.upper_mass_kg'], 300.0] + [p['plant.platform.hdu_moving_mass_kg']] * 6)
    points = np.vstack([[0.0, 0.0, p['plant.platform.upper_com_height_m']], [0.05, -0.03, 0.3],
                        geometry.top_joints])
    com = masses @ points / masses.sum()

    def legs_and_potential(q):
        rot = rotation_matrix(*q[3:])
        lengths = leg_lengths(geometry, g_r_e.T @ (q[:3] - g_e), euler_from_matrix(g_r_e.T @ rot))
        return lengths, masses.sum() * G * (q[2] + (rot @ com)[2])

    home = np.array([0.0, 0.0, geometry.home_height_m, 0.0, 0.0, 0.0])
    jac, grad, h = np.empty((6, 6)), np.empty(6), 1e-6
    for j in range(6):
        dq = np.zeros(6)
        dq[j] = h
        (lp, vp), (lm, vm) = legs_and_potential(home + dq), legs_and_potential(home - dq)
        jac[:, j], grad[j] = (lp - lm) / (2 * h), (vp - vm) / (2 * h)
    expected = np.linalg.solve(jac.T, grad)         # virtual work: J^T F = grad V
    np.testing.assert_allclose(plant.leg_forces_n, expected, rtol=1e-6)
    assert np.ptp(expected) > 0.2 * expected.mean()       # off-centre: the legs carry it unequally
    # The payload's own inertia adds to the body's, about the same centre of mass.
    no_inertia = MassProperties.from_params(payload_params(**{'plant.platform.payload_inertia_kgm2': [0, 0, 0]}),
                                            geometry)
    np.testing.assert_allclose(plant.mass.inertia_kgm2 - no_inertia.inertia_kgm2, np.diag([8.0, 9.0, 12.0]),
                               atol=1e-12)
    # At rest it stays: no acceleration, and creep only by leakage over a second.
    dy = plant.derivative(0.0, plant.state, np.zeros(6), plant.base_coefficients)
    assert np.abs(dy[hp.VEL:hp.VEL + 3]).max() < 1e-9 and np.abs(dy[hp.OMEGA:hp.OMEGA + 3]).max() < 1e-9
    drive(plant, 0.0, 100, TILT)
    assert np.abs(plant.residual_motion()).max() < 1e-5


def test_a_payload_set_down_moving_with_the_plate_makes_it_sag_without_a_jump():
    p = payload_params(**{'plant.platform.payload_from_s': 0.5})
    plant, empty = (HydraulicPlant.from_params(q, (0.0, 0.0))
                    for q in (p, params(**{'plant.platform.payload_com_m': [0.05, -0.03, 0.3]})))
    poses = []
    for k in range(70):
        command = 0.5 * np.sin(2 * np.pi * k * 0.01 + np.arange(6))
        legs = plant.step(command, (0.0, 0.0))
        if k < 50:
            np.testing.assert_array_equal(legs, empty.step(command, (0.0, 0.0)))
        poses.append(plant.residual_motion())
    assert plant.mass.mass_kg == pytest.approx(empty.mass.mass_kg + 300.0)
    poses = np.array(poses)
    # The body's centre of mass moved to the loaded one with the same rigid motion: the pose runs on.
    steps = np.abs(np.diff(poses[:, :3], axis=0)).max(axis=1)
    assert steps[49] < 2 * steps[45:49].max() + 1e-7
    # The weight the legs' pressures held is now 4x: the plate sags before the chamber pressures catch up.
    assert poses[60, 2] - poses[49, 2] < -1e-5


def test_the_spread_is_reproducible_from_the_rig_seed_within_its_bounds_and_each_settable_alone():
    s = {'rig.flow_gain_spread': 0.1, 'rig.friction_spread': 0.2, 'rig.leakage_spread': 0.3, 'rig.late_legs': 2}
    one, again = (RigSpread.from_params(params(**s, **{'rig.seed': 3})) for _ in range(2))
    other = RigSpread.from_params(params(**s, **{'rig.seed': 4}))
    for name, bound in (('flow_gain', 0.1), ('friction', 0.2), ('leakage', 0.3)):
        np.testing.assert_array_equal(getattr(one, name), getattr(again, name))
        assert not np.array_equal(getattr(one, name), getattr(other, name))
        assert np.abs(getattr(one, name) - 1.0).max() <= bound and np.ptp(getattr(one, name)) > bound / 4
    np.testing.assert_array_equal(one.late, again.late)
    assert one.late.sum() == 2 and other.late.sum() == 2
    alone = RigSpread.from_params(params(**{'rig.flow_gain_spread': 0.1, 'rig.seed': 3}))
    np.testing.assert_array_equal(alone.flow_gain, one.flow_gain)
    assert (alone.friction == 1.0).all() and (alone.leakage == 1.0).all() and not alone.late.any()
    # The plant's per-leg rows are the nominal values times the factors.
    plant = HydraulicPlant.from_params(params(**s, **{'rig.seed': 3}), (0.0, 0.0))
    p = params()
    np.testing.assert_allclose(plant._legp[0], flow_coefficient(p) * one.flow_gain, rtol=1e-15)
    np.testing.assert_allclose(plant._legp[5], p['plant.hydraulic.coulomb_friction_n'] * one.friction, rtol=1e-15)
    np.testing.assert_allclose(plant._legp[2], p['plant.hydraulic.internal_leakage_m3_s_pa'] * one.leakage,
                               rtol=1e-15)


def test_a_late_leg_answers_exactly_one_sample_later():
    p = params(**{'rig.late_legs': 1, 'rig.seed': 5})
    plant = HydraulicPlant.from_params(p, (0.0, 0.0))
    late = int(np.flatnonzero(plant.spread.late)[0])
    spools = []
    for k in range(20):
        plant.step(np.full(6, 2.0 if k == 0 else 0.0), (0.0, 0.0))      # an impulse at sample 0
        spools.append(plant.spool_positions)
    spools = np.array(spools)
    on_time = [i for i in range(6) if i != late]
    # The spool equation does not depend on the hydraulics: its response shifts by one sample exactly.
    assert np.abs(spools[:6]).max() == 0.0 and np.abs(spools[6, on_time]).min() > 1e-3 and spools[6, late] == 0.0
    np.testing.assert_allclose(spools[1:, late], spools[:-1, on_time[0]], atol=1e-12)


@pytest.mark.parametrize('model', ['hydraulic', 'linear'])
def test_leg_sensor_reports_multiples_of_its_resolution_and_its_seeded_noise(model):
    res = 1.0e-5
    plant = make_plant(params(**{'plant.model': model, 'plant.leg_sensor.resolution_m': res}), (0.0, 0.0))
    for k in range(20):
        legs = plant.step(np.full(6, 0.3 * math.sin(0.3 * k)), (0.0, 0.0))
        np.testing.assert_allclose(legs / res, np.round(legs / res), rtol=0, atol=1e-6)
        np.testing.assert_array_equal(legs, plant.lengths_m)
        assert np.abs(legs - plant.true_lengths_m).max() <= res / 2 + 1e-12
    assert not np.array_equal(plant.lengths_m, plant.true_lengths_m)
    noisy = {'plant.model': model, 'plant.leg_sensor.noise_m': 1e-5, 'rig.seed': 2}
    errors = []
    for _ in range(2):
        plant = make_plant(params(**noisy), (0.0, 0.0))
        errors.append(np.array([plant.step(np.zeros(6), (0.0, 0.0)) - plant.true_lengths_m for _ in range(200)]))
    np.testing.assert_array_equal(errors[0], errors[1])
    assert np.std(errors[0]) == pytest.approx(1e-5, rel=0.1)


def test_a_payload_inertia_no_rigid_body_has_is_refused():
    with pytest.raises(ParameterError, match='payload_inertia_kgm2'):
        params(**{'plant.platform.payload_inertia_kgm2': [1.0, 1.0, 3.0]})
