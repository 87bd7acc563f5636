"""Fault behaviour of the ROS 2 nodes as wired: each node (or the graph) in one Context with a probe node.

The rules themselves are unit-tested on made-up stamps (test_sample_schedule, test_tick_policy,
test_imu_watch, test_input_checks, test_command_auth, test_stabilizer); these tests show that the
nodes feed them their inputs, act on their answers and report them on ``/diagnostics``. Timeouts
that decide a fault are raised by parameter where a loaded machine could otherwise trip them.
"""
from __future__ import annotations

import math
import os
import subprocess
import sys
import time

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped, Quaternion
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, JointState

from mpmpc_common.cdr_codec import JointStateWriter
from mpmpc_common.command_auth import KEY_PARAMETER, TAG_BYTES, CommandSigner, load_command_key
from mpmpc_common.geometry import PlatformGeometry
from mpmpc_common.kinematics import residual_motion, stabilizing_leg_lengths
from mpmpc_common.ros_interface import (
    CLOCK,
    CLOCK_QOS,
    IMU,
    LEG_NAMES,
    LEG_STATE,
    PLATFORM_POSE,
    SHIP_TRUE_POSE,
    VALVE_COMMAND,
    rpy_from_quaternion_msg,
    stamp_ns,
)
from mpmpc_controller.controller_node import ControllerNode
from mpmpc_plant.plant_node import PlantNode
from mpmpc_plant.plants import make_plant
from mpmpc_predictor.motion_predictor import MotionPredictor
from mpmpc_predictor.predictor_node import PredictorNode
from mpmpc_ship_sim.ship_sim_node import ShipSimNode
from ros_harness import (
    OK,
    WARN,
    ControllerProbe,
    ProbeStamps,
    by_stamp,
    imu_msg,
    key_file,
    kv,
    overrides,
    path_attitudes,
    plant_under_test,
    predictor_under_test,
    ros,
    ship_pose,
    ship_samples,
    stamp_of,
    varying_forecast,
    warm_up_samples,
    wire,
)

__all__ = ['key_file', 'ros']            # the fixtures, imported for pytest
MALFORMED = b'\x00\x01\x00\x00' + bytes(6)      # bytes that are no message of any type here


# --- predictor ---------------------------------------------------------------------------------

