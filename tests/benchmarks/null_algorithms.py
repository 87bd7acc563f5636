"""The graph's nodes with their algorithms replaced by constant stand-ins: what the ROS side alone costs.

``bench_graph.py --null-algorithms`` measures the graph with ship motion,
prediction, control, the HDUs and the plant's forward kinematics taken out,
and everything else kept: the same nodes, topics, messages, QoS, clocks,
handshake and bookkeeping. The real time and lockstep figures of that graph
bound what any algorithm code can reach on this machine.

In-process, :func:`install` patches the classes; for node processes this file
is the interpreter command (``python null_algorithms.py -m <module> --ros-args
...``): it patches, then runs the node module as ``__main__``.
"""
import runpy
import sys

import numpy as np

import mpmpc_common.kinematics
from mpmpc_controller.stabilizer import ControlOutput, StabilizerController
from mpmpc_plant.hdu_plant import HduBank
from mpmpc_predictor.motion_predictor import Forecast, MotionPredictor
from mpmpc_ship_sim.ship_motion import ShipMotion

_ATTITUDE = (0.01, -0.02)                      # [rad], a level-enough ship


def _forecast(predictor: MotionPredictor, roll: float, pitch: float) -> Forecast:
    horizon = np.tile(_ATTITUDE, (predictor.horizon, 1))
    return Forecast(step=0, current=horizon[0], horizon=horizon, filtered=horizon[0], orders=(1, 1))


def _control(controller: StabilizerController, legs: np.ndarray, attitude, forecast) -> ControlOutput:
    return ControlOutput(np.zeros(6), np.tile(legs[:, None], (1, controller.horizon)), controller.uses(forecast))


def _residual(*args, **kwargs) -> np.ndarray:
    return np.zeros(6)


def _replace(owner, name: str, value) -> None:
    """Set ``owner.name``, which must exist: a renamed algorithm would otherwise run on unnoticed."""
    if not hasattr(owner, name):
        raise AttributeError(f'{owner.__name__} has no {name} to replace')
    setattr(owner, name, value)


def install() -> None:
    """Replace the algorithms in this process (before the nodes are built)."""
    _replace(ShipMotion, 'attitude', lambda self, t: _ATTITUDE)
    _replace(MotionPredictor, 'update', _forecast)
    _replace(StabilizerController, 'step', _control)
    _replace(HduBank, 'step', lambda self, u: None)
    _replace(mpmpc_common.kinematics, 'residual_motion', _residual)
    plant_node = sys.modules.get('mpmpc_plant.plant_node')    # already imported by name
    if plant_node is not None:
        _replace(plant_node, 'residual_motion', _residual)


if __name__ == '__main__':
    if len(sys.argv) < 3 or sys.argv[1] != '-m':
        sys.exit(f'usage: {sys.argv[0]} -m <node module> [node arguments]')
    install()
    module = sys.argv[2]
    sys.argv = [module, *sys.argv[3:]]
    runpy.run_module(module, run_name='__main__', alter_sys=True)
