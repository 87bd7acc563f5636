"""What every mpmpc node shares: a clean ``main``, diagnostics, publisher matching.

A ROS adapter module (it imports rclpy); the algorithms stay in the other modules.
"""
from __future__ import annotations

import argparse
import gc
import os
import signal
import sys
import threading
from typing import Callable, Iterable, Sequence, TypeVar

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy._rclpy_pybind11 import RCLError
from rclpy.clock import Clock, ClockType
from rclpy.context import Context
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future
from rclpy.timer import Timer

from mpmpc_common.blas import single_threaded_blas
from mpmpc_common.parameters import ParameterError, check_params_file
from mpmpc_common.realtime import add_realtime_arguments, apply_realtime, check_realtime_arguments
from mpmpc_common.ros_interface import DIAGNOSTICS, DIAGNOSTICS_QOS

OK, WARN, ERROR = DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR
DIAGNOSTICS_PERIOD_S = 1.0      # how often each node reports on /diagnostics
T = TypeVar('T')


class Diagnostics:
    """Publishes one ``DiagnosticStatus`` per node on ``/diagnostics``, every ``period_s``.

    Faults are latched messages with a level; each report carries them with the
    node's key values (loop statistics, counters), the count of messages it
    could not read (``bad_messages``) and how many subscriptions
    each of its publishers has matched, which the launcher's start-up handshake
    reads. Reports flow before a simulation clock starts: the timer runs on
    the steady clock in lockstep, and in real time on the system clock, about
    every ``period_s`` (a whole number of samples) and half a sample after a
    sample: between the chain of one sample and the plant's tick before the
    next, so a report delays neither.
    """

    def __init__(self, node: Node, publishers: Iterable, values: Callable[[], dict], sample_time_s: float,
                 period_s: float = DIAGNOSTICS_PERIOD_S):
        self._node = node
        self._pub = node.create_publisher(DiagnosticArray, DIAGNOSTICS, DIAGNOSTICS_QOS)
        self._watched = list(publishers)
        self._values = values
        self.level = OK
        self.message = 'ok'
        self.bad_messages = 0
        sample_ns = int(round(sample_time_s * 1e9))
        lockstep = node.get_parameter('use_sim_time').value
        create_phase_locked_timer(node, max(1, round(period_s * 1e9 / sample_ns)) * sample_ns, sample_ns // 2,
                                  self.publish,
                                  Clock(clock_type=ClockType.STEADY_TIME if lockstep else ClockType.SYSTEM_TIME))

    def set(self, level: int, message: str) -> None:
        """Latch the node's present state; a fault (a level worse than before) is reported at once.

        Otherwise it shows from the next periodic report, so a one-sample
        fault still reaches ``/diagnostics`` and a steady state costs nothing.
        """
        worse = level > self.level
        self.level, self.message = level, message
        if worse:
            self.publish()

    def read(self, reader: Callable[[bytes], T], data: bytes, what: str = 'message') -> T | None:
        """``reader(data)``; bytes it refuses (ValueError) give None: dropped, counted and said."""
        try:
            return reader(data)
        except ValueError as exc:
            self.bad_messages += 1
            self.set(WARN, f'malformed {what} dropped: {exc}')
            return None

    def publish(self) -> None:
        """Send a report now (the timer's, and ``set``'s when a fault appears)."""
        # Stamped before the values are taken: a report covers everything up to its stamp.
        stamp = self._node.get_clock().now().to_msg()
        status = DiagnosticStatus(level=self.level, name=self._node.get_fully_qualified_name(),
                                  message=self.message, hardware_id='mpmpc')
        items = self._values()
        items['bad_messages'] = self.bad_messages
        for pub in self._watched:
            items[f'matched {pub.topic_name}'] = pub.get_subscription_count()
        status.values = [KeyValue(key=k, value=f'{v:.6g}' if isinstance(v, float) else str(v))
                         for k, v in items.items()]
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = stamp
        self._pub.publish(msg)


