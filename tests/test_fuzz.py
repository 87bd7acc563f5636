"""The four nodes under a flood of seeded random messages on every topic they subscribe.

Two floods, each beside the graph's own messages in real time. In the first, every message has a
defect (a stamp out of its window or older than the last used, a wrong frame, names or count, a value
not finite, not unit or out of its range): the checks drop them all, so the graph runs on as if they
were not there. In the second, the messages are forged but well formed (the right frame, a stamp in
time, values in range) beside a graph that runs with a key: none carries the run's MAC, so every
receiver drops each as ``unauthenticated`` and the graph runs as if they were not there.
"""
from __future__ import annotations

import math
import struct
import time
from typing import NamedTuple

import numpy as np
from geometry_msgs.msg import PoseStamped, Quaternion
from nav_msgs.msg import Path
from rclpy.serialization import serialize_message
from sensor_msgs.msg import Imu, JointState

from mpmpc_common.command_auth import ACCEPTED, KEY_PARAMETER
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
from ros_harness import key_file, kv, overrides, ros

__all__ = ['key_file', 'ros']            # the fixtures, imported for pytest

TOPICS = ((IMU, Imu), (FORECAST, Path), (LEG_STATE, JointState), (SHIP_TRUE_POSE, PoseStamped),
          (VALVE_COMMAND, JointState))
FRAMES = {IMU: SHIP_FRAME, FORECAST: WORLD_FRAME, LEG_STATE: '', SHIP_TRUE_POSE: WORLD_FRAME}
STAMP_DEFECTS = ('future', 'past', 'frame', 'not_newer')
VALUE_DEFECTS = {IMU: ('not_finite', 'not_unit', 'envelope'), SHIP_TRUE_POSE: ('not_finite', 'not_unit', 'envelope'),
                 LEG_STATE: ('names', 'not_finite', 'stroke'), FORECAST: (), VALVE_COMMAND: ('names', 'malformed')}
FUZZ_FRAME = 'fuzz'          # the frame id of fuzzed valve commands: the graph's own are told apart by it


