"""A real IMU driver's /imu (safety.imu_source: driver) in a lockstep in-process graph: unsigned, guarded by
its cadence; a second source is a latched fault with a defined safe behaviour (mpmpc_common.input_checks.
ImuSourceGuard): the predictor forecasts nothing more, the controller holds the reference on the last valid
attitude, the run is not ok."""
from __future__ import annotations

import subprocess
import sys

import numpy as np

from mpmpc_analysis import offline_sim
from mpmpc_analysis.metrics import summarize
from mpmpc_analysis.run_status import imu_fault_reasons, status_word
from mpmpc_bringup.graph_runner import run_graph
from mpmpc_bringup.launch_cli import node_counters
from test_graph import _INTRUDER, _INTRUDER_SPIN, check_lockstep_run

DRIVER = {'safety.imu_source': 'driver'}

# From 2 s on, after each genuine (unsigned, on the 10 ms grid) IMU sample, a plausible foreign one 5 ms
# later: the genuine attitude + 3 deg roll. It prints the stamp of its first and how many it sent.
_SECOND_IMU = _INTRUDER + """
import math
from sensor_msgs.msg import Imu
from mpmpc_common.cdr_codec import ImuWriter, read_imu_orientation
from mpmpc_common.quaternion import quaternion_from_rpy, rpy_from_quaternion
cov = [0.0] * 9
writer = ImuWriter(SHIP_FRAME, cov, cov, cov)
pub = node.create_publisher(Imu, IMU, DATA_QOS)
sent, first = [0], [-1]
def on_imu(data):
    stamp, frame, q = read_imu_orientation(data)
    if stamp % 10_000_000 or stamp < 2_000_000_000:     # its own, or before the attack
        return
    roll, pitch, _ = rpy_from_quaternion(*q)
    pub.publish(writer.encode(stamp + 5_000_000, quaternion_from_rpy(roll + math.radians(3.0), pitch)))
    first[0] = stamp + 5_000_000 if first[0] < 0 else first[0]
    sent[0] += 1
node.create_subscription(Imu, IMU, on_imu, DATA_QOS, raw=True)
""" + _INTRUDER_SPIN.replace("print(sent[0], flush=True)", "print(first[0], sent[0], flush=True)")


def test_a_driver_imu_without_a_second_source_is_the_offline_simulation(ros_domain, params):
    """Unsigned but one sensor's cadence: the guard never fires, the graph is still offline bit for bit."""
    check_lockstep_run(dict(params, **DRIVER), 'mpmpc', 10.0, True)


def test_a_second_imu_source_is_a_latched_fault_legs_held_inside_the_stroke(ros_domain, params):
    """A foreign /imu publisher (unsigned, 5 ms after each genuine sample, 3 deg roll off) from 2 s: both
    the predictor and the controller latch the fault at the first foreign sample (alarm stamped within
    0.1 s of it on the sim clock), no forecast after it, the controller holds on the last valid attitude;
    the legs stay inside the stroke and are the offline run's up to the attack; the run is not ok."""
    p = dict(params, **DRIVER)
    duration_s = 10.0
    intruder = subprocess.Popen([sys.executable, '-c', _SECOND_IMU], stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
    try:
        assert intruder.stdout.readline().strip() == 'ready'
        run = run_graph(p, 'mpmpc', duration_s, lockstep=True, in_process=True, extra_subscribers=1)
    finally:
        intruder.terminate()
        out, err = intruder.communicate(timeout=30)
    first_ns, sent = map(int, out.split()[-2:])
    assert sent > 100 and first_ns >= 2_000_000_000, err
    values = run.node_values
    # The predictor also watches the graph: the second publisher on /imu may fault it before any foreign
    # sample. The controller judges the stamps alone: its alarm comes with the first foreign sample.
    predictor, controller = values['predictor'], values['stabilizer_controller']
    assert predictor['imu_source_fault'] == '1' and controller['imu_source_fault'] == '1', (predictor, controller)
    at = int(predictor['imu_fault_at_ns'])
    assert (predictor['imu_fault_reason'] == 'publishers' and at <= first_ns) or abs(at - first_ns) <= 100_000_000
    at = int(controller['imu_fault_at_ns'])
    assert controller['imu_fault_reason'] == 'off_cadence' and abs(at - first_ns) <= 100_000_000, (at, first_ns)
    assert int(controller['imu_fault_stamp_ns']) == first_ns
    assert int(values['stabilizer_controller']['untrusted_imu_samples']) > 0
    counters = {'mpmpc': node_counters(values)}
    lines = imu_fault_reasons(counters)
    assert len(lines) == 2
    assert status_word(None, {'imu_fault': lines, 'foreign_publishers': run.foreign_publishers}) != 'ok'
    assert any('/imu' in line for line in run.foreign_publishers), run.foreign_publishers

    legs = run.log.legs
    assert np.isfinite(legs).all()
    assert legs.min() >= p['platform.leg_min_m'] and legs.max() <= p['platform.leg_max_m']
    offline = offline_sim.run(dict(p, **{'controller.mode': 'mpmpc'}), 'mpmpc', duration_s, p['sea.seed'])
    # Offline's up to the first fault (the predictor's graph watch may see the publisher before the attack).
    k0 = int(min(first_ns, int(predictor['imu_fault_at_ns'])) // 10_000_000)
    np.testing.assert_array_equal(legs[:k0], offline.legs[:k0])
    assert not run.log.used_forecast[k0 + 2:].any()          # no forecast after the fault
    scores = summarize(p, {'mpmpc': run.log}, duration_s, p['sea.seed'], timing={})
    clean = summarize(p, {'mpmpc': offline}, duration_s, p['sea.seed'], timing={})
    print(f"\nsecond IMU source from {first_ns / 1e9:.3f} s: fault at "
          f"{int(values['predictor']['imu_fault_at_ns']) / 1e9:.3f} s (predictor), "
          f"{int(values['stabilizer_controller']['imu_fault_at_ns']) / 1e9:.3f} s (controller); "
          f"max leg error {scores['controllers']['mpmpc']['error_max_mm']:.3f} mm "
          f"(clean {clean['controllers']['mpmpc']['error_max_mm']:.3f} mm); legs "
          f"{legs.min():.4f}..{legs.max():.4f} m in [{p['platform.leg_min_m']}, {p['platform.leg_max_m']}]")
