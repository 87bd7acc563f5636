"""What a recording of the graph holds and how each message is written (no rclpy).

:class:`GraphRecording` writes serialized messages through :mod:`mpmpc_recording.mcap_log`. Log time
is the arrival time on the wall clock, or with sim time the latest ``/clock`` value (what a lockstep
graph runs on) shifted to the run's start on the wall clock, so a viewer shows real dates, not 1970
(``mpmpc.run`` metadata: ``log_time_offset_ns``); publish time is the message's header stamp. With
the run's parameters it writes ``/tf`` (one per displayed sample, from the ship's and the
platform's poses) and, before the first, ``/tf_static``, as tf2_msgs/TFMessage with its full schema
text (tf2_msgs has no Python wheel to subscribe with; :mod:`mpmpc_recording.scene` names the frames).
"""
from __future__ import annotations

import json
import os
import platform
import subprocess
import time
from importlib import metadata as importlib_metadata
from typing import Callable, Mapping

from mpmpc_common.cdr_codec import encode_tf_message, header_stamp_ns, read_diagnostic_values, read_pose_stamped
from mpmpc_common.command_auth import claimed_epoch
from mpmpc_common.ros_interface import (
    CLOCK,
    DIAGNOSTICS,
    FORECAST,
    IMU,
    LEG_STATE,
    PLATFORM_POSE,
    SHIP_TRUE_POSE,
)
from mpmpc_recording.mcap_log import END, PARAMS, RUN, SOFTWARE, McapLogWriter, message_definition, qos_profiles_yaml
from mpmpc_recording.scene import PLATFORM, SHIP, PoseFrames, Transform, static_transforms

MARKERS = '/visualization/markers'      # visualization_msgs/MarkerArray of mpmpc-visualizer
LEG_ERROR = '/visualization/leg_error'  # sensor_msgs/JointState of mpmpc-visualizer: tracking errors [m]
TF, TF_STATIC = '/tf', '/tf_static'
TF_TYPE = 'tf2_msgs/msg/TFMessage'
TF_MSG_TEXT = 'geometry_msgs/TransformStamped[] transforms\n'      # tf2_msgs/msg/TFMessage.msg
TF_QOS = {'history': 'keep_last', 'depth': 100, 'reliability': 'reliable', 'durability': 'volatile',
          'liveliness': 'automatic'}
TF_STATIC_QOS = dict(TF_QOS, depth=1, durability='transient_local')
# What carries its publisher's epoch at the end of its frame id (the valve commands, also signed, go with the
# newest run: a run's graph is gone before the next one starts).
SIGNED_TOPICS = (IMU, SHIP_TRUE_POSE, FORECAST, LEG_STATE, PLATFORM_POSE)


