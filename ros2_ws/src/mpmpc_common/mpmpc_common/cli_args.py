"""The command lines of every mpmpc program, with argparse alone (no numpy, no rclpy).

The console scripts (``mpmpc_bringup.cli``) parse here first, so ``--help`` and a bad option
answer at once; each program's ``main`` parses with the same parser.
"""
from __future__ import annotations

import argparse
import os

from mpmpc_common.realtime import add_realtime_arguments

FORMATTER = argparse.RawDescriptionHelpFormatter


def _parser(prog: str, description: str) -> argparse.ArgumentParser:
    return argparse.ArgumentParser(prog=prog, description=description, formatter_class=FORMATTER)


def add_run_arguments(parser: argparse.ArgumentParser) -> None:
    """The options mpmpc-sim and mpmpc-launch share."""
    parser.add_argument('--controller', choices=('mpc', 'mpmpc', 'both'), default='both',
                        help='traditional MPC, MPMPC, or both one after the other on the same sea (default both)')
    parser.add_argument('--duration', type=float, default=200.0, help='simulated seconds (default 200)')
    parser.add_argument('--seed', type=int, help='sea and IMU-noise seed (default: sea.seed of the parameters, 0)')
    parser.add_argument('--plant', choices=('hydraulic', 'linear'),
                        help='simulated plant (default: plant.model of the parameters, hydraulic)')
    parser.add_argument('--params', metavar='FILE.yaml',
                        help='ROS 2 parameter YAML overriding some defaults (default: none; mpmpc-params lists them)')
    parser.add_argument('--json', metavar='FILE', help='write the metrics here (default: not written)')


def sim_parser() -> argparse.ArgumentParser:
    parser = _parser('mpmpc-sim', """\
The offline MPC-vs-MPMPC comparison on one simulated sea.

Ship motion, IMU, predictor, controller and plant step by step without ROS (the same
objects the nodes hold; ship, IMU and predictor a block of samples ahead, in a second
process with --pipeline); prints the scenario, a table of the scores (leg errors, the
platform's remaining motion, saturation counts) and a warning line for a controller
that ran into a limit.""")
    add_run_arguments(parser)
    parser.add_argument('--pipeline', action=argparse.BooleanOptionalAction, default=None,
                        help='run ship, IMU and predictor a block of samples ahead in a second process; the '
                             'same results (default: on when this process may use 2 or more CPUs)')
    return parser


def launch_parser() -> argparse.ArgumentParser:
    parser = _parser('mpmpc-launch', """\
Run the ROS 2 graph (ship/IMU, predictor, controller, HDUs) and score it.

By default the four nodes run in five processes (one each, plus this launcher with the
graph monitor, which owns /clock in lockstep); --in-process composes them in one
executor. Lockstep advances /clock one sample when every node answered, so the run
equals mpmpc-sim of the same seed; realtime runs on the wall clock.""")
    add_run_arguments(parser)
    parser.add_argument('--clock', choices=('realtime', 'lockstep'), default='lockstep',
                        help='lockstep: simulated time, one sample when all answered; realtime: wall clock '
                             '(default lockstep)')
    parser.add_argument('--in-process', action='store_true',
                        help='compose all nodes in one executor in this process (default: five processes)')
    parser.add_argument('--record', metavar='FILE.mcap',
                        help='record each run to MCAP; with --controller both FILE_mpc.mcap and FILE_mpmpc.mcap '
                             '(default: not recorded)')
    parser.add_argument('--visualize', action='store_true',
                        help='run mpmpc-visualizer in the launcher: 3-D markers on /visualization/markers, about '
                             '30 Hz, recorded with --record (default: off)')
    parser.add_argument('--foreign-graph', choices=('refuse', 'report'), default='refuse',
                        help='other nodes or chain publishers on the ROS domain when the graph is up: refuse to '
                             'run (exit 1, status failed:foreign_graph) or run and report them (status '
                             'degraded:foreign_graph) (default refuse)')
    add_realtime_arguments(parser)
    return parser


def record_parser() -> argparse.ArgumentParser:
    parser = _parser('mpmpc-record', """\
Record every graph topic, /diagnostics, /clock and the visualizer's markers to an MCAP
file, and write /tf and /tf_static of the ship and the platform into it.

Log time is the arrival time on the wall clock, or with --sim-time the latest /clock
plus the recording's start. The file is finished on Ctrl-C or SIGTERM; after a SIGKILL
every chunk already closed (at most 0.25 s old) can still be read. ROS arguments
(--ros-args ...) may follow.""")
    parser.add_argument('file', metavar='FILE.mcap', help='the MCAP file to write (overwritten)')
    parser.add_argument('--sim-time', action='store_true',
                        help='log times from /clock, for a lockstep graph (default: wall clock)')
    parser.add_argument('--params', metavar='FILE.yaml',
                        help='the parameter YAML the graph runs with, kept in the metadata (default: the defaults)')
    parser.add_argument('--seed', type=int, help='the sea seed the graph runs with, kept in the metadata '
                                                 '(default: sea.seed)')
    parser.add_argument('--controller', choices=('mpc', 'mpmpc'),
                        help='controller mode of the run (default: what the controller reports on /diagnostics)')
    parser.add_argument('--duration', type=float,
                        help='planned run length [s], lets reports measure the loss (default: unknown)')
    return parser


