"""The plant's command guard: bounds, slew limit and stroke taper, checked against their definitions."""
from __future__ import annotations

import numpy as np

from mpmpc_plant.command_guard import CommandGuard

LIMIT, SLEW, LO, HI, TAPER = 10.0, 2.0, 0.805, 1.005, 0.01


def guard() -> CommandGuard:
    g = CommandGuard(LIMIT, SLEW, LO, HI, TAPER)
    g.reset(np.zeros(6))
    return g


def test_nominal_commands_pass_unchanged():
    g, rng = guard(), np.random.default_rng(0)
    u = np.zeros(6)
    for _ in range(500):
        u = np.clip(u + rng.uniform(-1.5, 1.5, 6), -8, 8)
        np.testing.assert_array_equal(g.apply(u, np.full(6, 0.905) + rng.uniform(-0.08, 0.08, 6)), u)
    assert g.counts.as_dict() == {'clipped': 0, 'rate_limited': 0, 'stroke_limited': 0}


def test_any_command_is_bounded_and_slew_limited():
    g, rng = guard(), np.random.default_rng(1)
    last = np.zeros(6)
    for _ in range(2000):
        u = rng.choice([1e9, -1e9, 0.0, 3.0, -50.0, np.nan, np.inf], 6)
        out = g.apply(u, np.full(6, 0.905))
        assert np.all(np.abs(out) <= LIMIT) and np.all(np.abs(out - last) <= SLEW + 1e-12)
        last = out
    assert g.counts.clipped > 0 and g.counts.rate_limited > 0


def test_commands_toward_a_stroke_end_taper_to_zero_there():
    g = guard()
    g.slew_limit = np.inf
    lengths = np.array([HI, HI - TAPER / 2, HI - 2 * TAPER, LO, LO + TAPER / 4, 1.2])
    out = g.apply(np.array([5.0, 10.0, 10.0, -5.0, -10.0, 4.0]), lengths)
    # At the end nothing further out; half-way into the band half the limit; outside the band untouched;
    # a leg already beyond the stroke cannot be driven further out.
    np.testing.assert_allclose(out, [0.0, 5.0, 10.0, 0.0, -2.5, 0.0], atol=1e-12)
    # Away from the end a command is never limited.
    back = g.apply(np.array([-10.0, -10.0, 0.0, 10.0, 10.0, -10.0]), lengths)
    np.testing.assert_allclose(back, [-10.0, -10.0, 0.0, 10.0, 10.0, -10.0])
    assert g.counts.stroke_limited == 1              # one sample changed, the other not
