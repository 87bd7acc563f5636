import pytest

from mpmpc_bringup.ros_domains import reserved_domain
from mpmpc_common.blas import single_threaded_blas
from mpmpc_common.parameters import load_parameters

# Markers (`make test-quick` runs -m "not graph and not slow"; `make test` runs all):
#   graph: starts ROS 2 nodes or a graph (set here on every test that takes the ros_domain fixture, which
#          each such test needs for a domain of its own); slow: takes more than ~5 s here.
MARKERS = {'graph': 'starts ROS 2 nodes or a graph (real time or lockstep)',
           'slow': 'takes more than ~5 s on a 2-core machine'}


def pytest_configure(config):
    for name, text in MARKERS.items():
        config.addinivalue_line('markers', f'{name}: {text}')


def pytest_collection_modifyitems(config, items):
    for item in items:
        if 'ros_domain' in getattr(item, 'fixturenames', ()):
            item.add_marker(pytest.mark.graph)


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
