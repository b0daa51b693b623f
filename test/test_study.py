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

"""The optimizer study (``records.study``, ``reproduce --algorithms``), at small budgets."""

from dataclasses import asdict
import json
import math
import os
import subprocess
import sys

from diffdrive_pid.core.episode import EpisodeRunner
from diffdrive_pid.core.errors import UsageError
from diffdrive_pid.core.metrics import DIVERGED_COST, OUTCOMES
from diffdrive_pid.core.scenario import load_scenario
from diffdrive_pid.experiments.plots import medians_never_drawn
from diffdrive_pid.experiments.runner import run_optimizer, RunRecord, scaled_masses
from diffdrive_pid.experiments.seed_statistics import (best_after, holm, rank_test,
                                                       seed_quantiles, smallest_wilcoxon_p)
from diffdrive_pid.experiments.study import (blocks_for_significance, parse_algorithms,
                                             run_study, significance_sentence, study_settings,
                                             write_study_report)
from diffdrive_pid.tuning.margins import loop_margins, min_margins
from diffdrive_pid.tuning.problem import TrackingProblem
from diffdrive_pid.tuning.rule import rule_gains
from diffdrive_pid.tuning.runs import algorithm_settings, TuningRun
from in_process import run_cli
import numpy as np
import pytest
from scipy.stats import friedmanchisquare, wilcoxon
import yaml

ALGORITHMS = ['ga', 'abc', 'cmaes', 'de', 'pso', 'random']
SEEDS = 2
BUDGET = 60  # one GA population (30) and more


def cost_text(cost):
    """Return a table's cell of a cost: the number, or 'diverged'."""
    return 'diverged' if cost >= DIVERGED_COST else f'{cost:.4e}'


def run(*args, timeout=300):
    """Run ``python -m diffdrive_pid ARGS``."""
    return subprocess.run([sys.executable, '-m', 'diffdrive_pid', *args], capture_output=True,
                          text=True, timeout=timeout, env=os.environ.copy())


@pytest.fixture(scope='module')
def study():
    return run_study(ALGORITHMS, SEEDS, BUDGET, workers=1, log=lambda line: None)


def test_every_run_uses_the_budget_and_is_the_tuner_with_its_seed(study):
    assert len(study.runs) == len(ALGORITHMS) * 2 * SEEDS
    problems = {shape: TrackingProblem(load_scenario(shape=shape))
                for shape in ('circle', 'sine')}
    for run_ in study.runs:
        assert run_.evaluations == BUDGET and run_.history_evaluations[-1] == BUDGET
        settings = algorithm_settings(run_.algorithm, evaluations=BUDGET)
        result = TuningRun(run_.algorithm, settings, run_.seed, problems[run_.problem]).run()
        assert run_.best_cost == result.best_cost
        assert run_.best_gains == [float(g) for g in result.best_x]


def test_run_optimizer_records_the_tuning_run():
    problem = TrackingProblem(load_scenario(shape='sine'))
    settings = algorithm_settings('de', evaluations=BUDGET)
    record = run_optimizer('de', problem, 1, settings, 'sine')
    result = TuningRun('de', settings, 1, problem).run()
    assert (record.algorithm, record.problem, record.seed) == ('de', 'sine', 1)
    assert record.best_gains == [float(g) for g in result.best_x]
    assert record.best_cost == result.best_cost and record.evaluations == BUDGET
    assert record.history_evaluations == [h.evaluations for h in result.history]
    assert record.history_cost == [h.best_cost for h in result.history]
    assert record.wall_time_s > 0.0 and record.stable is None and record.checks == {}


def test_margins_and_checks_are_the_cores(study):
    for run_ in study.runs[::3]:
        scenario = load_scenario(shape=run_.problem)
        phase, delay = min_margins(loop_margins(scenario, run_.best_gains))
        assert run_.stable == (phase > -math.inf) and run_.phase_margin_deg == phase
        for factor in (0.8, 1.2):
            record = EpisodeRunner(scaled_masses(scenario, factor)).run(
                [run_.best_gains]).record(0)
            check = run_.checks[f'masses {factor:g}x']
            assert check['diverged_fraction'] == float(record['diverged'])
            if not record['diverged']:
                assert check['mse_median'] == pytest.approx(record['mse'], rel=1e-9)
                assert check['cross_track_rms_median'] == pytest.approx(
                    record['cross_track_rms'], rel=1e-9)
            assert check['outcomes'] == {name: int(record['outcome'] == name)
                                         for name in OUTCOMES}
        assert run_.checks['robust_default held-out']['scenarios'] == 32
        assert sum(run_.checks['robust_default held-out']['outcomes'].values()) == 32


