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

    excite -o RUN.mcap [--plant model|mujoco] [--config FILE] [--preset NAME]
           [--duration S] [--amplitude NM] [--box M] [--max-speed M/S]
           [--max-turn-rate RAD/S] [--seed N] [--overwrite]

Drives the robot open loop with torque sequences on the sum and on the difference of the
wheel torques (a quasi-static ramp, steps, a chirp and a PRBS; ``core.excitation``), each
wheel within ``--amplitude`` (default 0.8 ``robot.tau_max``, 0.1 N m without a limit), a weak
feedback keeping the robot near its start; it stops when the robot leaves the box around its
start or passes the speed or turn-rate limit. Writes ``/joint_states`` (wheel angles, speeds
and applied efforts), ``/odom`` and ``/clock`` to RUN.mcap (atomically; an existing file
only with ``--overwrite``). ``--plant mujoco`` excites the MuJoCo robot of the scenario
(``plant.*``; with ``plant.mjcf`` your own model).
"""

from __future__ import annotations

import argparse
import sys

from diffdrive_pid.cli.common import ArgumentParser, print_warning, run_main
from diffdrive_pid.core.errors import UsageError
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
    parser.add_argument('--config', metavar='FILE', help='scenario YAML merged over the preset')
    parser.add_argument('--preset', default='default', help='scenario preset (default: default)')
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
    args = build_parser().parse_args(argv)
    if not 0 <= args.seed <= MAX_SEED:
        raise UsageError(f'--seed must be in [0, 2^63), got {args.seed}')
    settings = ExcitationSettings(args.duration, args.amplitude, args.box, args.max_speed,
                                  args.max_turn_rate, args.seed).checked()
    scenario = load_scenario(args.preset, args.config)
    from diffdrive_pid.physics import make_plant
    plant = make_plant(scenario, args.plant)
    from diffdrive_pid.core.excitation import excite as run_excitation
    from diffdrive_pid.ros.excitation_recording import write_excitation
    robot = scenario.robot
    run = run_excitation(plant, scenario.initial_state_vector() * [1, 1, 1, 0, 0], settings,
                         scenario.control_dt, robot.R, robot.L, robot.tau_max)
    write_excitation(args.output, run, scenario, settings, args.plant, args.overwrite)
    if run.stopped:
        print_warning(f'stopped at t = {run.t[-1]:.2f} s: the robot {run.stopped}')
    print(f'excite: {len(run.t)} samples of {scenario.control_dt:g} s on {args.plant} '
          f'({run.t[-1]:.1f} s; {"; ".join(PARTS)}), torques within '
          f'{run.amplitude:g} N m -> {args.output}')
    return 0


def main() -> int:
    """Entry point of ``excite``."""
    return run_main(lambda: excite(sys.argv[1:]))
