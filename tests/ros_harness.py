"""A ROS 2 test harness: the node(s) under test in one Context with a probe node, and message builders.

The probe plays the rest of the graph: it publishes the nodes' inputs and records their outputs on
the topics and QoS of ``mpmpc_common.ros_interface``. Every wait spins until a condition holds or a
generous deadline passes.
"""
from __future__ import annotations

import gc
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
from rclpy.serialization import serialize_message
from sensor_msgs.msg import Imu, JointState
from trajectory_msgs.msg import JointTrajectory

from mpmpc_common.command_auth import KEY_PARAMETER, MessageSigner, load_command_key, signed_frame, write_key_file
from mpmpc_common.geometry import PlatformGeometry
from mpmpc_common.input_checks import held_periods, valves_closed
from mpmpc_common.kinematics import stabilizing_leg_lengths
from mpmpc_common.node_runtime import freeze_startup_heap, make_executor
from mpmpc_common.parameters import ar_lag_spacing, forecast_horizon
from mpmpc_common.ros_interface import (
    DATA_QOS,
    DIAGNOSTICS,
    DIAGNOSTICS_QOS,
    FORECAST,
    IMU,
    LEG_NAMES,
    LEG_REFERENCE,
    LEG_STATE,
    SHIP_FRAME,
    SHIP_TRUE_POSE,
    VALVE_COMMAND,
    WORLD_FRAME,
    quaternion_msg_from_rpy,
    rpy_from_quaternion_msg,
    stamp_ns,
)
from mpmpc_controller.controller_node import ControllerNode
from mpmpc_controller.stabilizer import StabilizerController
from mpmpc_plant.plant_node import PlantNode
from mpmpc_predictor.predictor_node import PredictorNode
from mpmpc_ship_sim.imu import ImuSensor
from mpmpc_ship_sim.ship_motion import ShipMotion, ship_rngs
from mpmpc_ship_sim.ship_samples import ShipSamples

WARN, OK = DiagnosticStatus.WARN, DiagnosticStatus.OK


