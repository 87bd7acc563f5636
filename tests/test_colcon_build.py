"""colcon builds the workspace (symlinked as in the docker image, and copied); the install space runs."""
from __future__ import annotations

import json
import os
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ('mpmpc_common', 'mpmpc_ship_sim', 'mpmpc_predictor', 'mpmpc_controller', 'mpmpc_plant',
            'mpmpc_analysis', 'mpmpc_recording', 'mpmpc_bringup')


def _in_install_space(install: Path, command: str, tmp_path: Path) -> subprocess.CompletedProcess:
    """``command`` in bash after sourcing the install space's setup.bash, as a user would."""
    setup = shlex.quote(str(install / 'setup.bash'))
    return subprocess.run(['bash', '-c', f'source {setup} && {command}'], cwd=tmp_path, capture_output=True,
                          text=True, timeout=300)


@pytest.mark.parametrize('flags', [['--symlink-install'], []], ids=['symlink install (the docker image)', 'copies'])
def test_colcon_builds_every_package_and_the_install_space_runs(tmp_path, ros_domain, flags):
    colcon = shutil.which('colcon', path=os.path.dirname(sys.executable))
    assert colcon, 'colcon is not installed in this venv (requirements.txt)'
    install = tmp_path / 'install'
    build = subprocess.run([colcon, '--log-base', str(tmp_path / 'log'), 'build', '--base-paths',
                            str(REPO / 'ros2_ws' / 'src'), '--build-base', str(tmp_path / 'build'),
                            '--install-base', str(install), *flags], cwd=tmp_path, capture_output=True, text=True,
                           timeout=300)
    assert build.returncode == 0, build.stdout + build.stderr
    assert f'Summary: {len(PACKAGES)} packages finished' in build.stdout, build.stdout
    for package in PACKAGES:
        assert (install / package / 'share' / 'ament_index' / 'resource_index' / 'packages' / package).is_file()

    # The modules come from this build (a symlink install links them from its build directory), not from
    # the venv's editable installs.
    where = _in_install_space(install, f'{shlex.quote(sys.executable)} -c "import importlib, json; '
                              f'print(json.dumps([importlib.import_module(p).__file__ for p in {list(PACKAGES)}]))"',
                              tmp_path)
    assert where.returncode == 0, where.stderr
    for path in json.loads(where.stdout):
        assert Path(path).is_relative_to(tmp_path), path

    # An installed node refuses a bad parameter by name; the installed simulator finds its defaults and scores.
    plant = shlex.quote(str(install / 'mpmpc_plant' / 'lib' / 'mpmpc_plant' / 'mpmpc-plant'))
    node = _in_install_space(install, f'{plant} --ros-args -p sea.hs_m:=-1.0', tmp_path)
    assert node.returncode == 2 and "'sea.hs_m'" in node.stderr, node.stderr
    simulator = shlex.quote(str(install / 'mpmpc_bringup' / 'lib' / 'mpmpc_bringup' / 'mpmpc-sim'))
    sim = _in_install_space(install, f'{simulator} --controller mpmpc --duration 8 --json sim.json', tmp_path)
    assert sim.returncode == 0, sim.stderr
    scores = json.loads((tmp_path / 'sim.json').read_text())
    assert scores['controllers']['mpmpc']['error_max_mm'] > 0.0
