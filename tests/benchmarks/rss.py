"""Resident memory of a process tree, sampled from /proc while it runs (for the soak benchmarks)."""
from __future__ import annotations

import os
import threading
import time
import tracemalloc
from pathlib import Path


def vm_rss_bytes(pid: int) -> int | None:
    """VmRSS of ``pid`` from /proc/<pid>/status [bytes]; None once it is gone."""
    try:
        for line in Path(f'/proc/{pid}/status').read_text().splitlines():
            if line.startswith('VmRSS:'):
                return int(line.split()[1]) * 1024
    except (FileNotFoundError, ProcessLookupError):
        return None
    return None


def process_name(pid: int) -> str:
    """The ``-m`` module of a Python process (a node), else its command."""
    try:
        argv = Path(f'/proc/{pid}/cmdline').read_bytes().decode(errors='replace').split('\0')
    except FileNotFoundError:
        return str(pid)
    if '-m' in argv[:-1]:
        return argv[argv.index('-m') + 1].rsplit('.', 1)[-1]
    return os.path.basename(argv[0]) if argv and argv[0] else str(pid)


def descendants(pid: int) -> list[int]:
    """The processes below ``pid`` (children, their children, ...)."""
    parents = {}
    for entry in Path('/proc').iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / 'stat').read_text()
            except (FileNotFoundError, ProcessLookupError):
                continue
            parents.setdefault(int(stat.rsplit(')', 1)[1].split()[1]), []).append(int(entry.name))
    found, todo = [], [pid]
    while todo:
        children = parents.get(todo.pop(), [])
        found += children
        todo += children
    return found


class RssSampler:
    """Samples the RSS of ``pid`` (default: this process) and its descendants every ``period_s`` in a thread.

    ``samples[name]`` is a list of (seconds since start, RSS bytes); processes of the same name
    (several runs one after the other) share one series. With ``traced``, the series
    ``TRACED`` holds the size of this process's Python heap as tracemalloc counts it (when tracing).
    """

    TRACED = 'python heap (traced)'

    def __init__(self, pid: int | None = None, period_s: float = 1.0, traced: bool = False) -> None:
        self.pid = os.getpid() if pid is None else pid
        self.period_s = period_s
        self.traced = traced
        self.samples: dict[str, list[tuple[float, int]]] = {}
        self._names: dict[int, str] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._start = time.monotonic()

    def __enter__(self) -> RssSampler:
        self._start = time.monotonic()
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()

    def elapsed(self) -> float:
        """Seconds since sampling started."""
        return time.monotonic() - self._start

    def _loop(self) -> None:
        while True:
            now = time.monotonic() - self._start
            for pid in [self.pid] + descendants(self.pid):
                rss = vm_rss_bytes(pid)
                if rss is not None:
                    if pid not in self._names:
                        name = 'this process' if pid == os.getpid() else process_name(pid)
                        if pid != self.pid and name == self._names.get(self.pid):
                            name += ' (worker)'     # a forked worker (mpmpc-sim's ship side) has its parent's command
                        self._names[pid] = name
                    self.samples.setdefault(self._names[pid], []).append((now, rss))
            if self.traced and tracemalloc.is_tracing():
                self.samples.setdefault(self.TRACED, []).append((now, tracemalloc.get_traced_memory()[0]))
            if self._stop.wait(self.period_s):
                return

    def table(self, after_s: float = 60.0, until_s: float | None = None) -> str:
        """Per process: RSS after ``after_s``, at ``until_s`` (default: the last sample), the peak, and the growth
        between [MB], per minute from those two samples and as the least-squares slope of every sample between."""
        end = 'end' if until_s is None else '@%.0fs' % until_s
        lines = [f"{'process':22s} {'RSS @%.0fs MB' % after_s:>12s} {end + ' MB':>9s} {'peak MB':>8s} "
                 f"{'growth MB':>10s} {'MB/min':>7s} {'fit MB/min':>10s}"]
        short = 0
        for name, series in self.samples.items():
            late = [(t, r) for t, r in series if t >= after_s and (until_s is None or t <= until_s)]
            if len(late) < 2:
                short += 1
                continue
            (t0, r0), (t1, r1) = late[0], late[-1]
            growth = (r1 - r0) / 1e6
            t, r = zip(*late)
            slope = _slope(t, r) * 60.0 / 1e6
            lines.append(f'{name:22s} {r0 / 1e6:12.1f} {r1 / 1e6:9.1f} {max(r for _, r in series) / 1e6:8.1f} '
                         f'{growth:10.1f} {growth / max((t1 - t0) / 60.0, 1e-9):7.2f} {slope:10.2f}')
        if short:
            lines.append(f'({short} short-lived processes left out: sampled less than {after_s:.0f} s in)')
        return '\n'.join(lines)


def _slope(t, y) -> float:
    """Least-squares slope of y over t."""
    n = len(t)
    mt, my = sum(t) / n, sum(y) / n
    stt = sum((a - mt) ** 2 for a in t)
    return sum((a - mt) * (b - my) for a, b in zip(t, y)) / stt if stt else 0.0
