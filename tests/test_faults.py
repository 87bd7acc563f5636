"""Fault behaviour of the ROS 2 nodes, each built alone in one Context with a probe node.

The probe plays the rest of the graph: it publishes the node's inputs and
records its outputs on the topics and QoS of ``mpmpc_common.ros_interface``.
Every wait spins until a condition holds or a generous deadline passes; the
timeouts that decide a fault are raised by parameter where a loaded machine
could otherwise trip them by accident.
"""
from __future__ import annotations

import gc
import math
import os
import subprocess
import sys
import time

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseStamped, Quaternion
from nav_msgs.msg import Path
from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, JointState
from trajectory_msgs.msg import JointTrajectory

from mpmpc_common import ros_interface as ri
from mpmpc_common.cdr_codec import JointStateWriter
from mpmpc_common.command_auth import KEY_PARAMETER, TAG_BYTES, CommandSigner, load_command_key, write_key_file
from mpmpc_common.geometry import PlatformGeometry
from mpmpc_common.input_checks import held_periods, valves_closed
from mpmpc_common.kinematics import residual_motion, stabilizing_leg_lengths
from mpmpc_common.node_runtime import freeze_startup_heap, make_executor
from mpmpc_common.parameters import ar_lag_spacing
from mpmpc_controller.controller_node import ControllerNode
from mpmpc_controller.stabilizer import StabilizerController
from mpmpc_plant.plants import make_plant
from mpmpc_plant.plant_node import PlantNode
from mpmpc_predictor.motion_predictor import MotionPredictor
from mpmpc_predictor.predictor_node import PredictorNode
from mpmpc_ship_sim.imu import ImuSensor
from mpmpc_ship_sim.ship_motion import ShipMotion, ship_rngs
from mpmpc_ship_sim.ship_sim_node import ShipSimNode

WARN, OK = DiagnosticStatus.WARN, DiagnosticStatus.OK
class Harness:
    """One Context, one executor (the nodes' own), and a probe node standing for the rest of the graph."""

    def __init__(self, context: Context):
        self.context = context
        self.executor = make_executor(context)
        self.nodes: list[Node] = []
        self.probe = self.add(Node('probe', context=context))
        self.diagnostics: list[tuple[float, DiagnosticStatus]] = []
        self.record(DiagnosticArray, ri.DIAGNOSTICS, qos=ri.DIAGNOSTICS_QOS,
                    into=self.diagnostics, unpack=lambda m: m.status)

    def add(self, node: Node) -> Node:
        self.executor.add_node(node)
        self.nodes.append(node)
        freeze_startup_heap()       # as run_node: a full collection of the test process takes ~100 ms
        return node

    def remove(self, node: Node) -> None:
        self.executor.remove_node(node)
        self.nodes.remove(node)
        node.destroy_node()

    def publisher(self, msg_type, topic: str):
        return self.probe.create_publisher(msg_type, topic, ri.DATA_QOS)

    def record(self, msg_type, topic: str, qos=ri.DATA_QOS, into: list | None = None, unpack=None) -> list:
        """Append (monotonic arrival time, message) for each message (or each item ``unpack`` yields)."""
        into = [] if into is None else into

        def store(msg):
            now = time.monotonic()
            into.extend((now, item) for item in (unpack(msg) if unpack else [msg]))
        self.probe.create_subscription(msg_type, topic, store, qos)
        return into

    def spin_until(self, condition, timeout_s: float = 10.0, what: str = 'condition', each=None) -> None:
        deadline = time.monotonic() + timeout_s
        while not condition():
            assert time.monotonic() < deadline, f'timed out after {timeout_s} s waiting for {what}'
            self.executor.spin_once(timeout_sec=0.005)
            if each is not None:
                each()

    def spin_for(self, seconds: float, each=None) -> None:
        end = time.monotonic() + seconds
        self.spin_until(lambda: time.monotonic() >= end, seconds + 10.0, 'time', each)

    def matched(self, publishers=(), subscriptions=()) -> None:
        """Wait until the probe's publishers and subscriptions have found the node(s) under test."""
        publishers, subscriptions = list(publishers), list(subscriptions)
        self.spin_until(lambda: all(p.get_subscription_count() >= 1 for p in publishers)
                        and all(s.get_publisher_count() >= 1 for s in subscriptions), 20.0, 'discovery')

    def status(self, node: str, since: float = 0.0, level: int | None = None, contains: str = ''):
        """The newest status of ``node`` on /diagnostics received after ``since`` that fits, else None."""
        for arrival, status in reversed(self.diagnostics):
            if arrival < since:
                return None
            if (status.name == f'/{node}' and (level is None or status.level == level)
                    and contains in status.message):
                return status
        return None

    def wait_status(self, node: str, since: float = 0.0, level: int | None = None, contains: str = '',
                    values: dict | None = None, timeout_s: float = 10.0, each=None) -> DiagnosticStatus:
        """Spin until ``node`` has reported, after ``since``, a status that fits (with these key values)."""
        def fits():
            status = self.status(node, since, level, contains)
            return status is not None and all(kv(status).get(k) == v for k, v in (values or {}).items())
        self.spin_until(fits, timeout_s, f'/{node} diagnostics level={level} {contains!r} {values}', each)
        return self.status(node, since, level, contains)

    def close(self) -> None:
        for node in reversed(self.nodes):
            self.executor.remove_node(node)
            node.destroy_node()
        self.executor.shutdown()
        rclpy.shutdown(context=self.context)
        gc.unfreeze()


@pytest.fixture
def ros(ros_domain):
    context = Context()
    rclpy.init(args=[], context=context)
    harness = Harness(context)
    yield harness
    harness.close()


def kv(status: DiagnosticStatus) -> dict[str, str]:
    return {item.key: item.value for item in status.values}


def overrides(values: dict) -> list[Parameter]:
    return [Parameter(name, value=value) for name, value in values.items()]


def stamp_of(ns: int):
    msg = Imu().header.stamp
    msg.sec, msg.nanosec = divmod(ns, 1_000_000_000)
    return msg


def imu_msg(stamp_ns: int, roll: float = 0.0, pitch: float = 0.0, orientation: Quaternion | None = None) -> Imu:
    msg = Imu()
    msg.header.stamp = stamp_of(stamp_ns)
    msg.header.frame_id = ri.SHIP_FRAME
    msg.orientation = orientation if orientation is not None else ri.quaternion_msg_from_rpy(roll, pitch)
    return msg


def wire(roll: float, pitch: float) -> np.ndarray:
    """The attitude a node reads back from the quaternion it is sent."""
    return np.array(ri.rpy_from_quaternion_msg(ri.quaternion_msg_from_rpy(roll, pitch))[:2])


def path_attitudes(path: Path) -> np.ndarray:
    return np.array([ri.rpy_from_quaternion_msg(p.pose.orientation)[:2] for p in path.poses]).reshape(-1, 2)


def ship_samples(params, n: int) -> np.ndarray:
    """(n, 2) measured roll/pitch of the simulated sea [rad], as the ship node would send them."""
    ship_rng, imu_rng = ship_rngs(params['sea.seed'])
    ship, imu = ShipMotion.from_params(params, ship_rng), ImuSensor.from_params(params, imu_rng)
    dt = params['timing.sample_time_s']
    return np.array([imu.measure(*ship.attitude(k * dt)) for k in range(n)])


def warm_up_samples(params) -> int:
    """Accepted samples up to and including the first forecast (MotionPredictor: W - 1 + p_max (m + 1) + 1)."""
    return (params['predictor.filter_window'] - 1
            + params['predictor.max_order'] * (ar_lag_spacing(params) + 1) + 1)


class ProbeStamps:
    """Sample stamps from the probe's clock, which the nodes under test run on (their input checks drop
    messages stamped outside a window around it): sample k's is set at its first use, ``lead_ns`` ahead
    of the clock and at least ``spacing_ns`` after the previous one."""

    def __init__(self, ros: Harness, lead_ns: int = 0, spacing_ns: int = 1):
        self.clock = ros.probe.get_clock()
        self.lead_ns, self.spacing_ns = lead_ns, spacing_ns
        self.ns: dict[int, int] = {}
        self.last = -spacing_ns

    def __call__(self, k: int) -> int:
        if k not in self.ns:
            self.ns[k] = self.last = max(self.clock.now().nanoseconds + self.lead_ns, self.last + self.spacing_ns)
        return self.ns[k]