def test_predictor_marks_a_silent_imu_stale_restarts_and_takes_bad_samples_as_gaps(ros, params):
    stale_s = 1.0                      # above any scheduling hiccup between two samples, beside two CPU hogs
    _, p, imu_pub, forecasts, feed = predictor_under_test(ros, params, {'predictor.stale_timeout_s': stale_s})
    warm = warm_up_samples(p)
    samples, stamp = ship_samples(p, 2 * warm + 40), ProbeStamps(ros, spacing_ns=int(p['timing.sample_time_s'] * 1e9))
    # Bad values for longer than the stale timeout: the IMU is alive all the same, and the predictor takes
    # them as NaN samples, as lockstep and the offline simulator do (the mirror).
    nan_run = round(1.2 * stale_s / p['timing.sample_time_s'])        # 120 samples, 1.2 s
    bad = {k: Quaternion(w=math.nan) if k % 2 else Quaternion(x=math.inf, w=1.0)
           for k in range(warm + 3, warm + 3 + nan_run)}
    end, mirror = warm + nan_run + 8, MotionPredictor.from_params(p)
    for k in range(end):               # stamps one sample apart from now on: a late send is no gap
        stamp(k)
    for k in range(end):
        if k == end - 1:
            imu_pub.publish(MALFORMED)
            silent_from = time.monotonic()          # before the last sample is sent, so before it arrives
        expected = mirror.update(*((math.nan, math.nan) if k in bad else wire(*samples[k])))
        if k in bad:                        # real time: unanswered, a gap that the next sample's stamp shows
            feed(stamp(k), imu_msg(stamp(k), orientation=bad[k]), answered=False)
            continue
        path = feed(stamp(k), imu_msg(stamp(k), *samples[k]))
        assert (expected is None) == (not path.poses), k
        if expected is not None:
            np.testing.assert_allclose(path_attitudes(path), expected.horizon, rtol=0, atol=1e-12)
        if k == end - 3:                              # an old sample and one from 2 s ago: no answer
            for old in (stamp(k - 3), stamp(k) - 2 * 10**9):
                imu_pub.publish(imu_msg(old, *samples[k]))
    assert sum(not m.poses for _, m in forecasts) == warm - 1          # the warm-up's: never stale
    n_before = len(forecasts)                       # silence: an empty Path and a WARN, not before the timeout
    ros.spin_until(lambda: any(not m.poses for _, m in forecasts[n_before:]), 10.0, 'an empty (stale) forecast')
    assert next(t for t, m in forecasts[n_before:] if not m.poses) - silent_from >= 0.99 * stale_s
    status = kv(ros.wait_status('predictor', since=silent_from, level=WARN, contains='stale', values={'stale': 'True'}))
    assert (status['dropped_imu_not_newer'], status['dropped_imu_past'], status['bad_messages']) == ('1', '1', '1')
    assert (status['rejected_samples'], status['missing_samples'], status['restarts']) == (str(nan_run),) * 2 + ('0',)
    assert all(by_stamp(forecasts, stamp(k)) is None for k in bad)
    mirror = MotionPredictor.from_params(p)        # back, its stamps jumped: a restart from scratch
    start = warm + 200
    for k in range(start, start + warm + 5):        # after the jump, one sample apart again
        stamp(k)
    for i, k in enumerate(range(start, start + warm + 5)):
        path = feed(stamp(k), imu_msg(stamp(k), *samples[i]))
        expected = mirror.update(*wire(*samples[i]))
        assert (expected is None) == (not path.poses) and (expected is not None or i < warm - 1), i
        if expected is not None:
            np.testing.assert_allclose(path_attitudes(path), expected.horizon, rtol=0, atol=1e-12)
    k_next, send_at = start + warm + 5, time.monotonic()

    def keep_streaming():                          # until the next report, so that it is not stale again
        nonlocal k_next, send_at
        if time.monotonic() >= send_at:
            imu_pub.publish(imu_msg(stamp(k_next), 0.01, 0.0))
            k_next, send_at = k_next + 1, send_at + 0.05
    ros.wait_status('predictor', since=silent_from, level=OK, contains='restarted', values={'restarts': '1'},
                    each=keep_streaming)


def test_predictor_runs_due_re_selections_between_samples_and_forecasts_as_offline(ros, params):
    """Real time: a re-selection made due by a sample runs after its forecast, without waiting for the
    next sample; the forecasts are the offline predictor's, which leaves it to its next update."""
    node, p, _, _, feed = predictor_under_test(ros, params, {'predictor.reselect_period_steps': 20,
                                                              'predictor.max_order': 4})
    dt_ns = int(round(p['timing.sample_time_s'] * 1e9))
    mirror, maintained, first = MotionPredictor.from_params(p), 0, time.time_ns()
    for k, (roll, pitch) in enumerate(ship_samples(p, warm_up_samples(p) + 60)):
        stamp = first + k * dt_ns             # sent at its time, as the ship does (the node runs on the system clock)
        path = feed(stamp, imu_msg(stamp, roll, pitch))
        expected = mirror.update(*wire(roll, pitch))
        assert (expected is None) == (not path.poses), k
        if expected is not None:
            np.testing.assert_allclose(path_attitudes(path), expected.horizon, rtol=0, atol=1e-12)
        if mirror.maintenance_due:
            assert node.predictor.maintenance_due            # not before half a sample after the stamp...
            ros.spin_until(lambda: not node.predictor.maintenance_due, 5.0, f'the re-selection due at {k}')
            assert time.time_ns() >= stamp + dt_ns // 2      # ...but then without a next sample
            maintained += 1
    assert maintained >= 4


# --- controller --------------------------------------------------------------------------------

