"""Start the four-node graph (one process each, or composed in one), run it, stop it.

There is no ``ros2 launch`` in the PyPI wheels, so this is the launcher's
engine; ``mpmpc-launch`` and the integration tests both use it.
"""
from __future__ import annotations

import ctypes
import gc
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from contextlib import ExitStack
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence

import rclpy
import yaml
from rclpy.context import Context
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future

from mpmpc_analysis.offline_sim import RunLog
from mpmpc_bringup.graph_monitor import GraphMonitor
from mpmpc_bringup.node_reports import STEADY_WAIT_S
from mpmpc_bringup.ros_domains import reserved_domain
from mpmpc_common.blas import single_threaded_blas
from mpmpc_common.command_auth import KEY_FD_ENV, KEY_PARAMETER, CommandKey, key_pipe, new_key
from mpmpc_common.node_runtime import (
    DIAGNOSTICS_PERIOD_S,
    died_text,
    freeze_startup_heap,
    make_executor,
    node_of_exception,
)
from mpmpc_common.parameters import nest
from mpmpc_controller.controller_node import ControllerNode
from mpmpc_plant.plant_node import PlantNode
from mpmpc_predictor.predictor_node import PredictorNode
from mpmpc_ship_sim.ship_sim_node import ShipSimNode

NODES = ((ShipSimNode, 'mpmpc_ship_sim.ship_sim_node'), (PredictorNode, 'mpmpc_predictor.predictor_node'),
         (ControllerNode, 'mpmpc_controller.controller_node'), (PlantNode, 'mpmpc_plant.plant_node'))
# SROS2 (ROS_SECURITY_ENABLE=true, the docker image's docker/sros2 keystore): each process its enclave.
ENCLAVES = {'mpmpc_ship_sim.ship_sim_node': '/mpmpc/ship_sim', 'mpmpc_predictor.predictor_node': '/mpmpc/predictor',
            'mpmpc_controller.controller_node': '/mpmpc/stabilizer_controller',
            'mpmpc_plant.plant_node': '/mpmpc/hdu_plant', 'launcher': '/mpmpc/launcher'}


def enclave_args(process: str) -> list[str]:
    """``--enclave`` of ``process`` (a node module, or 'launcher') when SROS2 is on, else nothing."""
    return ['--enclave', ENCLAVES[process]] if os.environ.get('ROS_SECURITY_ENABLE') == 'true' else []


class GraphError(RuntimeError):
    """The graph did not come up, stalled, or a node died."""


class NodeFailed(GraphError):
    """A node process ended during the run, or a node's callback raised."""


class ForeignGraph(GraphError):
    """Another graph's nodes or publishers were on the run's ROS domain at start (``foreign_graph='refuse'``)."""


_PR_SET_PDEATHSIG = 1


def _die_with_parent() -> None:
    """In a node process before exec: SIGTERM when the launcher dies, even by SIGKILL (Linux prctl)."""
    ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)


def ended_node(processes: Sequence[subprocess.Popen]) -> str | None:
    """'<module> exited with code N' or '<module> was killed by SIGX' for the first ended node, else None."""
    for (_, module), p in zip(NODES, processes):
        code = p.poll()
        if code is not None:
            how = f'was killed by {signal.Signals(-code).name}' if code < 0 else f'exited with code {code}'
            return f'node process {module} (pid {p.pid}) {how}'
    return None


@dataclass
class GraphRun:
    log: RunLog
    graph: dict
    node_values: dict
    foreign_nodes: list[str] = field(default_factory=list)     # on the domain at start, not the run's
    foreign_publishers: list[str] = field(default_factory=list)    # a line per chain topic with another publisher


def write_params_file(params: Mapping[str, Any], path: str, use_sim_time: bool) -> None:
    """The run's complete parameter set as a ROS 2 parameter file for every node."""
    tree = nest(params)
    tree['use_sim_time'] = use_sim_time
    with open(path, 'w') as f:
        yaml.safe_dump({'/**': {'ros__parameters': tree}}, f, sort_keys=False)


