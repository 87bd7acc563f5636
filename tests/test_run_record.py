"""One owner per fact and one decoder: the horizon, the lag spacing and the run record agree everywhere.

The predictor, the controller, the launcher's run recorder (the graph monitor's, without
ROS) and the recording reader all take H = N_d + N_p from the parameters; here N_p is
changed and a run's messages go through both decoders. The report reads recordings
without loading any node module.
"""
import json
import struct
import subprocess
import sys

import numpy as np
import pytest

from mpmpc_analysis.offline_sim import run
from mpmpc_bringup.node_reports import NodeReports
from mpmpc_bringup.run_recorder import RunRecorder
from mpmpc_common.parameters import forecast_horizon, load_parameters
from mpmpc_controller.stabilizer import StabilizerController
from mpmpc_predictor.motion_predictor import MotionPredictor
from mpmpc_recording.mcap_log import read_recording
from mpmpc_recording.recorder import run_metadata
from mpmpc_recording.recording import load_run
from mpmpc_recording.run_decoder import SCORED_TOPICS, TOPIC_TYPES
from mpmpc_recording.run_mcap import write_run_mcap

DURATION_S = 8.0
SEED = 4


def recorded_run(tmp_path, overrides):
    params = load_parameters(None, overrides)
    log = run(params, 'mpmpc', DURATION_S, SEED)
    path = tmp_path / 'run.mcap'
    write_run_mcap(str(path), params, log, run_metadata(params, 'mpmpc', 'lockstep', 'test', DURATION_S))
    return params, log, path