def by_stamp(records: list, stamp_ns: int):
    for _, msg in records:
        if ri.stamp_ns(msg.header.stamp) == stamp_ns:
            return msg
    return None


# --- predictor ---------------------------------------------------------------------------------

def feed_predictor(ros: Harness, imu_pub, forecasts: list, stamp_ns: int, msg: Imu) -> Path:
    """Send one IMU sample and spin until the predictor's answer (same stamp) is in."""
    imu_pub.publish(msg)
    ros.spin_until(lambda: by_stamp(forecasts, stamp_ns) is not None, 10.0, f'the forecast of {stamp_ns}')
    return by_stamp(forecasts, stamp_ns)


def predictor_under_test(ros: Harness, params, stale_s: float):
    """A PredictorNode with ``predictor.stale_timeout_s`` = ``stale_s``: its parameters, an IMU
    publisher feeding it and the record of its forecasts."""
    # The paper's chain, whose answer to a rejected sample is no forecast (wiener forecasts through it).
    values = {'predictor.stale_timeout_s': stale_s, 'predictor.method': 'ar'}
    p = dict(params, **values)
    ros.add(PredictorNode(context=ros.context, parameter_overrides=overrides(values)))
    imu_pub = ros.publisher(Imu, ri.IMU)
    forecasts = ros.record(Path, ri.FORECAST)
    ros.matched([imu_pub], ros.probe.subscriptions)
    return p, imu_pub, forecasts


def test_predictor_marks_a_silent_imu_stale_and_restarts_cleanly(ros, params):
    stale_s = 0.3                      # above any scheduling hiccup between two samples sent here
    p, imu_pub, forecasts = predictor_under_test(ros, params, stale_s)
    warm = warm_up_samples(p)
    horizon = p['controller.model.delay_steps'] + p['controller.prediction_horizon']
    samples = ship_samples(p, 2 * warm + 40)
    stamp = ProbeStamps(ros)

    # Healthy stream: forecasts from the documented warm-up on; the last sample is a NaN (no forecast).
    first_run = warm + 10
    for k in range(first_run - 1):
        path = feed_predictor(ros, imu_pub, forecasts, stamp(k), imu_msg(stamp(k), *samples[k]))
        assert len(path.poses) == (horizon if k >= warm - 1 else 0), k
    k = first_run - 1
    silent_from = time.monotonic()                 # before the last sample is sent, so before it arrives
    assert not feed_predictor(ros, imu_pub, forecasts, stamp(k), imu_msg(stamp(k), math.nan, 0.0)).poses

    # Silence: an empty Path and a WARN, not before the timeout has passed (the node runs on the system clock).
    n_before = len(forecasts)
    ros.spin_until(lambda: any(not m.poses for _, m in forecasts[n_before:]), 10.0, 'an empty (stale) forecast')
    arrival = next(t for t, m in forecasts[n_before:] if not m.poses)
    assert arrival - silent_from >= 0.99 * stale_s
    ros.wait_status('predictor', since=silent_from, level=WARN, contains='stale', values={'stale': 'True'})

    # The IMU comes back (its stamps jumped over the silence): a restart from scratch.
    back = time.monotonic()
    mirror = MotionPredictor.from_params(p)        # what a freshly started predictor does
    start = first_run + 200
    for i, k in enumerate(range(start, start + warm + 5)):
        roll, pitch = samples[first_run + i]
        path = feed_predictor(ros, imu_pub, forecasts, stamp(k), imu_msg(stamp(k), roll, pitch))
        expected = mirror.update(*wire(roll, pitch))
        assert len(path.poses) == (horizon if i >= warm - 1 else 0), i
        if expected is not None:
            np.testing.assert_allclose(path_attitudes(path), expected.horizon, rtol=0, atol=1e-12)
    # The counters span the restart. The IMU keeps streaming until the next periodic report,
    # so the predictor does not go stale meanwhile.
    k_next, send_at = start + warm + 5, time.monotonic()

    def keep_streaming():
        nonlocal k_next, send_at
        if time.monotonic() >= send_at:
            imu_pub.publish(imu_msg(stamp(k_next), 0.01, 0.0))
            k_next, send_at = k_next + 1, send_at + 0.05
    ros.wait_status('predictor', since=back, level=OK, values={'stale': 'False', 'restarts': '1',
                                                               'rejected_samples': '1'}, each=keep_streaming)


def test_predictor_runs_due_re_selections_between_samples_and_forecasts_as_offline(ros, params):
    """Real time: a re-selection made due by a sample runs after its forecast, without waiting for the
    next sample; the forecasts are the offline predictor's, which leaves it to its next update."""
    values = {'predictor.reselect_period_steps': 20, 'predictor.max_order': 4, 'predictor.method': 'ar'}
    node = ros.add(PredictorNode(context=ros.context, parameter_overrides=overrides(values)))
    p = dict(params, **values)
    imu_pub = ros.publisher(Imu, ri.IMU)
    forecasts = ros.record(Path, ri.FORECAST)
    ros.matched([imu_pub], ros.probe.subscriptions)
    dt_ns = int(round(p['timing.sample_time_s'] * 1e9))
    mirror = MotionPredictor.from_params(p)
    maintained = 0
    for k, (roll, pitch) in enumerate(ship_samples(p, warm_up_samples(p) + 60)):
        stamp = time.time_ns()                 # stamped now, as the ship does (the node runs on the system clock)
        path = feed_predictor(ros, imu_pub, forecasts, stamp, imu_msg(stamp, roll, pitch))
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


def test_predictor_drops_and_counts_non_finite_imu_samples(ros, params):
    stale_s = 5.0                      # this test is about bad values, never about silence
    p, imu_pub, forecasts = predictor_under_test(ros, params, stale_s)
    warm = warm_up_samples(p)
    samples = ship_samples(p, warm + 60)
    stamp = ProbeStamps(ros)
    # x = inf alone still gives finite angles (roll = atan2(inf, -inf)): it must be caught too.
    bad = {warm + 10: Quaternion(w=math.nan), warm + 11: Quaternion(x=math.inf, w=1.0),
           warm + 30: Quaternion(x=0.1, y=-math.inf, w=1.0), warm + 31: Quaternion(z=math.nan, w=1.0)}
    mirror = MotionPredictor.from_params(p)        # sees the finite samples only
    compared = 0
    for k in range(len(samples)):
        if k in bad:
            path = feed_predictor(ros, imu_pub, forecasts, stamp(k), imu_msg(stamp(k), orientation=bad[k]))
            assert not path.poses, f'a forecast answered the non-finite sample {k}'
            continue
        path = feed_predictor(ros, imu_pub, forecasts, stamp(k), imu_msg(stamp(k), *samples[k]))
        expected = mirror.update(*wire(*samples[k]))
        assert (expected is None) == (not path.poses), k
        if expected is not None:
            np.testing.assert_allclose(path_attitudes(path), expected.horizon, rtol=0, atol=1e-12)
            compared += 1
    assert compared == len(samples) - len(bad) - (warm - 1)
    ros.wait_status('predictor', level=OK, values={'rejected_samples': str(len(bad)), 'restarts': '0'})
    n_forecasts = len(forecasts)
    imu_pub.publish(b'\x00\x01\x00\x00' + bytes(6))         # no Imu at all: dropped and counted, no answer
    ros.wait_status('predictor', level=WARN, contains='malformed IMU', values={'bad_messages': '1'})
    assert len(forecasts) == n_forecasts


# --- controller --------------------------------------------------------------------------------

