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

"""Safe tuning: the trust region, the margins filter, violations, and the live graph."""

import json
import os
from pathlib import Path
import subprocess
import sys

from diffdrive_pid.core.errors import UsageError
from diffdrive_pid.tuning.safe import safe_search, SafeSettings, violation_of
import numpy as np
import pytest

START = [4.0, 2.0, 0.5, 2.0, 4.0, 0.2, 0.5]
TARGET = np.array([6.0, 3.0, 0.4, 2.2, 5.0, 0.15, 1.0])
LOWER, UPPER = np.zeros(7), np.array([10.0] * 6 + [20.0])


def score(gains):
    gains = np.maximum(np.asarray(gains, dtype=float), 1e-9)
    return float(np.sum(np.log(gains / TARGET) ** 2)) * 1e-3


class Plant:
    """A toy live plant: tracked while kp1 stays below 5.5, lost beyond."""

    def __init__(self):
        self.runs = []

    def __call__(self, gains):
        self.runs.append(list(gains))
        outcome = 'tracked' if gains[0] < 5.5 else 'lost'
        return {'outcome': outcome, 'cross_track_rms': score(gains),
                'cross_track_max': 2 * score(gains)}


def deficit(gains):
    """Return the margin shortfall: none while kp2 stays below 2.3."""
    return 0.0 if gains[3] < 2.3 else 1.0


def search(plant, model_cliff=5.3, **settings):
    """Search the toy plant; the model expects it lost beyond ``model_cliff``."""
    return safe_search(START, plant, lambda batch: [score(g) for g in batch], deficit,
                       SafeSettings(**dict({'budget': 12, 'max_cross_track': 1.0}, **settings)),
                       LOWER, UPPER, predicted_violation=lambda g: 'lost' * (g[0] >= model_cliff))


def test_every_run_is_in_the_trust_region_and_meets_the_margins():
    plant = Plant()
    result = search(plant)
    assert len(plant.runs) == len(result.episodes) == 12
    assert plant.runs[0] == START
    centre = START
    for episode in result.episodes[1:]:
        ratio = np.asarray(episode.gains) / np.asarray(centre)
        assert np.all(np.abs(np.log(ratio[np.asarray(centre) > 0])) <= episode.radius + 1e-12)
        assert deficit(episode.gains) == 0.0
        if not episode.violation and episode.record['cross_track_rms'] < score(centre):
            centre = episode.gains
    assert result.best == centre and result.best_score == score(centre) < score(START)


def test_a_model_that_knows_the_limit_runs_no_violation():
    plant = Plant()
    result = search(plant, budget=30, radius=0.5)
    assert result.violations == 0 and result.best_score < score(START)
    assert max(run[0] for run in plant.runs) < 5.3


def test_a_violation_shrinks_the_region_and_keeps_the_best_safe_gains():
    plant = Plant()
    result = search(plant, model_cliff=6.5, budget=30, radius=0.5)  # a model that is wrong
    violated = [i for i, e in enumerate(result.episodes) if e.violation]
    assert violated, 'the toy plant is lost beyond kp1 5.5: the search must find it once'
    for i in violated:
        assert result.episodes[i].violation == 'outcome lost'
        if i + 1 < len(result.episodes):
            assert result.episodes[i + 1].radius <= max(
                0.01, result.episodes[i].radius / 2) + 1e-12
    assert result.best[0] < 5.5 and not any(
        e.gains == result.best and e.violation for e in result.episodes)


def test_an_unsafe_start_stops_at_once():
    plant = Plant()
    result = safe_search([6.0] + START[1:], plant, lambda b: [0.0] * len(b), deficit,
                         SafeSettings(budget=10), LOWER, UPPER)
    assert result.status == 'unsafe_start' and len(plant.runs) == 1
    assert 'outcome lost' in result.message


def test_the_same_seed_gives_the_same_runs():
    first, second = Plant(), Plant()
    search(first, seed=4)
    search(second, seed=4)
    assert first.runs == second.runs
    third = Plant()
    search(third, seed=5)
    assert third.runs != first.runs


