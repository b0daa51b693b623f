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

"""Renamed nodes (``-r __node:=``) found by ``episode`` and the tuner through their options."""

import json
import os
import signal
import subprocess
import sys

from diffdrive_pid.core.episode import EpisodeRunner
from diffdrive_pid.core.scenario import load_scenario
from graph_helpers import assert_same_metrics, GAINS, output, start_node, stop
import pytest

NAMESPACE = '/robot7'
NAMES = {'simulator': 'sim7', 'controller': 'ctl7', 'trajectory': 'traj7'}
IN_NAMESPACE = ['--ros-args', '-r', f'__ns:={NAMESPACE}']
OPTIONS = [word for role, name in NAMES.items() for word in (f'--{role}-node', name)]


def run(*args, timeout=120):
    return subprocess.run([sys.executable, '-m', 'diffdrive_pid', *args], env=os.environ.copy(),
                          capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope='module')
def renamed_graph():
    """Start the three nodes under /robot7, renamed: /robot7/sim7, /robot7/ctl7, /robot7/traj7."""
    processes = [start_node(role, *(['--no-autostart'] if role == 'simulator' else []),
                            *IN_NAMESPACE, '-r', f'__node:={name}')
                 for role, name in NAMES.items()]
    yield processes
    stop(processes, signal.SIGINT)
    for process in processes:
        assert 'Traceback' not in output(process), output(process)


def test_episode_finds_renamed_nodes_by_their_options(renamed_graph):
    result = run('episode', '--gains', *map(str, GAINS['tuned']), '--json', '--wait', '30',
                 *OPTIONS, *IN_NAMESPACE)
    assert result.returncode == 0, (result.stderr, [output(p) for p in renamed_graph])
    core = EpisodeRunner(load_scenario()).run([GAINS['tuned']]).record(0)
    assert_same_metrics(json.loads(result.stdout), core)


def test_episode_names_the_node_it_misses_and_how_to_start_it(renamed_graph):
    # without the options: the default names are not in the graph
    result = run('episode', '--paper-gains', 'abc', '--wait', '2', *IN_NAMESPACE)
    assert result.returncode == 2, result.stderr
    (line,) = result.stderr.strip().splitlines()
    assert 'no /robot7/simulator, /robot7/controller, /robot7/trajectory nodes found' in line
    # one name wrong: that node is named, with the remaps that would start it so (the wait
    # long enough for the other two to be found by a new process on a loaded machine)
    result = run('episode', '--paper-gains', 'abc', '--wait', '8', *OPTIONS[:4],
                 '--trajectory-node', 'elsewhere', *IN_NAMESPACE)
    assert result.returncode == 2, result.stderr
    (line,) = result.stderr.strip().splitlines()
    assert 'no /robot7/elsewhere node found' in line
    assert '`ros2 run diffdrive_pid trajectory --ros-args -r __ns:=/robot7 -r ' \
           '__node:=elsewhere`' in line


def test_the_tuner_tunes_on_renamed_nodes(renamed_graph, tmp_path):
    out = tmp_path / 'run'
    result = run('tuner', '--algo', 'random', '--evaluations', '3', '--population', '3',
                 '--backend', 'graph', '--record', '--output', str(out), '--quiet', *OPTIONS,
                 *IN_NAMESPACE, timeout=300)
    assert result.returncode == 0, (result.stderr, [output(p) for p in renamed_graph])
    assert 'tuner: /robot7/ctl7 has its own gains again' in result.stderr
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['evaluations'] == 3 and summary['status'] == 'completed'
    from diffdrive_pid.ros.mcap_ros2 import McapReader
    counts = McapReader(out / 'run.mcap').message_counts  # sim7's ground truth recorded too
    assert counts['/simulator/ground_truth'] == counts['/odom'] > 0


@pytest.mark.parametrize('argv, message', [
    (['episode', '--paper-gains', 'abc', '--simulator-node', 'bad-name'],
     "--simulator-node 'bad-name' is not a ROS node name"),
    (['episode', '--paper-gains', 'abc', '--trajectory-node', 'rob\u00e9'],
     'is not a ROS node name (only ASCII'),  # rclpy's check took a non-ASCII name to a traceback
    (['tuner', '--algo', 'abc', '--controller-node', 'ctl7'],
     '--controller-node names a node of a running graph: it needs --backend graph'),
    (['tuner', '--algo', 'abc', '--backend', 'graph', '--graphs', '/a,/b', '--controller-node',
      '/a/ctl'], 'with --graphs, node names are relative'),
])
def test_bad_node_names_are_one_line_and_exit_2(argv, message, tmp_path):
    result = run(*argv, '--output', str(tmp_path / 'x')) if argv[0] == 'tuner' else run(*argv)
    assert result.returncode == 2, result.stderr
    (line,) = result.stderr.strip().splitlines()
    assert message in line
