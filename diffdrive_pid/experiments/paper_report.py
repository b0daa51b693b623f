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
The paper's experiment as one report: GA and ABC on the circle and the sine over many seeds.

``run_experiment`` tunes with the paper's budgets (Tables 2 and 4) on the core model and
evaluates the published gains under both presets; it also tunes ABC on the ``realistic``
preset and scores both sets of gains on perturbed plants (the robustness table, with each
episode's cross-track RMS and outcome; a set's held-out sample is summarised by its outcome
counts);
``write_report`` turns that into ``report.md`` with figures, and the same as one self-contained
page, ``report.html`` (``experiments.html_page``). Every number in the report is computed
here.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
import time
from typing import Callable

from diffdrive_pid.core.control import GAIN_NAMES
from diffdrive_pid.core.episode import EpisodeRunner
from diffdrive_pid.core.gains import GAIN_BOUNDS, paper_gains
from diffdrive_pid.core.holdout import outcome_counts
from diffdrive_pid.core.metrics import DIVERGED_COST, DIVERGENCE_DISTANCE
from diffdrive_pid.core.scenario import config_dir, load_scenario, read_yaml
from diffdrive_pid.experiments.runner import NAMES, run_optimizer, RunRecord, scaled_masses, SHAPES
from diffdrive_pid.tuning.problem import TrackingProblem
from diffdrive_pid.tuning.runs import algorithm_settings
import numpy as np

ALGORITHM_ORDER = ('ga', 'abc')
PAPER_TABLES = {'circle': 'Table 6', 'sine': 'Table 7'}
PAPER_GAIN_TABLES = {'ga': 'Table 3', 'abc': 'Table 5'}
ROBUSTNESS_PRESETS = ('default', 'realistic')  # tuned on each, with ABC
ROBUSTNESS_SEEDS = 3  # ABC seeds per tuning preset (the best is kept)
ROBUSTNESS_PLANTS = (('default', 1.0), ('realistic', 1.0), ('default', 0.8), ('default', 1.2),
                     ('realistic', 0.8), ('realistic', 1.2))


@dataclass
class Experiment:
    """Everything the report shows."""

    seeds: int
    preset: str
    runs: dict[str, dict[str, list[RunRecord]]] = field(default_factory=dict)
    best_metrics: dict[str, dict[str, dict]] = field(default_factory=dict)
    best_traces: dict[str, dict[str, dict]] = field(default_factory=dict)
    published: dict[str, dict[str, dict[str, dict]]] = field(default_factory=dict)
    # robustness[shape][tuned on] = (gains, {plant label: record})
    robustness: dict[str, dict[str, tuple[list[float], dict[str, dict]]]] = field(
        default_factory=dict)
    robust_set: 'RobustComparison | None' = None
    wall_time_s: float = 0.0


@dataclass
class RobustComparison:
    """Nominal-tuned against set-tuned ABC gains, on the nominal scenarios and the holdout."""

    name: str
    training: int
    aggregate: str
    bounds: tuple[float, float]
    constraints: dict
    gains: dict[str, list[float]]  # 'nominal-tuned', 'robust-tuned'
    evaluations: dict[str, int]
    wall_time_s: dict[str, float]
    nominal: dict[str, dict[str, dict]]  # gains label -> shape -> record
    holdout: dict[str, list[dict]]  # gains label -> records
    margins: dict[str, dict[str, tuple[float, float]]]  # gains label -> shape -> (pm, dm)
    lateral_bounds: tuple[float, float] | None = None  # k_lat's box if the set searches it


