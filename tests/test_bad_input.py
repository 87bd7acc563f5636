"""Every program refuses a file that is no input of its kind (a billion-laughs or random-byte parameter
file, a recording that is not MCAP or holds no complete record, an RAO or scatter table of random bytes)
with exit code 2, one line on stderr, no traceback, and under 200 MB: the files get their first check
before the programs' heavy imports (mpmpc_common.input_files). The time it takes (goal < 2 s) is
tests/benchmarks/bench_bad_input.py's figure."""
from __future__ import annotations

import os
import random
import subprocess
import sys

import pytest

from mpmpc_common.input_files import (
    InputFileError,
    check_mcap_file,
    check_table_file,
    quoted,
    read_text,
    ros_params_files,
)

MAX_RSS_KB = 200 * 1024
LAUGHS = ''.join(f'{c}: &{c} [{",".join([f"*{p}"] * 9) if p.strip() else ",".join(["lol"] * 9)}]\n'
                 for p, c in zip(' abcdefgh', 'abcdefghi'))
PROGRAMS = ('mpmpc-sim', 'mpmpc-launch', 'mpmpc-params', 'mpmpc-identify', 'mpmpc-sweep', 'mpmpc-record')
NODES = ('mpmpc-controller', 'mpmpc-plant', 'mpmpc-predictor', 'mpmpc-ship-sim', 'mpmpc-visualizer')
MCAP_MAGIC = bytes((137, 77, 67, 65, 80, 48, 13, 10))


def bad_files(directory) -> dict[str, str]:
    """name -> path of each bad file, written into ``directory``."""
    rng = random.Random(0)
    contents = {'laughs.yaml': LAUGHS.encode(), 'random.yaml': rng.randbytes(4096),
                'random.mcap': rng.randbytes(4096), 'text.mcap': b'ros2 bag\n', 'empty.mcap': b'',
                # the magic and a header record, then a chunk record cut short: nothing complete
                'truncated.mcap': MCAP_MAGIC + bytes([0x01]) + (0).to_bytes(8, 'little')
                + bytes([0x06]) + (10**6).to_bytes(8, 'little') + rng.randbytes(100),
                'random.csv': rng.randbytes(4096), 'header.csv': b'x' * 100_000 + b'\n1,2,3\n'}
    paths = {}
    for name, data in contents.items():
        paths[name] = str(directory / name)
        with open(paths[name], 'wb') as f:
            f.write(data)
    return paths


def command(prog: str) -> list[str]:
    """The installed console script's body, run by this interpreter."""
    module = 'mpmpc_common.node_entry' if prog in ('mpmpc-controller', 'mpmpc-plant', 'mpmpc-predictor',
                                                   'mpmpc-ship-sim') else 'mpmpc_bringup.cli'
    return [sys.executable, '-c', f'import sys; from {module} import run; sys.exit(run({prog!r}, sys.argv))'
            if module == 'mpmpc_common.node_entry' else
            f'import sys; from {module} import run; sys.exit(run({prog!r}, sys.argv[1:]))']


_PEAK_OF_CHILD = ('import resource, subprocess, sys\n'
                  'code = subprocess.run(sys.argv[1:]).returncode\n'
                  'print("peak_rss_kb", resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)\n'
                  'sys.exit(code)')


def refuses(prog: str, args: list[str], expected: str) -> None:
    """``prog args`` exits 2 with one line naming ``expected`` on stderr, no traceback, under MAX_RSS_KB."""
    # Started by a small Python that reports the peak RSS of its one child: a child of this large test process
    # would inherit its high-water mark (vfork/fork, kept over exec) and read as large as pytest itself.
    result = subprocess.run([sys.executable, '-c', _PEAK_OF_CHILD, *command(prog), *args], capture_output=True,
                            text=True, timeout=120, env={**os.environ, 'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'})
    *_, peak_line = result.stdout.splitlines() or ['']
    peak_kb = int(peak_line.removeprefix('peak_rss_kb '))
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 2, (prog, args, result.stderr[-2000:])
    assert len(lines) == 1 and lines[0].startswith(f'{prog}: ') and expected in lines[0], (prog, lines[:5])
    assert 'Traceback' not in result.stderr and len(lines[0]) < 400, lines[0][:400]
    assert peak_kb < MAX_RSS_KB, (prog, peak_kb)


