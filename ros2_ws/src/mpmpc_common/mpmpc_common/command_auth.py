"""One command source: valve commands signed with a per-run key, and the plant's policy on them.

Any process on the ROS domain can publish ``/stabilizer/valve_command``, and
rclpy (Jazzy) gives a subscriber no publisher identity it could check (its
message info has no publisher GID, and the EventsExecutor fails on a callback
that takes one). So the controller signs each command and the plant checks it,
and every other chain message is signed by its publisher and checked by its
receivers the same way (:class:`MessageSigner`, :class:`MessageGate`: the tag
at the end of the frame id). ``mpmpc-launch`` makes a random key per run in
memory and hands it to each node process on a pipe of its own (``KEY_FD_ENV``,
:func:`inherited_key`); it never goes on the wire, into a file, a command line
or a parameter (parameters are readable over the parameter services). A node
run by hand may name a key file of the user's in ``safety.command_key_file``.

A command carries its tag in ``header.frame_id``, at a fixed width so the
byte-template writer fills it in place::

    <epoch: 16 hex>:<sequence: 16 hex>:<MAC: 32 hex>

The epoch is random per controller start, the sequence counts its commands,
and the MAC is HMAC-SHA256 truncated to 16 bytes over the tag's first 34
bytes (epoch and sequence as sent), the stamp [ns] as a big-endian int64 and
the efforts' bytes as on the wire (little-endian float64). Every byte of the
tag is checked as text, so no other spelling of the same numbers passes.

ROS-free: the nodes hand over bytes, stamps and times.
"""
from __future__ import annotations

import binascii
import hashlib
import hmac
import os
import secrets
import stat
import struct
from typing import Mapping, Sequence

from mpmpc_common.parameters import ParameterError

KEY_PARAMETER = 'safety.command_key_file'
KEY_BYTES = 32
EPOCH_BYTES = 8
MAC_BYTES = 16
_PREFIX_LEN = 2 * EPOCH_BYTES + 1 + 16 + 1          # epoch hex, ':', sequence hex, ':'
TAG_BYTES = _PREFIX_LEN + 2 * MAC_BYTES             # 66
_STAMP = struct.Struct('>q')

ACCEPTED = 'accepted'
# Reasons a command is dropped, in the order they are checked; the plant counts each.
DROP_REASONS = ('wrong_names', 'bad_mac', 'foreign_epoch', 'replayed', 'jump', 'stale')
# How far ahead of the last accepted sequence number of its epoch a message may be: a genuine gap of up to
# this many lost messages passes; one packet signed with the key cannot lock the genuine sender out.
SEQUENCE_WINDOW = 1000
KEY_FD_ENV = 'MPMPC_KEY_FD'     # the launcher's node processes: the fd of a pipe that holds the run's key


class CommandKey:
    """The run's HMAC-SHA256 key, with its inner and outer pads computed once.

    Parameters
    ----------
    key : bytes
        ``KEY_BYTES`` random bytes.
    """

    def __init__(self, key: bytes):
        if len(key) != KEY_BYTES:
            raise ValueError(f'a command key has {KEY_BYTES} bytes, got {len(key)}')
        self._hmac = hmac.new(key, digestmod=hashlib.sha256)
        self.hex = key.hex().encode()            # for the hand-over pipe (key_pipe) only
        self._topics: dict[str, object] = {}

    def topic_state(self, topic: str):
        """The keyed state after a chain message's domain separation (``topic``, NUL), computed once."""
        state = self._topics.get(topic)
        if state is None:
            state = self._topics[topic] = self._hmac.copy()
            state.update(topic.encode() + b'\x00')
        return state

    def mac_hex(self, prefix: bytes, stamp_ns: int, effort: bytes | memoryview) -> bytes:
        """The tag's MAC field: 32 lower-case hex digits over ``prefix``, the stamp and the efforts' bytes."""
        h = self._hmac.copy()                           # a copy of the keyed state: no key schedule per message
        h.update(prefix)
        h.update(_STAMP.pack(stamp_ns))
        h.update(effort)
        return binascii.hexlify(h.digest()[:MAC_BYTES])

    def verify(self, tag: bytes, stamp_ns: int, effort: bytes | memoryview) -> tuple[bytes, int] | None:
        """(epoch as its 16 hex bytes, sequence number) of a tag whose MAC holds, else None."""
        if len(tag) != TAG_BYTES:
            return None
        prefix = tag[:_PREFIX_LEN]
        if not hmac.compare_digest(self.mac_hex(prefix, stamp_ns, effort), tag[_PREFIX_LEN:]):
            return None
        # Only the signer's own canonical hex gets this far.
        return prefix[:2 * EPOCH_BYTES], int(prefix[2 * EPOCH_BYTES + 1:-1], 16)