def create_phase_locked_timer(node: Node, period_ns: int, phase_ns: int, callback: Callable[[], None],
                              clock: Clock | None = None) -> Timer:
    """A periodic timer that fires at t = k * period + phase on ``clock`` (default the node's).

    rcl timers keep an absolute schedule (each call is due one period after the
    previous due time, missed ones are skipped), so placing the first call on
    the grid keeps all later ones there, to within the microseconds between
    this function's clock read and rcl's. Nodes in different processes that
    share the system clock then tick in a fixed order within each period
    instead of at the random phases of their start times.

    Parameters
    ----------
    period_ns, phase_ns : int
        Period and offset of the firings from the clock's whole periods [ns].
    """
    timer = node.create_timer(period_ns / 1e9, callback, clock=clock)
    now = (clock or node.get_clock()).now().nanoseconds
    timer.timer_period_ns = (phase_ns - now) % period_ns or period_ns     # until the first grid point
    timer.reset()
    timer.timer_period_ns = period_ns                  # the due time just set stays; periods from there
    return timer


class OneShotTimer:
    """Calls ``callback`` once, at the time last given to :meth:`at` on the node's clock."""

    def __init__(self, node: Node, callback: Callable[[], None]):
        self._node = node
        self._callback = callback
        self._timer = node.create_timer(1.0, self._fire)
        self._timer.cancel()

    def at(self, due_ns: int) -> None:
        """(Re-)arm for ``due_ns`` [ns]; a time already past fires at once."""
        self._timer.timer_period_ns = max(due_ns - self._node.get_clock().now().nanoseconds, 1)
        self._timer.reset()

    def cancel(self) -> None:
        self._timer.cancel()

    def _fire(self) -> None:
        self._timer.cancel()
        self._callback()


def step_time_values(step_ns) -> dict:
    """p50/p99 [us] of a node's recent step times, for its diagnostics."""
    if not step_ns:
        return {}
    p50, p99 = np.percentile(np.fromiter(step_ns, dtype=float, count=len(step_ns)), (50, 99)) / 1e3
    return {'step_us_p50': float(p50), 'step_us_p99': float(p99)}


def freeze_startup_heap() -> None:
    """Exempt everything built so far from garbage collection.

    A full collection walks every tracked object: with rclpy, numpy and the
    nodes loaded that took 78 ms here, eight control periods. Frozen, the
    start-up heap is never walked again and a full collection only sees what
    the run itself created. Call it once the nodes are built; ``gc.unfreeze()``
    hands the heap back when a process runs more than one graph.
    """
    gc.collect()
    gc.freeze()


def make_executor(context: Context | None = None) -> EventsExecutor:
    """The executor every mpmpc process uses.

    ``EventsExecutor`` gave the lowest chain latency and CPU here;
    ``MultiThreadedExecutor`` stalled for up to 1.5 s (see README).
    """
    return EventsExecutor(context=context)


def params_files(argv: Sequence[str]) -> list[str]:
    """The paths given to ``--params-file`` in a ROS argument list."""
    return [argv[i + 1] for i, arg in enumerate(argv[:-1]) if arg == '--params-file']


def start_line(node: Node) -> str:
    """What a node publishes, at what rate, on which clock: its one start line."""
    topics = sorted({pub.topic_name for pub in node.publishers} - {'/rosout', '/parameter_events'})
    sim_time = node.get_parameter('use_sim_time').value
    rate = ''
    if node.has_parameter('timing.sample_time_s'):
        rate = f" once per sample ({1.0 / node.get_parameter('timing.sample_time_s').value:g} Hz)"
    clock = 'lockstep on /clock' if sim_time else 'real time'
    return f"started ({clock}): publishes {', '.join(topics) or 'nothing'}{rate}"


EXIT_DIED = 70           # a node's exit code when a callback raised (EX_SOFTWARE)
_DIED_TEXT_CHARS = 200   # of an exception's message in the one line that names it
_SPINNERS = ('node_runtime.py', 'graph_runner.py')    # where a spin loop catches it: no place to name


def died_text(exc: BaseException) -> str:
    """An unexpected exception as one line: its type, message (bounded) and where in mpmpc it was raised."""
    where = ''
    tb = exc.__traceback__
    while tb is not None:
        code = tb.tb_frame.f_code
        if 'mpmpc_' in code.co_filename and os.path.basename(code.co_filename) not in _SPINNERS:
            where = f' (in {code.co_name}, {os.path.basename(code.co_filename)}:{tb.tb_lineno})'
        tb = tb.tb_next
    message = ' '.join(str(exc).split())
    if len(message) > _DIED_TEXT_CHARS:
        message = message[:_DIED_TEXT_CHARS] + '...'
    return f'{type(exc).__name__}: {message}{where}'