def run_graph(params: Mapping[str, Any], mode: str, duration_s: float, lockstep: bool, in_process: bool,
              startup_timeout_s: float = 60.0, stall_timeout_s: float = 10.0,
              extra_nodes: Callable[[Context], list[Node]] | None = None,
              extra_subscribers: int = 0, stop: threading.Event | None = None,
              node_command: Sequence[str] = (sys.executable,), node_args: Sequence[str] = (),
              report_progress: Callable[[float], None] | None = None, foreign_graph: str = 'report',
              command_key: CommandKey | None = None) -> GraphRun:
    """Run the graph for ``duration_s`` simulated seconds with controller ``mode``.

    Setting ``stop`` (a signal handler does) ends the run between callbacks with
    KeyboardInterrupt, after the nodes and processes are shut down cleanly.

    ``report_progress(fraction)`` is called as the run's samples complete (each percent).
    ``extra_nodes`` adds nodes of the launcher's process (a recorder), which
    subscribe to every topic: ``extra_subscribers`` says how many per topic so
    the start-up handshake waits for them too. ``node_command`` runs a node
    process as ``node_command -m <module> *node_args --ros-args ...`` (a benchmark
    puts a wrapper there, the launcher its real-time options); a run in one
    process has none.

    Each run has a new random key that signs the valve commands and every chain message. It is never
    written to a file, a command line or a parameter (``safety.command_key_file`` is emptied): the nodes
    of this process get it as an argument, a node process on a pipe of its own whose read end it
    inherits (its number in ``MPMPC_KEY_FD``), reads to the end and closes at start; nothing of it is
    left when the launcher ends, however it ends. ``command_key`` gives the key instead (a test that
    plays an intruder holding it).

    Once the graph is up (before the first sample) the monitor lists the domain's nodes and the chain
    topics' publishers: nodes that are not the run's, or a second publisher on a chain topic, are another
    graph on the domain. ``foreign_graph='refuse'`` then ends with :class:`ForeignGraph`; ``'report'``
    runs and lists them in ``GraphRun.foreign_nodes``. The publishers are looked at once a second
    throughout (``GraphRun.foreign_publishers``). A node process that ends, or a node of this process
    whose callback raises, ends the run with :class:`NodeFailed` naming it in one line.
    """
    if foreign_graph not in ('refuse', 'report'):
        raise ValueError(f'foreign_graph must be refuse or report, not {foreign_graph!r}')
    if in_process and enclave_args('launcher'):
        raise GraphError('SROS2 (ROS_SECURITY_ENABLE=true) gives each node process its own enclave: '
                         'run without --in-process')
    params = dict(params, **{'controller.mode': mode})
    n_steps = int(round(duration_s / params['timing.sample_time_s']))
    with ExitStack() as stack:
        domain = _run_domain(stack)
        stack.enter_context(single_threaded_blas())    # for the nodes composed here (see node_runtime)
        key = new_key() if command_key is None else command_key
        params_file = _write_run_files(stack, params, lockstep)
        context = Context()
        rclpy.init(args=['--ros-args', *enclave_args('launcher'), '--params-file', params_file], context=context,
                   signal_handler_options=SignalHandlerOptions.NO)
        stack.callback(lambda: context.ok() and rclpy.shutdown(context=context))
        executor = make_executor(context)
        stack.callback(executor.shutdown)
        monitor = GraphMonitor(params, mode, n_steps, lockstep, extra_subscribers, command_key=key, context=context)
        nodes = [monitor] + (extra_nodes(context) if extra_nodes else [])
        processes: list[subprocess.Popen] = []
        stack.callback(_stop, processes)
        if in_process:
            nodes += [cls(context=context, command_key=key) for cls, _ in NODES]
        else:
            processes += _start_node_processes(params_file, node_command, node_args, key)
        for node in nodes:
            executor.add_node(node)
            stack.callback(node.destroy_node)
        monitor.watch_graph([n.get_name() for n in nodes] + ([] if in_process else [n for n in NODE_NAMES]))
        freeze_startup_heap()                # before the first sample: it collects once, ~60 ms
        stack.callback(gc.unfreeze)
        spinner = _Spinner(executor, processes, stop, monitor)
        _come_up(spinner, monitor, startup_timeout_s)
        foreign = _foreign_at_start(monitor, domain, foreign_graph)
        _run_samples(spinner, monitor, n_steps, stall_timeout_s, report_progress)
        _collect_accounts(spinner, monitor)
        log = monitor.run_log()
        graph = monitor.graph_scores(log, 'EventsExecutor', 1 if in_process else 1 + len(NODES))
        monitor.look_at_graph()
        return GraphRun(log, dict(graph, ros_domain_id=domain), monitor.reports.node_values, foreign,
                        monitor.watch.lines())


