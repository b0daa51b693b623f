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

"""``mujoco_simulator``: the ``ros.mujoco_simulator`` node as an executable."""

from diffdrive_pid.cli.node_runner import node_parser, run_node
from diffdrive_pid.cli.simulator import add_simulator_arguments
from diffdrive_pid.ros import mujoco_simulator as node_module
from diffdrive_pid.ros.mujoco_simulator import MujocoSimulatorNode


def build_parser():
    """Return the command-line parser of ``mujoco_simulator``."""
    return add_simulator_arguments(node_parser('mujoco_simulator', node_module))


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``mujoco_simulator``."""
    return run_node(lambda args, scenario: MujocoSimulatorNode(
        scenario, mode=args.mode, autostart=not args.no_autostart), build_parser(), argv)
