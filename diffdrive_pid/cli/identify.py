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
``identify``: the robot's parameters from a recording, with intervals, for robust tuning.

    identify RUN.mcap [--config BASE] [--preset NAME] [--params m,I,c,d] [-o DIR]
             [--holdout SHARE] [--window N] [--confidence C] [--seed N] [--json]

Fits the parameters of ``robot.*`` named by ``--params`` (of m, I, c, d, k, Iw; default
m,I,c,d) to the recording's ``/joint_states`` (wheel speeds and efforts) by equation-error
least squares over windows of ``--window`` samples (``core.identify``), the others kept at the
base scenario's (``--preset``, ``--config``): ``R`` and ``L`` always. The first part is fitted,
the last ``--holdout`` share (default 0.3) is simulated with the fitted and the base
parameters and compared. A parameter the recording does not determine is refused in one line
with the reason (exit 2), never fitted. Writes into DIR (default runs/<date-time>-identify):
``identified.yaml`` (a config for every executable), ``identified_set.yaml`` (a scenario set
over the confidence intervals: ``tuner --scenarios DIR/identified_set.yaml``),
``identification.json``, ``report.md`` (and its page ``report.html``) and ``fit.png``.

What a recording determines (measured on a MuJoCo robot unlike the base, README): an
``excite`` run gives all of m, I, c and mc d within 2.5 %; a tracking run on the sine (its
turn rate keeps changing) gives them too, less well (I 12.5 % off); a tracking run on the
circle (constant speed and turn rate) excites only its start, and is refused (the interval of
m spans +-32 %; with --params I,c,d the yaw inertia comes out negative). A refusal names the
parameter and what the run should have shown.
"""

from __future__ import annotations

import argparse
import json
import sys

from diffdrive_pid.cli.common import add_preset_option, ArgumentParser, print_warning, run_main
from diffdrive_pid.core.errors import UsageError
from diffdrive_pid.core.identify import DEFAULT_PARAMETERS
from diffdrive_pid.core.scenario import load_scenario, MAX_SEED, read_yaml
from diffdrive_pid.tuning.runs import default_output_dir, prepare_output_dir


def build_parser() -> ArgumentParser:
    """Return the command-line parser of ``identify``."""
    parser = ArgumentParser(prog='identify', description=__doc__.split('\n\n')[0].strip(),
                            formatter_class=argparse.RawDescriptionHelpFormatter,
                            epilog=__doc__.split('\n\n', 2)[2])
    parser.add_argument('recording', metavar='RUN.mcap', help='a ROS 2 MCAP recording')
    parser.add_argument('--config', metavar='FILE', help='base scenario YAML over the preset')
    add_preset_option(parser, what='base preset')
    parser.add_argument('--params', default=','.join(DEFAULT_PARAMETERS),
                        help='the parameters to fit, comma-separated (default: m,I,c,d)')
    parser.add_argument('-o', '--output', default='', metavar='DIR',
                        help='output folder (default: runs/<date-time>-identify)')
    parser.add_argument('--holdout', type=float, default=0.3,
                        help='the share held out at the end (default: 0.3)')
    parser.add_argument('--window', type=int, default=5,
                        help='samples per equation window (default: 5)')
    parser.add_argument('--confidence', type=float, default=0.95,
                        help='confidence level of the intervals (default: 0.95)')
    parser.add_argument('--seed', type=int, default=0, help='bootstrap seed (default: 0)')
    parser.add_argument('--json', action='store_true', help='print identification.json')
    return parser


def identify(argv: list[str]) -> int:
    """Parse, read, fit, check, write."""
    args = build_parser().parse_args(argv)
    if not 0 <= args.seed <= MAX_SEED:
        raise UsageError(f'--seed must be in [0, 2^63), got {args.seed}')
    if args.window < 2:
        raise UsageError(f'--window must be at least 2 samples, got {args.window}')
    if not 0.5 <= args.confidence < 1.0:
        raise UsageError(f'--confidence must be in [0.5, 1), got {args.confidence}')
    names = [name.strip() for name in args.params.split(',') if name.strip()]
    scenario = load_scenario(args.preset, args.config)
    user_config = read_yaml(args.config) if args.config else None
    from diffdrive_pid.records.wheels import read_wheel_recording
    recording, warnings = read_wheel_recording(args.recording)
    for warning in warnings:
        print_warning(warning)
    from diffdrive_pid.experiments.identification import identify as run_identification
    from diffdrive_pid.experiments.identification import write_identification
    identification = run_identification(recording, scenario.robot, names, args.holdout,
                                        args.window, args.confidence, args.seed, warnings)
    output = prepare_output_dir(args.output or default_output_dir('identify'))
    paths = write_identification(identification, output, scenario.to_dict(), args.preset,
                                 user_config, args.recording)
    if args.json:
        print(json.dumps(identification.to_json()))
    else:
        print(paths['report.md'].read_text(), end='')
        print(f'identify: wrote {", ".join(str(p) for p in paths.values())}')
    return 0


def main() -> int:
    """Entry point of ``identify``."""
    return run_main(lambda: identify(sys.argv[1:]))
