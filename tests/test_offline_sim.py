"""The offline closed loop: MPMPC beats MPC on the same sea; seeds make runs repeatable."""
import copy
import json
import math
import multiprocessing
import subprocess
import sys

import numpy as np
import pytest

from mpmpc_analysis import metrics, offline_sim
from mpmpc_analysis.metrics import summarize
from mpmpc_analysis.offline_sim import run
from mpmpc_predictor.motion_predictor import filter_lag_samples

DURATION = 30.0


@pytest.fixture(scope='module')
def runs(params):
    return {mode: run(params, mode, DURATION, seed=3) for mode in ('mpc', 'mpmpc')}


def test_both_controllers_see_the_same_sea_and_imu(runs):
    np.testing.assert_array_equal(runs['mpc'].truth, runs['mpmpc'].truth)
    np.testing.assert_array_equal(runs['mpc'].measured, runs['mpmpc'].measured)


def test_mpmpc_beats_mpc_on_a_short_run(params, runs):
    doc = summarize(params, runs, DURATION, 3)
    mpc, mpmpc = doc['controllers']['mpc'], doc['controllers']['mpmpc']
    assert mpmpc['error_max_mm'] < mpc['error_max_mm'] / 2
    assert mpmpc['error_rms_mm'] < mpc['error_rms_mm'] / 3
    for dof in mpc['residual_max']:
        assert mpmpc['residual_max'][dof] < mpc['residual_max'][dof]


def test_traditional_mpc_error_is_the_delay_lag(params, runs):
    # Traditional MPC tracks r(k) through a 60 ms + loop lag: its error is about the leg speed times
    # that lag, so it must be at least the 60 ms delay times the rms leg speed (an independent bound).
    log = runs['mpc']
    first = int(params['sim.settle_s'] / params['timing.sample_time_s'])
    speed = np.diff(log.reference[first:], axis=0) / params['timing.sample_time_s']
    error = log.legs[first:] - log.reference[first:]
    assert np.sqrt(np.mean(error ** 2)) > 0.06 * np.sqrt(np.mean(speed ** 2))


def test_platform_starts_stabilized_and_at_rest(runs):
    log = runs['mpmpc']
    np.testing.assert_allclose(log.legs[0], log.reference[0], atol=1e-12)


def sim_json(tmp_path, name, *args):
    out = tmp_path / name
    subprocess.run([sys.executable, '-m', 'mpmpc_analysis.sim_cli', '--controller', 'mpmpc', '--duration', '8',
                    '--json', str(out), *args], check=True, capture_output=True, timeout=120)
    doc = json.loads(out.read_text())
    doc.pop('timing')
    return doc


@pytest.mark.slow
def test_same_seed_same_numbers_other_seed_other_sea(tmp_path):
    a = sim_json(tmp_path, 'a.json', '--seed', '5')
    b = sim_json(tmp_path, 'b.json', '--seed', '5')
    c = sim_json(tmp_path, 'c.json', '--seed', '6')
    assert a == b
    assert a['ship'] != c['ship']
    assert set(a) >= {'scenario', 'ship', 'prediction', 'controllers'}
    keys = {'leg_error_max_mm', 'error_max_mm', 'error_rms_mm', 'residual_max'}
    assert set(a['controllers']['mpmpc']) >= keys
    assert len(a['controllers']['mpmpc']['leg_error_max_mm']) == 6
    assert all(math.isfinite(v) for v in a['controllers']['mpmpc']['residual_max'].values())


@pytest.mark.slow
def test_same_numbers_with_and_without_the_pipeline(tmp_path):
    assert sim_json(tmp_path, 'a.json', '--pipeline') == sim_json(tmp_path, 'b.json', '--no-pipeline')


def assert_same_record(a, b):
    for name in offline_sim._SAMPLE_FIELDS:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert a.saturation == b.saturation


def test_the_pipelined_run_is_the_run(params, runs, monkeypatch):
    # The ship side a block ahead in another process changes no bit of the record: whole, handed over in
    # blocks that the ship side's blocks straddle, and replayed from recorded samples.
    whole = runs['mpmpc']
    assert_same_record(run(params, 'mpmpc', DURATION, seed=3, pipeline=True), whole)
    monkeypatch.setattr(offline_sim, 'BLOCK_SAMPLES', 700)
    blocks = []
    run(params, 'mpmpc', DURATION, seed=3, blocks=lambda b: blocks.append(copy.deepcopy(b)), pipeline=True)
    for name in offline_sim._SAMPLE_FIELDS:
        np.testing.assert_array_equal(np.concatenate([getattr(b, name) for b in blocks]), getattr(whole, name))
    sea = (whole.truth[:1234], whole.measured[:1234])
    assert_same_record(run(params, 'mpc', DURATION, seed=0, sea=sea, pipeline=True),
                       run(params, 'mpc', DURATION, seed=0, sea=sea))