@pytest.fixture(scope='module')
def files(tmp_path_factory):
    return bad_files(tmp_path_factory.mktemp('bad'))


@pytest.mark.parametrize('prog', PROGRAMS)
def test_programs_refuse_a_bad_parameter_file_before_their_imports(prog, files, tmp_path):
    extra = {'mpmpc-sweep': ['--out', str(tmp_path)], 'mpmpc-record': [str(tmp_path / 'x.mcap')]}.get(prog, [])
    refuses(prog, ['--params', files['laughs.yaml'], *extra], 'aliases (*name) are not allowed')
    refuses(prog, ['--params', files['random.yaml'], *extra], 'is not UTF-8 text')


@pytest.mark.parametrize('prog', NODES)
def test_nodes_refuse_a_bad_params_file(prog, files):
    refuses(prog, ['--ros-args', '--params-file', files['laughs.yaml']], 'aliases (*name) are not allowed')
    refuses(prog, ['--ros-args', '--params-file', files['random.yaml']], 'is not UTF-8 text')


@pytest.mark.parametrize('prog', ('mpmpc-replay', 'mpmpc-report'))
def test_replay_and_report_refuse_what_is_no_recording(prog, files, tmp_path):
    out = ['--out', str(tmp_path)] if prog == 'mpmpc-report' else []
    for name in ('random.mcap', 'text.mcap', 'empty.mcap'):
        refuses(prog, [files[name], *out], 'is not an MCAP file')
    refuses(prog, [files['truncated.mcap'], *out], 'nothing recoverable')
    refuses(prog, [files['random.mcap'] + '.missing', *out], 'cannot read')


def test_an_rao_table_and_a_scatter_table_of_random_bytes_are_refused(files, tmp_path):
    params = tmp_path / 'rao.yaml'
    params.write_text(f"/**:\n  ros__parameters:\n    ship:\n      rao_file: {files['random.csv']}\n")
    refuses('mpmpc-sim', ['--params', str(params)], 'ship.rao_file')
    refuses('mpmpc-sweep', ['--out', str(tmp_path), '--scatter', files['random.csv']], '--scatter')
    refuses('mpmpc-sweep', ['--out', str(tmp_path), '--scatter', files['header.csv']], "header 'xxx")


def test_checks_quote_a_bounded_prefix(files, tmp_path):
    with pytest.raises(InputFileError, match='is not UTF-8') as err:
        read_text(files['random.csv'], 'table')
    assert len(str(err.value)) < 200
    with pytest.raises(InputFileError, match=r"header 'x{60}'\.\.\.; expected") as err:
        check_table_file(files['header.csv'], 'table', 'hs_m')
    assert len(str(err.value)) < 300
    big = tmp_path / 'big.csv'
    with open(big, 'wb') as f:
        f.truncate(65 << 20)                   # sparse: no 65 MB written
    with pytest.raises(InputFileError, match='allowed: at most'):
        read_text(big, 'table')
    assert quoted('a' * 1000) == repr('a' * 60) + '...' and quoted('ab') == "'ab'"
    with pytest.raises(InputFileError, match='nothing recoverable'):
        check_mcap_file(files['truncated.mcap'])


def test_a_recording_with_a_complete_chunk_passes_the_first_check(tmp_path):
    path = tmp_path / 'ok.mcap'
    chunk = bytes([0x06]) + (4).to_bytes(8, 'little') + b'abcd'
    path.write_bytes(MCAP_MAGIC + bytes([0x01]) + (0).to_bytes(8, 'little') + chunk)
    check_mcap_file(path)                     # the full reader checks the chunk itself


def test_ros_params_files_are_the_ones_after_ros_args():
    assert ros_params_files(['--params-file', 'a', '--ros-args', '--params-file', 'b', '-p', 'x:=1',
                             '--params-file', 'c']) == ['b', 'c']
    assert ros_params_files(['--params-file', 'a']) == [] and ros_params_files(['--ros-args', '--params-file']) == []
