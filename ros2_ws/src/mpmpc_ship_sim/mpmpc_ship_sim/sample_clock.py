"""Which samples a real-time tick of the ship publishes: the sea moves with the wall clock."""
from __future__ import annotations


class RealTimeSampleClock:
    """Sample indices and stamps of each real-time tick.

    A tick publishes the sample of the last grid point (a whole sample period
    of the system clock) at or before it, so a late tick keeps its sample's
    stamp and the deadlines that follow from it. A tick more than a period
    late first publishes the samples it missed, oldest first, each with its own
    stamp, as an IMU that samples on its own clock delivers its backlog after
    the host stalled: the predictor's window stays whole, and the chain, whose
    deadlines for them have passed, counts them late. Those more than
    ``catch_up_samples`` behind are skipped (their receivers would drop them as
    past). The index k counts sample periods from the first tick's, so sample k
    is the ship at t = k * dt, the offline simulator's sample k.

    Parameters
    ----------
    sample_time_ns : int
        Sample period dt [ns].
    catch_up_samples : int
        Most missed samples a late tick publishes, >= 0.
    """

    def __init__(self, sample_time_ns: int, catch_up_samples: int):
        if sample_time_ns <= 0:
            raise ValueError(f'sample_time_ns must be > 0, got {sample_time_ns}')
        if catch_up_samples < 0:
            raise ValueError(f'catch_up_samples must be >= 0, got {catch_up_samples}')
        self.dt_ns = int(sample_time_ns)
        self.catch_up = int(catch_up_samples)
        self.first_stamp_ns: int | None = None
        self.last_stamp_ns: int | None = None
        self.late = 0              # samples published after their period: no tick came in it
        self.skipped = 0           # samples never published: too far behind when a tick came

    def tick(self, now_ns: int) -> list[tuple[int, int]]:
        """``(k, stamp_ns)`` of the samples a tick at ``now_ns`` [ns] publishes, oldest first.

        Stamps increase strictly: a tick early enough to fall on the previous
        sample's grid point (clock jitter) gets the next one.
        """
        stamp = now_ns - now_ns % self.dt_ns
        if self.last_stamp_ns is None:
            self.first_stamp_ns = self.last_stamp_ns = stamp
            return [(0, stamp)]
        stamp = max(stamp, self.last_stamp_ns + self.dt_ns)
        missed = (stamp - self.last_stamp_ns) // self.dt_ns - 1
        taken = min(missed, self.catch_up)
        self.skipped += missed - taken
        self.late += taken
        self.last_stamp_ns = stamp
        return [((s - self.first_stamp_ns) // self.dt_ns, s) for s in range(stamp - taken * self.dt_ns,
                                                                            stamp + 1, self.dt_ns)]
