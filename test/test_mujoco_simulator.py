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

"""``mujoco_simulator``: a drop-in for ``simulator`` whose episodes equal ``--plant mujoco``."""

import json
from pathlib import Path
import signal
import subprocess
import sys

from diffdrive_pid.core.scenario import load_scenario
from diffdrive_pid.physics import episode_runner
from diffdrive_pid.ros.graph import InProcessGraph
from graph_helpers import assert_same_metrics, output, start_node, stop
import pytest
from rcl_interfaces.srv import GetParameters
import rclpy
from rclpy.parameter import Parameter

GAINS = {'robust': [5.506, 2.259, 0.698, 1.852, 5.854, 0.154],
         'gentle': [3.0, 0.3, 0.3, 2.0, 0.1, 0.1]}


@pytest.fixture(scope='module')
def client():
    rclpy.init()
    # under a namespace of its own: the process tests below start root-namespace graphs
    with InProcessGraph(load_scenario(), plant='mujoco', namespace='/mujoco_test') as graph:
        client = graph.client(stall_timeout=10.0)
        client.wait_for_graph()
        yield client
        client.close()
    rclpy.shutdown()


@pytest.mark.parametrize('preset', ['default', 'realistic'])
@pytest.mark.parametrize('shape', ['circle', 'sine'])
def test_the_mujoco_graph_gives_the_plant_mujoco_metrics(client, preset, shape):
    scenario = load_scenario(preset, None, shape)
    client.configure(scenario)
    for gains in GAINS.values():
        record = client.run(gains)
        expected = episode_runner(scenario, 'mujoco', threads=1).run([gains]).record(0)
        assert not expected['diverged']
        assert_same_metrics(record, expected)


def wait_for_parameters(node_name: str, timeout: float) -> None:
    """Wait until ``node_name`` answers parameter requests (its own rclpy context)."""
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        node = rclpy.create_node('test_wait_for_simulator', context=context)
        client = node.create_client(GetParameters, f'{node_name}/get_parameters')
        assert client.wait_for_service(timeout_sec=timeout), f'{node_name} did not start'
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)


def test_mujoco_simulator_runs_as_a_process_under_the_episode_cli():
    processes = [start_node('mujoco_simulator', '--no-autostart'), start_node('controller'),
                 start_node('trajectory')]
    try:
        wait_for_parameters('/simulator', timeout=60.0)  # importing MuJoCo takes its time
        result = subprocess.run([sys.executable, '-m', 'diffdrive_pid', 'episode', '--gains',
                                 *map(str, GAINS['robust']), '--json'],
                                capture_output=True, text=True, timeout=120)
        assert result.returncode == 0, (result.stderr, [output(p) for p in processes])
        record = json.loads(result.stdout)
        expected = episode_runner(load_scenario(), 'mujoco', threads=1).run(
            [GAINS['robust']]).record(0)
        assert_same_metrics({k: v for k, v in record.items() if k in expected}, expected)
    finally:
        stop(processes, signal.SIGINT)
    simulator_log = output(processes[0])
    assert processes[0].returncode == 0 and 'Traceback' not in simulator_log, simulator_log


def test_mujoco_simulator_refuses_a_bad_plant_parameter():
    result = subprocess.run([sys.executable, '-m', 'diffdrive_pid', 'mujoco_simulator',
                             '--ros-args', '-p', 'plant.timestep:=0.003'],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 2
    assert 'plant.timestep (0.003 s) must divide' in result.stderr
    assert 'Traceback' not in result.stderr


def test_mujoco_simulator_has_the_contact_parameter_and_refuses_an_unknown_contact():
    result = subprocess.run([sys.executable, '-m', 'diffdrive_pid', 'mujoco_simulator',
                             '--ros-args', '-p', 'plant.contact:=soft'],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 2
    assert 'plant.contact' in result.stderr and 'Traceback' not in result.stderr


def test_a_running_mujoco_simulator_rejects_a_timestep_that_does_not_divide(client):
    simulator = [n for n in client.executor.get_nodes() if n.get_name() == 'simulator'][0]
    result = simulator.set_parameters([Parameter('plant.timestep', value=0.003)])[0]
    assert not result.successful and 'must divide' in result.reason
    assert simulator.get_parameter('plant.timestep').value == 0.001


def test_a_recorded_mujoco_episode_replays_to_its_metrics(tmp_path):
    recording = tmp_path / 'mujoco.mcap'
    script = str(Path(__file__).resolve().parents[1] / 'launch_scripts' / 'run_episode.py')
    episode = subprocess.run([sys.executable, script, '--gains', *map(str, GAINS['robust']),
                              '--plant', 'mujoco', '--record', str(recording), '--json'],
                             capture_output=True, text=True, timeout=120)
    assert episode.returncode == 0, episode.stderr
    replay = subprocess.run([sys.executable, '-m', 'diffdrive_pid', 'replay', str(recording),
                             '--json'], capture_output=True, text=True, timeout=120)
    assert replay.returncode == 0, replay.stderr
    recorded, replayed = json.loads(episode.stdout), json.loads(replay.stdout)
    expected = episode_runner(load_scenario(), 'mujoco', threads=1).run(
        [GAINS['robust']]).record(0)
    assert recorded['mse'] == pytest.approx(expected['mse'], rel=1e-9)
    assert replayed['mse'] == pytest.approx(expected['mse'], rel=1e-9)