def test_controller_steps_on_the_forecast_falls_back_without_one_and_drops_bad_inputs(ros, params):
    stale_s = 0.3
    c = ControllerProbe(ros, params, stale_s)
    measured = (0.01, -0.004)
    used = [c.step(k, measured, varying_forecast(k, c.horizon)) for k in range(5)]
    assert all(used[1:])                 # before the first forecast the predictor counts as silent: 0 either way
    ros.wait_status('stabilizer_controller', level=OK, contains='forecast')
    t0 = time.monotonic()                # an empty forecast: traditional MPC for its sample, and back at once
    assert not c.step(5, measured, None)
    ros.wait_status('stabilizer_controller', since=t0, level=WARN, contains='no usable forecast: traditional')
    assert c.step(6, measured, varying_forecast(6, c.horizon))
    ros.spin_for(stale_s + 0.05)         # the predictor falls silent: traditional MPC at once
    t1 = time.monotonic()
    assert not c.step(7, measured, None, send_forecast=False)
    ros.wait_status('stabilizer_controller', since=t1, level=WARN, contains='forecast missing: traditional')
    for pub in (c.forecast_pub, c.imu_pub, c.legs_pub):       # malformed bytes: dropped and counted
        pub.publish(MALFORMED)
    bad = imu_msg(0, *measured)                               # a stamp before 1970 cannot stamp a command
    bad.header.stamp.sec = -5
    for msg in (bad, imu_msg(c.stamp(7), *measured),          # ...and a duplicate of an answered sample
                imu_msg(c.stamp(8), orientation=Quaternion(x=math.nan, w=1.0))):     # and a NaN copy of the next
        c.imu_pub.publish(msg)
    assert c.step(8, measured, varying_forecast(8, c.horizon))
    stamps = [stamp_ns(m.header.stamp) for _, m in c.commands]
    assert stamps == [c.stamp(k) for k in range(9)]          # one command per sample, none for the others
    status = kv(ros.wait_status('stabilizer_controller', values={'steps': '9', 'bad_forecasts': '1'}))
    assert (status['bad_messages'], status['bad_stamps'], status['dropped_imu_not_finite']) == ('2', '1', '1')
    assert status['fallback_steps'] == str(used.count(False) + 2)
    # The duplicate, and each IMU sample that came after its forecast had answered it.
    assert 1 <= int(status['dropped_imu_not_newer']) <= 1 + int(status['imu_late_steps'])


def test_controller_does_not_wait_past_the_deadline_for_a_late_forecast(ros, params):
    """Real time: the forecast deadline timer runs samples whose forecasts are late as traditional MPC,
    in order, one command each."""
    # Never silent here, only late. A sample is not waited for past 1 ms, and its command is due at 9 ms (the
    # defaults leave 3 ms, which a loaded machine's timer can miss: the sample is skipped then).
    c = ControllerProbe(ros, params, stale_s=5.0, values={'controller.forecast_wait_s': 0.001,
                                                          'plant.tick_lead_s': 0.001,
                                                          'controller.forecast_reuse_samples': 0})
    measured = (0.01, -0.004)
    for k in range(3):
        c.step(k, measured, varying_forecast(k, c.horizon))
    for k in (3, 4, 5):                                        # a predictor stall: no forecasts for these
        c.imu_pub.publish(imu_msg(c.stamp(k), *measured))
    for k in (3, 4, 5):                                        # each as traditional MPC, in order
        assert not c.check(k, measured, None)
    for k in (3, 4, 5):
        c.forecast(k, varying_forecast(k, c.horizon))         # late: changes nothing
    assert c.step(6, measured, varying_forecast(6, c.horizon))
    stamps = [stamp_ns(m.header.stamp) for _, m in c.commands]
    assert stamps == [c.stamp(k) for k in range(7)]
    ros.wait_status('stabilizer_controller', values={'steps': '7', 'late_forecasts': '3', 'reused_forecasts': '0'})


def test_a_late_forecasts_sample_steps_on_the_last_forecast_moved_on_while_it_is_recent(ros, params):
    """Real time, controller.forecast_reuse_samples = 2: of three samples whose forecasts are late, the first
    two step on the forecast of the sample before them, moved on by one and two samples (its later rows, then
    the slope of its last two carried on), the third as traditional MPC."""
    c = ControllerProbe(ros, params, stale_s=5.0, values={'controller.forecast_wait_s': 0.001,
                                                          'plant.tick_lead_s': 0.001,
                                                          'controller.forecast_reuse_samples': 2})
    c.stamp = ProbeStamps(ros, spacing_ns=c.dt_ns)            # samples a period apart (more if the test lags)
    measured = (0.01, -0.004)
    fallbacks = sum(not c.step(k, measured, varying_forecast(k, c.horizon)) for k in range(3))
    for k in (3, 4, 5):
        c.imu_pub.publish(imu_msg(c.stamp(k), *measured))
    last = varying_forecast(2, c.horizon)
    reused = 0
    for k in (3, 4, 5):
        age = (c.stamp(k) - c.stamp(2)) // c.dt_ns
        carried = last[-1] + np.arange(1, age + 1)[:, None] * (last[-1] - last[-2])
        assert c.check(k, measured, np.vstack((last[age:], carried)) if age <= 2 else None) == (age <= 2), age
        reused += age <= 2
    assert reused >= 1                                          # sample 3 is a period after sample 2
    assert c.step(6, measured, varying_forecast(6, c.horizon))
    ros.wait_status('stabilizer_controller', values={'steps': '7', 'late_forecasts': '3',
                                                     'reused_forecasts': str(reused),
                                                     'fallback_steps': str(fallbacks + 3 - reused)})


