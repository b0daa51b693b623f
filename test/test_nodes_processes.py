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

"""The three nodes as three processes (``python -m diffdrive_pid <node>``) match the core."""

import signal

from diffdrive_pid.core.scenario import load_scenario
from diffdrive_pid.ros.graph import EpisodeClient
from graph_helpers import (assert_graph_episode_is_the_core, GAINS, output, REALISTIC_GAINS,
                           start_node, stop, wait_for_output)
import pytest
import rclpy


@pytest.fixture(scope='module')
def node_processes():
    # The simulator starts episode 1 by itself once matched (the hand-started use).
    processes = {name: start_node(name) for name in ('simulator', 'controller', 'trajectory')}
    yield processes
    stop(processes.values(), signal.SIGKILL)


@pytest.fixture(scope='module')
def ros():
    rclpy.init()
    yield
    rclpy.shutdown()


@pytest.fixture(scope='module')
def client(ros, node_processes):
    node = rclpy.create_node('test_process_client')
    client = EpisodeClient(node, load_scenario(), stall_timeout=10.0)
    client.wait_for_graph(timeout=30.0)
    yield client
    client.close()
    node.destroy_node()


@pytest.mark.parametrize('preset', ['default', 'paper_literal'])
@pytest.mark.parametrize('shape', ['circle', 'sine'])
@pytest.mark.parametrize('gains', sorted(GAINS))
def test_separate_processes_give_the_core_metrics(client, preset, shape, gains):
    assert_graph_episode_is_the_core(client, preset, shape, gains)


@pytest.mark.parametrize('shape', ['circle', 'sine'])
@pytest.mark.parametrize('gains', sorted(REALISTIC_GAINS))
def test_separate_processes_give_the_core_metrics_with_every_switch_on(client, shape, gains):
    """Noise, delay, torque limit, back-calculation and filter on (``realistic``, seed 0)."""
    core = assert_graph_episode_is_the_core(client, 'realistic', shape, gains)
    assert not core['diverged'] and 0 < core['peak_torque'] <= 0.25


@pytest.mark.parametrize('gains', sorted(REALISTIC_GAINS))
def test_separate_processes_give_the_core_metrics_with_the_delay_compensated(client, gains):
    """The realistic preset with k_lat and reference_time: the delay reaches the controller."""
    from diffdrive_pid.core.episode import EpisodeRunner
    from diffdrive_pid.core.scenario import merge, scenario_from_dict
    from graph_helpers import assert_same_metrics
    scenario = scenario_from_dict(merge(load_scenario('realistic').to_dict(), {'controller': {
        'lateral_gain': 2.0, 'delay_compensation': 'reference_time'}}))
    client.configure(scenario)
    record = client.run(REALISTIC_GAINS[gains] + [3.0])  # k_lat 3 for this episode
    assert_same_metrics(record, EpisodeRunner(scenario).run(
        [REALISTIC_GAINS[gains] + [3.0]]).record(0))
    client.configure(load_scenario())


def test_the_nodes_stop_cleanly_on_sigint(ros):
    """
    Three processes of their own (a namespace apart from the module's graph), so the test repeats.

    Started by hand, the simulator runs episode 1 by itself; a client's diverging episode
    follows; then SIGINT stops all three with exit 0 and no traceback.
    """
    namespace = ('--ros-args', '-r', '__ns:=/sigint')
    processes = {name: start_node(name, *namespace)
                 for name in ('simulator', 'controller', 'trajectory')}
    simulator = processes['simulator']
    try:
        # episode 1 by itself first (a client's reset before the match would start it instead)
        assert wait_for_output(simulator, 'starting episode 1'), output(simulator)
        node = rclpy.create_node('test_sigint_client', namespace='/sigint')
        client = EpisodeClient(node, load_scenario(), stall_timeout=10.0)
        try:
            client.wait_for_graph(timeout=30.0)
            assert client.run(GAINS['ga'])['diverged']  # non-finite at 0.09 s
        finally:
            client.close()
            node.destroy_node()
        # the simulator logs the divergence after it has published the episode's end
        assert wait_for_output(simulator, 'diverged: non-finite state'), output(simulator)
        assert all(p.poll() is None for p in processes.values())
    finally:
        stop(processes.values(), signal.SIGINT)
    outputs = {}
    for name, process in processes.items():
        outputs[name] = output(process)
        assert process.returncode == 0, (name, outputs[name])
        assert 'Traceback' not in outputs[name], (name, outputs[name])
    assert 'starting episode 1' in outputs['simulator']
    assert 'diverged: non-finite state' in outputs['simulator']
