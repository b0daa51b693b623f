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

"""``k_lat`` as a seventh searched gain and the outcome as a result: problems, sets, CLI."""

import json
import os
import subprocess
import sys

from diffdrive_pid.__main__ import main as dispatch
from diffdrive_pid.cli.tuner_output import report_checks
from diffdrive_pid.core.control import ALL_GAIN_NAMES, GAIN_NAMES
from diffdrive_pid.core.episode import EpisodeRunner
from diffdrive_pid.core.errors import UsageError
from diffdrive_pid.core.gains import gains_from_parameter_file, LATERAL_GAIN_BOUNDS
from diffdrive_pid.core.holdout import failed_text, holdout_line, holdout_summary
from diffdrive_pid.core.scenario import load_scenario, merge, scenario_from_dict
from diffdrive_pid.core.scenario_set import load_scenario_set
from diffdrive_pid.tuning.optimizers import ALGORITHMS
from diffdrive_pid.tuning.problem import TrackingProblem
from diffdrive_pid.tuning.robust import RobustProblem
from diffdrive_pid.tuning.search import (fit_warm_start, lateral_search, problem_bounds,
                                         SearchSpace)
from in_process import run_cli
import numpy as np
from optimizer_helpers import RecordingProblem
import pytest
import yaml

STABLE = [158.51, 30.15, 3.4, 51.19, 196.89, 0.65]  # stable on the default circle
LOWER7 = np.zeros(7)
UPPER7 = np.array([1.0] * 6 + [20.0])  # k_lat's box is far wider than the PID gains'
TWO_PATHS = {'base': {'preset': 'default'},
             'scenarios': [{'trajectory.shape': 'circle', 'initial_offset.y': 0.05},
                           {'trajectory.shape': 'sine'}]}


class Bowl:
    """A cheap quadratic over per-dimension bounds, its minimum at ``target``."""

    def __init__(self, lower, upper, target):
        self.lower, self.upper = np.asarray(lower, float), np.asarray(upper, float)
        self.target = np.asarray(target, float)

    def evaluate(self, candidates):
        return ((np.atleast_2d(candidates) - self.target) ** 2).sum(axis=1)


def run(*args, timeout=300):
    """Run ``python -m diffdrive_pid ARGS`` to completion."""
    return subprocess.run([sys.executable, '-m', 'diffdrive_pid', *args], capture_output=True,
                          text=True, timeout=timeout, env=os.environ.copy())


def in_process(capsys, *args):
    """Run ``python -m diffdrive_pid ARGS`` here; return (status, out, err)."""
    argv = sys.argv[:]
    try:
        status = dispatch(list(args))
    except SystemExit as exit_:
        status = exit_.code
    finally:
        sys.argv = argv
    captured = capsys.readouterr()
    return status, captured.out, captured.err


def offset_circle():
    """Return the default circle from 5 cm beside the path: where k_lat matters."""
    return scenario_from_dict(merge(load_scenario().to_dict(), {'initial_offset': {'y': 0.05}}))


# --- the search space -------------------------------------------------------------------------

def test_the_search_space_gives_per_dimension_bounds():
    space = SearchSpace(0.0, 10.0, (0.0, 20.0))
    lower, upper = space.bounds()
    assert lower.tolist() == [0.0] * 7 and upper.tolist() == [10.0] * 6 + [20.0]
    assert space.n_var == 7 and space.names == ALL_GAIN_NAMES and space.tunes_lateral
    assert SearchSpace(0.0, 10.0).n_var == 6 and SearchSpace().names == GAIN_NAMES
    assert SearchSpace().bounds()[1].tolist() == [200.0] * 6
    assert SearchSpace.of_problem(TrackingProblem(load_scenario(), lower, upper)) == space
    assert problem_bounds(0.0, 5.0)[1].tolist() == [5.0] * 6
    with pytest.raises(ValueError, match='6 or 7 entries'):
        problem_bounds(np.zeros(5), np.ones(5))


