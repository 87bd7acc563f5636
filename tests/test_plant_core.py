"""PlantCore: the plant's inputs, steps and outputs on made-up stamps, without ROS."""
from __future__ import annotations

import math

import numpy as np
import pytest

from mpmpc_common.geometry import PlatformGeometry
from mpmpc_common.kinematics import stabilizing_leg_lengths
from mpmpc_common.quaternion import quaternion_from_rpy, rpy_from_quaternion
from mpmpc_plant.plant_core import FLOWING, SILENT, PlantCore

MS = 1_000_000
SAMPLE = 10 * MS
T0 = 1_000_000 * MS                     # sample k is stamped T0 + k * SAMPLE
NAMES = [f'leg_{i}'.encode() for i in range(1, 7)]
WORLD = b'world'
S = 1_000_000_000


def stamp(k: int) -> int:
    return T0 + k * SAMPLE


def pose(roll: float, pitch: float) -> tuple[float, ...]:
    return (0.0, 0.0, 0.0, *quaternion_from_rpy(roll, pitch))


def effort(values) -> bytes:
    return np.asarray(values, dtype='<f8').tobytes()


class Outputs:
    def __init__(self):
        self.legs: list[tuple[int, np.ndarray]] = []
        self.poses: list[tuple[int, tuple]] = []


def core(params, lockstep: bool, **values) -> tuple[PlantCore, Outputs]:
    out = Outputs()
    p = dict(params, **{'plant.model': 'linear', **values})
    c = PlantCore(p, lockstep, None, NAMES, WORLD, lambda s, x: out.legs.append((s, x.copy())),
                  lambda s, x: out.poses.append((s, x)))
    return c, out


def test_the_first_ship_pose_starts_the_legs_at_rest_stabilising_it(params):
    c, out = core(params, lockstep=True)
    c.ship_pose(stamp(0), WORLD, pose(0.02, -0.01), stamp(0))
    [(at, state)] = out.legs
    expected = stabilizing_leg_lengths(PlatformGeometry.from_params(params), 0.02, -0.01,
                                       params['ship.rotation_centre_depth_m'])
    assert at == stamp(0)
    np.testing.assert_allclose(state[:6], expected, atol=1e-9)
    np.testing.assert_array_equal(state[6:], 0.0)
    # Its platform pose: level, at the home height.
    [(at, (x, y, z, *q))] = out.poses
    assert at == stamp(0)
    np.testing.assert_allclose(rpy_from_quaternion(*q)[:2], 0.0, atol=1e-9)
    assert z == pytest.approx(PlatformGeometry.from_params(params).home_height_m, abs=1e-9)


def test_lockstep_command_and_ship_pose_of_k_step_to_k_plus_1(params):
    c, out = core(params, lockstep=True)
    c.ship_pose(stamp(0), WORLD, pose(0.0, 0.0), stamp(0))
    for k in range(3):
        c.command(stamp(k), b'', NAMES, effort([0.1] * 6), None, k * SAMPLE)     # lockstep reads no clock
        if k:                                      # the ship pose of k came after its command
            assert [s for s, _ in out.legs][-1] == stamp(k)
            c.ship_pose(stamp(k), WORLD, pose(0.0, 0.0), stamp(k))
        assert [s for s, _ in out.legs][-1] == stamp(k + 1)
    assert c.steps == 3 and [s for s, _ in out.legs] == [stamp(k) for k in range(4)]
    # A command for a sample the legs have passed moves nothing.
    assert c.command(stamp(1), b'', NAMES, effort([0.1] * 6), stamp(3), 4 * SAMPLE) is None
    assert c.steps == 3 and c.gate.counts['stale'] == 1


def test_lockstep_ship_pose_with_bad_values_holds_the_base_real_time_drops_it(params):
    for lockstep in (True, False):
        c, _ = core(params, lockstep)
        c.ship_pose(stamp(0), WORLD, pose(0.01, 0.0), stamp(0))
        c.ship_pose(stamp(1), WORLD, (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 2.0), stamp(1))
        assert c.base_attitude == pytest.approx((0.01, 0.0))
        assert c.dropped.counts['dropped_ship_pose_not_unit'] == 1
        assert (c.last_pose_stamp_ns == stamp(1)) is lockstep     # lockstep: the sample is taken all the same


