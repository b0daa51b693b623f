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

"""``trajectory``: the ``ros.trajectory`` node as an executable."""

from diffdrive_pid.cli.common import ArgumentParser
from diffdrive_pid.cli.node_runner import node_parser, run_node
from diffdrive_pid.ros import trajectory as node_module
from diffdrive_pid.ros.trajectory import TrajectoryNode


def build_parser() -> ArgumentParser:
    """Return the command-line parser of ``trajectory``."""
    parser = node_parser('trajectory', node_module)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``trajectory``."""
    return run_node(lambda args, scenario: TrajectoryNode(scenario), build_parser(), argv)