@pytest.mark.parametrize('tune, set_bounds, expected', [
    (-1, None, None), (-1, (0.0, 5.0), (0.0, 5.0)), (1, None, LATERAL_GAIN_BOUNDS),
    (1, (0.0, 5.0), (0.0, 5.0)), (0, (0.0, 5.0), None), (0, None, None)])
def test_k_lat_is_searched_as_the_set_says_unless_told(tune, set_bounds, expected):
    assert lateral_search(tune, set_bounds) == (None if expected is None else tuple(expected))


def test_a_warm_start_is_fitted_to_the_space():
    seven = SearchSpace(0.0, 200.0, (0.0, 20.0))
    assert fit_warm_start(STABLE, seven, 3.0) == tuple(STABLE) + (3.0,)
    assert fit_warm_start(STABLE, seven, 25.0)[6] == 20.0  # the scenario's k_lat, clipped
    assert fit_warm_start(STABLE + [4.0], seven, 0.0)[6] == 4.0
    six = SearchSpace(0.0, 200.0)
    assert fit_warm_start(STABLE + [4.0], six, 0.0, drop_lateral=True) == tuple(STABLE)
    with pytest.raises(UsageError, match='k_lat is not searched'):
        fit_warm_start(STABLE + [4.0], six, 0.0)
    with pytest.raises(UsageError, match=r'k_lat = 21 is outside its bounds \[0, 20\]'):
        fit_warm_start(STABLE + [21.0], seven, 0.0)
    with pytest.raises(UsageError, match='expected 6 or 7 gains, got 5'):
        fit_warm_start(STABLE[:5], seven, 0.0)


@pytest.mark.parametrize('name', list(ALGORITHMS))
def test_every_optimizer_searches_seven_dimensions_in_their_own_bounds(name):
    _, settings_class = ALGORITHMS[name]
    target = [0.3] * 6 + [12.0]  # k_lat's best lies beyond the PID gains' upper bound

    def minimize(seed, **changes):
        problem = RecordingProblem(Bowl(LOWER7, UPPER7, target))
        optimizer_class, _ = ALGORITHMS[name]
        result = optimizer_class(settings_class(evaluations=200, **changes),
                                 seed=seed).minimize(problem)
        return result, problem.all_candidates()

    result, candidates = minimize(1)
    assert result.best_x.shape == (7,) and result.evaluations == 200
    assert np.all(candidates >= LOWER7) and np.all(candidates <= UPPER7)
    assert candidates[:, 6].max() > UPPER7[0]  # k_lat drawn in its own box, [0, 20]
    again, repeated = minimize(1)
    assert np.array_equal(again.best_x, result.best_x) and np.array_equal(repeated, candidates)
    warm = (0.5,) * 6 + (15.0,)
    warmed, first = minimize(2, warm_start=warm)
    assert first[0].tolist() == list(warm)  # a start of seven, k_lat beyond the PID box


def test_a_seven_gain_problem_runs_k_lat_on_the_core():
    scenario = offset_circle()
    seven = TrackingProblem(scenario, np.zeros(7), np.array([200.0] * 6 + [20.0]))
    six = TrackingProblem(scenario)
    assert (seven.n_var, six.n_var) == (7, 6)
    costs = seven.evaluate(np.array([STABLE + [0.0], STABLE + [5.0]]))
    assert costs[0] == six.evaluate(np.array([STABLE]))[0]
    assert costs[1] != costs[0]
    assert costs[1] == EpisodeRunner(scenario).run([STABLE + [5.0]]).cost[0]
    problems = [seven, TrackingProblem(load_scenario(shape='sine'), seven.lower, seven.upper)]
    robust = RobustProblem(problems, ['circle', 'sine'], 'mean', seven.lower, seven.upper)
    assert robust.n_var == 7 and robust.upper.tolist() == seven.upper.tolist()
    matrix = np.column_stack([p.evaluate(np.array([STABLE + [5.0]])) for p in problems])
    assert robust.evaluate(np.array([STABLE + [5.0]]))[0] == matrix.mean()


