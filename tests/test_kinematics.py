"""Platform geometry and Stewart kinematics against hand geometry, scipy and invariants."""
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from mpmpc_common.geometry import PlatformGeometry
from mpmpc_common.kinematics import (
    base_pose_in_inertial,
    euler_from_matrix,
    forward_kinematics,
    leg_lengths,
    residual_motion,
    rotation_matrix,
    stabilizing_form,
    stabilizing_leg_lengths,
)
from mpmpc_common.kinematics_kernel import _lu_solve, stabilizing_legs
from mpmpc_common.parameters import load_parameters

R_A, L_A, R_B, L_B, L0 = 0.600, 0.075, 0.500, 0.055, 0.905   # paper TABLE 5 [m]
DEPTH = 0.4


@pytest.fixture(scope='module')
def geom() -> PlatformGeometry:
    return PlatformGeometry.from_table(R_A, L_A, R_B, L_B, L0, 0.805, 1.005)


def random_poses(geom, rng, n, dp=0.05, da=math.radians(8.0)):
    pos = rng.uniform(-dp, dp, (n, 3)) + [0.0, 0.0, geom.home_height_m]
    return np.concatenate([pos, rng.uniform(-da, da, (n, 3))], axis=1)


def reference_leg_lengths(geom, pose):
    """Eq. 6 leg by leg, with scipy's extrinsic 'xyz' (= Rz Ry Rx) rotation."""
    R = Rotation.from_euler('xyz', pose[3:]).as_matrix()
    return np.array([np.linalg.norm(R @ geom.top_joints[i] + pose[:3] - geom.base_joints[i]) for i in range(6)])


def reference_stabilizing_legs(geom, roll, pitch, d):
    """Eq. 4-6 written out: {e} carried about a centre d below it, {p} held at (0, 0, h0), level."""
    g_R_e = Rotation.from_euler('xyz', [roll, pitch, 0.0]).as_matrix()
    g_e = g_R_e @ [0.0, 0.0, d] - [0.0, 0.0, d]
    e_R_p = g_R_e.T
    e_p = g_R_e.T @ (np.array([0.0, 0.0, geom.home_height_m]) - g_e)
    return np.array([np.linalg.norm(e_R_p @ geom.top_joints[i] + e_p - geom.base_joints[i]) for i in range(6)])


def azimuth_deg(points):
    return np.degrees(np.arctan2(points[:, 1], points[:, 0])) % 360.0


# --- geometry ---------------------------------------------------------------------------------------------

def test_joint_layout_matches_table5(geom):
    a, b = geom.base_joints, geom.top_joints
    assert np.allclose(np.hypot(a[:, 0], a[:, 1]), R_A) and np.allclose(a[:, 2], 0.0)
    assert np.allclose(np.hypot(b[:, 0], b[:, 1]), R_B) and np.allclose(b[:, 2], 0.0)
    # Short sides are the chords inside each pair: base pairs around 0/120/240 deg, top around 60/180/300.
    for joints, pairs, side, centres in ((a, ((5, 0), (1, 2), (3, 4)), L_A, (0.0, 120.0, 240.0)),
                                         (b, ((0, 1), (2, 3), (4, 5)), L_B, (60.0, 180.0, 300.0))):
        for (i, j), centre in zip(pairs, centres):
            assert np.linalg.norm(joints[i] - joints[j]) == pytest.approx(side, abs=1e-12)
            mid = (joints[i] + joints[j])[:2]
            direction = [math.cos(math.radians(centre)), math.sin(math.radians(centre))]
            assert np.allclose(mid / np.linalg.norm(mid), direction, atol=1e-12)
    # Legs are numbered counter-clockwise from the base joint just anticlockwise of azimuth 0.
    az = azimuth_deg(a)
    assert 0.0 < az[0] < 10.0 and np.all(np.diff(az) > 0.0)


def test_each_leg_goes_to_the_nearest_top_joint(geom):
    # In plan view, leg i's top joint is the top joint closest to base joint i, and each is used once.
    dist = np.linalg.norm(geom.base_joints[:, None, :2] - geom.top_joints[None, :, :2], axis=2)
    assert np.array_equal(np.argmin(dist, axis=1), np.arange(6))