class Fuzzer:
    """Seeded messages for every input topic of the graph, defective or plausible."""

    def __init__(self, seed: int, params: dict):
        self.rng = np.random.default_rng(seed)
        self.leg_min, self.leg_max = params['platform.leg_min_m'], params['platform.leg_max_m']
        self.margin = params['safety.leg_margin_m']
        self.limit = params['plant.guard.valve_limit']
        self.attitude_limit = math.radians(params['safety.attitude_limit_deg'])
        self.future_s, self.past_s = params['safety.stamp_future_s'], params['safety.stamp_past_s']
        self.poses = params['controller.model.delay_steps'] + params['controller.prediction_horizon']

    def garbage(self) -> float:
        return [self.rng.normal(), 1e9 * self.rng.normal(), math.nan, math.inf * self.rng.choice([-1, 1]),
                0.0][self.rng.integers(5)]

    def orientation(self, defect: str | None) -> Quaternion:
        rng = self.rng
        if defect == 'envelope':
            angle = rng.uniform(1.2, 3.0) * self.attitude_limit * rng.choice([-1, 1])
            return quaternion_msg_from_rpy(*rng.permutation([angle, rng.normal() * 0.05]))
        q = quaternion_msg_from_rpy(rng.normal() * 0.05, rng.normal() * 0.05)
        if defect == 'not_finite':
            setattr(q, 'xyzw'[rng.integers(4)], float(rng.choice([math.nan, math.inf, -math.inf])))
        elif defect == 'not_unit':
            scale = rng.choice([0.0, rng.uniform(1.1, 10.0), 1e9])
            q.x, q.y, q.z, q.w = q.x * scale, q.y * scale, q.z * scale, q.w * scale
        return q

    def stamp_offset_s(self, defect: str | None) -> float:
        """From the sender's clock to a stamp in time for the receiver (plausible), or out of its window, or
        older than the last used [s]."""
        rng = self.rng
        return {None: float(np.clip(rng.normal() * 0.01, -0.04, 0.04)),
                'future': rng.uniform(2.0, 100.0) * self.future_s,
                'past': -rng.uniform(2.0, 100.0) * self.past_s,
                'not_newer': -rng.uniform(0.3, 0.8) * self.past_s}.get(defect, 0.0)

    def message(self, topic: str, defective: bool) -> tuple[bytearray, float]:
        """A serialized message for ``topic``, with one defect drawn from those its receivers check or
        plausible, and the offset of its stamp from the clock when it is sent [s] (see :func:`send`)."""
        rng = self.rng
        defects = (STAMP_DEFECTS if topic != VALVE_COMMAND else ()) + VALUE_DEFECTS[topic]
        defect = str(rng.choice(defects)) if defective else None
        # A stamp older than the last used is dropped only if the graph is not further behind than it:
        # it carries a value defect too.
        value_defect = defect if defect in VALUE_DEFECTS[topic] else None
        if defect == 'not_newer' and VALUE_DEFECTS[topic]:
            value_defect = str(rng.choice(VALUE_DEFECTS[topic]))
        if topic == IMU:
            msg = Imu(orientation=self.orientation(value_defect))
            msg.angular_velocity.x = self.garbage()           # not used by the graph
        elif topic == SHIP_TRUE_POSE:
            msg = PoseStamped()
            msg.pose.orientation = self.orientation(None if value_defect == 'not_finite' else value_defect)
            msg.pose.position.z = math.nan if value_defect == 'not_finite' else rng.normal()
        elif topic == FORECAST:
            msg = Path()
            # Plausible: a forecast, or poses that are none (no forecast for its stamp: traditional MPC).
            count = self.poses if defect is not None or rng.random() < 0.5 else int(rng.integers(0, 30))
            for _ in range(count):
                pose = PoseStamped()
                pose.pose.orientation = self.orientation(None)
                msg.poses.append(pose)
        elif topic == LEG_STATE:
            names, lengths = list(LEG_NAMES), list(rng.uniform(self.leg_min, self.leg_max, 6))
            if value_defect == 'names':
                names = [names, list(rng.permutation(names)), [f'leg_{i}' for i in range(6)],
                         names[:int(rng.integers(0, 6))]][rng.integers(4)]
                lengths = lengths[:len(names)] if rng.random() < 0.5 else lengths
            elif value_defect == 'not_finite':
                lengths[rng.integers(6)] = float(rng.choice([math.nan, math.inf, -math.inf]))
            elif value_defect == 'stroke':
                lengths[rng.integers(6)] = float(rng.choice([self.leg_min - self.margin - rng.uniform(0.001, 1.0),
                                                             self.leg_max + self.margin + rng.uniform(0.001, 1.0)]))
            msg = JointState(name=names, position=lengths)
        else:
            # Never signed: without a key file the plant takes the well-named ones, and only its guard
            # stands between them and the legs.
            names, efforts = list(LEG_NAMES), list(rng.uniform(-3.0, 3.0, 6) * self.limit)
            if value_defect == 'names':
                names = [list(rng.permutation(names)), [f'leg_{i}' for i in range(6)], names[:5]][rng.integers(3)]
            elif value_defect == 'malformed':
                efforts = ([efforts[:int(rng.integers(0, 6))], efforts + [0.0]][rng.integers(2)]
                           if rng.random() < 0.5 else efforts[:5] + [float(rng.choice([math.nan, math.inf]))])
            msg = JointState(name=names, effort=efforts)
        good_frame = FRAMES.get(topic, FUZZ_FRAME)
        msg.header.frame_id = (str(rng.choice([f for f in ('', 'camera', WORLD_FRAME, SHIP_FRAME) if f != good_frame]))
                               if defect == 'frame' else good_frame)
        return bytearray(serialize_message(msg)), self.stamp_offset_s(defect if defect in STAMP_DEFECTS else None)


def send(publisher, message: tuple[bytearray, float], now_ns: int) -> None:
    """Publish a serialized message stamped at ``now_ns`` plus its offset (every message here begins with a
    std_msgs/Header, whose stamp follows the 4-byte CDR encapsulation)."""
    data, offset_s = message
    stamp = min(max(now_ns + int(offset_s * 1e9), 0), 2**31 * 10**9 - 1)
    struct.pack_into('<iI', data, 4, *divmod(stamp, 10**9))
    publisher.publish(bytes(data))


