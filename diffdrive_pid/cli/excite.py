# Copyright 2026 The diffdrive_pid Authors
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.

"""
``excite``: a safe excitation run of the robot for ``identify``, recorded to MCAP.

    excite -o RUN.mcap [--plant model|mujoco | --graph [--wait S] [--timeout S]]
           [--config FILE] [--preset NAME] [--duration S] [--amplitude NM] [--box M]
           [--max-speed M/S] [--max-turn-rate RAD/S] [--seed N] [--overwrite]
           [--ros-args ...]

Drives the robot open loop with torque sequences on the sum and on the difference of the
wheel torques (a quasi-static ramp, steps, a chirp and a PRBS; ``core.excitation``), each
wheel within ``--amplitude`` (default 0.8 ``robot.tau_max``, 0.1 N m without a limit), a weak
feedback keeping the robot near its start; it stops when the robot leaves the box around its
start or passes the speed or turn-rate limit. Writes ``/joint_states`` (wheel angles, speeds
and applied efforts), ``/odom`` and ``/clock`` to RUN.mcap (atomically; an existing file
only with ``--overwrite``). ``--plant mujoco`` excites the MuJoCo robot of the scenario
(``plant.*``; with ``plant.mjcf`` your own model).

``--graph`` drives the robot of a running graph instead (``ros.excitation_graph``): whatever
publishes ``/odom`` and takes ``/wheel_torques``, stepping once per ``/odom``; the recording's
stamps are the graph's. On our ``simulator`` or ``mujoco_simulator`` the run is an episode
started with ``/simulator/reset``, from rest and as long as ``--duration`` (its
``trajectory.t_end`` and ``initial_state`` are put back afterwards); a real robot's drivers are
driven as they are (``--odom-topic``; ``--efforts-topic`` and ``--joint-order`` for a
ros2_control effort controller). Refused while another node (a controller) publishes
``/wheel_torques``.
``--config``/``--preset`` must describe that robot (``R`` and ``L`` turn the odometry's twist
into wheel speeds, ``robot.tau_max`` bounds the torques). Ctrl-C stops the run, zeroes the
torques and writes what was recorded.

Exit status: 0 done, 2 bad input or no robot within ``--wait``, 130 interrupted.
"""

from __future__ import annotations

import argparse
from dataclasses import replace
import sys

from diffdrive_pid.cli.common import (add_preset_option, ArgumentParser, print_warning,
                                      ros_args_split, run_main)
from diffdrive_pid.core.errors import RunFailure, UsageError
from diffdrive_pid.core.excitation import ExcitationSettings, PARTS
from diffdrive_pid.core.scenario import load_scenario, MAX_SEED


def build_parser() -> ArgumentParser:
    """Return the command-line parser of ``excite``."""
    defaults = ExcitationSettings()
    parser = ArgumentParser(prog='excite', description=__doc__.split('\n\n')[0].strip(),
                            formatter_class=argparse.RawDescriptionHelpFormatter,
                            epilog=__doc__.split('\n\n', 2)[2])
    parser.add_argument('-o', '--output', required=True, metavar='RUN.mcap',
                        help='the recording to write')
    parser.add_argument('--plant', default='model', metavar='model|mujoco',
                        help="the robot: the core's model (default) or MuJoCo")
    parser.add_argument('--graph', action='store_true',
                        help='the robot of a running graph (/odom in, /wheel_torques out)')
    parser.add_argument('--wait', type=float, default=5.0, metavar='S',
                        help='--graph: how long to wait for the robot (default: 5)')
    parser.add_argument('--timeout', type=float, default=2.0, metavar='S',
                        help='--graph: longest wait for the next /odom (default: 2)')
    parser.add_argument('--odom-topic', default='odom', metavar='TOPIC',
                        help='--graph: the odometry to read (default: odom)')
    parser.add_argument('--efforts-topic', default='', metavar='TOPIC',
                        help='--graph: also send the torques there as plain efforts in '
                             '--joint-order (a ros2_control effort controller)')
    parser.add_argument('--joint-order', default='left_wheel_joint,right_wheel_joint',
                        metavar='J1,J2', help='--graph: the joints of --efforts-topic '
                                              '(default: left_wheel_joint,right_wheel_joint)')
    parser.add_argument('--config', metavar='FILE', help='scenario YAML merged over the preset')
    add_preset_option(parser)
    parser.add_argument('--duration', type=float, default=defaults.duration,
                        help=f'seconds (default: {defaults.duration:g})')
    parser.add_argument('--amplitude', type=float, default=defaults.amplitude,
                        help='N m per wheel (default: 0.8 robot.tau_max, 0.1 without a limit)')
    parser.add_argument('--box', type=float, default=defaults.box,
                        help=f'half side of the square around the start, m '
                             f'(default: {defaults.box:g})')
    parser.add_argument('--max-speed', type=float, default=defaults.max_speed,
                        help=f'm/s (default: {defaults.max_speed:g})')
    parser.add_argument('--max-turn-rate', type=float, default=defaults.max_turn_rate,
                        help=f'rad/s (default: {defaults.max_turn_rate:g})')
    parser.add_argument('--seed', type=int, default=0, help='the PRBS seed (default: 0)')
    parser.add_argument('--overwrite', action='store_true', help='replace RUN.mcap if it exists')
    return parser