def replay_parser() -> argparse.ArgumentParser:
    parser = _parser('mpmpc-replay', """\
Play an MCAP recording back onto ROS 2, or rerun a controller on its sea.

Playback republishes the recorded messages (serialized, unchanged) with their recorded
timing, scaled by --rate, with the QoS their publishers offered, and publishes /clock
with the recording's time so that use_sim_time nodes follow it (the recorded /clock is
not republished).

--rerun mpc|mpmpc plays nothing: it feeds the recorded IMU stream through the
predictor, controller and plant again (the offline loop), scores them against the
recorded true ship motion and prints the metrics of mpmpc-sim.""")
    parser.add_argument('file', metavar='FILE.mcap', help='the recording')
    parser.add_argument('--rate', type=float, default=1.0, help='playback speed factor (default 1)')
    parser.add_argument('--topics', nargs='+', metavar='TOPIC', help='play only these topics (default: all)')
    parser.add_argument('--loop', action='store_true', help='play again and again until Ctrl-C (default: once)')
    parser.add_argument('--no-clock', action='store_true', help='do not publish /clock (default: publish it)')
    parser.add_argument('--wait', type=float, default=1.0, metavar='S',
                        help='seconds to wait for subscribers before playing (default 1)')
    parser.add_argument('--rerun', choices=('mpc', 'mpmpc'),
                        help='rerun this controller offline on the recorded sea instead of playing (default: play)')
    parser.add_argument('--plant', choices=('hydraulic', 'linear'),
                        help='with --rerun: the plant to rerun on (default: the recorded plant.model)')
    parser.add_argument('--json', metavar='FILE', help='with --rerun: write the metrics here (default: not written)')
    parser.add_argument('--record', metavar='FILE.mcap',
                        help='with --rerun: write the rerun as a lockstep recording that mpmpc-report reads '
                             '(default: not written)')
    return parser


def report_parser() -> argparse.ArgumentParser:
    parser = _parser('mpmpc-report', """\
Metrics, figures and a summary table from MCAP recordings of the graph.

Writes to --out DIR: metrics.json (the shape of mpmpc-sim --json, plus a recording
section), the paper's figures as PNG (ship roll and pitch, FIGURES 2-3; raw vs filtered
IMU, 4; prediction error 1 and 16 steps ahead, 5; leg displacement error, 18; the
leg with the largest error against its reference and its valve command; platform vs
ship attitude; residual surge/sway/heave/roll/pitch/yaw, 26-31; saturated samples
shaded) and report.md with a table like TABLE 6. Recordings of different controllers
on the same sea are reported side by side; other files each get a subdirectory.""")
    parser.add_argument('files', nargs='+', metavar='FILE.mcap',
                        help='recordings (mpmpc-launch --record, mpmpc-record)')
    parser.add_argument('--out', required=True, metavar='DIR', help='where to write the report (required)')
    parser.add_argument('--allow-partial', action='store_true',
                        help='exit 0 even when a recording is not scored whole: gaps, truncation, lost samples '
                             '(default: exit 1 then)')
    parser.add_argument('--animate', metavar='OUT.mp4|OUT.gif',
                        help='also write an animation of ship and platform, MPC and MPMPC side by side, a few '
                             'seconds around the largest leg error (GIF where ffmpeg is missing; default: none)')
    return parser


def identify_parser() -> argparse.ArgumentParser:
    parser = _parser('mpmpc-identify', """\
Identify one HDU of the plant of plant.model as the paper did (III.B).

Drives one leg with seeded white noise (ship still), estimates the delay and a
third-order transfer function like eq. 10 on one record, scores it on another (NRMSE
fit and eq. 11 error), prints the comparison with eq. 10 and a controller.model
parameter file that the other tools take with --params.

--legs all identifies every leg of the rig the same way, and each leg's extension and
retraction gain and valve overlap; prints the common model (the median leg's) and the
controller.legs corrections, and --write-params writes them into a copy of --params.""")
    parser.add_argument('--params', metavar='FILE.yaml',
                        help='ROS 2 parameter YAML overriding some defaults; plant.model picks the plant '
                             '(default: the defaults, hydraulic)')
    parser.add_argument('--json', metavar='FILE', help='write the identification here (default: not written)')
    parser.add_argument('--plot', metavar='FILE.png', help='write the FIGURE 10 style figure here (default: none)')
    parser.add_argument('--leg', type=int, choices=range(1, 7), default=1, metavar='1..6',
                        help='leg to identify (default 1)')
    parser.add_argument('--duration', type=float, default=20.0,
                        help='seconds of each record, estimation and validation (default 20)')
    parser.add_argument('--amplitude', type=float, default=2.0, help='white-noise bound [input units] (default 2)')
    parser.add_argument('--seed', type=int, default=0,
                        help='noise seed of the estimation record; validation uses seed + 1 (default 0)')
    parser.add_argument('--legs', nargs='+', metavar='all|1..6',
                        help='identify these legs (all, or numbers 1..6), each also its direction gains and its '
                             'valve overlap from a slow ramp, and the common model with per-leg corrections '
                             '(default: --leg alone, as the paper)')
    parser.add_argument('--write-params', metavar='OUT.yaml',
                        help='write the --params file with the identified controller.model (and, with --legs all, '
                             'controller.legs) in place: one file for the other tools\' --params '
                             '(default: not written)')
    return parser


