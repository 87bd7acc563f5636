"""The online ringing guard (issue 26): a ring above the model's band raises the MPC's input weight rung by
rung (gains precomputed) and freezes the gain RLS; a controller commissioned empty (du_weight 0.5) with
adaptation on then holds a tall payload that arrives mid-run as well as one it had from the start."""
import numpy as np
import pytest

import mpmpc_controller.stabilizer as stabilizer
from mpmpc_analysis.offline_sim import run
from mpmpc_common.linear_hdu import hdu_from_params
from mpmpc_common.parameters import load_parameters
from mpmpc_controller.mpc import DelayAwareMpc
from mpmpc_controller.ringing import (
    CONFIRM_S,
    HOLD_S,
    WEIGHT_FACTORS,
    RingingMonitor,
    natural_frequency_hz,
)

PAYLOAD = {'plant.platform.payload_mass_kg': 300.0, 'plant.platform.payload_com_m': [0.05, 0.0, 0.35],
           'plant.platform.payload_inertia_kgm2': [18.0, 18.0, 18.0]}       # config/examples/rig.yaml's
DT = 0.01


def test_corner_is_eq10_natural_frequency():
    # Eq. 10: a_3 s^2 + a_2 s + a_1 = 1.21e-4 s^2 + 9.1e-3 s + 0.98 (the slow pole aside): w_n = sqrt(0.98 / 1.21e-4).
    model = hdu_from_params(load_parameters())
    assert natural_frequency_hz(model) == pytest.approx(np.sqrt(0.98 / 1.21e-4) / (2 * np.pi), rel=1e-3)


def _sea_legs(n: int, ring_mm: float, ring_from: int = 0) -> np.ndarray:
    """Six legs on a swell of up to 100 mm at 0.2 Hz from rest, quantised to 0.01 mm, plus a 22 Hz ring of
    ``ring_mm`` from sample ``ring_from`` on (n, 6) [mm]."""
    t = np.arange(n)[:, None] * DT
    phase = np.arange(6)[None, :]
    legs = 50.0 * np.cos(phase) * (1.0 - np.cos(2 * np.pi * 0.2 * t)) + ring_mm * np.sin(
        2 * np.pi * 22.0 * t + phase) * (np.arange(n)[:, None] >= ring_from)
    return np.round(legs / 0.01) * 0.01


def test_a_swell_and_the_quantum_never_ring():
    monitor = RingingMonitor(hdu_from_params(load_parameters()))
    legs = _sea_legs(6000, 0.0)
    monitor.reset(legs[0])
    worst = 0.0
    for k, y in enumerate(legs):
        assert not monitor.update(y)
        if k >= 200:        # after the start's kink of the leg acceleration
            worst = max(worst, monitor.rms_mm.max())
    # The quantum's white noise above 14.3 Hz: 0.01 / sqrt(12) sqrt(1 - 14.3 / 50) = 0.0024 mm rms.
    assert monitor.level == 0 and 0.0015 < worst < 0.0045


def test_a_ring_raises_one_rung_after_the_confirmation_and_then_holds():
    # A 22 Hz ring of amplitude 0.1 mm (rms 0.071 > 0.04) from 10 s: ringing within a few time constants,
    # the first rise CONFIRM_S later, the next no sooner than HOLD_S + CONFIRM_S after it.
    monitor = RingingMonitor(hdu_from_params(load_parameters()))
    legs = _sea_legs(3000, 0.1, ring_from=1000)
    monitor.reset(legs[0])
    first_ringing = None
    for k, y in enumerate(legs):
        monitor.update(y)
        if monitor.ringing and first_ringing is None and k >= 200:
            first_ringing = k
    assert 1000 < first_ringing < 1000 + 0.5 / DT
    rises = monitor.raised_at
    assert rises[0] == first_ringing + round(CONFIRM_S / DT) - 1
    assert np.diff(rises).min() >= round((HOLD_S + CONFIRM_S) / DT) - 1
    assert monitor.level == len(rises) <= len(WEIGHT_FACTORS) - 1
    assert np.sqrt(monitor.mean_square).min() == pytest.approx(0.1 / np.sqrt(2), rel=0.1)


@pytest.mark.parametrize('constraints', ['clip', 'qp'])
def test_a_weight_level_is_the_mpc_built_with_that_weight(constraints):
    params = load_parameters()
    model = hdu_from_params(params)
    poles, rng = params['controller.observer_poles'], np.random.default_rng(1)
    ladder = DelayAwareMpc(model, 10, 3, 0.5, poles, 10.0, n_legs=2, constraints=constraints,
                           stroke_mm=(-100.0, 100.0), speed_limit_mm_s=500.0, weight_ladder=(1.0, 2.0))
    alone = DelayAwareMpc(model, 10, 3, 2.0, poles, 10.0, n_legs=2, constraints=constraints,
                          stroke_mm=(-100.0, 100.0), speed_limit_mm_s=500.0)
    ladder.set_weight_level(2)
    assert ladder.weight == 2.0
    solved = 0
    for _ in range(200):      # references that make the qp bind now and then
        y = rng.normal(0.0, 1.0, 2)
        reference = np.tile(rng.normal(0.0, 30.0, (2, 1)), (1, 10))
        assert np.array_equal(ladder.step(y, reference), alone.step(y, reference))
        solved += constraints == 'qp' and ladder.move.last_iterations.any()
    assert (solved > 0) == (constraints == 'qp')
    with pytest.raises(ValueError):
        ladder.set_weight_level(3)


def _run(overrides: dict, duration_s: float, monkeypatch) -> tuple[np.ndarray, list]:
    """MPMPC's leg errors (n, 6) [mm] and the ringing monitors the controller built."""
    monitors = []

    class Recorded(RingingMonitor):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            monitors.append(self)

    monkeypatch.setattr(stabilizer, 'RingingMonitor', Recorded)
    log = run(load_parameters(overrides={**overrides, 'controller.adaptation.enabled': True}), 'mpmpc',
              duration_s, 0)
    return np.abs(log.legs - log.reference) * 1e3, monitors


def test_the_ideal_rig_never_rings(monkeypatch):
    errors, monitors = _run({}, 40.0, monkeypatch)
    assert [m.level for m in monitors] == [0]
    assert errors[500:].max() < 0.25


def test_a_payload_arriving_mid_run_matches_one_there_from_the_start(monkeypatch):
    # Issue 26's acceptance, shortened: default du_weight 0.5 (commissioned empty), adaptation on; the
    # payload from 0 s or from 10 s, 40 s, MPMPC's max leg error over the last 20 s. Without the guard
    # (the RLS learning from the ring at 0.5): 0.460 and 0.293 mm; with it 0.207 and 0.207 mm.
    scores = []
    for start_s in (0.0, 10.0):
        errors, monitors = _run({**PAYLOAD, 'plant.platform.payload_from_s': start_s}, 40.0, monkeypatch)
        assert monitors[-1].level >= 1
        assert all(k * DT > start_s for k in monitors[-1].raised_at)
        scores.append(float(errors[2000:].max()))
    assert max(scores) < 0.25
    assert abs(scores[1] - scores[0]) <= 0.2 * scores[0]
