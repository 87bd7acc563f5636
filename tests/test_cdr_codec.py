"""The hot-path CDR codecs against rclpy's own (de)serializer, and the array quaternion helpers.

Bytes are compared through rclpy's deserializer, never byte for byte: the
padding rclpy writes is not deterministic.
"""
from __future__ import annotations

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point, Pose, PoseStamped, Quaternion
from nav_msgs.msg import Path
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Header
from trajectory_msgs.msg import JointTrajectory

from mpmpc_common.cdr_codec import (
    DiagnosticArrayWriter,
    ImuWriter,
    JointStateWriter,
    JointTrajectoryWriter,
    PathWriter,
    PoseStampedWriter,
    read_diagnostic_values,
    read_imu_orientation,
    read_joint_command,
    read_joint_positions,
    read_joint_state,
    read_path_orientations,
    read_pose_stamped,
)
from mpmpc_common.quaternion import quaternion_from_rpy, quaternions_from_rpy, rpy_from_quaternion, rpy_from_quaternions

NS = 1_000_000_000


def stamp_ns(t: Time) -> int:
    return t.sec * NS + t.nanosec


@pytest.mark.parametrize('n_poses', [0, 1, 16])
@pytest.mark.parametrize('frame_id', ['', 'w', 'world', 'base_link_7'])
def test_path_writer_bytes_are_what_rclpy_reads(n_poses, frame_id):
    rng = np.random.default_rng(n_poses + len(frame_id))
    stamp = int(rng.integers(0, 2**31 - 1)) * NS + int(rng.integers(0, NS))
    pose_stamps = stamp + np.arange(1, n_poses + 1) * 10_000_000
    orientations = rng.normal(size=(n_poses, 4))
    writer = PathWriter(n_poses, frame_id)
    writer.encode(0, np.zeros(n_poses, dtype=np.int64), np.zeros((n_poses, 4)))  # a reused writer
    msg = deserialize_message(writer.encode(stamp, pose_stamps, orientations), Path)
    assert stamp_ns(msg.header.stamp) == stamp and msg.header.frame_id == frame_id
    assert len(msg.poses) == n_poses
    for pose, t, q in zip(msg.poses, pose_stamps, orientations):
        assert stamp_ns(pose.header.stamp) == t and pose.header.frame_id == frame_id
        o, p = pose.pose.orientation, pose.pose.position
        assert [o.x, o.y, o.z, o.w] == q.tolist()       # bit for bit
        assert [p.x, p.y, p.z] == [0.0, 0.0, 0.0]


def random_path(rng: np.random.Generator, n_poses: int, frame_length: int | None = None) -> Path:
    """A Path as any publisher may send it: frame ids of every length (or all ``frame_length`` long),
    positions set."""
    def header():
        length = int(rng.integers(0, 12)) if frame_length is None else frame_length
        return Header(stamp=Time(sec=int(rng.integers(0, 2**31 - 1)), nanosec=int(rng.integers(0, NS))),
                      frame_id='f' * length)
    return Path(header=header(), poses=[
        PoseStamped(header=header(), pose=Pose(position=Point(x=rng.normal(), y=rng.normal(), z=rng.normal()),
                                               orientation=Quaternion(x=rng.normal(), y=rng.normal(),
                                                                      z=rng.normal(), w=rng.normal())))
        for _ in range(n_poses)])


@pytest.mark.parametrize('seed, frame_length', [(seed, None) for seed in range(6)]
                         + [(6 + length, length) for length in range(12)])   # poses alike: read at once
def test_path_reader_reads_what_rclpy_writes(seed, frame_length):
    rng = np.random.default_rng(seed)
    msg = random_path(rng, int(rng.integers(0, 20)), frame_length)
    stamp, frame, orientations = read_path_orientations(serialize_message(msg))
    assert stamp == stamp_ns(msg.header.stamp) and frame == msg.header.frame_id.encode()
    expected = [[p.pose.orientation.x, p.pose.orientation.y, p.pose.orientation.z, p.pose.orientation.w]
                for p in msg.poses]
    assert orientations.shape == (len(msg.poses), 4) and orientations.tolist() == expected


