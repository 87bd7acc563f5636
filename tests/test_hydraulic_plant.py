"""The hydraulic plant against independent facts: statics, energy, flow laws, limits, integrator, frames."""
import math
import subprocess
import sys

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from mpmpc_common.geometry import PlatformGeometry
from mpmpc_common.kinematics import (
    base_pose_in_inertial,
    euler_from_matrix,
    leg_lengths,
    residual_motion,
    rotation_matrix,
    stabilizing_leg_lengths,
)
from mpmpc_common.parameters import load_parameters
from mpmpc_plant import hydraulic_plant as hp
from mpmpc_plant.command_guard import CommandGuard
from mpmpc_plant.hydraulic_plant import HydraulicPlant
from mpmpc_plant.plants import LinearPlant, make_plant

G = 9.80665
TILT = (0.03, -0.02)


def hydraulic_params(**overrides):
    values = {'plant.model': 'hydraulic'}
    values.update({(k if k.startswith('plant.') else 'plant.hydraulic.' + k): v for k, v in overrides.items()})
    return load_parameters(overrides=values)


def areas(params):
    a1 = math.pi / 4 * params['plant.hydraulic.bore_diameter_m'] ** 2
    return a1, a1 - math.pi / 4 * params['plant.hydraulic.rod_diameter_m'] ** 2


def moving_mass(params):
    """TABLE 5's upper platform, the payload and six rod masses [kg]."""
    return (params['plant.platform.upper_mass_kg'] + params['plant.platform.payload_mass_kg']
            + 6 * params['plant.platform.hdu_moving_mass_kg'])


def test_make_plant_builds_the_hydraulic_plant_at_the_stabilised_pose():
    params = hydraulic_params()
    guarded = make_plant(params, TILT)
    plant = guarded.plant
    assert isinstance(plant, HydraulicPlant) and isinstance(guarded.guard, CommandGuard)
    assert isinstance(make_plant(load_parameters(overrides={'plant.model': 'linear'}), TILT).plant, LinearPlant)
    geometry = PlatformGeometry.from_params(params)
    depth = params['ship.rotation_centre_depth_m']
    np.testing.assert_allclose(plant.lengths_m, stabilizing_leg_lengths(geometry, *TILT, depth), atol=1e-12)
    np.testing.assert_allclose(plant.residual_motion(), 0.0, atol=1e-12)
    assert plant.pressures_pa.shape == (6, 2) and plant.leg_velocities_mps.shape == (6,)


def test_static_leg_forces_equal_the_jacobian_transpose_of_gravity():
    params = hydraulic_params()
    plant = HydraulicPlant.from_params(params, TILT)
    geometry = PlatformGeometry.from_params(params)
    depth = params['ship.rotation_centre_depth_m']
    g_e, g_r_e = base_pose_in_inertial(*TILT, depth)
    mass = moving_mass(params)
    # Centre of mass in {p}: the plate, the payload and the rods at the upper joints (z = 0, centred).
    com_z = (params['plant.platform.upper_mass_kg'] * params['plant.platform.upper_com_height_m']
             + params['plant.platform.payload_mass_kg'] * params['plant.platform.payload_com_m'][2]) / mass

    def legs_and_potential(q):
        """Leg lengths and potential energy for the pose q of {p} in {g} (the base tilted)."""
        rot = rotation_matrix(*q[3:])
        e_p = g_r_e.T @ (q[:3] - g_e)
        lengths = leg_lengths(geometry, e_p, euler_from_matrix(g_r_e.T @ rot))
        return lengths, mass * G * (q[2] + (rot @ [0.0, 0.0, com_z])[2])

    home = np.array([0.0, 0.0, geometry.home_height_m, 0.0, 0.0, 0.0])
    jac, grad = np.empty((6, 6)), np.empty(6)
    h = 1e-6
    for j in range(6):
        dq = np.zeros(6)
        dq[j] = h
        (lp, vp), (lm, vm) = legs_and_potential(home + dq), legs_and_potential(home - dq)
        jac[:, j] = (lp - lm) / (2 * h)
        grad[j] = (vp - vm) / (2 * h)
    # Virtual work: F . dl = dV, so J^T F = grad V.
    expected = np.linalg.solve(jac.T, grad)
    np.testing.assert_allclose(plant.leg_forces_n, expected, rtol=1e-6)
    a1, a2 = areas(params)
    p = plant.pressures_pa
    np.testing.assert_allclose(p[:, 0] * a1 - p[:, 1] * a2, expected, rtol=1e-6)
    # At rest: no acceleration, and it stays put (to external-leakage creep) for a second.
    dy = plant.derivative(0.0, plant.state, np.zeros(6), plant.base_coefficients)
    assert np.abs(dy[hp.VEL:hp.VEL + 3]).max() < 1e-9 and np.abs(dy[hp.OMEGA:hp.OMEGA + 3]).max() < 1e-9
    for _ in range(100):
        plant.step(np.zeros(6), TILT)
    assert np.abs(plant.residual_motion()).max() < 1e-5


