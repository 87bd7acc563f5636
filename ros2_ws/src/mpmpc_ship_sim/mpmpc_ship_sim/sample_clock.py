"""Which sample a real-time tick of the ship publishes: the sea moves with the wall clock."""
from __future__ import annotations


class RealTimeSampleClock:
    """Sample index and stamp of each real-time tick.

    A tick publishes the sample of the last grid point (a whole sample period
    of the system clock) at or before it, so a late tick keeps its sample's
    stamp and the deadlines that follow from it; a tick more than a period late
    skips the samples it missed, as the sea does not wait for the timer. The
    index k counts sample periods from the first tick's, so sample k is the
    ship at t = k * dt, the offline simulator's sample k.

    Parameters
    ----------
    sample_time_ns : int
        Sample period dt [ns].
    """

    def __init__(self, sample_time_ns: int):
        if sample_time_ns <= 0:
            raise ValueError(f'sample_time_ns must be > 0, got {sample_time_ns}')
        self.dt_ns = int(sample_time_ns)
        self.first_stamp_ns: int | None = None
        self.last_stamp_ns: int | None = None
        self.skipped = 0           # sample periods no tick came for

    def tick(self, now_ns: int) -> tuple[int, int]:
        """``(k, stamp_ns)`` of the sample a tick at ``now_ns`` [ns] publishes.

        Stamps increase strictly: a tick early enough to fall on the previous
        sample's grid point (clock jitter) gets the next one.
        """
        stamp = now_ns - now_ns % self.dt_ns
        if self.last_stamp_ns is not None:
            stamp = max(stamp, self.last_stamp_ns + self.dt_ns)
            self.skipped += (stamp - self.last_stamp_ns) // self.dt_ns - 1
        else:
            self.first_stamp_ns = stamp
        self.last_stamp_ns = stamp
        return (stamp - self.first_stamp_ns) // self.dt_ns, stamp
