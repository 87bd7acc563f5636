"""The command source's policy (mpmpc_common.command_auth), without ROS: MAC, epochs, sequence, staleness."""
from __future__ import annotations

import os
import secrets

import numpy as np
import pytest

from mpmpc_common.cdr_codec import JointStateWriter, read_joint_command
from mpmpc_common.command_auth import (
    ACCEPTED,
    KEY_PARAMETER,
    TAG_BYTES,
    CommandGate,
    CommandKey,
    CommandSigner,
    load_command_key,
    write_key_file,
)
from mpmpc_common.parameters import ParameterError
from mpmpc_common.ros_interface import LEG_NAMES

NAMES = tuple(name.encode() for name in LEG_NAMES)
DT, LEAD, HANDOVER = 10_000_000, 2_000_000, 50_000_000          # [ns]
MS = 1_000_000


@pytest.fixture
def key() -> CommandKey:
    return CommandKey(secrets.token_bytes(32))


def command(signer: CommandSigner | None, stamp_ns: int, u=(0.1, -0.2, 0.3, -0.4, 0.5, -0.6)) -> bytes:
    writer = JointStateWriter(LEG_NAMES, ('effort',), TAG_BYTES if signer else 0)
    return writer.encode(stamp_ns, u, signer)


def admit(gate: CommandGate, data: bytes, now_ns: int) -> str:
    stamp, tag, names, effort = read_joint_command(data)
    return gate.admit(names, tag, stamp, effort, now_ns)


def gate_of(key, lockstep=False) -> CommandGate:
    return CommandGate(key, NAMES, HANDOVER, DT, LEAD, lockstep)


def test_a_signed_command_verifies_and_carries_epoch_and_sequence(key):
    signer = CommandSigner(key, epoch=bytes.fromhex('0011223344556677'))
    for seq in (1, 2):
        stamp, tag, _, effort = read_joint_command(command(signer, 123 * DT))
        assert len(tag) == TAG_BYTES and tag.startswith(b'0011223344556677:%016x:' % seq)
        assert key.verify(tag, stamp, effort) == (b'0011223344556677', seq)
    other = CommandKey(secrets.token_bytes(32))
    assert other.verify(tag, stamp, effort) is None                       # another run's key
    assert key.verify(tag, stamp + 1, effort) is None                     # another stamp
    assert key.verify(b'', stamp, effort) is None and key.verify(tag[:-1], stamp, effort) is None


def test_tampering_with_any_byte_of_a_signed_command_is_refused(key):
    """Every byte of the serialized message flipped: refused, or (padding, a string's NUL) read as the original."""
    signer = CommandSigner(key)
    original = command(signer, 7 * DT)
    content = read_joint_command(original)
    for i in range(len(original)):
        for flip in (0x01, 0x80):
            data = bytearray(original)
            data[i] ^= flip
            gate = gate_of(key)
            try:
                decoded = read_joint_command(bytes(data))
            except ValueError:
                continue
            verdict = gate.admit(decoded[2], decoded[1], decoded[0], decoded[3], 0)
            assert verdict != ACCEPTED or decoded == content, (i, flip)
    assert gate_of(key).admit(content[2], content[1], content[0], content[3], 0) == ACCEPTED


def test_only_the_accepted_epoch_with_rising_sequence_numbers_is_used(key):
    gate, first, second = gate_of(key), CommandSigner(key), CommandSigner(key)
    now = 1_000 * DT
    a1 = command(first, now)
    assert admit(gate, a1, now) == ACCEPTED                                # the first valid epoch
    assert admit(gate, command(second, now + DT), now + MS) == 'foreign_epoch'   # another one, meanwhile
    assert admit(gate, a1, now + 2 * MS) == 'replayed'                     # the same command again
    a2, a3 = command(first, now + DT), command(first, now + 2 * DT)
    assert admit(gate, a3, now + 3 * MS) == ACCEPTED
    assert admit(gate, a2, now + 4 * MS) == 'replayed'                     # an older sequence number
    assert admit(gate, command(None, now + 3 * DT), now + 5 * MS) == 'bad_mac'            # unsigned
    wrong_names = JointStateWriter(['leg_1'] * 6, ('effort',), TAG_BYTES).encode(now + 3 * DT, np.zeros(6), first)
    assert admit(gate, wrong_names, now + 6 * MS) == 'wrong_names'
    assert gate.counts == {ACCEPTED: 2, 'wrong_names': 1, 'bad_mac': 1, 'foreign_epoch': 1, 'replayed': 2, 'jump': 0,
                           'stale': 0}
    assert gate.handovers == 0