def robust_comparison(path, aggregate: str = 'mean', seed: int = 0,
                      log: Callable[[str], None] = print) -> RobustComparison:
    """
    Tune ABC (paper budget, ``seed``) on the set's first nominal scenario and on the whole set.

    The nominal tuning has the paper's problem (``GAIN_BOUNDS``, [0, 200], no constraint);
    the robust tuning the set's (its bounds, ``k_lat`` too when the set has
    ``bounds.lateral_gain``, and margin constraints, ``aggregate`` over its training
    scenarios). Both are scored by the core on each nominal path and on the held-out sample.
    """
    from diffdrive_pid.tuning.margins import loop_margins, min_margins
    from diffdrive_pid.tuning.robust import evaluate_scenarios, RobustProblem
    from diffdrive_pid.core.scenario_set import load_scenario_set
    scenario_set = load_scenario_set(path)
    first = scenario_set.nominal[0]
    problems = {'nominal-tuned': (first.trajectory.shape, TrackingProblem(first)),
                'robust-tuned': (scenario_set.name,
                                 RobustProblem.for_set(scenario_set, aggregate))}
    out = RobustComparison(scenario_set.name, len(scenario_set.training), aggregate,
                           scenario_set.bounds or GAIN_BOUNDS, dict(scenario_set.constraints),
                           {}, {}, {}, {}, {}, {}, scenario_set.lateral_bounds)
    for label, (name, problem) in problems.items():
        run = run_optimizer('abc', problem, seed, problem_name=name)
        gains = run.best_gains
        out.gains[label] = gains
        out.evaluations[label] = run.evaluations
        out.wall_time_s[label] = run.wall_time_s
        out.nominal[label] = {s.trajectory.shape: record for s, record in zip(
            scenario_set.nominal, evaluate_scenarios(scenario_set.nominal, gains))}
        out.holdout[label] = evaluate_scenarios(scenario_set.holdout, gains)
        out.margins[label] = {s.trajectory.shape: min_margins(loop_margins(s, gains))
                              for s in scenario_set.nominal}
        log(f'{scenario_set.name}: ABC {label}, {run.evaluations} evaluations in '
            f'{run.wall_time_s:.1f} s')
    return out


def plant_label(preset: str, factor: float) -> str:
    """Return a robustness column's name, e.g. ``realistic, masses 0.8x``."""
    return preset if factor == 1.0 else f'{preset}, masses {factor:g}x'


def robustness(shape: str, seeds: int, log: Callable[[str], None] = print
               ) -> dict[str, tuple[list[float], dict[str, dict]]]:
    """Tune ABC on each of ``ROBUSTNESS_PRESETS``; score each result on every plant."""
    out = {}
    for preset in ROBUSTNESS_PRESETS:
        problem = TrackingProblem(load_scenario(preset, shape=shape))
        runs = [run_optimizer('abc', problem, seed, problem_name=shape) for seed in range(seeds)]
        best = min(runs, key=lambda run: run.best_cost)
        gains = best.best_gains
        records = {}
        for plant, factor in ROBUSTNESS_PLANTS:
            scenario = scaled_masses(load_scenario(plant, shape=shape), factor)
            records[plant_label(plant, factor)] = EpisodeRunner(scenario).run([gains]).record(0)
        out[preset] = (gains, records)
        log(f'{shape:6s} ABC tuned on {preset}: best of {seeds} seeds, cost {best.best_cost:.3e}')
    return out


def run_experiment(seeds: int = 10, preset: str = 'default',
                   log: Callable[[str], None] = print, scenarios=None) -> Experiment:
    """Tune every (shape, algorithm, seed), evaluate the published gains (and a set)."""
    start = time.perf_counter()
    experiment = Experiment(seeds=seeds, preset=preset)
    if scenarios is not None:
        experiment.robust_set = robust_comparison(scenarios, log=log)
    for shape in SHAPES:
        scenario = load_scenario(preset, shape=shape)
        problem = TrackingProblem(scenario)
        experiment.runs[shape] = {}
        experiment.best_metrics[shape] = {}
        experiment.best_traces[shape] = {}
        for algorithm in ALGORITHM_ORDER:
            settings = algorithm_settings(algorithm)
            runs = [run_optimizer(algorithm, problem, seed, settings, shape)
                    for seed in range(seeds)]
            experiment.runs[shape][algorithm] = runs
            best = min(runs, key=lambda run: run.best_cost)
            batch = EpisodeRunner(scenario).run([best.best_gains], traces=True)
            experiment.best_metrics[shape][algorithm] = batch.record(0)
            experiment.best_traces[shape][algorithm] = {k: v[0] for k, v in batch.traces.items()}
            costs = [run.best_cost for run in runs]
            log(f'{shape:6s} {NAMES[algorithm]:3s}: {seeds} seeds, median cost '
                f'{np.median(costs):.3e}, best {min(costs):.3e}')
    for shape in SHAPES:
        experiment.robustness[shape] = robustness(shape, min(seeds, ROBUSTNESS_SEEDS), log)
    for literal in ('default', 'paper_literal'):
        experiment.published[literal] = {}
        for shape in SHAPES:
            runner = EpisodeRunner(load_scenario(literal, shape=shape))
            experiment.published[literal][shape] = {
                algorithm: runner.run([paper_gains(algorithm)]).record(0)
                for algorithm in ALGORITHM_ORDER}
    experiment.wall_time_s = time.perf_counter() - start
    return experiment


