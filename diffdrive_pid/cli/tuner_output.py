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
What ``tuner`` prints, and the summary's robust-tuning checks.

The progress lines, the start line, the best gains with their metrics and outcome, the
held-out verdict and the margins.

The held-out check fails closed (MODEL.md, "Converging to the path"): ``summary.json``'s
``holdout.passed`` is true only when every held-out episode is ``tracked``, and otherwise the
tuner says in one line how many were not and what they were (``lost``, ``limit_cycle``,
``diverged``).
"""

from __future__ import annotations

import math
from pathlib import Path
import sys
from typing import Any, Sequence

from diffdrive_pid.core.holdout import failed_text, holdout_line, path_lines, set_summary
from diffdrive_pid.core.metrics import DIVERGED_COST
from diffdrive_pid.core.report_format import format_gains, format_metrics_table
from diffdrive_pid.physics import runner_factory
from diffdrive_pid.tuning.backends import Backend
from diffdrive_pid.tuning.robust import CONSTRAINED_COST
from diffdrive_pid.tuning.search import SearchSpace
import numpy as np

PRINT_EVERY = 10


class ProgressPrinter:
    """Print a progress line every ``PRINT_EVERY`` iterations and at the last one."""

    def __init__(self, total_iterations: int, episodes_per_evaluation: int = 1,
                 budget: int = 0) -> None:
        self.total = total_iterations
        self.episodes_per_evaluation = episodes_per_evaluation  # scenarios in a set
        self.budget = budget  # evaluations; 0: the iterations end the run
        self.next_line = 0  # with a budget: the evaluations due for the next line
        self.last = (0, 0.0)  # evaluations and elapsed seconds at the previous line

    def due(self, record) -> bool:
        """
        Return True if ``record`` gets a line.

        Every ``PRINT_EVERY``-th iteration and the last; with a budget, the first iteration
        and each tenth of the budget instead (iterations differ in size between algorithms).
        """
        if not self.budget:
            return not record.iteration % PRINT_EVERY or record.iteration == self.total
        if record.evaluations < self.next_line and record.evaluations < self.budget:
            return False
        step = max(1, self.budget // PRINT_EVERY)
        self.next_line = (record.evaluations // step + 1) * step
        return True

    def __call__(self, record, best_x, elapsed: float) -> None:
        """Print the line of ``record`` if it is due; the rate is since the previous line."""
        if not self.due(record):
            return
        evaluations, seconds = record.evaluations - self.last[0], elapsed - self.last[1]
        self.last = (record.evaluations, elapsed)
        rate = (evaluations * self.episodes_per_evaluation / seconds if seconds > 0
                else float('nan'))
        if record.best_cost >= CONSTRAINED_COST:
            best = '(margins not met)'
        elif record.best_cost >= DIVERGED_COST:
            best = '   (all diverged)'
        else:
            best = f'{record.best_cost:.4e}'
        if self.budget:
            where = (f'iteration {record.iteration:4d}  evaluations '
                     f'{record.evaluations:6d}/{self.budget}')
        else:
            where = (f'iteration {record.iteration:4d}/{self.total}  evaluations '
                     f'{record.evaluations:6d}')
        print(f'{where}  best cost {best}  {rate:8.0f} episodes/s', flush=True)


def required_margins(options: dict[str, Any], scenario_set=None) -> dict[str, float]:
    """Return the margin constraints: the options', or (for -1) the set's, else none."""
    given = scenario_set.constraints if scenario_set is not None else {}
    return {name: float(given.get(name, 0.0) if options[name] == -1 else options[name])
            for name in ('min_phase_margin', 'min_delay_margin')}


def start_line(options: dict[str, Any], algorithm: str, scenario, scenario_set,
               budget: int, total: int, space: SearchSpace | None = None) -> str:
    """
    Return the line the tuner prints as the search starts: what, with what, how long.

    With ``k_lat`` searched (``space``) the line ends with its bounds.
    """
    what = (f'scenario set {scenario_set.name} ({len(scenario_set.training)} training '
            f'scenarios, aggregate {options["aggregate"]})' if scenario_set is not None
            else scenario.trajectory.shape)
    length = f'{budget} evaluations' if budget else f'{total} iterations'
    on = '' if options['plant'] == 'model' else f', {options["plant"]} plant'
    if options['cluster'] != 'none':
        on += f', {options["cluster"]} cluster'
    lateral = ''
    if space is not None and space.tunes_lateral:
        lateral = f', k_lat searched in [{space.lateral[0]:g}, {space.lateral[1]:g}]'
    return (f'tuning {what} with {algorithm} ({options["backend"]} '
            f'backend{on}), seed {options["seed"]}, {length}{lateral}')


def report_checks(data: dict) -> None:
    """
    Print what ``summary.json`` says beyond the gains: graph notes, held-out, margins.

    A held-out sample with any episode not ``tracked`` gets one more line, on stderr.
    """
    notes = data.get('graph_notes')
    if notes:
        print(f'tuner: warning: {notes["episodes"]} episode notes from the graph (summary.json '
              f'graph_notes), first: {notes["notes"][0]}', file=sys.stderr, flush=True)
    holdout = data.get('holdout')
    if holdout is not None:
        print(f'held-out check: {holdout_line(holdout)}', flush=True)
        for line in path_lines(holdout):
            print(f'  {line}', flush=True)
        if not holdout.get('passed'):
            print(f'tuner: warning: held-out check failed: {failed_text(holdout)}; '
                  'summary.json holdout.passed is false', file=sys.stderr, flush=True)
    if data.get('margins') is not None:
        print(f'margins: {margins_line(data["margins"])}', flush=True)
    certificate = data.get('certificate')
    if certificate is not None:
        print(f'certificate: {certificate["verdict"]}'
              + (f' ({len(certificate["failed"])} checks failed; the gains are in '
                 f'{data.get("gains_file")})' if certificate['verdict'] != 'pass' else ''),
              flush=True)


def nominal_names(scenario_set, nominal: list) -> list[str]:
    """Return the name of each nominal scenario: the set's path names, else its shape."""
    names = scenario_set.nominal_paths if scenario_set is not None else []
    return names if len(names) == len(nominal) else [s.trajectory.shape for s in nominal]