NODE_NAMES = ('ship_sim', 'predictor', 'stabilizer_controller', 'hdu_plant')


def _foreign_at_start(monitor: GraphMonitor, domain, policy: str) -> list[str]:
    """The nodes and chain publishers on the domain that are not the run's; ForeignGraph under 'refuse'."""
    monitor.look_at_graph()
    foreign = monitor.foreign_nodes()
    found = foreign + [line for line in monitor.watch.lines() if not foreign]
    if found and policy == 'refuse':
        raise ForeignGraph(f'another graph is on ROS domain {domain} ({"; ".join(found)[:300]}): refused; '
                           'stop it, or pick another ROS_DOMAIN_ID (unset, each run takes a free one)')
    return foreign


def _run_domain(stack: ExitStack) -> int | str:
    """The user's ``ROS_DOMAIN_ID``, or else one that no other run on this host holds (``ros_domains``),
    set for this process and the node processes it starts until ``stack`` closes."""
    given = os.environ.get('ROS_DOMAIN_ID', '').strip()
    if given:
        return int(given) if given.isdigit() else given
    domain = stack.enter_context(reserved_domain())
    os.environ['ROS_DOMAIN_ID'] = str(domain)
    stack.callback(os.environ.pop, 'ROS_DOMAIN_ID', None)
    return domain


def _write_run_files(stack: ExitStack, params: dict[str, Any], lockstep: bool) -> str:
    """The run's parameter file in a private temporary directory (gone with ``stack``), naming no key
    file; returns its path."""
    tmp = stack.enter_context(tempfile.TemporaryDirectory(prefix='mpmpc-'))    # mode 0700
    params[KEY_PARAMETER] = ''            # the run's key goes to the nodes, never into a file or parameter
    params_file = os.path.join(tmp, 'params.yaml')
    write_params_file(params, params_file, lockstep)
    return params_file


def _start_node_processes(params_file: str, node_command: Sequence[str], node_args: Sequence[str],
                          key: CommandKey) -> list[subprocess.Popen]:
    """One process per node of ``NODES``, each dying with the launcher, each handed ``key`` on a pipe."""
    processes = []
    for _, module in NODES:
        fd = key_pipe(key)
        try:
            processes.append(subprocess.Popen(
                [*node_command, '-m', module, *node_args, '--ros-args', *enclave_args(module),
                 '--params-file', params_file], stdin=subprocess.DEVNULL, start_new_session=True,
                preexec_fn=_die_with_parent, pass_fds=(fd,), env=dict(os.environ, **{KEY_FD_ENV: str(fd)})))
        finally:
            os.close(fd)
    return processes


_NODE_POLL_S = 0.05      # how often the spinner looks for a node process that ended
_SLICE_S = 0.05          # a run's spin between looks at its progress, a stop and the node processes


