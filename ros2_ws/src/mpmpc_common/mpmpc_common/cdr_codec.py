"""The 100 Hz chain's bulky messages as CDR bytes, without rclpy message objects.

rclpy turns every message into a tree of Python objects and back: publishing a
16-pose ``nav_msgs/Path`` costs ~60 us and taking it ~290 us, most of the
chain's compute in a 10 ms step. The writers here fill the fields that change
into a serialized template with numpy; the reader takes only what the
controller needs. The bytes are the ones rmw_fastrtps_cpp exchanges (plain
CDR, XCDR1: a 4-byte encapsulation header, then the body with every primitive
aligned to its size relative to the body's start), so the topics keep their
standard types and every ROS tool reads them. Tests check both directions
against rclpy's own serializer.

Pure Python + numpy: no rclpy import.
"""
from __future__ import annotations

import struct
from typing import Sequence

import numpy as np

_LITTLE_ENDIAN_HEADER = b'\x00\x01\x00\x00'   # CDR_LE, no options
_NS = 1_000_000_000
_MAX_STAMP_NS = 2**31 * _NS                   # builtin_interfaces/Time: int32 seconds


def _check_stamps(stamps_ns: np.ndarray, what: str) -> None:
    """ROS stamps written here are non-negative and fit Time's int32 seconds."""
    if stamps_ns.size and not (stamps_ns.min() >= 0 and stamps_ns.max() < _MAX_STAMP_NS):
        raise ValueError(f'{what} must lie in [0, 2^31) s, got {stamps_ns.min()} .. {stamps_ns.max()} ns')


