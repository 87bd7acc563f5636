"""MCAP recording, replay and report of graph runs.

One lockstep recording of both controllers (15 s, seed 3, in-process) is made
once for the module by ``mpmpc-launch --record``; the tests check it against
independent decoders (the ``mcap`` library's reader with ``mcap_ros2``, and
``rclpy.serialization``), against the offline simulator, and against the
``.msg`` files; a real-time recording is killed with SIGKILL to check what
survives. Every test has its own ROS_DOMAIN_ID (discovery on this host only).
"""
from __future__ import annotations

import io
import json
import os
import signal
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
import zstandard
from mcap.exceptions import EndOfFile
from mcap.reader import make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap_ros2.decoder import DecoderFactory

from mpmpc_analysis.metrics import summarize
from mpmpc_analysis.offline_sim import run
from mpmpc_bringup.ros_domains import reserved_domain
from mpmpc_common.cdr_codec import header_stamp_ns
from mpmpc_common.parameters import load_parameters
from mpmpc_recording import replay_cli, report_cli
from mpmpc_recording.mcap_log import (
    McapLogWriter,
    PackedChunkIndexes,
    message_definition,
    qos_profiles_yaml,
    read_recording,
    type_name,
)
from mpmpc_recording.recorder import LEG_ERROR, MARKERS, TF, TF_MSG_TEXT, TF_STATIC, TF_TYPE
from mpmpc_recording.recorder_node import RECORDED_TOPICS
from mpmpc_recording.run_decoder import (
    TOPIC_TYPES,
    imu_roll_pitch,
    joint_efforts,
    joint_positions,
    path_roll_pitch,
    pose_roll_pitch,
)

BIN = Path(sys.executable).parent
SEED, DURATION = 3, 15.0
def _env(domain: str) -> dict:
    return dict(os.environ, ROS_DOMAIN_ID=domain, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
                AMENT_PREFIX_PATH=os.environ.get('AMENT_PREFIX_PATH', sys.prefix))


@pytest.fixture(scope='module')
def recorded(tmp_path_factory):
    """Both controllers, lockstep, recorded: {'mpc': path, 'mpmpc': path, 'json': launcher metrics}."""
    out = tmp_path_factory.mktemp('lockstep')
    cmd = [str(BIN / 'mpmpc-launch'), '--in-process', '--clock', 'lockstep', '--controller', 'both',
           '--duration', str(DURATION), '--seed', str(SEED), '--record', str(out / 'run.mcap'),
           '--json', str(out / 'launch.json')]
    with reserved_domain() as domain:       # module-scoped: before any test's ros_domain exists
        done = subprocess.run(cmd, env=_env(str(domain)), capture_output=True, text=True, timeout=300)
    # MPC leaves the operability limits (status degraded:operability, exit 3), MPMPC does not.
    assert done.returncode in (0, 3) and 'Traceback' not in done.stderr, done.stderr[-3000:]
    return {'mpc': out / 'run_mpc.mcap', 'mpmpc': out / 'run_mpmpc.mcap',
            'json': json.loads((out / 'launch.json').read_text()), 'dir': out}


# -- 1: the files are standard ros2 MCAP --------------------------------------------
def _same_value(a, b, path: str) -> None:
    if isinstance(a, bytes) and len(a) == 1 and isinstance(b, int):    # 'byte': rclpy bytes, mcap_ros2 int
        a = a[0]
    assert a == b or (a != a and b != b), path                         # NaN equals NaN


def _same(ros_msg, decoded, where: str = '') -> None:
    """Field-by-field equality of an rclpy message and an mcap_ros2 decoded one."""
    for name in ros_msg.get_fields_and_field_types():
        a, b = getattr(ros_msg, name), getattr(decoded, name)
        path = f'{where}.{name}'
        if hasattr(a, 'get_fields_and_field_types'):
            _same(a, b, path)
        elif isinstance(a, (str, bytes, int, float, bool)):
            _same_value(a, b, path)
        else:
            a, b = list(a), list(b)
            assert len(a) == len(b), path
            for i, (x, y) in enumerate(zip(a, b)):
                if hasattr(x, 'get_fields_and_field_types'):
                    _same(x, y, f'{path}[{i}]')
                else:
                    _same_value(x, y, f'{path}[{i}]')