def energy(plant, params):
    """Kinetic plus potential energy of the moving body [J]."""
    y = plant.state
    w = y[hp.OMEGA:hp.OMEGA + 3]
    return (0.5 * moving_mass(params) * y[hp.VEL:hp.VEL + 3] @ y[hp.VEL:hp.VEL + 3]
            + 0.5 * w @ plant.mass.inertia_kgm2 @ w + moving_mass(params) * G * y[hp.POS + 2])


def energy_balance(tolerance):
    """Largest |work of the leg forces - change of energy| over 0.6 s of valve sines, relative to the work."""
    params = hydraulic_params(viscous_friction_n_s_m=0.0, coulomb_friction_n=0.0, internal_leakage_m3_s_pa=0.0,
                              external_leakage_m3_s_pa=0.0, dead_time_s=0.0, tolerance=tolerance)
    plant = HydraulicPlant.from_params(params, (0.0, 0.0))
    e0 = energy(plant, params)
    work, gained = [], []
    for k in range(60):
        plant.step(3.0 * np.sin(2 * np.pi * 2.0 * k * 0.01 + np.arange(6)), (0.0, 0.0))
        work.append(plant.state[hp.WORK])
        gained.append(energy(plant, params) - e0)
    work = np.array(work)
    assert np.abs(work).max() > 1.0 and plant.end_stop_samples.sum() == 0
    return np.abs(work - np.array(gained)).max() / np.abs(work).max()


def test_work_of_the_leg_forces_equals_the_change_of_energy():
    # The balance is exact in the continuum; the integrator's share shrinks with its tolerance (2.5e-8
    # of the energy exchanged at the default 1e-6, 1.5e-10 at 1e-8).
    default = energy_balance(load_parameters()['plant.hydraulic.tolerance'])
    assert default <= 1e-7
    assert energy_balance(1e-8) <= default / 30