def test_home_height_closed_form_and_home_legs(geom):
    da, db = math.asin(L_A / 2 / R_A), math.asin(L_B / 2 / R_B)
    # Law of cosines between base joint at +da and top joint at 60 deg - db.
    horizontal_sq = R_A ** 2 + R_B ** 2 - 2 * R_A * R_B * math.cos(math.radians(60.0) - da - db)
    assert geom.home_height_m == pytest.approx(math.sqrt(L0 ** 2 - horizontal_sq), abs=1e-12)
    home = leg_lengths(geom, [0.0, 0.0, geom.home_height_m], [0.0, 0.0, 0.0])
    assert np.allclose(home, 0.905, atol=1e-12)


def test_from_params_uses_table5():
    geom = PlatformGeometry.from_params(load_parameters())
    ref = PlatformGeometry.from_table(R_A, L_A, R_B, L_B, L0, 0.805, 1.005)
    assert np.allclose(geom.base_joints, ref.base_joints) and np.allclose(geom.top_joints, ref.top_joints)
    assert (geom.home_leg_length_m, geom.leg_min_m, geom.leg_max_m) == (0.905, 0.805, 1.005)


@pytest.mark.parametrize('args', [
    (0.6, 1.3, 0.5, 0.055, 0.905, 0.8, 1.0),    # short side longer than the diameter
    (0.6, 0.075, 0.5, 0.055, 0.905, 0.95, 1.0),  # home outside the stroke
    (0.6, 0.075, 0.5, 0.055, 0.4, 0.3, 0.5),    # legs too short to reach the top platform
])
def test_from_table_rejects_impossible_layouts(args):
    with pytest.raises(ValueError):
        PlatformGeometry.from_table(*args)


# --- rotations --------------------------------------------------------------------------------------------

def test_rotation_matrix_is_rz_ry_rx():
    rng = np.random.default_rng(1)
    rpy = rng.uniform([-np.pi, -np.pi / 2, -np.pi], [np.pi, np.pi / 2, np.pi], (500, 3))
    assert np.allclose(rotation_matrix(*rpy.T), Rotation.from_euler('xyz', rpy).as_matrix(), atol=1e-14)
    # Broadcasting: scalar yaw against arrays.
    assert rotation_matrix(rpy[:7, 0], rpy[:7, 1], 0.3).shape == (7, 3, 3)
    assert np.allclose(rotation_matrix(0.1, 0.0, 0.0), [[1, 0, 0], [0, math.cos(0.1), -math.sin(0.1)],
                                                        [0, math.sin(0.1), math.cos(0.1)]])


def test_euler_from_matrix_inverts_rotation_matrix():
    rng = np.random.default_rng(2)
    rpy = rng.uniform([-3.1, -1.5, -3.1], [3.1, 1.5, 3.1], (1000, 3))
    assert np.allclose(euler_from_matrix(rotation_matrix(*rpy.T)), rpy, atol=1e-12)
    assert np.allclose(euler_from_matrix(Rotation.from_euler('xyz', rpy).as_matrix()), rpy, atol=1e-12)


# --- inverse kinematics -----------------------------------------------------------------------------------

def test_leg_lengths_match_scipy_per_leg_loop(geom):
    rng = np.random.default_rng(3)
    poses = random_poses(geom, rng, 200)
    ours = leg_lengths(geom, poses[:, :3], poses[:, 3:])
    ref = np.array([reference_leg_lengths(geom, p) for p in poses])
    assert ours.shape == (200, 6)
    assert np.abs(ours - ref).max() < 1e-13


def test_pure_heave_and_roll_against_hand_geometry(geom):
    a, b, h0 = geom.base_joints, geom.top_joints, geom.home_height_m
    horizontal_sq = np.sum((b[:, :2] - a[:, :2]) ** 2, axis=1)
    for dz in (-0.05, 0.02, 0.08):
        expected = np.sqrt(horizontal_sq + (h0 + dz) ** 2)
        assert np.allclose(leg_lengths(geom, [0.0, 0.0, h0 + dz], [0.0, 0.0, 0.0]), expected, atol=1e-14)
    phi = math.radians(6.0)
    # Roll about x: a top joint (bx, by, 0) goes to (bx, by cos phi, by sin phi).
    expected = np.sqrt((b[:, 0] - a[:, 0]) ** 2 + (b[:, 1] * math.cos(phi) - a[:, 1]) ** 2
                       + (h0 + b[:, 1] * math.sin(phi)) ** 2)
    assert np.allclose(leg_lengths(geom, [0.0, 0.0, h0], [phi, 0.0, 0.0]), expected, atol=1e-14)
    # Positive roll lifts the port side (+y): legs whose top joint is at +y get longer.
    longer = leg_lengths(geom, [0.0, 0.0, h0], [phi, 0.0, 0.0]) > L0
    assert np.array_equal(longer, b[:, 1] > 0.0)