def _e(value: float | None) -> str:
    return 'diverged' if value is None else f'{value:.4e}'


def _gains_table(experiment: Experiment, shape: str) -> list[str]:
    lines = ['| gain | paper GA (Table 3) | our GA | paper ABC (Table 5) | our ABC |',
             '|---|---|---|---|---|']
    best = {a: min(experiment.runs[shape][a], key=lambda r: r.best_cost)
            for a in ALGORITHM_ORDER}
    published = {a: paper_gains(a) for a in ALGORITHM_ORDER}
    for index, name in enumerate(GAIN_NAMES):
        lines.append(f'| {name} | {published["ga"][index]:.4f} | '
                     f'{best["ga"].best_gains[index]:.4f} | {published["abc"][index]:.4f} | '
                     f'{best["abc"].best_gains[index]:.4f} |')
    lines.append(f'| evaluations | about 2,930 (budget) | {best["ga"].evaluations} | '
                 f'about 4,100 (budget) | {best["abc"].evaluations} |')
    lines.append(f'| seed | | {best["ga"].seed} | | {best["abc"].seed} |')
    return lines


def _mse_table(experiment: Experiment, shape: str, paper: dict) -> list[str]:
    ours = experiment.best_metrics[shape]
    lines = ['| MSE | paper GA | our GA | paper ABC | our ABC |', '|---|---|---|---|---|']
    for label, key, paper_key in (('e_x', 'mse_x', 'mse_x'), ('e_y', 'mse_y', 'mse_y'),
                                  ('e_theta', 'mse_theta', 'mse_theta'),
                                  ('total', 'mse', 'total')):
        lines.append(f'| {label} | {paper["ga"][paper_key]:.4e} | {_e(ours["ga"][key])} | '
                     f'{paper["abc"][paper_key]:.4e} | {_e(ours["abc"][key])} |')
    for label, key in (('along-track', 'mse_along'), ('lateral', 'mse_lateral')):
        lines.append(f'| {label} | | {_e(ours["ga"][key])} | | {_e(ours["abc"][key])} |')
    lines.append(f'| cross-track RMS | | {_mm(ours["ga"].get("cross_track_rms"))} | | '
                 f'{_mm(ours["abc"].get("cross_track_rms"))} |')
    lines.append(f'| outcome | | {ours["ga"].get("outcome", "n/a")} | | '
                 f'{ours["abc"].get("outcome", "n/a")} |')
    return lines


def _mm(value: float | None) -> str:
    return 'n/a' if value is None else f'{1e3 * value:.3g} mm'


def _comparison(experiment: Experiment, shape: str) -> list[str]:
    from scipy.stats import mannwhitneyu
    runs = experiment.runs[shape]
    costs = {a: np.array([r.best_cost for r in runs[a]]) for a in ALGORITHM_ORDER}
    evaluations = {a: int(np.median([r.evaluations for r in runs[a]])) for a in ALGORITHM_ORDER}
    lines = ['| algorithm | evaluations (median) | best | median | worst | wins on the same '
             'seed |', '|---|---|---|---|---|---|']
    ga_wins = int(np.sum(costs['ga'] < costs['abc']))
    abc_wins = int(np.sum(costs['abc'] < costs['ga']))
    wins = {'ga': ga_wins, 'abc': abc_wins}
    for algorithm in ALGORITHM_ORDER:
        c = costs[algorithm]
        lines.append(f'| {NAMES[algorithm]} | {evaluations[algorithm]} | {_cost(c.min())} | '
                     f'{_cost(np.median(c))} | {_cost(c.max())} | {wins[algorithm]} of '
                     f'{experiment.seeds} |')
    if experiment.seeds >= 2:
        test = mannwhitneyu(costs['ga'], costs['abc'], alternative='two-sided')
        lines += ['', f'Mann-Whitney U test of the best costs (two-sided): U = '
                      f'{test.statistic:.1f}, p = {test.pvalue:.3g}.']
    return lines