class Graph(NamedTuple):
    """The four nodes running in the harness, and what it records of their outputs."""

    ship: ShipSimNode
    predictor: PredictorNode
    controller: ControllerNode
    plant: PlantNode
    commands: list
    legs: list

    def answered(self) -> tuple[int, int, int, int, int]:
        """(samples the ship has published, forecasts the predictor made, samples the controller answered
        (stepped or let go stale, when the executor was late), of them stepped, of those without a forecast)."""
        values = self.controller.steps.values()
        return (self.ship.published, self.predictor.forecasts, values['steps'] + values['stale_samples'],
                values['steps'], values['fallback_steps'])

    def drops(self) -> dict[str, tuple[int, ...]]:
        """Per input topic, the messages of it each of its receivers has dropped."""
        def total(counts: dict, topic: str) -> int:
            return sum(n for key, n in counts.items() if key.startswith(f'dropped_{topic}_'))
        controller, predictor = self.controller.inputs.dropped.counts, self.predictor.inputs.dropped.counts
        plant = self.plant.core.dropped.counts
        gate = self.plant.core.gate.counts
        return {IMU: (total(controller, 'imu'), total(predictor, 'imu')),
                FORECAST: (total(controller, 'forecast'),), LEG_STATE: (total(controller, 'leg_state'),),
                SHIP_TRUE_POSE: (total(plant, 'ship_pose'),),
                VALVE_COMMAND: (gate['wrong_names'] + self.plant.core.malformed_commands,)}


def start_graph(ros, key_file: str | None = None) -> Graph:
    """The four nodes in the harness's executor, commanding (with ``key_file``: signed commands only)."""
    keyed = {'parameter_overrides': overrides({KEY_PARAMETER: key_file})} if key_file else {}
    nodes = [cls(context=ros.context, **keyed)
             for cls in (ShipSimNode, PredictorNode, ControllerNode, PlantNode)]
    for node in nodes:
        ros.add(node)
    commands, legs = ros.record(JointState, VALVE_COMMAND), ros.record(JointState, LEG_STATE)
    ros.spin_until(lambda: len(commands) >= 50, 30.0, 'commands of the running graph')
    return Graph(*nodes, commands, legs)


def make_flood(ros, fuzzer: Fuzzer, defective: bool, count: int) -> list:
    """``count`` (topic, publisher, serialized message) spread at random over the input topics.

    Made before they are sent: made during the flood, they would cost the executor more than the graph
    does, and the test would measure itself.
    """
    pubs = [(topic, ros.publisher(kind, topic)) for topic, kind in TOPICS]
    return [(*pubs[i], fuzzer.message(pubs[i][0], defective)) for i in fuzzer.rng.integers(len(pubs), size=count)]


def flood(ros, messages: list) -> None:
    """Send ``messages`` (:func:`make_flood`) at 1000 a second, 10 a sample."""
    clock = ros.probe.get_clock()
    sent, due = [0], [time.monotonic()]

    def burst():
        if time.monotonic() >= due[0]:
            for _, publisher, message in messages[sent[0]:sent[0] + 5]:
                send(publisher, message, clock.now().nanoseconds)
            sent[0] += 5
            due[0] += 0.005
    ros.spin_until(lambda: sent[0] >= len(messages), 120.0, 'the fuzzed messages', each=burst)


def on_forecasts(ros, controller, steps: int = 50) -> None:
    """Spin until the controller has made ``steps`` more steps on the forecast (the predictor has warmed up)."""
    def count() -> int:
        values = controller.steps.values()
        return values['steps'] - values['fallback_steps']
    start = count()
    ros.spin_until(lambda: count() >= start + steps, 30.0, 'steps on the forecast')


def check_answered(before: tuple, after: tuple) -> None:
    """Between two :meth:`Graph.answered`: a forecast and an answer for every sample the ship published, no
    more (no foreign sample taken), most of them stepped, most steps on the forecast."""
    samples, forecasts, answers, steps, fallbacks = (b - a for a, b in zip(before, after))
    assert 0.95 * samples - 5 <= forecasts <= samples + 2, (samples, forecasts)
    assert 0.95 * samples - 5 <= answers <= samples + 2, (samples, answers)
    assert steps >= 0.5 * samples and fallbacks <= 0.5 * steps, (samples, steps, fallbacks)


