"""The launcher's own node: start-up handshake, lockstep clock, and the run's record.

It subscribes to every graph topic and files each message under its sample
index, so a run of the graph yields the same ``RunLog`` the offline simulator
does (and the same metrics). In lockstep it owns ``/clock``: sample k+1 starts
only when every message of sample k has arrived here.
"""
from __future__ import annotations

import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Path
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, JointState
from trajectory_msgs.msg import JointTrajectory

from mpmpc_bringup.offline_sim import RunLog
from mpmpc_common import ros_interface as ri
from mpmpc_common.geometry import PlatformGeometry
from mpmpc_common.kinematics import stabilizing_leg_lengths

NODE_PUBLISHES = {'ship_sim': (ri.IMU, ri.SHIP_TRUE_POSE), 'predictor': (ri.FORECAST, ri.PREDICTOR_STATE),
                  'stabilizer_controller': (ri.VALVE_COMMAND, ri.LEG_REFERENCE),
                  'hdu_plant': (ri.LEG_STATE, ri.PLATFORM_POSE)}
# Parts of sample k that must be in before the clock moves on (forecast state only with a forecast).
_IMU, _TRUTH, _FORECAST, _STATE, _COMMAND, _REFERENCE, _LEGS_NEXT, _PLATFORM = (1 << i for i in range(8))
_COMPLETE = _IMU | _TRUTH | _FORECAST | _COMMAND | _REFERENCE | _LEGS_NEXT | _PLATFORM