# --- scenario sets ----------------------------------------------------------------------------

def test_a_set_with_bounds_lateral_gain_searches_k_lat(tmp_path):
    path = tmp_path / 'two.yaml'
    path.write_text(yaml.safe_dump(dict(TWO_PATHS, bounds={'upper': 10.0,
                                                           'lateral_gain': [0.5, 5.0]})))
    scenario_set = load_scenario_set(path)
    assert scenario_set.bounds == (0.0, 10.0) and scenario_set.lateral_bounds == (0.5, 5.0)
    problem = RobustProblem.for_set(scenario_set)
    assert problem.n_var == 7
    assert problem.lower.tolist() == [0.0] * 6 + [0.5]
    assert problem.upper.tolist() == [10.0] * 6 + [5.0]
    assert RobustProblem.for_set(scenario_set, tune_lateral=0).n_var == 6
    assert load_scenario_set('two_paths').lateral_bounds is None
    assert RobustProblem.for_set(load_scenario_set('two_paths'), tune_lateral=1).upper[6] == 20


def test_robust_default_searches_k_lat_and_compensates_its_delay():
    scenario_set = load_scenario_set('robust_default')
    assert scenario_set.lateral_bounds == (0.0, 20.0) and scenario_set.bounds == (0.0, 10.0)
    assert scenario_set.preset == 'realistic'
    for scenario in scenario_set.training + scenario_set.holdout + scenario_set.nominal:
        assert scenario.controller.delay_compensation == 'reference_time'
        assert scenario.compensates_delay and scenario.robot.tau_max == 0.25
    assert (len(scenario_set.training), len(scenario_set.holdout)) == (16, 64)
    assert load_scenario('realistic').controller.delay_compensation == 'none'  # the preset


@pytest.mark.parametrize('bounds, message', [
    ({'lateral_gain': [-1.0, 5.0]}, 'bounds.lateral_gain must be a number >= 0, got -1'),
    ({'lateral_gain': [5.0, 1.0]}, 'bounds.lateral_gain: low (5) must be below high (1)'),
    ({'lateral_gain': [0.0, float('nan')]}, 'bounds.lateral_gain must be a number >= 0'),
    ({'lateral_gain': [2.0]}, 'bounds.lateral_gain must be a list [low, high]'),
    ({'lateral_gain': 'wide'}, 'bounds.lateral_gain must be a list [low, high]'),
    ({'lateral': [0, 1]}, "unknown key 'lateral' (known: lower, upper, lateral_gain)"),
])
def test_bad_lateral_bounds_are_usage_errors(tmp_path, bounds, message):
    path = tmp_path / 'bad.yaml'
    path.write_text(yaml.safe_dump(dict(TWO_PATHS, bounds=bounds)))
    with pytest.raises(UsageError) as caught:
        load_scenario_set(path)
    assert message in str(caught.value) and '\n' not in str(caught.value)


# --- held-out summaries -----------------------------------------------------------------------