def total_mse_note(paper_column: dict) -> str:
    """Say how the paper's "Total MSE" compares with eq 12 and with the mean of its rows."""
    rows = sum(paper_column[key] for key in ('mse_x', 'mse_y', 'mse_theta'))
    return ('The paper\'s "Total MSE" row is neither eq 12 (the sum of the three rows) nor '
            f'their mean: for its GA column the rows sum to {rows:.4e} and average '
            f'{rows / 3:.4e}, but it prints {paper_column["total"]:.4e}. Our "total" is eq 12.')


def _cost(value: float) -> str:
    return 'diverged' if value >= DIVERGED_COST else f'{value:.4e}'


def write_report(experiment: Experiment, output: Path) -> Path:
    """Write ``report.md``, its HTML page and figures into ``output``; return the report."""
    from diffdrive_pid.core.files import write_files_atomic
    from diffdrive_pid.experiments.html_page import report_files
    output.mkdir(parents=True, exist_ok=True)
    tables = read_yaml(config_dir() / 'paper_tables.yaml')
    lines = ["# The paper's experiment, reproduced", '',
             f"GA (Table 2) and ABC (Table 4) with the paper's budgets, {experiment.seeds} "
             f'seeds each (0 to {experiment.seeds - 1}), preset `{experiment.preset}`, on the '
             f'circle (eq 15) and the sine (eq 16), scored by eq 12 on the core model. '
             f'Computed in {experiment.wall_time_s:.1f} s by `reproduce`; every number below '
             'is what that run printed.', '']
    for shape in SHAPES:
        figures = shape_figures(experiment, shape, output)
        lines += [f'## {shape.capitalize()}', '',
                  '### Gains found (the analogue of Tables 3 and 5), best seed', '']
        lines += _gains_table(experiment, shape)
        lines += ['', f'### Per-axis MSE of the best gains (the analogue of '
                      f'{PAPER_TABLES[shape]})', '']
        lines += _mse_table(experiment, shape, tables[shape])
        lines += ['', total_mse_note(tables[shape]['ga']),
                  '', '### GA against ABC over the seeds', '']
        lines += _comparison(experiment, shape)
        for caption, figure in figures.items():
            lines += ['', f'![{caption}]({figure.name})']
        lines.append('')
    lines += ['## The published gains in this model', '',
              '| preset | path | Table 3 (GA) | Table 5 (ABC) |', '|---|---|---|---|']
    for literal, shapes in experiment.published.items():
        for shape, records in shapes.items():
            cells = [_published(records[a]) for a in ALGORITHM_ORDER]
            lines.append(f'| {literal} | {shape} | {cells[0]} | {cells[1]} |')
    lines += ['', 'They diverge: the azimuth loop gain is b_theta = kR / (L (m11 - m12)) '
                  '~ 121 rad/s^2 per N m, and a loop with the published kp2 ~ 200 and kd2 ~ 9 '
                  'sampled at 0.01 s is unstable (see docs/model.md for the measured '
                  'stability limits). The optimizers find stable gains instead.', '']
    lines += robustness_section(experiment)
    if experiment.robust_set is not None:
        lines += robust_set_section(experiment.robust_set, output)
    lines += interpretation_notes(load_scenario(experiment.preset), algorithm_settings('ga'),
                                  algorithm_settings('abc'))
    path = output / 'report.md'
    write_files_atomic(report_files(path, '\n'.join(lines) + '\n'))
    return path


