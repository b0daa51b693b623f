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
``validate``: the core's model against MuJoCo, open and closed loop, as ``report.md``.

    validate [--scenarios SET] [--seed N] [--output DIR] [--json]

Tunes ABC (paper budget, ``--seed``) on each path of the default preset and on the scenario
set (default ``robust_default``), then runs the published, nominal-tuned and robust-tuned
gains and the rule's (with its lateral gain k_lat and with k_lat 0) on the model and on
MuJoCo in two variants, stiff contact and MuJoCo's default soft contact (plant.contact): the
tuned gains' torques on the model, on the scenario they were tuned for (the default preset,
the set's nominal scenario), replayed open loop on MuJoCo (position and heading difference;
"not compared" where the gains diverge on the model there), and each
gain vector closed loop (MSE, MuJoCo/model ratio, cross-track RMS, outcome, peak torque,
margins) on the default preset and on the set's nominal scenarios. Writes ``report.md`` (and
the same as one self-contained page, ``report.html``), ``validation.json`` and figures into the
output folder (default ``runs/<date-time>-validate``).
"""

from __future__ import annotations

import argparse
import json
import sys

from diffdrive_pid.cli.common import ArgumentParser, run_main
from diffdrive_pid.core.errors import UsageError
from diffdrive_pid.core.scenario import MAX_SEED
from diffdrive_pid.tuning.runs import default_output_dir, prepare_output_dir


def validate(argv: list[str]) -> int:
    """Parse, tune, compare the plants, write the report."""
    parser = ArgumentParser(prog='validate', description=__doc__.split('\n\n')[0].strip(),
                            formatter_class=argparse.RawDescriptionHelpFormatter,
                            epilog=__doc__.split('\n\n', 2)[2])
    parser.add_argument('--scenarios', default='robust_default', metavar='SET',
                        help='scenario set for the robust tuning (default: robust_default)')
    parser.add_argument('--seed', type=int, default=0, help='ABC seed (default: 0)')
    parser.add_argument('--output', default='', metavar='DIR',
                        help='output folder (default: runs/<date-time>-validate)')
    parser.add_argument('--json', action='store_true',
                        help='also print validation.json on stdout')
    args = parser.parse_args(argv)
    if not 0 <= args.seed <= MAX_SEED:
        raise UsageError(f'--seed must be in [0, 2^63), got {args.seed}')
    from diffdrive_pid.core.scenario_set import load_scenario_set
    load_scenario_set(args.scenarios)  # a bad set fails before any work
    output = prepare_output_dir(args.output or default_output_dir('validate'))
    from diffdrive_pid.experiments.validation import validate as run_validation
    from diffdrive_pid.experiments.validation import write_validation
    log = (lambda line: print(line, file=sys.stderr, flush=True)) if args.json else (
        lambda line: print(line, flush=True))
    validation = run_validation(args.scenarios, args.seed, log)
    report = write_validation(validation, output)
    if args.json:
        print(json.dumps(validation.to_json()))
    else:
        print(report.read_text(), end='')
    log(f'report: {report} ({validation.wall_time_s:.1f} s)')
    return 0


def main() -> int:
    """Entry point of ``validate``."""
    return run_main(lambda: validate(sys.argv[1:]))
