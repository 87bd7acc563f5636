"""The 100 Hz chain's messages as CDR bytes, without rclpy message objects.

rclpy turns every message into a tree of Python objects and back: publishing a
16-pose ``nav_msgs/Path`` costs ~60 us and taking it ~290 us, most of the
chain's compute in a 10 ms step; even an ``Imu`` or a ``JointState`` costs
30-60 us per hop against 13-15 us as bytes. The writers here fill the fields
that change into a serialized template (precompiled ``struct`` formats, numpy
for arrays); the readers take only what the nodes need. The bytes are the ones
rmw_fastrtps_cpp exchanges (plain CDR, XCDR1: a 4-byte encapsulation header,
then the body with every primitive aligned to its size relative to the body's
start), so the topics keep their standard types and every ROS tool reads them.
Tests check both directions against rclpy's own serializer.

Pure Python + numpy: no rclpy import.
"""
from __future__ import annotations

import functools
import struct
from typing import Callable, Sequence

import numpy as np

_LITTLE_ENDIAN_HEADER = b'\x00\x01\x00\x00'   # CDR_LE, no options
_LITTLE_ENDIAN = _LITTLE_ENDIAN_HEADER[:2]
_NS = 1_000_000_000
_MAX_STAMP_NS = 2**31 * _NS                   # builtin_interfaces/Time: int32 seconds
# Precompiled: a format string is parsed (and looked up in struct's cache) on every call otherwise.
_U32 = struct.Struct('<I')
_TIME = struct.Struct('<iI')                  # builtin_interfaces/Time: sec, nanosec
# The hot readers' runs of doubles: a pose, the six legs, an Imu after its header.
_DOUBLES = {n: struct.Struct(f'<{n}d') for n in (7, 6, 4 + 9 + 3 + 9 + 3 + 9)}


def _check_stamp(stamp_ns: int) -> None:
    """A header stamp written here is non-negative and fits Time's int32 seconds."""
    if not 0 <= stamp_ns < _MAX_STAMP_NS:
        raise ValueError(f'stamp must lie in [0, 2^31) s, got {stamp_ns} ns')


def _check_stamps(stamps_ns: np.ndarray, what: str) -> None:
    """ROS stamps written here are non-negative and fit Time's int32 seconds."""
    values = stamps_ns.ravel().tolist()                # a few stamps: Python's min and max beat numpy's
    if values and not (0 <= min(values) and max(values) < _MAX_STAMP_NS):
        raise ValueError(f'{what} must lie in [0, 2^31) s, got {min(values)} .. {max(values)} ns')


def _cdr_string(text: str) -> bytes:
    """A CDR string: uint32 length with the NUL, the UTF-8 bytes, the NUL."""
    data = text.encode() + b'\x00'
    return struct.pack('<I', len(data)) + data


def _padded_string(text: str) -> bytes:
    """A CDR string and the padding after it, up to the next 4-aligned field (the string starting 4-aligned)."""
    data = text.encode()
    return _U32.pack(len(data) + 1) + data + _NUL_PADDED[len(data) % 4]


_NUL_PADDED = [b'\x00' + bytes(-(n + 1) % 4) for n in range(4)]   # the NUL after n mod 4 bytes, then padding


class _Template:
    """A CDR body built once, remembering where the fields that change will go."""

    def __init__(self):
        self.body = bytearray()

    def _align(self, size: int) -> None:
        self.body += bytes(-len(self.body) % size)

    def _put(self, fmt: str, value) -> int:
        self._align(struct.calcsize(fmt))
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

    def byte(self, value: bytes) -> None:
        self.body += value

    def string(self, text: str) -> None:
        self._align(4)
        self.body += _cdr_string(text)

    def strings(self, texts: Sequence[str]) -> None:
        """A sequence of strings: their count, then each."""
        self.u32(len(texts))
        for text in texts:
            self.string(text)

    def header(self, frame_id: str, stamp_ns: int = 0) -> int:
        """std_msgs/Header; returns the offset of its stamp."""
        offset = self.time(stamp_ns)
        self.string(frame_id)
        return offset

    def message(self) -> bytearray:
        """The whole serialized message."""
        return bytearray(_LITTLE_ENDIAN_HEADER) + self.body


