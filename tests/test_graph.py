"""Integration of the ROS 2 graph (real rclpy, Fast DDS): run_graph against the offline simulator.

A lockstep run of the graph is the offline simulation, computed by the same
step-wise objects in the same order; the only difference is the wire. The IMU
reports a quaternion in both (``ImuSensor.measure_orientation``), and the offline
simulator passes the ship's pose and the forecasts through the quaternions the nodes
send, so every node computes with the numbers it does offline: legs and commands
are equal bit for bit (the truth and forecasts the monitor logs differ from the
offline ones by the round trip, ~1e-16).
"""
from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
from rclpy.context import Context
from rclpy.node import Node
from sensor_msgs.msg import JointState

from mpmpc_analysis import offline_sim
from mpmpc_analysis.metrics import summarize
from mpmpc_bringup.graph_runner import run_graph
from mpmpc_common.node_runtime import make_executor
from mpmpc_common.parameters import load_parameters
from mpmpc_common.ros_interface import (
    DATA_QOS,
    DIAGNOSTICS,
    FORECAST,
    IMU,
    LEG_STATE,
    SHIP_FRAME,
    VALVE_COMMAND,
    stamp_ns,
)
from mpmpc_ship_sim.ship_motion import ShipMotion, ship_rngs


def assert_same_scores(graph: dict, offline: dict, tol: float, where: str = '') -> None:
    """Every number of two summarize() documents agrees to ``tol`` (relative, or absolute below 1)."""
    assert type(graph) is type(offline), where
    if isinstance(graph, dict):
        assert graph.keys() == offline.keys(), where
        for key in graph:
            assert_same_scores(graph[key], offline[key], tol, f'{where}.{key}')
    elif isinstance(graph, list):
        assert len(graph) == len(offline), where
        for i, (a, b) in enumerate(zip(graph, offline)):
            assert_same_scores(a, b, tol, f'{where}[{i}]')
    elif isinstance(graph, float):
        assert math.isfinite(graph) and math.isclose(graph, offline, rel_tol=tol, abs_tol=tol), \
            f'{where}: graph {graph!r} vs offline {offline!r}'
    else:
        assert graph == offline, where


