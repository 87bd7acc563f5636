"""Causal moving-average de-noising filter (paper II.B, FIGURE 4)."""
from __future__ import annotations

import numpy as np


class MovingAverageFilter:
    """Causal mean of the last ``window`` samples, per channel.

    The output at sample k is ``mean(x(k-W+1) .. x(k))``; for a smooth signal s it
    approximates ``s(k - L)`` with the lag ``L = (W - 1) / 2`` samples (exact for a ramp).

    Parameters
    ----------
    window : int
        Filter length W [samples], >= 1.
    channels : int
        Number of channels filtered in parallel (2: roll, pitch).
    """

    def __init__(self, window: int, channels: int = 2) -> None:
        if window < 1:
            raise ValueError(f'window must be >= 1, got {window}')
        if channels < 1:
            raise ValueError(f'channels must be >= 1, got {channels}')
        self._window = int(window)
        self._buf = np.zeros((self._window, int(channels)))
        # The mean is recomputed from the buffer every sample (a running sum would drift).
        self._weights = np.full(self._window, 1.0 / self._window)
        self._next = 0
        self._count = 0

    @property
    def window(self) -> int:
        """Filter length W [samples]."""
        return self._window

    @property
    def lag_samples(self) -> float:
        """Group delay (W - 1) / 2 of the filter [samples]."""
        return (self._window - 1) / 2.0

    def update(self, x: np.ndarray) -> np.ndarray | None:
        """Push one sample and return the filtered value.

        Parameters
        ----------
        x : np.ndarray, shape (channels,)
            New sample, any unit.

        Returns
        -------
        np.ndarray, shape (channels,), or None
            Mean of the last W samples (same unit as x); None until W samples were pushed.
        """
        self._buf[self._next] = x
        self._next = (self._next + 1) % self._window
        if self._count < self._window:
            self._count += 1
            if self._count < self._window:
                return None
        return self._weights @ self._buf