def test_path_reader_refuses_what_is_not_a_path():
    data = PathWriter(16, 'world').encode(0, np.zeros(16, dtype=np.int64), np.zeros((16, 4)))
    count = 4 + 20                    # header: stamp 8, frame_id 4 + 6, padding 2
    assert data[count:count + 4] == (16).to_bytes(4, 'little')
    huge_frame_id = data[:12] + (2**30).to_bytes(4, 'little') + data[16:]
    last_nanosec = len(data) - (len(data) - count - 4) // 16 + 4     # in the last of the 16 poses, all alike
    late = data[:last_nanosec] + NS.to_bytes(4, 'little') + data[last_nanosec + 4:]
    for bad, why in [(b'', 'encapsulation'), (b'\x00\x00' + data[2:], 'little-endian'), (late, 'beyond a second'),
                     (data[:40], 'claims'), (data[:-8], 'truncated'), (huge_frame_id, 'truncated'),
                     (data[:count] + (2**31).to_bytes(4, 'little') + data[count + 4:], 'claims')]:
        with pytest.raises(ValueError, match=why):
            read_path_orientations(bad)


def test_path_round_trip_through_both_codecs():
    rng = np.random.default_rng(3)
    orientations = rng.normal(size=(16, 4))
    data = PathWriter(16, 'world').encode(42, 42 + np.arange(16), orientations)
    stamp, frame, back = read_path_orientations(data)
    assert stamp == 42 and frame == b'world' and np.array_equal(back, orientations)


@pytest.mark.parametrize('joints,points,frame_id', [(6, 16, ''), (2, 1, 'map'), (3, 0, 'abc')])
def test_joint_trajectory_writer_bytes_are_what_rclpy_reads(joints, points, frame_id):
    rng = np.random.default_rng(joints * points)
    names = [f'leg_{i}' * (i + 1) for i in range(joints)]      # names of several lengths
    times = [int(t) for t in rng.integers(0, 3 * NS, size=points)]
    positions = rng.normal(size=(points, joints))
    writer = JointTrajectoryWriter(names, times, frame_id)
    msg = deserialize_message(writer.encode(7 * NS + 5, positions), JointTrajectory)
    assert stamp_ns(msg.header.stamp) == 7 * NS + 5 and msg.header.frame_id == frame_id
    assert msg.joint_names == names and len(msg.points) == points
    for point, t, row in zip(msg.points, times, positions):
        assert point.positions.tolist() == row.tolist()
        assert stamp_ns(point.time_from_start) == t
        assert len(point.velocities) == len(point.accelerations) == len(point.effort) == 0


def test_array_quaternions_agree_with_the_float_functions():
    rng = np.random.default_rng(5)
    roll, pitch = rng.uniform(-1.5, 1.5, size=(2, 50))
    q = quaternions_from_rpy(roll, pitch)
    expected = np.array([quaternion_from_rpy(r, p) for r, p in zip(roll, pitch)])
    np.testing.assert_allclose(q, expected, rtol=0, atol=1e-15)
    cr, sr, cp, sp = np.cos(roll / 2), np.sin(roll / 2), np.cos(pitch / 2), np.sin(pitch / 2)
    assert q.tobytes() == np.stack((sr * cp, cr * sp, -sr * sp, cr * cp), axis=-1).tobytes()   # bit for bit
    assert quaternions_from_rpy(roll[:0], pitch[:0]).shape == (0, 4)
    assert quaternions_from_rpy(roll[0], pitch[0]).tolist() == q[0].tolist()
    rpy = rpy_from_quaternions(q)
    np.testing.assert_allclose(rpy, [rpy_from_quaternion(*row) for row in q], rtol=0, atol=1e-15)
    np.testing.assert_allclose(rpy[:, :2], np.stack((roll, pitch), axis=1), rtol=0, atol=1e-14)
    np.testing.assert_allclose(rpy[:, 2], 0.0, atol=1e-15)