class CommandSigner:
    """The controller's side: tags its commands with its epoch, the next sequence number and the MAC.

    Parameters
    ----------
    key : CommandKey
    epoch : bytes, optional
        ``EPOCH_BYTES`` bytes; random (a new one per controller start) if not given.
    """

    def __init__(self, key: CommandKey, epoch: bytes | None = None):
        epoch = secrets.token_bytes(EPOCH_BYTES) if epoch is None else epoch
        if len(epoch) != EPOCH_BYTES:
            raise ValueError(f'an epoch has {EPOCH_BYTES} bytes, got {len(epoch)}')
        self._key = key
        self._epoch = binascii.hexlify(epoch) + b':'
        self.sequence = 0

    def __call__(self, stamp_ns: int, effort: bytes | memoryview) -> bytes:
        """The ``TAG_BYTES`` tag of the next command: stamp [ns] and its efforts' bytes as on the wire."""
        self.sequence += 1
        prefix = b'%s%016x:' % (self._epoch, self.sequence)
        return prefix + self._key.mac_hex(prefix, stamp_ns, effort)


class CommandGate:
    """The plant's decision on each valve command: use it, or drop it and say why.

    A command is used only if its joint names are exactly the graph's; with a
    key, its MAC verifies, its epoch is the accepted one and its sequence
    number is above the last one seen from that epoch. The first valid epoch
    after start-up is accepted; a new one (a restarted controller with the
    same key) only after the accepted epoch has been silent for
    ``handover_ns``, measured to its last authentic command.

    Then the command must be for a sample the plant has not passed (else
    ``stale``). Lockstep: its stamp is the present leg state's. Real time:
    it is not stamped before the newest command used, and the tick due to
    apply it has not run yet. Command k (stamp s, sample ``s // sample_ns``)
    is due at the tick before sample k+1, ``lead_ns`` before it; that tick is
    the one that counts as late (``late_ticks``) when it has only an older
    command, so a command that comes after it could only make a late tick.
    Ticks are identified by the sample they prepare, ``(t + lead_ns) // sample_ns``
    for a tick at t, so a tick that wakes up late still counts as its own.

    The state changes only for commands that are authentic and new; the epoch
    only for one that is used, so a stale replay of an old epoch never takes over.

    Parameters
    ----------
    key : CommandKey or None
        None: no authentication (names and staleness are still checked).
    joint_names : sequence of bytes
        The names a command must carry, in order.
    handover_ns, sample_ns, lead_ns : int
        Silence before a new epoch is accepted, sample period, and how long
        before each sample the real-time tick runs [ns].
    lockstep : bool
    """

    def __init__(self, key: CommandKey | None, joint_names: Sequence[bytes], handover_ns: int, sample_ns: int,
                 lead_ns: int, lockstep: bool):
        self.key = key
        self.names = tuple(joint_names)
        self.handover_ns, self.sample_ns, self.lead_ns = handover_ns, sample_ns, lead_ns
        self.lockstep = lockstep
        self.epoch: bytes | None = None
        self.sequence = 0
        self.heard_ns = 0                      # arrival of the accepted epoch's last authentic command
        self.used_stamp_ns: int | None = None  # the newest command used
        self.present_ns: int | None = None     # lockstep: stamp of the present leg state
        self.ticked_sample: int | None = None  # real time: the sample the last tick prepared
        self.handovers = 0
        self.counts = dict.fromkeys((ACCEPTED, *DROP_REASONS), 0)

    def stepped_to(self, stamp_ns: int) -> None:
        """Lockstep: the plant's legs are now at ``stamp_ns``; only its command moves them on."""
        self.present_ns = stamp_ns

    def ticked(self, now_ns: int) -> None:
        """Real time: a tick ran at ``now_ns`` [ns]; commands due at it or before are stale from now."""
        self.ticked_sample = (now_ns + self.lead_ns) // self.sample_ns

    def stale(self, stamp_ns: int) -> bool:
        """Whether a command stamped ``stamp_ns`` is for a sample the plant has passed."""
        if self.lockstep:
            return stamp_ns != self.present_ns
        if self.used_stamp_ns is not None and stamp_ns < self.used_stamp_ns:
            return True
        return self.ticked_sample is not None and stamp_ns // self.sample_ns < self.ticked_sample

    def admit(self, names: Sequence[bytes], tag: bytes, stamp_ns: int, effort: bytes | memoryview,
              now_ns: int) -> str:
        """``ACCEPTED`` or the reason (one of ``DROP_REASONS``) a command is dropped; counted either way.

        Parameters
        ----------
        names : sequence of bytes
            Its joint names.
        tag : bytes
            Its ``header.frame_id``.
        stamp_ns : int
            Its header stamp [ns].
        effort : bytes or memoryview
            Its efforts as on the wire.
        now_ns : int
            Arrival time on a clock that runs in both modes (a hand-over is about wall silence) [ns].
        """
        verdict = self._verdict(names, tag, stamp_ns, effort, now_ns)
        self.counts[verdict] += 1
        return verdict

    def _verdict(self, names, tag, stamp_ns, effort, now_ns) -> str:
        if tuple(names) != self.names:
            return 'wrong_names'
        epoch, sequence = None, 0
        if self.key is not None:
            verified = self.key.verify(tag, stamp_ns, effort)
            if verified is None:
                return 'bad_mac'
            epoch, sequence = verified
            if epoch == self.epoch:
                if sequence <= self.sequence:
                    return 'replayed'
                if sequence > self.sequence + SEQUENCE_WINDOW:
                    return 'jump'
                self.sequence, self.heard_ns = sequence, now_ns
            elif self.epoch is not None and now_ns - self.heard_ns <= self.handover_ns:
                return 'foreign_epoch'
        if self.stale(stamp_ns):
            return 'stale'
        if epoch != self.epoch:                # the first epoch, or a hand-over
            self.handovers += self.epoch is not None
            self.epoch, self.sequence, self.heard_ns = epoch, sequence, now_ns
        self.used_stamp_ns = stamp_ns
        return ACCEPTED


