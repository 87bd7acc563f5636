"""Benchmark of the MCAP recorder: is anything lost at 100 Hz over a long real-time run, and does memory stay flat?

Runs the graph in real time for ``--duration`` seconds (default 600 s, ten minutes) with the
recorder in the launcher's process, as ``mpmpc-launch --record`` does: in one process
(``--processes 1``, the default) or with each node in its own (``--processes 5``). Every process
notes the header stamp of each message its publishers send on a recorded topic (``rclpy``
``Publisher.publish`` wrapped, :mod:`stamp_log`; the node processes run under ``stamp_log.py`` and
save theirs when they end). Per topic and publishing process it compares the messages published
between its first and its last message in the file with the messages in the file: equal counts
mean nothing was lost while the recorder ran; messages in the file that no process of the run sent
are counted as foreign (the run takes a ROS domain of its own unless ROS_DOMAIN_ID is set).

It samples the RSS of the launcher and of each node process every second and prints how much each
grew from the first minute to the run's last sample (and to the end, after the run's scoring and
shutdown): between the two samples and as a least-squares slope. The stamps are kept in arrays
sized from the duration and written before the first minute, so the benchmark's own bookkeeping
does not grow with the run.

Experiments on the growth: ``--tracemalloc`` traces the launcher's Python heap from before the
graph starts (its size every second beside the RSS, and the allocation sites that grew most
between the first minute and the end of the run; the snapshots stall the launcher, so misses and
losses of such a run mean nothing); ``--malloc-trim S`` calls glibc's ``malloc_trim(0)`` in the
launcher every S seconds (set ``MALLOC_ARENA_MAX`` in the environment for the other glibc
experiment). Run with ``make bench-record`` or ``make soak``; figures are printed, not asserted.
"""
import argparse
import contextlib
import ctypes
import glob
import os
import sys
import tempfile
import threading
import time
import tracemalloc

import numpy as np

import stamp_log
from mpmpc_bringup.graph_runner import run_graph
from mpmpc_bringup.ros_domains import reserved_domain
from mpmpc_common.cdr_codec import header_stamp_ns
from mpmpc_common.parameters import load_parameters
from mpmpc_recording.mcap_log import read_recording
from mpmpc_recording.recorder_node import RECORDED_TOPICS, launch_recorder
from rss import RssSampler

FIRST_MINUTE_S = 60.0


class RunProgress:
    """``run_graph``'s ``report_progress``: when the last sample came (the RSS is read up to then, not through the
    end of the run's scoring and shutdown) and, with tracemalloc, its snapshots: the first after ``after_s`` of
    sampling, the last at 99 % of the run's samples."""

    def __init__(self, sampler: RssSampler, after_s: float, snapshots: bool):
        self.sampler, self.after_s, self.snapshots = sampler, after_s, snapshots
        self.first = self.last = None
        self.first_at = self.last_at = 0.0
        self.done_at: float | None = None

    def __call__(self, fraction: float) -> None:
        """Called as each percent of the run's samples completes."""
        now = self.sampler.elapsed()
        if fraction >= 1.0 and self.done_at is None:
            self.done_at = now
        if not self.snapshots:
            return
        if self.first is None and now >= self.after_s:
            self.first, self.first_at = tracemalloc.take_snapshot(), now
        elif self.first is not None and self.last is None and fraction >= 0.99:
            self.last, self.last_at = tracemalloc.take_snapshot(), now

    def table(self, top: int = 15) -> str:
        if self.first is None or self.last is None:
            return 'tracemalloc: the run was too short for two snapshots'
        filters = [tracemalloc.Filter(False, tracemalloc.__file__), tracemalloc.Filter(False, '<frozen *>')]
        stats = self.last.filter_traces(filters).compare_to(self.first.filter_traces(filters), 'lineno')
        total = sum(s.size_diff for s in stats)
        minutes = (self.last_at - self.first_at) / 60.0
        lines = [f'tracemalloc, {self.first_at:.0f} s -> {self.last_at:.0f} s: Python heap {total / 1e6:+.2f} MB '
                 f'({total / 1e6 / minutes:+.3f} MB/min); the sites that grew most:']
        for s in stats[:top]:
            frame = s.traceback[0]
            lines.append(f'  {s.size_diff / 1e3:+10.1f} kB {s.count_diff:+8d} blocks  '
                         f'{frame.filename.split("site-packages/")[-1].split("/src/")[-1]}:{frame.lineno}')
        return '\n'.join(lines)


