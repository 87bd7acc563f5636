"""The graph's nodes with their algorithms replaced by constant stand-ins: what the ROS side alone costs.

``bench_graph.py --null-algorithms`` measures the graph with ship motion,
prediction, control, the HDUs and the plant's forward kinematics taken out,
and everything else kept: the same nodes, topics, messages, QoS, clocks,
handshake and bookkeeping. The real time and lockstep figures of that graph
bound what any algorithm code can reach on this machine.

In-process, :func:`replaced_algorithms` patches the classes for as long as it
is entered; for node processes this file is the interpreter command
(``python null_algorithms.py -m <module> --ros-args ...``): it patches, then
runs the node module as ``__main__``.
"""
from __future__ import annotations

import runpy
import sys
from contextlib import ExitStack, contextmanager
from typing import Any, Iterator

import numpy as np

import mpmpc_common.kinematics
from mpmpc_controller.stabilizer import ControlOutput, StabilizerController
from mpmpc_plant.plants import GuardedPlant
from mpmpc_predictor.motion_predictor import Forecast, MotionPredictor
from mpmpc_ship_sim.ship_samples import ShipSamples

ATTITUDE = (0.01, -0.02)                       # the ship's constant roll and pitch [rad]


def _attitude(ship: ShipSamples, k: int) -> tuple[float, float]:
    """Stands for ShipSamples.attitude: the ship holds ATTITUDE."""
    return ATTITUDE


def _forecast(predictor: MotionPredictor, roll: float, pitch: float) -> Forecast:
    """Stands for MotionPredictor.update: ATTITUDE over the whole horizon, from the first sample on."""
    horizon = np.tile(ATTITUDE, (predictor.horizon, 1))
    return Forecast(step=0, current=horizon[0], horizon=horizon, filtered=horizon[0], orders=(1, 1))


def _control(controller: StabilizerController, legs: np.ndarray, attitude: np.ndarray,
             forecast: np.ndarray | None) -> ControlOutput:
    """Stands for StabilizerController.step: zero valve input, the present legs as the reference."""
    return ControlOutput(np.zeros(6), np.tile(legs[:, None], (1, controller.horizon)), controller.uses(forecast),
                         np.zeros(6, dtype=bool))


def _hold(plant: GuardedPlant, u: np.ndarray, ship_attitude: tuple[float, float]) -> np.ndarray:
    """Stands for GuardedPlant.step (guard, HDUs, platform): the legs stay where they are."""
    return plant.lengths_m


def _residual(*args: Any, **kwargs: Any) -> np.ndarray:
    """Stands for residual_motion: the platform at its home pose."""
    return np.zeros(6)


def _replace(stack: ExitStack, owner: Any, name: str, value: Any) -> None:
    """Set ``owner.name`` until ``stack`` closes; it must exist, or a renamed algorithm would run on unnoticed."""
    if not hasattr(owner, name):
        raise AttributeError(f'{owner.__name__} has no {name} to replace')
    stack.callback(setattr, owner, name, getattr(owner, name))
    setattr(owner, name, value)


@contextmanager
def replaced_algorithms() -> Iterator[None]:
    """The algorithms of this process replaced by the stand-ins while entered, restored on exit."""
    with ExitStack() as stack:
        _replace(stack, ShipSamples, 'attitude', _attitude)
        _replace(stack, MotionPredictor, 'update', _forecast)
        _replace(stack, StabilizerController, 'step', _control)
        _replace(stack, GuardedPlant, 'step', _hold)
        _replace(stack, mpmpc_common.kinematics, 'residual_motion', _residual)
        plant_core = sys.modules.get('mpmpc_plant.plant_core')    # it imports residual_motion by name
        if plant_core is not None:
            _replace(stack, plant_core, 'residual_motion', _residual)
        yield


if __name__ == '__main__':
    if len(sys.argv) < 3 or sys.argv[1] != '-m':
        sys.exit(f'usage: {sys.argv[0]} -m <node module> [node arguments]')
    module = sys.argv[2]
    sys.argv = [module, *sys.argv[3:]]
    with replaced_algorithms():
        runpy.run_module(module, run_name='__main__', alter_sys=True)