# --- forward kinematics -----------------------------------------------------------------------------------

def test_forward_kinematics_inverts_inverse_kinematics(geom):
    rng = np.random.default_rng(4)
    poses = random_poses(geom, rng, 300)
    lengths = leg_lengths(geom, poses[:, :3], poses[:, 3:])
    assert np.abs(forward_kinematics(geom, lengths) - poses).max() < 1e-9
    for pose, legs in zip(poses[:5], lengths[:5]):   # one pose at a time, default and warm guesses
        assert np.abs(forward_kinematics(geom, legs) - pose).max() < 1e-9
        assert np.abs(forward_kinematics(geom, legs, initial_pose=pose + 1e-4) - pose).max() < 1e-9


@pytest.mark.parametrize('tol', [1e-4, 1e-6, 1e-9, 1e-12])
def test_forward_kinematics_meets_its_leg_length_tolerance(geom, tol):
    # Single poses may stop on a Taylor bound instead of a final evaluation; the bound must hold.
    rng = np.random.default_rng(10)
    poses = random_poses(geom, rng, 40)
    lengths = leg_lengths(geom, poses[:, :3], poses[:, 3:])
    starts = poses + rng.normal(0.0, 1.0, (40, 1)) * rng.uniform(-0.01, 0.01, (40, 6))
    for legs, start in zip(lengths, starts):
        pose = forward_kinematics(geom, legs, initial_pose=start, tol=tol)
        assert np.abs(leg_lengths(geom, pose[:3], pose[3:]) - legs).max() <= tol + 1e-15
    batch = forward_kinematics(geom, lengths, initial_pose=starts, tol=tol)
    assert np.abs(leg_lengths(geom, batch[:, :3], batch[:, 3:]) - lengths).max() <= tol + 1e-15


def test_forward_kinematics_keeps_batch_shape(geom):
    rng = np.random.default_rng(5)
    poses = random_poses(geom, rng, 6).reshape(2, 3, 6)
    lengths = leg_lengths(geom, poses[..., :3], poses[..., 3:])
    assert np.allclose(forward_kinematics(geom, lengths), poses, atol=1e-9)


def test_empty_batches_give_empty_results(geom):
    assert forward_kinematics(geom, np.empty((0, 6))).shape == (0, 6)
    assert residual_motion(geom, np.empty((0, 6)), np.empty(0), np.empty(0), DEPTH).shape == (0, 6)


def test_forward_kinematics_pure_heave(geom):
    a, b = geom.base_joints, geom.top_joints
    horizontal_sq = np.sum((b[0, :2] - a[0, :2]) ** 2)
    pose = forward_kinematics(geom, np.full(6, 0.95))
    assert np.allclose(pose, [0, 0, math.sqrt(0.95 ** 2 - horizontal_sq), 0, 0, 0], atol=1e-12)


@pytest.mark.parametrize('bad', [np.nan, np.inf, -np.inf, -0.9, 0.0])
def test_forward_kinematics_rejects_non_finite_or_non_positive_lengths(geom, bad):
    lengths = np.full((3, 6), L0)
    lengths[1, 4] = bad
    with pytest.raises(ValueError):
        forward_kinematics(geom, lengths)
    with pytest.raises(ValueError):
        residual_motion(geom, lengths, 0.0, 0.0, DEPTH)
    with pytest.raises(ValueError, match='finite and positive'):      # one pose: the compiled kernel
        residual_motion(geom, lengths[1], 0.0, 0.0, DEPTH)
    with pytest.raises(ValueError, match='finite and positive'):
        forward_kinematics(geom, lengths[1])


