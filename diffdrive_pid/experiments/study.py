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
The optimizer study: every algorithm at one budget in episodes, over many seeds, both paths.

``run_study`` runs each (algorithm, problem, seed) as one independent tuning run
(``runner.run_optimizer`` at exactly ``evaluations``, a ``RunRecord`` with the checks below),
in worker processes when ``workers > 1``; a run depends only on its own (algorithm, problem,
seed), so the results are the same with any number of workers. The problems are the two
nominal paths of a preset (eq 12 on the core model), or one scenario set's robust cost
(``--scenarios``: its aggregate over the training scenarios, its bounds and margin
constraints). Each run's best gains are also checked: their linearised loops' margins
(``core.margins``) on the problem's nominal scenarios, and their episodes on perturbed
scenarios (masses and inertias 0.8x and 1.2x, and the held-out sample of ``robust_default``
on the same path; for a set, its own held-out sample): the count of each outcome (``tracked``,
``lost``, ``limit_cycle``, ``diverged``), the median MSE and the median cross-track RMS. A
set with ``bounds.lateral_gain`` searches ``k_lat`` too (seven gains). The rule of
``core.rule`` is scored beside them as the no-search baseline.

``write_study_report`` writes ``report.md`` and its page ``report.html`` (tables, the Friedman
test with Holm-corrected pairwise Wilcoxon signed-rank tests of ``seed_statistics``, the ranking
it finds), ``convergence_<problem>.png`` (median and quartiles over the seeds) and
``study.json`` (every run), each atomically.
"""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, replace
import math
import multiprocessing
import os
from pathlib import Path
import time
from typing import Any, Callable, Sequence

from diffdrive_pid.core.errors import UsageError
from diffdrive_pid.core.gains import GAIN_BOUNDS
from diffdrive_pid.core.metrics import DIVERGED_COST, OUTCOMES
from diffdrive_pid.experiments.runner import (NAMES, run_optimizer, RunRecord, scaled_masses,
                                              SHAPES)
from diffdrive_pid.experiments.seed_statistics import (ALPHA, best_after, cost_quantile, rank_test,
                                                       RankTest, seed_quantiles,
                                                       smallest_wilcoxon_p, TIE_DIGITS)
from diffdrive_pid.tuning.optimizers import ALGORITHMS
from diffdrive_pid.tuning.robust import CONSTRAINED_COST
from diffdrive_pid.tuning.runs import algorithm_settings
from diffdrive_pid.tuning.search import fit_warm_start, SearchSpace
import numpy as np

STUDY_ALGORITHMS = ('ga', 'abc', 'cmaes', 'de', 'pso', 'random')
ANYTIME_EPISODES = (500, 1000, 2000, 4120)
HOLDOUT_SET = 'robust_default'  # the held-out sample the nominal problems are checked on
MASS_FACTORS = (0.8, 1.2)
PRINTED_DIGITS = 5  # the tables' precision: the second ranking's ties


@dataclass(frozen=True)
class StudyTask:
    """One run to do: an algorithm on a problem with a seed, at a budget."""

    algorithm: str
    problem: str  # a path ('circle', 'sine') or the scenario set's name
    seed: int
    evaluations: int
    preset: str = 'default'
    scenarios: str = ''  # a scenario set (path or name): the problem is its robust cost
    aggregate: str = 'mean'
    warm_start_rule: bool = False


@dataclass
class Study:
    """Everything the study report shows."""

    algorithms: list[str]
    problems: list[str]
    seeds: int
    evaluations: int
    preset: str
    scenarios: str
    aggregate: str
    workers: int
    warm_start_rule: bool
    runs: list[RunRecord]
    rule: dict[str, RunRecord]  # problem -> the rule's gains scored like a run
    check_labels: dict[str, list[str]]  # problem -> the labels of its checks
    wall_time_s: float = 0.0
    cluster: dict | None = None  # with --cluster ray: nodes, CPUs, runs per node

    def select(self, algorithm: str, problem: str) -> list[RunRecord]:
        """Return the runs of one algorithm on one problem, by seed."""
        return sorted((r for r in self.runs if r.algorithm == algorithm and r.problem == problem),
                      key=lambda r: r.seed)


def parse_algorithms(text: str) -> list[str]:
    """Return the algorithms of ``--algorithms a,b,c``; ``UsageError`` for an unknown one."""
    names = [name.strip() for name in text.split(',') if name.strip()]
    if not names:
        raise UsageError('--algorithms needs at least one algorithm '
                         f'(known: {", ".join(ALGORITHMS)})')
    for name in names:
        if name not in ALGORITHMS:
            raise UsageError(f'unknown algorithm {name[:60]!r} in --algorithms '
                             f'(known: {", ".join(ALGORITHMS)})')
    if len(set(names)) != len(names):
        raise UsageError(f'--algorithms names an algorithm twice: {text[:60]}')
    return names


def study_settings(algorithm: str, evaluations: int, bounds: tuple[float, float] | None = None,
                   warm_start: Sequence[float] | None = None) -> Any:
    """
    Return the settings of one algorithm in the study: its config file, the exact budget.

    ``bounds`` (a set's) replace the file's; raises ``UsageError`` for a budget below one
    population or a warm start outside the bounds.
    """
    settings = algorithm_settings(algorithm, evaluations=evaluations)
    if bounds is not None:
        settings = replace(settings, lower=float(bounds[0]), upper=float(bounds[1]))
    if warm_start is not None:
        settings = replace(settings, warm_start=tuple(float(g) for g in warm_start))
    settings.check()
    return settings


# --- the per-process problem cache and one run ------------------------------------------------

_CACHE: dict[tuple, Any] = {}


def _problem_parts(task: StudyTask) -> dict[str, Any]:
    """
    Return (memoised per process) what a task's problem needs.

    ``problem`` (the cost), ``nominal`` (the scenarios of the margins), ``bounds``,
    ``checks`` (label -> a ``FastRunner`` over the perturbed scenarios) and ``rule`` (the rule's
    gains for this problem).
    """
    key = (task.problem, task.preset, task.scenarios, task.aggregate)
    if key in _CACHE:
        return _CACHE[key]
    from diffdrive_pid.core.fast_episode import FastRunner
    from diffdrive_pid.tuning.problem import TrackingProblem
    from diffdrive_pid.tuning.robust import RobustProblem
    from diffdrive_pid.tuning.rule import rule_gains, set_rule_gains
    from diffdrive_pid.core.scenario import load_scenario
    from diffdrive_pid.core.scenario_set import load_scenario_set
    if task.scenarios:
        scenario_set = load_scenario_set(task.scenarios, _set_preset(task.preset))
        bounds = scenario_set.bounds or GAIN_BOUNDS
        problem = RobustProblem.for_set(scenario_set, task.aggregate)
        nominal = list(scenario_set.nominal)
        checks = {'held-out': scenario_set.holdout} if scenario_set.holdout else {}
        rule = set_rule_gains(scenario_set, lateral_fraction=None)  # the six searched
    else:
        scenario = load_scenario(task.preset, shape=task.problem)
        bounds = None  # the algorithms' own: GAIN_BOUNDS, as in the paper
        problem = TrackingProblem(scenario)
        nominal = [scenario]
        checks = {f'masses {factor:g}x': [scaled_masses(scenario, factor)]
                  for factor in MASS_FACTORS}
        holdout = [s for s in load_scenario_set(HOLDOUT_SET).holdout
                   if s.trajectory.shape == task.problem]
        if holdout:
            checks[f'{HOLDOUT_SET} held-out'] = holdout
        rule = rule_gains(nominal, lateral_fraction=None)  # the six searched, k_lat the preset's
    parts = {'problem': problem, 'nominal': nominal, 'bounds': bounds, 'rule': rule,
             'checks': {label: FastRunner(scenarios) for label, scenarios in checks.items()}}
    _CACHE[key] = parts
    return parts


def check_results(parts: dict[str, Any], gains: Sequence[float]) -> dict[str, dict[str, Any]]:
    """
    Return, per check, the outcome counts, the diverged fraction and the medians.

    ``outcomes`` counts each of ``OUTCOMES``; ``mse_median`` and ``cross_track_rms_median``
    (m) are over the episodes that did not diverge (NaN if all diverged).
    """
    out = {}
    for label, runner in parts['checks'].items():
        metrics = runner.run(np.asarray([gains], dtype=float), parallel=False)
        diverged = np.asarray(metrics['diverged'][0], dtype=bool)
        mse = np.asarray(metrics['mse'][0], dtype=float)[~diverged]
        cross = np.asarray(metrics['cross_track_rms'][0], dtype=float)[~diverged]
        codes = np.asarray(metrics['outcome'][0], dtype=int)
        out[label] = {'scenarios': int(diverged.size),
                      'diverged_fraction': float(diverged.mean()),
                      'mse_median': float(np.median(mse)) if mse.size else math.nan,
                      'cross_track_rms_median': (float(np.median(cross)) if cross.size
                                                 else math.nan),
                      'outcomes': {name: int(np.sum(codes == code))
                                   for code, name in enumerate(OUTCOMES)}}
    return out


def _margins(nominal, gains) -> tuple[bool, float, float]:
    """Return (stable, worst phase margin, worst delay margin) over the nominal scenarios."""
    from diffdrive_pid.tuning.margins import loop_margins, min_margins
    phase, delay = math.inf, math.inf
    for scenario in nominal:
        loop_phase, loop_delay = min_margins(loop_margins(scenario, gains))
        phase, delay = min(phase, loop_phase), min(delay, loop_delay)
    return phase > -math.inf, phase, delay


def run_task(task: StudyTask) -> RunRecord:
    """Run one study task in this process and check its best gains."""
    parts = _problem_parts(task)
    warm = None
    if task.warm_start_rule:  # fitted to the problem: k_lat appended or dropped
        warm = fit_warm_start(parts['rule'].gains, SearchSpace.of_problem(parts['problem']),
                              parts['nominal'][0].controller.lateral_gain,
                              "the rule's warm start", drop_lateral=True)
    settings = study_settings(task.algorithm, task.evaluations, parts['bounds'], warm)
    run = run_optimizer(task.algorithm, parts['problem'], task.seed, settings, task.problem)
    run.stable, run.phase_margin_deg, run.delay_margin_s = _margins(parts['nominal'],
                                                                    run.best_gains)
    run.checks = check_results(parts, run.best_gains)
    return run


def rule_run(task: StudyTask) -> RunRecord:
    """Score the rule's gains on a task's problem as a one-episode run (the baseline)."""
    parts = _problem_parts(task)
    gains = [float(g) for g in parts['rule'].pid_gains]
    parts['problem'].evaluate(np.asarray([gains]))  # loads the compiled kernels: not timed
    start = time.perf_counter()
    cost = float(parts['problem'].evaluate(np.asarray([gains]))[0])
    wall = time.perf_counter() - start
    stable, phase, delay = _margins(parts['nominal'], gains)
    return RunRecord('rule', task.problem, 0, gains, cost, 1, wall, [1], [cost], stable, phase,
                     delay, check_results(parts, gains))


def ray_task(task: StudyTask) -> RunRecord:
    """Run one study task as a Ray task (one CPU: one numba thread); note its node."""
    import numba
    from diffdrive_pid.tuning.cluster import node_id
    numba.set_num_threads(1)
    run = run_task(task)
    run.node = node_id()
    return run


def _worker_init() -> None:
    """Keep each worker to one numba thread (they share the CPUs); Ctrl-C is the parent's."""
    import signal
    import numba
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    numba.set_num_threads(1)


def _expected_seconds(task: StudyTask) -> float:
    """Return a rough relative run time, to start the longest runs first."""
    return {'cmaes': 5.0, 'pso': 3.0, 'de': 3.0, 'neldermead': 3.0, 'abc': 1.5,
            'ga': 0.5}.get(task.algorithm, 0.1)


def check_study(algorithms: Sequence[str], seeds: int, evaluations: int,
                preset: str = 'default', scenarios: str = '', aggregate: str = 'mean'
                ) -> list[str]:
    """
    Raise ``UsageError`` for a study that cannot run; return its problems' names.

    Checks the algorithms, seeds and budget (at least one population of each algorithm, within
    the set's bounds), the preset or the set and its aggregate, and that the rule has gains for
    every problem. Loads each problem in this process (memoised), so nothing is done twice.
    """
    for algorithm in algorithms:
        if algorithm not in ALGORITHMS:
            raise UsageError(f'unknown algorithm {algorithm!r} (known: {", ".join(ALGORITHMS)})')
    if seeds < 1:
        raise UsageError(f'--seeds must be at least 1, got {seeds}')
    if evaluations < 1:
        raise UsageError(f'--evaluations must be at least 1, got {evaluations}')
    bounds = None
    if scenarios:
        from diffdrive_pid.core.scenario_set import load_scenario_set, parse_aggregate
        parse_aggregate(aggregate)
        scenario_set = load_scenario_set(scenarios, _set_preset(preset))
        problems = [scenario_set.name]
        bounds = scenario_set.bounds
    else:
        from diffdrive_pid.core.scenario import load_scenario
        load_scenario(preset)
        problems = list(SHAPES)
    for algorithm in algorithms:
        study_settings(algorithm, evaluations, bounds)
    for problem in problems:
        _problem_parts(StudyTask('rule', problem, 0, evaluations, preset, scenarios, aggregate))
    return problems


def _set_preset(preset: str) -> str | None:
    """Return the preset a scenario set is loaded over: ``None`` (the set's own) for default."""
    return None if preset == 'default' else preset


def run_study(algorithms: Sequence[str] = STUDY_ALGORITHMS, seeds: int = 30,
              evaluations: int = 4120, preset: str = 'default', scenarios: str = '',
              aggregate: str = 'mean', workers: int = 0, warm_start_rule: bool = False,
              log: Callable[[str], None] = print, cluster=None, stop=None) -> Study:
    """
    Run every (algorithm, problem, seed) at ``evaluations`` episodes; return the ``Study``.

    ``workers`` processes (0: one per CPU; 1: in this process), or with ``cluster`` (a
    ``cluster.RayCluster``) one Ray task per run. Bad options raise ``UsageError`` before
    any run starts (``check_study``).
    """
    start = time.perf_counter()
    algorithms = list(algorithms)
    problems = check_study(algorithms, seeds, evaluations, preset, scenarios, aggregate)
    workers = workers or os.cpu_count() or 1
    tasks = [StudyTask(algorithm, problem, seed, evaluations, preset, scenarios, aggregate,
                       warm_start_rule)
             for problem in problems for algorithm in algorithms for seed in range(seeds)]
    rule = {problem: rule_run(StudyTask('rule', problem, 0, evaluations, preset, scenarios,
                                        aggregate)) for problem in problems}
    if cluster is not None:
        ordered = sorted(tasks, key=_expected_seconds, reverse=True)
        runs = cluster.run_tasks([(task,) for task in ordered], stop, function=ray_task)
        workers = cluster.cpus
    elif workers > 1:
        ordered = sorted(tasks, key=_expected_seconds, reverse=True)
        context = multiprocessing.get_context('spawn')
        pool = ProcessPoolExecutor(max_workers=workers, mp_context=context,
                                   initializer=_worker_init)
        try:
            runs = list(pool.map(run_task, ordered))
        finally:  # on Ctrl-C: drop the runs not started, wait for the running ones
            pool.shutdown(wait=True, cancel_futures=True)
    else:
        runs = [run_task(task) for task in tasks]
    study = Study(algorithms, problems, seeds, evaluations, preset, scenarios, aggregate,
                  workers, warm_start_rule, runs, rule,
                  {problem: list(rule[problem].checks) for problem in problems})
    study.wall_time_s = time.perf_counter() - start
    if cluster is not None:
        per_node: dict[str, int] = {}
        for run in runs:
            per_node[run.node] = per_node.get(run.node, 0) + 1
        study.cluster = {'kind': 'ray', 'address': cluster.address or 'local',
                         'cpus': cluster.cpus, 'nodes': cluster.nodes(),
                         'runs_per_node': per_node}
    for problem in problems:
        for algorithm in algorithms:
            costs = [r.best_cost for r in study.select(algorithm, problem)]
            log(f'{problem:8s} {NAMES.get(algorithm, algorithm):12s} {seeds} seeds, median '
                f'cost {cost_quantile(costs, 0.5):.4e}, best {min(costs):.4e}')
    return study


def study_rank_test(study: Study, problems: Sequence[str] | None = None,
                    digits: int = TIE_DIGITS) -> RankTest:
    """Return ``rank_test`` over the study's seeds (blocks: every (problem, seed))."""
    problems = list(problems or study.problems)
    return rank_test({a: np.concatenate([[r.best_cost for r in study.select(a, p)]
                                         for p in problems]) for a in study.algorithms}, digits)


# --- the report --------------------------------------------------------------------------------

def _cost(value: float) -> str:
    if not math.isfinite(value):
        return 'none'
    if value >= CONSTRAINED_COST:
        return 'misses margins'
    if value >= DIVERGED_COST:
        return 'diverged'
    return f'{value:.4e}'


def _excess(value: float) -> str:
    return 'n/a' if not math.isfinite(value) or value > 1e3 else f'{100 * value:.2g} %'


def _phase(value: float) -> str:
    return 'unstable' if value == -math.inf else f'{value:.1f} deg'


def _p(value: float | None) -> str:
    return 'n/a' if value is None else f'{value:.3g}'


def _name(algorithm: str) -> str:
    return NAMES.get(algorithm, algorithm)


def _budgets(study: Study) -> list[int]:
    return sorted({b for b in ANYTIME_EPISODES if b < study.evaluations} | {study.evaluations})


def results_table(study: Study, problem: str) -> list[str]:
    """Return the per-algorithm table of one problem (and the rule's row)."""
    lines = ['| algorithm | evaluations per run | best | Q1 | median | Q3 | worst | median '
             'excess over the best | stable best gains | phase margin (median) | wall time per '
             'run (median) |', '|---|---|---|---|---|---|---|---|---|---|---|']
    best = min(r.best_cost for r in study.runs if r.problem == problem)
    for algorithm in study.algorithms:
        runs = study.select(algorithm, problem)
        costs = np.array([r.best_cost for r in runs])
        q1, median, q3 = (cost_quantile(costs, q) for q in (0.25, 0.5, 0.75))
        excess = median / best - 1.0
        used = sorted({r.evaluations for r in runs})
        used_text = (f'{used[0]:,}' if len(used) == 1 else f'{used[0]:,} to {used[-1]:,}')
        stable = sum(r.stable for r in runs)
        lines.append(f'| {_name(algorithm)} | {used_text} | {_cost(costs.min())} | {_cost(q1)} | '
                     f'{_cost(median)} | {_cost(q3)} | {_cost(costs.max())} | {_excess(excess)} | '
                     f'{stable} of {len(runs)} | '
                     f'{_phase(-cost_quantile([-r.phase_margin_deg for r in runs], 0.5))} | '
                     f'{np.median([r.wall_time_s for r in runs]):.3g} s |')
    rule = study.rule[problem]
    lines.append(f'| {_name("rule")} | 1 | {_cost(rule.best_cost)} | | | | | '
                 f'{_excess(rule.best_cost / best - 1.0)} | {"yes" if rule.stable else "no"} | '
                 f'{_phase(rule.phase_margin_deg)} | {rule.wall_time_s:.3g} s |')
    return lines


def anytime_table(study: Study, problem: str) -> list[str]:
    """Return the median best cost after each anytime budget and the wall time, per algorithm."""
    budgets = _budgets(study)
    lines = ['| algorithm | ' + ' | '.join(f'after {b:,}' for b in budgets)
             + f' | wall time per run of {study.evaluations:,} (median) |',
             '|---|' + '---|' * (len(budgets) + 1)]
    for algorithm in study.algorithms:
        runs = study.select(algorithm, problem)
        cells = []
        for budget in budgets:
            cells.append(_cost(cost_quantile([best_after(r, budget) for r in runs], 0.5)))
        cells.append(f'{np.median([r.wall_time_s for r in runs]):.3g} s')
        lines.append(f'| {_name(algorithm)} | ' + ' | '.join(cells) + ' |')
    return lines


def blocks_for_significance(pairs: int, limit: int = 60) -> int | None:
    """Return the fewest blocks whose best case is Holm p < ``ALPHA`` over ``pairs`` pairs."""
    for blocks in range(1, limit + 1):
        if pairs * smallest_wilcoxon_p(blocks) < ALPHA:
            return blocks
    return None


def significance_sentence(test: RankTest) -> str:
    """
    Return every pair found different (Holm p < ``ALPHA``), or why none can be.

    Not only neighbours in the ranking: ``'pairs found different: ABC < random (Holm p =
    0.0012), GA < random (0.0031)'``; with too few blocks it says that no pair can be.
    """
    if not test.pairs:
        return 'one algorithm: no pair to compare'
    smallest = test.smallest_holm_p()
    if smallest >= ALPHA:
        needed = blocks_for_significance(len(test.pairs))
        return (f'no pair can be found different with {test.blocks} blocks: the smallest '
                f'two-sided Wilcoxon p they give is {_p(smallest_wilcoxon_p(test.blocks))}, '
                f'{_p(smallest)} after Holm over {len(test.pairs)} pairs'
                + (f' ({needed} blocks could reach {ALPHA:g})' if needed else ''))
    found = test.significant_pairs()
    if not found:
        return f'no pair found different at Holm p < {ALPHA:g}'
    return f'pairs found different at Holm p < {ALPHA:g}: ' + ', '.join(
        f'{_name(p["better"])} < {_name(p["b"] if p["better"] == p["a"] else p["a"])} '
        f'({_p(p["p_holm"])})' for p in found)


def rank_lines(test: RankTest) -> list[str]:
    """Return the Friedman line, the mean ranks and the pairwise table of a ``RankTest``."""
    ranking = test.ranking()
    lines = ['Mean Friedman rank (1 = best) over ' f'{test.blocks} blocks: ' + ', '.join(
        f'{_name(a)} {test.mean_ranks[a]:.2f}' for a in ranking) + '.', '']
    if test.p_value is None:
        lines += ['Friedman test: needs at least 3 algorithms and 2 seeds.', '']
    else:
        lines += [f'Friedman test: chi-square = {test.statistic:.2f}, p = {_p(test.p_value)}.',
                  '']
    lines += ['| pair | wins | losses | ties | Wilcoxon p | Holm p | better (Holm p < '
              f'{ALPHA:g}) |', '|---|---|---|---|---|---|---|']
    for pair in test.pairs:
        better = _name(pair['better']) if pair['better'] else 'no difference found'
        lines.append(f'| {_name(pair["a"])} vs {_name(pair["b"])} | {pair["wins_a"]} | '
                     f'{pair["wins_b"]} | {pair["ties"]} | {_p(pair["p"])} | '
                     f'{_p(pair["p_holm"])} | {better} |')
    sentence = significance_sentence(test)
    return lines + ['', sentence[0].upper() + sentence[1:] + '.']


def ranking_sentence(test: RankTest) -> str:
    """Return the ranking as one sentence: by mean rank, '<' where Holm finds a difference."""
    ranking = test.ranking()
    better = {(p['a'], p['b']) if p['better'] == p['a'] else (p['b'], p['a'])
              for p in test.pairs if p['better']}
    parts = [_name(ranking[0])]
    for previous, current in zip(ranking, ranking[1:]):
        parts.append(('<' if (previous, current) in better else '~') + ' ' + _name(current))
    return ' '.join(parts)


def outcome_cell(checks: Sequence[dict[str, Any]]) -> str:
    """Return the outcomes of some runs' checks, summed: ``'60 tracked, 4 lost'``."""
    totals = {name: sum(check['outcomes'][name] for check in checks) for name in OUTCOMES}
    return ', '.join(f'{count} {name}' for name, count in totals.items()
                     if count or name == 'tracked')


def checks_table(study: Study, problem: str) -> list[str]:
    """
    Return what the runs' best gains do on the perturbed and held-out scenarios.

    Per check: the outcome counts over every run's episodes, the diverged fraction, and the
    medians over the runs of each run's median MSE and cross-track RMS.
    """
    labels = study.check_labels[problem]
    lines = ['| algorithm | tuned cost (median) | ' + ' | '.join(
        f'{label}: outcomes; diverged, MSE, cross-track RMS (median)' for label in labels)
        + ' |', '|---|---|' + '---|' * len(labels)]
    for algorithm in study.algorithms + ['rule']:
        runs = study.select(algorithm, problem) if algorithm != 'rule' else [study.rule[problem]]
        cells = [_cost(cost_quantile([r.best_cost for r in runs], 0.5))]
        for label in labels:
            diverged = np.mean([r.checks[label]['diverged_fraction'] for r in runs])
            mse = np.array([r.checks[label]['mse_median'] for r in runs])
            cross = np.array([r.checks[label]['cross_track_rms_median'] for r in runs])
            finite, cross = mse[np.isfinite(mse)], cross[np.isfinite(cross)]
            cells.append(f'{outcome_cell([r.checks[label] for r in runs])}; '
                         f'{100 * diverged:.0f} %, '
                         + (f'{np.median(finite):.3e}, {1e3 * np.median(cross):.3g} mm'
                            if finite.size else 'all diverged'))
        lines.append(f'| {_name(algorithm)} | ' + ' | '.join(cells) + ' |')
    return lines


def check_note(study: Study) -> str:
    """Return the paragraph that says what the checks are."""
    if study.scenarios:
        return ("Each run's best gains on the set's held-out scenarios (its own Latin hypercube, "
                'never seen by the tuner): how those episodes ended (outcome counts over all '
                'runs: tracked, lost, limit_cycle, diverged), the fraction that diverged, and '
                "the medians over the runs of each run's median held-out MSE and cross-track "
                'RMS.')
    return ("Each run's best gains on perturbed plants of the same path: every mass and inertia "
            f'scaled by {" and ".join(f"{f:g}" for f in MASS_FACTORS)} (preset '
            f'`{study.preset}` otherwise), and the held-out sample of `{HOLDOUT_SET}` on the '
            'same path (the `realistic` loop: 0.25 N m torque limit, anti-windup, derivative '
            'filter, noise, one sample of delay, masses 0.8-1.2x, start offsets). Cells: how '
            'those episodes ended (outcome counts over all runs), the fraction that diverged, '
            "and the medians over the runs of each run's median MSE and cross-track RMS "
            'there.')


def where_run(study: Study) -> str:
    """Return where the runs ran: worker processes here, or the Ray cluster's nodes."""
    if study.cluster is not None:
        per_node = ', '.join(f'{runs} on node {node[:8]}'
                             for node, runs in sorted(study.cluster['runs_per_node'].items()))
        return (f"one Ray task per run on {study.cluster['nodes']} node"
                f"{'s' if study.cluster['nodes'] > 1 else ''} with {study.cluster['cpus']} "
                f'CPUs: {per_node}')
    return (f'{study.workers} worker process{"es" if study.workers > 1 else ""} on '
            f'{os.cpu_count()} CPUs')


def write_study_report(study: Study, output: Path, command: str = '') -> Path:
    """Write ``report.md`` and ``.html``, the figures and ``study.json``; return the report."""
    from diffdrive_pid.core.files import write_files_atomic, write_json_atomic
    from diffdrive_pid.experiments import plots
    from diffdrive_pid.experiments.html_page import report_files
    output.mkdir(parents=True, exist_ok=True)
    names = ', '.join(_name(a) for a in study.algorithms)
    what = (f'the robust cost ({study.aggregate}) of the scenario set `{study.problems[0]}`'
            if study.scenarios else f'eq 12 on the circle and the sine, preset `{study.preset}`')
    lines = ['# The optimizer study', '',
             f'{names} at an exact budget of {study.evaluations:,} episodes per run, seeds 0 to '
             f'{study.seeds - 1}, on {what}, scored on the core model'
             + (", every algorithm warm-started at the rule's gains" if study.warm_start_rule
                else '') + '. '
             f'Computed in {study.wall_time_s:.1f} s ({where_run(study)})'
             + (f' by `{command}`' if command else '') + '; every number below is what that '
             'run computed. Wall times per run are measured inside the workers, which share the '
             'CPUs.', '']
    pooled = study_rank_test(study)
    lines += ['## The ranking', '']
    for problem in study.problems:
        test = study_rank_test(study, [problem])
        lines.append(f'- {problem}: {ranking_sentence(test)} (Friedman p = {_p(test.p_value)}); '
                     f'{significance_sentence(test)}')
    if len(study.problems) > 1:
        lines.append(f'- both paths pooled ({pooled.blocks} blocks): {ranking_sentence(pooled)} '
                     f'(Friedman p = {_p(pooled.p_value)}); {significance_sentence(pooled)}')
    lines += ['', 'By mean Friedman rank of the final best cost, best first; `<` where the '
              f'Holm-corrected Wilcoxon signed-rank test finds the pair different at {ALPHA:g}, '
              '`~` where it does not. Costs equal to '
              f'{TIE_DIGITS} significant digits count as ties. With costs compared to '
              f'{PRINTED_DIGITS} significant digits (the precision of the tables below):', '']
    for problem in study.problems:
        test = study_rank_test(study, [problem], PRINTED_DIGITS)
        lines.append(f'- {problem}: {ranking_sentence(test)} (Friedman p = {_p(test.p_value)})')
    lines.append('')
    for problem in study.problems:
        curves = {_name(a): seed_quantiles(study.select(a, problem)) for a in study.algorithms}
        figure = plots.quantile_band_figure(
            output / f'convergence_{problem}.png', curves,
            title=f'{problem}: best cost so far, median and quartiles over {study.seeds} seeds',
            cap=DIVERGED_COST)
        hidden = plots.medians_never_drawn(curves, DIVERGED_COST)
        test = study_rank_test(study, [problem])
        lines += [f'## {problem}', '', '### Final best cost over the seeds', '']
        lines += results_table(study, problem)
        lines += ['', '"median excess over the best": the median cost over the lowest cost any '
                  'run found on this problem, minus 1. "stable best gains": both linearised '
                  'loops (`core.margins`) stable on every nominal path of the problem; "phase '
                  "margin\": the worse loop's. The rule is the no-search baseline "
                  '(`core.rule`, one episode).', '',
                  '### Anytime performance: median best cost after N episodes', '']
        lines += anytime_table(study, problem)
        lines += ['', 'The best cost after the last iteration that ended at or before N '
                  'episodes (iterations differ in size between algorithms).', '',
                  f'![convergence]({figure.name})', '',
                  *([f'Not drawn as a line: {", ".join(hidden)} (the median over the seeds '
                     'diverged at every budget; a quartile band is drawn where it is '
                     'finite).', ''] if hidden else []),
                  '### Friedman test and pairwise comparisons', '']
        lines += rank_lines(test)
        lines += ['', '### The best gains on perturbed and held-out scenarios', '',
                  check_note(study), '']
        lines += checks_table(study, problem)
        lines += ['', 'Best gains of each algorithm (its best seed): ' + '; '.join(
            f'{_name(a)} [' + ', '.join(f'{g:.4g}' for g in min(
                study.select(a, problem), key=lambda r: r.best_cost).best_gains) + ']'
            for a in study.algorithms) + '; rule [' + ', '.join(
                f'{g:.4g}' for g in study.rule[problem].best_gains) + '].', '']
    if len(study.problems) > 1:
        lines += ['## Both paths pooled', '']
        lines += rank_lines(pooled)
        lines.append('')
    path = output / 'report.md'
    write_json_atomic(output / 'study.json', study_json(study))
    write_files_atomic(report_files(path, '\n'.join(lines) + '\n'))
    return path


def _plain(value: Any) -> Any:
    """Return ``value`` with inf and NaN as ``None`` (JSON), recursively."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {key: _plain(item) for key, item in value.items()}
    if isinstance(value, list):
        return [_plain(item) for item in value]
    return value


def study_json(study: Study) -> dict:
    """Return the study as a JSON-ready object: settings and every run."""
    data = asdict(study)
    data['rule'] = {problem: asdict(run) for problem, run in study.rule.items()}
    return _plain(data)


__all__ = ['check_study', 'parse_algorithms', 'ranking_sentence', 'run_study', 'run_task',
           'significance_sentence', 'Study', 'study_rank_test', 'study_settings', 'StudyTask',
           'STUDY_ALGORITHMS', 'write_study_report']
