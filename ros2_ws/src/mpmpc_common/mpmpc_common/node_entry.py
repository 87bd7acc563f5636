"""Console-script entry points of the four nodes: the parameter files of ``--ros-args --params-file``
get their first, bounded check (mpmpc_common.input_files) before the node's module loads (numba,
scipy, rclpy: seconds and ~250 MB), so a file that is no parameter file is refused at once."""
from __future__ import annotations

import importlib
import sys

from .input_files import InputFileError, check_params_file, ros_params_files

# program -> module whose main(argv) runs the node
NODES = {'mpmpc-controller': 'mpmpc_controller.controller_node', 'mpmpc-plant': 'mpmpc_plant.plant_node',
         'mpmpc-predictor': 'mpmpc_predictor.predictor_node', 'mpmpc-ship-sim': 'mpmpc_ship_sim.ship_sim_node'}


def run(prog: str, argv: list[str] | None = None) -> int:
    """Check the parameter files of ``argv`` (default sys.argv), then run ``prog``'s node on it."""
    argv = sys.argv if argv is None else argv
    try:
        for path in ros_params_files(argv[1:]):
            check_params_file(path)
    except InputFileError as exc:
        print(f'{prog}: {exc}', file=sys.stderr)
        return 2
    return importlib.import_module(NODES[prog]).main(argv)


def _entry(prog: str):
    return lambda: run(prog)


controller, plant, predictor, ship_sim = (_entry(p) for p in NODES)
