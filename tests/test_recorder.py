"""GraphRecording, the recorder without its node: log times, channels, /tf and the end record."""
from __future__ import annotations

import json

import numpy as np
from mcap.reader import make_reader

from mpmpc_common.cdr_codec import ImuWriter, PoseStampedWriter
from mpmpc_common.quaternion import quaternion_from_rpy
from mpmpc_common.ros_interface import CLOCK, IMU, PLATFORM_POSE, SHIP_TRUE_POSE
from mpmpc_recording.mcap_log import END, RUN, read_recording
from mpmpc_recording.recorder import TF, TF_STATIC, GraphRecording, record_paths, run_metadata

MS = 1_000_000
TOPICS = {CLOCK: ('rosgraph_msgs/msg/Clock', 'builtin_interfaces/Time clock\n'),
          IMU: ('sensor_msgs/msg/Imu', 'std_msgs/Header header\n'),
          SHIP_TRUE_POSE: ('geometry_msgs/msg/PoseStamped', 'std_msgs/Header header\n'),
          PLATFORM_POSE: ('geometry_msgs/msg/PoseStamped', 'std_msgs/Header header\n')}
QOS = [{'history': 'keep_last', 'depth': 7, 'reliability': 'reliable', 'durability': 'volatile',
        'liveliness': 'automatic'}]
IMU_WRITER = ImuWriter('ship', [0.0] * 9, [0.0] * 9, [0.0] * 9)
POSE_WRITER = PoseStampedWriter('world')


def clock(ns: int) -> bytes:
    """A serialized rosgraph_msgs/Clock: CDR header, then a Time (int32 s, uint32 ns)."""
    return b'\x00\x01\x00\x00' + np.array([ns // 1_000_000_000], '<i4').tobytes() + \
        np.array([ns % 1_000_000_000], '<u4').tobytes()


def imu(ns: int) -> bytes:
    return IMU_WRITER.encode(ns, quaternion_from_rpy(0.01, 0.02))


def pose(ns: int, z: float = 0.0) -> bytes:
    return POSE_WRITER.encode(ns, (0.0, 0.0, z, *quaternion_from_rpy(0.01, 0.0)))


def recording(tmp_path, sim_time: bool, params=None, metadata=None):
    asked = []

    def offered(topic):
        asked.append(topic)
        return QOS
    path = tmp_path / 'run.mcap'
    return GraphRecording(str(path), TOPICS, offered, metadata, sim_time, params), path, asked


def test_sim_time_logs_at_the_latest_clock_plus_the_offset_and_publishes_at_the_stamp(tmp_path, params):
    meta = run_metadata(params, 'mpmpc', 'lockstep', 'test')
    offset = int(meta[RUN]['log_time_offset_ns'])
    rec, path, _ = recording(tmp_path, sim_time=True, metadata=meta)
    rec.write(CLOCK, clock(30 * MS), wall_ns=5)
    rec.write(IMU, imu(20 * MS), wall_ns=6)               # stamped a sample behind the clock
    rec.write(CLOCK, clock(40 * MS), wall_ns=7)
    rec.close()
    read = read_recording(str(path))
    np.testing.assert_array_equal(read.topics[CLOCK].log_time, [offset + 30 * MS, offset + 40 * MS])
    np.testing.assert_array_equal(read.topics[IMU].log_time, [offset + 30 * MS])
    np.testing.assert_array_equal(read.topics[IMU].publish_time, [20 * MS])
    assert offset % 1_000_000_000 == 0 and offset > 0


def test_wall_time_logs_at_arrival_and_counts_what_it_wrote(tmp_path):
    rec, path, asked = recording(tmp_path, sim_time=False)
    for k, wall in enumerate((1_000, 2_000, 3_500)):
        rec.write(IMU, imu(k * 10 * MS), wall_ns=wall)
    rec.close()
    rec.write(IMU, imu(40 * MS), wall_ns=4_000)          # after close: nothing
    read = read_recording(str(path))
    assert read.complete
    np.testing.assert_array_equal(read.topics[IMU].log_time, [1_000, 2_000, 3_500])
    end = read.metadata[END]
    assert json.loads(end['messages'])[IMU] == 3 == len(read.topics[IMU].data)
    assert (end['first_imu_wall_ns'], end['last_imu_wall_ns']) == ('1000', '3500')
    assert asked == [IMU]                                 # the QoS is asked once, at the first message
    with open(path, 'rb') as f:
        [channel] = make_reader(f).get_summary().channels.values()
    assert 'depth: 7' in channel.metadata['offered_qos_profiles']


def test_tf_once_both_poses_of_a_displayed_sample_are_in_tf_static_before_the_first(tmp_path, params):
    rec, path, _ = recording(tmp_path, sim_time=False, params=params)
    dt_ns = int(round(params['timing.sample_time_s'] * 1e9))
    rec.write(SHIP_TRUE_POSE, pose(0), wall_ns=1)
    assert rec.counts[TF] == rec.counts[TF_STATIC] == 0
    rec.write(PLATFORM_POSE, pose(0, 1.0), wall_ns=2)
    assert rec.counts[TF] == rec.counts[TF_STATIC] == 1
    rec.write(PLATFORM_POSE, pose(dt_ns, 1.0), wall_ns=3)     # off the display grid (30 Hz of 100 Hz)
    rec.write(SHIP_TRUE_POSE, pose(dt_ns), wall_ns=4)
    rec.write(PLATFORM_POSE, pose(3 * dt_ns, 1.0), wall_ns=5)
    rec.write(SHIP_TRUE_POSE, pose(3 * dt_ns)[:30], wall_ns=6)    # truncated: recorded, no frame of it
    assert rec.counts[TF] == 1 and rec.counts[SHIP_TRUE_POSE] == 3
    rec.close()
    read = read_recording(str(path))
    assert len(read.topics[TF].data) == len(read.topics[TF_STATIC].data) == 1
    np.testing.assert_array_equal(read.topics[TF].publish_time, [0])


def test_record_paths_one_file_per_mode():
    assert record_paths('out/run.mcap', ('mpmpc',)) == {'mpmpc': 'out/run.mcap'}
    assert record_paths('out/run.mcap', ('mpc', 'mpmpc')) == {'mpc': 'out/run_mpc.mcap', 'mpmpc': 'out/run_mpmpc.mcap'}
    assert record_paths('out/run', ('mpc', 'mpmpc'))['mpc'] == 'out/run_mpc.mcap'