def test_writers_return_independent_messages_and_refuse_stamps_time_cannot_hold():
    rng = np.random.default_rng(9)
    path = PathWriter(4, 'world')
    first = path.encode(1, np.arange(4), rng.normal(size=(4, 4)))
    kept = bytes(first)
    path.encode(2, np.arange(4) + 9, rng.normal(size=(4, 4)))
    assert first == kept                               # a later encode leaves an earlier message alone
    trajectory = JointTrajectoryWriter(['a', 'b'], [10, 20])
    first = trajectory.encode(1, np.ones((2, 2)))
    second = trajectory.encode(3, np.full((2, 2), 2.0))
    assert deserialize_message(first, JointTrajectory).points[1].positions.tolist() == [1.0, 1.0]
    assert deserialize_message(second, JointTrajectory).points[1].positions.tolist() == [2.0, 2.0]
    top = 2**31 * NS
    for stamp, pose_stamps in [(-1, np.zeros(4)), (0, np.array([0, 1, -1, 2])), (top, np.zeros(4)),
                               (0, np.array([0, 1, top, 2]))]:
        with pytest.raises(ValueError, match='2\\^31'):
            path.encode(stamp, pose_stamps, np.zeros((4, 4)))
    for stamp in (-1, top):
        with pytest.raises(ValueError, match='2\\^31'):
            trajectory.encode(stamp, np.zeros((2, 2)))
    last = top - 1                                     # the largest stamp Time holds
    msg = deserialize_message(trajectory.encode(last, np.zeros((2, 2))), JointTrajectory)
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (2**31 - 1, NS - 1)


def random_stamp(rng: np.random.Generator) -> int:
    return int(rng.integers(0, 2**31 - 1)) * NS + int(rng.integers(0, NS))


@pytest.mark.parametrize('frame_id', ['', 'b', 'base_link'])
def test_imu_writer_bytes_are_what_rclpy_reads(frame_id):
    rng = np.random.default_rng(len(frame_id))
    covariances = rng.normal(size=(3, 9))
    writer = ImuWriter(frame_id, *covariances)
    stamp, q = random_stamp(rng), rng.normal(size=4)
    writer.encode(0, np.zeros(4))                       # a reused writer
    msg = deserialize_message(writer.encode(stamp, q), Imu)
    assert stamp_ns(msg.header.stamp) == stamp and msg.header.frame_id == frame_id
    o = msg.orientation
    assert [o.x, o.y, o.z, o.w] == q.tolist()
    assert [msg.orientation_covariance.tolist(), msg.angular_velocity_covariance.tolist(),
            msg.linear_acceleration_covariance.tolist()] == covariances.tolist()
    for vector in (msg.angular_velocity, msg.linear_acceleration):
        assert [vector.x, vector.y, vector.z] == [0.0, 0.0, 0.0]
    with pytest.raises(ValueError, match='9 elements'):
        ImuWriter(frame_id, covariances[0], covariances[1], covariances[2][:8])


@pytest.mark.parametrize('seed', range(4))
def test_imu_reader_reads_what_rclpy_writes(seed):
    rng = np.random.default_rng(seed)
    msg = Imu(header=Header(stamp=Time(sec=int(rng.integers(0, 2**31 - 1)), nanosec=int(rng.integers(0, NS))),
                            frame_id='i' * int(rng.integers(0, 12))),
              orientation=Quaternion(x=rng.normal(), y=rng.normal(), z=rng.normal(), w=rng.normal()))
    msg.orientation_covariance = rng.normal(size=9)
    msg.angular_velocity.x = rng.normal()
    stamp, frame, q = read_imu_orientation(serialize_message(msg))
    o = msg.orientation
    assert stamp == stamp_ns(msg.header.stamp) and q == (o.x, o.y, o.z, o.w)
    assert frame == msg.header.frame_id.encode()


