"""Issue 27's smaller recording items: mpmpc-record splits the launcher's runs, the report reads the mode
from the recording, real-time /tf, replay of what a recording holds, the valve command the plant applied."""
from __future__ import annotations

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.serialization import serialize_message

from mpmpc_common.cdr_codec import ImuWriter, PoseStampedWriter, encode_tf_message
from mpmpc_common.command_auth import MessageSigner, claimed_epoch, new_key, signed_frame
from mpmpc_common.quaternion import quaternion_from_rpy
from mpmpc_common.ros_interface import DIAGNOSTICS, IMU, PLATFORM_POSE, SHIP_TRUE_POSE
from mpmpc_plant.tick_policy import TickPolicy
from mpmpc_recording import replay_cli
from mpmpc_recording.mcap_log import (
    RUN,
    McapLogWriter,
    RecordingError,
    message_definition,
    qos_profiles_yaml,
    read_recording,
)
from mpmpc_recording.recorder import TF, TF_MSG_TEXT, TF_TYPE, GraphRecording, RunFiles, run_metadata
from mpmpc_recording.recording import _mode
from mpmpc_recording.run_decoder import empty_samples, run_log
from mpmpc_recording.scene import sample_stamp

MS = 1_000_000
TOPICS = {IMU: ('sensor_msgs/msg/Imu', 'std_msgs/Header header\n'),
          SHIP_TRUE_POSE: ('geometry_msgs/msg/PoseStamped', 'std_msgs/Header header\n'),
          PLATFORM_POSE: ('geometry_msgs/msg/PoseStamped', 'std_msgs/Header header\n'),
          DIAGNOSTICS: ('diagnostic_msgs/msg/DiagnosticArray',
                        message_definition('diagnostic_msgs/msg/DiagnosticArray'))}
QOS = [{'history': 'keep_last', 'depth': 7, 'reliability': 'reliable', 'durability': 'volatile',
        'liveliness': 'automatic'}]


def controller_report(mode: str) -> bytes:
    status = DiagnosticStatus(name='stabilizer_controller', values=[KeyValue(key='mode', value=mode)])
    return serialize_message(DiagnosticArray(status=[status]))


class Ship:
    """A ship node's start: its own epoch on /imu (signed as the node signs)."""

    def __init__(self, key):
        self.sign = MessageSigner(key, IMU)
        self.writer = ImuWriter(signed_frame('ship'), [0.0] * 9, [0.0] * 9, [0.0] * 9)

    def imu(self, ns: int) -> bytes:
        return self.sign(self.writer.encode(ns, quaternion_from_rpy(0.01, 0.02)))


def test_the_recorder_files_each_run_of_the_launcher_apart_named_by_its_controllers_mode(tmp_path, params):
    key = new_key()
    first, second = Ship(key), Ship(key)            # mpc's graph, then mpmpc's: new nodes, new epochs
    assert claimed_epoch(first.imu(0)) != claimed_epoch(second.imu(0)) and claimed_epoch(b'\x00' * 40) is None
    meta = run_metadata(params, None, 'realtime', 'mpmpc-record')
    files = RunFiles(str(tmp_path / 'side.mcap'), TOPICS, lambda topic: QOS, meta)
    files.write(DIAGNOSTICS, controller_report('mpc'), 1)
    for k in range(3):
        files.write(IMU, first.imu(k * 10 * MS), 2 + k)
    assert files.paths == [str(tmp_path / 'side.mcap')]           # one run so far: the file asked for
    files.write(DIAGNOSTICS, controller_report('mpmpc'), 10)       # the next controller reports first
    late = first.imu(30 * MS)
    for k in range(4):
        files.write(IMU, second.imu(k * 10 * MS), 11 + k)
    files.write(IMU, late, 20)                                     # a late one of the first run
    files.close()
    assert files.paths == [str(tmp_path / 'side_mpc.mcap'), str(tmp_path / 'side_mpmpc.mcap')]
    assert not (tmp_path / 'side.mcap').exists() and files.problems == []
    for path, mode, imu in zip(files.paths, ('mpc', 'mpmpc'), (4, 4)):
        rec = read_recording(path)
        assert rec.complete and rec.metadata[RUN]['controller_mode'] == mode and _mode(rec, []) == mode
        assert len(rec.topics[IMU].data) == imu
    assert read_recording(files.paths[0]).topics[IMU].data[-1] == late


def test_an_old_imu_epoch_after_a_new_one_is_two_sources_not_two_runs(tmp_path, params):
    key = new_key()
    genuine, forger = Ship(key), Ship(key)
    files = RunFiles(str(tmp_path / 'run.mcap'), TOPICS, lambda topic: QOS, run_metadata(params, None, 'realtime', 't'))
    for k in range(12):
        files.write(IMU, genuine.imu(k * 10 * MS), k)
        files.write(IMU, forger.imu(k * 10 * MS + 6 * MS), k)
    files.close()
    assert len(files.problems) == 1 and 'two /imu sources at once' in files.problems[0]


