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

"""The node graph in one process gives the core's metrics (InProcessGraph + EpisodeClient)."""

from diffdrive_pid.core.episode import EpisodeRunner
from diffdrive_pid.core.scenario import load_scenario, merge, scenario_from_dict
from diffdrive_pid.ros.graph import InProcessGraph
from graph_helpers import (assert_graph_episode_is_the_core, assert_same_metrics, GAINS,
                           REALISTIC_GAINS, STABLE)
import numpy as np
import pytest
import rclpy


@pytest.fixture(scope='module')
def ros():
    rclpy.init()
    yield
    rclpy.shutdown()


@pytest.fixture(scope='module')
def graph(ros):
    with InProcessGraph(load_scenario()) as graph:
        yield graph


@pytest.fixture(scope='module')
def client(graph):
    client = graph.client(stall_timeout=10.0)
    client.wait_for_graph()
    yield client
    client.close()


@pytest.mark.parametrize('preset', ['default', 'paper_literal'])
@pytest.mark.parametrize('shape', ['circle', 'sine'])
@pytest.mark.parametrize('gains', sorted(GAINS))
def test_graph_metrics_equal_the_core(client, preset, shape, gains):
    core = assert_graph_episode_is_the_core(client, preset, shape, gains)
    if preset == 'default':
        assert core['diverged'] == (gains in ('ga', 'abc'))


@pytest.mark.parametrize('shape', ['circle', 'sine'])
@pytest.mark.parametrize('gains', sorted(REALISTIC_GAINS))
def test_graph_metrics_equal_the_core_with_every_switch_on(client, shape, gains):
    """Noise, delay, torque limit, back-calculation and filter on (``realistic``, seed 0)."""
    core = assert_graph_episode_is_the_core(client, 'realistic', shape, gains)
    assert not core['diverged'] and 0 < core['peak_torque'] <= 0.25


# The switches of "Converging to the path" (MODEL.md), over a preset
PATH_SWITCHES = {
    'lateral_offset': ('default', {'initial_offset': {'y': 0.05},
                                   'controller': {'lateral_gain': 2.0}}),
    'delay_compensated': ('default', {'sampling': {'substeps': 2},
                                      'sensing': {'delay_samples': 2},
                                      'controller': {'lateral_gain': 3.0,
                                                     'delay_compensation': 'reference_time'}}),
    'realistic_compensated': ('realistic', {'controller': {
        'lateral_gain': 2.0, 'delay_compensation': 'reference_time'}}),
}
SWITCHES_OFF = {'controller': {'lateral_gain': 0.0, 'delay_compensation': 'none'}}


def path_scenario(case: str, shape: str = 'circle', extra: dict | None = None):
    preset, switches = PATH_SWITCHES[case]
    data = merge(load_scenario(preset, None, shape).to_dict(), switches)
    return scenario_from_dict(merge(data, extra or {}))


@pytest.mark.parametrize('case, gains', [
    ('lateral_offset', 'modest'), ('lateral_offset', 'tuned'),
    ('delay_compensated', 'gentle'), ('delay_compensated', 'firm'),
    ('realistic_compensated', 'gentle'), ('realistic_compensated', 'firm')])
@pytest.mark.parametrize('shape', ['circle', 'sine'])
def test_graph_metrics_equal_the_core_with_the_lateral_gain_and_delay_compensation(
        client, case, gains, shape):
    """k_lat > 0, and a delay with reference_time: cross-track metrics and outcome too."""
    scenario = path_scenario(case, shape)
    vector = GAINS.get(gains) or REALISTIC_GAINS[gains]
    client.configure(scenario)
    record = client.run(vector)
    core = EpisodeRunner(scenario).run([vector]).record(0)
    assert_same_metrics(record, core)
    assert not core['diverged'] and core['cross_track_max'] > 0
    # the switches changed the episode: without them the core gives other metrics
    plain = EpisodeRunner(path_scenario(case, shape, SWITCHES_OFF)).run([vector]).record(0)
    assert plain['mse'] != pytest.approx(core['mse'], rel=1e-6)
    client.configure(load_scenario())


def test_outcomes_other_than_tracked_are_the_cores(client):
    """A robot that never drives (no velocity loop) is lost; the graph says so as the core."""
    scenario = path_scenario('lateral_offset')
    vector = STABLE['azimuth_only'] + [2.0]
    client.configure(scenario)
    record = client.run(vector)
    core = EpisodeRunner(scenario).run([vector]).record(0)
    assert_same_metrics(record, core)
    assert core['outcome'] == 'lost'
    client.configure(load_scenario())


def test_a_seventh_gain_is_the_lateral_gain_of_that_episode_only(graph, client):
    scenario = path_scenario('lateral_offset')  # lateral_gain 2.0
    client.configure(scenario)
    seven = STABLE['modest'] + [6.0]
    record = client.run(seven)
    assert graph.controller.get_parameter('lateral_gain').value == 6.0
    assert_same_metrics(record, EpisodeRunner(scenario).run([seven]).record(0))
    assert client.controller_gains() == seven
    six = client.run(STABLE['modest'])  # the scenario's k_lat again
    assert graph.controller.get_parameter('lateral_gain').value == 2.0
    assert_same_metrics(six, EpisodeRunner(scenario).run([STABLE['modest']]).record(0))
    assert six['cross_track_rms'] != record['cross_track_rms']
    assert client.controller_gains() == STABLE['modest'] + [2.0]
    with pytest.raises(ValueError, match='lateral_gain must be >= 0'):
        client.run(STABLE['modest'] + [-1.0])
    with pytest.raises(ValueError, match='expected 6 or 7 gains, got 8'):
        client.run(STABLE['modest'] + [1.0, 1.0])
    client.configure(load_scenario())
    assert graph.controller.get_parameter('lateral_gain').value == 0.0


def test_traces_follow_the_core_and_substeps_keep_parity(client):
    data = merge(load_scenario('default', None, 'sine').to_dict(),
                 {'sampling': {'substeps': 3}, 'trajectory': {'t_end': 2.0}})
    scenario = scenario_from_dict(data)
    client.configure(scenario)
    gains = STABLE['tuned']
    record = client.run(gains, traces=True)
    core = EpisodeRunner(scenario).run([gains], traces=True)
    assert_same_metrics({k: v for k, v in record.items() if k != 'traces'}, core.record(0))
    traces = record['traces']
    assert len(traces['t']) == scenario.n_steps + 1 == 201
    for key in ('e_x', 'e_y', 'e_theta', 'e_d'):
        np.testing.assert_allclose(traces[key], core.traces[key][0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.cos(traces['theta']), np.cos(core.traces['theta'][0]),
                               atol=1e-12)
    end = client.last_episode['end']
    assert end is None or end['reason'] == 'completed'
    client.configure(load_scenario())


def test_gains_change_between_episodes_and_bad_gains_are_refused(client):
    client.configure(load_scenario())
    first = client.run(STABLE['tuned'])
    second = client.run(STABLE['modest'])
    assert first['mse'] != second['mse']
    assert client.run(STABLE['tuned']) == first
    with pytest.raises(ValueError, match='must be >= 0'):
        client.run([-1.0, 0, 0, 0, 0, 0])
