"""The venv is exactly the lock of its Python (`make venv`), and every lock covers requirements.txt."""
from __future__ import annotations

import re
import subprocess
import sys
from importlib import metadata
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
LOCKS = sorted(REPO.glob('requirements-py3.*.lock'))


def _name(name: str) -> str:
    """The normalised name of a distribution (PEP 503: case, '-', '_' and '.' do not count)."""
    return re.sub(r'[-_.]+', '-', name).lower()


def _pins(lines: list[str]) -> dict[str, str]:
    """``name==version`` lines (a lock file, ``pip freeze``) as {normalised name: version}."""
    pins = {}
    for line in lines:
        match = re.match(r'^([A-Za-z0-9][A-Za-z0-9._-]*)==(\S+)', line)
        if match:
            pins[_name(match[1])] = match[2]
    return pins


def _shipped_inside_other_wheels() -> set[str]:
    """Names of the metadata directories that an installed wheel carries as files of its own (the ROS
    wheels ship e.g. ``rclpy-7.1.5-py3.11.egg-info``): pip lists them, but nobody installed them."""
    shipped = set()
    for dist in metadata.distributions():
        if dist.read_text('RECORD') is None:  # not a wheel install: no files of its own listed
            continue
        for file in dist.files or ():
            if file.parts and file.parts[0].endswith('.egg-info'):
                shipped.add(_name(file.parts[0].split('-')[0]))
    return shipped


def test_every_lock_pins_every_requirement():
    """`make lock` ran after the last change of requirements.txt: each top-level name is pinned."""
    assert LOCKS, 'no requirements-py3.X.lock'
    wanted = set()
    for line in (REPO / 'requirements.txt').read_text().splitlines():
        line = line.split('#')[0].strip()
        if line:
            wanted.add(_name(re.split(r'[\[<>=!~;\s]', line)[0]))
    for lock in LOCKS:
        missing = wanted - set(_pins(lock.read_text().splitlines()))
        assert not missing, f'{lock.name} lacks {sorted(missing)}: run `make lock`'


def test_the_venv_holds_exactly_its_lock():
    """pip freeze of the running interpreter equals requirements-py3.X.lock: the same versions, none missing,
    none beyond it (our own packages are editable installs and are left out)."""
    lock = REPO / f'requirements-py{sys.version_info.major}.{sys.version_info.minor}.lock'
    if not lock.is_file():
        pytest.fail(f'Python {sys.version.split()[0]} has no lock ({lock.name})')
    locked = _pins(lock.read_text().splitlines())
    freeze = subprocess.run([sys.executable, '-m', 'pip', 'freeze', '--all', '--exclude-editable'],
                            capture_output=True, text=True, check=True).stdout.splitlines()
    installed = _pins(freeze)
    for name in _shipped_inside_other_wheels() - set(locked):
        installed.pop(name, None)
    wrong = {name: (installed[name], version) for name, version in locked.items()
             if name in installed and installed[name] != version}
    missing = sorted(set(locked) - set(installed))
    extra = sorted(set(installed) - set(locked))
    assert not (wrong or missing or extra), (
        f'{sys.prefix} is not {lock.name}: installed != locked {wrong}, missing {missing}, not locked {extra} '
        '(`make clean venv` makes it anew)')
