"""Honest status (issue 27 item 4) and the smaller items (item 7): status words and exit codes, foreign
nodes and publishers on the graph, a node's exception as one named line, output paths checked up front,
the predictor's warm-up apart from the fallbacks."""
from __future__ import annotations

import json
import math

import pytest
from rclpy.node import Node
from sensor_msgs.msg import Imu

from mpmpc_analysis import metrics, offline_sim, sim_cli
from mpmpc_analysis.run_status import (
    EXIT_DEGRADED,
    EXIT_FAILED,
    EXIT_INTERRUPTED,
    drop_reasons,
    exit_code,
    operability_reasons,
    status_word,
)
from mpmpc_bringup.graph_runner import ForeignGraph, NodeFailed, run_graph
from mpmpc_bringup.node_reports import GraphWatch
from mpmpc_common.node_runtime import EXIT_DIED, died_text, run_node
from mpmpc_common.output_paths import output_problem
from mpmpc_common.ros_interface import DATA_QOS, FORECAST, IMU
from mpmpc_predictor.motion_predictor import MotionPredictor


def test_status_words_and_exit_codes():
    assert (status_word(None, {'operability': [], 'deadline_misses': []}), exit_code('ok')) == ('ok', 0)
    word = status_word(None, {'deadline_misses': ['3 misses'], 'operability': ['mpc: ...'], 'dropped_messages': []})
    assert word == 'degraded:operability,deadline_misses' and exit_code(word) == EXIT_DEGRADED == 3
    assert status_word('node_failed', {'operability': ['x']}) == 'failed:node_failed'
    assert exit_code('failed:node_failed') == exit_code('failed:foreign_graph') == EXIT_FAILED == 1
    assert status_word('interrupted', {}) == 'interrupted' and exit_code('interrupted') == EXIT_INTERRUPTED == 130


def _doc(error_mm: float, roll_deg: float = 0.1, heave_mm: float = 0.1) -> dict:
    return {'controllers': {'mpmpc': {'error_max_mm': error_mm, 'residual_max': {
        'roll_deg': roll_deg, 'pitch_deg': 0.1, 'heave_mm': heave_mm}}}}


def test_operability_reasons_follow_the_limits(params):
    limit = params['operability.leg_error_max_mm']
    assert operability_reasons(_doc(limit), params) == []                  # at the limit: operable
    (line,) = operability_reasons(_doc(limit + 0.001, roll_deg=3.0), params)
    assert line.startswith('mpmpc: ') and 'operability.leg_error_max_mm' in line and 'residual roll 3.000' in line
    assert operability_reasons(_doc(math.nan), params)                     # no score: not operable


def test_drops_beyond_noise_are_named():
    nodes = {'mpmpc': {'predictor': {'dropped_imu_not_newer': 5, 'forecasts': 900},
                       'hdu_plant': {'dropped_commands_bad_mac': 40, 'bad_messages': 2}}}
    (line,) = drop_reasons(nodes, samples=1000)          # noise: max(5, 1e-3 * 1000) = 5
    assert 'hdu_plant dropped 42' in line and 'dropped_commands_bad_mac 40' in line
    assert drop_reasons(nodes, samples=50_000) == []     # noise 50


def test_graph_watch_names_foreign_nodes_and_publishers():
    watch = GraphWatch(['graph_monitor', 'ship_sim', 'predictor'], {IMU: 'ship_sim', FORECAST: 'predictor'})
    assert watch.foreign_nodes([('ship_sim', '/'), ('predictor', '/'), ('graph_monitor', '/'),
                                ('_hidden', '/')]) == []
    assert watch.foreign_nodes([('ship_sim', '/'), ('ship_sim', '/'), ('intruder', '/x')]) == [
        '/ship_sim', '/x/intruder']
    watch.look({IMU: ['ship_sim'], FORECAST: ['predictor']})
    assert watch.lines() == []
    watch.look({IMU: ['ship_sim', 'ship_sim'], FORECAST: ['predictor']})      # a second graph's ship
    assert watch.lines() == [f'{IMU}: 2 publishers at once, foreign: ship_sim']


def test_output_paths_are_checked_before_the_work(tmp_path):
    assert output_problem([('--json', str(tmp_path / 'a.json')), ('--plot', None)]) is None
    assert 'no directory' in output_problem([('--json', str(tmp_path / 'missing' / 'a.json'))])
    assert 'is a directory' in output_problem([('--plot', str(tmp_path))])
    assert output_problem(directories=[('--out', str(tmp_path / 'new' / 'deeper'))]) is None
    (tmp_path / 'file').write_text('')
    assert 'not a directory' in output_problem(directories=[('--out', str(tmp_path / 'file'))])