class GraphMonitor(Node):
    """Records ``n_steps`` samples of a graph run; drives ``/clock`` in lockstep.

    Parameters
    ----------
    params : mapping
        The validated parameter set the graph runs with.
    mode : str
        Controller mode of this run (for the record).
    n_steps : int
        Samples to record.
    lockstep : bool
    extra_subscribers : int
        Subscribers besides the graph's own on every topic (a recorder).
    """

    def __init__(self, params, mode: str, n_steps: int, lockstep: bool, extra_subscribers: int = 0, **kwargs):
        super().__init__('graph_monitor', **kwargs)
        self.dt = params['timing.sample_time_s']
        self.dt_ns = int(round(self.dt * 1e9))
        self.n = n_steps
        self.lockstep = lockstep
        self.mode = mode
        self.params = params
        self.extra = extra_subscribers
        horizon = params['hdu.delay_steps'] + params['controller.prediction_horizon']
        n = n_steps
        self.truth, self.measured = np.full((n, 2), np.nan), np.full((n, 2), np.nan)
        self.filtered, self.orders = np.full((n, 2), np.nan), np.zeros((n, 2), dtype=int)
        self.forecast = np.full((n, horizon, 2), np.nan)
        self.legs, self.valve = np.full((n, 6), np.nan), np.full((n, 6), np.nan)
        self.platform = np.full((n, 7), np.nan)
        self.have = np.zeros(n + 1, dtype=np.int64)
        self.latency_ns: list[int] = []
        self.imu_stamps: list[int] = []
        self.index: dict[int, int] = {}            # real time: IMU stamp -> sample index
        self.matched: dict[str, dict[str, int]] = {}
        self.node_values: dict[str, dict[str, str]] = {}
        self.step = 0                               # lockstep: the sample in progress
        self.started = False
        self.start_wall = self.end_wall = 0.0
        self.clock_pub = self.create_publisher(Clock, ri.CLOCK, ri.CLOCK_QOS) if lockstep else None
        subscriptions = ((Imu, ri.IMU, self.on_imu), (PoseStamped, ri.SHIP_TRUE_POSE, self.on_truth),
                         (Path, ri.FORECAST, self.on_forecast), (DiagnosticArray, ri.PREDICTOR_STATE, self.on_state),
                         (JointState, ri.VALVE_COMMAND, self.on_command),
                         (JointTrajectory, ri.LEG_REFERENCE, self.on_reference),
                         (JointState, ri.LEG_STATE, self.on_legs), (PoseStamped, ri.PLATFORM_POSE, self.on_platform))
        for msg_type, topic, callback in subscriptions:
            self.create_subscription(msg_type, topic, callback, ri.DATA_QOS)
        self.create_subscription(DiagnosticArray, ri.DIAGNOSTICS, self.on_diagnostics, ri.DIAGNOSTICS_QOS)

    # -- start-up -------------------------------------------------------------
    def ready(self) -> bool:
        """True once every node reported all its publishers matched (and /clock is matched)."""
        for node, topics in NODE_PUBLISHES.items():
            matched = self.matched.get(node)
            if matched is None or any(matched.get(t, 0) < ri.SUBSCRIBERS[t] + self.extra for t in topics):
                return False
        # Each sim-time node's time source plus the ship's own /clock subscription.
        return self.clock_pub is None or self.clock_pub.get_subscription_count() >= len(NODE_PUBLISHES) + 1

    def start(self) -> None:
        self.started = True
        self.start_wall = time.perf_counter()
        if self.lockstep:
            self.publish_clock(0)

    @property
    def done(self) -> bool:
        if self.lockstep:
            return self.step >= self.n
        return len(self.imu_stamps) >= self.n

    def publish_clock(self, k: int) -> None:
        self.clock_pub.publish(Clock(clock=ri.time_from_step(k, self.dt)))

    # -- filing messages ------------------------------------------------------
    def sample(self, stamp) -> int | None:
        """Sample index of a stamp, or None when it is outside the run."""
        ns = ri.stamp_ns(stamp)
        k = ri.step_from_time(stamp, self.dt) if self.lockstep else self.index.get(ns)
        return k if k is not None and 0 <= k < self.n else None

    def complete(self, k: int) -> bool:
        need = _COMPLETE | (_STATE if np.isfinite(self.forecast[k, 0, 0]) else 0)
        return self.have[k] & need == need

    def mark(self, k: int, part: int) -> None:
        self.have[k] |= part
        if not self.lockstep or k != self.step:
            return
        while self.step < self.n and self.complete(self.step):
            self.step += 1
            if self.step >= self.n:
                self.end_wall = time.perf_counter()
            else:
                self.publish_clock(self.step)

    def on_imu(self, msg: Imu) -> None:
        if not self.started:
            return
        ns = ri.stamp_ns(msg.header.stamp)
        if not self.lockstep:
            if len(self.imu_stamps) >= self.n:
                return
            self.index[ns] = len(self.imu_stamps)
        k = self.sample(msg.header.stamp)
        if k is None:
            return
        self.imu_stamps.append(ns)
        self.measured[k] = ri.rpy_from_quaternion(msg.orientation)[:2]
        if not self.lockstep:
            self.end_wall = time.perf_counter()
        self.mark(k, _IMU)

    def on_truth(self, msg: PoseStamped) -> None:
        k = self.sample(msg.header.stamp)
        if k is not None:
            self.truth[k] = ri.rpy_from_quaternion(msg.pose.orientation)[:2]
            self.mark(k, _TRUTH)

    def on_forecast(self, msg: Path) -> None:
        k = self.sample(msg.header.stamp)
        if k is None:
            return
        if msg.poses:
            self.forecast[k] = [ri.rpy_from_quaternion(p.pose.orientation)[:2] for p in msg.poses]
        self.mark(k, _FORECAST)

    def on_state(self, msg: DiagnosticArray) -> None:
        k = self.sample(msg.header.stamp)
        if k is None:
            return
        values = {kv.key: kv.value for kv in msg.status[0].values}
        self.filtered[k] = float(values['filtered_roll']), float(values['filtered_pitch'])
        self.orders[k] = int(values['order_roll']), int(values['order_pitch'])
        self.mark(k, _STATE)

    def on_command(self, msg: JointState) -> None:
        k = self.sample(msg.header.stamp)
        if k is None:
            return
        if not self.lockstep:
            self.latency_ns.append(time.time_ns() - ri.stamp_ns(msg.header.stamp))
        self.valve[k] = msg.effort
        self.mark(k, _COMMAND)

    def on_reference(self, msg: JointTrajectory) -> None:
        k = self.sample(msg.header.stamp)
        if k is not None:
            self.mark(k, _REFERENCE)

    def on_legs(self, msg: JointState) -> None:
        if self.lockstep:
            k = ri.step_from_time(msg.header.stamp, self.dt)
            if 0 <= k < self.n:
                self.legs[k] = msg.position
            if 1 <= k <= self.n:
                self.mark(k - 1, _LEGS_NEXT)
        elif self.imu_stamps and len(self.imu_stamps) <= self.n:
            # Real time: the newest leg state stands for the latest IMU sample.
            self.legs[len(self.imu_stamps) - 1] = msg.position

    def on_platform(self, msg: PoseStamped) -> None:
        k = self.sample(msg.header.stamp) if self.lockstep else len(self.imu_stamps) - 1
        if k is None or not 0 <= k < self.n:
            return
        p, q = msg.pose.position, msg.pose.orientation
        self.platform[k] = (p.x, p.y, p.z, q.x, q.y, q.z, q.w)
        self.mark(k, _PLATFORM)

    def on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            node = status.name.rsplit('/', 1)[-1]
            values = {kv.key: kv.value for kv in status.values}
            self.node_values[node] = values
            self.matched[node] = {key[len('matched '):]: int(v) for key, v in values.items()
                                  if key.startswith('matched ')}

    # -- results --------------------------------------------------------------
    def run_log(self) -> RunLog:
        """The record as the offline simulator's ``RunLog`` (samples not received stay NaN)."""
        geometry = PlatformGeometry.from_params(self.params)
        reference = stabilizing_leg_lengths(geometry, self.truth[:, 0], self.truth[:, 1],
                                            self.params['ship.rotation_centre_depth_m'])
        return RunLog(self.mode, np.arange(self.n) * self.dt, self.truth, self.measured, self.filtered,
                      self.forecast, self.orders, self.legs, reference, self.valve,
                      (self.mode == 'mpmpc') & np.isfinite(self.forecast[:, 0, 0]), {},
                      self.end_wall - self.start_wall)

    def graph_scores(self, executor: str, processes: int) -> dict:
        """The ``graph`` section of the launcher's JSON."""
        stamps = np.array(self.imu_stamps, dtype=np.int64)
        span = (stamps[-1] - stamps[0]) / 1e9 if stamps.size > 1 else 0.0
        rate = (stamps.size - 1) / span if span > 0 else 0.0
        lat = np.array(self.latency_ns, dtype=float) / 1e6
        missing = int(np.sum(~np.isfinite(self.valve[:, 0])))
        return {'rate_hz': rate if not self.lockstep else 1.0 / self.dt,
                'deadline_misses': int(np.sum(lat > self.dt * 1e3)) + missing if not self.lockstep else 0,
                'latency_ms': {'p50': float(np.percentile(lat, 50)) if lat.size else None,
                               'p99': float(np.percentile(lat, 99)) if lat.size else None,
                               'max': float(lat.max()) if lat.size else None},
                'missing_commands': missing, 'executor': executor, 'processes': processes,
                'clock': 'lockstep' if self.lockstep else 'realtime'}
