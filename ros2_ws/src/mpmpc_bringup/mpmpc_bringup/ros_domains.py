"""ROS 2 domain ids of graph runs: each held by one run (a launch, a test) at a time on this host.

Two graphs on one domain hear each other: a lockstep run stalls on the other's samples and a
real-time run files them (both ships stamp the same 10 ms grid). So a launch without a
``ROS_DOMAIN_ID`` of the user's takes one that no other run on the host holds, and the tests
take theirs the same way.
"""
from __future__ import annotations

import fcntl
import itertools
import os
import tempfile
from contextlib import contextmanager
from typing import Iterator

# Valid ROS 2 domain ids (the ones Fast DDS maps to ports on every host), without 0: the default of
# every other ROS 2 program here.
DOMAINS = (*range(1, 102), *range(215, 233))
LOCK_DIR = os.path.join(tempfile.gettempdir(), 'mpmpc-ros-domains')
_draws = itertools.count()


@contextmanager
def reserved_domain(lock_dir: str = LOCK_DIR) -> Iterator[int]:
    """A domain id that no other holder has, by a lock file per id under ``lock_dir``.

    The lock ends with the ``with`` block or with the process, however it ends.
    Draws start at a place of their own per process, so parallel runs seldom try
    the same ids.

    Raises
    ------
    RuntimeError
        If every id is held.
    """
    os.makedirs(lock_dir, exist_ok=True)
    start = os.getpid() * 7 + next(_draws)
    for i in range(len(DOMAINS)):
        domain = DOMAINS[(start + i) % len(DOMAINS)]
        fd = os.open(os.path.join(lock_dir, f'{domain}.lock'), os.O_CREAT | os.O_RDWR, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            continue
        try:
            yield domain
        finally:
            os.close(fd)
        return
    raise RuntimeError(f'all {len(DOMAINS)} ROS 2 domain ids are held by other runs on this host')
