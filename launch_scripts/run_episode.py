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
Run one lockstep episode through the simulator, controller and trajectory nodes of this process.

    python launch_scripts/run_episode.py --gains KP1 KI1 KD1 KP2 KI2 KD2
        | --paper-gains ga|abc | --gains-file FILE
        [--trajectory circle|sine] [--config FILE] [--preset NAME] [--plant model|mujoco]
        [--json] [--record FILE]

Prints what `evaluate` prints for the same arguments (the core computes the same numbers);
--record writes the episode's topics (/clock, /odom, /reference, /reference_path,
/wheel_torques, /tracking_error) to an MCAP file with the run metadata. --plant mujoco starts
mujoco_simulator's node instead of simulator's (the MuJoCo graph in this process).
"""

import argparse
import sys

from diffdrive_pid.cli.common import ArgumentParser, run_main
from diffdrive_pid.cli.evaluate import (add_gains_arguments, add_scenario_arguments,
                                        gains_from_arguments, print_record,
                                        scenario_from_arguments)


def build_parser() -> ArgumentParser:
    """Return the command-line parser."""
    parser = ArgumentParser(prog='run_episode.py', description=__doc__.split('\n\n')[0].strip(),
                            formatter_class=argparse.RawDescriptionHelpFormatter,
                            epilog=__doc__.split('\n\n', 2)[2])
    add_gains_arguments(parser)
    add_scenario_arguments(parser)
    parser.add_argument('--plant', default='model', choices=('model', 'mujoco'),
                        help="the simulator's plant: the core's model (default) or MuJoCo")
    parser.add_argument('--json', action='store_true', help='print one JSON object')
    parser.add_argument('--record', metavar='FILE',
                        help="also record the episode's topics to this MCAP file (an existing "
                             'one is refused unless --overwrite)')
    parser.add_argument('--overwrite', action='store_true',
                        help='replace the --record file if it exists')
    return parser


def run_episode(argv: list) -> int:
    """Build the graph in this process, run one episode, print the result."""
    args = build_parser().parse_args(argv)
    gains = gains_from_arguments(args)
    scenario = scenario_from_arguments(args)
    from diffdrive_pid.ros.graph import InProcessGraph
    with InProcessGraph(scenario, plant=args.plant) as graph:
        client = graph.client()
        client.wait_for_graph()
        recorder = None
        if args.record:
            recorder = start_recorder(graph, client, args.record, scenario, gains,
                                      args.overwrite)
        try:
            record = client.run(gains)
        finally:
            if recorder is not None:
                from diffdrive_pid.ros.recorder import drain
                drain(graph.executor, recorder)
                recorder.close()
        client.close()
    print_record(record, scenario, gains, args.json, args.plant)
    return 0


def start_recorder(graph, client, path, scenario, gains, overwrite=False):
    """Return a recorder of the run topics, subscribed and matched."""
    from diffdrive_pid.ros.recorder import Recorder, RUN_TOPICS, wait_for_topics
    recorder = Recorder(client.node, path, RUN_TOPICS, overwrite=overwrite)
    recorder.add_run_metadata(scenario, gains=list(gains), source='run_episode.py')
    wait_for_topics(graph.executor, recorder)
    return recorder


if __name__ == '__main__':
    sys.exit(run_main(lambda: run_episode(sys.argv[1:])))