# -- every other chain message: the tag after the frame id ------------------------------------------
#
# A chain message (IMU and true pose of the simulated ship, forecast, leg state, platform pose) carries
# its tag at the end of ``header.frame_id``: ``<frame>#<epoch>:<sequence>:<MAC>`` (the frame, '#', then
# the ``TAG_BYTES`` of a command's tag), so its type and every other field stay standard. The MAC is
# HMAC-SHA256 (truncated like a command's) over the topic's name, a NUL, and the whole serialized
# message but the MAC's own 32 bytes: stamp, frame, values and the epoch and sequence as sent.

SIGNED_SUFFIX = 1 + TAG_BYTES                 # '#' and the tag
CHAIN_DROP_REASONS = ('unauthenticated', 'foreign_epoch', 'replayed', 'jump')
_LENGTH = struct.Struct('<I')
_FRAME_AT = 16                                # CDR header (4), stamp (8), the frame id's length (4)


def signed_frame(frame_id: str) -> str:
    """The frame id a signed message's template carries: ``frame_id``, '#', and room for the tag."""
    return frame_id + '#' + '0' * TAG_BYTES


def _tag_span(data: bytes | bytearray) -> tuple[int, int] | None:
    """(start of the tag, end of the frame id) in a serialized header-first message, or None if it has no room."""
    if len(data) < _FRAME_AT:
        return None
    (length,) = _LENGTH.unpack_from(data, 12)
    end = _FRAME_AT + length - 1                  # the NUL
    start = end - TAG_BYTES
    if length < SIGNED_SUFFIX + 1 or end >= len(data) or data[start - 1] != 0x23:     # '#'
        return None
    return start, end


