import itertools
import os

import pytest

from mpmpc_common.parameters import load_parameters


@pytest.fixture(scope='session')
def params():
    """The default parameter set (config/defaults.yaml)."""
    return load_parameters()


# Valid ROS 2 domain ids (the ones Fast DDS maps to ports on every host).
_DOMAINS = (*range(0, 102), *range(215, 233))
_runs = itertools.count()


@pytest.fixture
def ros_domain(monkeypatch):
    """A ROS_DOMAIN_ID of its own for each test, discovery on this host only (subprocesses inherit it)."""
    domain = _DOMAINS[(os.getpid() * 7 + next(_runs)) % len(_DOMAINS)]
    monkeypatch.setenv('ROS_DOMAIN_ID', str(domain))
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    return domain
