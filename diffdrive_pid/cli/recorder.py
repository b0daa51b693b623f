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
``recorder -o FILE.mcap --topics ... | --all``: record until a signal (``ros.recorder``).

The node is ``recorder_<pid>`` (``node_name``), so that two recorders on one graph are told
apart in ``ros2 node list``; ``--ros-args -r __node:=NAME`` names it otherwise.
"""

from __future__ import annotations

import os
import sys
import time
from typing import Any, Sequence

from diffdrive_pid.cli.common import ArgumentParser, ros_args_split, run_main
from diffdrive_pid.ros.mcap_ros2 import DEFAULT_CHUNK_SIZE, DEFAULT_FLUSH_PERIOD
from diffdrive_pid.ros.recorder import DEFAULT_DEPTH, drain, make_executor, Recorder
from diffdrive_pid.tuning.stop import StopSignals
import rclpy
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions


def parse_args(argv: Sequence[str]) -> Any:
    """Parse the ``recorder`` command line."""
    parser = ArgumentParser(
        prog='recorder', description='Record topics to a ROS 2 MCAP file until Ctrl-C, SIGTERM, '
        'SIGHUP, SIGQUIT, SIGUSR1 or SIGUSR2.')
    parser.add_argument('-o', '--output', required=True,
                        help='the .mcap file to write (an existing one is refused)')
    parser.add_argument('--overwrite', action='store_true',
                        help='replace the --output file if it exists')
    which = parser.add_mutually_exclusive_group(required=True)
    which.add_argument('--topics', nargs='+', metavar='TOPIC', help='topics to record')
    which.add_argument('--all', action='store_true', help='record every topic')
    parser.add_argument('--duration', type=float, default=None, metavar='S',
                        help='stop after S seconds')
    parser.add_argument('--depth', type=int, default=DEFAULT_DEPTH,
                        help=f'subscription queue depth (default {DEFAULT_DEPTH})')
    parser.add_argument('--chunk-size', type=int, default=DEFAULT_CHUNK_SIZE, metavar='BYTES',
                        help=f'MCAP chunk size (default {DEFAULT_CHUNK_SIZE})')
    parser.add_argument('--flush-period', type=float, default=DEFAULT_FLUSH_PERIOD,
                        metavar='S', help='finish a chunk at least every S seconds, so that a '
                        f'crash loses at most that much (default {DEFAULT_FLUSH_PERIOD:g})')
    args = parser.parse_args(argv)
    if args.chunk_size < 1:
        parser.error(f'--chunk-size must be >= 1, got {args.chunk_size}')
    if not args.flush_period > 0:
        parser.error(f'--flush-period must be > 0, got {args.flush_period}')
    if args.duration is not None and not args.duration > 0:
        parser.error(f'--duration must be > 0, got {args.duration}')
    if args.depth < 1:
        parser.error(f'--depth must be >= 1, got {args.depth}')
    if os.path.isdir(args.output):
        parser.error(f'{args.output} is a directory; give a .mcap file name')
    if os.path.lexists(args.output) and not args.overwrite:
        parser.error(f'{args.output} exists: give another name, or --overwrite to replace it')
    return args


def node_name() -> str:
    """Return the recorder node's default name: ``recorder_<pid>``, unique on a machine."""
    return f'recorder_{os.getpid()}'


def record(args: Any, ros_args: list[str]) -> int:
    """Record until stopped; return the exit status."""
    with StopSignals(final=True) as stop:
        rclpy.init(args=['recorder'] + ros_args,
                   signal_handler_options=SignalHandlerOptions.NO)
        try:
            node = Node(node_name())
            executor = make_executor(node)
            recorder = Recorder(node, args.output, args.topics, all_topics=args.all,
                                depth=args.depth, chunk_size=args.chunk_size,
                                flush_period=args.flush_period, overwrite=args.overwrite)
            try:
                deadline = (None if args.duration is None
                            else time.monotonic() + args.duration)
                while not stop.requested and (deadline is None or time.monotonic() < deadline):
                    executor.spin_once(timeout_sec=0.05)
                drain(executor, recorder)
            finally:
                recorder.close()
            topics = sum(1 for s in recorder.subscriptions.values() if s is not None)
            print(f'recorder: wrote {recorder.message_count} messages on {topics} topics to '
                  f'{recorder.path}', file=sys.stderr)
            executor.shutdown()
            node.destroy_node()
        finally:
            if rclpy.ok():
                rclpy.shutdown()
    return 0


def main() -> int:
    """Run the ``recorder`` executable."""
    argv, ros_args = ros_args_split(sys.argv[1:])
    return run_main(lambda: record(parse_args(argv), ros_args))
