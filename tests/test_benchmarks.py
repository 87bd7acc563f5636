"""The benchmarks' own machinery (``make bench`` is not run in CI): the graph benchmark's stand-in algorithms take
effect in every node; the recorder benchmark's stamp log stays within the arrays it allocated and sees every node's
messages in five processes."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from mpmpc_bringup.graph_runner import run_graph

sys.path.insert(0, str(Path(__file__).resolve().parent / 'benchmarks'))
import null_algorithms  # noqa: E402  (a benchmark module, not a package)
import stamp_log  # noqa: E402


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


def test_the_stamp_log_keeps_its_arrays_and_counts_what_does_not_fit():
    """Allocated in full at a topic's first message; past the capacity messages are counted, the arrays stay."""
    log = stamp_log.StampLog(['/a', '/b'], capacity=10)
    log.note('/a', 5)
    array = log.stamps['/a']
    assert array.size == 10 and array.dtype == np.int64
    for stamp in range(6, 30):
        log.note('/a', stamp)
    log.note('/c', 1)                            # not a noted topic for install(), but note() takes it
    assert log.stamps['/a'] is array and array.size == 10
    assert log.counts['/a'] == 25 and log.overflowed == ['/a']
    assert log.sent('/a').tolist() == list(range(5, 15)) and log.sent('/b').size == 0


def test_stamp_logs_saved_by_processes_merge(tmp_path):
    one, other = stamp_log.StampLog(['/a'], 4), stamp_log.StampLog(['/a'], 4)
    for stamp in (1, 2):
        one.note('/a', stamp)
    for stamp in (3, 4, 5, 6, 7):
        other.note('/a', stamp)
    other.save(str(tmp_path / 'other.npz'))
    one.merge(stamp_log.StampLog.load(str(tmp_path / 'other.npz')))
    assert one.sent('/a').tolist() == [1, 2, 3, 4, 5, 6] and one.counts['/a'] == 7 and one.overflowed == ['/a']


def test_node_processes_under_the_stamp_log_save_what_they_published(ros_domain, params, tmp_path, monkeypatch):
    """Five processes, lockstep: each node saves the stamps of its own topics; the ship's IMU samples are the run's."""
    from mpmpc_bringup.node_reports import NODE_PUBLISHES
    from mpmpc_common.ros_interface import DIAGNOSTICS, IMU
    from mpmpc_recording.recorder_node import RECORDED_TOPICS

    monkeypatch.setenv(stamp_log.STAMP_DIR, str(tmp_path))
    monkeypatch.setenv(stamp_log.CAPACITY, '1000')
    monkeypatch.setenv(stamp_log.TOPICS, ' '.join(RECORDED_TOPICS))
    run = run_graph(params, 'mpmpc', 0.5, lockstep=True, in_process=False,
                    node_command=[sys.executable, stamp_log.__file__])
    saved = {path.stem.rsplit('.', 1)[-1]: stamp_log.StampLog.load(str(path)) for path in tmp_path.glob('*.npz')}
    assert sorted(saved) == ['controller_node', 'plant_node', 'predictor_node', 'ship_sim_node']
    own = dict(zip(['ship_sim_node', 'predictor_node', 'controller_node', 'plant_node'], NODE_PUBLISHES.values()))
    for module, log in saved.items():
        assert set(log.counts) == {*own[module], DIAGNOSTICS} and not log.overflowed
    dt_ns = int(round(params['timing.sample_time_s'] * 1e9))
    imu = saved['ship_sim_node'].sent(IMU)
    n = run.log.valve.shape[0]
    assert set(range(0, n * dt_ns, dt_ns)) <= set(imu.tolist())