class _Spinner:
    """Spins the launcher's executor, ending with KeyboardInterrupt when ``stop`` is set and with NodeFailed
    when a node process ends."""

    def __init__(self, executor, processes: Sequence[subprocess.Popen], stop: threading.Event | None,
                 monitor: GraphMonitor | None = None):
        self.executor, self.processes, self.stop = executor, processes, stop
        self.monitor = monitor              # whose reports name a node process's exception
        self.next_poll = 0.0
        self._never = Future()                 # spin_for's: a slice ends by its timeout

    def spin_once(self) -> None:
        self._spin(self.executor.spin_once, timeout_sec=0.05)
        self._check()

    def _spin(self, spin, *args, **kwargs) -> None:
        """A node of this process whose callback raises ends the run, named in one line."""
        try:
            spin(*args, **kwargs)
        except (KeyboardInterrupt, GraphError):
            raise
        except Exception as exc:
            raise NodeFailed(f'node {node_of_exception(exc) or "of the launcher"} died: {died_text(exc)}') from None

    def spin_for(self, seconds: float) -> None:
        """Every event for ``seconds`` in the executor's own loop (spin_once returns to Python after each
        callback, 17 a lockstep sample: the loop around it took ~12 % of the lockstep speed here)."""
        self._spin(self.executor.spin_until_future_complete, self._never, timeout_sec=seconds)
        self._check()

    def _check(self) -> None:
        if self.stop is not None and self.stop.is_set():
            raise KeyboardInterrupt
        # A wait system call per node and callback would cost the launcher ~0.1 ms a sample on two cores.
        now = time.monotonic()
        if self.processes and now >= self.next_poll:
            self.next_poll = now + _NODE_POLL_S
            ended = ended_node(self.processes)
            if ended:
                raise NodeFailed(f'{ended} during the run{self._died()}')

    def _died(self) -> str:
        """': <its last report's died: ...>' of a node process that reported its exception (0.3 s to come)."""
        if self.monitor is None:
            return ''
        deadline = time.monotonic() + 0.3
        while not self.monitor.died and time.monotonic() < deadline:
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception:        # the run is over anyway
                break
        return ''.join(f'; {node} {text}' for node, text in sorted(self.monitor.died.items()))

    def until(self, condition: Callable[[], bool], timeout_s: float, what: str | None) -> bool:
        """Spin until ``condition``; past ``timeout_s``, GraphError(what), or False if ``what`` is None."""
        deadline = time.monotonic() + timeout_s
        while not condition():
            self.spin_once()
            if time.monotonic() > deadline:
                if what is None:
                    return False
                raise GraphError(what)
        return True


def _come_up(spinner: _Spinner, monitor: GraphMonitor, startup_timeout_s: float) -> None:
    """The handshake, then (real time) until the chain answers steadily within its deadlines."""
    spinner.until(monitor.ready, startup_timeout_s, 'the graph did not come up: publishers not all matched')
    if not monitor.lockstep:
        reports = monitor.reports
        reports.watch_steadiness()
        if not spinner.until(lambda: reports.steady, STEADY_WAIT_S, None):
            print(f'mpmpc: the chain did not answer 1 s of samples in a row within their deadline in '
                  f'{STEADY_WAIT_S:g} s after discovery ({reports.on_time_streak} in a row at the end); '
                  'starting anyway', file=sys.stderr)


def _run_samples(spinner: _Spinner, monitor: GraphMonitor, n_steps: int, stall_timeout_s: float,
                 report_progress: Callable[[float], None] | None) -> None:
    """From sample 0 to the last; GraphError when no sample completes for ``stall_timeout_s``."""
    recorder = monitor.recorder
    recorder.start()
    last_step, last_change = -1, time.monotonic()
    while not recorder.done:
        spinner.spin_for(_SLICE_S)
        progress = recorder.samples_done
        if progress != last_step:
            if report_progress is not None and progress * 100 // n_steps != last_step * 100 // n_steps:
                report_progress(min(progress / n_steps, 1.0))
            last_step, last_change = progress, time.monotonic()
        elif time.monotonic() - last_change > stall_timeout_s:
            missing = recorder.waiting_for() if recorder.lockstep else []
            raise GraphError(f'the chain stalled at sample {progress}'
                             + (f' (no {", ".join(missing)} came)' if missing else ''))


def _collect_accounts(spinner: _Spinner, monitor: GraphMonitor) -> None:
    """The nodes' account of the run: each one's report sent after it (in real time stamped after the
    last sample's deadline, so the plant's lists every command that met it)."""
    recorder = monitor.recorder
    settled_ns = 0 if monitor.lockstep else max(time.time_ns(), recorder.imu_stamps[-1] + monitor.dt_ns)
    spinner.until(lambda: monitor.reports.reported_after(settled_ns, monitor.lockstep),
                  3.0 + 2 * DIAGNOSTICS_PERIOD_S, 'a node sent no report after the run')
    spinner.until(lambda: False, 0.1, None)     # the recorder's copy of those reports (same executor)


def _stop(processes: list[subprocess.Popen]) -> None:
    """SIGTERM each node process, then kill what lingers.

    A node that is up shuts down cleanly on SIGTERM as on Ctrl-C (``run_node``);
    one still starting ends at once, where SIGINT would print its traceback.
    """
    for p in processes:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGTERM)
    for p in processes:
        try:
            p.wait(timeout=5)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