class ControllerProbe:
    """Drives a ControllerNode with legs, IMU and forecasts; mirrors it with a StabilizerController."""

    def __init__(self, ros: Harness, params, mode: str = 'mpmpc', lead_s: float = 0.02):
        self.ros = ros
        self.dt_ns = int(round(params['timing.sample_time_s'] * 1e9))
        self.timeout_ns = int(params['plant.command_timeout_s'] * 1e9)
        # Sample k is stamped ahead of the clock by lead_s when first used (within safety.stamp_future_s):
        # its command is due a sample later, so a loaded machine's hiccup does not make it stale.
        self.stamp = ProbeStamps(ros, int(lead_s * 1e9))
        self.horizon = params['controller.model.delay_steps'] + params['controller.prediction_horizon']
        self.geometry = PlatformGeometry.from_params(params)
        self.depth = params['ship.rotation_centre_depth_m']
        self.imu_pub = ros.publisher(Imu, ri.IMU)
        self.forecast_pub = ros.publisher(Path, ri.FORECAST)
        self.legs_pub = ros.publisher(JointState, ri.LEG_STATE)
        self.commands = ros.record(JointState, ri.VALVE_COMMAND)
        self.references = ros.record(JointTrajectory, ri.LEG_REFERENCE)
        ros.matched([self.imu_pub, self.forecast_pub, self.legs_pub], ros.probe.subscriptions)
        self.legs = stabilizing_leg_lengths(self.geometry, 0.0, 0.0, self.depth)
        legs = JointState(name=list(ri.LEG_NAMES), position=self.legs.tolist())
        legs.header.stamp = ros.probe.get_clock().now().to_msg()
        self.legs_pub.publish(legs)
        self.mirror = StabilizerController.from_params(params, mode)
        self.mirror.reset(self.legs)
        self.mirrored: int | None = None            # stamp of the last command the mirror stepped for

    def ik(self, attitudes: np.ndarray) -> np.ndarray:
        """(m, 2) attitudes -> (m, 6) stroke-limited legs: the reference the controller should publish."""
        legs = stabilizing_leg_lengths(self.geometry, attitudes[:, 0], attitudes[:, 1], self.depth)
        return np.clip(legs, self.geometry.leg_min_m, self.geometry.leg_max_m)

    def forecast(self, k: int, attitudes: np.ndarray | None) -> None:
        """Publish the forecast of sample k: (H, 2) attitudes, or None for an empty (stale) Path."""
        path = Path()
        path.header.stamp = stamp_of(self.stamp(k))
        path.header.frame_id = ri.WORLD_FRAME
        for j, (roll, pitch) in enumerate(attitudes if attitudes is not None else [], start=1):
            pose = PoseStamped()
            pose.header.stamp = stamp_of(self.stamp(k) + j * self.dt_ns)
            pose.pose.orientation = ri.quaternion_msg_from_rpy(roll, pitch)
            path.poses.append(pose)
        self.forecast_pub.publish(path)

    def imu(self, k: int, attitude) -> tuple[JointState, JointTrajectory]:
        """Publish IMU sample k and spin until its command and reference (stamped k) are in."""
        stamp = self.stamp(k)
        self.imu_pub.publish(imu_msg(stamp, *attitude))
        self.ros.spin_until(lambda: by_stamp(self.commands, stamp) is not None
                            and by_stamp(self.references, stamp) is not None, 10.0, f'the command of sample {k}')
        return by_stamp(self.commands, stamp), by_stamp(self.references, stamp)

    def check(self, command: JointState, reference: JointTrajectory, measured, forecast) -> bool:
        """Whether step k ran on the forecast; either way its reference and command are checked.

        On the forecast the reference is the IK of the forecast; as traditional
        MPC it is the IK of the IMU sample over the whole horizon. The command
        must equal the mirror's, stepped on the same inputs (so a fallback
        carries the MPC state on, and a forecast step after it too) after holding
        over the sample periods since its last command, as the node does.
        """
        fc = None if forecast is None else np.array([wire(*a) for a in forecast])
        points = np.array([pt.positions for pt in reference.points])
        assert points.shape == (self.horizon, 6)
        traditional = np.repeat(self.ik(wire(*measured)[None]), self.horizon, 0)
        used = fc is not None and np.allclose(points, self.ik(fc), rtol=0, atol=1e-12)
        np.testing.assert_allclose(points, self.ik(fc) if used else traditional, rtol=0, atol=1e-12)
        stamp = ri.stamp_ns(command.header.stamp)
        if self.mirrored is not None:
            held = held_periods(stamp - self.mirrored, self.dt_ns)
            if valves_closed(held, self.dt_ns, self.timeout_ns):       # as the node does
                self.mirror.reset(self.legs)
            else:
                for _ in range(held):
                    self.mirror.hold(self.legs)
        self.mirrored = stamp
        out = self.mirror.step(self.legs, wire(*measured), fc if used else None)
        assert out.used_forecast == used
        np.testing.assert_allclose(command.effort, out.valve, rtol=0, atol=1e-9)
        return used


def varying_forecast(k: int, horizon: int) -> np.ndarray:
    """A forecast that differs from the IMU sample at every step, so a fallback is visible."""
    t = (k + 1 + np.arange(horizon)) * 0.01
    return np.column_stack([0.02 * np.sin(t), 0.01 * np.cos(2 * t)]) + 0.005


def mpmpc_controller_probe(ros: Harness, params, stale_s: float, lead_s: float = 0.02,
                           values: dict | None = None) -> ControllerProbe:
    """An MPMPC ControllerNode that counts the predictor silent after ``stale_s`` (and parameters ``values``),
    and its probe, stamping samples ``lead_s`` ahead of the clock."""
    values = {'predictor.stale_timeout_s': stale_s, 'controller.mode': 'mpmpc', **(values or {})}
    ros.add(ControllerNode(context=ros.context, parameter_overrides=overrides(values)))
    return ControllerProbe(ros, dict(params, **values), lead_s=lead_s)


def test_controller_falls_back_to_traditional_mpc_on_a_stale_or_missing_forecast(ros, params):
    stale_s = 0.3
    c = mpmpc_controller_probe(ros, params, stale_s)
    measured = (0.01, -0.004)
    k = 0
    used: list[bool] = []

    def step(forecast, send_forecast=True):
        nonlocal k
        if send_forecast:
            c.forecast(k, forecast)
        command, reference = c.imu(k, measured)     # the command for the very IMU sample
        used.append(c.check(command, reference, measured, forecast))
        k += 1
        return used[-1]

    # Before the first forecast the predictor counts as silent, so sample 0 may run either way.
    for _ in range(10):
        step(varying_forecast(k, c.horizon))
    assert all(used[1:])                              # MPMPC on the forecast
    ros.wait_status('stabilizer_controller', level=OK, contains='forecast')

    t0 = time.monotonic()                             # a stale forecast (empty Path): traditional MPC for k
    assert not step(None)
    ros.wait_status('stabilizer_controller', since=t0, level=WARN, contains='no usable forecast: traditional')
    assert step(varying_forecast(k, c.horizon))       # and back to the forecast at once

    ros.spin_for(2 * stale_s)                         # the predictor falls silent: no forecast for k comes
    t1 = time.monotonic()
    assert not step(None, send_forecast=False)
    ros.wait_status('stabilizer_controller', since=t1, level=WARN, contains='forecast missing: traditional')
    assert not step(None, send_forecast=False)

    for _ in range(3):                                # the predictor is back: MPMPC again
        step(varying_forecast(k, c.horizon))
    assert used[-1]
    ros.wait_status('stabilizer_controller', level=OK, values={'fallback_steps': str(used.count(False)),
                                                                'steps': str(len(used))})


