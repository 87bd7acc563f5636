"""One command source: valve commands signed with a per-run key, and the plant's policy on them.

Any process on the ROS domain can publish ``/stabilizer/valve_command``, and
rclpy (Jazzy) gives a subscriber no publisher identity it could check (its
message info has no publisher GID, and the EventsExecutor fails on a callback
that takes one). So the controller signs each command and the plant checks it.
``mpmpc-launch`` writes a random key per run to a file only its user can read
and names the file in ``safety.command_key_file``; the key itself never goes
on the wire nor into a parameter (parameters are readable over the parameter
services).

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
DROP_REASONS = ('wrong_names', 'bad_mac', 'foreign_epoch', 'replayed', 'stale')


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