def qos_dict(qos) -> dict:
    """An rclpy QoS profile in the terms of :func:`mcap_log.qos_profiles_yaml`."""
    def duration(d):
        ns = d.nanoseconds
        return {'sec': ns // 1_000_000_000, 'nsec': ns % 1_000_000_000}
    return {'history': qos.history.name.lower(), 'depth': qos.depth, 'reliability': qos.reliability.name.lower(),
            'durability': qos.durability.name.lower(), 'deadline': duration(qos.deadline),
            'lifespan': duration(qos.lifespan), 'liveliness': qos.liveliness.name.lower(),
            'liveliness_lease_duration': duration(qos.liveliness_lease_duration),
            'avoid_ros_namespace_conventions': qos.avoid_ros_namespace_conventions}


def package_version(distribution: str) -> str:
    try:
        return importlib_metadata.version(distribution)
    except importlib_metadata.PackageNotFoundError:
        return 'unknown'


def software_versions() -> dict[str, str]:
    """Versions of what produced a recording (git commit when run from a checkout)."""
    try:
        commit = subprocess.run(['git', 'rev-parse', 'HEAD'], cwd=os.path.dirname(__file__), capture_output=True,
                                text=True, timeout=5).stdout.strip() or 'unknown'
    except (OSError, subprocess.SubprocessError):
        commit = 'unknown'
    return {'mpmpc_bringup': package_version('mpmpc_bringup'), 'git_commit': commit,
            'rclpy': package_version('rclpy'), 'mcap': package_version('mcap'), 'python': platform.python_version(),
            'ros_distro': 'jazzy', 'rmw_implementation': os.environ.get('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')}


def run_metadata(params: Mapping, mode: str | None, clock: str, recorder: str, duration_s: float | None = None,
                 processes: str | None = None) -> dict[str, dict[str, str]]:
    """Metadata records of a recorded run: run settings, the full parameter set, software.

    Parameter values are JSON, so floats read back exactly. Without ``mode``
    a reader takes the mode the controller reports on ``/diagnostics``.
    """
    dt = params['timing.sample_time_s']
    start_ns = time.time_ns()
    run = {'seed': str(params['sea.seed']), 'clock': clock, 'sample_time_s': repr(dt), 'recorder': recorder,
           'start_time_unix_ns': str(start_ns)}
    if clock == 'lockstep':
        # Log times are /clock (from 0) plus the run's start, in whole seconds.
        run['log_time_offset_ns'] = str(start_ns // 1_000_000_000 * 1_000_000_000)
    if mode is not None:
        run['controller_mode'] = mode
        params = dict(params, **{'controller.mode': mode})
    if duration_s is not None:
        run['duration_s'] = repr(float(duration_s))
        run['n_steps'] = str(int(round(duration_s / dt)))
    if processes is not None:
        run['processes'] = processes
    return {RUN: run, PARAMS: {k: json.dumps(v) for k, v in params.items()}, SOFTWARE: software_versions()}


def record_paths(path: str, modes: tuple[str, ...]) -> dict[str, str]:
    """One file per run: ``path`` itself for one mode, else its stem + ``_<mode>`` + extension."""
    if len(modes) == 1:
        return {modes[0]: path}
    stem, ext = os.path.splitext(path)
    return {mode: f'{stem}_{mode}{ext or ".mcap"}' for mode in modes}


def writable(path: str) -> bool:
    directory = os.path.dirname(os.path.abspath(path))
    return os.path.isdir(directory) and os.access(directory, os.W_OK)


def tf_tuples(transforms: list[Transform]) -> list[tuple]:
    """Transforms as :func:`mpmpc_common.cdr_codec.encode_tf_message` takes them."""
    return [(t.parent, t.child, t.translation, t.rotation) for t in transforms]


class GraphRecording:
    """Writes the messages of ``topics`` to ``path`` as they come, until :meth:`close`.

    Parameters
    ----------
    path : str
        The MCAP file to write.
    topics : mapping topic -> (type name 'pkg/msg/Name', message definition text)
        What may be recorded.
    offered_qos : callable
        ``offered_qos(topic) -> list of dict`` (:func:`qos_dict`): the QoS its publishers offer, read
        when its first message comes (as rosbag2 does).
    metadata : mapping name -> {key: value}, optional
        Metadata records written at the start.
    sim_time : bool
        Log times from ``/clock`` (plus ``log_time_offset_ns`` of the metadata) instead of the wall clock.
    params : mapping, optional
        The run's parameters; with them ``/tf`` and ``/tf_static`` are written.
    """

    def __init__(self, path: str, topics: Mapping[str, tuple[str, str]], offered_qos: Callable[[str], list[dict]],
                 metadata: Mapping[str, Mapping[str, str]] | None = None, sim_time: bool = False,
                 params: Mapping | None = None):
        self.topics, self.offered_qos = dict(topics), offered_qos
        self.log = McapLogWriter(path, f'mpmpc-record {package_version("mpmpc_bringup")}')
        for name, data in (metadata or {}).items():
            self.log.add_metadata(name, data)
        self.log_metadata_run = dict((metadata or {}).get(RUN, {}))
        self.sim_time = sim_time
        self.clock_ns = 0                       # sim time: the latest /clock
        self.offset_ns = int((metadata or {}).get(RUN, {}).get('log_time_offset_ns', 0)) if sim_time else 0
        self.channels: dict[str, int] = {}
        self.counts = {t: 0 for t in topics}
        self.first_wall_ns = self.last_wall_ns = 0
        self.frames = None
        if params is not None:
            depth = params['ship.rotation_centre_depth_m']
            self.frames = PoseFrames(depth, params['timing.sample_time_s'])
            tf_definition = message_definition(TF_TYPE, text=TF_MSG_TEXT)
            self.tf_channel = self.log.add_channel(TF, TF_TYPE, tf_definition, qos_profiles_yaml([TF_QOS]))
            self.tf_static = (self.log.add_channel(TF_STATIC, TF_TYPE, tf_definition,
                                                   qos_profiles_yaml([TF_STATIC_QOS])), static_transforms(depth))
            self.counts.update({TF: 0, TF_STATIC: 0})

    def channel(self, topic: str) -> int:
        """Register ``topic`` at its first message, with the QoS its publishers offer."""
        type_name, definition = self.topics[topic]
        cid = self.log.add_channel(topic, type_name, definition, qos_profiles_yaml(self.offered_qos(topic)))
        self.channels[topic] = cid
        return cid

    def write(self, topic: str, data: bytes, wall_ns: int) -> None:
        """A serialized message of ``topic`` that came at ``wall_ns`` (Unix time [ns])."""
        if self.log.closed:
            return
        # rosgraph_msgs/Clock starts with a Time too: same layout; a MarkerArray starts with its count.
        stamp = header_stamp_ns(data) if topic != MARKERS else None
        if topic == CLOCK:
            self.clock_ns = stamp
        elif topic == IMU:
            self.first_wall_ns = self.first_wall_ns or wall_ns
            self.last_wall_ns = wall_ns
        cid = self.channels.get(topic)
        if cid is None:
            cid = self.channel(topic)
        log_ns = self.offset_ns + self.clock_ns if self.sim_time else wall_ns
        self.log.write(cid, log_ns, log_ns if stamp is None else stamp, data)
        self.counts[topic] += 1
        if self.frames is not None and topic in (SHIP_TRUE_POSE, PLATFORM_POSE):
            self.write_frames(SHIP if topic == SHIP_TRUE_POSE else PLATFORM, stamp, data, log_ns)

    def write_frames(self, which: str, stamp: int, data: bytes, log_ns: int) -> None:
        """``/tf`` of a sample once both its poses are in; ``/tf_static`` before the first."""
        try:
            pose = read_pose_stamped(data)[2]
        except ValueError:
            return                              # the report counts a malformed message; no frame of it
        transforms = self.frames.add(which, stamp, pose)
        if transforms is None:
            return
        stamp = self.frames.sample_stamp(stamp)     # real time: the ship's, not the plant tick's
        if self.tf_static is not None:
            channel, static = self.tf_static
            self.log.write(channel, log_ns, stamp, encode_tf_message(stamp, tf_tuples(static)))
            self.counts[TF_STATIC] += 1
            self.tf_static = None
        self.log.write(self.tf_channel, log_ns, stamp, encode_tf_message(stamp, tf_tuples(transforms)))
        self.counts[TF] += 1

    def flush_if_old(self) -> None:
        """Close the open chunk once it is old (``McapLogWriter.flush_if_old``; a timer calls it)."""
        if not self.log.closed:
            self.log.flush_if_old()

    def close(self, final_metadata: Mapping[str, Mapping[str, str]] | None = None) -> None:
        """Finish the file: ``final_metadata`` records, last chunk, message counts, summary."""
        if self.log.closed:
            return
        self.log.close({**(final_metadata or {}),
                        END: {'messages': json.dumps(self.counts),
                              'first_imu_wall_ns': str(self.first_wall_ns),
                              'last_imu_wall_ns': str(self.last_wall_ns)}})


MODES = ('mpc', 'mpmpc')
LATE_IMU_MAX = 10       # more of an earlier run's /imu after a later one began: two ship sources at once
CONTROLLER_NODE = b'stabilizer_controller'


def controller_mode(data: bytes) -> str | None:
    """The mode a serialized ``/diagnostics`` report of the controller names, else None."""
    if CONTROLLER_NODE not in data:
        return None
    try:
        mode = read_diagnostic_values(data).get('mode')
    except ValueError:
        return None
    return mode if mode in MODES else None


class RunFiles:
    """``mpmpc-record``'s file(s): one :class:`GraphRecording` per run of the graph it sees.

    The launcher runs ``--controller both`` as two graphs, one after the other; each node start signs
    its chain messages with a new random epoch (:mod:`mpmpc_common.command_auth`), so a ship's ``/imu``
    of an epoch not seen before begins a new run. A signed message goes to the run its (topic, epoch)
    first came in (a late message of the previous run to that run's file), anything else (unsigned,
    ``/diagnostics``, ``/clock``, the visualizer's) to the newest run. The next run's controller reports
    on ``/diagnostics`` before its ship's first sample: a report of another mode than the newest run's
    begins the next run too (its ``/imu`` epoch then joins it). One run is written to ``path``;
    with a second, each run is ``<stem>_<mode><ext>`` as ``mpmpc-launch --record`` names them (the
    mode the run's controller reports on ``/diagnostics``; ``<stem>_run<k>`` until it is known, or if
    two runs had the same mode), renamed as soon as it is known, and each file's ``mpmpc.run``
    metadata is given that mode when it is finished. An ``/imu`` epoch of an earlier run that comes
    again (``LATE_IMU_MAX`` times) after a later one began is two ship sources at once, not runs one
    after another: noted in :attr:`problems` (another graph on the domain, or a forger).

    Parameters are those of :class:`GraphRecording`; ``metadata``'s ``mpmpc.run`` gets a new start
    time (and lockstep log-time offset) for each run after the first.
    """

    def __init__(self, path: str, topics: Mapping[str, tuple[str, str]], offered_qos: Callable[[str], list[dict]],
                 metadata: Mapping[str, Mapping[str, str]] | None = None, sim_time: bool = False,
                 params: Mapping | None = None, now_ns: Callable[[], int] = time.time_ns):
        self.path, self.topics, self.offered_qos = path, topics, offered_qos
        self.sim_time, self.params = sim_time, params
        self.metadata = {k: dict(v) for k, v in (metadata or {}).items()}
        self.now_ns = now_ns
        self.fixed_mode = self.metadata.get(RUN, {}).get('controller_mode')     # given on the command line
        self.runs: list[GraphRecording] = []
        self.paths: list[str] = []
        self.modes: list[str | None] = []
        self.imu_epochs: list[bytes | None] = []
        self.epoch_run: dict[tuple[str, bytes], int] = {}
        self.problems: list[str] = []
        self.late_imu = 0                       # /imu of an earlier run's epoch after a later one began
        self._open(None)

    def _open(self, imu_epoch: bytes | None) -> None:
        meta = {k: dict(v) for k, v in self.metadata.items()}
        if self.runs and RUN in meta:           # a later run: its own start
            start = self.now_ns()
            meta[RUN]['start_time_unix_ns'] = str(start)
            if 'log_time_offset_ns' in meta[RUN]:
                meta[RUN]['log_time_offset_ns'] = str(start // 1_000_000_000 * 1_000_000_000)
        k = len(self.runs)
        path = self.path if k == 0 else self._name(k, None)
        self.runs.append(GraphRecording(path, self.topics, self.offered_qos, meta, self.sim_time, self.params))
        self.paths.append(path)
        self.modes.append(self.fixed_mode)
        self.imu_epochs.append(imu_epoch)
        if k == 1:
            self._rename(0)                     # the first run is no longer the only one

    def _name(self, k: int, mode: str | None) -> str:
        stem, ext = os.path.splitext(self.path)
        ext = ext or '.mcap'
        if mode is not None and sum(m == mode for m in self.modes) <= 1:
            return f'{stem}_{mode}{ext}'
        return f'{stem}_run{k + 1}' + (f'_{mode}' if mode else '') + ext

    def _rename(self, k: int) -> None:
        if len(self.runs) < 2:
            return
        target = self._name(k, self.modes[k])
        if target != self.paths[k]:
            os.replace(self.paths[k], target)   # the writer keeps its open file
            self.paths[k] = target

    def flush_if_old(self) -> None:
        """Close each open file's chunk once it is old (``McapLogWriter.flush_if_old``)."""
        for run in self.runs:
            run.flush_if_old()

    @property
    def counts(self) -> dict[str, int]:
        """Messages written, by topic, over all runs."""
        total: dict[str, int] = {}
        for run in self.runs:
            for topic, n in run.counts.items():
                total[topic] = total.get(topic, 0) + n
        return total

    def run_of(self, topic: str, data: bytes) -> int:
        """The index of the run a serialized message of ``topic`` belongs to (a new ``/imu`` epoch opens one)."""
        newest = len(self.runs) - 1
        if topic == DIAGNOSTICS:
            # The next run's controller reports before its ship's first sample: another mode begins a run.
            mode = controller_mode(data)
            if mode is not None and self.modes[newest] not in (None, mode) and self.fixed_mode is None:
                self._open(None)
                newest += 1
        epoch = claimed_epoch(data) if topic in SIGNED_TOPICS else None
        if epoch is None:
            return newest
        k = self.epoch_run.get((topic, epoch))
        if k is not None:
            if topic == IMU and k != newest:
                self.late_imu += 1
            if self.late_imu == LATE_IMU_MAX and not self.problems:
                self.problems.append(f'two /imu sources at once (epochs {self.imu_epochs[k].decode()} and '
                                     f'{self.imu_epochs[newest].decode()}): not runs one after another')
            return k
        if topic == IMU and self.imu_epochs[newest] is not None:
            self._open(epoch)
            newest += 1
        elif topic == IMU:
            self.imu_epochs[newest] = epoch
        self.epoch_run[(topic, epoch)] = newest
        return newest

    def write(self, topic: str, data: bytes, wall_ns: int) -> None:
        """A serialized message of ``topic`` that came at ``wall_ns``, into its run's file."""
        k = self.run_of(topic, data)
        self.runs[k].write(topic, data, wall_ns)
        if topic == DIAGNOSTICS and self.modes[k] is None:
            mode = controller_mode(data)
            if mode is not None:
                self.modes[k] = mode
                self._rename(k)

    def close(self) -> None:
        """Finish every run's file, its ``mpmpc.run`` metadata with the controller's mode."""
        for run, mode in zip(self.runs, self.modes):
            final = {}
            if mode is not None and RUN in self.metadata:
                final[RUN] = dict(run.log_metadata_run, controller_mode=mode)
            run.close(final)
