"""Every console script answers --help from argparse alone, documenting every option with its default."""
import re
import subprocess
import sys
from pathlib import Path

import pytest

from mpmpc_bringup.cli import MODULES
from mpmpc_common.cli_args import PARSERS

SETUP = Path(__file__).parents[1] / 'ros2_ws' / 'src' / 'mpmpc_bringup' / 'setup.py'


def test_every_console_script_goes_through_the_light_parser():
    scripts = dict(re.findall(r"'(mpmpc-[\w-]+) = ([\w.:]+)'", SETUP.read_text()))
    assert set(scripts) == set(PARSERS) == set(MODULES)
    assert all(target.startswith('mpmpc_bringup.cli:') for target in scripts.values())


@pytest.mark.parametrize('prog', sorted(PARSERS))
def test_help_documents_every_option_with_its_default(prog):
    done = subprocess.run([sys.executable, '-c', f'from mpmpc_bringup.cli import run; run({prog!r}, ["--help"])'],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0 and done.stdout.startswith(f'usage: {prog}')
    assert '``' not in done.stdout and ':func:' not in done.stdout          # no RST markup
    # Loading the program is what --help must not do.
    probe = subprocess.run([sys.executable, '-c', 'import sys; from mpmpc_bringup.cli import run\n'
                            'try:\n    run(%r, ["--help"])\nexcept SystemExit:\n    pass\n'
                            'print(sorted(m for m in ("numpy", "rclpy", "matplotlib") if m in sys.modules))' % prog],
                           capture_output=True, text=True, timeout=60)
    assert probe.stdout.strip().splitlines()[-1] == '[]'
    for action in PARSERS[prog]()._actions:
        if action.option_strings and action.dest != 'help':
            assert 'default' in action.help or 'required' in action.help, (prog, action.option_strings)


def test_launch_help_says_what_runs_by_default():
    text = PARSERS['mpmpc-launch']().format_help()
    assert 'five processes' in text and '--in-process' in text
