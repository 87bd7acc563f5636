"""Every chain message signed (mpmpc_common.command_auth), without ROS: the tag in the frame id, the gate's
epochs, replays and sequence jumps, and the key's hand-over on a pipe."""
from __future__ import annotations

import os
import secrets
import subprocess
import sys

import numpy as np
import pytest

from mpmpc_common.cdr_codec import ImuWriter, JointStateWriter, PathWriter, read_imu_orientation, read_path_orientations
from mpmpc_common.command_auth import (
    KEY_FD_ENV,
    SEQUENCE_WINDOW,
    SIGNED_SUFFIX,
    TAG_BYTES,
    CommandGate,
    CommandKey,
    CommandSigner,
    MessageGate,
    MessageSigner,
    key_pipe,
    signed_frame,
    verify_message,
)
from mpmpc_common.ros_interface import FORECAST, IMU, LEG_NAMES, LEG_STATE, SHIP_FRAME, WORLD_FRAME

HANDOVER = 50_000_000     # [ns]


@pytest.fixture
def key() -> CommandKey:
    return CommandKey(secrets.token_bytes(32))


def imu_writer() -> ImuWriter:
    return ImuWriter(signed_frame(SHIP_FRAME), [0.0] * 9, [-1.0] + [0.0] * 8, [-1.0] + [0.0] * 8)


def test_a_signed_message_keeps_its_type_and_frame_and_verifies(key):
    """The tag sits after the frame id and '#': the message reads as before, its frame is the frame plus
    67 bytes, and its MAC holds for its topic only; epoch and sequence are the signer's."""
    sign = MessageSigner(key, IMU, epoch=bytes.fromhex('0011223344556677'))
    data = sign(imu_writer().encode(30_000_000, (0.0, 0.0, 0.0, 1.0)))
    stamp, frame, q = read_imu_orientation(data)
    assert stamp == 30_000_000 and q == (0.0, 0.0, 0.0, 1.0)
    assert frame[:-SIGNED_SUFFIX] == SHIP_FRAME.encode() and frame[-TAG_BYTES - 1:-TAG_BYTES] == b'#'
    assert frame[-TAG_BYTES:].startswith(b'0011223344556677:0000000000000001:')
    assert verify_message(key, IMU, data) == (b'0011223344556677', 1)
    assert verify_message(key, FORECAST, data) is None                 # not a message of another topic
    assert verify_message(CommandKey(secrets.token_bytes(32)), IMU, data) is None
    assert verify_message(key, IMU, sign(imu_writer().encode(40_000_000, (0.0, 0.0, 0.0, 1.0))))[1] == 2


def test_every_byte_but_none_outside_the_mac_is_covered(key):
    """A change of any one byte of a signed forecast (stamp, frame, poses, epoch, sequence, the MAC) fails it."""
    writer = PathWriter(3, WORLD_FRAME, signed_frame(WORLD_FRAME))
    data = MessageSigner(key, FORECAST)(writer.encode(0, np.arange(1, 4) * 10_000_000,
                                                      np.tile([0.0, 0.0, 0.0, 1.0], (3, 1))))
    assert read_path_orientations(data)[1][:-SIGNED_SUFFIX] == WORLD_FRAME.encode()
    assert verify_message(key, FORECAST, data) is not None
    for i in range(4, len(data)):
        forged = bytearray(data)
        forged[i] ^= 0x01
        assert verify_message(key, FORECAST, bytes(forged)) is None, i