def test_defective_inputs_are_all_dropped_and_the_graph_runs_on(ros, params):
    """Real time, the four nodes in one executor: 3000 messages each with a defect its receivers check.
    Every one is dropped and counted by its reason; the predictor forecasts each sample of the ship and
    the controller answers each (steps it, or lets it go stale when the executor is late), mostly on the
    forecast: a loaded machine delays some forecasts past their wait, a poisoned predictor made none. The
    legs never reach an end stop (the default sea keeps them well inside the stroke)."""
    graph = start_graph(ros)
    messages = make_flood(ros, Fuzzer(7, params), defective=True, count=3000)
    on_forecasts(ros, graph.controller)
    before, dropped_before = graph.answered(), graph.drops()
    flood(ros, messages)
    ros.spin_for(0.2)
    check_answered(before, graph.answered())
    sent = {topic: sum(t == topic for t, _, _ in messages) for topic in dropped_before}
    for topic, counts in graph.drops().items():     # each receiver dropped each (but a few a loaded DDS lost)
        assert all(n - n0 >= 0.9 * sent[topic] for n, n0 in zip(counts, dropped_before[topic])), (topic, sent[topic])
    own = np.array([m.position for _, m in graph.legs if list(m.velocity)])    # the plant's carry velocities
    assert params['platform.leg_min_m'] < own.min() and own.max() < params['platform.leg_max_m']
    expected = {'stabilizer_controller': [f'dropped_{topic}_{reason}' for topic, reasons in
                                          (('imu', STAMP_DEFECTS + VALUE_DEFECTS[IMU]),
                                           ('forecast', STAMP_DEFECTS),
                                           ('leg_state', STAMP_DEFECTS + VALUE_DEFECTS[LEG_STATE]))
                                          for reason in reasons],
                'predictor': [f'dropped_imu_{reason}' for reason in STAMP_DEFECTS + VALUE_DEFECTS[IMU]],
                'hdu_plant': [f'dropped_ship_pose_{reason}' for reason in
                              STAMP_DEFECTS + VALUE_DEFECTS[SHIP_TRUE_POSE]]
                + ['dropped_commands_wrong_names', 'dropped_commands_malformed']}
    for node, keys in expected.items():
        status = kv(ros.wait_status(node, since=time.monotonic()))
        missing = [key for key in keys if int(status.get(key, 0)) == 0]
        assert not missing, (node, missing)


def test_plausible_foreign_inputs_keep_the_legs_in_the_stroke(ros, params, key_file):
    """Real time, the four nodes in one executor, every chain message signed: 3000 forged but well-formed
    foreign messages (the right frames, stamps in time, values in range, unsigned valve commands up to
    three times the valve limit). Nothing raises, no foreign message is taken (each receiver counts every
    one it got as ``unauthenticated``, the plant the commands as ``bad_mac``), the legs stay inside the
    stroke, and the graph answers every sample, mostly on the forecast.
    """
    graph = start_graph(ros, key_file)
    messages = make_flood(ros, Fuzzer(11, params), defective=False, count=3000)
    gates = {IMU: (graph.controller.gate, graph.predictor.gate), FORECAST: (graph.controller.gate,),
             LEG_STATE: (graph.controller.gate,), SHIP_TRUE_POSE: (graph.plant.gate,)}
    names = {IMU: 'imu', FORECAST: 'forecast', LEG_STATE: 'leg_state', SHIP_TRUE_POSE: 'ship_pose'}
    on_forecasts(ros, graph.controller)
    flood(ros, messages)
    on_forecasts(ros, graph.controller)                   # the foreign samples in the predictor's window age
    before = graph.answered()
    ros.spin_for(1.0)
    check_answered(before, graph.answered())
    lo, hi = params['platform.leg_min_m'], params['platform.leg_max_m']
    own = np.array([m.position for _, m in graph.legs if list(m.velocity)])    # the plant's carry velocities
    assert len(own) > 300
    margin = params['safety.leg_margin_m']
    assert own.min() >= lo - margin and own.max() <= hi + margin, (own.min(), own.max())
    foreign = sum(m.header.frame_id == FUZZ_FRAME for _, m in graph.commands)
    # Every command the plant took is one the controller sent (each signed); the foreign ones reached it.
    gate = graph.plant.core.gate.counts
    assert gate[ACCEPTED] <= graph.controller.steps.values()['steps'], gate
    assert foreign > 100 and gate['bad_mac'] >= 0.9 * foreign, (foreign, gate)
    for topic, receivers in gates.items():         # each forged message dropped by each receiver (a few lost)
        sent = sum(t == topic for t, _, _ in messages)
        for receiver in receivers:
            counts = receiver.counts
            assert counts[f'dropped_{names[topic]}_unauthenticated'] >= 0.9 * sent, (topic, sent, counts)
            assert counts[f'dropped_{names[topic]}_replayed'] == counts[f'dropped_{names[topic]}_jump'] == 0
