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
