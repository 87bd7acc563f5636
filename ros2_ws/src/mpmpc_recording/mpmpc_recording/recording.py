"""A recorded graph run read back as the offline simulator's ``RunLog``, with what was lost.

Samples are found by header stamp as the graph monitor files them: in lockstep
sample k is stamped k * dt (the leg state of k is y(k)); in real time the IMU
samples are numbered in order, the chain's answers carry their stamps, and the
newest leg state received before the next IMU sample stands for the sample.
The run is every sample from the first complete one to the planned end (or the
last recorded one); samples that lack a needed message are gaps, left out of
the scores and reported, and what a truncated file lacks is reported against
the planned length in the metadata.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.serialization import deserialize_message

from mpmpc_analysis.offline_sim import STAGES, RunLog
from mpmpc_common.cdr_codec import header_stamp_ns
from mpmpc_common.parameters import ParameterError, forecast_horizon, load_parameters, validate
from mpmpc_common.ros_interface import DIAGNOSTICS, IMU, LEG_STATE, SHIP_TRUE_POSE
from mpmpc_recording.mcap_log import END, PARAMS, RUN, Recording, RecordingError, read_recording, type_name
from mpmpc_recording.run_decoder import (
    SCORED_TOPICS,
    TOPIC_TYPES,
    UnreadableMessage,
    decode_samples,
    fallback_stamps,
    imu_roll_pitch,
    pose_roll_pitch,
    run_log,
)

SEA_TOPICS = (IMU, SHIP_TRUE_POSE)
NODE_OF_STAGE = {'predictor': 'predictor', 'controller': 'stabilizer_controller', 'plant': 'hdu_plant'}


@dataclass
class RecordedRun:
    """One recording as a run.

    Attributes
    ----------
    log : RunLog
        The samples from the first complete one on; those of a gap are NaN where a message is
        missing, and their leg lengths are NaN, so no score counts them.
    expected_samples : int or None
        The planned length (metadata), when known.
    gaps : list of (int, int)
        (first sample, length) of each stretch of incomplete samples inside the run, in log indices.
    node_values : dict
        Each node's last ``/diagnostics`` key values.
    wall_s : float or None
        Wall time the recorder saw the run take (first to last IMU sample).
    """

    path: str
    params: dict
    mode: str
    seed: int
    clock: str
    log: RunLog
    expected_samples: int | None
    gaps: list[tuple[int, int]]
    recording: Recording
    node_values: dict = field(default_factory=dict)
    wall_s: float | None = None
    notes: list[str] = field(default_factory=list)

    @property
    def samples(self) -> int:
        """Samples of the run, gaps included."""
        return self.log.t.size

    @property
    def scored_samples(self) -> int:
        return self.samples - sum(length for _, length in self.gaps)

    @property
    def whole(self) -> bool:
        """Every planned sample is there and complete (when the plan is known)."""
        planned = self.expected_samples or self.samples
        return not self.gaps and self.samples >= planned

    def loss(self) -> dict:
        """The ``recording`` entry of a report: file state and samples recovered vs planned."""
        rec = self.recording
        out = {'file': self.path, 'clock': self.clock, 'controller_mode': self.mode, **rec.loss(),
               'samples': self.samples, 'scored_samples': self.scored_samples,
               'expected_samples': self.expected_samples,
               'gaps': [{'first_sample': self.gaps_start + k, 'samples': n} for k, n in self.gaps]}
        if self.expected_samples:
            out['lost_samples'] = max(0, self.expected_samples - self.scored_samples)
        return out

    @property
    def gaps_start(self) -> int:
        """Sample number of the run's first sample (log index 0)."""
        return int(round(self.log.t[0] / self.params['timing.sample_time_s'])) if self.samples else 0

    def loss_text(self) -> str:
        """One paragraph: complete, or how the file ends and how much of the run was lost."""
        rec = self.recording
        dt = self.params['timing.sample_time_s']
        total = sum(rec.counts.values())
        if self.expected_samples:
            got = (f'{self.samples} of {self.expected_samples} planned samples '
                   f'({self.samples * dt:.2f} of {self.expected_samples * dt:.2f} s)')
        else:
            got = f'{self.samples} samples ({self.samples * dt:.2f} s; planned length unknown)'
        missing = max(0, self.expected_samples - self.samples) if self.expected_samples else 0
        if rec.complete:
            text = f'complete file: {rec.chunks} chunks, {total} messages; {got}'
            if missing:
                text += f'; {missing} planned samples are missing (the recorder joined late or the run was cut short)'
        else:
            tail = (f'the {rec.discarded_bytes} bytes after them (an unfinished record) are discarded'
                    if rec.discarded_bytes else 'it ends after a complete record')
            text = (f'TRUNCATED file, not finished by its writer ({rec.stop_reason}): read {rec.chunks} complete '
                    f'chunks, {total} messages, {rec.read_bytes} bytes; {tail}; recovered {got}')
            if self.expected_samples:
                text += f'; {missing} planned samples are missing'
        if self.gaps:
            where = ', '.join(f'{n} from sample {self.gaps_start + k}' for k, n in self.gaps[:5])
            more = f' and {len(self.gaps) - 5} more' if len(self.gaps) > 5 else ''
            text += (f'; {self.samples - self.scored_samples} incomplete samples in {len(self.gaps)} gaps '
                     f'({where}{more}) are not scored')
        return text + '.'


