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

"""The graph backend over several graphs at once: the costs and gains of one graph."""

import json
import signal
import subprocess
import sys

from graph_helpers import output, start_node, stop
from in_process import run_cli
import pytest

STABLE = ['50', '1', '0.5', '30', '0', '0.5']
ARGV = ['--algo', 'random', '--evaluations', '7', '--warm-start', *STABLE, '--quiet']


def tune(tmp_path, name, *argv):
    out = tmp_path / name
    result = subprocess.run([sys.executable, '-m', 'diffdrive_pid', 'tuner', *ARGV,
                             '--output', str(out), *argv], capture_output=True, text=True,
                            timeout=600)
    assert result.returncode == 0, result.stderr
    return json.loads((out / 'summary.json').read_text())


def same_run(one: dict, other: dict) -> None:
    assert other['best_gains'] == one['best_gains']
    assert other['best_cost'] == pytest.approx(one['best_cost'], rel=1e-9)
    assert other['evaluations'] == one['evaluations']


def test_two_inprocess_graphs_score_like_one_and_like_the_model(tmp_path):
    model = tune(tmp_path, 'model')
    assert model['best_cost'] < 1.0  # the warm start is stable: a real episode is compared
    one = tune(tmp_path, 'one', '--backend', 'graph', '--graph', 'inprocess')
    two = tune(tmp_path, 'two', '--backend', 'graph', '--graph', 'inprocess', '--graphs', '2')
    same_run(model, one)
    same_run(model, two)


def test_two_graphs_in_other_processes_under_namespaces(tmp_path):
    processes = []
    for namespace in ('/g1', '/g2'):
        remap = ['--ros-args', '-r', f'__ns:={namespace}', '-r', f'/clock:={namespace}/clock']
        processes += [start_node('simulator', '--no-autostart', *remap),
                      start_node('controller', *remap), start_node('trajectory', *remap)]
    try:
        model = tune(tmp_path, 'model')
        both = tune(tmp_path, 'both', '--backend', 'graph', '--graphs', '/g1,/g2')
    finally:
        stop(processes, signal.SIGINT)
    same_run(model, both)
    for process in processes:
        assert 'Traceback' not in output(process)


@pytest.mark.parametrize('argv, message', [
    (['--backend', 'graph', '--graph', 'inprocess', '--graphs', '0'], 'a count from 1 to 64'),
    (['--backend', 'graph', '--graphs', 'robot1'], "'robot1' is not a ROS namespace"),
    (['--backend', 'graph', '--graphs', '/a,/a'], 'names a namespace twice'),
    (['--graphs', '/a,/b'], '--graphs needs --backend graph'),
    (['--backend', 'graph', '--graphs', '2'], '--graphs 2: a count of graphs needs --graph '
                                              'inprocess'),
    (['--graphs', '2'], '--graphs 2: a count of graphs needs --backend graph --graph inprocess'),
    (['--graph', 'inprocess', '--graphs', '2'], '--graph inprocess needs --backend graph'),
])
def test_bad_graph_lists_are_one_line_and_exit_2(tmp_path, argv, message):
    result = run_cli('tuner', *ARGV, '--output', str(tmp_path / 'out'), *argv)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], result.stderr
