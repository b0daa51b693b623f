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
``certify``: one verdict on a gains file, from every check we have, as a certificate.

    certify GAINS_FILE [--scenarios SET] [--plant model|mujoco] [--thresholds FILE]
            [-o DIR] [--json]

Checks (``experiments.certification``): the phase, delay, gain and disk margins of both
linearised loops about each nominal path of the set; the held-out sample's outcomes on the
core's model (every episode ``tracked``); with ``--plant mujoco`` the same sample on MuJoCo;
the effort (saturated fraction, peak torque against ``robot.tau_max``). Thresholds default to
phase >= 30 deg, delay >= 1 sample beyond the modelled delay, 100 % tracked and a saturated
fraction <= 0.25 (gain and disk margins reported; ``--thresholds`` YAML sets any of
min_phase_margin_deg, min_delay_margin_samples, min_gain_margin_db, min_disk_margin,
min_tracked_fraction, max_saturated_fraction). The set defaults to ``robust_default``.
Writes ``certificate.json``, ``certificate.md`` and the same as a self-contained page,
``certificate.html``, into DIR (default: beside GAINS_FILE), with every number, the code
version, the set's hash and its held-out seed.

Exit status: 0 every check passed; 1 a check failed (each failed check on its own line);
2 bad input.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
import sys

from diffdrive_pid.cli.common import ArgumentParser, print_error, run_main
from diffdrive_pid.core.gains import gains_from_parameter_file

EXIT_FAILED_CHECKS = 1


def build_parser() -> ArgumentParser:
    """Return the command-line parser of ``certify``."""
    parser = ArgumentParser(prog='certify', description=__doc__.split('\n\n')[0].strip(),
                            formatter_class=argparse.RawDescriptionHelpFormatter,
                            epilog=__doc__.split('\n\n', 2)[2])
    parser.add_argument('gains_file', metavar='GAINS_FILE',
                        help='a controller parameter file (the tuner writes gains.yaml)')
    parser.add_argument('--scenarios', default='robust_default', metavar='SET',
                        help='scenario set YAML or a name in config/scenario_sets '
                             '(default: robust_default)')
    parser.add_argument('--plant', default='model', choices=('model', 'mujoco'),
                        help='mujoco: also re-run the held-out sample on MuJoCo')
    parser.add_argument('--thresholds', metavar='FILE', help='YAML of thresholds to change')
    parser.add_argument('-o', '--output', metavar='DIR',
                        help='where certificate.json, .md and .html go (default: beside the '
                             'gains)')
    parser.add_argument('--json', action='store_true', help='print the certificate as JSON')
    return parser


def certify_main(argv: list[str]) -> int:
    """Parse, certify, write the certificate, say the verdict."""
    args = build_parser().parse_args(argv)
    from diffdrive_pid.core.scenario_set import load_scenario_set, resolve_set_path
    from diffdrive_pid.experiments.certification import (certify, load_thresholds,
                                                         write_certificate)
    gains = gains_from_parameter_file(args.gains_file)
    thresholds = load_thresholds(args.thresholds)
    set_file = resolve_set_path(args.scenarios)
    scenario_set = load_scenario_set(set_file)
    certificate = certify(gains, scenario_set, set_file, thresholds, args.plant,
                          str(args.gains_file))
    folder = Path(args.output) if args.output else Path(args.gains_file).resolve().parent
    written = write_certificate(folder, certificate)
    if args.json:
        print(json.dumps(certificate))
    else:
        for check in certificate['checks']:
            mark = {True: 'pass', False: 'FAIL', None: 'not run'}[check['passed']]
            print(f'  {mark:8s} {check["text"]}')
        print(f'certify: {certificate["verdict"]} -> {", ".join(map(str, written))}')
    if certificate['verdict'] != 'pass':
        for text in certificate['failed']:
            print_error(f'failed: {text}')
        return EXIT_FAILED_CHECKS
    return 0


def main() -> int:
    """Entry point of ``certify``."""
    return run_main(lambda: certify_main(sys.argv[1:]))
