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
Run the three nodes of this process in real time for t_end wall seconds and summarise.

    python launch_scripts/realtime_demo.py [--gains KP1 KI1 KD1 KP2 KI2 KD2 | --paper-gains ga|abc
        | --gains-file FILE] [--trajectory circle|sine] [--config FILE] [--preset NAME]

Without gains it runs the shipped certified gains (``config/certified/robust_default``: robust
tuning with a delay margin of 2.3 samples on the realistic robot, 50 ms on the default one),
since in real time a late torque is extra delay: gains tuned on the ideal loop (0.72 ms of
delay margin) diverge on a loaded machine. The simulator steps on a wall timer of period
dt / substeps (100 Hz by default) with the last torque it received; the summary says how many
steps used a torque that was not yet fresh and compares the metrics with the lockstep episode
the core computes.
"""

import argparse
import sys
import time

from diffdrive_pid.cli.common import ArgumentParser, run_main
from diffdrive_pid.cli.evaluate import (add_scenario_arguments, episode_report,
                                        gains_from_parameter_file, paper_gains,
                                        scenario_from_arguments)
from diffdrive_pid.core.gains import certified_gains_file, check_gains


def build_parser() -> ArgumentParser:
    """Return the command-line parser."""
    parser = ArgumentParser(prog='realtime_demo.py',
                            description=__doc__.split('\n\n')[0].strip(),
                            formatter_class=argparse.RawDescriptionHelpFormatter,
                            epilog=__doc__.split('\n\n', 2)[2])
    group = parser.add_mutually_exclusive_group()
    group.add_argument('--gains', nargs='+', metavar='K',
                       help='six gains, or seven with k_lat (default: the shipped certified '
                       'gains, config/certified/robust_default/gains.yaml)')
    group.add_argument('--paper-gains', choices=('ga', 'abc'))
    group.add_argument('--gains-file', metavar='FILE')
    add_scenario_arguments(parser)
    return parser


def demo(argv: list) -> int:
    """Run the real-time episode and print the summary."""
    args = build_parser().parse_args(argv)
    if args.paper_gains:
        gains = paper_gains(args.paper_gains)
    elif args.gains:
        gains = check_gains(args.gains, '--gains')
    else:  # certified: a delay margin that real-time lateness does not use up
        gains = gains_from_parameter_file(args.gains_file or certified_gains_file())
    scenario = scenario_from_arguments(args)
    from diffdrive_pid.core.episode import EpisodeRunner
    from diffdrive_pid.ros.graph import InProcessGraph
    t_end = scenario.trajectory.t_end
    with InProcessGraph(scenario, mode='realtime') as graph:
        client = graph.client(timeout=2 * t_end + 10)
        client.wait_for_graph()
        print(f'real time: {t_end:g} s of {scenario.trajectory.shape} at '
              f'{1 / scenario.control_dt:g} Hz ...', flush=True)
        start = time.monotonic()
        record = client.run(gains)
        wall = time.monotonic() - start
        end = client.last_episode['end']  # the client waited END_WAIT for it
        client.close()
    samples = len(client.last_traces['t'])
    stale = 'unknown' if end is None else end['stale_torques']
    print(f'{samples} samples in {wall:.2f} s wall; steps that held a stale torque: {stale}')
    print(episode_report(scenario, gains, record))
    lockstep = EpisodeRunner(scenario).run([gains]).record(0)
    if record['diverged'] or lockstep['diverged']:
        print(f'lockstep (core): diverged={lockstep["diverged"]}, '
              f't_diverged={lockstep["t_diverged"]}')
    else:
        change = record['mse'] / lockstep['mse'] - 1
        print(f'lockstep (core) MSE {lockstep["mse"]:.4e}: real time differs by {change:+.2e}')
    return 0


if __name__ == '__main__':
    sys.exit(run_main(lambda: demo(sys.argv[1:])))