@pytest.mark.parametrize('frame_id', ['', 'world', 'map_frame'])
def test_pose_stamped_codec_against_rclpy(frame_id):
    rng = np.random.default_rng(len(frame_id))
    stamp, values = random_stamp(rng), rng.normal(size=7)
    msg = deserialize_message(PoseStampedWriter(frame_id).encode(stamp, values), PoseStamped)
    p, o = msg.pose.position, msg.pose.orientation
    assert stamp_ns(msg.header.stamp) == stamp and msg.header.frame_id == frame_id
    assert [p.x, p.y, p.z, o.x, o.y, o.z, o.w] == values.tolist()
    msg.header.frame_id += 'xyz'                       # any frame id from any publisher
    msg.pose.position.y = 4.5
    assert read_pose_stamped(serialize_message(msg)) == (stamp, frame_id.encode() + b'xyz',
                                                         (p.x, 4.5, p.z, o.x, o.y, o.z, o.w))


@pytest.mark.parametrize('fields', [('position', 'velocity'), ('effort',), ('position', 'velocity', 'effort'), ()])
@pytest.mark.parametrize('joints', [0, 1, 6])
def test_joint_state_writer_bytes_are_what_rclpy_reads(fields, joints):
    rng = np.random.default_rng(joints + len(fields))
    names = [f'leg_{i}' * (i + 1) for i in range(joints)]
    stamp, values = random_stamp(rng), rng.normal(size=(len(fields), joints))
    msg = deserialize_message(JointStateWriter(names, fields).encode(stamp, values), JointState)
    assert stamp_ns(msg.header.stamp) == stamp and msg.header.frame_id == '' and msg.name == names
    for field in JointStateWriter.FIELDS:
        expected = values[fields.index(field)].tolist() if field in fields else []
        assert getattr(msg, field).tolist() == expected


@pytest.mark.parametrize('seed', range(6))
def test_joint_state_reader_reads_what_rclpy_writes(seed):
    rng = np.random.default_rng(seed)
    msg = JointState(name=['j' * int(rng.integers(0, 9)) for _ in range(int(rng.integers(0, 8)))])
    msg.header.stamp = Time(sec=int(rng.integers(0, 2**31 - 1)), nanosec=int(rng.integers(0, NS)))
    msg.header.frame_id = 'f' * int(rng.integers(0, 5))
    for field in JointStateWriter.FIELDS:           # sequences of unrelated lengths, as any publisher may
        setattr(msg, field, rng.normal(size=int(rng.integers(0, 8))).tolist())
    stamp, position, velocity, effort = read_joint_state(serialize_message(msg))
    assert stamp == stamp_ns(msg.header.stamp)
    assert [position, velocity, effort] == [tuple(msg.position), tuple(msg.velocity), tuple(msg.effort)]
    assert read_joint_positions(serialize_message(msg)) == (
        stamp, msg.header.frame_id.encode(), tuple(n.encode() for n in msg.name), tuple(msg.position))


@pytest.mark.parametrize('width', [1, 66])
def test_joint_state_writer_fills_a_fixed_width_frame_id_from_its_tag(width):
    """The tag sees the stamp and exactly the efforts' bytes, and its bytes are the frame id rclpy reads."""
    rng = np.random.default_rng(width)
    writer = JointStateWriter([f'leg_{i}' for i in range(1, 7)], ('effort',), width)
    seen = []

    def tag(stamp_ns, effort):
        seen.append((stamp_ns, bytes(effort)))
        return bytes(rng.integers(0x30, 0x7b, width, dtype=np.uint8))
    for _ in range(3):
        stamp, u = random_stamp(rng), rng.normal(size=6)
        data = writer.encode(stamp, u, tag)
        msg = deserialize_message(data, JointState)
        assert seen[-1] == (stamp, u.astype('<f8').tobytes())
        assert msg.header.frame_id == data[16:16 + width].decode() and len(msg.header.frame_id) == width
        assert msg.effort.tolist() == u.tolist() and stamp_ns(msg.header.stamp) == stamp
    with pytest.raises(ValueError, match='needs a tag'):
        writer.encode(0, np.zeros(6))
    with pytest.raises(ValueError, match='needs a tag'):
        JointStateWriter(['a'], ('effort',)).encode(0, [0.0], tag)
    with pytest.raises(ValueError, match='tag of 2 bytes'):
        writer.encode(0, np.zeros(6), lambda *_: b'xx' * (width != 2) or b'xxx')


