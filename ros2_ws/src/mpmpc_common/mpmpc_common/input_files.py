"""Bounded first checks of the files a program reads, made before its heavy imports (numba, scipy,
rclpy): a parameter file that is no parameter file (a billion-laughs YAML, random bytes), an RAO table
or scatter table that is not text, a recording that is not MCAP or holds no complete record. Each check
reads a bounded prefix of the file and raises :class:`InputFileError`, whose message is one line that
quotes at most a bounded prefix of what it found; the program prints it and exits 2.

The checks are the cheap part of what the programs' own readers check again in full
(:func:`mpmpc_common.parameters.read_ros_yaml`, ``RaoTable.from_csv``, ``read_scatter``,
``read_recording``): a file that passes here may still be refused there, after the imports.
"""
from __future__ import annotations

import os
import struct
from pathlib import Path
from typing import Iterable

# A text table (RAO, scatter) larger than this is not one: 36 headings x 200 frequencies is ~0.5 MB.
MAX_TABLE_FILE_BYTES = 64 << 20
# What an error message quotes of a file's content at most [characters].
MAX_QUOTED_CHARS = 60
MCAP_MAGIC = bytes((137, 77, 67, 65, 80, 48, 13, 10))
_MCAP_RECORD_HEAD = struct.Struct('<BQ')      # opcode, record length [bytes]
_MCAP_MESSAGE, _MCAP_CHUNK = 0x05, 0x06
# Records read past before a recording without a complete message or chunk is given up on here.
_MCAP_MAX_SCANNED_RECORDS = 100_000


class InputFileError(ValueError):
    """A file that a program cannot use; the message is one line naming it and the problem."""


def quoted(text: str, limit: int = MAX_QUOTED_CHARS) -> str:
    """``text`` as a one-line repr, cut to about ``limit`` characters (with '...') without building a
    longer one."""
    return repr(text[:limit]) + ('...' if len(text) > limit else '')


def _size(path: str | Path, what: str) -> int:
    try:
        return os.stat(path).st_size
    except OSError as exc:
        raise InputFileError(f'{what} {quoted(str(path), 200)}: cannot read: {exc.strerror or exc}') from None


def read_text(path: str | Path, what: str, max_bytes: int = MAX_TABLE_FILE_BYTES) -> str:
    """The UTF-8 text of a file of at most ``max_bytes`` bytes.

    Parameters
    ----------
    path : the file
    what : how messages name it, e.g. ``'ship.rao_file'``
    max_bytes : the largest size allowed [bytes]

    Raises
    ------
    InputFileError
        Missing, unreadable, larger than ``max_bytes``, or not UTF-8.
    """
    size = _size(path, what)
    if size > max_bytes:
        raise InputFileError(f'{what} {path} has {size} bytes; allowed: at most {max_bytes}')
    try:
        with open(path, 'rb') as f:
            data = f.read(max_bytes + 1)
    except OSError as exc:
        raise InputFileError(f'{what} {path}: cannot read: {exc.strerror or exc}') from None
    if len(data) > max_bytes:                 # grew since the stat
        raise InputFileError(f'{what} {path} has more than {max_bytes} bytes')
    try:
        return data.decode('utf-8')
    except UnicodeDecodeError as exc:
        raise InputFileError(f'{what} {path} is not UTF-8 text (byte {exc.start} is not)') from None


def check_params_file(path: str | Path) -> dict:
    """The flat parameters of a ROS 2 parameter file, read with the bounds of
    :func:`~mpmpc_common.parameters.read_ros_yaml` (size, UTF-8, no aliases, bounded quotes); not validated.

    Raises
    ------
    InputFileError
        The file cannot be read or is no parameter file (the ParameterError's one line).
    """
    # yaml and numpy: ~0.2 s, ~30 MB
    from .parameters import ParameterError, read_ros_yaml
    try:
        return read_ros_yaml(path)
    except ParameterError as exc:
        raise InputFileError(str(exc)) from None


def check_table_file(path: str | Path, what: str, first_column: str) -> None:
    """A CSV table's first check: UTF-8, at most MAX_TABLE_FILE_BYTES, and its first line that is not a
    ``#`` comment starts with the column ``first_column``."""
    text = read_text(path, what)
    header = next((line for line in text.splitlines() if line.strip() and not line.lstrip().startswith('#')), '')
    if header.split(',', 1)[0].strip() != first_column:
        raise InputFileError(f'{what} {path}: header {quoted(header)}; expected one starting with {first_column}')


def check_mcap_file(path: str | Path) -> None:
    """A recording's first check: MCAP magic at the start, and a complete chunk or message record before
    the file ends (record headers only are read, their bodies skipped: ~1 ms for a 100 MB file).

    Raises
    ------
    InputFileError
        Missing, unreadable, not MCAP, or truncated before its first chunk or message.
    """
    size = _size(path, 'recording')
    try:
        with open(path, 'rb') as f:
            if f.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
                raise InputFileError(f'{path} is not an MCAP file (no MCAP magic at the start)')
            offset = len(MCAP_MAGIC)
            for _ in range(_MCAP_MAX_SCANNED_RECORDS):
                head = f.read(_MCAP_RECORD_HEAD.size)
                if len(head) < _MCAP_RECORD_HEAD.size:
                    break
                opcode, length = _MCAP_RECORD_HEAD.unpack(head)
                offset += _MCAP_RECORD_HEAD.size
                if length > size - offset:
                    break
                if opcode in (_MCAP_MESSAGE, _MCAP_CHUNK):
                    return
                offset += length
                f.seek(offset)
            else:
                return                        # records without end: let the full reader judge them
    except OSError as exc:
        raise InputFileError(f'{path}: cannot read: {exc.strerror or exc}') from None
    raise InputFileError(f'{path}: no complete chunk of messages: nothing recoverable ({size} bytes)')


def check_program_inputs(prog: str, args) -> None:
    """The first checks of the files ``prog``'s parsed arguments ``args`` name: ``--params`` (and the RAO
    table it names), ``--scatter``, the recordings of mpmpc-replay / mpmpc-report.

    Raises
    ------
    InputFileError
        The first file that fails its check.
    """
    params_file = getattr(args, 'params', None)
    if params_file:
        flat = check_params_file(params_file)
        rao = flat.get('ship.rao_file')
        if isinstance(rao, str) and rao:
            check_table_file(rao, 'ship.rao_file', 'omega_rad_s')
    scatter = getattr(args, 'scatter', None)
    if scatter:
        check_table_file(scatter, '--scatter', 'hs_m')
    recordings: Iterable[str] = ([args.file] if prog == 'mpmpc-replay' else
                                 args.files if prog == 'mpmpc-report' else [])
    for path in recordings:
        check_mcap_file(path)


def ros_params_files(argv: list[str]) -> list[str]:
    """The files of ``--params-file FILE`` in the ``--ros-args`` part of a node's command line."""
    if '--ros-args' not in argv:
        return []
    ros = argv[argv.index('--ros-args') + 1:]
    return [ros[i + 1] for i, a in enumerate(ros[:-1]) if a == '--params-file']
