import pytest

from mpmpc_bringup.ros_domains import reserved_domain
from mpmpc_common.blas import single_threaded_blas
from mpmpc_common.parameters import load_parameters


@pytest.fixture(scope='session', autouse=True)
def blas_single_threaded():
    """Tests step small numpy problems as the programs do: with OpenBLAS's threads a predictor run of
    6000 samples took 194 s here instead of 2.7 s (the programs set this themselves, mpmpc_common.blas)."""
    with single_threaded_blas():
        yield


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
