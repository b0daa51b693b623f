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

"""GA and ABC: determinism, evaluation counting, history, stopping, bounds, paper budgets."""

import math

from diffdrive_pid.core.errors import UsageError
from diffdrive_pid.core.gains import GAIN_BOUNDS
from diffdrive_pid.core.scenario import load_scenario
from diffdrive_pid.tuning.optimizers import (ABC, ABCSettings, ALGORITHMS, GA, GASettings,
                                             StopOptimization)
from diffdrive_pid.tuning.optimizers.base import settings_from_dict
from diffdrive_pid.tuning.problem import TrackingProblem
import numpy as np
from optimizer_helpers import RecordingProblem
import pytest

SHORT = {'ga': GASettings(generations=8), 'abc': ABCSettings(cycles=5)}
OPTIMIZERS = {'ga': GA, 'abc': ABC}


@pytest.fixture(scope='module')
def circle_problem():
    return TrackingProblem(load_scenario())


@pytest.fixture(scope='module')
def problems(circle_problem):
    return {'circle': circle_problem, 'sine': TrackingProblem(load_scenario(shape='sine'))}


def run(name, problem, seed=0, settings=None, callback=None):
    """Run one optimizer by name."""
    optimizer = OPTIMIZERS[name](settings if settings is not None else SHORT[name], seed=seed)
    return optimizer.minimize(problem, callback)


def test_registry():
    assert ALGORITHMS['ga'] == (GA, GASettings) and ALGORITHMS['abc'] == (ABC, ABCSettings)
    assert set(ALGORITHMS) == {'ga', 'abc', 'cmaes', 'de', 'pso', 'neldermead', 'random'}


def test_every_default_bound_is_the_papers_search_space(circle_problem):
    from diffdrive_pid.tuning.runs import algorithm_settings
    assert GAIN_BOUNDS == (0.0, 200.0)  # the paper's [0, 200] for every gain
    for name, (_, settings_class) in ALGORITHMS.items():
        defaults, from_file = settings_class(), algorithm_settings(name)
        assert (defaults.lower, defaults.upper) == GAIN_BOUNDS, name
        assert (from_file.lower, from_file.upper) == GAIN_BOUNDS, f'config/{name}.yaml'
    assert (circle_problem.lower.tolist(), circle_problem.upper.tolist()) == \
        ([GAIN_BOUNDS[0]] * 6, [GAIN_BOUNDS[1]] * 6)


def test_problem_costs_are_episode_costs(circle_problem):
    gains = np.array([[158.51, 30.15, 3.4, 51.19, 196.89, 0.65],
                      [99.4610, 0.1287, 4.5571, 191.7988, 1.3629, 8.9214]])
    costs = circle_problem.evaluate(gains)
    assert np.array_equal(costs, circle_problem.runner.run(gains).cost)
    assert costs[0] < 1e-6 and costs[1] > 1e6
    assert np.array_equal(circle_problem.lower, np.zeros(6))
    assert np.array_equal(circle_problem.upper, np.full(6, 200.0))


@pytest.mark.parametrize('name', ['ga', 'abc'])
def test_same_seed_same_gains_different_seed_different_gains(name, circle_problem):
    first = run(name, circle_problem, seed=3)
    again = run(name, circle_problem, seed=3)
    other = run(name, circle_problem, seed=4)
    assert np.array_equal(first.best_x, again.best_x)
    assert first.best_cost == again.best_cost and first.evaluations == again.evaluations
    assert first.history == again.history
    assert not np.array_equal(first.best_x, other.best_x)
    assert first.best_cost != other.best_cost


@pytest.mark.parametrize('name', ['ga', 'abc'])
def test_evaluations_history_and_best(name, circle_problem):
    problem = RecordingProblem(circle_problem)
    result = run(name, problem, seed=1)
    iterations = SHORT[name].generations if name == 'ga' else SHORT[name].cycles
    assert result.status == 'completed'
    assert result.evaluations == problem.evaluations
    assert [record.iteration for record in result.history] == list(range(iterations + 1))
    evaluations = [record.evaluations for record in result.history]
    assert all(b > a for a, b in zip(evaluations, evaluations[1:]))
    assert evaluations[-1] == result.evaluations
    best = [record.best_cost for record in result.history]
    assert all(b <= a for a, b in zip(best, best[1:]))
    costs = problem.all_costs()
    assert result.best_cost == costs.min() == best[-1]
    index = int(np.argmin(costs))
    assert np.array_equal(result.best_x, problem.all_candidates()[index])
    # the best point re-scores to its cost (the result is not a stale copy)
    assert circle_problem.evaluate(result.best_x[None, :])[0] == result.best_cost