class _Template:
    """A CDR body built once, remembering where the fields that change will go."""

    def __init__(self):
        self.body = bytearray()

    def _put(self, fmt: str, value) -> int:
        size = struct.calcsize(fmt)
        self.body += bytes(-len(self.body) % size)
        offset = len(self.body)
        self.body += struct.pack('<' + fmt, value)
        return offset

    def u32(self, value: int = 0) -> int:
        return self._put('I', value)

    def f64(self, value: float = 0.0) -> int:
        return self._put('d', value)

    def time(self, ns: int = 0) -> int:
        """builtin_interfaces/Time (int32 sec, uint32 nanosec); returns the offset of ``sec``."""
        offset = self._put('i', ns // _NS)
        self.u32(ns % _NS)
        return offset

    def string(self, text: str) -> None:
        data = text.encode() + b'\x00'
        self.u32(len(data))
        self.body += data

    def header(self, frame_id: str) -> int:
        """std_msgs/Header; returns the offset of its stamp."""
        offset = self.time()
        self.string(frame_id)
        return offset

    def message(self) -> tuple[bytearray, np.ndarray, np.ndarray]:
        """The whole serialized message and its body viewed as uint32 and as float64 words."""
        buffer = bytearray(_LITTLE_ENDIAN_HEADER) + self.body
        words = np.frombuffer(buffer, dtype='<u4', offset=4, count=len(self.body) // 4)
        doubles = np.frombuffer(buffer, dtype='<f8', offset=4, count=len(self.body) // 8)
        return buffer, words, doubles


class PathWriter:
    """Serializes ``nav_msgs/Path`` messages of ``n_poses`` poses (orientation only).

    Every pose and the path share ``frame_id``; positions are zero.

    Parameters
    ----------
    n_poses : int
    frame_id : str
    """

    def __init__(self, n_poses: int, frame_id: str):
        t = _Template()
        header = t.header(frame_id)
        t.u32(n_poses)
        stamps, quaternions = [], []
        for _ in range(n_poses):
            stamps.append(t.header(frame_id))
            for _ in range(3):
                t.f64()                                 # position
            quaternions.append([t.f64() for _ in range(3)] + [t.f64(1.0)])
        self.n_poses = n_poses
        self._buffer, self._words, self._doubles = t.message()
        self._header = header // 4
        self._pose_secs = np.array(stamps, dtype=np.intp) // 4
        self._quaternions = np.array(quaternions, dtype=np.intp).ravel() // 8

    def encode(self, stamp_ns: int, pose_stamps_ns: np.ndarray, orientations: np.ndarray) -> bytes:
        """One serialized message.

        Parameters
        ----------
        stamp_ns : int
            The path's header stamp [ns].
        pose_stamps_ns : ndarray, shape (n_poses,)
            Each pose's stamp [ns].
        orientations : ndarray, shape (n_poses, 4)
            Unit quaternions (x, y, z, w).

        Raises
        ------
        ValueError
            A stamp below zero or from 2^31 s on.
        """
        stamps = np.asarray(pose_stamps_ns, dtype=np.int64)
        _check_stamps(np.array([stamp_ns, *stamps.tolist()], dtype=np.int64), 'stamps')
        self._words[self._header:self._header + 2] = divmod(int(stamp_ns), _NS)
        self._words[self._pose_secs] = stamps // _NS
        self._words[self._pose_secs + 1] = stamps % _NS
        self._doubles[self._quaternions] = np.asarray(orientations, dtype=float).ravel()
        return bytes(self._buffer)


class JointTrajectoryWriter:
    """Serializes ``trajectory_msgs/JointTrajectory`` messages of fixed shape (positions only).

    Parameters
    ----------
    joint_names : sequence of str
    times_from_start_ns : sequence of int
        Each point's ``time_from_start`` [ns]; their number is the number of points.
    frame_id : str
    """

    def __init__(self, joint_names: Sequence[str], times_from_start_ns: Sequence[int], frame_id: str = ''):
        t = _Template()
        header = t.header(frame_id)
        t.u32(len(joint_names))
        for name in joint_names:
            t.string(name)
        t.u32(len(times_from_start_ns))
        positions = []
        for ns in times_from_start_ns:
            t.u32(len(joint_names))
            positions.append([t.f64() for _ in joint_names])
            for _ in range(3):
                t.u32(0)                                # velocities, accelerations, effort: empty
            t.time(ns)                                  # builtin_interfaces/Duration has Time's layout
        self.shape = (len(times_from_start_ns), len(joint_names))
        self._buffer, self._words, self._doubles = t.message()
        self._header = header // 4
        self._positions = np.array(positions, dtype=np.intp).reshape(self.shape) // 8

    def encode(self, stamp_ns: int, positions: np.ndarray) -> bytes:
        """One serialized message; ``positions`` has shape (n_points, n_joints).

        Raises
        ------
        ValueError
            A stamp below zero or from 2^31 s on.
        """
        _check_stamps(np.array([stamp_ns], dtype=np.int64), 'stamp')
        self._words[self._header:self._header + 2] = divmod(int(stamp_ns), _NS)
        self._doubles[self._positions] = positions
        return bytes(self._buffer)


class CdrReader:
    """Reads fields of a serialized message in order, without building message objects.

    Either byte order (byte 1 of the encapsulation odd: little endian); every
    field aligned to its size counted from the end of the encapsulation.
    Truncated data raises ``struct.error``.
    """

    __slots__ = ('buf', 'off', 'order')

    def __init__(self, data: bytes):
        self.buf, self.off, self.order = data, 4, '<' if data[1] & 1 else '>'

    def u32(self) -> int:
        self.off += -(self.off - 4) % 4
        (value,) = struct.unpack_from(self.order + 'I', self.buf, self.off)
        self.off += 4
        return value

    def header(self) -> int:
        """std_msgs/Header: its stamp [ns]; the frame id is skipped."""
        self.off += -(self.off - 4) % 4
        sec, nanosec = struct.unpack_from(self.order + 'iI', self.buf, self.off)
        self.off += 8
        length = self.u32()                            # frame_id: length (with its NUL), bytes
        self.off += length
        return sec * _NS + nanosec

    def doubles(self, count: int) -> tuple:
        if not count:                                  # no elements, no padding
            return ()
        self.off += -(self.off - 4) % 8
        values = struct.unpack_from(f'{self.order}{count}d', self.buf, self.off)
        self.off += 8 * count
        return values

    def double_sequence(self) -> tuple:
        return self.doubles(self.u32())

    def skip_strings(self) -> None:
        for _ in range(self.u32()):
            length = self.u32()
            self.off += length


def read_path_orientations(data: bytes) -> tuple[int, np.ndarray]:
    """Header stamp and pose orientations of a serialized ``nav_msgs/Path``.

    Reads any little-endian Path (frame ids of any length); rmw_fastrtps_cpp
    writes the host's byte order, little endian on every platform ROS 2 Jazzy supports.

    Returns
    -------
    stamp_ns : int
    orientations : ndarray, shape (n_poses, 4)
        Quaternions (x, y, z, w).

    Raises
    ------
    ValueError
        Bytes that are not a complete little-endian serialized Path.
    """
    if data[:2] != _LITTLE_ENDIAN_HEADER[:2]:
        raise ValueError('not a little-endian plain CDR message (encapsulation header '
                         f'{bytes(data[:2]).hex() or "missing"})')
    cdr = CdrReader(data)
    try:
        stamp = cdr.header()
        n = cdr.u32()
        if n * 72 > len(data) - cdr.off:            # each pose takes at least 72 bytes
            raise ValueError(f'Path claims {n} poses in {len(data)} bytes')
        out = np.empty((n, 4))
        for i in range(n):
            cdr.header()
            out[i] = cdr.doubles(7)[3:]              # position, then the orientation
    except struct.error as exc:
        raise ValueError(f'truncated Path message: {exc}') from None
    return stamp, out