def test_the_held_out_check_counts_outcomes_and_fails_closed():
    records = [{'diverged': False, 'mse': 0.1, 'outcome': 'tracked', 'cross_track_rms': 0.002,
                'cross_track_max': 0.004}] * 5 + [
        {'diverged': False, 'mse': 0.2, 'outcome': 'lost', 'cross_track_rms': 0.3,
         'cross_track_max': 0.5},
        {'diverged': False, 'mse': 0.3, 'outcome': 'limit_cycle', 'cross_track_rms': 0.01,
         'cross_track_max': 0.02},
        {'diverged': True, 'mse': None, 'outcome': 'diverged', 'cross_track_rms': None}]
    summary = holdout_summary(records)
    assert summary['outcomes'] == {'tracked': 5, 'lost': 1, 'limit_cycle': 1, 'diverged': 1}
    assert summary['outcome_fractions']['tracked'] == 5 / 8
    assert (summary['failed'], summary['failed_fraction'], summary['passed']) == (3, 3 / 8,
                                                                                  False)
    assert summary['cross_track_rms_median'] == pytest.approx(0.002)
    assert summary['cross_track_max_worst'] == 0.5
    assert failed_text(summary) == '3 of 8 not tracked (1 lost, 1 limit_cycle, 1 diverged)'
    line = holdout_line(summary)
    assert '62.5 % tracked, 12.5 % lost, 12.5 % limit_cycle, 12.5 % diverged' in line
    assert 'cross-track RMS median 2 mm' in line
    passed = holdout_summary(records[:5])
    assert passed['passed'] and passed['failed'] == 0
    assert '100 % tracked' in holdout_line(passed) and 'lost' not in holdout_line(passed)
    no_outcome = holdout_summary([{'diverged': False, 'mse': 0.1}])
    assert not no_outcome['passed'] and no_outcome['outcomes']['unknown'] == 1
    assert holdout_summary([])['passed'] is False  # nothing checked is no pass


def test_the_tuner_says_in_one_line_when_a_held_out_episode_is_not_tracked(capsys):
    failing = holdout_summary([{'diverged': False, 'mse': 0.1, 'outcome': 'tracked'},
                               {'diverged': False, 'mse': 0.4, 'outcome': 'lost'}])
    report_checks({'holdout': failing})
    out, err = capsys.readouterr()
    assert out.startswith('held-out check: holdout: 2 scenarios, 50 % tracked, 50 % lost')
    assert err == ('tuner: warning: held-out check failed: 1 of 2 not tracked (1 lost); '
                   'summary.json holdout.passed is false\n')
    report_checks({'holdout': holdout_summary([{'diverged': False, 'mse': 0.1,
                                                'outcome': 'tracked'}])})
    assert capsys.readouterr().err == ''


# --- evaluate ---------------------------------------------------------------------------------

def test_evaluate_takes_seven_gains_and_shows_the_outcome(capsys, tmp_path):
    scenario = offset_circle()
    config = tmp_path / 'offset.yaml'
    config.write_text('initial_offset: {y: 0.05}\n')
    status, out, _ = in_process(capsys, 'evaluate', '--gains', *map(str, STABLE), '2',
                                '--config', str(config), '--json')
    assert status == 0
    record = json.loads(out)
    del record['margins']
    assert record == EpisodeRunner(scenario).run([STABLE + [2.0]]).record(0)
    assert record != EpisodeRunner(scenario).run([STABLE]).record(0)
    assert record['outcome'] in ('tracked', 'lost', 'limit_cycle', 'diverged')
    gains_file = tmp_path / 'gains.yaml'
    gains_file.write_text(yaml.safe_dump({'/**': {'ros__parameters': {
        'velocity': dict(zip(('kp', 'ki', 'kd'), STABLE[:3])),
        'azimuth': dict(zip(('kp', 'ki', 'kd'), STABLE[3:])), 'lateral_gain': 2.0}}}))
    status, out, _ = in_process(capsys, 'evaluate', '--gains-file', str(gains_file),
                                '--config', str(config), '--json')
    assert status == 0 and json.loads(out)['mse'] == record['mse']
    status, out, _ = in_process(capsys, 'evaluate', '--gains', *map(str, STABLE), '2',
                                '--config', str(config))
    assert status == 0 and 'k_lat=2' in out
    rows = {label: next(line for line in out.splitlines() if line.strip().startswith(label))
            for label in ('cross-track RMS', 'cross-track max', 'outcome')}
    assert f'{1e3 * record["cross_track_rms"]:.4g} mm' in rows['cross-track RMS']
    assert f'{1e3 * record["cross_track_max"]:.4g} mm' in rows['cross-track max']
    assert rows['outcome'].split()[-1] == record['outcome']