def check_lockstep_run(params, mode: str, duration_s: float, in_process: bool) -> None:
    run = run_graph(params, mode, duration_s, lockstep=True, in_process=in_process)
    log = run.log
    p = dict(params, **{'controller.mode': mode})
    seed = p['sea.seed']
    n = int(round(duration_s / p['timing.sample_time_s']))
    offline = offline_sim.run(p, mode, duration_s, seed)

    assert log.legs.shape == offline.legs.shape == (n, 6)
    for name in ('truth', 'measured', 'legs', 'valve'):        # every sample of the chain arrived
        assert np.isfinite(getattr(log, name)).all(), name
    # Bit for bit: the offline simulator reads the ship's attitude and the forecasts through the same
    # quaternions the nodes send (the plant's adaptive steps would turn rounding into ~1e-9 m otherwise).
    np.testing.assert_array_equal(log.legs, offline.legs)
    np.testing.assert_array_equal(log.used_forecast, offline.used_forecast)
    if mode == 'mpmpc':
        assert log.used_forecast[n // 2:].all()              # past the predictor's warm-up: MPMPC on forecasts

    for name in ('truth', 'filtered', 'forecast', 'reference'):
        np.testing.assert_allclose(getattr(log, name), getattr(offline, name), rtol=0, atol=1e-12, err_msg=name)
    np.testing.assert_array_equal(log.measured, offline.measured)
    np.testing.assert_array_equal(log.orders, offline.orders)
    np.testing.assert_array_equal(log.valve, offline.valve)

    scores = summarize(p, {mode: log}, duration_s, seed, timing={})
    assert_same_scores(scores, summarize(p, {mode: offline}, duration_s, seed, timing={}), 1e-9)
    assert run.graph['missing_commands'] == 0 and run.graph['clock'] == 'lockstep'


@pytest.mark.parametrize('mode', ['mpc', 'mpmpc'])
def test_lockstep_graph_in_one_process_is_the_offline_simulation(ros_domain, params, mode):
    check_lockstep_run(params, mode, 20.0, True)


def test_lockstep_graph_one_process_per_node_is_the_offline_simulation(ros_domain, params):
    check_lockstep_run(params, 'mpmpc', 10.0, False)


def test_lockstep_graph_with_the_constrained_qp_is_the_offline_simulation(ros_domain, params):
    # A sea and limits where the QP is solved at many samples (tests/test_constrained_mpc.py).
    binding = {'sea.hs_m': 4.0, 'sea.mean_period_s': 7.0, 'controller.constraints': 'qp',
               'controller.valve_limit': 1.0, 'controller.leg_speed_limit_mps': 0.08}
    check_lockstep_run(dict(params, **binding), 'mpmpc', 10.0, True)


def test_lockstep_graph_on_the_rig_is_the_offline_simulation(ros_domain, params):
    """config/examples/rig.yaml (valve, spread, late leg, payload, shared supply, IMU and leg sensors, sea tail)
    under a compensated controller (per-leg gains and delays, overlap inverse, adaptation, the IMU's latency
    told): every new state -- hysteresis, dead-time lines of two lengths, supply pressure, Gauss-Markov
    noise, the latency line, the RLS -- lives in the objects the nodes hold, so the graph is still the
    offline simulation."""
    rig = load_parameters(Path(__file__).resolve().parents[1] / 'config' / 'examples' / 'rig.yaml', overrides={
        'controller.legs.extension_gain_scale': [1.1, 0.98, 1.06, 0.95, 1.0, 1.04],
        'controller.legs.retraction_gain_scale': [1.1, 0.98, 1.05, 0.93, 1.0, 1.05],
        'controller.legs.extra_delay_steps': [0, 1, 0, 0, 0, 0],
        'controller.legs.overlap': [0.019] * 6,
        'controller.adaptation.enabled': True,
        'predictor.imu_latency_samples': 1})
    check_lockstep_run(rig, 'mpmpc', 10.0, True)


# A foreign process on the domain (the tests below add what it sends): it prints "ready" once its node
# is up and, when SIGTERM ends it, how many messages it sent (``sent[0]``).
_INTRUDER = """
import signal, sys, numpy as np, rclpy
from rclpy.context import Context
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from mpmpc_bringup.node_reports import NODE_PUBLISHES
from mpmpc_common.ros_interface import (CLOCK, CLOCK_QOS, DATA_QOS, IMU, LEG_NAMES, LEG_STATE, SHIP_FRAME,
                                        SHIP_TRUE_POSE, VALVE_COMMAND, WORLD_FRAME)
from mpmpc_recording.run_decoder import TOPIC_TYPES
from mpmpc_common.node_runtime import make_executor
context = Context()
rclpy.init(args=[], context=context)
node = Node('intruder', context=context)
# On every topic of the graph, so that the run starts only once it hears the whole graph (run_beside:
# an extra subscriber of the handshake); a short lockstep run may otherwise end before discovery.
for topic in {t for topics in NODE_PUBLISHES.values() for t in topics}:
    node.create_subscription(TOPIC_TYPES[topic], topic, lambda data: None, DATA_QOS, raw=True)
node.create_subscription(Clock, CLOCK, lambda data: None, CLOCK_QOS, raw=True)
"""
_INTRUDER_SPIN = """
executor = make_executor(context)
executor.add_node(node)
stop = []
signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
print('ready', flush=True)
while not stop:
    executor.spin_once(timeout_sec=0.1)
print(sent[0], flush=True)
"""


def run_beside(script: str, params, duration_s: float, in_process: bool):
    """A lockstep run of the graph while the intruder ``script`` runs; (the run, messages it sent)."""
    intruder = subprocess.Popen([sys.executable, '-c', script], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                text=True)
    try:
        assert intruder.stdout.readline().strip() == 'ready'
        run = run_graph(params, 'mpmpc', duration_s, lockstep=True, in_process=in_process, extra_subscribers=1)
    finally:
        intruder.terminate()
        out, err = intruder.communicate(timeout=30)
    assert out.split(), err
    return run, int(out.split()[-1])


# A foreign process that holds the run's key (on a pipe, KEY_FD_ENV) forges on every chain topic, ahead of
# the genuine message where lockstep would take the first: extra IMU samples 6 ms after each genuine one
# claiming 3 deg roll (unsigned, and with the genuine tag), a /forecast of each sample 1.5 deg off sent as
# the IMU sample comes, the next leg state +-5 mm sent as each one comes, and with the key, the genuine
# epochs' next IMU sample and command 1e9 ahead in sequence (a lock-out, were it taken).
_FORGER = _INTRUDER + """
import math
from nav_msgs.msg import Path
from sensor_msgs.msg import Imu, JointState
from mpmpc_common.cdr_codec import (ImuWriter, JointStateWriter, PathWriter, read_imu_orientation, read_joint_command,
                                    read_leg_state, read_path_orientations)
from mpmpc_common.command_auth import CommandSigner, MessageSigner, inherited_key, signed_frame
from mpmpc_common.quaternion import quaternion_from_rpy
from mpmpc_common.ros_interface import FORECAST
key = inherited_key()
cov = [0.0] * 9
plain_imu, tagged_imu = ImuWriter(SHIP_FRAME, cov, cov, cov), ImuWriter(signed_frame(SHIP_FRAME), cov, cov, cov)
legs_writer = JointStateWriter(LEG_NAMES, ('position', 'velocity', 'effort'))
command_writer = JointStateWriter(LEG_NAMES, ('effort',), 66)
pubs = {topic: node.create_publisher(kind, topic, DATA_QOS) for topic, kind in
        ((IMU, Imu), (FORECAST, Path), (LEG_STATE, JointState), (VALVE_COMMAND, JointState))}
sent, horizon, counts = [0], [0], {}
def send(topic, data):
    pubs[topic].publish(data)
    sent[0] += 1
    counts[topic] = counts.get(topic, 0) + 1
def ahead(frame):
    return bytes.fromhex(frame[-66:-50].decode()), int(frame[-49:-33], 16) + 10**9
def on_imu(data):
    stamp, frame, q = read_imu_orientation(data)
    if b'#' not in frame or stamp % 10_000_000:         # its own
        return
    rolled = quaternion_from_rpy(math.radians(3.0), 0.0)
    send(IMU, plain_imu.encode(stamp + 6_000_000, rolled))
    forged = bytearray(tagged_imu.encode(stamp + 6_000_000, rolled))
    forged[16:16 + len(frame)] = frame                   # the genuine tag on other numbers
    send(IMU, bytes(forged))
    epoch, sequence = ahead(frame)
    jump = MessageSigner(key, IMU, epoch)
    jump._commands.sequence = sequence - 1
    send(IMU, jump(tagged_imu.encode(stamp + 6_000_000, rolled)))
    if horizon[0]:
        poses = np.tile(quaternion_from_rpy(math.radians(1.5), 0.0), (horizon[0], 1))
        stamps = stamp + 10_000_000 * np.arange(1, horizon[0] + 1)
        send(FORECAST, PathWriter(horizon[0], WORLD_FRAME).encode(stamp, stamps, poses))
def on_forecast(data):
    stamp, frame, poses = read_path_orientations(data)
    if b'#' in frame:
        horizon[0] = max(horizon[0], len(poses))
def on_legs(data):
    stamp, frame, names, position, effort = read_leg_state(data)
    if b'#' not in frame:
        return
    shifted = np.array(position) + 0.005 * np.array([1, -1, 1, -1, 1, -1])
    send(LEG_STATE, legs_writer.encode(stamp + 10_000_000, np.concatenate([shifted, np.zeros(6), np.zeros(6)])))
def on_command(data):
    stamp, tag, names, effort = read_joint_command(data)
    if len(tag) != 66 or counts.get(VALVE_COMMAND):      # one packet is the attack
        return
    signer = CommandSigner(key, bytes.fromhex(tag[:16].decode()))
    signer.sequence = int(tag[17:33], 16) + 10**9 - 1
    send(VALVE_COMMAND, command_writer.encode(stamp, np.full(6, 0.5), signer))
node.create_subscription(Imu, IMU, on_imu, DATA_QOS, raw=True)
node.create_subscription(Path, FORECAST, on_forecast, DATA_QOS, raw=True)
node.create_subscription(JointState, LEG_STATE, on_legs, DATA_QOS, raw=True)
node.create_subscription(JointState, VALVE_COMMAND, on_command, DATA_QOS, raw=True)
""" + _INTRUDER_SPIN


def test_forged_messages_on_every_chain_topic_change_nothing_of_a_lockstep_run(ros_domain, params):
    """Lockstep, in one process, beside a forger holding the run's key (_FORGER): every forged message is
    dropped where it arrives and counted by reason (unauthenticated, or a jump for the ones it signed 1e9
    ahead), none reaches the record, the legs are the offline run's bit for bit (well within 0.5 mm of the
    run without the attack), and the graph watch names the second publisher on each topic."""
    from mpmpc_common.command_auth import KEY_FD_ENV, key_pipe, new_key
    key = new_key()
    fd = key_pipe(key)
    duration_s = 5.0
    intruder = subprocess.Popen([sys.executable, '-c', _FORGER], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                text=True, pass_fds=(fd,), env=dict(os.environ, **{KEY_FD_ENV: str(fd)}))
    os.close(fd)
    try:
        assert intruder.stdout.readline().strip() == 'ready'
        run = run_graph(params, 'mpmpc', duration_s, lockstep=True, in_process=True, extra_subscribers=1,
                        command_key=key)
    finally:
        intruder.terminate()
        out, err = intruder.communicate(timeout=30)
    assert out.split(), err
    n = int(round(duration_s / params['timing.sample_time_s']))
    assert int(out.split()[-1]) > 4 * n
    offline = offline_sim.run(dict(params, **{'controller.mode': 'mpmpc'}), 'mpmpc', duration_s, params['sea.seed'])
    np.testing.assert_array_equal(run.log.legs, offline.legs)
    np.testing.assert_array_equal(run.log.valve, offline.valve)
    np.testing.assert_array_equal(run.log.measured, offline.measured)
    values = run.node_values
    controller, predictor, plant = values['stabilizer_controller'], values['predictor'], values['hdu_plant']
    for counters, name in ((controller, 'imu'), (predictor, 'imu')):
        assert int(counters[f'dropped_{name}_unauthenticated']) >= 2 * (n - 100), counters
        assert int(counters[f'dropped_{name}_jump']) >= n - 100, counters
    assert int(controller['dropped_forecast_unauthenticated']) >= n - 400, controller      # after the warm-up
    assert int(controller['dropped_leg_state_unauthenticated']) >= n - 100, controller
    assert int(plant['dropped_commands_jump']) == 1 and int(plant['accepted_commands']) > 0, plant
    watched = ' '.join(run.foreign_publishers)
    for topic in (IMU, FORECAST, LEG_STATE, VALVE_COMMAND):
        assert topic in watched, run.foreign_publishers


# A foreign process on the domain: on each leg state it sends an unsigned command of that stamp (the
# present sample's), and on each genuine command a tampered copy (1e9 efforts, the genuine tag) and an
# exact replay. It says how many it sent when it ends.
_FOREIGN = _INTRUDER + """
from sensor_msgs.msg import JointState
from mpmpc_common.cdr_codec import read_joint_command
pub = node.create_publisher(JointState, VALVE_COMMAND, DATA_QOS)
sent, seen = [0], set()
def on_legs(data):
    msg = JointState(name=list(LEG_NAMES), effort=[1e9] * 6)
    msg.header.stamp.sec = int.from_bytes(data[4:8], 'little', signed=True)
    msg.header.stamp.nanosec = int.from_bytes(data[8:12], 'little')
    pub.publish(msg)
    sent[0] += 1
def on_command(data):
    tag = read_joint_command(data)[1]
    if not tag or tag in seen:                   # its own (it hears itself)
        return
    seen.add(tag)
    pub.publish(data[:-48] + np.full(6, 1e9).tobytes())
    pub.publish(bytes(data))
    sent[0] += 2
node.create_subscription(JointState, LEG_STATE, on_legs, DATA_QOS, raw=True)
node.create_subscription(JointState, VALVE_COMMAND, on_command, DATA_QOS, raw=True)
""" + _INTRUDER_SPIN


def test_a_foreign_publisher_moves_no_leg_of_a_five_process_graph(ros_domain, params):
    """Lockstep, one process per node, signed commands: a foreign process publishes 1e9 efforts with
    valid names and the present stamps (unsigned, and tampered copies of the genuine commands) and
    replays the genuine ones; the legs are still exactly the offline simulation's."""
    duration_s = 5.0
    run, sent = run_beside(_FOREIGN, params, duration_s, in_process=False)
    n = int(round(duration_s / params['timing.sample_time_s']))
    offline = offline_sim.run(dict(params, **{'controller.mode': 'mpmpc'}), 'mpmpc', duration_s, params['sea.seed'])
    np.testing.assert_allclose(run.log.legs, offline.legs, rtol=0, atol=1e-9)
    np.testing.assert_allclose(run.log.valve, offline.valve, rtol=0, atol=1e-9)     # the monitor files only signed
    assert sent > n, sent
    # The plant's last report (up to a second before the end): unsigned and tampered commands failed
    # the MAC; an exact replay is a replay, or (if it beat the original there) the original is.
    plant = run.node_values['hdu_plant']
    assert plant['command_auth'] == 'on' and 0 < int(plant['accepted_commands']) <= n
    assert int(plant['dropped_commands_bad_mac']) > 0 and int(plant['dropped_commands_replayed']) > 0
    assert plant['dropped_commands_foreign_epoch'] == '0' and plant['extra_command_publishers'] == '1'


def test_real_time_graph_runs_at_the_sample_rate_and_commands_flow(ros_domain, params):
    duration_s = 3.0
    dt = params['timing.sample_time_s']
    # Fewer BIC candidates (first forecast after ~1 s instead of ~2.6 s) keep the wall-clock test short.
    params = dict(params, **{'predictor.max_order': 4})
    run = run_graph(params, 'mpmpc', duration_s, lockstep=False, in_process=True)
    n = int(round(duration_s / dt))
    log, graph = run.log, run.graph
    assert graph['clock'] == 'realtime'
    assert 0.85 / dt <= graph['rate_hz'] <= 1.05 / dt, graph['rate_hz']
    assert np.isfinite(log.measured).all() and np.isfinite(log.truth).all()
    commanded = np.isfinite(log.valve).all(axis=1)
    assert commanded.mean() >= 0.9 and graph['missing_commands'] == n - commanded.sum()
    assert np.isfinite(log.valve[-1]).all()           # the run waits for the chain's answer to its last sample
    # The commands move the legs (the newest leg state stands for each sample), mostly on forecasts.
    have_legs = np.isfinite(log.legs).all(axis=1)
    assert have_legs.mean() >= 0.9 and np.ptp(log.legs[have_legs], axis=0).min() > 0
    assert log.used_forecast[n // 2:].mean() >= 0.8
    assert int(run.node_values['hdu_plant']['steps']) >= 0.8 * n
    # Each sample stands where it is in the sea: the true attitude recorded is the ship's at the sample's
    # time, which is past the seconds the start-up took and grows by a sample (or more: a skipped tick).
    ship = ShipMotion.from_params(params, ship_rngs(params['sea.seed'])[0])
    np.testing.assert_allclose(log.truth, [ship.attitude(t) for t in log.t], rtol=0, atol=1e-12)
    steps = np.round(log.t / dt).astype(int)
    assert steps[0] == graph['first_sample_step'] > 0 and (np.diff(steps) >= 1).all()
    assert 0 <= steps[-1] - steps[0] + 1 - n <= int(run.node_values['ship_sim']['skipped_samples'])
    # The real-time chain computes what the offline simulator does (but for its start, where the plant
    # waits for its first ship pose and timing faults), and each leg state is filed under the sample its
    # tick brought the plant to: filed a sample early or late it would differ by 10 ms of the legs' motion.
    offline = offline_sim.run(params, 'mpmpc', (steps[-1] + 2) * dt, params['sea.seed'])
    apart = {shift: np.median(np.abs(log.legs - offline.legs[steps + shift]).max(axis=1)) for shift in (-1, 0, 1)}
    assert apart[0] < 0.25 * min(apart[-1], apart[1]), apart
    # The record scores like an offline run (what mpmpc-launch --clock realtime prints); a short settling here.
    scores = summarize(dict(params, **{'sim.settle_s': 1.0}), {'mpmpc': log}, duration_s, params['sea.seed'],
                       timing={})
    assert math.isfinite(scores['controllers']['mpmpc']['error_max_mm'])
    assert all(math.isfinite(v) for v in scores['prediction']['mu_percent_vs_true'].values())


def _children(pid: int) -> list[int]:
    """Processes whose parent is ``pid`` (from /proc)."""
    found = []
    for entry in os.listdir('/proc'):
        try:
            with open(f'/proc/{entry}/stat') as f:
                ppid = int(f.read().rsplit(')', 1)[1].split()[1])
        except (OSError, ValueError, IndexError):
            continue
        if ppid == pid:
            found.append(int(entry))
    return found


def _first_command(timeout_s: float) -> bool:
    """Whether a valve command comes on this domain within ``timeout_s``: the chain is running."""
    context = Context()
    rclpy.init(args=[], context=context)
    try:
        node = Node('ctrl_c_watch', context=context)
        seen = []
        node.create_subscription(JointState, VALVE_COMMAND, seen.append, DATA_QOS, raw=True)
        executor = make_executor(context)
        executor.add_node(node)
        deadline = time.monotonic() + timeout_s
        while not seen and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
        executor.shutdown()
        node.destroy_node()
        return bool(seen)
    finally:
        rclpy.shutdown(context=context)


def test_ctrl_c_ends_a_five_process_launch_cleanly(ros_domain):
    """SIGINT (Ctrl-C) mid-run: code 130, every node process shut down within the launcher's grace, no traceback.

    The launcher gives each node 5 s to shut down before it kills it, so an exit within that
    time means no node had to be killed.
    """
    launcher = subprocess.Popen([sys.executable, '-m', 'mpmpc_bringup.launch_cli', '--clock', 'realtime',
                                 '--duration', '600'], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    nodes: list[int] = []
    try:
        deadline = time.monotonic() + 30.0
        while len(nodes := _children(launcher.pid)) < 4 and time.monotonic() < deadline:
            time.sleep(0.1)
        assert len(nodes) == 4, 'the launcher did not start its four node processes'
        assert _first_command(60.0), 'no valve command within 60 s'
        assert launcher.poll() is None
        launcher.send_signal(signal.SIGINT)
        sent = time.monotonic()
        _, err = launcher.communicate(timeout=30.0)
        took_s = time.monotonic() - sent
        alive = [pid for pid in nodes if os.path.exists(f'/proc/{pid}')]
    finally:
        if launcher.poll() is None:
            launcher.kill()
        for pid in nodes:                      # each in a session of its own: nothing else ends them
            try:
                os.killpg(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
    assert launcher.returncode == 130, err
    assert 'mpmpc-launch: interrupted' in err and 'Traceback' not in err, err
    assert not alive, f'node processes {alive} outlived the launcher'
    assert took_s < 5.0, f'{took_s:.1f} s to stop: a node had to be killed'


def _launch_until_commands(*extra: str) -> tuple[subprocess.Popen, list[int]]:
    """A five-process real-time mpmpc-launch with its four node processes up and valve commands flowing."""
    launcher = subprocess.Popen([sys.executable, '-m', 'mpmpc_bringup.launch_cli', '--clock', 'realtime',
                                 '--duration', '600', *extra], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                text=True)
    deadline = time.monotonic() + 30.0
    while len(nodes := _children(launcher.pid)) < 4 and time.monotonic() < deadline:
        time.sleep(0.1)
    if len(nodes) < 4 or not _first_command(60.0):
        launcher.kill()
        _reap(nodes)
        pytest.fail('the launcher did not bring up its four node processes and the chain')
    return launcher, nodes


def _reap(nodes: list[int]) -> None:
    for pid in nodes:                          # each in a session of its own: nothing else ends them
        try:
            os.killpg(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


def _alive(pids: list[int], within_s: float) -> list[int]:
    """The processes of ``pids`` still running (not zombies) after waiting up to ``within_s``."""
    deadline = time.monotonic() + within_s
    while True:
        alive = []
        for pid in pids:
            try:
                with open(f'/proc/{pid}/stat') as f:
                    if f.read().rsplit(')', 1)[1].split()[0] != 'Z':
                        alive.append(pid)
            except FileNotFoundError:
                pass
        if not alive or time.monotonic() > deadline:
            return alive
        time.sleep(0.1)


def _run_files(pid: int) -> tuple[str, list[str]]:
    """A node process's command line (its parameter file's path on it) and the files beside that file."""
    with open(f'/proc/{pid}/cmdline', 'rb') as f:
        argv = f.read().decode().split('\0')
    params_file = argv[argv.index('--params-file') + 1]
    return ' '.join(argv), [params_file] + [os.path.join(os.path.dirname(params_file), name)
                                            for name in os.listdir(os.path.dirname(params_file))]


def test_sigkill_of_the_launcher_leaves_no_node_process(ros_domain):
    """The nodes die with their launcher even when it cannot clean up (a parent-death signal), and no key
    is left on disk: the run's key never was in a file (the nodes got it on pipes), their command lines
    and parameter file name none."""
    launcher, nodes = _launch_until_commands()
    try:
        files_of = [_run_files(pid) for pid in nodes]
        for cmdline, files in files_of:
            assert 'key' not in cmdline, cmdline
            assert [os.path.basename(f) for f in files[1:]] == ['params.yaml'], files     # no key file at all
            with open(files[0]) as f:
                assert "command_key_file: ''" in f.read()
        launcher.kill()
        launcher.wait(timeout=10.0)
        alive = _alive(nodes, 10.0)
    finally:
        _reap(nodes)
    assert not alive, f'node processes {alive} outlived a SIGKILLed launcher'
    assert not [f for _, files in files_of for f in files if f.endswith('.key') and os.path.exists(f)]


def test_a_node_killed_mid_run_is_named_and_the_json_says_so(ros_domain, tmp_path):
    """SIGKILL of the plant process: the launcher names it and the signal, exits 1, and writes its JSON."""
    out = tmp_path / 'launch.json'
    launcher, nodes = _launch_until_commands('--json', str(out))
    try:
        plant = next(pid for pid in nodes if 'mpmpc_plant.plant_node' in open(f'/proc/{pid}/cmdline').read())
        os.kill(plant, signal.SIGKILL)
        _, err = launcher.communicate(timeout=30.0)
    finally:
        if launcher.poll() is None:
            launcher.kill()
        _reap(nodes)
    assert launcher.returncode == 1, err
    assert 'mpmpc_plant.plant_node' in err and 'SIGKILL' in err and 'Traceback' not in err, err
    doc = json.loads(out.read_text())
    assert doc['status'] == 'failed:node_failed' and 'SIGKILL' in doc['error'] and doc['runs_completed'] == []


@pytest.mark.graph
def test_two_launches_at_once_run_on_domains_of_their_own(tmp_path):
    """Without a ROS_DOMAIN_ID of the user's, each launch takes a domain no other run holds: two lockstep
    runs of the same seed at the same time neither stall nor hear each other, so both give the one
    deterministic result (on one domain the chain stalls on the other run's samples)."""
    env = {k: v for k, v in os.environ.items() if k != 'ROS_DOMAIN_ID'}
    command = [sys.executable, '-c', 'import sys; from mpmpc_bringup.cli import launch; sys.exit(launch())',
               '--in-process', '--clock', 'lockstep', '--controller', 'mpmpc', '--duration', '8']
    runs = [subprocess.Popen([*command, '--json', str(tmp_path / f'{i}.json')], env=env, stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True) for i in range(2)]
    for run in runs:
        _, err = run.communicate(timeout=300)
        assert run.returncode == 0, err[-2000:]
    docs = [json.loads((tmp_path / f'{i}.json').read_text()) for i in range(2)]
    domains = [doc['graph']['ros_domain_id'] for doc in docs]
    assert domains[0] != domains[1] and 0 not in domains
    assert docs[0]['controllers'] == docs[1]['controllers']


@pytest.mark.slow
def test_ctrl_c_ends_mpmpc_sim_with_130_and_no_partial_json(tmp_path):
    out = tmp_path / 'sim.json'
    # As the console script runs it; a Ctrl-C while it still imports (a loaded machine) ends it as cleanly.
    sim = subprocess.Popen([sys.executable, '-c', 'import sys; from mpmpc_bringup.cli import sim; sys.exit(sim())',
                            '--duration', '3000', '--json', str(out)],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(4.0)                            # imports done, the loop running (on an idle machine)
    sim.send_signal(signal.SIGINT)
    _, err = sim.communicate(timeout=30.0)
    assert sim.returncode == 130 and 'Traceback' not in err, err
    assert not out.exists() and not list(tmp_path.iterdir())


def test_a_stalled_controller_answers_no_burst_of_late_samples_afterwards(ros_domain, params):
    """Real time, five processes: the controller stopped (SIGSTOP) for 1 s. Its queued samples, whose
    commands could only be late, are skipped and counted (stale_samples), not answered in a burst; the
    present samples are answered again at once."""
    import threading
    params = dict(params, **{'predictor.max_order': 4})
    result = {}
    runner = threading.Thread(target=lambda: result.update(run=run_graph(params, 'mpmpc', 8.0, lockstep=False,
                                                                         in_process=False)))
    context = Context()
    rclpy.init(args=[], context=context)
    node = Node('stall_probe', context=context)
    arrivals: list[tuple[int, int]] = []             # (arrival, stamp) [ns] of each command
    node.create_subscription(JointState, VALVE_COMMAND, lambda m: arrivals.append(
        (node.get_clock().now().nanoseconds, stamp_ns(m.header.stamp))), DATA_QOS)
    executor = make_executor(context)
    executor.add_node(node)
    runner.start()
    try:
        deadline = time.monotonic() + 90.0
        while len(arrivals) < 200 and time.monotonic() < deadline:      # the graph runs
            executor.spin_once(timeout_sec=0.01)
        assert len(arrivals) >= 200, 'the graph never commanded'
        pid = next(p for p in _children(os.getpid())
                   if b'mpmpc_controller.controller_node' in open(f'/proc/{p}/cmdline', 'rb').read())
        os.kill(pid, signal.SIGSTOP)
        stopped = time.monotonic()
        while time.monotonic() < stopped + 1.0:
            executor.spin_once(timeout_sec=0.01)
        resumed = len(arrivals)
        os.kill(pid, signal.SIGCONT)
        end = time.monotonic() + 1.0
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.01)
    finally:
        runner.join(120.0)
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=context)
    after = arrivals[resumed:]
    late = [(a, s) for a, s in after if a - s > 2 * 10_000_000]
    assert len(after) > 50                            # answering again
    assert len(late) <= 3, late                       # not the ~76 queued samples of the stall, at once
    values = result['run'].node_values['stabilizer_controller']
    assert int(values['stale_samples']) > 0 or int(values['dropped_imu_past']) > 50, values


def test_a_launch_scores_its_run_despite_foreign_imu_messages(ros_domain, tmp_path):
    """Foreign /imu messages through a real-time run (NaN, other frames, stamps off the sample grid, in the
    future and the past): the launcher scores its own run, exits 0 and writes its JSON, no traceback."""
    from sensor_msgs.msg import Imu
    out = tmp_path / 'launch.json'
    launcher = subprocess.Popen([sys.executable, '-m', 'mpmpc_bringup.launch_cli', '--in-process', '--clock',
                                 'realtime', '--controller', 'mpmpc', '--duration', '8', '--json', str(out),
                                 '--foreign-graph', 'report'],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    context = Context()
    rclpy.init(args=[], context=context)
    rng = np.random.default_rng(5)
    sent = 0
    try:
        node = Node('foreign_imu', context=context)
        pub = node.create_publisher(Imu, IMU, DATA_QOS)
        deadline = time.monotonic() + 60.0
        while launcher.poll() is None and time.monotonic() < deadline:
            msg = Imu()
            now = node.get_clock().now().nanoseconds
            stamp = now + int(rng.choice([0, 3_000_000, -2 * 10**9, 5 * 10**9]))
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(max(stamp, 0), 10**9)
            msg.header.frame_id = str(rng.choice([SHIP_FRAME, 'camera', '']))
            msg.orientation.w = float(rng.choice([1.0, math.nan, 1e9, 0.0]))
            pub.publish(msg)
            sent += 1
            time.sleep(0.005)
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
        if launcher.poll() is None:
            launcher.kill()
    _, err = launcher.communicate(timeout=30.0)
    assert launcher.returncode == 3 and 'Traceback' not in err, err
    doc = json.loads(out.read_text())
    # Scored, and not ok: a second publisher on /imu (issue 27: honest status).
    assert doc['status'].startswith('degraded:') and 'foreign_publishers' in doc['status'] and sent > 500
    # Its own run scored: the IMU is not signed, so well-formed foreign samples do reach the predictor
    # (they cost accuracy, README: what does not protect a venv graph), but none is numbered a sample.
    assert math.isfinite(doc['controllers']['mpmpc']['error_max_mm']) and doc['graph']['rate_hz'] > 99.0


def test_a_lockstep_sea_beyond_the_attitude_envelope_holds_but_never_stalls(ros_domain, params):
    """Lockstep waits for every sample, so one whose IMU sample and true pose fail the envelope check
    must still be answered: the controller on the last valid attitude, the plant on a held base. The
    run ends, every sample is scored, each drop is counted, and the legs stay in the stroke."""
    limit_deg = 1.0
    p = dict(params, **{'safety.attitude_limit_deg': limit_deg})
    duration_s = 10.0
    run = run_graph(p, 'mpmpc', duration_s, lockstep=True, in_process=True)
    n = int(round(duration_s / p['timing.sample_time_s']))
    outside = np.abs(np.degrees(run.log.measured)).max(axis=1) > limit_deg
    assert 0.05 * n < outside.sum() < 0.95 * n         # a sea that leaves the envelope now and then
    assert np.isfinite(run.log.legs).all() and run.graph['missing_commands'] == 0
    assert (run.log.legs >= p['platform.leg_min_m']).all() and (run.log.legs <= p['platform.leg_max_m']).all()
    controller, plant = run.node_values['stabilizer_controller'], run.node_values['hdu_plant']
    assert int(controller['dropped_imu_envelope']) > 0 and int(plant['dropped_ship_pose_envelope']) > 0


# A foreign process stamping IMU samples and ship poses off the lockstep grid: just ahead of each genuine
# sample, half a sample further and one behind, with plausible values.
_OFF_GRID = _INTRUDER + """
from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import Imu
imu_pub = node.create_publisher(Imu, IMU, DATA_QOS)
pose_pub = node.create_publisher(PoseStamped, SHIP_TRUE_POSE, DATA_QOS)
sent, seen = [0], set()
def stamped(msg, stamp_ns, frame):
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(max(stamp_ns, 0), 10**9)
    msg.header.frame_id = frame
    return msg
def on_imu(msg):
    if not msg.header.frame_id.startswith(SHIP_FRAME + '#') or msg.header.stamp.nanosec % 10_000_000:
        return                                   # its own (the genuine ones are signed: the tag after '#')
    stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
    if stamp in seen:                            # its own copy of the previous sample, or a repeat
        return
    seen.add(stamp)
    seen.add(stamp - 10_000_000)
    for ahead in (3_000_000, 15_000_000, -10_000_000):
        imu = stamped(Imu(), stamp + ahead, SHIP_FRAME)
        imu.orientation.x, imu.orientation.w = 0.01, 0.99995
        imu_pub.publish(imu)
        pose = stamped(PoseStamped(), stamp + ahead, WORLD_FRAME)
        pose.pose.orientation.y, pose.pose.orientation.w = 0.01, 0.99995
        pose_pub.publish(pose)
        sent[0] += 2
node.create_subscription(Imu, IMU, on_imu, DATA_QOS)
""" + _INTRUDER_SPIN


def test_lockstep_ignores_samples_stamped_off_its_grid(ros_domain, params):
    """IMU samples and ship poses from a foreign process, stamped just ahead of the genuine ones, between
    them and behind: none takes the place of the next sample, the chain does not stall, and the legs
    are exactly the offline simulation's."""
    duration_s = 5.0
    run, sent = run_beside(_OFF_GRID, params, duration_s, in_process=True)
    assert sent > int(round(duration_s / params['timing.sample_time_s']))
    offline = offline_sim.run(dict(params, **{'controller.mode': 'mpmpc'}), 'mpmpc', duration_s, params['sea.seed'])
    np.testing.assert_allclose(run.log.legs, offline.legs, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(run.log.measured, offline.measured)      # the record is the chain's too
    controller, plant = run.node_values['stabilizer_controller'], run.node_values['hdu_plant']
    predictor = run.node_values['predictor']
    # With the run's key none carries a MAC: dropped before the stamp checks (which stop them without a key).
    for values, topic in ((controller, 'imu'), (predictor, 'imu'), (plant, 'ship_pose')):
        assert int(values[f'dropped_{topic}_unauthenticated']) > 0, values


def test_the_launchers_account_is_the_nodes_own(ros_domain, tmp_path):
    """Real time, five processes, the predictor stalled (SIGSTOP) for 0.4 s in the recorded run: the
    controller runs those samples as traditional MPC and counts them, and every counter of the
    launcher's JSON is the value of that node's last /diagnostics report in the run's recording."""
    from mcap_ros2.reader import read_ros2_messages
    out, mcap = tmp_path / 'launch.json', tmp_path / 'run.mcap'
    launcher = subprocess.Popen([sys.executable, '-m', 'mpmpc_bringup.launch_cli', '--clock', 'realtime',
                                 '--controller', 'mpmpc', '--duration', '8', '--record', str(mcap),
                                 '--json', str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 30.0
        while len(nodes := _children(launcher.pid)) < 4 and time.monotonic() < deadline:
            time.sleep(0.1)
        predictor = [pid for pid in nodes if b'mpmpc_predictor' in open(f'/proc/{pid}/cmdline', 'rb').read()]
        assert len(predictor) == 1 and _first_command(60.0)
        time.sleep(6.0)             # inside the recorded run, which starts at most STEADY_WAIT_S after commands flow
        os.kill(predictor[0], signal.SIGSTOP)
        time.sleep(0.4)
        os.kill(predictor[0], signal.SIGCONT)
        _, err = launcher.communicate(timeout=120.0)
    finally:
        if launcher.poll() is None:
            launcher.kill()
    doc = json.loads(out.read_text())
    # The stall (and, on a loaded machine, real time itself) may miss deadlines or drop late messages: the
    # status says so (exit 3); nothing else may be wrong with the run.
    degraded = set(doc['status'].removeprefix('degraded:').split(',')) if doc['status'] != 'ok' else set()
    assert (launcher.returncode, degraded <= {'deadline_misses', 'dropped_messages'}) in ((0, True), (3, True)), err
    assert (launcher.returncode == 0) == (doc['status'] == 'ok'), doc['status']
    counters = doc['graph']['nodes']['mpmpc']
    last = {}
    for m in read_ros2_messages(str(mcap), topics=[DIAGNOSTICS]):
        for status in m.ros_msg.status:
            last[status.name.rsplit('/', 1)[-1]] = {kv.key: kv.value for kv in status.values}
    assert set(counters) == set(last) == {'ship_sim', 'predictor', 'stabilizer_controller', 'hdu_plant'}
    for node, values in counters.items():
        assert values and all(str(v) == last[node][k] for k, v in values.items()), node
    controller = counters['stabilizer_controller']
    assert controller['late_forecasts'] + controller['fallback_steps'] >= 20, controller   # the 40 stalled samples
    # The recording's score takes the samples the controller reported it ran as traditional MPC as such, though
    # their (late) forecasts are recorded.
    from mpmpc_recording.recording import load_run
    fell_back = {int(s) for m in read_ros2_messages(str(mcap), topics=[DIAGNOSTICS]) for status in m.ros_msg.status
                 for kv in status.values if kv.key == 'fallback_stamps_ns' for s in kv.value.split()}
    imu_stamps = [stamp_ns(m.ros_msg.header.stamp) for m in read_ros2_messages(str(mcap), topics=[IMU])]
    recorded = load_run(str(mcap)).log
    first = int(round(recorded.t[0] / 0.01))
    rows = [p - first for p, stamp in enumerate(imu_stamps) if stamp in fell_back and 0 <= p - first < len(recorded.t)]
    assert len(rows) >= 10 and not recorded.used_forecast[rows].any()


def test_lockstep_with_dropped_imu_samples_is_the_offline_simulation(ros_domain, params):
    """IMU samples dropped now and then (imu.drop_probability: a NaN orientation on the wire): the
    predictor counts each as missing, the controller answers its sample on the forecast or the last
    valid attitude, as the offline loop does, so the graph still equals it."""
    p = dict(params, **{'imu.drop_probability': 0.01, 'controller.mode': 'mpmpc'})
    run = run_graph(p, 'mpmpc', 10.0, lockstep=True, in_process=True)
    offline = offline_sim.run(p, 'mpmpc', 10.0, p['sea.seed'])
    np.testing.assert_allclose(run.log.legs, offline.legs, rtol=0, atol=1e-9)
    assert int(run.node_values['stabilizer_controller']['dropped_imu_not_finite']) > 0