def robust_results(backend: Backend, gains, scenario, scenario_set,
                   options: dict[str, Any]) -> dict:
    """
    Return the summary's robust-tuning keys for the best ``gains``.

    ``margins``: both loops' margins about each nominal path (``core.margins``); with a set,
    ``scenario_set``, ``aggregate``, ``training`` (the record on each training scenario, from
    the problem's backend) and ``holdout`` (the records on the held-out sample, on the core's
    model or with ``--plant mujoco`` on MuJoCo, with their ``holdout_summary``: outcome counts
    and fractions, and ``passed`` only when every one is ``tracked``). ``gains`` are the
    searched ones (6, or 7 with ``k_lat``).
    """
    from diffdrive_pid.tuning.margins import loop_margins, margins_record
    from diffdrive_pid.tuning.robust import evaluate_scenarios, labelled_results
    nominal = scenario_set.nominal if scenario_set is not None else [scenario]
    out: dict[str, Any] = {
        'margins': {name: margins_record(loop_margins(s, gains)) for name, s in zip(
            nominal_names(scenario_set, nominal), nominal)},
        'constraints': required_margins(options, scenario_set)}
    if scenario_set is None:
        return out
    problem = backend.problem
    training = problem.scenario_records(gains)
    remote = backend.cluster
    if remote is not None and scenario_set.holdout:
        from diffdrive_pid.tuning.cluster import RayEvaluator
        holdout = RayEvaluator(remote.cluster, scenario_set.holdout, options['plant'],
                               stop=remote.stop).records(gains)
    else:
        holdout = evaluate_scenarios(scenario_set.holdout, gains,
                                     runner_factory(options['plant']))
    out.update({
        'scenario_set': {'name': scenario_set.name, 'source': scenario_set.source,
                         'preset': scenario_set.preset},
        'aggregate': str(problem.aggregate),
        'training': labelled_results(scenario_set.training_labels,
                                     scenario_set.training_overrides, training),
        'training_summary': set_summary(training, scenario_set.training_paths),
        'holdout': None if not holdout else dict(
            set_summary(holdout, scenario_set.holdout_paths), backend=options['plant'],
            results=labelled_results(scenario_set.holdout_labels,
                                     scenario_set.holdout_overrides, holdout))})
    return out


def margins_line(margins: dict) -> str:
    """Return one line of the worst phase and delay margin per nominal path."""
    from diffdrive_pid.tuning.margins import min_margins
    parts = []
    for shape, record in margins.items():
        phase, delay = min_margins(record)
        if phase == -math.inf:
            parts.append(f'{shape}: a linearised loop is unstable')
        else:
            parts.append(f'{shape}: phase {phase:.1f} deg, delay {delay * 1e3:.1f} ms')
    return '; '.join(parts) + ' (worse loop, linearised)'


def result_has_gains(result) -> bool:
    """Return True if the run scored at least one candidate."""
    return bool(np.all(np.isfinite(result.best_x)))


def report(output: Path, result, metrics: dict | None, quiet: bool, recording=None,
           gains: Sequence[float] | None = None, data: dict | None = None) -> None:
    """
    Print the best gains, their metrics and outcome, and where the files went.

    ``gains`` are the seven the controller runs with (default: the searched ``best_x``);
    ``data`` (the summary) names the gains file and the certificate.
    """
    data = data or {}
    if result.status == 'interrupted':
        print(f'{result.message}: keeping the best of {result.evaluations} evaluations',
              flush=True)
    files = [f'{output}/summary.json']
    if result_has_gains(result):
        print(f'best gains after {result.evaluations} evaluations: '
              f'{format_gains(result.best_x if gains is None else gains)}')
        if metrics is not None:
            print(format_metrics_table(metrics))
            if metrics['diverged']:
                print('warning: every candidate diverged; gains.yaml holds the least bad '
                      'ones. The stable region is small (see docs/model.md): try more '
                      'iterations, another seed or narrower bounds (lower/upper in the '
                      'algorithm settings).', flush=True)
        files.insert(0, f'{output}/{data.get("gains_file") or "gains.yaml"}')
    if (data.get('certificate') or {}).get('file'):
        files.append(f'{output}/{data["certificate"]["file"]}')
    if recording is not None:
        files.append(str(recording.path))
    print(f'results: {", ".join(files)}', flush=True)


__all__ = ['margins_line', 'PRINT_EVERY', 'ProgressPrinter', 'report', 'report_checks',
           'required_margins', 'result_has_gains', 'robust_results', 'start_line']