def _msg_file(type_name_: str) -> str:
    package, _, name = type_name_.replace('/msg/', '/').partition('/')
    return (Path(sys.prefix) / 'share' / package / 'msg' / f'{name}.msg').read_text()


# Dependencies of the recorded types, from their .msg files (ROS 2 Jazzy common_interfaces).
DEPENDENCIES = {
    'sensor_msgs/msg/Imu': {'std_msgs/Header', 'builtin_interfaces/Time', 'geometry_msgs/Quaternion',
                            'geometry_msgs/Vector3'},
    'nav_msgs/msg/Path': {'std_msgs/Header', 'builtin_interfaces/Time', 'geometry_msgs/PoseStamped',
                          'geometry_msgs/Pose', 'geometry_msgs/Point', 'geometry_msgs/Quaternion'},
    'rosgraph_msgs/msg/Clock': {'builtin_interfaces/Time'},
    'tf2_msgs/msg/TFMessage': {'geometry_msgs/TransformStamped', 'std_msgs/Header', 'builtin_interfaces/Time',
                               'geometry_msgs/Transform', 'geometry_msgs/Vector3', 'geometry_msgs/Quaternion'},
    'trajectory_msgs/msg/JointTrajectory': {'std_msgs/Header', 'builtin_interfaces/Time',
                                            'trajectory_msgs/JointTrajectoryPoint', 'builtin_interfaces/Duration'},
}


