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
The library optimizers and the budget: exact evaluations, seeds, bounds, warm starts, errors.

CMA-ES, DE, PSO, Nelder-Mead and random search, and GA and ABC with ``evaluations`` set:
every one scores exactly its budget, is deterministic per seed, stays in the bounds, scores
a warm start first and, at ABC's budget of 4,120 episodes, finds a stable gain set on the
default tracking problem (seed 0).
"""

from dataclasses import replace
import json
import math
import os
from pathlib import Path
import subprocess
import sys

from diffdrive_pid.core.errors import UsageError
from diffdrive_pid.core.metrics import DIVERGED_COST
from diffdrive_pid.core.scenario import load_scenario
from diffdrive_pid.tuning.optimizers import (ABCSettings, ALGORITHMS, CMAES, CMAESSettings, DE,
                                             DESettings, GASettings, NelderMead,
                                             NelderMeadSettings, PSO, PSOSettings, RandomSearch,
                                             RandomSearchSettings, TABLE4_EVALUATIONS)
from diffdrive_pid.tuning.optimizers.base import settings_from_dict
from diffdrive_pid.tuning.problem import TrackingProblem
from diffdrive_pid.tuning.runs import algorithm_settings
from in_process import run_cli
import numpy as np
from optimizer_helpers import RecordingProblem
import pytest

LIBRARY = ('cmaes', 'de', 'pso', 'neldermead', 'random')
EVERY = ('ga', 'abc', 'abc-batched') + LIBRARY
PAPER_GAINS = (158.51, 30.15, 3.4, 51.19, 196.89, 0.65)
FIRST_BATCH = {'ga': 30, 'abc': 20, 'abc-batched': 20, 'cmaes': 12, 'de': 20, 'pso': 20,
               'neldermead': 1, 'random': 20}


class Sphere:
    """A cheap smooth problem: the squared distance to ``centre`` in [0, 200]^6."""

    lower = np.zeros(6)
    upper = np.full(6, 200.0)
    centre = np.array([37.0, 120.0, 5.0, 80.0, 150.0, 1.0])

    def evaluate(self, candidates):
        """Return the squared distance of each row to the centre."""
        return np.sum((np.atleast_2d(candidates) - self.centre) ** 2, axis=1)


def make(name: str, seed: int = 0, **changes):
    """Return the optimizer ``name`` (``abc-batched``: ABC's batched variant) with changes."""
    if name == 'abc-batched':
        name, changes = 'abc', dict(changes, variant='batched')
    optimizer_class, settings_class = ALGORITHMS[name]
    return optimizer_class(replace(settings_class(), **changes), seed=seed)


@pytest.fixture(scope='module')
def circle_problem():
    return TrackingProblem(load_scenario())


def test_registry_and_settings_files():
    assert set(ALGORITHMS) == {'ga', 'abc', 'cmaes', 'de', 'pso', 'neldermead', 'random'}
    assert ALGORITHMS['cmaes'] == (CMAES, CMAESSettings)
    assert ALGORITHMS['de'] == (DE, DESettings) and ALGORITHMS['pso'] == (PSO, PSOSettings)
    assert ALGORITHMS['neldermead'] == (NelderMead, NelderMeadSettings)
    assert ALGORITHMS['random'] == (RandomSearch, RandomSearchSettings)
    for name, (optimizer_class, settings_class) in ALGORITHMS.items():
        settings = algorithm_settings(name)  # config/<name>.yaml
        assert settings == settings_class(), name  # the file holds the dataclass defaults
        assert settings.evaluations == 0 and settings.warm_start == ()
        budget = optimizer_class(settings).budget
        assert budget == (0 if name in ('ga', 'abc') else TABLE4_EVALUATIONS), name


@pytest.mark.parametrize('name', EVERY)
@pytest.mark.parametrize('budget', [257, 'first'])
def test_the_budget_is_used_exactly(name, budget, circle_problem):
    budget = FIRST_BATCH[name] if budget == 'first' else budget
    problem = RecordingProblem(circle_problem)
    result = make(name, seed=1, evaluations=budget).minimize(problem)
    assert result.status == 'completed', result.message
    assert result.evaluations == problem.evaluations == budget
    assert problem.all_candidates().shape == (budget, 6)
    history = result.history
    assert [record.iteration for record in history] == list(range(len(history)))
    steps = np.diff([0] + [record.evaluations for record in history])
    assert np.all(steps > 0) and history[-1].evaluations == budget
    best = [record.best_cost for record in history]
    assert all(b <= a for a, b in zip(best, best[1:]))
    costs = problem.all_costs()
    assert result.best_cost == costs.min() == best[-1]
    assert np.array_equal(result.best_x, problem.all_candidates()[np.argmin(costs)])


@pytest.mark.parametrize('name', LIBRARY)
def test_the_default_budget_is_abcs(name):
    problem = RecordingProblem(Sphere())
    result = make(name).minimize(problem)
    assert result.evaluations == problem.evaluations == TABLE4_EVALUATIONS == 4120


def test_ga_and_abc_keep_their_iteration_budgets_without_evaluations(circle_problem):
    ga = make('ga', generations=3).minimize(circle_problem)
    abc = make('abc', cycles=3).minimize(circle_problem)
    assert len(ga.history) == len(abc.history) == 4
    assert 30 + 3 * 15 <= ga.evaluations <= 30 + 3 * 29
    assert 20 + 3 * 40 <= abc.evaluations <= 20 + 3 * 41
    # with a budget the iteration count no longer ends the run
    longer = make('abc', cycles=3, evaluations=500).minimize(circle_problem)
    assert longer.evaluations == 500 and len(longer.history) > 4


@pytest.mark.parametrize('name', EVERY)
def test_same_seed_same_result_different_seed_different_result(name):
    # Nelder-Mead's seed only draws its restarts: give it the budget to converge once
    budget = 1500 if name == 'neldermead' else 300
    runs = [make(name, seed=seed, evaluations=budget).minimize(RecordingProblem(Sphere()))
            for seed in (3, 3, 4)]
    first, again, other = runs
    assert np.array_equal(first.best_x, again.best_x)
    assert first.best_cost == again.best_cost and first.history == again.history
    assert not np.array_equal(first.best_x, other.best_x)
    assert first.history != other.history


@pytest.mark.parametrize('name', EVERY)
def test_numpys_global_generator_is_left_alone(name):
    np.random.seed(12345)
    state = np.random.get_state()[1].copy()
    first = make(name, seed=2, evaluations=200).minimize(Sphere())
    assert np.array_equal(np.random.get_state()[1], state)
    np.random.seed(999)  # a global draw in between changes nothing
    again = make(name, seed=2, evaluations=200).minimize(Sphere())
    assert np.array_equal(first.best_x, again.best_x)


@pytest.mark.parametrize('name', EVERY)
def test_bounds_are_respected(name):
    problem = RecordingProblem(TrackingProblem(load_scenario(), lower=10.0, upper=60.0))
    result = make(name, seed=0, evaluations=400).minimize(problem)
    candidates = problem.all_candidates()
    assert candidates.min() >= 10.0 and candidates.max() <= 60.0
    assert np.all((result.best_x >= 10.0) & (result.best_x <= 60.0))


@pytest.mark.parametrize('name', EVERY)
def test_the_warm_start_is_scored_first_and_used(name, circle_problem):
    problem = RecordingProblem(circle_problem)
    result = make(name, seed=0, evaluations=200, warm_start=PAPER_GAINS).minimize(problem)
    first = problem.all_candidates()[0]
    assert np.array_equal(first, np.array(PAPER_GAINS))
    warm_cost = problem.all_costs()[0]
    assert warm_cost < 1e-6  # the paper's gains are stable on the circle
    assert result.best_cost <= warm_cost
    assert result.history[0].best_cost <= warm_cost  # known from the first iteration on
    # without the warm start, the same seed does not score it
    cold = RecordingProblem(circle_problem)
    make(name, seed=0, evaluations=200).minimize(cold)
    assert not np.any(np.all(cold.all_candidates() == np.array(PAPER_GAINS), axis=1))


def test_cmaes_starts_at_the_warm_start_and_nelder_mead_at_the_centre():
    sphere = Sphere()
    problem = RecordingProblem(sphere)
    CMAES(CMAESSettings(evaluations=13, warm_start=tuple(sphere.centre + 1.0),
                        sigma=0.001)).minimize(problem)
    generation = problem.candidates[1]  # after the warm start alone
    assert np.abs(generation - (sphere.centre + 1.0)).max() < 2.0  # sampled about the mean
    problem = RecordingProblem(sphere)
    NelderMead(NelderMeadSettings(evaluations=7)).minimize(problem)
    candidates = problem.all_candidates()
    assert np.array_equal(candidates[0], np.full(6, 100.0))
    assert np.allclose(np.abs(candidates[1:] - 100.0).sum(axis=1), 10.0)  # 5 % of the range


@pytest.mark.parametrize('name', LIBRARY)
def test_history_callback_and_problem_stops(name):
    seen = []

    def callback(record, best_x):
        seen.append(record)
        return record.iteration == 3

    problem = RecordingProblem(Sphere())
    result = make(name, seed=1).minimize(problem, callback)
    assert result.status == 'stopped'
    assert [record.iteration for record in seen] == [0, 1, 2, 3]
    assert result.evaluations == problem.evaluations == seen[-1].evaluations
    assert result.best_cost == problem.all_costs().min()
    problem = RecordingProblem(Sphere(), stop_after=50)
    result = make(name, seed=1).minimize(problem)
    assert result.status == 'stopped' and result.message == 'evaluation budget reached'
    assert result.evaluations == problem.evaluations >= 50


@pytest.mark.parametrize('name', LIBRARY)
def test_target_cost_stops(name):
    result = make(name, seed=0, target_cost=1.0e4).minimize(Sphere())
    assert result.status == 'target' and result.best_cost <= 1.0e4
    assert result.evaluations < TABLE4_EVALUATIONS


@pytest.mark.parametrize('name', ('ga', 'abc') + LIBRARY)
def test_abcs_budget_finds_a_stable_gain_set_on_the_tracking_problem(name, circle_problem):
    problem = RecordingProblem(circle_problem)
    result = make(name, seed=0, evaluations=4120).minimize(problem)
    assert result.evaluations == problem.evaluations == 4120
    assert result.best_cost < 1e-5 < DIVERGED_COST
    assert not circle_problem.metrics(result.best_x)['diverged']


@pytest.mark.parametrize('cls, changes, text', [
    (GASettings, {'evaluations': 29}, r'evaluations \(29\) must be at least one population \(30'),
    (ABCSettings, {'evaluations': 19}, r'at least one population \(20\)'),
    (ABCSettings, {'colony_size': 10, 'evaluations': 4}, r'at least one population \(5\)'),
    (CMAESSettings, {'evaluations': 3}, r'at least one population \(12\)'),
    (DESettings, {'evaluations': 3}, r'at least one population \(20\)'),
    (PSOSettings, {'popsize': 8, 'evaluations': 7}, r'at least one population \(8\)'),
    (RandomSearchSettings, {'evaluations': -1}, 'evaluations must be >= 0'),
    (NelderMeadSettings, {'evaluations': -5}, 'evaluations must be >= 0'),
    (CMAESSettings, {'warm_start': (1.0, 2.0, 3.0, 4.0, 5.0, 201.0)}, 'outside the bounds'),
    (GASettings, {'warm_start': (-1.0,) * 6}, 'outside the bounds'),
    (DESettings, {'warm_start': (math.nan,) * 6}, 'finite numbers'),
    (CMAESSettings, {'sigma': 0.0}, 'sigma must be in'),
    (CMAESSettings, {'popsize': 1}, 'popsize must be at least 2'),
    (DESettings, {'selection': 'worst'}, 'selection must be one of'),
    (DESettings, {'crossover_rate': 1.5}, 'crossover_rate must be in'),
    (PSOSettings, {'max_velocity_rate': 0.0}, 'max_velocity_rate'),
    (RandomSearchSettings, {'batch_size': 0}, 'batch_size must be at least 1'),
    (NelderMeadSettings, {'x_tol': 0.0}, 'x_tol must be in'),
    (GASettings, {'population': 2, 'mutation_rate': 0.0, 'evaluations': 10},
     'no generation evaluates anything'),
])
def test_bad_settings_are_one_line_usage_errors(cls, changes, text):
    with pytest.raises(UsageError, match=text) as error:
        cls(**changes).check()
    assert '\n' not in str(error.value)


@pytest.mark.parametrize('data, text', [
    ({'warm_start': 'fast'}, 'warm_start must be a list of numbers'),
    ({'warm_start': [1, 2, 'x', 4, 5, 6]}, 'warm_start must be a list of finite numbers'),
    ({'evaluations': 2.5}, 'evaluations must be a whole number'),
])
def test_bad_settings_files_are_usage_errors(data, text):
    with pytest.raises(UsageError, match=text):
        settings_from_dict(CMAESSettings, data, 'cmaes.yaml')
    assert settings_from_dict(CMAESSettings, {'warm_start': [1, 2, 3, 4, 5, 6]}, 'x') \
        .warm_start == (1.0, 2.0, 3.0, 4.0, 5.0, 6.0)


def test_a_warm_start_that_does_not_fit_the_problem_is_a_usage_error():
    with pytest.raises(UsageError, match='warm_start has 6 values, the problem has 3'):
        class Small(Sphere):
            lower, upper = np.zeros(3), np.ones(3)
        RandomSearch(RandomSearchSettings(warm_start=(0.5,) * 6)).minimize(Small())
    narrow = TrackingProblem(load_scenario(), lower=10.0, upper=60.0)
    with pytest.raises(UsageError, match=r'outside the bounds \[10, 60\]'):
        DE(DESettings(warm_start=PAPER_GAINS)).minimize(narrow)


@pytest.mark.parametrize('arguments, text', [
    (('nope',), 'unknown algorithm'),
    (('cmaes', None, 5), '--iterations is for ga and abc'),
    (('neldermead', None, None, 8), '--population does not apply to neldermead'),
    (('de', None, None, None, 3), r'evaluations \(3\) must be at least one population \(20\)'),
    (('ga', None, 50, None, 100), '--iterations and --evaluations do not mix'),
    (('pso', None, None, None, None, (1, 2, 3, 4, 5, 500)), 'outside the bounds'),
])
def test_algorithm_settings_rejects_bad_flags(arguments, text):
    with pytest.raises(UsageError, match=text):
        algorithm_settings(*arguments)


def test_algorithm_settings_applies_the_flags():
    settings = algorithm_settings('de', None, None, 10, 50, PAPER_GAINS)
    assert (settings.popsize, settings.evaluations, settings.warm_start) == \
        (10, 50, PAPER_GAINS)
    assert algorithm_settings('random', population=7).batch_size == 7
    assert algorithm_settings('abc', iterations=4, evaluations=0).cycles == 4


def tuner(*args, timeout=120):
    """Run ``python -m diffdrive_pid tuner`` to completion."""
    return subprocess.run([sys.executable, '-m', 'diffdrive_pid', 'tuner', *args],
                          capture_output=True, text=True, timeout=timeout, env=os.environ.copy())


@pytest.mark.parametrize('args, message', [
    (['--algo', 'simplex'], 'unknown algorithm'),
    (['--algo', 'pso', '--evaluations', '3'], 'must be at least one population (20)'),
    (['--algo', 'abc', '--evaluations', '3'], 'must be at least one population (20)'),
    (['--algo', 'cmaes', '--warm-start', '300', '1', '1', '1', '1', '1'],
     'is outside the bounds [0, 200]'),
    (['--algo', 'de', '--evaluations', '-2'], '--evaluations must be >= 0'),
    (['--algo', 'random', '--iterations', '5'], '--iterations is for ga and abc'),
    (['--algo', 'ga', '--warm-start', '1', '2'], 'expected 6 arguments'),
    (['--algo', 'abc', '--ros-args', '-p', 'warm_start:=[1.0,2.0]'], 'needs six finite gains'),
])
def test_tuner_bad_input_is_one_line_and_exit_2(args, message, tmp_path):
    result = run_cli('tuner', '--output', str(tmp_path / 'run'), *args)
    assert result.returncode == 2, (result.stdout, result.stderr)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], result.stderr
    assert 'Traceback' not in result.stderr


def test_tuner_runs_a_library_algorithm_with_budget_and_warm_start(tmp_path):
    out = tmp_path / 'run'
    result = tuner('--algo', 'pso', '--evaluations', '45', '--seed', '3', '--output', str(out),
                   '--warm-start', *map(str, PAPER_GAINS))
    assert result.returncode == 0, result.stderr
    summary = json.loads(Path(out / 'summary.json').read_text())
    assert summary['algorithm'] == 'pso' and summary['status'] == 'completed'
    assert summary['evaluations'] == 45 == summary['history'][-1]['evaluations']
    assert summary['settings']['evaluations'] == 45
    assert summary['settings']['warm_start'] == list(PAPER_GAINS)
    assert summary['best_cost'] < 1e-6  # no worse than the warm start
    assert 'tuning circle with pso (model backend), seed 3, 45 evaluations' in result.stdout
    assert 'evaluations     45/45' in result.stdout
    # the budget is a node parameter too
    again = tuner('--algo', 'ga', '--output', str(tmp_path / 'ga'), '--ros-args', '-p',
                  'evaluations:=77')
    assert again.returncode == 0, again.stderr
    assert json.loads((tmp_path / 'ga' / 'summary.json').read_text())['evaluations'] == 77