class StampedWriter:
    """Serializes messages of one fixed layout whose header stamp and some doubles change.

    The subclasses lay out a message type once; ``encode`` then writes a stamp
    and the values into the template.
    """

    def __init__(self, template: _Template, header: int, slots: Sequence[int]):
        self._buffer = template.message()
        self._stamp_at = 4 + header
        self._doubles = np.frombuffer(self._buffer, dtype='<f8', offset=4, count=len(template.body) // 8)
        self._slots = np.asarray(slots, dtype=np.intp) // 8
        self.size = len(self._slots)
        # Values in one run of doubles (Imu, PoseStamped, a JointState of one field): a list or tuple of
        # them is packed by one precompiled struct, ~5x cheaper than through numpy.
        contiguous = self.size > 0 and bool((np.diff(self._slots) == 1).all())
        self._pack_values = struct.Struct(f'<{self.size}d').pack_into if contiguous else None
        self._values_at = 4 + 8 * int(self._slots[0]) if contiguous else 0

    def encode(self, stamp_ns: int, values) -> bytes:
        """One serialized message: header stamp [ns] and the ``size`` values, in the layout's order.

        Raises
        ------
        ValueError
            A stamp below zero or from 2^31 s on, or not ``size`` values.
        """
        self._fill(stamp_ns, values)
        return bytes(self._buffer)

    def _fill(self, stamp_ns: int, values) -> None:
        _check_stamp(stamp_ns)
        if self._pack_values is not None and type(values) in (list, tuple) and len(values) == self.size:
            try:
                self._pack_values(self._buffer, self._values_at, *values)
            except struct.error:                    # not all numbers: numpy converts or refuses them
                self._fill_array(values)
        else:
            self._fill_array(values)
        _TIME.pack_into(self._buffer, self._stamp_at, *divmod(int(stamp_ns), _NS))

    def _fill_array(self, values) -> None:
        values = np.asarray(values, dtype=float).ravel()
        if values.size != self.size:
            raise ValueError(f'{type(self).__name__} takes {self.size} values, got {values.size}')
        self._doubles[self._slots] = values


class ImuWriter(StampedWriter):
    """``sensor_msgs/Imu`` with only the orientation changing: values are (x, y, z, w).

    Parameters
    ----------
    frame_id : str
    orientation_covariance, angular_velocity_covariance, linear_acceleration_covariance : sequence of 9 float
        Row-major 3x3; a first element of -1 says "not provided" (sensor_msgs convention).
    """

    def __init__(self, frame_id: str, orientation_covariance: Sequence[float],
                 angular_velocity_covariance: Sequence[float], linear_acceleration_covariance: Sequence[float]):
        covariances = (orientation_covariance, angular_velocity_covariance, linear_acceleration_covariance)
        if any(len(c) != 9 for c in covariances):
            raise ValueError(f'each covariance has 9 elements, got {[len(c) for c in covariances]}')
        t = _Template()
        header = t.header(frame_id)
        orientation = [t.f64() for _ in range(3)] + [t.f64(1.0)]
        for i, covariance in enumerate(covariances):
            if i:
                for _ in range(3):
                    t.f64()                             # angular velocity, linear acceleration: zero
            for value in covariance:
                t.f64(float(value))
        super().__init__(t, header, orientation)


class PoseStampedWriter(StampedWriter):
    """``geometry_msgs/PoseStamped``: values are position (x, y, z) then orientation (x, y, z, w)."""

    def __init__(self, frame_id: str):
        t = _Template()
        header = t.header(frame_id)
        super().__init__(t, header, [t.f64() for _ in range(6)] + [t.f64(1.0)])


class JointStateWriter(StampedWriter):
    """``sensor_msgs/JointState`` with fixed joints: values are each of ``fields`` for every joint.

    Parameters
    ----------
    joint_names : sequence of str
    fields : sequence of str
        Which of 'position', 'velocity', 'effort' are filled, in that order;
        the others are sent empty.
    frame_id_width : int
        0: the frame id ``frame_id``. Otherwise every message's frame id has this many
        ASCII bytes, which ``encode`` takes from its ``tag`` (a command's
        signature: :mod:`mpmpc_common.command_auth`), written in place.
    """

    FIELDS = ('position', 'velocity', 'effort')

    def __init__(self, joint_names: Sequence[str], fields: Sequence[str], frame_id_width: int = 0,
                 frame_id: str = ''):
        unknown = set(fields) - set(self.FIELDS)
        if unknown or list(fields) != [f for f in self.FIELDS if f in fields]:
            raise ValueError(f'fields are some of {self.FIELDS} in that order, got {tuple(fields)}')
        t = _Template()
        header = t.header('0' * frame_id_width if frame_id_width else frame_id)
        self._frame = slice(4 + header + 12, 4 + header + 12 + frame_id_width)   # after sec, nanosec, length
        t.strings(joint_names)
        slots = []
        for field in self.FIELDS:
            count = len(joint_names) if field in fields else 0
            t.u32(count)
            slots += [t.f64() for _ in range(count)]
        super().__init__(t, header, slots)
        self.frame_id_width = frame_id_width
        # The filled values' bytes (contiguous when one field is filled), as a tag signs them.
        first, last = (slots[0], slots[-1] + 8) if slots else (0, 0)
        self._values_view = memoryview(self._buffer)[4 + first:4 + last]

    def encode(self, stamp_ns: int, values, tag: Callable[[int, memoryview], bytes] | None = None) -> bytes:
        """One serialized message; with a frame id width, ``tag(stamp_ns, values' bytes)`` gives the frame id.

        The values' bytes are the message's from the first filled value to the
        last (little-endian float64; with one field filled, exactly its values).

        Raises
        ------
        ValueError
            A stamp below zero or from 2^31 s on, not ``size`` values, a tag
            given or missing against the frame id width, or a tag of another width.
        """
        if (tag is None) != (self.frame_id_width == 0):
            raise ValueError(f'a frame id of {self.frame_id_width} bytes needs a tag, and only then')
        if tag is None:
            return super().encode(stamp_ns, values)
        self._fill(stamp_ns, values)
        frame_id = tag(stamp_ns, self._values_view)
        if len(frame_id) != self.frame_id_width:
            raise ValueError(f'tag of {len(frame_id)} bytes for a frame id of {self.frame_id_width}')
        self._buffer[self._frame] = frame_id
        return bytes(self._buffer)


class JointTrajectoryWriter(StampedWriter):
    """``trajectory_msgs/JointTrajectory`` of fixed shape (positions only).

    Values are the positions, shape (n_points, n_joints).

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
        t.strings(joint_names)
        t.u32(len(times_from_start_ns))
        positions = []
        for ns in times_from_start_ns:
            t.u32(len(joint_names))
            positions += [t.f64() for _ in joint_names]
            for _ in range(3):
                t.u32(0)                                # velocities, accelerations, effort: empty
            t.time(ns)                                  # builtin_interfaces/Duration has Time's layout
        self.shape = (len(times_from_start_ns), len(joint_names))
        super().__init__(t, header, positions)


class PathWriter(StampedWriter):
    """Serializes ``nav_msgs/Path`` messages of ``n_poses`` poses (orientation only).

    Every pose and the path share ``frame_id``; positions are zero.

    Parameters
    ----------
    n_poses : int
    frame_id : str
    header_frame_id : str, optional
        The path's own frame id, if not ``frame_id`` (a signed path's: :mod:`mpmpc_common.command_auth`).
    """

    def __init__(self, n_poses: int, frame_id: str, header_frame_id: str | None = None):
        t = _Template()
        header = t.header(frame_id if header_frame_id is None else header_frame_id)
        t.u32(n_poses)
        stamps, quaternions = [], []
        for _ in range(n_poses):
            stamps.append(t.header(frame_id))
            for _ in range(3):
                t.f64()                                 # position
            quaternions += [t.f64() for _ in range(3)] + [t.f64(1.0)]
        self.n_poses = n_poses
        super().__init__(t, header, quaternions)
        self._words = np.frombuffer(self._buffer, dtype='<u4', offset=4, count=len(t.body) // 4)
        secs = np.array(stamps, dtype=np.intp) // 4
        self._stamp_words = np.stack((secs, secs + 1), axis=1)     # (n_poses, 2): sec, nanosec
        self._stamp_values = np.empty((n_poses, 2), dtype=np.int64)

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
        _check_stamps(stamps, 'pose stamps')
        secs_nanosecs = self._stamp_values
        np.divmod(stamps, _NS, out=(secs_nanosecs[:, 0], secs_nanosecs[:, 1]))
        self._words[self._stamp_words] = secs_nanosecs
        return super().encode(stamp_ns, orientations)


class DiagnosticArrayWriter:
    """Serializes ``diagnostic_msgs/DiagnosticArray`` messages of one status with fixed keys.

    The stamp, level, message and values change; strings have no fixed length,
    so each message is joined anew from its strings, the fixed ones encoded once.

    Parameters
    ----------
    name, hardware_id : str
        Of the status.
    keys : sequence of str
        Its keys, in order.
    """

    def __init__(self, name: str, hardware_id: str, keys: Sequence[str]):
        # Everything up to the message is fixed but for the stamp and the level byte. Every string
        # starts 4-aligned, so one followed by another carries its own padding (_padded_string).
        t = _Template()
        t.header('')
        t.u32(1)                                        # one status
        self._after_stamp = bytes(t.body[8:])           # the frame id, the count
        level = len(t.body)
        t.byte(b'\x00')
        t.string(name)
        t._align(4)                                     # for the message
        self._after_level = bytes(t.body[level + 1:])
        self._hardware_id = _padded_string(hardware_id) + _U32.pack(len(keys))
        self._keys = [_padded_string(key) for key in keys]

    def encode(self, stamp_ns: int, level: bytes, message: str, values: Sequence[str]) -> bytes:
        """One serialized message.

        Parameters
        ----------
        stamp_ns : int
            Header stamp [ns].
        level : bytes
            One byte, as ``DiagnosticStatus.OK`` ... ``STALE`` are in rclpy.
        message : str
        values : sequence of str
            The keys' values, in order.

        Raises
        ------
        ValueError
            A stamp below zero or from 2^31 s on, a level that is not one byte, or not one value per key.
        """
        _check_stamp(stamp_ns)
        if not isinstance(level, bytes) or len(level) != 1:
            raise ValueError(f'level is one byte (DiagnosticStatus.OK ...), got {level!r}')
        keys = self._keys
        if len(values) != len(keys):
            raise ValueError(f'{len(keys)} keys, got {len(values)} values')
        parts = [_LITTLE_ENDIAN_HEADER, _TIME.pack(*divmod(stamp_ns, _NS)), self._after_stamp, level,
                 self._after_level, _padded_string(message), self._hardware_id]
        for key, value in zip(keys, values):
            parts.append(key)
            parts.append(_padded_string(value))
        if keys:                                        # the last string: no padding after it
            parts[-1] = _cdr_string(values[-1])
        return b''.join(parts)


class CdrReader:
    """Reads fields of a little-endian serialized message in order, without building message objects.

    Every field aligned to its size counted from the end of the encapsulation (:func:`_decode`
    checks its byte order). Truncated data raises ``struct.error``.
    """

    __slots__ = ('buf', 'off')

    def __init__(self, data: bytes):
        self.buf, self.off = data if type(data) is bytes else bytes(data), 4   # slices of it are bytes

    def u32(self) -> int:
        off = self.off + (-self.off & 3)               # 4-aligned from the body's start: 4-aligned
        (value,) = _U32.unpack_from(self.buf, off)
        self.off = off + 4
        return value

    def header(self) -> int:
        """std_msgs/Header: its stamp [ns]; the frame id is skipped (not copied: the hot path reads many)."""
        stamp = self._stamp()
        (length,) = _U32.unpack_from(self.buf, self.off)   # right after the stamp: aligned
        self.off += 4 + length
        if self.off > len(self.buf):
            raise struct.error(f'frame id of {length} bytes beyond the message')
        return stamp

    def header_frame(self) -> tuple[int, bytes]:
        """std_msgs/Header: its stamp [ns] and its frame id's bytes (without the terminating NUL)."""
        return self._stamp(), self.string()

    def _stamp(self) -> int:
        off = self.off + (-self.off & 3)
        sec, nanosec = _TIME.unpack_from(self.buf, off)
        if nanosec >= _NS:
            raise ValueError(f'header stamp with {nanosec} ns beyond a second')
        self.off = off + 8
        return sec * _NS + nanosec

    def string(self) -> bytes:
        """A CDR string's bytes (length with its NUL, then the bytes), without the NUL."""
        off = self.off + (-self.off & 3)
        length = _U32.unpack_from(self.buf, off)[0]
        start = off + 4
        self.off = end = start + length
        if end > len(self.buf):
            raise struct.error(f'string of {length} bytes beyond the message')
        return self.buf[start:end - 1] if length else b''

    def strings(self, count: int | None = None) -> tuple[bytes, ...]:
        """A sequence of CDR strings (``string[]``: count first), or ``count`` of them; each without its NUL."""
        if count is None:
            count = self.u32()
        buf, off, size = self.buf, self.off, len(self.buf)
        texts = []
        append = texts.append
        for _ in range(count):                         # string() inlined: names, keys and values are many
            off += -off & 3
            length = _U32.unpack_from(buf, off)[0]
            start = off + 4
            off = start + length
            if off > size:
                raise struct.error(f'string of {length} bytes beyond the message')
            append(buf[start:off - 1] if length else b'')
        self.off = off
        return tuple(texts)

    def doubles(self, count: int) -> tuple:
        if not count:                                  # no elements, no padding
            return ()
        off = self.off + ((4 - self.off) & 7)          # 8-aligned from the body's start
        unpack = _DOUBLES.get(count)
        values = (unpack.unpack_from(self.buf, off) if unpack is not None
                  else struct.unpack_from(f'<{count}d', self.buf, off))
        self.off = off + 8 * count
        return values

    def double_sequence(self) -> tuple:
        return self.doubles(self.u32())


