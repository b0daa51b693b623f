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

"""Robust tuning: the set cost, margin constraints, the held-out check, tuner and evaluate."""

import json
import os
import subprocess
import sys

from diffdrive_pid.core.episode import EpisodeRunner
from diffdrive_pid.core.gains import gains_from_parameter_file
from diffdrive_pid.core.metrics import DIVERGED_COST
from diffdrive_pid.core.scenario import load_scenario
from diffdrive_pid.core.scenario_set import load_scenario_set
from diffdrive_pid.tuning.margins import loop_margins, min_margins
from diffdrive_pid.tuning.problem import TrackingProblem
from diffdrive_pid.tuning.robust import (CONSTRAINED_COST, margin_deficit, MarginConstraints,
                                         RobustProblem)
from graph_helpers import assert_same_metrics
from in_process import run_cli
import numpy as np
import pytest
import yaml

FEASIBLE = [4.031, 0.561, 0.585, 0.89, 6.333, 0.107]  # 30 deg / 10 ms under realistic
GENTLE = [3.0, 0.3, 0.3, 2.0, 0.1, 0.1]  # stable, but 26 deg of phase
PAPER_ABC = [100.0007, 0.0, 4.5167, 200.0, 0.0, 9.0333]  # unstable in the linearised loop
SMALL_SET = {
    'name': 'small',
    'base': {'preset': 'realistic'},
    'sample': {'size': 2, 'seed': 3, 'paths': ['circle', 'sine'],
               'ranges': {'masses': {'keys': ['robot.mc', 'robot.mw', 'robot.m', 'robot.Im',
                                              'robot.Iw'], 'scale': [0.8, 1.2]},
                          'initial_offset.x': {'range': [-0.05, 0.05]}}},
    'holdout': {'size': 3, 'seed': 4},
    'bounds': {'lower': 0.0, 'upper': 10.0},
}


def run(*args, timeout=300):
    """Run ``python -m diffdrive_pid ARGS`` to completion."""
    return subprocess.run([sys.executable, '-m', 'diffdrive_pid', *args], capture_output=True,
                          text=True, timeout=timeout, env=os.environ.copy())


@pytest.fixture
def small_set(tmp_path):
    path = tmp_path / 'small.yaml'
    path.write_text(yaml.safe_dump(SMALL_SET))
    return path


def test_the_set_cost_is_the_aggregate_of_the_scenario_costs(small_set):
    scenario_set = load_scenario_set(small_set)
    problems = [TrackingProblem(s) for s in scenario_set.training]
    candidates = np.array([FEASIBLE, GENTLE, PAPER_ABC])
    matrix = np.column_stack([p.evaluate(candidates) for p in problems])
    for how, fold in (('mean', matrix.mean(axis=1)), ('worst', matrix.max(axis=1)),
                      ('cvar:0.5', np.sort(matrix, axis=1)[:, 2:].mean(axis=1))):
        robust = RobustProblem(problems, scenario_set.training_labels, how)
        assert np.allclose(robust.evaluate(candidates), fold, rtol=1e-15), how
    assert matrix.shape == (3, 4) and len(set(matrix[0])) == 4  # four different scenarios


def test_a_constraint_violator_ranks_below_every_candidate_that_meets_it(small_set):
    scenario_set = load_scenario_set(small_set)
    nominal = scenario_set.nominal
    constraints = MarginConstraints(30.0, 0.01)
    for scenario in nominal:
        phase, delay = min_margins(loop_margins(scenario, FEASIBLE))
        assert phase >= 30.0 and delay >= 0.01
    phase, _ = min_margins(loop_margins(nominal[0], GENTLE))
    assert 0 < phase < 30.0
    assert margin_deficit(nominal, FEASIBLE, constraints) == 0.0
    stable_short = margin_deficit(nominal, GENTLE, constraints)
    unstable = margin_deficit(nominal, PAPER_ABC, constraints)
    assert 0.0 < stable_short < 2.0 < unstable
    problems = [TrackingProblem(s) for s in scenario_set.training]
    robust = RobustProblem(problems, scenario_set.training_labels, 'mean',
                           constraints=constraints, nominal=nominal)
    diverging_but_feasible = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]  # no control: drifts off the path
    costs = robust.evaluate(np.array([FEASIBLE, GENTLE, PAPER_ABC]))
    assert costs[0] < DIVERGED_COST <= CONSTRAINED_COST < costs[1] < costs[2]
    free = RobustProblem(problems, scenario_set.training_labels, 'mean')
    assert free.evaluate(np.array([GENTLE]))[0] < DIVERGED_COST  # only the constraint
    assert robust.deficits(np.array([diverging_but_feasible]))[0] > 0  # z = 1 poles: unstable


