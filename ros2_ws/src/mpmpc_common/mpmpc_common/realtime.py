"""Real-time scheduling of a process: SCHED_FIFO, locked memory, CPU affinity.

As ros2_control's realtime_tools do for a control thread, but for the whole
process and before rclpy starts: threads inherit their creator's policy, so
the DDS threads that carry the chain's messages run at the same priority as
the executor that answers them (a message waiting in a normal-priority
receive thread behind a CPU hog is as late as a delayed callback).
Where the system refuses (no CAP_SYS_NICE, an RLIMIT_MEMLOCK too small),
the process runs on with normal scheduling and says so.
"""
from __future__ import annotations

import argparse
import ctypes
import ctypes.util
import os
from typing import Sequence

MAX_PRIORITY = 98            # 99 is the kernel's own watchdogs' and migration threads'
_MCL_CURRENT, _MCL_FUTURE = 1, 2


def parse_cpus(text: str) -> list[int]:
    """``'0,1'`` or ``'0-3'`` (or a mix) -> sorted CPU numbers; ValueError if malformed."""
    cpus: set[int] = set()
    for part in text.split(','):
        first, _, last = part.strip().partition('-')
        low, high = int(first), int(last or first)
        if low < 0 or high < low:
            raise ValueError(f'{part!r} is not a CPU or a range of CPUs')
        cpus.update(range(low, high + 1))
    return sorted(cpus)


def add_realtime_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--rt-priority', type=int, default=0, metavar='N',
                        help=f'run with SCHED_FIFO priority N (1-{MAX_PRIORITY}) and locked memory; '
                             '0 (default): normal scheduling')
    parser.add_argument('--cpus', type=parse_cpus, metavar='LIST',
                        help="pin to these CPUs, e.g. '1' or '0-1' (default: any)")


def check_realtime_arguments(args: argparse.Namespace) -> str | None:
    """Why the options cannot be used (one line), or None."""
    if not 0 <= args.rt_priority <= MAX_PRIORITY:
        return f'--rt-priority {args.rt_priority}: allowed 0 (normal scheduling) to {MAX_PRIORITY}'
    if args.cpus is not None:
        available = os.sched_getaffinity(0)
        if not set(args.cpus) <= available:
            return f'--cpus {args.cpus}: this process may run on CPUs {sorted(available)} only'
    return None


def realtime_argv(priority: int, cpus: Sequence[int] | None) -> list[str]:
    """The same options for a child process's command line."""
    argv = ['--rt-priority', str(priority)] if priority else []
    return argv + (['--cpus', ','.join(map(str, cpus))] if cpus else [])


def apply_realtime(priority: int, cpus: Sequence[int] | None = None) -> list[str]:
    """Make this process real-time as far as the system allows; the warnings of what it refused.

    Parameters
    ----------
    priority : int
        SCHED_FIFO priority (1 ... ``MAX_PRIORITY``); 0 leaves scheduling and memory alone.
    cpus : sequence of int, optional
        CPUs to run on.
    """
    warnings = []
    if cpus:
        try:
            os.sched_setaffinity(0, cpus)
        except OSError as exc:
            warnings.append(f'CPU affinity {list(cpus)} refused ({exc.strerror}): running on any CPU')
    if not priority:
        return warnings
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except OSError as exc:
        warnings.append(f'SCHED_FIFO priority {priority} refused ({exc.strerror}): normal scheduling '
                        '(needs root or CAP_SYS_NICE, or an rtprio limit in /etc/security/limits.conf)')
    libc = ctypes.CDLL(ctypes.util.find_library('c'), use_errno=True)
    if libc.mlockall(_MCL_CURRENT | _MCL_FUTURE) != 0:
        warnings.append(f'mlockall refused ({os.strerror(ctypes.get_errno())}): memory may be paged out '
                        '(raise RLIMIT_MEMLOCK, ulimit -l)')
    return warnings


def scheduling() -> tuple[str, int, list[int]]:
    """(policy name, priority, CPUs) this process runs with."""
    policy = os.sched_getscheduler(0)
    name = {os.SCHED_FIFO: 'SCHED_FIFO', os.SCHED_RR: 'SCHED_RR'}.get(policy, 'SCHED_OTHER')
    return name, os.sched_getparam(0).sched_priority, sorted(os.sched_getaffinity(0))