def trim_every(period_s: float, stop: threading.Event) -> None:
    """glibc malloc_trim(0) in this process every ``period_s`` until ``stop``."""
    libc = ctypes.CDLL('libc.so.6')
    while not stop.wait(period_s):
        libc.malloc_trim(0)


def published_stamps(launcher: stamp_log.StampLog, stamp_dir: str, processes: int) -> list[stamp_log.StampLog]:
    """The launcher's stamps and those each node process saved."""
    paths = sorted(glob.glob(os.path.join(stamp_dir, '*.npz')))
    if len(paths) != processes - 1:
        print(f'WARNING: {len(paths)} of {processes - 1} node processes saved their stamps', file=sys.stderr)
    return [launcher] + [stamp_log.StampLog.load(path) for path in paths]


def compare(logs: list[stamp_log.StampLog], got: np.ndarray, topic: str) -> tuple[int, int, int, int, int]:
    """(published, lost, before, after, foreign) of ``topic``, whose file holds the stamps ``got``.

    Each process's publisher on its own: the window is from its first to its last message in the
    file (a node whose publisher matched the recorder later, or whose last message came after it
    closed, is not short of the others' window); 'lost' are its messages inside that window that
    are not in the file; 'foreign' are messages in the file that none of the processes sent.
    """
    inside = lost = before = after = 0
    mine = np.zeros(got.size, dtype=bool)
    for log in logs:
        sent = log.sent(topic)
        recorded = np.isin(got, sent)
        mine |= recorded
        in_file = np.isin(sent, got)
        if not in_file.any():
            before += sent.size
            continue
        lo, hi = sent[in_file].min(), sent[in_file].max()
        window = int(((sent >= lo) & (sent <= hi)).sum())
        inside += window
        lost += window - int(recorded.sum())
        before += int((sent < lo).sum())
        after += int((sent > hi).sum())
    return inside, lost, before, after, int((~mine).sum())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--duration', type=float, default=600.0, help='seconds of real time (default 600)')
    parser.add_argument('--mode', choices=('mpc', 'mpmpc'), default='mpmpc')
    parser.add_argument('--processes', type=int, choices=(1, 5), default=1,
                        help='1: the nodes in the launcher (default); 5: each node in its own process')
    parser.add_argument('--keep', help='keep the recording at this path')
    parser.add_argument('--tracemalloc', action='store_true',
                        help="trace the launcher's Python heap from before the graph starts (slows it)")
    parser.add_argument('--malloc-trim', type=float, default=0.0, metavar='S',
                        help="call malloc_trim(0) in the launcher every S seconds (default: never)")
    args = parser.parse_args()
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    with contextlib.ExitStack() as stack:
        if 'ROS_DOMAIN_ID' not in os.environ:
            # A domain of its own (as each test has): another graph on this host would be recorded too.
            os.environ['ROS_DOMAIN_ID'] = str(stack.enter_context(reserved_domain()))
        run_and_report(args)