def test_forward_kinematics_rejects_unreachable_lengths(geom):
    # |l1 - l2| may not exceed |a1 - a2| + |b1 - b2| (about 1.04 m): these lengths have no pose.
    with pytest.raises(ValueError):
        forward_kinematics(geom, [0.9, 2.5, 0.9, 2.5, 0.9, 2.5])
    with pytest.raises(ValueError):
        residual_motion(geom, np.array([0.9, 2.5, 0.9, 2.5, 0.9, 2.5]), 0.01, 0.0, DEPTH)


def test_forward_kinematics_reports_no_convergence_and_mirror_assembly(geom):
    legs = leg_lengths(geom, [0.03, 0.0, geom.home_height_m], [0.1, 0.0, 0.0])
    with pytest.raises(ValueError, match='converge'):
        forward_kinematics(geom, legs, max_iter=1)
    # Started below the base, Newton finds the mirror image: a real root, but not this machine.
    with pytest.raises(ValueError, match='below the base'):
        forward_kinematics(geom, legs, initial_pose=[0.0, 0.0, -geom.home_height_m, 0.0, 0.0, 0.0])
    below = np.array([0.0, 0.0, -2.0 * geom.home_height_m, 0.0, 0.0, 0.0])     # a residual: {p} at -h0
    with pytest.raises(ValueError, match='below the base'):
        residual_motion(geom, legs, 0.01, -0.02, DEPTH, initial_pose=below)
    with pytest.raises(ValueError, match='below the base'):
        residual_motion(geom, legs[None], np.array([0.01]), np.array([-0.02]), DEPTH, initial_pose=below)


# --- ship motion and stabilisation ------------------------------------------------------------------------

def test_base_pose_follows_rep103_signs():
    # REP-103: x forward, y port, z up. A positive roll (right hand about +x) lifts the port side, so a point
    # d above the rotation centre swings to starboard: sway = -d sin(roll) ~ -d roll. A positive pitch
    # (about +y) lowers the bow, so the base moves forward: surge = +d sin(pitch).
    roll = math.radians(0.5)
    g_e, g_R_e = base_pose_in_inertial(roll, 0.0, DEPTH)
    assert (g_R_e @ [0.0, 1.0, 0.0])[2] > 0.0
    assert g_e[1] == pytest.approx(-DEPTH * roll, rel=1e-4)
    assert np.allclose(g_e, [0.0, -DEPTH * math.sin(roll), DEPTH * (math.cos(roll) - 1.0)], atol=1e-15)
    pitch = math.radians(0.5)
    g_e, g_R_e = base_pose_in_inertial(0.0, pitch, DEPTH)
    assert (g_R_e @ [1.0, 0.0, 0.0])[2] < 0.0
    assert np.allclose(g_e, [DEPTH * math.sin(pitch), 0.0, DEPTH * (math.cos(pitch) - 1.0)], atol=1e-15)
    # At rest {e} coincides with {g}; with d = 0 the base only rotates.
    g_e, g_R_e = base_pose_in_inertial(0.0, 0.0, DEPTH)
    assert np.allclose(g_e, 0.0) and np.allclose(g_R_e, np.eye(3))
    assert np.allclose(base_pose_in_inertial(0.1, -0.2, 0.0)[0], 0.0)


@pytest.mark.parametrize('depth', [0.0, DEPTH, 2.5])
def test_stabilizing_legs_match_equations_4_to_6(geom, depth):
    rng = np.random.default_rng(6)
    att = rng.uniform(-math.radians(8.0), math.radians(8.0), (50, 2))
    ours = stabilizing_leg_lengths(geom, att[:, 0], att[:, 1], depth)
    ref = np.array([reference_stabilizing_legs(geom, r, p, depth) for r, p in att])
    assert np.abs(ours - ref).max() < 1e-13
    single = stabilizing_leg_lengths(geom, float(att[0, 0]), float(att[0, 1]), depth)
    assert single.shape == (6,) and np.abs(single - ref[0]).max() < 1e-13
    assert np.allclose(stabilizing_leg_lengths(geom, 0.0, 0.0, depth), L0, atol=1e-12)