def _params(rec: Recording, notes: list[str]) -> dict:
    stored = rec.metadata.get(PARAMS)
    if not stored:
        notes.append('no parameters recorded: the defaults are assumed')
        return load_parameters()
    try:
        return validate({k: json.loads(v) for k, v in stored.items()})
    except (ParameterError, ValueError) as exc:
        raise RecordingError(f'{rec.path}: recorded parameters unusable: {exc}') from None


def _stamps(data: list[bytes]) -> np.ndarray:
    return np.fromiter((header_stamp_ns(d) for d in data), dtype=np.int64, count=len(data))


def _decoded(path: str, topic: str, read: Callable[[bytes], Any], data: bytes) -> Any:
    """``read(data)``, or a RecordingError naming the file and topic of a message that cannot be read."""
    try:
        return read(data)
    except (ValueError, KeyError, IndexError, RuntimeError) as exc:     # RuntimeError: rclpy's deserializer
        raise RecordingError(f'{path}: a {topic} message cannot be read: {exc}') from None


def _diagnostics(rec: Recording) -> tuple[dict, list[int]]:
    """Each node's last report, and the stamps of every sample the controller reported it ran as
    traditional MPC in MPMPC."""
    values: dict[str, dict[str, str]] = {}
    fell_back: list[int] = []
    log = rec.topics.get(DIAGNOSTICS)
    for data in (log.data if log else ()):
        for status in deserialize_message(data, DiagnosticArray).status:
            node = status.name.rsplit('/', 1)[-1]
            values[node] = {kv.key: kv.value for kv in status.values}
            if node == 'stabilizer_controller':
                fell_back += fallback_stamps(values[node])
    return values, fell_back


def _samples_of(stamps: np.ndarray, position: dict[int, int] | None, dt_ns: int) -> np.ndarray:
    """The sample index of each message stamp: lockstep (``position`` None) stamp / dt; real time the IMU
    sample's, ``position`` mapping IMU stamps to samples (-1: none)."""
    if position is None:
        return np.rint(stamps / dt_ns).astype(np.int64)
    return np.array([position.get(int(s), -1) for s in stamps.tolist()], dtype=np.int64)


def _reported_modes(rec: Recording) -> list[str]:
    """The modes the controller named in its ``/diagnostics`` reports, in the order first named."""
    modes: list[str] = []
    log = rec.topics.get(DIAGNOSTICS)
    for data in (log.data if log else ()):
        for status in deserialize_message(data, DiagnosticArray).status:
            if status.name.rsplit('/', 1)[-1] == 'stabilizer_controller':
                mode = next((kv.value for kv in status.values if kv.key == 'mode'), None)
                if mode is not None and mode not in modes:
                    modes.append(mode)
    return modes


def _mode(rec: Recording, notes: list[str] | None = None, required: bool = True) -> str | None:
    """The run's controller mode, read from the recording: what the controller reported on ``/diagnostics``,
    else the metadata's; never assumed.

    Raises
    ------
    RecordingError
        The controller reported two modes (the file holds two runs), or (``required``, with ``notes``)
        neither the controller nor the metadata names one; else None is returned then.
    """
    reported = _reported_modes(rec)
    meta = rec.metadata.get(RUN, {}).get('controller_mode')
    if len(reported) > 1:
        raise RecordingError(f'{rec.path}: the controller reported {" and ".join(reported)}: the file holds more '
                             'than one run (record each run to a file of its own: mpmpc-record splits them)')
    if reported:
        if meta and meta != reported[0] and notes is not None:
            notes.append(f'the metadata says controller {meta}, the controller reported {reported[0]}: '
                         f'scored as {reported[0]}')
        return reported[0]
    if meta:
        return meta
    if notes is None or not required:
        return None
    raise RecordingError(f'{rec.path}: no controller mode recorded (no mpmpc.run controller_mode and no report '
                         'of the controller on /diagnostics): give it to mpmpc-record with --controller')