class Harness:
    """One Context, one executor (the nodes' own), and a probe node standing for the rest of the graph."""

    def __init__(self, context: Context):
        self.context = context
        self.executor = make_executor(context)
        self.nodes: list[Node] = []
        self.probe = self.add(Node('probe', context=context))
        self.diagnostics: list[tuple[float, DiagnosticStatus]] = []
        self.record(DiagnosticArray, DIAGNOSTICS, qos=DIAGNOSTICS_QOS,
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
        return self.probe.create_publisher(msg_type, topic, DATA_QOS)

    def record(self, msg_type, topic: str, qos=DATA_QOS, into: list | None = None, unpack=None) -> list:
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
    msg.header.frame_id = SHIP_FRAME
    msg.orientation = orientation if orientation is not None else quaternion_msg_from_rpy(roll, pitch)
    return msg


def wire(roll: float, pitch: float) -> np.ndarray:
    """The attitude a node reads back from the quaternion it is sent."""
    return np.array(rpy_from_quaternion_msg(quaternion_msg_from_rpy(roll, pitch))[:2])


def path_attitudes(path: Path) -> np.ndarray:
    return np.array([rpy_from_quaternion_msg(pose.pose.orientation)[:2] for pose in path.poses]).reshape(-1, 2)


def ship_samples(params, n: int) -> np.ndarray:
    """(n, 2) measured roll/pitch of the simulated sea [rad], as the ship node would send them."""
    ship_rng, imu_rng = ship_rngs(params['sea.seed'])
    ship = ShipSamples(ShipMotion.from_params(params, ship_rng), params['timing.sample_time_s'])
    imu = ImuSensor.from_params(params, imu_rng)
    return np.array([imu.measure(*ship.attitude(k), k) for k in range(n)])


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


def by_stamp(records: list, stamp: int):
    for _, msg in records:
        if stamp_ns(msg.header.stamp) == stamp:
            return msg
    return None


def ship_pose(stamp_ns: int, roll: float = 0.0, pitch: float = 0.0) -> PoseStamped:
    msg = PoseStamped()
    msg.header.stamp = stamp_of(stamp_ns)
    msg.header.frame_id = WORLD_FRAME
    msg.pose.orientation = quaternion_msg_from_rpy(roll, pitch)
    return msg


# --- the nodes under test, each with its probe -----------------------------------------------------

def predictor_under_test(ros: Harness, params, values: dict):
    """A PredictorNode (the paper's AR chain, whose answer to a rejected sample is no forecast): the node,
    its parameters, an IMU publisher, the record of its forecasts and ``feed`` (a sample, sent when the
    clock reaches its stamp as the ship sends it, then its answer; ``answered=False``: none awaited).

    The node takes the stamps for sample times: ones less than half a sample apart are one sample, and
    spaced further, a gap (see ``ProbeStamps``' ``spacing_ns``)."""
    values = {'predictor.method': 'ar', **values}
    node = ros.add(PredictorNode(context=ros.context, parameter_overrides=overrides(values)))
    imu_pub, forecasts = ros.publisher(Imu, IMU), ros.record(Path, FORECAST)
    ros.matched([imu_pub], ros.probe.subscriptions)
    clock = ros.probe.get_clock()

    def feed(stamp_ns: int, msg: Imu, answered: bool = True) -> Path | None:
        ros.spin_until(lambda: clock.now().nanoseconds >= stamp_ns, 10.0, f'the time of {stamp_ns}')
        imu_pub.publish(msg)
        if not answered:
            return None
        ros.spin_until(lambda: by_stamp(forecasts, stamp_ns) is not None, 10.0, f'the forecast of {stamp_ns}')
        return by_stamp(forecasts, stamp_ns)
    return node, dict(params, **values), imu_pub, forecasts, feed


class ControllerProbe:
    """Drives an MPMPC ControllerNode (real time, parameters ``values``) with legs, IMU samples and forecasts,
    stamped ``lead_s`` ahead of the clock; mirrors it with a StabilizerController held over the same gaps."""

    def __init__(self, ros: Harness, params, stale_s: float, lead_s: float = 0.02, values: dict | None = None):
        values = {'predictor.stale_timeout_s': stale_s, 'controller.mode': 'mpmpc', **(values or {})}
        ros.add(ControllerNode(context=ros.context, parameter_overrides=overrides(values)))
        self.ros, params = ros, dict(params, **values)
        self.dt_ns, self.timeout_ns = int(round(params['timing.sample_time_s'] * 1e9)), int(
            params['plant.command_timeout_s'] * 1e9)
        self.stamp = ProbeStamps(ros, int(lead_s * 1e9))
        self.horizon = forecast_horizon(params)
        self.imu_pub, self.forecast_pub = ros.publisher(Imu, IMU), ros.publisher(Path, FORECAST)
        self.legs_pub = ros.publisher(JointState, LEG_STATE)
        self.commands = ros.record(JointState, VALVE_COMMAND)
        self.references = ros.record(JointTrajectory, LEG_REFERENCE)
        ros.matched([self.imu_pub, self.forecast_pub, self.legs_pub], ros.probe.subscriptions)
        self.geometry, self.depth = PlatformGeometry.from_params(params), params['ship.rotation_centre_depth_m']
        self.legs = stabilizing_leg_lengths(self.geometry, 0.0, 0.0, self.depth)
        legs = JointState(name=list(LEG_NAMES), position=self.legs.tolist())
        legs.header.stamp = ros.probe.get_clock().now().to_msg()
        self.legs_pub.publish(legs)
        self.mirror = StabilizerController.from_params(params, 'mpmpc')
        self.mirror.reset(self.legs)
        self.mirrored: int | None = None            # stamp of the last command the mirror stepped for

    def forecast(self, k: int, attitudes: np.ndarray | None) -> None:
        """Publish the forecast of sample k: (H, 2) attitudes, or None for an empty (stale) Path."""
        path = Path()
        path.header.stamp, path.header.frame_id = stamp_of(self.stamp(k)), WORLD_FRAME
        for j, (roll, pitch) in enumerate(attitudes if attitudes is not None else [], start=1):
            pose = PoseStamped()
            pose.header.stamp = stamp_of(self.stamp(k) + j * self.dt_ns)
            pose.pose.orientation = quaternion_msg_from_rpy(roll, pitch)
            path.poses.append(pose)
        self.forecast_pub.publish(path)

    def answer(self, k: int) -> tuple[JointState, JointTrajectory]:
        stamp = self.stamp(k)
        self.ros.spin_until(lambda: by_stamp(self.commands, stamp) is not None
                            and by_stamp(self.references, stamp) is not None, 10.0, f'the command of sample {k}')
        return by_stamp(self.commands, stamp), by_stamp(self.references, stamp)

    def step(self, k: int, measured, forecast: np.ndarray | None, send_forecast: bool = True) -> bool:
        """Forecast (unless not sent) and IMU sample k, then :meth:`check` its command."""
        if send_forecast:
            self.forecast(k, forecast)
        self.imu_pub.publish(imu_msg(self.stamp(k), *measured))
        return self.check(k, measured, forecast if send_forecast else None)

    def check(self, k: int, measured, forecast: np.ndarray | None) -> bool:
        """Whether the command of sample k ran on ``forecast`` (the one sent); either way its reference and
        command are checked. On the forecast the reference is the IK of the forecast, as traditional MPC the
        IK of the IMU sample over the whole horizon; the command must equal the mirror's, stepped on the same
        inputs after holding over the sample periods since its last command, as the node does."""
        command, reference = self.answer(k)
        fc = None if forecast is None else np.array([wire(*a) for a in forecast])
        points = np.array([pt.positions for pt in reference.points])
        traditional = np.repeat(self.ik(wire(*measured)[None]), self.horizon, 0)
        used = fc is not None and np.allclose(points, self.ik(fc), rtol=0, atol=1e-12)
        np.testing.assert_allclose(points, self.ik(fc) if used else traditional, rtol=0, atol=1e-12)
        if self.mirrored is not None:
            held = held_periods(self.stamp(k) - self.mirrored, self.dt_ns)
            if valves_closed(held, self.dt_ns, self.timeout_ns):
                self.mirror.reset(self.legs)
            for _ in range(0 if valves_closed(held, self.dt_ns, self.timeout_ns) else held):
                self.mirror.hold(self.legs)
        self.mirrored = self.stamp(k)
        out = self.mirror.step(self.legs, wire(*measured), fc if used else None)
        assert out.used_forecast == used
        np.testing.assert_allclose(command.effort, out.valve, rtol=0, atol=1e-9)
        return used

    def ik(self, attitudes: np.ndarray) -> np.ndarray:
        """(m, 2) attitudes -> (m, 6) stroke-limited legs: the reference the controller should publish."""
        legs = stabilizing_leg_lengths(self.geometry, attitudes[:, 0], attitudes[:, 1], self.depth)
        return np.clip(legs, self.geometry.leg_min_m, self.geometry.leg_max_m)


def varying_forecast(k: int, horizon: int) -> np.ndarray:
    """A forecast that differs from the IMU sample at every step, so a fallback is visible."""
    t = (k + 1 + np.arange(horizon)) * 0.01
    return np.column_stack([0.02 * np.sin(t), 0.01 * np.cos(2 * t)]) + 0.005


def signed_message(msg, topic: str, key_file: str) -> bytes:
    """``msg`` serialized and signed as the chain's own publisher of ``topic`` signs it (its frame id kept)."""
    msg.header.frame_id = signed_frame(msg.header.frame_id)
    return MessageSigner(load_command_key({KEY_PARAMETER: key_file}), topic)(serialize_message(msg))


def plant_under_test(ros: Harness, values: dict | None = None, attitude=(0.0, 0.0)):
    """A PlantNode started on a first ship pose: publishers of ship poses and commands, its leg states."""
    ros.add(PlantNode(context=ros.context, parameter_overrides=overrides(values or {})))
    pose_pub, command_pub = ros.publisher(PoseStamped, SHIP_TRUE_POSE), ros.publisher(JointState, VALVE_COMMAND)
    legs = ros.record(JointState, LEG_STATE)
    ros.matched([pose_pub, command_pub], ros.probe.subscriptions)
    lockstep = (values or {}).get('use_sim_time', False)      # the sim clock starts at 0, the system clock is now
    pose = ship_pose(0 if lockstep else ros.probe.get_clock().now().nanoseconds, *attitude)
    key_file = (values or {}).get(KEY_PARAMETER)
    pose_pub.publish(signed_message(pose, SHIP_TRUE_POSE, key_file) if key_file else pose)
    ros.spin_until(lambda: legs, 10.0, 'the first leg state')
    return pose_pub, command_pub, legs


@pytest.fixture
def key_file(tmp_path) -> str:
    """A command key file as mpmpc-launch writes one (mode 0600)."""
    path = str(tmp_path / 'command.key')
    write_key_file(path)
    return path