def _decode(data: bytes, what: str, read):
    """``read(reader)`` of ``data``, refused unless it is complete little-endian plain CDR.

    rmw_fastrtps_cpp writes the host's byte order, little endian on every
    platform ROS 2 Jazzy supports.
    """
    if data[:2] != _LITTLE_ENDIAN:
        raise ValueError(f'{what}: not a little-endian plain CDR message (encapsulation header '
                         f'{bytes(data[:2]).hex() or "missing"})')
    try:
        return read(CdrReader(data))
    except struct.error as exc:
        raise ValueError(f'truncated {what} message: {exc}') from None


def header_stamp_ns(data: bytes) -> int:
    """Header stamp [ns] of a serialized message that starts with std_msgs/Header, unchecked (the fast path
    of filing every message by its stamp).

    CDR: a 4-byte encapsulation (byte 1 = 1 for little endian), then
    builtin_interfaces/Time as int32 sec, uint32 nanosec.
    """
    sec, nanosec = struct.unpack_from('<iI' if data[1] == 1 else '>iI', data, 4)
    return sec * _NS + nanosec


def read_imu_orientation(data: bytes) -> tuple[int, bytes, tuple[float, float, float, float]]:
    """Header stamp [ns], frame id (bytes) and orientation (x, y, z, w) of a serialized ``sensor_msgs/Imu``.

    Raises
    ------
    ValueError
        Bytes that are not a complete little-endian serialized Imu.
    """
    def read(cdr: CdrReader):
        stamp, frame = cdr.header_frame()
        values = cdr.doubles(4 + 9 + 3 + 9 + 3 + 9)   # the orientation; the rest must be there too
        return stamp, frame, values[:4]
    return _decode(data, 'Imu', read)