@pytest.mark.parametrize('name', ['ga', 'abc'])
def test_callback_returning_true_stops_with_the_best_so_far(name, circle_problem):
    problem = RecordingProblem(circle_problem)
    seen = []

    def callback(record, best_x):
        seen.append((record, best_x.copy()))
        return record.iteration == 3

    result = run(name, problem, seed=2, callback=callback)
    assert result.status == 'stopped'
    assert [record.iteration for record, _ in seen] == [0, 1, 2, 3]
    assert len(result.history) == 4
    assert result.evaluations == problem.evaluations == result.history[-1].evaluations
    assert result.best_cost == problem.all_costs().min()
    assert np.array_equal(result.best_x, seen[-1][1])
    assert np.isfinite(result.best_x).all()


@pytest.mark.parametrize('name', ['ga', 'abc'])
def test_stop_optimization_from_the_problem_returns_the_best_so_far(name, circle_problem):
    problem = RecordingProblem(circle_problem, stop_after=57)
    result = run(name, problem, seed=5)
    assert result.status == 'stopped'
    assert result.message == 'evaluation budget reached'
    assert result.evaluations == problem.evaluations >= 57
    assert result.best_cost == problem.all_costs().min()
    assert np.array_equal(result.best_x, problem.all_candidates()[np.argmin(problem.all_costs())])


@pytest.mark.parametrize('name', ['ga', 'abc'])
def test_keyboard_interrupt_returns_the_best_so_far(name, circle_problem):
    problem = RecordingProblem(circle_problem, stop_after=45, error=KeyboardInterrupt)
    result = run(name, problem, seed=6)
    assert result.status == 'interrupted'
    assert result.evaluations == problem.evaluations
    assert result.best_cost == problem.all_costs().min()


def test_ga_target_cost_stops(circle_problem):
    target = 1e-5
    problem = RecordingProblem(circle_problem)
    result = run('ga', problem, seed=1, settings=GASettings(target_cost=target))
    assert result.status == 'target'
    assert result.best_cost <= target
    assert 1 < len(result.history) < GASettings().generations + 1
    assert all(record.best_cost > target for record in result.history[:-1])
    assert result.evaluations == problem.evaluations


def test_abc_target_cost_stops(circle_problem):
    result = run('abc', circle_problem, seed=1, settings=ABCSettings(target_cost=1e-5))
    assert result.status == 'target' and result.best_cost <= 1e-5
    assert len(result.history) < ABCSettings().cycles + 1


def test_abc_evaluation_count_per_cycle(circle_problem):
    problem = RecordingProblem(circle_problem)
    result = run('abc', problem, seed=0)
    sources = ABCSettings().food_sources
    assert result.history[0].evaluations == sources
    steps = np.diff([record.evaluations for record in result.history])
    assert set(steps) <= {2 * sources, 2 * sources + 1}  # employed + onlookers (+ 1 scout)
    # sequential: one candidate per call, except the initial food sources
    assert problem.calls == result.evaluations - sources + 1


def test_abc_batched_variant_runs(circle_problem):
    problem = RecordingProblem(circle_problem)
    result = run('abc', problem, seed=0, settings=ABCSettings(variant='batched'))
    assert result.status == 'completed' and result.best_cost < 1e-6
    assert result.evaluations == problem.evaluations
    sizes = [len(c) for c in problem.costs]
    assert sizes[:3] == [20, 20, 20]  # initial sources, employed batch, onlooker batch
    scouts = result.evaluations - 20 - 100 * 40
    assert problem.calls == 1 + 2 * 100 + scouts  # whole phases per call, scouts alone
    sequential = RecordingProblem(circle_problem)
    run('abc', sequential, seed=0, settings=ABCSettings())
    assert not np.array_equal(result.best_x, sequential.all_candidates()[
        np.argmin(sequential.all_costs())])