def test_bad_settings_and_records():
    with pytest.raises(UsageError, match='safe budget must be 1 to 10000'):
        SafeSettings(budget=0).checked()
    with pytest.raises(UsageError, match='max_cross_track must be a finite number > 0'):
        SafeSettings(max_cross_track=float('nan')).checked()
    assert violation_of({'outcome': 'tracked', 'cross_track_max': 0.3}, 0.1).startswith(
        'cross-track error 0.3 m beyond 0.1 m')
    assert violation_of({'outcome': 'limit_cycle'}, 0.1) == 'outcome limit_cycle'


def test_an_improvement_that_fails_certification_never_becomes_the_best():
    """Only certified gains are the centre: after a violation the search is back at them."""
    plant, asked = Plant(), []

    def certified(gains):
        asked.append(list(gains))
        return 'phase margin' if gains[4] > 4.3 else ''
    result = safe_search(START, plant, lambda batch: [score(g) for g in batch], deficit,
                         SafeSettings(budget=30, max_cross_track=1.0, radius=0.5), LOWER,
                         UPPER, predicted_violation=lambda g: 'lost' * (g[0] >= 6.5),
                         certified=certified)
    refused = [e for e in result.episodes if e.uncertified]
    assert refused and all(e.gains[4] > 4.3 for e in refused)
    assert result.violations, 'the model is wrong beyond kp1 5.5: a violation must happen'
    assert not certified(result.best) and result.best_score < score(START)
    centre = START
    for episode in result.episodes[1:]:
        ratio = np.asarray(episode.gains) / np.asarray(centre)
        assert np.all(np.abs(np.log(ratio[np.asarray(centre) > 0])) <= episode.radius + 1e-12)
        if not episode.violation and not episode.uncertified and \
                episode.record['cross_track_rms'] < score(centre):
            centre = episode.gains
    assert result.best == centre
    # certification is asked of safe improvements only, never of a violation
    violated = [e.gains for e in result.episodes if e.violation]
    assert not any(gains in violated for gains in asked)


@pytest.fixture(scope='module')
def ros():
    import rclpy
    rclpy.init()
    yield
    rclpy.shutdown()


def test_an_episode_beyond_the_bound_is_aborted_with_zero_effort(ros):
    """The client ends the episode at the bound; the controller then holds zero torque."""
    import time

    from diffdrive_pid.core.scenario import load_scenario, merge, scenario_from_dict
    from diffdrive_pid.ros import messages
    from diffdrive_pid.ros.graph import InProcessGraph
    import rclpy
    scenario = scenario_from_dict(merge(load_scenario().to_dict(),
                                        {'trajectory': {'t_end': 2.0}}))
    gains = [158.51, 30.15, 3.4, 51.19, 196.89, 0.65]
    with InProcessGraph(scenario, quiet=True, namespace='/safe_abort') as graph:
        client = graph.client(abort_cross_track=2e-4)
        client.wait_for_graph()
        efforts = []
        probe = rclpy.create_node('effort_probe', namespace='/safe_abort')
        graph.add_node(probe)
        probe.create_subscription(messages.JointState, messages.JOINT_STATES_TOPIC,
                                  lambda m: efforts.append(messages.read_wheel_efforts(m)),
                                  messages.STREAM_QOS)
        record = client.run(gains)
        assert record['outcome'] == 'aborted', record
        assert 0.0 < record['aborted_at'] < 2.0 and record['cross_track_max'] > 2e-4
        assert 'beyond 0.0002 m' in record['aborted']
        from diffdrive_pid.tuning.safe import violation_of
        assert violation_of(record, 0.1).startswith('aborted: cross-track error')
        # the simulator runs on to its end with the torques the stopped controller sends: 0
        aborted_ns = round(record['aborted_at'] * 1e9)
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline and not any(
                stamp > aborted_ns + round(0.2e9) for stamp, _, _ in efforts):
            graph.spin_once(0.05)
        late = [(right, left) for stamp, right, left in efforts
                if stamp > aborted_ns + round(0.1e9)]
        assert late and all(pair == (0.0, 0.0) for pair in late)
        client.abort_cross_track = None  # the next episode is whole: the reset ends the hold
        again = client.run(gains)
        assert again['outcome'] == 'tracked' and again['cross_track_max'] > 2e-4