@pytest.mark.parametrize('seed', range(6))
def test_joint_command_reader_reads_what_rclpy_writes(seed):
    rng = np.random.default_rng(seed)
    msg = JointState(name=['j' * int(rng.integers(0, 9)) for _ in range(int(rng.integers(0, 8)))])
    msg.header.stamp = Time(sec=int(rng.integers(0, 2**31 - 1)), nanosec=int(rng.integers(0, NS)))
    msg.header.frame_id = 'f' * int(rng.integers(0, 70))
    for field in JointStateWriter.FIELDS:
        setattr(msg, field, rng.normal(size=int(rng.integers(0, 8))).tolist())
    stamp, frame_id, names, effort = read_joint_command(serialize_message(msg))
    assert (stamp, frame_id) == (stamp_ns(msg.header.stamp), msg.header.frame_id.encode())
    assert names == tuple(n.encode() for n in msg.name)
    assert np.frombuffer(effort, '<f8').tolist() == msg.effort.tolist()
    with pytest.raises(ValueError, match='truncated JointState'):
        read_joint_command(JointStateWriter(['a'], ('effort',)).encode(0, [1.0])[:-1])    # ends in its efforts


def test_readers_refuse_what_is_not_their_message():
    legs = JointStateWriter(['a', 'b'], ('position',)).encode(1, [1.0, 2.0])
    imu = ImuWriter('base_link', *np.zeros((3, 9))).encode(1, [0, 0, 0, 1])
    pose = PoseStampedWriter('world').encode(1, np.zeros(7))
    count = legs.rindex((2).to_bytes(4, 'little'))                     # of the positions (names come first)
    many = legs[:count] + (2**30).to_bytes(4, 'little') + legs[count + 4:]   # claims 2^30 positions
    for read, good, name in [(read_joint_state, legs, 'JointState'), (read_imu_orientation, imu, 'Imu'),
                             (read_pose_stamped, pose, 'PoseStamped'), (read_joint_positions, legs, 'JointState')]:
        read(good)
        for bad, why in [(b'', 'encapsulation'), (b'\x00\x00' + good[2:], 'little-endian'),
                         (good[:len(good) - 8], 'truncated'), (good[:10], 'truncated')]:
            with pytest.raises(ValueError, match=why) as err:
                read(bad)
            assert name in str(err.value)
    for read in (read_joint_state, read_joint_positions):
        with pytest.raises(ValueError, match='truncated JointState'):
            read(many)
    bad_nanosec = pose[:8] + NS.to_bytes(4, 'little') + pose[12:]       # (0 s, 1e9 ns) is no stamp
    with pytest.raises(ValueError, match='beyond a second'):
        read_pose_stamped(bad_nanosec)


def test_stamped_writers_check_their_values():
    with pytest.raises(ValueError, match='takes 12 values, got 6'):
        JointStateWriter(['a'] * 6, ('position', 'velocity')).encode(0, np.zeros(6))
    with pytest.raises(ValueError, match='takes 7 values'):
        PoseStampedWriter('world').encode(0, np.zeros(3))
    for fields in [('velocity', 'position'), ('force',)]:
        with pytest.raises(ValueError, match='in that order'):
            JointStateWriter(['a'], fields)
    for writer, n in [(ImuWriter('', *np.zeros((3, 9))), 4), (PoseStampedWriter('w'), 7)]:
        for stamp in (-1, 2**31 * NS):
            with pytest.raises(ValueError, match='2\\^31'):
                writer.encode(stamp, np.zeros(n))


