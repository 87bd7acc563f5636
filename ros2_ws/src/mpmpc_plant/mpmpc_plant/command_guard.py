"""The plant's own safety envelope on the valve commands it is given.

The plant must stay safe when the controller is wrong (a bug, a bad model, a
foreign publisher that got through): whatever it is sent, each leg's command is
bounded, slew-limited, and tapered to zero toward a stroke end it is close to,
so no command drives a leg into an end stop at speed. Nominal commands never
touch it. It sits in front of every plant (offline and in the graph alike), so
the lockstep graph still equals the offline simulator.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Mapping

import numpy as np
from numba import njit


@dataclass
class GuardCounts:
    """Samples whose commands the guard changed (on any leg), by reason."""

    clipped: int = 0            # beyond the valve limit
    rate_limited: int = 0       # changed faster than the slew limit
    stroke_limited: int = 0     # tapered toward a stroke end

    def as_dict(self) -> dict[str, int]:
        return {'clipped': self.clipped, 'rate_limited': self.rate_limited, 'stroke_limited': self.stroke_limited}


@dataclass
class CommandGuard:
    """Valve limit, slew limit and stroke taper of six valve commands.

    Parameters
    ----------
    valve_limit : float
        |u| bound [valve input units].
    slew_limit : float
        Largest change of u from one sample to the next [valve input units per sample].
    leg_min_m, leg_max_m : float
        Stroke of the legs [m].
    taper_m : float
        Within this distance of a stroke end, the command toward that end is bounded by
        valve_limit * distance / taper_m, zero at the end [m]; away from it nothing changes.
    """

    valve_limit: float
    slew_limit: float
    leg_min_m: float
    leg_max_m: float
    taper_m: float
    counts: GuardCounts = field(default_factory=GuardCounts)
    _last: np.ndarray | None = None

    def __post_init__(self):
        # Load (or compile) the kernel now, not inside the first command (in real time, a late tick).
        _guard(_NO_LAST, _NO_LAST, _NO_LAST, False, 1.0, 1.0, 0.0, 1.0, 1.0, np.empty(6))

    @classmethod
    def from_params(cls, params: Mapping) -> 'CommandGuard':
        """From ``plant.guard.*`` and the stroke ``platform.leg_min_m`` .. ``platform.leg_max_m``."""
        return cls(params['plant.guard.valve_limit'], params['plant.guard.slew_limit'],
                   params['platform.leg_min_m'], params['platform.leg_max_m'], params['plant.guard.taper_m'])

    def reset(self, held_input: np.ndarray) -> None:
        """Start from ``held_input`` (6,), the input that holds the legs at rest."""
        self._last = np.asarray(held_input, dtype=float).copy()

    def apply(self, valve_input: np.ndarray, lengths_m: np.ndarray) -> np.ndarray:
        """The command the valves get for ``valve_input`` (6,) with the legs at ``lengths_m`` (6,) [m].

        Positive u extends a leg (eq. 10's gain is positive).
        """
        out = np.empty(6)
        last = self._last
        # Writable copies (a command's efforts are a read-only view of its bytes): one kernel type, the
        # one loaded at construction.
        clipped, slewed, tapered = _guard(np.array(valve_input, dtype=float), np.array(lengths_m, dtype=float),
                                          _NO_LAST if last is None else last, last is not None, self.valve_limit,
                                          self.slew_limit, self.leg_min_m, self.leg_max_m, self.taper_m, out)
        self.counts.clipped += clipped
        self.counts.rate_limited += slewed
        self.counts.stroke_limited += tapered
        self._last = out
        return out.copy()


_NO_LAST = np.zeros(6)


@njit(cache=True)
def _guard(u: np.ndarray, lengths: np.ndarray, last: np.ndarray, slew_from_last: bool, limit: float, slew: float,
           leg_min: float, leg_max: float, taper: float, out: np.ndarray) -> tuple[bool, bool, bool]:
    """:meth:`CommandGuard.apply` into ``out`` (6,): whether any leg was clipped, slewed, tapered.

    Compiled: six legs of a dozen min/max each cost ~25 us a sample in Python, ~1 us here.
    """
    clipped = slewed = tapered = False
    for i in range(6):
        v = min(max(u[i], -limit), limit) if math.isfinite(u[i]) else 0.0      # no number: the valve closes
        clipped |= v != u[i]
        if slew_from_last:
            w = min(max(v, last[i] - slew), last[i] + slew)
            slewed |= w != v
            v = w
        room_out = min(max((leg_max - lengths[i]) / taper, 0.0), 1.0) * limit
        room_in = min(max((lengths[i] - leg_min) / taper, 0.0), 1.0) * limit
        w = min(max(v, -room_in), room_out)
        tapered |= w != v
        out[i] = w
    return clipped, slewed, tapered