@pytest.mark.parametrize('shape', ['circle', 'sine'])
def test_abc_on_the_realistic_preset_keeps_every_torque_within_tau_max(shape):
    scenario = load_scenario('realistic', shape=shape)
    problem = TrackingProblem(scenario)
    result = OPTIMIZERS['abc'](seed=0).minimize(problem)
    batch = problem.runner.run([result.best_x], traces=True)
    assert not batch.metrics['diverged'][0]
    for key in ('tau_right', 'tau_left'):
        assert np.abs(batch.traces[key][0]).max() <= scenario.robot.tau_max == 0.25
    assert batch.record(0)['peak_torque'] <= 0.25


@pytest.mark.parametrize('name', ['ga', 'abc'])
def test_bounds_are_respected(name):
    problem = RecordingProblem(TrackingProblem(load_scenario(), lower=10.0, upper=60.0))
    result = run(name, problem, seed=0)
    candidates = problem.all_candidates()
    assert candidates.min() >= 10.0 and candidates.max() <= 60.0
    assert np.all((result.best_x >= 10.0) & (result.best_x <= 60.0))
    assert candidates.shape == (result.evaluations, 6)


@pytest.mark.parametrize('name', ['ga', 'abc'])
@pytest.mark.parametrize('shape', ['circle', 'sine'])
def test_paper_budgets_find_good_gains(name, shape, problems):
    """
    Table 2 / Table 4 defaults, seed 0: a small MSE and smooth torques on both paths.

    ABC reaches eq 12's MSE below 1e-6 with the along-track distance error; the GA, with its
    smaller budget, below 5e-6 (measured: 1.6e-6 on the circle). Neither chatters: the torque
    total variation of the best gains stays below 5 N m (the signed e_d drove it to ~100).
    """
    problem = RecordingProblem(problems[shape])
    result = OPTIMIZERS[name](seed=0).minimize(problem)
    assert result.status == 'completed'
    assert result.best_cost < (1e-6 if name == 'abc' else 5e-6)
    record = problems[shape].metrics(result.best_x)
    assert record['torque_total_variation'] < 5.0 and record['mse'] == result.best_cost
    assert result.evaluations == problem.evaluations
    if name == 'abc':
        assert 4020 <= result.evaluations <= 4120
        assert len(result.history) == 101
    else:
        assert 30 + 100 * 15 <= result.evaluations <= 30 + 100 * 29
        assert len(result.history) == 101
    record = problems[shape].runner.run(result.best_x).record(0)
    assert record['diverged'] is False and record['mse'] == result.best_cost


def test_stop_optimization_keeps_reason_and_message():
    stop = StopOptimization('target', 'done')
    assert (stop.reason, stop.message, str(stop)) == ('target', 'done', 'done')
    assert str(StopOptimization()) == 'stopped'


@pytest.mark.parametrize('cls, data, text', [
    (GASettings, {'populaton': 10}, 'unknown setting populaton'),
    (GASettings, {'population': 2.5}, 'population must be a whole number'),
    (GASettings, {'mutation_rate': 'high'}, 'mutation_rate must be a finite number'),
    (GASettings, {'mutation_rate': math.inf}, 'mutation_rate must be a finite number'),
    (GASettings, {'keep_fraction': 0.0}, 'keep_fraction'),
    (GASettings, {'lower': 5.0, 'upper': 5.0}, 'upper'),
    (ABCSettings, {'variant': 'parallel'}, 'variant must be one of'),
    (ABCSettings, {'colony_size': 2}, 'colony_size must be at least'),
    (ABCSettings, {'lower': -1.0}, 'lower must be >= 0'),
    (ABCSettings, [1, 2], 'expected a mapping'),
])
def test_bad_settings_are_usage_errors(cls, data, text):
    with pytest.raises(UsageError, match=text):
        settings_from_dict(cls, data, 'config.yaml')


def test_settings_from_dict_accepts_good_values():
    assert settings_from_dict(GASettings, {'population': 10, 'mutation_rate': 0}, 'x') == \
        GASettings(population=10, mutation_rate=0.0)
    assert settings_from_dict(ABCSettings, None, 'x') == ABCSettings()