def test_a_failing_ship_side_process_fails_the_run(params, monkeypatch):
    # A fault in the forked ship side reaches the caller with its own message, and leaves no process behind.
    original = offline_sim.MotionPredictor.update
    calls = []

    def update(self, roll, pitch):
        calls.append(1)
        if len(calls) > 300:
            raise FloatingPointError('injected predictor fault')
        return original(self, roll, pitch)
    monkeypatch.setattr(offline_sim.MotionPredictor, 'update', update)
    with pytest.raises(RuntimeError, match='injected predictor fault'):
        run(params, 'mpmpc', 10.0, seed=3, pipeline=True)
    assert not multiprocessing.active_children()


def test_blocks_handed_over_are_the_record(params, runs, monkeypatch):
    # A run scored as it goes hands over exactly the samples it would have kept, block after block.
    for module in (offline_sim, metrics):       # 3000 samples: four full blocks and a part
        monkeypatch.setattr(module, 'BLOCK_SAMPLES', 700)
    blocks = []
    scorer = metrics.RunScorer(params, 'mpmpc', filter_lag_samples(params), prediction=True)

    def take(block):
        blocks.append(copy.deepcopy(block))
        scorer.add(block)
    summary = run(params, 'mpmpc', DURATION, seed=3, blocks=take)
    whole = runs['mpmpc']
    # ... and scores them as the whole record in the same blocks does, to the last bit
    expected = summarize(params, {'mpmpc': whole}, DURATION, 3)
    assert metrics.document(params, {'mpmpc': scorer}, DURATION, 3, expected['timing']) == expected
    assert [len(b.t) for b in blocks] == [700] * 4 + [200]
    for name in ('t', 'truth', 'measured', 'filtered', 'forecast', 'orders', 'legs', 'reference', 'valve',
                 'used_forecast'):
        np.testing.assert_array_equal(np.concatenate([getattr(b, name) for b in blocks]), getattr(whole, name))
    assert summary.t.size == 0 and summary.saturation == whole.saturation
    assert all(summary.step_ns[s].size == whole.t.size for s in summary.step_ns)


def test_scores_do_not_depend_on_the_blocks(params, runs, monkeypatch):
    # Accumulated block by block, the scores equal those of the run in one block but for the order of sums.
    one = summarize(params, runs, DURATION, 3)
    monkeypatch.setattr(metrics, 'BLOCK_SAMPLES', 333)
    many = summarize(params, runs, DURATION, 3)
    del one['timing'], many['timing']

    def leaves(doc, path=''):
        if isinstance(doc, dict):
            for key, value in doc.items():
                yield from leaves(value, f'{path}.{key}')
        elif isinstance(doc, list):
            for i, value in enumerate(doc):
                yield from leaves(value, f'{path}[{i}]')
        else:
            yield path, doc
    pairs = list(zip(leaves(one), leaves(many)))
    assert all(a[0] == b[0] for a, b in pairs)
    for (path, a), (_, b) in pairs:
        assert (a == pytest.approx(b, rel=1e-12)) if isinstance(a, float) else a == b, path


def test_a_run_without_a_forecast_to_score_says_so_and_scores_the_legs(params, runs):
    """A live run whose predictor made no forecast after the settling time (a restarted predictor, a
    silent IMU) still gets its leg scores; the prediction's are NaN with 0 forecasts, and the table warns."""
    log = copy.deepcopy(runs['mpmpc'])
    log.forecast[:] = np.nan
    log.used_forecast[:] = False
    doc = summarize(params, {'mpmpc': log}, DURATION, 0, timing={'realtime_factor': None})
    prediction = doc['prediction']
    assert prediction['forecasts_scored'] == 0 and math.isnan(prediction['mu_percent_vs_true']['roll'])
    assert summarize(params, {'mpmpc': runs['mpmpc']}, DURATION, 0, timing={})['prediction']['forecasts_scored'] > 0
    scores = doc['controllers']['mpmpc']
    assert scores['fallback_steps'] == scores['samples_after_settle'] and math.isfinite(scores['error_max_mm'])
    assert 'no forecast after the settling time' in metrics.format_table(doc)
