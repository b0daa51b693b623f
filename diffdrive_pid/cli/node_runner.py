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

"""What every node executable's ``main`` does: parse, build the node, spin until stopped."""

from __future__ import annotations

import argparse
import sys
from types import ModuleType
from typing import Any, Callable, Sequence

from diffdrive_pid.cli.common import ArgumentParser, ros_args_split, run_main
from diffdrive_pid.core.scenario import load_scenario, Scenario
from diffdrive_pid.ros.node_support import (make_executor, namespace_clock_remap,
                                            spin_until_shutdown)
from diffdrive_pid.tuning.stop import StopSignals
import rclpy
from rclpy.signals import SignalHandlerOptions


def node_parser(prog: str, module: ModuleType) -> ArgumentParser:
    """Return a node executable's parser: the node module's docstring, the scenario options."""
    from diffdrive_pid.cli.evaluate import add_scenario_arguments
    doc = module.__doc__
    parser = ArgumentParser(prog=prog, description=doc.split('\n\n')[0].strip(),
                            formatter_class=argparse.RawDescriptionHelpFormatter,
                            epilog=doc.split('\n\n', 2)[2])
    add_scenario_arguments(parser)
    return parser


def run_node(build: Callable[[argparse.Namespace, Scenario], Any],
             parser: ArgumentParser, argv: Sequence[str] | None = None) -> int:
    """
    Parse ``argv`` (ours, then ``--ros-args``), build the node, spin it until shutdown.

    ``build(args, scenario)`` returns the node. Exit status 0 on a stop signal (``stop``).
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    ours, ros = ros_args_split(argv)

    def body() -> int:
        args = parser.parse_args(ours)
        scenario = load_scenario(args.preset, args.config, args.trajectory)
        with StopSignals(final=True) as stop:  # start-up included: a signal only sets the flag
            rclpy.init(args=['node'] + namespace_clock_remap(ros),
                       signal_handler_options=SignalHandlerOptions.NO)
            node = None
            executor = None
            try:
                node = build(args, scenario)
                executor = make_executor()
                executor.add_node(node)
                spin_until_shutdown(executor, stop)
            finally:
                if executor is not None:
                    executor.shutdown()
                if node is not None:
                    node.destroy_node()
                if rclpy.ok():
                    rclpy.shutdown()
        return 0

    return run_main(body)