def test_evaluate_shows_the_scenarios_k_lat_and_switches(capsys, tmp_path):
    config = tmp_path / 'lateral.yaml'
    config.write_text('controller: {lateral_gain: 3, delay_compensation: reference_time}\n'
                      'sensing: {delay_samples: 1}\n')
    status, out, _ = in_process(capsys, 'evaluate', '--gains', *map(str, STABLE), '--config',
                                str(config))
    assert status == 0
    assert 'lateral_gain 3 1/m' in out and 'delay_compensation reference_time' in out
    assert 'k_lat=3' in out
    status, six, _ = in_process(capsys, 'evaluate', '--gains', *map(str, STABLE), '--config',
                                str(config), '--json')
    status, seven, _ = in_process(capsys, 'evaluate', '--gains', *map(str, STABLE), '3',
                                  '--config', str(config), '--json')
    assert json.loads(six) == json.loads(seven)  # six gains: the scenario's k_lat


def test_evaluate_on_a_set_lists_each_outcome(capsys, tmp_path):
    path = tmp_path / 'two.yaml'
    path.write_text(yaml.safe_dump(TWO_PATHS))
    status, out, _ = in_process(capsys, 'evaluate', '--gains', *map(str, STABLE), '--scenarios',
                                str(path), '--json')
    assert status == 0
    data = json.loads(out)
    outcomes = [entry['record']['outcome'] for entry in data['results']]
    assert data['summary']['outcomes']['tracked'] == outcomes.count('tracked')
    assert data['summary']['passed'] == all(o == 'tracked' for o in outcomes)
    status, out, _ = in_process(capsys, 'evaluate', '--gains', *map(str, STABLE), '--scenarios',
                                str(path))
    assert status == 0 and 'XT RMS [mm]' in out and 'outcome' in out
    for entry in data['results']:
        row = next(line for line in out.splitlines() if f'  {entry["label"]}  ' in line)
        assert entry['record']['outcome'] in row.split()
        assert format(1e3 * entry['record']['cross_track_rms'], '.4g') in row.split()