def params_parser() -> argparse.ArgumentParser:
    parser = _parser('mpmpc-params', """\
Every parameter with its value, unit, allowed range, meaning and source.

The list comes from the descriptors every node declares and the defaults file with its
comments; with --params FILE the values are those in force after the file's overrides
(checked as a run checks them).""")
    parser.add_argument('pattern', nargs='?', default='',
                        help='list only the parameters whose name contains this text (default: all)')
    parser.add_argument('--params', metavar='FILE.yaml',
                        help='ROS 2 parameter YAML whose overrides to show in force (default: none, the defaults)')
    parser.add_argument('--markdown', action='store_true', help='print a markdown table (default: plain text)')
    return parser


def visualizer_parser() -> argparse.ArgumentParser:
    return _parser('mpmpc-visualizer', """\
The platform in 3-D for Foxglove or RViz, about 30 Hz, off the 100 Hz chain.

Subscribes to /ship/true_pose and /hdu/leg_state; for every third sample publishes a
visualization_msgs/MarkerArray on /visualization/markers (frame world: deck, lower and
upper platform, the six legs coloured by their tracking error, the level attitude as a
ghost) and the tracking errors on /visualization/leg_error (sensor_msgs/JointState,
positions in m); /tf too where tf2_msgs is installed. Parameters as every node:
--ros-args --params-file FILE.yaml (mpmpc-params lists them); use_sim_time:=true in a
lockstep graph.""")


def sweep_parser() -> argparse.ArgumentParser:
    parser = _parser('mpmpc-sweep', """\
Offline runs over sea state x heading x seed x controller on Dask, with workability output.

Each case is one mpmpc-sim run (same code, same numbers); its row is written to
DIR/results.parquet as soon as it finishes, and a rerun with the same DIR runs only
the cases not there yet. With no --scheduler the cases run on an embedded Dask
LocalCluster of --workers processes.""")
    axis = 'values and START:STOP:STEP ranges (STOP included)'
    parser.add_argument('--hs', nargs='*', default=['2.1'], help=f'significant wave heights [m]: {axis} (default 2.1)')
    parser.add_argument('--period', nargs='*', default=['5.4'], help=f'ITTC mean periods T1 [s]: {axis} (default 5.4)')
    parser.add_argument('--heading', nargs='*', default=['165'],
                        help=f'wave headings, 180 = head sea [deg]: {axis} (default 165)')
    parser.add_argument('--seeds', type=int, default=1, help='seeds per sea: sea.seed, sea.seed + 1, ... (default 1)')
    parser.add_argument('--duration', type=float, default=200.0, help='simulated seconds per case (default 200)')
    parser.add_argument('--controller', choices=('mpc', 'mpmpc', 'both'), default='both',
                        help='controllers to run on each case (default both)')
    parser.add_argument('--plant', choices=('hydraulic', 'linear'),
                        help='simulated plant (default: plant.model of the parameters, hydraulic)')
    parser.add_argument('--params', metavar='FILE.yaml',
                        help='ROS 2 parameter YAML overriding some defaults (default: none)')
    parser.add_argument('--out', required=True, metavar='DIR',
                        help='sweep directory: results.parquet, summary.md, figures (required)')
    parser.add_argument('--workers', type=int, default=os.cpu_count() or 1,
                        help='worker processes of the embedded LocalCluster (default: the core count)')
    parser.add_argument('--scheduler', metavar='ADDRESS',
                        help='address of a running Dask scheduler, e.g. tcp://host:8786 '
                             '(default: an embedded LocalCluster)')
    parser.add_argument('--scatter', metavar='FILE.csv',
                        help='CSV of hs_m, period_s, probability [, heading_deg]: the operability weighted by '
                             'occurrence (default: none)')
    return parser


PARSERS = {'mpmpc-sim': sim_parser, 'mpmpc-launch': launch_parser, 'mpmpc-record': record_parser,
           'mpmpc-replay': replay_parser, 'mpmpc-report': report_parser, 'mpmpc-identify': identify_parser,
           'mpmpc-params': params_parser, 'mpmpc-visualizer': visualizer_parser,
           'mpmpc-sweep': sweep_parser}
