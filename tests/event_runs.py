"""Offline runs of the chain with a controller stall or a hand-over to a second controller and back.

The ship side is the offline simulator's (``offline_sim._ShipSide``); the plant applies what the graph's
plant would: its ``TickPolicy`` (the last command held for ``plant.command_timeout_s``, then zero) behind a
one-source rule like ``CommandGate``'s (another controller takes over once the accepted one has been silent
for the timeout), and the controllers do what ``ScheduledSteps`` does over a gap (hold, or restart from rest
once the valves closed) before following the command the leg state says was applied. Time is the sample
grid: no wall clock.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mpmpc_analysis.offline_sim import _ShipSide
from mpmpc_common.input_checks import held_periods, valves_closed
from mpmpc_common.kinematics import stabilizing_leg_lengths
from mpmpc_controller.stabilizer import StabilizerController
from mpmpc_plant.plants import make_plant
from mpmpc_plant.tick_policy import TickPolicy


@dataclass
class EventRun:
    """Per sample k: measured legs (n, 6) [m], leg rates (n, 6) [m/s], applied commands (n, 6), the
    reference of the true attitude (n, 6) [m], and A's commands (n, 6) (NaN where it did not step)."""

    legs: np.ndarray
    rates: np.ndarray
    applied: np.ndarray
    reference: np.ndarray
    commands: np.ndarray


def run_with_events(params, duration_s: float, seed: int, stall: tuple[int, int] | None = None,
                    second: tuple[int, int] | None = None, follow: bool = True) -> EventRun:
    """``duration_s`` of MPMPC; controller A does not step over samples ``stall`` = (first, end); a second
    controller B of the same parameters steps over ``second`` = (first, end) (A, paused from its first
    sample until B took over, keeps stepping, its commands refused while B is accepted). ``follow``
    False: the controllers ignore the applied commands and never ramp (the behaviour before)."""
    dt = params['timing.sample_time_s']
    dt_ns = int(round(dt * 1e9))
    lead_ns = int(round(params['plant.tick_lead_s'] * 1e9))
    timeout_ns = int(params['plant.command_timeout_s'] * 1e9)
    side = _ShipSide(params, duration_s, seed, None)
    n = side.n
    plant = make_plant(params, side.attitude0)
    ticks = TickPolicy(dt_ns, lead_ns, timeout_ns)

    def controller() -> StabilizerController:
        c = StabilizerController.from_params(params, 'mpmpc')
        if not follow:
            c.follow = lambda applied: None
            for _, mpc in c.groups:
                mpc.recovery_limit = mpc.recovery_step = np.inf
        return c
    a, b = controller(), None
    a.reset(plant.lengths_m)
    last_step = {'a': None, 'b': None}
    accepted, accepted_at = 'a', None          # the gate: the accepted source and its last command's time
    out = EventRun(*(np.full((n, 6), np.nan) for _ in range(5)))
    legs, applied = plant.lengths_m, None
    k = 0
    for block in side.blocks():
        for base, held, has, received in zip(block.base, block.held, block.has_forecast, block.received):
            stamp = k * dt_ns
            forecast = received if has else None
            out.legs[k], out.rates[k] = legs, plant.leg_velocities_mps
            a_paused = (stall is not None and stall[0] <= k < stall[1]) or \
                (second is not None and second[0] <= k and accepted == 'a' and k < second[1])
            if second is not None and k == second[0]:
                b = controller()
                b.reset(legs)
            runners = [('a', a)] if not a_paused else []
            if b is not None and second[0] <= k < second[1]:
                runners.append(('b', b))
            for name, c in runners:
                gap = 0 if last_step[name] is None else held_periods(stamp - last_step[name], dt_ns)
                if last_step[name] is not None and valves_closed(gap, dt_ns, timeout_ns):
                    c.reset(legs)
                else:
                    for _ in range(gap):
                        c.hold(legs)
                c.follow(applied)
                valve = c.step(legs, np.asarray(held), forecast).valve
                last_step[name] = stamp
                if name == 'a':
                    out.commands[k] = valve
                now = stamp + 1_000_000                  # the command is in 1 ms after its sample
                if name != accepted and (accepted_at is None or now - accepted_at > timeout_ns):
                    accepted = name                      # the accepted one has been silent: hand-over
                if name == accepted:
                    accepted_at = now
                    ticks.take(valve, stamp, now)
            tick_valve, _ = ticks.tick(stamp + dt_ns - lead_ns)
            legs = plant.step(tick_valve, base)
            applied = plant.applied
            out.applied[k] = applied
            k += 1
    geometry = a.geometry
    truth = np.array([attitude for block in side.blocks() for attitude in block.truth])
    out.reference = stabilizing_leg_lengths(geometry, truth[:, 0], truth[:, 1], params['ship.rotation_centre_depth_m'])
    return out


def leg_error_mm(run: EventRun) -> np.ndarray:
    """Largest leg error of each sample [mm] (n,)."""
    return np.abs(run.legs - run.reference).max(axis=1) * 1e3
