"""The four nodes under a flood of seeded random messages on every topic they subscribe."""
from __future__ import annotations

import math
import time

import numpy as np
from geometry_msgs.msg import PoseStamped, Quaternion
from nav_msgs.msg import Path
from sensor_msgs.msg import Imu, JointState

from mpmpc_common.ros_interface import (
    FORECAST,
    IMU,
    LEG_NAMES,
    LEG_STATE,
    SHIP_FRAME,
    SHIP_TRUE_POSE,
    VALVE_COMMAND,
    WORLD_FRAME,
    quaternion_msg_from_rpy,
)
from mpmpc_controller.controller_node import ControllerNode
from mpmpc_plant.plant_node import PlantNode
from mpmpc_predictor.predictor_node import PredictorNode
from mpmpc_ship_sim.ship_sim_node import ShipSimNode
from ros_harness import kv, ros, stamp_of

__all__ = ['ros']            # the fixture, imported for pytest


def test_fuzzed_inputs_crash_nothing_and_keep_the_legs_in_the_stroke(ros, params):
    """Real time, the four nodes in one executor: thousands of seeded random messages on every topic they
    subscribe (random values, stamps, frames, names) beside the graph's own; nothing raises, the graph keeps
    commanding and every leg stays inside the stroke (the hydraulic end stops deflect by 0.13 mm)."""
    for cls in (ShipSimNode, PredictorNode, ControllerNode, PlantNode):
        ros.add(cls(context=ros.context))
    commands, legs = ros.record(JointState, VALVE_COMMAND), ros.record(JointState, LEG_STATE)
    pubs = {topic: ros.publisher(kind, topic) for topic, kind in
            ((IMU, Imu), (FORECAST, Path), (LEG_STATE, JointState), (SHIP_TRUE_POSE, PoseStamped),
             (VALVE_COMMAND, JointState))}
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
            return quaternion_msg_from_rpy(rng.normal() * 0.5, rng.normal() * 0.5)
        return Quaternion(x=number(), y=number(), z=number(), w=number())

    def frame(good: str) -> str:
        return [good, good, '', 'camera', WORLD_FRAME, SHIP_FRAME][rng.integers(6)]

    def fuzz() -> None:
        topic = list(pubs)[rng.integers(len(pubs))]
        if topic == IMU:
            msg = Imu(orientation=quaternion())
            msg.header.frame_id = frame(SHIP_FRAME)
        elif topic == SHIP_TRUE_POSE:
            msg = PoseStamped()
            msg.header.frame_id = frame(WORLD_FRAME)
            msg.pose.orientation = quaternion()
            msg.pose.position.z = number()
        elif topic == FORECAST:
            msg = Path()
            msg.header.frame_id = frame(WORLD_FRAME)
            for _ in range(int(rng.choice([0, 16, 16, int(rng.integers(1, 30))]))):
                pose = PoseStamped()
                pose.pose.orientation = quaternion()
                msg.poses.append(pose)
        elif topic == VALVE_COMMAND:
            # Without a key file the plant takes any well-named command: only its guard stands between
            # these and the legs. Marked by their frame id, so the graph's own commands can be told apart.
            n = int(rng.choice([6, 6, int(rng.integers(0, 9))]))
            names = list(LEG_NAMES[:n]) if rng.random() < 0.7 else [f'leg_{i}' for i in rng.permutation(n)]
            msg = JointState(name=names, effort=[number() for _ in range(n)])
            msg.header.frame_id = 'fuzz'
        else:
            n = int(rng.choice([6, 6, int(rng.integers(0, 9))]))
            names = list(LEG_NAMES[:n]) if rng.random() < 0.7 else [f'leg_{i}' for i in rng.permutation(n)]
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
    positions = np.array([m.position for _, m in legs if len(m.position) == 6 and list(m.name) == list(LEG_NAMES)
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