def _recording_with_reports(path, modes, metadata_mode=None):
    log = McapLogWriter(str(path), 'test')
    if metadata_mode:
        log.add_metadata(RUN, {'controller_mode': metadata_mode})
    cid = log.add_channel(DIAGNOSTICS, *TOPICS[DIAGNOSTICS], qos_profiles_yaml(QOS))
    other = DiagnosticStatus(name='ship_sim', values=[KeyValue(key='mode', value='mpmpc')])     # not the controller
    log.write(cid, 0, 0, serialize_message(DiagnosticArray(status=[other])))
    for k, mode in enumerate(modes):
        log.write(cid, k + 1, k + 1, controller_report(mode))
    log.close()
    return read_recording(str(path))


def test_the_report_takes_the_mode_from_the_recording_and_never_assumes_mpmpc(tmp_path):
    assert _mode(_recording_with_reports(tmp_path / 'a.mcap', ['mpc', 'mpc']), []) == 'mpc'
    notes = []
    assert _mode(_recording_with_reports(tmp_path / 'b.mcap', ['mpc'], 'mpmpc'), notes) == 'mpc'   # what ran
    assert 'the controller reported mpc' in notes[0]
    assert _mode(_recording_with_reports(tmp_path / 'c.mcap', [], 'mpc'), []) == 'mpc'
    with pytest.raises(RecordingError, match='reported mpc and mpmpc'):
        _mode(_recording_with_reports(tmp_path / 'd.mcap', ['mpc', 'mpmpc']), [])
    with pytest.raises(RecordingError, match='no controller mode recorded'):
        _mode(_recording_with_reports(tmp_path / 'e.mcap', []), [])


def test_real_time_tf_pairs_the_plant_tick_with_the_ships_sample(tmp_path, params):
    """Real time the plant stamps its pose at its tick, plant.tick_lead_s before the ship's sample."""
    dt_ns = int(round(params['timing.sample_time_s'] * 1e9))
    ticks = TickPolicy(dt_ns, int(round(params['plant.tick_lead_s'] * 1e9)), 10 * dt_ns)
    pose = PoseStampedWriter('world')
    rec = GraphRecording(str(tmp_path / 'rt.mcap'), TOPICS, lambda topic: QOS, None, False, params)
    base = 1_798_215_000 * 10**9                           # a wall-clock grid point, displayed (k % 3 == 0)
    for k in range(7):
        ship = base + k * dt_ns
        tick = ticks.scheduled_ns(ship + dt_ns - 1)       # the tick that brings the legs to sample k + 1
        assert tick < ship + dt_ns and sample_stamp(tick, dt_ns) == ship + dt_ns
        rec.write(SHIP_TRUE_POSE, pose.encode(ship, (0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 1.0)), ship)
        rec.write(PLATFORM_POSE, pose.encode(tick, (0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)), tick)
    rec.close()
    read = read_recording(str(tmp_path / 'rt.mcap'))
    # Samples 1..6 paired (the ship's sample 0 has no tick before it here); 3 and 6 displayed, at the ship's stamp.
    assert read.topics[TF].publish_time.tolist() == [base + 3 * dt_ns, base + 6 * dt_ns]


@pytest.mark.graph
def test_replay_plays_what_a_recording_holds_and_names_what_is_not(tmp_path, ros_domain, capsys):
    path = tmp_path / 'plain.mcap'
    log = McapLogWriter(str(path), 'test')
    imu = log.add_channel(IMU, 'sensor_msgs/msg/Imu', message_definition('sensor_msgs/msg/Imu'),
                          qos_profiles_yaml(QOS))
    tf = log.add_channel(TF, TF_TYPE, message_definition(TF_TYPE, text=TF_MSG_TEXT), qos_profiles_yaml(QOS))
    writer = ImuWriter('ship', [0.0] * 9, [0.0] * 9, [0.0] * 9)
    for k in range(5):
        log.write(imu, k * 10 * MS, k * 10 * MS, writer.encode(k * 10 * MS, quaternion_from_rpy(0.0, 0.0)))
    log.write(tf, 0, 0, encode_tf_message(0, []))
    log.close()
    assert replay_cli.main([str(path), '--rate', '1000', '--wait', '0']) == 0
    err = capsys.readouterr().err
    [line] = [x for x in err.splitlines() if 'not played' in x]
    assert '/visualization/markers' in line and 'without --visualize' in line
    if replay_cli.installed(TF_TYPE):
        assert 'published 6 messages' in err
    else:
        assert f'/tf ({TF_TYPE})' in line and 'published 5 messages (/imu 5)' in err
    assert replay_cli.main([str(path), '--topics', '/forecast', '--wait', '0']) == 2     # nothing to play


def test_the_valve_command_scored_is_the_one_the_plant_applied(params):
    n = 5
    samples = empty_samples(n, 16)
    samples.truth[:] = 0.0
    samples.legs[:] = 1.0
    samples.valve[:] = 0.2                                  # on the topic, a forger's 0.9 won sample 2
    samples.valve[2] = 0.9
    samples.applied[1:] = 0.2                               # the plant's leg state k: the command of k - 1
    samples.applied[3] = 0.0                                # it held over 2 -> 3 (the forged one rejected)
    log = run_log(params, 'mpc', samples, slice(0, n), 0.0)
    np.testing.assert_array_equal(log.valve[:, 0], [0.2, 0.2, 0.0, 0.2, 0.2])   # last: no leg state after it
