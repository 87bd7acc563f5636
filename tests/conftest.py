import pytest

from mpmpc_common.parameters import load_parameters
from ros_domains import reserved_domain


@pytest.fixture(scope='session')
def params():
    """The default parameter set (config/defaults.yaml)."""
    return load_parameters()


@pytest.fixture
def ros_domain(monkeypatch):
    """A ROS_DOMAIN_ID of its own for each test, discovery on this host only (subprocesses inherit it)."""
    with reserved_domain() as domain:
        monkeypatch.setenv('ROS_DOMAIN_ID', str(domain))
        monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
        yield domain