def test_the_rule_is_the_baseline_of_each_path(study):
    for shape in ('circle', 'sine'):
        scenario = load_scenario(shape=shape)
        rule = study.rule[shape]
        # the study searches six gains (k_lat the preset's): the rule's six for that loop
        assert rule.best_gains == list(rule_gains([scenario], lateral_fraction=None).pid_gains)
        assert rule.stable and rule.evaluations == 1
        assert rule.best_cost == EpisodeRunner(scenario).run([rule.best_gains]).cost[0]
        record = EpisodeRunner(scaled_masses(scenario, 0.8)).run([rule.best_gains]).record(0)
        check = rule.checks['masses 0.8x']  # the rule's gains hold: a finite cross-track RMS
        assert not record['diverged'] and check['cross_track_rms_median'] == pytest.approx(
            record['cross_track_rms'], rel=1e-9)
        assert check['outcomes'] == {name: int(record['outcome'] == name) for name in OUTCOMES}


def test_two_workers_give_the_same_runs():
    one = run_study(['abc', 'random'], 2, 40, workers=1, log=lambda line: None)
    two = run_study(['abc', 'random'], 2, 40, workers=2, log=lambda line: None)
    key = (lambda r: (r.algorithm, r.problem, r.seed))
    strip = (lambda r: json.dumps({k: v for k, v in asdict(r).items() if k != 'wall_time_s'},
                                  sort_keys=True))  # NaN (an all-diverged check) as text
    assert [strip(r) for r in sorted(one.runs, key=key)] == \
        [strip(r) for r in sorted(two.runs, key=key)]


def test_holm_by_hand():
    assert holm([0.01, 0.04, 0.03]) == pytest.approx([0.03, 0.06, 0.06])
    assert holm([0.5, 0.9]) == pytest.approx([1.0, 1.0])
    assert holm([0.001]) == [0.001]


def test_rank_test_is_friedman_and_wilcoxon_with_holm():
    rng = np.random.default_rng(0)
    base = rng.random(12) + 1.0
    costs = {'a': base, 'b': base * 1.1 + 0.01 * rng.random(12), 'c': base * 1.3,
             'd': base.copy()}
    test = rank_test(costs)
    assert test.ranking()[-1] == 'c'
    assert test.mean_ranks['c'] == 4.0
    expected = friedmanchisquare(*costs.values())
    assert test.p_value == pytest.approx(expected.pvalue)
    pairs = {(p['a'], p['b']): p for p in test.pairs}
    assert pairs[('a', 'd')]['p'] == 1.0 and pairs[('a', 'd')]['ties'] == 12
    assert pairs[('a', 'b')]['p'] == pytest.approx(wilcoxon(costs['a'], costs['b']).pvalue)
    assert pairs[('a', 'c')]['better'] == 'a'
    raw = [p['p'] for p in test.pairs]
    assert [p['p_holm'] for p in test.pairs] == pytest.approx(holm(raw))


def test_the_smallest_attainable_wilcoxon_p_is_every_block_one_way():
    for blocks in (1, 3, 6, 10, 20):
        assert smallest_wilcoxon_p(blocks) == pytest.approx(min(1.0, 2.0 / 2 ** blocks))
        ranks = np.arange(1.0, blocks + 1.0)  # no block may do better than all one way
        assert smallest_wilcoxon_p(blocks) <= wilcoxon(ranks * (1 + (ranks % 2))).pvalue
    # Holm over m pairs: m 2 / 2**n < 0.05 from n = 7 for 3 pairs, n = 10 for 15 (6 algorithms)
    assert blocks_for_significance(3) == 7 and blocks_for_significance(15) == 10


def test_too_few_seeds_say_that_no_pair_can_differ_and_every_found_pair_is_listed():
    costs = {'a': np.arange(1.0, 6.0), 'b': np.arange(1.0, 6.0) + 10, 'c': np.arange(1.0, 6.0)
             + 20}
    few = significance_sentence(rank_test(costs))  # 5 blocks: Holm p >= 3 * 0.0625
    assert few.startswith('no pair can be found different with 5 blocks')
    assert '0.0625' in few and '0.188 after Holm over 3 pairs' in few and '(7 blocks' in few
    blocks = 12
    rng = np.random.default_rng(0)
    base = rng.uniform(1.0, 2.0, blocks)
    many = {'a': base, 'b': base + 0.001 * rng.standard_normal(blocks), 'c': base + 10}
    test = rank_test(many)
    sentence = significance_sentence(test)
    found = [p for p in test.pairs if p['p_holm'] < 0.05]
    assert found and sentence.startswith('pairs found different at Holm p < 0.05: ')
    # every significant pair, neighbours in the ranking or not
    assert sentence.count(' < ') == len(found) + 1
    assert 'a < c' in sentence and 'b < c' in sentence