def test_the_graph_problem_counts_an_aborted_episode(ros):
    """What the safe tuner runs live: an aborted episode is a record, its samples counted."""
    from diffdrive_pid.core.scenario import load_scenario, merge, scenario_from_dict
    from diffdrive_pid.ros.graph_problem import GraphProblem
    from diffdrive_pid.tuning.safe import violation_of
    import rclpy
    scenario = scenario_from_dict(merge(load_scenario().to_dict(),
                                        {'trajectory': {'t_end': 2.0}}))
    node = rclpy.create_node('safe_abort_problem')
    problem = GraphProblem(node, scenario, inprocess=True, abort_cross_track=2e-4)
    try:
        record = problem.episode([158.51, 30.15, 3.4, 51.19, 196.89, 0.65])
        assert record['outcome'] == 'aborted' and violation_of(record, 0.1).startswith('aborted')
        assert 0 < problem.samples <= round(record['aborted_at'] / scenario.sampling.dt) + 1
    finally:
        problem.close()
        node.destroy_node()


def tuner(*args, timeout=300):
    return subprocess.run([sys.executable, '-m', 'diffdrive_pid', 'tuner', *args],
                          capture_output=True, text=True, timeout=timeout,
                          env=os.environ.copy())


SMALL_SET = Path(__file__).resolve().parent / 'data' / 'small_robust_set.yaml'
ROBUST = {'velocity': {'kp': 7.6233, 'ki': 4.664, 'kd': 0.9659},
          'azimuth': {'kp': 1.7419, 'ki': 7.9316, 'kd': 0.18171}, 'lateral_gain': 0.24693}


@pytest.fixture(scope='module')
def certified_start(tmp_path_factory):
    import yaml
    folder = tmp_path_factory.mktemp('start')
    gains = folder / 'gains.yaml'
    gains.write_text(yaml.safe_dump({'/**': {'ros__parameters': ROBUST}}))
    result = subprocess.run([sys.executable, '-m', 'diffdrive_pid', 'certify', str(gains),
                             '--scenarios', str(SMALL_SET)], capture_output=True, text=True,
                            timeout=300, env=os.environ.copy())
    assert result.returncode == 0, result.stderr
    return gains


def test_safe_tuning_on_an_inprocess_graph_improves_and_stays_certified(certified_start,
                                                                        tmp_path):
    out = tmp_path / 'safe'
    result = tuner('--backend', 'graph', '--graph', 'inprocess', '--safe', '--safe-start',
                   str(certified_start), '--safe-budget', '4', '--preset', 'realistic',
                   '--scenarios', str(SMALL_SET), '--output', str(out))
    assert result.returncode == 0, result.stderr
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['live_episodes'] == 4 and len(summary['episodes']) == 4
    assert summary['violations'] == 0 and summary['certificate']['verdict'] == 'pass'
    assert summary['cross_track_rms_best'] <= summary['cross_track_rms_start']
    assert all(e['outcome'] == 'tracked' for e in summary['episodes'])
    certificate = json.loads((out / 'certificate.json').read_text())
    assert certificate['gains'] == summary['best_gains'] and certificate['verdict'] == 'pass'
    assert (out / 'gains.yaml').is_file() and 'safe tuning: 4 live episodes' in result.stdout


@pytest.mark.parametrize('args, message', [
    (['--safe', '--safe-start', 'START'], '--safe runs on a live graph: add --backend graph'),
    (['--safe', '--backend', 'graph', '--graph', 'inprocess'], '--safe needs --safe-start'),
    (['--safe', '--backend', 'graph', '--graph', 'inprocess', '--safe-start', 'UNCERTIFIED'],
     'is not certified (no certificate.json beside'),
])
def test_safe_tuning_refuses_what_is_not_safe(certified_start, tmp_path, args, message):
    import yaml
    uncertified = tmp_path / 'gains.yaml'
    uncertified.write_text(yaml.safe_dump({'/**': {'ros__parameters': ROBUST}}))
    args = [str(certified_start) if a == 'START' else str(uncertified) if a == 'UNCERTIFIED'
            else a for a in args]
    result = tuner(*args, '--output', str(tmp_path / 'out'))  # a process: rclpy is up here
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], result.stderr
    assert not (tmp_path / 'out' / 'gains.yaml').exists()