def test_tuner_on_a_set_writes_the_held_out_check_that_evaluate_gives(small_set, tmp_path):
    out = tmp_path / 'run'
    result = run('tuner', '--algo', 'abc', '--iterations', '3', '--population', '8',
                 '--scenarios', str(small_set), '--min-phase-margin', '20', '--output',
                 str(out))
    assert result.returncode == 0, result.stderr
    summary = json.loads((out / 'summary.json').read_text())
    gains = summary['best_gains']
    assert all(0.0 <= g <= 10.0 for g in gains)  # the set's bounds
    assert summary['settings']['upper'] == 10.0
    assert summary['aggregate'] == 'mean' and summary['scenario_set']['name'] == 'small'
    assert summary['constraints'] == {'min_phase_margin': 20.0, 'min_delay_margin': 0.0}
    scenario_set = load_scenario_set(small_set)
    assert [t['label'] for t in summary['training']] == scenario_set.training_labels
    for entry, scenario in zip(summary['training'], scenario_set.training):
        assert entry['record'] == EpisodeRunner(scenario).run([gains]).record(0)
    holdout = summary['holdout']
    assert holdout['scenarios'] == len(scenario_set.holdout) == 6
    assert 'held-out check: holdout: 6 scenarios' in result.stdout
    assert set(summary['margins']) == {'circle', 'sine'}
    assert gains_from_parameter_file(out / 'gains.yaml') == gains
    checked = run('evaluate', '--gains-file', str(out / 'gains.yaml'), '--scenarios',
                  str(small_set), '--holdout', '--json')
    assert checked.returncode == 0, checked.stderr
    again = json.loads(checked.stdout)
    assert again['results'] == holdout['results']
    assert again['summary'] == {k: v for k, v in holdout.items()
                                if k not in ('results', 'backend')}
    table = run('evaluate', '--gains-file', str(out / 'gains.yaml'), '--scenarios',
                str(small_set))
    assert table.returncode == 0 and 'aggregate mean:' in table.stdout
    assert len([line for line in table.stdout.splitlines() if ' circle x0=' in line]) == 2


def test_same_seed_same_set_same_gains_on_both_backends(tmp_path):
    two = tmp_path / 'two.yaml'
    # gains in [0, 1.5]: stable on both paths (kd2 b_theta h < 2), so real MSEs are compared
    two.write_text(yaml.safe_dump({'base': {'preset': 'default'}, 'bounds': {'upper': 1.5},
                                   'scenarios': [{'trajectory.shape': 'circle'},
                                                 {'trajectory.shape': 'sine',
                                                  'robot.m': 2.2, 'robot.mc': 2.0}]}))
    args = ['tuner', '--algo', 'abc', '--iterations', '2', '--population', '6', '--seed', '1',
            '--scenarios', str(two), '--quiet']
    graph = run(*args, '--backend', 'graph', '--graph', 'inprocess', '--output',
                str(tmp_path / 'graph'))
    model = run(*args, '--output', str(tmp_path / 'model'))
    assert graph.returncode == 0, graph.stderr
    assert model.returncode == 0, model.stderr
    on_graph = json.loads((tmp_path / 'graph' / 'summary.json').read_text())
    on_model = json.loads((tmp_path / 'model' / 'summary.json').read_text())
    assert on_graph['best_gains'] == on_model['best_gains']
    assert on_graph['evaluations'] == on_model['evaluations']
    for a, b in zip(on_graph['training'], on_model['training']):
        assert_same_metrics(a['record'], b['record'])
    assert on_model['best_cost'] < DIVERGED_COST


@pytest.mark.parametrize('text, message', [
    ('sample: {size: 2, ranges: {robot.wheels: {scale: [0.9, 1.1]}}}', 'robot.wheels'),
    ('name: empty\n', 'empty scenario set'),
    ('sample: {size: 2, ranges: {robot.m: {range: [2.2, 1.8]}}}', 'robot.m'),
    ('sample: {size: 2, ranges: {robot.mc: {scale: [-0.5, 1.0]}}}', 'robot.mc'),
])
def test_bad_sets_are_one_line_and_exit_2(tmp_path, text, message):
    path = tmp_path / 'bad.yaml'
    path.write_text(text)
    for command in (('tuner', '--algo', 'abc', '--iterations', '1'),
                    ('evaluate', '--gains', '1', '0', '0', '1', '0', '0')):
        result = run_cli(*command, '--scenarios', str(path), '--output', str(tmp_path / 'o')) \
            if command[0] == 'tuner' else run_cli(*command, '--scenarios', str(path))
        assert result.returncode == 2, result.stderr
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1 and message in lines[0] and 'Traceback' not in result.stderr


@pytest.mark.parametrize('args, message', [
    (['--aggregate', 'median'], 'median'),
    (['--aggregate', 'cvar:0'], 'cvar'),
    (['--aggregate', 'cvar:1.5'], 'cvar'),
    (['--min-phase-margin', '-5'], '--min-phase-margin must be a number >= 0'),
    (['--min-delay-margin', 'nan'], '--min-delay-margin must be a number >= 0'),
    (['--trajectory', 'sine'], '--trajectory and --scenarios do not mix'),
])
def test_bad_robust_options_are_one_line_and_exit_2(small_set, tmp_path, args, message):
    result = run_cli('tuner', '--algo', 'abc', '--scenarios', str(small_set), '--output',
                     str(tmp_path / 'o'), *args)
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], result.stderr
    assert not (tmp_path / 'o' / 'summary.json').exists()


def test_evaluate_prints_the_margins(tmp_path):
    result = run('evaluate', '--gains', *map(str, FEASIBLE), '--preset', 'realistic', '--json')
    assert result.returncode == 0, result.stderr
    record = json.loads(result.stdout)
    scenario = load_scenario('realistic')
    expected = loop_margins(scenario, FEASIBLE)
    assert record['margins']['azimuth']['phase_margin_deg'] == pytest.approx(
        expected['azimuth']['phase_margin_deg'], rel=1e-12)
    del record['margins']
    assert record == EpisodeRunner(scenario).run([FEASIBLE]).record(0)
    table = run('evaluate', '--gains', *map(str, FEASIBLE), '--preset', 'realistic')
    assert 'margins (linearised sampled loops)' in table.stdout