def test_a_new_epoch_takes_over_only_after_the_old_one_fell_silent(key):
    gate, old, new = gate_of(key), CommandSigner(key), CommandSigner(key)
    t = 1_000 * DT
    assert admit(gate, command(old, t), t) == ACCEPTED
    assert admit(gate, command(new, t + DT), t + HANDOVER) == 'foreign_epoch'      # silent exactly that long
    assert admit(gate, command(new, t + 2 * DT), t + HANDOVER + 1) == ACCEPTED     # longer: hand-over
    assert gate.handovers == 1
    assert admit(gate, command(old, t + 3 * DT), t + HANDOVER + 2) == 'foreign_epoch'   # the old one back
    # An authentic command keeps its epoch alive even when it is stale (the controller is there).
    assert admit(gate, command(new, t), t + 2 * HANDOVER) == 'stale'
    assert admit(gate, command(old, t + 4 * DT), t + 2 * HANDOVER + HANDOVER // 2) == 'foreign_epoch'


def test_a_stale_replay_of_an_old_epoch_never_takes_over(key):
    gate, old, new = gate_of(key), CommandSigner(key), CommandSigner(key)
    t = 1_000 * DT
    recorded = command(old, t)
    assert admit(gate, recorded, t) == ACCEPTED
    taking_over = command(new, t + 10 * DT)
    assert admit(gate, taking_over, t + 2 * HANDOVER) == ACCEPTED                     # hand-over
    assert admit(gate, recorded, t + 4 * HANDOVER) == 'stale'          # old epoch, the new one silent: too old
    assert gate.epoch == read_joint_command(taking_over)[1][:16] and gate.handovers == 1


def test_real_time_staleness_follows_the_ticks(key):
    """Command k is due at the tick before sample k+1 (LEAD before it): after that tick it is stale,
    as is one stamped before the newest used."""
    gate, signer = gate_of(key), CommandSigner(key)
    k = 1_000
    s = k * DT + 300_000                                   # the ship stamps a little after the whole period
    gate.ticked(k * DT - LEAD + 200_000)                   # the tick before sample k (woke 0.2 ms late)
    assert not gate.stale(s)
    assert admit(gate, command(signer, s), 0) == ACCEPTED  # in before its tick: used
    gate.ticked((k + 1) * DT - LEAD + 3 * MS)              # its tick, even 3 ms late, is its own
    assert gate.stale(s) and not gate.stale(s + DT)
    assert admit(gate, command(signer, s + DT), 1) == ACCEPTED
    assert admit(gate, command(signer, s + DT - 1), 2) == 'stale'        # older than the newest used
    assert admit(gate, command(signer, s + DT), 3) == ACCEPTED           # the same sample again: not older
    gate.ticked((k + 2) * DT - LEAD)
    assert admit(gate, command(signer, s + DT), 4) == 'stale'            # after its tick
    assert admit(gate, command(signer, s + 5 * DT), 5) == ACCEPTED       # ahead: due at a later tick


def test_lockstep_uses_only_the_present_samples_command(key):
    gate, signer = gate_of(key, lockstep=True), CommandSigner(key)
    gate.stepped_to(5 * DT)
    assert admit(gate, command(signer, 4 * DT), 0) == 'stale'
    assert admit(gate, command(signer, 6 * DT), 0) == 'stale'
    assert admit(gate, command(signer, 5 * DT), 0) == ACCEPTED


def test_without_a_key_names_and_staleness_still_decide(key):
    gate = gate_of(None, lockstep=True)
    gate.stepped_to(5 * DT)
    assert admit(gate, command(None, 5 * DT), 0) == ACCEPTED
    assert admit(gate, command(CommandSigner(key), 5 * DT), 0) == ACCEPTED   # a tag means nothing then
    assert admit(gate, command(None, 4 * DT), 0) == 'stale'
    wrong = JointStateWriter([f'leg_{i}' for i in range(6, 0, -1)], ('effort',)).encode(5 * DT, np.zeros(6))
    assert admit(gate, wrong, 0) == 'wrong_names'


def test_key_files_are_owner_only_and_refused_otherwise(tmp_path):
    path = str(tmp_path / 'command.key')
    write_key_file(path)
    assert os.stat(path).st_mode & 0o777 == 0o600
    key = load_command_key({KEY_PARAMETER: path})
    tag = CommandSigner(key)(0, b'')
    assert key.verify(tag, 0, b'') is not None
    assert load_command_key({KEY_PARAMETER: ''}) is None
    with pytest.raises(FileExistsError):
        write_key_file(path)                               # never over an existing file
    os.chmod(path, 0o640)
    with pytest.raises(ParameterError, match=r"'safety.command_key_file'.*mode 0640"):
        load_command_key({KEY_PARAMETER: path})
    with pytest.raises(ParameterError, match="'safety.command_key_file': cannot read"):
        load_command_key({KEY_PARAMETER: str(tmp_path / 'missing.key')})
    bad = tmp_path / 'bad.key'
    bad.write_text('not hex\n')
    bad.chmod(0o600)
    with pytest.raises(ParameterError, match='does not hold a key'):
        load_command_key({KEY_PARAMETER: str(bad)})


def test_each_of_many_signed_commands_verifies_with_its_own_sequence_number(key):
    """The tags of a run's commands, each checked by the plant: its own sequence, never another stamp's
    (the cost per command is tests/benchmarks/bench_command_auth.py's figure, a few microseconds)."""
    signer, effort = CommandSigner(key), np.zeros(6).tobytes()
    tags = [signer(i, effort) for i in range(2000)]
    sequences = [key.verify(tag, i, effort)[1] for i, tag in enumerate(tags)]
    assert sequences == sorted(set(sequences)) and len(sequences) == len(tags)
    assert all(key.verify(tag, i + 1, effort) is None for i, tag in enumerate(tags[:100]))