def _robust_cell(record: dict) -> str:
    head = (f'diverged at {record["t_diverged"]:.2f} s' if record['diverged']
            else f'MSE {record["mse"]:.3e}')
    if record['diverged']:
        return head
    return (f'{head}; peak {record["peak_torque"]:.3g} N m; TV '
            f'{record["torque_total_variation"]:.3g} N m; cross-track RMS '
            f'{_mm(record.get("cross_track_rms"))}; {record.get("outcome", "n/a")}')


def robustness_section(experiment: Experiment) -> list[str]:
    """Return the robustness table: nominal- and realistic-tuned ABC gains on each plant."""
    seeds = min(experiment.seeds, ROBUSTNESS_SEEDS)
    plants = [plant_label(p, f) for p, f in ROBUSTNESS_PLANTS]
    lines = ['## Robustness: gains tuned on `default` and on `realistic`', '',
             f'ABC with the paper budget, best of seeds 0 to {seeds - 1}, tuned on each preset '
             '(`realistic`: torque limit 0.25 N m, back-calculation anti-windup, derivative '
             'filter 0.02 s, pose noise 0.5 mm, yaw noise 0.002 rad, one sample of delay), then '
             'scored on each plant; "masses 0.8x" scales every mass and inertia of the robot. '
             'MSE is eq 12; peak is the largest applied wheel torque and TV the torque total '
             'variation (the sum of |tau_k - tau_k-1| over both wheels), both in N m; then the '
             'cross-track RMS (the RMS distance from the path) and the outcome (tracked, lost, '
             'limit_cycle or diverged).', '']
    for shape in SHAPES:
        lines += [f'### {shape.capitalize()}', '', '| plant | ' + ' | '.join(
            f'tuned on `{preset}`' for preset in ROBUSTNESS_PRESETS) + ' |',
            '|---|' + '---|' * len(ROBUSTNESS_PRESETS)]
        for plant in plants:
            cells = [_robust_cell(experiment.robustness[shape][preset][1][plant])
                     for preset in ROBUSTNESS_PRESETS]
            lines.append(f'| {plant} | ' + ' | '.join(cells) + ' |')
        gains = {preset: ', '.join(f'{g:.4g}' for g in experiment.robustness[shape][preset][0])
                 for preset in ROBUSTNESS_PRESETS}
        lines += ['', 'Gains: ' + '; '.join(f'`{preset}` [{text}]'
                                            for preset, text in gains.items()), '']
    return lines


def _spread(records: list[dict]) -> str:
    finite = [r for r in records if not r['diverged']]
    if not finite:
        return 'every episode diverged'
    mse = np.array([r['mse'] for r in finite])
    return (f'{np.median(mse):.3e} / {np.quantile(mse, 0.9):.3e} / {mse.max():.3e}')


def _cross_track(records: list[dict]) -> str:
    values = np.array([r['cross_track_rms'] for r in records
                       if not r['diverged'] and r.get('cross_track_rms') is not None])
    if not values.size:
        return 'n/a'
    return ' / '.join(f'{1e3 * v:.3g}' for v in (np.median(values), np.quantile(values, 0.9),
                                                 values.max())) + ' mm'


def _outcomes(records: list[dict]) -> str:
    return ', '.join(f'{count} {name}' for name, count in outcome_counts(records).items()
                     if count or name == 'tracked')


def _effort(records: list[dict], key: str, form: str = '.3g') -> str:
    values = [r[key] for r in records if not r['diverged'] and r[key] is not None]
    return format(float(np.median(values)), form) if values else 'n/a'


