"""Console-script entry points: the command line is parsed (argparse alone) and the files it names get
their first, bounded check (mpmpc_common.input_files) before the program's modules load, so --help, a
bad option and a bad file answer in a fraction of a second."""
from __future__ import annotations

import importlib
import sys

from mpmpc_common.cli_args import PARSERS
from mpmpc_common.input_files import InputFileError, check_params_file, check_program_inputs, ros_params_files

# program -> module whose main(argv) runs it
MODULES = {'mpmpc-sim': 'mpmpc_analysis.sim_cli', 'mpmpc-launch': 'mpmpc_bringup.launch_cli',
           'mpmpc-record': 'mpmpc_recording.recorder_node', 'mpmpc-replay': 'mpmpc_recording.replay_cli',
           'mpmpc-report': 'mpmpc_recording.report_cli', 'mpmpc-identify': 'mpmpc_analysis.identify_cli',
           'mpmpc-params': 'mpmpc_bringup.params_cli', 'mpmpc-visualizer': 'mpmpc_bringup.visualizer_node',
           'mpmpc-sweep': 'mpmpc_analysis.sweep_cli'}
# Programs that take ROS arguments after their own (rclpy removes them).
_ROS = {'mpmpc-record', 'mpmpc-visualizer'}


def run(prog: str, argv: list[str] | None = None) -> int:
    """Parse ``argv`` (default sys.argv[1:]) for ``prog``, then run its main."""
    args = sys.argv[1:] if argv is None else argv
    own = args[:args.index('--ros-args')] if '--ros-args' in args else args
    parser = PARSERS[prog]()
    parsed = parser.parse_known_args(own)[0] if prog in _ROS else parser.parse_args(own)   # exits on --help / errors
    try:
        check_program_inputs(prog, parsed)
        for path in ros_params_files(args) if prog in _ROS else ():
            check_params_file(path)
    except InputFileError as exc:
        print(f'{prog}: {exc}', file=sys.stderr)
        return 2
    try:
        main = importlib.import_module(MODULES[prog]).main      # seconds: numpy, scipy, rclpy, numba
    except KeyboardInterrupt:                                    # Ctrl-C before the program started
        print(f'\n{prog}: interrupted', file=sys.stderr)
        return 130
    return main([prog, *args] if prog in _ROS else args)


def _entry(prog: str):
    return lambda: run(prog)


sim, launch, record, replay, report, identify, params, visualizer, sweep = (
    _entry(p) for p in ('mpmpc-sim', 'mpmpc-launch', 'mpmpc-record', 'mpmpc-replay', 'mpmpc-report',
                        'mpmpc-identify', 'mpmpc-params', 'mpmpc-visualizer', 'mpmpc-sweep'))