def run_and_report(args: argparse.Namespace) -> None:
    in_process = args.processes == 1
    capacity = stamp_log.capacity_for(args.duration)
    own = stamp_log.StampLog(RECORDED_TOPICS, capacity)
    stamp_log.install(own)
    params = load_parameters()
    print(f'load average at the start {" ".join(f"{x:.2f}" for x in os.getloadavg())}; '
          f'ROS_DOMAIN_ID={os.environ["ROS_DOMAIN_ID"]}; '
          f'MALLOC_ARENA_MAX={os.environ.get("MALLOC_ARENA_MAX", "(unset)")}; '
          f'stamps kept per topic and process: {capacity} ({capacity * 8 / 1e6:.1f} MB)', flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        os.environ[stamp_log.STAMP_DIR] = tmp
        os.environ[stamp_log.CAPACITY] = str(capacity)
        os.environ[stamp_log.TOPICS] = ' '.join(RECORDED_TOPICS)
        path = args.keep or os.path.join(tmp, 'bench.mcap')
        stop_trim = threading.Event()
        if args.malloc_trim > 0:
            threading.Thread(target=trim_every, args=(args.malloc_trim, stop_trim), daemon=True).start()
        if args.tracemalloc:
            tracemalloc.start(1)
        start = time.perf_counter()
        with RssSampler(traced=args.tracemalloc) as sampler:
            progress = RunProgress(sampler, FIRST_MINUTE_S, args.tracemalloc)
            run = run_graph(params, args.mode, args.duration, lockstep=False, in_process=in_process,
                            extra_nodes=launch_recorder(path, params, args.mode, args.duration, False, in_process),
                            extra_subscribers=1, node_command=(sys.executable, stamp_log.__file__),
                            report_progress=progress)
        wall = time.perf_counter() - start
        stop_trim.set()
        load = os.getloadavg()
        if args.tracemalloc:
            tracemalloc.stop()
        published = published_stamps(own, tmp, args.processes)
        read_start = time.perf_counter()
        rec = read_recording(path)
        read_s = time.perf_counter() - read_start
        g = run.graph
        where = 'in-process' if in_process else 'five processes (four nodes and the launcher)'
        print(f"real time, {where}, {args.duration:g} s ({wall:.0f} s wall): rate {g['rate_hz']:.3f} Hz, "
              f"deadline misses {g['deadline_misses']}, latency ms {g['latency_ms']}")
        print(f"{'topic':28s} {'published':>10s} {'recorded':>10s} {'lost':>6s} {'before':>7s} {'after':>6s} "
              f"{'foreign':>8s}")
        lost_total = 0
        for topic in RECORDED_TOPICS:
            log = rec.topics.get(topic)
            got = np.array([header_stamp_ns(d) for d in log.data] if log is not None else [], dtype=np.int64)
            inside, lost, before, after, foreign = compare(published, got, topic)
            lost_total += max(lost, 0)
            print(f'{topic:28s} {inside:10d} {got.size:10d} {lost:6d} {before:7d} {after:6d} {foreign:8d}')
        overflowed = sorted({t for log in published for t in log.overflowed})
        if overflowed:
            print(f'WARNING: more messages than stamps kept on {", ".join(overflowed)}: their counts above are short')
        size = rec.file_bytes
        raw = sum(len(d) for log in rec.topics.values() for d in log.data)
        print(f'file {size / 1e6:.1f} MB ({raw / size:.1f}x smaller than the CDR payloads, '
              f'{size / 1e6 / (args.duration / 60):.1f} MB per minute), {rec.chunks} chunks, '
              f'read back in {read_s:.1f} s; messages lost while recording: {lost_total}')
        print("per publishing process: 'before': sent before its first message in the file (before the recorder's "
              "subscription matched it), 'after': after its last (the recorder had closed); 'foreign': in the file, "
              "sent by no process of this run")
        print(f'resident memory (load average at the end {" ".join(f"{x:.2f}" for x in load)}; '
              f'"this process" is the launcher with the recorder{", and the nodes" if in_process else ""}):')
        print(sampler.table(after_s=FIRST_MINUTE_S, until_s=progress.done_at))
        print(f'(the run\'s last sample came at {progress.done_at:.0f} s; at the end, after its scoring and shutdown:)'
              if progress.done_at is not None else '')
        print(sampler.table(after_s=FIRST_MINUTE_S))
        if args.tracemalloc:
            print(progress.table())


if __name__ == '__main__':
    main()
