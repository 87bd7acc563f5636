"""MCAP logs of the graph, ROS-free: serialized messages in, serialized messages out.

The files follow the ``ros2`` MCAP profile the way rosbag2's MCAP storage writes
them, so Foxglove, ``ros2 bag`` and the ``mcap`` tools open them: CDR messages,
``ros2msg`` schemas with the full definition text, ``offered_qos_profiles``
channel metadata in rosbag2's YAML, zstd chunks. Chunks are closed by size or by
age, so a writer killed with SIGKILL loses at most the chunk it had open; the
reader reads a file record by record and stops at the last complete one, saying
how much it could not read.
"""
from __future__ import annotations

import io
import os
import re
import struct
import sys
import time
from array import array
from dataclasses import dataclass, field
from typing import Iterable, Mapping, Sequence

import numpy as np
import yaml
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, ChunkIndex, Header, Message, Metadata, Schema
from mcap.stream_reader import CRCValidationError, breakup_chunk
from mcap.writer import CompressionType, Writer

PROFILE = 'ros2'
MESSAGE_ENCODING = 'cdr'
SCHEMA_ENCODING = 'ros2msg'
QOS_METADATA_KEY = 'offered_qos_profiles'
# Metadata record names of an mpmpc recording.
RUN = 'mpmpc.run'
PARAMS = 'mpmpc.params'
SOFTWARE = 'mpmpc.software'
END = 'mpmpc.recording_end'
MAGIC = bytes((137, 77, 67, 65, 80, 48, 13, 10))
_RECORD_HEAD = struct.Struct('<BQ')       # opcode, record length

# rosbag2's LocalMessageDefinitionSource: field types of a .msg, primitives excluded.
_FIELD_TYPE = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+')
_PRIMITIVES = frozenset(('bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16',
                         'int32', 'uint32', 'int64', 'uint64', 'string'))
_DELIMITER = '=' * 80 + '\n'
_INFINITE = {'sec': 9223372036, 'nsec': 854775807}     # RMW_DURATION_INFINITE


class RecordingError(Exception):
    """A file that cannot be used: unreadable, not MCAP, nothing recoverable, topics missing."""


# -- message definitions ----------------------------------------------------------
def type_name(msg_type) -> str:
    """Message class -> 'pkg/msg/Name'."""
    return f'{msg_type.__module__.split(".")[0]}/msg/{msg_type.__name__}'


def share_directories() -> list[str]:
    """``<prefix>/share`` of every AMENT_PREFIX_PATH entry, then of this Python's prefix."""
    prefixes = [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p] + [sys.prefix]
    seen: list[str] = []
    for prefix in prefixes:
        share = os.path.join(prefix, 'share')
        if share not in seen and os.path.isdir(share):
            seen.append(share)
    return seen


def _split_type(type_name: str) -> tuple[str, str]:
    """'pkg/msg/Name' or 'pkg/Name' -> ('pkg', 'Name')."""
    parts = type_name.split('/')
    if len(parts) == 2 or (len(parts) == 3 and parts[1] == 'msg'):
        return parts[0], parts[-1]
    raise RecordingError(f'not a message type name: {type_name!r}')


def _msg_text(type_name: str, shares: Sequence[str]) -> str:
    package, name = _split_type(type_name)
    for share in shares:
        path = os.path.join(share, package, 'msg', name + '.msg')
        if os.path.isfile(path):
            with open(path, encoding='utf-8') as f:
                return f.read()
    raise RecordingError(f'no definition {package}/msg/{name}.msg under {", ".join(shares) or "(no share dirs)"}')


def _dependencies(text: str, package: str) -> list[str]:
    deps = set()
    for match in _FIELD_TYPE.finditer(text):
        kind = match.group(1)
        if kind not in _PRIMITIVES:
            deps.add(kind if '/' in kind else f'{package}/{kind}')
    return sorted(deps)


def message_definition(type_name: str, shares: Sequence[str] | None = None, text: str | None = None) -> str:
    """Full ``ros2msg`` text of ``type_name`` ('pkg/msg/Name') as rosbag2 writes it.

    The top-level ``.msg`` text, then every dependency once, depth first in
    sorted order, each after a blank line, a line of 80 ``=`` and
    ``MSG: pkg/Name``. ``text`` stands for the top-level ``.msg`` text (a type
    whose package is not installed, such as tf2_msgs/TFMessage).

    Raises
    ------
    RecordingError
        A ``.msg`` file is not found under ``shares`` (default :func:`share_directories`).
    """
    shares = share_directories() if shares is None else shares
    seen: set[str] = set()

    def expand(name: str, own: str | None = None) -> str:
        out = _msg_text(name, shares) if own is None else own
        for dep in _dependencies(out, _split_type(name)[0]):
            if dep not in seen:
                seen.add(dep)
                out += '\n' + _DELIMITER + 'MSG: ' + dep + '\n' + expand(dep)
        return out
    return expand(type_name, text)