def test_controller_does_not_wait_past_the_deadline_for_a_late_forecast(ros, params):
    """Real time: samples whose forecasts are later than controller.forecast_wait_s run as
    traditional MPC, in order, one command each; the late forecasts change nothing."""
    c = mpmpc_controller_probe(ros, params, stale_s=5.0)        # never silent here: only late
    measured = (0.01, -0.004)
    used = []
    for k in range(5):          # before the first forecast the predictor counts as silent: 0 may run either way
        c.forecast(k, varying_forecast(k, c.horizon))
        used.append(c.check(*c.imu(k, measured), measured, varying_forecast(k, c.horizon)))
    assert all(used[1:])
    for k in (5, 6, 7):                                # a predictor stall: no forecasts for these
        c.imu_pub.publish(imu_msg(c.stamp(k), *measured))
    ros.spin_until(lambda: by_stamp(c.commands, c.stamp(7)) is not None
                   and by_stamp(c.references, c.stamp(7)) is not None, 10.0, 'the command of sample 7')
    stamps = [ri.stamp_ns(m.header.stamp) for _, m in c.commands]
    assert stamps[-3:] == [c.stamp(k) for k in (5, 6, 7)]
    for k in (5, 6, 7):                                # each as traditional MPC, the loops stepped in order
        command = by_stamp(c.commands, c.stamp(k))
        assert not c.check(command, by_stamp(c.references, c.stamp(k)), measured, None)
    for k in (5, 6, 7):                                # the late forecasts change nothing
        c.forecast(k, varying_forecast(k, c.horizon))
    c.forecast(8, varying_forecast(8, c.horizon))
    assert c.check(*c.imu(8, measured), measured, varying_forecast(8, c.horizon))    # MPMPC again
    stamps = [ri.stamp_ns(m.header.stamp) for _, m in c.commands]
    assert stamps == sorted(set(stamps)) and len(stamps) == 9     # one command per sample
    ros.wait_status('stabilizer_controller', level=OK, values={
        'steps': '9', 'late_forecasts': '3', 'fallback_steps': str(3 + (not used[0]))})


def test_controller_answers_a_forecast_without_waiting_for_its_late_imu_sample(ros, params):
    """Real time, MPMPC: the forecast of sample k answers it even while IMU sample k is held back
    (a reliable stream waiting for a repair); the late sample then changes nothing."""
    c = mpmpc_controller_probe(ros, params, stale_s=5.0)
    measured = (0.01, -0.004)

    def sample(k: int, send_imu: bool = True) -> bool:
        """IMU sample k (unless late) then its forecast, as the predictor answers; True if on the forecast."""
        stamp = c.stamp(k)
        if send_imu:
            c.imu_pub.publish(imu_msg(stamp, *measured))
        c.forecast(k, varying_forecast(k, c.horizon))
        ros.spin_until(lambda: by_stamp(c.commands, stamp) is not None
                       and by_stamp(c.references, stamp) is not None, 10.0, f'the command of sample {k}')
        return c.check(by_stamp(c.commands, stamp), by_stamp(c.references, stamp), measured,
                       varying_forecast(k, c.horizon))
    used = [sample(k) for k in range(5)]         # before the first forecast the predictor counts as silent
    assert all(used[1:])
    assert sample(5, send_imu=False)             # IMU sample 5 held back: answered on its forecast
    c.imu_pub.publish(imu_msg(c.stamp(5), *measured))          # then it comes: no second command
    assert sample(6)
    assert sum(ri.stamp_ns(m.header.stamp) == c.stamp(5) for _, m in c.commands) == 1
    status = kv(ros.wait_status('stabilizer_controller', values={'steps': '7'}))
    assert int(status['imu_late_steps']) >= 1                   # sample 5 (in one process events may reorder)


def test_controller_answers_held_back_samples_in_order_when_an_older_one_needs_its_imu(ros, params):
    """Real time: IMU samples 3-5 held back, forecast 3 empty, 4 and 5 usable: 4 is not answered before
    3, which needs its IMU sample; when they come, 3, 4 and 5 are answered once each, in order."""
    # Samples 3-5 are held back for 0.2 s and must still be in time when they come: stamped 0.5 s ahead.
    c = mpmpc_controller_probe(ros, params, stale_s=5.0, lead_s=0.5, values={'safety.stamp_future_s': 1.0})
    measured = (0.01, -0.004)
    for k in range(3):
        c.imu_pub.publish(imu_msg(c.stamp(k), *measured))
        c.forecast(k, varying_forecast(k, c.horizon))
        ros.spin_until(lambda: by_stamp(c.commands, c.stamp(k)) is not None, 10.0, f'the command of {k}')
    c.forecast(3, None)
    c.forecast(4, varying_forecast(4, c.horizon))
    c.forecast(5, varying_forecast(5, c.horizon))
    ros.spin_for(0.2)
    assert by_stamp(c.commands, c.stamp(3)) is None and by_stamp(c.commands, c.stamp(4)) is None
    for k in (3, 4, 5):
        c.imu_pub.publish(imu_msg(c.stamp(k), *measured))
    ros.spin_until(lambda: by_stamp(c.commands, c.stamp(5)) is not None, 10.0, 'the command of 5')
    ros.spin_for(0.1)
    stamps = [ri.stamp_ns(m.header.stamp) for _, m in c.commands]
    assert stamps == [c.stamp(k) for k in range(6)]
    points = [np.array([pt.positions for pt in by_stamp(c.references, c.stamp(k)).points]) for k in (3, 4)]
    np.testing.assert_allclose(points[0], np.repeat(c.ik(wire(*measured)[None]), c.horizon, 0), atol=1e-12)
    np.testing.assert_allclose(points[1], c.ik(np.array([wire(*a) for a in varying_forecast(4, c.horizon)])),
                               atol=1e-12)


def test_controller_drops_malformed_messages_and_unstampable_imu_samples(ros, params):
    stale_s = 0.3
    c = mpmpc_controller_probe(ros, params, stale_s)
    measured = (0.01, -0.004)
    for k in range(5):
        c.forecast(k, varying_forecast(k, c.horizon))
        c.check(*c.imu(k, measured), measured, varying_forecast(k, c.horizon))

    # Bytes that are no Path on /forecast: dropped and counted, no step; a stream of them is a silent predictor.
    t0 = time.monotonic()
    c.forecast_pub.publish(b'\x00\x01\x00\x00' + bytes(10))
    ros.wait_status('stabilizer_controller', since=t0, level=WARN, contains='malformed forecast')
    ros.spin_for(stale_s + 0.05)
    command, reference = c.imu(5, measured)
    assert not c.check(command, reference, measured, None)          # traditional MPC for sample 5

    # An IMU stamp before 1970 cannot stamp a command: dropped and counted, nothing published for it.
    n_commands = len(c.commands)
    bad = imu_msg(0, *measured)
    bad.header.stamp.sec = -5
    c.imu_pub.publish(bad)
    ros.wait_status('stabilizer_controller', values={'bad_forecasts': '1', 'bad_stamps': '1', 'steps': '6'})
    assert len(c.commands) == n_commands

    # Bytes that are no Imu or JointState: dropped and counted, the controller carries on.
    for pub in (c.imu_pub, c.legs_pub):
        pub.publish(b'\x00\x01\x00\x00' + bytes(6))
    ros.wait_status('stabilizer_controller', level=WARN, contains='malformed message',
                    values={'bad_messages': '2', 'steps': '6'})
    c.forecast(6, varying_forecast(6, c.horizon))
    assert c.check(*c.imu(6, measured), measured, varying_forecast(6, c.horizon))


def test_controller_keeps_the_leg_reference_in_the_stroke_for_an_extreme_forecast(ros, params):
    p = dict(params, **{'controller.mode': 'mpmpc', 'predictor.stale_timeout_s': 5.0})
    ros.add(ControllerNode(context=ros.context, parameter_overrides=overrides(
        {'controller.mode': 'mpmpc', 'predictor.stale_timeout_s': 5.0})))
    c = ControllerProbe(ros, p)
    lo, hi, limit = p['platform.leg_min_m'], p['platform.leg_max_m'], p['controller.valve_limit']
    extreme = math.radians(20.0)          # inside safety.attitude_limit_deg, far beyond the stroke
    ramp = np.linspace(0.0, 1.0, c.horizon)[:, None]
    cases = [(np.hstack([extreme * ramp, -extreme * ramp]), (extreme, 0.0)),
             (np.hstack([-extreme * ramp, extreme * ramp]), (-extreme, extreme)),
             (None, (extreme, -extreme)), (None, (0.0, extreme))]
    # The IK of these attitudes leaves the stroke, so the bound is really exercised.
    raw = stabilizing_leg_lengths(c.geometry, extreme * ramp[:, 0], -extreme * ramp[:, 0], c.depth)
    assert raw.max() > hi or raw.min() < lo
    for k, (forecast, measured) in enumerate(cases * 3):
        c.forecast(k, forecast)
        command, reference = c.imu(k, measured)
        c.check(command, reference, measured, forecast)
        points = np.array([pt.positions for pt in reference.points])
        assert points.min() >= lo and points.max() <= hi, (k, points.min(), points.max())
        assert np.isclose(points, lo, rtol=0, atol=1e-12).any() or np.isclose(points, hi, rtol=0, atol=1e-12).any()
        assert np.all(np.abs(command.effort) <= limit + 1e-12)