def test_a_curve_whose_median_always_diverged_is_named_not_dropped():
    x = np.array([1.0, 2.0, 3.0])
    curves = {'GA': (x, np.array([np.inf, 2.0, 1.0]), x, x),
              'random': (x, np.full(3, DIVERGED_COST), np.array([np.inf, np.inf, 0.5]),
                         np.full(3, DIVERGED_COST))}
    assert medians_never_drawn(curves, DIVERGED_COST) == ['random']
    assert medians_never_drawn({'GA': curves['GA']}, DIVERGED_COST) == []


def test_costs_equal_to_the_tie_digits_tie():
    base = np.array([1.0, 2.0, 3.0])
    test = rank_test({'a': base, 'b': base * (1 + 1e-12), 'c': base * 2})
    assert {(p['a'], p['b']): p['ties'] for p in test.pairs}[('a', 'b')] == 3


def test_anytime_and_quantiles_follow_the_history():
    def fake(costs, used):
        return RunRecord('x', 'circle', 0, [0.0] * 6, costs[-1], used[-1], 0.0, used, costs,
                         True, 45.0, 0.01)
    one = fake([5.0, 3.0, 1.0], [20, 500, 1000])
    assert best_after(one, 10) == math.inf
    assert best_after(one, 500) == 3.0 and best_after(one, 999) == 3.0
    assert best_after(one, 4120) == 1.0
    two = fake([1e7, 2.0, 2.0], [20, 500, 1000])  # diverged first: inf in the quantiles
    episodes, median, q1, q3 = seed_quantiles([one, two], points=1000)
    at = (lambda x: int(np.searchsorted(episodes, x)))
    assert median[at(20)] == math.inf and q1[at(20)] == math.inf  # a diverged run in the mix
    assert median[at(600)] == 2.5 and median[at(1000)] == 1.5
    assert q1[at(1000)] == pytest.approx(1.25) and q3[at(1000)] == pytest.approx(1.75)


def test_a_quantile_between_a_stable_and_a_diverged_run_is_diverged():
    from diffdrive_pid.experiments.seed_statistics import cost_quantile
    assert cost_quantile([1.0, 2.0, 3.0, 4.0], 0.5) == np.quantile([1.0, 2.0, 3.0, 4.0], 0.5)
    assert cost_quantile([1e-7, 1.5e6], 0.25) == 1.5e6
    assert cost_quantile([1e-7, 2e-7, 1.5e6], 0.5) == 2e-7


def test_report_tables_are_the_runs(study, tmp_path):
    report = write_study_report(study, tmp_path, 'reproduce --test')
    text = report.read_text()
    assert 'by `reproduce --test`' in text
    for shape in ('circle', 'sine'):
        png = tmp_path / f'convergence_{shape}.png'
        assert png.read_bytes().startswith(b'\x89PNG') and f'({png.name})' in text
        section = text.split(f'## {shape}\n')[1].split('\n## ')[0]
        row = next(line for line in section.splitlines() if line.startswith('| DE |'))
        cells = [cell.strip() for cell in row.split('|')]
        costs = [r.best_cost for r in study.select('de', shape)]
        assert cells[2] == str(BUDGET)
        assert cells[3] == cost_text(min(costs)) and cells[7] == cost_text(max(costs))
        assert 'Friedman test: chi-square' in section
        assert f'wall time per run of {BUDGET} (median) |' in section
        assert 'No pair can be found different with 2 blocks' in section  # 2 seeds
        assert '| rule (no search) | 1 |' in section
        checks = section.split('perturbed and held-out scenarios')[1]
        rule = next(line for line in checks.splitlines() if line.startswith('| rule'))
        outcomes = study.rule[shape].checks['masses 0.8x']['outcomes']
        assert rule.split('|')[3].strip().startswith(', '.join(
            f'{count} {name}' for name, count in outcomes.items() if count or name == 'tracked'))
    assert not list(tmp_path.glob('.*'))  # no temporary file left behind
    data = json.loads((tmp_path / 'study.json').read_text())
    assert len(data['runs']) == len(study.runs) and data['evaluations'] == BUDGET