def qos_profiles_yaml(profiles: Iterable[Mapping]) -> str:
    """``offered_qos_profiles`` in rosbag2's YAML (metadata version 9: policies by name).

    Each profile maps history, depth, reliability, durability, liveliness (rmw
    names such as 'keep_last', 'reliable', 'volatile', 'automatic'), deadline,
    lifespan, liveliness_lease_duration ({'sec', 'nsec'}, infinite when
    missing) and avoid_ros_namespace_conventions.
    """
    out = []
    for p in profiles:
        out.append({'history': p['history'], 'depth': int(p['depth']), 'reliability': p['reliability'],
                    'durability': p['durability'], 'deadline': dict(p.get('deadline', _INFINITE)),
                    'lifespan': dict(p.get('lifespan', _INFINITE)), 'liveliness': p['liveliness'],
                    'liveliness_lease_duration': dict(p.get('liveliness_lease_duration', _INFINITE)),
                    'avoid_ros_namespace_conventions': bool(p.get('avoid_ros_namespace_conventions', False))})
    return yaml.safe_dump(out, sort_keys=False, default_flow_style=False)


# -- writing ----------------------------------------------------------------------
class PackedChunkIndexes:
    """The chunk indexes an MCAP writer keeps for the file's summary, packed in int64 arrays.

    ``mcap.writer.Writer`` keeps one ``ChunkIndex`` object per chunk until it writes the summary:
    ~1.4 kB of Python objects a chunk (its dict of message index offsets per channel), and with
    chunks closed every 0.25 s that is ~0.33 MB a minute of recording. Packed, a chunk costs 8 bytes
    for each of its seven numbers and 16 for each channel it holds (~250 bytes); the writer reads
    them back as ``ChunkIndex`` records, equal to those it appended, when it writes the summary.
    """

    _FIELDS = ('message_start_time', 'message_end_time', 'chunk_start_offset', 'chunk_length',
               'message_index_length', 'compressed_size', 'uncompressed_size')

    def __init__(self) -> None:
        self._fixed = array('q')          # _FIELDS of each chunk
        self._offsets = array('q')        # (channel id, message index offset) pairs of each chunk
        self._channels = array('q')       # pairs per chunk
        self._compression: list[str] = []

    def append(self, index: ChunkIndex) -> None:
        self._fixed.extend(getattr(index, name) for name in self._FIELDS)
        for channel, offset in index.message_index_offsets.items():
            self._offsets.extend((channel, offset))
        self._channels.append(len(index.message_index_offsets))
        self._compression.append(sys.intern(index.compression))

    def __len__(self) -> int:
        return len(self._channels)

    def __iter__(self):
        n_fields, at = len(self._FIELDS), 0
        for i, channels in enumerate(self._channels):
            fields = dict(zip(self._FIELDS, self._fixed[i * n_fields:(i + 1) * n_fields]))
            pairs = self._offsets[at:at + 2 * channels]
            at += 2 * channels
            yield ChunkIndex(message_index_offsets=dict(zip(pairs[0::2], pairs[1::2])),
                             compression=self._compression[i], **fields)


_WRITER_CHUNK_INDEXES = '_Writer__chunk_indices'      # mcap 1.x: Writer.__chunk_indices, a list


