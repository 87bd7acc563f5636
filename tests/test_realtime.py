"""Real-time scheduling options (mpmpc_common.realtime): applied where allowed, refused with a warning."""
import argparse
import json
import os
import subprocess
import sys

import pytest

from mpmpc_common.realtime import (
    MAX_PRIORITY,
    add_realtime_arguments,
    check_realtime_arguments,
    parse_cpus,
    realtime_argv,
)

_APPLY = """
import json, os, sys
from mpmpc_common.realtime import apply_realtime, scheduling
if len(sys.argv) > 2:
    os.setuid(int(sys.argv[2]))                    # an unprivileged user
warnings = apply_realtime(int(sys.argv[1]), [0])
print(json.dumps({'warnings': warnings, 'scheduling': scheduling()}))
"""


def _apply(priority: int, *user: str) -> dict:
    out = subprocess.run([sys.executable, '-c', _APPLY, str(priority), *user], capture_output=True, text=True,
                         check=True)
    return json.loads(out.stdout)


def test_cpu_lists_and_ranges():
    assert parse_cpus('1') == [1] and parse_cpus('0-2') == [0, 1, 2] and parse_cpus('3,0-1') == [0, 1, 3]
    for bad in ('', 'a', '2-1', '-1'):
        with pytest.raises(ValueError):
            parse_cpus(bad)


def test_options_are_checked_and_passed_on():
    parser = argparse.ArgumentParser()
    add_realtime_arguments(parser)
    assert check_realtime_arguments(parser.parse_args([])) is None
    assert 'allowed 0' in check_realtime_arguments(parser.parse_args(['--rt-priority', str(MAX_PRIORITY + 1)]))
    assert 'may run on CPUs' in check_realtime_arguments(parser.parse_args(['--cpus', '4096']))
    args = parser.parse_args(realtime_argv(20, [0, 1]))
    assert (args.rt_priority, args.cpus) == (20, [0, 1]) and realtime_argv(0, None) == []


@pytest.mark.skipif(os.geteuid() != 0, reason='SCHED_FIFO needs root or CAP_SYS_NICE')
def test_a_privileged_process_runs_sched_fifo_with_locked_memory():
    got = _apply(20)
    assert got['warnings'] == [] and got['scheduling'] == ['SCHED_FIFO', 20, [0]]


@pytest.mark.skipif(os.geteuid() != 0, reason='needs root to become an unprivileged user')
def test_an_unprivileged_process_is_warned_and_keeps_normal_scheduling():
    got = _apply(20, '65534')
    assert got['scheduling'][:2] == ['SCHED_OTHER', 0]
    assert any('SCHED_FIFO priority 20 refused' in w for w in got['warnings']), got
