"""Test domain ids: no two holders, in one process or in two, ever get the same one."""
from __future__ import annotations

import subprocess
import sys
from contextlib import ExitStack
from pathlib import Path

import pytest

from mpmpc_bringup.ros_domains import DOMAINS, reserved_domain

HERE = Path(__file__).resolve().parent


def test_holders_get_every_id_once_and_then_none(tmp_path):
    with ExitStack() as stack:
        held = [stack.enter_context(reserved_domain(str(tmp_path))) for _ in DOMAINS]
        assert sorted(held) == sorted(DOMAINS) and 0 not in held
        with pytest.raises(RuntimeError, match='held'):
            stack.enter_context(reserved_domain(str(tmp_path)))
    with reserved_domain(str(tmp_path)) as again:        # all released
        assert again in DOMAINS


def test_an_id_held_by_another_process_is_skipped_until_it_ends(tmp_path):
    holder = subprocess.Popen(
        [sys.executable, '-c', 'import sys; from mpmpc_bringup.ros_domains import reserved_domain\n'
         f'with reserved_domain({str(tmp_path)!r}) as d:\n    print(d, flush=True); sys.stdin.read()'],
        cwd=HERE, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        theirs = int(holder.stdout.readline())
        with ExitStack() as stack:
            ours = [stack.enter_context(reserved_domain(str(tmp_path))) for _ in DOMAINS[1:]]
            assert theirs not in ours and sorted(ours + [theirs]) == sorted(DOMAINS)
        holder.communicate('', timeout=30)
    finally:
        holder.kill()
    with ExitStack() as stack:                            # the holder ended: its id is free again
        assert theirs in [stack.enter_context(reserved_domain(str(tmp_path))) for _ in DOMAINS]