class MessageSigner:
    """A publisher's side: signs each serialized message of one topic with its epoch and the next sequence.

    Parameters
    ----------
    key : CommandKey
    topic : str
    epoch : bytes, optional
        ``EPOCH_BYTES`` bytes; random (a new one per start) if not given.
    """

    def __init__(self, key: CommandKey, topic: str, epoch: bytes | None = None):
        self._commands = CommandSigner(key, epoch)          # its epoch and sequence
        self._hmac = key.topic_state(topic)
        self.topic = topic

    def __call__(self, data: bytes) -> bytes:
        """``data`` (written with a :func:`signed_frame` frame id) with the tag filled in.

        Raises
        ------
        ValueError
            A message without room for the tag at the end of its frame id.
        """
        buf = bytearray(data)
        span = _tag_span(buf)
        if span is None:
            raise ValueError(f'a message on {self.topic} needs a signed_frame() frame id')
        start, end = span
        signer = self._commands
        signer.sequence += 1
        mac_at = start + _PREFIX_LEN
        buf[start:mac_at] = b'%s%016x:' % (signer._epoch, signer.sequence)
        h = self._hmac.copy()
        view = memoryview(buf)
        h.update(view[:mac_at])
        h.update(view[end:])
        view.release()
        buf[mac_at:end] = binascii.hexlify(h.digest()[:MAC_BYTES])
        return bytes(buf)


def claimed_epoch(data: bytes) -> bytes | None:
    """The epoch (its 16 hex bytes) a serialized chain message's tag claims, unverified (a reader without
    the key: a recorder tells the runs apart by it), or None if its frame id has no tag."""
    span = _tag_span(data)
    return None if span is None else bytes(data[span[0]:span[0] + 2 * EPOCH_BYTES])


def verify_message(key: CommandKey, topic: str, data: bytes) -> tuple[bytes, int] | None:
    """(epoch as its 16 hex bytes, sequence) of a serialized message of ``topic`` whose MAC holds, else None."""
    span = _tag_span(data)
    if span is None:
        return None
    start, end = span
    mac_at = start + _PREFIX_LEN
    h = key.topic_state(topic).copy()
    view = memoryview(data)
    h.update(view[:mac_at])
    h.update(view[end:])
    if not hmac.compare_digest(binascii.hexlify(h.digest()[:MAC_BYTES]), bytes(view[mac_at:end])):
        return None
    return bytes(view[start:start + 2 * EPOCH_BYTES]), int(bytes(view[start + 2 * EPOCH_BYTES + 1:mac_at - 1]), 16)


class MessageGate:
    """A subscriber's side: which messages of the chain's topics are the run's, once each.

    A message passes when its MAC holds (else ``unauthenticated``), its epoch is its topic's accepted
    one (the first valid one; a new one after the accepted epoch was silent for ``handover_ns``, a
    restarted publisher; else ``foreign_epoch``) and its sequence number is above the last accepted
    (else ``replayed``) by at most ``SEQUENCE_WINDOW`` (else ``jump``). Each drop is counted as
    ``dropped_<name>_<reason>``. Without a key every message passes, its frame id as it came.

    Parameters
    ----------
    key : CommandKey or None
    topics : mapping topic -> name
        The topics checked and the names their counters carry (``input_checks.REASONS`` keys).
    handover_ns : int
        Silence of an accepted epoch before another is accepted [ns].
    """

    def __init__(self, key: CommandKey | None, topics: Mapping[str, str], handover_ns: int):
        self.key = key
        self.names = dict(topics)
        self.handover_ns = handover_ns
        self.state: dict[str, list] = {topic: [None, 0, 0] for topic in topics}    # epoch, sequence, heard_ns
        self.counts = {f'dropped_{name}_{reason}': 0 for name in self.names.values() for reason in CHAIN_DROP_REASONS}

    def frame(self, topic: str, data: bytes, frame: bytes, now_ns: int) -> tuple[bytes | None, str | None]:
        """(the frame id without its tag, None) of a message that passes, else (None, the reason it is dropped).

        ``now_ns`` is a clock that runs in both modes (the monotonic clock: a hand-over is about silence).
        """
        if self.key is None:
            return frame, None
        reason = self._verdict(topic, data, now_ns)
        if reason is None:
            return frame[:-SIGNED_SUFFIX], None
        self.counts[f'dropped_{self.names[topic]}_{reason}'] += 1
        return None, reason

    def _verdict(self, topic: str, data: bytes, now_ns: int) -> str | None:
        verified = verify_message(self.key, topic, data)
        if verified is None:
            return 'unauthenticated'
        epoch, sequence = verified
        state = self.state[topic]
        if epoch == state[0]:
            if sequence <= state[1]:
                return 'replayed'
            if sequence > state[1] + SEQUENCE_WINDOW:
                return 'jump'
        elif state[0] is not None and now_ns - state[2] <= self.handover_ns:
            return 'foreign_epoch'
        state[:] = epoch, sequence, now_ns
        return None

    def warning(self, topic: str, reason: str) -> str:
        return f'{reason} message on {topic} dropped (another publisher on the chain topic?)'