def test_the_gate_drops_the_unsigned_the_replayed_a_jump_and_a_second_epoch(key):
    """Per topic: the first valid epoch is taken; an unsigned or wrongly keyed message is unauthenticated,
    a copy replayed, a sequence more than SEQUENCE_WINDOW ahead (signed with the right key) a jump that
    leaves the genuine sender in charge; a gap of SEQUENCE_WINDOW passes; another epoch only after the
    first was silent for the hand-over time. Each counted by topic and reason."""
    gate = MessageGate(key, {IMU: 'imu'}, HANDOVER)
    writer, plain = imu_writer(), ImuWriter(SHIP_FRAME, [0.0] * 9, [-1.0] + [0.0] * 8, [-1.0] + [0.0] * 8)
    genuine, other = MessageSigner(key, IMU), MessageSigner(key, IMU)
    q = (0.0, 0.0, 0.0, 1.0)

    def admit(data, now_ns=0):
        return gate.frame(IMU, data, read_imu_orientation(data)[1], now_ns)

    first = genuine(writer.encode(0, q))
    assert admit(first) == (SHIP_FRAME.encode(), None)
    assert admit(first) == (None, 'replayed')
    assert admit(plain.encode(10_000_000, q)) == (None, 'unauthenticated')
    assert admit(MessageSigner(CommandKey(secrets.token_bytes(32)), IMU)(writer.encode(10_000_000, q))) == \
        (None, 'unauthenticated')
    assert admit(other(writer.encode(10_000_000, q)), now_ns=HANDOVER) == (None, 'foreign_epoch')
    genuine.__dict__['_commands'].sequence += 10**9                # the key's holder: one packet 1e9 ahead
    assert admit(genuine(writer.encode(10_000_000, q))) == (None, 'jump')
    genuine.__dict__['_commands'].sequence -= 10**9 + 1
    assert admit(genuine(writer.encode(10_000_000, q)))[1] is None   # the genuine sequence goes on
    genuine.__dict__['_commands'].sequence += SEQUENCE_WINDOW - 1    # SEQUENCE_WINDOW - 1 messages lost
    assert admit(genuine(writer.encode(20_000_000, q)), now_ns=HANDOVER)[1] is None
    assert admit(other(writer.encode(30_000_000, q)), now_ns=2 * HANDOVER + 1) == (SHIP_FRAME.encode(), None)
    assert gate.counts == {'dropped_imu_unauthenticated': 2, 'dropped_imu_foreign_epoch': 1,
                           'dropped_imu_replayed': 1, 'dropped_imu_jump': 1}


def test_without_a_key_every_message_passes_as_it_came():
    gate = MessageGate(None, {LEG_STATE: 'leg_state'}, HANDOVER)
    data = JointStateWriter(LEG_NAMES, ('position',)).encode(0, np.ones(6))
    assert gate.frame(LEG_STATE, data, b'', 0) == (b'', None)
    assert not any(gate.counts.values())


def test_a_command_sequence_jump_is_dropped_and_the_controller_keeps_the_plant():
    """With the key, one command 1e9 ahead is a jump: the genuine controller's next command is still taken."""
    key = CommandKey(secrets.token_bytes(32))
    names = tuple(name.encode() for name in LEG_NAMES)
    gate, signer = CommandGate(key, names, HANDOVER, 10_000_000, 2_000_000, lockstep=True), CommandSigner(key)
    writer = JointStateWriter(LEG_NAMES, ('effort',), TAG_BYTES)
    from mpmpc_common.cdr_codec import read_joint_command

    def admit(stamp):
        gate.stepped_to(stamp)
        s, tag, n, effort = read_joint_command(writer.encode(stamp, np.zeros(6), signer))
        return gate.admit(n, tag, s, effort, 0)

    assert admit(0) == 'accepted'
    signer.sequence += 10**9
    assert admit(10_000_000) == 'jump'
    signer.sequence -= 10**9 + 1
    assert admit(10_000_000) == 'accepted' and gate.counts['jump'] == 1


def test_the_key_is_handed_over_on_a_pipe_read_once_and_closed(key):
    """A child reads the key from the fd in KEY_FD_ENV, closes it and removes the variable: the same key
    (a command it signs verifies here), no fd left open, nothing in its environment afterwards."""
    fd = key_pipe(key)
    script = ('import os, sys; from mpmpc_common.command_auth import inherited_key, CommandSigner, KEY_FD_ENV\n'
              'k = inherited_key(); fd = int(sys.argv[1])\n'
              'open_ = True\n'
              'try: os.fstat(fd)\n'
              'except OSError: open_ = False\n'
              'print(CommandSigner(k, bytes(8))(5, b"x").decode(), open_, KEY_FD_ENV in os.environ)')
    try:
        out = subprocess.run([sys.executable, '-c', script, str(fd)], pass_fds=(fd,), capture_output=True, text=True,
                             env=dict(os.environ, **{KEY_FD_ENV: str(fd)}), check=True).stdout.split()
    finally:
        os.close(fd)
    assert out[0] == CommandSigner(key, bytes(8))(5, b'x').decode() and out[1:] == ['False', 'False']