class McapLogWriter:
    """A ``ros2``-profile MCAP file written message by message.

    Parameters
    ----------
    path : str
        File to create (truncated if it exists).
    library : str
        Writer name for the MCAP header.
    chunk_bytes : int
        Close the open chunk once its messages hold this many bytes.
    chunk_age_s : float
        ... or once it has been open this long [s, monotonic clock], so that a
        killed writer loses at most this much of a slow stream.
    """

    def __init__(self, path: str, library: str, chunk_bytes: int = 128 * 1024, chunk_age_s: float = 0.25):
        self._file = open(path, 'wb')
        # The writer's own size limit is a backstop: chunks are closed here, by size or age.
        self._mcap = Writer(self._file, chunk_size=4 * chunk_bytes, compression=CompressionType.ZSTD)
        # The writer's chunk indexes, packed (PackedChunkIndexes); a writer of other internals keeps its own.
        if getattr(self._mcap, _WRITER_CHUNK_INDEXES, None) == []:
            setattr(self._mcap, _WRITER_CHUNK_INDEXES, PackedChunkIndexes())
        self._mcap.start(profile=PROFILE, library=library)
        self._file.flush()
        self._chunk_bytes = chunk_bytes
        self._chunk_age_s = chunk_age_s
        self._pending = 0
        self._opened = 0.0
        self._schemas: dict[str, int] = {}
        self.counts: dict[int, int] = {}
        self.closed = False

    def add_channel(self, topic: str, type_name: str, definition: str, qos_yaml: str) -> int:
        """Register ``topic`` (type 'pkg/msg/Name') and its schema; returns the channel id."""
        schema = self._schemas.get(type_name)
        if schema is None:
            schema = self._mcap.register_schema(type_name, SCHEMA_ENCODING, definition.encode())
            self._schemas[type_name] = schema
        channel = self._mcap.register_channel(topic, MESSAGE_ENCODING, schema, {QOS_METADATA_KEY: qos_yaml})
        self.counts[channel] = 0
        return channel

    def write(self, channel: int, log_time_ns: int, publish_time_ns: int, data: bytes) -> None:
        """Append one serialized message; ``sequence`` is its index on the channel."""
        if self._pending == 0:
            self._opened = time.monotonic()
        sequence = self.counts[channel]
        self._mcap.add_message(channel, log_time_ns, data, publish_time_ns, sequence)
        self.counts[channel] = sequence + 1
        self._pending += len(data) + 31            # + message record overhead
        if self._pending >= self._chunk_bytes or time.monotonic() - self._opened >= self._chunk_age_s:
            self.flush()

    def flush_if_old(self) -> None:
        """Close the open chunk if it is older than ``chunk_age_s`` (call it from a timer)."""
        if self._pending and time.monotonic() - self._opened >= self._chunk_age_s:
            self.flush()

    def flush(self) -> None:
        """Write the open chunk and push it to the file."""
        self._mcap.flush()
        self._pending = 0

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """A metadata record (string values); written to the file at once."""
        self.flush()
        self._mcap.add_metadata(name, {str(k): str(v) for k, v in data.items()})
        self._file.flush()

    def close(self, final_metadata: Mapping[str, Mapping[str, str]] | None = None) -> None:
        """Write the last chunk, ``final_metadata`` records and the summary; close the file."""
        if self.closed:
            return
        self.closed = True
        for name, data in (final_metadata or {}).items():
            self.add_metadata(name, data)
        self._mcap.finish()
        self._file.close()


# -- reading ----------------------------------------------------------------------
@dataclass
class TopicLog:
    """The messages of one channel, in file order.

    ``log_time`` and ``publish_time`` are int64 ns arrays; ``data`` the CDR bytes.
    """

    topic: str
    type_name: str
    metadata: dict
    log_time: np.ndarray
    publish_time: np.ndarray
    data: list[bytes]


@dataclass
class Recording:
    """What could be read from an MCAP file.

    Attributes
    ----------
    complete : bool
        The footer was reached (the writer finished the file).
    stop_reason : str
        Why reading stopped ('footer' or what was wrong with the next record).
    file_bytes, read_bytes : int
        Size of the file and the end of its last complete record.
    chunks : int
        Complete chunks read.
    """

    path: str
    profile: str
    library: str
    topics: dict[str, TopicLog]
    schemas: dict[str, str]                  # type name -> definition text
    schema_encodings: dict[str, str]
    metadata: dict[str, dict[str, str]]
    complete: bool
    stop_reason: str
    file_bytes: int
    read_bytes: int
    chunks: int
    counts: dict[str, int] = field(default_factory=dict)

    @property
    def discarded_bytes(self) -> int:
        return self.file_bytes - self.read_bytes

    def loss(self) -> dict:
        """How the file ended, for reports."""
        return {'complete': self.complete, 'stop_reason': self.stop_reason, 'file_bytes': self.file_bytes,
                'read_bytes': self.read_bytes, 'discarded_bytes': self.discarded_bytes, 'chunks': self.chunks,
                'messages': dict(self.counts)}


def read_recording(path: str, topics: Iterable[str] | None = None) -> Recording:
    """Read an MCAP file up to its last complete record.

    Parameters
    ----------
    path : str
    topics : iterable of str, optional
        Keep only these topics' messages (all are counted).

    Raises
    ------
    RecordingError
        The file cannot be opened, is not MCAP, or holds no complete message.
    """
    wanted = None if topics is None else set(topics)
    try:
        f = open(path, 'rb')
    except OSError as exc:
        raise RecordingError(f'{path}: {exc.strerror or exc}') from None
    with f:
        size = os.fstat(f.fileno()).st_size
        if f.read(len(MAGIC)) != MAGIC:
            raise RecordingError(f'{path} is not an MCAP file (no MCAP magic at the start)')
        reader = _Reader(path, wanted, size)
        reader.run(f)
    rec = reader.result()
    if not sum(rec.counts.values()):
        raise RecordingError(f'{path}: no complete chunk of messages: nothing recoverable '
                             f'({rec.stop_reason}, {rec.file_bytes} bytes)')
    return rec