def test_mpmpc_sim_refuses_an_unwritable_json_before_running(tmp_path, capsys):
    # 1e4 s would take minutes: an answer at once shows the path was checked first.
    assert sim_cli.main(['--duration', '10000', '--json', str(tmp_path / 'no' / 'out.json')]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith('mpmpc-sim: cannot write --json'), err


@pytest.mark.parametrize('limit_mm, status', [(100.0, 'ok'), (0.01, 'degraded:operability')])
def test_mpmpc_sim_status_follows_the_operability_limits(tmp_path, capsys, limit_mm, status):
    params = tmp_path / 'p.yaml'
    params.write_text(f'/**:\n  ros__parameters:\n    operability:\n      leg_error_max_mm: {limit_mm}\n')
    out = tmp_path / 'sim.json'
    code = sim_cli.main(['--params', str(params), '--controller', 'mpmpc', '--duration', '8', '--json', str(out)])
    doc = json.loads(out.read_text())
    assert doc['status'] == status and code == exit_code(status)
    assert f'status {status}' in capsys.readouterr().out.splitlines()
    assert (doc['status_reasons'] == []) == (status == 'ok')


def test_the_predictors_warm_up_is_no_fallback(params):
    """Offline MPMPC with the settling time inside the warm-up: the samples before the first forecast are
    warm-up, none a fallback; the table says so in one line without a warning."""
    p = dict(params, **{'sim.settle_s': 0.5})
    warm = MotionPredictor.from_params(p).first_forecast_sample - 1
    assert warm * p['timing.sample_time_s'] > p['sim.settle_s']
    log = offline_sim.run(dict(p, **{'controller.mode': 'mpmpc'}), 'mpmpc', 4.0, p['sea.seed'])
    assert (~log.used_forecast[:warm]).all() and log.used_forecast[warm:].all()
    doc = metrics.summarize(p, {'mpmpc': log}, 4.0, p['sea.seed'])
    scores = doc['controllers']['mpmpc']
    assert (scores['warm_up_samples'], scores['fallback_steps']) == (warm, 0)
    table = metrics.format_table(doc)
    assert f'predictor warm-up: the first {warm} samples' in table and 'warning' not in table
    # A predictor that never forecasts: its samples after the warm-up are fallbacks.
    log.used_forecast[:] = False
    scores = metrics.summarize(p, {'mpmpc': log}, 4.0, p['sea.seed'])['controllers']['mpmpc']
    assert scores['warm_up_samples'] == warm and scores['fallback_steps'] == len(log.t) - warm


def _foreign_publisher(context):
    node = Node('intruder', context=context)
    node.create_publisher(Imu, IMU, DATA_QOS)          # a second publisher on a chain topic, silent
    return [node]


def test_a_foreign_publisher_is_refused_at_start_or_reported(ros_domain, params):
    with pytest.raises(ForeignGraph, match=f'another graph is on ROS domain {ros_domain}.*{IMU}'):
        run_graph(params, 'mpmpc', 6.5, lockstep=True, in_process=True, extra_nodes=_foreign_publisher,
                  foreign_graph='refuse')
    run = run_graph(params, 'mpmpc', 6.5, lockstep=True, in_process=True, extra_nodes=_foreign_publisher)
    assert run.foreign_publishers == [f'{IMU}: 2 publishers at once, foreign: intruder'], run.foreign_publishers


class _Dying(Node):
    """A node whose callback raises what forward kinematics raised in issue 27."""

    def __init__(self, context=None):
        super().__init__('dying', context=context)
        self.create_timer(0.3, self.tick)

    def tick(self):
        raise ValueError('forward kinematics did not converge\nin 50 iterations')


def test_a_node_exception_in_the_launcher_is_one_named_line(ros_domain, params):
    with pytest.raises(NodeFailed) as info:
        run_graph(params, 'mpmpc', 60.0, lockstep=True, in_process=True,
                  extra_nodes=lambda context: [_Dying(context=context)])
    text = str(info.value)
    assert '\n' not in text and text.startswith('node dying died: ValueError: forward kinematics did not converge')


def test_a_node_process_exception_is_one_named_line_and_its_exit_code(ros_domain, capfd):
    assert run_node(_Dying, ['dying']) == EXIT_DIED
    err = [line for line in capfd.readouterr().err.splitlines() if line.startswith('dying: ')]
    assert err == ['dying: died: ValueError: forward kinematics did not converge in 50 iterations'], err
    try:
        raise ValueError('x' * 1000)
    except ValueError as exc:
        assert len(died_text(exc)) < 260
