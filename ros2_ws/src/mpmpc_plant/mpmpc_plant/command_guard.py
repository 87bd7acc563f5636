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
        # Six numbers each sample: plain floats are several times faster than numpy's small-array calls.
        limit, slew, taper = self.valve_limit, self.slew_limit, self.taper_m
        last = self._last.tolist() if self._last is not None else None
        out = []
        clipped = slewed = tapered = False
        for i, (u, length) in enumerate(zip(np.asarray(valve_input, dtype=float).tolist(),
                                            np.asarray(lengths_m, dtype=float).tolist())):
            v = min(max(u, -limit), limit) if math.isfinite(u) else 0.0      # no number: the valve closes
            clipped |= v != u
            if last is not None:
                w = min(max(v, last[i] - slew), last[i] + slew)
                slewed |= w != v
                v = w
            room_out = min(max((self.leg_max_m - length) / taper, 0.0), 1.0) * limit
            room_in = min(max((length - self.leg_min_m) / taper, 0.0), 1.0) * limit
            w = min(max(v, -room_in), room_out)
            tapered |= w != v
            out.append(w)
        self.counts.clipped += clipped
        self.counts.rate_limited += slewed
        self.counts.stroke_limited += tapered
        self._last = np.array(out)
        return self._last.copy()