@pytest.mark.parametrize('seed', range(4))
def test_diagnostic_array_writer_bytes_are_what_rclpy_reads(seed):
    rng = np.random.default_rng(seed)
    def text():      # any length, so every alignment after a string comes up; non-ASCII too
        return ''.join(rng.choice(list('abcé_0.-'), size=int(rng.integers(0, 9))))
    keys = [text() for _ in range(int(rng.integers(0, 5)))]
    name, hardware_id = text(), text()
    writer = DiagnosticArrayWriter(name, hardware_id, keys)
    stamp, message, values = random_stamp(rng), text(), [text() for _ in keys]
    level = [DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR, DiagnosticStatus.STALE][seed]
    msg = deserialize_message(writer.encode(stamp, level, message, values), DiagnosticArray)
    assert stamp_ns(msg.header.stamp) == stamp and msg.header.frame_id == '' and len(msg.status) == 1
    status = msg.status[0]
    assert (status.level, status.name, status.message, status.hardware_id) == (level, name, message, hardware_id)
    assert [(kv.key, kv.value) for kv in status.values] == list(zip(keys, values))
    with pytest.raises(ValueError, match='keys'):
        writer.encode(stamp, level, message, values + ['extra'])
    with pytest.raises(ValueError, match='one byte'):
        writer.encode(stamp, 1, message, values)
    with pytest.raises(ValueError, match='2\\^31'):
        writer.encode(-1, level, message, values)


@pytest.mark.parametrize('seed', range(4))
def test_diagnostic_values_reader_reads_what_rclpy_writes(seed):
    rng = np.random.default_rng(seed)
    def text():      # any length, so every alignment after a string comes up; non-ASCII too
        return ''.join(rng.choice(list('abcé_0.-'), size=int(rng.integers(0, 9))))
    status = DiagnosticStatus(level=DiagnosticStatus.WARN, name=text(), message=text(), hardware_id=text())
    status.values = [KeyValue(key=f'{text()}{i}', value=text()) for i in range(int(rng.integers(0, 6)))]
    msg = DiagnosticArray(status=[status, DiagnosticStatus(name='second')])
    msg.header.frame_id = text()
    assert read_diagnostic_values(serialize_message(msg)) == {kv.key: kv.value for kv in status.values}
    with pytest.raises(ValueError, match='without a status'):
        read_diagnostic_values(serialize_message(DiagnosticArray()))
    with pytest.raises(ValueError, match='truncated'):
        read_diagnostic_values(serialize_message(DiagnosticArray(status=[status]))[:-3])


def hot_path_messages(rng: np.random.Generator) -> list:
    """(reader, serialized message) of every hot-path reader, written by rclpy with random frame ids and names."""
    def header():
        return Header(stamp=Time(sec=int(rng.integers(0, 2**31 - 1)), nanosec=int(rng.integers(0, NS))),
                      frame_id='f' * int(rng.integers(0, 12)))
    imu = Imu(header=header(), orientation=Quaternion(x=rng.normal(), y=rng.normal(), z=rng.normal(), w=rng.normal()))
    pose = PoseStamped(header=header(), pose=Pose(orientation=Quaternion(x=rng.normal(), w=rng.normal())))
    legs = JointState(header=header(), name=['j' * int(rng.integers(0, 9)) for _ in range(int(rng.integers(0, 8)))])
    for field in JointStateWriter.FIELDS:
        setattr(legs, field, rng.normal(size=int(rng.integers(0, 8))).tolist())
    status = DiagnosticStatus(name='predictor', values=[KeyValue(key=f'k{i}', value='v' * i) for i in range(4)])
    state = DiagnosticArray(header=header(), status=[status])
    n_poses = int(rng.integers(1, 18))
    path = random_path(rng, n_poses, None if rng.random() < 0.5 else int(rng.integers(0, 12)))
    return [(read_imu_orientation, serialize_message(imu)), (read_pose_stamped, serialize_message(pose)),
            (read_joint_state, serialize_message(legs)), (read_joint_positions, serialize_message(legs)),
            (read_joint_command, serialize_message(legs)), (read_diagnostic_values, serialize_message(state)),
            (read_path_orientations, serialize_message(path))]