@pytest.mark.parametrize('depth', [0.0, DEPTH, 2.5])
def test_compiled_stabilizing_legs_are_the_reference_ones_clipped_to_the_stroke(geom, depth):
    """The controller's kernel against eq. 4-6 leg by leg, with attitudes up to 25 deg, so that some
    legs leave the stroke and are cut to it (and flagged), the others not."""
    rng = np.random.default_rng(11)
    att = rng.uniform(-math.radians(25.0), math.radians(25.0), (200, 2))
    legs, cut = np.empty((6, 200)), np.empty((6, 200), dtype=bool)
    stabilizing_legs(att, stabilizing_form(geom, depth), geom.leg_min_m, geom.leg_max_m, legs, cut)
    ref = np.array([reference_stabilizing_legs(geom, r, p, depth) for r, p in att]).T
    outside = (ref < geom.leg_min_m) | (ref > geom.leg_max_m)
    assert 0 < outside.sum() < outside.size
    np.testing.assert_array_equal(cut, outside)
    assert np.abs(legs - np.clip(ref, geom.leg_min_m, geom.leg_max_m)).max() < 1e-13


def test_stabilizing_legs_broadcast(geom):
    roll = np.linspace(-0.1, 0.1, 17)
    legs = stabilizing_leg_lengths(geom, roll, 0.02, DEPTH)
    assert legs.shape == (17, 6)
    assert np.allclose(legs[3], stabilizing_leg_lengths(geom, roll[3], 0.02, DEPTH), atol=1e-15)


def test_stabilizing_legs_leave_no_residual_motion(geom):
    rng = np.random.default_rng(7)
    att = rng.uniform(-math.radians(8.0), math.radians(8.0), (300, 2))
    legs = stabilizing_leg_lengths(geom, att[:, 0], att[:, 1], DEPTH)
    assert np.abs(residual_motion(geom, legs, att[:, 0], att[:, 1], DEPTH)).max() < 1e-9
    # From a guess off by millimetres and a fraction of a degree, Newton must still land on zero.
    guess = np.array([0.004, -0.003, 0.005, 0.008, -0.006, 0.004])
    assert np.abs(residual_motion(geom, legs, att[:, 0], att[:, 1], DEPTH, initial_pose=guess)).max() < 1e-9
    r, p = float(att[0, 0]), float(att[0, 1])
    assert np.abs(residual_motion(geom, legs[0], r, p, DEPTH, initial_pose=guess)).max() < 1e-9


def test_locked_legs_ride_with_the_ship(geom):
    # Legs frozen at home: the upper platform is carried rigidly by the base, so it moves as {e} does,
    # g_p = g_e + R_s (0, 0, h0), and it takes the ship's attitude.
    rng = np.random.default_rng(8)
    att = rng.uniform(-math.radians(8.0), math.radians(8.0), (40, 2))
    res = residual_motion(geom, np.full((40, 6), L0), att[:, 0], att[:, 1], DEPTH)
    R = Rotation.from_euler('xyz', np.column_stack([att, np.zeros(40)])).as_matrix()
    up = np.array([0.0, 0.0, geom.home_height_m + DEPTH])
    assert np.allclose(res[:, :3], R @ up - up, atol=1e-10)
    assert np.allclose(res[:, 3:], np.column_stack([att, np.zeros(40)]), atol=1e-10)


def test_residual_motion_of_pure_heave_at_rest(geom):
    a, b = geom.base_joints, geom.top_joints
    horizontal_sq = np.sum((b[0, :2] - a[0, :2]) ** 2)
    dl = 0.01
    res = residual_motion(geom, np.full(6, L0 + dl), 0.0, 0.0, DEPTH)
    heave = math.sqrt((L0 + dl) ** 2 - horizontal_sq) - geom.home_height_m
    assert np.allclose(res, [0, 0, heave, 0, 0, 0], atol=1e-12)


