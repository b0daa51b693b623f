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
``reproduce``: the paper's experiment end to end, or the optimizer study, as a report.

    reproduce [--seeds N] [--preset NAME] [--scenarios SET.yaml] [--output DIR]
    reproduce --algorithms ga,abc,cmaes,de,pso,random [--seeds N] [--evaluations N]
              [--preset NAME] [--scenarios SET.yaml [--aggregate mean|worst|cvar:ALPHA]]
              [--warm-start rule] [--workers N | --cluster ray [--ray-address ADDR]]
              [--output DIR [--overwrite]]

Without ``--algorithms``: GA and ABC with the paper's budgets on the circle and the sine over
N seeds (default 10), the published gains under both presets, and the report; with
``--scenarios`` a section on ABC tuned on the set's nominal scenario against ABC tuned on the
whole set. With ``--algorithms``: the optimizer study (``records.study``): every algorithm at
exactly ``--evaluations`` episodes (default 4120) per run over N seeds, on both paths (or, with
``--scenarios``, on the set's robust cost), in ``--workers`` processes (default: one per CPU)
or, with ``--cluster ray``, as one Ray task per (algorithm, path, seed) run on a local Ray
instance or the cluster at ``--ray-address`` (the same runs bit for bit);
the report has the cost quartiles, the anytime table, convergence figures, a Friedman test
with Holm-corrected pairwise Wilcoxon tests, the ranking, and the best gains on perturbed and
held-out scenarios. Either report is ``report.md`` with its figures and the same as one
self-contained page, ``report.html``. A folder that already holds a report (``report.md``,
``report.html``, ``study.json`` or the figures its ``report.md`` shows) is refused unless
``--overwrite``, which removes those files before the run starts (as ``tuner --overwrite``);
the folder is locked while the run writes there (a second run on it is refused).
"""

from __future__ import annotations

import argparse
from pathlib import Path
import re
import shlex
import sys

from diffdrive_pid.cli.common import (add_preset_option, ArgumentParser, EXIT_INTERRUPTED,
                                      print_error, run_main)
from diffdrive_pid.core.errors import UsageError
from diffdrive_pid.tuning.cluster import add_cluster_arguments, check_cluster
from diffdrive_pid.tuning.optimizers import StopOptimization
from diffdrive_pid.tuning.runs import default_output_dir, prepare_run_dir, release_output_dir

EXIT_FAILED = 1

STUDY_EVALUATIONS = 4120  # ABC's Table 4 budget
STUDY_SEEDS = 30
REPORT_FILES = ('report.md', 'report.html', 'study.json')  # and the figures report.md shows
FIGURE_LINK = re.compile(r'!\[[^\]]*\]\(([^()/\\]+\.png)\)')  # ![...](name.png), in the folder


def build_parser() -> ArgumentParser:
    """Return the command-line parser of ``reproduce``."""
    parser = ArgumentParser(prog='reproduce', description=__doc__.split('\n\n')[0].strip(),
                            formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--seeds', type=int, default=None,
                        help='seeds per algorithm and path (default: 10; the study: 30)')
    add_preset_option(parser, what='scenario preset to tune under')
    parser.add_argument('--scenarios', default='', metavar='FILE',
                        help='a scenario set: add the nominal- against robust-tuned section '
                             '(with --algorithms: study the robust cost over the set)')
    parser.add_argument('--algorithms', default='', metavar='A,B,...',
                        help='run the optimizer study of these algorithms (e.g. '
                             "ga,abc,cmaes,de,pso,random) instead of the paper's experiment")
    parser.add_argument('--evaluations', type=int, default=None, metavar='N',
                        help=f'with --algorithms: the exact budget of every run in episodes '
                             f'(default {STUDY_EVALUATIONS})')
    parser.add_argument('--aggregate', default='mean', metavar='mean|worst|cvar:ALPHA',
                        help='with --algorithms and --scenarios: how the costs fold into one')
    parser.add_argument('--warm-start', default='', metavar='rule',
                        help="with --algorithms: 'rule' starts every run at the rule's gains")
    add_cluster_arguments(parser, 'with --algorithms, each (algorithm, path, seed) run')
    parser.add_argument('--workers', type=int, default=0, metavar='N',
                        help='with --algorithms: worker processes (default 0: one per CPU)')
    parser.add_argument('--output', default='', metavar='DIR',
                        help='output folder (default: runs/<date-time>-reproduce or -study)')
    parser.add_argument('--overwrite', action='store_true',
                        help='replace the report already in --output (its files are removed '
                             'first); without it such a folder is refused')
    return parser


def report_file_names(folder: Path) -> list[str]:
    """Return the names of a report's files: ``REPORT_FILES`` and the figures it shows."""
    names = list(REPORT_FILES)
    try:
        text = (folder / 'report.md').read_text(errors='replace')
    except OSError:
        return names
    return names + sorted({link for link in FIGURE_LINK.findall(text) if link not in names})


def prepare_report_dir(args: argparse.Namespace, kind: str) -> Path:
    """Return the locked output folder of a report; one that holds a report needs overwrite."""
    folder = Path(args.output) if args.output else default_output_dir(kind)
    return prepare_run_dir(folder, args.overwrite, report_file_names(folder), 'a report')


def reproduce(argv: list[str]) -> int:
    """Parse, run the experiment or the study, write the report."""
    args = build_parser().parse_args(argv)
    if args.seeds is not None and args.seeds < 1:
        raise UsageError(f'--seeds must be at least 1, got {args.seeds}')
    if args.algorithms:
        return study(args, argv)
    for name, given in (('--evaluations', args.evaluations is not None),
                        ('--warm-start', bool(args.warm_start)), ('--workers', bool(args.workers)),
                        ('--cluster', args.cluster != 'none'),
                        ('--ray-address', bool(args.ray_address)),
                        ('--aggregate', args.aggregate != 'mean')):
        if given:
            raise UsageError(f'{name} needs --algorithms (the optimizer study)')
    if args.scenarios:
        from diffdrive_pid.core.scenario_set import load_scenario_set
        load_scenario_set(args.scenarios)  # a bad set fails before any work
    output = prepare_report_dir(args, 'reproduce')
    try:
        from diffdrive_pid.experiments.paper_report import run_experiment, write_report
        experiment = run_experiment(args.seeds or 10, args.preset,
                                    log=lambda line: print(line, flush=True),
                                    scenarios=args.scenarios or None)
        report = write_report(experiment, output)
    finally:
        release_output_dir(output)
    print(f'report: {report} ({experiment.wall_time_s:.1f} s)')
    return 0


def study(args: argparse.Namespace, argv: list[str]) -> int:
    """Run the optimizer study of ``--algorithms``; write its report."""
    from diffdrive_pid.experiments.study import (check_study, parse_algorithms,
                                                 ranking_sentence, run_study,
                                                 significance_sentence, study_rank_test,
                                                 write_study_report)
    algorithms = parse_algorithms(args.algorithms)
    if args.warm_start not in ('', 'rule'):
        raise UsageError(f"--warm-start in the study must be 'rule', got {args.warm_start[:60]!r}")
    if args.workers < 0:
        raise UsageError(f'--workers must be >= 0 (0: one per CPU), got {args.workers}')
    evaluations = STUDY_EVALUATIONS if args.evaluations is None else args.evaluations
    seeds = args.seeds or STUDY_SEEDS
    check_cluster(args.cluster, args.ray_address)
    if args.cluster != 'none' and args.workers:
        raise UsageError('--workers and --cluster ray do not mix (Ray sizes its own workers)')
    check_study(algorithms, seeds, evaluations, args.preset, args.scenarios, args.aggregate)
    output = prepare_report_dir(args, 'study')  # before Ray starts: a refusal is at once
    try:
        cluster = None
        try:
            if args.cluster == 'ray':
                from diffdrive_pid.tuning.cluster import RayCluster
                cluster = RayCluster(args.ray_address)
            result = run_study(algorithms, seeds, evaluations, args.preset,
                               args.scenarios, args.aggregate, args.workers,
                               args.warm_start == 'rule',
                               log=lambda line: print(line, flush=True), cluster=cluster)
        except KeyboardInterrupt:
            print_error('interrupted: no report written')
            return EXIT_INTERRUPTED
        except StopOptimization as error:  # a Ray task failed after its retries
            print_error(f'{error.message}: no report written')
            return EXIT_FAILED
        finally:
            if cluster is not None:
                cluster.close()
        command = 'reproduce ' + ' '.join(shlex.quote(word) for word in argv)
        report = write_study_report(result, output, command)
    finally:
        release_output_dir(output)
    for problem in result.problems:
        test = study_rank_test(result, [problem])
        p = 'n/a' if test.p_value is None else f'{test.p_value:.3g}'
        print(f'ranking {problem}: {ranking_sentence(test)} (Friedman p = {p}); '
              f'{significance_sentence(test)}')
    print(f'report: {report} ({result.wall_time_s:.1f} s)')
    return 0


def main() -> int:
    """Entry point of ``reproduce``."""
    return run_main(lambda: reproduce(sys.argv[1:]))