@pytest.mark.parametrize('seed', range(8))
def test_readers_refuse_every_truncation_with_a_value_error(seed):
    """Cut anywhere before its last field, a message is refused, and with ValueError only (the nodes count those)."""
    for read, data in hot_path_messages(np.random.default_rng(seed)):
        read(data)
        last = len(data) - (8 if read is not read_diagnostic_values else 1)    # inside the last field
        for end in range(last):
            with pytest.raises(ValueError):
                read(data[:end])


@pytest.mark.parametrize('seed', range(8))
def test_readers_take_garbage_with_a_value_error_or_a_reading(seed):
    """Random bytes overwritten anywhere: a reading or ValueError, never another exception; memoryviews and
    bytearrays read as the same bytes do."""
    rng = np.random.default_rng(100 + seed)
    for read, data in hot_path_messages(rng):
        for _ in range(200):
            bad = bytearray(data)
            for i in rng.integers(0, len(bad), size=int(rng.integers(1, 4))):
                bad[i] = int(rng.choice([0, 1, 8, 255, int(rng.integers(0, 256))]))
            try:
                reading = read(bytes(bad))
            except ValueError:
                continue
            again = read(memoryview(bad))
            assert repr(again) == repr(reading) and repr(read(bad)) == repr(reading)


def test_path_reader_goes_pose_by_pose_where_poses_differ():
    """Poses laid out unlike the first (another frame id length, a bad stamp) are read or refused one by one."""
    rng = np.random.default_rng(11)
    msg = random_path(rng, 12, 4)
    msg.poses[7].header.frame_id = 'longer_frame'
    stamp, _, orientations = read_path_orientations(serialize_message(msg))
    assert orientations.tolist() == [[p.pose.orientation.x, p.pose.orientation.y, p.pose.orientation.z,
                                      p.pose.orientation.w] for p in msg.poses]
    data = bytearray(PathWriter(5, 'world').encode(0, np.arange(5), np.zeros((5, 4))))
    pose_2_nanosec = 4 + 24 + 2 * 80 + 4             # the poses start at 24 and take 80 bytes each
    assert data[pose_2_nanosec:pose_2_nanosec + 4] == (2).to_bytes(4, 'little')
    data[pose_2_nanosec:pose_2_nanosec + 4] = NS.to_bytes(4, 'little')
    with pytest.raises(ValueError, match='beyond a second'):
        read_path_orientations(bytes(data))


def test_writers_take_values_as_sequences_arrays_or_numbers_alike():
    """The struct fast path (a list or tuple of floats) writes what the numpy path writes, and refuses alike."""
    writer = PoseStampedWriter('world')
    values = np.linspace(-1.0, 1.0, 7)
    expected = writer.encode(5, values)
    for same in (values.tolist(), tuple(values), values.reshape(7, 1), [np.float64(v) for v in values],
                 [str(v) for v in values.tolist()]):
        assert writer.encode(5, same) == expected
    assert writer.encode(5, [1, 2, 3, 4, 5, 6, True]) == writer.encode(5, np.array([1, 2, 3, 4, 5, 6, 1.0]))
    for wrong in ([0.0] * 6, (0.0,) * 8, [[0.0] * 6]):
        with pytest.raises(ValueError, match='takes 7 values'):
            writer.encode(5, wrong)
    with pytest.raises(ValueError):
        writer.encode(5, ['x'] * 7)
    assert writer.encode(5, values) == expected            # a refused encode leaves the next one whole
    path = PathWriter(3, 'w')
    for stamps in ([1, 2], np.zeros((3, 2), dtype=np.int64)):
        with pytest.raises(ValueError):
            path.encode(0, stamps, np.zeros((3, 4)))
    with pytest.raises(ValueError, match='takes 12 values'):
        path.encode(0, [1, 2, 3], np.zeros((3, 3)))
    assert PathWriter(0, 'w').encode(7, [], []) == PathWriter(0, 'w').encode(7, np.empty(0, dtype=np.int64),
                                                                             np.empty((0, 4)))
