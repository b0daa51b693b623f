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

"""``controller``: the ``ros.controller`` node as an executable."""

from diffdrive_pid.cli.common import ArgumentParser
from diffdrive_pid.cli.node_runner import node_parser, run_node
from diffdrive_pid.core.errors import UsageError
from diffdrive_pid.core.gains import check_gains, gains_from_parameter_file
from diffdrive_pid.ros import controller as node_module
from diffdrive_pid.ros.controller import ControllerNode, DEFAULT_GAINS


def build_parser() -> ArgumentParser:
    """Return the command-line parser of ``controller``."""
    parser = node_parser('controller', node_module)
    parser.add_argument('--gains', nargs='+', metavar='K', type=float,
                        help='initial gains kp1 ki1 kd1 kp2 ki2 kd2 [k_lat] (default: '
                             f'{" ".join(f"{g:g}" for g in DEFAULT_GAINS)}; k_lat, when given, '
                             'is the default of lateral_gain); a gains file loads with '
                             '--ros-args --params-file FILE')
    parser.add_argument('--gains-file', metavar='FILE',
                        help='initial gains from a gains file (gains.yaml of the tuner), only '
                             'with a passing certificate.json beside it for these gains')
    parser.add_argument('--uncertified', action='store_true',
                        help='--gains-file: take the gains without a passing certificate')
    return parser


def initial_gains(args) -> list[float]:
    """Return the gains of ``--gains``, of a certified ``--gains-file``, or the defaults."""
    if args.gains and args.gains_file:
        raise UsageError('--gains and --gains-file do not mix')
    if args.gains:
        return check_gains(args.gains, '--gains')
    if not args.gains_file:
        return list(DEFAULT_GAINS)
    from diffdrive_pid.experiments.certification import certification_problem
    gains = gains_from_parameter_file(args.gains_file)
    problem = certification_problem(gains, args.gains_file)
    if problem and not args.uncertified:
        raise UsageError(f'{args.gains_file} is not certified ({problem}): run certify on it, '
                         'or pass --uncertified to drive with it anyway')
    return gains


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``controller``."""
    return run_node(lambda args, scenario: ControllerNode(scenario, gains=initial_gains(args)),
                    build_parser(), argv)