def _sample_index(rec: Recording, lockstep: bool,
                  dt_ns: int) -> tuple[dict[str, np.ndarray], int, dict[int, int] | None]:
    """Per needed topic, the sample index of each message (-1: none); the number of samples; real time, the
    IMU stamps' samples (:func:`_samples_of`'s ``position``)."""
    stamps = {t: _stamps(rec.topics[t].data) for t in SCORED_TOPICS}
    if lockstep:
        index = {t: _samples_of(s, None, dt_ns) for t, s in stamps.items()}
        n = int(index[IMU].max()) + 1
        return index, n, None
    imu = stamps[IMU]
    position = {int(s): i for i, s in enumerate(imu.tolist())}
    index = {t: _samples_of(stamps[t], position, dt_ns) for t in SCORED_TOPICS if t != LEG_STATE}
    # Per sample: which leg state. A plant tick before sample k's grid point brings the legs to sample k
    # (as the launcher files them); a sample no tick came for has the newest stamped before it.
    legs = stamps[LEG_STATE]
    per_sample = np.searchsorted(legs, imu, side='right') - 1
    brought_to = np.array([position.get(int(s), -1) for s in (-(-legs // dt_ns) * dt_ns).tolist()], dtype=np.int64)
    ticks = np.nonzero(brought_to >= 0)[0]
    per_sample[brought_to[ticks]] = ticks
    index[LEG_STATE] = per_sample
    return index, imu.size, position


def check_topic_types(rec: Recording) -> None:
    """A RecordingError naming the first graph topic recorded with another message type than the graph's."""
    for topic, log in rec.topics.items():
        expected = TOPIC_TYPES.get(topic)
        if expected is not None and log.type_name != type_name(expected):
            raise RecordingError(f'{rec.path}: {topic} carries {log.type_name}, not {type_name(expected)}: '
                                 'not a recording of the mpmpc graph')


def load_run(path: str) -> RecordedRun:
    """Read ``path`` into a :class:`RecordedRun`.

    Raises
    ------
    RecordingError
        Not MCAP, nothing recoverable, or a needed topic has no message.
    """
    rec = read_recording(path, SCORED_TOPICS + (DIAGNOSTICS,))
    check_topic_types(rec)
    missing = [t for t in SCORED_TOPICS if t not in rec.topics or not rec.topics[t].data]
    if missing:
        raise RecordingError(f'{path}: no messages on {", ".join(missing)} (a recording of the mpmpc graph '
                             f'needs {", ".join(SCORED_TOPICS)})')
    notes: list[str] = []
    params = _params(rec, notes)
    run_meta = rec.metadata.get(RUN, {})
    node_values, fell_back = _diagnostics(rec)
    mode = _mode(rec, notes, required=False)      # unknown: refused once the messages are known to be readable
    params = dict(params, **{'controller.mode': mode})
    clock = run_meta.get('clock', 'realtime')
    lockstep = clock == 'lockstep'
    dt = params['timing.sample_time_s']
    dt_ns = int(round(dt * 1e9))
    index, n, position = _sample_index(rec, lockstep, dt_ns)
    expected = int(run_meta['n_steps']) if 'n_steps' in run_meta else None

    messages = {}
    for topic in SCORED_TOPICS:
        ks, data = index[topic].tolist(), rec.topics[topic].data
        if topic == LEG_STATE and not lockstep:       # ks: per sample, which message
            messages[topic] = [(k, data[j]) for k, j in enumerate(ks) if j >= 0]
        else:
            messages[topic] = list(zip(ks, data))
    try:
        samples = decode_samples(messages, n, forecast_horizon(params))
    except UnreadableMessage as exc:
        raise RecordingError(f'{path}: {exc}') from None
    if mode is None:
        _mode(rec, notes)                             # raises: no mode recorded

    complete = samples.received.all(axis=0)
    if not complete.any():
        raise RecordingError(f'{path}: no sample has all of {", ".join(SCORED_TOPICS)}: nothing to score')
    first = int(np.argmax(complete))
    last = n if expected is None else min(n, first + expected)      # the planned run ends here
    end = last - int(np.argmax(complete[first:last][::-1]))         # after the last complete sample
    incomplete = ~complete[first:end]
    samples.legs[first:end][incomplete] = np.nan        # a sample that lacks a message is not scored
    edges = np.flatnonzero(np.diff(np.concatenate(([0], incomplete.astype(np.int8), [0]))))
    gaps = [(int(a), int(b - a)) for a, b in zip(edges[::2], edges[1::2])]
    if first:
        notes.append(f'the first {first} samples lack some topics (the recorder joined late, or the chain was '
                     f'not running yet) and are not scored')
    end_meta = rec.metadata.get(END, {})
    wall_s = None
    if end_meta.get('first_imu_wall_ns') and int(end_meta['last_imu_wall_ns']) > int(end_meta['first_imu_wall_ns']):
        wall_s = (int(end_meta['last_imu_wall_ns']) - int(end_meta['first_imu_wall_ns'])) / 1e9
    log = run_log(params, mode, samples, slice(first, end), wall_s or 0.0)
    # A late forecast is recorded all the same: the samples the controller ran as traditional MPC, it says.
    ks = _samples_of(np.array(fell_back, dtype=np.int64), position, dt_ns)
    ks = ks[(ks >= first) & (ks < end)] - first
    log.used_forecast[ks] = False
    return RecordedRun(path, params, mode, int(params['sea.seed']), clock, log, expected, gaps, rec,
                       node_values, wall_s, notes)


def recorded_timing(runs: list[RecordedRun]) -> dict:
    """``mpmpc-sim``'s timing section from the nodes' last step-time reports in ``/diagnostics``."""
    def stage_values(key):
        out = {}
        for stage in STAGES:
            values = [float(r.node_values.get(NODE_OF_STAGE[stage], {}).get(key, 'nan')) for r in runs]
            finite = [v for v in values if math.isfinite(v)]
            out[stage] = max(finite) if finite else None
        return out
    walls = [r.wall_s for r in runs]
    simulated = sum(r.samples * r.params['timing.sample_time_s'] for r in runs)
    factor = simulated / sum(walls) if all(w for w in walls) else None
    return {'realtime_factor': factor, 'step_us_p50': stage_values('step_us_p50'),
            'step_us_p99': stage_values('step_us_p99')}


def recorded_sea(path: str) -> tuple[dict, str, np.ndarray, np.ndarray]:
    """Parameters, recorded controller mode, true and measured (roll, pitch) of a recording.

    Only the IMU and the true ship pose are needed (what ``mpmpc-replay
    --rerun`` feeds through the loop again); samples run from the first with
    both to the first without.
    """
    rec = read_recording(path, SEA_TOPICS + (DIAGNOSTICS,))
    check_topic_types(rec)
    missing = [t for t in SEA_TOPICS if t not in rec.topics or not rec.topics[t].data]
    if missing:
        raise RecordingError(f'{path}: no messages on {", ".join(missing)}: no sea to rerun')
    params = _params(rec, [])
    run_meta = rec.metadata.get(RUN, {})
    dt_ns = int(round(params['timing.sample_time_s'] * 1e9))
    imu_stamps = _stamps(rec.topics[IMU].data)
    pose_by_stamp = {int(s): d for s, d in zip(_stamps(rec.topics[SHIP_TRUE_POSE].data).tolist(),
                                               rec.topics[SHIP_TRUE_POSE].data)}
    if run_meta.get('clock') == 'lockstep':
        order = np.argsort(imu_stamps, kind='stable')
        imu_stamps = imu_stamps[order]
        imu_data = [rec.topics[IMU].data[i] for i in order]
        expected_k = np.arange(imu_stamps.size) * dt_ns
        ok = imu_stamps == expected_k
        count = int(np.argmin(ok)) if not ok.all() else ok.size
    else:
        imu_data, count = rec.topics[IMU].data, imu_stamps.size
    truth, measured = [], []
    for stamp, data in zip(imu_stamps[:count].tolist(), imu_data[:count]):
        pose = pose_by_stamp.get(stamp)
        if pose is None:
            break
        measured.append(_decoded(path, IMU, imu_roll_pitch, data))
        truth.append(_decoded(path, SHIP_TRUE_POSE, pose_roll_pitch, pose))
    if not truth:
        raise RecordingError(f'{path}: no IMU sample with its true ship pose: no sea to rerun')
    return params, _mode(rec) or 'unknown', np.array(truth), np.array(measured)
