"""Output paths checked before a program's work: an unwritable one ends it at start, not after the run."""
from __future__ import annotations

import os
from typing import Iterable


def file_problem(path: str) -> str | None:
    """Why ``path`` cannot be written as a file (None: it can): a missing or read-only directory, a
    directory or a read-only file in its place."""
    full = os.path.abspath(path)
    directory = os.path.dirname(full)
    if os.path.isdir(full):
        return 'it is a directory'
    if not os.path.isdir(directory):
        return f'no directory {directory}'
    if not os.access(directory, os.W_OK | os.X_OK):
        return f'directory {directory} is not writable'
    if os.path.exists(full) and not os.access(full, os.W_OK):
        return 'the file is not writable'
    return None


def directory_problem(path: str) -> str | None:
    """Why ``path`` cannot be an output directory (None: it can): it exists and is not a writable
    directory, or its nearest existing parent is not writable (it would be created there)."""
    full = os.path.abspath(path)
    if os.path.exists(full):
        if not os.path.isdir(full):
            return 'it is not a directory'
        return None if os.access(full, os.W_OK | os.X_OK) else 'the directory is not writable'
    parent = os.path.dirname(full)
    while not os.path.exists(parent):
        parent = os.path.dirname(parent)
    if not os.path.isdir(parent) or not os.access(parent, os.W_OK | os.X_OK):
        return f'cannot be created: {parent} is not a writable directory'
    return None


def output_problem(files: Iterable[tuple[str, str | None]] = (),
                   directories: Iterable[tuple[str, str | None]] = ()) -> str | None:
    """The first unwritable output as one line, ``'<option> <path>: <why>'``, or None.

    ``files`` and ``directories`` are (option, path) pairs; a None path (not asked for) is skipped.
    """
    for checks, problem in ((files, file_problem), (directories, directory_problem)):
        for option, path in checks:
            if path:
                why = problem(path)
                if why:
                    return f'cannot write {option} {path}: {why}'
    return None
