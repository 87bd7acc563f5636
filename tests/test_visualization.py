"""The 3-D view: markers and frames against the kinematics, a recording decoded by mcap_ros2 and by
Foxglove's own npm decoders, real log times, and a visualizer that changes no control number."""
import json
import os
import shutil
import subprocess
import sys
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from mpmpc_analysis.metrics import summarize
from mpmpc_analysis.offline_sim import run
from mpmpc_bringup.ros_domains import reserved_domain
from mpmpc_common.geometry import PlatformGeometry
from mpmpc_common.kinematics import (
    base_pose_in_inertial,
    euler_from_matrix,
    leg_lengths,
    residual_motion,
    rotation_matrix,
    stabilizing_leg_lengths,
)
from mpmpc_common.quaternion import quaternion_from_rpy, rpy_from_quaternion
from mpmpc_common.ros_interface import IMU, LEG_STATE, SHIP_TRUE_POSE
from mpmpc_recording.recorder import LEG_ERROR, MARKERS
from mpmpc_recording.scene import (
    LINE_LIST,
    PLATFORM,
    SHIP,
    PlatformScene,
    PoseFrames,
    matrix_from_quaternion,
    static_transforms,
)

SEED, DURATION = 3, 8.0
YEAR_2000_NS = 946_684_800 * 10**9
JS_DECODER = Path(__file__).parent / 'js' / 'decode_mcap.cjs'
NPM_PACKAGES = ('@mcap/core@2.2.2', '@foxglove/rosmsg@5.0.5', '@foxglove/rosmsg2-serialization@3.1.0', 'fzstd@0.1.1')


def _joints(geometry, depth, roll, pitch, legs):
    """Base and top joints in {g} straight from the kinematics (no scene code)."""
    g_e, g_r_e = base_pose_in_inertial(roll, pitch, depth)
    q = residual_motion(geometry, legs, roll, pitch, depth)
    g_p = q[:3] + (0.0, 0.0, geometry.home_height_m)
    return g_e + geometry.base_joints @ g_r_e.T, g_p + geometry.top_joints @ rotation_matrix(*q[3:]).T


def test_leg_markers_end_at_the_joints_and_are_coloured_by_error(params):
    geometry = PlatformGeometry.from_params(params)
    depth = params['ship.rotation_centre_depth_m']
    scene = PlatformScene(geometry, depth, error_full_scale_m=0.005)
    roll, pitch = np.radians(3.0), np.radians(-2.0)
    target = stabilizing_leg_lengths(geometry, roll, pitch, depth)
    legs = target + np.array([0.0, 0.001, -0.0025, 0.005, 0.02, 0.0])
    markers = {m.ns: m for m in scene.markers(roll, pitch, legs)}
    leg_marker = markers['legs']
    assert leg_marker.type == LINE_LIST and leg_marker.points.shape == (12, 3)
    base, top = _joints(geometry, depth, roll, pitch, legs)
    np.testing.assert_allclose(leg_marker.points[0::2], base, atol=1e-12)
    np.testing.assert_allclose(leg_marker.points[1::2], top, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(leg_marker.points[1::2] - leg_marker.points[0::2], axis=1), legs,
                               atol=1e-9)
    colours = leg_marker.colors[0::2]
    np.testing.assert_allclose(colours[0], [0.0, 1.0, 0.0, 1.0], atol=1e-9)     # no error: green
    np.testing.assert_allclose(colours[2], [1.0, 1.0, 0.0, 1.0], atol=1e-9)     # half scale: yellow
    np.testing.assert_allclose(colours[3:5], [[1.0, 0.0, 0.0, 1.0]] * 2, atol=1e-9)   # full scale, more: red
    np.testing.assert_allclose(colours[1], [0.4, 1.0, 0.0, 1.0], atol=1e-9)      # a fifth: yellowish green
    # The level ghost is the top plate at home in {g}; the deck turns with the ship.
    ghost = markers['level_attitude'].points
    np.testing.assert_allclose(ghost[:, 2], geometry.home_height_m)
    np.testing.assert_allclose(matrix_from_quaternion(markers['deck'].pose[3:]),
                               base_pose_in_inertial(roll, pitch, depth)[1], atol=1e-12)


def _compose(chain):
    """world -> ... transforms (translation, quaternion) composed into one (p, R)."""
    p, R = np.zeros(3), np.eye(3)
    for t in chain:
        p, R = p + R @ t.translation, R @ matrix_from_quaternion(t.rotation)
    return p, R