def excite(argv: list[str]) -> int:
    """Parse, run the excitation, write the recording."""
    ours, ros = ros_args_split(argv)
    args = build_parser().parse_args(ours)
    if not 0 <= args.seed <= MAX_SEED:
        raise UsageError(f'--seed must be in [0, 2^63), got {args.seed}')
    for name in ('wait', 'timeout'):
        if not getattr(args, name) > 0:
            raise UsageError(f'--{name} must be > 0, got {getattr(args, name)}')
    if ros and not args.graph:
        raise UsageError('--ros-args needs --graph')
    settings = ExcitationSettings(args.duration, args.amplitude, args.box, args.max_speed,
                                  args.max_turn_rate, args.seed).checked()
    scenario = load_scenario(args.preset, args.config)
    from diffdrive_pid.core.excitation import excite as run_excitation
    from diffdrive_pid.ros.excitation_recording import write_excitation
    robot = scenario.robot
    status = 0
    if args.graph:
        run, status = excite_graph(scenario, settings, args, ros)
        if run is None:
            return status
        where = 'graph'
    else:
        from diffdrive_pid.physics import make_plant
        plant = make_plant(scenario, args.plant)
        run = run_excitation(plant, scenario.initial_state_vector() * [1, 1, 1, 0, 0],
                             settings, scenario.control_dt, robot.R, robot.L, robot.tau_max)
        where = args.plant
    write_excitation(args.output, run, scenario, settings, where, args.overwrite)
    if run.stopped:
        print_warning(f'stopped at t = {run.t[-1]:.2f} s: the robot {run.stopped}')
    print(f'excite: {len(run.t)} samples of {scenario.control_dt:g} s on {where} '
          f'({run.t[-1]:.1f} s; {"; ".join(PARTS)}), torques within '
          f'{run.amplitude:g} N m -> {args.output}')
    return status


def excite_graph(scenario, settings: ExcitationSettings, args, ros: list[str]):
    """Run the excitation on the graph's robot; return the run (None: nothing ran), status."""
    import numpy as np
    import rclpy
    from diffdrive_pid.core.excitation import excite as run_excitation
    from diffdrive_pid.core.plant import PlantStopped
    from diffdrive_pid.ros.excitation_graph import GraphPlant
    from diffdrive_pid.ros.node_support import make_executor, namespace_clock_remap
    from diffdrive_pid.tuning.stop import StopSignals
    from rclpy.signals import SignalHandlerOptions
    robot = scenario.robot
    from diffdrive_pid.records.names import joint_order_indices
    joints = tuple(j.strip() for j in args.joint_order.split(','))
    joint_order_indices(joints, '--joint-order')
    with StopSignals(final=True) as stop:
        rclpy.init(args=['excite'] + namespace_clock_remap(ros),
                   signal_handler_options=SignalHandlerOptions.NO)
        node = rclpy.create_node('excite')
        executor = make_executor()
        executor.add_node(node)
        plant = GraphPlant(node, executor, robot, args.timeout, stop, args.odom_topic,
                           args.efforts_topic, joints)
        try:
            try:
                plant.wait_for_robot(args.wait)
            except RunFailure as error:
                raise UsageError(str(error)) from None
            note = plant.prepare_simulator(settings.duration + scenario.control_dt,
                                           scenario.sampling.dt)
            if note:
                print(f'excite: {note}', file=sys.stderr)
            run = run_excitation(plant, (0.0,) * 5, settings, scenario.control_dt, robot.R,
                                 robot.L, robot.tau_max)
        except PlantStopped:  # a stop before the first step: nothing to write
            return None, stop.exit_status
        finally:
            plant.release()
            plant.restore_simulator()
            executor.shutdown()
            node.destroy_node()
            if rclpy.ok():
                rclpy.shutdown()
    stamps = np.asarray(plant.stamps[:len(run.t)], dtype=float)
    return replace(run, t=(stamps - stamps[0]) / 1e9), stop.exit_status if stop.requested else 0


def main() -> int:
    """Entry point of ``excite``."""
    return run_main(lambda: excite(sys.argv[1:]))