@pytest.mark.parametrize('args, files, message', [
    (['--gains', '1', '2', '3', '4', '5'], {}, 'expected 6 gains (kp1 ki1 kd1 kp2 ki2 kd2) or 7'),
    (['--gains', '1', '2', '3', '4', '5', '6', '7', '8'], {}, 'or 7 (and k_lat), got 8'),
    (['--gains', '1', '2', '3', '4', '5', '6', '-1'], {}, 'k_lat must be >= 0'),
    (['--gains', '1', '2', '3', '4', '5', '6', 'nan'], {}, 'k_lat must be finite'),
    (['--gains-file', 'g.yaml'], {'g.yaml': '/**: {ros__parameters: {velocity: {kp: 1, ki: 0, '
                                            'kd: 0}, azimuth: {kp: 1, ki: 0, kd: 0}, '
                                            'lateral_gain: -2}}\n'}, 'k_lat must be >= 0'),
    (['--config', 'c.yaml'], {'c.yaml': 'cost: {lost_distance: 0}\n'},
     'cost.lost_distance must be > 0'),
    (['--config', 'c.yaml'], {'c.yaml': 'cost: {lost_distance: -0.1}\n'},
     'cost.lost_distance must be > 0'),
    (['--config', 'c.yaml'], {'c.yaml': 'cost: {max_saturated_fraction: 1.5}\n'},
     'cost.max_saturated_fraction must be <= 1'),
    (['--config', 'c.yaml'], {'c.yaml': 'cost: {max_saturated_fraction: -0.5}\n'},
     'cost.max_saturated_fraction must be >= 0'),
    (['--config', 'c.yaml'], {'c.yaml': 'controller: {delay_compensation: predictor}\n'},
     'controller.delay_compensation must be one of'),
    (['--config', 'c.yaml'], {'c.yaml': 'controller: {lateral_gain: -1}\n'},
     'controller.lateral_gain must be >= 0'),
    (['--config', 'c.yaml'], {'c.yaml': 'controller: {lateral_gain: .nan}\n'},
     'controller.lateral_gain must be finite'),
    (['--scenarios', 's.yaml'], {'s.yaml': 'base: {overrides: {controller.lateral_gain: -2}}\n'
                                           'scenarios: [{}]\n'}, 'controller.lateral_gain'),
    (['--scenarios', 's.yaml'], {'s.yaml': 'scenarios: [{cost.max_saturated_fraction: 2}]\n'},
     'scenarios[0]: cost.max_saturated_fraction must be <= 1'),
    (['--scenarios', 's.yaml'], {'s.yaml': 'scenarios: [{controller.delay_compensation: x}]\n'},
     'controller.delay_compensation must be one of'),
    (['--scenarios', 's.yaml'], {'s.yaml': 'scenarios: [{}]\nbounds: {lateral_gain: [3, 1]}\n'},
     'bounds.lateral_gain: low (3) must be below high (1)'),
])
def test_bad_input_of_k_lat_and_the_outcome_is_one_line_and_status_2(
        capsys, tmp_path, monkeypatch, args, files, message):
    monkeypatch.chdir(tmp_path)
    for name, text in files.items():
        (tmp_path / name).write_text(text)
    if not any(a in args for a in ('--gains', '--gains-file')):
        args = ['--gains', *map(str, STABLE), *args]
    status, out, err = in_process(capsys, 'evaluate', *args)
    assert status == 2, (out, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and 'error:' in lines[0] and message in lines[0], err
    assert out == ''


# --- the tuner --------------------------------------------------------------------------------

def test_the_tuner_searches_k_lat_and_writes_seven_gains(tmp_path):
    out = tmp_path / 'run'
    warm = STABLE + [3.0]
    result = run('tuner', '--algo', 'random', '--evaluations', '40', '--seed', '2',
                 '--tune-lateral', '--warm-start', *map(str, warm), '--output', str(out))
    assert result.returncode == 0, result.stderr
    assert 'k_lat searched in [0, 20]' in result.stdout
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['search'] == {'variables': list(ALL_GAIN_NAMES), 'lower': [0.0] * 7,
                                 'upper': [200.0] * 6 + [20.0]}
    assert summary['gain_names'] == list(ALL_GAIN_NAMES)
    assert summary['settings']['warm_start'] == warm
    best = summary['best_gains']
    assert len(best) == 7 and 0.0 <= best[6] <= 20.0
    assert gains_from_parameter_file(out / 'gains.yaml') == best
    parameters = yaml.safe_load((out / 'gains.yaml').read_text())['/**']['ros__parameters']
    assert parameters['lateral_gain'] == best[6]
    assert summary['metrics'] == EpisodeRunner(load_scenario()).run([best]).record(0)
    assert summary['metrics']['outcome'] in result.stdout.split()
    assert f'k_lat={best[6]:.6g}' in result.stdout
    fixed = tmp_path / 'fixed'
    again = run('tuner', '--algo', 'random', '--evaluations', '20', '--output', str(fixed),
                '--quiet')
    assert again.returncode == 0, again.stderr
    plain = json.loads((fixed / 'summary.json').read_text())
    assert plain['search']['variables'] == list(GAIN_NAMES) and plain['best_gains'][6] == 0.0


@pytest.mark.parametrize('lateral', [[], ['--no-tune-lateral']])
def test_the_tuner_on_a_set_carries_the_held_out_verdict(tmp_path, lateral):
    path = tmp_path / 'small.yaml'
    path.write_text(yaml.safe_dump({
        'name': 'small', 'base': {'preset': 'realistic',
                                  'overrides': {'controller.delay_compensation':
                                                'reference_time'}},
        'sample': {'size': 1, 'seed': 3, 'paths': ['circle', 'sine'],
                   'ranges': {'initial_offset.y': {'range': [-0.05, 0.05]}}},
        'holdout': {'size': 2, 'seed': 4},
        'bounds': {'upper': 10.0, 'lateral_gain': [0.0, 5.0]}}))
    out = tmp_path / 'run'
    result = run('tuner', '--algo', 'abc', '--iterations', '2', '--population', '8',
                 '--scenarios', str(path), *lateral, '--output', str(out))
    assert result.returncode == 0, result.stderr
    summary = json.loads((out / 'summary.json').read_text())
    best = summary['best_gains']
    if lateral:
        assert summary['search']['variables'] == list(GAIN_NAMES)
        assert best[6] == 0.0  # k_lat: the scenarios' controller.lateral_gain
    else:  # the set's bounds.lateral_gain: k_lat searched in [0, 5]
        assert summary['search'] == {'variables': list(ALL_GAIN_NAMES), 'lower': [0.0] * 7,
                                     'upper': [10.0] * 6 + [5.0]}
        assert 0.0 <= best[6] <= 5.0 and 'k_lat searched in [0, 5]' in result.stdout
    scenario_set = load_scenario_set(path)
    for entry, scenario in zip(summary['training'], scenario_set.training):
        assert entry['record'] == EpisodeRunner(scenario).run([best]).record(0)
    assert gains_from_parameter_file(out / 'gains.yaml') == best
    holdout = summary['holdout']
    outcomes = [entry['record']['outcome'] for entry in holdout['results']]
    assert holdout['passed'] == all(o == 'tracked' for o in outcomes)
    assert holdout['failed'] == len(outcomes) - outcomes.count('tracked')
    warned = [line for line in result.stderr.splitlines() if 'held-out check failed' in line]
    assert len(warned) == (0 if holdout['passed'] else 1)
    if warned:
        assert f'{holdout["failed"]} of {len(outcomes)} not tracked' in warned[0]
    assert summary['training_summary']['outcomes']['tracked'] == [
        entry['record']['outcome'] for entry in summary['training']].count('tracked')


@pytest.mark.parametrize('args, message', [
    (['--warm-start', *map(str, STABLE), '2'], 'k_lat is not searched'),
    (['--warm-start', *map(str, STABLE), '-1', '--tune-lateral'], 'k_lat must be >= 0, got -1'),
    (['--warm-start', *map(str, STABLE), '25', '--tune-lateral'],
     'k_lat = 25 is outside its bounds [0, 20]'),
    (['--warm-start', *map(str, STABLE), 'nan', '--tune-lateral'], 'needs six finite gains'),
    (['--warm-start', '1', '2', '3', '4', '5'], 'expected 6 arguments'),
    (['--warm-start', '1', '2', '3', '4', '5', '6', '7', '8'], 'or 7 (and k_lat)'),
    (['--ros-args', '-p', 'tune_lateral:=5'], 'tune_lateral must be -1'),
    (['--scenarios', 'SET'], 'bounds.lateral_gain must be a number >= 0, got -3'),
])
def test_bad_tuner_input_of_k_lat_is_one_line_and_exit_2(tmp_path, args, message):
    bad_set = tmp_path / 'bad.yaml'
    bad_set.write_text(yaml.safe_dump(dict(TWO_PATHS, bounds={'lateral_gain': [-3, 1]})))
    args = [str(bad_set) if a == 'SET' else a for a in args]
    result = run_cli('tuner', '--algo', 'random', '--evaluations', '20', '--output',
                     str(tmp_path / 'o'), *args)
    assert result.returncode == 2, (result.stdout, result.stderr)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0] and 'Traceback' not in result.stderr
    assert not (tmp_path / 'o' / 'summary.json').exists()
