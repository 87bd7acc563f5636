"""The graph benchmark's stand-in algorithms take effect in every node (``make bench`` is not run in CI)."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from mpmpc_bringup.graph_runner import run_graph

sys.path.insert(0, str(Path(__file__).resolve().parent / 'benchmarks'))
import null_algorithms  # noqa: E402  (a benchmark module, not a package)


@pytest.mark.parametrize('in_process', [True, False], ids=['one process', 'five processes'])
def test_the_stand_ins_replace_every_nodes_algorithm(ros_domain, params, in_process):
    """Ship, predictor, controller and plant each give the stand-ins' constants, then the real code is back."""
    real_update = null_algorithms.MotionPredictor.update
    with null_algorithms.replaced_algorithms():
        run = run_graph(params, 'mpmpc', 0.5, lockstep=True, in_process=in_process,
                        node_command=[sys.executable, null_algorithms.__file__])
    assert null_algorithms.MotionPredictor.update is real_update
    log = run.log
    # Attitudes cross the wire as quaternions: equal to roundoff.
    assert np.allclose(log.truth, null_algorithms.ATTITUDE, rtol=0, atol=1e-15)       # the ship
    assert np.allclose(log.forecast, null_algorithms.ATTITUDE, rtol=0, atol=1e-15)    # the predictor
    assert (log.valve == 0.0).all() and log.used_forecast.all()                       # the controller
    assert np.isfinite(log.legs).all() and (log.legs == log.legs[0]).all()            # the plant
    assert np.allclose(log.legs[0], log.reference[0], rtol=0, atol=1e-12)