class _Reader:
    """One sequential pass over the records of a file."""

    def __init__(self, path: str, wanted: set | None, size: int):
        self.path, self.wanted, self.size = path, wanted, size
        self.header = Header(profile='', library='')
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.metadata: dict[str, dict[str, str]] = {}
        self.rows: dict[int, tuple[list, list, list]] = {}
        self.counts: dict[int, int] = {}
        self.offset = len(MAGIC)
        self.chunks = 0
        self.complete = False
        self.stop_reason = ''

    def run(self, f) -> None:
        while True:
            head = f.read(_RECORD_HEAD.size)
            if len(head) < _RECORD_HEAD.size:
                self.stop_reason = 'file ends without the MCAP footer' if not head else 'truncated record header'
                return
            opcode, length = _RECORD_HEAD.unpack(head)
            if length > self.size - self.offset - _RECORD_HEAD.size:
                self.stop_reason = (f'truncated {_opcode_name(opcode)} record: '
                                    f'{self.size - self.offset - _RECORD_HEAD.size} of {length} bytes present')
                return
            body = f.read(length)
            try:
                self.record(opcode, body)
            except (McapError, CRCValidationError, struct.error, ValueError, UnicodeDecodeError) as exc:
                self.stop_reason = f'corrupt {_opcode_name(opcode)} record at byte {self.offset}: {exc}'
                return
            self.offset += _RECORD_HEAD.size + length
            if opcode == Opcode.FOOTER:
                self.complete, self.stop_reason = True, 'footer'
                if f.read(len(MAGIC)) == MAGIC:
                    self.offset += len(MAGIC)
                return

    def record(self, opcode: int, body: bytes) -> None:
        stream = ReadDataStream(io.BytesIO(body))
        if opcode == Opcode.CHUNK:
            records = breakup_chunk(Chunk.read(stream), validate_crc=True)
            self.chunks += 1
            for rec in records:
                self.inner(rec)
        elif opcode == Opcode.MESSAGE:
            self.inner(Message.read(stream, len(body)))
        elif opcode in (Opcode.SCHEMA, Opcode.CHANNEL):
            self.inner((Schema if opcode == Opcode.SCHEMA else Channel).read(stream))
        elif opcode == Opcode.METADATA:
            meta = Metadata.read(stream)
            self.metadata[meta.name] = dict(meta.metadata)
        elif opcode == Opcode.HEADER:
            self.header = Header.read(stream)

    def inner(self, rec) -> None:
        if isinstance(rec, Message):
            cid = rec.channel_id
            self.counts[cid] = self.counts.get(cid, 0) + 1
            rows = self.rows.get(cid)
            if rows is not None:
                rows[0].append(rec.log_time)
                rows[1].append(rec.publish_time)
                rows[2].append(rec.data)
        elif isinstance(rec, Channel):
            if rec.id not in self.channels:
                self.channels[rec.id] = rec
                if self.wanted is None or rec.topic in self.wanted:
                    self.rows[rec.id] = ([], [], [])
        elif isinstance(rec, Schema):
            self.schemas.setdefault(rec.id, rec)

    def result(self) -> Recording:
        topics, counts = {}, {}
        for cid, channel in self.channels.items():
            counts[channel.topic] = counts.get(channel.topic, 0) + self.counts.get(cid, 0)
            rows = self.rows.get(cid)
            if rows is None:
                continue
            schema = self.schemas.get(channel.schema_id)
            topics[channel.topic] = TopicLog(channel.topic, schema.name if schema else '', dict(channel.metadata),
                                             np.array(rows[0], dtype=np.int64), np.array(rows[1], dtype=np.int64),
                                             rows[2])
        return Recording(self.path, self.header.profile, self.header.library, topics,
                         {s.name: s.data.decode('utf-8', 'replace') for s in self.schemas.values()},
                         {s.name: s.encoding for s in self.schemas.values()}, self.metadata, self.complete,
                         self.stop_reason, self.size, self.offset, self.chunks, counts)


def _opcode_name(opcode: int) -> str:
    try:
        return Opcode(opcode).name.lower()
    except ValueError:
        return f'opcode 0x{opcode:02x}'