def robust_set_section(comparison: RobustComparison, output: Path) -> list[str]:
    """Return the report section of ``reproduce --scenarios``, drawing its MSE figure."""
    from diffdrive_pid.experiments import plots
    labels = list(comparison.gains)
    holdout = comparison.holdout
    figure = plots.distribution_figure(
        output / f'holdout_mse_{comparison.name}.png',
        {label: [r['mse'] if not r['diverged'] else np.nan for r in holdout[label]]
         for label in labels},
        title=f'{comparison.name}: MSE on the {len(holdout[labels[0]])} held-out scenarios',
        diverged={label: sum(r['diverged'] for r in holdout[label]) for label in labels})
    constraints = ', '.join(f'{key} {value:g}' for key, value in comparison.constraints.items())
    lateral = ('' if comparison.lateral_bounds is None else
               f' and k_lat in [{comparison.lateral_bounds[0]:g}, '
               f'{comparison.lateral_bounds[1]:g}] 1/m')
    lines = [f'## Robust tuning on the scenario set `{comparison.name}`', '',
             'ABC, paper budget, seed 0. *nominal-tuned*: on the first nominal scenario of the '
             f'set (bounds [{GAIN_BOUNDS[0]:g}, {GAIN_BOUNDS[1]:g}] of the paper, no '
             'constraint). *robust-tuned*: the '
             f'{comparison.aggregate} cost over the {comparison.training} training scenarios, '
             f'bounds [{comparison.bounds[0]:g}, {comparison.bounds[1]:g}]{lateral}, '
             f'constraints: {constraints or "none"}. Both are then scored on each nominal path '
             f'and on the {len(holdout[labels[0]])} held-out scenarios (same ranges, their own '
             'seed).', '',
             '| | ' + ' | '.join(labels) + ' |', '|---|' + '---|' * len(labels)]
    rows = [('gains', lambda label: '[' + ', '.join(f'{g:.4g}' for g in
                                                    comparison.gains[label]) + ']'),
            ('evaluations, wall time', lambda label: f'{comparison.evaluations[label]}, '
                                                     f'{comparison.wall_time_s[label]:.1f} s')]
    for shape in comparison.nominal[labels[0]]:
        rows.append((f'nominal {shape}', lambda label, shape=shape: _robust_cell(
            comparison.nominal[label][shape])))
        rows.append((f'margins {shape} (phase, delay)', lambda label, shape=shape: (
            'a linearised loop is unstable'
            if comparison.margins[label][shape][0] == float('-inf') else
            f'{comparison.margins[label][shape][0]:.1f} deg, '
            f'{comparison.margins[label][shape][1] * 1e3:.1f} ms')))
    rows += [
        ('held-out outcomes', lambda label: _outcomes(holdout[label])),
        ('held-out diverged', lambda label: f'{sum(r["diverged"] for r in holdout[label])} of '
                                            f'{len(holdout[label])}'),
        ('held-out MSE median / p90 / worst', lambda label: _spread(holdout[label])),
        ('held-out cross-track RMS median / p90 / worst',
         lambda label: _cross_track(holdout[label])),
        ('held-out peak torque (max)', lambda label: format(max(
            (r['peak_torque'] or 0.0) for r in holdout[label]), '.3g') + ' N m'),
        ('held-out torque TV (median)', lambda label: _effort(holdout[label],
                                                              'torque_total_variation') + ' N m'),
        ('held-out saturated fraction (median)',
         lambda label: _effort(holdout[label], 'saturated_fraction', '.3f')),
    ]
    for name, cell in rows:
        lines.append(f'| {name} | ' + ' | '.join(cell(label) for label in labels) + ' |')
    lines += ['', f'![held-out MSE distributions]({figure.name})', '']
    return lines