def test_parse_algorithms_and_settings_refuse_bad_input():
    assert parse_algorithms('ga, abc,cmaes') == ['ga', 'abc', 'cmaes']
    with pytest.raises(UsageError, match="unknown algorithm 'simplex'"):
        parse_algorithms('ga,simplex')
    with pytest.raises(UsageError, match='twice'):
        parse_algorithms('ga,ga')
    with pytest.raises(UsageError, match=r'at least one population \(20\)'):
        study_settings('de', 5)
    with pytest.raises(UsageError, match='outside the bounds'):
        study_settings('pso', 100, (0.0, 10.0), [1, 2, 3, 4, 5, 11])


@pytest.mark.parametrize('args, message', [
    (['--algorithms', 'ga,simplex'], "unknown algorithm 'simplex'"),
    (['--algorithms', 'ga,abc', '--evaluations', '25'], 'at least one population (30)'),
    (['--algorithms', 'ga', '--evaluations', '0'], '--evaluations must be at least 1'),
    (['--evaluations', '100'], '--evaluations needs --algorithms'),
    (['--algorithms', 'abc', '--warm-start', '1'], "--warm-start in the study must be 'rule'"),
    (['--algorithms', 'abc', '--scenarios', 'robust_default', '--aggregate', 'median'],
     "unknown aggregate 'median'"),
    (['--algorithms', 'abc', '--workers', '-1'], '--workers must be >= 0'),
])
def test_reproduce_study_bad_input_is_one_line_and_exit_2(args, message, tmp_path):
    result = run_cli('reproduce', '--output', str(tmp_path / 'out'), *args)
    assert result.returncode == 2, (result.stdout, result.stderr)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0] and 'Traceback' not in result.stderr
    assert not (tmp_path / 'out').exists()  # refused before any work


def test_reproduce_study_on_a_scenario_set_with_a_rule_warm_start(tmp_path):
    set_file = tmp_path / 'tiny.yaml'
    set_file.write_text(yaml.safe_dump({
        'name': 'tiny', 'base': {'preset': 'realistic'}, 'bounds': {'upper': 10.0},
        'sample': {'size': 1, 'seed': 2, 'paths': ['circle', 'sine'],
                   'ranges': {'robot.R': {'scale': [0.95, 1.05]}}},
        'holdout': {'size': 2, 'seed': 5}}))
    out = tmp_path / 'out'
    result = run('reproduce', '--algorithms', 'abc,random', '--seeds', '2', '--evaluations', '40',
                 '--scenarios', str(set_file), '--warm-start', 'rule', '--workers', '1',
                 '--output', str(out))
    assert result.returncode == 0, result.stderr
    assert 'ranking tiny:' in result.stdout
    text = (out / 'report.md').read_text()
    assert '## tiny' in text and "warm-started at the rule's gains" in text
    data = json.loads((out / 'study.json').read_text())
    rule = data['rule']['tiny']
    assert all(0.0 <= g <= 10.0 for g in rule['best_gains'])
    for run_ in data['runs']:
        assert run_['evaluations'] == 40 and all(0.0 <= g <= 10.0 for g in run_['best_gains'])
        assert run_['history_cost'][0] <= rule['best_cost']  # the rule's gains scored first
        assert run_['checks']['held-out']['scenarios'] == 4


def test_reproduce_refuses_a_folder_with_a_report_unless_overwrite(tmp_path):
    out = tmp_path / 'study'
    out.mkdir()
    old = {'report.md': '# an older study\n\n![c](convergence_older.png)\n',
           'study.json': '{"older": true}\n', 'convergence_older.png': 'a figure',
           'notes.txt': "somebody's notes"}
    for name, text in old.items():
        (out / name).write_text(text)
    study = ['reproduce', '--algorithms', 'random', '--seeds', '1', '--evaluations', '20',
             '--workers', '1', '--output', str(out)]
    refused = run(*study)
    assert refused.returncode == 2, (refused.stdout, refused.stderr)
    lines = refused.stderr.strip().splitlines()
    assert len(lines) == 1 and 'Traceback' not in refused.stderr
    assert (f'output folder {out} already holds a report (report.md, study.json, '
            'convergence_older.png): choose another --output, or pass --overwrite') in lines[0]
    assert {p.name: p.read_text() for p in out.iterdir()} == old  # nothing touched
    result = run(*study, '--overwrite')
    assert result.returncode == 0, result.stderr
    assert sorted(p.name for p in out.iterdir()) == [
        'convergence_circle.png', 'convergence_sine.png', 'notes.txt', 'report.html',
        'report.md', 'study.json']  # the older report's files gone, nobody else's
    assert (out / 'notes.txt').read_text() == "somebody's notes"
    assert json.loads((out / 'study.json').read_text())['seeds'] == 1