def read_pose_stamped(data: bytes) -> tuple[int, bytes, tuple[float, ...]]:
    """Header stamp [ns], frame id (bytes) and pose (x, y, z, qx, qy, qz, qw) of a serialized
    ``geometry_msgs/PoseStamped``.

    Raises
    ------
    ValueError
        Bytes that are not a complete little-endian serialized PoseStamped.
    """
    return _decode(data, 'PoseStamped', lambda cdr: (*cdr.header_frame(), cdr.doubles(7)))


def read_joint_state(data: bytes) -> tuple[int, tuple[float, ...], tuple[float, ...], tuple[float, ...]]:
    """Header stamp [ns], positions, velocities and efforts of a serialized ``sensor_msgs/JointState``.

    The joint names are skipped: the graph's joints are ``leg_1`` ... ``leg_6`` in order.

    Raises
    ------
    ValueError
        Bytes that are not a complete little-endian serialized JointState.
    """
    def read(cdr: CdrReader):
        stamp = cdr.header()
        cdr.strings()
        return stamp, cdr.double_sequence(), cdr.double_sequence(), cdr.double_sequence()
    return _decode(data, 'JointState', read)


def read_joint_command(data: bytes) -> tuple[int, bytes, tuple[bytes, ...], bytes]:
    """What the plant checks of a serialized ``sensor_msgs/JointState`` valve command.

    Returns
    -------
    stamp_ns : int
    frame_id : bytes
        The header's frame id (a signed command's tag).
    names : tuple of bytes
        The joint names.
    effort : bytes
        The efforts as on the wire (little-endian float64), for the MAC and ``np.frombuffer``.

    Raises
    ------
    ValueError
        Bytes that are not a complete little-endian serialized JointState.
    """
    def read(cdr: CdrReader):
        stamp, frame_id = cdr.header_frame()
        names = cdr.strings()
        cdr.double_sequence()                          # positions and velocities: a command has none,
        cdr.double_sequence()                          # but they must be there
        count = cdr.u32()
        start = cdr.off + (-(cdr.off - 4) % 8 if count else 0)
        cdr.doubles(count)
        return stamp, frame_id, names, bytes(data[start:cdr.off])
    return _decode(data, 'JointState', read)