# --- plant -------------------------------------------------------------------------------------

def ship_pose(stamp_ns: int, roll: float = 0.0, pitch: float = 0.0) -> PoseStamped:
    msg = PoseStamped()
    msg.header.stamp = stamp_of(stamp_ns)
    msg.header.frame_id = ri.WORLD_FRAME
    msg.pose.orientation = ri.quaternion_msg_from_rpy(roll, pitch)
    return msg


def plant_under_test(ros: Harness, values: dict | None = None, attitude=(0.0, 0.0)):
    """A PlantNode (parameters ``values``) started on a first ship pose: publishers of ship poses and
    commands to it, and the record of its leg states."""
    ros.add(PlantNode(context=ros.context, parameter_overrides=overrides(values or {})))
    pose_pub = ros.publisher(PoseStamped, ri.SHIP_TRUE_POSE)
    command_pub = ros.publisher(JointState, ri.VALVE_COMMAND)
    legs = ros.record(JointState, ri.LEG_STATE)
    ros.matched([pose_pub, command_pub], ros.probe.subscriptions)
    # Stamped on the plant's clock: the sim clock starts at 0, the system clock is now.
    lockstep = (values or {}).get('use_sim_time', False)
    pose_pub.publish(ship_pose(0 if lockstep else ros.probe.get_clock().now().nanoseconds, *attitude))
    ros.spin_until(lambda: legs, 10.0, 'the first leg state')
    return pose_pub, command_pub, legs


def test_plant_holds_the_legs_when_commands_go_silent(ros, params):
    timeout_s = 0.3
    _, command_pub, legs = plant_under_test(ros, {'plant.command_timeout_s': timeout_s})
    home = np.array(legs[-1][1].position)

    def command(u):
        def send():
            msg = JointState(name=list(ri.LEG_NAMES), effort=list(u))
            msg.header.stamp = ros.probe.get_clock().now().to_msg()
            command_pub.publish(msg)
        return send

    u = np.array([0.5, -0.5, 0.3, -0.3, 0.2, -0.2])
    ros.spin_for(0.1, each=command(u))                  # commands flow: the legs move; the start-up WARN
    flowing = time.monotonic()                          # (no key file: not authenticated) is cleared
    ros.spin_for(0.5, each=command(u))
    moving = np.array([m.velocity for _, m in legs])
    peak = np.abs(moving).max(axis=0)
    assert np.all(peak > 0) and np.all(np.sign(moving[-1]) == np.sign(u))
    moved = np.abs(np.array(legs[-1][1].position) - home)
    assert ros.status('hdu_plant', since=flowing, level=WARN) is None

    silent_from = time.monotonic()                     # silence: zero input, the legs hold
    ros.wait_status('hdu_plant', since=silent_from, level=WARN, contains='held')
    ros.spin_for(1.0)
    late = [m for t, m in legs if t > time.monotonic() - 0.3]
    assert len(late) > 5
    velocity = np.array([m.velocity for m in late])
    assert np.all(np.abs(velocity) < 0.02 * peak), (velocity, peak)
    drift = np.abs(np.array(late[-1].position) - np.array(late[0].position))
    assert np.all(drift < 0.03 * moved)          # closed valves: the loaded cylinders creep by leakage only
    holds = int(kv(ros.status('hdu_plant'))['hold_steps'])
    assert holds > 0

    back = time.monotonic()                            # commands again: the plant says so and follows them
    ros.wait_status('hdu_plant', since=back, level=OK, contains='flowing', each=command(u))