def test_frames_compose_to_the_poses_they_come_from(params):
    depth = params['ship.rotation_centre_depth_m']
    frames = PoseFrames(depth, params['timing.sample_time_s'])
    roll, pitch = 0.05, -0.03
    g_e, g_r_e = base_pose_in_inertial(roll, pitch, depth)
    g_p, rpy_p = np.array([0.003, -0.002, 0.75]), (0.001, 0.002, -0.0005)
    ship_pose = (*g_e, *quaternion_from_rpy(roll, pitch))
    platform_pose = (*g_p, *quaternion_from_rpy(*rpy_p))
    assert frames.add(PLATFORM, 30_000_000, platform_pose) is None         # waits for its partner
    world_ship, base_platform = frames.add(SHIP, 30_000_000, ship_pose)
    assert frames.add(SHIP, 10_000_000, ship_pose) is None                  # off the display grid
    (ship_base,) = static_transforms(depth)
    p, R = _compose([world_ship, ship_base])
    np.testing.assert_allclose(p, g_e, atol=1e-12)
    np.testing.assert_allclose(R, g_r_e, atol=1e-12)
    p, R = _compose([world_ship, ship_base, base_platform])
    np.testing.assert_allclose(p, g_p, atol=1e-12)
    np.testing.assert_allclose(R, rotation_matrix(*rpy_p), atol=1e-12)


@pytest.fixture(scope='module')
def visualized(tmp_path_factory):
    """MPMPC, lockstep, in one process, with the visualizer, recorded."""
    out = tmp_path_factory.mktemp('visual')
    cmd = [sys.executable, '-m', 'mpmpc_bringup.launch_cli', '--in-process', '--clock', 'lockstep',
           '--controller', 'mpmpc', '--duration', str(DURATION), '--seed', str(SEED), '--visualize',
           '--record', str(out / 'run.mcap'), '--json', str(out / 'launch.json')]
    with reserved_domain() as domain:
        env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
        done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    return {'mcap': out / 'run.mcap', 'json': json.loads((out / 'launch.json').read_text()), 'stderr': done.stderr}


