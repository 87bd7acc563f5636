import pytest

from mpmpc_common.parameters import load_parameters


@pytest.fixture(scope='session')
def params():
    """The default parameter set (config/defaults.yaml)."""
    return load_parameters()