def test_residual_motion_matches_forward_kinematics_in_e(geom):
    # Same legs two ways: solved in {g} directly, or solved in {e} and carried into {g} by the ship pose.
    rng = np.random.default_rng(9)
    att = rng.uniform(-0.1, 0.1, (50, 2))
    legs = stabilizing_leg_lengths(geom, att[:, 0], att[:, 1], DEPTH) + rng.uniform(-0.004, 0.004, (50, 6))
    res = residual_motion(geom, legs, att[:, 0], att[:, 1], DEPTH)
    e_pose = forward_kinematics(geom, legs)
    g_e, g_R_e = base_pose_in_inertial(att[:, 0], att[:, 1], DEPTH)
    g_p = g_e + (g_R_e @ e_pose[:, :3, None])[:, :, 0]
    g_R_p = g_R_e @ rotation_matrix(*e_pose[:, 3:].T)
    expected = np.column_stack([g_p - [0.0, 0.0, geom.home_height_m], euler_from_matrix(g_R_p)])
    assert np.abs(res - expected).max() < 1e-9
    # Warm-starting from the previous result (as a per-step caller does) changes nothing.
    warm = [residual_motion(geom, legs[i], float(att[i, 0]), float(att[i, 1]), DEPTH,
                            initial_pose=res[i - 1] if i else None) for i in range(10)]
    assert np.abs(np.array(warm) - res[:10]).max() < 1e-9


# --- one pose: the compiled kernel ------------------------------------------------------------------------

def test_one_pose_kernel_is_the_batched_numpy_solution(geom):
    # A single pose goes to kinematics_kernel, a batch to numpy: the same equations from the same start.
    rng = np.random.default_rng(11)
    att = rng.uniform(-0.12, 0.12, (200, 2))
    legs = stabilizing_leg_lengths(geom, att[:, 0], att[:, 1], DEPTH) + rng.uniform(-0.01, 0.01, (200, 6))
    batch = residual_motion(geom, legs, att[:, 0], att[:, 1], DEPTH)
    one = np.array([residual_motion(geom, lengths, float(r), float(p), DEPTH) for lengths, (r, p) in zip(legs, att)])
    assert np.abs(one - batch).max() < 1e-12
    poses = random_poses(geom, rng, 200, da=math.radians(10.0))
    lengths = leg_lengths(geom, poses[:, :3], poses[:, 3:])
    one = np.array([forward_kinematics(geom, legs) for legs in lengths])
    assert np.abs(one - forward_kinematics(geom, lengths)).max() < 1e-12
    assert np.abs(one - poses).max() < 1e-9


def test_one_pose_residual_motion_inverts_the_inverse_kinematics(geom):
    # Known residual poses in {g} on a moving base, their legs by eq. 6 in {e}, solved back one sample at a
    # time warm-started from the previous one, as the plant does.
    rng = np.random.default_rng(12)
    n = 300
    t = np.arange(n) * 0.01
    att = np.column_stack([0.07 * np.sin(0.9 * t), 0.05 * np.sin(0.6 * t + 1.0)])
    residuals = np.column_stack([rng.uniform(-0.01, 0.01, (n, 3)), rng.uniform(-0.02, 0.02, (n, 3))])
    g_e, g_R_e = base_pose_in_inertial(att[:, 0], att[:, 1], DEPTH)
    g_p = residuals[:, :3] + [0.0, 0.0, geom.home_height_m]
    e_p = np.einsum('nji,nj->ni', g_R_e, g_p - g_e)
    e_rpy = euler_from_matrix(np.swapaxes(g_R_e, 1, 2) @ rotation_matrix(*residuals[:, 3:].T))
    legs = leg_lengths(geom, e_p, e_rpy)
    solved, previous = [], None
    for lengths, (roll, pitch) in zip(legs, att):
        previous = residual_motion(geom, lengths, float(roll), float(pitch), DEPTH, initial_pose=previous)
        solved.append(previous)
    assert np.abs(np.array(solved) - residuals).max() < 1e-10
    assert np.abs(residual_motion(geom, legs, att[:, 0], att[:, 1], DEPTH) - residuals).max() < 1e-10


def test_one_pose_kernel_solves_linear_systems_as_lapack():
    rng = np.random.default_rng(13)
    for _ in range(50):
        a, b = rng.normal(size=(6, 6)), rng.normal(size=6)
        x = b.copy()
        assert _lu_solve(a.copy(), x)
        assert np.allclose(x, np.linalg.solve(a, b), rtol=1e-10, atol=1e-12)
    a[:, 2] = 0.0                                   # a zero column: singular, as dgesv's info > 0
    assert not _lu_solve(a, b.copy())