@pytest.mark.graph
def test_recording_decodes_with_mcap_ros2_and_rclpy(recorded):
    from rclpy.serialization import deserialize_message
    path = recorded['mpc']
    decoded = {}
    with open(path, 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        header, summary = reader.get_header(), reader.get_summary()
        assert header.profile == 'ros2'
        for _, channel, message, msg in reader.iter_decoded_messages():
            if channel.topic in (TF, TF_STATIC):          # no rclpy type (tf2_msgs is not on PyPI)
                assert all(t.header.frame_id and t.child_frame_id for t in msg.transforms)
            else:
                ros_msg = deserialize_message(message.data, RECORDED_TOPICS[channel.topic])
                _same(ros_msg, msg, channel.topic)
            decoded[channel.topic] = decoded.get(channel.topic, 0) + 1
    # Every recorded topic (the visualizer's need --visualize), the recorder's frames, every message;
    # chunked, zstd.
    assert set(decoded) == set(RECORDED_TOPICS) - {MARKERS, LEG_ERROR} | {TF, TF_STATIC}
    assert sum(decoded.values()) == summary.statistics.message_count
    assert len(summary.chunk_indexes) > 10
    assert {c.compression for c in summary.chunk_indexes} == {'zstd'}
    # Our reader sees the same messages in the same order.
    ours = read_recording(str(path))
    assert ours.complete and ours.counts == decoded
    with open(path, 'rb') as f:
        by_topic: dict[str, list[bytes]] = {}
        for _, channel, message in make_reader(f).iter_messages(log_time_order=False):
            by_topic.setdefault(channel.topic, []).append(message.data)
    assert all(by_topic[t] == ours.topics[t].data for t in by_topic)
    # Schemas: ros2msg, the full text as rosbag2 writes it; QoS metadata in rosbag2's YAML.
    for channel in summary.channels.values():
        schema = summary.schemas[channel.schema_id]
        assert channel.message_encoding == 'cdr' and schema.encoding == 'ros2msg'
        expected = TF_TYPE if channel.topic in (TF, TF_STATIC) else type_name(RECORDED_TOPICS[channel.topic])
        assert schema.name == expected
        sections = schema.data.decode().split('\n' + '=' * 80 + '\n')
        assert sections[0] == (TF_MSG_TEXT if schema.name == TF_TYPE else _msg_file(schema.name))
        deps = [s.split('\n', 1) for s in sections[1:]]
        assert all(line.startswith('MSG: ') for line, _ in deps)
        assert all(text == _msg_file(line[5:]) for line, text in deps)
        names = [line[5:] for line, _ in deps]
        assert len(names) == len(set(names))                       # each dependency once
        if schema.name in DEPENDENCIES:
            assert set(names) == DEPENDENCIES[schema.name]
        offered = yaml.safe_load(channel.metadata['offered_qos_profiles'])
        durability = 'transient_local' if channel.topic == TF_STATIC else 'volatile'
        assert offered and all(p['reliability'] == 'reliable' and p['durability'] == durability for p in offered)
        assert all(set(p['deadline']) == {'sec', 'nsec'} for p in offered)
    # The run's metadata: parameters, seed, controller, software.
    meta = {m.name: m.metadata for m in make_reader(open(path, 'rb')).iter_metadata()}
    assert meta['mpmpc.run']['controller_mode'] == 'mpc' and meta['mpmpc.run']['seed'] == str(SEED)
    assert json.loads(meta['mpmpc.params']['sea.seed']) == SEED
    assert meta['mpmpc.software']['mpmpc_bringup'] and meta['mpmpc.run']['clock'] == 'lockstep'


@pytest.mark.graph
def test_lockstep_recording_lost_nothing(recorded):
    """Every graph topic holds each sample 0..n-1 exactly once (stamps are k * dt in lockstep), and
    /clock every move of the clock: timing.lockstep_lead_samples at a time, up to the last sample."""
    n = int(round(DURATION / 0.01))
    lead = load_parameters()['timing.lockstep_lead_samples']
    for mode in ('mpc', 'mpmpc'):
        rec = read_recording(str(recorded[mode]))
        for topic in TOPIC_TYPES:
            stamps = [header_stamp_ns(d) for d in rec.topics[topic].data]
            ks = [s // 10_000_000 for s in stamps if s < n * 10_000_000]
            assert sorted(ks) == list(range(n)), (mode, topic)
        clock = [header_stamp_ns(d) // 10_000_000 for d in rec.topics['/clock'].data]   # Clock: a Time first
        assert clock == list(range(lead, n - 1, lead)) + [n - 1], mode


@pytest.mark.graph
def test_fast_cdr_reader_equals_rclpy(recorded):
    """The report's own CDR reading gives what rclpy's deserialization gives."""
    from geometry_msgs.msg import PoseStamped
    from nav_msgs.msg import Path as PathMsg
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import Imu, JointState

    from mpmpc_common.ros_interface import rpy_from_quaternion_msg
    rec = read_recording(str(recorded['mpmpc']))
    for data in rec.topics['/imu'].data[::97]:
        assert imu_roll_pitch(data) == rpy_from_quaternion_msg(deserialize_message(data, Imu).orientation)[:2]
    for data in rec.topics['/ship/true_pose'].data[::97]:
        orientation = deserialize_message(data, PoseStamped).pose.orientation
        assert pose_roll_pitch(data) == rpy_from_quaternion_msg(orientation)[:2]
    for data in rec.topics['/forecast'].data[::97]:
        msg = deserialize_message(data, PathMsg)
        expected = np.array([rpy_from_quaternion_msg(p.pose.orientation)[:2] for p in msg.poses]).reshape(-1, 2)
        np.testing.assert_allclose(path_roll_pitch(data), expected, rtol=0, atol=1e-15)
    for topic in ('/hdu/leg_state', '/stabilizer/valve_command'):
        for data in rec.topics[topic].data[::97]:
            msg = deserialize_message(data, JointState)
            assert (joint_positions(data), joint_efforts(data)) == (tuple(msg.position), tuple(msg.effort))


# -- 2: report = offline simulator ----------------------------------------------------
def _close(a, b, path=''):
    """Nested equality of two metric documents, floats to 1e-9 relative (or 1e-9 absolute)."""
    if isinstance(a, dict):
        assert set(a) == set(b), path
        for k in a:
            _close(a[k], b[k], f'{path}.{k}')
    elif isinstance(a, list):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b)):
            _close(x, y, f'{path}[{i}]')
    elif isinstance(a, float):
        assert b == pytest.approx(a, rel=1e-9, abs=1e-9), path
    else:
        assert a == b, path


@pytest.mark.graph
def test_report_metrics_equal_offline_simulator(recorded, params, tmp_path):
    out = tmp_path / 'report'
    assert report_cli.main([str(recorded['mpc']), str(recorded['mpmpc']), '--out', str(out)]) == 0
    doc = json.loads((out / 'metrics.json').read_text())
    p = dict(params, **{'sea.seed': SEED})
    offline = summarize(p, {m: run(p, m, DURATION, SEED) for m in ('mpc', 'mpmpc')}, DURATION, SEED)
    for section in ('scenario', 'ship', 'prediction', 'controllers'):
        _close(offline[section], doc[section], section)
        assert doc[section] == recorded['json'][section]          # and exactly the launcher's own scores
    assert set(doc['timing']) == set(offline['timing'])
    assert all(doc['recording'][m]['complete'] and doc['recording'][m]['lost_samples'] == 0 for m in ('mpc', 'mpmpc'))
    # Figures: the paper's numbers, each a real picture (many colours, not blank).
    import matplotlib.image as mpimg
    names = sorted(f.name for f in out.glob('*.png'))
    assert names == ['fig02_ship_roll.png', 'fig03_ship_pitch.png', 'fig04_imu_filter.png',
                     'fig05_ar_prediction_error.png', 'fig18_leg_error.png', 'fig26_residual_surge.png',
                     'fig27_residual_sway.png', 'fig28_residual_heave.png', 'fig29_residual_roll.png',
                     'fig30_residual_pitch.png', 'fig31_residual_yaw.png', 'fig_leg_tracking.png',
                     'fig_platform_vs_ship.png']
    for name in names:
        image = mpimg.imread(out / name)
        assert image.shape[0] > 300 and len(np.unique(image.reshape(-1, image.shape[-1]), axis=0)) > 50, name
    table = (out / 'report.md').read_text()
    assert '(cf. TABLE 6)' in table and '| traditional MPC | MPMPC | MPC / MPMPC |' in table
    surge = [doc['controllers'][mode]['residual_max']['surge_mm'] for mode in ('mpc', 'mpmpc')]
    assert f'| surge [mm] | {surge[0]:.4f} | {surge[1]:.4f} | {surge[0] / surge[1]:.2f} |' in table


# -- 3: rerun on the recorded sea ------------------------------------------------------
@pytest.mark.graph
def test_rerun_of_mpc_recording_equals_lockstep_mpmpc(recorded, tmp_path):
    out = tmp_path / 'rerun.json'
    assert replay_cli.main([str(recorded['mpc']), '--rerun', 'mpmpc', '--json', str(out)]) == 0
    doc = json.loads(out.read_text())
    _close(recorded['json']['controllers']['mpmpc'], doc['controllers']['mpmpc'], 'mpmpc')
    _close(recorded['json']['ship'], doc['ship'], 'ship')
    assert doc['rerun']['recorded_mode'] == 'mpc' and doc['rerun']['samples'] == int(DURATION / 0.01)
    # The MPC recording rerun with MPC reproduces its own scores.
    assert replay_cli.main([str(recorded['mpc']), '--rerun', 'mpc', '--json', str(out)]) == 0
    _close(recorded['json']['controllers']['mpc'], json.loads(out.read_text())['controllers']['mpc'], 'mpc')


# -- 4: kill -9 ------------------------------------------------------------------------
def _complete_chunks(path: Path, upto: int | None = None) -> tuple[int, int]:
    """(chunks, messages) of the complete chunks, read with the mcap library's stream reader."""
    data = path.read_bytes()[:upto]
    chunks = messages = 0
    reader = StreamReader(io.BytesIO(data), emit_chunks=True)
    try:
        for record in reader.records:
            if isinstance(record, Chunk):
                chunks += 1
                messages += sum(isinstance(r, Message) for r in breakup_chunk(record))
            elif isinstance(record, Message):
                messages += 1
    except (EndOfFile, struct.error, zstandard.ZstdError):      # the library stops at the truncated record
        pass
    return chunks, messages


def _write_many(path: Path, packed: bool) -> int:
    """600 messages on three channels (some chunks without one of them) in chunks of ~2 kB; the chunks kept."""
    log = McapLogWriter(str(path), 'test', chunk_bytes=2000, chunk_age_s=1e9)
    if not packed:
        log._mcap._Writer__chunk_indices = []                              # mcap's own list of ChunkIndex
    definition = message_definition('std_msgs/msg/Header')
    channels = [log.add_channel(f'/t{i}', 'std_msgs/msg/Header', definition, qos_profiles_yaml([])) for i in range(3)]
    for k in range(600):
        channel = channels[0] if k % 7 else channels[1 + (k // 7) % 2]
        log.write(channel, 1_000_000 + k, k, struct.pack('<4xiI', k, 0) + bytes(k % 50))
    store = log._mcap._Writer__chunk_indices
    assert isinstance(store, PackedChunkIndexes if packed else list), 'mcap.writer.Writer changed its internals'
    log.close()
    return len(store)


def test_the_writers_chunk_indexes_are_packed_and_the_file_is_the_same(tmp_path):
    """Packed (~250 B a chunk instead of ~1.4 kB of objects) the summary's chunk indexes are byte for byte
    those of mcap's own list, and a seeking reader, which reads through them, finds every message."""
    packed, plain = tmp_path / 'packed.mcap', tmp_path / 'plain.mcap'
    chunks = _write_many(packed, True)
    assert _write_many(plain, False) == chunks == _complete_chunks(packed)[0] > 10
    assert packed.read_bytes() == plain.read_bytes()
    with open(packed, 'rb') as f:
        reader = make_reader(f)
        assert len(reader.get_summary().chunk_indexes) == chunks
        assert sum(1 for _ in reader.iter_messages(log_time_order=False)) == 600


@pytest.mark.graph
def test_truncated_files_yield_every_complete_chunk(recorded, tmp_path):
    """Cut a finished file in the middle of chunks: all chunks before the cut are read, no more."""
    path = recorded['mpmpc']
    with open(path, 'rb') as f:
        index = make_reader(f).get_summary().chunk_indexes
    for c in (index[3], index[len(index) // 2], index[-1]):
        cut = c.chunk_start_offset + c.chunk_length // 2
        part = tmp_path / f'cut{cut}.mcap'
        part.write_bytes(path.read_bytes()[:cut])
        rec = read_recording(str(part))
        before = [i for i in index if i.chunk_start_offset + i.chunk_length <= cut]
        assert not rec.complete and rec.chunks == len(before)
        assert (rec.chunks, sum(rec.counts.values())) == _complete_chunks(part)
        assert rec.read_bytes <= c.chunk_start_offset and rec.discarded_bytes == cut - rec.read_bytes
        assert rec.metadata['mpmpc.run']['controller_mode'] == 'mpmpc'


def test_kill_9_of_a_realtime_recording(tmp_path, ros_domain):
    path = tmp_path / 'killed.mcap'
    standalone = tmp_path / 'standalone.mcap'
    env = _env(str(ros_domain))
    launch = subprocess.Popen([str(BIN / 'mpmpc-launch'), '--in-process', '--clock', 'realtime', '--controller',
                               'mpmpc', '--duration', '60', '--seed', str(SEED), '--record', str(path)],
                              env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    recorder = subprocess.Popen([str(BIN / 'mpmpc-record'), str(standalone), '--seed', str(SEED)], env=env,
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 120
        while not (path.exists() and path.stat().st_size > 1_700_000):     # about 9 s of samples
            assert launch.poll() is None and time.monotonic() < deadline, launch.stderr.read().decode()[-2000:]
            time.sleep(0.05)
        launch.kill()
        killed_ns = time.time_ns()
        recorder.send_signal(signal.SIGTERM)
        assert recorder.wait(timeout=30) == 0
    finally:
        for p in (launch, recorder):
            if p.poll() is None:
                p.kill()
            p.wait()
    rec = read_recording(str(path))
    assert not rec.complete
    assert (rec.chunks, sum(rec.counts.values())) == _complete_chunks(path)
    assert rec.discarded_bytes < 256 * 1024                        # at most the chunk being written
    assert (killed_ns - rec.topics['/imu'].log_time[-1]) / 1e9 < 2.0   # chunks closed at 0.25 s: little lost
    # The report reads it, scores what is there and says how much is missing.
    out = tmp_path / 'report'
    done = subprocess.run([str(BIN / 'mpmpc-report'), str(path), '--out', str(out)], env=env,
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 1, done.stderr                       # less than the run: not accepted silently
    assert 'TRUNCATED' in done.stdout and 'not scored whole' in done.stderr and 'Traceback' not in done.stderr
    done = subprocess.run([str(BIN / 'mpmpc-report'), str(path), '--out', str(out), '--allow-partial'], env=env,
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    doc = json.loads((out / 'metrics.json').read_text())
    loss = doc['recording']['mpmpc']
    assert loss['complete'] is False and loss['expected_samples'] == 6000
    assert 500 < loss['scored_samples'] < 6000 and loss['lost_samples'] == 6000 - loss['scored_samples']
    assert f"scored {loss['scored_samples']} of 6000 samples" in done.stdout
    assert 'planned samples are missing' in (out / 'report.md').read_text()
    # The stand-alone recorder, stopped with SIGTERM, finished its file (summary and all).
    side = read_recording(str(standalone))
    assert side.complete and side.counts['/imu'] > 100
    assert json.loads(side.metadata['mpmpc.recording_end']['messages'])['/imu'] == side.counts['/imu']


def _copy_without(src: Path, dst: Path, drop) -> None:
    """Rewrite recording ``src`` to ``dst`` (channels, metadata, messages) leaving out ``drop(topic, stamp_ns)``."""
    rec = read_recording(str(src))
    log = McapLogWriter(str(dst), 'test')
    for name, data in rec.metadata.items():
        log.add_metadata(name, data)
    for topic, t in rec.topics.items():
        cid = log.add_channel(topic, t.type_name, rec.schemas[t.type_name], t.metadata.get('offered_qos_profiles', ''))
        for data, log_ns, pub_ns in zip(t.data, t.log_time.tolist(), t.publish_time.tolist()):
            if not drop(topic, header_stamp_ns(data) if topic in TOPIC_TYPES else None):
                log.write(cid, log_ns, pub_ns, data)
    log.close()


@pytest.mark.graph
def test_a_recording_with_a_gap_is_scored_whole_around_it(recorded, tmp_path, capsys):
    """Leg states lost for samples 600-699 and one forecast at 1000: every other sample is scored, the gaps
    are reported, and the report exits 1 unless --allow-partial; the scores equal the complete run's
    scores over the same samples."""
    dt_ns = 10_000_000
    gapped = tmp_path / 'gapped.mcap'
    _copy_without(recorded['mpmpc'], gapped, lambda topic, stamp: (
        (topic == '/hdu/leg_state' and 600 <= stamp // dt_ns < 700)
        or (topic == '/forecast' and stamp == 1000 * dt_ns)))
    out = tmp_path / 'report'
    assert report_cli.main([str(gapped), '--out', str(out)]) == 1
    captured = capsys.readouterr()
    assert 'scored 1399 of 1500 samples' in captured.out and 'not scored whole' in captured.err
    assert report_cli.main([str(gapped), '--out', str(out), '--allow-partial']) == 0
    doc = json.loads((out / 'metrics.json').read_text())
    loss = doc['recording']['mpmpc']
    assert loss['scored_samples'] == 1399 and loss['lost_samples'] == 101
    assert loss['gaps'] == [{'first_sample': 600, 'samples': 100}, {'first_sample': 1000, 'samples': 1}]
    assert '2 gaps (100 from sample 600, 1 from sample 1000)' in (out / 'report.md').read_text()
    # Against the whole recording, its legs blanked at the same samples: the same scores.
    from mpmpc_analysis import metrics
    from mpmpc_recording.recording import load_run
    whole = load_run(str(recorded['mpmpc']))
    legs = whole.log.legs.copy()
    legs[600:700] = legs[1000] = np.nan
    p = whole.params
    expected = metrics.controller_scores(report_cli.PlatformGeometry.from_params(p), legs, whole.log.reference,
                                         whole.log.truth, p['ship.rotation_centre_depth_m'], 500, whole.log.valve,
                                         p['timing.sample_time_s'])
    own = ('fallback_steps', 'warm_up_samples', 'saturation', 'vs_sensed')     # RunScorer's, not controller_scores'
    scored = {k: v for k, v in doc['controllers']['mpmpc'].items() if k not in own}
    _close(expected, scored, 'controllers')
    assert doc['controllers']['mpmpc']['error_max_mm'] > 0.1       # something was scored
    # No IMU bias or coloured noise here: against the sensed attitude = against the truth, over the same samples.
    _close({k: expected[k] for k in ('leg_error_max_mm', 'error_max_mm', 'error_rms_mm', 'samples_scored')},
           doc['controllers']['mpmpc']['vs_sensed'], 'vs_sensed')
    # The predictor's warm-up lies before the gaps: the complete run's.
    complete = recorded['json']['controllers']['mpmpc']
    assert doc['controllers']['mpmpc']['warm_up_samples'] == complete['warm_up_samples'] > 0


def test_graph_topics_of_another_type_are_a_clear_error(tmp_path, capsys):
    """std_msgs/String on /imu (a ros2 bag of something else): one line, exit 2, no struct.error."""
    from rclpy.serialization import serialize_message
    from std_msgs.msg import String
    path = tmp_path / 'strings.mcap'
    log = McapLogWriter(str(path), 'test')
    for topic in TOPIC_TYPES:
        cid = log.add_channel(topic, 'std_msgs/msg/String', message_definition('std_msgs/msg/String'),
                              qos_profiles_yaml([{'history': 'keep_last', 'depth': 10, 'reliability': 'reliable',
                                                  'durability': 'volatile', 'liveliness': 'automatic'}]))
        log.write(cid, 1, 1, serialize_message(String(data='x' * 40)))
    log.close()
    for main, argv in ((report_cli.main, [str(path), '--out', str(tmp_path / 'r')]),
                       (replay_cli.main, [str(path), '--rerun', 'mpc'])):
        assert main(argv) == 2
        assert 'carries std_msgs/msg/String, not sensor_msgs/msg/Imu' in capsys.readouterr().err


# -- 5: bad input ----------------------------------------------------------------------
@pytest.mark.graph
def test_bad_input_is_refused_with_exit_code_2(recorded, tmp_path, capsys):
    text = tmp_path / 'notes.mcap'
    text.write_text('not an mcap file\n')
    empty = tmp_path / 'empty.mcap'
    empty.write_bytes(b'')
    head = tmp_path / 'head.mcap'
    head.write_bytes(recorded['mpc'].read_bytes()[:300])        # magic, header, metadata: no chunk
    other = tmp_path / 'other.mcap'
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.serialization import serialize_message
    log = McapLogWriter(str(other), 'test')
    cid = log.add_channel('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray',
                          message_definition('diagnostic_msgs/msg/DiagnosticArray'),
                          qos_profiles_yaml([{'history': 'keep_last', 'depth': 10, 'reliability': 'reliable',
                                              'durability': 'volatile', 'liveliness': 'automatic'}]))
    log.write(cid, 1, 1, serialize_message(DiagnosticArray()))
    log.close()
    broken = tmp_path / 'broken.mcap'           # an intact file with every topic, but its IMU message is no Imu
    log = McapLogWriter(str(broken), 'test')
    for topic, msg_type in TOPIC_TYPES.items():
        name = f"{msg_type.__module__.split('.')[0]}/msg/{msg_type.__name__}"
        cid = log.add_channel(topic, name, message_definition(name), qos_profiles_yaml(
            [{'history': 'keep_last', 'depth': 50, 'reliability': 'reliable', 'durability': 'volatile',
              'liveliness': 'automatic'}]))
        log.write(cid, 1, 1, b'\x00\x01\x00\x00' + bytes(12) if topic == '/imu' else serialize_message(msg_type()))
    log.close()
    cases = {tmp_path / 'missing.mcap': 'No such file', text: 'not an MCAP file', empty: 'not an MCAP file',
             head: 'nothing recoverable', other: 'no messages on /imu', broken: 'cannot be read'}
    for path, message in cases.items():
        for main, argv in ((report_cli.main, [str(path), '--out', str(tmp_path / 'r')]),
                           (replay_cli.main, [str(path), '--rerun', 'mpc']), (replay_cli.main, [str(path)])):
            if main is replay_cli.main and argv == [str(path)] and path in (other, broken):
                continue                                         # played back as recorded, not read
            assert main(argv) == 2, (path.name, argv)
            err = capsys.readouterr().err
            assert message.lower() in err.lower() or (path == other and 'no sea' in err), (path.name, err)
    done = subprocess.run([str(BIN / 'mpmpc-report'), str(text), '--out', str(tmp_path / 'r')],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and 'Traceback' not in done.stderr and 'not an MCAP file' in done.stderr


# -- replay ----------------------------------------------------------------------------
def test_replay_republishes_the_recording_with_its_timing(recorded, ros_domain):
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import Imu
    rec = read_recording(str(recorded['mpc']), ['/imu'])
    context = Context()
    rclpy.init(context=context)
    got: dict[str, list] = {'/imu': [], '/clock': []}
    try:
        node = Node('replay_listener', context=context)
        deep = QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE)    # a slow listener loses nothing
        for topic, cls in (('/imu', Imu), ('/clock', Clock)):
            node.create_subscription(cls, topic, lambda data, t=topic: got[t].append((time.monotonic(), data)),
                                     deep, raw=True)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        spinning = threading.Event()
        spinning.set()

        def spin():
            while spinning.is_set():
                executor.spin_once(timeout_sec=0.05)
        thread = threading.Thread(target=spin)
        thread.start()
        start = time.monotonic()
        assert replay_cli.main([str(recorded['mpc']), '--rate', '5', '--topics', '/imu', '--wait', '2']) == 0
        wall = time.monotonic() - start - 2.0
        time.sleep(1.0)
        spinning.clear()
        thread.join()
    finally:
        rclpy.shutdown(context=context)
    imu = [d for _, d in got['/imu']]
    assert len(imu) == len(rec.topics['/imu'].data) and imu == rec.topics['/imu'].data   # all, unchanged, in order
    clock = np.array([header_stamp_ns(d) for _, d in got['/clock']])
    assert np.all(np.diff(clock) > 0)
    assert clock[0] == rec.topics['/imu'].log_time[0] and clock[-1] == rec.topics['/imu'].log_time[-1]
    # The recorded timing, 5x faster: never ahead of schedule (how far behind it is depends on the load).
    span = (rec.topics['/imu'].log_time[-1] - rec.topics['/imu'].log_time[0]) / 1e9 / 5
    arrivals = np.array([t for t, _ in got['/imu']])
    print(f'replay of {span:.1f} s at 5x: {wall:.1f} s')
    assert arrivals[-1] - arrivals[0] > 0.95 * span, (arrivals[-1] - arrivals[0], wall, span)