@functools.lru_cache(maxsize=8)
def _pose_stamp_words(n_poses: int, stride: int) -> struct.Struct:
    """Each pose's nanosec and frame id length, of ``n_poses`` poses ``stride`` bytes apart."""
    return struct.Struct('<' + f'4xII{stride - 12}x' * n_poses)


def _like_the_first(data: bytes, first: int, stride: int, n: int) -> bool:
    """Whether the ``n`` poses of a Path from ``first`` on are all there, laid out like pose 0, ``stride`` bytes
    long (pose 0's header checked already).

    They are when every frame id has pose 0's length and a pose takes a whole number of
    8-byte words (the doubles' alignment then repeats); each stamp is checked as ``header`` does.
    """
    if stride % 8 or first + n * stride > len(data):
        return False
    words = _pose_stamp_words(n - 1, stride).unpack_from(data, first + stride)     # poses 1..
    (length,) = _U32.unpack_from(data, first + 8)
    return max(words[0::2]) < _NS and words[1::2].count(length) == n - 1


def read_path_orientations(data: bytes) -> tuple[int, bytes, np.ndarray]:
    """Header stamp, frame id and pose orientations of a serialized ``nav_msgs/Path``.

    Reads any little-endian Path (frame ids of any length); poses laid out alike (one frame id
    length: every Path the graph sends) at once.

    Returns
    -------
    stamp_ns : int
    frame_id : bytes
        The path's (the poses' own are not read).
    orientations : ndarray, shape (n_poses, 4)
        Quaternions (x, y, z, w).

    Raises
    ------
    ValueError
        Bytes that are not a complete little-endian serialized Path.
    """
    def read(cdr: CdrReader):
        stamp, frame = cdr.header_frame()
        n = cdr.u32()
        if n * 72 > len(data) - cdr.off:            # each pose takes at least 72 bytes
            raise ValueError(f'Path claims {n} poses in {len(data)} bytes')
        first = cdr.off
        if n > 1:
            cdr.header()
            end = cdr.off + ((4 - cdr.off) & 7) + 56     # after pose 0's position and orientation
            if _like_the_first(data, first, end - first, n):
                # Each orientation: the last 4 doubles of its pose.
                return stamp, frame, np.ndarray((n, 4), dtype='<f8', buffer=data, offset=end - 32,
                                                strides=(end - first, 8)).copy()
            cdr.off = first
        out = np.empty((n, 4))
        for i in range(n):
            cdr.header()
            out[i] = cdr.doubles(7)[3:]              # position, then the orientation
        return stamp, frame, out
    return _decode(data, 'Path', read)