def seed_spread(runs: list[RunRecord]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """
    Return evaluations and the median, lowest and highest best cost over seeds, per iteration.

    A diverged cost counts as worse than any finite one, so a median or a band is finite only
    where enough seeds have found a stable controller.
    """
    length = min(len(run.history_cost) for run in runs)
    costs = np.array([run.history_cost[:length] for run in runs], dtype=float)
    costs[costs >= DIVERGED_COST] = np.inf
    evaluations = np.median([run.history_evaluations[:length] for run in runs], axis=0)
    return evaluations, np.median(costs, axis=0), costs.min(axis=0), costs.max(axis=0)


def shape_figures(experiment: Experiment, shape: str, output: Path) -> dict[str, Path]:
    """Draw one path's figures: convergence, the best runs' paths and errors (Figs 6 to 13)."""
    from diffdrive_pid.experiments import plots
    curves, spreads = {}, {}
    for algorithm, runs in experiment.runs[shape].items():
        evaluations, median, low, high = seed_spread(runs)
        curves[f'{NAMES[algorithm]} median'] = (evaluations, median)
        spreads[f'{NAMES[algorithm]} min-max'] = (evaluations, low, high)
    traces = {NAMES[a]: t for a, t in experiment.best_traces[shape].items()}
    first = next(iter(traces.values()))
    figures = {
        'convergence': plots.convergence_figure(
            output / f'convergence_{shape}.png', curves, spreads, cap=DIVERGED_COST,
            xlabel='episodes evaluated', title=f'{shape}: best cost over '
            f'{experiment.seeds} seeds (bands where no seed diverges)'),
        'path': plots.path_figure(output / f'path_{shape}.png', (first['x_d'], first['y_d']),
                                  {name: (t['x'], t['y']) for name, t in traces.items()},
                                  title=f'{shape}: best runs against the reference'),
    }
    for key, label in (('e_x', 'e_x [m]'), ('e_y', 'e_y [m]'), ('e_theta', 'e_theta [rad]')):
        figures[key] = plots.error_figure(
            output / f'{key}_{shape}.png', {name: (t['t'], t[key]) for name, t in traces.items()},
            label, title=f'{shape}: {key} of the best runs')
    for name, t in traces.items():
        applied = slice(0, t['t'].size - 1)  # no torque is applied after the last sample
        figures[f'wheel torques, {name}'] = plots.torque_figure(
            output / f'torques_{shape}_{name.lower()}.png', t['t'][applied],
            t['tau_right'][applied], t['tau_left'][applied],
            title=f'{shape}: wheel torques of the best {name} run')
    return figures


def _published(record: dict) -> str:
    if record['diverged']:
        return f'diverged at t = {record["t_diverged"]:.2f} s'
    return f'MSE {record["mse"]:.4e}'


def interpretation_notes(scenario, ga, abc) -> list[str]:
    """Return the report's section on interpretation choices, for these settings."""
    samples = scenario.n_steps + 1
    t_end, dt = scenario.trajectory.t_end, scenario.sampling.dt
    full_ga = ga.population + ga.generations * (ga.population - 1)
    abc_budget = abc.food_sources + abc.cycles * (2 * abc.food_sources + abc.max_scouts)
    return [
        "## Interpretation choices and the paper's inconsistencies", '',
        "- `L` is half the wheel separation (the paper's 2L is the track width); "
        'Ic = 0, k = 1, c = 0 where the paper gives no value.',
        '- theta_dot = R (wR - wL) / (2L) as in eq 4; eqs 2 and 6 print the opposite sign.',
        '- Eq 9 is not usable as printed (no "=", the wheel-space M applied to [v, omega]); '
        'eq 8 is integrated in wheel space by RK4 with the torques held over each '
        f'{dt:g} s sample.',
        '- The distance error is the robot-frame along-track error by default (continuous: the '
        'signed reading sign(e_a) |e| jumps at e_a = 0 and chatters); eq 11 taken literally '
        '(preset `paper_literal`) cannot brake once the robot is ahead.',
        f'- The cost is eq 12 over the {samples} samples t = 0 ... {t_end:g} s with the unsigned '
        'distance, '
        'i.e. mse_x + mse_y + mse_theta.',
        "- The sine path's speed is sqrt(1 + (2 pi / t_end cos phi)^2), 1 to 1.61 m/s, not "
        'the 1 m/s the paper states.',
        f"- GA: Haupt & Haupt's continuous GA, keeping {ga.keep} of {ga.population} (selection "
        f'{ga.keep_fraction:g}); only changed individuals are evaluated, so it uses fewer than '
        f'the {ga.population} + {ga.generations} x {ga.population - 1} = {full_ga:,} evaluations '
        f"of a full re-evaluation. ABC: Karaboga's algorithm, {abc.food_sources} food sources, "
        f'limit {abc.limit}, at most {abc.max_scouts} scout per cycle (at most {abc_budget:,} '
        'evaluations). The two budgets differ, as in the paper; the tables state the '
        'evaluations each used.',
        f'- A diverged episode (position error above {DIVERGENCE_DISTANCE:g} m or non-finite) '
        'has no MSE; it ranks '
        'below every finite episode, earlier divergence worse.',
    ]