# --- plant -------------------------------------------------------------------------------------

def test_plant_holds_the_legs_when_commands_go_silent_and_reports_every_command_latency(ros, params):
    _, command_pub, legs = plant_under_test(ros, {'plant.command_timeout_s': 0.3})
    dt_ns, lead_ns = int(round(params['timing.sample_time_s'] * 1e9)), int(round(params['plant.tick_lead_s'] * 1e9))
    u = np.array([0.5, -0.5, 0.3, -0.3, 0.2, -0.2])

    def command(stamp=None):
        msg = JointState(name=list(LEG_NAMES), effort=list(u))
        msg.header.stamp = stamp_of(ros.probe.get_clock().now().nanoseconds if stamp is None else stamp)
        command_pub.publish(msg)
    ros.spin_for(0.5, each=command)                    # commands flow: the legs move
    peak = np.abs(np.array([m.velocity for _, m in legs])).max(axis=0)
    assert np.all(peak > 0) and np.all(np.sign(legs[-1][1].velocity) == np.sign(u))
    silent_from = time.monotonic()                     # silence: zero input, WARN, the legs hold
    ros.wait_status('hdu_plant', since=silent_from, level=WARN, contains='held')
    ros.spin_for(0.8)
    late = [m for t, m in legs if t > time.monotonic() - 0.3]
    assert len(late) > 5 and np.all(np.abs(np.array([m.velocity for m in late])) < 0.02 * peak)
    assert int(kv(ros.status('hdu_plant'))['hold_steps']) > 0
    misses = int(kv(ros.status('hdu_plant'))['deadline_misses'])
    now = ros.probe.get_clock().now().nanoseconds     # just past its tick (a miss) and 5 samples ahead
    timed, back = [now - dt_ns + lead_ns // 2, now + 5 * dt_ns], time.monotonic()
    for stamp in timed:
        command(stamp)
    ros.wait_status('hdu_plant', since=back, level=OK, contains='flowing', each=command)   # back: it says so

    def reported() -> list[int]:
        return [int(pair.split(':')[0]) for _, st in ros.diagnostics if st.name == '/hdu_plant'
                for pair in kv(st).get('command_latencies_ns', '').split()]
    ros.spin_until(lambda: set(timed) <= set(reported()), 5.0, 'the latencies on /diagnostics')
    assert [reported().count(stamp) for stamp in timed] == [1, 1]          # each listed once
    assert int(kv(ros.status('hdu_plant'))['deadline_misses']) >= misses + 1


def test_ship_samples_and_plant_ticks_keep_their_phases_in_the_sample_period(ros, params):
    """Real time: the ship samples on the system clock's whole periods and the plant advances
    plant.tick_lead_s before each sample, not at the random phases of their start times."""
    dt_ns, lead_ns = int(round(params['timing.sample_time_s'] * 1e9)), 3_000_000
    imu, legs = ros.record(Imu, IMU), ros.record(JointState, LEG_STATE)
    ros.add(PlantNode(context=ros.context, parameter_overrides=overrides({'plant.tick_lead_s': lead_ns / 1e9})))
    ros.add(ShipSimNode(context=ros.context))
    ros.spin_until(lambda: len(imu) > 50 and len(legs) > 50, 20.0, 'samples and leg states')

    def lateness_ms(records, phase_ns: int) -> np.ndarray:
        stamps = np.array([stamp_ns(m.header.stamp) for _, m in records], dtype=np.int64)
        return ((stamps - phase_ns) % dt_ns) / 1e6
    # Each tick publishes the sample of its grid point (RealTimeSampleClock), one period apart when on time;
    # timers wake late by a fraction of a millisecond here, an unlocked phase would be anywhere in the 10 ms.
    assert (lateness_ms(imu, 0) == 0).all()
    assert np.median(np.diff([stamp_ns(m.header.stamp) for _, m in imu])) == dt_ns
    # The first comes with the first ship pose. Locked, the best ticks are on their phase (a timer that wakes
    # late under load delays some, never all); unlocked, every tick would sit at the one random phase of the
    # node's start, 0-10 ms (the median, ~0.1 ms idle, is a figure of tests/benchmarks/bench_graph.py's kind).
    late = lateness_ms(legs[1:], dt_ns - lead_ns)
    print(f'plant tick lateness: median {np.median(late):.3f} ms, 10th percentile {np.percentile(late, 10):.3f} ms')
    assert np.percentile(late, 10) < 1.0


def test_lockstep_plant_follows_a_mirror_on_its_guarded_commands_and_slew_limited_base(ros, params):
    """Command k and ship pose k step to k+1; wild commands are bounded by the guard, a ship pose that
    jumps 10 degrees is slewed, the platform pose stands on the slewed base; malformed bytes are dropped."""
    clock_pub = ros.probe.create_publisher(Clock, CLOCK, CLOCK_QOS)      # as the launcher's monitor
    platform = ros.record(PoseStamped, PLATFORM_POSE)
    pose_pub, command_pub, legs = plant_under_test(ros, {'use_sim_time': True})
    dt_ns, limit = int(round(params['timing.sample_time_s'] * 1e9)), params['plant.guard.valve_limit']
    step = math.radians(params['safety.ship_rate_limit_deg_s']) * params['timing.sample_time_s']
    geometry, depth = PlatformGeometry.from_params(params), params['ship.rotation_centre_depth_m']
    jump = math.radians(10.0)
    mirror, rng, base, steps = make_plant(params, (0.0, 0.0)), np.random.default_rng(3), 0.0, 15
    for k in range(steps):
        clock_pub.publish(Clock(clock=stamp_of(k * dt_ns)))
        if k == 5:
            for pub in (command_pub, pose_pub):
                pub.publish(MALFORMED)
        u = rng.uniform(-100 * limit, 100 * limit, 6) if k % 3 else np.zeros(6)
        msg = JointState(name=list(LEG_NAMES), effort=u.tolist())
        msg.header.stamp = stamp_of(k * dt_ns)
        command_pub.publish(msg)
        if k:                  # the step to k+1 needs the ship pose of k too, whichever comes first
            pose_pub.publish(ship_pose(k * dt_ns, jump, 0.0))
        ros.spin_until(lambda: by_stamp(legs, (k + 1) * dt_ns) is not None, 10.0, f'the leg state {k + 1}')
        base = min(base + step, jump) if k else 0.0           # the base of ship pose k, slewed
        expected = mirror.step(u, (base, 0.0))
        np.testing.assert_allclose(by_stamp(legs, (k + 1) * dt_ns).position, expected, rtol=0, atol=1e-12)
        if k:
            ros.spin_until(lambda: by_stamp(platform, k * dt_ns) is not None, 10.0, f'the platform pose {k}')
            q = by_stamp(platform, k * dt_ns).pose.orientation
            roll = math.atan2(2 * (q.w * q.x + q.y * q.z), 1 - 2 * (q.x**2 + q.y**2))
            lengths = np.array(by_stamp(legs, k * dt_ns).position)
            on = {a: residual_motion(geometry, lengths, a, 0.0, depth)[3] for a in (base, jump)}
            assert roll == pytest.approx(on[base], abs=1e-9) and abs(roll - on[jump]) > math.radians(5.0), k
    counts = mirror.guard.counts
    assert counts.clipped == len([k for k in range(steps) if k % 3]) and counts.rate_limited > 0
    ros.wait_status('hdu_plant', values={'clipped_commands': str(counts.clipped), 'steps': str(steps),
                                         'slewed_ship_poses': str(steps - 1), 'bad_messages': '2'})


def test_plant_moves_only_for_commands_signed_by_the_accepted_controller(ros, params, key_file):
    """Real time, with a key: unsigned, wrongly signed, tampered, misnamed and replayed commands move no leg and
    are counted by reason; signed ones move the legs. The second publisher on the command topic is flagged."""
    _, _, legs = plant_under_test(ros, {KEY_PARAMETER: key_file})
    foreign_pub = ros.publisher(JointState, VALVE_COMMAND)
    ros.matched([foreign_pub])
    signer, writer = CommandSigner(load_command_key({KEY_PARAMETER: key_file})), JointStateWriter(
        LEG_NAMES, ('effort',), TAG_BYTES)
    u, recorded, sent = np.array([0.5, -0.5, 0.3, -0.3, 0.2, -0.2]), [], dict.fromkeys(('bad_mac', 'wrong_names',
                                                                                      'genuine'), 0)
    misnamed = JointStateWriter([f'leg_{i}' for i in range(6, 0, -1)], ('effort',), TAG_BYTES)

    def every_2_ms(make, reason):
        last = [0]

        def send():
            now = ros.probe.get_clock().now().nanoseconds
            if now - last[0] >= 2_000_000:
                last[0] = now
                foreign_pub.publish(make(now))
                sent[reason] += 1
        return send

    def genuine(stamp):
        recorded.append(writer.encode(stamp, u, signer))
        return recorded[-1]

    def velocities(since: float) -> np.ndarray:
        return np.array([m.velocity for t, m in legs if t > since])

    def unsigned(stamp):
        msg = JointState(name=list(LEG_NAMES), effort=u.tolist())
        msg.header.stamp = stamp_of(stamp)
        return msg

    def tampered(stamp):             # a genuine tag on other efforts
        data = bytearray(writer.encode(stamp, u, signer))
        data[-48:] = np.full(6, 1e9).tobytes()
        return bytes(data)
    start = time.monotonic()
    for make, reason in ((unsigned, 'bad_mac'), (lambda t: writer.encode(t, u, lambda *_: b'0' * TAG_BYTES), 'bad_mac'),
                         (tampered, 'bad_mac'), (lambda t: misnamed.encode(t, u, signer), 'wrong_names')):
        ros.spin_for(0.3, each=every_2_ms(make, reason))
    still, flow = np.abs(velocities(start)).max(), time.monotonic()
    ros.spin_for(0.5, each=every_2_ms(genuine, 'genuine'))                   # the controller's: the legs move
    peak = np.abs(velocities(flow)).max(axis=0)
    assert np.all(peak > 0) and still < 0.01 * peak.min(), (still, peak)
    ros.spin_for(0.5)                                             # silence: the legs hold
    replay = time.monotonic()
    for data in list(recorded[-50:]):
        foreign_pub.publish(data)
        ros.spin_for(0.002)
    ros.spin_for(0.2)
    assert np.abs(velocities(replay)).max() < 0.03 * peak.min()       # the closed valves' creep only
    status = kv(ros.wait_status('hdu_plant', since=replay, values={'dropped_commands_replayed': '50'}))
    assert int(status['accepted_commands']) + int(status['dropped_commands_stale']) == sent['genuine']
    assert [int(status[f'dropped_commands_{r}']) for r in ('bad_mac', 'wrong_names')] == [sent['bad_mac'],
                                                                                         sent['wrong_names']]
    assert status['command_auth'] == 'on' and status['dropped_commands_foreign_epoch'] == '0'
    assert status['extra_command_publishers'] == '1'
    assert any(s.name == '/hdu_plant' and s.level == WARN and '2 publishers' in s.message for _, s in ros.diagnostics)


# --- the graph ---------------------------------------------------------------------------------

def test_a_restarted_controller_with_the_same_key_takes_over_after_the_hand_over_time(ros, params, key_file):
    """Real time, all four nodes in one executor, commands signed: the controller is destroyed (the plant
    holds, the others carry on) and a new one (a new epoch, the same key) started; the plant takes it once
    the old one has been silent for plant.command_timeout_s, and the legs follow it."""
    keyed = overrides({KEY_PARAMETER: key_file})
    nodes = {cls.__name__: ros.add(cls(context=ros.context, **({'parameter_overrides': keyed} if keyed_node else {})))
             for cls, keyed_node in ((ShipSimNode, True), (PredictorNode, True), (ControllerNode, True),
                                     (PlantNode, True))}
    commands, legs = ros.record(JointState, VALVE_COMMAND), ros.record(JointState, LEG_STATE)
    imu, truth = ros.record(Imu, IMU), ros.record(PoseStamped, SHIP_TRUE_POSE)
    geometry, depth = PlatformGeometry.from_params(params), params['ship.rotation_centre_depth_m']

    def tracking_error_mm(since: float) -> float:
        """Largest |leg - stabilising leg length of the latest true ship pose| after ``since`` [mm]."""
        events = sorted([(t, 'legs', m) for t, m in legs if t > since] + [(t, 'truth', m) for t, m in truth])
        worst, attitude = 0.0, None
        for _, kind, msg in events:
            if kind == 'truth':
                attitude = rpy_from_quaternion_msg(msg.pose.orientation)[:2]
            elif attitude is not None:
                target = stabilizing_leg_lengths(geometry, *attitude, depth)
                worst = max(worst, float(np.abs(np.array(msg.position) - target).max()) * 1e3)
        return worst

    ros.spin_until(lambda: len(commands) >= 200, 30.0, 'commands of the running graph')
    before, first_epoch = tracking_error_mm(time.monotonic() - 1.0), commands[-1][1].header.frame_id[:16]
    ros.remove(nodes['ControllerNode'])
    down = time.monotonic()
    ros.wait_status('hdu_plant', since=down, level=WARN, contains='held')
    ros.spin_for(0.5)
    assert sum(t > down + 0.1 for t, _ in commands) == 0
    assert sum(t > down for t, _ in imu) > 20 and sum(t > down for t, _ in legs) > 20     # the others carried on
    ros.add(ControllerNode(context=ros.context, parameter_overrides=keyed))
    up = time.monotonic()
    ros.spin_until(lambda: sum(t > up for t, _ in commands) >= 200, 60.0, 'commands of the new controller')
    assert commands[-1][1].header.frame_id[:16] != first_epoch
    newest = max(stamp_ns(m.header.stamp) for _, m in imu)          # commands for the present samples
    assert max(stamp_ns(m.header.stamp) for _, m in commands) > newest - 0.5e9
    status = kv(ros.wait_status('hdu_plant', since=time.monotonic(), level=OK, contains='flowing',
                                values={'command_handovers': '1'}))
    assert status['dropped_commands_foreign_epoch'] == '0' and status['dropped_commands_bad_mac'] == '0'
    counts = [int(status[k]) for k in ('steps', 'accepted_commands', 'hold_steps')]
    mark = time.monotonic()
    ros.spin_for(1.0)
    after = tracking_error_mm(mark)
    # The plant's next report after the second: under load a report can come late, and the newest one at
    # the end of the spin may still be the one counted from.
    later = kv(ros.wait_status('hdu_plant', since=mark + 1.0, timeout_s=30.0))
    steps, accepted, holds = (int(later[k]) - n for k, n in zip(('steps', 'accepted_commands', 'hold_steps'), counts))
    # Its commands are used: refused, none would be accepted and every step would hold (holds == steps). Idle,
    # every step takes a command; beside two CPU hogs the one executor of four nodes falls behind real time and
    # late commands hold a step or are superseded: 49 accepted and 8 holds in 79 steps seen.
    assert steps > 20 and accepted >= 0.4 * steps and holds <= 0.3 * steps, (steps, accepted, holds)
    assert after < 2.0 * max(before, 1.5), (before, after)      # ~1.5 mm both here; 3.4 mm over the 50 ms hold
    ros.wait_status('stabilizer_controller', since=up, level=OK, contains='forecast', timeout_s=30.0)


def test_an_invalid_parameter_ends_the_node_with_code_2_and_names_it(ros_domain):
    bin_dir = os.path.dirname(sys.executable)
    cases = [('mpmpc-plant', 'sea.hs_m:=-1.0', 'sea.hs_m'),
             ('mpmpc-plant', 'sea.no_such_parameter:=1.0', 'sea.no_such_parameter'),
             ('mpmpc-plant', f'{KEY_PARAMETER}:=/nonexistent/command.key', KEY_PARAMETER),
             ('mpmpc-controller', f'{KEY_PARAMETER}:=/nonexistent/command.key', KEY_PARAMETER)]
    procs = [subprocess.Popen([os.path.join(bin_dir, exe), '--ros-args', '-p', arg], stdin=subprocess.DEVNULL,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for exe, arg, _ in cases]
    for proc, (exe, arg, name) in zip(procs, cases):
        try:
            out, err = proc.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            proc.kill()
            raise AssertionError(f'{exe} {arg} did not exit') from None
        assert proc.returncode == 2, (exe, arg, proc.returncode, err)
        assert f"'{name}'" in err, err
        assert 'Traceback' not in out + err