def test_pressures_stay_between_vapour_and_relief_under_valve_bangs_and_stop_impacts():
    params = hydraulic_params()
    plant = HydraulicPlant.from_params(params, TILT)
    a1, _ = areas(params)
    pv, prel = params['plant.hydraulic.vapour_pressure_pa'], params['plant.hydraulic.relief_pressure_pa']
    low, high, v_max = np.inf, -np.inf, 0.0
    for k in range(400):
        sign = 1.0 if (k // 40) % 2 == 0 else -1.0
        plant.step(sign * 10.0 * np.array([1, -1, 1, -1, 1, -1]), TILT)
        p = plant.pressures_pa
        assert np.isfinite(plant.state).all()
        low, high = min(low, p.min()), max(high, p.max())
        v_max = max(v_max, np.abs(plant.leg_velocities_mps).max())
    assert plant.end_stop_samples.min() > 0 and plant.cavitation_samples.sum() > 0
    # Above cracking the relief passes what enters the chamber: the piston's displacement and at most
    # the fully open valve's flow at supply-to-tank drop.
    rated = params['plant.hydraulic.valve_rated_flow_m3_s'] / math.sqrt(params['plant.hydraulic.valve_rated_drop_pa'])
    inflow = a1 * v_max + rated * math.sqrt(params['plant.hydraulic.supply_pressure_pa'])
    assert pv <= low and high <= prel + inflow / params['plant.hydraulic.relief_conductance_m3_s_pa']


def test_end_stops_hold_a_leg_driven_into_them():
    params = hydraulic_params()
    plant = HydraulicPlant.from_params(params, (0.0, 0.0))
    geometry = PlatformGeometry.from_params(params)
    a1, _ = areas(params)
    k_stop = params['plant.hydraulic.end_stop_stiffness_n_m']
    # The largest force a cylinder can press into its stop: full bore pressure at relief, plus the
    # weight of the whole moving body; the impact adds v sqrt(m / k) for the whole mass at full speed.
    force = params['plant.hydraulic.relief_pressure_pa'] * a1 + moving_mass(params) * G
    v_full = 1.2 * 10.0 * 79.216 / 0.98 / 1000.0
    deflection = force / k_stop + v_full * math.sqrt(moving_mass(params) / k_stop)
    lo, hi = np.inf, -np.inf
    for command in (10.0, -10.0):
        for _ in range(200):
            legs = plant.step(np.full(6, command), (0.0, 0.0))
            lo, hi = min(lo, legs.min()), max(hi, legs.max())
        end = geometry.leg_max_m if command > 0 else geometry.leg_min_m
        np.testing.assert_allclose(legs, end, atol=deflection)
        assert np.abs(plant.leg_velocities_mps).max() < 1e-6
    assert geometry.leg_min_m - deflection <= lo and hi <= geometry.leg_max_m + deflection
    assert geometry.leg_min_m - 5e-4 <= lo and hi <= geometry.leg_max_m + 5e-4      # sub-mm in fact
    assert plant.end_stop_samples.min() > 300
    # A stalled leg's chamber is the stiffest mode (~9100 1/s, 10x the oil columns): met by shorter steps.
    # Only the impacts, where the stop's damper force jumps from 0 to c v, are a discontinuity no step
    # resolves: each is taken at the shortest step, once (the six legs hit each end together).
    assert plant.step_counts[hp.STEPS_FORCED] <= 2


def steady_heave_speed(params, command):
    plant = HydraulicPlant.from_params(params, (0.0, 0.0))
    for _ in range(30):
        plant.step(np.full(6, command), (0.0, 0.0))
    return plant.leg_velocities_mps, plant.lengths_m


def test_extension_and_retraction_speeds_follow_the_orifice_law_with_both_areas():
    params = hydraulic_params(viscous_friction_n_s_m=0.0, coulomb_friction_n=0.0, internal_leakage_m3_s_pa=0.0,
                              external_leakage_m3_s_pa=0.0, dead_time_s=0.0)
    geometry = PlatformGeometry.from_params(params)
    a1, a2 = areas(params)
    ps, pt = params['plant.hydraulic.supply_pressure_pa'], params['plant.hydraulic.tank_pressure_pa']
    k = params['plant.hydraulic.valve_rated_flow_m3_s'] / math.sqrt(params['plant.hydraulic.valve_rated_drop_pa'])
    opening = 0.2
    horizontal = math.sqrt(geometry.home_leg_length_m ** 2 - geometry.home_height_m ** 2)
    speeds = {}
    for direction in (1.0, -1.0):
        v, legs = steady_heave_speed(params, direction * opening * 10.0)
        assert np.ptp(v) < 1e-9 * abs(v).max()
        # Pure heave: each leg carries m g / 6 along the vertical share h / l of its length.
        load = moving_mass(params) * G * legs[0] / (6 * math.sqrt(legs[0] ** 2 - horizontal ** 2))
        # Steady: q_in = K x sqrt(dp_in), q_out = K x sqrt(dp_out), p1 A1 - p2 A2 = load.
        if direction > 0:
            expected = k * opening * math.sqrt((ps * a1 - pt * a2 - load) / (a1 ** 3 + a2 ** 3))
        else:
            expected = -k * opening * math.sqrt((ps * a2 - pt * a1 + load) / (a1 ** 3 + a2 ** 3))
        assert v[0] == pytest.approx(expected, rel=2e-3)
        speeds[direction] = v[0]
    expected_ratio = math.sqrt((ps * a1 - pt * a2 - load) / (ps * a2 - pt * a1 + load))
    assert -speeds[1.0] / speeds[-1.0] == pytest.approx(expected_ratio, rel=4e-3)
    assert -speeds[1.0] / speeds[-1.0] > 1.1


@pytest.mark.parametrize('leaky', [True, False])
def test_loaded_legs_at_zero_input_creep_only_by_leakage(leaky):
    overrides = {} if leaky else {'internal_leakage_m3_s_pa': 0.0, 'external_leakage_m3_s_pa': 0.0}
    params = hydraulic_params(**overrides)
    plant = HydraulicPlant.from_params(params, TILT)
    a1, a2 = areas(params)
    ci, ce = params['plant.hydraulic.internal_leakage_m3_s_pa'], params['plant.hydraulic.external_leakage_m3_s_pa']
    pt = params['plant.hydraulic.tank_pressure_pa']
    for _ in range(200):
        plant.step(np.zeros(6), TILT)
        p = plant.pressures_pa
        lost = ci * np.abs(p[:, 0] - p[:, 1]) + ce * (p - pt).sum(axis=1)
        assert np.all(np.abs(plant.leg_velocities_mps) <= lost / min(a1, a2) + 1e-12)
    if leaky:
        assert np.abs(plant.leg_velocities_mps).max() > 1e-7
    else:
        assert np.abs(plant.leg_velocities_mps).max() < 1e-11


@pytest.mark.slow
def test_integrator_agrees_with_radau_over_a_dynamic_manoeuvre():
    params = hydraulic_params(dead_time_s=0.0)
    plant = HydraulicPlant.from_params(params, TILT)
    reference = plant.state
    steps = 30
    for k in range(steps):
        command = 4.0 * np.sin(2 * np.pi * 3.0 * k * 0.01 + np.arange(6))
        attitude = (TILT[0] + 0.05 * math.sin(0.8 * k * 0.01), TILT[1] + 0.03 * math.sin(0.6 * k * 0.01 + 1.0))
        plant.step(command, attitude)
        coef = plant.base_coefficients
        sol = solve_ivp(lambda t, y: plant.derivative(t, y, command, coef), (0.0, 0.01), reference,
                        method='Radau', rtol=1e-10, atol=np.r_[np.full(13, 1e-13), np.full(12, 1e-12),
                                                               np.full(12, 1e-4), 1e-9, 1e-4, 1e-15])
        assert sol.success
        reference = sol.y[:, -1]
    y = plant.state
    # Each spool reversal through the critical centre is a kink of the flow law (dq/dx_v jumps from the
    # P-A/B-T to the P-B/A-T edges); the error control shortens the steps there (~30 a sample on this
    # manoeuvre), so its 18 reversals leave 21 nm, 0.1 um/s and 14 Pa at the default tolerance (fixed RK4
    # steps of 0.25 ms left 5 um and 20 kPa).
    np.testing.assert_allclose(y[hp.POS:hp.POS + 3], reference[hp.POS:hp.POS + 3], atol=1e-7)
    np.testing.assert_allclose(y[hp.VEL:hp.VEL + 3], reference[hp.VEL:hp.VEL + 3], atol=5e-7)
    np.testing.assert_allclose(y[hp.OMEGA:hp.OMEGA + 3], reference[hp.OMEGA:hp.OMEGA + 3], atol=1.5e-6)
    np.testing.assert_allclose(y[hp.SPOOL:hp.PSI_A], reference[hp.SPOOL:hp.PSI_A], atol=5e-8)
    np.testing.assert_allclose(y[hp.PSI_A:hp.WORK], reference[hp.PSI_A:hp.WORK], atol=50.0)
    assert np.ptp(reference[hp.PSI_A:hp.PSI_B]) > 1e5
    assert plant.step_counts[hp.STEPS_FORCED] == 0


_NOT_FINITE_STATE = """
import numpy as np
from mpmpc_common.parameters import load_parameters
from mpmpc_plant import hydraulic_plant as hp
plant = hp.HydraulicPlant.from_params(load_parameters(), (0.0, 0.0))
plant._y[hp.PSI_A] = np.nan                       # fault injection: no public input makes it
for _ in range(3):
    legs = plant.step(np.zeros(6), (0.0, 0.0))
assert not np.isfinite(legs).any(), legs
assert plant.step_counts[hp.STEPS_FORCED] == 3, plant.step_counts   # one step a sample, then it ends
print('returned')
"""


@pytest.mark.slow
def test_a_state_that_is_not_finite_ends_each_sample_at_once():
    # In a process of its own: a hang in the compiled loop could not be interrupted here.
    done = subprocess.run([sys.executable, '-c', _NOT_FINITE_STATE], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0 and done.stdout.strip() == 'returned', done.stderr
    plant = HydraulicPlant.from_params(hydraulic_params(), (0.0, 0.0))
    with pytest.raises(ValueError, match='ship attitude must be finite'):
        plant.step(np.zeros(6), (math.nan, 0.0))


def test_an_input_that_is_not_finite_is_refused_and_changes_nothing():
    # Refused before the sample starts: the state, the dead-time line and the base history stay as they
    # were, so the plant then runs on exactly as a twin that never got the input.
    plant, twin = (HydraulicPlant.from_params(hydraulic_params(), (0.01, -0.02)) for _ in range(2))
    command = np.array([0.5, -0.3, 0.2, 0.0, 0.1, -0.4])
    for p in (plant, twin):
        p.step(command, (0.011, -0.019))
    for leg in range(6):
        for bad in (math.nan, math.inf, -math.inf):
            with pytest.raises(ValueError, match='valve input must be 6 finite numbers'):
                plant.step(np.where(np.arange(6) == leg, bad, command), (0.012, -0.018))
    with pytest.raises(ValueError, match='ship attitude must be finite'):
        plant.step(command, (0.012, math.inf))
    for k in range(5):
        np.testing.assert_array_equal(plant.step(command, (0.012 + k * 1e-3, -0.018)),
                                      twin.step(command, (0.012 + k * 1e-3, -0.018)))
    np.testing.assert_array_equal(plant.state, twin.state)


def test_stiff_plant_tracking_its_legs_sits_where_the_kinematics_puts_it():
    # Oil 10x stiffer (the integrator shortens its steps ~3x by itself): the frames and conventions of the
    # dynamic model, its base motion and the project's kinematics must agree, and the legs must hold the
    # platform still.
    params = hydraulic_params(bulk_modulus_pa=1.2e10, dead_time_s=0.0)
    geometry = PlatformGeometry.from_params(params)
    depth = params['ship.rotation_centre_depth_m']
    attitude = lambda k: (0.05 * math.sin(0.9 * k * 0.01), 0.03 * math.sin(0.6 * k * 0.01 + 0.5))  # noqa: E731
    plant = HydraulicPlant.from_params(params, attitude(0))
    per_input = 79.216 / 0.98 / 1000.0            # eq. 10 velocity gain [m/s per input unit]
    for k in range(60):
        target, ahead = (stabilizing_leg_lengths(geometry, *attitude(k + j), depth) for j in (1, 2))
        command = np.clip((ahead - target) / 0.01 / per_input + (target - plant.lengths_m) / (0.03 * per_input),
                          -10, 10)
        plant.step(command, attitude(k))
        roll, pitch = plant.base_attitude
        # The extrapolated base is the true attitude at k + 1 to the quadratic's error theta''' T^3
        # (<= 0.05 rad 0.9^3 rad/s^3 1e-6 s^3), once the history holds three samples.
        if k >= 2:
            assert abs(roll - attitude(k + 1)[0]) < 4e-8 and abs(pitch - attitude(k + 1)[1]) < 4e-8
        np.testing.assert_allclose(plant.residual_motion(),
                                   residual_motion(geometry, plant.lengths_m, roll, pitch, depth), atol=1e-9)
    # Tracked legs hold the platform to a fraction of the 0.05 rad the ship rolls.
    assert np.abs(plant.residual_motion()).max() < 5e-3


@pytest.mark.parametrize('model', ['hydraulic', 'linear'])
def test_a_valve_step_moves_no_leg_before_sample_seven(model):
    params = hydraulic_params(**{'plant.model': model})
    plant = make_plant(params, (0.0, 0.0))
    legs0 = plant.lengths_m
    moved = []
    for _ in range(8):
        moved.append(np.abs(plant.step(np.full(6, 5.0), (0.0, 0.0)) - legs0).max())
    assert max(moved[:6]) < 1e-7                    # samples 1..6: leakage creep at most
    assert moved[6] > 1e-6                          # sample 7 moves


def test_small_signal_response_matches_eq10():
    """A sine on one leg near mid-stroke: gain and phase of the velocity as eq. 10 behind the dead time."""
    params = hydraulic_params()
    amp, period = 0.5, 0.01
    for freq in (1.0, 5.0, 10.0, 15.0):
        plant = HydraulicPlant.from_params(params, (0.0, 0.0))
        n = 300 + int(2.0 / period)
        velocity = np.empty(n)
        for k in range(n):
            u = np.zeros(6)
            u[0] = amp * math.sin(2 * math.pi * freq * k * period)
            plant.step(u, (0.0, 0.0))
            velocity[k] = plant.leg_velocities_mps[0] * 1000.0
        t = (np.arange(300, n) + 1) * period     # velocity after step k is at t_{k+1}
        basis = np.column_stack([np.sin(2 * np.pi * freq * t), np.cos(2 * np.pi * freq * t), np.ones(t.size)])
        a, b, _ = np.linalg.lstsq(basis, velocity[300:], rcond=None)[0]
        measured = (a + 1j * b) / amp
        s = 2j * math.pi * freq
        # eq. 10 (mm per input unit) times s, behind the 60 ms dead time and the half-sample lag of the hold.
        expected = 79.216 * s / (1.21e-4 * s ** 3 + 9.1e-3 * s ** 2 + 0.98 * s + 0.01) * np.exp(-s * 0.065)
        assert abs(measured) == pytest.approx(abs(expected), rel=0.05)
        assert abs(np.angle(measured / expected)) < math.radians(5.0)