_inherited: list = []        # the key read from KEY_FD_ENV, once per process


def inherited_key() -> CommandKey | None:
    """The run's key handed over by the launcher on the pipe named by ``KEY_FD_ENV``, read and closed
    (and the variable removed) on the first call; None when there is none.

    Raises
    ------
    ParameterError
        The variable names no readable pipe holding a key.
    """
    if not _inherited:
        value = os.environ.pop(KEY_FD_ENV, None)
        key = None
        if value is not None:
            try:
                fd = int(value)
                chunks = []
                while chunk := os.read(fd, 4 * KEY_BYTES):
                    chunks.append(chunk)
                os.close(fd)
                key = CommandKey(bytes.fromhex(b''.join(chunks).decode()))
            except (OSError, ValueError) as exc:
                raise ParameterError(KEY_PARAMETER, f'no key on the launcher\'s pipe ({KEY_FD_ENV}={value[:20]}): '
                                     f'{exc}') from None
        _inherited.append(key)
    return _inherited[0]


def node_key(params: Mapping, given: CommandKey | None = None) -> CommandKey | None:
    """A node's key: ``given`` (a launcher composing the nodes in its process), the launcher's pipe
    (:func:`inherited_key`), or a key file of the user's (``safety.command_key_file``, a node run by hand)."""
    if given is not None:
        return given
    return inherited_key() or load_command_key(params)


def new_key() -> CommandKey:
    """A new random run key (kept in memory: never written to a file)."""
    key = CommandKey(secrets.token_bytes(KEY_BYTES))
    return key


def key_pipe(key: CommandKey) -> int:
    """The read end of a new pipe holding ``key`` in hex (written and closed), for one node process."""
    read, write = os.pipe()
    try:
        os.write(write, key.hex)
    finally:
        os.close(write)
    return read


def write_key_file(path: str) -> None:
    """Create ``path`` (it must not exist) with a new random key, readable by its owner only (0600)."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW, 0o600)
    with os.fdopen(fd, 'w') as f:
        f.write(secrets.token_hex(KEY_BYTES) + '\n')


def load_command_key(params: Mapping) -> CommandKey | None:
    """The key named by ``safety.command_key_file``, or None if that is empty (authentication off).

    Raises
    ------
    ParameterError
        The file cannot be read, others than its owner may read or write it,
        or it does not hold ``KEY_BYTES`` bytes in hex.
    """
    path = params[KEY_PARAMETER]
    if not path:
        return None
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW)
        with os.fdopen(fd) as f:
            mode = os.fstat(f.fileno()).st_mode
            text = f.read(4 * KEY_BYTES)
    except (OSError, UnicodeDecodeError) as exc:
        raise ParameterError(KEY_PARAMETER, f'cannot read the command key file {path}: {exc}') from None
    if mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise ParameterError(KEY_PARAMETER, f'{path} has mode {stat.S_IMODE(mode):04o}; allowed: 0600 or stricter')
    try:
        key = bytes.fromhex(text.strip())
    except ValueError:
        key = b''
    if len(key) != KEY_BYTES:
        raise ParameterError(KEY_PARAMETER, f'{path} does not hold a key; allowed: {2 * KEY_BYTES} hex digits')
    return CommandKey(key)
