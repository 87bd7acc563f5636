"""When the predictor's IMU counts as silent, and when a sample restarts the predictor (no rclpy).

A gap in the IMU stream longer than ``predictor.stale_timeout_s`` marks the forecast stale and
restarts the predictor: a window with a hole in it predicts nothing sensible. The gap is judged by
the stamps when the next sample comes, and by the node's clock while none comes.
"""
from __future__ import annotations


class ImuWatch:
    """The IMU stream's silence, on stamps and clock times [ns].

    Parameters
    ----------
    stale_timeout_ns : int
        The silence after which the forecast is stale [ns].
    """

    def __init__(self, stale_timeout_ns: int):
        self.stale_timeout_ns = stale_timeout_ns
        self.last_stamp_ns: int | None = None      # of the last sample taken
        self.last_arrival_ns: int | None = None    # when it came, on the node's clock
        self.stale = False

    def sample(self, stamp_ns: int, now_ns: int) -> tuple[bool, bool]:
        """A new sample of the IMU: whether it restarts the predictor (stamped more than the timeout
        after the last), and whether it ends a stale spell."""
        restart = self.last_stamp_ns is not None and stamp_ns - self.last_stamp_ns > self.stale_timeout_ns
        back, self.stale = self.stale, False
        self.last_stamp_ns, self.last_arrival_ns = stamp_ns, now_ns
        return restart, back

    def went_silent(self, now_ns: int) -> bool:
        """True once, when the IMU has been silent for the timeout at ``now_ns`` (after a first sample)."""
        if self.last_arrival_ns is None or self.stale or now_ns - self.last_arrival_ns < self.stale_timeout_ns:
            return False
        self.stale = True
        return True
