"""Saturation counts: the controller's own flags, the log's recount, the JSON, the warning."""
import json

import numpy as np
import pytest

from mpmpc_analysis import sim_cli
from mpmpc_analysis.offline_sim import run
from mpmpc_common.parameters import load_parameters
from mpmpc_controller.saturation import SATURATION_KINDS, SaturationCounter, SaturationLimits, run_saturation
from mpmpc_controller.stabilizer import direction_scales

ROUGH_SEA = """/**:
  ros__parameters:
    sea:
      hs_m: 3.0
      mean_period_s: 7.0
      heading_deg: 150.0
"""


def test_valve_limit_of_each_direction():
    ratio, limit = 2.0, 4.0
    ext, ret = direction_scales(ratio)
    limits = SaturationLimits(limit, (ext, ret), 0.8, 1.0)
    # The MPC bounds its input by limit / max(scale) = limit / ret; the valve gets it times the scale.
    at_ext, at_ret = limit / ret * ext, -limit
    valve = np.array([at_ext, at_ext * 0.999, at_ret, at_ret * 0.999, 0.0, np.nan])
    assert limits.valve_clipped(valve).tolist() == [True, False, True, False, False, False]


def test_stroke_and_end_stops():
    limits = SaturationLimits(10.0, (1.0, 1.0), 0.8, 1.0)
    legs = np.array([0.8, 0.8001, 1.0, 1.0002, 0.9, np.nan])
    assert limits.at_end_stop(legs).tolist() == [True, False, True, True, False, False]
    references = np.full((3, 6), 0.9)
    references[2, 1], references[0, 4] = 1.01, 0.79
    assert limits.outside_stroke(references).tolist() == [False, True, False, False, True, False]


def test_the_step_counter_counts_what_the_limits_test():
    """The compiled per-step count equals the numpy tests summed, at and around every bound, NaN too."""
    rng = np.random.default_rng(5)
    for ratio in (1.15, 1.0):            # 1.0: a command exactly on the clipped bound
        ext, ret = direction_scales(ratio)
        limits = SaturationLimits(10.0, (ext, ret), 0.8, 1.0)
        bound = 10.0 / max(ext, ret) * (1 - 1e-6)
        edges_valve = [10.0 / ret * ext, -10.0, bound, -bound, bound * ext, 0.0, np.nan, np.inf, -np.inf]
        edges_legs = [0.8, 1.0, 0.8 + 1e-9, 1.0 - 1e-9, 0.8 + 2e-9, np.nan, 0.9]
        valve = np.where(rng.random((400, 6)) < 0.5, rng.choice(edges_valve, (400, 6)), rng.normal(0, 8, (400, 6)))
        legs = np.where(rng.random((400, 6)) < 0.5, rng.choice(edges_legs, (400, 6)),
                        rng.uniform(0.79, 1.01, (400, 6)))
        cut = rng.random((400, 6)) < 0.3
        counter = SaturationCounter(limits)
        for v, c, m in zip(valve, cut, legs):
            counter.count(v, c, m)
        assert counter.as_dict() == {'valve_clipped': limits.valve_clipped(valve).sum(axis=0).tolist(),
                                     'reference_limited': cut.sum(axis=0).tolist(),
                                     'end_stop': limits.at_end_stop(legs).sum(axis=0).tolist()}, ratio


@pytest.mark.parametrize('overrides', [{}, {'controller.valve_limit': 1.0, 'controller.constraints': 'clip'}])
def test_controller_flags_equal_the_recount_of_the_log(tmp_path, overrides):
    path = tmp_path / 'rough.yaml'
    path.write_text(ROUGH_SEA)
    params = load_parameters(path, overrides)
    for mode in ('mpc', 'mpmpc'):
        log = run(params, mode, 20.0, params['sea.seed'])
        recount = run_saturation(params, log.measured, log.forecast, log.used_forecast, log.legs, log.valve)
        assert recount == log.saturation
        assert sum(log.saturation['reference_limited']) > 0 and sum(log.saturation['end_stop']) > 0
        if overrides:
            assert sum(log.saturation['valve_clipped']) > 0
            assert np.nanmax(np.abs(log.valve)) == pytest.approx(1.0)


def test_rough_sea_warns_and_the_default_sea_does_not(tmp_path, capsys):
    rough = tmp_path / 'rough.yaml'
    rough.write_text(ROUGH_SEA)
    for params, saturates in ((['--params', str(rough)], True), ([], False)):
        out = tmp_path / 'run.json'
        code = sim_cli.main([*params, '--duration', '20', '--json', str(out)])
        doc = json.loads(out.read_text())
        assert code == (0 if doc['status'] == 'ok' else 3)       # MPC leaves the operability limits: degraded
        err = capsys.readouterr().err
        for mode in ('mpc', 'mpmpc'):
            counts = doc['controllers'][mode]['saturation']
            assert set(counts) == set(SATURATION_KINDS) and all(len(c) == 6 for c in counts.values())
            total = sum(sum(c) for c in counts.values())
            assert (total > 0) == saturates
            assert (f'warning: {mode} saturated' in err) == saturates
