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
``episode``: one episode on the running node graph, printed as ``evaluate`` prints it.

    episode --gains KP1 KI1 KD1 KP2 KI2 KD2 [K_LAT] | --paper-gains ga|abc | --gains-file FILE
            [--trajectory circle|sine] [--config FILE] [--preset NAME] [--json]
            [--timeout S] [--wait S] [--keep-gains]
            [--simulator-node NAME] [--controller-node NAME] [--trajectory-node NAME]
            [--live [PORT] [--live-hold S] [--live-optional]] [--ros-args ...]

Sets the controller's gains through its parameter service (a seventh, K_LAT, is its
lateral_gain for this episode; with six it has the scenario's), resets the controller and then
the simulator, and collects /tracking_error until the episode is complete or has diverged.
The record (--json) carries the MSEs, cross_track_rms, cross_track_max and the outcome, the
margins of both linearised loops (as evaluate prints them, from the graph's scenario), and
how late the episode ran: ``stale_torques`` (steps that held a stale torque; 0 in lockstep),
``max_late_s`` (real time's worst lag, ``null`` in lockstep) and ``degraded`` (stale torques,
samples filled in, or no ``/simulator/episode_end``: not the episode lockstep would run).
Without --preset, --config and --trajectory it uses the scenario the running simulator has;
with any of them it pushes that scenario to the three nodes first. Afterwards the controller
gets the gains it had back (--keep-gains leaves the episode's gains on it). Nodes started
renamed (``-r __node:=sim2``) are named with --simulator-node, --controller-node and
--trajectory-node (relative to the namespace of ``-r __ns:=``, or absolute); their private
services and topics (``sim2/reset``, ``sim2/ground_truth``) go with them. --live [PORT]
shows the episode's path against the reference and its wheel torques in Foxglove as the
samples come (ws://127.0.0.1:PORT, 8765 by default), the whole episode once it is scored.

Exit status: 0 done, 2 bad input or a node missing (named within --wait seconds),
1 the graph stopped answering during the episode, 130 interrupted.
"""

from __future__ import annotations

import argparse
import sys

from diffdrive_pid.cli.common import (add_node_arguments, add_preset_option, ArgumentParser,
                                      EXIT_INTERRUPTED, fail, node_arguments, print_error,
                                      print_warning, ros_args_split, run_main)
from diffdrive_pid.cli.evaluate import add_gains_arguments, gains_from_arguments, print_record
from diffdrive_pid.cli.live import add_live_arguments, episode_view, finish_live, start_live
from diffdrive_pid.core.scenario import load_scenario
from diffdrive_pid.tuning.stop import StopSignals

EXIT_GRAPH_FAILED = 1


def build_parser() -> ArgumentParser:
    """Return the command-line parser of ``episode``."""
    parser = ArgumentParser(prog='episode', description=__doc__.split('\n\n')[0].strip(),
                            formatter_class=argparse.RawDescriptionHelpFormatter,
                            epilog=__doc__.split('\n\n', 2)[2])
    add_gains_arguments(parser)
    parser.add_argument('--trajectory', metavar='SHAPE',
                        help="reference shape: circle | sine (default: the running graph's)")
    parser.add_argument('--config', metavar='FILE', help='scenario YAML merged over the preset')
    add_preset_option(parser, None)
    parser.add_argument('--json', action='store_true', help='print one JSON object')
    parser.add_argument('--timeout', type=float, default=60.0, metavar='S',
                        help='longest episode in wall seconds (default: 60)')
    parser.add_argument('--wait', type=float, default=5.0, metavar='S',
                        help='how long to wait for the three nodes (default: 5)')
    parser.add_argument('--keep-gains', action='store_true',
                        help="leave the episode's gains on the controller (default: put back "
                             'the gains it had)')
    add_node_arguments(parser)
    add_live_arguments(parser, "the episode's path and wheel torques")
    return parser


def episode(argv: list[str]) -> int:
    """Parse, run one episode on the running graph, print the result."""
    ours, ros = ros_args_split(argv)
    args = build_parser().parse_args(ours)
    gains = gains_from_arguments(args)
    scenario = None
    if args.preset or args.config or args.trajectory:
        scenario = load_scenario(args.preset or 'default', args.config, args.trajectory)
    for name in ('timeout', 'wait'):
        if not getattr(args, name) > 0:
            fail(f'--{name} must be > 0, got {getattr(args, name)}')

    import rclpy  # noqa: F401 (before the signals are taken, as the graph client below)
    from diffdrive_pid.experiments.live import episode_server
    from diffdrive_pid.ros.graph import EpisodeClient  # noqa: F401
    from diffdrive_pid.ros.messages import node_names
    args.nodes = node_names(node_arguments(args))  # a bad name: exit 2 before any work
    # From here to the exit a signal only sets a flag (start-up included): no traceback
    with StopSignals(final=True) as stop:
        live = start_live(args, episode_server)  # a port it cannot serve: exit 2 at once
        try:
            status = run_episode(args, ros, scenario, gains, stop, live)
            if status == 0:
                finish_live(live, args, stop)
            return status
        finally:
            if live is not None:
                live.close()


def run_episode(args: argparse.Namespace, ros: list[str], scenario, gains, stop: StopSignals,
                live) -> int:
    """Run the episode on the running graph and print it; ``live``: a ``LiveServer`` or None."""
    import rclpy
    from diffdrive_pid.records.episode_samples import lateness
    from diffdrive_pid.ros.graph import EpisodeClient, EpisodeInterrupted, GraphError
    from rclpy.executors import ExternalShutdownException
    from rclpy.signals import SignalHandlerOptions
    from diffdrive_pid.ros.node_support import namespace_clock_remap
    rclpy.init(args=['episode'] + namespace_clock_remap(ros),
               signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node('episode')
    show = episode_view(live, node, args.nodes)
    client, record = None, None
    try:
        client = EpisodeClient(node, scenario, timeout=args.timeout, stop=stop,
                               nodes=args.nodes)
        try:
            scenario = client.wait_for_graph(args.wait)
            if show is not None:
                show.ready(client.executor, args.wait)
        except EpisodeInterrupted:
            return stop.exit_status
        except GraphError as error:
            fail(str(error))
        try:
            record = client.run(gains)
        except EpisodeInterrupted:
            return stop.exit_status
        except GraphError as error:
            print_error(str(error))
            return EXIT_GRAPH_FAILED
        for note in client.last_episode['notes']:
            print_warning(f'episode {client.last_episode["episode"]}: {note}')
        record = {**record, **lateness(client.last_episode['end'],
                                       client.last_episode['filled'])}
    except ExternalShutdownException:
        return EXIT_INTERRUPTED
    finally:
        if show is not None:  # the whole episode, or as far as it went
            show.finish(client and client.executor, scenario,
                        'completed' if record is not None else 'ended',
                        outcome=record and record['outcome'])
        if client is not None:
            if not args.keep_gains:
                restore(client)
            client.close()
        node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    print_record(record, scenario, gains, args.json)
    return 0


def restore(client) -> None:
    """Give the controller its gains back; a warning if it cannot be reached any more."""
    from diffdrive_pid.ros.graph import GraphError
    try:
        client.restore_gains()
    except GraphError as error:
        print_warning(f'could not give {client.controller_name} its gains back: {error}')


def main() -> int:
    """Entry point of ``episode``."""
    return run_main(lambda: episode(sys.argv[1:]))