def test_the_base_turns_at_most_the_ship_rate_limit(params):
    c, _ = core(params, lockstep=True)
    c.ship_pose(stamp(0), WORLD, pose(0.0, 0.0), stamp(0))
    step = math.radians(params['safety.ship_rate_limit_deg_s']) * params['timing.sample_time_s']
    c.command(stamp(0), b'', NAMES, effort([0.0] * 6), stamp(0), 0)
    c.ship_pose(stamp(1), WORLD, pose(0.1, -0.1), stamp(1))       # a jump of 5.7 deg in one sample
    assert c.base_attitude == pytest.approx((step, -step)) and c.slewed_poses == 1


def test_commands_before_the_first_ship_pose_or_malformed_are_not_used(params):
    c, out = core(params, lockstep=False)
    assert c.command(stamp(0), b'', NAMES, effort([0.1] * 6), stamp(0), 0) is None      # no plant yet
    c.ship_pose(stamp(0), WORLD, pose(0.0, 0.0), stamp(0))
    assert 'malformed' in c.command(stamp(0), b'', NAMES, effort([0.1] * 5), stamp(0), 0)
    assert c.command(stamp(0), b'', NAMES, effort([0.1] * 5 + [math.nan]), stamp(0), 1) is None   # said a second ago
    assert 'malformed' in c.command(stamp(0), b'', NAMES, effort([math.inf] * 6), stamp(0), 10**9)
    assert sum(c.gate.counts.values()) == 0 and not c.ticks.commanded
    assert c.values()['dropped_commands_malformed'] == 3


def test_a_dropped_command_warns_at_most_once_a_second(params):
    c, _ = core(params, lockstep=False)
    c.ship_pose(stamp(0), WORLD, pose(0.0, 0.0), stamp(0))
    wrong = NAMES[::-1]
    warnings = [c.command(stamp(0), b'', wrong, effort([0.0] * 6), stamp(0), t)
                for t in (0, S // 2, S - 1, S, S + 1)]
    assert [w is not None for w in warnings] == [True, False, False, True, False]
    assert warnings[0] == 'valve command dropped: wrong names'
    assert c.gate.counts['wrong_names'] == 5


def test_real_time_ticks_apply_the_latest_command_then_hold_and_say_so(params):
    c, out = core(params, lockstep=False)
    timeout = int(params['plant.command_timeout_s'] * 1e9)
    lead = int(round(params['plant.tick_lead_s'] * 1e9))
    c.ship_pose(stamp(0), WORLD, pose(0.0, 0.0), stamp(0))
    assert c.tick(stamp(1) - lead, reported_ok=True) is None      # no command yet: held, nothing to say
    assert c.ticks.holds == 1
    c.command(stamp(1), b'', NAMES, effort([0.2] * 6), stamp(1) + MS, 0)
    assert c.tick(stamp(2) - lead, reported_ok=True) is None
    assert c.ticks.holds == 1 and c.ticks.late_ticks == 0          # applied, in time
    silent = stamp(1) + MS + timeout + 1
    assert c.tick(silent, reported_ok=True) == (False, SILENT)
    assert c.tick(silent + SAMPLE, reported_ok=False) is None      # said once
    c.command(stamp(8), b'', NAMES, effort([0.0] * 6), stamp(8), 0)
    assert c.tick(stamp(9) - lead, reported_ok=False) == (True, FLOWING)
    assert c.steps == 5 and c.ticks.holds == 3


def test_real_time_platform_pose_needs_a_ship_pose_since_the_last_tick(params):
    c, out = core(params, lockstep=False)
    c.ship_pose(stamp(0), WORLD, pose(0.0, 0.0), stamp(0))
    lead = int(round(params['plant.tick_lead_s'] * 1e9))
    c.tick(stamp(1) - lead, reported_ok=True)
    c.tick(stamp(2) - lead, reported_ok=True)                 # the ship was silent since the last tick
    c.ship_pose(stamp(2), WORLD, pose(0.0, 0.0), stamp(2))
    c.tick(stamp(3) - lead, reported_ok=True)
    assert [s for s, _ in out.poses] == [stamp(1) - lead, stamp(3) - lead]
    assert len(out.legs) == 4                                 # the first at rest, then every tick