def test_plant_reports_every_command_latency_and_counts_missed_deadlines(ros, params):
    """Real time: each report lists (stamp, latency) of the commands since the last; one that comes after
    the tick due to apply it (plant.tick_lead_s before the next sample) is a missed deadline, even if it
    is less than a sample old."""
    _, command_pub, _ = plant_under_test(ros)
    dt_ns = int(round(params['timing.sample_time_s'] * 1e9))
    lead_ns = int(round(params['plant.tick_lead_s'] * 1e9))
    now = ros.probe.get_clock().now().nanoseconds
    # Just past its tick; five samples late, between two stamped ahead (on time even if this machine
    # stalls for 50 ms).
    sent = [now - dt_ns + lead_ns // 2, now + 5 * dt_ns, now - 5 * dt_ns, now + 6 * dt_ns]
    for stamp in sent:
        msg = JointState(name=list(ri.LEG_NAMES), effort=[0.0] * 6)
        msg.header.stamp = stamp_of(stamp)
        command_pub.publish(msg)

    def reported() -> dict[int, int]:
        pairs = [p.split(':') for _, st in ros.diagnostics if st.name == '/hdu_plant'
                 for p in kv(st).get('command_latencies_ns', '').split()]
        return {int(stamp): int(latency) for stamp, latency in pairs}
    ros.spin_until(lambda: len(reported()) == 4, 10.0, 'the commands on /diagnostics')
    latency = reported()
    assert sorted(latency) == sorted(sent)             # each listed once
    assert latency[sent[2]] > 5 * dt_ns
    assert latency[sent[2]] - latency[sent[1]] >= 10 * dt_ns   # it came after the second: 10 samples older
    ros.wait_status('hdu_plant', values={'deadline_misses': '2', 'command_latencies_ns': ''})


def test_ship_samples_and_plant_ticks_keep_their_phases_in_the_sample_period(ros, params):
    """Real time: the ship samples on the system clock's whole periods and the plant advances
    plant.tick_lead_s before each sample, not at the random phases of their start times."""
    dt_ns = int(round(params['timing.sample_time_s'] * 1e9))
    lead_ns = 3_000_000
    imu, legs = ros.record(Imu, ri.IMU), ros.record(JointState, ri.LEG_STATE)
    ros.add(PlantNode(context=ros.context, parameter_overrides=overrides({'plant.tick_lead_s': lead_ns / 1e9})))
    ros.add(ShipSimNode(context=ros.context))
    ros.spin_until(lambda: len(imu) > 50 and len(legs) > 50, 20.0, 'samples and leg states')

    def lateness_ms(records, phase_ns: int) -> np.ndarray:
        stamps = np.array([ri.stamp_ns(m.header.stamp) for _, m in records], dtype=np.int64)
        return ((stamps - phase_ns) % dt_ns) / 1e6
    # Timers wake late by a fraction of a millisecond here; an unlocked phase would be anywhere in the 10 ms.
    assert np.median(lateness_ms(imu, 0)) < 1.0
    assert np.median(lateness_ms(legs[1:], dt_ns - lead_ns)) < 1.0    # the first comes with the first ship pose


def test_plant_counts_late_ticks_and_drops_commands_for_samples_it_has_passed(ros, params):
    """Real time: the tick before sample k+1 is due to apply command k; one that has only an older
    command counts in late_ticks. A command that comes after its tick is stale: dropped and counted,
    never applied a sample late (CommandGate)."""
    _, command_pub, _ = plant_under_test(ros)
    dt_ns = int(round(params['timing.sample_time_s'] * 1e9))

    def commands(stamp):
        # Every 2 ms (a flood would starve the plant's ticks), a command stamped stamp(now).
        sent = [0]

        def send():
            now = ros.probe.get_clock().now().nanoseconds
            if now - sent[0] >= 2_000_000:
                msg = JointState(name=list(ri.LEG_NAMES), effort=[0.0] * 6)
                msg.header.stamp = stamp_of(stamp(now))
                command_pub.publish(msg)
                sent[0] = now
        return send

    def counts(send) -> np.ndarray:
        """late_ticks, dropped_commands_stale, hold_steps of the next report."""
        values = kv(ros.wait_status('hdu_plant', since=time.monotonic(), timeout_s=5.0, each=send))
        return np.array([int(values[k]) for k in ('late_ticks', 'dropped_commands_stale', 'hold_steps')])

    def over_a_report(stamp) -> np.ndarray:
        """How each count grows from one report to the next (100 ticks) with these commands."""
        send = commands(stamp)
        ros.spin_for(0.5, each=send)
        before = counts(send)
        ros.spin_for(0.5, each=send)
        return counts(send) - before
    late, _, holds = over_a_report(lambda now: now)                 # fresh: every tick has its sample's
    assert late <= 2 and holds <= 2                                 # a stall of this machine may make one late
    # Stamped at every second sample: the ticks before the odd samples have only the even one.
    late, stale, holds = over_a_report(lambda now: now // (2 * dt_ns) * (2 * dt_ns))
    assert late >= 35 and stale > 0 and holds <= 2
    # Each a sample and a half old: after its tick, so none is applied; the legs hold.
    late, stale, holds = over_a_report(lambda now: now - 3 * dt_ns // 2)
    assert late == 0 and stale >= 150 and holds >= 95


def test_plant_guards_commands_beyond_its_limits(ros, params):
    """Lockstep plant (command of sample k moves it to k+1): the legs follow a mirror plant of the same
    parameters fed the same commands, wild ones among them, which the plant's guard bounds and counts;
    malformed messages on the way are dropped and counted."""
    attitude = (0.02, -0.01)
    clock_pub = ros.probe.create_publisher(Clock, ri.CLOCK, ri.CLOCK_QOS)      # as the launcher's monitor
    pose_pub, command_pub, legs = plant_under_test(ros, {'use_sim_time': True}, attitude)
    dt_ns = int(round(params['timing.sample_time_s'] * 1e9))
    limit = params['plant.guard.valve_limit']
    geometry = PlatformGeometry.from_params(params)
    legs0 = stabilizing_leg_lengths(geometry, *wire(*attitude), params['ship.rotation_centre_depth_m'])
    np.testing.assert_allclose(by_stamp(legs, 0).position, legs0, rtol=0, atol=1e-12)
    mirror = make_plant(params, wire(*attitude))
    rng = np.random.default_rng(3)
    steps = params['controller.model.delay_steps'] + 15
    for k in range(steps):
        clock_pub.publish(Clock(clock=stamp_of(k * dt_ns)))
        if k == 5:             # bytes that are no JointState or PoseStamped: dropped and counted
            for pub in (command_pub, pose_pub):
                pub.publish(b'\x00\x01\x00\x00' + bytes(6))
        u = rng.uniform(-100 * limit, 100 * limit, 6) if k % 3 else rng.uniform(-limit, limit, 6)
        msg = JointState(name=list(ri.LEG_NAMES), effort=u.tolist())
        msg.header.stamp = stamp_of(k * dt_ns)
        command_pub.publish(msg)
        if k:                  # the step to k+1 needs the ship pose of k too, whichever comes first
            pose_pub.publish(ship_pose(k * dt_ns, *attitude))
        ros.spin_until(lambda: by_stamp(legs, (k + 1) * dt_ns) is not None, 10.0, f'the leg state {k + 1}')
        expected = mirror.step(u, wire(*attitude))
        np.testing.assert_allclose(by_stamp(legs, (k + 1) * dt_ns).position, expected, rtol=0, atol=1e-12)
    counts = mirror.guard.counts
    assert counts.clipped == steps - len(range(0, steps, 3)) and counts.rate_limited > 0
    ros.wait_status('hdu_plant', values={'clipped_commands': str(counts.clipped), 'steps': str(steps),
                                         'rate_limited_commands': str(counts.rate_limited), 'bad_messages': '2'})


def test_plant_stands_the_platform_on_its_slew_limited_base(ros, params):
    """Lockstep plant, valves shut: the ship pose jumps 10 degrees in roll. The base slews at
    safety.ship_rate_limit_deg_s, the legs follow a mirror plant on that base, and the published
    platform pose is the one on the slewed base, not on the jump."""
    clock_pub = ros.probe.create_publisher(Clock, ri.CLOCK, ri.CLOCK_QOS)
    platform = ros.record(PoseStamped, ri.PLATFORM_POSE)
    pose_pub, command_pub, legs = plant_under_test(ros, {'use_sim_time': True})
    dt_ns = int(round(params['timing.sample_time_s'] * 1e9))
    step = math.radians(params['safety.ship_rate_limit_deg_s']) * params['timing.sample_time_s']
    jump = math.radians(10.0)
    mirror = make_plant(params, (0.0, 0.0))
    geometry, depth = PlatformGeometry.from_params(params), params['ship.rotation_centre_depth_m']
    base = 0.0
    for k in range(1, 12):
        clock_pub.publish(Clock(clock=stamp_of(k * dt_ns)))
        msg = JointState(name=list(ri.LEG_NAMES), effort=[0.0] * 6)
        msg.header.stamp = stamp_of((k - 1) * dt_ns)
        command_pub.publish(msg)
        pose_pub.publish(ship_pose(k * dt_ns, jump, 0.0))
        ros.spin_until(lambda: by_stamp(platform, k * dt_ns) is not None, 10.0, f'the platform pose {k}')
        expected = mirror.step(np.zeros(6), (base, 0.0))        # the step k-1 -> k stands on base k-1
        base = min(base + step, jump)
        np.testing.assert_allclose(by_stamp(legs, k * dt_ns).position, expected, rtol=0, atol=1e-12)
        q = by_stamp(platform, k * dt_ns).pose.orientation
        roll = math.atan2(2 * (q.w * q.x + q.y * q.z), 1 - 2 * (q.x**2 + q.y**2))
        on = {a: residual_motion(geometry, expected, a, 0.0, depth)[3] for a in (base, jump)}
        assert roll == pytest.approx(on[base], abs=1e-9) and abs(roll - on[jump]) > math.radians(5.0), k
    ros.wait_status('hdu_plant', values={'slewed_ship_poses': '11'})


@pytest.fixture
def key_file(tmp_path) -> str:
    """A command key file as mpmpc-launch writes one (mode 0600)."""
    path = str(tmp_path / 'command.key')
    write_key_file(path)
    return path


def test_plant_moves_only_for_commands_signed_by_the_accepted_controller(ros, params, key_file):
    """Real time, with a key: unsigned, wrongly signed, tampered, misnamed and replayed commands (names
    and stamps valid otherwise) move no leg and are counted by reason; signed ones move the legs. The
    second publisher on the command topic is flagged."""
    _, command_pub, legs = plant_under_test(ros, {KEY_PARAMETER: key_file})
    foreign_pub = ros.publisher(JointState, ri.VALVE_COMMAND)
    ros.matched([foreign_pub])
    signer = CommandSigner(load_command_key({KEY_PARAMETER: key_file}))
    writer = JointStateWriter(ri.LEG_NAMES, ('effort',), TAG_BYTES)
    misnamed = JointStateWriter([f'leg_{i}' for i in range(6, 0, -1)], ('effort',), TAG_BYTES)
    u = np.array([0.5, -0.5, 0.3, -0.3, 0.2, -0.2])
    recorded: list[bytes] = []

    def now() -> int:
        return ros.probe.get_clock().now().nanoseconds

    sent = dict.fromkeys(('bad_mac', 'wrong_names', 'genuine'), 0)

    def every_2_ms(make, reason):
        last = [0]

        def send():
            if now() - last[0] >= 2_000_000:
                last[0] = now()
                foreign_pub.publish(make(last[0]))
                sent[reason] += 1
        return send

    def unsigned(stamp):
        msg = JointState(name=list(ri.LEG_NAMES), effort=u.tolist())
        msg.header.stamp = stamp_of(stamp)
        return msg

    def genuine(stamp):
        recorded.append(writer.encode(stamp, u, signer))
        return recorded[-1]

    def tampered(stamp):             # a genuine tag on other efforts
        data = bytearray(writer.encode(stamp, u, signer))
        data[-48:] = np.full(6, 1e9).tobytes()
        return bytes(data)
    foreign = {'bad_mac': [unsigned, lambda t: writer.encode(t, u, lambda *_: b'0' * TAG_BYTES), tampered],
               'wrong_names': [lambda t: misnamed.encode(t, u, signer)]}

    def velocities(since: float) -> np.ndarray:
        return np.array([m.velocity for t, m in legs if t > since])
    start = time.monotonic()
    for reason, makers in foreign.items():
        for make in makers:
            ros.spin_for(0.3, each=every_2_ms(make, reason))
    still = np.abs(velocities(start)).max()
    flow = time.monotonic()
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
    assert status['dropped_commands_foreign_epoch'] == '0' and status['command_auth'] == 'on'
    assert status['extra_command_publishers'] == '1'
    assert any(s.name == '/hdu_plant' and s.level == WARN and 'bad mac' in s.message for _, s in ros.diagnostics)
    assert any(s.name == '/hdu_plant' and s.level == WARN and '2 publishers' in s.message for _, s in ros.diagnostics)


# --- the graph ---------------------------------------------------------------------------------

def test_a_restarted_controller_rejoins_the_running_graph(ros, params):
    """Real time, all four nodes in one executor: the controller is destroyed and a new one added."""
    nodes = {cls.__name__: ros.add(cls(context=ros.context))
             for cls in (ShipSimNode, PredictorNode, ControllerNode, PlantNode)}
    imu = ros.record(Imu, ri.IMU)
    forecasts = ros.record(Path, ri.FORECAST)
    commands = ros.record(JointState, ri.VALVE_COMMAND)
    legs = ros.record(JointState, ri.LEG_STATE)

    def count_after(records, t):
        return sum(1 for arrival, _ in records if arrival > t)

    ros.spin_until(lambda: len(commands) >= 100, 30.0, 'commands of the running graph')
    # A loaded machine falls back to traditional MPC now and then: give the OK report time to come.
    ros.wait_status('stabilizer_controller', level=OK, contains='forecast', timeout_s=30.0)

    ros.remove(nodes['ControllerNode'])
    down = time.monotonic()
    ros.wait_status('hdu_plant', since=down, level=WARN, contains='held')
    ros.spin_for(0.5)
    n_commands = count_after(commands, down + 0.1)
    assert n_commands == 0
    for records in (imu, forecasts, legs):             # the others carried on
        assert count_after(records, down) > 20

    ros.add(ControllerNode(context=ros.context))
    up = time.monotonic()
    ros.spin_until(lambda: count_after(commands, up) >= 100, 30.0, 'commands of the new controller')
    newest = max(ri.stamp_ns(m.header.stamp) for _, m in imu)          # commands for the present samples
    assert max(ri.stamp_ns(m.header.stamp) for _, m in commands) > newest - 0.5e9
    ros.wait_status('hdu_plant', since=up, level=OK, contains='flowing')
    ros.wait_status('stabilizer_controller', since=up, level=OK, contains='forecast', timeout_s=30.0)


def test_a_restarted_controller_with_the_same_key_takes_over_after_the_hand_over_time(ros, params, key_file):
    """Real time, all four nodes in one executor, commands signed: the controller is destroyed and a new
    one (a new epoch, the same key) started; the plant takes it once the old one has been silent for
    plant.command_timeout_s, and the legs follow it."""
    keyed = overrides({KEY_PARAMETER: key_file})
    nodes = {cls.__name__: ros.add(cls(context=ros.context, **({'parameter_overrides': keyed} if keyed_node else {})))
             for cls, keyed_node in ((ShipSimNode, False), (PredictorNode, False), (ControllerNode, True),
                                     (PlantNode, True))}
    commands = ros.record(JointState, ri.VALVE_COMMAND)
    legs = ros.record(JointState, ri.LEG_STATE)
    truth = ros.record(PoseStamped, ri.SHIP_TRUE_POSE)
    geometry, depth = PlatformGeometry.from_params(params), params['ship.rotation_centre_depth_m']

    def tracking_error_mm(since: float) -> float:
        """Largest |leg - stabilising leg length of the latest true ship pose| after ``since`` [mm]."""
        events = sorted([(t, 'legs', m) for t, m in legs if t > since] + [(t, 'truth', m) for t, m in truth])
        worst, attitude = 0.0, None
        for _, kind, msg in events:
            if kind == 'truth':
                attitude = ri.rpy_from_quaternion_msg(msg.pose.orientation)[:2]
            elif attitude is not None:
                target = stabilizing_leg_lengths(geometry, *attitude, depth)
                worst = max(worst, float(np.abs(np.array(msg.position) - target).max()) * 1e3)
        return worst

    ros.spin_until(lambda: len(commands) >= 200, 30.0, 'commands of the running graph')
    before = tracking_error_mm(time.monotonic() - 1.0)
    first_epoch = commands[-1][1].header.frame_id[:16]
    ros.remove(nodes['ControllerNode'])
    down = time.monotonic()
    ros.wait_status('hdu_plant', since=down, level=WARN, contains='held')
    ros.add(ControllerNode(context=ros.context, parameter_overrides=keyed))
    up = time.monotonic()
    ros.spin_until(lambda: sum(t > up for t, _ in commands) >= 200, 30.0, 'commands of the new controller')
    assert commands[-1][1].header.frame_id[:16] != first_epoch
    status = kv(ros.wait_status('hdu_plant', since=time.monotonic(), level=OK, contains='flowing',
                                values={'command_handovers': '1'}))
    assert status['dropped_commands_foreign_epoch'] == '0' and status['dropped_commands_bad_mac'] == '0'
    holds = int(status['hold_steps'])
    ros.spin_for(1.0)
    after = tracking_error_mm(time.monotonic() - 1.0)
    assert int(kv(ros.status('hdu_plant'))['hold_steps']) == holds       # no hold since: its commands are used
    assert after < 2.0 * max(before, 1.5), (before, after)      # ~1.5 mm both here; 3.4 mm over the 50 ms hold
    ros.wait_status('stabilizer_controller', since=up, level=OK, contains='forecast')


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
            raise AssertionError(f'{exe} {arg} did not exit')
        assert proc.returncode == 2, (exe, arg, proc.returncode, err)
        assert f"'{name}'" in err, err
        assert 'Traceback' not in out + err


# --- input checks ------------------------------------------------------------------------------

def test_controller_drops_and_counts_bad_inputs_and_steps_once_per_sample(ros, params):
    """Real time: future-stamped, duplicate, re-sent, NaN and implausible IMU samples and forecasts are
    dropped and counted by reason; every valid sample gets exactly one command, the same as the mirror's."""
    c = mpmpc_controller_probe(ros, params, stale_s=5.0)
    measured = (0.01, -0.004)
    for k in range(3):
        c.forecast(k, varying_forecast(k, c.horizon))
        c.check(*c.imu(k, measured), measured, varying_forecast(k, c.horizon))
    later = c.stamp(2) + 3 * 10**9                         # 3 s ahead: once stopped all commands for 3 s
    c.imu_pub.publish(imu_msg(later, *measured))
    path = Path()
    path.header.stamp, path.header.frame_id = stamp_of(later), ri.WORLD_FRAME
    c.forecast_pub.publish(path)
    bad = [imu_msg(c.stamp(2), *measured),                 # a duplicate of an answered sample
           imu_msg(0, orientation=Quaternion(x=1e9, y=1e9, z=1e9, w=1e9)),
           imu_msg(0, orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=0.0)),
           imu_msg(0, math.radians(30.0), 0.0), imu_msg(0, orientation=Quaternion(x=math.nan, w=1.0))]
    foreign = imu_msg(0, *measured)
    foreign.header.frame_id = 'camera'
    c.imu_pub.publish(bad[0])
    for k in range(3, 10):
        forecast = None if k == 5 else varying_forecast(k, c.horizon)
        # Finite-invalid, NaN and foreign copies of sample 4, before its forecast (which answers it at once).
        for msg in (bad[1:] + [foreign]) if k == 4 else []:
            msg.header.stamp = stamp_of(c.stamp(k))
            c.imu_pub.publish(msg)
        if k == 5:                                           # a forecast of 16 poses at 1e9: no forecast
            c.forecast_pub.publish(path_at(c.stamp(k), c.horizon, 1e9))
        else:
            c.forecast(k, forecast)
        command, reference = c.imu(k, measured)
        c.imu_pub.publish(imu_msg(c.stamp(k), *measured))      # re-sent: dropped, no second step
        assert c.check(command, reference, measured, forecast) == (k != 5), k    # 5 as traditional MPC
        lo, hi = params['platform.leg_min_m'], params['platform.leg_max_m']
        assert all(lo <= pt <= hi for point in reference.points for pt in point.positions)
    ros.spin_for(0.2)
    stamps = [ri.stamp_ns(m.header.stamp) for _, m in c.commands]
    assert stamps == [c.stamp(k) for k in range(10)]          # one command per sample, none for the others
    status = kv(ros.wait_status('stabilizer_controller', values={'steps': '10', 'dropped_imu_future': '1'}))
    assert status['dropped_forecast_future'] == '1' and status['dropped_imu_frame'] == '1'
    assert int(status['dropped_imu_not_unit']) == 2 and status['dropped_imu_envelope'] == '1'
    assert status['dropped_imu_not_finite'] == '1'
    # The duplicate, each re-sent sample, and each sample that came after its forecast had answered it.
    assert 8 <= int(status['dropped_imu_not_newer']) <= 8 + int(status['imu_late_steps'])
    assert status['dropped_forecast_not_unit'] == '1'


def path_at(stamp_ns: int, n: int, value: float) -> Path:
    """A Path of ``n`` poses whose quaternion components are all ``value``."""
    path = Path()
    path.header.stamp, path.header.frame_id = stamp_of(stamp_ns), ri.WORLD_FRAME
    for j in range(1, n + 1):
        pose = PoseStamped()
        pose.header.stamp = stamp_of(stamp_ns + j * 10_000_000)
        pose.pose.orientation = Quaternion(x=value, y=value, z=value, w=value)
        path.poses.append(pose)
    return path


def test_past_stamped_imu_samples_do_not_restart_the_predictor(ros, params):
    p, imu_pub, forecasts = predictor_under_test(ros, params, 5.0)
    stamp = ProbeStamps(ros)
    samples = ship_samples(p, 60)
    for k in range(60):
        feed_predictor(ros, imu_pub, forecasts, stamp(k), imu_msg(stamp(k), *samples[k]))
        if k % 10 == 5:                                  # an old sample and one from 2 s ago: no answer
            for old in (stamp(k - 3), stamp(k) - 2 * 10**9):
                imu_pub.publish(imu_msg(old, *samples[k]))
    ros.wait_status('predictor', values={'restarts': '0', 'dropped_imu_not_newer': '6',
                                         'dropped_imu_past': '6', 'rejected_samples': '0'})
    assert len(forecasts) == 60


def test_fuzzed_inputs_crash_nothing_and_keep_the_legs_in_the_stroke(ros, params):
    """Real time, the four nodes in one executor: thousands of seeded random messages on every topic they
    subscribe (random values, stamps, frames, names) beside the graph's own; nothing raises, the graph keeps
    commanding and every leg stays inside the stroke (the hydraulic end stops deflect by 0.13 mm)."""
    for cls in (ShipSimNode, PredictorNode, ControllerNode, PlantNode):
        ros.add(cls(context=ros.context))
    commands, legs = ros.record(JointState, ri.VALVE_COMMAND), ros.record(JointState, ri.LEG_STATE)
    pubs = {topic: ros.publisher(kind, topic) for topic, kind in
            ((ri.IMU, Imu), (ri.FORECAST, Path), (ri.LEG_STATE, JointState), (ri.SHIP_TRUE_POSE, PoseStamped),
             (ri.VALVE_COMMAND, JointState))}
    ros.spin_until(lambda: len(commands) >= 50, 30.0, 'commands of the running graph')
    rng = np.random.default_rng(7)
    clock = ros.probe.get_clock()

    def number():
        kind = rng.integers(6)
        return [rng.normal() * 0.05, rng.normal(), 1e9 * rng.normal(), math.nan, math.inf * rng.choice([-1, 1]),
                0.0][kind]

    def stamp():
        now = clock.now().nanoseconds
        offset = [0, int(rng.normal() * 1e7), int(rng.uniform(-5, 5) * 1e9), -now + int(rng.integers(0, 10**9)),
                  10 * 10**9][rng.integers(5)]
        return stamp_of(min(max(now + offset, 0), 2**31 * 10**9 - 1))

    def quaternion():
        if rng.random() < 0.5:
            return ri.quaternion_msg_from_rpy(rng.normal() * 0.5, rng.normal() * 0.5)
        return Quaternion(x=number(), y=number(), z=number(), w=number())

    def frame(good: str) -> str:
        return [good, good, '', 'camera', ri.WORLD_FRAME, ri.SHIP_FRAME][rng.integers(6)]

    def fuzz() -> None:
        topic = list(pubs)[rng.integers(len(pubs))]
        if topic == ri.IMU:
            msg = Imu(orientation=quaternion())
            msg.header.frame_id = frame(ri.SHIP_FRAME)
        elif topic == ri.SHIP_TRUE_POSE:
            msg = PoseStamped()
            msg.header.frame_id = frame(ri.WORLD_FRAME)
            msg.pose.orientation = quaternion()
            msg.pose.position.z = number()
        elif topic == ri.FORECAST:
            msg = Path()
            msg.header.frame_id = frame(ri.WORLD_FRAME)
            for _ in range(int(rng.choice([0, 16, 16, int(rng.integers(1, 30))]))):
                pose = PoseStamped()
                pose.pose.orientation = quaternion()
                msg.poses.append(pose)
        elif topic == ri.VALVE_COMMAND:
            # Without a key file the plant takes any well-named command: only its guard stands between
            # these and the legs. Marked by their frame id, so the graph's own commands can be told apart.
            n = int(rng.choice([6, 6, int(rng.integers(0, 9))]))
            names = list(ri.LEG_NAMES[:n]) if rng.random() < 0.7 else [f'leg_{i}' for i in rng.permutation(n)]
            msg = JointState(name=names, effort=[number() for _ in range(n)])
            msg.header.frame_id = 'fuzz'
        else:
            n = int(rng.choice([6, 6, int(rng.integers(0, 9))]))
            names = list(ri.LEG_NAMES[:n]) if rng.random() < 0.7 else [f'leg_{i}' for i in rng.permutation(n)]
            msg = JointState(name=names, position=[0.905 + 0.1 * number() for _ in range(n)])
            msg.header.frame_id = frame('')
        msg.header.stamp = stamp()
        pubs[topic].publish(msg)

    sent, due = [0], [time.monotonic()]

    def burst():                                          # 1000 messages/s, 10 a sample: a flood, not a DoS
        if time.monotonic() >= due[0]:
            for _ in range(5):
                fuzz()
            sent[0] += 5
            due[0] += 0.005
    def own_commands() -> int:
        return sum(m.header.frame_id != 'fuzz' for _, m in commands)
    start, t0 = own_commands(), time.monotonic()
    ros.spin_until(lambda: sent[0] >= 3000, 120.0, 'the fuzzed messages', each=burst)
    ros.spin_for(0.5)
    samples = (time.monotonic() - t0) / params['timing.sample_time_s']
    assert own_commands() - start > 0.5 * samples, (own_commands() - start, samples)   # the graph kept commanding
    lo, hi = params['platform.leg_min_m'], params['platform.leg_max_m']
    positions = np.array([m.position for _, m in legs if len(m.position) == 6 and list(m.name) == list(ri.LEG_NAMES)
                          and m.header.frame_id == '' and np.isfinite(m.position).all()
                          and lo - 0.05 < min(m.position) and max(m.position) < hi + 0.05])
    assert len(positions) > 100
    ours = [m for _, m in legs if list(m.velocity)]          # the plant's own leg states carry velocities
    own = np.array([m.position for m in ours])
    assert own.min() >= lo - 1e-3 and own.max() <= hi + 1e-3, (own.min(), own.max())
    for node in ('stabilizer_controller', 'predictor', 'hdu_plant'):
        status = kv(ros.wait_status(node))
        assert sum(int(v) for k, v in status.items() if k.startswith('dropped_')) > 0, node
    plant = kv(ros.wait_status('hdu_plant'))
    assert int(plant['dropped_commands_wrong_names']) > 0 and int(plant['clipped_commands']) > 0