def test_a_changed_prediction_horizon_reaches_predictor_controller_monitor_and_reader(tmp_path):
    n_p, n_d, window = 14, 6, 9
    params, log, path = recorded_run(tmp_path, {'controller.prediction_horizon': n_p, 'predictor.method': 'ar'})
    horizon = n_d + n_p
    assert params['predictor.lag_spacing'] == 'auto'
    predictor = MotionPredictor.from_params(params)
    assert predictor.horizon == horizon and predictor.lag_spacing == (window - 1) // 2 + n_d + n_p
    controller = StabilizerController.from_params(params)
    assert controller.horizon == horizon
    assert controller.uses(np.zeros((horizon, 2))) and not controller.uses(np.zeros((16, 2)))
    # The offline run: the predictor's forecasts have H steps and the controller took them.
    assert log.forecast.shape[1] == horizon
    assert log.used_forecast.sum() > 0.5 * log.t.size

    # The launcher's monitor files the run's messages (lockstep) and decodes them into the same run.
    recording = read_recording(str(path))
    n = log.t.size
    recorder = RunRecorder(n, int(round(params['timing.sample_time_s'] * 1e9)), forecast_horizon(params),
                           lockstep=True)
    recorder.start()
    for topic in TOPIC_TYPES:
        for data in recording.topics[topic].data if topic in recording.topics else ():
            recorder.add(topic, data)
    monitored = recorder.run_log(params, 'mpmpc')
    # The reader finds the same forecasts in the file.
    read = load_run(str(path)).log
    for got in (monitored, read):
        assert got.forecast.shape == log.forecast.shape
        np.testing.assert_array_equal(got.used_forecast, log.used_forecast)
        np.testing.assert_allclose(got.forecast, log.forecast, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(got.legs, log.legs)
        np.testing.assert_array_equal(got.valve, log.valve)
    np.testing.assert_array_equal(monitored.forecast, read.forecast)


@pytest.mark.slow
def test_the_report_loads_no_node_module(tmp_path):
    _, _, path = recorded_run(tmp_path, {})
    out = tmp_path / 'report'
    probe = ('import json, sys\n'
             'from mpmpc_recording import report_cli\n'
             f'code = report_cli.main([{str(path)!r}, "--out", {str(out)!r}])\n'
             'loaded = sorted(m for m in sys.modules if m.startswith("mpmpc") and (m.endswith("_node")\n'
             '                or m.rsplit(".", 1)[-1] in ("graph_monitor", "graph_runner")))\n'
             'print(json.dumps({"code": code, "node_modules": loaded}))\n')
    done = subprocess.run([sys.executable, '-c', probe], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    result = json.loads(done.stdout.strip().splitlines()[-1])
    assert result == {'code': 0, 'node_modules': []}
    assert (out / 'metrics.json').exists()


def test_the_monitor_drops_an_unreadable_message_and_files_the_chains(tmp_path):
    """A message of a scored topic that cannot be read (a foreign publisher's) is dropped and counted,
    not filed: the chain's own message of that sample is filed when it comes, and the record holds
    no more than the run's samples however many messages come."""
    params, log, path = recorded_run(tmp_path, {})
    recording = read_recording(str(path))
    n = log.t.size
    recorder = RunRecorder(n, int(round(params['timing.sample_time_s'] * 1e9)), forecast_horizon(params),
                           lockstep=True)
    recorder.start()
    stamp = struct.pack('<iI', 0, 5 * int(round(params['timing.sample_time_s'] * 1e9)))     # sample 5's
    broken = b'\x00\x01\x00\x00' + stamp + b'\xff' * 8                                   # then no valid body
    for topic in TOPIC_TYPES:
        for data in recording.topics[topic].data if topic in recording.topics else ():
            if topic == '/hdu/leg_state' and data[4:12] == stamp:
                recorder.add(topic, broken)           # ahead of the chain's own, with its stamp
            recorder.add(topic, data)
    assert recorder.unreadable >= 1
    monitored = recorder.run_log(params, 'mpmpc')
    np.testing.assert_array_equal(monitored.legs, log.legs)


def test_lockstep_moves_the_clock_lead_samples_past_the_oldest_open_one_once_it_is_there(tmp_path):
    """The monitor's pipeline (timing.lockstep_lead_samples): the clock starts at lead and moves on
    to k + lead only once sample k, the oldest open one, is at it; so it never leads the oldest open
    sample by more than lead, moves once per lead samples, and stops at the run's last sample."""
    params, log, path = recorded_run(tmp_path, {})
    recording = read_recording(str(path))
    n = log.t.size
    dt_ns = int(round(params['timing.sample_time_s'] * 1e9))
    messages = sorted(((int.from_bytes(data[8:12], 'little') + 10**9 * int.from_bytes(data[4:8], 'little'), topic,
                        data) for topic in TOPIC_TYPES if topic in recording.topics
                       for data in recording.topics[topic].data), key=lambda m: m[0])
    for lead in (1, 2, 5):
        clock = []

        def clock_to(k, lead=lead):
            # recorder.step: the oldest sample not complete; the clock only moves once it is there.
            assert (not clock or recorder.step == clock[-1]) and k == min(recorder.step + lead, n - 1)
            clock.append(k)
        recorder = RunRecorder(n, dt_ns, forecast_horizon(params), lockstep=True, clock_to=clock_to, lead=lead)
        recorder.start()
        assert clock == [lead]
        for stamp, topic, data in messages:
            if stamp // dt_ns <= clock[-1]:              # the ship publishes the samples up to the clock
                recorder.add(topic, data)
        pending = [m for m in messages if m[0] // dt_ns > clock[-1]]
        while pending:        # what came after the clock moved (a sample's chain runs on once it starts)
            before = clock[-1]
            for _, topic, data in [m for m in pending if m[0] // dt_ns <= before]:
                recorder.add(topic, data)
            pending = [m for m in pending if m[0] // dt_ns > before]
            if clock[-1] == before:
                break
        assert clock == sorted(set(clock)) and clock[-1] == n - 1
        assert np.all(np.diff(clock[:-1]) == lead)
        # (The offline record has no leg state after its last sample: that one stays open.)
        assert recorder.samples_done == n - 1


def test_a_stalled_lockstep_sample_names_the_messages_it_waits_for(tmp_path):
    # What the launcher's stall error says: the oldest open sample's missing messages, the plant's step
    # as the leg state of the next sample.
    params, log, path = recorded_run(tmp_path, {})
    recording = read_recording(str(path))
    n = log.t.size
    dt_ns = int(round(params['timing.sample_time_s'] * 1e9))
    recorder = RunRecorder(n, dt_ns, forecast_horizon(params), lockstep=True, lead=2)
    recorder.start()
    assert recorder.waiting_for() == [f'{topic} of sample {1 if topic == "/hdu/leg_state" else 0}'
                                      for topic in ('/imu', '/ship/true_pose', '/forecast', '/predictor/state',
                                                    '/stabilizer/valve_command', '/hdu/leg_state')]
    for topic in ('/imu', '/ship/true_pose', '/stabilizer/valve_command', '/hdu/leg_state'):
        for data in recording.topics[topic].data[:40]:
            recorder.add(topic, data)
    # The forecasts and the predictor states never came: the chain stops at sample 0 and says so.
    assert recorder.samples_done == 0
    assert recorder.waiting_for() == ['/forecast of sample 0', '/predictor/state of sample 0']


def test_real_time_files_each_leg_state_under_its_own_sample_also_when_the_imu_comes_late(tmp_path):
    # Real time: the plant's tick before sample k's grid point brings it to k, and its leg state comes
    # before sample k's IMU message. After a stall of the ship, the samples it caught up on come late, in
    # a burst: each must get its own leg state, not the newest.
    params, log, path = recorded_run(tmp_path, {})
    recording = read_recording(str(path))
    dt_ns = int(round(params['timing.sample_time_s'] * 1e9))
    lead_ns = int(round(params['plant.tick_lead_s'] * 1e9))
    offset = 10**9                      # real-time stamps: positive, the legs' a tick lead before the grid

    def restamp(data, ns):
        return data[:4] + struct.pack('<iI', ns // 10**9, ns % 10**9) + data[12:]

    def stamp(data):
        return int.from_bytes(data[4:8], 'little', signed=True) * 10**9 + int.from_bytes(data[8:12], 'little')
    by_sample = {topic: {stamp(d) // dt_ns: d for d in recording.topics[topic].data}
                 for topic in ('/imu', '/ship/true_pose', '/hdu/leg_state')}
    n = 120
    recorder = RunRecorder(n, dt_ns, forecast_horizon(params), lockstep=False)
    recorder.start()
    stall = range(50, 80)

    def ship(k):
        for topic in ('/imu', '/ship/true_pose'):
            recorder.add(topic, restamp(by_sample[topic][k], offset + k * dt_ns))
    for k in range(n):
        recorder.add('/hdu/leg_state', restamp(by_sample['/hdu/leg_state'][k], offset + k * dt_ns - lead_ns))
        if k in stall:
            continue
        if k == stall.stop:
            for late in stall:
                ship(late)
        ship(k)
    np.testing.assert_array_equal(recorder.samples.legs[:n], log.legs[:n])


def test_real_time_samples_the_controller_ran_as_mpc_did_not_use_their_recorded_forecast(tmp_path):
    """In real time a late forecast is recorded all the same: the samples the controller's reports name
    (fallback_stamps_ns, through NodeReports) are scored as traditional MPC, and only those."""
    params, log, path = recorded_run(tmp_path, {})
    recording = read_recording(str(path))
    dt_ns = int(round(params['timing.sample_time_s'] * 1e9))
    offset = 10**9
    first, n = 300, 40
    recorder = RunRecorder(n, dt_ns, forecast_horizon(params), lockstep=False)
    reports = NodeReports(params['timing.sample_time_s'], dt_ns, fell_back=recorder.fell_back)
    recorder.start()
    for topic in SCORED_TOPICS:
        for data in recording.topics[topic].data:
            ns = int.from_bytes(data[4:8], 'little', signed=True) * 10**9 + int.from_bytes(data[8:12], 'little')
            if first <= ns // dt_ns < first + n:              # past the predictor's warm-up
                recorder.add(topic, data[:4] + struct.pack('<iI', (offset + ns) // 10**9, (offset + ns) % 10**9)
                             + data[12:])
    before = recorder.run_log(params, 'mpmpc').used_forecast.copy()
    assert before.all()                                        # a forecast recorded for every sample
    reports.add('stabilizer_controller',
                {'fallback_stamps_ns': f'{offset + (first + 31) * dt_ns} -5 x {offset + (first + 33) * dt_ns}'}, 0,
                False)                                         # what is not a stamp is left out
    used = recorder.run_log(params, 'mpmpc').used_forecast
    assert np.flatnonzero(before & ~used).tolist() == [31, 33]
