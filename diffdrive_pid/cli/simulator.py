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

"""``simulator``: the ``ros.simulator`` node as an executable."""

from diffdrive_pid.cli.common import ArgumentParser
from diffdrive_pid.cli.node_runner import node_parser, run_node
from diffdrive_pid.ros import simulator as node_module
from diffdrive_pid.ros.simulator import MODES, SimulatorNode


def build_parser() -> ArgumentParser:
    """Return the command-line parser of ``simulator``."""
    return add_simulator_arguments(node_parser('simulator', node_module))


def add_simulator_arguments(parser: ArgumentParser) -> ArgumentParser:
    """Add ``simulator``'s own options (``--mode``, ``--no-autostart``); return ``parser``."""
    parser.add_argument('--mode', default='lockstep', choices=MODES,
                        help='lockstep (sim time, default) or realtime (100 Hz wall timer)')
    parser.add_argument('--no-autostart', action='store_true',
                        help='wait for /simulator/reset instead of starting episode 1 once '
                             'the controller and trajectory nodes are matched')
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``simulator``."""
    return run_node(lambda args, scenario: SimulatorNode(
        scenario, mode=args.mode, autostart=not args.no_autostart), build_parser(), argv)