def node_of_exception(exc: BaseException) -> str | None:
    """The name of the innermost rclpy Node whose method the exception passed through, if any."""
    name = None
    tb = exc.__traceback__
    while tb is not None:
        owner = tb.tb_frame.f_locals.get('self')
        if isinstance(owner, Node):
            try:
                name = owner.get_name()
            except Exception:       # a node half destroyed
                pass
        tb = tb.tb_next
    return name


def report_death(node: Node, text: str) -> None:
    """A last ``/diagnostics`` report (ERROR, 'died: <text>') for the launcher, before the node ends."""
    diagnostics = getattr(node, 'diagnostics', None)
    if isinstance(diagnostics, Diagnostics):
        try:
            diagnostics.set(ERROR, f'died: {text}')
        except Exception:           # the report is a courtesy: the exit code says it anyway
            pass


_STOP_GRACE_S = 8        # a node process still running this long after SIGINT / SIGTERM is ended


def run_node(factory: Callable[..., Node], argv: list[str] | None = None,
             stop_grace_s: int | None = _STOP_GRACE_S) -> int:
    """Console-script body: init, build the node, spin until Ctrl-C / shutdown.

    A process still running ``stop_grace_s`` after SIGINT / SIGTERM is ended by SIGALRM (None: never).
    Options before ``--ros-args``: ``--rt-priority N`` and ``--cpus LIST``
    (:mod:`mpmpc_common.realtime`). An invalid parameter ends the program with
    a message naming it and exit code 2, without a traceback.
    """
    argv = sys.argv if argv is None else argv
    single_threaded_blas()
    options = argparse.ArgumentParser(prog=os.path.basename(argv[0]) if argv else factory.__name__)
    add_realtime_arguments(options)
    own = argv[1:argv.index('--ros-args')] if '--ros-args' in argv else argv[1:]
    realtime, _ = options.parse_known_args(own)
    refused = check_realtime_arguments(realtime)
    if refused:
        print(f'{factory.__name__}: {refused}', file=sys.stderr)
        return 2
    for warning in apply_realtime(realtime.rt_priority, realtime.cpus):      # before rclpy's threads start
        print(f'{factory.__name__}: warning: {warning}', file=sys.stderr)
    try:
        for path in params_files(argv):
            check_params_file(path)
    except ParameterError as exc:
        print(f'{factory.__name__}: {exc}', file=sys.stderr)
        return 2
    context = Context()
    # Our own handlers: stop between callbacks, never inside one (no KeyboardInterrupt mid-publish).
    try:
        rclpy.init(args=argv, context=context, signal_handler_options=SignalHandlerOptions.NO)
    except RCLError as exc:
        # rcl's message ends with its C source locations; the first clause says what is wrong.
        print(f"{factory.__name__}: {str(exc).split(', at /')[0]}", file=sys.stderr)
        return 2
    stop = threading.Event()

    def on_stop(*_) -> None:
        stop.set()
        # A node that has not stopped by then ends by SIGALRM's default action, which needs no Python:
        # after its launcher's death (parent-death SIGTERM) nothing else would end it.
        if stop_grace_s:
            signal.alarm(stop_grace_s)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, on_stop)
    try:
        try:
            node = factory(context=context)
        except ParameterError as exc:
            print(f'{factory.__name__}: {exc}', file=sys.stderr)
            return 2
        executor = make_executor(context)
        executor.add_node(node)
        if not getattr(node, 'logs_start_and_stop', False):
            node.get_logger().info(start_line(node))
        freeze_startup_heap()
        try:
            # Slices of the executor's own loop: EventsExecutor.spin() fires no timers (rclpy 7.1, checked
            # here), and spin_once returns to Python after every callback.
            never = Future()
            while context.ok() and not stop.is_set():
                executor.spin_until_future_complete(never, timeout_sec=0.1)
        except ExternalShutdownException:
            pass
        except Exception as exc:        # a callback raised: one named line, no traceback, exit EXIT_DIED
            text = died_text(exc)
            print(f'{node.get_name()}: died: {text}', file=sys.stderr)
            report_death(node, text)
            stop.wait(0.2)              # the last report on its way
            return EXIT_DIED
        finally:
            executor.shutdown()
            if not getattr(node, 'logs_start_and_stop', False):
                node.get_logger().info('stopped')
            node.destroy_node()
        return 0
    finally:
        if context.ok():
            rclpy.shutdown(context=context)