def read_diagnostic_values(data: bytes) -> dict[str, str]:
    """Key -> value of the first status of a serialized ``diagnostic_msgs/DiagnosticArray``.

    The predictor's per-sample state is one; read here without building message objects (the
    launcher files one every sample).

    Raises
    ------
    ValueError
        Not a complete little-endian message, or one with no status.
    """
    def read(cdr: CdrReader) -> dict[str, str]:
        cdr.header()
        if cdr.u32() < 1:
            raise ValueError('DiagnosticArray without a status')
        cdr.off += 1                                    # the level byte
        cdr.strings(3)                                  # name, message, hardware_id
        texts = [text.decode() for text in cdr.strings(2 * cdr.u32())]     # key, value, key, ...
        return dict(zip(texts[0::2], texts[1::2]))
    return _decode(data, 'DiagnosticArray', read)


def read_joint_positions(data: bytes) -> tuple[int, bytes, tuple[bytes, ...], tuple[float, ...]]:
    """Header stamp [ns], frame id, joint names and positions of a serialized ``sensor_msgs/JointState``.

    The velocities and efforts are skipped, but must be there.

    Raises
    ------
    ValueError
        Bytes that are not a complete little-endian serialized JointState.
    """
    return read_leg_state(data)[:4]


def read_leg_state(data: bytes) -> tuple[int, bytes, tuple[bytes, ...], tuple[float, ...], tuple[float, ...]]:
    """Header stamp [ns], frame id, joint names, positions and efforts of a serialized ``sensor_msgs/JointState``.

    The plant's leg state: lengths [m] as positions, and as efforts the valve commands it applied over
    the sample (none in its first). The velocities are skipped, but must be there.

    Raises
    ------
    ValueError
        Bytes that are not a complete little-endian serialized JointState.
    """
    def read(cdr: CdrReader):
        stamp, frame = cdr.header_frame()
        names, position = cdr.strings(), cdr.double_sequence()
        cdr.double_sequence()
        return stamp, frame, names, position, cdr.double_sequence()
    return _decode(data, 'JointState', read)


def encode_tf_message(stamp_ns: int, transforms: Sequence[tuple[str, str, Sequence[float], Sequence[float]]]) -> bytes:
    """A serialized ``tf2_msgs/TFMessage`` (tf2_msgs has no PyPI wheel, so no rclpy class to serialize it).

    ``transforms`` holds (parent frame, child frame, translation (x, y, z) [m], rotation
    (x, y, z, w)) of one stamp [ns]; each becomes a ``geometry_msgs/TransformStamped``.
    """
    _check_stamp(stamp_ns)
    t = _Template()
    t.u32(len(transforms))
    for parent, child, translation, rotation in transforms:
        t.header(parent, stamp_ns)
        t.string(child)
        for value in (*translation, *rotation):
            t.f64(float(value))
    return bytes(t.message())