def _decoded(path):
    with open(path, 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, channel, message, decoded in reader.iter_decoded_messages():
            yield channel.topic, message.log_time, decoded


def _stamp(header) -> int:
    return header.stamp.sec * 10**9 + header.stamp.nanosec


@pytest.mark.graph
def test_recording_decodes_with_mcap_ros2_at_real_times_and_markers_match_the_kinematics(visualized, params):
    counts, markers, legs, attitude = Counter(), [], {}, {}
    log_times = []
    for topic, log_time, msg in _decoded(visualized['mcap']):
        counts[topic] += 1
        log_times.append(log_time)
        if topic == MARKERS:
            markers.append(msg)
        elif topic == LEG_STATE:
            legs[_stamp(msg.header)] = np.array(msg.position)
        elif topic == SHIP_TRUE_POSE:
            o = msg.pose.orientation
            attitude[_stamp(msg.header)] = rpy_from_quaternion(o.x, o.y, o.z, o.w)[:2]
    n = int(round(DURATION / params['timing.sample_time_s']))
    assert counts[IMU] == n and counts['/tf_static'] == 1
    assert counts[MARKERS] == counts['/tf'] == counts[LEG_ERROR] == -(-n // 3)      # every third sample, ~33 Hz
    assert min(log_times) > YEAR_2000_NS
    geometry = PlatformGeometry.from_params(params)
    depth = params['ship.rotation_centre_depth_m']
    for msg in markers[::10]:
        by_ns = {m.ns: m for m in msg.markers}
        stamp = _stamp(by_ns['legs'].header)
        assert all(m.header.frame_id == 'world' for m in msg.markers)
        points = np.array([(p.x, p.y, p.z) for p in by_ns['legs'].points])
        base, top = _joints(geometry, depth, *attitude[stamp], legs[stamp])
        np.testing.assert_allclose(points[0::2], base, atol=1e-9)
        np.testing.assert_allclose(points[1::2], top, atol=1e-8)
        np.testing.assert_allclose(leg_lengths(geometry, *_top_in_base(points, base, geometry)), legs[stamp],
                                   atol=1e-8)


def _top_in_base(points, base, geometry):
    """Pose of the drawn top plate in the drawn base frame (fit of the joints), for the IK round trip."""
    def frame(joints, local):
        c, lc = joints.mean(axis=0), local.mean(axis=0)
        u, _, vt = np.linalg.svd((joints - c).T @ (local - lc))
        R = u @ np.diag([1, 1, np.linalg.det(u @ vt)]) @ vt
        return c - R @ lc, R
    p_e, R_e = frame(base, geometry.base_joints)
    p_p, R_p = frame(points[1::2], geometry.top_joints)
    return R_e.T @ (p_p - p_e), euler_from_matrix(R_e.T @ R_p)


@pytest.mark.graph
def test_visualizer_changes_no_control_number(visualized, params):
    p = dict(params, **{'sea.seed': SEED})
    offline = summarize(p, {'mpmpc': run(p, 'mpmpc', DURATION, SEED)}, DURATION, SEED)
    for section in ('ship', 'prediction', 'controllers'):
        _same(visualized['json'][section], offline[section])
    assert 'publishes /visualization/markers' in visualized['stderr'] and 'stopped after' in visualized['stderr']


def _same(a, b):
    if isinstance(a, dict):
        assert set(a) == set(b)
        for k in a:
            _same(a[k], b[k])
    elif isinstance(a, list):
        assert len(a) == len(b)
        for x, y in zip(a, b):
            _same(x, y)
    elif isinstance(a, float):
        assert a == pytest.approx(b, rel=1e-9, abs=1e-12)
    else:
        assert a == b


def _npm_decoders() -> Path:
    """The npm decoders in a cache folder (installed on first use), or skip saying why."""
    npm, node = shutil.which('npm'), shutil.which('node')
    if npm is None or node is None:
        pytest.skip('node/npm not installed')
    cache = Path(os.environ.get('MPMPC_NPM_CACHE', Path.home() / '.cache' / 'mpmpc-npm'))
    modules = cache / 'node_modules'
    if not all((modules / name.rsplit('@', 1)[0]).is_dir() for name in NPM_PACKAGES):
        cache.mkdir(parents=True, exist_ok=True)
        done = subprocess.run([npm, 'install', '--no-audit', '--no-fund', '--prefix', str(cache), *NPM_PACKAGES],
                              capture_output=True, text=True, timeout=300)
        if done.returncode != 0:
            pytest.skip(f'npm could not install the decoders (no registry?): {done.stderr.strip()[-300:]}')
    return modules


@pytest.mark.graph
def test_recording_decodes_with_foxglove_npm_decoders(visualized):
    modules = _npm_decoders()
    done = subprocess.run(['node', str(JS_DECODER), str(visualized['mcap'])], capture_output=True, text=True,
                          timeout=120, env=dict(os.environ, NODE_PATH=str(modules)))
    assert done.returncode == 0, done.stderr[-2000:]
    js = json.loads(done.stdout)
    assert js['errors'] == []
    python_counts = Counter(topic for topic, _, _ in _decoded(visualized['mcap']))
    assert js['counts'] == dict(python_counts)
    assert js['min_log_time_ns'] > YEAR_2000_NS
    legs = next(m for m in js['first']['markers']['markers'] if m['ns'] == 'legs')
    assert len(legs['points']) == 12 and len(legs['colors']) == 12
    frames = [(t['header']['frame_id'], t['child_frame_id']) for t in js['first']['tf']['transforms']]
    assert frames == [('world', 'ship'), ('base_link', 'platform')]
    assert [(t['header']['frame_id'], t['child_frame_id']) for t in js['first']['tf_static']['transforms']] == [
        ('ship', 'base_link')]


@pytest.mark.graph
def test_foxglove_layout_uses_topics_of_a_visualized_recording(visualized):
    layout = json.loads((Path(__file__).parents[1] / 'docs' / 'foxglove_layout.json').read_text())
    with open(visualized['mcap'], 'rb') as f:
        topics = {c.topic for c in make_reader(f).get_summary().channels.values()}
    panels = layout['configById']
    assert panels['3D!platform']['topics'] == {MARKERS: {'visible': True}}
    used = {path['value'].split('.')[0] for panel in panels.values() for path in panel.get('paths', [])}
    assert used and used <= topics, used - topics
    assert LEG_ERROR in used


@pytest.mark.graph
def test_a_rerun_recording_is_reported_like_the_rerun_and_animates(visualized, tmp_path, capsys):
    from PIL import Image

    from mpmpc_recording import replay_cli, report_cli
    rerun_json, rerun_mcap = tmp_path / 'rerun.json', tmp_path / 'rerun.mcap'
    assert replay_cli.main([str(visualized['mcap']), '--rerun', 'mpc', '--json', str(rerun_json),
                            '--record', str(rerun_mcap)]) == 0
    out = tmp_path / 'report'
    assert report_cli.main([str(rerun_mcap), '--out', str(out), '--animate', str(tmp_path / 'run.gif')]) == 0
    rerun, reported = json.loads(rerun_json.read_text()), json.loads((out / 'metrics.json').read_text())
    _same(reported['controllers'], rerun['controllers'])                # to roundoff of the quaternions
    assert reported['recording']['mpc']['complete'] and reported['recording']['mpc']['lost_samples'] == 0
    with Image.open(tmp_path / 'run.gif') as gif:
        assert gif.n_frames >= 50 and gif.size[0] > 300
    assert 'wrote ' + str(tmp_path / 'run.gif') in capsys.readouterr().err
