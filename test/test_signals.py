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

"""Signals at any moment of a run: 130/143, no traceback, exit status and summary.json agree."""

import json
import os
import signal
import subprocess
import sys
import time

import pytest
import rclpy


def start(*args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, '-m', 'diffdrive_pid', *args],
                            env=os.environ.copy(), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)


def finish(process: subprocess.Popen, timeout: float = 30.0) -> tuple[str, str]:
    try:
        return process.communicate(timeout=timeout)
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()


@pytest.mark.parametrize('delay', [0.15, 0.4, 0.8])
@pytest.mark.parametrize('signum', [signal.SIGINT, signal.SIGTERM])
def test_a_signal_during_start_up_is_quiet(tmp_path, delay, signum):
    out = tmp_path / 'run'
    process = start('tuner', '--algo', 'abc', '--output', str(out))
    time.sleep(delay)  # somewhere in the imports, rclpy's start or the first iterations
    process.send_signal(signum)
    _, stderr = finish(process)
    assert 'Traceback' not in stderr and 'KeyboardInterrupt' not in stderr, stderr
    # killed by the signal before Python runs (-signum) or exited with the shell's 128 + n
    assert process.returncode in (128 + signum, -signum), stderr
    if (out / 'summary.json').exists():
        assert json.loads((out / 'summary.json').read_text())['status'] == 'interrupted'


@pytest.fixture
def probe():
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node('signal_probe', context=context)
    yield node
    node.destroy_node()
    rclpy.shutdown(context=context)


def wait_for_node(node, name: str, timeout: float = 30.0) -> None:
    deadline = time.monotonic() + timeout
    while name not in node.get_node_names():
        assert time.monotonic() < deadline, f'no {name} node within {timeout:g} s'
        time.sleep(0.05)


@pytest.mark.parametrize('signum', [signal.SIGINT, signal.SIGTERM])
def test_a_signal_while_the_graph_tuner_waits_for_the_graph(tmp_path, probe, signum):
    out = tmp_path / 'run'
    process = start('tuner', '--algo', 'abc', '--backend', 'graph', '--output', str(out))
    try:
        wait_for_node(probe, 'tuner')  # up, and waiting for a graph that never comes
    except AssertionError:
        finish(process, 1)
        raise
    process.send_signal(signum)
    stdout, stderr = finish(process)
    assert process.returncode == 128 + signum, (stdout, stderr)
    assert f'stopped by {signal.Signals(signum).name} before the search started: nothing ' \
           'written' in stderr
    assert 'Traceback' not in stderr
    assert not (out / 'summary.json').exists() and not (out / 'gains.yaml').exists()


def test_a_signal_after_the_results_changes_nothing(tmp_path):
    out = tmp_path / 'run'
    process = start('tuner', '--algo', 'ga', '--iterations', '2', '--output', str(out))
    for line in process.stdout:
        if line.startswith('results:'):
            process.send_signal(signal.SIGINT)  # the files are written, the process cleans up
            break
    stdout, stderr = finish(process)
    assert 'Traceback' not in stderr
    status = json.loads((out / 'summary.json').read_text())['status']
    assert (status, process.returncode) == ('completed', 0), stderr
